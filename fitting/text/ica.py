"""Blind source separation: fixed-point ICA (FastICA) and an SVD/second-order alternative.

Model (thesis eq. 4.1-4.3): ``m`` observed mixtures are an instantaneous linear mixture of ``n``
sources,

::

    X = A S          X : (m, N) mixtures,  A : (m, n) mixing,  S : (n, N) sources

For a colour word image the mixtures are its R, G and B channels (m = n = 3, N pixels); for a
multi-light capture they are the grey photos (m = lights, reduced to n by PCA while whitening).

References
----------
A. Hyvarinen and E. Oja, "Independent component analysis: algorithms and applications",
Neural Networks 13(4-5):411-430, 2000. https://doi.org/10.1016/S0893-6080(00)00026-5
A. Belouchrani et al. / L. Tong et al. (AMUSE), and R. Szupiluk and A. Cichocki, "Blind signal
separation using second order statistics", Proc. SPETO 2001 (thesis ref. [61]).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from cbm.fitting.core.errors import CbmError

#: relative eigenvalue below which a whitened direction is treated as absent (rank-deficient mixtures)
_RANK_TOL = 1e-10


class Variant(str, enum.Enum):
    SYMMETRIC = "symmetric"
    DEFLATION = "deflation"


@dataclass(frozen=True)
class Separation:
    """Result of a separation.

    ``sources`` (n, N) float64, zero mean, unit variance; ``mixing`` (m, n) and ``unmixing`` (n, m)
    act on the *centred* mixtures: ``sources = unmixing @ (X - mean[:, None])`` and
    ``X ~= mixing @ sources + mean[:, None]``.
    """

    sources: np.ndarray
    mixing: np.ndarray
    unmixing: np.ndarray
    mean: np.ndarray
    n_iter: int
    converged: bool


def _as_mixtures(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise CbmError(f"ICA wants a (mixtures, samples) array, got shape {x.shape}")
    if x.shape[0] < 1 or x.shape[1] < 2:
        raise CbmError(f"ICA needs at least one mixture of two samples, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise CbmError("ICA input holds NaN or infinite values; mask or repair them first")
    return x


def whiten(x: np.ndarray, n_components: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre and whiten by PCA, computed as the SVD of the centred data.

    ::

        Xc = X - mean                       (m, N)
        Xc = U diag(s) V^T                  (thin SVD)
        K  = sqrt(N) diag(1/s) U^T          (n, m), first n singular vectors
        Z  = K Xc = sqrt(N) V^T             E{Z Z^T} = I

    Returns ``(Z, K, K_pinv, mean)`` with ``K_pinv = U diag(s) / sqrt(N)`` (m, n) the de-whitening.
    Directions with singular value below ``_RANK_TOL`` times the largest are dropped (a constant or
    duplicated channel carries no independent source), so ``n`` may be smaller than asked.
    """
    x = _as_mixtures(x)
    m, n_samples = x.shape
    mean = x.mean(axis=1)
    xc = x - mean[:, None]
    u, s, _ = np.linalg.svd(xc, full_matrices=False)
    n = m if n_components is None else int(n_components)
    if not 1 <= n <= m:
        raise CbmError(f"n_components={n_components}: must be between 1 and the number of mixtures ({m})")
    keep = int(np.sum(s > _RANK_TOL * max(s[0], np.finfo(float).tiny)))
    n = min(n, keep)
    if n == 0:
        raise CbmError("ICA input is constant: every mixture has zero variance, there is nothing to separate")
    u, s = u[:, :n], s[:n]
    k = (np.sqrt(n_samples) / s)[:, None] * u.T
    k_pinv = u * (s / np.sqrt(n_samples))[None, :]
    return k @ xc, k, k_pinv, mean


def _sym_decorrelate(w: np.ndarray) -> np.ndarray:
    """``W <- (W W^T)^(-1/2) W`` (symmetric orthogonalisation, Hyvarinen & Oja 2000 eq. 45)."""
    d, e = np.linalg.eigh(w @ w.T)
    # clip: W W^T is positive definite in exact arithmetic; rounding can push a tiny eigenvalue below 0
    d = np.clip(d, np.finfo(float).tiny, None)
    return (e * (1.0 / np.sqrt(d))[None, :]) @ e.T @ w


