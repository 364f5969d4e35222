"""The GPU render core against the numpy reference renderer, meshes, cameras, golden images, CLI."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import read_image, write_png
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import write_model
from cbm.fitting.models.model import PTM_CHANNELS, Model
from cbm.fitting.models.reference import exposure_to_uint8, ptm_value, render_cbm, render_ptm
from cbm.fitting.models.settings import DIRECT_MODELS, GLOBAL_MODELS
from cbm.fitting.models.views import Component, Mode, values
from cbm.fitting.simulation.synthetic import synthetic_model
from cbm.viewer.camera import OrbitCamera, PlaneCamera, parse_camera
from cbm.viewer.frame_spec import Output, Variant, View, diff_value
from cbm.viewer.headless import frame_path, render_image
from cbm.viewer.lights import BLOCK_DTYPE, PointLight, orbit_lights, pack_lights
from cbm.viewer.meshes import get_mesh, load_mesh, plane, sphere, tangent_frames, teapot
from cbm.viewer.renderer import Renderer

#: 8-bit outputs may differ by one level where a value rounds at .5 (pow/exp last-bit differences)
UINT8_TOL = 1
#: sums over lights and terms of float32 values: relative and absolute tolerances of float renders
RENDER_RTOL = 1e-5
RENDER_ATOL = 1e-5
#: golden images: per-channel 8-bit difference counted as "off", the fraction of pixels allowed off,
#: and the mean absolute difference allowed (rasterisation and filtering differ a little by driver)
GOLDEN_PIXEL_TOL = 16
GOLDEN_MAX_OFF = 0.005
GOLDEN_MEAN_TOL = 0.5
GOLDEN = Path(__file__).parent / "golden"
#: a light of the bundled capture (image01 of assets/samples/icon/dirs.lp)
CAPTURED_LIGHT = make_light((0.205158607891401, -0.237020612397229, 0.949595268999854))


@pytest.fixture(scope="module", params=["gl330", "webgl2"])
def renderer(gl_ctx, request):
    """The render core, its programs built from the same sources as the desktop's GLSL 3.30 and as
    WebGL2's GLSL ES 3.00: every render of this module is held to the numpy twins in both."""
    with Renderer(gl_ctx, target=request.param) as r:
        yield r


def gpu(
    renderer: Renderer,
    model: Model,
    lights,
    mode="cbm",
    component=None,
    output=Output.FLOAT,
    exposure: float = 1.0,
    **view,
) -> np.ndarray:
    """Plane render at texel = pixel."""
    h, w = model.shape
    mesh = plane(w, h)
    renderer.set_model(model)
    renderer.set_mesh(mesh)
    v = View(mode=Mode(mode), component=None if component is None else Component(component), exposure=exposure, **view)
    return renderer.render(lights, v, PlaneCamera(*mesh.extent()), (w, h), output)


def _close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=RENDER_RTOL, atol=RENDER_ATOL)


# --------------------------------------------------------------------------------------------------
# plane renders against the numpy twins


@pytest.mark.parametrize("which", ["ptm", "cbm"])
def test_plane_at_captured_light_matches_relight_in_8_bit(renderer, which, random_model):
    model = synthetic_model(57, 83) if which == "ptm" else random_model()
    twin = render_ptm if which == "ptm" else render_cbm
    expected = exposure_to_uint8(twin(model, [CAPTURED_LIGHT]), 1.0, model.color_space)
    actual = gpu(renderer, model, [CAPTURED_LIGHT], which, output=Output.UINT8)
    assert actual.dtype == np.uint8 and actual.shape == expected.shape
    diff = np.abs(actual.astype(int) - expected.astype(int))
    assert diff.max() <= UINT8_TOL, f"{(diff > UINT8_TOL).sum()} pixels differ by more than {UINT8_TOL}"


@pytest.mark.parametrize("which", ["ptm", "hsh", "rbf", "cbm", "hsh-lobe cbm"])
def test_every_models_normals_view_is_the_normal_map_its_twin_writes(renderer, which):
    """The Normals view of any model is RGB = (n + 1) / 2 as a normal map file stores it: the same
    8-bit picture as cbm relight --component normals, neither exposed nor sRGB-encoded."""
    from cbm.fitting.models.reference import render

    model = synthetic_model(24, 32, extra=("hsh", "rbf", "lobe") if which.startswith("hsh-lobe") else ("hsh", "rbf"))
    name = which.split()[-1]
    want = exposure_to_uint8(render(model, name, [CAPTURED_LIGHT], component="normals"), 1.0, "linear")
    got = gpu(renderer, model, [CAPTURED_LIGHT], name, "normals", Output.UINT8, exposure=2.5)
    assert np.abs(got.astype(int) - want).max() <= UINT8_TOL


