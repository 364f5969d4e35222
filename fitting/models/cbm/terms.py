"""The direct (eq. 3.6), specular (eq. 3.7) and global (eq. 3.8-3.11) terms of the CBM.

Each ``fit_*`` works on one tile of pixels: luminance arrays are (N lights, P pixels); the per-pixel
loops are compiled kernels in :mod:`.kernels`.  Rendering formulas are in :mod:`cbm.fitting.models.reference`
(the numpy twins of the shaders).
"""

from __future__ import annotations

import numpy as np

from cbm.fitting.models import basis
from cbm.fitting.models.cbm import kernels
from cbm.fitting.numerics.kernels import flags
from cbm.fitting.numerics.linsolve import masked_lstsq

# ---- direct ----------------------------------------------------------------------------------


def direct_design(directions: np.ndarray, direct_model: str) -> np.ndarray:
    """(N, 3): [lu, lv, 1] (bilinear, eq. 3.6) or [lu, lv, lz] (lambert)."""
    d = basis.unit(directions)
    last = d[:, 2] if direct_model == "lambert" else np.ones(len(d))
    return np.stack([d[:, 0], d[:, 1], last], axis=1)


#: a sample more than this many residual deviations above the direct fit counts as specular: with
#: a measured (Nayar) separation, and with the approximate one, whose error the direct residuals
#: carry, so a lobe there needs stronger evidence: each value is the better one on held-out lights
#: with its separation (measured: docs/results.md, 'Choices in the code').
SPECULAR_SIGMAS = {"nayar": 1.0, "approximate": 2.0}
#: ...and it must also exceed this fraction of the pixel's direct level (noise alone never does)
SPECULAR_MIN_FRACTION = 0.01
FLAG_ROUNDS = 2


