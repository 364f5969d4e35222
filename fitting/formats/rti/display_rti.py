"""Display-space HSH: an .rti imported as a model, a model or a capture exported as an .rti.

An HSH .rti holds display values, as a .ptm does (:mod:`cbm.fitting.formats.ptm.display_ptm`): RTIViewer
shows each channel as ``clamp(sum_t c_t h_t(theta, phi), 0, 1) * 255`` with ``theta`` the light's
zenith angle limited to ``pi/2 - 0.04`` (RTIViewer's ``defaultrendering.h``).  So:

- **Import** (:func:`rti_to_model`) keeps the file's coefficients as ``hsh.R.c0`` .. with metadata
  ``"color_space": "linear"`` (the renderers' encode is then a clip to [0, 1]), ``"hsh_space":
  "display"`` and ``"hsh": {"max_zenith": ...}``, RTIViewer's limit, which the renderers apply:
  rendering at a light is RTIViewer's pixel / 255.
- **Export** (:func:`export_rti`) fits a display-space HSH per colour to the display values of the
  source (a model's renders at :func:`~cbm.fitting.formats.ptm.display_ptm.sample_directions`, or a
  capture's photos), or copies an imported one with its quantisation grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import Capture, tile_rows
from cbm.fitting.formats.exr.modelfile import CONVENTIONS, check_coefficients
from cbm.fitting.formats.exr.modelfile import FORMAT as MODEL_FORMAT
from cbm.fitting.formats.exr.modelfile import VERSION as MODEL_VERSION
from cbm.fitting.formats.ptm.display_ptm import (
    Error8,
    ErrorSum,
    capture_bands,
    check_directions,
    model_bands,
    sample_directions,
)
from cbm.fitting.formats.rti.rtifile import RTIFile, quantise, read_rti
from cbm.fitting.models import basis
from cbm.fitting.models.model import Model, hsh_channels
from cbm.fitting.models.reference import hsh_coeffs
from cbm.fitting.numerics.linsolve import masked_lstsq

#: RTIViewer's largest zenith angle of the light for HSH (radians)
RTIVIEWER_MAX_ZENITH = math.pi / 2 - 0.04


def rti_to_model(rti: RTIFile, source: str | Path | None = None) -> Model:
    """A display-space HSH-only model of ``rti`` (see the module docstring)."""
    coeffs = rti.coeffs
    channels = {name: coeffs[..., k // rti.terms, k % rti.terms] for k, name in enumerate(hsh_channels(rti.terms))}
    meta = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "color_space": "linear",
        "hsh_space": "display",
        "hsh": {"max_zenith": RTIVIEWER_MAX_ZENITH},
        "conventions": {
            **CONVENTIONS,
            "values": "display values 0..1 of an imported .rti (RTIViewer's pixel / 255); rendering at a light "
            "reproduces RTIViewer's view",
        },
        "source": str(source) if source is not None else None,
        "rti_file": {"scale": [float(s) for s in rti.scale], "bias": [float(b) for b in rti.bias]},
        "fit": {"models": ["hsh"]},
    }
    return Model.imported(channels, meta, source)


def read_rti_model(path: str | Path) -> Model:
    """Read an HSH .rti file as a display-space HSH model (:func:`rti_to_model`)."""
    model = rti_to_model(read_rti(path), path)
    check_coefficients(model, path)
    return model


def is_display_hsh(model: Model) -> bool:
    """True for a model whose HSH already holds display values (an imported .rti)."""
    return model.meta.get("hsh_space") == "display"


@dataclass(frozen=True)
class RTIExportReport:
    """fit : the display-space HSH against its samples (None when copied);  samples : what it was
    fitted to;  render : quantised against unquantised, at :func:`check_directions` (8-bit levels)."""

    fit: Error8 | None
    samples: str
    render: Error8

    def lines(self) -> list[str]:
        head = f"  {self.samples}" if self.fit is None else f"  display-space fit to {self.samples}: {self.fit}"
        return [head, f"  quantisation, renders at {len(check_directions())} lights: {self.render} (8-bit levels)"]


def _display_hsh(coeffs: np.ndarray, lu, lv) -> np.ndarray:
    """RTIViewer's unclamped value (display levels) of coefficients (..., 3, T) at (lu, lv)."""
    return coeffs @ basis.hsh(lu, lv, coeffs.shape[-1]).astype(np.float32)


def fit_display_hsh(bands, directions: np.ndarray, shape: tuple[int, int], terms: int) -> tuple[np.ndarray, Error8]:
    """Per colour least squares of an HSH of ``terms`` terms to row bands of display samples
    (0-255); returns coefficients (H, W, 3, terms) in 0-1 units and the fit's error."""
    design = basis.hsh(*basis.light_uv(directions), terms)
    h, w = shape
    out = np.empty((h, w, 3, terms), np.float32)
    err = ErrorSum()
    for (r0, r1), values, valid in bands:
        n = values.shape[0]
        flat = values.reshape(n, -1, 3) / np.float32(255.0)
        ok = np.ones(flat.shape[:2], bool) if valid is None else valid.reshape(n, -1)
        for c in range(3):
            a = masked_lstsq(design, flat[..., c], ok)
            out[r0:r1, :, c] = a.reshape(r1 - r0, w, terms)
            fitted = np.clip(design.astype(np.float32) @ a.T, 0.0, 1.0)
            err.add(((fitted - flat[..., c]) * 255.0)[ok])
    return out, err.result()


def export_rti(source: Model | Capture, terms: int = 9, which: str = "hsh") -> tuple[RTIFile, RTIExportReport]:
    """A quantised display-space HSH .rti of ``source`` and its errors (see the module docstring)."""
    fit_error = None
    if isinstance(source, Capture):
        source.require_lights(terms, f"HSH with {terms} terms")
        coeffs, fit_error = fit_display_hsh(capture_bands(source), source.directions, source.shape, terms)
        samples = f"the {source.n_lights} photos"
        grid = None
    elif which == "hsh" and is_display_hsh(source):
        coeffs = hsh_coeffs(source)
        info = source.meta.get("rti_file") or {}
        grid = (info["scale"], info["bias"]) if "scale" in info and "bias" in info else None
        samples = "copied: the model is already a display-space HSH"
    else:
        dirs = sample_directions()
        coeffs, fit_error = fit_display_hsh(model_bands(source, which, dirs), dirs, source.shape, terms)
        samples = f"the model's {which.upper()} renders at {len(dirs)} lights"
        grid = None
    rti = quantise(coeffs, grid)
    err = ErrorSum()
    q = rti.coeffs
    step = tile_rows(1, source.shape[1])
    for r0 in range(0, source.shape[0], step):
        for lu, lv, _ in check_directions():
            d = _display_hsh(q[r0 : r0 + step], lu, lv) - _display_hsh(coeffs[r0 : r0 + step], lu, lv)
            err.add(d * 255.0)
    return rti, RTIExportReport(fit_error, samples, err.result())
