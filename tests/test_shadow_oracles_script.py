"""scripts/shadow_oracles.py's cast shadow for the default CBM (docs/results.md, "A cast shadow,
measured outside the model"): its normals are a Lambertian surface's, and on a simulated sand its
own cross-validation chooses a shadow that renders the held-out lights better than the smooth term
alone."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.core.images import read_image
from cbm.fitting.simulation.simulate import SimOptions, simulate

pytestmark = pytest.mark.research  # a research script's test (scripts/): -m "not research" leaves it out


@pytest.fixture(scope="module")
def so(load_script):
    return load_script("shadow_oracles")


def test_photometric_normals_of_a_lambertian_plane(so):
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(20, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) + 0.3
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    normal = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    lum = np.maximum(dirs @ normal, 0.0)[:, None, None] * np.full((1, 4, 5), 0.7)  # (N, H, W)
    lum[:3] *= 0.1  # three dark (shadowed) photos: among the darkest, left out
    got = so.photometric_normals(lum, dirs)
    assert np.abs(got - normal).max() < 1e-6


@pytest.mark.slow
def test_cast_shadow_is_chosen_on_sand_and_renders_unseen_lights_better(so, tmp_path):
    simulate(tmp_path / "sand", SimOptions(surface="sand", size=96, n_lights=30, n_heldout=8, n_patterns=0))
    kept = {}
    scores = so.cast_scores(tmp_path / "sand" / "lights.lp", tmp_path / "sand" / "heldout" / "heldout.lp", keep=kept)
    chosen = min(scores, key=lambda c: scores[c][0])
    assert chosen[0] > 0  # a shadow
    assert scores[chosen][1] < 0.95 * scores[0.0, 1.0][1]  # held-out RMSE, with against without
    so.cast_figure(kept, chosen, tmp_path / "cast.png")
    picture = read_image(tmp_path / "cast.png")
    assert picture.shape[1] == 3 * 96 + 2 * 4 and picture.astype(float).std() > 10  # 3 panels: the middle, x2


@pytest.mark.slow  # numba compiles both kernels
def test_cost_kernels_compute_what_they_time(so):
    """``cost`` times compiled twins of the march and of the smooth term's solve: the same margins
    as the simulator's march (edges repeated) and the same coefficients as numpy's solve."""
    rng = np.random.default_rng(2)
    height = np.cumsum(np.cumsum(rng.normal(size=(24, 20)), 0), 1) * 0.05
    dirs = np.array([[0.8, 0.3, 0.52], [-0.5, 0.7, 0.5], [0.1, -0.9, 0.42]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    got = np.empty((3, height.size))
    so.cast_margins(height, dirs, got)
    want = np.stack([so.horizon_margin(height.astype(np.float32), d, periodic=False).ravel() for d in dirs])
    assert np.abs(got - want).max() < 2e-3  # radians; the march clamps a hair inside the edge

    lum, vis = rng.uniform(size=(30, 50)), rng.uniform(0.2, 1.0, size=(30, 50))
    design = rng.normal(size=(30, 9))
    pen = np.append(rng.uniform(0.0, 0.1, 9), 0.0)
    coef = np.empty((50, 10))
    so.solve_under_visibility(lum, vis, design, pen, coef)
    for j in range(50):
        x = np.hstack([vis[:, j : j + 1] * design, np.ones((30, 1))])
        assert np.allclose(coef[j], np.linalg.solve(x.T @ x + np.diag(pen), x.T @ lum[:, j]), atol=1e-8)
