"""Compiled per-pixel kernels shared by the fits (numba); the CBM's own are in
:mod:`cbm.fitting.models.cbm.kernels`.

numba compiles each kernel on its first call and caches the machine code (see :func:`jit`): the
first fit after an install or an upgrade takes seconds longer (docs/results.md, 'Choices in the
code').  Kernels release the GIL, so the fits' thread pool runs them on every core.  Flags (bool
arrays) reach the kernels as uint8 views (:func:`flags`).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from contextlib import contextmanager

import numba as nb
import numpy as np
from numba.core import event

_OPTIONS = dict(nogil=True, error_model="numpy")


def jit(fn):
    """``numba.njit`` for the fits' kernels: no GIL, numpy's error model, machine code cached on disk.

    numba caches beside the source, else in the user's cache folder; where neither is writable (a
    read-only install and home: containers, build sandboxes) it would fail at import, so the cache
    goes to the temporary folder, and without one the kernel compiles in every process.
    """
    try:
        return nb.njit(cache=True, **_OPTIONS)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        pass
    nb.config.CACHE_DIR = os.path.join(tempfile.gettempdir(), "cbm-numba-cache")
    try:
        return nb.njit(cache=True, **_OPTIONS)(fn)
    except RuntimeError:
        return nb.njit(**_OPTIONS)(fn)


def flags(a: np.ndarray) -> np.ndarray:
    """A bool array as the kernels take flags: C-contiguous, viewed as uint8 (no copy when it is
    contiguous already)."""
    return np.ascontiguousarray(a, dtype=bool).view(np.uint8)


class _CompileNotice(event.Listener):
    """Says once, on stderr, that kernels are being compiled (the bar would stand still)."""

    def __init__(self):
        self._said = False
        self._lock = threading.Lock()

    def on_start(self, ev) -> None:
        with self._lock:
            if not self._said:
                self._said = True
                sys.stderr.write("\ncompiling the fit kernels: once after an install, about 10 s\n")
                sys.stderr.flush()

    def on_end(self, ev) -> None:
        pass


@contextmanager
def compile_notice(enabled: bool):
    """Within the block, a one-line notice when numba compiles a kernel (not when it loads one from
    its cache), if ``enabled``."""
    if not enabled:
        yield
        return
    with event.install_listener("numba:compile", _CompileNotice()):
        yield


@nb.njit(inline="always")
def chroma_add(num, den, f, m, x):
    """Add one light's samples to the chroma sums: num (P, 3) += w f x and den (P,) += w f^2,
    with w = m (P,) uint8 usable flags, f (P,) float32 luminance, x (P, 3) float32 colour."""
    for j in range(f.shape[0]):
        w = f[j] * np.float32(m[j])
        den[j] += w * f[j]
        num[j, 0] += w * x[j, 0]
        num[j, 1] += w * x[j, 1]
        num[j, 2] += w * x[j, 2]


@nb.njit(inline="always")
def chroma_of(num, den):
    """Least-squares chroma (P, 3) = num / den; grey (1, 1, 1) where den is ~0 (a pixel black
    under every usable light has no defined chroma)."""
    out = np.ones(num.shape, np.float32)
    for j in range(den.shape[0]):
        if den[j] > 1e-12:
            for c in range(3):
                out[j, c] = num[j, c] / den[j]
    return out


#: pixels a block of :func:`sort_columns` (the block's samples stay in the L1 cache)
SORT_BLOCK = 256


@jit
def sort_columns(a, comparators):
    """Each column of a (N, M) sorted ascending, by the sorting network ``comparators`` (C, 2)
    (pairs i < j: the smaller value to i): the same network for every column, so each comparator
    is a min and a max over a block of columns (vectorised)."""
    n, m = a.shape
    out = np.empty_like(a)
    buf = np.empty((n, SORT_BLOCK), a.dtype)
    for j0 in range(0, m, SORT_BLOCK):
        j1 = min(j0 + SORT_BLOCK, m)
        b = j1 - j0
        for k in range(n):
            bk, ak = buf[k], a[k, j0:j1]
            for j in range(b):
                bk[j] = ak[j]
        for c in range(comparators.shape[0]):
            x, y = buf[comparators[c, 0]], buf[comparators[c, 1]]
            for j in range(b):
                lo, hi = min(x[j], y[j]), max(x[j], y[j])
                x[j], y[j] = lo, hi
        for k in range(n):
            bk, ok = buf[k], out[k, j0:j1]
            for j in range(b):
                ok[j] = bk[j]
    return out
