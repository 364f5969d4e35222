"""Shaders: the #include loader, driver-log parsing, uniforms, every variant, and every GLSL model
function against its numpy twin (float framebuffer readback)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbm.fitting.core import colour
from cbm.fitting.core.lights import within_fit
from cbm.fitting.models import registry
from cbm.fitting.models.basis import LIGHT_BASES
from cbm.fitting.models.model import textures
from cbm.fitting.models.reference import (
    cbm_normals,
    direct_hsh_value,
    direct_value,
    global_value,
    hsh_normals,
    normals_rgb,
    ptm_normals,
    ptm_value,
    shadow_mask_value,
    specular_value,
)
from cbm.fitting.models.settings import DIRECT_MODELS, GLOBAL_MODELS
from cbm.fitting.models.views import DEFAULT_PAIR, Mode
from cbm.viewer.camera import PlaneCamera
from cbm.viewer.frame_spec import FRAGMENT_ENHANCEMENTS, Output, Variant, heat_value
from cbm.viewer.gl.shaders import (
    LINE_BASE,
    Diagnostic,
    ShaderError,
    ShaderLoader,
    ShaderSource,
    UniformError,
    build_program,
    package_root,
    parse_log,
)
from cbm.viewer.lights import BLOCK_DTYPE, BLOCK_NAME
from cbm.viewer.meshes import plane
from cbm.viewer.renderer import Renderer
from cbm.viewer.textures import float_texture

#: float32 evaluation order and fused multiply-adds differ between numpy and the driver (llvmpipe
#: agrees to 1e-6; the margin is for GPUs, whose exp and pow are less exact)
FLOAT32_RTOL = 1e-5
FLOAT32_ATOL = 4e-6
#: cbm.fitting.models.ptm.ptm_normals runs in float64; the shader in float32
NORMALS_ATOL = 1e-4
TWIN_SHAPE = (37, 53)  # (H, W), not square, so a transposed texture would show
TESTS_SHADERS = Path(__file__).parent / "shaders"


# --------------------------------------------------------------------------------------------------
# include loader


def _loader(tmp_path: Path, files: dict[str, str]) -> ShaderLoader:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return ShaderLoader({"t": tmp_path})


def test_include_expands_each_file_once(tmp_path):
    loader = _loader(
        tmp_path,
        {
            "main.frag": '#version 330 core\n#include "a.glsl"\n#include "b.glsl"\nvoid main() {}\n',
            "a.glsl": '#include "b.glsl"\nfloat a() { return b(); }\n',
            "b.glsl": "float b() { return 1.0; }\n",
        },
    )
    src = loader.load("main.frag")
    assert src.text.count("float b()") == 1
    assert src.text.index("float b()") < src.text.index("float a()")
    assert src.files == ("t/main.frag", "t/a.glsl", "t/b.glsl")
    assert src.lines[2] == ("float b() { return 1.0; }",)


def test_include_cycle_is_an_error_naming_the_chain(tmp_path):
    loader = _loader(
        tmp_path,
        {
            "main.frag": '#version 330 core\n#include "a.glsl"\n',
            "a.glsl": '#include "b.glsl"\n',
            "b.glsl": '\n#include "a.glsl"\n',
        },
    )
    with pytest.raises(ShaderError, match=r"t/b.glsl:2: include cycle: t/a.glsl -> t/b.glsl -> t/a.glsl"):
        loader.load("main.frag")


def test_line_directives_and_defines_after_version(tmp_path):
    loader = _loader(
        tmp_path,
        {
            "main.frag": '#version 330 core\nout vec4 o;\n#include "inc/a.glsl"\nvoid main() {}\n',
            "inc/a.glsl": "float a;\n",
        },
    )
    src = loader.load("main.frag", {"FOO": None, "BAR": 2, "BAZ": 1.0})
    lines = src.text.splitlines()
    assert lines[0] == "#version 330 core"
    assert lines[1:5] == [f"#line {LINE_BASE + 1} 1", "#define FOO", "#define BAR 2", "#define BAZ 1.0"]
    assert lines[5] == "#line 2 0"
    a_index = src.files.index("t/inc/a.glsl")
    assert lines[lines.index("float a;") - 1] == f"#line {a_index * LINE_BASE + 1} {a_index}"
    assert lines[lines.index("float a;") + 1] == "#line 4 0"  # back in main.frag after its line 3
    assert src.files[1] == "<defines>"


def test_the_webgl2_target_is_the_same_source_as_glsl_es_3(tmp_path):
    """WebGL2's programs are the desktop files: their #version becomes GLSL ES 3.00's, with the
    precision its fragment shaders have no default for, then the defines and the files as they are."""
    loader = _loader(tmp_path, {"main.frag": "#version 330 core\nout vec4 o;\nvoid main() { o = vec4(1.0); }\n"})
    desktop, web = (loader.load("main.frag", {"FOO": None}, target) for target in ("gl330", "webgl2"))
    lines = web.text.splitlines()
    assert lines[0] == "#version 300 es" and "precision highp float;" in lines[1:5]
    assert "#define FOO" in lines and web.text.endswith("void main() { o = vec4(1.0); }\n")
    assert desktop.text.splitlines()[0] == "#version 330 core" and "precision" not in desktop.text
    with pytest.raises(ValueError, match="shader target 'gles2'"):
        loader.load("main.frag", target="gles2")


def test_missing_include_and_version_errors(tmp_path):
    loader = _loader(
        tmp_path, {"main.frag": '#version 330 core\n#include "nope.glsl"\n', "noversion.frag": "void main() {}\n"}
    )
    with pytest.raises(ShaderError, match=r"t/main.frag:2: cannot find include 'nope.glsl'"):
        loader.load("main.frag")
    with pytest.raises(ShaderError, match="must be #version"):
        loader.load("noversion.frag")


def test_shipped_shaders_found_through_the_package(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # never relative to the working directory
    src = ShaderLoader().load("mesh.vert")
    assert src.files == ("shaders/mesh.vert",)
    assert package_root().joinpath("include", "models.glsl").is_file()


# --------------------------------------------------------------------------------------------------
# driver logs (captured strings)

MESA_LOG = (
    "0:3(20): error: `undefined_thing' undeclared\n"
    "0:200002(15): error: cannot construct `vec4' from a non-numeric data type\n"
)
NVIDIA_LOG = (
    '0(3) : error C1008: undefined variable "undefined_thing"\n'
    '2(200002) : warning C7050: "x" might be used before being initialized\n'
)
AMD_LOG = "ERROR: 0:3: 'undefined_thing' : undeclared identifier\nERROR: 1 compilation errors.  No code generated.\n"


def _fake_source() -> ShaderSource:
    return ShaderSource(
        "",
        ("shaders/cbm.frag", "<defines>", "shaders/include/models.glsl"),
        (
            ("#version 330 core", "", "o = vec4(undefined_thing);"),
            ("#define X",),
            ("float f() {", "    return x;", "}"),
        ),
    )


@pytest.mark.parametrize("log", [MESA_LOG, NVIDIA_LOG, AMD_LOG], ids=["mesa", "nvidia", "amd"])
def test_parse_log_formats(log):
    out = parse_log(log, _fake_source())
    first = out[0]
    assert isinstance(first, Diagnostic)
    assert (first.file, first.line, first.kind) == ("shaders/cbm.frag", 3, "error")
    assert "undefined_thing" in first.message and first.source_line == "o = vec4(undefined_thing);"
    assert str(first).startswith("shaders/cbm.frag:3: error: ")
    assert "3 | o = vec4(undefined_thing);" in str(first)
    if log is not AMD_LOG:  # the file encoded in the line number, whatever source string is reported
        second = out[1]
        assert (second.file, second.line, second.source_line) == ("shaders/include/models.glsl", 2, "    return x;")
    else:
        assert out[1] == "ERROR: 1 compilation errors.  No code generated."


def test_broken_shader_reports_file_and_line(gl_ctx, tmp_path):
    loader = _loader(
        tmp_path,
        {
            "broken.frag": '#version 330 core\n#include "helpers.glsl"\nout vec4 o;\nvoid main() { o = vec4(f()); }\n',
            "helpers.glsl": "// helpers\nfloat f() {\n    return not_declared;\n}\n",
        },
    )
    vert = ShaderLoader().load("mesh.vert")
    with pytest.raises(ShaderError) as info:
        build_program(gl_ctx, vert, loader.load("broken.frag", {"SOME_DEFINE": None}), "broken")
    message = str(info.value)
    assert "t/helpers.glsl:3: error:" in message and "not_declared" in message
    assert "3 | return not_declared;" in message


def test_unknown_uniform_raises_naming_program_and_variable(gl_ctx):
    with Renderer(gl_ctx) as renderer:
        program = renderer.program(Variant(Mode.PTM))
        with pytest.raises(UniformError, match=r"program model.frag\[LEFT_PTM\]: no uniform 'u_exposre'"):
            program["u_exposre"] = 1.0
        program["u_exposure"] = 2.0  # declared: fine


# --------------------------------------------------------------------------------------------------
# programs


@pytest.mark.parametrize("target", ["gl330", "webgl2"])
def test_every_variant_compiles(gl_ctx, target):
    """Every program, from the same sources, as desktop GLSL 3.30 and as WebGL2's GLSL ES 3.00."""
    variants = list(Variant.every())
    assert len({v.label for v in variants}) == len(variants)  # each a program of its own
    kinds = registry.kinds()
    for name, kind in kinds.items():  # every model in each of its forms, whole and in each of its views
        forms = [tuple(f.items()) for f in kind.shader.forms()]
        shown = [v for v in variants if v.mode is Mode(name)]
        views = len(Mode(name).components) + sum(name in e.models for e in FRAGMENT_ENHANCEMENTS)
        assert len(shown) == len(forms) * views + (kind.shader.per_light is not None)
        assert {dict(v.forms)[name] for v in shown} == set(forms)
    pairs = {v.pair for v in variants if v.mode is Mode.SPLIT}
    assert len(pairs) == len(kinds) * (len(kinds) - 1)  # every ordered pair, split and diff
    assert {dict(v.forms)["cbm"] for v in variants if v.mode is Mode.DIFF and v.pair == DEFAULT_PAIR} == {
        tuple(f.items()) for f in kinds["cbm"].shader.forms()
    }
    with Renderer(gl_ctx, target) as renderer:
        for v in variants:
            program = renderer.program(v)
            assert program.block(BLOCK_NAME) is None or program.block(BLOCK_NAME).size == BLOCK_DTYPE.itemsize


