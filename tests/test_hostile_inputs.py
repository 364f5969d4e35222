"""Hostile inputs (the fuzzer's classes): each gets one ``cbm: ...`` line naming the file and the
field, exit status 2, and no output file; nothing escapes as a traceback."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from cbm.cli import main


def _fails(argv: list[str], capsys, *words: str) -> str:
    """Run ``cbm argv``: exit 2, one stderr line ``cbm: ...`` holding ``words``; returns it."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("cbm: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, (w, err)
    return err


def _photos(folder: Path, n: int = 8, size: int = 200, suffix: str = ".png") -> list[str]:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    names = []
    for i in range(n):
        name = f"img{i:02d}{suffix}"
        cv2.imwrite(str(folder / name), rng.integers(20, 200, (size, size, 3), dtype=np.uint8))
        names.append(name)
    return names


def _lights(n: int) -> list[list[float]]:
    k = np.arange(n) + 0.5
    elev, azim = np.deg2rad(30 + 50 * k / n), k * 2.4
    return np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], 1).tolist()


def _manifest(folder: Path, names: list[str], **top) -> Path:
    doc = {
        "format": "cbm-capture",
        "version": 1,
        "color_space": "srgb",
        "lights": [{"direction": d, "image": n} for d, n in zip(_lights(len(names)), names)],
        **top,
    }
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "capture.json").write_text(json.dumps(doc))
    return folder / "capture.json"


def _fit_fails(manifest: Path, tmp_path: Path, capsys, *words: str) -> str:
    out = tmp_path / "out.exr"
    err = _fails(["fit", str(manifest), "-o", str(out), "--models", "ptm"], capsys, *words)
    assert not out.exists() and not [p for p in out.parent.iterdir() if p.name.startswith(".out")]
    return err


# ---------------------------------------------------------------------------------------------- 1


@pytest.mark.parametrize(
    "data, words",
    [
        (b'{"format": "cbm-capture", "x": "\xff\xfe"}', ["not UTF-8"]),
        (b"[" * 100_000 + b"]" * 100_000, ["nested too deep"]),
        (b'{"format": "cbm-capture", "version": ' + b"7" * 5000 + b"}", ["not valid JSON"]),
    ],
    ids=["not-utf8", "deep", "5000-digits"],
)
def test_class1_unreadable_json_is_refused(tmp_path, capsys, data, words):
    (tmp_path / "cap").mkdir()
    (tmp_path / "cap" / "capture.json").write_bytes(data)
    _fit_fails(tmp_path / "cap" / "capture.json", tmp_path, capsys, str(tmp_path / "cap" / "capture.json"), *words)


# ---------------------------------------------------------------------------------------------- 2


@pytest.mark.parametrize(
    "pattern, field",
    [
        (True, "pattern"),
        ([1], "pattern"),
        ({"lit_fraction": "half"}, "pattern.lit_fraction"),
        ({"lit_fraction": {"a": 1}}, "pattern.lit_fraction"),
        ({"lit_fraction": None}, "pattern.lit_fraction"),
        ({"lit_fraction": 10**400}, "pattern.lit_fraction"),
        ({"black_level": "0"}, "pattern.black_level"),
        ({"black_level": {}}, "pattern.black_level"),
        ({"black_level": None}, "pattern.black_level"),
        ({"black_level": 10**400}, "pattern.black_level"),
    ],
)
def test_class2_pattern_of_the_wrong_type_is_refused(tmp_path, capsys, pattern, field):
    m = _manifest(tmp_path / "cap", [f"img{i}.png" for i in range(8)], pattern=pattern)
    _fit_fails(m, tmp_path, capsys, f"{m}: {field}: expected")


def test_version_true_is_not_version_1(tmp_path, capsys):
    m = _manifest(tmp_path / "cap", [f"img{i}.png" for i in range(8)], version=True)
    _fit_fails(m, tmp_path, capsys, f"{m}: version: expected")


# ---------------------------------------------------------------------------------------------- 3


