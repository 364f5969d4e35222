"""Display-space PTMs: a .ptm imported as a model, a model or a capture exported as a .ptm.

Colour space
------------
A .ptm lives in display space.  RTIViewer shows a pixel as (rti-builder's ``ptm_write_jpeg``)::

    LRGB: out_c = clip(P(lu, lv) * rgb_c / 255, 0, 255)      P in 0-255 units, rgb_c a byte
    RGB:  out_c = clip(P_c(lu, lv), 0, 255)

with no linearisation.  So:

- **Import** (:func:`ptm_to_model`) keeps those display values: the model gets ``ptm.a_i = a_i /
  255`` and ``ptm.R/G/B = rgb / 255``, and metadata ``"color_space": "linear"`` (so the one
  ``encode`` of :func:`cbm.fitting.models.reference.render_ptm` and of the shaders is the identity, a clip to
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
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import Capture, tile_rows
from cbm.fitting.core import colour
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import CONVENTIONS, check_coefficients
from cbm.fitting.formats.exr.modelfile import FORMAT as MODEL_FORMAT
from cbm.fitting.formats.exr.modelfile import VERSION as MODEL_VERSION
from cbm.fitting.formats.ptm.ptmfile import (
    FORMAT_LRGB,
    FORMAT_RGB,
    N_COEFFS,
    PTMFile,
    display_value,
    quantise,
    read_ptm,
)
from cbm.fitting.models import basis
from cbm.fitting.models.model import PTM_CHANNELS, PTM_RGB_CHANNELS, Model
from cbm.fitting.models.reference import ptm_planes
from cbm.fitting.numerics.linsolve import masked_lstsq

#: light directions a display-space PTM is fitted at, when the samples are renders
SAMPLE_LIGHTS = 64
#: radius of the (lu, lv) disk they cover: elevations down to about 8 degrees
SAMPLE_RADIUS = 0.99
#: bytes of the samples of one row band (RGB float32 at every light): bands of a few dozen rows,
#: few enough that a band's fixed costs (its renders' matrix product, its fit's solve) stay small
SAMPLE_BYTES = 48 << 20
#: the few lights at which export reports the rendered quantisation error: overhead, and four
#: azimuths at 45 and at 20 degrees of elevation
CHECK_ELEVATIONS_DEG = (45.0, 20.0)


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


class ErrorSum:
    """The RMS and maximum of differences added band by band (float32 bands, summed in float64
    across them)."""

    def __init__(self):
        self.sse, self.count, self.max = 0.0, 0, 0.0

    def add(self, d: np.ndarray) -> None:
        if d.size:
            flat = np.ascontiguousarray(d, np.float32).reshape(-1)
            self.sse += float(np.dot(flat, flat))
            self.count += flat.size
            self.max = max(self.max, float(flat.max()), -float(flat.min()))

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

    LRGB: :func:`cbm.fitting.models.ptm.fit_tile` on the samples (luminance = mean of R, G, B, least-squares
    chroma), then per pixel chroma /= m and a_i *= m with m = max_c chroma_c, so the brightest
    channel is 1.  RGB: one biquadratic per channel.  Both: one pseudo-inverse of the shared
    (N, 6) design for pixels with all samples usable, batched normal equations for the rest.
    directions : (N, 3) the samples' lights.
    """
    from cbm.fitting.models.ptm import fit_tile

    design = basis.biquadratic(*basis.light_uv(directions)).astype(np.float32)
    h, w = shape
    lrgb = fmt == FORMAT_LRGB
    coeffs = np.empty((h, w, N_COEFFS) if lrgb else (h, w, 3, N_COEFFS), np.float32)
    chroma = np.empty((h, w, 3), np.float32) if lrgb else None
    err = ErrorSum()
    for (r0, r1), values, valid in bands:
        n = values.shape[0]
        flat = values.reshape(n, -1, 3)
        ok = None if valid is None else valid.reshape(n, -1)
        if lrgb:
            c, k, _ = fit_tile(flat, ok, design, residual=False)
            peak = k.max(axis=1, keepdims=True)
            # a pixel black in every channel keeps its (zero) chroma and polynomial as they are
            peak = np.where(peak > 1e-6, peak, 1.0).astype(np.float32)
            c, k = c * peak, k / peak
            # display_value at every sample's light, the polynomial as one product with the design
            poly = np.maximum(design @ c.T, 0.0)
            fitted = np.clip(poly[..., None] * k[None], 0.0, 255.0)
            chroma[r0:r1] = k.reshape(r1 - r0, w, 3)
        else:
            c = np.stack([masked_lstsq(design, flat[..., ch], ok) for ch in range(3)], axis=1)
            fitted = display_value(c[None], None, design[:, 3:4, None], design[:, 4:5, None])
        coeffs[r0:r1] = c.reshape(coeffs[r0:r1].shape)
        fitted -= flat
        err.add(fitted if ok is None else fitted[ok])
    return DisplayFit(fmt, coeffs, chroma, err.result())


