"""Compiled per-pixel kernels of the CBM fit (numba).

Longer than 500 lines on purpose: numba compiles and caches a module's kernels together, and the
fit's kernels call one another (one cache, one compile notice).

The CBM solves about a dozen small systems per pixel where PTM solves one.  As numpy array
operations each step is several passes over a tile's (N lights, P pixels) samples, each with its
own temporary.  These kernels fuse the passes: they work through the pixels in blocks of
``BLOCK`` (so every per-pixel accumulator stays in the L1 cache), with loops over lights outside
and over the block's pixels inside (contiguous, so LLVM vectorises them across pixels), and they
release the GIL, so the fit's thread pool runs them on every core.

Array conventions: samples (N, P) float32 and flags (N, P) uint8 (views of bool arrays),
C-contiguous; designs (N, M) float64; per-pixel results (P, M) float32.  Normal equations are
summed and solved in float64, with the relative ridge of :func:`cbm.fitting.numerics.linsolve.cholesky_solve`
(here written out per pixel); a pixel with fewer usable samples than unknowns is fitted on all
its samples, as :func:`cbm.fitting.numerics.linsolve.masked_lstsq` does.  The wrappers in :mod:`.terms` and
:mod:`.shadows` give the same results as the numpy code these kernels replaced, within float32
rounding (checked channel by channel on the bench and simulated captures).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from cbm.fitting.numerics.kernels import chroma_add, chroma_of, jit
from cbm.fitting.numerics.linsolve import _RIDGE

BLOCK = 256  # pixels a block: 9 float64 accumulators x 256 = 18 KB


@nb.njit(inline="always")
def _solve3(g00, g01, g02, g11, g12, g22, r0, r1, r2):
    """Cholesky solve of one symmetric 3x3 system, with the relative ridge."""
    ridge = _RIDGE * (g00 + g11 + g22) / 3.0 + 1e-30
    l00 = np.sqrt(max(g00 + ridge, 1e-30))
    l10 = g01 / l00
    l20 = g02 / l00
    l11 = np.sqrt(max(g11 + ridge - l10 * l10, 1e-30))
    l21 = (g12 - l20 * l10) / l11
    l22 = np.sqrt(max(g22 + ridge - l20 * l20 - l21 * l21, 1e-30))
    y0 = r0 / l00
    y1 = (r1 - l10 * y0) / l11
    y2 = (r2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return x0, x1, x2


@nb.njit(inline="always")
def _fit3_block(A, y, use, j0, j1, G, cnt, x):
    """Least squares over the samples flagged ``use`` (N, P) uint8 of pixels [j0, j1), for the
    3-column design A: x[:, j - j0] = (x0, x1, x2).  G (9, BLOCK) and cnt (BLOCK,) int32 are
    scratch.  (Inside the kernels flags are uint8 and rows are taken as 1-D slices: integer
    arithmetic and unit-stride loops vectorise, where short-circuit ``and``/``or`` on bools and
    2-D indexing would not.)"""
    n = y.shape[0]
    b = j1 - j0
    c = cnt[:b]
    c[:] = 0
    for k in range(n):
        uk = use[k, j0:j1]
        for j in range(b):
            c[j] += uk[j]
    for j in range(b):
        c[j] = c[j] < 3  # now: 1 where the pixel is fitted on all its samples
    g0, g1, g2, g3, g4, g5, g6, g7, g8 = (
        G[0, :b],
        G[1, :b],
        G[2, :b],
        G[3, :b],
        G[4, :b],
        G[5, :b],
        G[6, :b],
        G[7, :b],
        G[8, :b],
    )
    G[:, :b] = 0.0
    for k in range(n):
        a0, a1, a2 = A[k, 0], A[k, 1], A[k, 2]
        c00, c01, c02, c11, c12, c22 = a0 * a0, a0 * a1, a0 * a2, a1 * a1, a1 * a2, a2 * a2
        uk = use[k, j0:j1]
        yk = y[k, j0:j1]
        for j in range(b):
            w = np.float64(uk[j] | c[j])
            v = w * yk[j]
            g0[j] += w * c00
            g1[j] += w * c01
            g2[j] += w * c02
            g3[j] += w * c11
            g4[j] += w * c12
            g5[j] += w * c22
            g6[j] += a0 * v
            g7[j] += a1 * v
            g8[j] += a2 * v
    x0, x1, x2 = x[0, :b], x[1, :b], x[2, :b]
    for j in range(b):
        x0[j], x1[j], x2[j] = _solve3(g0[j], g1[j], g2[j], g3[j], g4[j], g5[j], g6[j], g7[j], g8[j])


@jit
def relative_statistic(dl, lo, hi, A, grazing_fraction):
    """The relative shadow rule's statistic (N, P): each sample over its pixel's unshadowed
    Lambertian expectation, the fit rho (n . l) to the samples between the pixel's ``lo`` and
    ``hi`` (P,) levels, clamped at 0; 0 where the expectation is below ``grazing_fraction`` of
    the pixel's largest (attached shadow).  A : (N, 3) unit light vectors."""
    n, p = dl.shape
    out = np.empty((n, p), np.float32)
    A32 = A.astype(np.float32)
    G = np.empty((9, BLOCK))
    cnt = np.empty(BLOCK, np.int32)
    x = np.empty((3, BLOCK))
    top = np.empty(BLOCK, np.float32)
    use = np.empty((n, p), np.uint8)
    for k in range(n):
        dk, uk = dl[k], use[k]
        for j in range(p):
            uk[j] = (dk[j] >= lo[j]) & (dk[j] <= hi[j])
    zero, tiny = np.float32(0.0), np.float32(1e-6)
    for j0 in range(0, p, BLOCK):
        j1 = min(j0 + BLOCK, p)
        b = j1 - j0
        _fit3_block(A, dl, use, j0, j1, G, cnt, x)
        x0, x1, x2 = x[0, :b].astype(np.float32), x[1, :b].astype(np.float32), x[2, :b].astype(np.float32)
        t = top[:b]
        t[:] = 0.0
        for k in range(n):  # the expectation, kept in out for now, and its maximum over lights
            a0, a1, a2 = A32[k, 0], A32[k, 1], A32[k, 2]
            ok = out[k, j0:j1]
            for j in range(b):
                e = max(a0 * x0[j] + a1 * x1[j] + a2 * x2[j], zero)
                ok[j] = e
                t[j] = max(t[j], e)
        for k in range(n):
            ok, dk = out[k, j0:j1], dl[k, j0:j1]
            for j in range(b):
                e = ok[j]
                ok[j] = zero if e < grazing_fraction * t[j] else dk[j] / max(e, tiny)
    return out


