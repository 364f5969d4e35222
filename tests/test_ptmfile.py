""".ptm files: hand-made files read to the coefficients the format says, written files read back
within the quantisation step, imported models render as RTIViewer does, damaged files fail with one
line, normal maps follow R = x right, G = y up, B = z toward the camera, and the real capture goes
model -> .ptm -> model within quantisation."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.cli import main
from cbm.fitting.core.images import read_exr_rgb, read_image
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import read_model, write_model
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.formats.ptm import display_ptm as dp
from cbm.fitting.formats.ptm import ptmfile as pf
from cbm.fitting.models.model import CBM_CHANNELS, PTM_CHANNELS, Model
from cbm.fitting.models.reference import exposure_to_uint8, render_ptm

SCALE = [0.5, 1.0, 2.0, 0.25, 1.5, 1.0]
BIAS = [10, 20, 30, 40, 50, 0]


def _header(
    fmt: str, w: int, h: int, version: str = "PTM_1.2", size: str | None = None, nl: str = "\n", scale=SCALE, bias=BIAS
) -> bytes:
    size = size if size is not None else f"{w}{nl}{h}"
    lines = [version, fmt, size, " ".join(str(s) for s in scale), " ".join(str(b) for b in bias)]
    return (nl.join(lines) + nl).encode()


def _pixels(h: int, w: int, k: int, seed: int) -> list[list[list[int]]]:
    """[row from the top][x][k] bytes: distinct per pixel, so a flipped read shows."""
    return [[[(40 * y + 7 * x + 3 * i + seed) % 256 for i in range(k)] for x in range(w)] for y in range(h)]


def _bottom_up(rows) -> bytes:
    return bytes(v for row in reversed(rows) for px in row for v in px)


def _expected(coef) -> np.ndarray:
    return (np.array(coef, np.float64) - BIAS) * SCALE


def _lrgb_file(h=3, w=2, version="PTM_1.2", **kw) -> tuple[bytes, list, list]:
    coef, rgb = _pixels(h, w, 6, 1), _pixels(h, w, 3, 100)
    if version == "PTM_1.1":  # 9 bytes a pixel: a0..a5, R, G, B
        payload = _bottom_up([[c + r for c, r in zip(crow, rrow)] for crow, rrow in zip(coef, rgb)])
    else:  # all coefficients, then all RGB
        payload = _bottom_up(coef) + _bottom_up(rgb)
    return _header(pf.FORMAT_LRGB, w, h, version, **kw) + payload, coef, rgb


@pytest.mark.parametrize(
    "version, kw",
    [
        ("PTM_1.2", {}),
        ("PTM_1.2", {"size": "2 3", "nl": " \r\n"}),  # size on one line, CRLF, trailing blanks
        ("PTM_1.1", {}),
    ],
)
def test_hand_made_lrgb_reads_to_its_coefficients(tmp_path, version, kw):
    data, coef, rgb = _lrgb_file(version=version, **kw)
    path = tmp_path / "hand.ptm"
    path.write_bytes(data)
    ptm = pf.read_ptm(path)
    assert ptm.format == pf.FORMAT_LRGB and ptm.version == version and ptm.shape == (3, 2)
    np.testing.assert_allclose(ptm.coeffs, _expected(coef), rtol=0, atol=1e-6)
    assert ptm.coeffs[0, 1, 3] == (40 * 0 + 7 * 1 + 3 * 3 + 1 - 40) * 0.25  # top row, right pixel, a3
    np.testing.assert_array_equal(ptm.rgb, np.array(rgb, np.uint8))
    np.testing.assert_array_equal(ptm.scale, SCALE)
    np.testing.assert_array_equal(ptm.bias, BIAS)


def test_hand_made_rgb_reads_to_its_coefficients(tmp_path):
    h, w = 2, 3
    chans = [_pixels(h, w, 6, seed) for seed in (0, 50, 150)]
    path = tmp_path / "rgb.ptm"
    path.write_bytes(_header(pf.FORMAT_RGB, w, h) + b"".join(_bottom_up(c) for c in chans))
    ptm = pf.read_ptm(path)
    assert ptm.format == pf.FORMAT_RGB and ptm.rgb is None
    assert ptm.coeffs.shape == (h, w, 3, 6)
    for c in range(3):
        np.testing.assert_allclose(ptm.coeffs[:, :, c], _expected(chans[c]), rtol=0, atol=1e-6)


def test_imported_lrgb_renders_exactly_as_rtiviewer(tmp_path):
    """RTIViewer: out_c = clip(P(lu, lv) * rgb_c / 255, 0, 255), P in 0-255 units, no linearisation."""
    data, coef, rgb = _lrgb_file(h=4, w=5)
    path = tmp_path / "hand.ptm"
    path.write_bytes(data)
    model = dp.read_ptm_model(path)
    assert model.models == ["ptm"] and model.meta["ptm_space"] == "display" and model.color_space == "linear"
    a = _expected(coef)
    for d in [(0.0, 0.0, 1.0), (0.6, -0.3, 0.74), (-0.5, 0.7, 0.5)]:
        light = make_light(d)
        lu, lv = light.uv
        poly = (
            a[..., 0] * lu * lu
            + a[..., 1] * lv * lv
            + a[..., 2] * lu * lv
            + a[..., 3] * lu
            + a[..., 4] * lv
            + a[..., 5]
        )
        want = np.clip(poly[..., None] * np.array(rgb) / 255.0, 0, 255)
        got = exposure_to_uint8(render_ptm(model, [light]), 1.0, model.color_space)
        np.testing.assert_allclose(render_ptm(model, [light]).clip(0, 1) * 255, want, atol=1e-3)
        assert np.abs(got.astype(int) - np.round(want)).max() <= 1


def test_rgb_file_stays_rgb_and_renders_as_rtiviewer(tmp_path):
    """An RGB file keeps its three polynomials (no refit): renders are RTIViewer's to float rounding,
    and it is written back byte for byte; as LRGB it is refitted, with the error reported."""
    rng = np.random.default_rng(3)
    h, w = 6, 5
    poly = [
        np.stack(
            [
                rng.uniform(-60, -10, (h, w)),
                rng.uniform(-60, -10, (h, w)),
                rng.uniform(-20, 20, (h, w)),
                rng.uniform(-40, 40, (h, w)),
                rng.uniform(-40, 40, (h, w)),
                rng.uniform(120, 220, (h, w)),
            ],
            -1,
        )
        for _ in range(3)
    ]
    coeffs = np.stack(poly, axis=2)  # three unrelated polynomials: no LRGB holds them
    q = pf.quantise(coeffs)
    ptm = pf.PTMFile(pf.FORMAT_RGB, q.codes, q.scale, q.bias)
    pf.write_ptm(tmp_path / "rgb.ptm", ptm)
    model = dp.read_ptm_model(tmp_path / "rgb.ptm")
    assert model.ptm_form == "rgb" and "errors" not in model.meta
    for d in dp.check_directions():
        light = make_light(d)
        got = render_ptm(model, [light]).clip(0, 1) * 255
        assert np.abs(got - ptm.display(*light.uv)).max() < 1e-3
    again, report = dp.export_ptm(model, pf.FORMAT_RGB)
    assert report.fit is None  # copied
    np.testing.assert_array_equal(again.coef_bytes, ptm.coef_bytes)
    lrgb, report = dp.export_ptm(model, pf.FORMAT_LRGB)
    assert lrgb.format == pf.FORMAT_LRGB and report.fit is not None and report.fit.rms > 0.5


@pytest.mark.parametrize("fmt", [pf.FORMAT_LRGB, pf.FORMAT_RGB])
def test_written_file_reads_back_within_half_a_step(tmp_path, fmt):
    rng = np.random.default_rng(1)
    shape = (7, 9, 6) if fmt == pf.FORMAT_LRGB else (7, 9, 3, 6)
    coeffs = rng.normal(0, 50, shape) + np.array([0, 0, 0, 0, 0, 150.0])
    coeffs[..., 2] = 3.0  # a constant coefficient
    q = pf.quantise(coeffs)
    rgb = rng.integers(0, 256, (7, 9, 3), dtype=np.uint8) if fmt == pf.FORMAT_LRGB else None
    ptm = pf.PTMFile(fmt, q.codes, q.scale, q.bias, rgb)
    pf.write_ptm(tmp_path / "w.ptm", ptm)
    back = pf.read_ptm(tmp_path / "w.ptm")
    np.testing.assert_array_equal(back.coef_bytes, q.codes)
    np.testing.assert_array_equal(back.scale, q.scale)
    np.testing.assert_array_equal(back.bias, q.bias)
    if rgb is not None:
        np.testing.assert_array_equal(back.rgb, rgb)
    assert np.all(np.abs(back.coeffs - coeffs) <= q.scale / 2 * (1 + 1e-5) + 1e-6)


def _display_model(h: int = 8, w: int = 10, seed: int = 0) -> Model:
    """A display-space PTM model whose chroma already peaks at 1 (what export writes as is)."""
    rng = np.random.default_rng(seed)
    a = np.stack(
        [
            rng.uniform(-0.4, -0.1, (h, w)),
            rng.uniform(-0.4, -0.1, (h, w)),
            rng.uniform(-0.1, 0.1, (h, w)),
            rng.uniform(-0.2, 0.2, (h, w)),
            rng.uniform(-0.2, 0.2, (h, w)),
            rng.uniform(0.5, 0.9, (h, w)),
        ],
        -1,
    )
    chroma = rng.uniform(0.2, 1.0, (h, w, 3))
    chroma /= chroma.max(axis=-1, keepdims=True)
    planes = [a[..., i] for i in range(6)] + [chroma[..., i] for i in range(3)]
    channels = {n: p.astype(np.float32) for n, p in zip(PTM_CHANNELS, planes)}
    return Model(channels, {"color_space": "linear", "ptm_space": "display"})


def test_model_written_as_ptm_reads_back_within_the_quantisation_step(tmp_path):
    model = _display_model()
    write_model(tmp_path / "m.exr", model, "float32")
    assert main(["export", str(tmp_path / "m.exr"), "-o", str(tmp_path / "m.ptm")]) == 0
    ptm = pf.read_ptm(tmp_path / "m.ptm")
    back = load_any_model(tmp_path / "m.ptm")
    for i, name in enumerate(PTM_CHANNELS[:6]):
        step = ptm.scale[i] / 255.0  # one byte, in the model's 0..1 units
        assert np.abs(back.channels[name] - model.channels[name]).max() <= step / 2 * (1 + 1e-4)
    for name in PTM_CHANNELS[6:]:
        assert np.abs(back.channels[name] - model.channels[name]).max() <= 0.5 / 255 + 1e-6
    # and an imported file goes out again byte for byte
    assert main(["import", str(tmp_path / "m.ptm"), "-o", str(tmp_path / "back.exr")]) == 0
    assert read_model(tmp_path / "back.exr").meta["ptm_space"] == "display"
    assert main(["export", str(tmp_path / "back.exr"), "-o", str(tmp_path / "again.ptm")]) == 0
    assert (tmp_path / "again.ptm").read_bytes() == (tmp_path / "m.ptm").read_bytes()


# --------------------------------------------------------------------------------------------------
# damaged files

_GOOD_LRGB = _lrgb_file()[0]
_HEAD = _header(pf.FORMAT_LRGB, 2, 3)

BAD_FILES = {
    "empty": (b"", "no version line"),
    "not_ptm": (b"P6\n2 3\n255\n" + bytes(18), "not a PTM file"),
    "version": (b"PTM_1.9\n" + _GOOD_LRGB[8:], "PTM version 'PTM_1.9'"),
    "truncated_header": (b"PTM_1.2\nPTM_FORMAT_LRGB\n2\n3\n0.5 1 2", "truncated"),
    "truncated_payload": (_GOOD_LRGB[:-5], "truncated"),
    "too_long": (_GOOD_LRGB + b"\0\0", "too long"),
    "lum": (_header("PTM_FORMAT_LUM", 2, 3) + bytes(48), "PTM_FORMAT_LUM"),
    "jpeg": (_header("PTM_FORMAT_JPEG_LRGB", 2, 3) + bytes(48), "JPEG"),
    "unknown": (_header("PTM_FORMAT_XYZ", 2, 3) + bytes(54), "unknown PTM format"),
    "word_size": (_header(pf.FORMAT_LRGB, 2, 3, size="two 3") + bytes(54), "width is 'two'"),
    "fraction_size": (_header(pf.FORMAT_LRGB, 2, 3, size="2.5 3") + bytes(54), "not a whole number"),
    "zero_size": (_header(pf.FORMAT_LRGB, 0, 3) + bytes(54), "must be positive"),
    "nan_scale": (_header(pf.FORMAT_LRGB, 2, 3, scale=[0.5, "nan", 1, 1, 1, 1]) + bytes(54), "scale 1"),
    "seven_biases": (_header(pf.FORMAT_LRGB, 2, 3, bias=BIAS + [7]) + bytes(54), "more than 6 biases"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_damaged_file_gives_one_line_and_exit_2(tmp_path, capsys, name):
    data, words = BAD_FILES[name]
    path = tmp_path / f"{name}.ptm"
    path.write_bytes(data)
    out = tmp_path / "out.exr"
    for argv in (
        ["import", str(path), "-o", str(out)],
        ["info", str(path)],
        ["relight", str(path), "--light", "0,0,1", "-o", str(tmp_path / "r.png")],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"cbm: {path}: ") and "\n" not in err and words in err, err
    assert not out.exists() and not (tmp_path / "r.png").exists()


def test_export_arguments_are_checked_before_anything_is_written(tmp_path, capsys):
    write_model(tmp_path / "m.exr", _display_model())
    m = str(tmp_path / "m.exr")
    assert main(["export", m]) == 2 and "say what to write" in capsys.readouterr().err
    assert main(["export", m, "-o", str(tmp_path / "x.png")]) == 2 and ".ptm" in capsys.readouterr().err
    assert main(["export", m, "-o", str(tmp_path / "x.ptm"), "--normals", str(tmp_path / "n.jpg")]) == 2
    assert main(["export", m, "--normals", str(tmp_path / "n.png"), "--normals-from", "cbm"]) == 2
    assert "no CBM" in capsys.readouterr().err
    assert main(["import", str(tmp_path / "missing.ptm"), "-o", str(tmp_path / "o.exr")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.exr"]


# --------------------------------------------------------------------------------------------------
# normal maps


def _tilted(h: int = 4, w: int = 3) -> tuple[Model, np.ndarray]:
    """A PTM peaking at light (lu0, lv0) = n_xy: top half tilted right and up, bottom half left."""
    n = np.zeros((h, w, 3))
    n[: h // 2] = (0.3, 0.45, np.sqrt(1 - 0.3**2 - 0.45**2))
    n[h // 2 :] = (-0.6, 0.1, np.sqrt(1 - 0.6**2 - 0.1**2))
    # L = 1 - (lu - nx)^2 - (lv - ny)^2 = -lu^2 - lv^2 + 2 nx lu + 2 ny lv + 1 - nx^2 - ny^2
    a = np.stack(
        [
            -np.ones((h, w)),
            -np.ones((h, w)),
            np.zeros((h, w)),
            2 * n[..., 0],
            2 * n[..., 1],
            1 - n[..., 0] ** 2 - n[..., 1] ** 2,
        ],
        -1,
    )
    planes = [a[..., i] for i in range(6)] + [np.ones((h, w))] * 3
    return Model({k: v.astype(np.float32) for k, v in zip(PTM_CHANNELS, planes)}, {"color_space": "srgb"}), n


def test_normal_map_convention(tmp_path):
    model, n = _tilted()
    write_model(tmp_path / "t.exr", model, "float32")
    assert main(["export", str(tmp_path / "t.exr"), "--normals", str(tmp_path / "n.png")]) == 0
    png = read_image(tmp_path / "n.png")
    assert png.dtype == np.uint8
    assert tuple(png[0, 0]) == (166, 185, 235)  # round(((0.3, 0.45, 0.841) + 1) / 2 * 255), top row
    assert tuple(png[-1, -1]) == (51, 140, 229)  # (-0.6, 0.1, 0.794), bottom row
    assert main(["export", str(tmp_path / "t.exr"), "--normals", str(tmp_path / "n.exr")]) == 0
    np.testing.assert_allclose(read_exr_rgb(tmp_path / "n.exr"), n, atol=1e-5)


def test_cbm_normal_map_from_the_direct_term(tmp_path):
    h, w = 2, 2
    channels = {name: np.zeros((h, w), np.float32) for name in CBM_CHANNELS}
    channels["cbm.direct.alpha"][:] = 0.3 * 0.5  # albedo 0.5 times n = (0.3, -0.5, 0.812)
    channels["cbm.direct.beta"][:] = -0.5 * 0.5
    channels["cbm.direct.gamma"][:] = np.sqrt(1 - 0.3**2 - 0.5**2) * 0.5
    write_model(tmp_path / "c.exr", Model(channels, {"color_space": "srgb"}))
    assert main(["export", str(tmp_path / "c.exr"), "--normals", str(tmp_path / "n.png"), "--normals-from", "cbm"]) == 0
    assert tuple(read_image(tmp_path / "n.png")[0, 0]) == (166, 64, 231)


# --------------------------------------------------------------------------------------------------
# the real capture, and the GPU


@pytest.fixture(scope="module")
def real_model(tmp_path_factory, real_capture):
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.models.ptm import fit_ptm

    cap = load_capture(real_capture, scale=0.5, progress=False)
    model = Model(fit_ptm(cap, progress=False).channels(), {"color_space": cap.color_space})
    path = tmp_path_factory.mktemp("real") / "icon.exr"
    write_model(path, model)
    return cap, model, path


def test_real_capture_model_to_ptm_and_back(real_model, tmp_path, capsys):
    cap, model, path = real_model
    ptm_path, back_path = tmp_path / "icon.ptm", tmp_path / "back.exr"
    assert main(["export", str(path), "-o", str(ptm_path)]) == 0
    printed = capsys.readouterr().out
    assert "quantisation" in printed and "display-space fit" in printed
    assert main(["import", str(ptm_path), "-o", str(back_path)]) == 0
    back = read_model(back_path)
    # the display-space PTM before quantisation, as export fitted it
    dirs = dp.sample_directions()
    fit = dp.fit_display(dp.model_bands(model, "ptm", dirs), dirs, model.shape, pf.FORMAT_LRGB)
    assert fit.error.rms < 10.0  # the biquadratic in display space against sRGB(linear PTM); measured 8.5
    for d in dp.check_directions():
        light = make_light(d)
        want = np.round(pf.display_value(fit.coeffs, fit.chroma, *light.uv)).astype(int)
        got = exposure_to_uint8(render_ptm(back, [light]), 1.0, back.color_space).astype(int)
        diff = np.abs(got - want)
        assert diff.max() <= 3 and np.sqrt(np.mean(diff**2.0)) < 1.0, (d, diff.max())
    # straight from the photos: a better display-space fit than through the linear model
    direct, report = dp.export_ptm(cap)
    assert report.render.max <= 3.0 and report.fit.rms < 25.0


def test_ptm_file_on_the_gpu_matches_the_numpy_renderer(cli_ctx, tmp_path):
    data, _, _ = _lrgb_file(h=6, w=8)
    path = tmp_path / "g.ptm"
    path.write_bytes(data)
    light = "0.4,-0.3,0.87"
    assert main(["render", str(path), "-o", str(tmp_path / "gpu.png"), "--light", light]) == 0
    assert main(["relight", str(path), "-o", str(tmp_path / "cpu.png"), "--light", light]) == 0
    gpu, cpu = read_image(tmp_path / "gpu.png").astype(int), read_image(tmp_path / "cpu.png").astype(int)
    assert gpu.shape == cpu.shape == (6, 8, 3)
    assert np.abs(gpu - cpu).max() <= 1
