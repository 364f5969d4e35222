"""Shared fixtures.  Headless GL contexts, when tests need one, are made only here."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

# Mesa writes its shader cache under ~/.cache unless told otherwise: keep test runs self-contained.
os.environ.setdefault("MESA_SHADER_CACHE_DIR", tempfile.mkdtemp(prefix="cbm-mesa-cache-"))

REAL_CAPTURE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "neuralrti-example" / "dirs.lp"


def hemisphere_lights(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) unit light directions spread over the upper hemisphere (elevation 20-80 degrees)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n) + 0.5
    elev = np.deg2rad(20 + 60 * (k / n) + rng.uniform(-2, 2, n))
    azim = k * np.pi * (3 - np.sqrt(5))
    return np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], axis=1)


def write_lp(path: Path, names: list[str], dirs: np.ndarray, count: bool = True, sep: str = " ") -> Path:
    lines = ([str(len(names))] if count else []) + [
        sep.join([n] + [f"{v:.9f}" for v in d]) for n, d in zip(names, dirs)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def make_capture(tmp_path):
    """Write images (list of (H, W, 3) uint8/uint16) and an .lp file; returns the .lp path."""
    from fitting.fileio import write_png

    def make(images, dirs, folder: str = "cap", names=None) -> Path:
        root = tmp_path / folder
        root.mkdir(parents=True, exist_ok=True)
        names = names or [f"img{i:02d}.png" for i in range(len(images))]
        for name, img in zip(names, images):
            write_png(root / name, img)
        return write_lp(root / "lights.lp", names, dirs)

    return make


@pytest.fixture(scope="session")
def gl_ctx():
    """The test session's one headless GL context: the only place tests make a context.

    A machine without the EGL/GL stack fails here with the CbmError that names the packages to
    install (it is not skipped).
    """
    from viewer.gl.context import create_context

    ctx = create_context()
    yield ctx
    ctx.release()


@pytest.fixture(autouse=True)
def _gl_error_check(request):
    """ctx.error must be GL_NO_ERROR before and after every test that uses the GL context."""
    if "gl_ctx" not in request.fixturenames:
        yield
        return
    ctx = request.getfixturevalue("gl_ctx")
    before = ctx.error  # reading the error clears it: read once
    assert before == "GL_NO_ERROR", f"GL error left before {request.node.name}: {before}"
    yield
    after = ctx.error
    assert after == "GL_NO_ERROR", f"{request.node.name} left GL error {after}"


@pytest.fixture
def cli_ctx(gl_ctx, monkeypatch):
    """Front ends get the session's context instead of making (and releasing) their own."""
    from viewer.gl import context

    monkeypatch.setattr(context, "standalone", contextlib.contextmanager(lambda: (yield gl_ctx)))
    return gl_ctx
