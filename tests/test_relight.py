"""relight / OpenLIME web folders: written and read back, imported as models that render as relight
does (checked against relight's C++ formulas written out here), exported from models and captures,
and every malformed folder refused with one line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cbm.cli import main
from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import write_model
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.formats.relight import relight as relight_io
from cbm.fitting.formats.relight.display_relight import export_relight, read_relight_model, relight_to_model
from cbm.fitting.formats.relight.relight import (
    RelightFile,
    quantise_basis,
    quantise_planes,
    read_relight,
    write_relight,
)
from cbm.fitting.models.model import PTM_RGB_CHANNELS, Model, hsh_channels
from cbm.fitting.models.rbf import fit_rbf
from cbm.fitting.models.reference import render

H, W = 24, 32
LIGHTS = [(0.0, 0.0, 1.0), (0.5, 0.5, 0.707), (-0.6, 0.2, 0.77), (0.1, -0.8, 0.59)]


def _smooth(rng, n: int, lo: float, hi: float, colour: bool = False) -> np.ndarray:
    """(H, W, n) smooth fields in [lo, hi] (low frequencies: JPEG keeps them within a level or two);
    ``colour``: each three alike (R, G, B of one term, as in real planes), which YCbCr JPEGs keep best."""
    y, x = np.mgrid[0:H, 0:W] / np.array([H, W])[:, None, None]
    out = np.empty((H, W, n))
    for k in range(n):
        fx, fy, ph = rng.uniform(0.3, 1.5), rng.uniform(0.3, 1.5), rng.uniform(0, 6.3)
        out[..., k] = 0.5 + 0.5 * np.sin(2 * np.pi * (fx * x + fy * y) + ph)
    if colour:
        shared = np.repeat(out[..., 0::3], 3, axis=-1)[..., :n]
        out = 0.8 * shared + 0.2 * out
    return lo + (hi - lo) * out


def _unit(d) -> np.ndarray:
    d = np.asarray(d, np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _lights(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    k = np.arange(n) + 0.5
    el = np.deg2rad(25 + 60 * k / n + rng.uniform(-2, 2, n))
    az = k * np.pi * (3 - np.sqrt(5))
    return np.round(np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1), 6)


def _relight_file(kind: str, space: str, n: int, seed: int = 0) -> RelightFile:
    rng = np.random.default_rng(seed)
    planes = np.round(_smooth(rng, n, 20, 235, colour=space == "rgb")).astype(np.uint8)
    scale = np.round(rng.uniform(0.5, 3.0, n), 5)
    bias = np.round(rng.uniform(0.0, 0.6, n), 5)
    if kind != "rbf":
        if space == "lrgb":
            scale[:3], bias[:3] = 1.0, 0.0
        return RelightFile(kind, space, planes, scale, bias, _lights(12, seed))
    lights = _lights(12, seed)
    basis = rng.integers(40, 215, (n + 1, 12, 3)).astype(np.uint8)
    rng_ = np.round(rng.uniform(300, 900, n), 3)
    return RelightFile(kind, space, planes, scale, bias, lights, 0.3, rng_, basis, 95)


CASES = [("ptm", "rgb", 18), ("ptm", "rgb", 9), ("ptm", "lrgb", 9), ("hsh", "rgb", 27), ("rbf", "mrgb", 9)]


@pytest.mark.parametrize("kind, space, n", CASES)
def test_write_read_round_trip(tmp_path, kind, space, n):
    rf = _relight_file(kind, space, n)
    write_relight(tmp_path / "web", rf)
    assert sorted(p.name for p in (tmp_path / "web").iterdir()) == ["info.json"] + [
        f"plane_{j}.jpg" for j in range((n + 2) // 3)
    ]
    back = read_relight(tmp_path / "web" / "info.json")
    assert (back.type, back.colorspace, back.nplanes, back.shape) == (kind, space, n, (H, W))
    np.testing.assert_array_equal(back.scale, rf.scale)
    np.testing.assert_array_equal(back.bias, rf.bias)
    np.testing.assert_array_equal(back.lights, rf.lights)
    if kind == "rbf":
        assert back.sigma == rf.sigma
        np.testing.assert_array_equal(back.range, rf.range)
        np.testing.assert_array_equal(back.basis, rf.basis)
    d = back.planes.astype(int) - rf.planes
    assert np.abs(d).max() <= 10 and np.abs(d).mean() < 1.0  # JPEG at quality 95, 4:4:4
    with Image.open(tmp_path / "web" / "plane_0.jpg") as im:  # no chroma subsampling
        assert im.format == "JPEG" and im.layer[0][1:3] == im.layer[1][1:3] == (1, 1)


@pytest.mark.parametrize("kind, space, n", CASES)
def test_an_imported_folder_goes_out_with_its_planes(kind, space, n):
    rf = _relight_file(kind, space, n)
    model = relight_to_model(rf, "web")
    out, report = export_relight(model, kind)
    assert "copied" in report.lines()[1]
    assert (out.type, out.colorspace, out.nplanes) == (kind, space, n)
    np.testing.assert_array_equal(out.planes, rf.planes)
    np.testing.assert_allclose(out.scale, rf.scale, rtol=1e-12)
    np.testing.assert_allclose(out.bias, rf.bias, rtol=1e-12)
    if kind == "rbf":
        np.testing.assert_array_equal(out.basis, rf.basis)
        np.testing.assert_allclose(out.range, rf.range, rtol=1e-12)


# --------------------------------------------------------------------------------------------------
# relight's C++ rendering (src/rti.cpp), written out independently: 0..255, cut to a byte


def _cpp_dequantise(b, scale, bias):
    return 255.0 * (b / 255.0 - bias) * scale


def _cpp_ptm_weights(lx, ly, n):
    return [1.0, lx, ly, lx * lx, lx * ly, ly * ly][:n]


def _cpp_hsh_weights(lx, ly):
    lz = math.sqrt(1 - lx * lx - ly * ly)
    phi = math.atan2(ly, lx)
    phi = phi + 2 * math.pi if phi < 0 else phi
    theta = min(math.acos(lz), math.pi / 2 - 0.01)
    ct, cp = math.cos(theta), math.cos(phi)
    ct2, s = ct * ct, math.sqrt(ct - ct * ct)
    sq, pi = math.sqrt, math.pi
    return [
        1 / sq(2 * pi),
        sq(6 / pi) * cp * s,
        sq(3 / (2 * pi)) * (-1 + 2 * ct),
        sq(6 / pi) * s * math.sin(phi),
        sq(30 / pi) * math.cos(2 * phi) * (-ct + ct2),
        sq(30 / pi) * cp * (-1 + 2 * ct) * s,
        sq(5 / (2 * pi)) * (1 - 6 * ct + 6 * ct2),
        sq(30 / pi) * (-1 + 2 * ct) * s * math.sin(phi),
        sq(30 / pi) * (-ct + ct2) * math.sin(2 * phi),
    ]


def _cpp_render(info: dict, planes: np.ndarray, basis: np.ndarray | None, light) -> np.ndarray:
    lx, ly = (float(v) for v in _unit(light)[:2])
    m = info["materials"][0]
    n = info["nplanes"]
    c = np.stack(
        [_cpp_dequantise(planes[..., p].astype(np.float64), m["scale"][p], m["bias"][p]) for p in range(n)], -1
    )
    out = np.zeros(planes.shape[:2] + (3,))
    if info["type"] == "bilinear":  # OpenLIME's BLN.lightWeights: the basis on a grid, bilinearly
        r = info["resolution"]
        lz = math.sqrt(max(0.0, 1 - lx * lx - ly * ly))
        s = abs(lx) + abs(ly) + abs(lz)
        x, y = ((lx + ly) / s + 1) / 2 * (r - 1), ((ly - lx) / s + 1) / 2 * (r - 1)
        sx, sy = min(r - 2, max(0, math.floor(x))), min(r - 2, max(0, math.floor(y)))
        dx, dy = x - sx, y - sy
        b = basis.astype(np.float64)
        vals = np.concatenate([b[:1], (b[1:] - 127.0) / np.asarray(m["range"])[:, None, None]])  # (P + 1, r r, 3)
        lw = sum(
            k * vals[:, (sx + cx) + (sy + cy) * r]
            for cx, cy, k in (
                (0, 0, (1 - dx) * (1 - dy)),
                (1, 0, dx * (1 - dy)),
                (0, 1, (1 - dx) * dy),
                (1, 1, dx * dy),
            )
        )
        out[:] = lw[0]
        for p in range(n):
            out += c[..., p : p + 1] * lw[p + 1]
    elif info["type"] == "rbf":
        lights = np.asarray(info["lights"], np.float64).reshape(-1, 3)
        nl = np.array([lx, ly, math.sqrt(1 - lx * lx - ly * ly)])
        w = np.exp(-np.sum((nl - lights) ** 2, 1) / info["sigma"] ** 2)
        w /= w.sum()
        w = np.where(w > 0.001, w, 0.0)
        w /= w.sum()
        b = basis.astype(np.float64)
        vals = np.concatenate([b[:1], (b[1:] - 127.0) / np.asarray(m["range"])[:, None, None]])
        lw = np.einsum("i,pik->pk", w, vals)
        out[:] = lw[0]
        for p in range(n):
            out += c[..., p : p + 1] * lw[p + 1]
    elif info["colorspace"] == "lrgb":
        lw = _cpp_ptm_weights(lx, ly, n - 3)
        lum = sum(lw[p - 3] * c[..., p] for p in range(3, n)) / 255.0
        out = lum[..., None] * planes[..., :3]
    else:
        lw = _cpp_ptm_weights(lx, ly, n // 3) if info["type"] == "ptm" else _cpp_hsh_weights(lx, ly)
        for k in range(3):
            out[..., k] = sum(lw[p // 3] * c[..., p] for p in range(k, n, 3))
    return np.clip(np.trunc(out), 0, 255)


def _hand_made(folder: Path, info: dict, planes: np.ndarray) -> np.ndarray:
    """Write ``info`` and ``planes`` as a relight folder by hand (Pillow, quality 100); the planes as decoded."""
    folder.mkdir()
    (folder / "info.json").write_text(json.dumps(info))
    decoded = np.empty_like(planes)
    for j in range((planes.shape[2] + 2) // 3):
        img = np.zeros(planes.shape[:2] + (3,), np.uint8)
        part = planes[..., 3 * j : 3 * j + 3]
        img[..., : part.shape[2]] = part
        Image.fromarray(img).save(folder / f"plane_{j}.jpg", quality=100)
        k = part.shape[2]
        decoded[..., 3 * j : 3 * j + k] = np.asarray(Image.open(folder / f"plane_{j}.jpg"))[..., :k]
    return decoded


def _info(kind, space, n, scale, bias, material=None, **more):
    doc = {"width": 10, "height": 7, "format": "jpg", "type": kind, "colorspace": space, "nplanes": n}
    return {**doc, "materials": [{"scale": scale, "bias": bias, **(material or {})}], **more}


def _hand_made_cases():
    rng = np.random.default_rng(7)
    planes9 = rng.integers(60, 200, (7, 10, 9)).astype(np.uint8)
    planes27 = rng.integers(60, 200, (7, 10, 27)).astype(np.uint8)
    lights = [0.0, 0.0, 1.0, 0.6, 0.0, 0.8, 0.0, 0.6, 0.8, -0.6, 0.0, 0.8]
    basis = rng.integers(30, 225, (4, 4, 3)).astype(np.uint8)
    lrgb = _info("ptm", "lrgb", 6, [1, 1, 1, 1.4, 0.8, 0.8], [0, 0, 0, 0.1, 0.5, 0.5])
    rbf = _info(
        "rbf", "mrgb", 3, [2.0, 1.5, 1.0], [0.5] * 3, {"range": [400.0, 350.0, 500.0]}, sigma=0.4, lights=lights
    )
    rbf["basis"] = basis.reshape(-1).tolist()
    grid = rng.integers(30, 225, (4, 9, 3)).astype(np.uint8)
    bilinear = _info("bilinear", "mrgb", 3, [2.0, 1.5, 1.0], [0.5] * 3, {"range": [400.0, 350.0, 500.0]}, resolution=3)
    bilinear["basis"] = grid.reshape(-1).tolist()
    return {
        "ptm-rgb": (_info("ptm", "rgb", 9, [1.3] * 9, [0.3] * 9), planes9, None),
        "ptm-lrgb": (lrgb, planes9[..., :6], None),
        "hsh": (_info("hsh", "rgb", 27, [0.9] * 27, [0.05] * 3 + [0.5] * 24), planes27, None),
        "rbf": (rbf, planes9[..., :3], basis),
        "bilinear": (bilinear, planes9[..., 3:6], grid),
    }


@pytest.mark.parametrize("case", ["ptm-rgb", "ptm-lrgb", "hsh", "rbf", "bilinear"])
@pytest.mark.parametrize("light", [(0.0, 0.0, 1.0), (0.4, -0.3, 0.866), (-0.5, 0.5, 0.707), (0.999, 0.0, 0.045)])
def test_a_hand_made_folder_renders_as_relight(tmp_path, case, light):
    info, planes, basis = _hand_made_cases()[case]
    decoded = _hand_made(tmp_path / case, info, planes)
    model = load_any_model(tmp_path / case)
    which = {"bilinear": "rbf"}.get(info["type"], info["type"])  # relight's bilinear: an RBF on a grid
    assert model.color_space == "linear" and model.models == [which]
    got = np.round(np.clip(render(model, which, [make_light(light)]), 0, 1) * 255)
    want = _cpp_render(info, decoded, basis, light)
    assert np.abs(got - want).max() <= 1  # our rounding against relight's truncation


def test_a_bilinear_folder_goes_out_as_an_rbf_fitted_to_its_renders(tmp_path):
    """relight's rbf type weights its lights by a Gaussian, not the bilinear grid: an imported
    bilinear folder is not copied as an rbf but refitted to its renders, which it then follows."""
    info, planes, _ = _hand_made_cases()["bilinear"]
    _hand_made(tmp_path / "bln", info, planes)
    model = load_any_model(tmp_path / "bln")
    out, report = export_relight(model, "rbf")
    assert out.type == "rbf" and "copied" not in report.lines()[1]
    write_relight(tmp_path / "web", out)
    back = load_any_model(tmp_path / "web")
    # relight's Gaussian weights average the lights around one (not an exact interpolation): a few
    # levels off where the hand-made grid's random nodes differ; its nodes copied as lights: tens
    for light in [(0.0, 0.0, 1.0), (0.4, -0.3, 0.866), (-0.5, 0.5, 0.707), (0.2, 0.6, 0.77)]:
        a, b = (np.clip(render(m, "rbf", [make_light(light)]), 0, 1) * 255 for m in (model, back))
        assert np.abs(a - b).mean() < 6.0, light


def test_an_old_rbf_folder_reads_its_basis_from_materials_bin(tmp_path):
    info, planes, basis = _hand_made_cases()["rbf"]
    del info["basis"]
    decoded = _hand_made(tmp_path / "old", info, planes)
    basis.tofile(tmp_path / "old" / "materials.bin")
    rf = read_relight(tmp_path / "old")
    np.testing.assert_array_equal(rf.basis, basis)
    model = read_relight_model(tmp_path / "old")
    got = np.round(np.clip(render(model, "rbf", [make_light((0.3, 0.1, 0.95))]), 0, 1) * 255)
    assert np.abs(got - _cpp_render(info, decoded, basis, (0.3, 0.1, 0.95))).max() <= 1


# --------------------------------------------------------------------------------------------------
# export: what the folder shows is what the source shows


def _rgb_ptm_model(seed=1) -> Model:
    rng = np.random.default_rng(seed)
    c = _smooth(rng, 18, -0.08, 0.08, colour=True).reshape(H, W, 6, 3).swapaxes(-1, -2)
    c[..., 5] = _smooth(rng, 3, 0.45, 0.6, colour=True)  # a5: the constant term
    channels = {name: c[..., k // 6, k % 6].astype(np.float32) for k, name in enumerate(PTM_RGB_CHANNELS)}
    return Model(channels, {"color_space": "linear"})  # display values are the radiance


def _hsh_model(seed=2) -> Model:
    rng = np.random.default_rng(seed)
    c = _smooth(rng, 27, -0.04, 0.04, colour=True).reshape(H, W, 9, 3).swapaxes(-1, -2)
    c[..., 0] = _smooth(rng, 3, 1.1, 1.4, colour=True)
    channels = {name: c[..., k // 9, k % 9].astype(np.float32) for k, name in enumerate(hsh_channels(9))}
    return Model(channels, {"color_space": "linear"})


def _capture(seed=3, n=16) -> Capture:
    rng = np.random.default_rng(seed)
    dirs = _lights(n, seed)
    albedo = _smooth(rng, 3, 0.3, 0.8)
    tilt = _smooth(rng, 2, -0.3, 0.3)
    normal = _unit(np.concatenate([tilt, np.ones((H, W, 1))], -1))
    shade = np.clip(np.einsum("hwc,nc->nhw", normal, dirs), 0, None)
    rgb = 0.9 * shade[..., None] * albedo + 0.05
    spec = CaptureSpec(Path("<test>"), tuple(LightSpec(tuple(d), None) for d in dirs), color_space="linear")
    return Capture(spec, rgb.astype(np.float32))


def _folder_model(tmp_path, rf) -> Model:
    write_relight(tmp_path / "out", rf)
    return load_any_model(tmp_path / "out")


@pytest.mark.parametrize("which", ["ptm", "hsh"])
def test_exported_ptm_and_hsh_render_like_their_source(tmp_path, which):
    source = _rgb_ptm_model() if which == "ptm" else _hsh_model()
    rf, report = export_relight(source, which)
    assert (rf.type, rf.nplanes) == (which, 18 if which == "ptm" else 27)
    assert report.fit.rms < 0.1 and report.render.rms < 1.0
    back = _folder_model(tmp_path, rf)
    for d in LIGHTS:
        light = make_light(d)
        want = np.clip(render(source, which, [light]), 0, 1) * 255
        got = np.clip(render(back, which, [light]), 0, 1) * 255
        assert np.abs(got - want).max() < 4 and np.sqrt(np.mean((got - want) ** 2)) < 1.0


def test_an_exported_rbf_renders_like_its_source_at_its_lights(tmp_path):
    capture = _capture()
    fit = fit_rbf(capture, planes=12, progress=False)
    source = Model(fit.channels(), {"color_space": "linear", "rbf": fit.basis.meta()})
    rf, report = export_relight(source, "rbf", 12)
    assert rf.nplanes == 12 and len(rf.lights) == capture.n_lights and "samples" in report.samples
    back = _folder_model(tmp_path, rf)
    assert back.rbf_planes == 12 and back.meta["rbf_space"] == "display"
    for d in capture.directions[::3]:
        light = make_light(d)
        want = np.clip(render(source, "rbf", [light]), 0, 1) * 255
        got = np.clip(render(back, "rbf", [light]), 0, 1) * 255
        # the few pixels beyond a plane's 0.25 % / 99.75 % quantiles are clipped, as relight does
        assert np.abs(got - want).max() < 6 and np.sqrt(np.mean((got - want) ** 2)) < 1.0


def test_a_capture_exports_as_an_rbf_of_its_photos(tmp_path):
    capture = _capture(n=12)
    rf, report = export_relight(capture, "rbf", 36)  # every component: the photos themselves
    assert report.fit.max < 0.01
    back = _folder_model(tmp_path, rf)
    lights = np.asarray(back.meta["rbf"]["lights"])
    for i in (0, 5, 11):  # relight's weighted average of the photos at a capture light
        w = np.exp(-np.sum((lights - lights[i]) ** 2, 1) / 0.125**2)
        w /= w.sum()
        w = np.where(w > 0.001, w, 0)
        want = np.einsum("n,nhwc->hwc", w / w.sum(), capture.stack) * 255
        got = np.clip(render(back, "rbf", [make_light(lights[i])]), 0, 1) * 255
        assert np.abs(got - want).max() < 6 and np.sqrt(np.mean((got - want) ** 2)) < 1.0


def test_a_model_exports_an_rbf_of_another_models_renders():
    rf, report = export_relight(_rgb_ptm_model(), "rbf", 9)
    assert rf.nplanes == 9 and "PTM renders at 100 lights" in report.samples and report.fit.rms < 2.0
    with pytest.raises(CbmError, match="a multiple of 3; not 10"):
        export_relight(_rgb_ptm_model(), "rbf", 10)


# --------------------------------------------------------------------------------------------------
# the command line


def test_cli_exports_a_relight_folder_that_the_other_commands_read(tmp_path, capsys):
    write_model(tmp_path / "m.exr", _hsh_model())
    web = tmp_path / "web"
    assert main(["export", str(tmp_path / "m.exr"), "--format", "relight", "-o", str(web)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {web}/ (relight hsh/rgb, 27 planes" in out and "quantisation and JPEG" in out
    assert main(["info", str(web)]) == 0 and "models hsh" in capsys.readouterr().out
    png = tmp_path / "lit.png"
    assert main(["relight", str(web), "--model", "hsh", "--light", "0.3,0.2,0.93", "-o", str(png)]) == 0
    assert png.is_file()
    assert main(["import", str(web), "-o", str(tmp_path / "back.exr")]) == 0
    assert "HSH (rgb, 27 planes) from a relight folder" in capsys.readouterr().out
    # again over the folder it wrote: refused unless --force, then replaced whole
    again = ["export", str(tmp_path / "m.exr"), "--format", "relight", "--model", "ptm", "-o", str(web)]
    assert main(again) == 2 and "exists; give --force" in capsys.readouterr().err
    assert read_relight(web).type == "hsh"
    assert main([*again, "--force"]) == 0
    assert read_relight(web).type == "ptm" and not (web / "plane_6.jpg").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["-o", "x.ptm"], "--format relight writes a folder"),
        (["-o", "web", "--model", "cbm"], "holds a PTM, HSH or RBF basis"),
        (["-o", "web", "--model", "hsh", "--rbf-planes", "9"], "--rbf-planes is for --model rbf"),
    ],
)
def test_cli_usage_errors(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    write_model(tmp_path / "m.exr", _hsh_model())
    assert main(["export", "m.exr", "--format", "relight", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cbm: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "web").exists()


def test_a_failed_export_leaves_no_folder(tmp_path, capsys, monkeypatch):
    write_model(tmp_path / "m.exr", _hsh_model())
    # a non-empty folder that is not a relight folder is refused, even with --force, and left as it was
    keep = tmp_path / "photos"
    keep.mkdir()
    (keep / "a.jpg").write_bytes(b"x")
    assert main(["export", str(tmp_path / "m.exr"), "--format", "relight", "-o", str(keep), "--force"]) == 2
    assert "holds no info.json" in capsys.readouterr().err and [p.name for p in keep.iterdir()] == ["a.jpg"]
    # a write that fails half way leaves neither the folder nor its temporary sibling
    calls = []

    def failing(img, colorspace, quality):
        calls.append(1)
        if len(calls) > 2:
            raise CbmError("disk full (simulated)")
        return real(img, colorspace, quality)

    real = relight_io._encode_jpeg
    monkeypatch.setattr(relight_io, "_encode_jpeg", failing)
    assert main(["export", str(tmp_path / "m.exr"), "--format", "relight", "-o", str(tmp_path / "web")]) == 2
    assert "disk full" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.exr", "photos"]
    # ... and an existing relight folder stays whole
    monkeypatch.setattr(relight_io, "_encode_jpeg", real)
    rf = _relight_file("ptm", "rgb", 18)
    write_relight(tmp_path / "web", rf)
    before = {p.name: p.read_bytes() for p in (tmp_path / "web").iterdir()}
    calls.clear()
    monkeypatch.setattr(relight_io, "_encode_jpeg", failing)
    with pytest.raises(CbmError, match="disk full"):
        write_relight(tmp_path / "web", _relight_file("hsh", "rgb", 27))
    assert {p.name: p.read_bytes() for p in (tmp_path / "web").iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.exr", "photos", "web"]


# --------------------------------------------------------------------------------------------------
# malformed folders: one line each


def _good_info(tmp_path) -> Path:
    write_relight(tmp_path / "web", _relight_file("rbf", "mrgb", 6))
    return tmp_path / "web"


def _edit(folder: Path, **changes):
    doc = json.loads((folder / "info.json").read_text())
    for k, v in changes.items():
        if v is None:
            doc.pop(k, None)
        else:
            doc[k] = v
    (folder / "info.json").write_text(json.dumps(doc))


def _material(folder: Path, **changes):
    doc = json.loads((folder / "info.json").read_text())
    doc["materials"][0].update(changes)
    (folder / "info.json").write_text(json.dumps(doc))


def _claim_size(folder: Path, w: int, h: int):
    """Make each plane's JPEG header claim w x h (its SOF0 segment), its data unchanged."""
    for p in folder.glob("plane_*.jpg"):
        data = bytearray(p.read_bytes())
        at = data.index(b"\xff\xc0")
        data[at + 5 : at + 9] = h.to_bytes(2, "big") + w.to_bytes(2, "big")
        p.write_bytes(bytes(data))