@pytest.mark.parametrize("which", ["ptm", "hsh", "rbf", "cbm", "hsh-lobe cbm"])
def test_a_light_below_the_lowest_fitted_one_is_raised_to_it_and_dimmed_on_the_gpu_as_in_its_twin(renderer, which):
    """No model is evaluated below the lowest light it was fitted to: a light there renders as the
    light at that elevation and its own azimuth, dimmed by the ratio of their heights, on the GPU
    (directional lights, the RBF's per-light table, and a far point light per fragment) as in numpy."""
    from cbm.fitting.core.lights import direction_of
    from cbm.fitting.models.reference import render

    model = synthetic_model(24, 32, extra=("hsh", "rbf", "lobe") if which.startswith("hsh-lobe") else ("hsh", "rbf"))
    name = which.split()[-1]
    model.meta["lights"] = [list(direction_of(a, e)) for a, e in ((30, 45), (150, 60), (270, 80))]
    assert model.lowest_light_z == pytest.approx(np.sin(np.radians(45)))
    low, high = make_light(direction_of(200, 15)), make_light(direction_of(30, 60), 0.7)
    want = render(model, name, [low, high])
    dimmed = np.sin(np.radians(15)) / np.sin(np.radians(45))
    raised = render(model, name, [make_light(direction_of(200, 45), dimmed)]) + render(model, name, [high])
    _close(want, raised)
    assert not np.allclose(render(model, name, [low]), 0.0)
    _close(gpu(renderer, model, [low, high], name), want)
    far = gpu(renderer, model, [PointLight(tuple(direction_of(200, 15) * 1e5))], name)
    np.testing.assert_allclose(far, render(model, name, [low]), atol=2e-4)
    assert np.allclose(render(model, name, [make_light(direction_of(200, 0))]), 0.0)  # black at the horizon


def test_a_flat_surfaces_normals_read_128_128_255(renderer):
    """A flat, matte surface (its PTM's maximum straight overhead): the Normals view shows the
    (128, 128, 255) of a normal map, on the GPU and in numpy."""
    from cbm.fitting.models.reference import render_ptm

    h, w = 6, 8
    planes = [-0.1, -0.1, 0.0, 0.0, 0.0, 0.6] + [0.8, 0.7, 0.6]
    model = Model({n: np.full((h, w), v, np.float32) for n, v in zip(PTM_CHANNELS, planes)}, {"color_space": "srgb"})
    got = gpu(renderer, model, [CAPTURED_LIGHT], "ptm", "normals", Output.UINT8)
    want = exposure_to_uint8(render_ptm(model, [], "normals"), 1.0, "linear")
    for img in (got, want):
        assert np.abs(img.astype(int) - (128, 128, 255)).max() <= 1


@pytest.mark.parametrize("global_model", GLOBAL_MODELS)
@pytest.mark.parametrize("direct_model", DIRECT_MODELS)
def test_cbm_forms_match_twin(renderer, global_model, direct_model, random_model, two_lights):
    model = random_model(seed=3, global_model=global_model, direct_model=direct_model)
    _close(gpu(renderer, model, two_lights), render_cbm(model, two_lights))


@pytest.mark.parametrize("component", values(Component))
def test_cbm_components_match_twin(renderer, component, random_model, two_lights):
    model = random_model(seed=4, direct_model="lambert")
    _close(gpu(renderer, model, two_lights, component=component), render_cbm(model, two_lights, component))


@pytest.mark.parametrize("color_space", ["srgb", "linear"])
@pytest.mark.parametrize("component", [None, *values(Component)])
def test_hsh_lobe_cbm_and_its_components_match_twin(
    renderer, random_model, as_lobe_cbm, two_lights, component, color_space
):
    model = as_lobe_cbm(random_model(seed=11, color_space=color_space), seed=2)
    want = render_cbm(model, two_lights, component)
    if component is None:
        assert (want == 0).any() and want.max() > 0.1  # the clamp at 0 acts somewhere
    _close(gpu(renderer, model, two_lights, component=component), want)


def test_ptm_and_its_normals_match_twin(renderer, random_model, two_lights):
    model = random_model(seed=5)
    _close(gpu(renderer, model, two_lights, "ptm"), render_ptm(model, two_lights))
    np.testing.assert_allclose(
        gpu(renderer, model, two_lights, "ptm", "normals"), render_ptm(model, two_lights, "normals"), atol=1e-4
    )


