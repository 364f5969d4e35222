"""A synthetic PTM + CBM model written down in closed form (no fit): the render benchmark's input."""

from __future__ import annotations

import numpy as np

from cbm.fitting.io.modelfile import CBM_CHANNELS, PTM_CHANNELS, Model


def synthetic_model(height: int, width: int | None = None, seed: int = 0) -> Model:
    """A plausible PTM + CBM model of a bumpy two-colour checkerboard (8 x 8 cells): Lambertian
    direct term, shadows on the side of each bump facing away from the light, a specular lobe on
    the warm cells and a weak Gaussian global term, built in memory.

    Deterministic for a given size and seed: the render benchmark's input (``cbm bench --render``),
    and a model whose every term is known for the renderer's tests.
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
    return Model(channels, meta)