@pytest.mark.parametrize(
    "light, field",
    [
        ({"image": 5}, "lights[3].image"),
        ({"image": {"a": 1}}, "lights[3].image"),
        ({"patterns": 5}, "lights[3].patterns"),
        ({"patterns": [1, 2]}, "lights[3].patterns[0]"),
        ({"patterns": [None]}, "lights[3].patterns[0]"),
    ],
)
def test_class3_non_string_image_paths_are_refused(tmp_path, capsys, light, field):
    m = _manifest(tmp_path / "cap", [f"img{i}.png" for i in range(8)])
    doc = json.loads(m.read_text())
    doc["lights"][3].update(light)
    m.write_text(json.dumps(doc))
    _fit_fails(m, tmp_path, capsys, f"{m}: {field}: expected")


# ---------------------------------------------------------------------------------------------- 4, 5


@pytest.mark.parametrize(
    "direction",
    [[0, 0, 10**400], [0.1, 0.2, 1e308], [1e200, 1e200, 1e200], [0, 1, "2"]],
    ids=["int-10^400", "1e308", "1e200x3", "string"],
)
def test_class4_5_huge_directions_in_a_manifest_are_refused(tmp_path, capsys, direction):
    m = _manifest(tmp_path / "cap", [f"img{i}.png" for i in range(8)])
    doc = json.loads(m.read_text())
    doc["lights"][2]["direction"] = direction
    m.write_text(json.dumps(doc))
    _fit_fails(m, tmp_path, capsys, f"{m}: lights[2].direction")


@pytest.mark.parametrize("xyz", ["0.1 0.2 1e308", "1e200 1e200 1e200", "0 0 1" + "0" * 400])
def test_class5_huge_directions_in_an_lp_are_refused(tmp_path, capsys, xyz):
    names = _photos(tmp_path / "cap", 8, 8)
    rows = [f"{n} {x:.6f} {y:.6f} {z:.6f}" for n, (x, y, z) in zip(names, _lights(8))]
    rows[4] = f"{names[4]} {xyz}"
    lp = tmp_path / "cap" / "lights.lp"
    lp.write_text("8\n" + "\n".join(rows) + "\n")
    err = _fit_fails(lp, tmp_path, capsys, f"{lp}:6")
    assert "light direction" in err


def test_safe_length_of_a_large_but_sane_direction():
    from cbm.fitting.capture.files import _direction

    assert np.allclose(_direction(["3e11", "0", "4e11"], "x"), (0.6, 0.0, 0.8))


# ---------------------------------------------------------------------------------------------- 6


def test_class6_image_name_too_long(tmp_path, capsys):
    names = _photos(tmp_path / "cap", 8, 8)
    names[5] = "a" * 300 + ".png"
    m = _manifest(tmp_path / "cap", names)
    _fit_fails(m, tmp_path, capsys, "too long", "lights[5]")
    rows = [f"{n} {x:.6f} {y:.6f} {z:.6f}" for n, (x, y, z) in zip(names, _lights(8))]
    lp = tmp_path / "cap" / "lights.lp"
    lp.write_text("8\n" + "\n".join(rows) + "\n")
    _fit_fails(lp, tmp_path, capsys, "too long", f"{lp}:7")


# ---------------------------------------------------------------------------------------------- 7, 8


def _png_claiming(path: Path, w: int, h: int) -> None:
    """A real 4x4 PNG whose IHDR (CRC fixed) claims ``w`` x ``h``."""
    import cv2

    data = bytearray(cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))[1].tobytes())
    assert data[12:16] == b"IHDR"
    data[16:24] = struct.pack(">II", w, h)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    path.write_bytes(bytes(data))


