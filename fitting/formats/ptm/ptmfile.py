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
some predicted from others, after more header lines: :mod:`cbm.fitting.formats.ptm.ptm_jpeg`.  Reading
one gives the :class:`PTMFile` of the raw format (``format`` LRGB or RGB, ``file_format`` the
JPEG format line).  Recognised but refused: PTM_FORMAT_LUM, PTM_FORMAT_PTM_LUT,
PTM_FORMAT_PTM_C_LUT and the JPEG-LS formats (:data:`UNSUPPORTED_FORMATS`).

Quantisation (:func:`quantise`): per coefficient, over all pixels (and channels),
``scale = (max - min) / 254`` and the integer ``bias = round(-min / scale)``: every value in
[min, max] lands on a byte with a rounding error of at most scale / 2 (PTMfitter's /256 with a
fractional bias cannot be written as the integer biases of the header).

How a .ptm's display values meet the models' linear radiance: :mod:`cbm.fitting.formats.ptm.display_ptm`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_output
from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.ptm.ptm_header import (
    FORMAT_JPEG_LRGB,
    FORMAT_JPEG_RGB,
    FORMAT_LRGB,
    FORMAT_RGB,
    FORMATS,
    JPEG_FORMATS,
    MAX_COEFFICIENT,
    N_COEFFS,
    PTM_SUFFIX,
    READ_FORMATS,
    READ_VERSIONS,
    UNSUPPORTED_FORMATS,
    WRITE_VERSION,
    HeaderReader,
    PTMFile,
    display_value,
    format_float,
    header_lines,
    payload_size,
)
from cbm.fitting.formats.ptm.ptm_jpeg import read_jpeg_body

#: what users of .ptm files import from here (the header's names live in ptm_header, shared with
#: the JPEG payloads' reader)
__all__ = [
    "FORMAT_JPEG_LRGB",
    "FORMAT_JPEG_RGB",
    "FORMAT_LRGB",
    "FORMAT_RGB",
    "FORMATS",
    "JPEG_FORMATS",
    "MAX_COEFFICIENT",
    "N_COEFFS",
    "PTM_SUFFIX",
    "READ_FORMATS",
    "READ_VERSIONS",
    "UNSUPPORTED_FORMATS",
    "WRITE_VERSION",
    "PTMFile",
    "Quantised",
    "display_value",
    "header_lines",
    "quantise",
    "read_ptm",
    "write_ptm",
]


def write_ptm(path: str | Path, ptm: PTMFile) -> None:
    """Write ``ptm`` as a raw (uncompressed) PTM 1.2 file, atomically
    (:func:`cbm.fitting.formats.ptm.ptm_jpeg.write_ptm_jpeg` writes the JPEG formats)."""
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


def read_ptm(path: str | Path) -> PTMFile:
    """Read a PTM_FORMAT_LRGB or PTM_FORMAT_RGB file (version 1.1 or 1.2), raw or JPEG-compressed
    (PTM_FORMAT_JPEG_LRGB, PTM_FORMAT_JPEG_RGB: :mod:`cbm.fitting.formats.ptm.ptm_jpeg`).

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
    r = HeaderReader(data, path)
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
        return read_jpeg_body(r, fmt, w, h, scale, bias, version)
    r.end_of_header()
    need = payload_size(fmt, w * h)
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
    scale = np.array([float(format_float(s)) for s in span / 254.0])
    bias = np.round(-lo / scale)
    q = np.clip(np.round(flat / scale + bias), 0, 255).astype(np.uint8)
    return Quantised(q.reshape(np.shape(coeffs)), scale, bias)
