"""The tiled, MIP-mapped EXR of the model file: levels, regions, band-by-band writing, nothing half-written."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.exr.tiled import TILE, TiledReader, TiledWriter, level_sizes, write_tiled


def _channels(h=300, w=261, n=5, seed=0):
    rng = np.random.default_rng(seed)
    return {f"c{i}": rng.normal(size=(h, w)).astype(np.float32) for i in range(n)}


def test_levels_halve_down_to_one_pixel_as_openexr_rounds():
    assert level_sizes(261, 300)[:3] == [(261, 300), (130, 150), (65, 75)]
    assert level_sizes(261, 300)[-2:] == [(2, 2), (1, 1)] and len(level_sizes(261, 300)) == 9
    assert level_sizes(5, 40) == [(5, 40), (2, 20), (1, 10), (1, 5), (1, 2), (1, 1)]
    assert level_sizes(1, 1) == [(1, 1)]


def test_every_level_is_the_two_by_two_mean_of_the_one_above(tmp_path):
    ch = _channels()
    write_tiled(tmp_path / "t.exr", ch, {"note": "x"}, dict.fromkeys(ch, np.float32))
    with TiledReader(tmp_path / "t.exr") as r:
        assert r.levels == len(level_sizes(261, 300)) and r.attribute("note") == "x"
        top = r.channels()
        for name, arr in ch.items():
            assert np.array_equal(top[name], arr), name  # float32: exact
        above = r.read(0)
        for level in range(1, r.levels):
            got = r.read(level)
            (w, h), (wa, ha) = r.size(level), r.size(level - 1)
            a = above[: min(ha, 2 * h), : min(wa, 2 * w)]
            if a.shape[0] >= 2 * h and a.shape[1] >= 2 * w:
                want = a.reshape(h, 2, w, 2, -1).mean((1, 3))
            else:  # one pixel high or wide: only the other axis halves
                want = a.reshape(h, -1, w, a.shape[1] // w, a.shape[2]).mean((1, 3))
            np.testing.assert_allclose(got, want, atol=1e-5, err_msg=f"level {level}")
            above = got


def test_a_region_reads_what_the_whole_level_holds(tmp_path):
    ch = _channels()
    write_tiled(tmp_path / "t.exr", ch, {}, dict.fromkeys(ch, np.float16))
    with TiledReader(tmp_path / "t.exr") as r:
        whole = r.read(0)
        assert np.array_equal(r.read(0, (TILE - 3, 2 * TILE + 5), (7, 200)), whole[TILE - 3 : 2 * TILE + 5, 7:200])
        assert np.array_equal(whole[..., 2], ch["c2"].astype(np.float16).astype(np.float32))  # half, rounded once
        assert r.read(1, (10, 11), (0, 1)).shape == (1, 1, 5)


def test_rows_in_any_bands_make_the_same_file(tmp_path):
    ch = _channels()
    names = list(ch)
    write_tiled(tmp_path / "a.exr", ch, {}, dict.fromkeys(ch, np.float16))
    writer = TiledWriter(tmp_path / "b.exr", 261, 300, names, [np.float16] * 5)
    for r0, r1 in ((0, 1), (1, 130), (130, 131), (131, 300)):
        writer.write([ch[n][r0:r1] for n in names])
    writer.close()
    with TiledReader(tmp_path / "a.exr") as a, TiledReader(tmp_path / "b.exr") as b:
        for level in range(a.levels):
            assert np.array_equal(a.read(level), b.read(level)), level


def test_an_unfinished_file_leaves_nothing_behind(tmp_path):
    ch = _channels()
    writer = TiledWriter(tmp_path / "t.exr", 261, 300, list(ch), [np.float16] * 5)
    writer.write([a[:200] for a in ch.values()])  # whole tiles are written, the rest waits for more rows
    with pytest.raises(ValueError, match="128 of 300 rows"):
        writer.close()
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_a_damaged_file_is_one_clear_line(tmp_path):
    ch = _channels()
    write_tiled(tmp_path / "t.exr", ch, {}, dict.fromkeys(ch, np.float16))
    data = (tmp_path / "t.exr").read_bytes()
    (tmp_path / "cut.exr").write_bytes(data[: len(data) // 3])
    with pytest.raises(CbmError) as info:
        with TiledReader(tmp_path / "cut.exr") as r:
            r.channels()
    assert "cut.exr" in str(info.value) and "\n" not in str(info.value)


def test_rounding_to_significant_bits_is_to_the_nearest_and_carries_into_the_exponent():
    from cbm.fitting.formats.exr.tiled import round_significant

    a = np.array([1 + 2**-10, 1 + 3 * 2**-10, 2 - 2**-10, -(1 + 3 * 2**-10), 0.0, 3.0e-5], np.float32)
    got = round_significant(a, 9)  # steps of 2^-8 between 1 and 2
    np.testing.assert_array_equal(got[:5], np.array([1.0, 1 + 2**-8, 2.0, -(1 + 2**-8), 0.0], np.float32))
    assert abs(got[5] - 3.0e-5) <= 3.0e-5 * 2.0**-9
    assert a[0] == np.float32(1 + 2**-10)  # a copy: the input is left as it was


def test_an_error_message_that_is_not_text_still_gives_a_reason():
    """OpenImageIO hands its message over as UTF-8; a damaged file's bytes quoted in it are not
    (fuzzing found one): the reason says so instead of raising UnicodeDecodeError."""
    from cbm.fitting.formats.exr.tiled import _reason

    class Source:
        def geterror(self):
            raise UnicodeDecodeError("utf-8", b"\x92", 0, 1, "invalid start byte")

    class Plain:
        def geterror(self):
            return "EXR Error (m.exr): bad chunk"

    assert _reason(Source()) == "its error message is not readable text"
    assert _reason(Plain()) == "bad chunk"