def model_bands(model: Model, which: str, directions: np.ndarray) -> Iterator[Band]:
    """Display samples of ``model``'s ``which`` renders at ``directions``: encode(render) * 255 in
    the model's colour space, by row bands (all samples usable) of :data:`SAMPLE_BYTES`."""
    from cbm.fitting.models.reference import at_lights

    model.require(which)
    lights = [make_light(d) for d in directions]
    h, w = model.shape
    step = tile_rows(len(lights), w, SAMPLE_BYTES)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        values = at_lights(Model({k: v[r0:r1] for k, v in model.channels.items()}, model.meta), which, lights)
        values = colour.encode(values, model.color_space)
        values *= np.float32(255.0)
        yield (r0, r1), values, None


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
        out.append(
            "  quantisation, coefficients (0-255 units, RMS/max): "
            + ", ".join(f"{n} {r:.3f}/{m:.3f}" for n, r, m in zip(names, self.coeff_rms, self.coeff_max))
        )
        out.append(f"  quantisation, renders at {len(check_directions())} lights: {self.render} (8-bit levels)")
        return out


def _display_copy(model: Model) -> DisplayFit:
    """The PTM of a display-space model in file units (a_i * 255, chroma); a pixel whose chroma
    exceeds 1 (byte 255) is rescaled to a brightest channel of 1, the others are kept, and so is
    the quantisation grid of the .ptm it was imported from.  The RGB form is copied as it is."""
    info = model.meta.get("ptm_file") or {}
    grid = (info["scale"], info["bias"]) if "scale" in info and "bias" in info else None
    if model.ptm_form == "rgb":
        coeffs = ptm_planes(model)[0] * np.float32(255.0)
        return DisplayFit(FORMAT_RGB, coeffs, None, Error8(0.0, 0.0), grid)
    coeffs = model.stack(PTM_CHANNELS[:6]) * np.float32(255.0)
    chroma = model.stack(PTM_CHANNELS[6:])
    peak = np.maximum(chroma.max(axis=-1, keepdims=True), 1.0).astype(np.float32)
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
    elif which == "ptm" and is_display_model(source) and (source.ptm_form == "lrgb" or fmt == FORMAT_RGB):
        # an LRGB PTM is also an RGB one; an RGB one as LRGB is refitted below, to its renders
        fit, copied = _as_format(_display_copy(source), fmt), True
        samples = "copied: the model is already a display-space PTM"
    else:
        dirs = sample_directions()
        fit = fit_display(model_bands(source, which, dirs), dirs, source.shape, fmt)
        samples = f"the model's {which.upper()} renders at {len(dirs)} lights"
    ptm = fit.quantised()
    d = (ptm.coeffs.astype(np.float64) - fit.coeffs).reshape(-1, N_COEFFS)
    return ptm, ExportReport(
        None if copied else fit.error,
        samples,
        tuple(np.sqrt(np.mean(d * d, axis=0))),
        tuple(np.abs(d).max(axis=0)),
        _render_error(ptm, fit),
    )


def _render_error(ptm: PTMFile, fit: DisplayFit) -> Error8:
    """Quantised ``ptm`` against the unquantised ``fit`` rendered at :func:`check_directions`."""
    err = ErrorSum()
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
    RTIViewer's pixel), in the file's form: LRGB, or RGB (a polynomial per colour, no refit)."""

    meta: dict = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "color_space": "linear",
        "ptm_space": "display",
        "conventions": {
            **CONVENTIONS,
            "values": "display values 0..1 of an imported .ptm (RTIViewer's pixel / 255); "
            "rendering at a light reproduces RTIViewer's view",
        },
        "source": str(source) if source is not None else None,
        "ptm_file": {
            "format": ptm.file_format or ptm.format,  # as its header says (a JPEG format's planes are raw)
            "version": ptm.version,
            "scale": [float(s) for s in ptm.scale],
            "bias": [float(b) for b in ptm.bias],
        },
        "fit": {"models": ["ptm"]},
    }
    coeffs = ptm.coeffs / np.float32(255.0)
    if ptm.format == FORMAT_LRGB:
        chroma = ptm.rgb.astype(np.float32) / np.float32(255.0)
        channels = {name: coeffs[..., i] for i, name in enumerate(PTM_CHANNELS[:6])}
        channels.update({name: chroma[..., i] for i, name in enumerate(PTM_CHANNELS[6:])})
    else:  # (H, W, 3, 6): each colour's polynomial
        channels = {name: coeffs[..., k // 6, k % 6] for k, name in enumerate(PTM_RGB_CHANNELS)}
    return Model.imported(channels, meta, source)


def read_ptm_model(path: str | Path) -> Model:
    """Read a .ptm file as a display-space PTM model (:func:`ptm_to_model`)."""
    model = ptm_to_model(read_ptm(path), path)
    check_coefficients(model, path)
    return model