def test_rgb_ptm_and_its_normals_match_twin(renderer, random_model, two_lights, as_rgb_ptm):
    model = as_rgb_ptm(random_model(seed=9))
    want = render_ptm(model, two_lights)
    assert not np.allclose(want[..., 0] * want[..., 1].mean(), want[..., 1] * want[..., 0].mean(), atol=1e-3)
    _close(gpu(renderer, model, two_lights, "ptm"), want)
    np.testing.assert_allclose(
        gpu(renderer, model, two_lights, "ptm", "normals"), render_ptm(model, two_lights, "normals"), atol=1e-4
    )
    split = gpu(renderer, model, two_lights, "split", divider_px=0.0)  # the RGB form beside CBM
    w = model.shape[1]
    _close(split[:, : w // 2 - 1], want[:, : w // 2 - 1])


@pytest.mark.parametrize("terms", [4, 9, 16])
def test_hsh_matches_twin(renderer, random_model, two_lights, terms):
    from cbm.fitting.models.model import hsh_channels
    from cbm.fitting.models.reference import render_hsh

    model = random_model(seed=8)
    rng = np.random.default_rng(terms)
    h, w = model.shape
    # a plausible HSH: a positive constant term, smaller higher terms (some pixels clamp at zero)
    for name in hsh_channels(terms):
        scale = 0.6 if name.endswith(".c0") else 0.15
        model.channels[name] = (rng.normal(size=(h, w)) * scale + (0.8 if name.endswith(".c0") else 0)).astype(
            np.float32
        )
    assert model.hsh_terms == terms
    want = render_hsh(model, two_lights)
    assert (want == 0).any() and want.max() > 0.1
    _close(gpu(renderer, model, two_lights, "hsh"), want)
    # the LRGB form: luminance terms and a chroma, uploaded as the RGB terms they equal
    from cbm.fitting.models.model import hsh_lrgb_channels

    lrgb = {n: model.channels[f"hsh.G.{n.split('.')[-1]}"] for n in hsh_lrgb_channels(terms)[:terms]}
    lrgb.update({f"hsh.{c}": np.full((h, w), s, np.float32) for c, s in zip("RGB", (1.2, 0.9, 0.6))})
    lmodel = Model({**{k: v for k, v in model.channels.items() if not k.startswith("hsh.")}, **lrgb}, model.meta)
    assert lmodel.hsh_form == "lrgb"
    _close(gpu(renderer, lmodel, two_lights, "hsh"), render_hsh(lmodel, two_lights))


@pytest.mark.parametrize("planes", [3, 10])
def test_rbf_matches_twin(renderer, random_model, two_lights, hemisphere_lights, planes):
    from cbm.fitting.models.rbf_basis import RBFBasis, rbf_channels
    from cbm.fitting.models.reference import render_rbf

    model = random_model(seed=12)
    rng = np.random.default_rng(planes)
    h, w = model.shape
    lights = hemisphere_lights(25)
    comps = np.linalg.qr(rng.normal(size=(75, planes)))[0].T.reshape(planes, 25, 3)
    basis = RBFBasis(lights, rng.uniform(0.0, 0.4, (25, 3)), comps * 3.0, sigma=0.3)
    model.meta["rbf"] = basis.meta()
    for name in rbf_channels(planes):
        model.channels[name] = rng.normal(0, 0.3, (h, w)).astype(np.float32)
    assert model.rbf_planes == planes
    want = render_rbf(model, two_lights)
    assert (render_rbf(model, two_lights[:1]) == 0).any() and want.max() > 0.3  # the clamp at 0 acts
    _close(gpu(renderer, model, two_lights, "rbf"), want)


def test_rbf_per_fragment_path_matches_the_per_light_one(renderer, random_model, hemisphere_lights):
    """Directional lights on the plane take the RBF's per-light basis from the CPU; a point light
    (or a mesh) evaluates the weights per fragment: a far point light must look like the light."""
    from cbm.fitting.models.rbf_basis import RBFBasis, rbf_channels

    model = random_model(seed=15)
    rng = np.random.default_rng(5)
    h, w = model.shape
    comps = np.linalg.qr(rng.normal(size=(90, 9)))[0].T.reshape(9, 30, 3) * 3.0
    model.meta["rbf"] = RBFBasis(hemisphere_lights(30), rng.uniform(0.1, 0.4, (30, 3)), comps, 0.3).meta()
    for name in rbf_channels(9):
        model.channels[name] = rng.normal(0, 0.3, (h, w)).astype(np.float32)
    d = np.array([0.4, 0.3, 0.866])
    directional = gpu(renderer, model, [make_light(d)], "rbf")
    far = gpu(renderer, model, [PointLight(tuple(d * 1e5))], "rbf")
    np.testing.assert_allclose(far, directional, atol=2e-4)


def test_a_bilinear_rbf_matches_its_twin_per_light_and_per_fragment(renderer, random_model, two_lights):
    """relight's bilinear type (the basis on a grid over the light's octahedral map): the GPU's
    per-light table (directional lights on the plane) and its per-fragment weights (a far point
    light) both render as the numpy twin does."""
    from cbm.fitting.models.rbf_basis import RBFBasis, grid_directions, grid_weights, rbf_channels
    from cbm.fitting.models.reference import render_rbf

    model = random_model(seed=16)
    rng = np.random.default_rng(7)
    h, w = model.shape
    comps = np.linalg.qr(rng.normal(size=(3 * 36, 6)))[0].T.reshape(6, 36, 3) * 3.0
    model.meta["rbf"] = RBFBasis(grid_directions(6), rng.uniform(0.1, 0.4, (36, 3)), comps, resolution=6).meta()
    for name in rbf_channels(6):
        model.channels[name] = rng.normal(0, 0.3, (h, w)).astype(np.float32)
    weights = grid_weights(6, np.array([0.4, 0.3, 0.866]) / np.linalg.norm([0.4, 0.3, 0.866]))
    assert np.count_nonzero(weights) == 4 and abs(weights.sum() - 1.0) < 1e-12  # four nodes, bilinearly
    assert np.allclose(grid_weights(6, grid_directions(6)[15]), np.eye(36)[15])  # a node is itself
    want = render_rbf(model, two_lights)
    _close(gpu(renderer, model, two_lights, "rbf"), want)
    d = np.array([0.4, 0.3, 0.866])
    far = gpu(renderer, model, [PointLight(tuple(d * 1e5))], "rbf")
    np.testing.assert_allclose(far, render_rbf(model, [make_light(d)]), atol=2e-4)


@pytest.mark.parametrize("bilinear", [True, False], ids=["bilinear", "gaussian"])
def test_the_rbf_per_light_pass_computes_the_cpu_table(renderer, random_model, hemisphere_lights, bilinear):
    """rbf_lit.frag (the web page's per-light table) against the desktop's, RBFBasis.at."""
    import moderngl

    from cbm.fitting.models import registry
    from cbm.fitting.models.rbf_basis import RBFBasis, grid_directions
    from cbm.viewer.frame_spec import constant_defines
    from cbm.viewer.gl.shaders import build_program
    from cbm.viewer.textures import table_texture

    model = random_model(seed=18)
    rng = np.random.default_rng(9)
    nodes = grid_directions(6) if bilinear else hemisphere_lights(30)
    comps = np.linalg.qr(rng.normal(size=(3 * len(nodes), 6)))[0].T.reshape(6, len(nodes), 3) * 3.0
    mean = rng.uniform(0.1, 0.4, (len(nodes), 3))
    basis = RBFBasis(nodes, mean, comps, resolution=6) if bilinear else RBFBasis(nodes, mean, comps, 0.3)
    model.meta["rbf"] = basis.meta()
    shader = registry.kind("rbf").shader
    ctx, loader = renderer.ctx, renderer.loader
    program = build_program(
        ctx,
        loader.load("screen.vert", constant_defines(), renderer.target),
        loader.load("rbf_lit.frag", {**constant_defines(), **shader.defines(model)}, renderer.target),
        "rbf_lit",
    )
    lights = [make_light(d) for d in ((0.4, 0.3, 0.866), (-0.7, 0.1, 0.7), (0.0, 0.0, 1.0), (0.1, -0.9, 0.3))]
    table = table_texture(ctx, shader.tables(model)["rbf_basis"])
    table.use(0)
    program["rbf_basis"] = 0
    for name, value in shader.uniforms(model).items():
        if name in program.declared:
            program[name] = value
    block = ctx.buffer(pack_lights(lights))
    program.block("Lights").binding = 7  # a binding of its own: the renderer's is left as it was
    block.bind_to_uniform_block(7)
    size = (basis.planes + 1, len(lights))
    target = ctx.renderbuffer(size, 4, dtype="f4")
    fbo = ctx.framebuffer([target])
    fbo.use()
    fbo.viewport = (0, 0, *size)
    vao = ctx.vertex_array(program.gl, [])
    ctx.disable(moderngl.DEPTH_TEST)  # the target has no depth buffer
    vao.render(moderngl.TRIANGLES, vertices=3)
    got = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(len(lights), size[0], 4)[..., :3]
    want = shader.per_light(model)(np.array([light.direction for light in lights]))
    np.testing.assert_allclose(got, want, atol=2e-5, rtol=1e-5)
    # the pass's objects stay with the session's context: releasing them here made the next pass's
    # draw fail (GL_INVALID_OPERATION on Mesa), a state of moderngl's this test does not own


@pytest.mark.parametrize("pair", [("hsh", "cbm"), ("cbm", "ptm"), ("rbf", "hsh")])
def test_split_and_diff_compare_any_two_models(renderer, random_model, two_lights, hemisphere_lights, pair):
    from cbm.fitting.models.model import hsh_channels
    from cbm.fitting.models.rbf_basis import RBFBasis, rbf_channels
    from cbm.fitting.models.reference import render
    from cbm.viewer.frame_spec import diff_value

    model = random_model(seed=13)
    rng = np.random.default_rng(1)
    h, w = model.shape
    for name in hsh_channels(9):
        model.channels[name] = (rng.normal(0, 0.1, (h, w)) + (0.8 if name.endswith(".c0") else 0)).astype(np.float32)
    comps = np.linalg.qr(rng.normal(size=(60, 6)))[0].T.reshape(6, 20, 3)
    model.meta["rbf"] = RBFBasis(hemisphere_lights(20), rng.uniform(0.1, 0.4, (20, 3)), comps, 0.3).meta()
    for name in rbf_channels(6):
        model.channels[name] = rng.normal(0, 0.3, (h, w)).astype(np.float32)
    left, right = (render(model, m, two_lights) for m in pair)
    split = gpu(renderer, model, two_lights, "split", divider_px=0.0, pair=pair)
    half = w // 2
    _close(split[:, : half - 1], left[:, : half - 1])
    _close(split[:, half + 1 :], right[:, half + 1 :])
    diff = gpu(renderer, model, two_lights, "diff", output=Output.UINT8, pair=pair).astype(int)
    want = np.round(diff_value(right, left, 1.0, model.color_space, 0.1) * 255).astype(int)
    assert np.abs(diff - want).max() <= UINT8_TOL


def test_cli_render_compares_the_pair_asked_for(cli_ctx, tmp_path, capsys, random_model):
    from cbm.cli import main
    from cbm.fitting.models.model import hsh_channels

    model = random_model(seed=14)
    h, w = model.shape
    for name in hsh_channels(4):
        model.channels[name] = np.full((h, w), 0.9 if name.endswith(".c0") else 0.0, np.float32)
    write_model(tmp_path / "m.exr", model)
    out = tmp_path / "s.png"
    assert main(["render", str(tmp_path / "m.exr"), "--model", "split", "--compare", "hsh,cbm", "-o", str(out)]) == 0
    assert f"wrote {out} ({w}x{h}, split" in capsys.readouterr().out
    img = read_image(out)
    flat = np.asarray(img[:, : w // 2 - 2], float)  # the HSH half: one constant term, one colour
    assert flat.std(axis=(0, 1)).max() < 1e-6 and img[:, w // 2 + 2 :].std() > 0.01
    with pytest.raises(SystemExit):
        main(["render", str(tmp_path / "m.exr"), "--model", "split", "--compare", "hsh,hsh", "-o", str(out)])
    assert "two different models" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "m.exr"), "--model", "split", "--compare", "rbf,cbm", "-o", str(out)]) == 2
    assert "has no RBF" in capsys.readouterr().err


def test_a_pair_needs_two_different_models():
    from cbm.fitting.core.errors import CbmError
    from cbm.viewer.frame_spec import Variant

    with pytest.raises(CbmError, match="two different models"):
        Variant(Mode.SPLIT, pair=("hsh", "hsh"))
    with pytest.raises(CbmError, match="HSH has only normals"):
        Variant(Mode.SPLIT, Component.SHADOW, pair=("ptm", "hsh"))
    assert Variant(Mode.SPLIT, Component.NORMALS, pair=("rbf", "hsh")).component is Component.NORMALS


@pytest.mark.parametrize("which", ["ptm", "cbm"])
def test_several_lights_add(renderer, which, random_model):
    model = random_model(seed=6)
    lights = orbit_lights(make_light((0.4, 0.1, 0.9), 2.0, (0.9, 1.0, 0.7)), 5, 0.2)
    together = gpu(renderer, model, lights, which)
    one_by_one = sum(gpu(renderer, model, [light], which) for light in lights)
    _close(together, one_by_one)
    _close(together, (render_ptm if which == "ptm" else render_cbm)(model, lights))


def test_lights_at_or_below_the_surface_add_nothing(renderer, random_model):
    model = random_model(seed=7)
    assert not gpu(renderer, model, [make_light((1.0, 0.0, 0.0)), make_light((0.3, 0.2, -0.9))]).any()


def test_exposure_and_linear_colour_space(renderer, random_model, two_lights):
    model = random_model(seed=8, color_space="linear")
    expected = exposure_to_uint8(render_cbm(model, two_lights), 0.7, "linear")
    actual = gpu(renderer, model, two_lights, output=Output.UINT8, exposure=0.7)
    assert np.abs(actual.astype(int) - expected.astype(int)).max() <= UINT8_TOL


def test_split_shows_ptm_left_cbm_right_and_a_divider(renderer, random_model, two_lights):
    model = random_model(seed=9)
    w = model.shape[1]
    split = gpu(renderer, model, two_lights, "split", output=Output.UINT8, split=0.5, divider_px=2.0)
    ptm = exposure_to_uint8(render_ptm(model, two_lights), 1.0, "srgb")
    cbm = exposure_to_uint8(render_cbm(model, two_lights), 1.0, "srgb")
    x = round(w / 2)  # the divider sits on a pixel edge; 2 px wide, it covers the column either side
    left, right = x - 1, x + 1
    assert np.abs(split[:, :left].astype(int) - ptm[:, :left]).max() <= UINT8_TOL
    assert np.abs(split[:, right:].astype(int) - cbm[:, right:]).max() <= UINT8_TOL
    assert (split[:, left:right] == 255).all()


def test_diff_matches_twin(renderer, random_model, two_lights):
    model = random_model(seed=10)
    out = gpu(renderer, model, two_lights, "diff", exposure=1.3, diff_range=0.2)
    want = diff_value(render_cbm(model, two_lights), render_ptm(model, two_lights), 1.3, "srgb", 0.2)
    assert want.max() > 0.5  # the models do differ here
    np.testing.assert_allclose(out, want, atol=1e-4)


def test_point_light_matches_per_pixel_twin(renderer, random_model, two_lights):
    model = random_model(seed=11)
    h, w = model.shape
    light = PointLight((0.3, -0.2, 0.8), 1.5, (1.0, 0.9, 0.8))
    out = gpu(renderer, model, [light], "ptm")
    half_w, half_h = plane(w, h).extent()
    x = ((np.arange(w) + 0.5) / w * 2 - 1) * half_w  # world position of each pixel centre
    y = (1 - (np.arange(h) + 0.5) / h * 2) * half_h  # row 0 at the top
    d = np.stack(
        np.broadcast_arrays(
            light.position[0] - x[None, :], light.position[1] - y[:, None], np.full((h, w), light.position[2])
        ),
        -1,
    )
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    lum = ptm_value(model.stack(PTM_CHANNELS[:6]), d[..., 0].astype(np.float32), d[..., 1].astype(np.float32))
    np.testing.assert_allclose(out, lum[..., None] * model.stack(PTM_CHANNELS[6:]) * light.rgb, rtol=1e-4, atol=1e-5)
    # point and directional lights (packed in separate runs of the block) add, for CBM too
    mixed = [light, two_lights[0], PointLight((-0.5, 0.4, 1.2)), two_lights[1]]
    for which in ("ptm", "cbm"):
        _close(gpu(renderer, model, mixed, which), sum(gpu(renderer, model, [l], which) for l in mixed))


def test_light_block_matches_the_program(renderer, two_lights):
    block = renderer.program(Variant(Mode.CBM)).block("Lights")
    assert block.size == BLOCK_DTYPE.itemsize == len(pack_lights(two_lights))
    with pytest.raises(CbmError, match="at most 16"):
        pack_lights([two_lights[0]] * 17)


def test_model_without_cbm_is_a_clear_error(renderer, random_model, two_lights):
    ptm_only = Model({k: v for k, v in random_model().channels.items() if k.startswith("ptm.")}, {})
    with pytest.raises(CbmError, match="has no CBM coefficients"):
        gpu(renderer, ptm_only, two_lights, "split")


# --------------------------------------------------------------------------------------------------
# meshes and cameras (numpy only)


def test_teapot_geometry():
    pot = teapot(steps=6)
    assert len(pot.positions) == 32 * 49 and len(pot.faces) == 32 * 6 * 6 * 2
    assert np.isfinite(pot.vertex_data()).all()
    p, f = pot.positions.astype(np.float64), pot.faces.astype(np.int64)
    assert np.linalg.norm(p, axis=1).max() == pytest.approx(1.0, abs=1e-6)
    volume = np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]])).sum() / 6
    assert volume > 0.5  # faces wind counter-clockwise seen from outside: a positive volume
    face_n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    big = np.linalg.norm(face_n, axis=1) > 1e-8  # pole triangles have no area
    assert (np.einsum("ij,ij->i", face_n[big], pot.normals[f[big]].mean(axis=1)) > 0).all()
    tbn = np.einsum("ij,ij->i", np.cross(pot.tangents, pot.bitangents), pot.normals)
    assert (tbn > 0).all()  # (T, B, N) right-handed everywhere, poles included: the image is not mirrored
    # Newell's teapot is mirror-symmetric about its xz plane (world z -> -z here): a mistyped
    # control point would break that
    mirrored = p * [1, 1, -1]
    nearest = np.min(np.linalg.norm(mirrored[:, None] - p[None], axis=-1), axis=1)
    assert nearest.max() < 1e-6