def test_samplers_follow_the_texture_table(gl_ctx):
    with Renderer(gl_ctx) as renderer:
        lobe = {f"cbm_direct_hsh{k}" for k in range(4)} | {f"cbm_{t}_rgb" for t in ("direct", "global", "spec")}
        lobe.add("cbm_spec")
        thesis = {name for name, _ in textures()["cbm"]} - {f"cbm_direct_hsh{k}" for k in range(4)}
        assert set(renderer.program(Variant(Mode.CBM)).samplers) == thesis
        hsh_lobe = {"GLOBAL_GAUSSIAN": None, "DIRECT_BILINEAR": None, "CBM_HSH_LOBE": None}
        assert set(renderer.program(Variant(Mode.CBM, forms={"cbm": hsh_lobe})).samplers) == lobe
        assert thesis | lobe == {name for name, _ in textures()["cbm"]}
        lrgb = {"ptm_coef0", "ptm_coef1", "ptm_rgb"}
        assert set(renderer.program(Variant(Mode.PTM)).samplers) == lrgb
        rgb = {f"ptm_{c}{k}" for c in "RGB" for k in (0, 1)}
        assert set(renderer.program(Variant(Mode.PTM, forms={"ptm": {"PTM_RGB": None}})).samplers) == rgb
        assert lrgb | rgb == {name for name, _ in textures()["ptm"]}
        for n, k in ((4, 1), (9, 3), (16, 4)):  # an HSH samples only the textures its terms fill
            want = {f"hsh_{c}{i}" for c in "RGB" for i in range(k)}
            assert set(renderer.program(Variant(Mode.HSH, forms={"hsh": {"HSH_TERMS": n}})).samplers) == want
        split = set(renderer.program(Variant(Mode.SPLIT)).samplers)
        assert split == lrgb | thesis


