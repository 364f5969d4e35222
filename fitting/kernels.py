"""Compiled per-pixel kernels shared by the fits (numba); the CBM's own are in
:mod:`fitting.cbm.kernels`.

numba compiles each kernel on its first call and caches the machine code beside the source (or
in the user's cache when that is read-only): the first fit after an install or an upgrade takes
~10 s longer.  Kernels release the GIL, so the fits' thread pool runs them on every core.
"""

from __future__ import annotations

import numba as nb
import numpy as np

JIT = dict(nogil=True, cache=True, error_model="numpy")


@nb.njit(**JIT)
def chroma_sums(rgb, lum, mask, with_squares):
    """Per pixel, over the samples flagged ``mask``: sum f x (P, 3), sum f^2 (P,) and, if
    ``with_squares``, sum x^2 (P, 3), for rgb (N, P, 3) float32 x and lum (N, P) float32 f;
    mask (N, P) uint8.  Sums in float32, over lights in order."""
    n, p = lum.shape
    num = np.zeros((p, 3), np.float32)
    den = np.zeros(p, np.float32)
    sxx = np.zeros((p, 3), np.float32)
    for k in range(n):
        fk, mk, xk = lum[k], mask[k], rgb[k]
        for j in range(p):
            w = fk[j] * np.float32(mk[j])
            den[j] += w * fk[j]
            num[j, 0] += w * xk[j, 0]
            num[j, 1] += w * xk[j, 1]
            num[j, 2] += w * xk[j, 2]
        if with_squares:
            for j in range(p):
                m = np.float32(mk[j])
                sxx[j, 0] += m * xk[j, 0] * xk[j, 0]
                sxx[j, 1] += m * xk[j, 1] * xk[j, 1]
                sxx[j, 2] += m * xk[j, 2] * xk[j, 2]
    return num, den, sxx
