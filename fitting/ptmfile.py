"""RTI interchange: HP ``.ptm`` files (read and write) and normal maps.

The .ptm format (HP Labs "PTM file format 1.2"; cross-checked against the open reader/writer of
cceh/rti ``rti-builder/ptmlib.c``)::

    PTM_1.2                      version line (PTM_1.1 is read too)
    PTM_FORMAT_LRGB              format line: PTM_FORMAT_LRGB or PTM_FORMAT_RGB (raw payloads)
    W H                          width and height: whitespace separated, on one line or two
    s0 s1 s2 s3 s4 s5            6 scales (floats)  } on one line each or split anywhere:
    b0 b1 b2 b3 b4 b5            6 biases (ints)    } the header is read as tokens
    <payload>                    starts after the line end that follows the last bias

Coefficients a0..a5 multiply lu^2, lv^2, lu lv, lu, lv, 1 and are stored one byte each,
dequantised as ``a = (byte - bias) * scale``.  Rows run bottom to top.  Payloads:

- LRGB 1.2: a block of W*H pixels x 6 coefficient bytes, then a block of W*H x 3 RGB bytes;
- LRGB 1.1: W*H pixels x 9 bytes (a0..a5, R, G, B) interleaved;
- RGB: three blocks (R, G, B) of W*H pixels x 6 coefficient bytes; one scale/bias set for all.

Colour space
------------
A .ptm lives in display space.  RTIViewer shows a pixel as (rti-builder's ``ptm_write_jpeg``)::

    LRGB: out_c = clip(P(lu, lv) * rgb_c / 255, 0, 255)      P in 0-255 units, rgb_c a byte
    RGB:  out_c = clip(P_c(lu, lv), 0, 255)

with no linearisation.  So:

- **Import** (:func:`ptm_to_model`) keeps those display values: the model gets ``ptm.a_i = a_i /
  255`` and ``ptm.R/G/B = rgb / 255``, and metadata ``"color_space": "linear"`` (so the one
  ``encode`` of :func:`fitting.evaluate.render_ptm` and of the shaders is the identity, a clip to
  [0, 1]) and ``"ptm_space": "display"``.  Then ``render_ptm(model, [light]) * 255`` is exactly
  RTIViewer's pixel (before its rounding to bytes), on the CPU and on the GPU alike.
  An RGB file has three polynomials, which the LRGB model cannot hold exactly: it is converted by
  fitting an LRGB PTM to its own RTIViewer renders at :data:`SAMPLE_LIGHTS` directions (the
  conversion error is printed and kept in the metadata; zero when the three channels are
  proportional).
- **Export** (:func:`export_ptm`) fits the .ptm in display space: from a model, a display-space
  PTM is fitted per pixel to the model's own renders, encoded to its colour space's display values
  (sRGB 0-255), at :data:`SAMPLE_LIGHTS` directions spread uniformly over the light disk (one
  pseudo-inverse for all pixels, as every PTM fit here); from a capture, straight to its photos'
  display values (what PTMfitter does).  A model already in display space (an imported .ptm) is
  copied, with no refit.  LRGB luminance is the mean of R, G, B; each pixel's chroma is then
  scaled so that its brightest channel is 1 (RGB byte 255, the most precise bytes), the
  polynomial carrying the rest.

Quantisation (:func:`quantise`): per coefficient, over all pixels (and channels),
``scale = (max - min) / 254`` and the integer ``bias = round(-min / scale)``: every value in
[min, max] lands on a byte with a rounding error of at most scale / 2 (PTMfitter's /256 with a
fractional bias cannot be written as the integer biases of the header).

Normal maps (:func:`normal_map`, :func:`write_normal_map`): R = x (image right), G = y (image
top), B = z (toward the camera); PNG as round((n + 1) / 2 * 255) in 8 bits, no sRGB; EXR as the raw
float components of n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from . import basis, colour
from .capture import Capture, tile_rows
from .errors import CbmError
from .fileio import atomic_output, write_exr_rgb, write_png
from .lights import make_light
from .linsolve import masked_lstsq
from .modelfile import CONVENTIONS, FORMAT as MODEL_FORMAT, PTM_CHANNELS, VERSION as MODEL_VERSION, Model, read_model

PTM_SUFFIX = ".ptm"
FORMAT_LRGB = "PTM_FORMAT_LRGB"
FORMAT_RGB = "PTM_FORMAT_RGB"
FORMATS = {"lrgb": FORMAT_LRGB, "rgb": FORMAT_RGB}
READ_VERSIONS = ("PTM_1.1", "PTM_1.2")
WRITE_VERSION = "PTM_1.2"
#: formats of the PTM family that this reader recognises but does not decode
UNSUPPORTED_FORMATS = {
    "PTM_FORMAT_LUM": "luminance-only (LUM)",
    "PTM_FORMAT_JPEG_RGB": "JPEG-compressed",
    "PTM_FORMAT_JPEG_LRGB": "JPEG-compressed",
    "PTM_FORMAT_JPEGLS_RGB": "JPEG-LS-compressed",
    "PTM_FORMAT_JPEGLS_LRGB": "JPEG-LS-compressed",
}
N_COEFFS = 6
#: light directions a display-space PTM is fitted at, when the samples are renders
SAMPLE_LIGHTS = 64
#: radius of the (lu, lv) disk they cover: elevations down to about 8 degrees
SAMPLE_RADIUS = 0.99
#: the few lights at which export reports the rendered quantisation error: overhead, and four
#: azimuths at 45 and at 20 degrees of elevation
CHECK_ELEVATIONS_DEG = (45.0, 20.0)
#: longest header token read (a number); anything longer is not a number
_MAX_TOKEN = 64


# --------------------------------------------------------------------------------------------------
# the file


@dataclass(frozen=True)
class PTMFile:
    """One .ptm file's content, rows top first (as every image in memory here).

    coef_bytes : (H, W, 6) uint8 for LRGB, (H, W, 3, 6) for RGB (channel, coefficient);
    rgb : (H, W, 3) uint8 for LRGB, None for RGB;  scale, bias : (6,) float64.
    """

    format: str
    coef_bytes: np.ndarray
    scale: np.ndarray
    bias: np.ndarray
    rgb: np.ndarray | None = None
    version: str = WRITE_VERSION

    @property
    def shape(self) -> tuple[int, int]:
        return self.coef_bytes.shape[0], self.coef_bytes.shape[1]

    @property
    def coeffs(self) -> np.ndarray:
        """Dequantised coefficients ``(byte - bias) * scale``, 0-255 units, float32, shaped as
        :attr:`coef_bytes`."""
        return ((self.coef_bytes.astype(np.float64) - self.bias) * self.scale).astype(np.float32)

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


def write_ptm(path: str | Path, ptm: PTMFile) -> None:
    """Write ``ptm`` as a raw (uncompressed) PTM 1.2 file, atomically."""
    h, w = ptm.shape
    if not np.array_equal(ptm.bias, np.round(ptm.bias)):
        raise ValueError(f"PTM biases must be whole numbers, got {ptm.bias}")
    header = "\n".join([
        WRITE_VERSION, ptm.format, str(w), str(h),
        " ".join(_format_float(s) for s in ptm.scale),
        " ".join(str(int(b)) for b in ptm.bias), ""])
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
        text = self.data[self.pos:end].strip().decode("ascii", errors="replace")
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
        return data[start:self.pos].decode("ascii", errors="replace")

    def number(self, what: str, kind: Callable[[str], float]) -> float:
        text = self.token(what)
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            shown = text if len(text) <= 20 else text[:20] + "..."
            raise self.fail(f"{what} is {shown!r}, not a {'whole ' if kind is int else ''}number; the header is damaged")
        return value

    def end_of_header(self) -> None:
        """Skip blanks to the end of the bias line: the payload starts after its newline."""
        data, n = self.data, len(self.data)
        while self.pos < n and data[self.pos] in b" \t\r":
            self.pos += 1
        if self.pos >= n:
            raise self.fail("the file ends after its header: no coefficients; the file is truncated")
        if data[self.pos] != ord("\n"):
            raise self.fail("more than 6 biases, or no line end after them; the header is damaged")
        self.pos += 1


def read_ptm(path: str | Path) -> PTMFile:
    """Read a raw PTM_FORMAT_LRGB or PTM_FORMAT_RGB file (version 1.1 or 1.2).

    Raises :class:`CbmError` naming the file and the fault for anything else: another format,
    a damaged header, a truncated or over-long payload.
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
    if fmt in UNSUPPORTED_FORMATS:
        raise r.fail(f"{fmt} ({UNSUPPORTED_FORMATS[fmt]}) is not supported; save it from RTIViewer or "
                     f"PTMfitter as {FORMAT_LRGB} or {FORMAT_RGB}")
    if fmt not in (FORMAT_LRGB, FORMAT_RGB):
        raise r.fail(f"unknown PTM format {fmt[:40]!r}; this reads {FORMAT_LRGB} and {FORMAT_RGB}")
    w = int(r.number("width", int))
    h = int(r.number("height", int))
    if w <= 0 or h <= 0:
        raise r.fail(f"size {w}x{h}: width and height must be positive; the header is damaged")
    scale = np.array([r.number(f"scale {i}", float) for i in range(N_COEFFS)], np.float64)
    bias = np.array([r.number(f"bias {i}", float) for i in range(N_COEFFS)], np.float64)
    r.end_of_header()
    need = _payload_size(fmt, w * h)
    have = len(data) - r.pos
    if have != need:
        what = "truncated" if have < need else f"{have - need} bytes too long"
        raise r.fail(f"{have} bytes of coefficients, but a {w}x{h} {fmt} holds {need} "
                     f"({need // (w * h)} per pixel): the file is {what}")
    payload = np.frombuffer(data, np.uint8, need, r.pos)
    n = w * h
    if fmt == FORMAT_RGB:
        coef = payload.reshape(3, h, w, N_COEFFS).transpose(1, 2, 0, 3)[::-1]
        rgb = None
    elif version == "PTM_1.1":
        pixels = payload.reshape(h, w, 9)[::-1]
        coef, rgb = pixels[..., :N_COEFFS], pixels[..., N_COEFFS:]
    else:
        coef = payload[:N_COEFFS * n].reshape(h, w, N_COEFFS)[::-1]
        rgb = payload[N_COEFFS * n:].reshape(h, w, 3)[::-1]
    return PTMFile(fmt, np.ascontiguousarray(coef), scale, bias,
                   None if rgb is None else np.ascontiguousarray(rgb), version)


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


