"""CBM fit: each part recovers known parameters; batched fits equal slow per-pixel fits;
pathological pixels never give NaN or inf."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import hemisphere_lights
from cbm.fitting.models import basis
from cbm.fitting.io.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.models.cbm.fit import CBMOptions, fit_cbm
from cbm.fitting.models.cbm import shadows, terms
from cbm.fitting.models.reference import global_value, specular_value
from cbm.fitting.lights import make_light
from cbm.fitting.io.modelfile import CBM_CHANNELS, Model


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
    ratio = np.concatenate([rng.normal(0.1, 0.03, 300), rng.normal(1.0, 0.12, 20000),
                            rng.uniform(1.2, 2.0, 9000)]).clip(0, 2)[None]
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
    padded_idx = lambda i, n: min(max(i, 0), n - 1)  # mode="nearest"
    for y in range(12):
        for x in range(13):
            for w in shadows.WINDOWS:
                r = w // 2
                vals = [lit[padded_idx(y + dy, 12), padded_idx(x + dx, 13)]
                        for dy in range(-r, r + 1) for dx in range(-r, r + 1) if (dy, dx) != (0, 0)]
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


def test_classifier_learns_a_known_boundary():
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
    fixed = lambda f: np.round(np.asarray(f) * shadows.FRACTION_ONE).astype(np.uint16)
    same = fixed([[0.1], [0.9]])  # chi_s = 0.1 (image 0), chi_ns = 0.9 (image 1)
    labels = shadows.densified_labels(lit, same, np.array([[0, 1]]))
    assert labels.shape == (len(shadows.EDGE_STEPS), 1)
    assert np.all(labels > 0)  # t_x = 0.1: every interpolated position is past the transition
    same2 = fixed([[0.9], [0.1]])  # the reverse: transition late, near light 1
    assert np.all(shadows.densified_labels(lit, same2, np.array([[0, 1]])) < 0)


@pytest.mark.parametrize("model,n_lights", [("lambert", 25), ("bilinear", 25), ("lambert", 300)])
def test_direct_recovers_known_coefficients_and_equals_lstsq(model, n_lights):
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


def test_direct_flags_highlights_as_specular():
    dirs = hemisphere_lights(25)
    A = terms.direct_design(dirs, "lambert")
    dl = np.repeat((A @ np.array([0.1, 0.0, 0.6]))[:, None], 3, axis=1).astype(np.float32)
    dl[7, 1] += 0.8  # a highlight at one light in pixel 1
    lit = np.ones_like(dl, bool)
    coeffs, spec, _ = terms.fit_direct(dl, lit, lit, A, np.full(3, 0.6, np.float32))
    assert spec[7, 1] and spec.sum() == 1
    np.testing.assert_allclose(coeffs[1], [0.1, 0.0, 0.6], atol=1e-4)


def test_direct_colour_recovers_chroma_tint_and_residual():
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
def test_specular_lobe_recovered(light_basis):
    dirs = hemisphere_lights(60)
    lu, lv = basis.light_uv(dirs)
    truth = np.array([[0.5, 0.2, -0.1, 0.05], [0.3, -0.3, 0.25, 0.08]], np.float32)
    resid = np.stack([specular_value(t, lu, lv, light_basis) for t in truth], axis=1).astype(np.float32)
    spec = resid > 0.05 * truth[:, 0]
    assert spec.sum(axis=0).min() >= 4
    lobe = terms.fit_specular(resid, spec, dirs, terms.width_prior(dirs, light_basis), light_basis=light_basis)
    np.testing.assert_allclose(lobe, truth, rtol=0.02, atol=2e-3)


@pytest.mark.parametrize("light_basis", basis.LIGHT_BASES)
def test_single_highlight_gets_the_width_prior(light_basis):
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
def test_global_recovers_known_coefficients(model, light_basis):
    rng = np.random.default_rng(6)
    dirs = hemisphere_lights(30)
    lu, lv = basis.light_uv(dirs)
    truth = np.stack([rng.uniform(0.5, 1.5, 8), rng.uniform(0.5, 1.5, 8), rng.normal(0, 0.2, 8),
                      rng.normal(0, 0.2, 8), rng.normal(0, 0.2, 8), rng.uniform(-1.5, -1, 8)], axis=1)
    if model != "gaussian":
        truth[:, :2] *= -0.2
        truth[:, 5] = 1.0  # keep the polynomial positive: rendering clamps it at 0
    if model == "paraboloid":
        truth[:, 2] = 0
    gl = global_value(truth[None], lu[:, None], lv[:, None], model, light_basis).astype(np.float32)
    fit = terms.fit_global(gl, np.ones_like(gl, bool), dirs, model, light_basis)
    np.testing.assert_allclose(fit, truth, atol=2e-4)


def _memory_capture(full: np.ndarray, dirs: np.ndarray) -> Capture:
    spec = CaptureSpec(source=Path("<test>"), lights=tuple(LightSpec(tuple(d), None) for d in dirs), color_space="linear")
    return Capture(spec, full.astype(np.float32))


@pytest.mark.parametrize("direct", ["lambert", "bilinear"])
def test_pathological_pixels_are_finite(direct):
    dirs = hemisphere_lights(20)
    n, h, w = 20, 6, 8
    rng = np.random.default_rng(0)
    full = rng.uniform(0.1, 0.6, (n, h, w, 3)).astype(np.float32)
    full[:, 0, 0] = 0.0             # black under every light
    full[:, 0, 1] = 0.4             # constant: always lit, no variation
    full[:, 0, 2] = np.nan          # unusable (non-finite) everywhere
    full[:3, 0, 3] = np.inf         # a few unusable samples
    full[:, 1, :] = 0.3             # a whole constant row
    full[::2, 2, 0] = 0.0           # shadowed under every other light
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


def test_cbm_channels_complete_and_meta():
    dirs = hemisphere_lights(12)
    full = np.random.default_rng(1).uniform(0.1, 0.5, (12, 4, 5, 3))
    fit = fit_cbm(_memory_capture(full, dirs), CBMOptions(progress=False))
    assert set(fit.channels) == set(CBM_CHANNELS)
    assert fit.meta()["direct_model"] == "lambert" and fit.settings.shadow_softness > 0
    assert fit.meta()["light_basis"] == "stereographic"


def test_light_basis_in_file_drives_the_render():
    """The classifier and the lobe are evaluated in the coordinates they were fitted in, and files
    that predate the choice (no light_basis) are read as (lu, lv)."""
    from cbm.fitting.models.settings import CBMSettings
    from cbm.fitting.errors import CbmError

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


def test_too_few_lights_for_cbm():
    from cbm.fitting.errors import CaptureError

    with pytest.raises(CaptureError, match="CBM has 6 unknowns"):
        fit_cbm(_memory_capture(np.ones((5, 2, 2, 3)), hemisphere_lights(5)))


def test_folded_classifier_equals_plain_pseudo_inverse():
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
def test_global_at_lights_equals_the_twin(model, light_basis):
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
    from cbm.fitting.models.cbm import fit as cbm_fit
    from cbm.fitting.bench import synthetic_capture

    cap = synthetic_capture(512, 12)  # 2x THRESHOLD_PIXELS: every other band
    bands, sampled = cbm_fit.read_plan(cap)
    assert sampled == bands[::2]
    part = fit_cbm(cap, CBMOptions(progress=False))
    monkeypatch.setattr(cbm_fit, "THRESHOLD_PIXELS", 512 * 512)
    full = fit_cbm(cap, CBMOptions(progress=False))
    q = lambda f, lu, lv: basis.biquadratic_value(np.stack([f.channels[f"cbm.shadow.a{i}"] for i in range(6)], -1),
                                                  *basis.light_coords(lu, lv, "stereographic"))
    for lu, lv in ((0.3, 0.2), (-0.6, 0.1), (0.1, -0.8)):
        assert ((q(part, lu, lv) > 0) == (q(full, lu, lv) > 0)).mean() > 0.99