def _jpeg_claiming(path: Path, w: int, h: int, size: int = 200) -> None:
    """A real ``size`` x ``size`` JPEG (about 30 KB) whose SOF0 header claims ``w`` x ``h``."""
    import cv2

    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    data = bytearray(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
    i = data.index(b"\xff\xc0")
    data[i + 5 : i + 9] = struct.pack(">HH", h, w)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("first", [True, False], ids=["first-photo", "later-photo"])
def test_class7_png_header_over_2_30_pixels(tmp_path, capsys, first):
    names = _photos(tmp_path / "cap", 8, 16)
    bomb = names[0 if first else 6]
    _png_claiming(tmp_path / "cap" / bomb, 40000, 40000)
    m = _manifest(tmp_path / "cap", names)
    _fit_fails(m, tmp_path, capsys, str(tmp_path / "cap" / bomb), "header declares")


def test_class7_jpeg_header_over_2_30_pixels(tmp_path, capsys):
    names = _photos(tmp_path / "cap", 8, 16, ".jpg")
    _jpeg_claiming(tmp_path / "cap" / names[0], 40000, 40000, 16)
    m = _manifest(tmp_path / "cap", names)
    _fit_fails(m, tmp_path, capsys, names[0], "header declares")


def test_class7_opencv_limit_is_a_cbm_error(tmp_path, monkeypatch):
    """Should Pillow not know a header, OpenCV's own refusal (cv2.error) is still a CbmError."""
    from cbm.fitting.core import images
    from cbm.fitting.core.errors import CbmError

    _png_claiming(tmp_path / "x.png", 40000, 40000)
    monkeypatch.setattr(images, "image_size", lambda path: None)
    with pytest.raises(CbmError, match="x.png"):
        images.read_image(tmp_path / "x.png")


def test_class8_header_size_differs_from_the_first_photo(tmp_path, capsys):
    names = _photos(tmp_path / "cap", 8, 200, ".jpg")
    _jpeg_claiming(tmp_path / "cap" / names[3], 2000, 2000)
    m = _manifest(tmp_path / "cap", names)
    _fit_fails(m, tmp_path, capsys, names[3], "2000x2000", "200x200", "lights[3]")


def test_class8_jpeg_bomb_is_refused_before_decoding_within_500_mb(tmp_path):
    names = _photos(tmp_path / "cap", 8, 200, ".jpg")
    _jpeg_claiming(tmp_path / "cap" / names[5], 30000, 30000)
    assert (tmp_path / "cap" / names[5]).stat().st_size < 100_000
    m = _manifest(tmp_path / "cap", names)
    # the capture's loader alone, where the photo would be decoded: a fresh process's peak memory is
    # then the bomb's (cbm fit would add numba's compiler, should its kernel cache be empty)
    code = (
        "import sys\n"
        "from cbm.fitting.core.errors import CbmError\nfrom cbm.fitting.capture.load import load_capture\n"
        f"try:\n    load_capture({str(m)!r}, progress=False)\n    rc = 0\n"
        "except CbmError as exc:\n    print('cbm: ' + str(exc), file=sys.stderr)\n    rc = 2\n"
        # VmHWM: this process's own peak (ru_maxrss would include the forking parent's, on Linux)
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]\n"
        "print(rc, hwm)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    rc, peak_kb = run.stdout.split()
    assert rc == "2", run.stderr
    assert run.stderr.startswith("cbm: ") and names[5] in run.stderr and run.stderr.count("\n") == 1
    assert int(peak_kb) < 500 * 1024, f"peak {int(peak_kb) / 1024:.0f} MB"


# ---------------------------------------------------------------------------------------------- 9


def _model_file(path: Path, meta: dict | None = None, raw=None) -> Path:
    from cbm.fitting.core.images import write_exr_channels
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.models.model import PTM_CHANNELS, Model

    rng = np.random.default_rng(0)
    channels = {n: rng.uniform(0.1, 0.5, (5, 4)).astype(np.float32) for n in PTM_CHANNELS}
    if raw is not None:
        write_exr_channels(path, channels, {"cbm": raw})
    else:
        write_model(path, Model(channels, {"color_space": "srgb", **(meta or {})}))
    return path


META_CASES = {
    "softness-string": ({"cbm": {"shadow_softness": "soft"}}, "cbm.shadow_softness"),
    "cbm-not-object": ({"cbm": [1]}, "metadata: cbm: expected"),
    "ptm-file-scale": ({"ptm_file": {"format": "f", "version": "v", "scale": [1, 2, "x", 4, 5, 6]}}, "scale[2]"),
    "ptm-file-bias": ({"ptm_file": {"format": "f", "version": "v", "bias": [1, 2]}}, "ptm_file.bias"),
    "ptm-file-no-format": ({"ptm_file": {"version": "v"}}, "'format' is missing"),
    "lights": ({"lights": [[0, 0, 1], "up"]}, "lights[1]"),
    "lights-nan": ({"lights": [[0, 0, float("nan")]]}, "lights[0][2]"),
    "errors-string": ({"errors": {"ptm": {"train_rmse": "big"}}}, "errors.ptm"),
    "errors-list": ({"errors": [1]}, "errors: expected"),
    "space": ({"ptm": {"space": 3}}, "ptm.space"),
}


@pytest.mark.parametrize("case", list(META_CASES))
def test_class9_model_metadata_of_the_wrong_type(tmp_path, capsys, case):
    meta, field = META_CASES[case]
    m = _model_file(tmp_path / "m.exr", meta)
    _fails(["info", str(m)], capsys, str(m), field)
    out = tmp_path / "r.png"
    _fails(["relight", str(m), "--light", "0,0,1", "-o", str(out)], capsys, str(m), field)
    assert not out.exists()


@pytest.mark.parametrize("raw, words", [(5, "not JSON text"), ("[1, 2]", "not an object"), ("[" * 5000, "JSON")])
def test_class9_metadata_attribute_not_a_json_object(tmp_path, capsys, raw, words):
    m = _model_file(tmp_path / "m.exr", raw=raw)
    _fails(["info", str(m)], capsys, str(m), words)


def test_class9_settings_from_meta_refuse_wrong_types():
    from cbm.fitting.core.errors import CbmError
    from cbm.fitting.models.settings import CBMSettings

    for bad in ({"cbm": 5}, {"cbm": {"shadow_softness": "soft"}}, {"cbm": {"global_model": [1]}}):
        with pytest.raises(CbmError):
            CBMSettings.from_meta(bad)


def test_info_prints_errors_of_either_shape(tmp_path, capsys):
    m = _model_file(tmp_path / "m.exr", {"errors": {"ptm": 1.5, "cbm": {"train_rmse": 0.25}}})
    assert main(["info", str(m)]) == 0
    out = capsys.readouterr().out
    assert "ptm: 1.5000" in out and "train_rmse 0.2500" in out


# ---------------------------------------------------------------------------------------------- 10


def test_class10_absurd_exr_samples_are_unusable_not_fatal(tmp_path, capsys):
    """A finite but absurd EXR sample (3e38) is masked out, as a non-finite one is: the fit works."""
    from cbm.fitting.core.images import write_exr_rgb
    from cbm.fitting.formats.exr.modelfile import read_model

    folder = tmp_path / "cap"
    folder.mkdir()
    rng = np.random.default_rng(0)
    names = []
    for i in range(12):
        img = rng.uniform(0.1, 0.6, (16, 16, 3)).astype(np.float32)
        if i == 4:
            img[3, 5] = 3e38
            img[7, 2, 1] = -3e38
        write_exr_rgb(folder / f"img{i:02d}.exr", img)
        names.append(f"img{i:02d}.exr")
    m = _manifest(folder, names, color_space="linear")
    out = tmp_path / "m.exr"
    assert main(["fit", str(m), "-o", str(out)]) == 0, capsys.readouterr().err
    model = read_model(out)
    assert all(np.all(np.isfinite(v)) for v in model.channels.values())


def _outputs(tmp_path: Path, target: Path) -> list[list[str]]:
    """A command of each kind that writes ``target``."""
    names = _photos(tmp_path / "cap", 8, 8)
    rows = [f"{n} {x:.6f} {y:.6f} {z:.6f}" for n, (x, y, z) in zip(names, _lights(8))]
    lp = tmp_path / "cap" / "lights.lp"
    lp.write_text("8\n" + "\n".join(rows) + "\n")
    model = _model_file(tmp_path / "model.exr")
    return [
        ["fit", str(lp), "-o", str(target.with_suffix(".exr")), "--models", "ptm"],
        ["manifest", str(lp), "-o", str(target.with_suffix(".json"))],
        ["relight", str(model), "--light", "0,0,1", "-o", str(target.with_suffix(".png"))],
        ["export", str(model), "-o", str(target.with_suffix(".ptm"))],
    ]


def test_class10_output_under_a_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    for argv in _outputs(tmp_path, tmp_path / "afile" / "sub" / "out"):
        _fails(argv, capsys, str(tmp_path / "afile"), "is a file")
    assert (tmp_path / "afile").read_text() == "x"


def test_class10_output_is_a_folder(tmp_path, capsys):
    for argv in _outputs(tmp_path, tmp_path / "dir"):
        Path(argv[argv.index("-o") + 1]).mkdir()
        _fails(argv, capsys, argv[argv.index("-o") + 1], "is a folder")


def test_class10_output_name_too_long(tmp_path, capsys):
    for argv in _outputs(tmp_path, tmp_path / ("n" * 300)):
        _fails(argv, capsys, "too long")


def test_class10_output_not_writable_or_disk_full(tmp_path, capsys, monkeypatch):
    import errno
    import os

    from cbm.fitting.core import atomic

    argv = _outputs(tmp_path, tmp_path / "out")[1]
    for code, words in ((errno.ENOSPC, "disk full"), (errno.EACCES, "not allowed")):

        def refuse(*a, _code=code, **k):
            raise OSError(_code, os.strerror(_code), a[0] if a else None)

        monkeypatch.setattr(atomic.os, "replace", refuse)
        _fails(argv, capsys, argv[-1], words)
    assert not Path(argv[-1]).exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_os_errors_from_any_command_are_one_line(capsys, monkeypatch):
    import errno

    from cbm.cli import COMMANDS

    def boom(args):
        raise IsADirectoryError(errno.EISDIR, "Is a directory", "/some/where")

    import dataclasses

    monkeypatch.setitem(COMMANDS, "info", dataclasses.replace(COMMANDS["info"], run=boom))
    _fails(["info", "x.exr"], capsys, "/some/where: is a folder")


# ---------------------------------------------------------------------------------------------- .ptm


@pytest.mark.parametrize("scale", ["1e39", "1e30000"])
def test_ptm_with_absurd_scale_is_refused(tmp_path, capsys, scale):
    from cbm.fitting.formats.ptm.ptmfile import FORMAT_LRGB, PTMFile, write_ptm

    h, w = 4, 5
    rng = np.random.default_rng(0)
    ptm = PTMFile(
        FORMAT_LRGB,
        rng.integers(0, 255, (h, w, 6), dtype=np.uint8),
        np.full(6, 0.5),
        np.full(6, 100.0),
        rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
        "PTM_1.2",
    )
    write_ptm(tmp_path / "x.ptm", ptm)
    data = (tmp_path / "x.ptm").read_bytes()
    lines = data.split(b"\n", 6)
    i = next(k for k, ln in enumerate(lines) if ln.split()[:1] == [b"0.5"])
    lines[i] = b" ".join([scale.encode()] + lines[i].split()[1:])
    (tmp_path / "x.ptm").write_bytes(b"\n".join(lines))
    out = tmp_path / "m.exr"
    _fails(["import", str(tmp_path / "x.ptm"), "-o", str(out)], capsys, str(tmp_path / "x.ptm"), "scale 0")
    assert not out.exists()


def _tiff_claiming(path: Path, w: int, h: int) -> None:
    """A real 4x4 TIFF whose ImageWidth / ImageLength tags claim ``w`` x ``h``."""
    from PIL import Image

    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(path)
    data = bytearray(path.read_bytes())
    assert data[:4] == b"II*\x00"
    ifd = struct.unpack_from("<I", data, 4)[0]
    for k in range(struct.unpack_from("<H", data, ifd)[0]):
        at = ifd + 2 + 12 * k
        tag, kind = struct.unpack_from("<HH", data, at)
        if tag in (256, 257):
            struct.pack_into("<H" if kind == 3 else "<I", data, at + 8, w if tag == 256 else h)
    path.write_bytes(bytes(data))


def test_class7_tiff_header_over_2_30_pixels(tmp_path, capsys):
    names = _photos(tmp_path / "cap", 8, 16, ".tif")
    _tiff_claiming(tmp_path / "cap" / names[2], 40000, 40000)
    m = _manifest(tmp_path / "cap", names)
    _fit_fails(m, tmp_path, capsys, names[2], "header declares", "lights[2]")


@pytest.mark.parametrize("value", [np.nan, np.inf, 3e38])
def test_model_with_non_finite_or_absurd_coefficients_is_refused(tmp_path, capsys, value):
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.models.model import PTM_CHANNELS, Model

    channels = {n: np.full((5, 4), 0.25, np.float32) for n in PTM_CHANNELS}
    channels["ptm.a3"][2, 1] = value
    write_model(tmp_path / "m.exr", Model(channels, {"color_space": "srgb"}))
    out = tmp_path / "r.png"
    _fails(["relight", str(tmp_path / "m.exr"), "--light", "0,0,1", "-o", str(out)], capsys, "ptm.a3", "(1, 2)")
    assert not out.exists()


def test_exr_photo_header_over_the_budget(tmp_path, capsys, monkeypatch):
    from cbm.fitting.core import images

    folder = tmp_path / "cap"
    folder.mkdir()
    names = []
    for i in range(8):
        images.write_exr_rgb(folder / f"img{i}.exr", np.full((16, 16, 3), 0.3, np.float32))
        names.append(f"img{i}.exr")
    images.write_exr_rgb(folder / "img3.exr", np.full((16, 20, 3), 0.3, np.float32))
    m = _manifest(folder, names, color_space="linear")
    _fit_fails(m, tmp_path, capsys, "img3.exr", "20x16", "16x16", "lights[3]")
    monkeypatch.setattr(images, "MAX_PIXELS", 100)
    _fit_fails(m, tmp_path, capsys, "img0.exr", "16x16 pixels, more than 100")


def test_imported_rti_files_with_absurd_coefficients_are_refused(tmp_path, capsys):
    """A relight folder whose scale is 1e300 (or an .rti whose is) would import as infinities."""
    import json

    from cbm.fitting.formats.relight.display_relight import export_relight
    from cbm.fitting.formats.relight.relight import write_relight
    from cbm.fitting.formats.rti.rtifile import quantise, write_rti
    from cbm.fitting.models.model import Model, hsh_channels

    rng = np.random.default_rng(0)
    coeffs = rng.normal(0, 0.05, (6, 7, 3, 9))
    coeffs[..., 0] += 1.0
    model = Model({n: coeffs[..., k // 9, k % 9].astype(np.float32) for k, n in enumerate(hsh_channels(9))},
                  {"color_space": "linear"})  # fmt: skip
    rf, _ = export_relight(model, "hsh")
    write_relight(tmp_path / "web", rf)
    info = json.loads((tmp_path / "web" / "info.json").read_text())
    info["materials"][0]["scale"][0] = 1e300
    (tmp_path / "web" / "info.json").write_text(json.dumps(info))
    assert main(["info", str(tmp_path / "web")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"cbm: {tmp_path / 'web'}: channel hsh.R.c0 holds inf") and "\n" not in err
    rti = quantise(coeffs)
    write_rti(tmp_path / "a.rti", rti)
    data = bytearray((tmp_path / "a.rti").read_bytes())
    at = data.index(np.float32(rti.scale[0]).tobytes())  # the first term's scale
    data[at : at + 4] = np.float32(3e38).tobytes()
    (tmp_path / "b.rti").write_bytes(bytes(data))
    assert main(["info", str(tmp_path / "b.rti")]) == 2
    assert "must be finite and at most" in capsys.readouterr().err


def test_relight_quality_of_1e400_is_ignored_not_fatal(tmp_path):
    """Found by the fuzzer: info.json's "quality": 1e400 parses as inf, and int(inf) raised."""
    from cbm.fitting.formats.relight.display_relight import export_relight
    from cbm.fitting.formats.relight.relight import read_relight, write_relight
    from cbm.fitting.models.model import Model, hsh_channels

    coeffs = np.zeros((4, 5, 3, 9))
    coeffs[..., 0] = 1.0
    model = Model({n: coeffs[..., k // 9, k % 9].astype(np.float32) for k, n in enumerate(hsh_channels(9))},
                  {"color_space": "linear"})  # fmt: skip
    write_relight(tmp_path / "web", export_relight(model, "hsh")[0])
    info = tmp_path / "web" / "info.json"
    text = info.read_text()
    assert '"quality"' in text
    import re

    info.write_text(re.sub(r'"quality":\s*[0-9.]+', '"quality": 1e400', text))
    assert read_relight(tmp_path / "web").quality is None
