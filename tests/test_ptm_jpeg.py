"""JPEG-compressed .ptm files (PTM_FORMAT_JPEG_LRGB, PTM_FORMAT_JPEG_RGB): files built here plane by
plane, independently of the reader, read back to their planes (intra, predicted, predicted from an
inverted reference, in a shuffled order, with side information), rows bottom to top in the file and
top first in memory; predictions wrap modulo 256; the module's writer reads back; a JPEG file
imports and renders as its raw twin; damaged files fail with one line, without allocating from an
absurd header."""

from __future__ import annotations

import io
import tracemalloc
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from PIL import Image

from cbm.cli import main
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import read_image
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.formats.ptm import ptm_jpeg as pj
from cbm.fitting.formats.ptm import ptmfile as pf

SCALE = [0.5, 1.0, 2.0, 0.25, 1.5, 1.0]
BIAS = [10, 20, 30, 40, 50, 0]


def _jpeg(a: np.ndarray, quality: int = 100, mode: str = "L") -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(a, np.uint8), mode).save(buf, "JPEG", quality=quality)
    return buf.getvalue()


def _unjpeg(b: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(b)), np.int32)


@dataclass
class Built:
    """A JPEG .ptm's fields, as written; ``rebuilt`` the planes a reader must get (file order,
    rows bottom to top)."""

    fmt: str
    w: int
    h: int
    quality: int
    xforms: list[int]
    mvx: list[int]
    mvy: list[int]
    order: list[int]
    refs: list[int]
    streams: list[bytes]
    sides: list[bytes]
    rebuilt: list[np.ndarray] = field(default_factory=list)
    size_line: str | None = None
    tail: str = ""

    def data(self, **kw) -> bytes:
        b = replace(self, **kw)
        ints = lambda v: " ".join(str(x) for x in v)  # noqa: E731
        lines = [
            "PTM_1.2",
            b.fmt,
            b.size_line or f"{b.w} {b.h}",
            ints(SCALE),
            ints(BIAS),
            str(b.quality),
            ints(b.xforms),
            ints(b.mvx),
            ints(b.mvy),
            ints(b.order),
            ints(b.refs),
            ints(len(s) for s in b.streams),
            ints(len(s) for s in b.sides) + b.tail,
        ]
        return ("\n".join(lines) + "\n").encode() + b"".join(s + e for s, e in zip(b.streams, b.sides))


def _build(fmt, planes, refs=None, xforms=None, order=None, side=None, quality=100, mv=None) -> Built:
    """planes: file order, each (h, w) with rows bottom to top.  Closed-loop prediction, as a
    reader rebuilds: (reference' + decoded - 128) mod 256; side = {plane: [(index, byte)]}."""
    n = len(planes)
    refs = refs or [-1] * n
    xforms = xforms or [0] * n
    order = order or list(range(n))
    side = side or {}
    h, w = planes[0].shape
    rebuilt, streams, sides = [None] * n, [b""] * n, [b""] * n
    for rank in range(n):
        k = order.index(rank)
        cur = planes[k].astype(np.int32)
        base = None
        if refs[k] >= 0:
            base = rebuilt[refs[k]] if xforms[k] != 1 else 255 - rebuilt[refs[k]]
        streams[k] = _jpeg(cur if base is None else (cur - base + 128) % 256, quality)
        got = _unjpeg(streams[k])
        if base is not None:
            got = (base + got - 128) % 256
        for index, value in side.get(k, []):
            sides[k] += int(index).to_bytes(4, "big") + bytes([value])
            got.flat[index] = value
        rebuilt[k] = got
    mvx, mvy = mv if mv is not None else ([0] * n, [0] * n)
    return Built(
        fmt, w, h, quality, list(xforms), list(mvx), list(mvy), list(order), list(refs), streams, sides, rebuilt
    )