# --------------------------------------------------------------------------------------------------
# display-space fits


def sample_directions(n: int = SAMPLE_LIGHTS, radius: float = SAMPLE_RADIUS) -> np.ndarray:
    """(n, 3) unit light directions spread uniformly over the (lu, lv) disk of ``radius``
    (a Fibonacci spiral: r_k = radius sqrt((k + 1/2) / n), golden-angle azimuths)."""
    k = np.arange(n) + 0.5
    r = radius * np.sqrt(k / n)
    theta = k * np.pi * (3.0 - np.sqrt(5.0))
    x, y = r * np.cos(theta), r * np.sin(theta)
    return np.stack([x, y, np.sqrt(1.0 - x * x - y * y)], axis=1)


def check_directions() -> np.ndarray:
    """(9, 3): overhead, and azimuths 45, 135, 225, 315 degrees at each of CHECK_ELEVATIONS_DEG."""
    dirs = [(0.0, 0.0, 1.0)]
    for el in np.deg2rad(CHECK_ELEVATIONS_DEG):
        for az in np.deg2rad([45.0, 135.0, 225.0, 315.0]):
            dirs.append((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)))
    return np.array(dirs)


#: a row band of display samples: rows (r0, r1), values (N, h, W, 3) float32 in 0..255, and
#: usable samples (N, h, W) bool or None for all
Band = tuple[tuple[int, int], np.ndarray, np.ndarray | None]