@jit
def fit_direct(dl, usable, A, level, flag_sigmas, min_fraction, rounds):
    """The direct term with its specular flags (see :func:`cbm.fitting.models.cbm.terms.fit_direct`).

    usable : (N, P) uint8.  Returns coefficients (P, 3) float32, flags (N, P) uint8 and the
    residual scale sigma (P,) float32."""
    n, p = dl.shape
    coeffs = np.empty((p, 3), np.float32)
    spec = np.zeros((n, p), np.uint8)
    sigma = np.empty(p, np.float32)
    A32 = A.astype(np.float32)
    G = np.empty((9, BLOCK))
    cnt = np.empty(BLOCK, np.int32)
    x = np.empty((3, BLOCK))
    xs = np.empty((3, BLOCK), np.float32)
    resid = np.empty((n, BLOCK), np.float32)
    keep = np.empty((n, p), np.uint8)
    s_abs = np.empty(BLOCK, np.float32)
    n_keep = np.empty(BLOCK, np.int32)
    changed = np.empty(BLOCK, np.uint8)
    bar = np.empty(BLOCK, np.float32)
    for j0 in range(0, p, BLOCK):
        j1 = min(j0 + BLOCK, p)
        b = j1 - j0
        _fit3_block(A, dl, usable, j0, j1, G, cnt, x)
        x0, x1, x2 = xs[0, :b], xs[1, :b], xs[2, :b]
        for j in range(b):
            x0[j], x1[j], x2[j] = np.float32(x[0, j]), np.float32(x[1, j]), np.float32(x[2, j])
        sb, lb = sigma[j0:j1], level[j0:j1]
        for _ in range(rounds):
            s_abs[:b] = 0.0
            n_keep[:b] = 0
            for k in range(n):
                a0, a1, a2 = A32[k, 0], A32[k, 1], A32[k, 2]
                dk, uk, sk, rk = dl[k, j0:j1], usable[k, j0:j1], spec[k, j0:j1], resid[k, :b]
                for j in range(b):
                    r = dk[j] - (a0 * x0[j] + a1 * x1[j] + a2 * x2[j])
                    rk[j] = r
                    kept = uk[j] & (1 - sk[j])
                    s_abs[j] += abs(r) * np.float32(kept)
                    n_keep[j] += kept
            # robust-enough scale: mean absolute residual of the kept samples x1.25 (Gaussian MAD ratio)
            for j in range(b):
                sb[j] = np.float32(1.25) * s_abs[j] / np.float32(max(n_keep[j], 1))
                bar[j] = max(flag_sigmas * sb[j], min_fraction * lb[j])
                changed[j] = 0
            for k in range(n):
                uk, sk, kk, rk = usable[k, j0:j1], spec[k, j0:j1], keep[k, j0:j1], resid[k, :b]
                for j in range(b):
                    f = uk[j] & np.uint8(rk[j] > bar[j])
                    changed[j] |= f ^ sk[j]
                    sk[j] = f
                    kk[j] = uk[j] & (1 - f)
            # refit on the kept samples; pixels whose flags did not change keep their fit
            _fit3_block(A, dl, keep, j0, j1, G, cnt, x)
            for j in range(b):
                if changed[j]:
                    x0[j], x1[j], x2[j] = np.float32(x[0, j]), np.float32(x[1, j]), np.float32(x[2, j])
        for j in range(b):
            coeffs[j0 + j, 0], coeffs[j0 + j, 1], coeffs[j0 + j, 2] = x0[j], x1[j], x2[j]
    return coeffs, spec, sigma