def _truth(n: int, h: int, w: int, seed: int) -> list[np.ndarray]:
    """n smooth planes (rows top first) that differ top to bottom and left to right; plane k+1
    is near plane k or near its inverse, so predictions stay small."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    out = []
    for k in range(n):
        p = 60 + 120 * y / (h - 1) + 40 * np.sin(x / 3.0 + k) + rng.uniform(-10, 10)
        if k % 3 == 2:
            p = 255 - p
        out.append(np.clip(np.round(p), 0, 255).astype(np.uint8))
    return out


def _read(tmp_path, data: bytes, name: str = "j.ptm") -> pf.PTMFile:
    path = tmp_path / name
    path.write_bytes(data)
    return pf.read_ptm(path)


LRGB_REFS = [-1, 0, 0, -1, 3, 4, -1, 6, 6]  # a1, a2 from a0; a4 from a3, a5 from a4; G, B from R
LRGB_XFORMS = [0, 0, 1, 0, 0, 1, 0, 0, 1]  # a2, a5 and B from the inverted reference
LRGB_ORDER = [3, 5, 4, 0, 1, 2, 6, 8, 7]  # a3, a4, a5 first, a2 before a1, B before G


def test_jpeg_lrgb_reads_to_its_planes(tmp_path):
    h, w = 16, 24
    truth = _truth(9, h, w, 1)  # top first
    b = _build(pf.FORMAT_JPEG_LRGB, [t[::-1] for t in truth], LRGB_REFS, LRGB_XFORMS, LRGB_ORDER)
    ptm = _read(tmp_path, b.data())
    assert ptm.format == pf.FORMAT_LRGB and ptm.file_format == pf.FORMAT_JPEG_LRGB and ptm.version == "PTM_1.2"
    assert ptm.coef_bytes.shape == (h, w, 6) and ptm.rgb.shape == (h, w, 3) and ptm.shape == (h, w)
    np.testing.assert_array_equal(ptm.scale, SCALE)
    np.testing.assert_array_equal(ptm.bias, BIAS)
    got = [ptm.coef_bytes[..., i] for i in range(6)] + [ptm.rgb[..., c] for c in range(3)]
    for k in range(9):
        np.testing.assert_array_equal(got[k], b.rebuilt[k][::-1], err_msg=pj.plane_names(pf.FORMAT_JPEG_LRGB)[k])
        assert np.abs(got[k].astype(int) - truth[k]).max() <= 3  # quality 100: JPEG's rounding only
    # upright: a0's ramp is dark at the top, a2 (inverted) bright
    assert got[0][0].mean() < got[0][-1].mean() and got[2][0].mean() > got[2][-1].mean()


def test_jpeg_rgb_reads_to_its_planes(tmp_path):
    h, w = 10, 13  # not whole 8x8 blocks
    truth = _truth(18, h, w, 2)
    refs = [-1, 0, 0, 1, -1, 4] + [0, 1, 2, 3, 4, 5] + [6, 7, 8, 9, 10, 11]  # green from red, blue from green
    xforms = [0, 0, 1, 0, 0, 0] + [0, 0, 0, 0, 0, 1] + [1, 0, 0, 0, 0, 0]
    order = [2, 3, 4, 5, 0, 1] + [11, 10, 9, 8, 7, 6] + list(range(12, 18))  # red a4 first, green backwards
    b = _build(pf.FORMAT_JPEG_RGB, [t[::-1] for t in truth], refs, xforms, order)
    ptm = _read(tmp_path, b.data())
    assert ptm.format == pf.FORMAT_RGB and ptm.file_format == pf.FORMAT_JPEG_RGB and ptm.rgb is None
    assert ptm.coef_bytes.shape == (h, w, 3, 6)
    for k in range(18):
        c, i = divmod(k, 6)
        np.testing.assert_array_equal(ptm.coef_bytes[:, :, c, i], b.rebuilt[k][::-1])
        assert np.abs(ptm.coef_bytes[:, :, c, i].astype(int) - truth[k]).max() <= 3
    assert ptm.coeffs[2, 3, 1, 4] == (int(ptm.coef_bytes[2, 3, 1, 4]) - BIAS[4]) * SCALE[4]


def test_the_first_jpeg_row_is_the_bottom_row_and_side_information_counts_in_it(tmp_path):
    """RTIViewer flips each decoded plane vertically (as it reads raw rows bottom first); a side
    information index is row * W + x in the JPEG's own rows."""
    h, w = 8, 8
    planes = [np.full((h, w), 100, np.uint8) for _ in range(9)]
    planes[0][0] = 30  # first JPEG row
    b = _build(pf.FORMAT_JPEG_LRGB, planes, side={0: [(0, 7), (w * (h - 1) + 2, 222)]})
    ptm = _read(tmp_path, b.data())
    a0 = ptm.coef_bytes[..., 0].astype(int)
    assert abs(a0[-1, 3] - 30) <= 2 and abs(a0[0, 3] - 100) <= 2  # the first JPEG row is the bottom row
    assert a0[-1, 0] == 7  # index 0: first JPEG row, left: bottom left
    assert a0[0, 2] == 222  # last JPEG row, x = 2: top row


