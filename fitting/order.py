"""Order statistics over the first (lights) axis, by one sort.

numpy's percentile and median partition the data once per call and are 5-6x slower than sorting
along a short axis (N lights ~ 30-100); sorting once also serves several percentiles.  The sort
runs with the lights on the last, contiguous axis, where numpy's vectorised sort works (2.6x
faster than sorting along the first axis, measured on 30 x 11264 float32, transposition included).
"""

from __future__ import annotations

import numpy as np


def sort_over_lights(a: np.ndarray) -> np.ndarray:
    """``a`` (N, ...) sorted over its first axis, returned with that axis last: (..., N)."""
    s = np.ascontiguousarray(np.moveaxis(a, 0, -1))
    s.sort(axis=-1)
    return s


def percentiles(a: np.ndarray, qs, presorted: bool = False) -> list[np.ndarray]:
    """The ``qs`` percentiles (0-100) of ``a`` (N, ...) over its first axis, each shaped ``a[0]``.
    ``presorted``: ``a`` is :func:`sort_over_lights` of the data already, (..., N).

    Linear interpolation between order statistics, as numpy's default method: equal to
    ``np.percentile(a, q, axis=0)`` up to float rounding.
    """
    s = a if presorted else sort_over_lights(a)
    n = s.shape[-1]
    out = []
    for q in np.atleast_1d(qs):
        pos = float(q) / 100.0 * (n - 1)
        lo = int(np.floor(pos))
        hi = min(lo + 1, n - 1)
        t = s.dtype.type(pos - lo)
        out.append(s[..., lo] if t == 0 or hi == lo else s[..., lo] + t * (s[..., hi] - s[..., lo]))
    return out


def median(a: np.ndarray) -> np.ndarray:
    """Median over axis 0 (``np.median(a, axis=0)``)."""
    return percentiles(a, [50])[0]
