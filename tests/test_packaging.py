"""What an installed cbm is: one top-level package whose folders are the repository's, its own
shaders and assets found through it, and library commands that load no GL."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import tomllib

from cbm.fitting.core.images import write_png

ROOT = Path(__file__).resolve().parents[1]
GL_MODULES = ("moderngl", "glfw", "imgui_bundle", "OpenGL")


def _gl_modules_after(argv: list[str]) -> tuple[int, list[str]]:
    """Run ``cbm ARGV`` in a fresh interpreter; its exit code and the GL modules it imported."""
    code = (
        "import contextlib, io, json, sys\nfrom cbm.cli import main\n"
        "try:\n    with contextlib.redirect_stdout(io.StringIO()):\n        rc = main(sys.argv[1:])\n"
        "except SystemExit as exc:\n    rc = exc.code\n"
        f"gl = sorted(m for m in sys.modules if m.split('.')[0] in {GL_MODULES!r})\n"
        "print(json.dumps([rc, gl]))"
    )
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rc, gl = json.loads(done.stdout.strip().splitlines()[-1])
    return rc, gl


@pytest.mark.slow
def test_fit_and_binarize_load_no_gl(tmp_path, make_capture, hemisphere_lights):
    rng = np.random.default_rng(0)
    lp = make_capture([rng.integers(20, 230, (12, 12, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))
    model = tmp_path / "m.exr"
    assert _gl_modules_after(["fit", str(lp), "-o", str(model), "--models", "ptm"]) == (0, [])
    assert model.is_file()
    word = tmp_path / "word.png"
    img = np.full((40, 90, 3), 220, np.uint8)
    img[12:28, 10:80:9] = (30, 30, 120)
    write_png(word, img)
    mask = tmp_path / "mask.png"
    assert _gl_modules_after(["binarize", str(word), "-o", str(mask)]) == (0, [])
    assert mask.is_file()
    assert _gl_modules_after(["info", str(model)]) == (0, [])
    # the drawing commands load GL when they run, not to build their --help
    assert _gl_modules_after(["render", "--help"]) == (0, [])
    assert _gl_modules_after(["view", "--help"]) == (0, [])


def test_every_package_folder_is_installed_under_cbm():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed, dirs = set(conf["packages"]), conf["package-dir"]
    found = set()
    for init in ROOT.glob("**/__init__.py"):
        rel = init.parent.relative_to(ROOT)
        if rel.parts[0] in ("tests", "scripts", ".venv", "build") or any(p.startswith(".") for p in rel.parts):
            continue
        top = {d: p for p, d in dirs.items()}.get(rel.parts[0])
        name = ".".join([top or rel.parts[0], *rel.parts[1:]])
        found.add(name)
    assert listed == found
    assert all(p == "cbm" or p.startswith("cbm.") for p in listed)  # one top-level name: nothing to clash


def test_shaders_and_assets_are_this_projects():
    assert Path(str(resources.files("cbm.shaders"))).resolve() == ROOT / "shaders"
    assert Path(str(resources.files("cbm.assets"))).resolve() == ROOT / "assets"
    from cbm.assets import asset

    assert asset("samples/icon/dirs.lp").is_file()


def test_the_import_contract_holds_and_fails_on_a_library_import_of_the_front_ends(load_script, tmp_path):
    """`make lint`'s contract: the package as installed keeps it; one module of the library that
    imports the command line (even inside a function) breaks it, and the report names that import."""
    check_imports = load_script("check_imports")
    tree = check_imports.lay_out(tmp_path / "tree")
    assert (tree / "cbm" / "fitting" / "capture" / "capture.py").is_file()  # laid out as installed
    kept = check_imports.check(tree)
    assert kept.returncode == 0, kept.stdout + kept.stderr
    (tree / "cbm" / "fitting" / "breach.py").write_text("def fit():\n    from cbm.cli import main\n")
    broken = check_imports.check(tree)
    assert broken.returncode != 0 and "cbm.fitting.breach -> cbm.cli" in broken.stdout


def test_no_two_modules_of_the_package_import_each_other(load_script, tmp_path):
    check_imports = load_script("check_imports")
    tree = check_imports.lay_out(tmp_path / "tree")
    assert check_imports.cycles(tree) == []
    (tree / "cbm" / "fitting" / "capture" / "loop.py").write_text(
        "def f():\n    from cbm.fitting.capture import capture\n"
    )
    (tree / "cbm" / "fitting" / "capture" / "capture.py").write_text("from cbm.fitting.capture import loop\n")
    assert ("cbm.fitting.capture.capture", "cbm.fitting.capture.loop") in check_imports.cycles(tree)