def test_prediction_wraps_modulo_256(tmp_path):
    """ref 250 and 10 = 250 + 16 - 256; inverted ref 255 - 250 = 5 and 240 = 5 - 21 + 256: both
    wrap through the residual byte; flat planes come out of the JPEG exactly."""
    h, w = 8, 8
    planes = [np.full((h, w), v, np.uint8) for v in (250, 10, 240, 100, 100, 100, 100, 100, 100)]
    b = _build(pf.FORMAT_JPEG_LRGB, planes, refs=[-1, 0, 0, -1, -1, -1, -1, -1, -1], xforms=[0, 0, 1] + [0] * 6)
    assert [int(_unjpeg(s)[0, 0]) for s in b.streams[1:3]] == [(10 - 250 + 128) % 256, (240 - 5 + 128) % 256]
    ptm = _read(tmp_path, b.data())
    assert [int(ptm.coef_bytes[0, 0, i]) for i in range(3)] == [250, 10, 240]


def test_side_information_corrects_a_reference_before_it_is_used(tmp_path):
    h, w = 8, 8
    planes = [np.full((h, w), 120, np.uint8) for _ in range(9)]
    planes[1][:] = 125
    # a0's pixel 9 is set to 200 after its JPEG, and a1 predicted from a0 as corrected: its
    # residual there is 125 - 200 + 128 = 53, which from the uncorrected 120 would give 45
    b = _build(pf.FORMAT_JPEG_LRGB, planes, refs=[-1, 0] + [-1] * 7, side={0: [(9, 200)]})
    ptm = _read(tmp_path, b.data())
    a0, a1 = (ptm.coef_bytes[..., i][::-1].reshape(-1).astype(int) for i in (0, 1))
    assert a0[9] == 200 and abs(a0[8] - 120) <= 2
    assert a1[9] == b.rebuilt[1].flat[9] and abs(a1[9] - 125) <= 3


def test_motion_compensation_with_no_motion_is_plain_prediction_and_any_other_is_refused(tmp_path):
    planes = _truth(9, 8, 16, 3)
    refs = [-1, 0] + [-1] * 7
    b = _build(pf.FORMAT_JPEG_LRGB, planes, refs=refs)
    ptm = _read(tmp_path, b.data(xforms=[0, 2] + [0] * 7))
    np.testing.assert_array_equal(ptm.coef_bytes[..., 1], b.rebuilt[1][::-1])
    # a motion vector on a plane without motion compensation is not used
    assert _read(tmp_path, b.data(mvx=[3] * 9)).coef_bytes.shape == (8, 16, 6)
    with pytest.raises(CbmError, match=r"plane a1 is predicted with motion compensation \(motion vector 0, -1\)"):
        _read(tmp_path, b.data(xforms=[0, 2] + [0] * 7, mvy=[0, -1] + [0] * 7))


