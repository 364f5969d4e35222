"""Shared fixtures.  Headless GL contexts, when tests need one, are made only here.

Test modules never import from this module or from each other: what several of them share is a
fixture here (a helper function is handed out by a fixture that returns it).

Markers (the default run runs every test): ``gl``, a test that needs a GL context (given to every
test that uses :func:`gl_ctx`, :func:`cli_ctx` or test_viewer's window, by
:func:`pytest_collection_modifyitems`); ``slow``, a test that takes more than about 3 s;
``research``, a test of a research script (``scripts/``) rather than of the package.
``pytest -m "not gl"`` runs the suite on a machine without the EGL/GL stack; ``-m "not slow"``
is the quick run.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

# Mesa writes its shader cache under ~/.cache unless told otherwise: keep test runs self-contained.
# The folder is made here and removed when the run ends, so runs leave nothing behind in /tmp.
if "MESA_SHADER_CACHE_DIR" not in os.environ:
    os.environ["MESA_SHADER_CACHE_DIR"] = tempfile.mkdtemp(prefix="cbm-mesa-cache-")
    atexit.register(shutil.rmtree, os.environ["MESA_SHADER_CACHE_DIR"], ignore_errors=True)

# The viewer keeps its recent files under $XDG_CONFIG_HOME: a run's own folder, never the user's.
if "CBM_TEST_CONFIG" not in os.environ:
    os.environ["CBM_TEST_CONFIG"] = os.environ["XDG_CONFIG_HOME"] = tempfile.mkdtemp(prefix="cbm-config-")
    atexit.register(shutil.rmtree, os.environ["CBM_TEST_CONFIG"], ignore_errors=True)

REAL_CAPTURE = Path(__file__).resolve().parents[1] / "assets" / "samples" / "icon" / "dirs.lp"

#: fixtures whose tests need a GL context (``app``: test_viewer's window, glfw + EGL); tests that
#: open a window through ``cbm view`` carry ``@pytest.mark.gl`` themselves
GL_FIXTURES = ("gl_ctx", "cli_ctx", "app")


def pytest_configure(config):
    config.addinivalue_line("markers", "gl: needs a headless GL context (EGL; Mesa llvmpipe without a GPU)")
    config.addinivalue_line("markers", "slow: takes more than about 3 s")
    config.addinivalue_line("markers", "research: tests a research script of scripts/, not the package")


def pytest_collection_modifyitems(config, items):
    """Mark ``gl`` every test that uses a GL context through the fixtures (``item.fixturenames``
    is the whole closure, so a fixture built on gl_ctx counts)."""
    for item in items:
        if set(getattr(item, "fixturenames", ())) & set(GL_FIXTURES):
            item.add_marker(pytest.mark.gl)


@pytest.fixture(scope="session")
def load_script():
    """A function that loads ``scripts/NAME.py`` as a module (the scripts are not a package)."""
    import importlib.util

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="session")
def real_capture() -> Path:
    """The bundled real capture's .lp file (72 photos of a painted icon)."""
    if not REAL_CAPTURE.is_file():
        pytest.fail(f"{REAL_CAPTURE} missing: the bundled sample capture is needed")
    return REAL_CAPTURE


def _hemisphere_lights(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) unit light directions spread over the upper hemisphere (elevation 20-80 degrees)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n) + 0.5
    elev = np.deg2rad(20 + 60 * (k / n) + rng.uniform(-2, 2, n))
    azim = k * np.pi * (3 - np.sqrt(5))
    return np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], axis=1)


@pytest.fixture(scope="session")
def hemisphere_lights():
    """The function ``hemisphere_lights(n, seed=0)``: (n, 3) unit directions over the hemisphere."""
    return _hemisphere_lights


def _write_lp(path: Path, names: list[str], dirs: np.ndarray, count: bool = True, sep: str = " ") -> Path:
    """An .lp file naming ``names`` with ``dirs``, with or without its count line; returns ``path``."""
    lines = ([str(len(names))] if count else []) + [
        sep.join([n] + [f"{v:.9f}" for v in d]) for n, d in zip(names, dirs)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="session")
