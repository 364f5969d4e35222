"""Order statistics over the first (lights) axis, by one sort.

numpy's percentile and median partition the data once per call and are slower than sorting along a
short axis (N lights ~ 30-100); sorting once also serves several percentiles.  Up to
:data:`NETWORK_MAX_LIGHTS` lights the sort is a sorting network run on blocks of pixels
(:func:`cbm.fitting.numerics.kernels.sort_columns`), faster than numpy's vectorised sort along either
axis.  With more lights the network's N log^2 N comparisons lose, and numpy sorts (measured:
docs/results.md, 'Choices in the code').
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from cbm.fitting.numerics import kernels

NETWORK_MAX_LIGHTS = 48


@lru_cache(maxsize=16)
def sorting_network(n: int) -> np.ndarray:
    """Batcher's odd-even merge sort network for ``n`` inputs, (C, 2) comparator pairs i < j.

    Built for the next power of two; comparators that touch an input >= n are dropped (those
    inputs stand for +inf, which no comparator moves), so it sorts any n.
    """
    size = 1
    while size < n:
        size *= 2
    pairs = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            j = k % p
            while j + k < size:
                for i in range(k):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p) and i + j + k < n:
                        pairs.append((i + j, i + j + k))
                j += 2 * k
            k //= 2
        p *= 2
    out = np.array(pairs, np.int64).reshape(-1, 2)
    out.setflags(write=False)
    return out


def sort_over_lights(a: np.ndarray) -> np.ndarray:
    """``a`` (N, ...) sorted over its first axis (possibly a strided view)."""
    n = a.shape[0]
    if n <= NETWORK_MAX_LIGHTS and a.dtype in (np.float32, np.float64):
        flat = np.ascontiguousarray(a).reshape(n, -1)
        return kernels.sort_columns(flat, sorting_network(n)).reshape(a.shape)
    s = np.ascontiguousarray(np.moveaxis(a, 0, -1))
    s.sort(axis=-1)
    return np.moveaxis(s, -1, 0)


def percentiles(a: np.ndarray, qs, presorted: bool = False) -> list[np.ndarray]:
    """The ``qs`` percentiles (0-100) of ``a`` (N, ...) over its first axis, each shaped ``a[0]``.
    ``presorted``: ``a`` is :func:`sort_over_lights` of the data already.

    Linear interpolation between order statistics, as numpy's default method: equal to
    ``np.percentile(a, q, axis=0)`` up to float rounding.
    """
    s = a if presorted else sort_over_lights(a)
    n = s.shape[0]
    out = []
    for q in np.atleast_1d(qs):
        pos = float(q) / 100.0 * (n - 1)
        lo = int(np.floor(pos))
        hi = min(lo + 1, n - 1)
        t = s.dtype.type(pos - lo)
        out.append(s[lo] if t == 0 or hi == lo else s[lo] + t * (s[hi] - s[lo]))
    return out


def median(a: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Median over axis 0 (``np.median(a, axis=0)``).

    ``valid`` (broadcastable to ``a``, e.g. (N, ...) against (N, ..., 3)): the median of the valid
    samples only (``np.nanmedian`` with the others as NaN), where a column has any; of all its
    samples where it has none.  The invalid samples sort last as +inf, and each column's middle
    order statistics are taken at its own count.
    """
    if valid is None or np.all(valid):
        return percentiles(a, [50])[0]
    valid = np.broadcast_to(valid, a.shape)
    count = valid.sum(axis=0)
    s = sort_over_lights(np.where(valid, a, np.inf).astype(a.dtype))
    none = count == 0
    c = np.where(none, a.shape[0], count)[None]
    lo = np.take_along_axis(s, (c - 1) // 2, axis=0)[0]
    hi = np.take_along_axis(s, c // 2, axis=0)[0]
    with np.errstate(invalid="ignore"):  # inf - inf in the columns without a valid sample, replaced below
        out = lo + (hi - lo) * s.dtype.type(0.5)
    if none.any():  # no valid sample: the median of them all
        out[none] = median(a[:, none])
    return out