@pytest.mark.parametrize("fmt", [pf.FORMAT_LRGB, pf.FORMAT_RGB])
def test_written_jpeg_ptm_reads_back(tmp_path, fmt):
    h, w = 20, 28
    rng = np.random.default_rng(4)
    n = 9 if fmt == pf.FORMAT_LRGB else 18
    truth = _truth(n, h, w, 5)
    truth[1] = rng.integers(0, 256, (h, w), dtype=np.uint8)  # noise: large JPEG errors, side information
    if fmt == pf.FORMAT_LRGB:
        ptm = pf.PTMFile(fmt, np.stack(truth[:6], -1), np.array(SCALE), np.array(BIAS, float), np.stack(truth[6:], -1))
        refs, inverted = LRGB_REFS, [x == 1 for x in LRGB_XFORMS]
    else:
        coef = np.stack([np.stack(truth[6 * c : 6 * c + 6], -1) for c in range(3)], 2)
        ptm = pf.PTMFile(fmt, coef, np.array(SCALE), np.array(BIAS, float))
        refs, inverted = [-1] * 6 + list(range(12)), [False] * 18
    path = tmp_path / "w.ptm"
    pj.write_ptm_jpeg(path, ptm, quality=85, references=refs, inverted=inverted, correct_above=12)
    assert path.read_bytes().splitlines()[1].decode() == ("PTM_FORMAT_JPEG_" + fmt.split("_")[-1])
    back = pf.read_ptm(path)
    assert back.format == fmt and back.coef_bytes.shape == ptm.coef_bytes.shape
    np.testing.assert_array_equal(back.scale, ptm.scale)
    np.testing.assert_array_equal(back.bias, ptm.bias)
    assert np.abs(back.coef_bytes.astype(int) - ptm.coef_bytes).max() <= 12
    if ptm.rgb is not None:
        assert np.abs(back.rgb.astype(int) - ptm.rgb).max() <= 12
    # all intra at the default quality, no side information: within JPEG error
    pj.write_ptm_jpeg(path, ptm, correct_above=None)
    assert np.abs(pf.read_ptm(path).coef_bytes.astype(float) - ptm.coef_bytes).mean() < 12


def test_writer_refuses_a_scheme_the_reader_could_not_rebuild(tmp_path):
    ptm = pf.PTMFile(
        pf.FORMAT_LRGB, np.zeros((4, 4, 6), np.uint8), np.ones(6), np.zeros(6), np.zeros((4, 4, 3), np.uint8)
    )
    with pytest.raises(ValueError, match="circle"):
        pj.write_ptm_jpeg(tmp_path / "x.ptm", ptm, references=[1, 0] + [-1] * 7)
    with pytest.raises(ValueError, match="rebuilds after it"):
        pj.write_ptm_jpeg(tmp_path / "x.ptm", ptm, references=[1] + [-1] * 8, order=list(range(9)))
    with pytest.raises(ValueError, match="quality"):
        pj.write_ptm_jpeg(tmp_path / "x.ptm", ptm, quality=0)
    assert not (tmp_path / "x.ptm").exists()