def fastica(
    x: np.ndarray,
    n_components: int | None = None,
    variant: Variant | str = Variant.SYMMETRIC,
    max_iter: int = 200,
    tol: float = 1e-6,
    seed: int = 0,
) -> Separation:
    """Fixed-point ICA with the ``g = tanh`` non-linearity (thesis Algorithm 2).

    After centring and whitening (:func:`whiten`), each unmixing row ``w`` is updated by the
    fixed-point rule of Hyvarinen & Oja (2000), eq. 40,

    ::

        w+ = E{ z g(w^T z) } - E{ g'(w^T z) } w,     g(u) = tanh(u),  g'(u) = 1 - tanh(u)^2
        w  = w+ / ||w+||

    then decorrelated: all rows at once, ``W = (W W^T)^(-1/2) W`` (``symmetric``), or one row at a
    time by Gram-Schmidt against the rows already found, ``w -= sum_j (w^T w_j) w_j`` (``deflation``,
    eq. 41-43). Convergence: ``max_i (1 - |w_i,new . w_i,old|) < tol`` (the direction stops moving;
    its sign may flip). Initial ``W`` is a seeded standard normal matrix.

    ``x`` : (m, N) mixtures. Returns a :class:`Separation` whose sources have unit variance; their
    order, sign and scale are arbitrary, as in any ICA.
    """
    variant = Variant(variant)
    if max_iter < 1 or not tol > 0:
        raise CbmError(f"max_iter={max_iter}, tol={tol}: need at least one iteration and a positive tolerance")
    z, k, k_pinv, mean = whiten(x, n_components)
    n, n_samples = z.shape
    rng = np.random.default_rng(seed)
    w0 = rng.standard_normal((n, n))
    n_iter, converged = 0, False

    def update(w: np.ndarray) -> np.ndarray:
        # w: (r, n) rows; vectorised expectations over all samples
        y = np.tanh(w @ z)  # (r, N)
        return (y @ z.T) / n_samples - (1.0 - y * y).mean(axis=1)[:, None] * w

    if variant is Variant.SYMMETRIC:
        w = _sym_decorrelate(w0)
        for n_iter in range(1, max_iter + 1):  # noqa: B007 (read after the loop: iterations taken)
            w_new = _sym_decorrelate(update(w))
            lim = np.max(1.0 - np.abs(np.sum(w_new * w, axis=1)))
            w = w_new
            if lim < tol:
                converged = True
                break
    else:
        w = np.zeros((n, n))
        converged = True
        for i in range(n):
            wi = w0[i] / np.linalg.norm(w0[i])
            ok = False
            for it in range(1, max_iter + 1):  # noqa: B007 (read after the loop)
                wn = update(wi[None, :])[0]
                wn -= w[:i].T @ (w[:i] @ wn)  # Gram-Schmidt against found rows
                wn /= np.linalg.norm(wn)
                lim = 1.0 - abs(float(wn @ wi))
                wi = wn
                if lim < tol:
                    ok = True
                    break
            n_iter = max(n_iter, it)
            converged &= ok
            w[i] = wi
    unmixing = w @ k
    mixing = k_pinv @ w.T  # W orthogonal: (W K)^+ = K^+ W^T
    sources = w @ z
    return Separation(sources, mixing, unmixing, mean, n_iter, converged)


def svd_bss(x: np.ndarray, n_components: int | None = None, lag: int = 1) -> Separation:
    """Second-order blind source separation by SVD (AMUSE; the alternative named in thesis §4.2.1).

    Whiten by SVD exactly as :func:`whiten` (PCA: decorrelates and equalises variance but leaves an
    unknown rotation). The rotation is then fixed by the eigenvectors of the symmetrised lagged
    covariance of the whitened data, which is diagonal for sources that are uncorrelated at lag
    ``tau`` and whose lagged autocorrelations differ:

    ::

        R_tau = (Z[:, :-tau] Z[:, tau:]^T + transpose) / (2 (N - tau))
        R_tau = Q diag(l) Q^T                      (symmetric eigen-decomposition)
        S     = Q^T Z,   unmixing = Q^T K

    For images flattened row by row, ``lag=1`` compares each pixel with its right neighbour, so the
    separation uses spatial smoothness instead of non-Gaussianity. No iteration; deterministic.
    """
    z, k, k_pinv, mean = whiten(x, n_components)
    n_samples = z.shape[1]
    if not 1 <= lag < n_samples:
        raise CbmError(f"lag={lag}: must be between 1 and the number of samples - 1")
    c = z[:, :-lag] @ z[:, lag:].T / (n_samples - lag)
    _, q = np.linalg.eigh(0.5 * (c + c.T))
    q = q[:, ::-1]
    return Separation(q.T @ z, k_pinv @ q, q.T @ k, mean, 1, True)


def match_sources(estimated: np.ndarray, true: np.ndarray) -> np.ndarray:
    """|correlation| of each true source with its best-matching estimated one (order, sign and scale
    free; greedy assignment). ``estimated`` (n, N), ``true`` (n, N) -> (n,)."""
    c = np.abs(np.corrcoef(true, estimated)[: len(true), len(true) :])
    out = np.zeros(len(true))
    for _ in range(len(true)):
        i, j = np.unravel_index(np.argmax(c), c.shape)
        out[i] = c[i, j]
        c[i, :] = -1.0
        c[:, j] = -1.0
    return out
