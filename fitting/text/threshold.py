"""Thresholds for text binarization: global (Otsu, from :mod:`cbm.fitting.numerics.thresholds`, and
Kittler-Illingworth) on a histogram, local (Niblack, Sauvola) from box-filtered mean and standard deviation.

Conventions: images are (H, W) float in grey levels (0-255 for the baselines); a histogram has one
count per bin of width 1 over ``[lo, lo + bins)``. A histogram threshold ``t`` (a bin index) puts
bins ``0..t`` in class 1 (dark) and ``t+1..`` in class 2 (light). Masks are ``True`` on text.
``Polarity.DARK`` means text darker than its background, ``LIGHT`` lighter.

References
----------
N. Otsu, "A threshold selection method from gray-level histograms", IEEE SMC 9(1):62-66, 1979.
https://doi.org/10.1109/TSMC.1979.4310076
J. Kittler and J. Illingworth, "Minimum error thresholding", Pattern Recognition 19(1):41-47, 1986.
https://doi.org/10.1016/0031-3203(86)90030-0
W. Niblack, An Introduction to Digital Image Processing, Prentice Hall, 1986.
J. Sauvola and M. Pietikainen, "Adaptive document image binarization", Pattern Recognition
33(2):225-236, 2000. https://doi.org/10.1016/S0031-3203(99)00055-2
"""

from __future__ import annotations

import enum

import numpy as np
from scipy import ndimage

from cbm.fitting.core.errors import CbmError
from cbm.fitting.numerics.thresholds import class_moments, otsu_threshold


class Polarity(str, enum.Enum):
    DARK = "dark"
    LIGHT = "light"


def kittler_threshold(hist: np.ndarray) -> int:
    """Kittler-Illingworth minimum error threshold: the split minimising

    ::

        J(T) = 1 + 2 [P1 ln s1 + P2 ln s2] - 2 [P1 ln P1 + P2 ln P2]

    (``P_i`` class probabilities, ``s_i`` class standard deviations), the cost of classifying with two
    fitted Gaussians. Splits where a class is empty or has zero variance are not allowed; if no split
    qualifies (two or fewer occupied bins) Otsu's threshold is returned.
    """
    w1, w2, _, _, v1, v2, total = class_moments(hist)
    if total <= 0:
        raise CbmError("Kittler threshold of an empty histogram (no pixels)")
    p1, p2 = w1 / total, w2 / total
    ok = (w1 > 0) & (w2 > 0) & (v1 > 1e-12) & (v2 > 1e-12)
    if not ok.any():
        return otsu_threshold(hist)
    with np.errstate(invalid="ignore", divide="ignore"):
        # logs only evaluated where ok: p_i > 0 and v_i > 0
        j = 1 + (p1 * np.log(v1) + p2 * np.log(v2)) - 2 * (p1 * np.log(p1) + p2 * np.log(p2))
    return int(np.argmin(np.where(ok, j, np.inf)))


def histogram(img: np.ndarray, bins: int = 256) -> tuple[np.ndarray, float, float]:
    """Histogram of ``img`` over its own range in ``bins`` bins -> (counts, lo, bin width)."""
    v = np.asarray(img, dtype=np.float64).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)):
        raise CbmError("cannot threshold an empty image or one holding NaN/infinite values")
    lo, hi = float(v.min()), float(v.max())
    width = (hi - lo) / bins if hi > lo else 1.0
    idx = np.clip(((v - lo) / width).astype(np.int64), 0, bins - 1)
    return np.bincount(idx, minlength=bins).astype(np.float64), lo, width


def global_threshold(img: np.ndarray, method: str = "otsu", bins: int = 256) -> float:
    """Grey value ``T`` such that class 1 is ``img < T``; ``method`` is ``otsu`` or ``kittler``."""
    hist, lo, width = histogram(img, bins)
    t = {"otsu": otsu_threshold, "kittler": kittler_threshold}[method](hist)
    return lo + (t + 1) * width


def apply(img: np.ndarray, thresh: np.ndarray | float, polarity: Polarity | str) -> np.ndarray:
    """Text mask: ``img < T`` for dark text, ``img >= T`` for light text."""
    img = np.asarray(img)
    return img < thresh if Polarity(polarity) is Polarity.DARK else img >= thresh


def local_mean_std(img: np.ndarray, window: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation over a ``window`` x ``window`` box around each pixel (edges
    mirrored, ``scipy.ndimage`` 'reflect' = half-sample symmetric), from two box filters:

    ::

        m = box(I),   s = sqrt(max(box(I^2) - m^2, 0))
    """
    if window < 1 or window % 2 == 0:
        raise CbmError(f"window {window}: must be a positive odd number of pixels")
    f = np.asarray(img, dtype=np.float64)
    m = ndimage.uniform_filter(f, window, mode="reflect")
    m2 = ndimage.uniform_filter(f * f, window, mode="reflect")
    # clip: E[I^2] - E[I]^2 >= 0 in exact arithmetic; cancellation can make it slightly negative
    return m, np.sqrt(np.clip(m2 - m * m, 0.0, None))


def niblack_threshold(img: np.ndarray, window: int = 15, k: float = -0.2) -> np.ndarray:
    """Niblack's local threshold ``T = m + k s`` (k = -0.2 for dark text)."""
    m, s = local_mean_std(img, window)
    return m + k * s


def sauvola_threshold(img: np.ndarray, window: int = 15, k: float = 0.5, r: float = 128.0) -> np.ndarray:
    """Sauvola's local threshold ``T = m (1 + k (s / R - 1))`` (k = 0.5, R = 128 for 8-bit grey)."""
    m, s = local_mean_std(img, window)
    return m * (1.0 + k * (s / r - 1.0))


def flip_for_light_text(img: np.ndarray, polarity: Polarity | str) -> np.ndarray:
    """Local thresholds are defined for dark text; light text is thresholded on ``255 - img``."""
    return (
        np.asarray(img, dtype=np.float64)
        if Polarity(polarity) is Polarity.DARK
        else 255.0 - np.asarray(img, dtype=np.float64)
    )
