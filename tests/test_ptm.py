"""PTM fit: known coefficients recovered, the vectorised fit equals per-pixel lstsq, normals."""

from __future__ import annotations

import numpy as np

from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.models import basis
from cbm.fitting.models.ptm import fit_ptm, fit_tile
from cbm.fitting.models.reference import ptm_normals
from cbm.fitting.numerics.linsolve import masked_lstsq


def _float_capture(rgb: np.ndarray, dirs: np.ndarray) -> Capture:
    spec = CaptureSpec(
        source=__import__("pathlib").Path("<test>"),
        lights=tuple(LightSpec(tuple(d), None) for d in dirs),
        color_space="linear",
    )
    return Capture(spec, rgb.astype(np.float32))


def test_known_coefficients_recovered_noise_free(hemisphere_lights):
    rng = np.random.default_rng(3)
    dirs = hemisphere_lights(20)
    h, w = 5, 7
    coeffs = rng.normal(0, 0.2, (h, w, 6)).astype(np.float32)
    coeffs[..., 5] += 1.0  # keep the luminance positive so the clamp at 0 never acts
    chroma = rng.uniform(0.5, 1.5, (h, w, 3)).astype(np.float32)
    chroma /= chroma.mean(-1, keepdims=True)
    lu, lv = basis.light_uv(dirs)
    lum = np.stack([basis.biquadratic_value(coeffs, u, v) for u, v in zip(lu, lv)])
    assert lum.min() > 0
    fit = fit_ptm(_float_capture(lum[..., None] * chroma, dirs), rows=2, progress=False)
    np.testing.assert_allclose(fit.coeffs, coeffs, atol=2e-4)
    np.testing.assert_allclose(fit.chroma, chroma, atol=2e-4)
    assert fit.rmse < 1e-3  # the error is summed in float32: a quarter of an 8-bit step


def test_vectorised_fit_equals_per_pixel_lstsq(hemisphere_lights):
    rng = np.random.default_rng(5)
    dirs = hemisphere_lights(12)
    A = basis.biquadratic(*basis.light_uv(dirs))
    b = rng.random((12, 40)).astype(np.float32)
    mask = rng.random((12, 40)) > 0.2
    mask[:, 0] = True  # one pixel takes the shared pseudo-inverse path
    mask[:7, 1] = False  # one with fewer usable samples than unknowns: fitted on all samples
    x = masked_lstsq(A, b, mask)
    for p in range(40):
        rows = mask[:, p] if mask[:, p].sum() >= 6 else np.ones(12, bool)
        ref = np.linalg.lstsq(A[rows], b[rows, p], rcond=None)[0]
        np.testing.assert_allclose(x[p], ref, atol=2e-4, err_msg=f"pixel {p}")


def test_masked_samples_do_not_pull_the_fit(hemisphere_lights):
    rng = np.random.default_rng(1)
    dirs = hemisphere_lights(15)
    A = basis.biquadratic(*basis.light_uv(dirs))
    truth = rng.normal(0, 0.3, (6,))
    truth[5] = 0.6
    lum = (A @ truth)[:, None].repeat(3, 1)[:, None, :]  # (N, 1 pixel, 3)
    clipped = lum.copy()
    clipped[3] = 1.0  # a clipped sample, masked out
    valid = np.ones((15, 1), bool)
    valid[3] = False
    c, _, _ = fit_tile(clipped.astype(np.float32), valid, A)
    np.testing.assert_allclose(c[0], truth, atol=1e-4)


def test_normals_from_ptm_maximum():
    # A Lambertian-like PTM peaking at (lu0, lv0) = (0.3, -0.2): L = 1 - (lu - 0.3)^2 - (lv + 0.2)^2
    lu0, lv0 = 0.3, -0.2
    c = np.array([-1, -1, 0, 2 * lu0, 2 * lv0, 1 - lu0**2 - lv0**2], np.float32)
    n = ptm_normals(c[None])[0]
    np.testing.assert_allclose(n, [lu0, lv0, np.sqrt(1 - lu0**2 - lv0**2)], atol=1e-6)
    # no maximum (a saddle): falls back to the linear terms, still unit length and finite
    saddle = np.array([1, -1, 0, 0.2, 0.1, 0.5], np.float32)
    n2 = ptm_normals(saddle[None])[0]
    assert np.isfinite(n2).all() and abs(np.linalg.norm(n2) - 1) < 1e-6 and n2[2] > 0
