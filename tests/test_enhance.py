"""Enhancement views (specular enhancement, diffuse gain, unsharp masking): the shaders against
their numpy twins in cbm.fitting.models.enhance, the diffuse-gain algebra, and ``cbm render --enhance``."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.core import colour
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import read_image
from cbm.fitting.formats.exr.modelfile import read_model, write_model
from cbm.fitting.models import basis
from cbm.fitting.models.enhance import (
    Enhance,
    EnhanceParams,
    blur_weights,
    diffuse_gain_coeffs,
    render_enhanced,
    specular_enhance_value,
    unsharp_value,
)
from cbm.fitting.models.model import CBM_CHANNELS, Model
from cbm.fitting.models.reference import exposure_to_uint8, ptm_normals, render_cbm, render_ptm
from cbm.fitting.models.views import Mode
from cbm.viewer.camera import PlaneCamera
from cbm.viewer.frame_spec import Output, Variant, View
from cbm.viewer.headless import DEFAULT_LIGHT
from cbm.viewer.meshes import plane
from cbm.viewer.renderer import Renderer

#: float32 sums over lights; the PTM's normals come from float64 numpy against float32 GLSL, and
#: the specular lobe's exponent multiplies that difference (75 * 1e-6 on llvmpipe; margin for GPUs)
ENHANCE_RTOL = 1e-5
ENHANCE_ATOL = 1e-4
#: the two blur passes sum up to 33 float32 taps each, in another order than scipy
UNSHARP_ATOL = 1e-5
#: float32 rounding of the gained coefficients (gain up to 10 times values of order 1)
GAIN_ATOL = 1e-5
#: 8-bit output against the encoded twin: one level where a value rounds at .5
UINT8_TOL = 1
PARAMS = EnhanceParams(kd=0.5, ks=0.9, exponent=30.0, gain=4.0, amount=1.5, sigma=1.5)


@pytest.fixture(scope="module")
def renderer(gl_ctx):
    with Renderer(gl_ctx) as r:
        yield r


def gpu(
    renderer: Renderer,
    model: Model,
    lights,
    mode: str,
    enhance: Enhance,
    output=Output.FLOAT,
    params: EnhanceParams = PARAMS,
) -> np.ndarray:
    """Plane render at texel = pixel."""
    h, w = model.shape
    mesh = plane(w, h)
    renderer.set_model(model)
    renderer.set_mesh(mesh)
    view = View(mode=Mode(mode), enhance=enhance, enhance_params=params)
    return renderer.render(lights, view, PlaneCamera(*mesh.extent()), (w, h), output)


def _close(actual, expected, atol=ENHANCE_ATOL):
    np.testing.assert_allclose(actual, expected, rtol=ENHANCE_RTOL, atol=atol)


# --------------------------------------------------------------------------------------------------
# shaders against twins


@pytest.mark.parametrize("mode, direct_model", [("ptm", "bilinear"), ("cbm", "bilinear"), ("cbm", "lambert")])
def test_specular_enhancement_matches_twin(renderer, mode, direct_model, random_model, two_lights):
    model = random_model(seed=21, direct_model=direct_model)
    want = render_enhanced(model, mode, two_lights, Enhance.SPECULAR, PARAMS)
    assert (want > 0.5).any()  # some highlights: the lobe is exercised, not only the diffuse part
    _close(gpu(renderer, model, two_lights, mode, Enhance.SPECULAR), want)


def test_hsh_lobe_cbm_specular_enhancement_matches_twin(renderer, random_model, as_lobe_cbm, two_lights):
    model = as_lobe_cbm(random_model(seed=6), seed=3)
    want = render_enhanced(model, "cbm", two_lights, Enhance.SPECULAR, PARAMS)
    assert (want > 0.5).any()
    _close(gpu(renderer, model, two_lights, "cbm", Enhance.SPECULAR), want)


def test_rgb_ptm_specular_enhancement_matches_twin(renderer, random_model, two_lights, as_rgb_ptm):
    model = as_rgb_ptm(random_model(seed=24))
    want = render_enhanced(model, "ptm", two_lights, Enhance.SPECULAR, PARAMS)
    _close(gpu(renderer, model, two_lights, "ptm", Enhance.SPECULAR), want)


@pytest.mark.parametrize("form", ["lrgb", "rgb"])
def test_diffuse_gain_matches_twin(renderer, random_model, two_lights, as_rgb_ptm, form):
    model = random_model(seed=22)
    model = as_rgb_ptm(model) if form == "rgb" else model
    _close(
        gpu(renderer, model, two_lights, "ptm", Enhance.DIFFUSE_GAIN),
        render_enhanced(model, "ptm", two_lights, Enhance.DIFFUSE_GAIN, PARAMS),
    )


@pytest.mark.parametrize("mode", ["ptm", "cbm"])
def test_unsharp_matches_twin(renderer, mode, random_model, two_lights):
    model = random_model(seed=23)
    plain = (render_ptm if mode == "ptm" else render_cbm)(model, two_lights)
    want = unsharp_value(plain, PARAMS.amount, PARAMS.sigma)
    np.testing.assert_allclose(
        gpu(renderer, model, two_lights, mode, Enhance.UNSHARP), want, rtol=ENHANCE_RTOL, atol=UNSHARP_ATOL
    )
    # 8-bit: sharpened display values, clipped to [0, 1]
    display = colour.encode(plain, model.color_space)  # unrounded display values, as the GPU keeps them
    want8 = np.round(np.clip(unsharp_value(display, PARAMS.amount, PARAMS.sigma), 0, 1) * 255)
    got8 = gpu(renderer, model, two_lights, mode, Enhance.UNSHARP, Output.UINT8)
    assert np.abs(got8.astype(int) - want8).max() <= UINT8_TOL


def test_unsharp_amount_zero_is_the_identity(renderer, random_model, two_lights):
    model = random_model(seed=24)
    got = gpu(renderer, model, two_lights, "cbm", Enhance.UNSHARP, params=EnhanceParams(amount=0.0))
    _close(got, render_cbm(model, two_lights), atol=UNSHARP_ATOL)
    img = np.random.default_rng(0).random((9, 11, 3), dtype=np.float32)
    np.testing.assert_array_equal(unsharp_value(img, 0.0, 2.0), img)


def test_unsharp_programs_compile_and_kernel_is_normalised(renderer):
    for stage in ("UNSHARP_BLUR_X", "UNSHARP_COMBINE"):
        assert "u_weights" in renderer.unsharp_program(stage).declared
    for sigma in (0.3, 2.0, 16 / 3):
        w = blur_weights(sigma)
        assert len(w) % 2 == 1 and abs(w.sum() - 1) < 1e-6 and np.allclose(w, w[::-1])


# --------------------------------------------------------------------------------------------------
# the formulas


def test_specular_enhance_value_is_blinn_phong():
    n = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]], np.float32)
    l = np.array([0.6, 0.0, 0.8], np.float32)  # h = normalize(0.6, 0, 1.8)
    albedo = np.ones((2, 3), np.float32)
    out = specular_enhance_value(n, l, albedo, 0.4, 0.7, 75.0)
    h = np.array([0.6, 0.0, 1.8]) / np.linalg.norm([0.6, 0.0, 1.8])
    np.testing.assert_allclose(out[:, 0], 0.4 * (n @ l) + 0.7 * (n @ h) ** 75, rtol=1e-5)


def _random_ptms(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = rng.normal(0.0, 0.3, (n, 6)).astype(np.float32)
    c[:, 0] = -np.abs(c[:, 0]) - 0.2  # a0, a1 < 0 and |a2| small: most have a maximum inside the disk
    c[:, 1] = -np.abs(c[:, 1]) - 0.2
    c[:, 2] *= 0.3
    return c


@pytest.mark.parametrize("gain", [2.0, 5.0, 10.0])
def test_diffuse_gain_keeps_value_gradient_and_maximum(gain):
    c = _random_ptms(500, seed=int(gain))
    n = ptm_normals(c)
    lu0, lv0 = n[:, 0], n[:, 1]
    g = diffuse_gain_coeffs(c, lu0, lv0, gain)
    np.testing.assert_allclose(
        basis.biquadratic_value(g, lu0, lv0), basis.biquadratic_value(c, lu0, lv0), atol=GAIN_ATOL
    )
    # gradient at (lu0, lv0): (2 a0 lu + a2 lv + a3, 2 a1 lv + a2 lu + a4)

    def grad(a: np.ndarray) -> np.ndarray:
        return np.stack([2 * a[:, 0] * lu0 + a[:, 2] * lv0 + a[:, 3], 2 * a[:, 1] * lv0 + a[:, 2] * lu0 + a[:, 4]], -1)

    np.testing.assert_allclose(grad(g), grad(c), atol=GAIN_ATOL * gain)
    np.testing.assert_allclose(g[:, :3], gain * c[:, :3], rtol=1e-6)
    # where the PTM has its maximum inside the disk, the gained PTM has it at the same place
    inside = np.hypot(lu0, lv0) < 0.95
    assert inside.mean() > 0.5
    np.testing.assert_allclose(ptm_normals(g)[inside], n[inside], atol=1e-3)


def test_diffuse_gain_one_is_the_identity():
    c = _random_ptms(200, seed=3)
    n = ptm_normals(c)
    np.testing.assert_allclose(diffuse_gain_coeffs(c, n[:, 0], n[:, 1], 1.0), c, atol=1e-7)


def test_enhance_params_are_checked():
    with pytest.raises(CbmError, match="--gain"):
        EnhanceParams(gain=0.5)
    with pytest.raises(CbmError, match="--sigma"):
        EnhanceParams(sigma=0.0)
    with pytest.raises(CbmError, match="no CBM form"):
        Variant(Mode.CBM, enhance=Enhance.DIFFUSE_GAIN)
    with pytest.raises(CbmError, match="one model"):
        View(mode=Mode.SPLIT, enhance=Enhance.SPECULAR)


# --------------------------------------------------------------------------------------------------
# command line


def test_cli_render_enhance_writes_files(cli_ctx, tmp_path, random_model):
    from cbm.cli import main

    model = random_model(h=16, w=20, seed=25)
    write_model(tmp_path / "m.exr", model)
    for enhance, extra in [
        ("specular", ["--exponent", "30"]),
        ("diffuse-gain", ["--gain", "4"]),
        ("unsharp", ["--model", "ptm", "--amount", "2", "--sigma", "1"]),
    ]:
        out = tmp_path / f"{enhance}.png"
        assert main(["render", str(tmp_path / "m.exr"), "-o", str(out), "--enhance", enhance, *extra]) == 0
        assert read_image(out).shape == (16, 20, 3)
    stored = read_model(tmp_path / "m.exr")  # the coefficients as the file holds them (the gain amplifies rounding)
    want = exposure_to_uint8(
        render_enhanced(stored, "ptm", [DEFAULT_LIGHT], Enhance.DIFFUSE_GAIN, EnhanceParams(gain=4.0)), 1.0, "srgb"
    )
    assert np.abs(read_image(tmp_path / "diffuse-gain.png").astype(int) - want).max() <= UINT8_TOL


@pytest.mark.parametrize(
    "args, message",
    [
        (["--enhance", "diffuse-gain"], "no CBM form"),
        (["--enhance", "specular", "--model", "split"], "one model"),
        (["--enhance", "specular", "--component", "shadow"], "drop --component"),
        (["--enhance", "diffuse-gain", "--gain", "20"], "--gain"),
    ],
)
def test_cli_render_enhance_bad_combinations(cli_ctx, tmp_path, capsys, args, message, random_model):
    from cbm.cli import main

    full = random_model(h=8, w=8, seed=26)
    cbm_only = Model({k: full.channels[k] for k in CBM_CHANNELS}, full.meta)
    write_model(tmp_path / "m.exr", cbm_only)
    assert main(["render", str(tmp_path / "m.exr"), "-o", str(tmp_path / "o.png"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not list(tmp_path.glob("*.png"))


def test_unsharp_into_a_window_rectangle(renderer, gl_ctx, random_model, two_lights):
    """The viewer's path: the passes write into a rectangle of the caller's framebuffer at an origin."""
    model = random_model(h=20, w=24, seed=27)
    want = gpu(renderer, model, two_lights, "cbm", Enhance.UNSHARP, Output.UINT8)
    mesh = plane(24, 20)
    colour_rb, depth_rb = gl_ctx.renderbuffer((40, 30), 4), gl_ctx.depth_renderbuffer((40, 30))
    screen = gl_ctx.framebuffer([colour_rb], depth_rb)
    try:
        view = View(mode=Mode.CBM, enhance=Enhance.UNSHARP, enhance_params=PARAMS)
        renderer.draw(
            two_lights, view, PlaneCamera(*mesh.extent()), (24, 20), Output.UINT8, target=screen, origin=(9, 6)
        )
        got = np.frombuffer(screen.read(components=3, viewport=(9, 6, 24, 20)), np.uint8).reshape(20, 24, 3)[::-1]
        np.testing.assert_array_equal(got, want)
    finally:
        gpu(renderer, model, two_lights, "cbm", Enhance.UNSHARP)  # bind the renderer's own target before releasing ours
        for obj in (screen, colour_rb, depth_rb):
            obj.release()
