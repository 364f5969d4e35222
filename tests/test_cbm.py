"""CBM fit: each part recovers known parameters; batched fits equal slow per-pixel fits;
pathological pixels never give NaN or inf.

Longer than 500 lines on purpose: the four parts of the CBM fit (shadows, terms, kernels, the fit
itself) are tested against slow references here, sharing their small inputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.core.lights import make_light
from cbm.fitting.models import basis
from cbm.fitting.models.cbm import shadows, terms
from cbm.fitting.models.cbm.fit import CBMOptions, fit_cbm
from cbm.fitting.models.model import CBM_CHANNELS, Model
from cbm.fitting.models.reference import global_value, specular_value


def test_otsu_matches_brute_force():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0.2, 0.05, 500), rng.normal(0.7, 0.1, 300)]).clip(0, 1)
    hist, edges = np.histogram(x, bins=64, range=(0, 1))
    fast = shadows.otsu_from_histogram(hist, edges)
    best, best_t = -1.0, None
    for t in edges[1:]:
        a, b = x[x < t], x[x >= t]
        if len(a) and len(b):
            v = len(a) * len(b) * (a.mean() - b.mean()) ** 2
            if v > best:
                best, best_t = v, t
    assert abs(fast - best_t) <= edges[1] - edges[0]


def test_relative_threshold_never_splits_lit_samples():
    """A high light with few shadows: the ratios to the unshadowed expectation gather around 1,
    with a long tail of highlights above; the threshold must separate the few shadowed samples
    (ratio ~0.1), not cut the lit mode (where unbounded Otsu puts it)."""
    rng = np.random.default_rng(1)
    ratio = np.concatenate(
        [rng.normal(0.1, 0.03, 300), rng.normal(1.0, 0.12, 20000), rng.uniform(1.2, 2.0, 9000)]
    ).clip(0, 2)[None]
    unbounded = shadows.ThresholdHistogram(1, top=2.0)
    unbounded.add(ratio)
    assert unbounded.thresholds()[0] > 1.0  # the objective's other maximum
    hist = shadows.threshold_histogram(1, "relative")
    hist.add(ratio)
    thr = hist.thresholds()[0]
    assert 0.15 < thr < 1.0
    assert ((ratio > thr) == (ratio > 0.5)).mean() > 0.998


def test_same_state_fraction_matches_loop():
    rng = np.random.default_rng(2)
    lit = rng.random((12, 13)) > 0.4
    lit[:6, :6] = True  # a solid block: its inner pixels need a larger window
    fast = shadows.same_state_fraction(lit) / shadows.FRACTION_ONE

    def padded_idx(i: int, n: int) -> int:  # mode="nearest"
        return min(max(i, 0), n - 1)

    for y in range(12):
        for x in range(13):
            for w in shadows.WINDOWS:
                r = w // 2
                vals = [
                    lit[padded_idx(y + dy, 12), padded_idx(x + dx, 13)]
                    for dy in range(-r, r + 1)
                    for dx in range(-r, r + 1)
                    if (dy, dx) != (0, 0)
                ]
                frac = np.mean([v == lit[y, x] for v in vals])
                if 0 < frac < 1:
                    break
            assert abs(fast[y, x] - frac) < 1e-5, (y, x)  # fixed point: 1 / 131070 at most


def test_same_state_fraction_of_a_band_equals_the_whole_masks_rows():
    # the fit computes the fractions band by band; a band's windows reach into the rows around it
    rng = np.random.default_rng(8)
    lit = rng.random((90, 70)) > 0.5
    lit[20:60, 10:50] = True
    whole = shadows.same_state_fraction(lit)
    for r0, r1 in [(0, 5), (3, 40), (40, 41), (70, 90), (0, 90)]:
        np.testing.assert_array_equal(shadows.same_state_fraction(lit, rows=(r0, r1)), whole[r0:r1])


def test_classifier_learns_a_known_boundary(hemisphere_lights):
    rng = np.random.default_rng(1)
    dirs = hemisphere_lights(40)
    lu, lv = basis.light_uv(dirs)
    # each pixel is shadowed when the light comes from one side of its own line in (lu, lv)
    nrm = rng.normal(size=(50, 2))
    off = rng.uniform(-0.3, 0.3, 50)
    q_true = lu[:, None] * nrm[:, 0] + lv[:, None] * nrm[:, 1] + off
    lit = q_true > 0
    training = shadows.ShadowTraining.build(dirs)
    a = training.fit(lit, np.full(lit.shape, shadows.FRACTION_ONE // 2, np.uint16))
    test = hemisphere_lights(200, seed=9)
    tu, tv = basis.light_uv(test)
    truth = (tu[:, None] * nrm[:, 0] + tv[:, None] * nrm[:, 1] + off) > 0
    pred = basis.biquadratic_value(a[None], tu[:, None], tv[:, None]) > 0
    assert (pred == truth).mean() > 0.93


def test_densified_label_transition_point():
    # a pixel shadowed at light 0, lit at light 1; its neighbours are mostly lit in image 1 (chi_ns
    # large): it comes out of shadow early, near light 0
    lit = np.array([[False], [True]])

    def fixed(f) -> np.ndarray:
        return np.round(np.asarray(f) * shadows.FRACTION_ONE).astype(np.uint16)

    same = fixed([[0.1], [0.9]])  # chi_s = 0.1 (image 0), chi_ns = 0.9 (image 1)
    labels = shadows.densified_labels(lit, same, np.array([[0, 1]]))
    assert labels.shape == (len(shadows.EDGE_STEPS), 1)
    assert np.all(labels > 0)  # t_x = 0.1: every interpolated position is past the transition
    same2 = fixed([[0.9], [0.1]])  # the reverse: transition late, near light 1
    assert np.all(shadows.densified_labels(lit, same2, np.array([[0, 1]])) < 0)


@pytest.mark.parametrize("model,n_lights", [("lambert", 25), ("bilinear", 25), ("lambert", 300)])
def test_direct_recovers_known_coefficients_and_equals_lstsq(model, n_lights, hemisphere_lights):
    # 300 lights, ~258 lit a pixel: more usable samples than an 8-bit count holds
    rng = np.random.default_rng(4)
    dirs = hemisphere_lights(n_lights)
    A = terms.direct_design(dirs, model)
    truth = np.stack([rng.normal(0, 0.2, 30), rng.normal(0, 0.2, 30), rng.uniform(0.5, 1, 30)], axis=1)
    dl = (A @ truth.T).astype(np.float32)
    lit = rng.random(dl.shape) > (0.3 if n_lights < 256 else 0.14)
    dl = np.where(lit, dl, 0.02)  # shadowed samples: near zero, excluded by the lit flags
    valid = np.ones_like(lit)
    coeffs, spec, _ = terms.fit_direct(dl, lit, valid, A, np.ones(30, np.float32))
    np.testing.assert_allclose(coeffs, truth, atol=1e-4)
    assert not spec.any()
    for p in range(30):  # the batched solve equals the slow per-pixel one
        ref = np.linalg.lstsq(A[lit[:, p]], dl[lit[:, p], p], rcond=None)[0]
        np.testing.assert_allclose(coeffs[p], ref, atol=1e-4)


def test_direct_flags_highlights_as_specular(hemisphere_lights):
    dirs = hemisphere_lights(25)
    A = terms.direct_design(dirs, "lambert")
    dl = np.repeat((A @ np.array([0.1, 0.0, 0.6]))[:, None], 3, axis=1).astype(np.float32)
    dl[7, 1] += 0.8  # a highlight at one light in pixel 1
    lit = np.ones_like(dl, bool)
    coeffs, spec, _ = terms.fit_direct(dl, lit, lit, A, np.full(3, 0.6, np.float32))
    assert spec[7, 1] and spec.sum() == 1
    np.testing.assert_allclose(coeffs[1], [0.1, 0.0, 0.6], atol=1e-4)


def test_direct_colour_recovers_chroma_tint_and_residual(hemisphere_lights):
    rng = np.random.default_rng(5)
    dirs = hemisphere_lights(25)
    A = terms.direct_design(dirs, "lambert")
    coeffs = np.stack([rng.normal(0, 0.2, 6), rng.normal(0, 0.2, 6), rng.uniform(0.5, 1, 6)], axis=1)
    shading = np.maximum(A @ coeffs.T, 0.0)  # (N, P)
    chroma = rng.uniform(0.6, 1.4, (6, 3))
    chroma /= chroma.mean(axis=1, keepdims=True)  # luminance is the mean of R, G, B
    tint = np.array([1.3, 1.0, 0.7])  # mean 1: it colours the highlight without changing its luminance
    d = shading[..., None] * chroma[None]
    spec = np.zeros(shading.shape, bool)
    spec[[3, 11, 19], [0, 2, 5]] = True  # one highlight in pixels 0, 2 and 5
    d[spec] += 0.4 * tint
    dl = d.mean(axis=-1)
    got_chroma, got_tint, resid = terms.direct_colour(d, dl, A, coeffs, ~spec, spec)
    np.testing.assert_allclose(got_chroma, chroma, rtol=1e-4)
    np.testing.assert_allclose(got_tint[[0, 2, 5]], np.repeat(tint[None], 3, axis=0), rtol=1e-4)
    np.testing.assert_array_equal(got_tint[[1, 3, 4]], 1.0)  # no highlight: a neutral tint
    np.testing.assert_allclose(resid, np.where(spec, 0.4, 0.0), atol=1e-5)


@pytest.mark.parametrize("light_basis", basis.LIGHT_BASES)
def test_specular_lobe_recovered(light_basis, hemisphere_lights):
    dirs = hemisphere_lights(60)
    lu, lv = basis.light_uv(dirs)
    truth = np.array([[0.5, 0.2, -0.1, 0.05], [0.3, -0.3, 0.25, 0.08]], np.float32)
    resid = np.stack([specular_value(t, lu, lv, light_basis) for t in truth], axis=1).astype(np.float32)
    spec = resid > 0.05 * truth[:, 0]
    assert spec.sum(axis=0).min() >= 4
    lobe = terms.fit_specular(resid, spec, dirs, terms.width_prior(dirs, light_basis), light_basis=light_basis)
    np.testing.assert_allclose(lobe, truth, rtol=0.02, atol=2e-3)


@pytest.mark.parametrize("light_basis", basis.LIGHT_BASES)
def test_single_highlight_gets_the_width_prior(light_basis, hemisphere_lights):
    dirs = hemisphere_lights(30)
    resid = np.zeros((30, 2), np.float32)
    resid[12, 0] = 0.4  # seen under one light only
    spec = resid > 0
    prior = terms.width_prior(dirs, light_basis)
    lobe = terms.fit_specular(resid, spec, dirs, prior, light_basis=light_basis)
    u, v = basis.light_coords(dirs[12, 0], dirs[12, 1], light_basis)
    np.testing.assert_allclose(lobe[0], [0.4, u, v, prior], atol=1e-6)
    assert lobe[1, 0] == 0 and lobe[1, 3] == prior  # no highlight: eta 0, delta still > 0


@pytest.mark.parametrize("light_basis", basis.LIGHT_BASES)
@pytest.mark.parametrize("model", ["gaussian", "biquadratic", "paraboloid"])
def test_global_recovers_known_coefficients(model, light_basis, hemisphere_lights):
    rng = np.random.default_rng(6)
    dirs = hemisphere_lights(30)
    lu, lv = basis.light_uv(dirs)
    truth = np.stack(
        [
            rng.uniform(0.5, 1.5, 8),
            rng.uniform(0.5, 1.5, 8),
            rng.normal(0, 0.2, 8),
            rng.normal(0, 0.2, 8),
            rng.normal(0, 0.2, 8),
            rng.uniform(-1.5, -1, 8),
        ],
        axis=1,
    )
    if model != "gaussian":
        truth[:, :2] *= -0.2
        truth[:, 5] = 1.0  # keep the polynomial positive: rendering clamps it at 0
    if model == "paraboloid":
        truth[:, 2] = 0
    gl = global_value(truth[None], lu[:, None], lv[:, None], model, light_basis).astype(np.float32)
    fit = terms.fit_global(gl, np.ones_like(gl, bool), dirs, model, light_basis)
    np.testing.assert_allclose(fit, truth, atol=2e-4)


def _memory_capture(full: np.ndarray, dirs: np.ndarray) -> Capture:
    spec = CaptureSpec(
        source=Path("<test>"), lights=tuple(LightSpec(tuple(d), None) for d in dirs), color_space="linear"
    )
    return Capture(spec, full.astype(np.float32))


@pytest.mark.parametrize("direct", ["lambert", "bilinear"])
def test_pathological_pixels_are_finite(direct, hemisphere_lights):
    dirs = hemisphere_lights(20)
    n, h, w = 20, 6, 8
    rng = np.random.default_rng(0)
    full = rng.uniform(0.1, 0.6, (n, h, w, 3)).astype(np.float32)
    full[:, 0, 0] = 0.0  # black under every light
    full[:, 0, 1] = 0.4  # constant: always lit, no variation
    full[:, 0, 2] = np.nan  # unusable (non-finite) everywhere
    full[:3, 0, 3] = np.inf  # a few unusable samples
    full[:, 1, :] = 0.3  # a whole constant row
    full[::2, 2, 0] = 0.0  # shadowed under every other light
    cap = _memory_capture(full, dirs)
    fit = fit_cbm(cap, CBMOptions(direct_model=direct, progress=False, global_alternatives=True))
    for name, arr in {**fit.channels, **fit.extra}.items():
        assert np.isfinite(arr).all(), name
    assert (fit.channels["cbm.spec.delta"] > 0).all()
    from cbm.fitting.models.reference import render_cbm

    model = Model(fit.channels, {"cbm": fit.meta()})
    img = render_cbm(model, [make_light((0.3, 0.2, 0.9)), make_light((-0.5, 0.1, 0.5))])
    assert np.isfinite(img).all()
    if direct == "bilinear":  # a constant is in the bilinear family (gamma), not in Lambert's
        np.testing.assert_allclose(render_cbm(model, [make_light(dirs[5])])[0, 1], 0.4, atol=0.03)


def test_cbm_channels_complete_and_meta(hemisphere_lights):
    dirs = hemisphere_lights(12)
    full = np.random.default_rng(1).uniform(0.1, 0.5, (12, 4, 5, 3))
    fit = fit_cbm(_memory_capture(full, dirs), CBMOptions(progress=False))
    assert set(fit.channels) == set(CBM_CHANNELS)
    assert fit.meta()["direct_model"] == "lambert" and fit.settings.shadow_softness > 0
    assert fit.meta()["light_basis"] == "stereographic"


def test_light_basis_in_file_drives_the_render():
    """The classifier and the lobe are evaluated in the coordinates they were fitted in, and files
    that predate the choice (no light_basis) are read as (lu, lv)."""
    from cbm.fitting.core.errors import CbmError
    from cbm.fitting.models.settings import CBMSettings

    assert CBMSettings.from_meta({"cbm": {}}).light_basis == "lu_lv"
    with pytest.raises(CbmError, match="light basis 'polar'"):
        CBMSettings.from_meta({"cbm": {"light_basis": "polar"}})
    # a classifier lit where u > 0.3, at a light whose lu is 0.5: stereographic u = 0.5 / (1 + lz) < 0.3
    coeffs = np.array([0, 0, 0, 1.0, 0, -0.3], np.float32)
    lu, lv = 0.5, 0.0
    from cbm.fitting.models.reference import shadow_mask_value

    assert shadow_mask_value(coeffs, lu, lv, 0.01, "lu_lv") == 1.0
    assert shadow_mask_value(coeffs, lu, lv, 0.01, "stereographic") == 0.0
    u, v = basis.light_coords(np.float64(lu), np.float64(lv), "stereographic")
    np.testing.assert_allclose(u, 0.5 / (1 + np.sqrt(0.75)))
    lobe = np.array([1.0, u, v, 0.01], np.float32)  # a lobe centred on that light, in stereographic coordinates
    assert specular_value(lobe, lu, lv, "stereographic") == pytest.approx(1.0)
    assert specular_value(lobe, lu, lv, "lu_lv") < 0.01


def test_too_few_lights_for_cbm(hemisphere_lights):
    from cbm.fitting.core.errors import CaptureError

    with pytest.raises(CaptureError, match="CBM has 6 unknowns"):
        fit_cbm(_memory_capture(np.ones((5, 2, 2, 3)), hemisphere_lights(5)))


def test_folded_classifier_equals_plain_pseudo_inverse(hemisphere_lights):
    # the fit folds the densified labels into the training lights' columns; it must equal the
    # plain statement pinv(Y) @ [training labels; densified labels]
    rng = np.random.default_rng(3)
    dirs = hemisphere_lights(20)
    lit = rng.random((20, 300)) > 0.4
    same = rng.integers(shadows.FRACTION_ONE // 20, shadows.FRACTION_ONE, (20, 300)).astype(np.uint16)
    training = shadows.ShadowTraining.build(dirs)
    labels = np.concatenate([np.where(lit, 1.0, -1.0), shadows.densified_labels(lit, same, training.edges)])
    np.testing.assert_allclose(training.fit(lit, same), (training.pinv @ labels).T, atol=2e-5)


def test_collinear_lights_train_without_densification():
    # lights in one vertical plane (a common arc rig): no triangulation, the classifier still fits
    elev = np.deg2rad(np.linspace(20, 80, 9))
    dirs = np.stack([np.cos(elev), np.zeros_like(elev), np.sin(elev)], axis=1)
    assert len(shadows.light_edges(dirs)) == 0
    lit = np.random.default_rng(0).random((9, 10)) > 0.5
    a = shadows.ShadowTraining.build(dirs).fit(lit, np.full(lit.shape, shadows.FRACTION_ONE // 2, np.uint16))
    assert a.shape == (10, 6) and np.isfinite(a).all()


@pytest.mark.parametrize("light_basis", basis.LIGHT_BASES)
@pytest.mark.parametrize("model", ["gaussian", "biquadratic", "paraboloid"])
def test_global_at_lights_equals_the_twin(model, light_basis, hemisphere_lights):
    """The fit's matrix-product evaluation of the global term is the renderer's formula."""
    rng = np.random.default_rng(8)
    dirs = hemisphere_lights(20)
    coeffs = rng.normal(0, 0.5, (50, 6)).astype(np.float32)
    if model == "paraboloid":
        coeffs[:, 2] = 0.0
    lu, lv = basis.light_uv(dirs)
    ref = global_value(coeffs[None], lu[:, None], lv[:, None], model, light_basis)
    np.testing.assert_allclose(terms.global_at_lights(coeffs, dirs, model, light_basis), ref, rtol=1e-5, atol=1e-6)


def test_thresholds_from_a_subsample_of_bands(monkeypatch):
    """A large image takes its shadow thresholds from every k-th row band: the fit reads those
    bands first, and the shadow masks it learns agree with those from the whole image's thresholds
    (Otsu's threshold may move inside an empty valley of the histogram; the masks do not)."""
    from cbm.fitting.jobs.bench import synthetic_capture
    from cbm.fitting.models.cbm import fit as cbm_fit

    cap = synthetic_capture(512, 12)  # 2x THRESHOLD_PIXELS: every other band
    bands, sampled = cbm_fit.read_plan(cap)
    assert sampled == bands[::2]
    part = fit_cbm(cap, CBMOptions(progress=False))
    monkeypatch.setattr(cbm_fit, "THRESHOLD_PIXELS", 512 * 512)
    full = fit_cbm(cap, CBMOptions(progress=False))

    def q(f, lu, lv) -> np.ndarray:
        coeffs = np.stack([f.channels[f"cbm.shadow.a{i}"] for i in range(6)], -1)
        return basis.biquadratic_value(coeffs, *basis.light_coords(lu, lv, "stereographic"))

    for lu, lv in ((0.3, 0.2), (-0.6, 0.1), (0.1, -0.8)):
        assert ((q(part, lu, lv) > 0) == (q(full, lu, lv) > 0)).mean() > 0.99


# --------------------------------------------------------------------------------------------------
# compiled kernels against slow per-pixel numpy statements of their docstrings


def _ridge_lstsq(design: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares with the fits' relative Tikhonov term (cbm.fitting.numerics.linsolve): minimises
    |design x - y|^2 + ridge |x|^2, ridge = _RIDGE * trace(design^T design) / M, by np.linalg.lstsq on
    the augmented system [design; sqrt(ridge) I] x = [y; 0].  The ridge (1e-9 relative) only matters
    where a pixel's system is nearly singular (a lobe fit whose flagged samples are mostly zero
    residuals, of weight 0: there plain lstsq differs from the kernel by 2e-4); it is written out so
    that the comparisons below are of arithmetic, not of how two solvers treat a singular system."""
    from cbm.fitting.numerics.linsolve import _RIDGE

    design = np.asarray(design, np.float64)
    m = design.shape[1]
    ridge = _RIDGE * np.trace(design.T @ design) / m + 1e-30
    aug = np.concatenate([design, np.sqrt(ridge) * np.eye(m)])
    return np.linalg.lstsq(aug, np.concatenate([np.asarray(y, np.float64), np.zeros(m)]), rcond=None)[0]


def _relative_statistic_loop(dl, lo, hi, A, grazing_fraction):
    """kernels.relative_statistic as its docstring says, one pixel at a time: fit rho (n . l) = A x
    to the samples within [lo, hi] (on all samples where fewer than the 3 unknowns are there, the
    module's rule), the expectation e = max(A x, 0); each sample over e, 0 where e is below
    ``grazing_fraction`` of the pixel's largest e (attached shadow).  Also returns, per sample, how
    far e is from that cut relative to the pixel's largest e (where rounding may put it either side)."""
    n, p = dl.shape
    out, margin = np.empty((n, p)), np.empty((n, p))
    for j in range(p):
        y = dl[:, j].astype(np.float64)
        use = (dl[:, j] >= lo[j]) & (dl[:, j] <= hi[j])
        if use.sum() < 3:
            use = np.ones(n, bool)
        e = np.maximum(A @ _ridge_lstsq(A[use], y[use]), 0.0)
        top = e.max()
        attached = e < grazing_fraction * top
        out[:, j] = np.where(attached, 0.0, y / np.maximum(e, 1e-6))  # 1e-6: the kernel's guard for e = 0
        margin[:, j] = np.abs(e - grazing_fraction * top) / max(top, 1e-30)
    return out, margin


def _lit_scene(dirs: np.ndarray, p: int, seed: int) -> np.ndarray:
    """Direct luminance (N, P) float32 of random Lambertian facets: random albedo and normals
    (some tilted away from part of the lights: attached shadow), cast shadows (x 0.1) at random
    lights, a highlight now and then, noise."""
    rng = np.random.default_rng(seed)
    normals = basis.unit(np.column_stack([rng.normal(0, 0.5, (p, 2)), np.ones(p)]))
    shade = np.maximum(basis.unit(dirs) @ normals.T, 0.0) * rng.uniform(0.05, 0.9, p)
    shade *= np.where(rng.random(shade.shape) < rng.uniform(0, 0.4, p), 0.1, 1.0)  # cast shadows
    shade += np.where(rng.random(shade.shape) < 0.03, rng.uniform(0.2, 1.0, shade.shape), 0.0)  # highlights
    return np.abs(shade + rng.normal(0, 0.005, shade.shape)).astype(np.float32)


#: relative_statistic computes the expectation in float32 (coefficients rounded from the float64
#: solve, dot products of three float32 terms), so e carries ~1e-7 of the pixel's largest e; the
#: samples compared are at least ATTACHED_FRACTION (5%) of it, so their ratio is within ~2e-6
#: relative, even where the terms cancel; 2e-5 leaves a margin of ten.
RELATIVE_RTOL = 2e-5
#: samples whose expectation lies this close (relative to the pixel's largest) to the attached-shadow
#: cut are not compared: float32 rounding may put them either side (ratio or 0)
CUT_MARGIN = 1e-5


def test_relative_statistic_kernel_equals_per_pixel_lstsq(hemisphere_lights):
    from cbm.fitting.models.cbm import kernels

    rng = np.random.default_rng(21)
    n, p = 24, 300  # more than one block of kernels.BLOCK (256) pixels, the last one partial
    dirs = hemisphere_lights(n, seed=4)
    A = basis.unit(dirs)
    dl = _lit_scene(dirs, p, seed=5)
    dl[:, 7] = 0.0  # a black pixel: no expectation anywhere
    # usable bands [lo, hi] picked on each pixel's sorted samples, so that they hold a chosen count
    # of samples exactly (0, 1 and 2: fewer than the unknowns; then 3 and more)
    s = np.sort(dl, axis=0)
    counts = rng.choice([0, 1, 2, 3, 4, 8, 12, 24], p)
    counts[7] = 12
    first = rng.integers(0, n - np.maximum(counts, 1) + 1)
    lo = s[first, np.arange(p)]
    hi = s[first + np.maximum(counts, 1) - 1, np.arange(p)]
    lo[counts == 0] = hi[counts == 0] + 1.0  # an empty band
    usable = (dl >= lo) & (dl <= hi)
    distinct = np.array([len(np.unique(dl[:, j])) == n for j in range(p)])
    assert (usable.sum(axis=0)[distinct] == counts[distinct]).all() and distinct.sum() >= p - 1
    assert (counts < 3).sum() > 50  # the fallback is exercised
    got = kernels.relative_statistic(dl, lo, hi, A, np.float32(shadows.ATTACHED_FRACTION))
    want, margin = _relative_statistic_loop(dl, lo, hi, A, shadows.ATTACHED_FRACTION)
    assert got.shape == (n, p) and got.dtype == np.float32
    clear = margin > CUT_MARGIN
    assert clear.mean() > 0.99
    np.testing.assert_allclose(got[clear], want[clear], rtol=RELATIVE_RTOL, atol=0)
    assert (want == 0).any() and (want > 0.5).mean() > 0.3  # attached shadow and lit samples both occur
    np.testing.assert_array_equal(got[:, 7], 0.0)


def test_relative_shadow_statistic_equals_per_pixel_lstsq_on_the_fit_band(hemisphere_lights):
    """shadows.shadow_statistic("relative"): the band is each pixel's FIT_BAND percentiles of its samples."""
    n, p = 21, 280  # 21 lights: the 50th and 95th percentiles fall on samples 10 and 19, no interpolation
    dirs = hemisphere_lights(n, seed=6)
    dl = _lit_scene(dirs, p, seed=7)
    lo, hi = np.percentile(dl, shadows.FIT_BAND, axis=0)
    assert shadows.FIT_BAND == (50, 95) and np.array_equal(lo, np.sort(dl, axis=0)[10])
    got = shadows.shadow_statistic(dl, "relative", dirs)
    want, margin = _relative_statistic_loop(dl, lo, hi, basis.unit(dirs), shadows.ATTACHED_FRACTION)
    clear = margin > CUT_MARGIN
    assert clear.mean() > 0.99
    np.testing.assert_allclose(got[clear], want[clear], rtol=RELATIVE_RTOL, atol=0)
    np.testing.assert_array_equal(shadows.shadow_statistic(dl, "otsu", dirs), dl)  # the other rule: dl itself


def _lobe_loop(resid, spec, u, v, prior_delta, min_lobe):
    """terms.fit_specular as its docstring says, one pixel at a time.  Returns lobes (P, 4) and, per
    pixel, which rule made its lobe: "none" (no flagged sample, or no positive residual there),
    "prior" (one to three flagged samples), "rejected" (four or more, but the log-linear fit is not
    a plausible peak: width outside DELTA_RANGE, centre outside the unit disc, or a peak above 4 times
    the largest residual, i.e. extrapolated), "fit"; and whether the peak was dropped as noise."""
    n, p = resid.shape
    lobes, rule, dropped = np.zeros((p, 4)), np.empty(p, object), np.zeros(p, bool)
    for j in range(p):
        f = spec[:, j]
        r = np.maximum(resid[f, j].astype(np.float64), 0.0)  # positive residuals at the flagged samples
        lobe, rule[j] = [0.0, 0.0, 0.0, prior_delta], "none"
        if f.any() and r.sum() > 1e-12:
            uf, vf = u[f].astype(np.float64), v[f].astype(np.float64)
            lobe = [r.max(), (uf * r).sum() / r.sum(), (vf * r).sum() / r.sum(), prior_delta]
            rule[j] = "prior"
            if f.sum() >= 4:
                # ln S = ln eta - ((u - mu_x)^2 + (v - mu_y)^2) / delta = x0 (u^2 + v^2) + x1 u + x2 v + x3,
                # weighted by S^2: rows scaled by S; ln of a zero residual (weight 0) floored to stay finite
                design = np.column_stack([uf * uf + vf * vf, uf, vf, np.ones_like(uf)])
                x = _ridge_lstsq(design * r[:, None], np.log(np.maximum(r, 1e-6)) * r)
                with np.errstate(divide="ignore", over="ignore"):
                    delta = -1.0 / x[0]
                    mx, my = 0.5 * x[1] * delta, 0.5 * x[2] * delta
                    eta = np.exp(x[3] + (mx * mx + my * my) / delta)
                rule[j] = "rejected"
                if (
                    terms.DELTA_RANGE[0] < delta < terms.DELTA_RANGE[1]
                    and mx * mx + my * my < 1.0
                    and eta < 4.0 * r.max()
                ):
                    lobe, rule[j] = [eta, mx, my, delta], "fit"
            if lobe[0] < min_lobe[j]:  # below MIN_PEAK_SIGMAS residual deviations: noise
                lobe[0], dropped[j] = 0.0, True
        lobes[j] = lobe
    return lobes, rule, dropped


@pytest.mark.parametrize("light_basis", basis.LIGHT_BASES)
def test_fit_specular_kernel_equals_per_pixel_weighted_lstsq(light_basis, hemisphere_lights):
    rng = np.random.default_rng(31)
    n, p = 40, 360
    dirs = hemisphere_lights(n, seed=8)
    u, v = basis.direction_coords(dirs, light_basis)
    kind = np.arange(p) % 6
    # every pixel a noisy lobe of random height, centre and width; flags by kind:
    eta = rng.uniform(0.05, 0.8, p)
    mu = rng.uniform(-0.5, 0.5, (2, p))
    delta = np.where(kind == 5, rng.uniform(0.6, 2.0, p), rng.uniform(0.01, 0.2, p))  # 5: too wide for a lobe
    lobe = eta * np.exp(-((u[:, None] - mu[0]) ** 2 + (v[:, None] - mu[1]) ** 2) / delta)
    resid = (lobe + rng.normal(0, 0.01, (n, p))).astype(np.float32)
    spec = resid > 0.3 * eta  # 2, 5: the highlight's samples
    spec[:, kind == 0] = False  # 0: no highlight
    few = np.zeros((n, p), bool)  # 1: one to three flagged samples
    for j in np.flatnonzero(kind == 1):
        few[rng.choice(n, rng.integers(1, 4), replace=False), j] = True
    spec[:, kind == 1] = few[:, kind == 1]
    junk = kind == 3  # 3: random flags on random residuals
    resid[:, junk] = rng.uniform(-0.1, 0.5, (n, junk.sum()))
    spec[:, junk] = rng.random((n, junk.sum())) < rng.uniform(0.05, 0.6, junk.sum())
    neg = kind == 4  # 4: flagged, but none above the fit
    resid[:, neg] = -np.abs(resid[:, neg])
    spec[:, neg] = rng.random((n, neg.sum())) < 0.3
    spec[:6, np.flatnonzero(kind == 2)[:4]] = True  # some zero-weight flags among the fitted
    sigma = rng.uniform(0.0, 0.05, p).astype(np.float32)  # 3 sigma above some peaks: dropped
    prior = terms.width_prior(dirs, light_basis)

    got = terms.fit_specular(resid, spec, dirs, prior, sigma, light_basis)
    min_lobe = terms.MIN_PEAK_SIGMAS * sigma.astype(np.float64)
    want, rule, dropped = _lobe_loop(resid, spec, u, v, prior, min_lobe)
    assert got.shape == (p, 4) and got.dtype == np.float32
    # every rule, and the noise floor, is exercised
    used = {r: int((rule == r).sum()) for r in ("none", "prior", "rejected", "fit")}
    assert min(used.values()) >= 20, used
    assert dropped.sum() >= 10 and (dropped & (rule == "fit")).any()
    # float32 throughout the kernel: the centroid's sums of <= 40 products (~1e-6 relative); the fit's
    # float64 solution rounded to float32, then eta = exp(x3 + |mu|^2 / delta) summed in float32 from
    # terms up to ~|mu|^2 / delta_min = 0.5 / 1e-4, i.e. ~3e-4 absolute in the exponent at worst and
    # ~1e-6 for the lobes here (delta >= 0.01).  1e-4 relative, 1e-6 absolute (for centres near 0).
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)


# --------------------------------------------------------------------------------------------------
# the default variant (hsh-lobe)


def _lobe_truth(
    dirs: np.ndarray, h: int, w: int, seed: int = 0, between: bool = False, smooth: bool = False, matte: bool = False
):
    """A random hsh-lobe model whose lobes sit at training lights ``dirs`` (``between``: at the
    points between them the fit also tries, :func:`lobe_centres`) with widths of the fit's grid, so
    that the fit can find it exactly; a linear capture's display values are the values themselves.
    ``smooth``: a direct term of order 1 (what the penalty on higher degrees expects); ``matte``: no
    highlights (the lobes' colours 0)."""
    from cbm.fitting.models.cbm.lobe import WIDTHS, lobe_centres
    from cbm.fitting.models.model import CBM_LOBE_CHANNELS

    rng = np.random.default_rng(seed)
    p = h * w
    c = np.zeros((p, 16))
    c[:, 0] = rng.uniform(0.6, 1.0, p)
    c[:, 1:] = rng.normal(0, 0.04, (p, 15))
    if smooth:
        c[:, 4:] = 0.0
    uv = np.stack(basis.direction_coords(dirs, "stereographic"), -1)
    places = lobe_centres(uv)[0][len(dirs) :] if between else uv
    centre = places[rng.integers(0, len(places), p)]
    width = np.asarray(WIDTHS[:4])[rng.integers(0, 4, p)]  # narrow enough to peak where they sit
    rgb = [rng.uniform(0.3, 0.6, (p, 3)), rng.uniform(0.0, 0.1, (p, 3)), rng.uniform(0.15, 0.35, (p, 3))]
    if matte:
        rgb[2][:] = 0.0
    planes = [*c.T, np.ones(p), *centre.T, width, *rgb[0].T, *rgb[1].T, *rgb[2].T]
    model = Model({k: v.reshape(h, w).astype(np.float32) for k, v in zip(CBM_LOBE_CHANNELS, planes, strict=True)})
    model.meta = {
        "color_space": "linear",
        "cbm": {"variant": "hsh-lobe", "light_basis": "stereographic", "space": "display"},
    }
    return model


@pytest.mark.parametrize("between", [False, True], ids=["at lights", "between lights"])
def test_hsh_lobe_fit_recovers_a_model_of_its_own_form(hemisphere_lights, between, monkeypatch):
    """Highlights peaking at a training light or between lights (seen at two or three of them)
    are found where they are, and render as they do at lights the fit never saw, at their peaks
    too.  Between lights the search starts from the light of the largest residual, which the
    smooth term can move off the light next to the peak: nearly all, not all, are found.  (The
    fit's algebra, without the smoothness penalty, which would shrink the random model's higher
    terms: the next test.)"""
    from cbm.fitting.models.cbm import lobe
    from cbm.fitting.models.cbm.lobe import fit_lobe
    from cbm.fitting.models.reference import render_cbm

    monkeypatch.setattr(lobe, "SMOOTHNESS", 0.0)

    dirs = hemisphere_lights(48, seed=1)
    truth = _lobe_truth(dirs, 6, 7, between=between)
    photos = np.stack([render_cbm(truth, [make_light(d)]) for d in dirs])
    assert photos.max() < 1.0 and photos.min() > 0.0  # nothing clipped: the fit sees the whole model
    fit = fit_lobe(_memory_capture(photos, dirs), CBMOptions(progress=False))
    model = Model(fit.channels, {**truth.meta, "cbm": fit.meta()})
    assert model.cbm_variant == "hsh-lobe" and fit.rmse < (1e-3 if between else 1e-4)
    u, v = (truth.channels[f"cbm.spec.mu_{a}"].ravel()[:8] for a in "xy")
    r2 = u * u + v * v  # the lobes' peaks: stereographic (u, v) back to directions
    peaks = np.stack([2 * u, 2 * v, 1 - r2], -1) / (1 + r2)[:, None]
    off = np.stack(  # at lights it never saw: each pixel's largest difference from the truth
        [
            np.abs(render_cbm(model, [make_light(d)]) - render_cbm(truth, [make_light(d)])).max(-1)
            for d in [*hemisphere_lights(8, seed=2), *peaks]
        ]
    ).max(0)
    assert (off < 2e-3).mean() >= (0.95 if between else 1.0)


def test_hsh_lobe_smoothness_renders_unseen_lights_of_noisy_photos_better(hemisphere_lights, monkeypatch):
    """Photos of a smooth matte surface with noise (4 levels): the penalty on the direct term's
    higher degrees (SMOOTHNESS) renders lights the fit never saw closer to the noise-free truth
    than the unpenalised fit, which follows the noise of its 48 lights."""
    from cbm.fitting.models.cbm import lobe
    from cbm.fitting.models.reference import render_cbm

    dirs, held = hemisphere_lights(48, seed=1), hemisphere_lights(16, seed=3)
    truth = _lobe_truth(dirs, 12, 12, smooth=True, matte=True)
    photos = np.stack([render_cbm(truth, [make_light(d)]) for d in dirs])
    photos += np.random.default_rng(6).normal(0, 4 / 255, photos.shape).astype(np.float32)
    errors = {}
    for smoothness in (0.0, lobe.SMOOTHNESS):
        monkeypatch.setattr(lobe, "SMOOTHNESS", smoothness)
        fit = lobe.fit_lobe(_memory_capture(photos, dirs), CBMOptions(progress=False))
        model = Model(fit.channels, {**truth.meta, "cbm": fit.meta()})
        errors[smoothness] = np.sqrt(
            np.mean([(render_cbm(model, [make_light(d)]) - render_cbm(truth, [make_light(d)])) ** 2 for d in held])
        )
    assert lobe.SMOOTHNESS > 0 and errors[lobe.SMOOTHNESS] < 0.95 * errors[0.0]


def test_hsh_lobe_order_follows_the_lights():
    from cbm.fitting.models.cbm.lobe import MIN_LIGHTS, direct_terms

    assert [direct_terms(n) for n in (MIN_LIGHTS, 19, 20, 24, 25, 200)] == [4, 4, 9, 9, 16, 16]


def test_hsh_lobe_fits_no_lobe_to_a_matte_pixel(hemisphere_lights):
    """Noise on a smooth surface without highlights is not worth a lobe (LOBE_SIGNIFICANCE): a third of
    the pixels or more get none (without the threshold, none would; the rest keep the best of the 7 x 6
    places and widths tried around their largest residual, on their noise)."""
    from cbm.fitting.models.cbm.lobe import fit_lobe
    from cbm.fitting.models.reference import render_cbm

    dirs = hemisphere_lights(48, seed=1)
    truth = _lobe_truth(dirs, 8, 9, smooth=True, matte=True)
    photos = np.stack([render_cbm(truth, [make_light(d)]) for d in dirs])
    photos += np.random.default_rng(4).normal(0, 0.004, photos.shape).astype(np.float32)
    fit = fit_lobe(_memory_capture(photos, dirs), CBMOptions(progress=False))
    lobes = np.stack([fit.channels[f"cbm.spec.{c}"] for c in "RGB"], -1)
    assert (np.abs(lobes).max(-1) == 0).mean() > 0.3


def test_hsh_lobe_chooses_its_lobes_by_the_lights_it_leaves_out(hemisphere_lights):
    """A glossy capture keeps its lobes, a matte one whose noise (10 levels) lobes would chase is
    fitted without (cross-validated over its own training lights); the rows a fit in parts reads
    for its choice give the same one (parts.whole_steps)."""
    from cbm.fitting.models.cbm.lobe import SIGNIFICANCES, choose_significance, sample_rows
    from cbm.fitting.models.reference import render_cbm

    dirs = hemisphere_lights(48, seed=1)
    rng = np.random.default_rng(5)
    choices = {}
    for kind in ("glossy", "matte"):
        truth = _lobe_truth(dirs, 40, 12, seed=2, smooth=True, matte=kind == "matte")
        photos = np.stack([render_cbm(truth, [make_light(d)]) for d in dirs])
        photos = np.clip(photos + rng.normal(0, 0.04, photos.shape), 0, 1).astype(np.float32)
        cap = _memory_capture(photos, dirs)
        choices[kind] = choose_significance(cap)
        rows = np.concatenate([photos[:, r0:r1] for r0, r1 in sample_rows(40)], axis=1)
        assert choose_significance(_memory_capture(rows, dirs), sampled=True) == choices[kind]
    assert choices["glossy"] == SIGNIFICANCES[0] and choices["matte"] > SIGNIFICANCES[0]


def test_hsh_lobe_every_significance_chooses_between_two_fits(hemisphere_lights):
    """The cross-validation fits each fold twice, with every pixel's best lobe and without, and lets
    each significance choose per pixel (keeps_lobe): that is the fit at that significance, channel
    for channel (on a capture half glossy, half matte: some pixels keep their lobe, some do not)."""
    from cbm.fitting.models.cbm import lobe
    from cbm.fitting.models.reference import render_cbm

    dirs = hemisphere_lights(30, seed=1)
    truth = _lobe_truth(dirs, 10, 12, seed=3, smooth=True)
    for c in "RGB":  # the top half matte
        truth.channels[f"cbm.spec.{c}"][:5] = 0.0
    photos = np.stack([render_cbm(truth, [make_light(d)]) for d in dirs])
    photos += np.random.default_rng(7).normal(0, 0.01, photos.shape).astype(np.float32)
    uv = np.stack(basis.direction_coords(dirs, "stereographic"), -1)
    design = lobe.Design.of(basis.hsh(*basis.light_uv(dirs), lobe.direct_terms(len(dirs))), uv)
    d = np.ascontiguousarray(photos.reshape(len(dirs), -1, 3))
    smooth = lobe.smooth_fit(d, np.ones(d.shape[:2], bool), design)
    with_lobe, _, gain, rsq = lobe.lobe_fit(*smooth, design, 0.0)
    without = lobe.lobe_fit(*smooth, design, np.inf)[0]
    for tau in (*lobe.SIGNIFICANCES, 2.0, 40.0):
        keeps = lobe.keeps_lobe(gain, rsq, len(dirs), design.h.shape[1], tau)
        np.testing.assert_array_equal(
            lobe.lobe_fit(*smooth, design, tau)[0], np.where(keeps[:, None], with_lobe, without)
        )
        if tau == lobe.SIGNIFICANCES[0]:
            assert 0.05 < keeps.mean() < 0.95
