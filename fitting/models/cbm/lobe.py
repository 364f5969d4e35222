"""The default CBM (``--cbm-variant hsh-lobe``): per pixel, in the capture's display values,

    value_c(l) = max(0, direct_c * D(l) + global_c + spec_c * S(l))

- D: the direct light's luminance as a hemispherical harmonic of the light
  (:func:`cbm.fitting.models.basis.hsh`: order 3, 16 terms, or fewer with few lights,
  :func:`direct_terms`), times a colour ``direct_c``;
- global_c: light that does not follow the direct term (the global light's colour, a constant);
- S: a Gaussian specular lobe in the light's stereographic coordinates (eq. 3.7 with eta = 1),
  centred at the training light where the smooth term falls shortest or a little way towards one
  of its nearest lights (:func:`lobe_centres`), of the centre and width (:data:`WIDTHS`) that lower
  the training error most, its height per colour ``spec_c``; none where it lowers it by less than
  :data:`LOBE_SIGNIFICANCE` residual variances.

29 floats a pixel.  It is fitted where it is judged, on the display values (an 8-bit photo's bytes),
and renders a light as the display value decoded to linear radiance (as PTM, HSH and RBF fitted to
display values do).  Why these terms and not the thesis's (docs/results.md, "The default CBM"): on
the SynthRTI development sets and the real icon, the thesis's per-pixel shadow classifier darkens
the held-out lights more often than it saves them, and its three-term direct light and Gaussian
global light are smoother than what the photos show; this variant is what measured best within 30
floats.

Fitting is linear least squares with one shared design (the HSH at the training lights, with a
penalty on its higher degrees: :data:`SMOOTHNESS`), every finite sample in (a clipped one at its
clipped value: what a photo at that light shows): the smooth term by the design's penalised
pseudo-inverse; each candidate lobe's training-error gain in closed
form, by eliminating the smooth term (the lobe projected off the HSH's span, a table per width
and possible centre: :class:`Design`); then a 3x3 system per pixel for the colours
(:func:`cbm.fitting.models.cbm.kernels.fit_lobe`).  No separation, no calibration; one image-wide
choice, the lobes' significance, from a few rows (:func:`choose_significance`): given it, a row band
fits as the whole image does.
Rendering: :func:`cbm.fitting.models.reference.render_cbm`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.core import colour
from cbm.fitting.models import basis
from cbm.fitting.models.cbm import kernels
from cbm.fitting.models.cbm.fit import CBMFit
from cbm.fitting.models.fit_space import CV_FOLDS, CV_PIXELS, folds, sample_rows
from cbm.fitting.models.model import CBM_LOBE_CHANNELS as CHANNELS
from cbm.fitting.models.model import CBM_LOBE_TERMS as DIRECT_TERMS
from cbm.fitting.models.settings import CBMOptions, CBMSettings
from cbm.fitting.numerics.linsolve import masked_lstsq
from cbm.fitting.numerics.parallel import fit_bands
from cbm.fitting.numerics.scratch import Scratch, release

#: the fewest lights it is fitted from: four HSH terms, the lobe and one more
MIN_LIGHTS = 6
#: lights from which the direct term has order 3 (16 terms) and order 2 (9), with its penalty
#: (:data:`SMOOTHNESS`): on held-out lights of simulated captures 16 terms are better than 9 from 30
#: lights, as good or better from 25, worse from 20 (measured: docs/results.md, 'Choices in the code')
ORDER3_LIGHTS, ORDER2_LIGHTS = 25, 20
#: the lobe's light coordinates
LIGHT_BASIS = "stereographic"
#: the specular lobe's candidate widths delta (squared stereographic distance), each twice the last:
#: from a highlight a few degrees across to one that covers a quarter of the hemisphere
WIDTHS = (0.005, 0.01, 0.02, 0.04, 0.08, 0.16)
#: a lobe sits at the training light of the pixel's largest residual or this far (a fraction of
#: the way) towards one of its this many nearest lights: a highlight seen at two or three lights
#: peaks between them, and a lobe on one of them fits it as a spike there and misses it in between
#: (centres between the lights lower the held-out error on the simulated granite's mica; measured:
#: docs/results.md, 'Choices in the code')
CENTRE_STEPS, NEIGHBOURS = (0.25,), 6
#: the smooth term's penalty on its higher degrees: lambda sum_i (l_i (l_i + 1))^2 c_i^2 over its
#: HSH terms (l_i the degree of term i: the penalty grows with it as a curvature's would), lambda
#: this times the number of lights.  Unpenalised, 16 terms from 49 lights follow noise, clipping
#: and the edges of highlights between the lights.  Any penalty from 1e-4 to 5e-4 does about equally
#: well on SynthRTI's development sets, all better than none, and 5e-4 is best on the simulated
#: surfaces' 30 lights (measured: docs/results.md, 'Choices in the code')
SMOOTHNESS = 5e-4
#: the search for a pixel's lobe leaves out the lights where the lobe is below this, most of them for
#: its narrow widths (its fit does not); at 1e-3 the fit's own lobes were no longer always found
REACH = 1e-5
#: a pixel keeps its lobe where it removes at least this many times the variance of the smooth
#: term's residuals (about what a criterion like Akaike's asks of its parameters), one of these per
#: capture, the one with the least error at its own training lights left out in turn
#: (:func:`choose_significance`): 5 (glossy surfaces), 10, 20, or so many that no pixel keeps one (a
#: matte surface, where lobes fit noise).  Measured on the development sets (docs/results.md)
SIGNIFICANCES = (5.0, 10.0, 20.0, 1e6)
#: the significance of a capture with too few lights to leave some out
LOBE_SIGNIFICANCE = SIGNIFICANCES[0]
# the cross-validation behind the choice is the fit space's (light k in fold k mod CV_FOLDS, on the
# pixels of fit_space.sample_rows, every few columns, at most CV_PIXELS)

#: Tikhonov term of the lobe's height and of the per-pixel colour systems: keeps a lobe seen only at
#: clipped lights small
RIDGE = 1e-4


def direct_terms(lights: int) -> int:
    """The HSH terms the direct term is fitted with (the rest of its 16 are 0): order 3 from
    :data:`ORDER3_LIGHTS` lights, order 2 from :data:`ORDER2_LIGHTS`, order 1 below."""
    return 16 if lights >= ORDER3_LIGHTS else 9 if lights >= ORDER2_LIGHTS else 4


def fill_unusable(d: np.ndarray, usable: np.ndarray, h: np.ndarray) -> np.ndarray:
    """d (N, P, 3) with its unusable samples (non-finite in the photo: ``usable`` False) replaced by
    an HSH fitted per colour to the pixel's usable ones, so that every pixel shares one design."""
    cols = np.flatnonzero(~usable.all(0))
    if cols.size == 0:
        return d
    d = d.copy()
    sub, use = d[:, cols], usable[:, cols]
    for c in range(3):
        sub[..., c] = np.where(use, sub[..., c], h.astype(np.float32) @ masked_lstsq(h, sub[..., c], use).T)
    d[:, cols] = sub
    return d