def test_invalid_variant_is_a_clear_error():
    from cbm.fitting.core.errors import CbmError
    from cbm.fitting.models.views import Component

    with pytest.raises(CbmError, match="PTM has only normals"):
        Variant(Mode.PTM, Component.SHADOW)


# --------------------------------------------------------------------------------------------------
# every GLSL function against its numpy twin


@pytest.fixture(scope="module")
def twin(gl_ctx):
    """Run tests/shaders/twin.frag with a TWIN_<NAME> define over random inputs; returns a function
    (name, defines, coef0, coef1, light, softness) -> (H, W, 4) float32."""
    h, w = TWIN_SHAPE
    loader = ShaderLoader({"tests/shaders": TESTS_SHADERS, "shaders": package_root()})
    renderer = Renderer(gl_ctx)
    mesh = plane(w, h)
    renderer.set_mesh(mesh)
    camera = PlaneCamera(*mesh.extent())

    def run(
        name: str, coef0, coef1=None, light=None, defines=None, softness=0.5, stereographic=False, lowest=0.0
    ) -> np.ndarray:
        zeros = np.zeros((h, w, 4), np.float32)
        arrays = {
            "coef0": coef0,
            "coef1": zeros if coef1 is None else coef1,
            "light": zeros if light is None else light,
        }
        textures = {
            k: float_texture(gl_ctx, np.pad(v, ((0, 0), (0, 0), (0, 4 - v.shape[-1])))) for k, v in arrays.items()
        }
        program = renderer.build("twin.frag", {f"TWIN_{name.upper()}": None, **(defines or {})}, loader)
        try:
            uniforms = {"u_softness": softness} if name == "shadow_mask_value" else {}
            if name in ("shadow_mask_value", "specular_value", "global_value", "hsh_normals"):
                uniforms["u_stereographic"] = stereographic
            if name == "within_fit":
                uniforms["u_lowest"] = lowest
            renderer.run(program, camera, (w, h), Output.FLOAT, textures=textures, uniforms=uniforms)
            return renderer.read()
        finally:
            program.release()
            for t in textures.values():
                t.release()

    yield run
    renderer.release()