@pytest.mark.parametrize("fmt", [pf.FORMAT_LRGB, pf.FORMAT_RGB])
def test_jpeg_ptm_imports_and_renders_as_its_raw_twin(tmp_path, fmt):
    """The same bytes raw and as JPEG at quality 100: import, info and relight work unchanged
    and the pictures differ by JPEG's rounding only."""
    h, w = 12, 18
    y, x = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    a = np.stack([-40 + 0 * x, -40 + 0 * y, 0 * x, 60 * (x - 0.5), 60 * (0.5 - y), 150 + 40 * x], -1)
    colour = np.stack([0.8 + 0 * x, 0.2 + 0.6 * y, 0.5 + 0 * x], -1)
    if fmt == pf.FORMAT_LRGB:
        q = pf.quantise(a)
        ptm = pf.PTMFile(fmt, q.codes, q.scale, q.bias, np.round(255 * colour).astype(np.uint8))
        refs = LRGB_REFS
    else:
        q = pf.quantise(a[:, :, None, :] * colour[..., None])
        ptm = pf.PTMFile(fmt, q.codes, q.scale, q.bias)
        refs = [-1] * 6 + list(range(12))  # green from red, blue from green
    pf.write_ptm(tmp_path / "raw.ptm", ptm)
    pj.write_ptm_jpeg(tmp_path / "jpeg.ptm", ptm, quality=100, references=refs, correct_above=2)
    for name in ("raw", "jpeg"):
        src = str(tmp_path / f"{name}.ptm")
        assert main(["import", src, "-o", str(tmp_path / f"{name}.exr")]) == 0
        assert main(["info", src]) == 0
        assert main(["relight", src, "--light", "0.3,-0.4,0.866", "-o", str(tmp_path / f"{name}.png")]) == 0
    raw, jpeg = (read_image(tmp_path / f"{n}.png").astype(int) for n in ("raw", "jpeg"))
    assert raw.shape == jpeg.shape == (h, w, 3) and np.abs(raw - jpeg).max() <= 2
    assert load_any_model(tmp_path / "raw.ptm").meta["ptm_file"]["format"] == fmt


@pytest.mark.parametrize("fmt", [pf.FORMAT_LRGB, pf.FORMAT_RGB])
def test_info_and_import_name_a_jpeg_ptm_by_its_headers_format(tmp_path, capsys, fmt):
    """A JPEG-compressed .ptm is called what its header says (PTM_FORMAT_JPEG_LRGB), not the raw
    format its planes decode to."""
    h, w = 8, 8
    shape = (h, w, 6) if fmt == pf.FORMAT_LRGB else (h, w, 3, 6)
    codes = np.random.default_rng(3).integers(0, 256, shape, dtype=np.uint8)
    rgb = np.full((h, w, 3), 200, np.uint8) if fmt == pf.FORMAT_LRGB else None
    ptm = pf.PTMFile(fmt, codes, np.ones(6), np.zeros(6), rgb)
    pj.write_ptm_jpeg(tmp_path / "j.ptm", ptm, quality=90)
    header = "PTM_FORMAT_JPEG_" + fmt.removeprefix("PTM_FORMAT_")
    capsys.readouterr()
    assert main(["info", str(tmp_path / "j.ptm")]) == 0
    assert f"({header} PTM_1.2;" in capsys.readouterr().out
    assert main(["import", str(tmp_path / "j.ptm"), "-o", str(tmp_path / "j.exr")]) == 0
    assert f"PTM from {header} PTM_1.2" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------------
# damaged files


def _good() -> Built:
    return _build(pf.FORMAT_JPEG_LRGB, _truth(9, 8, 12, 6), refs=[-1, 0] + [-1] * 7, xforms=[0, 1] + [0] * 7)


