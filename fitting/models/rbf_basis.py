"""The RBF's render side (:mod:`cbm.fitting.models.rbf` fits it): its channels, relight's
renormalised Gaussian weights of the capture's lights at a light, and :class:`RBFBasis`, the
shared mean and components those weights interpolate (the model file's ``meta["rbf"]``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbm.fitting.models import basis

#: relight's default Gaussian width, in chord distance between unit vectors (about 7 degrees)
SIGMA = 0.125
#: a normalised weight at most this is dropped (relight's threshold)
WEIGHT_CUT = 0.001


def rbf_channels(planes: int) -> tuple[str, ...]:
    return tuple(f"rbf.c{p}" for p in range(planes))


#: the sides of relight's bilinear grid cbm reads (relight writes 8)
GRID_RESOLUTIONS = (2, 64)


def grid_directions(resolution: int) -> np.ndarray:
    """(R * R, 3) unit directions of relight's bilinear grid nodes, node x + y R: the inverse of
    :func:`grid_weights`' mapping (an octahedral map turned 45 degrees)."""
    t = np.linspace(-1.0, 1.0, resolution)
    u, v = np.meshgrid(t, t)  # u along x, v along y; row y
    lx, ly = (u - v) / 2.0, (u + v) / 2.0
    d = np.stack([lx, ly, 1.0 - np.abs(lx) - np.abs(ly)], -1).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def grid_weights(resolution: int, direction) -> np.ndarray:
    """(R * R,) weights of relight's bilinear grid at a unit ``direction`` (OpenLIME's
    ``BLN.lightWeights``): (x, y) = ((lx + ly) / s, (ly - lx) / s) with s = |lx| + |ly| + |lz|, taken
    from [-1, 1] to the grid's [0, R - 1], and the four nodes around it weighted bilinearly."""
    lx, ly, lz = (float(c) for c in direction)
    s = abs(lx) + abs(ly) + abs(lz)
    x = ((lx + ly) / s + 1.0) / 2.0 * (resolution - 1)
    y = ((ly - lx) / s + 1.0) / 2.0 * (resolution - 1)
    sx = min(resolution - 2, max(0, math.floor(x)))
    sy = min(resolution - 2, max(0, math.floor(y)))
    dx, dy = x - sx, y - sy
    w = np.zeros(resolution * resolution)
    for cx, cy, k in ((0, 0, (1 - dx) * (1 - dy)), (1, 0, dx * (1 - dy)), (0, 1, (1 - dx) * dy), (1, 1, dx * dy)):
        w[sx + cx + (sy + cy) * resolution] += k
    return w


def light_weights(lights: np.ndarray, direction, sigma: float = SIGMA) -> np.ndarray:
    """(N,) weights of the capture's ``lights`` (N, 3) at a unit ``direction`` (see the module docstring)."""
    d = np.asarray(direction, np.float64)
    d2 = np.sum((np.asarray(lights, np.float64) - d) ** 2, axis=1)
    w = np.exp(-d2 / (sigma * sigma))
    total = w.sum()
    if total <= 0.0:  # far from every light (below the horizon): the nearest one alone
        w = (d2 == d2.min()).astype(np.float64)
        total = w.sum()
    w /= total
    w[w <= WEIGHT_CUT] = 0.0
    return w / w.sum()


@dataclass(frozen=True)
class RBFBasis:
    """The shared part of an RBF: lights (N, 3) unit, mean (N, 3), components (P, N, 3), sigma;
    ``resolution``: relight's bilinear type instead, whose N = R * R "lights" are the nodes of a grid
    interpolated bilinearly (:func:`grid_weights`, their directions :func:`grid_directions`)."""

    lights: np.ndarray
    mean: np.ndarray
    components: np.ndarray
    sigma: float = SIGMA
    resolution: int | None = None

    @property
    def planes(self) -> int:
        return self.components.shape[0]

    def at(self, direction) -> tuple[np.ndarray, np.ndarray]:
        """m(L) (3,) and E(L) (P, 3) at a unit light direction."""
        if self.resolution is not None:
            w = grid_weights(self.resolution, np.asarray(direction, np.float64) / np.linalg.norm(direction))
        else:
            w = light_weights(self.lights, direction, self.sigma)
        return w @ self.mean, np.einsum("i,pic->pc", w, self.components)

    def meta(self) -> dict:
        grid = {} if self.resolution is None else {"interpolation": "bilinear", "resolution": self.resolution}
        return {
            **grid,
            "sigma": float(self.sigma),
            "lights": np.round(self.lights, 9).tolist(),
            "mean": self.mean.astype(np.float32).tolist(),
            "components": self.components.astype(np.float32).tolist(),
        }

    @classmethod
    def from_meta(cls, meta: dict) -> RBFBasis:
        from cbm.fitting.core.errors import ModelFileError

        r = meta.get("rbf")
        try:
            lights = np.asarray(r["lights"], np.float64)
            mean = np.asarray(r["mean"], np.float64)
            comps = np.asarray(r["components"], np.float64)
            sigma = float(r.get("sigma", SIGMA))
            resolution = int(r["resolution"]) if r.get("interpolation") == "bilinear" else None
        except (TypeError, KeyError, ValueError):
            raise ModelFileError("the RBF metadata is missing or damaged; refit: cbm fit --models rbf") from None
        n = len(lights)
        if lights.shape != (n, 3) or mean.shape != (n, 3) or comps.ndim != 3 or comps.shape[1:] != (n, 3):
            shapes = f"{lights.shape}, {mean.shape}, {comps.shape}"
            raise ModelFileError(f"the RBF metadata has mismatched shapes {shapes}; refit: cbm fit --models rbf")
        if not (np.isfinite(lights).all() and np.isfinite(mean).all() and np.isfinite(comps).all() and sigma > 0):
            raise ModelFileError("the model's RBF metadata holds non-finite values; refit with cbm fit --models rbf")
        lo, hi = GRID_RESOLUTIONS
        if resolution is not None and not (lo <= resolution <= hi and n == resolution * resolution):
            raise ModelFileError(f"the RBF metadata's bilinear grid of {resolution} does not hold {n} nodes; refit")
        return cls(basis.unit(lights), mean, comps, sigma, resolution)
