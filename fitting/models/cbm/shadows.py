"""Shadow modelling (thesis 3.2.1 interpolation, 3.2.2 classification, Algorithm 1).

1. Binarize each direct image: lit / shadow.  ``otsu`` thresholds the direct luminance of each light
   with Otsu's method, as the thesis does; ``relative`` thresholds (again by Otsu) the ratio of each
   sample to the pixel's own unshadowed expectation, a Lambertian fit to its brighter half of
   samples, so neither dark albedo (paint, flecks) nor the cosine fall-off reads as shadow.  Both are measured
   against the simulator's true shadows.
2. Densify the masks between neighbouring lights (Delaunay edges of the lights' (lu, lv)) by the
   interpolation of eq. 3.1-3.3: where both ends agree the state is kept; where the pixel changes
   state the transition point along the edge is::

       p_x = (chi_ns p1 + chi_s p2) / (chi_ns + chi_s)                              (eq. 3.3)

   with chi_s the fraction of the pixel's neighbours in shadow in the shadowed image and chi_ns the
   fraction lit in the lit image, from the smallest box window (3, 5, 9, 17, 33 px) in which the
   fraction is strictly between 0 and 1 (window counts from an integral image).  The label is the
   sigmoid of eq. 3.2 across p_x, as a soft target in [-1, 1].
3. Train the biquadratic classifier Ya = b (eq. 3.4-3.5) on training plus interpolated lights: one
   pseudo-inverse shared by all pixels.
4. Render it soft (Fig. 3.8): m = clamp(1 + q / softness, 0, 1), with ``softness`` calibrated on the
   training lights (:class:`SoftnessCalibration`).

The per-pixel loops (the relative statistic, the same-state fractions, the transitions and the
classifier) are compiled kernels in :mod:`.kernels`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import Delaunay, QhullError

from cbm.fitting.core.colour import linear_to_srgb
from cbm.fitting.models import basis
from cbm.fitting.models.cbm import kernels
from cbm.fitting.numerics import order_statistics as order
from cbm.fitting.numerics.kernels import flags
from cbm.fitting.numerics.parallel import ordered_map
from cbm.fitting.numerics.thresholds import otsu_threshold

WINDOWS = (3, 5, 9, 17, 33)
#: positions along each edge at which masks are interpolated (fractions from p1 to p2)
EDGE_STEPS = (0.25, 0.5, 0.75)
#: width of the sigmoid transition of eq. 3.2, in fractions of the edge length
TRANSITION = 0.08
#: the percentile of a pixel's direct luminance over lights that the relative rule divides by
REFERENCE_PERCENTILE = 90
#: an expected direct level below this fraction of the pixel's brightest counts as attached shadow
ATTACHED_FRACTION = 0.05
FIT_BAND = (50, 95)
HIST_BINS = 512


def otsu_from_histogram(hist: np.ndarray, edges: np.ndarray, upper: float = np.inf) -> float:
    """Otsu's threshold (:func:`cbm.fitting.numerics.thresholds.otsu_threshold`) of a histogram over
    bins ``edges``, as the bin edge between the classes; ``upper``: the largest threshold allowed."""
    return float(edges[otsu_threshold(hist, allowed=edges[1:-1] <= upper) + 1])


def reference_level(dl: np.ndarray, sorted_dl: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel reference direct level (P,) from (N, P): the 90th percentile over lights.
    ``sorted_dl``: :func:`cbm.fitting.numerics.order_statistics.sort_over_lights` of ``dl``, if the caller has it."""
    s = order.sort_over_lights(dl) if sorted_dl is None else sorted_dl
    return order.percentiles(s, [REFERENCE_PERCENTILE], presorted=True)[0].astype(np.float32)


def shadow_statistic(
    dl: np.ndarray, rule: str, directions: np.ndarray, sorted_dl: np.ndarray | None = None
) -> np.ndarray:
    """The value that is thresholded: the direct luminance (otsu), or its ratio to the pixel's own
    unshadowed Lambertian expectation (relative), which is blind to albedo and to the cosine fall-off.

    The expectation is a per-pixel Lambertian fit rho (n . l) to the pixel's brighter half of
    samples (between its FIT_BAND percentiles: those are lit), clamped at 0.  Where it is ~0 (the
    light grazes or is behind the facet: attached shadow, below ATTACHED_FRACTION of the pixel's
    largest expectation) the ratio would be noise; such samples count as shadow (ratio 0).
    ``sorted_dl``: :func:`cbm.fitting.numerics.order_statistics.sort_over_lights` of ``dl``, if the caller has it.
    """
    if rule == "otsu":
        return dl
    s = order.sort_over_lights(dl) if sorted_dl is None else sorted_dl
    lo, hi = (np.ascontiguousarray(v, np.float32) for v in order.percentiles(s, FIT_BAND, presorted=True))
    return kernels.relative_statistic(
        np.ascontiguousarray(dl, np.float32), lo, hi, basis.unit(directions), np.float32(ATTACHED_FRACTION)
    )


