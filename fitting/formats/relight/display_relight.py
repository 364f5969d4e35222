"""Display-space relight folders: a relight / OpenLIME folder imported as a model, a model or a
capture exported as one (the format: :mod:`cbm.fitting.formats.relight.relight`).

How relight renders (``src/rti.cpp`` lightWeights* and render; OpenLIME's shaders do the same in
0..1 units), with ``c_j`` the dequantised planes (0..255) and (lx, ly) the unit light's x, y::

    ptm rgb    out_k = sum_t w_t c_{3t+k},   w = (1, lx, ly, lx^2, lx ly, ly^2)   (relight's term order)
    ptm lrgb   out_k = (sum_t w_t c_{3+t} / 255) * byte_k   (planes 0-2: the base colour's bytes)
    hsh rgb    out_k = sum_t h_t c_{3t+k},   h = RTIViewer's HSH at theta = min(acos lz, pi/2 - 0.01)
    rbf mrgb   out_k = m_k(L) + sum_p c_p E_{p,k}(L)   (the basis averaged over the lights with
               relight's renormalised Gaussian weights, :func:`cbm.fitting.models.rbf_basis.light_weights`)
    bilinear   the same, the basis on a grid of R x R light directions, bilinearly between the four
               nodes around the light's octahedral map turned 45 degrees (OpenLIME's BLN,
               :func:`cbm.fitting.models.rbf_basis.grid_weights`); imported as an RBF on that grid

each clamped to 0..255 and cut to a byte: display values, no linearisation (relight fits the
photos' bytes).  So:

- **Import** (:func:`relight_to_model`) keeps those display values, / 255: ``ptm.R.a0`` .. (rgb; a
  9-plane PTM gets zero quadratic terms) or ``ptm.a0`` .. with ``ptm.R/G/B`` = base byte / 255
  (lrgb), the terms reordered to the classic a0..a5 = lu^2, lv^2, lu lv, lu, lv, 1; ``hsh.R.c0`` ..
  with ``meta["hsh"]["max_zenith"] = pi/2 - 0.01`` (relight C++'s limit; OpenLIME's is pi/2 - 0.15);
  ``rbf.c0`` .. = c_p / 255 with ``meta["rbf"]`` the dequantised basis (mean / 255, unit
  components, the folder's lights and sigma).  Metadata ``"color_space": "linear"`` (the
  renderers' encode is then a clip to [0, 1]), ``"ptm_space"`` / ``"hsh_space"`` / ``"rbf_space":
  "display"`` and ``"relight"``, the folder's quantisation: rendering at a light is relight's
  pixel / 255 (before its truncation to a byte).
- **Export** (:func:`export_relight`): PTM, as an 18-plane rgb PTM fitted in display space
  (:func:`cbm.fitting.formats.ptm.display_ptm.fit_display`, RGB form) to the model's renders at
  :func:`~cbm.fitting.formats.ptm.display_ptm.sample_directions` or to a capture's photos; HSH, 9 terms
  (relight reads 4 or 9) by :func:`cbm.fitting.formats.rti.display_rti.fit_display_hsh`; RBF, a PCA in
  display space (0..255) of the samples: a capture's photos, an RBF model's own samples (its PCA
  reconstruction at each of its lights, not the weighted average, so the export is not smoothed
  twice), or another model's renders at its capture's lights (:data:`RBF_SAMPLE_LIGHTS` directions
  when it has none).  The coefficients are then projected on the quantised basis (least squares),
  so the basis bytes' rounding is compensated.  A model already in display space (an imported
  folder, .ptm or .rti) is copied with no refit, its quantisation kept where its values lie on it,
  so an imported folder goes out with the same plane bytes.

Longer than 500 lines on purpose: the formulas above, for every type, in both directions
(import and export), stay beside the one description of how relight renders.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import Capture, tile_rows
from cbm.fitting.core import colour
from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.exr.modelfile import CONVENTIONS, check_coefficients
from cbm.fitting.formats.exr.modelfile import FORMAT as MODEL_FORMAT
from cbm.fitting.formats.exr.modelfile import VERSION as MODEL_VERSION
from cbm.fitting.formats.ptm.display_ptm import (
    Error8,
    ErrorSum,
    capture_bands,
    check_directions,
    fit_display,
    is_display_model,
    model_bands,
    sample_directions,
)
from cbm.fitting.formats.ptm.ptmfile import FORMAT_RGB
from cbm.fitting.formats.relight.relight import (
    QUALITY,
    RelightFile,
    dequantise,
    jpeg_planes,
    quantise_basis,
    quantise_planes,
    read_relight,
)
from cbm.fitting.formats.rti.display_rti import fit_display_hsh, is_display_hsh
from cbm.fitting.models import basis
from cbm.fitting.models.model import PTM_CHANNELS, PTM_RGB_CHANNELS, RBF_MAX_PLANES, Model
from cbm.fitting.models.rbf import DEFAULT_PLANES, PCA_PIXELS, pca
from cbm.fitting.models.rbf_basis import SIGMA, RBFBasis, grid_directions, grid_weights, light_weights, rbf_channels
from cbm.fitting.models.reference import hsh_coeffs, limit_zenith, ptm_planes, to_linear

#: relight C++'s largest zenith angle of the light for HSH (``lightWeightsHsh``), radians
RELIGHT_MAX_ZENITH = math.pi / 2 - 0.01
#: relight's PTM term t (1, x, y, x^2, xy, y^2) is the classic coefficient a[RELIGHT_PTM_TERMS[t]]
#: (a0..a5 = x^2, y^2, xy, x, y, 1)
RELIGHT_PTM_TERMS = (5, 3, 4, 0, 2, 1)
#: the bases the format holds
BASES = ("ptm", "hsh", "rbf")
#: light directions an RBF is fitted at from the renders of a model with no capture lights
RBF_SAMPLE_LIGHTS = 100
#: samples an RBF export keeps in memory between its two passes, at most (else it renders twice)
KEEP_BYTES = 1 << 30


# --------------------------------------------------------------------------------------------------
# relight's rendering (0..255, before the clamp and truncation)


def ptm_weights(lx: float, ly: float, terms: int) -> np.ndarray:
    """relight's PTM weights (1, x, y, x^2, xy, y^2)[:terms]."""
    return np.array([1.0, lx, ly, lx * lx, lx * ly, ly * ly][:terms])