@nb.njit(inline="always")
def _cholesky_solve(G, r, m, x):
    """Solve the symmetric m x m system G x = r in place of scratch G (float64), with the
    relative ridge; x : (m,) out."""
    ridge = 0.0
    for i in range(m):
        ridge += G[i, i]
    ridge = _RIDGE * ridge / m + 1e-30
    for j in range(m):
        s = G[j, j] + ridge
        for k in range(j):
            s -= G[j, k] * G[j, k]
        G[j, j] = np.sqrt(max(s, 1e-30))
        for i in range(j + 1, m):
            s = G[i, j]
            for k in range(j):
                s -= G[i, k] * G[j, k]
            G[i, j] = s / G[j, j]
    for i in range(m):  # L y = r
        s = r[i]
        for k in range(i):
            s -= G[i, k] * x[k]
        x[i] = s / G[i, i]
    for i in range(m - 1, -1, -1):  # L^T x = y
        s = x[i]
        for k in range(i + 1, m):
            s -= G[k, i] * x[k]
        x[i] = s / G[i, i]


@jit
def fit_specular(resid, spec, u, v, prior_delta, min_lobe, delta_lo, delta_hi):
    """Lobes (P, 4) = (eta, mu_x, mu_y, delta) from the positive residuals at the flagged samples
    (see :func:`cbm.fitting.models.cbm.terms.fit_specular`).  resid : (N, P) float32;  spec : (N, P) uint8;
    u, v : (N,) float32 lobe coordinates of the lights;  min_lobe : (P,) the smallest peak kept."""
    n, p = resid.shape
    out = np.zeros((p, 4), np.float32)
    G = np.empty((4, 4))
    rhs = np.empty(4)
    x = np.empty(4)
    for j in range(p):
        out[j, 3] = prior_delta
        count = 0
        rsum, peak, su, sv = np.float32(0.0), np.float32(0.0), np.float32(0.0), np.float32(0.0)
        for k in range(n):
            if spec[k, j]:
                r = max(resid[k, j], np.float32(0.0))
                count += 1
                rsum += r
                peak = max(peak, r)
                su += u[k] * r
                sv += v[k] * r
        # a flagged residual can underflow to 0 in a black pixel: only a positive total defines a centre
        if count == 0 or rsum <= 1e-12:
            continue
        eta, mx, my, delta = peak, su / rsum, sv / rsum, np.float32(prior_delta)
        if count >= 4:
            # ln S = ln eta - ((u - mu_x)^2 + (v - mu_y)^2) / delta: linear in [u^2 + v^2, u, v, 1],
            # weighted by S^2 (least squares in S, not in ln S)
            G[:] = 0.0
            rhs[:] = 0.0
            for k in range(n):
                if spec[k, j]:
                    r = max(resid[k, j], np.float32(0.0))
                    w = np.float64(r * r)
                    # guard: ln of a flagged residual is defined (flags need resid > 0); 1e-6 keeps it finite
                    y = np.float64(np.log(max(r, np.float32(1e-6))))
                    a = (np.float64(u[k] * u[k] + v[k] * v[k]), np.float64(u[k]), np.float64(v[k]), 1.0)
                    for i in range(4):
                        rhs[i] += w * a[i] * y
                        for m in range(i + 1):
                            G[i, m] += w * a[i] * a[m]
            _cholesky_solve(G, rhs, 4, x)
            x0, x1, x2, x3 = np.float32(x[0]), np.float32(x[1]), np.float32(x[2]), np.float32(x[3])
            d = np.float32(-1.0) / x0 if x0 != 0 else np.float32(np.inf)
            cx, cy = np.float32(0.5) * x1 * d, np.float32(0.5) * x2 * d
            e = np.float32(np.exp(min(x3 + (cx * cx + cy * cy) / d, np.float32(10.0))))
            if (
                np.isfinite(d)
                and delta_lo < d < delta_hi
                and cx * cx + cy * cy < 1.0
                and np.isfinite(e)
                and e < np.float32(4.0) * peak
            ):  # a peak far above every observation is extrapolation
                eta, mx, my, delta = e, cx, cy, d
        # a lobe whose peak is below the noise bar would be fitted noise
        out[j, 0] = eta if eta >= min_lobe[j] else np.float32(0.0)
        out[j, 1], out[j, 2], out[j, 3] = mx, my, delta
    return out


