"""A fit streamed band by band into its model file: the model a whole fit writes, from one band of
the photos at a time, with nothing on disk but the model file."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.cli import main
from cbm.fitting.capture.files import read_spec
from cbm.fitting.capture.load import load_spec
from cbm.fitting.core.errors import CaptureError
from cbm.fitting.formats.exr import modelfile
from cbm.fitting.formats.exr.modelfile import read_model, write_model
from cbm.fitting.formats.exr.tiled import TILE, amend_attribute
from cbm.fitting.jobs import memory
from cbm.fitting.jobs.fit_job import FitJob, fit_to_file
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.simulation.simulate import SimOptions, simulate

#: three bands of one tile's rows, the last one short
SIZE = 2 * TILE + 44


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return simulate(
        tmp_path_factory.mktemp("cap") / "cap",
        SimOptions(surface="sand", size=SIZE, n_lights=14, n_heldout=0, n_patterns=0),
    )


def _whole(spec, options: FitOptions, out):
    model, _ = fit_capture(load_spec(spec), options)
    model.meta["fit"]["scale"] = 1.0
    write_model(out, model)
    return read_model(out)


def _formats(path) -> dict[str, str]:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    inp.close()
    return {n: str(f) for n, f in zip(spec.channelnames, spec.channelformats)}


def test_a_fit_streamed_in_bands_writes_the_model_a_whole_fit_writes(capture, tmp_path, monkeypatch):
    monkeypatch.setattr(memory, "BAND_BYTES", 1)  # bands of one tile's rows
    options = FitOptions(models=("ptm", "hsh", "cbm"), progress=False)
    spec = read_spec(capture)
    said: list[str] = []
    done = fit_to_file(spec, tmp_path / "streamed.exr", FitJob(options=options), say=said.append)
    assert f"read and fitted {TILE} rows at a time" in said[-1]
    streamed, whole = read_model(tmp_path / "streamed.exr"), _whole(spec, options, tmp_path / "whole.exr")
    assert sorted(streamed.channels) == sorted(whole.channels)
    for name, values in whole.channels.items():  # at most a step of the file's 9 significant bits apart
        np.testing.assert_allclose(streamed.channels[name], values, rtol=2**-8, atol=1e-6, err_msg=name)
    for m in options.models:
        assert streamed.meta[m] == whole.meta[m]
        assert streamed.meta["errors"][m]["train_rmse"] == pytest.approx(whole.meta["errors"][m]["train_rmse"], 1e-6)
        assert done.report.rmse[m] == pytest.approx(whole.meta["errors"][m]["train_rmse"], 1e-6)
    for m in ("ptm", "hsh"):
        assert streamed.meta["fit"][m]["space"]["chosen"] == whole.meta["fit"][m]["space"]["chosen"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["streamed.exr", "whole.exr"]  # no scratch, no leftovers


def test_a_streamed_channel_too_big_for_half_floats_is_stored_in_float32(capture, tmp_path, monkeypatch):
    monkeypatch.setattr(memory, "BAND_BYTES", 1)
    spec = read_spec(capture)
    options = FitOptions(models=("ptm",), progress=False)
    whole = load_spec(spec)
    model, _ = fit_capture(whole, options)
    values = model.channels["ptm.a0"]
    # a limit that only a later band's values pass: the fit finds it there and starts again
    monkeypatch.setattr(modelfile, "HALF_LIMIT", float(np.abs(values[TILE:]).max()) * 0.999)
    assert np.abs(values[:TILE]).max() <= modelfile.HALF_LIMIT
    fit_to_file(spec, tmp_path / "streamed.exr", FitJob(options=options))
    formats = _formats(tmp_path / "streamed.exr")
    assert formats["ptm.a0"] == "float" and list(formats.values()).count("float") >= 1
    _whole(spec, options, tmp_path / "whole.exr")
    assert formats == _formats(tmp_path / "whole.exr")
    stored = read_model(tmp_path / "streamed.exr").channels["ptm.a0"]
    np.testing.assert_allclose(stored, values, rtol=2**-9)  # compact's 9 bits, of a float32 now


def test_a_photo_cut_short_stops_a_streamed_fit_naming_it_and_leaves_no_file(capture, tmp_path, monkeypatch, capsys):
    import shutil

    monkeypatch.setattr(memory, "BAND_BYTES", 1)
    folder = tmp_path / "cap"
    shutil.copytree(capture.parent, folder)
    spec = read_spec(folder / capture.name)
    photo = spec.lights[3].image
    data = photo.read_bytes()
    photo.write_bytes(data[: len(data) * 3 // 4])  # the top rows decode, the bottom ones are missing
    with pytest.raises(CaptureError, match=rf"{photo.name}: cannot decode this image; is the file complete"):
        fit_to_file(spec, tmp_path / "m.exr", FitJob(options=FitOptions(models=("ptm",), progress=False)))
    assert not [p for p in tmp_path.iterdir() if p.name != "cap"]
    assert main(["fit", str(folder / capture.name), "-o", str(tmp_path / "m.exr")]) != 0
    assert "cannot decode this image" in capsys.readouterr().err


def test_a_header_attribute_takes_a_new_text_in_its_place(tmp_path):
    from cbm.fitting.formats.exr.tiled import TiledReader, TiledWriter

    writer = TiledWriter(tmp_path / "t.exr", 4, 4, ["a"], [np.float16], {"note": "short"}, room=8)
    writer.write([np.ones((4, 4), np.float32)])
    writer.close({"note": "a longer"})
    with TiledReader(tmp_path / "t.exr") as reader:
        assert reader.attribute("note").rstrip() == "a longer"
        assert np.array_equal(reader.read()[..., 0], np.ones((4, 4)))
    with pytest.raises(ValueError, match="has 13 bytes, 14 to write"):
        amend_attribute(tmp_path / "t.exr", "note", "x" * 14)
    with pytest.raises(ValueError, match="no string attribute other"):
        amend_attribute(tmp_path / "t.exr", "other", "x")


def test_a_row_reader_gives_the_pixels_a_whole_read_gives(tmp_path):
    import cv2

    from cbm.fitting.capture.capture import CaptureSpec, LightSpec
    from cbm.fitting.capture.load import RowReader
    from cbm.fitting.core.images import read_image

    rng = np.random.default_rng(0)
    photos = {  # as OpenCV writes them: BGR(A), grey
        "alpha.png": rng.integers(0, 256, (37, 50, 4), dtype=np.uint8),
        "deep.png": rng.integers(0, 65536, (37, 50, 3), dtype=np.uint16),
        "grey.png": rng.integers(0, 256, (37, 50), dtype=np.uint8),
        "colour.jpg": rng.integers(0, 256, (37, 50, 3), dtype=np.uint8),
        "grey.jpg": rng.integers(0, 256, (37, 50), dtype=np.uint8),
    }
    for name, pixels in photos.items():
        cv2.imwrite(str(tmp_path / name), pixels)
        spec = CaptureSpec(tmp_path / "dirs.lp", (LightSpec((0.0, 0.0, 1.0), tmp_path / name),))
        with RowReader.open(spec) as reader:
            bands = [reader.read(16).images[0] for _ in range(3)]  # 16, 16 and the last 5 rows
            reader.rewind()
            again = reader.read(37).images[0]
        whole = read_image(tmp_path / name)
        assert [b.shape[0] for b in bands] == [16, 16, 5]
        assert np.array_equal(np.concatenate(bands), whole) and np.array_equal(again, whole), name


def test_photos_a_row_reader_cannot_read_as_a_whole_read_does_are_loaded_whole(tmp_path):
    import cv2

    from cbm.fitting.capture.capture import CaptureSpec, LightSpec
    from cbm.fitting.capture.load import RowReader

    pixels = np.zeros((8, 8, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "a.tif"), pixels)
    cv2.imwrite(str(tmp_path / "a.png"), pixels)
    cv2.imwrite(str(tmp_path / "b.png"), pixels.astype(np.uint16))

    def spec(*names):
        return CaptureSpec(tmp_path / "dirs.lp", tuple(LightSpec((0.0, 0.0, 1.0), tmp_path / n) for n in names))

    assert RowReader.open(spec("a.tif")) is None  # TIFF: loaded whole
    assert RowReader.open(spec("a.png", "b.png")) is None  # 8 and 16 bits: the loader says so
    assert RowReader.open(spec("a.png", "missing.png")) is None  # the loader says it is not found
