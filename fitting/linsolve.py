"""Per-pixel linear least squares, vectorised over pixels.

Every pixel shares one design matrix A (N lights x M unknowns) but may have its own sample mask.
Pixels whose samples are all valid take one pseudo-inverse and one matrix product for all of them;
the rest use batched normal equations (einsum + batched solve), never a Python loop over pixels.
"""

from __future__ import annotations

import numpy as np

# Relative Tikhonov term added to each pixel's normal matrix: far below the noise of any real
# fit, it only keeps the batched solve defined when lights are (nearly) collinear.
_RIDGE = 1e-9


def masked_lstsq(A: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None,
                 weights: np.ndarray | None = None) -> np.ndarray:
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
    plain = np.ones(p, dtype=bool)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        counts = mask.sum(axis=0)
        # too few usable samples: fall back to all of them (see docstring)
        plain = (counts == n) | (counts < m)
    if weights is not None:
        plain &= (weights == 1.0).all(axis=0)
    x = np.empty((p, m), dtype=np.float32)
    if plain.any():
        pinv = np.linalg.pinv(A).astype(np.float32)
        x[plain] = (pinv @ b[:, plain]).T
    rest = ~plain
    if rest.any():
        wr = np.ones((n, int(rest.sum())))
        if mask is not None:
            wr = wr * mask[:, rest]
        if weights is not None:
            wr = wr * weights[:, rest]
        # normal matrices of all pixels as one matrix product (BLAS): (M*M, N) @ (N, P)
        outer = (A[:, :, None] * A[:, None, :]).reshape(n, m * m)
        G = (outer.T @ wr).T.reshape(-1, m, m)
        rhs = (A.T @ (wr * b[:, rest])).T
        scale = np.trace(G, axis1=1, axis2=2) / m
        G += (_RIDGE * scale + 1e-30)[:, None, None] * np.eye(m)
        x[rest] = np.linalg.solve(G, rhs[..., None])[..., 0]
    return x
