"""A synthetic model written down in closed form (PTM + CBM) and, on request, the HSH and RBF of
its Lambertian shading fitted at 49 lights: the render benchmark's input."""

from __future__ import annotations

import numpy as np

from cbm.fitting.models.model import CBM_CHANNELS, PTM_CHANNELS, Model

#: lights the HSH and RBF of :func:`synthetic_model` are fitted at (a spiral over the hemisphere)
SAMPLE_LIGHTS = 49


def synthetic_model(height: int, width: int | None = None, seed: int = 0, extra: tuple[str, ...] = ()) -> Model:
    """A plausible PTM + CBM model of a bumpy two-colour checkerboard (8 x 8 cells): Lambertian
    direct term, shadows on the side of each bump facing away from the light, a specular lobe on
    the warm cells and a weak Gaussian global term, built in memory.

    Deterministic for a given size and seed: the render benchmark's input (``cbm bench --render``),
    and a model whose every term is known for the renderer's tests.  ``extra`` may ask for "hsh"
    (9 terms per colour) and "rbf" (18 components) of the unshadowed Lambertian shading
    ``tint * rho * max(n . l, 0)`` at :data:`SAMPLE_LIGHTS` lights, and "lobe": the default CBM
    variant (hsh-lobe) in place of the thesis's.
    """
    width = width or height
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    x, y = (x + 0.5) / width, (y + 0.5) / height
    phase = rng.uniform(0, 2 * np.pi, 2).astype(np.float32)
    nx = 0.6 * np.sin(2 * np.pi * 12 * x + phase[0]) * np.cos(2 * np.pi * 9 * y)
    ny = 0.6 * np.cos(2 * np.pi * 10 * x) * np.sin(2 * np.pi * 14 * y + phase[1])
    norm = np.sqrt(nx * nx + ny * ny + 1.0)
    nx, ny, nz = nx / norm, ny / norm, 1.0 / norm
    warm = ((np.floor(8 * x) + np.floor(8 * y)) % 2).astype(np.float32)
    tint = warm[..., None] * np.float32([1.0, 0.62, 0.38]) + (1 - warm[..., None]) * np.float32([0.42, 0.6, 1.0])
    rho = 0.3 + 0.15 * warm
    zero, one = np.zeros_like(nx), np.ones_like(nx)
    g = 0.03 * rho  # global term ~ g exp(-(lu^2 + lv^2)) ~ g (1 - lu^2 - lv^2): PTM = unshadowed direct + that
    planes = [-g, -g, zero, rho * nx, rho * ny, rho * nz + g]
    planes += [tint[..., i] for i in range(3)]
    planes += [zero, zero, zero, 3.0 * nx, 3.0 * ny, np.full_like(nx, 0.6)]  # shadow classifier
    planes += [rho * nx, rho * ny, rho * nz]  # direct (bilinear)
    planes += [0.5 * warm, 2 * nx * nz, 2 * ny * nz, np.full_like(nx, 0.08)]  # specular lobe
    planes += [one, one, zero, zero, zero, np.log(g)]  # Gaussian global
    planes += [tint[..., i] for i in range(3)] + [tint[..., i] ** 2 for i in range(3)] + [one] * 3
    channels = {name: np.ascontiguousarray(p, dtype=np.float32) for name, p in zip(PTM_CHANNELS + CBM_CHANNELS, planes)}
    meta = {
        "color_space": "srgb",
        "cbm": {"global_model": "gaussian", "direct_model": "bilinear", "shadow_softness": 0.5},
    }
    model = Model(channels, meta)
    if extra:
        normal = np.stack([nx, ny, nz], axis=-1)
        _add_fitted(model, tint * rho[..., None], normal, extra)
    return model