@pytest.fixture(scope="module")
def inputs():
    rng = np.random.default_rng(7)
    h, w = TWIN_SHAPE
    c0 = rng.normal(size=(h, w, 4)).astype(np.float32)
    c1 = rng.normal(size=(h, w, 2)).astype(np.float32)
    d = rng.normal(size=(h, w, 3))
    d[..., 2] = np.abs(d[..., 2]) + 0.05
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return c0, c1, d.astype(np.float32)


def _close(actual, expected, rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL):
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=atol)


def test_ptm_value_twin(twin, inputs):
    c0, c1, d = inputs
    out = twin("ptm_value", c0, c1, d)
    _close(out[..., 0], ptm_value(np.concatenate([c0, c1], -1), d[..., 0], d[..., 1]))


@pytest.mark.parametrize("group", range(4))
def test_hsh_weights_twin(twin, inputs, group):
    from cbm.fitting.models.basis import hsh

    _, _, d = inputs
    out = twin("hsh_weights", np.zeros(d.shape[:2] + (4,), np.float32), light=d, defines={"HSH_GROUP": group})
    want = hsh(d[..., 0].astype(np.float64), d[..., 1].astype(np.float64), 16)[..., 4 * group : 4 * group + 4]
    # sqrt(z - z^2) and the cubes lose a little more than the plain products near the pole
    _close(out, want, atol=2e-5)


@pytest.mark.parametrize("group", range(4))
def test_direct_hsh_value_twin(twin, inputs, group):
    c0, _, d = inputs
    coeffs = np.zeros(d.shape[:2] + (16,), np.float32)
    coeffs[..., 4 * group : 4 * group + 4] = c0
    out = twin("direct_hsh_value", c0, light=d, defines={"HSH_GROUP": group})
    _close(out[..., 0], direct_hsh_value(coeffs, d[..., 0].astype(np.float64), d[..., 1].astype(np.float64)), atol=5e-5)


@pytest.mark.parametrize("srgb", [True, False])
def test_hsh_normals_twin(twin, inputs, srgb):
    c0, _, _ = inputs
    coeffs = np.zeros(c0.shape[:2] + (16,), np.float32)
    coeffs[..., 0] = np.abs(c0[..., 0]) + 1.0  # a lit surface, tilted by the first-order terms
    coeffs[..., 1:4] = 0.3 * c0[..., 1:4]
    rng = np.random.default_rng(3)
    direct_rgb = rng.uniform(0.3, 1.2, c0.shape[:2] + (3,)).astype(np.float32)
    global_rgb = rng.uniform(-0.1, 0.3, c0.shape[:2] + (3,)).astype(np.float32)
    out = twin("hsh_normals", coeffs[..., :4], global_rgb, direct_rgb, defines={"HSH_GROUP": 0}, stereographic=srgb)
    want = hsh_normals(coeffs, direct_rgb, global_rgb, "srgb" if srgb else "linear")
    assert want[..., 2].min() < 0.9  # some normals tilt
    _close(out[..., :3], want, atol=1e-4)


