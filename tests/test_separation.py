"""Direct/global separation: exact on ideal synthetic cases; approximation bounded."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.capture.separation import nayar_separation


@pytest.mark.parametrize("alpha,b", [(0.5, 0.0), (0.5, 0.1), (0.4, 0.05), (0.25, 0.2)])
def test_nayar_recovers_truth_on_ideal_case(alpha, b):
    rng = np.random.default_rng(0)
    ld = rng.uniform(0, 1, (8, 9, 3))
    lg = rng.uniform(0, 0.5, (8, 9, 3))
    lmax = ld + alpha * lg + b * (1 - alpha) * lg
    lmin = b * ld + (1 - alpha) * lg + alpha * b * lg
    d, g = nayar_separation(lmax, lmin, alpha, b)
    np.testing.assert_allclose(d, ld, atol=1e-5)
    np.testing.assert_allclose(g, lg, atol=1e-5)


def test_nayar_simple_form():
    d, g = nayar_separation(np.array([0.7]), np.array([0.2]))
    np.testing.assert_allclose([d[0], g[0]], [0.5, 0.4], atol=1e-6)


def test_nayar_never_negative():
    d, g = nayar_separation(np.array([0.1]), np.array([0.12]))  # noise: min above max
    assert d[0] >= 0 and g[0] >= 0


def test_pattern_extremes_reduce_the_noise_bias_of_max_min():
    from cbm.fitting.capture.load import pattern_extremes
    from cbm.fitting.core.colour import decode, quantize

    rng = np.random.default_rng(0)
    lit, unlit = 0.5, 0.1  # linear radiance, half the shifts lit
    truth = np.where(np.arange(16) % 2 == 0, lit, unlit)[:, None, None, None]
    shots = quantize(np.clip(truth + rng.normal(0, 0.02, (16, 32, 32, 3)), 0, 1), np.uint8)
    hi, lo = pattern_extremes(shots, "srgb")
    bias_robust = abs(decode(hi).mean() - lit) + abs(decode(lo).mean() - unlit)
    bias_maxmin = abs(decode(shots.max(0)).mean() - lit) + abs(decode(shots.min(0)).mean() - unlit)
    assert bias_robust < 0.05 * bias_maxmin
    assert hi.dtype == np.uint8  # stored back in the shots' type


def test_separation_measured_on_a_simulated_capture(tmp_path):
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.evaluation.heldout import separation_report
    from cbm.fitting.simulation.simulate import SimOptions, simulate

    manifest = simulate(
        tmp_path / "cap", SimOptions(surface="sand", size=64, n_lights=12, n_heldout=2, n_patterns=8), progress=False
    )
    report = separation_report(load_capture(manifest), manifest.parent / "truth")
    nayar, approx = report["nayar vs truth"], report["approximate vs truth"]
    assert nayar["direct_rel"] < 0.15 and nayar["global_rel"] < 0.3
    assert nayar["direct_rmse"] < approx["direct_rmse"]  # patterns beat the approximation
    assert approx["direct_rel"] < 0.5  # ... which is rough, not wild
