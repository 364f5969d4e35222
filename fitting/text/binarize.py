"""Scene-text binarization by independent components (thesis §4.2, Fig. 4.3) and the baselines.

The thesis's pipeline (``method="ica-thesis"``; ``"bss"`` swaps step 2 for second-order
separation; the default ``"ica"`` adds candidates and picks among them as
:mod:`cbm.fitting.text.picker` says):

1. the R, G and B channels are three mixtures of ``N = H W`` samples (eq. 4.3), taken twice: as
   stored (sRGB, as in the thesis) and decoded to linear radiance (where highlights and reflections
   add exactly; a shadow scales, which the gamma of sRGB brings closer to adding);
2. :func:`cbm.fitting.text.ica.fastica` separates three components from each; each is stretched to
   0-255 between its 0.5 and 99.5 percentiles;
3. each component is thresholded by Otsu (eq. 4.4) in both polarities: 12 candidate text masks;
4. the connected components (8-connected, ``scipy.ndimage.label``) of each candidate give the
   features of :func:`cc_features`, scored by a linear classifier (``assets/text_classifier.json``,
   trained by ``scripts/train_text_classifier.py`` on generated words); the best-scoring candidate
   is the text;
5. non-text components are removed by size and aspect ratio (:func:`clean`).

Baselines (``otsu``, ``kittler``, ``niblack``, ``sauvola``) threshold the grey image, in one
polarity for all four (:func:`grey_polarity`: text is the Otsu class covering less of the border).
All methods return a (H, W) bool mask, True on text; :func:`to_png` makes black text on white.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import ndimage

from cbm.fitting.core.errors import CbmError
from cbm.fitting.text import ica, threshold
from cbm.fitting.text.linear import LinearModel
from cbm.fitting.text.methods import BASELINES, METHODS, SEPARATING  # noqa: F401  (binarize.METHODS ...)
from cbm.fitting.text.threshold import Polarity

FEATURES = (
    "mean_aspect",
    "size_cv",
    "line_deviation",
    "height_cv",
    "foreground_fraction",
    "border_fraction",
    "log_count",
    "small_fraction",
)

_EIGHT = np.ones((3, 3), dtype=bool)
#: components smaller than this (pixels) are specks: ignored by the features, removed by clean()
_MIN_AREA = 4


def classifier_path() -> Path:
    """The shipped classifier, found relative to the installed ``assets`` package."""
    from cbm.assets import asset

    return Path(str(asset("text_classifier.json")))


class TextClassifier(LinearModel):
    """Linear text/non-text classifier on standardised features: ``score = w . (f - mean) / std + b``."""

    def score(self, features: np.ndarray) -> np.ndarray:
        return self.apply(features)

    def to_json(self, **info) -> str:
        return super().to_json(FEATURES, **info)

    @staticmethod
    def load(path: Path | None = None) -> TextClassifier:
        path = classifier_path() if path is None else Path(path)
        return TextClassifier.read(path, FEATURES, "text classifier", "scripts/train_text_classifier.py")


@lru_cache(maxsize=1)
def default_classifier() -> TextClassifier:
    return TextClassifier.load()


def component_boxes(mask: np.ndarray):
    """Labels, per-component areas, heights, widths, centroid rows and columns (specks dropped)."""
    lab, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return lab, *(np.zeros(0) for _ in range(5))
    idx = np.arange(1, n + 1)
    area = ndimage.sum_labels(np.ones_like(lab), lab, idx)
    sl = ndimage.find_objects(lab)
    hgt = np.array([s[0].stop - s[0].start for s in sl], float)
    wid = np.array([s[1].stop - s[1].start for s in sl], float)
    cy, cx = np.array(ndimage.center_of_mass(np.ones_like(lab), lab, idx)).T.reshape(2, -1)
    keep = area >= _MIN_AREA
    return lab, area[keep], hgt[keep], wid[keep], cy[keep], cx[keep]


def cc_features(mask: np.ndarray) -> np.ndarray:
    """Connected-component features of a candidate text mask (thesis §4.2.1.2), (8,) float:

    ``mean_aspect``      mean of bbox height / width (clipped to [0.1, 10]); letters ~1-3
    ``size_cv``          std / mean of component areas (the thesis's variance of CC size, scale-free)
    ``line_deviation``   RMS distance of the centroids from their least-squares line, over the median
                         component height (the thesis's deviation from linearity of the centroids)
    ``height_cv``        std / median of component heights (letters of a word share a height)
    ``foreground_fraction``, ``border_fraction`` (of the one-pixel image border), ``log_count``
                         (log(1 + components)), ``small_fraction`` (share of the foreground in
                         components under a tenth of the largest): background and noise masks
                         differ here

    A mask without components gets the features of one full-image blob.
    """
    mask = np.asarray(mask, bool)
    _, area, hgt, wid, cy, cx = component_boxes(mask)
    border = np.concatenate([mask[0], mask[-1], mask[1:-1, 0], mask[1:-1, -1]])
    fg, bd = float(mask.mean()), float(border.mean())
    if area.size == 0:
        return np.array([1.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0])
    aspect = float(np.mean(np.clip(hgt / wid, 0.1, 10.0)))
    size_cv = float(area.std() / area.mean())
    med_h = float(np.median(hgt))
    if area.size >= 3 and np.ptp(cx) > 0:
        a = np.stack([cx, np.ones_like(cx)], axis=1)
        coef, *_ = np.linalg.lstsq(a, cy, rcond=None)
        dev = float(np.sqrt(np.mean((cy - a @ coef) ** 2)) / med_h)
    else:
        dev = 1.0  # one or two blobs: no evidence of a text line
    # share of the foreground in components under a tenth of the largest: noise, broken strokes
    small = float(area[area < 0.1 * area.max()].sum() / area.sum())
    return np.array([aspect, size_cv, min(dev, 5.0), float(hgt.std() / med_h), fg, bd, np.log1p(area.size), small])


def clean(mask: np.ndarray) -> np.ndarray:
    """Remove non-text components by size and aspect ratio: specks (< 4 px), streaks (bbox aspect
    beyond 1:12 or 12:1) and background blobs touching the border and spanning > 80 % of the
    height or > 50 % of the width."""
    mask = np.asarray(mask, bool)
    lab, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return mask
    h, w = mask.shape
    drop = np.zeros(n + 1, bool)
    area = ndimage.sum_labels(np.ones_like(lab), lab, np.arange(1, n + 1))
    for i, s in enumerate(ndimage.find_objects(lab), start=1):
        bh, bw = s[0].stop - s[0].start, s[1].stop - s[1].start
        touches = s[0].start == 0 or s[1].start == 0 or s[0].stop == h or s[1].stop == w
        drop[i] = (
            area[i - 1] < _MIN_AREA or bw > 12 * bh or bh > 12 * bw or (touches and (bh > 0.8 * h or bw > 0.5 * w))
        )
    return mask & ~drop[lab]


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise CbmError(f"text binarization wants an (H, W, 3) colour image, got shape {image.shape}")
    if min(image.shape[:2]) < 8:
        raise CbmError(
            f"image of {image.shape[1]}x{image.shape[0]} pixels is too small for text binarization (min 8x8)"
        )
    return image


def to_float01(image: np.ndarray) -> np.ndarray:
    if image.dtype == np.uint8:
        return image.astype(np.float32) / 255.0
    if image.dtype == np.uint16:
        return image.astype(np.float32) / 65535.0
    return np.asarray(image, np.float32)


def stretch(c: np.ndarray) -> np.ndarray:
    """Map a component to 0-255 between its 0.5 and 99.5 percentiles (outliers clipped)."""
    lo, hi = np.percentile(c, [0.5, 99.5])
    # guard: a (near) constant component maps to mid-grey instead of dividing by zero
    return np.clip((c - lo) / (hi - lo), 0, 1) * 255.0 if hi > lo else np.full_like(c, 127.5)


#: mixtures the components are separated from: the stored sRGB values (as the thesis, where
#: multiplicative shadows are closer to additive) and linear radiance (where highlights and
#: reflections add exactly); the classifier chooses among the candidates of both
REPRESENTATIONS = ("srgb", "linear")


def components(
    image: np.ndarray, separation: str = "fastica", seed: int = 0, representations: tuple[str, ...] = REPRESENTATIONS
) -> np.ndarray:
    """Independent components of an (H, W, 3) image as (3 k, H, W) float 0-255 (thesis Fig. 4.5),
    three per representation in ``representations`` (``srgb``: stored values; ``linear``: decoded).

    ``separation`` is ``fastica`` (symmetric, g = tanh) or ``svd`` (second-order, :func:`ica.svd_bss`).
    """
    from cbm.fitting.core.colour import srgb_to_linear

    image = _check_image(image)
    f = to_float01(image)
    h, w, _ = f.shape
    out = []
    for rep in representations:
        v = srgb_to_linear(f) if rep == "linear" and image.dtype.kind in "ui" else f
        x = v.reshape(-1, 3).T.astype(np.float64)
        sep = ica.fastica(x, seed=seed) if separation == "fastica" else ica.svd_bss(x)
        out.extend(stretch(s).reshape(h, w) for s in sep.sources)
    return np.stack(out)


#: Gaussian blur (pixels) of a component before it is thresholded
SMOOTH_SIGMA = 0.8


def candidates(comps: np.ndarray) -> list[tuple[np.ndarray, int, Polarity]]:
    """Otsu masks of each (lightly blurred) component in both polarities: [(mask, component, polarity)]."""
    out = []
    for i, c in enumerate(comps):
        # a light blur first: separation amplifies the sensor and 8-bit noise of dark (shadowed) areas
        c = ndimage.gaussian_filter(c, SMOOTH_SIGMA)
        t = threshold.global_threshold(c, "otsu")
        for pol in Polarity:
            out.append((threshold.apply(c, t, pol), i, pol))
    return out


@dataclass(frozen=True)
class Choice:
    mask: np.ndarray  # cleaned text mask of the chosen candidate
    component: int
    polarity: Polarity
    scores: np.ndarray  # classifier score of every candidate, in candidates() order


def choose(comps: np.ndarray, classifier: TextClassifier | None = None) -> Choice:
    """Pick the candidate mask the classifier finds most text-like."""
    clf = default_classifier() if classifier is None else classifier
    cands = candidates(comps)
    s = clf.score(np.stack([cc_features(m) for m, _, _ in cands]))
    k = int(np.argmax(s))
    m, i, pol = cands[k]
    return Choice(clean(m), i, pol, s)


def _border_fraction(mask: np.ndarray) -> float:
    return float(np.concatenate([mask[0], mask[-1], mask[:, 0], mask[:, -1]]).mean())


def grey_polarity(g: np.ndarray) -> Polarity:
    """Text polarity of a grey image: Otsu splits it in two; the class covering more of the image
    border is background, so text is the other (one rule for all baselines)."""
    dark = threshold.apply(g, threshold.global_threshold(g, "otsu"), Polarity.DARK)
    return Polarity.DARK if _border_fraction(dark) <= 0.5 else Polarity.LIGHT


def baseline(image: np.ndarray, method: str) -> np.ndarray:
    g = threshold_grey(image)
    pol = grey_polarity(g)
    if method in ("otsu", "kittler"):
        return threshold.apply(g, threshold.global_threshold(g, method), pol)
    gf = threshold.flip_for_light_text(g, pol)
    t = threshold.niblack_threshold(gf) if method == "niblack" else threshold.sauvola_threshold(gf)
    return gf < t


def threshold_grey(image: np.ndarray) -> np.ndarray:
    """(H, W) 0-255 grey (BT.601 luma of the stored values) on which the baselines work."""
    image = _check_image(image)
    f = to_float01(image) * 255.0
    return f.astype(np.float64) @ np.array([0.299, 0.587, 0.114])


def to_png(mask: np.ndarray) -> np.ndarray:
    """Black text (0) on white (255), (H, W, 3) uint8."""
    g = np.where(np.asarray(mask, bool), 0, 255).astype(np.uint8)
    return np.repeat(g[:, :, None], 3, axis=2)
