"""The import rules of ``make lint``: import-linter's ``lint-imports`` on the package as it is
installed (its contracts in pyproject.toml, ``[tool.importlinter]``), and no import cycle.

import-linter finds a package's modules on disk, below its folder; the repository maps its
folders into ``cbm`` (``[tool.setuptools.package-dir]``: ``fitting/`` is ``cbm.fitting``), which
an editable install resolves at import time only. So the package is laid out as installed in a
folder of its own (``build/imports/cbm/...``), and checked there.

    python scripts/check_imports.py            # exit status 0: every contract kept, no cycle
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, from PyPI (the test extra installs it there)
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def lay_out(tree: Path, root: Path = ROOT) -> Path:
    """The ``cbm`` package's Python files under ``tree`` as installed (package-dir applied).
    Returns ``tree``."""
    config = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = config.get("package-dir", {})
    shutil.rmtree(tree, ignore_errors=True)
    for package in config["packages"]:
        target = tree.joinpath(*package.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for py in source_folder(package, folders, root).glob("*.py"):
            shutil.copy2(py, target / py.name)
    return tree


def source_folder(package: str, folders: dict[str, str], root: Path) -> Path:
    """The repository folder of ``package``: under the folder its longest mapped prefix names
    (``cbm.fitting.capture`` -> ``fitting/capture``), else its own path (``cbm.cli`` -> ``cbm/cli``)."""
    for prefix in sorted(folders, key=len, reverse=True):
        if package == prefix or package.startswith(prefix + "."):
            rest = package[len(prefix) :].lstrip(".")
            return root / folders[prefix] / Path(*rest.split(".")) if rest else root / folders[prefix]
    return root.joinpath(*package.split("."))


def check(tree: Path, root: Path = ROOT) -> subprocess.CompletedProcess:
    """``lint-imports`` of the package laid out under ``tree``, with ``root``'s contracts."""
    lint = Path(sys.executable).with_name("lint-imports")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [str(lint), "--no-cache", str(root / "pyproject.toml")]
    return subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)


def cycles(tree: Path) -> list[tuple[str, str]]:
    """The pairs of modules of the package laid out under ``tree`` that import each other, directly
    or through others (grimp's graph, the one import-linter builds: imports inside functions count,
    those under ``if TYPE_CHECKING:`` do not: annotations alone never run an import),
    found in a fresh interpreter that imports ``cbm`` from ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, __file__, "--cycles"], cwd=tree, env=env, capture_output=True, text=True, check=True
    )
    return [tuple(pair) for pair in json.loads(done.stdout)]


def _cycles_here() -> list[tuple[str, str]]:
    import grimp

    graph = grimp.build_graph("cbm", cache_dir=None, exclude_type_checking_imports=True)
    found = set()
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            if graph.chain_exists(imported, module):
                found.add(tuple(sorted((module, imported))))
    return sorted(found)


def main() -> int:
    tree = lay_out(ROOT / "build" / "imports")
    done = check(tree)
    report = done.stdout + done.stderr
    print(report[report.find("Contracts\n") :] if "Contracts\n" in report else report, end="")
    loops = cycles(tree)
    for a, b in loops:
        print(f"import cycle: {a} and {b} import each other")
    print(f"import cycles: {len(loops)}")
    return done.returncode or (1 if loops else 0)


if __name__ == "__main__":
    if sys.argv[1:] == ["--cycles"]:  # in the interpreter cycles() starts
        print(json.dumps(_cycles_here()))
        sys.exit(0)
    sys.exit(main())
