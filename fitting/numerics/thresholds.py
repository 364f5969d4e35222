"""Histogram thresholds shared by the CBM's shadow masks and the text binarization: Otsu's split.

A histogram threshold ``t`` (a bin index) puts bins ``0..t`` in class 1 and ``t+1..`` in class 2.

References
----------
N. Otsu, "A threshold selection method from gray-level histograms", IEEE SMC 9(1):62-66, 1979.
https://doi.org/10.1109/TSMC.1979.4310076
"""

from __future__ import annotations

import numpy as np

from cbm.fitting.core.errors import CbmError


def class_moments(hist: np.ndarray) -> tuple[np.ndarray, ...]:
    """Cumulative weights, means and variances of both classes for every split ``t``."""
    h = np.asarray(hist, dtype=np.float64)
    if h.ndim != 1 or h.size < 2 or np.any(h < 0) or not np.all(np.isfinite(h)):
        raise CbmError("a threshold histogram must be 1-D, of at least 2 bins, finite and non-negative")
    i = np.arange(h.size, dtype=np.float64)
    w1 = np.cumsum(h)[:-1]
    s1 = np.cumsum(h * i)[:-1]
    q1 = np.cumsum(h * i * i)[:-1]
    total, stotal, qtotal = h.sum(), (h * i).sum(), (h * i * i).sum()
    w2, s2, q2 = total - w1, stotal - s1, qtotal - q1
    with np.errstate(invalid="ignore", divide="ignore"):
        m1, m2 = s1 / w1, s2 / w2
        v1, v2 = q1 / w1 - m1**2, q2 / w2 - m2**2
    return w1, w2, m1, m2, v1, v2, total


def otsu_threshold(hist: np.ndarray, allowed: np.ndarray | None = None) -> int:
    """Otsu's threshold: the split maximising the between-class variance (thesis eq. 4.4)

    ::

        sigma_B^2(T) = alpha_1(T) alpha_2(T) [mu_1(T) - mu_2(T)]^2

    with ``alpha_i`` the pixel counts and ``mu_i`` the means of both classes. All splits evaluated at
    once from cumulative sums; a split leaving a class empty scores 0. Ties: the first maximum.
    ``allowed``: optional (bins - 1,) bool, the splits that may be chosen (the first split if none is).
    """
    w1, w2, m1, m2, *_, total = class_moments(hist)
    if total <= 0:
        raise CbmError("Otsu threshold of an empty histogram (no pixels)")
    score = np.where((w1 > 0) & (w2 > 0), w1 * w2 * np.nan_to_num(m1 - m2) ** 2, 0.0)
    if allowed is not None:
        score = np.where(allowed, score, -1.0)
    return int(np.argmax(score))
