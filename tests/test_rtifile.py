"""HSH .rti files: hand-made files read to the bytes, scales and biases the format says (rows top first,
per pixel R, G, B, per band its terms), written files come back byte for byte, quantisation keeps every
value within scale / 255 / 2, and damaged files fail with one line naming the file."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.rti import rtifile as rf

W, H, BANDS, TERMS = 3, 2, 3, 9
SCALE = [1.5, 2.0, 0.25, 1.0, 0.5, 0.75, 3.0, 0.125, 1.25]
BIAS = [0.0, -1.0, -0.125, -0.5, -0.25, 0.5, -1.5, 0.0625, -0.625]


def _pixels(h: int = H, w: int = W, terms: int = TERMS) -> list:
    """[row from the top][x][band][term] bytes, distinct per pixel, band and term."""
    return [
        [[[(60 * y + 17 * x + 5 * b + t + 1) % 256 for t in range(terms)] for b in range(BANDS)] for x in range(w)]
        for y in range(h)
    ]


def _rti_bytes(
    w: int = W,
    h: int = H,
    terms: int = TERMS,
    nl: str = "\r\n",
    comments: tuple[str, ...] = ("#HSH1.2",),
    type_line: str = "3",
    size_line: str | None = None,
    basis_line: str | None = None,
    scale=SCALE,
    bias=BIAS,
    payload: bytes | None = None,
    extra: bytes = b"",
) -> bytes:
    """An .rti file built field by field, as the format describes it."""
    size_line = size_line if size_line is not None else f"{w} {h} {BANDS}"
    basis_line = basis_line if basis_line is not None else f"{terms} 2 1"
    header = "".join(line + nl for line in (*comments, type_line, size_line, basis_line)).encode("ascii")
    floats = struct.pack(f"<{len(scale)}f", *scale) + struct.pack(f"<{len(bias)}f", *bias)
    if payload is None:
        payload = bytes(v for row in _pixels(h, w, terms) for px in row for band in px for v in band)
    return header + floats + payload + extra


def _write(tmp_path, data: bytes, name: str = "hand.rti"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    "kw",
    [
        {},  # RTIBuilder's own layout: #HSH1.2, CR LF
        {"nl": "\n", "comments": ()},  # relight's LF, no comment
        {"comments": ("#HSH1.2", "# made by hand", "#"), "size_line": "3  2 3 ", "basis_line": " 9 2\t1"},
    ],
)
def test_read_hand_made_file(tmp_path, kw):
    rti = rf.read_rti(_write(tmp_path, _rti_bytes(**kw)))
    assert rti.coef_bytes.dtype == np.uint8
    assert rti.coef_bytes.shape == (H, W, BANDS, TERMS) and rti.shape == (H, W) and rti.terms == TERMS
    np.testing.assert_array_equal(rti.coef_bytes, np.array(_pixels(), np.uint8))
    assert rti.scale.dtype == rti.bias.dtype == np.float32
    np.testing.assert_array_equal(rti.scale, np.float32(SCALE))
    np.testing.assert_array_equal(rti.bias, np.float32(BIAS))
    assert rti.basis_type == rf.BASIS_RGB and rti.metadata == b""
    # value = byte / 255 * scale[t] + bias[t]; e.g. the top-right pixel's blue, term 6
    byte = _pixels()[0][2][2][6]
    assert rti.coeffs.dtype == np.float32
    assert rti.coeffs[0, 2, 2, 6] == pytest.approx(byte / 255 * SCALE[6] + BIAS[6], abs=1e-6)
    expected = np.array(_pixels(), np.float64) / 255 * np.array(SCALE) + np.array(BIAS)
    np.testing.assert_allclose(rti.coeffs, expected, atol=1e-6)


def test_rows_run_top_first_pixels_hold_bands_then_terms(tmp_path):
    """The payload's first bytes are the top row's first pixel: its red terms, then green, then blue;
    then the next pixel to the right; the next row down follows the whole first row."""
    payload = bytes(range(H * W * BANDS * TERMS))
    rti = rf.read_rti(_write(tmp_path, _rti_bytes(payload=payload)))
    c = rti.coef_bytes
    assert list(c[0, 0, 0]) == list(range(TERMS))  # top-left pixel, red, terms 0..8
    assert c[0, 0, 1, 0] == TERMS  # its green starts after its 9 red terms
    assert c[0, 0, 2, 0] == 2 * TERMS  # then blue
    assert c[0, 1, 0, 0] == BANDS * TERMS  # the pixel to its right
    assert c[1, 0, 0, 0] == W * BANDS * TERMS  # row 1 (below the top row) after the whole top row
    assert c[H - 1, W - 1, 2, TERMS - 1] == H * W * BANDS * TERMS - 1


def test_write_read_round_trip_byte_for_byte(tmp_path):
    data = _rti_bytes()
    rti = rf.read_rti(_write(tmp_path, data))
    out = tmp_path / "out.rti"
    rf.write_rti(out, rti)
    assert out.read_bytes() == data  # the writer's layout is RTIBuilder's: #HSH1.2, CR LF, RGB, 1 byte
    back = rf.read_rti(out)
    np.testing.assert_array_equal(back.coef_bytes, rti.coef_bytes)
    np.testing.assert_array_equal(back.scale, rti.scale)
    np.testing.assert_array_equal(back.bias, rti.bias)


@pytest.mark.parametrize("terms", rf.HSH_TERMS)
def test_written_files_read_back(tmp_path, terms):
    rng = np.random.default_rng(terms)
    rti = rf.RTIFile(
        rng.integers(0, 256, (5, 4, 3, terms), dtype=np.uint8),
        rng.normal(size=terms).astype(np.float32),
        rng.normal(size=terms).astype(np.float32),
    )
    rf.write_rti(tmp_path / "a.rti", rti)
    back = rf.read_rti(tmp_path / "a.rti")
    np.testing.assert_array_equal(back.coef_bytes, rti.coef_bytes)
    np.testing.assert_array_equal(back.scale, rti.scale)
    np.testing.assert_array_equal(back.bias, rti.bias)
    rf.write_rti(tmp_path / "b.rti", back)
    assert (tmp_path / "b.rti").read_bytes() == (tmp_path / "a.rti").read_bytes()


def test_terms_given_as_order_read_as_rtiviewer_does(tmp_path):
    """RTIViewer reads a terms count of 1 as 4 and 2 as 9."""
    rti = rf.read_rti(_write(tmp_path, _rti_bytes(basis_line="2 2 1")))
    assert rti.terms == 9
    np.testing.assert_array_equal(rti.coef_bytes, np.array(_pixels(), np.uint8))


def test_xmp_metadata_after_the_coefficients_is_kept(tmp_path):
    xmp = b'<?xpacket begin="" id="W5M0MpCehiHzreSzNTczkc9d"?><x:xmpmeta/><?xpacket end="w"?>'
    data = _rti_bytes(extra=xmp)
    rti = rf.read_rti(_write(tmp_path, data))
    assert rti.metadata == xmp
    rf.write_rti(tmp_path / "out.rti", rti)
    assert (tmp_path / "out.rti").read_bytes() == data


def _values(seed: int = 0, terms: int = TERMS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(7, 5, 3, terms)) * rng.uniform(0.01, 3.0, terms) + rng.normal(size=terms) * 10
    v[..., 1] = 0.3  # a constant term (not a float32 value)
    v[..., 2] = 0.25  # a constant term that is a float32 value
    v[..., 3] = 1000.0 + rng.uniform(0, 1e-3, v.shape[:3])  # a narrow term far from zero
    return v


@pytest.mark.parametrize("terms", rf.HSH_TERMS)
def test_quantise_keeps_every_value_within_half_a_step(tmp_path, terms):
    v = _values(terms, terms)
    q = rf.quantise(v)
    assert q.coef_bytes.shape == v.shape and q.coef_bytes.dtype == np.uint8
    assert q.scale.dtype == q.bias.dtype == np.float32
    scale, bias = q.scale.astype(np.float64), q.bias.astype(np.float64)
    back = q.coef_bytes / 255.0 * scale + bias  # in double, as RTIViewer dequantises
    assert np.all(np.abs(back - v) <= scale / 255 / 2 * (1 + 1e-9) + 1e-12)
    assert q.scale[2] == 0 and np.all(back[..., 2] == 0.25)  # exact
    assert q.scale[1] > 0  # 0.3 is no float32 value: a step just covers it
    # float32 .coeffs: the same within float32 rounding
    assert np.all(np.abs(q.coeffs - v) <= scale / 255 / 2 * (1 + 1e-6) + np.abs(v) * 2**-23)
    # a term spanning many float32 steps uses the bytes' whole range (0 to 255), as RTIBuilder's files do
    spread = [t for t in range(terms) if t not in (1, 2, 3)]
    assert np.all(q.coef_bytes.reshape(-1, terms).min(axis=0)[spread] == 0)
    assert np.all(q.coef_bytes.reshape(-1, terms).max(axis=0)[spread] == 255)
    rf.write_rti(tmp_path / "q.rti", q)
    np.testing.assert_array_equal(rf.read_rti(tmp_path / "q.rti").coef_bytes, q.coef_bytes)


def test_quantise_keeps_the_grid_of_an_imported_file(tmp_path):
    rti = rf.read_rti(_write(tmp_path, _rti_bytes()))
    q = rf.quantise(rti.coeffs, grid=(rti.scale, rti.bias))
    np.testing.assert_array_equal(q.coef_bytes, rti.coef_bytes)
    np.testing.assert_array_equal(q.scale, rti.scale)
    np.testing.assert_array_equal(q.bias, rti.bias)
    # values off the grid get a grid of their own
    moved = rf.quantise(rti.coeffs + 0.3 * np.float32(SCALE) / 255, grid=(rti.scale, rti.bias))
    assert not np.array_equal(moved.bias, rti.bias)


def test_quantise_rejects_bad_values():
    v = _values()
    v[0, 0, 0, 0] = np.nan
    with pytest.raises(CbmError, match="NaN"):
        rf.quantise(v)
    with pytest.raises(ValueError):
        rf.quantise(np.zeros((2, 2, 3, 6)))


def test_write_rejects_what_no_reader_reads(tmp_path):
    good = rf.quantise(_values())
    bad = [
        rf.RTIFile(good.coef_bytes.astype(np.int16), good.scale, good.bias),
        rf.RTIFile(good.coef_bytes[..., :2, :], good.scale, good.bias),
        rf.RTIFile(good.coef_bytes, good.scale[:4], good.bias),
        rf.RTIFile(good.coef_bytes, good.scale, good.bias, basis_type=1),
        rf.RTIFile(good.coef_bytes, good.scale, good.bias, metadata=b"junk"),
    ]
    for rti in bad:
        with pytest.raises(ValueError):
            rf.write_rti(tmp_path / "bad.rti", rti)
    assert not (tmp_path / "bad.rti").exists()


GOOD_PAYLOAD = H * W * BANDS * TERMS


@pytest.mark.parametrize(
    "data, message",
    [
        (b"", "ends before the RTI type"),
        (_rti_bytes(type_line="1"), "RTI type 1 (PTM) is not supported"),
        (_rti_bytes(type_line="2"), "RTI type 2 (SH) is not supported"),
        (b"PTM_1.2\nPTM_FORMAT_LRGB\n3\n2\n", "not an .rti file"),
        (_rti_bytes(type_line="3 3"), "not an .rti file"),
        (b"#HSH1.2\r\n" + b"\x89" * 400, "longer than 256 bytes"),
        (b"#" + b"x" * 5000, "longer than 4096 bytes"),
        (_rti_bytes(size_line="3 2"), "the size line is '3 2': expected 3 whole numbers"),
        (_rti_bytes(size_line="3 2 3 1"), "expected 3 whole numbers"),
        (_rti_bytes(size_line="3 2.5 3"), "height is '2.5', not a whole number"),
        (_rti_bytes(size_line="0 2 3"), "size 0x2: width and height must be positive"),
        (_rti_bytes(size_line="3 -2 3"), "must be positive"),
        (_rti_bytes(size_line="3 2 1"), "1 colour bands: only 3"),
        (_rti_bytes(basis_line="9 2"), "the basis line is '9 2': expected 3 whole numbers"),
        (_rti_bytes(basis_line="9 2 1 0"), "expected 3 whole numbers"),
        (_rti_bytes(basis_line="nine 2 1"), "terms is 'nine', not a whole number"),
        (_rti_bytes(basis_line="6 2 1"), "6 terms: an HSH has 4, 9 or 16"),
        (_rti_bytes(basis_line="9 1 1"), "basis type 1 (LRGB) is not supported"),
        (_rti_bytes(basis_line="9 2 4"), "element size 4: only 1-byte"),
        (_rti_bytes()[:-1], f"{GOOD_PAYLOAD + 71} bytes after the header, but a 3x2 HSH of 9 terms holds"),
        (_rti_bytes(payload=b""), "the file is truncated"),
        (_rti_bytes(payload=b"", scale=[], bias=[]), "the file is truncated"),
        (_rti_bytes(size_line="3000000000 2000000000 3", payload=b""), "the file is truncated"),
        (_rti_bytes(basis_line="9 2 1"), None),  # the good file, for contrast
        (_rti_bytes(extra=b"\x00\x07"), "2 bytes after the coefficients of a 3x2 HSH of 9 terms, and not XMP"),
        (_rti_bytes(scale=[float("nan")] + SCALE[1:]), "NaN or infinite"),
        (_rti_bytes(bias=BIAS[:-1] + [float("inf")]), "NaN or infinite"),
    ],
)
def test_damaged_files_fail_with_one_line(tmp_path, data, message):
    path = _write(tmp_path, data, "damaged.rti")
    if message is None:
        rf.read_rti(path)
        return
    with pytest.raises(CbmError) as exc:
        rf.read_rti(path)
    text = str(exc.value)
    assert text.startswith(f"{path}: ") and "\n" not in text
    assert message in text


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(CbmError, match="file not found"):
        rf.read_rti(tmp_path / "none.rti")
    with pytest.raises(CbmError, match="folder"):
        rf.read_rti(tmp_path)