@jit
def direct_colour(d, dl, A, coeffs, usable, spec):
    """The direct term's colour, from its fit: per light, the unshadowed prediction
    f = A . coeffs and the residual dl - f; the direct chroma, fitted to shading max(f, 0) over
    the ``usable`` (lit, valid, non-specular) samples as :func:`cbm.fitting.models.ptm.fit_chroma` does;
    and the specular tint, the RGB residual d - max(f, 0) * chroma over the luminance residual,
    summed over the ``spec`` samples (1 where a pixel has none).

    d : (N, P, 3);  dl : (N, P);  A : (N, 3);  coeffs : (P, 3);  usable, spec : (N, P) uint8.
    Returns chroma (P, 3), tint (P, 3) and the residual (N, P), all float32."""
    n, p = dl.shape
    A32 = A.astype(np.float32)
    c0, c1, c2 = coeffs[:, 0].copy(), coeffs[:, 1].copy(), coeffs[:, 2].copy()
    resid = np.empty((n, p), np.float32)
    shading = np.empty((n, p), np.float32)
    num = np.zeros((p, 3), np.float32)
    den = np.zeros(p, np.float32)
    for k in range(n):
        a0, a1, a2 = A32[k, 0], A32[k, 1], A32[k, 2]
        dk, rk, sk = dl[k], resid[k], shading[k]
        for j in range(p):
            f = a0 * c0[j] + a1 * c1[j] + a2 * c2[j]
            rk[j] = dk[j] - f
            sk[j] = max(f, np.float32(0.0))
        chroma_add(num, den, sk, usable[k], d[k])
    chroma = chroma_of(num, den)
    tint = np.ones((p, 3), np.float32)
    for j in range(p):  # the specular samples are a few percent of all: one pixel at a time
        t, n0, n1, n2 = 0.0, 0.0, 0.0, 0.0
        for k in range(n):
            if spec[k, j]:
                f = shading[k, j]
                t += max(resid[k, j], np.float32(0.0))
                n0 += max(d[k, j, 0] - f * chroma[j, 0], np.float32(0.0))
                n1 += max(d[k, j, 1] - f * chroma[j, 1], np.float32(0.0))
                n2 += max(d[k, j, 2] - f * chroma[j, 2], np.float32(0.0))
        # luminance is the mean of R, G, B, so the tint's mean is ~1 and it only colours the lobe
        if t > 1e-9:
            tint[j, 0], tint[j, 1], tint[j, 2] = n0 / t, n1 / t, n2 / t
    return chroma, tint, resid