@dataclass(frozen=True)
class Error8:
    """An error in 8-bit display levels: RMS and maximum of |difference| over channels."""

    rms: float
    max: float

    def __str__(self) -> str:
        return f"RMS {self.rms:.2f}, max {self.max:.1f}"


class _ErrorSum:
    def __init__(self):
        self.sse, self.count, self.max = 0.0, 0, 0.0

    def add(self, d: np.ndarray) -> None:
        if d.size:
            d = d.astype(np.float64)
            self.sse += float(np.sum(d * d))
            self.count += d.size
            self.max = max(self.max, float(np.abs(d).max()))

    def result(self) -> Error8:
        return Error8(math.sqrt(self.sse / max(self.count, 1)), self.max)


@dataclass(frozen=True)
class DisplayFit:
    """A display-space PTM before quantisation, rows top first.

    coeffs : (H, W, 6) LRGB or (H, W, 3, 6) RGB, polynomial in 0-255 units;
    chroma : (H, W, 3), brightest channel 1 (LRGB), or None (RGB);
    error : against the samples it was fitted to, at the fit's lights.
    """

    format: str
    coeffs: np.ndarray
    chroma: np.ndarray | None
    error: Error8
    grid: tuple[np.ndarray, np.ndarray] | None = None  # (scale, bias) to keep, see quantise

    def quantised(self) -> PTMFile:
        q = quantise(self.coeffs, self.grid)
        rgb = None
        if self.chroma is not None:
            rgb = np.clip(np.round(self.chroma * 255.0), 0, 255).astype(np.uint8)
        return PTMFile(self.format, q.codes, q.scale, q.bias, rgb)