@pytest.mark.parametrize("light_basis", LIGHT_BASES)
@pytest.mark.parametrize("softness", [0.5, 0.1])
def test_shadow_mask_value_twin(twin, inputs, softness, light_basis):
    c0, c1, d = inputs
    out = twin("shadow_mask_value", c0, c1, d, softness=softness, stereographic=light_basis == "stereographic")
    want = shadow_mask_value(np.concatenate([c0, c1], -1), d[..., 0], d[..., 1], softness, light_basis)
    assert 0 < want.mean() < 1 and (want == 0).any() and (want == 1).any()  # all three regimes occur
    _close(out[..., 0], want)


@pytest.mark.parametrize("direct_model", DIRECT_MODELS)
def test_direct_value_twin(twin, inputs, direct_model):
    c0, _, d = inputs
    out = twin("direct_value", c0, light=d, defines={f"DIRECT_{direct_model.upper()}": None})
    _close(out[..., 0], direct_value(c0[..., :3], d[..., 0], d[..., 1], d[..., 2], direct_model))


@pytest.mark.parametrize("light_basis", LIGHT_BASES)
def test_specular_value_twin(twin, inputs, light_basis):
    c0, _, d = inputs
    spec = c0.copy()
    spec[..., 1:3] *= 0.5  # lobe centres inside the unit disk
    spec[..., 3] = np.abs(spec[..., 3]) * 0.1 + 0.01  # delta > 0
    out = twin("specular_value", spec, light=d, stereographic=light_basis == "stereographic")
    _close(out[..., 0], specular_value(spec, d[..., 0], d[..., 1], light_basis))


@pytest.mark.parametrize("light_basis", LIGHT_BASES)
@pytest.mark.parametrize("global_model", GLOBAL_MODELS)
def test_global_value_twin(twin, inputs, global_model, light_basis):
    c0, c1, d = inputs
    c1 = c1.copy()
    if global_model == "gaussian":
        c1[..., 1] += 8.0  # some exponents reach the MAX_EXPONENT clamp
    out = twin(
        "global_value",
        c0,
        c1,
        d,
        defines={f"GLOBAL_{global_model.upper()}": None},
        stereographic=light_basis == "stereographic",
    )
    want = global_value(np.concatenate([c0, c1], -1), d[..., 0], d[..., 1], global_model, light_basis)
    _close(out[..., 0], want)


@pytest.mark.parametrize("lowest", [0.0, 0.5])
def test_within_fit_twin(twin, inputs, lowest):
    c0, _, d = inputs
    d = d.copy()
    d[::3, :, 2] *= -1  # some lights below the surface
    out = twin("within_fit", c0, light=d, lowest=lowest)
    directions, scales = within_fit(d, lowest)
    _close(out[..., :3], directions)
    _close(out[..., 3], scales)


def test_normals_twins(twin, inputs):
    c0, c1, _ = inputs
    _close(twin("cbm_normals", c0)[..., :3], cbm_normals(c0[..., :3]))
    _close(twin("normals_rgb", c0)[..., :3], normals_rgb(c0[..., :3]))
    coeffs = np.concatenate([c0, c1], -1)
    coeffs[::2, :, 0] = -np.abs(coeffs[::2, :, 0])  # rows with a0 < 0: many pixels with a PTM maximum
    np.testing.assert_allclose(
        twin("ptm_normals", coeffs[..., :4], coeffs[..., 4:])[..., :3], ptm_normals(coeffs), atol=NORMALS_ATOL
    )


def test_colour_twins(twin):
    h, w = TWIN_SHAPE
    v = np.linspace(-0.2, 1.2, h * w * 4, dtype=np.float32).reshape(h, w, 4)
    _close(twin("linear_to_srgb", v)[..., :3], colour.linear_to_srgb(v[..., :3]))
    # decode_display's sRGB branch (clipped to [0, 1] as the GLSL clamps)
    _close(twin("srgb_to_linear", v)[..., :3], colour.decode_display(np.clip(v[..., :3], 0, 1), "srgb"))
    _close(twin("heat_value", v)[..., :3], heat_value(v[..., 0]))
