"""RBF: relight's weights, a PCA that keeps what it can, training photos reproduced, and the
metadata that carries the basis through the model file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.core.errors import ModelFileError
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import read_model, write_model
from cbm.fitting.models.model import Model
from cbm.fitting.models.rbf import fit_rbf, pca
from cbm.fitting.models.rbf_basis import WEIGHT_CUT, RBFBasis, light_weights
from cbm.fitting.models.reference import render_rbf


def _capture(rgb: np.ndarray, dirs: np.ndarray) -> Capture:
    spec = CaptureSpec(Path("<test>"), tuple(LightSpec(tuple(d), None) for d in dirs), color_space="linear")
    return Capture(spec, rgb.astype(np.float32))


def test_weights_are_relights(hemisphere_lights):
    lights = hemisphere_lights(40)
    rng = np.random.default_rng(0)
    for _ in range(20):
        d = rng.normal(size=3)
        d[2] = abs(d[2]) + 0.2
        d /= np.linalg.norm(d)
        w = light_weights(lights, d, 0.2)
        # relight's lightWeightsRbf: exp(-|n - l|^2 / sigma^2), normalised, <= 0.001 dropped, renormalised
        raw = np.exp(-np.sum((lights - d) ** 2, axis=1) / 0.04)
        raw /= raw.sum()
        raw[raw <= WEIGHT_CUT] = 0
        np.testing.assert_allclose(w, raw / raw.sum(), rtol=1e-12)
    assert light_weights(lights, lights[7], 0.05).argmax() == 7  # a capture light weighs itself most
    far = light_weights(lights, (0.0, 0.0, -1.0), 0.001)  # every weight underflows: the nearest light
    assert far.sum() == pytest.approx(1.0) and np.count_nonzero(far) >= 1


def test_pca_components_are_orthonormal_and_ordered():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 3)) @ np.diag([5.0, 2.0, 0.5]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
    mean, comps = pca(x, 3)
    np.testing.assert_allclose(comps @ comps.T, np.eye(3), atol=1e-10)
    var = np.var((x - mean) @ comps.T, axis=0)
    assert var[0] > var[1] > var[2]


def test_full_rank_fit_reproduces_the_training_photos(hemisphere_lights):
    rng = np.random.default_rng(2)
    dirs = hemisphere_lights(12)
    rgb = rng.uniform(0.05, 0.9, (12, 6, 5, 3))
    fit = fit_rbf(_capture(rgb, dirs), planes=36, sigma=0.01, progress=False)  # all 3N components
    assert fit.rmse < 1e-5
    model = Model(fit.channels(), {"color_space": "linear", "rbf": fit.basis.meta()})
    for i in (0, 5, 11):  # a narrow kernel at a capture light: that photo
        np.testing.assert_allclose(render_rbf(model, [make_light(dirs[i])]), rgb[i], atol=1e-4)


def test_fewer_components_keep_most_of_the_variance(hemisphere_lights):
    rng = np.random.default_rng(3)
    dirs = hemisphere_lights(20)
    shading = np.clip(dirs @ np.array([0.3, 0.2, 0.9]), 0, None)  # a Lambertian scene: low rank
    albedo = rng.uniform(0.2, 0.8, (8, 8, 3))
    rgb = shading[:, None, None, None] * albedo + rng.normal(0, 0.002, (20, 8, 8, 3))
    assert fit_rbf(_capture(rgb, dirs), planes=3, progress=False).rmse < 0.01


def test_the_basis_survives_the_model_file(tmp_path, hemisphere_lights):
    rng = np.random.default_rng(4)
    dirs = hemisphere_lights(15)
    rgb = rng.uniform(0.1, 0.8, (15, 4, 6, 3))
    fit = fit_rbf(_capture(rgb, dirs), planes=9, progress=False)
    write_model(
        tmp_path / "r.exr", Model(fit.channels(), {"color_space": "linear", "rbf": fit.basis.meta()}), "float32"
    )
    back = read_model(tmp_path / "r.exr")
    assert back.models == ["rbf"] and back.rbf_planes == 9
    light = make_light((0.2, 0.3, 0.93))
    model = Model(fit.channels(), {"color_space": "linear", "rbf": fit.basis.meta()})
    np.testing.assert_allclose(render_rbf(back, [light]), render_rbf(model, [light]), atol=1e-5)
    for damaged in ({"lights": "x"}, {**fit.basis.meta(), "mean": [[0.0, 0.0, 0.0]]}):
        with pytest.raises(ModelFileError, match="RBF metadata"):
            RBFBasis.from_meta({"rbf": damaged})