# ---- shadows -----------------------------------------------------------------------------------

#: same-state fractions are stored as uint16 fixed point: fraction = value / FRACTION_ONE
#: (a step of 1.5e-5, far below the 1/1088 of the largest window's count)
FRACTION_ONE = 65535


@jit
def same_state_fraction(u, integral, sizes, pad, out):
    """Per pixel of one mask u (H, W) uint8 (1 lit), the fraction of its neighbours sharing its
    state in the smallest window of ``sizes`` (odd, ascending) whose lit count is strictly
    between none and all (the largest window where none is), into out (H, W) uint16 fixed point.

    integral : the (H + 2 pad + 1, W + 2 pad + 1) int32 integral image of u padded by ``pad``
    (edges replicated), so each window's count is four lookups.  Row by row, from the largest
    window down, each smaller one taking over where it qualifies (no branches: it vectorises).
    """
    h, w = u.shape
    s = len(sizes)
    lit = np.empty(w, np.int32)
    full = np.empty(w, np.int32)
    for y in range(h):
        uy = u[y]
        for i in range(s - 1, -1, -1):
            r = sizes[i] // 2
            f = np.int32(sizes[i] * sizes[i] - 1)  # neighbours in the window
            top, bot = integral[y + pad - r], integral[y + pad + r + 1]
            # row slices: indices that are plain loop counters need no negative-index checks
            tl, tr, bl, br = top[pad - r :], top[pad + r + 1 :], bot[pad - r :], bot[pad + r + 1 :]
            for x in range(w):
                c = br[x] - tr[x] - bl[x] + tl[x] - np.int32(uy[x])  # lit neighbours, itself removed
                take = ((c > 0) & (c < f)) | (i == s - 1)
                lit[x] = c if take else lit[x]
                full[x] = f if take else full[x]
        oy = out[y]
        for x in range(w):
            same = lit[x] if uy[x] else full[x] - lit[x]
            oy[x] = np.uint16(np.float32(same) * (np.float32(FRACTION_ONE) / np.float32(full[x])) + np.float32(0.5))


@nb.njit(inline="always")
def _tanh(x):
    """tanh of a float32 by the rational approximation of Eigen's fast float tanh (odd degree-13
    numerator, even degree-6 denominator, argument clamped to +-7.9053: beyond it tanh rounds to
    +-1 in float32): within a few float32 steps of tanh, and faster than libm's (measured:
    docs/results.md, 'Choices in the code')."""
    x = min(max(x, np.float32(-7.90531110763549805)), np.float32(7.90531110763549805))
    x2 = x * x
    p = np.float32(-2.76076847742355e-16)
    p = p * x2 + np.float32(2.00018790482477e-13)
    p = p * x2 + np.float32(-8.60467152213735e-11)
    p = p * x2 + np.float32(5.12229709037114e-08)
    p = p * x2 + np.float32(1.48572235717979e-05)
    p = p * x2 + np.float32(6.37261928875436e-04)
    p = p * x2 + np.float32(4.89352455891786e-03)
    q = np.float32(1.19825839466702e-06)
    q = q * x2 + np.float32(1.18534705686654e-04)
    q = q * x2 + np.float32(2.26843463243900e-03)
    q = q * x2 + np.float32(4.89352518554385e-03)
    return p * x / q


