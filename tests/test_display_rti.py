"""HSH .rti files as models: imported ones render as RTIViewer shows them (its zenith limit
included), go out again byte for byte, and any model exports as an .rti; files are recognised by
their content, not their name."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from cbm.cli import main
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.loader import load_any_model, sniff
from cbm.fitting.formats.rti.display_rti import RTIVIEWER_MAX_ZENITH, export_rti
from cbm.fitting.formats.rti.rtifile import quantise, read_rti, write_rti
from cbm.fitting.models import basis
from cbm.fitting.models.reference import render_hsh


def _rtiviewer_pixel(coeffs: np.ndarray, light) -> np.ndarray:
    """RTIViewer's HSH pixel, written from its source: theta = min(acos(lz), pi/2 - 0.04), phi =
    atan2(ly, lx), each channel sum(c h) * 255 cut to a byte."""
    lx, ly, lz = np.asarray(light, float) / np.linalg.norm(light)
    theta, phi = min(np.arccos(lz), np.pi / 2 - 0.04), np.arctan2(ly, lx)
    h = basis.hsh(np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), coeffs.shape[-1])
    return np.clip(np.trunc(coeffs.astype(np.float64) @ h * 255), 0, 255)


@pytest.fixture
def rti_file(tmp_path):
    rng = np.random.default_rng(4)
    coeffs = rng.normal(0, 0.05, (11, 13, 3, 9))
    coeffs[..., 0] += 1.1  # mid-grey with some relief
    path = tmp_path / "a.rti"
    write_rti(path, quantise(coeffs))
    return path


@pytest.mark.parametrize("light", [(0.5, 0.5, 0.707), (-0.3, 0.2, 0.93), (0.99, 0.0, 0.05)])
def test_imported_rti_renders_as_rtiviewer(rti_file, light):
    model = load_any_model(rti_file)
    assert model.models == ["hsh"] and model.meta["hsh"]["max_zenith"] == RTIVIEWER_MAX_ZENITH
    got = np.round(np.clip(render_hsh(model, [make_light(light)]), 0, 1) * 255)
    want = _rtiviewer_pixel(read_rti(rti_file).coeffs, light)
    assert np.abs(got - want).max() <= 1  # our rounding against its truncation


def test_rti_round_trips_through_import_and_export(rti_file, tmp_path, capsys):
    assert main(["import", str(rti_file), "-o", str(tmp_path / "m.exr")]) == 0
    assert "HSH of 9 terms per colour" in capsys.readouterr().out
    assert main(["export", str(tmp_path / "m.exr"), "-o", str(tmp_path / "b.rti")]) == 0
    assert "copied" in capsys.readouterr().out
    assert (tmp_path / "b.rti").read_bytes() == rti_file.read_bytes()


def test_a_fitted_model_exports_as_rti(tmp_path, hemisphere_lights):
    from cbm.fitting.models.model import Model, hsh_channels

    rng = np.random.default_rng(11)
    coeffs = rng.normal(0, 0.04, (9, 12, 3, 9))
    coeffs[..., 0] += 0.9
    channels = {n: coeffs[..., k // 9, k % 9].astype(np.float32) for k, n in enumerate(hsh_channels(9))}
    model = Model(channels, {"color_space": "linear"})  # display values are the radiance: an HSH fits exactly
    rti, report = export_rti(model, 9, "hsh")
    assert rti.terms == 9 and report.fit is not None and report.fit.rms < 0.05
    assert report.render.max < 1.5  # quantisation: within a level and a half at the check lights
    back = load_any_model_from(tmp_path, rti)
    for d in hemisphere_lights(5):  # the .rti shows what the model shows
        light = make_light(d)
        want = np.clip(render_hsh(model, [light]), 0, 1) * 255
        got = np.clip(render_hsh(back, [light]), 0, 1) * 255
        assert np.abs(got - want).max() < 1.5


def load_any_model_from(folder, rti):
    path = folder / "x.rti"
    write_rti(path, rti)
    return load_any_model(path)


def test_files_are_recognised_by_content(rti_file, tmp_path):
    odd = tmp_path / "scan.dat"
    shutil.copy(rti_file, odd)
    assert sniff(odd) == "rti" and load_any_model(odd).models == ["hsh"]
    text = tmp_path / "notes.dat"
    text.write_text("hello\n")
    with pytest.raises(CbmError, match=r"notes\.dat: not a file cbm reads \(it starts with 'hello"):
        load_any_model(text)
    web = tmp_path / "web"
    web.mkdir()
    (web / "info.json").write_text("{}")
    assert sniff(web) == "relight"


def test_a_photo_or_binary_file_opened_as_a_model_is_named_in_words_never_raw_bytes(tmp_path):
    """A JPEG dropped on the viewer is called a JPEG image, with what to do with photos; a file of
    unknown bytes shows them in hex, not as replacement characters."""
    from PIL import Image

    photo = tmp_path / "IMG_0001.jpg"
    Image.fromarray(np.full((8, 8, 3), 128, np.uint8)).save(photo)
    with pytest.raises(CbmError) as err:
        load_any_model(photo)
    words = str(err.value)
    assert words.startswith(f"{photo}: a JPEG image, not a model (to relight photos, open their capture")
    assert "\\x" not in words and "\ufffd" not in words and "JFIF" not in words
    blob = tmp_path / "blob.bin"
    blob.write_bytes(bytes([0, 1, 2, 250, 251]) + b"x" * 20)
    with pytest.raises(CbmError, match=r"blob\.bin: not a file cbm reads \(it starts with bytes 00 01 02 fa fb 78"):
        load_any_model(blob)
    with pytest.raises(CbmError, match="missing: file not found"):
        sniff(tmp_path / "missing")
