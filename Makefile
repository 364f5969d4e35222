# `make demo` and `make test` each do all set-up on a fresh Debian/Ubuntu machine:
# system GL libraries (apt-get when root, otherwise the exact sudo line), a .venv, the package.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Mesa's EGL/GL for headless rendering (llvmpipe without a GPU); X11 client libs for imgui_bundle's import;
# chromium, the browser the web page's tests drive through Playwright (never a browser download)
SYS_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libx11-6 libxext6 chromium

.PHONY: all setup sysdeps demo test test-research lint bench sample fuzz clean

all: test

sysdeps:
	@missing=""; \
	for p in $(SYS_PKGS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	$(PYTHON) -c "import venv, ensurepip" 2>/dev/null || missing="$$missing python3-venv"; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing system packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else \
	    echo "missing system packages; run:  sudo apt-get install -y$$missing   then run make again"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory sysdeps
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

setup: $(STAMP)

# The main job: simulate, fit and evaluate (out/), then the viewer on the bundled sample when
# there is a display; without one, the viewer's picture is rendered headless instead.
demo: setup
	$(VENV)/bin/cbm demo --out out
	@if [ -n "$$DISPLAY$$WAYLAND_DISPLAY" ]; then \
	  echo "opening the viewer (H for help, Ctrl+Q to quit)"; $(VENV)/bin/cbm view; \
	else \
	  $(VENV)/bin/cbm view --frames 3 --mode split --lights 2 --with-panels --screenshot out/viewer_split.png && \
	  $(VENV)/bin/cbm render out/sponge.exr --mesh teapot --model split -o out/teapot_split.png && \
	  echo "no display: viewer screenshot in out/viewer_split.png, teapot in out/teapot_split.png"; \
	fi

# the package's tests, a worker per core (pytest-xdist), each test file on one worker so that its
# module fixtures (a fit, an export, a browser) are made once; the research scripts' own
# (scripts/, marked research) run with test-research
test: setup
	$(PY) -m pytest -m "not research" -n auto --dist loadfile

test-research: setup
	$(PY) -m pytest -m research

# ruff: the linter and the formatter, configured in pyproject.toml; import-linter: the import
# contract (the library imports neither the command line nor the viewer), scripts/check_imports.py
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) scripts/check_imports.py

bench: setup
	$(VENV)/bin/cbm bench --fit --render

# a long mutation-fuzzing campaign over every reader (the tests run a short one)
fuzz: setup
	$(PY) scripts/fuzz.py --cases 30000 --seed 0

# the viewer's bundled sample: the real icon capture fitted at half size, stored in half floats
sample: setup
	$(VENV)/bin/cbm fit assets/samples/icon/dirs.lp -o assets/sample.exr --scale 0.5 --precision half

clean:
	rm -rf $(VENV) out build *.egg-info