def write_lp():
    """The function ``write_lp(path, names, dirs, count=True, sep=" ")``."""
    return _write_lp


@pytest.fixture
def make_capture(tmp_path):
    """Write images (list of (H, W, 3) uint8/uint16) and an .lp file; returns the .lp path."""
    from cbm.fitting.core.images import write_png

    def make(images, dirs, folder: str = "cap", names=None) -> Path:
        root = tmp_path / folder
        root.mkdir(parents=True, exist_ok=True)
        names = names or [f"img{i:02d}.png" for i in range(len(images))]
        for name, img in zip(names, images):
            write_png(root / name, img)
        return _write_lp(root / "lights.lp", names, dirs)

    return make


@pytest.fixture(scope="session")
def gl_ctx():
    """The test session's one headless GL context: the only place tests make a context.

    A machine without the EGL/GL stack fails here with the CbmError that names the packages to
    install (it is not skipped).
    """
    from cbm.viewer.gl.context import create_context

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
    from cbm.viewer.gl import context

    monkeypatch.setattr(context, "standalone", contextlib.contextmanager(lambda: (yield gl_ctx)))
    return gl_ctx


def _shadowed_word(width: float = 2.0, snap_edge: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Dark red word on a textured green board, a cast shadow (x 0.3) over its right part.

    Returns the 8-bit sRGB image, the true text mask and the shadow edge's column (0.55 of the
    width, rounded down when ``snap_edge``); ``width`` is the sigmoid width of the shadow edge, px.
    """
    from cbm.fitting.core.colour import linear_to_srgb
    from cbm.fitting.text import benchmark

    fonts = benchmark.font_files()
    glyphs = benchmark._glyphs("Shadow", fonts[0] if fonts else None, 40, 12)
    cover = np.clip(np.sum(glyphs, axis=0), 0, 1)
    h, w = cover.shape
    rng = np.random.default_rng(0)
    tex = 1 + 0.1 * benchmark._smooth_noise(rng, (h, w), 3.0)
    bg, fg = np.array([0.10, 0.45, 0.12]), np.array([0.50, 0.04, 0.03])
    albedo = bg * tex[:, :, None] * (1 - cover[:, :, None]) + fg * cover[:, :, None]
    edge = int(0.55 * w) if snap_edge else 0.55 * w
    shade = np.broadcast_to(1 - 0.7 / (1 + np.exp(-(np.arange(w) - edge) / width)), (h, w))
    rad = np.clip(albedo * shade[:, :, None] * 1.5 + rng.normal(0, 0.003, albedo.shape), 0, 1)
    return np.round(linear_to_srgb(rad.astype(np.float32)) * 255).astype(np.uint8), cover >= 0.5, edge


@pytest.fixture(scope="session")
def shadowed_word():
    """The function ``shadowed_word(width=2.0, snap_edge=False)`` -> (image, text mask, edge column)."""
    return _shadowed_word


def _random_model(
    h: int = 29,
    w: int = 41,
    seed: int = 0,
    global_model: str = "gaussian",
    direct_model: str = "bilinear",
    color_space: str = "srgb",
):
    """Random PTM + CBM coefficients in plausible ranges (every shadow-mask regime, half the pixels
    without a specular lobe)."""
    from cbm.fitting.models.model import CBM_CHANNELS, PTM_CHANNELS, Model

    rng = np.random.default_rng(seed)
    u = lambda lo, hi: rng.uniform(lo, hi, (h, w))  # noqa: E731
    n = lambda s=1.0: rng.normal(0.0, s, (h, w))  # noqa: E731
    ptm = [n(0.2), n(0.2), n(0.2), n(0.3), n(0.3), u(0.2, 0.6)] + [u(0.5, 1.5) for _ in range(3)]
    glob = (
        [u(0, 2), u(0, 2), n(0.3), n(0.3), n(0.3), np.log(u(0.02, 0.2))]
        if global_model == "gaussian"
        else [
            n(0.05),
            n(0.05),
            n(0.05) if global_model == "biquadratic" else np.zeros((h, w)),
            n(0.05),
            n(0.05),
            u(0.02, 0.1),
        ]
    )
    cbm = (
        [n(), n(), n(), n(), n(), n(0.5) + 0.3]
        + [n(0.3), n(0.3), u(0.3, 0.8)]
        + [u(0, 0.5) * (rng.random((h, w)) < 0.5), n(0.3), n(0.3), u(0.01, 0.1)]
        + glob
        + [u(0.3, 1.2) for _ in range(9)]
    )
    channels = {k: v.astype(np.float32) for k, v in zip(PTM_CHANNELS + CBM_CHANNELS, ptm + cbm, strict=True)}
    meta = {
        "color_space": color_space,
        "cbm": {"global_model": global_model, "direct_model": direct_model, "shadow_softness": 0.4},
    }
    return Model(channels, meta)


@pytest.fixture(scope="session")
def random_model():
    """The factory ``random_model(h=29, w=41, seed=0, global_model="gaussian", direct_model="bilinear",
    color_space="srgb")`` -> a Model with random PTM + CBM coefficients."""
    return _random_model


@pytest.fixture(scope="session")
def two_lights():
    """Two directional lights, the second dimmer and coloured: what the render tests draw with."""
    from cbm.fitting.core.lights import make_light

    return [make_light((0.5, 0.3, 0.8)), make_light((-0.6, 0.2, 0.7), 0.6, (1.0, 0.8, 0.5))]


def _as_rgb_ptm(model, seed: int = 0):
    """``model`` with its LRGB PTM replaced by an RGB-form one (PTM_FORMAT_RGB): each colour's
    polynomial its chroma times the luminance's, perturbed so that the three are not proportional."""
    from cbm.fitting.models.model import PTM_CHANNELS, Model

    rng = np.random.default_rng(seed)
    channels = {k: v for k, v in model.channels.items() if k not in PTM_CHANNELS}
    for c in "RGB":
        for i in range(6):
            a = model.channels[f"ptm.a{i}"] * model.channels[f"ptm.{c}"]
            channels[f"ptm.{c}.a{i}"] = (a + rng.normal(0, 0.03, a.shape)).astype(np.float32)
    out = Model(channels, dict(model.meta))
    assert out.ptm_form == "rgb"
    return out