MALFORMED = {
    "not json": (lambda f: (f / "info.json").write_text("{'width': 3"), "not valid JSON"),
    "a list": (lambda f: (f / "info.json").write_text("[1, 2]"), "holds a JSON list, not an object"),
    "bilinear without a grid": (lambda f: _edit(f, type="bilinear"), "'resolution' is missing"),
    "sh": (lambda f: _edit(f, type="sh"), "'sh' (spherical harmonics)"),
    "unknown type": (lambda f: _edit(f, type="nurbs"), "type 'nurbs' is not a relight type"),
    "mycc": (lambda f: _edit(f, colorspace="mycc", yccplanes=[2, 2, 2]), "colorspace 'mycc' (YCoCg planes)"),
    "ycc": (lambda f: _edit(f, type="ptm", colorspace="ycc"), "colorspace 'ycc' (YCbCr planes)"),
    "rbf in rgb": (lambda f: _edit(f, colorspace="rgb"), "a rbf in colorspace 'rgb' is not read"),
    "png planes": (lambda f: _edit(f, format="png"), 'planes in format "png"'),
    "deepzoom of a jpeg": (
        lambda f: ((f / "plane_0.jpg").rename(f / "plane_0.dzi"), (f / "plane_0_files").mkdir()),
        "plane_0.dzi: no Format; not a Deep Zoom descriptor (.dzi)",
    ),
    "itarzoom of nothing": (
        lambda f: ((f / "plane_0.jpg").unlink(), (f / "planes.tzi").write_text("{}")),
        "planes.tzi: 'offsets' is not a list of whole numbers",
    ),
    "iip": (
        lambda f: (f / "plane_0.jpg").rename(f / "plane_0.tif"),
        "a tiled layout, IIP (tiled TIFF) (plane_0.tif), with no plane_0.jpg",
    ),
    "no planes": (lambda f: (f / "plane_0.jpg").unlink(), "no plane_0.jpg"),
    "missing plane": (lambda f: (f / "plane_1.jpg").unlink(), "plane_1.jpg: missing"),
    "width string": (lambda f: _edit(f, width="32"), "'width' is \"32\", not a whole number"),
    "absurd width": (lambda f: _edit(f, width=10**9), "'width' is 1000000000, outside 1..65500"),
    "plane size": (lambda f: _edit(f, width=33), "plane_0.jpg: 32x24, but info.json says 33x24"),
    "absurd nplanes": (lambda f: _edit(f, nplanes=10**9), "'nplanes' is 1000000000, outside"),
    "nplanes": (lambda f: _edit(f, nplanes=60), "a rbf/mrgb of 60 planes; cbm reads 1 to 48"),
    "two materials": (lambda f: _edit(f, materials=[{}, {}]), "2 materials; cbm reads files with one"),
    "short scale": (lambda f: _material(f, scale=[1.0, 2.0]), "materials scale holds 2 values for 6 planes"),
    "nan bias": (lambda f: _material(f, bias=[0.1] * 5 + ["x"]), "materials bias holds values that are not numbers"),
    "no range": (lambda f: _material(f, range=None), "materials range is missing"),
    "no sigma": (lambda f: _edit(f, sigma=None), "'sigma' is missing, not a positive number"),
    "lights": (lambda f: _edit(f, lights=[0.0, 0.0]), "not a flat list of x, y, z triples"),
    "no basis": (lambda f: _edit(f, basis=None), "an rbf with no basis: no 'basis' in info.json and no materials.bin"),
    "short basis": (lambda f: _edit(f, basis=[1, 2, 3]), "'basis' is 3 values; 7 planes x 12 lights x 3 is 252"),
    "basis range": (lambda f: _edit(f, basis=[300] * 252), "'basis' holds values outside 0..255"),
    "materials.bin": (
        lambda f: (_edit(f, basis=None), (f / "materials.bin").write_bytes(bytes(500))),
        "materials.bin holds 500 bytes; 7 planes x 12 lights x 3 is 252",
    ),
    "not a jpeg": (
        lambda f: Image.new("RGB", (32, 24)).save(f / "plane_1.jpg", format="PNG"),
        "plane_1.jpg: a PNG image, not a JPEG",
    ),
    "grey jpeg": (lambda f: Image.new("L", (32, 24)).save(f / "plane_1.jpg"), "a L JPEG; relight planes are RGB"),
    "lying jpeg": (
        lambda f: (_claim_size(f, 9000, 9000), _edit(f, width=9000, height=9000)),
        "cannot hold a 9000x9000",
    ),
    "truncated": (
        lambda f: (f / "plane_1.jpg").write_bytes((f / "plane_1.jpg").read_bytes()[:400]),
        "plane_1.jpg: ",
    ),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_folder_is_refused_in_one_line(tmp_path, capsys, case):
    folder = _good_info(tmp_path)
    damage, message = MALFORMED[case]
    damage(folder)
    assert main(["info", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cbm: {folder}") and message in err and err.count("\n") == 1, err


def test_quantisation_is_relights(tmp_path):
    rng = np.random.default_rng(5)
    c = rng.normal(0, 300, (50, 40, 4))
    q, scale, bias = quantise_planes(c)
    lo, hi = np.quantile(c[..., 0], [0.0025, 0.9975])
    assert scale[0] == pytest.approx((hi - lo) / 255) and bias[0] == pytest.approx(-lo / (hi - lo))
    inside = (c[..., 0] >= lo) & (c[..., 0] <= hi)
    back = (q[..., 0] - 255 * bias[0]) * scale[0]
    assert np.abs(back - c[..., 0])[inside].max() <= scale[0] / 2 + 1e-9
    comps = _unit(rng.normal(size=(3, 36))).reshape(3, 12, 3)
    b, r = quantise_basis(rng.uniform(0, 255, (12, 3)), comps)
    np.testing.assert_allclose(r, 127 / np.abs(comps.reshape(3, -1)).max(axis=1))
    assert b[1:].min() >= 0 and b[1:].max() <= 254
