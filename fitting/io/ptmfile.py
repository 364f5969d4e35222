"""The HP ``.ptm`` file format: read, write, quantise.

The .ptm format (HP Labs "PTM file format 1.2"; cross-checked against the open reader/writer of
cceh/rti ``rti-builder/ptmlib.c``)::

    PTM_1.2                      version line (PTM_1.1 is read too)
    PTM_FORMAT_LRGB              format line: PTM_FORMAT_LRGB or PTM_FORMAT_RGB (raw payloads),
                                 PTM_FORMAT_JPEG_LRGB or PTM_FORMAT_JPEG_RGB (compressed)
    W H                          width and height: whitespace separated, on one line or two
    s0 s1 s2 s3 s4 s5            6 scales (floats)  } on one line each or split anywhere:
    b0 b1 b2 b3 b4 b5            6 biases (ints)    } the header is read as tokens
    <payload>                    starts after the line end that follows the last bias

Coefficients a0..a5 multiply lu^2, lv^2, lu lv, lu, lv, 1 and are stored one byte each,
dequantised as ``a = (byte - bias) * scale``.  Rows run bottom to top.  Payloads:

- LRGB 1.2: a block of W*H pixels x 6 coefficient bytes, then a block of W*H x 3 RGB bytes;
- LRGB 1.1: W*H pixels x 9 bytes (a0..a5, R, G, B) interleaved;
- RGB: three blocks (R, G, B) of W*H pixels x 6 coefficient bytes; one scale/bias set for all.

The JPEG formats hold the same bytes as one grayscale JPEG per plane (9 for LRGB, 18 for RGB),
some predicted from others, after more header lines: :mod:`cbm.fitting.io.ptm_jpeg`.  Reading
one gives the :class:`PTMFile` of the raw format (``format`` LRGB or RGB, ``file_format`` the
JPEG format line).  Recognised but refused: PTM_FORMAT_LUM, PTM_FORMAT_PTM_LUT,
PTM_FORMAT_PTM_C_LUT and the JPEG-LS formats (:data:`UNSUPPORTED_FORMATS`).

Quantisation (:func:`quantise`): per coefficient, over all pixels (and channels),
``scale = (max - min) / 254`` and the integer ``bias = round(-min / scale)``: every value in
[min, max] lands on a byte with a rounding error of at most scale / 2 (PTMfitter's /256 with a
fractional bias cannot be written as the integer biases of the header).

How a .ptm's display values meet the models' linear radiance: :mod:`cbm.fitting.models.display_ptm`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.errors import CbmError
from cbm.fitting.io.atomic import atomic_output
from cbm.fitting.models import basis

PTM_SUFFIX = ".ptm"
FORMAT_LRGB = "PTM_FORMAT_LRGB"
FORMAT_RGB = "PTM_FORMAT_RGB"
FORMATS = {"lrgb": FORMAT_LRGB, "rgb": FORMAT_RGB}
FORMAT_JPEG_LRGB = "PTM_FORMAT_JPEG_LRGB"
FORMAT_JPEG_RGB = "PTM_FORMAT_JPEG_RGB"
#: the JPEG-compressed formats and the raw format each decodes to
JPEG_FORMATS = {FORMAT_JPEG_LRGB: FORMAT_LRGB, FORMAT_JPEG_RGB: FORMAT_RGB}
READ_FORMATS = (FORMAT_LRGB, FORMAT_RGB, FORMAT_JPEG_LRGB, FORMAT_JPEG_RGB)
READ_VERSIONS = ("PTM_1.1", "PTM_1.2")
WRITE_VERSION = "PTM_1.2"
#: formats of the PTM family that this reader recognises but does not decode
UNSUPPORTED_FORMATS = {
    "PTM_FORMAT_LUM": "luminance, LUM",
    "PTM_FORMAT_PTM_LUT": "coefficients through a lookup table",
    "PTM_FORMAT_PTM_C_LUT": "coefficients and colour through a lookup table",
    "PTM_FORMAT_JPEGLS_RGB": "JPEG-LS-compressed",
    "PTM_FORMAT_JPEGLS_LRGB": "JPEG-LS-compressed",
}
N_COEFFS = 6
#: largest magnitude of a dequantised coefficient ``(byte - bias) * scale`` accepted: real scales
#: are near 1 (0-255 units); beyond this the model's float32 channels and renders overflow to inf
MAX_COEFFICIENT = 1e30
#: longest header token read (a number); anything longer is not a number
_MAX_TOKEN = 64


# --------------------------------------------------------------------------------------------------
# the file


@dataclass(frozen=True)
class PTMFile:
    """One .ptm file's content, rows top first (as every image in memory here).

    coef_bytes : (H, W, 6) uint8 for LRGB, (H, W, 3, 6) for RGB (channel, coefficient);
    rgb : (H, W, 3) uint8 for LRGB, None for RGB;  scale, bias : (6,) float64.
    format is FORMAT_LRGB or FORMAT_RGB, what the bytes are; file_format is the format line of a
    file read that stored them otherwise (PTM_FORMAT_JPEG_LRGB, PTM_FORMAT_JPEG_RGB), else None.
    """

    format: str
    coef_bytes: np.ndarray
    scale: np.ndarray
    bias: np.ndarray
    rgb: np.ndarray | None = None
    version: str = WRITE_VERSION
    file_format: str | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.coef_bytes.shape[0], self.coef_bytes.shape[1]

    @property
    def coeffs(self) -> np.ndarray:
        """Dequantised coefficients ``(byte - bias) * scale``, 0-255 units, float32, shaped as
        :attr:`coef_bytes`."""
        # one table of the 256 values of each coefficient (computed in double, as before, then
        # float32): a lookup per byte instead of two float64 passes over the whole file
        table = ((np.arange(256)[:, None] - np.asarray(self.bias, np.float64)) * self.scale).astype(np.float32)
        return table[self.coef_bytes, np.arange(N_COEFFS)]

    @property
    def chroma(self) -> np.ndarray | None:
        """LRGB colour in units of 1 = byte 255: (H, W, 3) float32; None for RGB files."""
        return None if self.rgb is None else self.rgb / np.float32(255.0)

    def display(self, lu: float, lv: float) -> np.ndarray:
        """RTIViewer's pixel under light (lu, lv), before rounding: (H, W, 3) float32 in [0, 255]
        (formulas in the module docstring)."""
        return display_value(self.coeffs, self.chroma, lu, lv)


def display_value(coeffs: np.ndarray, chroma: np.ndarray | None, lu, lv) -> np.ndarray:
    """A display-space PTM evaluated the way RTIViewer does, clipped to [0, 255]::

        LRGB (chroma given, (..., 3) in units of 1 = byte 255): clip(max(P, 0) * chroma)
        RGB  (chroma None, coeffs (..., 3, 6)):                  clip(P_c)

    P = a0 lu^2 + a1 lv^2 + a2 lu lv + a3 lu + a4 lv + a5 in 0-255 units.  lu, lv : scalars or
    arrays broadcasting against the pixel axes' front (e.g. (N, 1) for N lights of (P, 6) pixels).
    """
    poly = basis.biquadratic_value(coeffs, lu, lv)
    if chroma is None:
        return np.clip(poly, 0.0, 255.0).astype(np.float32)
    return np.clip(np.maximum(poly, 0.0)[..., None] * chroma, 0.0, 255.0).astype(np.float32)


def _payload_size(fmt: str, pixels: int) -> int:
    return pixels * (9 if fmt == FORMAT_LRGB else 18)


def header_lines(ptm: PTMFile, fmt: str | None = None) -> list[str]:
    """The header lines every format shares, version to biases (``fmt``: the format line, by
    default ``ptm.format``)."""
    h, w = ptm.shape
    if not np.array_equal(ptm.bias, np.round(ptm.bias)):
        raise ValueError(f"PTM biases must be whole numbers, got {ptm.bias}")
    return [
        WRITE_VERSION,
        fmt or ptm.format,
        str(w),
        str(h),
        " ".join(_format_float(s) for s in ptm.scale),
        " ".join(str(int(b)) for b in ptm.bias),
    ]


def write_ptm(path: str | Path, ptm: PTMFile) -> None:
    """Write ``ptm`` as a raw (uncompressed) PTM 1.2 file, atomically
    (:func:`cbm.fitting.io.ptm_jpeg.write_ptm_jpeg` writes the JPEG formats)."""
    header = "\n".join([*header_lines(ptm), ""])
    if ptm.format == FORMAT_LRGB:
        blocks = [ptm.coef_bytes[::-1], ptm.rgb[::-1]]
    else:
        blocks = [ptm.coef_bytes[::-1, :, c, :] for c in range(3)]
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            for block in blocks:
                f.write(np.ascontiguousarray(block, dtype=np.uint8).tobytes())


def _format_float(v: float) -> str:
    """9 significant digits (float32 exact), plain decimals without an exponent, as old readers
    expect."""
    return np.format_float_positional(float(v), precision=9, unique=False, fractional=False, trim="-")


class _Reader:
    """Reads a .ptm header from bytes: lines for version and format, then whitespace tokens."""

    def __init__(self, data: bytes, path: Path):
        self.data, self.path, self.pos = data, path, 0

    def fail(self, what: str) -> CbmError:
        return CbmError(f"{self.path}: {what}")

    def line(self, what: str) -> str:
        end = self.data.find(b"\n", self.pos, self.pos + 256)
        if end < 0:
            raise self.fail(f"no {what} line; not a PTM file, or the file is truncated")
        text = self.data[self.pos : end].strip().decode("ascii", errors="replace")
        self.pos = end + 1
        return text

    def token(self, what: str) -> str:
        data, n = self.data, len(self.data)
        while self.pos < n and data[self.pos] in b" \t\r\n\v\f":
            self.pos += 1
        start = self.pos
        while self.pos < n and self.pos - start <= _MAX_TOKEN and data[self.pos] not in b" \t\r\n\v\f":
            self.pos += 1
        if start == self.pos:
            raise self.fail(f"the header ends before the {what}; the file is truncated")
        return data[start : self.pos].decode("ascii", errors="replace")

    def number(self, what: str, kind: Callable[[str], float]) -> float:
        text = self.token(what)
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            shown = text if len(text) <= 20 else text[:20] + "..."
            raise self.fail(
                f"{what} is {shown!r}, not a {'whole ' if kind is int else ''}number; the header is damaged"
            )
        return value

    def end_of_header(self, last: str = "6 biases") -> None:
        """Skip blanks to the end of the header's last line (``last`` names what it holds): the
        payload starts after its newline."""
        data, n = self.data, len(self.data)
        while self.pos < n and data[self.pos] in b" \t\r":
            self.pos += 1
        if self.pos >= n:
            raise self.fail("the file ends after its header: no coefficients; the file is truncated")
        if data[self.pos] != ord("\n"):
            raise self.fail(f"more than {last}, or no line end after them; the header is damaged")
        self.pos += 1


def read_ptm(path: str | Path) -> PTMFile:
    """Read a PTM_FORMAT_LRGB or PTM_FORMAT_RGB file (version 1.1 or 1.2), raw or JPEG-compressed
    (PTM_FORMAT_JPEG_LRGB, PTM_FORMAT_JPEG_RGB: :mod:`cbm.fitting.io.ptm_jpeg`).

    Raises :class:`CbmError` naming the file and the fault for anything else: another format,
    a damaged header, a truncated or over-long payload, an undecodable JPEG plane.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CbmError(f"{path}: file not found") from None
    except OSError as exc:
        raise CbmError(f"{path}: cannot read ({exc.strerror})") from None
    r = _Reader(data, path)
    version = r.line("version")
    if not version.startswith("PTM_1."):
        raise r.fail(f"not a PTM file (first line {version[:20]!r}, expected PTM_1.2)")
    if version not in READ_VERSIONS:
        raise r.fail(f"PTM version {version!r} is not supported (this reads {' and '.join(READ_VERSIONS)})")
    fmt = r.line("format")
    readable = ", ".join(READ_FORMATS[:-1]) + " and " + READ_FORMATS[-1]
    if fmt in UNSUPPORTED_FORMATS:
        raise r.fail(
            f"{fmt} ({UNSUPPORTED_FORMATS[fmt]}) is not supported: this reads {readable}; "
            "fit a new PTM from the original photographs (cbm fit CAPTURE.lp) if you have them"
        )
    if fmt not in READ_FORMATS:
        raise r.fail(f"unknown PTM format {fmt[:40]!r}; this reads {readable}")
    w = int(r.number("width", int))
    h = int(r.number("height", int))
    if w <= 0 or h <= 0:
        raise r.fail(f"size {w}x{h}: width and height must be positive; the header is damaged")
    scale = np.array([r.number(f"scale {i}", float) for i in range(N_COEFFS)], np.float64)
    bias = np.array([r.number(f"bias {i}", float) for i in range(N_COEFFS)], np.float64)
    reach = np.maximum(np.abs(bias), np.abs(255.0 - bias)) * np.abs(scale)  # the largest |(byte - bias) * scale|
    if not np.all(reach <= MAX_COEFFICIENT):
        i = int(np.argmax(np.where(np.isfinite(reach), reach, np.inf)))
        raise r.fail(
            f"scale {i} ({scale[i]:g}) and bias {i} ({bias[i]:g}) give coefficients beyond {MAX_COEFFICIENT:g} "
            "(not finite as 32-bit floats); the header is damaged"
        )
    if fmt in JPEG_FORMATS:
        from cbm.fitting.io.ptm_jpeg import read_jpeg_body

        return read_jpeg_body(r, fmt, w, h, scale, bias, version)
    r.end_of_header()
    need = _payload_size(fmt, w * h)
    have = len(data) - r.pos
    if have != need:
        what = "truncated" if have < need else f"{have - need} bytes too long"
        raise r.fail(
            f"{have} bytes of coefficients, but a {w}x{h} {fmt} holds {need} "
            f"({need // (w * h)} per pixel): the file is {what}"
        )
    payload = np.frombuffer(data, np.uint8, need, r.pos)
    n = w * h
    if fmt == FORMAT_RGB:
        coef = payload.reshape(3, h, w, N_COEFFS).transpose(1, 2, 0, 3)[::-1]
        rgb = None
    elif version == "PTM_1.1":
        pixels = payload.reshape(h, w, 9)[::-1]
        coef, rgb = pixels[..., :N_COEFFS], pixels[..., N_COEFFS:]
    else:
        coef = payload[: N_COEFFS * n].reshape(h, w, N_COEFFS)[::-1]
        rgb = payload[N_COEFFS * n :].reshape(h, w, 3)[::-1]
    return PTMFile(
        fmt, np.ascontiguousarray(coef), scale, bias, None if rgb is None else np.ascontiguousarray(rgb), version
    )


