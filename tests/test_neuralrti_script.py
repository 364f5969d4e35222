"""scripts/eval_neuralrti.py, the numpy NeuralRTI the CBM is measured against: its gradients are
those of its loss, and its training fits a capture it can represent."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.research  # a research script's test (scripts/): -m "not research" leaves it out


@pytest.fixture(scope="module")
def nr(load_script):
    return load_script("eval_neuralrti")


def test_gradients_are_the_losss(nr):
    """Back-propagation through encoder, code and decoder against central differences (float64)."""
    rng = np.random.default_rng(0)
    enc = [p.astype(np.float64) for p in nr.layers(rng, (12, 7, 7, 3))]
    dec = [p.astype(np.float64) for p in nr.layers(rng, (5, 6, 3))]
    x, light, y = rng.normal(size=(5, 12)), rng.normal(size=(5, 2)), rng.normal(size=(5, 3))
    _, g_enc, g_dec = nr.loss_and_grads(enc, dec, x, light, y)
    for params, grads in ((enc, g_enc), (dec, g_dec)):
        for p, g in zip(params, grads):
            flat = p.reshape(-1)
            for j in range(min(6, flat.size)):
                old = flat[j]
                flat[j] = old + 1e-6
                up = nr.loss_and_grads(enc, dec, x, light, y)[0]
                flat[j] = old - 1e-6
                down = nr.loss_and_grads(enc, dec, x, light, y)[0]
                flat[j] = old
                assert abs((up - down) / 2e-6 - g.reshape(-1)[j]) < 1e-6


def test_training_relights_a_lambertian_capture(nr, hemisphere_lights):
    """Twenty epochs on a small Lambertian capture (random albedo and normal per pixel, 24 lights)
    render 8 lights it never saw well above a constant's PSNR."""
    rng = np.random.default_rng(1)
    lights, held = hemisphere_lights(24, seed=1), hemisphere_lights(8, seed=2)
    normals = rng.normal(size=(300, 3)) * [0.3, 0.3, 1.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    albedo = rng.uniform(0.3, 0.9, (300, 3))

    def photos(dirs):  # (P, N, 3) values / 256, as NeuralRTI reads 8-bit photos
        shade = np.clip(normals @ dirs.T, 0, None)[..., None] * albedo[:, None, :]
        return (np.round(np.clip(shade, 0, 1) * 255) / 256).astype(np.float32)

    train = photos(lights)
    enc, dec = nr.train(train, lights[:, :2].astype(np.float32), epochs=20, progress=False)
    truth = photos(held).transpose(1, 0, 2) * (256 / 255)
    got = nr.relight(enc, dec, train, held[:, :2].astype(np.float32)) * (256 / 255)
    constant = np.broadcast_to(train.mean(1)[None] * (256 / 255), truth.shape)
    assert nr.mean_psnr(got, truth) > nr.mean_psnr(constant, truth) + 6