@pytest.fixture(scope="session")
def as_rgb_ptm():
    """The factory ``as_rgb_ptm(model, seed=0)``: the model with an RGB-form PTM instead of LRGB."""
    return _as_rgb_ptm


def _as_lobe_cbm(model, seed: int = 0):
    """``model`` with its CBM replaced by a random one of the hsh-lobe variant (display values
    mostly in [0, 1], some below 0 where the clamp acts; lobes of several widths)."""
    from cbm.fitting.models.model import CBM_CHANNELS, CBM_LOBE_CHANNELS, Model

    rng = np.random.default_rng(seed)
    h, w = model.shape
    u = lambda lo, hi: rng.uniform(lo, hi, (h, w))  # noqa: E731
    n = lambda s=1.0: rng.normal(0.0, s, (h, w))  # noqa: E731
    planes = (
        [u(0.5, 1.5)]
        + [n(0.15) for _ in range(15)]
        + [np.ones((h, w)), n(0.3), n(0.3), u(0.005, 0.16)]
        + [u(0.4, 1.1) for _ in range(3)]
        + [u(-0.05, 0.2) for _ in range(3)]
        + [u(-0.1, 0.6) for _ in range(3)]
    )
    channels = {k: v for k, v in model.channels.items() if k not in CBM_CHANNELS}
    channels.update({k: p.astype(np.float32) for k, p in zip(CBM_LOBE_CHANNELS, planes, strict=True)})
    meta = {**model.meta, "cbm": {"variant": "hsh-lobe", "light_basis": "stereographic", "space": "display"}}
    out = Model(channels, meta)
    assert out.cbm_variant == "hsh-lobe"
    return out


