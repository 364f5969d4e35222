"""Per-pixel linear least squares, vectorised over pixels.

Every pixel shares one design matrix A (N lights x M unknowns) but may have its own sample mask.
Pixels whose samples are all valid take one pseudo-inverse and one matrix product for all of them;
the rest use batched normal equations (one matrix product for all normal matrices, then a
Cholesky factorisation written out over the M x M entries, each an array over pixels), never a
Python loop over pixels.
"""

from __future__ import annotations

import numpy as np

# Relative Tikhonov term added to each pixel's normal matrix: far below the noise of any real
# fit, it only keeps the solve defined when a pixel's usable lights are (nearly) collinear.
_RIDGE = 1e-9


def masked_lstsq(
    A: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None, weights: np.ndarray | None = None
) -> np.ndarray:
    """Solve ``min_x sum_n w_pn (A_n . x_p - b_pn)^2`` for every pixel p.

    A : (N, M) design matrix shared by all pixels;  b : (N, P) samples.
    mask : (N, P) bool of usable samples (None: all);  weights : (N, P) non-negative (None: 1).
    A pixel with fewer usable samples than unknowns is fitted on all its samples instead, so it
    is still well defined (for clipped photos: at least as bright as the clipped values).
    Returns x : (P, M) float32.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float32)
    n, m = A.shape
    p = b.shape[1]
    plain = np.ones(p, dtype=bool)  # all samples usable, unweighted: the shared pseudo-inverse
    few = np.zeros(p, dtype=bool)
    if mask is not None and np.all(mask):
        mask = None  # the common case (no clipped samples): no per-pixel counts needed
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        counts = mask.sum(axis=0)
        few = counts < m  # too few usable samples: fitted on all of them (see docstring)
        plain = (counts == n) | few
    if weights is not None:
        plain &= (weights == 1.0).all(axis=0)

    def pinv(cols) -> np.ndarray:  # the shared pseudo-inverse applied to the columns ``cols`` of b
        return (np.linalg.pinv(A).astype(np.float32) @ b[:, cols]).T

    if plain.all():
        return pinv(slice(None)).copy()
    # Normal equations for the other pixels; when they are most of the tile, for all pixels (the
    # plain ones are overwritten below), which costs less than gathering the rest.
    rest = np.flatnonzero(~plain)
    cols = slice(None) if 2 * len(rest) > p else rest
    # float64 sums: a pixel with few usable lights has an ill-conditioned normal matrix, and
    # float32 rounding of its entries (1e-7) would move its solution by ~1e-3
    bc = b[:, cols]
    w = np.ones(bc.shape) if mask is None else mask[:, cols].astype(np.float64)
    if weights is not None:
        w *= weights[:, cols]
    w[:, few[cols]] = 1.0
    # normal matrices of all pixels as one matrix product (BLAS): (M*M, N) @ (N, P)
    outer = (A[:, :, None] * A[:, None, :]).reshape(n, m * m)
    x = np.empty((p, m), dtype=np.float32)
    x[cols] = cholesky_solve((outer.T @ w).reshape(m, m, -1), A.T @ (w * bc))
    if plain.any():
        x[plain] = pinv(plain)
    return x


def cholesky_solve(G: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve G_p x_p = rhs_p for symmetric positive semi-definite G : (M, M, P), rhs : (M, P).

    M is small (3 to 6), so the factorisation runs over the M x M entries, each step an array
    operation over all pixels (LAPACK's batched solve pays a call per pixel).  In float64, with
    the relative ridge ``_RIDGE`` on the diagonal.  Returns (P, M) float32.
    """
    m = G.shape[0]
    ridge = _RIDGE * np.einsum("iip->p", G) / m + 1e-30
    L = [[None] * m for _ in range(m)]
    for j in range(m):
        s = G[j, j] + ridge - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = np.sqrt(np.maximum(s, 1e-30))
        inv = 1.0 / L[j][j]
        for i in range(j + 1, m):
            L[i][j] = (G[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) * inv
    y = []
    for i in range(m):  # L y = rhs
        y.append((rhs[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * m
    out = np.empty((rhs.shape[1], m), np.float32)
    for i in reversed(range(m)):  # L^T x = y
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, m))) / L[i][i]
        out[:, i] = x[i]
    return out