# --------------------------------------------------------------------------------------------------
# quantisation


@dataclass(frozen=True)
class Quantised:
    """Coefficient bytes (..., 6) uint8 and the header's scale, bias (6,) float64."""

    codes: np.ndarray
    scale: np.ndarray
    bias: np.ndarray


def quantise(coeffs: np.ndarray, grid: tuple[np.ndarray, np.ndarray] | None = None) -> Quantised:
    """Quantise (..., 6) coefficients per coefficient over all leading axes::

        scale = (max - min) / 254      (the header's text, read back, is the scale used)
        bias  = round(-min / scale)
        byte  = clip(round(a / scale + bias), 0, 255),   |a - (byte - bias) scale| <= scale / 2

    A coefficient that is constant gets scale = max(|a|, 1) / 254.  ``grid`` = (scale, bias) of
    the file the coefficients came from is kept when every value lies on it (within 1e-3 of a
    byte), so an imported .ptm is written back byte for byte.
    """
    flat = np.asarray(coeffs, np.float64).reshape(-1, N_COEFFS)
    if not np.all(np.isfinite(flat)):
        raise CbmError("the PTM coefficients hold NaN or infinite values; the model is damaged, refit it")
    if grid is not None:
        scale, bias = (np.asarray(g, np.float64) for g in grid)
        if np.all(scale != 0) and np.array_equal(bias, np.round(bias)):
            pos = flat / scale + bias
            on_grid = np.all(np.abs(pos - np.round(pos)) < 1e-3) and pos.min() > -0.5 and pos.max() < 255.5
            if on_grid:
                q = np.clip(np.round(pos), 0, 255).astype(np.uint8)
                return Quantised(q.reshape(np.shape(coeffs)), scale, bias)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    span = hi - lo
    # a (nearly) constant coefficient would get a zero scale and an unbounded bias
    flat_span = span <= 1e-9 * np.maximum(np.maximum(np.abs(lo), np.abs(hi)), 1e-30)
    span = np.where(flat_span, np.maximum(np.maximum(np.abs(lo), np.abs(hi)), 1.0), span)
    scale = np.array([float(_format_float(s)) for s in span / 254.0])
    bias = np.round(-lo / scale)
    q = np.clip(np.round(flat / scale + bias), 0, 255).astype(np.uint8)
    return Quantised(q.reshape(np.shape(coeffs)), scale, bias)
