"""HSH: the basis is RTIViewer's, known coefficients are recovered, clipped samples are left out,
and the fit lands in the model file under its channel names."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import read_model, write_model
from cbm.fitting.models import basis
from cbm.fitting.models.hsh import fit_hsh
from cbm.fitting.models.model import Model, hsh_channels
from cbm.fitting.models.reference import render_hsh


def _capture(rgb: np.ndarray, dirs: np.ndarray) -> Capture:
    spec = CaptureSpec(Path("<test>"), tuple(LightSpec(tuple(d), None) for d in dirs), color_space="linear")
    return Capture(spec, rgb.astype(np.float32))


def _rtiviewer_weights(theta: float, phi: float) -> np.ndarray:
    """The 16 weights as RTIViewer's HSH viewer writes them, from the zenith angle and azimuth."""
    from math import cos, pi, sin, sqrt

    phi = phi + 2 * pi if phi < 0 else phi
    ct = cos(theta)
    s = sqrt(ct - ct * ct)
    return np.array([
        1 / sqrt(2 * pi), sqrt(6 / pi) * cos(phi) * s, sqrt(3 / (2 * pi)) * (-1 + 2 * ct), sqrt(6 / pi) * s * sin(phi),
        sqrt(30 / pi) * cos(2 * phi) * (-ct + ct * ct), sqrt(30 / pi) * cos(phi) * (-1 + 2 * ct) * s,
        sqrt(5 / (2 * pi)) * (1 - 6 * ct + 6 * ct * ct), sqrt(30 / pi) * (-1 + 2 * ct) * s * sin(phi),
        sqrt(30 / pi) * (-ct + ct * ct) * sin(2 * phi), 2 * sqrt(35 / pi) * cos(3 * phi) * s**3,
        sqrt(210 / pi) * cos(2 * phi) * (-1 + 2 * ct) * (-ct + ct * ct),
        2 * sqrt(21 / pi) * cos(phi) * s * (1 - 5 * ct + 5 * ct * ct),
        sqrt(7 / (2 * pi)) * (-1 + 12 * ct - 30 * ct * ct + 20 * ct**3),
        2 * sqrt(21 / pi) * s * (1 - 5 * ct + 5 * ct * ct) * sin(phi),
        sqrt(210 / pi) * (-1 + 2 * ct) * (-ct + ct * ct) * sin(2 * phi), 2 * sqrt(35 / pi) * s**3 * sin(3 * phi),
    ])  # fmt: skip


def test_basis_is_rtiviewers():
    rng = np.random.default_rng(0)
    for theta, phi in zip(rng.uniform(0, np.pi / 2, 50), rng.uniform(-np.pi, np.pi, 50)):
        lu, lv = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi)
        np.testing.assert_allclose(basis.hsh(lu, lv), _rtiviewer_weights(theta, phi), atol=1e-12)
    overhead = basis.hsh(0.0, 0.0)  # phi undefined: the terms it multiplies vanish
    assert np.isfinite(overhead).all() and overhead[[1, 3, 4, 5, 7, 8]].tolist() == [0.0] * 6
    with pytest.raises(ValueError):
        basis.hsh(0.1, 0.2, 6)


@pytest.mark.parametrize("terms", [4, 9, 16])
def test_known_coefficients_recovered(hemisphere_lights, terms):
    rng = np.random.default_rng(terms)
    dirs = hemisphere_lights(40)
    coeffs = rng.normal(0, 0.05, (4, 6, 3, terms)).astype(np.float32)
    coeffs[..., 0] += 1.0  # a positive constant term: the clamp at 0 never acts
    w = basis.hsh(*basis.light_uv(dirs), terms)
    rgb = np.einsum("hwct,nt->nhwc", coeffs, w)
    assert rgb.min() > 0
    fit = fit_hsh(_capture(rgb, dirs), terms, rows=2, progress=False)
    np.testing.assert_allclose(fit.coeffs, coeffs, atol=2e-4)
    assert fit.rmse < 1e-4


def test_clipped_samples_are_left_out(hemisphere_lights):
    rng = np.random.default_rng(1)
    dirs = hemisphere_lights(30)
    coeffs = rng.normal(0, 0.03, (3, 3, 3, 9)).astype(np.float32)
    coeffs[..., 0] += 0.9
    rgb = np.einsum("hwct,nt->nhwc", coeffs, basis.hsh(*basis.light_uv(dirs), 9))
    stored = np.round(np.clip(rgb, 0, 1) * 254).astype(np.uint8)
    stored[[2, 11, 23], 1, 1, 0] = 255  # three photos saturate one pixel's red: not its light
    spec = CaptureSpec(Path("<test>"), tuple(LightSpec(tuple(d), None) for d in dirs), color_space="linear")
    cap = Capture(spec, stored)
    assert not cap.tile(0, 3).valid[[2, 11, 23], 1, 1].any()
    fit = fit_hsh(cap, 9, progress=False)
    design = basis.hsh(*basis.light_uv(dirs), 9)
    keep = np.ones(30, bool)
    keep[[2, 11, 23]] = False
    for c in range(3):  # the clipped pixel: least squares over the other 27 photos, every channel
        ref = np.linalg.lstsq(design[keep], stored[keep, 1, 1, c] / 255.0, rcond=None)[0]
        np.testing.assert_allclose(fit.coeffs[1, 1, c], ref, atol=2e-4)


def test_fit_writes_named_channels_and_renders(tmp_path, hemisphere_lights):
    rng = np.random.default_rng(2)
    dirs = hemisphere_lights(20)
    coeffs = rng.normal(0, 0.05, (5, 4, 3, 9)).astype(np.float32)
    coeffs[..., 0] += 1.0
    rgb = np.einsum("hwct,nt->nhwc", coeffs, basis.hsh(*basis.light_uv(dirs), 9))
    fit = fit_hsh(_capture(rgb, dirs), 9, progress=False)
    path = tmp_path / "h.exr"
    write_model(path, Model(fit.channels(), {"color_space": "linear"}), "float32")
    model = read_model(path)
    assert model.models == ["hsh"] and model.hsh_terms == 9 and set(hsh_channels(9)) <= set(model.channels)
    light = make_light(dirs[3])
    np.testing.assert_allclose(render_hsh(model, [light]), rgb[3], atol=1e-4)  # reproduces a photo


def test_lrgb_form_recovers_luminance_and_chroma_and_renders_as_rgb(hemisphere_lights):
    rng = np.random.default_rng(6)
    dirs = hemisphere_lights(30)
    lum = rng.normal(0, 0.05, (4, 5, 9)).astype(np.float32)
    lum[..., 0] += 1.0
    chroma = rng.uniform(0.5, 1.5, (4, 5, 3)).astype(np.float32)
    chroma /= chroma.mean(-1, keepdims=True)
    w = basis.hsh(*basis.light_uv(dirs), 9)
    rgb = np.einsum("hwt,nt->nhw", lum, w)[..., None] * chroma
    fit = fit_hsh(_capture(rgb, dirs), 9, progress=False, form="lrgb")
    np.testing.assert_allclose(fit.coeffs, lum, atol=2e-4)
    np.testing.assert_allclose(fit.chroma, chroma, atol=2e-4)
    model = Model(fit.channels(), {"color_space": "linear"})
    assert model.models == ["hsh"] and model.hsh_form == "lrgb" and model.hsh_terms == 9
    assert model.provides("hsh.G.c4") and not model.provides("hsh.G.c9")
    np.testing.assert_allclose(render_hsh(model, [make_light(dirs[7])]), rgb[7], atol=1e-4)  # a training photo
