"""The RBF's render side (:mod:`cbm.fitting.models.rbf` fits it): its channels, relight's
renormalised Gaussian weights of the capture's lights at a light, and :class:`RBFBasis`, the
shared mean and components those weights interpolate (the model file's ``meta["rbf"]``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm.fitting.models import basis

#: relight's default Gaussian width, in chord distance between unit vectors (about 7 degrees)
SIGMA = 0.125
#: a normalised weight at most this is dropped (relight's threshold)
WEIGHT_CUT = 0.001


def rbf_channels(planes: int) -> tuple[str, ...]:
    return tuple(f"rbf.c{p}" for p in range(planes))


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
    """The shared part of an RBF: lights (N, 3) unit, mean (N, 3), components (P, N, 3), sigma."""

    lights: np.ndarray
    mean: np.ndarray
    components: np.ndarray
    sigma: float = SIGMA

    @property
    def planes(self) -> int:
        return self.components.shape[0]

    def at(self, direction) -> tuple[np.ndarray, np.ndarray]:
        """m(L) (3,) and E(L) (P, 3) at a unit light direction."""
        w = light_weights(self.lights, direction, self.sigma)
        return w @ self.mean, np.einsum("i,pic->pc", w, self.components)

    def meta(self) -> dict:
        return {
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
        except (TypeError, KeyError, ValueError):
            raise ModelFileError("the RBF metadata is missing or damaged; refit: cbm fit --models rbf") from None
        n = len(lights)
        if lights.shape != (n, 3) or mean.shape != (n, 3) or comps.ndim != 3 or comps.shape[1:] != (n, 3):
            shapes = f"{lights.shape}, {mean.shape}, {comps.shape}"
            raise ModelFileError(f"the RBF metadata has mismatched shapes {shapes}; refit: cbm fit --models rbf")
        if not (np.isfinite(lights).all() and np.isfinite(mean).all() and np.isfinite(comps).all() and sigma > 0):
            raise ModelFileError("the model's RBF metadata holds non-finite values; refit with cbm fit --models rbf")
        return cls(basis.unit(lights), mean, comps, sigma)
