"""Model file: bit-exact round trip, metadata, atomic writes, clear errors for foreign files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbm.fitting.core.errors import ModelFileError
from cbm.fitting.core.images import write_exr_channels, write_exr_rgb
from cbm.fitting.formats.exr.modelfile import read_model, write_model
from cbm.fitting.models.model import CBM_CHANNELS, PTM_CHANNELS, Model, textures


def _model(h=5, w=4, names=PTM_CHANNELS):
    rng = np.random.default_rng(0)
    return Model(
        {n: rng.normal(size=(h, w)).astype(np.float32) for n in names}, {"color_space": "srgb", "errors": {"ptm": 1.5}}
    )


def test_round_trip_in_float32_is_bit_exact(tmp_path):
    m = _model(names=PTM_CHANNELS + CBM_CHANNELS)
    m.channels["ptm.a0"][0, 0] = np.float32(1e-38)  # denormal-adjacent values survive too
    write_model(tmp_path / "m.exr", m, "float32")
    back = read_model(tmp_path / "m.exr")
    assert set(back.channels) == set(m.channels)
    for n, arr in m.channels.items():
        assert back.channels[n].dtype == np.float32
        assert back.channels[n].tobytes() == arr.tobytes(), n
    assert back.meta["errors"] == {"ptm": 1.5} and back.meta["width"] == 4 and back.meta["height"] == 5
    assert back.models == ["ptm", "cbm"]


@pytest.mark.parametrize("precision", ["half", "compact"])
def test_half_precisions_round_each_value_to_nearest_and_keep_big_channels_float32(tmp_path, precision):
    m = _model(64, 64)
    m.channels["ptm.a1"][2, 3] = 1.5e5  # beyond a half float (65504): this channel must stay float32
    write_model(tmp_path / "m.exr", m, precision)
    back = read_model(tmp_path / "m.exr")
    assert back.meta["precision"] == precision  # what cbm info reports
    for n, arr in m.channels.items():
        if precision == "compact":  # 9 significant bits: within half of a unit in the 9th bit
            near = np.abs(back.channels[n] - arr) <= np.abs(arr) * 2.0**-9
            assert near.all(), n
            _, exp = np.frexp(back.channels[n])
            mantissa_bits = back.channels[n] * np.ldexp(1.0, 9 - exp)  # whole numbers with 9 bits or fewer
            assert np.array_equal(mantissa_bits, np.round(mantissa_bits)), n
        else:
            want = arr if n == "ptm.a1" else arr.astype(np.float16).astype(np.float32)
            assert back.channels[n].dtype == np.float32 and np.array_equal(back.channels[n], want), n
    full = tmp_path / "f.exr"
    write_model(full, m, "float32")
    assert (tmp_path / "m.exr").stat().st_size < 0.75 * full.stat().st_size


def test_compact_is_the_default_and_smaller_than_half(tmp_path):
    rng = np.random.default_rng(1)
    m = _model(128, 128)
    for arr in m.channels.values():
        arr[:] = rng.normal(size=arr.shape).astype(np.float32)  # full-entropy values: the worst case for ZIP
    write_model(tmp_path / "d.exr", m)
    write_model(tmp_path / "c.exr", m, "compact")
    write_model(tmp_path / "h.exr", m, "half")
    default, compact = read_model(tmp_path / "d.exr"), read_model(tmp_path / "c.exr")
    assert all(np.array_equal(default.channels[n], compact.channels[n]) for n in m.channels)
    assert (tmp_path / "c.exr").stat().st_size < 0.9 * (tmp_path / "h.exr").stat().st_size


def test_texture_table_covers_every_channel_once():
    from cbm.fitting.models.model import CBM_LOBE_CHANNELS, PTM_RGB_CHANNELS, hsh_channels

    cbm = tuple(dict.fromkeys(CBM_CHANNELS + CBM_LOBE_CHANNELS))  # the two variants share their colours and lobe
    for model, names in (("ptm", PTM_CHANNELS + PTM_RGB_CHANNELS), ("cbm", cbm), ("hsh", hsh_channels(16))):
        packed = [c for _, slots in textures()[model] for c in slots if c is not None]
        assert sorted(packed) == sorted(names)


def test_packed_texture_follows_table(tmp_path):
    m = _model()
    tex = m.texture("ptm_coef1", "ptm")
    np.testing.assert_array_equal(tex[..., 0], m.channels["ptm.a4"])
    np.testing.assert_array_equal(tex[..., 2], 0)


def test_foreign_exr_is_refused(tmp_path):
    write_exr_rgb(tmp_path / "photo.exr", np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ModelFileError, match="not a cbm model"):
        read_model(tmp_path / "photo.exr")


def test_wrong_version_is_refused(tmp_path):
    meta = {"format": "cbm-model", "version": 99}
    write_exr_channels(
        tmp_path / "v.exr", {n: np.zeros((2, 2), np.float32) for n in PTM_CHANNELS}, {"cbm": json.dumps(meta)}
    )
    with pytest.raises(ModelFileError, match="version 99"):
        read_model(tmp_path / "v.exr")


def test_corrupt_file_is_refused(tmp_path):
    write_model(tmp_path / "m.exr", _model())
    data = (tmp_path / "m.exr").read_bytes()
    (tmp_path / "cut.exr").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.exr").write_bytes(b"not an exr at all")
    for name in ("cut.exr", "junk.exr"):
        with pytest.raises(ModelFileError) as info:
            read_model(tmp_path / name)
        assert name in str(info.value) and "\n" not in str(info.value)


def test_failed_write_leaves_nothing(tmp_path):
    bad = _model()
    bad.channels["ptm.a1"] = np.zeros((3, 3), np.float32)  # wrong size: the write must fail
    with pytest.raises(ValueError):
        write_model(tmp_path / "m.exr", bad)
    assert list(tmp_path.iterdir()) == []


def test_a_crop_or_a_level_reads_only_that_part(tmp_path):
    from cbm.fitting.formats.exr.modelfile import Region, level_for

    m = _model(300, 260, names=PTM_CHANNELS)
    write_model(tmp_path / "m.exr", m, "float32")
    part = read_model(tmp_path / "m.exr", Region((100, 40, 50, 30)))
    assert part.shape == (30, 50) and part.meta["region"] == {"level": 0, "crop": [100, 40, 50, 30], "size": [50, 30]}
    for name, arr in m.channels.items():
        assert np.array_equal(part.channels[name], arr[40:70, 100:150]), name
    half = read_model(tmp_path / "m.exr", Region(level=1))
    assert half.shape == (150, 130)
    np.testing.assert_allclose(
        half.channels["ptm.a0"], m.channels["ptm.a0"].reshape(150, 2, 130, 2).mean((1, 3)), atol=1e-5
    )
    assert read_model(tmp_path / "m.exr", Region((100, 40, 50, 30), level=1)).shape == (15, 25)
    assert level_for((6000, 6000), (800, 800), 13) == 2 and level_for((300, 260), (400, 400), 9) == 0
    with pytest.raises(ModelFileError, match="outside the model"):
        read_model(tmp_path / "m.exr", Region((400, 0, 10, 10)))
    with pytest.raises(ModelFileError, match="--level 20: .* has levels 0 to 8"):
        read_model(tmp_path / "m.exr", Region(level=20))


def test_a_render_of_a_reduced_size_reads_the_smallest_level_big_enough(tmp_path):
    import argparse

    from cbm.cli.command import read_region

    write_model(tmp_path / "m.exr", _model(512, 512, names=PTM_CHANNELS))
    a = argparse.Namespace(model_file=tmp_path / "m.exr", crop=None, level=None)
    assert read_region(a, (120, 100)).level == 2  # 128 px across is the last level at least 120
    assert read_region(a, None).level == 0 and read_region(a, (600, 600)).level == 0
    a.crop = (0, 0, 256, 256)
    assert read_region(a, (64, 64)).level == 2
    a.level = 1
    assert read_region(a, (64, 64)).level == 1  # asked for: kept


def test_info_describes_the_file_from_its_header_and_coarsest_level(tmp_path, capsys):
    from cbm.cli import main

    m = _model(300, 260, names=PTM_CHANNELS)
    m.channels["ptm.a1"][5, 5] = 1e5  # beyond half: kept float32
    write_model(tmp_path / "m.exr", m)
    assert main(["info", str(tmp_path / "m.exr")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{tmp_path / 'm.exr'}: 260x300, models ptm")
    assert "tiled 128x128, 9 MIP levels, channels 1 float, 8 half" in out[1]