def fit_display(bands: Iterator[Band], directions: np.ndarray, shape: tuple[int, int], fmt: str) -> DisplayFit:
    """Fit a display-space PTM of format ``fmt`` to row bands of display samples.

    LRGB: :func:`fitting.ptm.fit_tile` on the samples (luminance = mean of R, G, B, least-squares
    chroma), then per pixel chroma /= m and a_i *= m with m = max_c chroma_c, so the brightest
    channel is 1.  RGB: one biquadratic per channel.  Both: one pseudo-inverse of the shared
    (N, 6) design for pixels with all samples usable, batched normal equations for the rest.
    directions : (N, 3) the samples' lights.
    """
    from .ptm import fit_tile

    design = basis.biquadratic(*basis.light_uv(directions)).astype(np.float32)
    h, w = shape
    lrgb = fmt == FORMAT_LRGB
    coeffs = np.empty((h, w, N_COEFFS) if lrgb else (h, w, 3, N_COEFFS), np.float32)
    chroma = np.empty((h, w, 3), np.float32) if lrgb else None
    err = _ErrorSum()
    for (r0, r1), values, valid in bands:
        n = values.shape[0]
        flat = values.reshape(n, -1, 3)
        ok = np.ones(flat.shape[:2], bool) if valid is None else valid.reshape(n, -1)
        if lrgb:
            c, k, _ = fit_tile(flat, ok, design)
            peak = k.max(axis=1, keepdims=True)
            # a pixel black in every channel keeps its (zero) chroma and polynomial as they are
            peak = np.where(peak > 1e-6, peak, 1.0).astype(np.float32)
            c, k = c * peak, k / peak
            fitted = display_value(c[None], k[None], design[:, 3:4], design[:, 4:5])
            chroma[r0:r1] = k.reshape(r1 - r0, w, 3)
        else:
            c = np.stack([masked_lstsq(design, flat[..., ch], ok) for ch in range(3)], axis=1)
            fitted = display_value(c[None], None, design[:, 3:4, None], design[:, 4:5, None])
        coeffs[r0:r1] = c.reshape(coeffs[r0:r1].shape)
        err.add((fitted - flat)[ok])
    return DisplayFit(fmt, coeffs, chroma, err.result())


def model_bands(model: Model, which: str, directions: np.ndarray) -> Iterator[Band]:
    """Display samples of ``model``'s ``which`` renders at ``directions``: encode(render) * 255 in
    the model's colour space, by row bands (all samples usable)."""
    from .evaluate import render

    model.require(which)
    lights = [make_light(d) for d in directions]
    h, w = model.shape
    step = tile_rows(len(lights), w)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        band = Model({k: v[r0:r1] for k, v in model.channels.items()}, model.meta)
        values = np.stack([colour.encode(render(band, which, [l]), model.color_space) for l in lights])
        yield (r0, r1), values * np.float32(255.0), None


def capture_bands(capture: Capture) -> Iterator[Band]:
    """The photos' display values (encode(decoded photo) * 255 in the capture's colour space: the
    stored bytes of 8-bit photos) by row bands; saturated samples unusable."""
    for t in capture.tiles():
        yield t.rows, colour.encode(t.full, capture.color_space) * np.float32(255.0), t.valid


def ptm_bands(ptm: PTMFile, directions: np.ndarray) -> Iterator[Band]:
    """RTIViewer's renders of ``ptm`` at ``directions`` (:meth:`PTMFile.display`), by row bands."""
    h, w = ptm.shape
    lu, lv = basis.light_uv(directions)
    coeffs, chroma = ptm.coeffs, ptm.chroma
    step = tile_rows(len(lu), w)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        c = coeffs[r0:r1]
        k = None if chroma is None else chroma[r0:r1]
        yield (r0, r1), np.stack([display_value(c, k, u, v) for u, v in zip(lu, lv)]), None