class ThresholdHistogram:
    """Accumulates one histogram of the shadow statistic per light over tiles; Otsu thresholds.

    With an ``upper`` bound, a light whose objective is still rising at the bound has no split
    below it (its histogram has one mode: almost no shadows); it takes the median threshold of
    the lights that have one (``fallback`` if none does).
    """

    def __init__(self, n_lights: int, top: float, upper: float = np.inf, fallback: float = 0.5):
        self.upper, self.fallback = upper, fallback
        self.edges = np.linspace(0.0, top, HIST_BINS + 1)
        self.hist = np.zeros((n_lights, HIST_BINS), np.int64)

    def counts(self, stat: np.ndarray) -> np.ndarray:
        """The histograms (N, HIST_BINS) of one tile's ``stat`` (N, P) from :func:`shadow_statistic`
        (reads nothing of the accumulated state: tiles can be counted on worker threads)."""
        s = np.clip(stat, 0, self.edges[-1])
        idx = np.minimum((s / self.edges[-1] * HIST_BINS).astype(np.int64), HIST_BINS - 1)
        idx += (np.arange(len(idx)) * HIST_BINS)[:, None]  # light i's bins at [i * BINS, (i + 1) * BINS)
        return np.bincount(idx.ravel(), minlength=len(idx) * HIST_BINS).reshape(len(idx), HIST_BINS)

    def add(self, stat: np.ndarray) -> None:
        """Accumulate one tile's ``stat`` (N, P)."""
        self.add_counts(self.counts(stat))

    def add_counts(self, counts: np.ndarray) -> None:
        """Accumulate one tile's :meth:`counts`."""
        self.hist += counts

    def thresholds(self) -> np.ndarray:
        t = np.array([otsu_from_histogram(h, self.edges, self.upper) for h in self.hist], np.float32)
        pinned = t >= self.upper - 2 * (self.edges[1] - self.edges[0])
        if pinned.any():
            t[pinned] = np.median(t[~pinned]) if not pinned.all() else self.fallback
        return t


#: the relative rule's thresholds stay below this ratio to the unshadowed expectation
RELATIVE_UPPER = 1.0


def threshold_histogram(n_lights: int, rule: str) -> ThresholdHistogram:
    """The histogram that gives ``rule``'s per-light thresholds.

    Relative rule: a lit sample's ratio to its unshadowed expectation is ~1, so a threshold at
    or above 1 splits the lit samples, not lit from shadow.  Under a high light with few shadows
    the ratio's histogram has one mode, and Otsu's objective has its maximum above it or at the
    mode's flank (seen on the simulated sponge and on some of the real icon's lights): the search
    stops at RELATIVE_UPPER, and such lights take the other lights' median threshold.  Bounded, the
    held-out error falls on most simulated surfaces and granite's shadows are found at all
    (measured: docs/results.md, 'Choices in the code').
    """
    if rule == "relative":
        return ThresholdHistogram(n_lights, top=2.0, upper=RELATIVE_UPPER)
    return ThresholdHistogram(n_lights, top=1.5)


#: same-state fractions are uint16 fixed point: fraction = value / FRACTION_ONE
FRACTION_ONE = kernels.FRACTION_ONE


def same_state_fraction(
    lit: np.ndarray, out: np.ndarray | None = None, rows: tuple[int, int] | None = None
) -> np.ndarray:
    """For each pixel of one (H, W) mask, the fraction of its neighbours sharing its state.

    Taken in the smallest box window of :data:`WINDOWS` where the fraction is strictly between 0
    and 1 (eq. 3.3's growing masks); the largest window's value where none is.  Window counts
    from one integral image of the mask (edges replicated).  ``rows`` = (r0, r1): those rows only
    (their windows reach :data:`HALO` rows beyond).  (r1 - r0, W) uint16 fixed point
    (:data:`FRACTION_ONE` is 1), into ``out`` if given.
    """
    h = lit.shape[0]
    r0, r1 = (0, h) if rows is None else rows
    lo, hi = max(0, r0 - HALO), min(h, r1 + HALO)
    u = flags(lit[lo:hi])
    # rows r0 - HALO .. r1 + HALO of the mask with its edges replicated, HALO columns each side
    padded = cv2.copyMakeBorder(u, HALO - (r0 - lo), HALO - (hi - r1), HALO, HALO, cv2.BORDER_REPLICATE)
    own = u[r0 - lo : r1 - lo]
    out = np.empty(own.shape, np.uint16) if out is None else out
    kernels.same_state_fraction(own, cv2.integral(padded, sdepth=cv2.CV_32S), np.array(WINDOWS, np.int64), HALO, out)
    return out


