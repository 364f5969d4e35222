"""The vectorised numerical helpers against numpy's plain routines."""

import numpy as np
import pytest

from cbm.fitting.numerics import order_statistics as order
from cbm.fitting.numerics.linsolve import cholesky_solve, masked_lstsq


@pytest.mark.parametrize("n", [1, 2, 3, 7, 16, 30, 33, order.NETWORK_MAX_LIGHTS, 72])
def test_sort_over_lights_equals_numpy_sort(n):
    # up to NETWORK_MAX_LIGHTS a sorting network, beyond numpy's sort; ties and repeats included
    rng = np.random.default_rng(n)
    a = rng.random((n, 700, 3)).astype(np.float32)
    a[:, :100] = np.round(a[:, :100] * 3)
    np.testing.assert_array_equal(order.sort_over_lights(a), np.sort(a, axis=0))


def test_percentiles_equal_numpy():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 30, 72):
        a = rng.random((n, 50, 3)).astype(np.float32)
        for q, got in zip((0, 10, 50, 90, 95, 100), order.percentiles(a, (0, 10, 50, 90, 95, 100))):
            np.testing.assert_allclose(got, np.percentile(a, q, axis=0), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(order.median(a), np.median(a, axis=0), rtol=1e-6)


@pytest.mark.parametrize("n", [5, 30, 72])
def test_median_of_the_valid_samples_equals_nanmedian(n):
    # the separation's albedo: clipped samples left out; a pixel clipped everywhere keeps them all
    rng = np.random.default_rng(n)
    a = rng.random((n, 60, 3)).astype(np.float32)
    valid = rng.random((n, 60)) > 0.3
    valid[:, 0] = False  # no valid sample
    valid[:, 1] = True
    valid[:, 2] = False
    valid[:2, 2] = True  # two valid samples
    ref = np.nanmedian(np.where(valid[..., None], a, np.nan)[:, 1:], axis=0)
    got = order.median(a, valid[..., None])
    np.testing.assert_allclose(got[1:], ref, rtol=1e-6)
    np.testing.assert_allclose(got[0], np.median(a[:, 0], axis=0), rtol=1e-6)


def test_cholesky_solve_equals_lapack():
    rng = np.random.default_rng(4)
    for m in (1, 3, 4, 6):
        B = rng.normal(size=(200, m, m + 3))
        G = B @ B.transpose(0, 2, 1)  # (P, M, M) symmetric positive definite
        rhs = rng.normal(size=(200, m))
        ref = np.linalg.solve(G, rhs[..., None])[..., 0]
        got = cholesky_solve(G.transpose(1, 2, 0), rhs.T)
        np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4)


def test_weighted_masked_fit_equals_per_pixel_weighted_lstsq():
    rng = np.random.default_rng(6)
    A = rng.normal(size=(20, 4))
    b = rng.normal(size=(20, 30)).astype(np.float32)
    mask = rng.random((20, 30)) > 0.3
    w = rng.random((20, 30)).astype(np.float32) + 0.1
    x = masked_lstsq(A, b, mask, weights=w)
    for p in range(30):
        s = np.sqrt(w[:, p] * mask[:, p])
        ref = np.linalg.lstsq(A * s[:, None], b[:, p] * s, rcond=None)[0]
        np.testing.assert_allclose(x[p], ref, rtol=1e-4, atol=1e-4, err_msg=f"pixel {p}")


def test_singular_pixels_stay_finite():
    """Collinear usable lights (rank-deficient normal matrix) give finite coefficients."""
    A = np.stack([np.linspace(-1, 1, 12), np.linspace(-1, 1, 12), np.ones(12)], axis=1)  # lu == lv
    b = np.ones((12, 5), np.float32)
    mask = np.ones((12, 5), bool)
    mask[::2, :3] = False
    x = masked_lstsq(A, b, mask)
    assert np.isfinite(x).all()
    np.testing.assert_allclose(A @ x.T, b, atol=1e-3)  # and they still fit the samples


def test_ordered_map_keeps_order_and_raises():
    from cbm.fitting.numerics.parallel import ordered_map

    assert list(ordered_map(lambda x: x * x, range(50), threads=3)) == [x * x for x in range(50)]

    def boom(x):
        if x == 7:
            raise ValueError("band 7")
        return x

    with pytest.raises(ValueError, match="band 7"):
        list(ordered_map(boom, range(20), threads=2))


def test_bad_thread_count_is_a_clear_error(monkeypatch):
    from cbm.fitting.core.errors import CbmError
    from cbm.fitting.numerics.parallel import workers

    monkeypatch.setenv("CBM_THREADS", "two")
    with pytest.raises(CbmError, match="CBM_THREADS='two': give a whole number"):
        workers()


def test_threaded_fit_equals_one_thread(monkeypatch):
    """Bands on a thread pool give exactly the single-threaded coefficients."""
    from cbm.fitting.jobs.bench import synthetic_capture
    from cbm.fitting.models.cbm.fit import CBMOptions, fit_cbm

    cap = synthetic_capture(64, 12)
    fits = []
    for threads in ("1", "3"):
        monkeypatch.setenv("CBM_THREADS", threads)
        fits.append(fit_cbm(cap, CBMOptions(rows=5, progress=False)))
    for name, plane in fits[0].channels.items():
        np.testing.assert_array_equal(plane, fits[1].channels[name], err_msg=name)


def test_kernels_compile_where_numba_finds_no_cache_folder(monkeypatch):
    # a read-only install and home: numba's njit(cache=True) raises at decoration; the kernel must
    # still be built, caching in the temporary folder (seen on a read-only tmpfs: import failed)
    import numba

    from cbm.fitting.numerics import kernels

    real = numba.njit
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")

    def no_locator(**options):
        if options.get("cache") and not numba.config.CACHE_DIR:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x.py'")
        return real(**options)

    monkeypatch.setattr(kernels.nb, "njit", no_locator)
    f = kernels.jit(lambda x: x + 1)
    assert f(2) == 3
    assert "cbm-numba-cache" in numba.config.CACHE_DIR


def test_compile_notice_says_once_that_kernels_compile(capsys):
    import numba

    from cbm.fitting.numerics import kernels

    with kernels.compile_notice(True):
        numba.njit(lambda x: x * 2)(3)  # uncached: numba compiles
        numba.njit(lambda x: x * 3)(3)
    assert capsys.readouterr().err.count("compiling the fit kernels") == 1
    with kernels.compile_notice(False):
        numba.njit(lambda x: x * 4)(3)
    assert "compiling" not in capsys.readouterr().err