@nb.njit(inline="always")
def _edge_labels(la, lb, sa, sb, steps, transition, idx, tx, soft):
    """The pixels whose state changes along one edge, and their soft labels (eq. 3.1-3.3).

    la, lb : (P,) uint8 masks at the edge's first and second light;  sa, sb : (P,) uint16
    same-state fractions there.  Writes the T changing pixels to idx[:T] and, at each position
    ``steps[s]`` along the edge (0 at its first light), the label tanh((t - t_x) / transition)
    with t and the transition point t_x = chi_s / (chi_s + chi_ns) measured from the shadowed
    end, to soft[s, :T]; tx (P,) is scratch.  Returns T.  Each loop runs over contiguous arrays
    without branches, so it vectorises.
    """
    p = la.shape[0]
    t = 0
    for j in range(p):  # compaction without branches
        idx[t] = j
        t += la[j] != lb[j]
    scale = np.float32(1.0 / FRACTION_ONE)
    for q in range(t):
        j = idx[q]
        f = np.float32(la[j])  # 1: lit at the first light, so the shadowed end is the second
        c1, c2 = sa[j] * scale, sb[j] * scale
        chi_s = f * c2 + (np.float32(1.0) - f) * c1
        chi_ns = f * c1 + (np.float32(1.0) - f) * c2
        tx[q] = chi_s / max(chi_s + chi_ns, np.float32(1e-6))
    inv = np.float32(1.0) / transition
    for s in range(len(steps)):
        st, ss = steps[s], soft[s]
        for q in range(t):
            f = np.float32(la[idx[q]])
            along = f * (np.float32(1.0) - st) + (np.float32(1.0) - f) * st  # from the shadowed end
            ss[q] = _tanh((along - tx[q]) * inv)
    return t


@jit
def transitions(lit, same, ei, ej, steps, transition):
    """The (edge, pixel) pairs whose pixel changes state along the edge, ordered by edge, and
    their soft labels (len(steps), T).  lit : (N, P) uint8;  same : (N, P) uint16 fixed point."""
    n, p = lit.shape
    ns = len(steps)
    idx = np.empty(p, np.int64)
    tx = np.empty(p, np.float32)
    buf = np.empty((ns, p), np.float32)
    total = 0
    for e in range(len(ei)):
        la, lb = lit[ei[e]], lit[ej[e]]
        for j in range(p):
            total += la[j] != lb[j]
    e_out = np.empty(total, np.int64)
    p_out = np.empty(total, np.int64)
    soft = np.empty((ns, total), np.float32)
    at = 0
    for e in range(len(ei)):
        t = _edge_labels(lit[ei[e]], lit[ej[e]], same[ei[e]], same[ej[e]], steps, transition, idx, tx, buf)
        e_out[at : at + t] = e
        p_out[at : at + t] = idx[:t]
        soft[:, at : at + t] = buf[:, :t]
        at += t
    return e_out, p_out, soft