def _as_lobe_cbm(model: Model, rho: np.ndarray, normal: np.ndarray, dirs: np.ndarray, step: int) -> None:
    """Replace ``model``'s CBM by the default variant's (hsh-lobe) of the same surface: the
    luminance HSH (16 terms) of ``rho * max(n . l, 0)`` at the sample lights ``dirs``, the thesis
    CBM's lobe, colours and global term's colour kept."""
    from cbm.fitting.models import basis
    from cbm.fitting.models.model import CBM_CHANNELS, CBM_LOBE_TERMS

    c = model.channels
    h, w = model.shape
    pinv = np.linalg.pinv(basis.hsh(dirs[:, 0], dirs[:, 1], CBM_LOBE_TERMS)).astype(np.float32)  # (16, N)
    coeffs = np.empty((h, w, CBM_LOBE_TERMS), np.float32)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        shade = np.maximum(np.einsum("hwc,nc->nhw", normal[r0:r1], dirs), 0.0) * rho[r0:r1]
        coeffs[r0:r1] = (pinv @ shade.reshape(len(dirs), -1)).T.reshape(r1 - r0, w, CBM_LOBE_TERMS)
    lobe = {f"cbm.direct.c{i}": coeffs[..., i] for i in range(CBM_LOBE_TERMS)}
    lobe.update({f"cbm.spec.{k}": c[f"cbm.spec.{k}"] for k in ("mu_x", "mu_y", "delta", "R", "G", "B")})
    lobe["cbm.spec.eta"] = np.ones((h, w), np.float32)
    for k in "RGB":
        lobe[f"cbm.spec.{k}"] = c["cbm.spec.eta"] * c[f"cbm.spec.{k}"]
        lobe[f"cbm.global.{k}"] = np.exp(c["cbm.global.k"]) * c[f"cbm.global.{k}"]
        lobe[f"cbm.direct.{k}"] = c[f"cbm.direct.{k}"]
    for name in CBM_CHANNELS:
        del c[name]
    c.update({k: np.ascontiguousarray(v, np.float32) for k, v in lobe.items()})
    model.meta["cbm"] = {"variant": "hsh-lobe", "light_basis": "stereographic", "space": "display"}


def _add_fitted(model: Model, albedo: np.ndarray, normal: np.ndarray, extra: tuple[str, ...]) -> None:
    """Fit the HSH and/or RBF of ``albedo * max(n . l, 0)`` at the sample lights, row band by band."""
    from cbm.fitting.models import basis
    from cbm.fitting.models.model import hsh_channels
    from cbm.fitting.models.rbf import pca
    from cbm.fitting.models.rbf_basis import SIGMA, RBFBasis, rbf_channels

    k = np.arange(SAMPLE_LIGHTS) + 0.5
    r = 0.95 * np.sqrt(k / SAMPLE_LIGHTS)
    theta = k * np.pi * (3.0 - np.sqrt(5.0))
    dirs = np.stack([r * np.cos(theta), r * np.sin(theta), np.sqrt(1 - r * r)], axis=1)
    h, w = model.shape
    step = max(1, (1 << 20) // (w * SAMPLE_LIGHTS))

    def samples(r0: int, r1: int) -> np.ndarray:  # (N, rows * W * 3)
        shade = np.maximum(np.einsum("hwc,nc->nhw", normal[r0:r1], dirs), 0.0)[..., None] * albedo[r0:r1]
        return shade.reshape(SAMPLE_LIGHTS, -1).astype(np.float32)

    if "hsh" in extra:
        pinv = np.linalg.pinv(basis.hsh(dirs[:, 0], dirs[:, 1], 9)).astype(np.float32)  # (9, N)
        coeffs = np.empty((h, w, 3, 9), np.float32)
        for r0 in range(0, h, step):
            r1 = min(h, r0 + step)
            coeffs[r0:r1] = (pinv @ samples(r0, r1)).T.reshape(r1 - r0, w, 3, 9)
        model.channels.update({n: coeffs[..., i // 9, i % 9] for i, n in enumerate(hsh_channels(9))})
    if "lobe" in extra:
        _as_lobe_cbm(model, np.linalg.norm(albedo, axis=-1) / np.sqrt(3.0), normal, dirs, step)
    if "rbf" in extra:
        sub = samples(0, min(h, step)).reshape(SAMPLE_LIGHTS, -1, 3).transpose(1, 0, 2).reshape(-1, 3 * SAMPLE_LIGHTS)
        mean, comps = pca(sub, 18)
        coeffs = np.empty((h, w, 18), np.float32)
        for r0 in range(0, h, step):
            r1 = min(h, r0 + step)
            s = samples(r0, r1).reshape(SAMPLE_LIGHTS, -1, 3).transpose(1, 0, 2).reshape(-1, 3 * SAMPLE_LIGHTS)
            coeffs[r0:r1] = ((s - mean) @ comps.T).reshape(r1 - r0, w, 18)
        model.channels.update({n: coeffs[..., p] for p, n in enumerate(rbf_channels(18))})
        rbf = RBFBasis(dirs, mean.reshape(SAMPLE_LIGHTS, 3), comps.reshape(18, SAMPLE_LIGHTS, 3), SIGMA * 2)
        model.meta["rbf"] = rbf.meta()
