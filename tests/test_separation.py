"""Direct/global separation: exact on ideal synthetic cases; approximation bounded."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.separation import nayar_separation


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
