"""Capture loading: formats, decoding, saturation masks, and one-line errors for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbm.fitting.capture.files import read_spec
from cbm.fitting.capture.load import load_capture
from cbm.fitting.core import colour
from cbm.fitting.core.errors import CaptureError, CbmError
from cbm.fitting.core.images import write_exr_rgb, write_png
from cbm.fitting.core.lights import make_light


def _imgs(n, h=6, w=5, dtype=np.uint8, seed=0):
    rng = np.random.default_rng(seed)
    top = np.iinfo(dtype).max
    return [rng.integers(1, top - 1, (h, w, 3), endpoint=True).astype(dtype) for _ in range(n)]


def test_lp_variants_parse_the_same(tmp_path, hemisphere_lights, write_lp):
    dirs = hemisphere_lights(3)
    names = ["a b.png", "c.png", "d.png"]  # a file name with a space
    for img, name in zip(_imgs(3), names):
        write_png(tmp_path / name, img)
    plain = read_spec(write_lp(tmp_path / "plain.lp", names, dirs))
    nocount = read_spec(write_lp(tmp_path / "nocount.lp", names, dirs, count=False))
    tabs = tmp_path / "tabs.lp"
    tabs.write_text("3\r\n" + "".join(f"{n}\t{d[0]}\t{d[1]}\t{d[2]}   \r\n\r\n" for n, d in zip(names, dirs)))
    for spec in (plain, nocount, read_spec(tabs)):
        assert [l.image.name for l in spec.lights] == names
        np.testing.assert_allclose(spec.directions, dirs, atol=1e-8)


def test_lp_directions_are_normalised(tmp_path, write_lp):
    write_png(tmp_path / "a.png", _imgs(1)[0])
    spec = read_spec(write_lp(tmp_path / "l.lp", ["a.png"], np.array([[0.0, 0.0, 5.0]])))
    np.testing.assert_allclose(spec.directions, [[0, 0, 1]])


def test_srgb_8bit_decodes_to_linear(make_capture, hemisphere_lights):
    imgs = _imgs(6)
    cap = load_capture(make_capture(imgs, hemisphere_lights(6)))
    t = cap.tile(0, 6)
    assert cap.stack.dtype == np.uint8  # kept in its stored type until tiles are decoded
    np.testing.assert_allclose(t.full[2], colour.srgb_to_linear(imgs[2] / 255.0), rtol=1e-6)


def test_16bit_png_keeps_full_depth(make_capture, hemisphere_lights):
    imgs = _imgs(6, dtype=np.uint16)
    cap = load_capture(make_capture(imgs, hemisphere_lights(6)))
    assert cap.stack.dtype == np.uint16
    np.testing.assert_array_equal(cap.stack[3], imgs[3])


def test_jpeg_tiff_and_exr_load(tmp_path, hemisphere_lights, write_lp):
    from PIL import Image

    dirs = hemisphere_lights(3)
    yy, xx = np.mgrid[0:16, 0:16]
    img = np.stack([xx * 12, yy * 12, 100 + xx + yy], axis=-1).astype(np.uint8)  # smooth: JPEG keeps it
    Image.fromarray(img).save(tmp_path / "a.jpg", quality=95)
    Image.fromarray(img).save(tmp_path / "b.tif")
    Image.fromarray(img).save(tmp_path / "c.jpeg", quality=95)
    cap = load_capture(write_lp(tmp_path / "l.lp", ["a.jpg", "b.tif", "c.jpeg"], dirs))
    np.testing.assert_array_equal(cap.stack[1], img)
    assert np.abs(cap.stack[0].astype(int) - img).mean() < 3
    lin = np.random.default_rng(1).random((4, 5, 3)).astype(np.float32)
    for i in range(3):
        write_exr_rgb(tmp_path / f"e{i}.exr", lin * (i + 1))
    cap = load_capture(write_lp(tmp_path / "e.lp", [f"e{i}.exr" for i in range(3)], dirs))
    np.testing.assert_array_equal(cap.tile(0, 4).full[1], lin * 2)


def test_saturated_samples_are_masked(make_capture, hemisphere_lights):
    imgs = _imgs(6)
    imgs[4][1, 2] = (255, 10, 10)  # one clipped channel is enough
    cap = load_capture(make_capture(imgs, hemisphere_lights(6)))
    valid = cap.tile(0, 6).valid
    assert not valid[4, 1, 2] and valid.sum() == valid.size - 1


def test_scale_downsamples_and_keeps_saturation(make_capture, hemisphere_lights):
    imgs = _imgs(6, 8, 8)
    imgs[0][0, 0] = 255
    cap = load_capture(make_capture(imgs, hemisphere_lights(6)), scale=0.5)
    assert cap.shape == (4, 4)
    assert not cap.tile(0, 4).valid[0, 0, 0]


def test_manifest_with_patterns(tmp_path, hemisphere_lights):
    dirs = hemisphere_lights(2)
    lights = []
    rng = np.random.default_rng(0)
    for i, d in enumerate(dirs):
        pats = []
        for k in range(3):
            write_png(tmp_path / f"p{i}{k}.png", rng.integers(0, 200, (4, 4, 3)).astype(np.uint8))
            pats.append(f"p{i}{k}.png")
        lights.append({"direction": list(d), "patterns": pats})
    (tmp_path / "capture.json").write_text(json.dumps({"format": "cbm-capture", "version": 1, "lights": lights}))
    cap = load_capture(tmp_path)  # a folder holding capture.json
    assert cap.has_patterns and cap.images is None
    stored = np.stack(
        [
            np.stack([np.asarray(__import__("PIL.Image").Image.open(tmp_path / f"p{i}{k}.png")) for k in range(3)])
            for i in range(2)
        ]
    )
    np.testing.assert_array_equal(cap.pattern_max, stored.max(axis=1))
    np.testing.assert_array_equal(cap.pattern_min, stored.min(axis=1))


def test_real_capture_loads(real_capture):
    cap = load_capture(real_capture)
    assert cap.n_lights == 72 and cap.shape == (395, 402) and cap.stack.dtype == np.uint8
    assert np.all(cap.directions[:, 2] > 0)


# ---- errors: one line, naming the file, nothing else -----------------------------------------


def _error(path, **kw) -> str:
    with pytest.raises(CaptureError) as info:
        load_capture(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_error_missing_image(make_capture, hemisphere_lights):
    lp = make_capture(_imgs(3), hemisphere_lights(3))
    (lp.parent / "img01.png").unlink()
    msg = _error(lp)
    assert "img01.png" in msg and "not found" in msg and "lights.lp:3" in msg


def test_error_unreadable_image(make_capture, hemisphere_lights):
    lp = make_capture(_imgs(3), hemisphere_lights(3))
    (lp.parent / "img02.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    assert "img02.png" in _error(lp) and "cannot decode" in _error(lp)


def test_error_sizes_differ(make_capture, hemisphere_lights):
    imgs = _imgs(3)
    imgs[2] = _imgs(1, 7, 5)[0]
    msg = _error(make_capture(imgs, hemisphere_lights(3)))
    assert "img02.png" in msg and "5x7" in msg and "5x6" in msg


def test_error_count_mismatch(tmp_path, hemisphere_lights, write_lp):
    for i, img in enumerate(_imgs(3)):
        write_png(tmp_path / f"{i}.png", img)
    lp = write_lp(tmp_path / "l.lp", ["0.png", "1.png", "2.png"], hemisphere_lights(3))
    lp.write_text("4\n" + lp.read_text().split("\n", 1)[1])
    assert "says 4 lights but 3" in _error(lp)


@pytest.mark.parametrize(
    "bad,words",
    [((0, 0, 0), "zero"), ((np.nan, 0, 1), "NaN"), ((0.5, 0.5, -0.1), "z <= 0"), ((0.6, 0.8, 0.0), "z <= 0")],
)
def test_error_bad_direction(tmp_path, bad, words, write_lp):
    write_png(tmp_path / "a.png", _imgs(1)[0])
    lp = write_lp(tmp_path / "l.lp", ["a.png"], np.array([bad], dtype=float))
    msg = _error(lp)
    assert words in msg and "l.lp:2" in msg


def test_a_direction_too_short_to_normalise_is_refused_and_a_tiny_normal_one_is_unit(tmp_path):
    """[1e-320, 0, 1e-320] (subnormal components) would normalise to a length of 1.0002: refused as a
    zero direction is; [1e-300, 0, 1e-300] is a direction like any other and comes out unit."""
    write_png(tmp_path / "a.png", _imgs(1)[0])

    def manifest(direction):
        (tmp_path / "capture.json").write_text(
            json.dumps({"format": "cbm-capture", "version": 1, "lights": [{"direction": direction, "image": "a.png"}]})
        )
        return tmp_path / "capture.json"

    assert "too short to normalise" in _error(manifest([1e-320, 0, 1e-320]))
    d = np.asarray(read_spec(manifest([1e-300, 0, 1e-300])).lights[0].direction)
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-15) and d[0] == pytest.approx(d[2])
    with pytest.raises(CbmError, match="long enough to normalise"):
        make_light([1e-320, 0.0, 1e-320])
    assert np.linalg.norm(make_light([3e-300, 0.0, 4e-300]).direction) == pytest.approx(1.0, abs=1e-15)


def test_error_one_pattern(tmp_path):
    write_png(tmp_path / "p.png", _imgs(1)[0])
    (tmp_path / "capture.json").write_text(
        json.dumps({"format": "cbm-capture", "version": 1, "lights": [{"direction": [0, 0, 1], "patterns": ["p.png"]}]})
    )
    assert "K >= 2" in _error(tmp_path / "capture.json")


def test_error_too_few_lights_for_model(make_capture, hemisphere_lights):
    from cbm.fitting.models.ptm import fit_ptm

    cap = load_capture(make_capture(_imgs(4), hemisphere_lights(4)))
    with pytest.raises(CaptureError, match="4 lights, but PTM has 6 unknowns"):
        fit_ptm(cap)


def test_error_foreign_manifest(tmp_path):
    (tmp_path / "capture.json").write_text('{"hello": 1}')
    assert "not a cbm capture manifest" in _error(tmp_path / "capture.json")
    (tmp_path / "capture.json").write_text('{"format": "cbm-capture", ')
    assert "not valid JSON" in _error(tmp_path / "capture.json")