@jit
def classifier(lit, same, ei, ej, steps, transition, merged, pinv_interp):
    """Classifier coefficients (P, 6) = pinv(Y) @ [training labels; densified labels] per pixel,
    folded (see :class:`cbm.fitting.models.cbm.shadows.ShadowTraining`): ``merged`` (6, N) times the +-1
    training labels, plus, at each transition, (soft label - its edge's first label) times the
    interpolated light's column of ``pinv_interp`` (6, E * len(steps))."""
    n, p = lit.shape
    m = merged.shape[0]
    ns = len(steps)
    labels = np.zeros((m, p), np.float32)
    # the training labels, over lights outside and pixels inside (vectorised)
    for i in range(m):
        li = labels[i]
        for k in range(n):
            c = merged[i, k]
            lk = lit[k]
            for j in range(p):
                li[j] += c * np.float32(2 * np.int32(lk[j]) - 1)
    out = np.ascontiguousarray(labels.T)  # (P, 6): a pixel's coefficients in one cache line
    cols = np.ascontiguousarray(pinv_interp.T)  # (E * steps, 6)
    idx = np.empty(p, np.int64)
    tx = np.empty(p, np.float32)
    soft = np.empty((ns, p), np.float32)
    for e in range(len(ei)):
        la = lit[ei[e]]
        t = _edge_labels(la, lit[ej[e]], same[ei[e]], same[ej[e]], steps, transition, idx, tx, soft)
        ce = cols[e * ns : (e + 1) * ns]
        for q in range(t):
            oj = out[idx[q]]
            base = np.float32(2 * np.int32(la[idx[q]]) - 1)
            for s in range(ns):
                d = soft[s, q] - base
                for i in range(m):
                    oj[i] += d * ce[s, i]
    return out