def test_teapot_stands_upright_with_the_spout_to_the_right():
    pot = teapot(steps=4)
    top = pot.positions[np.argmax(pot.positions[:, 1])]
    assert abs(top[0]) < 0.2 and abs(top[2]) < 0.05  # the lid knob is on the axis, on top
    assert pot.positions[:, 0].argmax() in np.where(pot.positions[:, 1] > 0)[0]  # the spout tip is high, at +x


def test_sphere_and_plane_frames():
    ball = sphere(8, 16)
    np.testing.assert_allclose(np.linalg.norm(ball.positions, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", ball.tangents, ball.normals), 0.0, atol=1e-6)
    assert (np.einsum("ij,ij->i", np.cross(ball.tangents, ball.bitangents), ball.normals) > 0).all()
    front = np.argmin(np.linalg.norm(ball.positions - [0, 0, 1], axis=1))
    np.testing.assert_allclose(ball.uvs[front], [0.5, 0.5], atol=1e-6)
    flat = plane(200, 100)
    assert flat.extent() == (1.0, 0.5)


def test_tangent_frames_follow_the_uv_gradient():
    p = np.array([[0, 0, 0], [2, 0, 0], [2, 0, -1], [0, 0, -1]], float)  # a quad in the xz plane
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    t, b = tangent_frames(p, np.tile([0.0, 1.0, 0.0], (4, 1)), uv, np.array([[0, 1, 2], [0, 2, 3]]))
    np.testing.assert_allclose(t, np.tile([1.0, 0, 0], (4, 1)), atol=1e-12)
    np.testing.assert_allclose(b, np.tile([0, 0, -1.0], (4, 1)), atol=1e-12)


def test_mesh_file_with_and_without_uvs(tmp_path):
    import trimesh

    box = trimesh.creation.box()
    box.export(tmp_path / "bare.obj")
    with pytest.raises(CbmError, match="no texture coordinates"):
        load_mesh(tmp_path / "bare.obj")
    with pytest.raises(CbmError, match="no such file"):
        get_mesh(str(tmp_path / "missing.obj"), (4, 4))
    quad = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    quad.visual = trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]])
    quad.export(tmp_path / "quad.obj")
    mesh = load_mesh(tmp_path / "quad.obj")
    np.testing.assert_allclose(mesh.tangents, np.tile([1.0, 0, 0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(mesh.bitangents, np.tile([0, 1.0, 0], (4, 1)), atol=1e-6)


def test_cameras():
    cam = OrbitCamera(azimuth=90.0, elevation=0.0, distance=4.0)
    np.testing.assert_allclose(cam.eye(), [4, 0, 0], atol=1e-12)
    clip = cam.view_projection(1.0) @ [0, 0, 0, 1]
    np.testing.assert_allclose(clip[:2] / clip[3], 0.0, atol=1e-6)  # the target is in the centre
    corner = PlaneCamera(1.0, 0.5).view_projection(2.0) @ [1.0, 0.5, 0, 1]
    np.testing.assert_allclose(corner[:2], [1, 1], atol=1e-6)  # texel = pixel at the texture's aspect
    assert parse_camera("-35,15,3.2") == OrbitCamera(-35.0, 15.0, 3.2)
    with pytest.raises(CbmError, match="--camera"):
        parse_camera("1,2")


def test_orbit_lights_keep_elevation_and_total_intensity():
    base = make_light((0.5, 0.5, 0.707), 3.0)
    ring = orbit_lights(base, 4, 0.7)
    assert sum(l.intensity for l in ring) == pytest.approx(3.0)
    assert all(l.direction[2] == pytest.approx(base.direction[2]) for l in ring)
    assert frame_path(Path("a/out.png"), 7) == Path("a/out_0007.png")


# --------------------------------------------------------------------------------------------------
# golden image


def _compare_golden(actual: np.ndarray, name: str) -> None:
    path = GOLDEN / name
    if os.environ.get("CBM_UPDATE_GOLDEN") == "1":
        write_png(path, actual)
        return
    assert path.is_file(), f"{path} is missing; create it with CBM_UPDATE_GOLDEN=1 pytest {__file__}"
    expected = read_image(path)
    assert expected.shape == actual.shape, f"{name}: golden {expected.shape}, rendered {actual.shape}"
    diff = np.abs(actual.astype(int) - expected.astype(int))
    off = float((diff.max(axis=-1) > GOLDEN_PIXEL_TOL).mean())
    mean = float(diff.mean())
    if off > GOLDEN_MAX_OFF or mean > GOLDEN_MEAN_TOL:
        out = Path(tempfile.mkdtemp(prefix="cbm-golden-"))
        write_png(out / f"actual_{name}", actual)
        write_png(out / f"expected_{name}", expected)
        write_png(out / f"diff_{name}", np.clip(diff * 8, 0, 255).astype(np.uint8))
        pytest.fail(
            f"{name}: {off:.2%} of pixels off by > {GOLDEN_PIXEL_TOL}, mean difference {mean:.2f}; "
            f"actual, expected and diff images in {out} (refresh with CBM_UPDATE_GOLDEN=1 if intended)"
        )


def test_teapot_matches_golden_image(gl_ctx, two_lights):
    model = synthetic_model(96)
    img = render_image(model, "cbm", two_lights, size=(240, 180), mesh="teapot", ctx=gl_ctx)
    _compare_golden(img, "teapot_cbm.png")


# --------------------------------------------------------------------------------------------------
# GL stack, command line


def test_missing_gl_stack_names_the_packages(monkeypatch):
    import moderngl

    from cbm.viewer.gl import context

    def no_egl(**_):
        raise Exception("libEGL.so.1: cannot open shared object file: No such file or directory")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(CbmError) as info:
        context.create_context()
    message = str(info.value)
    assert "\n" not in message and "libEGL.so.1" in message
    assert "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libgl1" in message


def test_cli_render(cli_ctx, tmp_path, capsys, random_model, two_lights):
    from cbm.cli import main

    model = random_model(seed=12)
    write_model(tmp_path / "m.exr", model)
    out = tmp_path / "out.png"
    assert (
        main(
            [
                "render",
                str(tmp_path / "m.exr"),
                "-o",
                str(out),
                "--light",
                "0.5,0.3,0.8",
                "--light=-0.6,0.2,0.7,0.6,1,0.8,0.5",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert cli_ctx.info["GL_RENDERER"] in printed  # the GL renderer is named
    assert f"wrote {out} (41x29, cbm, plane)" in printed  # the file, its size, the view and the mesh
    expected = exposure_to_uint8(render_cbm(model, two_lights), 1.0, "srgb")
    assert np.abs(read_image(out).astype(int) - expected).max() <= UINT8_TOL
    assert (
        main(
            [
                "render",
                str(tmp_path / "m.exr"),
                "-o",
                str(tmp_path / "orbit.png"),
                "--orbit-lights",
                "2",
                "--frames",
                "3",
                "--mesh",
                "sphere",
                "--size",
                "64x48",
                "--model",
                "split",
            ]
        )
        == 0
    )
    frames = sorted(tmp_path.glob("orbit_*.png"))
    assert [f.name for f in frames] == ["orbit_0000.png", "orbit_0001.png", "orbit_0002.png"]
    printed = capsys.readouterr().out
    assert f"wrote 3 frames {frames[0]} .. {frames[-1]}" in printed and cli_ctx.info["GL_RENDERER"] in printed
    images = [read_image(f) for f in frames]
    assert all(img.shape == (48, 64, 3) for img in images)
    assert np.abs(images[0].astype(int) - images[1]).max() > 0  # the lights move from frame to frame


@pytest.mark.parametrize(
    "args, message",
    [
        (["--size", "0x10"], "argument --size: '0x10': width and height must be positive"),
        (["--size", "big"], "argument --size: 'big' is not WxH"),
        (["--model", "ptm", "--component", "nope"], "argument --component: invalid choice: 'nope'"),
    ],
)
def test_cli_render_malformed_values_are_usage_errors(cli_ctx, tmp_path, capsys, args, message, random_model):
    """argparse refuses a malformed value itself: exit status 2, the usage and the bad value on stderr."""
    from cbm.cli import main

    write_model(tmp_path / "m.exr", random_model(seed=13))
    with pytest.raises(SystemExit) as exc:
        main(["render", str(tmp_path / "m.exr"), "-o", str(tmp_path / "o.png"), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: cbm render") and f"cbm render: error: {message}" in err, err
    assert not list(tmp_path.glob("*.png"))  # no partial output


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", "ptm", "--component", "global"], "--model ptm has no 'global' view (PTM has only normals)"),
        (["--camera", "1,2"], "--camera '1,2': expected az,el,dist"),
        (["--mesh", "nope.obj"], "--mesh nope.obj: no such file"),
    ],
)
def test_cli_render_bad_input(cli_ctx, tmp_path, capsys, args, message, random_model):
    """Well-formed values that do not fit: status 2 and one line naming the bad input."""
    from cbm.cli import main

    write_model(tmp_path / "m.exr", random_model(seed=13))
    assert main(["render", str(tmp_path / "m.exr"), "-o", str(tmp_path / "o.png"), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cbm: {message}") and err.count("\n") == 1, err
    assert not list(tmp_path.glob("*.png"))  # no partial output


def test_render_benchmark_table(gl_ctx):
    from cbm.viewer.bench_render import _benchmark

    table = _benchmark(gl_ctx, sizes=(32,), light_counts=(1, 2), frames=1, with_numpy=True)
    lines = table.splitlines()
    assert gl_ctx.info["GL_RENDERER"] in lines[0] and len(lines) == 5
    assert all(line.rstrip().endswith(gl_ctx.info["GL_RENDERER"].split()[0]) for line in lines[3:])


def test_an_hsh_lobe_cbm_is_drawn_as_one_whatever_its_metadata_says(renderer, random_model, as_lobe_cbm, two_lights):
    """The model's channels name its variant: with metadata that says nothing of it (a file from
    elsewhere), numpy and GLSL still draw the hsh-lobe CBM, and cbm info names it."""
    from cbm.fitting.models.settings import CBMSettings

    model = as_lobe_cbm(random_model(seed=12), seed=4)
    bare = Model(model.channels, {**model.meta, "cbm": {}})
    want = render_cbm(model, two_lights)
    np.testing.assert_array_equal(render_cbm(bare, two_lights), want)
    _close(gpu(renderer, bare, two_lights), want)
    assert CBMSettings.of(bare).describe().startswith("hsh-lobe")
