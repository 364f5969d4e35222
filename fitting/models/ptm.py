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
from cbm.fitting.models import basis
from cbm.fitting.models.model import PTM_CHANNELS
from cbm.fitting.models.registry import Fitted, ModelKind, register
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


def ptm_normals(coeffs: np.ndarray) -> np.ndarray:
    """Surface normals from the light direction that maximises each pixel's PTM (Malzbender 2001)::

        lu0 = (a2 a4 - 2 a1 a3) / (4 a0 a1 - a2^2)
        lv0 = (a2 a3 - 2 a0 a4) / (4 a0 a1 - a2^2)
        n   = (lu0, lv0, sqrt(1 - lu0^2 - lv0^2))

    Where the biquadratic has no maximum (Hessian not negative definite) the Lambertian reading of
    the linear terms is used instead: a3 ~ rho nx, a4 ~ rho ny, a5 ~ rho nz.
    coeffs : (..., 6) -> (..., 3) unit normals (x right, y up, z toward the camera).
    """
    c = np.asarray(coeffs, np.float32)
    a0, a1, a2, a3, a4, a5 = (c[..., k] for k in range(6))
    det = 4.0 * a0 * a1 - a2 * a2
    has_max = (a0 < 0) & (det > 1e-12)
    inv = 1.0 / np.where(has_max, det, 1.0)  # avoid dividing by ~0 where the branch is not taken
    n = np.empty(c.shape[:-1] + (3,), np.float32)
    lu0 = (a2 * a4 - 2.0 * a1 * a3) * inv
    lv0 = (a2 * a3 - 2.0 * a0 * a4) * inv
    r2 = lu0 * lu0 + lv0 * lv0
    # a maximum outside the unit disk is pulled onto its rim: a grazing normal, z = 0 exactly
    # (sqrt(1 - |l0|^2) of the rescaled l0 would turn float32 rounding into ~1e-4; the shader agrees)
    outside = r2 > 1.0
    shrink = np.where(outside, 1.0 / np.sqrt(np.maximum(r2, 1.0)), 1.0)
    lu0 *= shrink
    lv0 *= shrink
    nz = np.where(outside, 0.0, np.sqrt(np.maximum(1.0 - r2, 0.0)))
    n[..., 0] = np.where(has_max, lu0, a3)
    n[..., 1] = np.where(has_max, lv0, a4)
    n[..., 2] = np.where(has_max, nz, np.maximum(a5, 1e-6))
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return n


def _fit(capture: Capture, options, space: str | None, band=None) -> Fitted:
    fit = fit_ptm(capture, options.rows, options.progress, space, options.scratch)
    return Fitted(fit.channels(), fit.rmse, {"space": space})


register(ModelKind("ptm", _fit, channels=lambda options: len(PTM_CHANNELS)))