@jit
def fit_lobe(resid, rgb, coef0, h, rinv, widths, candidates, order, reach, lobes_near, lobes_at, qt, den, ridge, tau):
    """The ``hsh-lobe`` variant's lobe and colours (:func:`cbm.fitting.models.cbm.lobe.lobe_fit`), for
    pixels whose samples are all usable.

    resid : (N, P) float32, the residual of the luminance's smooth fit coef0 (P, M); rgb : (3, N, P)
    float32;  h : (N, M) the smooth design, stacked on its penalty's rows (:class:`.lobe.Design`) q'
    r with q' orthonormal, q its first N rows and rinv = r^-1;  widths : the candidate widths.  A
    pixel's lobe is centred at one of ``candidates`` (N, K) of the training light l of its largest
    residual (indices of the design's lobe centres), so everything about it but its residuals is a
    table over (width, centre) (:class:`.lobe.Design`): lobes_at (widths, C, N) its value at each
    training light, qt (widths, C, M) q^T of it, and den (widths, C) |g projected off span(q')|^2 =
    |g|^2 - |q^T g|^2; and for the search, order (C, N) the lights by distance from the centre,
    reach (widths, C) how many of them the lobe reaches (the rest it gives less than
    :data:`.lobe.REACH`) and lobes_near (widths, C, N) its values in that order.  For each width and
    centre the lobe's least-squares height k = (g . resid) / (den + ridge), the smooth term refitted
    with it (coefficients -k rinv q^T g), and the training error it removes, k (g . resid): the pair
    that removes most is kept, if it removes at least ``tau`` times the residuals' variance
    (|resid|^2 / (N - M)); else the pixel has no lobe (height and colour 0).  Returns the smooth
    coefficients (P, M), the lobes' centre index (P,) and width (P,), the colours (P, 9) = direct
    RGB, global RGB, specular RGB (least squares of rgb on [smooth, 1, g]), the sum of squared
    residuals of max(0, fit) over the pixels' samples, and per pixel the best pair's gain (P,) and
    |resid|^2 (P,) (float64: the test against ``tau``, for another tau, is
    :func:`cbm.fitting.models.cbm.lobe.keeps_lobe`)."""
    n, p = resid.shape
    m = h.shape[1]
    nw = widths.shape[0]
    nc = candidates.shape[1]
    coef = np.empty((p, m), np.float32)
    centre = np.empty(p, np.int64)
    width = np.empty(p, np.float32)
    colours = np.empty((p, 9), np.float32)
    gain = np.empty(p)
    rsq = np.empty(p)
    s = np.empty((n, BLOCK))  # the smooth term at the lights
    g = np.empty((n, BLOCK))  # the chosen lobe at the lights
    cb = np.empty((m, BLOCK))
    acc = np.empty((15, BLOCK))
    top = np.empty(BLOCK, np.int64)
    bi = np.empty(BLOCK, np.int64)
    bc = np.empty(BLOCK, np.int64)
    best = np.empty(BLOCK)
    bk = np.empty(BLOCK)
    gr = np.empty(BLOCK)
    r = np.empty(n)
    sse = 0.0
    for j0 in range(0, p, BLOCK):
        j1 = min(j0 + BLOCK, p)
        b = j1 - j0
        for j in range(b):
            gr[j] = resid[0, j0 + j]
            top[j] = 0
        for k in range(1, n):  # the training light of the largest residual
            for j in range(b):
                if resid[k, j0 + j] > gr[j]:
                    gr[j] = resid[k, j0 + j]
                    top[j] = k
        for j in range(b):
            best[j] = -np.inf
            bk[j] = 0.0
            bi[j] = 0
            bc[j] = top[j]
            for ci in range(nc):
                c = candidates[top[j], ci]
                near = order[c]
                for t in range(reach[nw - 1, c]):  # the residuals in the order of their distance
                    r[t] = resid[near[t], j0 + j]
                for w in range(nw):
                    at = lobes_near[w, c]
                    dot = 0.0
                    for t in range(reach[w, c]):
                        dot += at[t] * r[t]
                    kj = dot / (max(den[w, c], 0.0) + ridge)
                    if kj * dot > best[j]:
                        best[j] = kj * dot
                        bk[j] = kj
                        bi[j] = w
                        bc[j] = c
        for j in range(b):  # no lobe where it removes less than tau times the residual variance
            r2 = 0.0
            for k in range(n):
                r2 += resid[k, j0 + j] * resid[k, j0 + j]
            gain[j0 + j] = best[j]
            rsq[j0 + j] = r2
            if best[j] < tau * r2 / max(n - m, 1):
                bk[j] = 0.0
                bi[j] = -1
        for i in range(m):  # coef = coef0 - k rinv q^T g
            for j in range(b):
                t = 0.0
                for l in range(i, m):
                    t += rinv[i, l] * qt[max(bi[j], 0), bc[j], l]
                cb[i, j] = coef0[j0 + j, i] - bk[j] * t
        # colours: rgb on [s, 1, g] with s = h . coef, g the chosen lobe
        acc[:, :b] = 0.0
        for k in range(n):
            for j in range(b):
                s[k, j] = 0.0
                g[k, j] = lobes_at[bi[j], bc[j], k] if bi[j] >= 0 else 0.0
            for i in range(m):
                hki = h[k, i]
                for j in range(b):
                    s[k, j] += hki * cb[i, j]
            for j in range(b):
                sv, gv = s[k, j], g[k, j]
                acc[0, j] += sv * sv
                acc[1, j] += sv
                acc[2, j] += sv * gv
                acc[3, j] += 1.0
                acc[4, j] += gv
                acc[5, j] += gv * gv
                for c in range(3):
                    y = np.float64(rgb[c, k, j0 + j])
                    acc[6 + 3 * c, j] += sv * y
                    acc[7 + 3 * c, j] += y
                    acc[8 + 3 * c, j] += gv * y
        for j in range(b):
            for c in range(3):
                x0, x1, x2 = _solve3(
                    acc[0, j] + ridge,
                    acc[1, j],
                    acc[2, j],
                    acc[3, j] + ridge,
                    acc[4, j],
                    acc[5, j] + ridge,
                    acc[6 + 3 * c, j],
                    acc[7 + 3 * c, j],
                    acc[8 + 3 * c, j],
                )
                colours[j0 + j, c], colours[j0 + j, 3 + c], colours[j0 + j, 6 + c] = x0, x1, x2
            for i in range(m):
                coef[j0 + j, i] = cb[i, j]
            centre[j0 + j] = bc[j]
            width[j0 + j] = widths[max(bi[j], 0)]
        for k in range(n):
            for j in range(b):
                for c in range(3):
                    f = colours[j0 + j, c] * s[k, j] + colours[j0 + j, 3 + c] + colours[j0 + j, 6 + c] * g[k, j]
                    e = max(f, np.float32(0.0)) - rgb[c, k, j0 + j]
                    sse += e * e
    return coef, centre, width, colours, sse, gain, rsq