#: rows (and columns) the largest window reaches beyond a pixel
HALO = max(WINDOWS) // 2
#: a band of the classifier's fit has at least this many rows, so that its neighbour fractions'
#: halo adds at most half to their integral images
CLASSIFY_MIN_ROWS = 4 * HALO


#: Delaunay edges longer than this many times the median are not interpolated along (hull edges
#: between far-apart lights, where interpolation would be a guess): 3 is as good as every edge on
#: the simulated surfaces and better on the real icon, and as good as 2 or better on all but one
#: (measured: docs/results.md, 'Choices in the code').
MAX_EDGE_RATIO = 3.0


def light_edges(directions: np.ndarray) -> np.ndarray:
    """Neighbouring light pairs (E, 2): Delaunay edges in (lu, lv), without edges longer than
    MAX_EDGE_RATIO times the median."""
    d = basis.unit(directions)
    if len(d) < 3:
        return np.zeros((0, 2), int)
    try:
        tri = Delaunay(d[:, :2])
    except QhullError:  # collinear or too few distinct lights: no triangulation, no densification
        return np.zeros((0, 2), int)
    edges = {tuple(sorted((int(s[i]), int(s[(i + 1) % 3])))) for s in tri.simplices for i in range(3)}
    e = np.array(sorted(edges), int)
    length = np.linalg.norm(d[e[:, 0], :2] - d[e[:, 1], :2], axis=1)
    return e[length <= MAX_EDGE_RATIO * np.median(length)]