def _damaged() -> dict[str, tuple[bytes, str]]:
    g = _good()
    data = g.data()
    n = 9
    streams = list(g.streams)
    sizes = [len(s) for s in g.streams]
    head = data[: len(data) - sum(sizes) - sum(len(s) for s in g.sides)]
    return {
        "truncated": (data[:-10], "the file is truncated"),
        "too_long": (data + b"\0", "1 bytes too long"),
        "header_cut": (data[: data.index(b"\n" + str(g.quality).encode()) + 30], "JPEG"),
        "header_only": (head, "0 bytes of JPEG planes, but the header's sizes add up to"),
        "garbled_number": (
            g.data(size_line=None, xforms=["0", "x"] + [0] * 7),
            "transform 1 is 'x', not a whole number",
        ),
        "extra_size": (g.data(tail=" 0"), "more than 9 side information sizes"),
        "order": (g.data(order=[0, 0] + list(range(2, n))), "is not a permutation of 0..8"),
        "later_reference": (g.data(order=[1, 0] + list(range(2, n))), "which the order rebuilds after it"),
        "self_reference": (g.data(refs=[-1, 1] + [-1] * 7), "plane a1 is predicted from itself"),
        "out_of_range_reference": (g.data(refs=[-1, 9] + [-1] * 7), "predicted from plane 9, of planes 0..8"),
        "negative_reference": (g.data(refs=[-1, -2] + [-1] * 7), "reference plane -2"),
        "transform": (g.data(xforms=[0, 5] + [0] * 7), "transform 5"),
        "motion": (g.data(xforms=[0, 2] + [0] * 7, mvx=[0, 4] + [0] * 7), "motion compensation"),
        "side_record": (g.data(sides=[b"\0" * 7] + [b""] * 8), "not a whole number of 5-byte records"),
        "side_index": (g.data(sides=[(96).to_bytes(4, "big") + b"\1"] + [b""] * 8), "names pixel 96 of a 12x8"),
        "not_jpeg": (g.data(streams=[b"\xff\xd8" + bytes(sizes[0] - 2)] + streams[1:]), "plane a0: not a JPEG stream"),
        "cut_jpeg": (g.data(streams=[streams[0][: sizes[0] // 2]] + streams[1:]), "plane a0: not a readable JPEG"),
        "wrong_size_jpeg": (g.data(streams=[_jpeg(np.zeros((8, 11)))] + streams[1:]), "the JPEG is 11x8, the PTM 12x8"),
        "colour_jpeg": (g.data(streams=[_jpeg(np.zeros((8, 12, 3)), mode="RGB")] + streams[1:]), "3 channels"),
        "huge_size": (
            g.data(streams=streams).replace(f"\n{sizes[0]} ".encode(), b"\n1000000000000000 ", 1),
            "add up to",
        ),
        "zero_size": (g.data(streams=[b""] + streams[1:]), "plane a0 has JPEG size 0"),
        "absurd_dimensions": (g.data(size_line="100000 100000"), "too short for a 100000x100000 image"),
    }


DAMAGED = _damaged()


@pytest.mark.parametrize("name", sorted(DAMAGED))
def test_damaged_jpeg_file_gives_one_line_and_exit_2(tmp_path, capsys, name):
    data, words = DAMAGED[name]
    path = tmp_path / f"{name}.ptm"
    path.write_bytes(data)
    for argv in (["info", str(path)], ["import", str(path), "-o", str(tmp_path / "out.exr")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"cbm: {path}: ") and "\n" not in err and words in err, err
    assert not (tmp_path / "out.exr").exists()


def test_an_absurd_header_allocates_nothing_from_it(tmp_path):
    """A 1e5 x 1e5 header over 9 tiny planes: refused from the sizes, before any plane is decoded."""
    path = tmp_path / "absurd.ptm"
    path.write_bytes(_good().data(size_line="100000 100000"))
    tracemalloc.start()
    try:
        with pytest.raises(CbmError, match="too short"):
            pf.read_ptm(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 << 20, peak


def test_still_refused_formats_say_what_is_read(tmp_path):
    for fmt in ("PTM_FORMAT_JPEGLS_LRGB", "PTM_FORMAT_LUM", "PTM_FORMAT_PTM_LUT"):
        path = tmp_path / "x.ptm"
        path.write_bytes(f"PTM_1.2\n{fmt}\n2 2\n1 1 1 1 1 1\n0 0 0 0 0 0\n".encode() + bytes(40))
        with pytest.raises(CbmError, match=f"{fmt} .* is not supported: this reads .*PTM_FORMAT_JPEG_LRGB"):
            pf.read_ptm(path)
