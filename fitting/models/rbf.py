"""RBF: the samples themselves, compressed by PCA and interpolated over light directions with a
Gaussian radial basis, as relight fits and OpenLIME shows them (relight's ``rtibuilder.cpp``
``pickBasePCA`` and ``rti.cpp`` ``lightWeightsRbf``).

Per pixel the N samples (N lights x R, G, B) form one 3N-vector ``v``; a PCA over the image gives a
shared mean ``m`` and ``P`` components ``E_p`` (3N each, unit length), and each pixel keeps its
coefficients ``c_p = (v - m) . E_p`` (channels ``rbf.c0`` ..).  At a light ``L`` (unit vector)::

    w_i   = exp(-|L - l_i|^2 / sigma^2)          over the capture's lights l_i (chord distance)
    w_i  /= sum w;  w_i = 0 where w_i <= 0.001;  w_i /= sum w       (relight's renormalised weights)
    m(L)  = sum_i w_i m_i,   E_p(L) = sum_i w_i E_p,i               (each an RGB triple)
    value = max(0, m(L) + sum_p c_p E_p(L))

a weighted average of the per-light basis, not an exact interpolation.  The mean, components,
lights and sigma are the model file's metadata (``meta["rbf"]``); the fit uses every sample
(clipped ones too: a PCA needs them all).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.core.progress import Progress
from cbm.fitting.models import basis
from cbm.fitting.models.registry import Fitted, ModelKind, register
from cbm.fitting.models.settings import DEFAULT_RBF_PLANES
from cbm.fitting.numerics.parallel import ordered_map
from cbm.fitting.numerics.scratch import Scratch, release

#: relight's default Gaussian width, in chord distance between unit vectors (about 7 degrees)
SIGMA = 0.125
#: components kept by default (a multiple of 3: relight's web format packs three to a JPEG)
DEFAULT_PLANES = DEFAULT_RBF_PLANES
#: a normalised weight at most this is dropped (relight's threshold)
WEIGHT_CUT = 0.001
#: pixels the PCA's covariance is estimated from, at most (spread evenly over the image)
PCA_PIXELS = 200_000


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


@dataclass(frozen=True)
class RBFFit:
    """coeffs : (H, W, P);  basis : the shared part;  rmse : training RMSE (fit space units)."""

    coeffs: np.ndarray
    basis: RBFBasis
    rmse: float

    def channels(self) -> dict[str, np.ndarray]:
        return {name: self.coeffs[..., p] for p, name in enumerate(rbf_channels(self.coeffs.shape[-1]))}


def pca(samples: np.ndarray, planes: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and the ``planes`` principal components (planes, D), unit length, largest first,
    of (M, D) sample vectors."""
    x = np.asarray(samples, np.float64)
    mean = x.mean(axis=0)
    xc = x - mean
    cov = xc.T @ xc / max(len(x) - 1, 1)
    vals, vecs = np.linalg.eigh(cov)
    order = np.argsort(vals)[::-1][:planes]
    comps = vecs[:, order].T
    # a sign convention, so that refits of one capture agree: each component's largest entry positive
    sign = np.sign(comps[np.arange(len(comps)), np.argmax(np.abs(comps), axis=1)])
    return mean, comps * np.where(sign == 0, 1.0, sign)[:, None]


def fit_rbf(
    capture: Capture,
    planes: int = DEFAULT_PLANES,
    sigma: float = SIGMA,
    rows: int | None = None,
    progress: bool | None = None,
    space: str = "linear",
    scratch: Scratch | None = None,
) -> RBFFit:
    """Fit an RBF of ``planes`` components to a capture's full photos, in ``space``: "linear"
    radiance or the capture's "display" values (:meth:`Capture.tile`)."""
    n = capture.n_lights
    if not 1 <= planes <= 3 * n:
        raise ValueError(f"an RBF of {n} lights has 1 to {3 * n} components, not {planes}")
    h, w = capture.shape
    bands = capture.bands(rows)
    take = max(1, int(np.ceil(h * w / PCA_PIXELS)))

    def samples(band) -> np.ndarray:  # (pixels, 3N), light-major then R, G, B (relight's order)
        v = capture.tile(*band, space).full
        return np.ascontiguousarray(np.moveaxis(v.reshape(n, -1, 3), 1, 0).reshape(-1, 3 * n), np.float32)

    with Progress(2 * h, "fitting RBF", progress) as bar:

        def subsample(band) -> np.ndarray:
            return samples(band)[::take]

        sub = []
        for (r0, r1), s in zip(bands, ordered_map(subsample, bands)):
            sub.append(s)
            bar.advance(r1 - r0)
        mean, comps = pca(np.concatenate(sub), planes)
        scratch = scratch or Scratch()  # the output: in memory, or spilled (each band handed back)
        coeffs = scratch.empty((h, w, planes), np.float32)
        m32, c32 = mean.astype(np.float32), comps.astype(np.float32)

        def project(band) -> float:
            r0, r1 = band
            s = samples(band) - m32
            c = s @ c32.T
            coeffs[r0:r1] = c.reshape(r1 - r0, w, planes)
            release(coeffs, r0, r1)
            r = s - c @ c32
            return float(np.sum(r * r, dtype=np.float64))

        sse = 0.0
        for (r0, r1), e in zip(bands, ordered_map(project, bands)):
            sse += e
            bar.advance(r1 - r0)
    rbf = RBFBasis(basis.unit(capture.directions), mean.reshape(n, 3), comps.reshape(planes, n, 3), sigma)
    return RBFFit(coeffs, rbf, float(np.sqrt(sse / max(h * w * 3 * n, 1))))


def _fit(capture: Capture, options, space: str | None, band=None) -> Fitted:
    fit = fit_rbf(
        capture, options.rbf_planes, rows=options.rows, progress=options.progress, space=space, scratch=options.scratch
    )
    return Fitted(fit.channels(), fit.rmse, {"space": space, **fit.basis.meta()})


# its PCA is image-wide: a band alone would find other components
register(ModelKind("rbf", _fit, channels=lambda options: len(rbf_channels(options.rbf_planes)), in_parts=False))