@pytest.fixture(scope="session")
def as_lobe_cbm():
    """The factory ``as_lobe_cbm(model, seed=0)``: the model with a random hsh-lobe CBM instead."""
    return _as_lobe_cbm


TOY_SHADER = """// The toy model of the registry's tests: its albedo times the light's cosine at a flat normal.
#include "surface.glsl"
#include "toy_textures.glsl"

void toy_light(vec3 albedo, int i, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;
    sum += rgb * albedo * l.z;
}

vec3 shade_toy() {
#if defined(COMPONENT_NORMALS)
    return vec3(0.5, 0.5, 1.0);
#else
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(toy_light, texel(toy_rgb).rgb, sum, tbn);
    return sum;
#endif
}
"""


@pytest.fixture
def toy_model(monkeypatch, tmp_path_factory):
    """A model declared in the test alone, as a new basis would be in its own module: a Lambertian
    albedo at a flat normal (channels ``toy.R``, ``toy.G``, ``toy.B``), fitted by least squares to
    linear radiance, with its numpy render and its GLSL include (written to a folder of the test's).
    Registered for the test only; returns its ModelKind."""
    from cbm.fitting.models import registry
    from cbm.fitting.models.registry import Fitted, ModelKind, Shader

    channels = ("toy.R", "toy.G", "toy.B")

    def fit(capture, options, space, band=None) -> Fitted:
        lz = np.asarray(capture.directions, np.float32)[:, 2]
        bands = [np.tensordot(lz, t.full, axes=(0, 0)) / float(lz @ lz) for t in capture.tiles()]
        albedo = np.concatenate(bands, axis=0).astype(np.float32)  # (H, W, 3)
        return Fitted({c: np.ascontiguousarray(albedo[..., k]) for k, c in enumerate(channels)}, 0.0, {"space": space})

    def light(model, component=None):
        albedo = model.stack(channels)
        return lambda l: albedo * np.float32(max(l.direction[2], 0.0) if l.above else 0.0) * l.rgb

    def normals(model):
        return np.broadcast_to(np.array([0.0, 0.0, 1.0], np.float32), (*model.shape, 3)).copy()

    shader = tmp_path_factory.mktemp("toy") / "toy.glsl"
    shader.write_text(TOY_SHADER)
    kind = ModelKind(
        "toy",
        fit,
        channels=lambda options: 3,
        in_parts=True,
        default_space="linear",
        holds=lambda model: all(c in model.channels for c in channels),
        textures=(("toy_rgb", (*channels, None)),),
        light=light,
        normals=normals,
        shader=Shader("toy.glsl", source=shader),
        label="Toy",
    )
    registry.kinds()  # the built-in ones first
    monkeypatch.setitem(registry._KINDS, "toy", kind)
    return kind


# --------------------------------------------------------------------------------------------------
# the web page's tests (tests/test_web.py, tests/test_web_big.py): a server and a browser

#: the browser the web page's tests drive (Debian's chromium package, which `make` installs)
CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def serve():
    """A function serving a folder on 127.0.0.1 (a free port); its URL returned."""
    import threading

    from cbm.web.serve import server, url_of

    servers = []

    def start(folder: Path) -> str:
        httpd = server(folder)
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        servers.append(httpd)
        return url_of(httpd)

    yield start
    for httpd in servers:
        httpd.shutdown()
        httpd.server_close()


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium, headless, WebGL2 through SwiftShader (the web page's tests)."""
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} missing: `make test` installs Debian's chromium package (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=str(CHROMIUM), args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
        )
        yield b
        b.close()


@pytest.fixture
def page(browser):
    """A 1280x800 page whose console errors fail the test (a test expecting some clears them)."""
    context = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    pg = context.new_page()
    pg.errors = []
    pg.on("console", lambda m: pg.errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    yield pg
    errors = pg.errors
    context.close()
    assert errors == [], f"console errors: {errors}"