# --------------------------------------------------------------------------------------------------
# model <-> file


def is_display_model(model: Model) -> bool:
    """True for a model whose PTM already holds display values (an imported .ptm)."""
    return model.meta.get("ptm_space") == "display"


@dataclass(frozen=True)
class ExportReport:
    """What exporting cost, in 8-bit levels unless said otherwise.

    fit : the display-space PTM against its samples (None when copied: an imported .ptm);
    samples : what it was fitted to;  coeff_rms, coeff_max : (6,) quantisation error per
    coefficient in 0-255 polynomial units;  render : quantised against unquantised PTM, at
    :func:`check_directions`.
    """

    fit: Error8 | None
    samples: str
    coeff_rms: tuple[float, ...]
    coeff_max: tuple[float, ...]
    render: Error8

    def lines(self) -> list[str]:
        names = basis.BIQUADRATIC_TERMS
        out = []
        if self.fit is None:
            out.append(f"  {self.samples}")
        else:
            out.append(f"  display-space fit to {self.samples}: {self.fit} (8-bit levels)")
        out.append("  quantisation, coefficients (0-255 units, RMS/max): "
                   + ", ".join(f"{n} {r:.3f}/{m:.3f}" for n, r, m in zip(names, self.coeff_rms, self.coeff_max)))
        out.append(f"  quantisation, renders at {len(check_directions())} lights: {self.render} (8-bit levels)")
        return out


def _display_copy(model: Model) -> DisplayFit:
    """The PTM of a display-space model in file units (a_i * 255, chroma); a pixel whose chroma
    exceeds 1 (byte 255) is rescaled to a brightest channel of 1, the others are kept, and so is
    the quantisation grid of the .ptm it was imported from."""
    coeffs = model.stack(PTM_CHANNELS[:6]) * np.float32(255.0)
    chroma = model.stack(PTM_CHANNELS[6:])
    peak = np.maximum(chroma.max(axis=-1, keepdims=True), 1.0).astype(np.float32)
    info = model.meta.get("ptm_file") or {}
    grid = (info["scale"], info["bias"]) if "scale" in info and "bias" in info else None
    return DisplayFit(FORMAT_LRGB, coeffs * peak, chroma / peak, Error8(0.0, 0.0), grid)


def _as_format(fit: DisplayFit, fmt: str) -> DisplayFit:
    """An LRGB fit as RGB, or unchanged: P_c = chroma_c * P renders the same, as
    clip(max(P, 0) chroma_c) = clip(chroma_c P) for chroma_c >= 0."""
    if fit.format == fmt:
        return fit
    coeffs = fit.chroma[..., :, None] * fit.coeffs[..., None, :]
    return DisplayFit(fmt, coeffs.astype(np.float32), None, fit.error)  # a new grid: products


def export_ptm(source: Model | Capture, fmt: str = FORMAT_LRGB, which: str = "ptm") -> tuple[PTMFile, ExportReport]:
    """A quantised display-space PTM of ``source`` (see the module docstring) and its errors.

    source : a model (its ``which`` renders are the samples; a display-space PTM is copied) or a
    capture (its photos are).
    """
    copied = False
    if isinstance(source, Capture):
        source.require_lights(N_COEFFS, "PTM")
        fit = fit_display(capture_bands(source), source.directions, source.shape, fmt)
        samples = f"the {source.n_lights} photos"
    elif which == "ptm" and is_display_model(source):
        source.require("ptm")
        fit, copied = _as_format(_display_copy(source), fmt), True
        samples = "copied: the model is already a display-space PTM"
    else:
        dirs = sample_directions()
        fit = fit_display(model_bands(source, which, dirs), dirs, source.shape, fmt)
        samples = f"the model's {which.upper()} renders at {len(dirs)} lights"
    ptm = fit.quantised()
    d = (ptm.coeffs.astype(np.float64) - fit.coeffs).reshape(-1, N_COEFFS)
    return ptm, ExportReport(None if copied else fit.error, samples, tuple(np.sqrt(np.mean(d * d, axis=0))),
                             tuple(np.abs(d).max(axis=0)), _render_error(ptm, fit))


