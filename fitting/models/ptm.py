"""LRGB Polynomial Texture Map (Malzbender, Gelb & Wolters 2001).

Per pixel, luminance is a biquadratic in the light's (lu, lv) and colour is a per-pixel chroma::

    L(lu, lv) = a0 lu^2 + a1 lv^2 + a2 lu lv + a3 lu + a4 lv + a5
    RGB       = chroma * max(L, 0)

Luminance is the mean of R, G, B (:func:`cbm.fitting.core.colour.grey`).  The coefficients are one
pseudo-inverse of the shared design matrix times the luminance of all pixels (batched normal
equations only for pixels with clipped samples); the chroma is the least-squares fit of each
channel against the fitted luminance, so it minimises the colour error of the model as rendered.

References
----------
Malzbender, T., Gelb, D., Wolters, H. "Polynomial Texture Maps", SIGGRAPH 2001,
https://doi.org/10.1145/383259.383320
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.core import colour
from cbm.fitting.models import basis, fit_space, reference
from cbm.fitting.models.model import PTM_CHANNELS, Model
from cbm.fitting.models.registry import Fitted, ModelKind, Shader, register
from cbm.fitting.numerics.linsolve import masked_lstsq
from cbm.fitting.numerics.parallel import fit_bands
from cbm.fitting.numerics.scratch import Scratch, release

N_UNKNOWNS = 6


@dataclass(frozen=True)
class PTMFit:
    """coeffs : (H, W, 6) a0..a5;  chroma : (H, W, 3);  rmse : training RMSE (fit space units)."""

    coeffs: np.ndarray
    chroma: np.ndarray
    rmse: float

    def channels(self) -> dict[str, np.ndarray]:
        planes = [self.coeffs[..., i] for i in range(6)] + [self.chroma[..., i] for i in range(3)]
        return dict(zip(PTM_CHANNELS, planes))


def fit_chroma(
    rgb: np.ndarray, lum: np.ndarray, mask: np.ndarray | None, residual: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Least-squares chroma c per pixel with rgb_n ~ c * lum_n over usable samples.

    rgb : (N, P, 3);  lum : (N, P) fitted luminance;  mask : (N, P) bool, None for all usable.
    Returns chroma (P, 3), grey (1, 1, 1) where the pixel is black under every usable light (it has
    no defined chroma), and, if ``residual``, the per-pixel, per-channel sum of squared residuals
    (P, 3), from sum w (c f - x)^2 = c^2 sum w f^2 - 2 c sum w f x + sum w x^2; else None.
    Sums in float32.
    """
    rgb = np.asarray(rgb, np.float32)
    lum = np.asarray(lum, np.float32)
    wf = lum if mask is None else np.asarray(mask, np.float32) * lum
    den = np.einsum("np,np->p", wf, lum)
    num = np.einsum("np,npc->pc", wf, rgb)
    lit = den > 1e-12
    chroma = np.ones(num.shape, np.float32)
    chroma[lit] = num[lit] / den[lit, None]
    if not residual:
        return chroma, None
    squares = rgb * rgb
    sxx = squares.sum(axis=0) if mask is None else np.einsum("np,npc->pc", np.asarray(mask, np.float32), squares)
    sse = np.maximum(chroma * chroma * den[:, None] - 2.0 * chroma * num + sxx, 0.0)  # >= 0 up to rounding
    return chroma, sse


def fit_tile(
    rgb: np.ndarray, valid: np.ndarray | None, design: np.ndarray, residual: bool = True
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Fit one tile.  rgb : (N, P, 3) linear;  valid : (N, P), None for all usable;  design : (N, 6).

    Returns coeffs (P, 6), chroma (P, 3) and, if ``residual``, the sum of squared RGB residuals
    over valid samples (else None).
    """
    lum = colour.grey(rgb)
    coeffs = masked_lstsq(design, lum, valid)
    fitted = np.maximum(design.astype(np.float32) @ coeffs.T, 0.0)  # (N, P): rendering clamps at 0
    chroma, sse = fit_chroma(rgb, fitted, valid, residual)
    return coeffs, chroma, None if sse is None else float(sse.sum(dtype=np.float64))


def fit_ptm(
    capture: Capture,
    rows: int | None = None,
    progress: bool | None = None,
    space: str = "linear",
    scratch: Scratch | None = None,
) -> PTMFit:
    """Fit an LRGB PTM to a capture's full photos, tile by tile; ``space``: "linear"
    radiance or the capture's "display" values (:meth:`Capture.tile`).  The outputs are made by
    ``scratch`` (default: in memory), each band's pages handed back once written."""
    capture.require_lights(N_UNKNOWNS, "PTM")
    h, w = capture.shape
    design = basis.biquadratic(*basis.light_uv(capture.directions))
    scratch = scratch or Scratch()
    coeffs = scratch.empty((h, w, 6), np.float32)
    chroma = scratch.empty((h, w, 3), np.float32)

    def fit_band(band):
        r0, r1 = band
        t = capture.tile(r0, r1, space)
        n = t.full.shape[0]
        full = t.full
        c, k, e = fit_tile(full.reshape(n, -1, 3), t.valid.reshape(n, -1), design)
        coeffs[r0:r1] = c.reshape(r1 - r0, w, 6)
        chroma[r0:r1] = k.reshape(r1 - r0, w, 3)
        for a in (coeffs, chroma):
            release(a, r0, r1)
        return e, int(t.valid.sum()) * 3

    rmse = fit_bands(capture.bands(rows), fit_band, "fitting PTM", progress)
    return PTMFit(coeffs, chroma, rmse)


def _fit(capture: Capture, options, space: str | None, band=None) -> Fitted:
    fit = fit_ptm(capture, options.rows, options.progress, space, options.scratch)
    return Fitted(fit.channels(), fit.rmse, {"space": space})


#: the PTM's textures: LRGB's coefficients and chroma, or the RGB form's six coefficients of each
#: colour in two textures (a PTM has one form or the other)
TEXTURES = (
    ("ptm_coef0", ("ptm.a0", "ptm.a1", "ptm.a2", "ptm.a3")),
    ("ptm_coef1", ("ptm.a4", "ptm.a5", None, None)),
    ("ptm_rgb", ("ptm.R", "ptm.G", "ptm.B", None)),
    *(
        (
            f"ptm_{c}{k}",
            tuple(f"ptm.{c}.a{i}" for i in range(4)) if k == 0 else (f"ptm.{c}.a4", f"ptm.{c}.a5", None, None),
        )
        for c in "RGB"
        for k in range(2)
    ),
)


def _uniforms(model: Model) -> dict[str, object]:
    return {"u_ptm_display": reference.fit_space(model, "ptm") == "display"}


register(
    ModelKind(
        "ptm",
        _fit,
        parts=fit_space.parts("ptm"),
        chooses_space=True,
        describe=lambda model: fit_space.describe(model, "ptm"),
        channels=lambda options: len(PTM_CHANNELS),
        holds=lambda model: model.ptm_form is not None,
        textures=TEXTURES,
        light=reference.ptm_light,
        normals=reference.ptm_surface_normals,
        shader=Shader(
            "ptm.glsl",
            defines=lambda model: {"PTM_RGB": None} if model.ptm_form == "rgb" else {},
            forms=lambda: ({}, {"PTM_RGB": None}),
            uniforms=_uniforms,
        ),
        rank=lambda model: 4,  # the last: docs/results.md, "Bases"
    )
)
