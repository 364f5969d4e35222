"""Order statistics over the first (lights) axis, by one sort.

numpy's percentile and median partition the data once per call and are 5-6x slower than sorting
along a short first axis (N lights ~ 30-100); sorting once also serves several percentiles.
"""

from __future__ import annotations

import numpy as np


def percentiles(a: np.ndarray, qs, presorted: bool = False) -> list[np.ndarray]:
    """The ``qs`` percentiles (0-100) of ``a`` over axis 0, each shaped like ``a[0]``.

    Linear interpolation between order statistics, as numpy's default method: equal to
    ``np.percentile(a, q, axis=0)`` up to float rounding.
    """
    s = a if presorted else np.sort(a, axis=0)
    n = s.shape[0]
    out = []
    for q in np.atleast_1d(qs):
        pos = float(q) / 100.0 * (n - 1)
        lo = int(np.floor(pos))
        hi = min(lo + 1, n - 1)
        t = s.dtype.type(pos - lo)
        out.append(s[lo] if t == 0 or hi == lo else s[lo] + t * (s[hi] - s[lo]))
    return out


def median(a: np.ndarray) -> np.ndarray:
    """Median over axis 0 (``np.median(a, axis=0)``)."""
    return percentiles(a, [50])[0]