def hsh_weights(lx: float, ly: float, terms: int) -> np.ndarray:
    """RTIViewer's HSH at relight's limited zenith angle (pi/2 - 0.01)."""
    return basis.hsh(*limit_zenith(lx, ly, math.sin(RELIGHT_MAX_ZENITH)), terms)


def relight_value(
    kind: str,
    colorspace: str,
    coeffs: np.ndarray,
    direction,
    base: np.ndarray | None = None,
    rbf: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None,
) -> np.ndarray:
    """relight's unclamped (H, W, 3) value (0..255) of coefficients (H, W, P) at a light.

    base : (H, W, 3) the lrgb base colour bytes;  rbf : (lights (N, 3), mean (N, 3) 0..255,
    components (P, N, 3), sigma[, the bilinear grid's side or None]), of an rbf or a bilinear type.
    """
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    lx, ly = float(d[0]), float(d[1])
    n = coeffs.shape[-1]
    if kind in ("rbf", "bilinear"):
        lights, mean, comps, sigma, *grid = rbf
        resolution = grid[0] if grid else None
        w = light_weights(lights, d, sigma) if resolution is None else grid_weights(resolution, d)
        m, e = w @ mean, np.einsum("i,pic->pc", w, comps)
        return (m.astype(np.float32) + coeffs @ e.astype(np.float32)).astype(np.float32)
    if kind == "ptm" and colorspace == "lrgb":
        lum = coeffs[..., 3:] @ ptm_weights(lx, ly, n - 3).astype(np.float32) / np.float32(255.0)
        return lum[..., None] * base.astype(np.float32)
    weights = (ptm_weights(lx, ly, n // 3) if kind == "ptm" else hsh_weights(lx, ly, n // 3)).astype(np.float32)
    h, w_ = coeffs.shape[:2]
    return (coeffs.reshape(h, w_, n // 3, 3) * weights[:, None]).sum(axis=2)


def render_relight(rf: RelightFile, direction) -> np.ndarray:
    """relight's pixel of ``rf`` at a light: (H, W, 3) uint8 (clamped, truncated, as ``Rti::render``)."""
    rbf = None
    if rf.type in ("rbf", "bilinear"):
        mean, comps = rf.basis_values()
        lights = grid_directions(rf.resolution) if rf.resolution else np.asarray(rf.lights, np.float64)
        rbf = (lights, mean, comps, rf.sigma, rf.resolution)
    value = relight_value(rf.type, rf.colorspace, rf.coeffs(), direction, rf.planes[..., :3], rbf)
    return np.clip(np.trunc(value), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------------------------------
# folder -> model


def _record(rf: RelightFile) -> dict:
    rec: dict = {
        "type": rf.type,
        "colorspace": rf.colorspace,
        "nplanes": rf.nplanes,
        "scale": [float(v) for v in rf.scale],
        "bias": [float(v) for v in rf.bias],
    }
    if rf.range is not None:
        rec["range"] = [float(v) for v in rf.range]
    if rf.sigma is not None:
        rec["sigma"] = float(rf.sigma)
    if rf.lights is not None:
        rec["lights"] = np.asarray(rf.lights, np.float64).tolist()
    for key in ("quality", "colorprofile"):
        if getattr(rf, key) is not None:
            rec[key] = getattr(rf, key)
    if rf.extra:
        rec["extra"] = dict(rf.extra)
    return rec


def relight_to_model(rf: RelightFile, source: str | Path | None = None) -> Model:
    """A display-space model of ``rf`` (see the module docstring: rendering is relight's pixel / 255)."""

    coeffs = rf.coeffs() / np.float32(255.0)
    n = rf.nplanes
    h, w = rf.shape
    meta: dict = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "color_space": "linear",
        "conventions": {
            **CONVENTIONS,
            "values": "display values 0..1 of an imported relight folder (relight's pixel / 255); rendering at a "
            "light reproduces relight's view",
        },
        "source": str(source) if source is not None else None,
        "relight": _record(rf),
        "fit": {"models": [rf.type]},
    }
    channels: dict[str, np.ndarray] = {}
    if rf.type == "ptm":
        meta["ptm_space"] = "display"
        zero = np.zeros((h, w), np.float32)
        if rf.colorspace == "lrgb":
            terms = n - 3
            channels.update({f"ptm.a{i}": zero for i in range(6)})
            for t in range(terms):
                channels[f"ptm.a{RELIGHT_PTM_TERMS[t]}"] = coeffs[..., 3 + t]
            chroma = rf.planes[..., :3].astype(np.float32) / np.float32(255.0)  # relight: the bytes themselves
            channels.update({name: chroma[..., k] for k, name in enumerate(PTM_CHANNELS[6:])})
        else:
            terms = n // 3
            channels.update({name: zero for name in PTM_RGB_CHANNELS})
            for t in range(terms):
                for k, c in enumerate("RGB"):
                    channels[f"ptm.{c}.a{RELIGHT_PTM_TERMS[t]}"] = coeffs[..., 3 * t + k]
    elif rf.type == "hsh":
        meta["hsh_space"] = "display"
        meta["hsh"] = {"max_zenith": RELIGHT_MAX_ZENITH}
        terms = n // 3
        for t in range(terms):
            for k, c in enumerate("RGB"):
                channels[f"hsh.{c}.c{t}"] = coeffs[..., 3 * t + k]
    else:  # rbf, or bilinear: the same basis on a grid of nodes instead of the capture's lights
        meta["rbf_space"] = "display"
        mean, comps = rf.basis_values()
        if rf.resolution is not None:
            rbf = RBFBasis(grid_directions(rf.resolution), mean / 255.0, comps, resolution=rf.resolution)
        else:
            rbf = RBFBasis(basis.unit(rf.lights), mean / 255.0, comps, float(rf.sigma))
        meta["rbf"] = rbf.meta()
        channels.update({name: coeffs[..., p] for p, name in enumerate(rbf_channels(n))})
    return Model.imported(channels, meta, source)


def read_relight_model(path: str | Path) -> Model:
    """Read a relight folder (or its info.json) as a display-space model (:func:`relight_to_model`)."""
    model = relight_to_model(read_relight(path), path)
    check_coefficients(model, path)
    return model


# --------------------------------------------------------------------------------------------------
# model or capture -> folder


@dataclass(frozen=True)
class RelightExportReport:
    """basis : what the folder holds;  samples : what it was fitted to;  fit : the display-space fit
    against its samples (None when copied);  render : the folder as read back (quantisation and
    JPEG) against the unquantised fit, at :func:`check_directions` (8-bit levels)."""

    basis: str
    samples: str
    fit: Error8 | None
    render: Error8
    quality: int = QUALITY

    def lines(self) -> list[str]:
        head = f"  {self.samples}" if self.fit is None else f"  display-space fit to {self.samples}: {self.fit}"
        return [
            f"  {self.basis}",
            head + ("" if self.fit is None else " (8-bit levels)"),
            f"  quantisation and JPEG (quality {self.quality}), renders at {len(check_directions())} lights: "
            f"{self.render} (8-bit levels)",
        ]


@dataclass
class _Planes:
    """An export before quantisation: float coefficient planes (H, W, P) in 0..255 and what is kept."""

    kind: str
    colorspace: str
    coeffs: np.ndarray
    samples: str
    fit: Error8 | None
    grid: tuple | None = None
    lights: np.ndarray | None = None
    # rbf: the basis as float (the reference) and as bytes (what is written), the coefficients on it
    rbf: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None
    basis_bytes: np.ndarray | None = None
    range: np.ndarray | None = None
    written: np.ndarray | None = None


def _relight_record(source, kind: str) -> dict | None:
    rec = source.meta.get("relight") if isinstance(source, Model) else None
    return rec if isinstance(rec, dict) and rec.get("type") == kind else None


def _grid(rec: dict | None, start: int, n: int) -> tuple | None:
    if rec is None or not isinstance(rec.get("scale"), list) or not isinstance(rec.get("bias"), list):
        return None
    scale, bias = rec["scale"][start : start + n], rec["bias"][start : start + n]
    return (scale, bias) if len(scale) == len(bias) == n else None


def _record_lights(rec: dict | None, n: int | None = None) -> np.ndarray | None:
    try:
        lights = np.asarray(rec["lights"], np.float64)
    except (TypeError, KeyError, ValueError):
        return None
    if lights.ndim != 2 or lights.shape[1] != 3 or not np.all(np.isfinite(lights)) or (n and len(lights) != n):
        return None
    return lights


def _model_lights(model: Model) -> np.ndarray | None:
    """The unit directions of the capture a model was fitted to (meta "lights"), or None."""
    try:
        d = np.asarray(model.meta.get("lights"), np.float64)
    except (TypeError, ValueError):
        return None
    if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0 or not np.all(np.isfinite(d)) or np.any(d[:, 2] <= 0):
        return None
    return basis.unit(d)


def default_rendered(source: Model, which: str) -> str:
    """The model whose renders a ``which`` basis is fitted to: ``which`` if held, else CBM, else the first."""
    models = source.models
    if which in models:
        return which
    return "cbm" if "cbm" in models else models[0]


def _ptm_planes(source, rendered: str) -> _Planes:
    rec = _relight_record(source, "ptm")
    if isinstance(source, Capture):
        source.require_lights(6, "PTM")
        fit = fit_display(capture_bands(source), source.directions, source.shape, FORMAT_RGB)
        rgb, samples, err, grid = fit.coeffs, f"the {source.n_lights} photos", fit.error, None
        lights = basis.unit(source.directions)
    elif rendered == "ptm" and is_display_model(source):
        coeffs, chroma = ptm_planes(source)
        lights = _record_lights(rec)
        samples = "copied: the model is already a display-space PTM"
        if rec is not None and rec.get("colorspace") == "lrgb" and chroma is not None:
            # back as lrgb: the base colour's bytes, then the luminance terms on the folder's grid
            terms = int(rec.get("nplanes", 9)) - 3
            lum = coeffs * np.float32(255.0)
            planes = np.concatenate(
                [chroma * np.float32(255.0), np.stack([lum[..., RELIGHT_PTM_TERMS[t]] for t in range(terms)], -1)],
                axis=-1,
            )
            lum_grid = _grid(rec, 3, terms)
            grid = None if lum_grid is None else ([1.0] * 3 + list(lum_grid[0]), [0.0] * 3 + list(lum_grid[1]))
            return _Planes("ptm", "lrgb", planes, samples, None, grid, lights)
        # an LRGB PTM as RGB: P_c = chroma_c P renders the same (chroma >= 0)
        rgb = coeffs if chroma is None else chroma[..., :, None] * coeffs[..., None, :]
        rgb = rgb * np.float32(255.0)
        err = None
        terms = 6
        if rec is not None and rec.get("colorspace") == "rgb" and rec.get("nplanes") == 9:
            # a first-degree folder goes out as one, if its quadratic terms are still zero
            terms = 3 if not np.any(rgb[..., [RELIGHT_PTM_TERMS[t] for t in range(3, 6)]]) else 6
        grid = _grid(rec, 0, 3 * terms) if rec is not None and rec.get("colorspace") == "rgb" else None
        planes = np.stack([rgb[..., k, RELIGHT_PTM_TERMS[t]] for t in range(terms) for k in range(3)], axis=-1)
        return _Planes("ptm", "rgb", planes, samples, err, grid, lights)
    else:
        dirs = sample_directions()
        fit = fit_display(model_bands(source, rendered, dirs), dirs, source.shape, FORMAT_RGB)
        rgb, err, grid = fit.coeffs, fit.error, None
        samples = f"the model's {rendered.upper()} renders at {len(dirs)} lights"
        lights = _model_lights(source)
    planes = np.stack([rgb[..., k, RELIGHT_PTM_TERMS[t]] for t in range(6) for k in range(3)], axis=-1)
    return _Planes("ptm", "rgb", planes, samples, err, grid, lights)


def _hsh_planes(source, rendered: str) -> _Planes:
    rec = _relight_record(source, "hsh")
    grid = None
    if isinstance(source, Capture):
        source.require_lights(9, "HSH with 9 terms")
        coeffs, err = fit_display_hsh(capture_bands(source), source.directions, source.shape, 9)
        samples, lights = f"the {source.n_lights} photos", basis.unit(source.directions)
    elif rendered == "hsh" and is_display_hsh(source) and source.hsh_terms in (4, 9):
        coeffs, err = hsh_coeffs(source), None
        samples = "copied: the model is already a display-space HSH"
        grid = _grid(rec, 0, 3 * source.hsh_terms)
        lights = _record_lights(rec)
    else:
        dirs = sample_directions()
        coeffs, err = fit_display_hsh(model_bands(source, rendered, dirs), dirs, source.shape, 9)
        samples = f"the model's {rendered.upper()} renders at {len(dirs)} lights"
        lights = _model_lights(source)
    terms = coeffs.shape[-1]
    planes = np.stack([coeffs[..., k, t] for t in range(terms) for k in range(3)], axis=-1) * np.float32(255.0)
    return _Planes("hsh", "rgb", planes, samples, err, grid, lights)


#: a source of sample vectors for a PCA: yields (pixels, 3N) float32 display values (0..255) by row band
Vectors = Callable[[], Iterator[np.ndarray]]


def _as_vectors(bands) -> Iterator[np.ndarray]:
    for _, values, *_ in bands:
        n = values.shape[0]
        yield np.ascontiguousarray(np.moveaxis(values.reshape(n, -1, 3), 1, 0).reshape(-1, 3 * n), np.float32)


def _rbf_own_samples(model: Model) -> Iterator[np.ndarray]:
    """An RBF model's samples at its own lights: encode(max(0, m_i + sum_p c_p E_p,i)) * 255."""
    rb = RBFBasis.from_meta(model.meta)
    coeffs = model.stack(rbf_channels(model.rbf_planes))
    h, w = model.shape
    mean = rb.mean.reshape(-1).astype(np.float32)
    comps = rb.components.reshape(rb.planes, -1).astype(np.float32)
    linear = to_linear(model, "rbf")  # a display-space fit's values are decoded first, as its renders are
    step = tile_rows(len(rb.lights), w)
    for r0 in range(0, h, step):
        c = coeffs[r0 : r0 + step].reshape(-1, rb.planes)
        v = np.maximum(mean + c @ comps, 0.0)
        if linear is not None:
            v = linear(v)
        yield colour.encode(v, model.color_space) * np.float32(255.0)


def _fit_pca(vectors: Vectors, n_lights: int, shape: tuple[int, int], planes: int):
    """A display-space PCA of the sample vectors and the coefficients on its quantised basis (two
    passes over the samples; the first one's kept for the second when they fit :data:`KEEP_BYTES`)."""
    h, w = shape
    take = max(1, int(np.ceil(h * w / PCA_PIXELS)))
    sub, kept, size = [], [], 0
    for v in vectors():
        sub.append(v[::take])
        size += v.nbytes
        if size > KEEP_BYTES:
            kept = None
        elif kept is not None:
            kept.append(v)
    mean, comps = pca(np.concatenate(sub), planes)
    del sub
    mean = np.clip(mean, 0.0, 255.0)  # as relight: the mean is a byte
    basis_bytes, rng = quantise_basis(mean.reshape(n_lights, 3), comps.reshape(planes, n_lights, 3))
    mq = basis_bytes[0].reshape(-1).astype(np.float64)
    eq = ((basis_bytes[1:].astype(np.float64) - 127.0) / rng[:, None, None]).reshape(planes, -1)
    onto = np.linalg.solve(eq @ eq.T, eq).astype(np.float32)  # least squares on the quantised basis
    m32, c32, mq32 = mean.astype(np.float32), comps.astype(np.float32), mq.astype(np.float32)
    exact = np.empty((h * w, planes), np.float32)
    written = np.empty((h * w, planes), np.float32)
    err = ErrorSum()
    at = 0
    for v in kept if kept is not None else vectors():
        c = (v - m32) @ c32.T
        exact[at : at + len(v)] = c
        written[at : at + len(v)] = (v - mq32) @ onto.T
        err.add(np.clip(m32 + c @ c32, 0.0, 255.0) - v)
        at += len(v)
    return (
        exact.reshape(h, w, planes),
        written.reshape(h, w, planes),
        (mean.reshape(n_lights, 3), comps.reshape(planes, n_lights, 3)),
        basis_bytes,
        rng,
        err.result(),
    )


def _rbf_planes(source, rendered: str, planes: int | None) -> _Planes:
    rec = _relight_record(source, "rbf")
    # an RBF on relight's bilinear grid is no relight rbf (Gaussian weights of lights): refitted to its renders
    gridded = (
        isinstance(source, Model)
        and rendered == "rbf"
        and "rbf" in source.models
        and RBFBasis.from_meta(source.meta).resolution is not None
    )
    if isinstance(source, Model) and rendered == "rbf" and source.meta.get("rbf_space") == "display" and not gridded:
        rb = RBFBasis.from_meta(source.meta)
        have = source.rbf_planes
        n = have if planes is None else planes
        if n != have and n % 3:
            raise CbmError(f"an RBF is written with a multiple of 3 components (relight packs 3 a JPEG), not {n}")
        if n > have:
            raise CbmError(f"{source.path or 'model'}: its RBF has {have} components; it cannot be written with {n}")
        coeffs = source.stack(rbf_channels(have))[..., :n] * np.float32(255.0)
        mean, comps = rb.mean * 255.0, rb.components[:n]
        given = rec.get("range") if rec is not None else None
        range_ = given[:n] if isinstance(given, list) and len(given) >= n else None
        basis_bytes, rng = quantise_basis(mean, comps, range_)
        lights = _record_lights(rec, len(rb.lights))
        lights = rb.lights if lights is None else lights
        grid = _grid(rec, 0, n) if rec is not None else None
        samples = "copied: the model is already a display-space RBF"
        ref = (np.asarray(lights, np.float64), mean, comps, rb.sigma)
        return _Planes("rbf", "mrgb", coeffs, samples, None, grid, lights, ref, basis_bytes, rng, coeffs)
    n = DEFAULT_PLANES if planes is None else planes
    sigma = SIGMA
    if isinstance(source, Capture):
        lights = basis.unit(source.directions)
        samples = f"the {source.n_lights} photos"

        def vectors() -> Iterator[np.ndarray]:
            return _as_vectors(capture_bands(source))

    elif rendered == "rbf" and not gridded:
        source.require("rbf")
        rb = RBFBasis.from_meta(source.meta)
        lights, sigma = rb.lights, rb.sigma
        samples = f"the model's RBF samples at its {len(lights)} lights"

        def vectors() -> Iterator[np.ndarray]:
            return _rbf_own_samples(source)

    else:
        source.require(rendered)
        lights = _model_lights(source)
        if lights is None:
            lights = sample_directions(RBF_SAMPLE_LIGHTS)
        samples = f"the model's {rendered.upper()} renders at {len(lights)} lights"

        def vectors() -> Iterator[np.ndarray]:
            return _as_vectors(model_bands(source, rendered, lights))

    most = min(RBF_MAX_PLANES, 3 * len(lights))
    if not 1 <= n <= most or n % 3:
        raise CbmError(
            f"an RBF of {len(lights)} lights is written with 3 to {most} components, a multiple of 3; not {n}"
        )
    exact, written, (mean, comps), basis_bytes, rng, err = _fit_pca(vectors, len(lights), source.shape, n)
    ref = (np.asarray(lights, np.float64), mean, comps, sigma)
    return _Planes("rbf", "mrgb", exact, samples, err, None, lights, ref, basis_bytes, rng, written)


def export_relight(
    source: Model | Capture,
    which: str = "rbf",
    planes: int | None = None,
    rendered: str | None = None,
    quality: int = QUALITY,
) -> tuple[RelightFile, RelightExportReport]:
    """A relight folder's content of ``source`` with the ``which`` basis ("ptm", "hsh", "rbf") and
    its errors (see the module docstring).

    planes : the RBF's components (a multiple of 3; default 18, or all of an imported one's);
    rendered : the model whose renders are the samples (default :func:`default_rendered`).
    """
    if which not in BASES:
        raise CbmError(f"the relight format holds a PTM, HSH or RBF basis, not {which.upper()}")
    if planes is not None and which != "rbf":
        raise CbmError("planes are chosen for an RBF only (a PTM has 18, an HSH 27)")
    if isinstance(source, Model):
        rendered = rendered or default_rendered(source, which)
        source.require(rendered)
    if which == "ptm":
        p = _ptm_planes(source, rendered)
    elif which == "hsh":
        p = _hsh_planes(source, rendered)
    else:
        p = _rbf_planes(source, rendered, planes)
    written = p.coeffs if p.written is None else p.written
    q, scale, bias = quantise_planes(written, p.grid)
    if p.colorspace == "lrgb":  # the base colour is its bytes (scale 1, bias 0)
        q[..., :3] = np.clip(np.round(p.coeffs[..., :3]), 0, 255).astype(np.uint8)
        scale[:3], bias[:3] = 1.0, 0.0
    sigma = None if p.rbf is None else float(p.rbf[3])
    rf = RelightFile(p.kind, p.colorspace, q, scale, bias, p.lights, sigma, p.range, p.basis_bytes, quality)
    back = jpeg_planes(q, p.colorspace, quality)
    got = dequantise(back, scale, bias)
    want_base = base = None
    if p.colorspace == "lrgb":
        want_base, base = p.coeffs[..., :3], back[..., :3]
    rbf_got = None
    if p.rbf is not None:
        mean_q, comps_q = rf.basis_values()
        rbf_got = (p.rbf[0], mean_q, comps_q, p.rbf[3])
    err = ErrorSum()
    for d in check_directions():
        want = relight_value(p.kind, p.colorspace, p.coeffs, d, want_base, p.rbf)
        have = relight_value(p.kind, p.colorspace, got, d, base, rbf_got)
        err.add(np.clip(have, 0, 255) - np.clip(want, 0, 255))
    what = {"ptm": "PTM", "hsh": "HSH", "rbf": "RBF"}[p.kind]
    desc = f"{what} ({p.kind}/{p.colorspace}, {rf.nplanes} planes in {rf.njpegs} JPEGs"
    desc += f", {len(p.lights)} lights, sigma {sigma:g})" if p.kind == "rbf" else ")"
    return rf, RelightExportReport(desc, p.samples, p.fit, err.result(), quality)