def fit_direct(
    dl: np.ndarray,
    lit: np.ndarray,
    valid: np.ndarray,
    design: np.ndarray,
    level: np.ndarray,
    flag_sigmas: float = SPECULAR_SIGMAS["nayar"],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Direct coefficients (P, 3) on lit, valid, non-specular samples; the specular flags (N, P);
    and the residual scale sigma (P,) of the non-specular samples.

    Fit on lit valid samples, flag the samples above the fit as specular, refit without them; the
    flags are taken again from that refit (a highlight pulls the first fit up, which would flag
    ordinary samples), then the final fit.  ``level`` (P,) is the pixel's reference direct level.
    """
    coeffs, spec, sigma = kernels.fit_direct(
        np.ascontiguousarray(dl, np.float32),
        flags(lit & valid),
        np.asarray(design, np.float64),
        np.ascontiguousarray(level, np.float32),
        np.float32(flag_sigmas),
        np.float32(SPECULAR_MIN_FRACTION),
        FLAG_ROUNDS,
    )
    return coeffs, spec.view(bool), sigma


# ---- specular --------------------------------------------------------------------------------

#: a lobe whose peak is below this many residual deviations is noise, and is dropped
MIN_PEAK_SIGMAS = 3.0
#: lobe widths (delta) outside this range are not lobes: they fall back to the width prior
DELTA_RANGE = (1e-4, 0.5)
#: the 1/e radius of a lobe seen in fewer than four photos, in nearest-light spacings: the middle of
#: the widths tried, best or near best on every surface (measured: docs/results.md, 'Choices in the
#: code').
PRIOR_WIDTH = 0.8


def width_prior(directions: np.ndarray, light_basis: str = "lu_lv") -> float:
    """Width (delta) of a lobe seen in fewer than four photos.

    A highlight seen under one light only was missed by that light's neighbours, so it is narrower
    than the light spacing: the lobe falls to 1/e at PRIOR_WIDTH times the median nearest-neighbour
    distance between the training lights in the lobe's coordinates, i.e. delta = (w d_nn)^2.
    """
    d = np.stack(basis.direction_coords(directions, light_basis), axis=1)
    if len(d) < 2:
        return 0.01
    dist = np.linalg.norm(d[:, None] - d[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    return float(np.clip((PRIOR_WIDTH * np.median(dist.min(axis=1))) ** 2, *DELTA_RANGE))


def fit_specular(
    resid: np.ndarray,
    spec: np.ndarray,
    directions: np.ndarray,
    prior_delta: float,
    sigma: np.ndarray | None = None,
    light_basis: str = "lu_lv",
) -> np.ndarray:
    """Lobe (P, 4) = (eta, mu_x, mu_y, delta) from positive direct residuals at specular samples.

    resid : (N, P) observed minus unshadowed direct prediction;  spec : (N, P) specular flags.
    Pixels with four or more specular samples get the log-linear fit of eq. 3.7,
    ``ln S = ln eta - ((u - mu_x)^2 + (v - mu_y)^2) / delta``, linear in [u^2 + v^2, u, v, 1] with
    (u, v) the lobe's coordinates of the light (:func:`cbm.fitting.models.basis.light_coords`), weighted by
    S^2 (so it is least squares in S, not in ln S).  Pixels with one to three, or whose fit is not a peak of
    plausible width, get a lobe of the prior width centred on the
    residual-weighted mean of their specular lights, as high as their largest residual.
    Pixels with none get eta = 0 (and the prior width, so delta is never 0), and so do pixels whose
    lobe peak is below ``MIN_PEAK_SIGMAS`` times their residual scale ``sigma`` (P,): that lobe
    would be fitted noise, and it would add noise at new lights.
    """
    u, v = (np.ascontiguousarray(c, np.float32) for c in basis.direction_coords(directions, light_basis))
    p = resid.shape[1]
    min_lobe = np.zeros(p, np.float32) if sigma is None else np.float32(MIN_PEAK_SIGMAS) * sigma.astype(np.float32)
    return kernels.fit_specular(
        np.ascontiguousarray(resid, np.float32),
        flags(spec),
        u,
        v,
        np.float32(prior_delta),
        min_lobe,
        np.float32(DELTA_RANGE[0]),
        np.float32(DELTA_RANGE[1]),
    )


def direct_colour(
    d: np.ndarray, dl: np.ndarray, design: np.ndarray, coeffs: np.ndarray, usable: np.ndarray, spec: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Direct chroma (P, 3), specular tint (P, 3) and the residual of the direct fit (N, P).

    d : (N, P, 3) direct light;  dl : (N, P) its luminance;  design, coeffs : the direct fit
    (:func:`fit_direct`);  usable : (N, P) lit, valid, non-specular samples;  spec : (N, P) flags.
    The chroma is fitted to the unshadowed shading max(design . coeffs, 0) over the usable
    samples; the tint is the RGB residual d - shading * chroma over the luminance residual at the
    specular samples (1 where a pixel has none).  One pass (:func:`.kernels.direct_colour`).
    """
    return kernels.direct_colour(
        np.ascontiguousarray(d, np.float32),
        np.ascontiguousarray(dl, np.float32),
        np.asarray(design, np.float64),
        np.ascontiguousarray(coeffs, np.float32),
        flags(usable),
        flags(spec),
    )


# ---- global ----------------------------------------------------------------------------------


def global_design(directions: np.ndarray, global_model: str, light_basis: str = "lu_lv") -> np.ndarray:
    """Design matrix of the global fit (N, M), in the light coordinates (u, v) of ``light_basis``.

    gaussian (eq. 3.9): [u^2, v^2, u v, u, v, -1] against -ln G;  biquadratic (3.10):
    [u^2, v^2, u v, u, v, 1];  paraboloid (3.11): [u^2, v^2, u, v, 1].
    """
    lu, lv = basis.direction_coords(directions, light_basis)
    one = np.ones_like(lu)
    if global_model == "gaussian":
        return np.stack([lu * lu, lv * lv, lu * lv, lu, lv, -one], axis=1)
    if global_model == "biquadratic":
        return basis.biquadratic(lu, lv)
    return np.stack([lu * lu, lv * lv, lu, lv, one], axis=1)


def global_at_lights(
    coeffs: np.ndarray, directions: np.ndarray, global_model: str, light_basis: str = "lu_lv"
) -> np.ndarray:
    """:func:`cbm.fitting.models.reference.global_value` of (P, 6) coefficients at the N training lights,
    (N, P), with the polynomial as one matrix product over the biquadratic basis."""
    from cbm.fitting.models.settings import MAX_EXPONENT

    B = basis.biquadratic(*basis.direction_coords(directions, light_basis)).astype(np.float32)
    if global_model == "gaussian":  # exp(k - quad), in place
        B[:, :5] *= -1.0
        t = B @ coeffs.T
        np.minimum(t, np.float32(MAX_EXPONENT), out=t)
        return np.exp(t, out=t)
    return np.maximum(B @ coeffs.T, 0.0)  # the paraboloid is stored with c = 0


#: in the Gaussian fit, samples below this fraction of the pixel's brightest global sample are
#: raised to it before the logarithm
LOG_FLOOR_FRACTION = 0.05
#: and never below this absolute radiance (about a tenth of the darkest 8-bit sRGB step)
LOG_FLOOR = 3e-5


def fit_global(
    gl: np.ndarray, valid: np.ndarray, directions: np.ndarray, global_model: str, light_basis: str = "lu_lv"
) -> np.ndarray:
    """Global coefficients (P, 6) = (a, b, c, d, e, k) per :func:`cbm.fitting.models.reference.global_value`.

    The plain forms share one design matrix: one pseudo-inverse for all fully valid pixels.
    """
    A = global_design(directions, global_model, light_basis)
    mask = None if valid.all() else valid  # the common case: no clipped sample, no per-pixel masks
    if global_model == "gaussian":
        # Guard the logarithm: zero global (a fully shadowed neighbourhood) has no log, and dark
        # samples are dominated by noise whose relative error explodes in log space, pulling the
        # whole Gaussian down.  Raise each sample to 5% of the pixel's brightest global sample
        # (and at least LOG_FLOOR): the fit then follows the bright, informative part of the lobe.
        top = (gl if mask is None else np.where(mask, gl, 0)).max(axis=0)
        y = np.maximum(gl, np.maximum(LOG_FLOOR_FRACTION * top, np.float32(LOG_FLOOR))[None])
        # the design is fitted to -ln G; least squares is linear, so fit ln G and negate
        return -masked_lstsq(A, np.log(y, out=y), mask)
    x = masked_lstsq(A, gl, mask)
    if global_model == "paraboloid":  # (a, b, c, d, e) -> (a, b, 0, c, d, e) in the stored order
        x = np.concatenate([x[:, :2], np.zeros((len(x), 1), np.float32), x[:, 2:]], axis=1)
    return x