def interpolated_directions(directions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Unit directions (E * len(EDGE_STEPS), 3) along each edge (normalised linear blend)."""
    d = basis.unit(directions)
    t = np.asarray(EDGE_STEPS)[None, :, None]
    p = (1 - t) * d[edges[:, 0]][:, None] + t * d[edges[:, 1]][:, None]
    return basis.unit(p.reshape(-1, 3))


def _transitions(lit: np.ndarray, same: np.ndarray, edges: np.ndarray):
    """The (edge, pixel) pairs whose pixel changes state along the edge, and their soft labels.

    Returns e, p (T,) indices, ordered by edge, and soft (len(EDGE_STEPS), T): the sigmoid of
    eq. 3.2 across the transition point of eq. 3.3, at each interpolated position.
    """
    return kernels.transitions(flags(lit), np.ascontiguousarray(same, np.uint16), *_edge_arrays(edges))


def _edge_arrays(edges: np.ndarray):
    """Kernel arguments: the edges' first and second lights, the steps and the transition width."""
    return (
        np.ascontiguousarray(edges[:, 0], np.int64),
        np.ascontiguousarray(edges[:, 1], np.int64),
        np.array(EDGE_STEPS, np.float32),
        np.float32(TRANSITION),
    )


def densified_labels(lit: np.ndarray, same: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Soft labels (E * len(EDGE_STEPS), P) in [-1, 1] at the interpolated lights (eq. 3.1-3.3).

    Where both ends of an edge agree the label is theirs (+1 lit, -1 shadow); where the pixel
    changes state, the sigmoid of :func:`_transitions`.  lit : (N, P) bool;  same : (N, P)
    same-state fractions from :func:`same_state_fraction`.  (The fit never builds this array; it is
    the plain statement of what :meth:`ShadowTraining.fit` computes, and its test reference.)
    """
    hard = np.where(lit[edges[:, 0]], np.float32(1.0), np.float32(-1.0))
    out = np.repeat(hard[:, None], len(EDGE_STEPS), axis=1)
    e, p, soft = _transitions(lit, same, edges)
    for k in range(len(EDGE_STEPS)):
        out[e, k, p] = soft[k]
    return out.reshape(-1, lit.shape[1])


@dataclass(frozen=True)
class ShadowTraining:
    """The shared design of the classifier: training lights followed by interpolated lights.

    The classifier is pinv(Y) @ [labels at the training lights; densified labels], one
    pseudo-inverse for all pixels.  The densified labels equal their edge's first light's label
    except at transitions, so the product is folded: ``merged`` adds each interpolated light's
    pinv column to its edge's first training light, and only the (sparse) transitions are added
    on top; no (E * steps, P) label array is built.
    """

    edges: np.ndarray
    pinv: np.ndarray  # (6, N + E * steps)
    merged: np.ndarray  # (6, N)

    @classmethod
    def build(cls, directions: np.ndarray, light_basis: str = "lu_lv") -> ShadowTraining:
        """For the training light ``directions`` (N, 3), in the classifier coordinates of
        :func:`cbm.fitting.models.basis.light_coords`."""
        n = len(directions)
        edges = light_edges(directions)
        dirs = (
            np.concatenate([basis.unit(directions), interpolated_directions(directions, edges)])
            if len(edges)
            else basis.unit(directions)
        )
        pinv = np.linalg.pinv(basis.biquadratic(*basis.direction_coords(dirs, light_basis)))
        merged = pinv[:, :n].copy()
        steps = len(EDGE_STEPS)
        for e, first in enumerate(edges[:, 0]):
            merged[:, first] += pinv[:, n + e * steps : n + (e + 1) * steps].sum(axis=1)
        return cls(edges, pinv.astype(np.float32), merged.astype(np.float32))

    def fit(self, lit: np.ndarray, same: np.ndarray) -> np.ndarray:
        """Classifier coefficients (P, 6) from training masks (N, P) and their same-state
        fractions (N, P) uint16 (:func:`same_state_fraction`)."""
        n = lit.shape[0]
        return kernels.classifier(
            flags(lit),
            np.ascontiguousarray(same, np.uint16),
            *_edge_arrays(self.edges.reshape(-1, 2)),
            self.merged,
            np.ascontiguousarray(self.pinv[:, n:]),
        )


SOFTNESS_CANDIDATES = np.geomspace(0.02, 2.0, 13).astype(np.float32)
#: candidate shifts of the decision boundary, in classifier units (labels are +-1)
OFFSET_CANDIDATES = np.linspace(-0.6, 0.6, 9).astype(np.float32)


class SoftnessCalibration:
    """Chooses the soft mask's fall-off and the boundary's offset on the training lights.

    The least-squares classifier (Ya = b with b = +-1) gives q on an arbitrary scale, and its zero
    is not exactly where the photos change from lit to shadow.  So the mask is
    m = clamp(1 + (q - offset) / softness, 0, 1), with (offset, softness) the pair, on a grid, whose
    CBM renders at the training lights best match the photos over a subsample of pixels, in display
    (sRGB) units: the error people see.  The offset is folded into the classifier's constant term,
    so the model file and the shaders only know the softness.
    """

    def __init__(self):
        self.sse = np.zeros((len(OFFSET_CANDIDATES), len(SOFTNESS_CANDIDATES)), np.float64)

    def add(self, q: np.ndarray, direct: np.ndarray, rest: np.ndarray, photo: np.ndarray, valid: np.ndarray) -> None:
        """q : (N, P);  direct (unshadowed), rest (specular + global), photo : (N, P, 3);  valid : (N, P).

        A sample's render is ``direct * m + rest``: at m = 1 (lit, q >= offset) and m = 0
        (shadowed, q <= offset - softness) its squared display error is the same for every
        candidate, so it is computed once.  With the samples sorted by q, the lit and shadowed
        ones of a candidate are a suffix and a prefix (cumulative sums), and only the samples
        between, inside its fall-off, are rendered.
        """
        keep = np.flatnonzero(valid.ravel())
        order = keep[np.argsort(q.ravel()[keep], kind="stable")]
        qs = q.ravel()[order]
        direct, rest = direct.reshape(-1, 3)[order], rest.reshape(-1, 3)[order]
        target = linear_to_srgb(photo.reshape(-1, 3)[order])

        def err(render: np.ndarray) -> np.ndarray:  # per-sample squared error in display values
            r = linear_to_srgb(render) - target
            return np.einsum("pc,pc->p", r, r).astype(np.float64)

        lit_after = np.concatenate([np.cumsum(err(direct + rest)[::-1])[::-1], [0.0]])  # sum over [j, end)
        dark_before = np.concatenate([[0.0], np.cumsum(err(rest))])  # sum over [0, j)

        def offset_row(q0):  # the errors of every softness at one offset
            hi = int(np.searchsorted(qs, q0, side="left"))  # [hi, end): m >= 1
            row = np.empty(len(SOFTNESS_CANDIDATES))
            for k, s in enumerate(SOFTNESS_CANDIDATES):
                lo = int(np.searchsorted(qs, q0 - s, side="right"))  # [0, lo): m <= 0
                m = 1.0 + (qs[lo:hi] - q0) / s
                r = linear_to_srgb(direct[lo:hi] * m[:, None] + rest[lo:hi]) - target[lo:hi]
                row[k] = lit_after[hi] + dark_before[lo] + np.einsum("pc,pc->", r, r)
            return row

        for i, row in enumerate(ordered_map(offset_row, OFFSET_CANDIDATES)):
            self.sse[i] += row

    def best(self) -> tuple[float, float]:
        """(offset, softness) with the least error."""
        if not self.sse.any():
            return 0.0, 0.5
        i, k = np.unravel_index(int(np.argmin(self.sse)), self.sse.shape)
        return float(OFFSET_CANDIDATES[i]), float(SOFTNESS_CANDIDATES[k])