def choose_significance(capture: Capture, sampled: bool = False) -> float:
    """The lobe significance of :data:`SIGNIFICANCES` whose fits render the capture's training
    lights best when left out (:data:`CV_FOLDS`-fold cross-validation over the lights, the error in
    display values), on the pixels of :func:`sample_rows`; ``sampled``: ``capture`` holds just
    those rows, one after another (the image-wide step of a fit in parts)."""
    n = capture.n_lights
    if n < CV_FOLDS * MIN_LIGHTS // (CV_FOLDS - 1) + 1:
        return LOBE_SIGNIFICANCE
    rows = [(k, k + 1) for k in range(capture.shape[0])] if sampled else sample_rows(capture.shape[0])
    step = max(1, -(-len(rows) * capture.shape[1] // CV_PIXELS))
    tiles = [capture.tile(r0, r1, "display") for r0, r1 in rows]
    d = np.concatenate([t.full[:, 0, ::step] for t in tiles], axis=1)  # (N, P, 3)
    usable = np.concatenate([t.valid[:, 0, ::step] for t in tiles], axis=1) if _floats(capture) else None
    lu, lv = basis.light_uv(capture.directions)
    uv = np.stack(basis.light_coords(lu, lv, LIGHT_BASIS), -1)
    errors = np.zeros(len(SIGNIFICANCES))
    terms = direct_terms(n)  # each fold judges the order the whole fit will have
    for keep, out in folds(n):
        design = Design.of(basis.hsh(lu[keep], lv[keep], terms), uv[keep])
        seen = np.ones((len(keep), d.shape[1]), bool) if usable is None else usable[keep]
        smooth = smooth_fit(np.ascontiguousarray(d[keep]), seen, design)  # the same for every tau
        # a pixel's fit is one of two whatever tau is: with its best lobe or without one (where its
        # residual is 0 the latter keeps the lobe too, and so does every tau)
        with_lobe, _, gain, rsq = lobe_fit(*smooth, design, 0.0)
        without = lobe_fit(*smooth, design, np.inf)[0]
        err = [
            ((np.clip(render_channels(ch, lu[out], lv[out]), 0, 1) - d[out]) ** 2).sum(axis=(0, 2))
            for ch in (with_lobe, without)
        ]
        for i, tau in enumerate(SIGNIFICANCES):
            errors[i] += float(np.where(keeps_lobe(gain, rsq, len(keep), terms, tau), *err).sum())
    return SIGNIFICANCES[int(np.argmin(errors))]


def render_channels(channels: np.ndarray, lu: np.ndarray, lv: np.ndarray) -> np.ndarray:
    """The display values (N, P, 3) of :func:`fit_tile`'s (P, 29) channels at the lights (lu, lv) (N,),
    before decoding: the renderer's own terms (:func:`cbm.fitting.models.reference.render_cbm_lobe`)."""
    from cbm.fitting.models.reference import direct_hsh_value, specular_value

    lu, lv = np.asarray(lu)[:, None], np.asarray(lv)[:, None]
    d = direct_hsh_value(channels[:, :DIRECT_TERMS], lu, lv)  # (N, P)
    s = specular_value(channels[:, DIRECT_TERMS : DIRECT_TERMS + 4], lu, lv, LIGHT_BASIS)
    rgb = channels[:, DIRECT_TERMS + 4 :].reshape(-1, 3, 3)  # (P, term, colour)
    return np.maximum(d[..., None] * rgb[None, :, 0] + rgb[None, :, 1] + s[..., None] * rgb[None, :, 2], 0.0)


def _floats(capture: Capture) -> bool:
    """Whether the capture's photos are floats (then only its non-finite samples are unusable)."""
    return capture.stack.dtype.kind == "f"


def penalty_weights(lights: int, terms: int) -> np.ndarray:
    """The weights (terms,) of the :data:`SMOOTHNESS` penalty's pseudo-observations, one per HSH
    term: sqrt(lambda) l (l + 1), l the term's degree, lambda SMOOTHNESS times the lights; their
    squares are the penalty's diagonal."""
    degree = np.floor(np.sqrt(np.arange(terms)))
    return np.sqrt(SMOOTHNESS * lights) * degree * (degree + 1)


def lobe_centres(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where a lobe may sit, from the training lights' stereographic coordinates uv (N, 2): each
    light, and the points each of :data:`CENTRE_STEPS` of the way from it to each of its
    :data:`NEIGHBOURS` nearest lights.  Returns the centres (C, 2) and, per light, the indices of its
    own (N, K): the light first."""
    n = len(uv)
    k = min(NEIGHBOURS, n - 1)
    d2 = ((uv[:, None, :] - uv[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    near = np.argsort(d2, axis=1, kind="stable")[:, :k]  # (N, k)
    between = np.stack([(1.0 - t) * uv[:, None, :] + t * uv[near] for t in CENTRE_STEPS], 1)  # (N, steps, k, 2)
    centres = np.concatenate([uv, between.reshape(-1, 2)])
    own = np.concatenate([np.arange(n)[:, None], n + np.arange(n * k * len(CENTRE_STEPS)).reshape(n, -1)], axis=1)
    return centres, own


@dataclass(frozen=True)
class Design:
    """What every pixel of a fit shares, made once (:meth:`of`): the HSH design ``h`` (N, M) at the
    training lights; its pseudo-inverse ``pinv`` penalised by :data:`SMOOTHNESS` (the least squares
    of h stacked on M rows of the penalty: that stack's QR is q' r, and q its first N rows); the
    lobes' possible centres (C, 2) in stereographic coordinates and each light's own
    (``candidates`` (N, K): :func:`lobe_centres`); the tables of a lobe at each of :data:`WIDTHS`
    and each centre c: ``at`` (widths, C, N) its value at training light k, exp(-|uv_k - uv_c|^2 /
    delta), ``qt`` (widths, C, M) q^T of it, ``den`` (widths, C) its squared norm off the span of
    q' (whose penalty rows a lobe leaves at 0); ``rinv`` = r^-1 (M, M); and for the search,
    ``order`` (C, N) the lights by distance from each centre, ``reach`` (widths, C) how many of
    them the lobe gives at least :data:`REACH`, ``near`` (widths, C, N) its values in that order."""

    h: np.ndarray
    pinv: np.ndarray
    centres: np.ndarray
    candidates: np.ndarray
    at: np.ndarray
    qt: np.ndarray
    den: np.ndarray
    rinv: np.ndarray
    order: np.ndarray
    reach: np.ndarray
    near: np.ndarray

    @classmethod
    def of(cls, h: np.ndarray, uv: np.ndarray) -> Design:
        n, m = h.shape
        # the smoothness penalty as m rows of pseudo-observations of 0 below h: the least squares of
        # h c = y with it are those of the stacked system, whose lobe rows are 0 there
        q, r = np.linalg.qr(np.vstack([h, np.diag(penalty_weights(n, m))]))
        rinv = np.linalg.inv(r)
        q = q[:n]
        centres, candidates = lobe_centres(uv)
        d2 = ((centres[:, None, :] - uv[None, :, :]) ** 2).sum(-1)  # (C, N)
        at = np.stack([np.exp(-d2 / w) for w in WIDTHS])  # (W, C, N): [w, c, k]
        qt = at @ q  # (W, C, M)
        den = (at * at).sum(2) - (qt * qt).sum(2)
        order = np.argsort(d2, axis=1, kind="stable")
        near = np.take_along_axis(at, order[None], axis=2)
        reach = np.maximum((near >= REACH).sum(2), 1)  # near decreases along its last axis
        pinv = (rinv @ q.T).astype(np.float32)
        return cls(h, pinv, centres, candidates, at, qt, den, rinv, order, reach, near)


def smooth_fit(d: np.ndarray, usable: np.ndarray, design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smooth term alone of one tile: display values d (N, P, 3) float32 (its unusable samples,
    ``usable`` (N, P) False, filled: :func:`fill_unusable`), its coefficients c0 (P, M) and the
    luminance's residuals (N, P).  Returns (d filled, c0, residuals)."""
    d = fill_unusable(d, usable, design.h)
    lum = colour.grey(d)
    c0 = (design.pinv @ lum).T
    return d, c0, lum - design.h.astype(np.float32) @ c0.T


def lobe_fit(
    d: np.ndarray, c0: np.ndarray, resid: np.ndarray, design: Design, tau: float
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """The lobes and colours on :func:`smooth_fit`'s result, with lobe significance ``tau``
    (:func:`cbm.fitting.models.cbm.kernels.fit_lobe`).  Returns the (P, 29) channels in
    :data:`CHANNELS` order, the tile's sum of squared residuals, and per pixel its best lobe's gain
    and its smooth residuals' sum of squares (P,), from which :func:`keeps_lobe` tells whether
    another significance keeps the lobe."""
    coef, centre, width, colours, sse, gain, rsq = kernels.fit_lobe(
        resid,
        np.ascontiguousarray(np.moveaxis(d, 2, 0)),
        np.ascontiguousarray(c0),
        design.h,
        design.rinv,
        np.asarray(WIDTHS),
        design.candidates,
        design.order,
        design.reach,
        design.near,
        design.at,
        design.qt,
        design.den,
        RIDGE,
        tau,
    )
    lobes = np.concatenate([design.centres[centre], width[:, None]], axis=1).astype(np.float32)
    p = d.shape[1]
    unused = np.zeros((p, DIRECT_TERMS - design.h.shape[1]), np.float32)  # terms past the fitted order
    channels = np.concatenate([coef, unused, np.ones((p, 1), np.float32), lobes, colours], axis=1)
    return channels, float(sse), gain, rsq


def keeps_lobe(gain: np.ndarray, rsq: np.ndarray, lights: int, terms: int, tau: float) -> np.ndarray:
    """Whether a fit of significance ``tau`` keeps each pixel's lobe, from :func:`lobe_fit`'s gain and
    residual sum of squares (the kernel's test, operation for operation)."""
    return ~(gain < tau * rsq / max(lights - terms, 1))


def fit_tile(
    d: np.ndarray, usable: np.ndarray, design: Design, tau: float = LOBE_SIGNIFICANCE
) -> tuple[np.ndarray, float]:
    """Fit one tile: display values d (N, P, 3) float32, ``usable`` (N, P) bool, the capture's
    :class:`Design`.  Returns the (P, 29) channels in :data:`CHANNELS` order and the tile's sum of
    squared residuals."""
    return lobe_fit(*smooth_fit(d, usable, design), design, tau)[:2]


def fit_lobe(capture: Capture, options: CBMOptions, scratch: Scratch | None = None) -> CBMFit:
    """Fit the variant to a capture's display values, tile by tile (``options``: its rows, progress
    and lobe significance, None: :func:`choose_significance`; the thesis's forms do not apply)."""
    capture.require_lights(MIN_LIGHTS, "the CBM (hsh-lobe)")
    height, width = capture.shape
    lu, lv = basis.light_uv(capture.directions)
    uv = np.stack(basis.light_coords(lu, lv, LIGHT_BASIS), -1)
    design = Design.of(basis.hsh(lu, lv, direct_terms(capture.n_lights)), uv)  # once, for every tile
    tau = options.lobe_significance if options.lobe_significance is not None else choose_significance(capture)
    scratch = scratch or Scratch()
    planes = [scratch.empty((height, width), np.float32) for _ in CHANNELS]
    floats = _floats(capture)

    def fit_band(band):
        r0, r1 = band
        t = capture.tile(r0, r1, "display")
        n = t.full.shape[0]
        # a saturated sample's display value is what a photo at that light shows: it is fitted
        # (left out, the smooth term can sink far below a clipped highlight); only samples that
        # hold no number (non-finite in a float photo) are not
        usable = t.valid if floats else np.ones_like(t.valid)
        out, sse = fit_tile(t.full.reshape(n, -1, 3), usable.reshape(n, -1), design, tau)
        for i, plane in enumerate(planes):
            plane[r0:r1] = out[:, i].reshape(r1 - r0, width)
            release(plane, r0, r1)
        return sse, n * out.shape[0] * 3

    rmse = fit_bands(capture.bands(options.rows), fit_band, "fitting CBM", options.progress)
    settings = CBMSettings(variant="hsh-lobe", light_basis=LIGHT_BASIS, lobe_significance=tau)
    return CBMFit(dict(zip(CHANNELS, planes)), settings, rmse)