def _render_error(ptm: PTMFile, fit: DisplayFit) -> Error8:
    """Quantised ``ptm`` against the unquantised ``fit`` rendered at :func:`check_directions`."""
    err = _ErrorSum()
    h, w = ptm.shape
    coeffs, chroma = ptm.coeffs, ptm.chroma
    step = tile_rows(1, w)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        chroma_q = None if chroma is None else chroma[r0:r1]
        chroma_f = None if fit.chroma is None else fit.chroma[r0:r1]
        for lu, lv, _ in check_directions():
            err.add(display_value(coeffs[r0:r1], chroma_q, lu, lv) - display_value(fit.coeffs[r0:r1], chroma_f, lu, lv))
    return err.result()


def ptm_to_model(ptm: PTMFile, source: str | Path | None = None) -> Model:
    """A display-space PTM-only model of ``ptm`` (see the module docstring: render_ptm * 255 is
    RTIViewer's pixel).  An RGB file is converted to LRGB by a fit to its renders."""
    from .ptm import ptm_normals

    meta: dict = {
        "format": MODEL_FORMAT, "version": MODEL_VERSION,
        "color_space": "linear",
        "ptm_space": "display",
        "conventions": {**CONVENTIONS, "values": "display values 0..1 of an imported .ptm (RTIViewer's pixel / 255); "
                                                 "rendering at a light reproduces RTIViewer's view"},
        "source": str(source) if source is not None else None,
        "ptm_file": {"format": ptm.format, "version": ptm.version,
                     "scale": [float(s) for s in ptm.scale], "bias": [float(b) for b in ptm.bias]},
        "fit": {"models": ["ptm"]},
    }
    if ptm.format == FORMAT_LRGB:
        coeffs, chroma = ptm.coeffs, ptm.rgb.astype(np.float32) / np.float32(255.0)
    else:
        dirs = sample_directions()
        fit = fit_display(ptm_bands(ptm, dirs), dirs, ptm.shape, FORMAT_LRGB)
        coeffs, chroma = fit.coeffs, fit.chroma
        meta["errors"] = {"ptm": {"rgb_to_lrgb_rms_8bit": fit.error.rms, "rgb_to_lrgb_max_8bit": fit.error.max}}
    coeffs = coeffs / np.float32(255.0)
    channels = {name: coeffs[..., i] for i, name in enumerate(PTM_CHANNELS[:6])}
    channels.update({name: chroma[..., i] for i, name in enumerate(PTM_CHANNELS[6:])})
    normals = ptm_normals(coeffs)
    channels.update({f"ptm.normal.{c}": normals[..., i] for i, c in enumerate("xyz")})
    return Model({k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}, meta,
                 Path(source) if source is not None else None)


def read_ptm_model(path: str | Path) -> Model:
    """Read a .ptm file as a display-space PTM model (:func:`ptm_to_model`)."""
    return ptm_to_model(read_ptm(path), path)


def load_any_model(path: str | Path) -> Model:
    """A model from a cbm model file (.exr) or an RTI .ptm file, by the file's suffix."""
    path = Path(path)
    if path.suffix.lower() == PTM_SUFFIX:
        return read_ptm_model(path)
    return read_model(path)


# --------------------------------------------------------------------------------------------------
# normal maps

NORMAL_SOURCES = ("ptm", "cbm")
NORMAL_SUFFIXES = (".png", ".exr")


def normal_map(model: Model, source: str = "ptm") -> np.ndarray:
    """(H, W, 3) float32 unit normals (x right, y up, z toward the camera) of ``model``:

    ptm: the light direction maximising the PTM (:func:`fitting.ptm.ptm_normals`);
    cbm: the CBM direct term (:func:`fitting.evaluate.cbm_normals`).
    """
    from .evaluate import cbm_normals, cbm_planes
    from .ptm import ptm_normals

    if source == "ptm":
        model.require("ptm")
        return ptm_normals(model.stack(PTM_CHANNELS[:6]))
    if source == "cbm":
        return cbm_normals(cbm_planes(model)["direct"])
    raise ValueError(f"unknown normal source {source!r}; choose from {', '.join(NORMAL_SOURCES)}")


def write_normal_map(path: str | Path, normals: np.ndarray) -> None:
    """Write (H, W, 3) unit normals: PNG as round((n + 1) / 2 * 255) 8-bit (no sRGB), EXR as raw n."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        write_png(path, np.clip(np.round((normals + 1.0) * 127.5), 0, 255).astype(np.uint8))
    elif suffix == ".exr":
        write_exr_rgb(path, normals.astype(np.float32))
    else:
        raise CbmError(f"{path}: write a normal map as .png (8-bit) or .exr (float)")
