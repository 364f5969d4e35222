"""The HP ``.ptm`` header and what both payload readers share (the raw ones of
:mod:`cbm.fitting.formats.ptm.ptmfile`, the JPEG one of :mod:`cbm.fitting.formats.ptm.ptm_jpeg`): the format names,
:class:`PTMFile`, the header's lines and its tokenising reader.  The format is described in
:mod:`cbm.fitting.formats.ptm.ptmfile`, which reads and writes whole files."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError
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


def payload_size(fmt: str, pixels: int) -> int:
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
        " ".join(format_float(s) for s in ptm.scale),
        " ".join(str(int(b)) for b in ptm.bias),
    ]


def format_float(v: float) -> str:
    """9 significant digits (float32 exact), plain decimals without an exponent, as old readers
    expect."""
    return np.format_float_positional(float(v), precision=9, unique=False, fractional=False, trim="-")


class HeaderReader:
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
