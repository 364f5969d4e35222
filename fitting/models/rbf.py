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
from cbm.fitting.models import basis, fit_space, reference
from cbm.fitting.models.model import RBF_MAX_PLANES, Model
from cbm.fitting.models.rbf_basis import SIGMA, RBFBasis, rbf_channels
from cbm.fitting.models.registry import Fitted, ModelKind, Shader, register
from cbm.fitting.models.settings import DEFAULT_RBF_PLANES
from cbm.fitting.numerics.parallel import ordered_map
from cbm.fitting.numerics.scratch import Scratch, release

#: components kept by default (a multiple of 3: relight's web format packs three to a JPEG)
DEFAULT_PLANES = DEFAULT_RBF_PLANES
#: pixels the PCA's covariance is estimated from, at most (spread evenly over the image)
PCA_PIXELS = 200_000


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


#: four components a texture; the basis they weight is a table from the metadata (``rbf_basis``)
TEXTURES = tuple((f"rbf_c{k}", tuple(f"rbf.c{4 * k + i}" for i in range(4))) for k in range(RBF_MAX_PLANES // 4))


def _defines(model: Model) -> dict[str, object]:
    rbf = RBFBasis.from_meta(model.meta)
    grid = {} if rbf.resolution is None else {"RBF_BILINEAR": None, "RBF_RESOLUTION": rbf.resolution}
    return {"RBF_PLANES": rbf.planes, "RBF_LIGHTS": len(rbf.lights), **grid}


def _uniforms(model: Model) -> dict[str, object]:
    return {
        "u_rbf_display": reference.fit_space(model, "rbf") == "display",
        "u_rbf_sigma": float(RBFBasis.from_meta(model.meta).sigma),
    }


def _basis_table(model: Model) -> dict[str, np.ndarray]:
    """The shared basis as one table: a column per capture light; row 0 its direction, row 1 the
    mean, row 2 + p component p (read by texelFetch in rbf.glsl)."""
    rbf = RBFBasis.from_meta(model.meta)
    return {"rbf_basis": np.concatenate([rbf.lights[None], rbf.mean[None], rbf.components]).astype(np.float32)}


def _per_light(model: Model):
    """On the plane a directional light is seen from one direction by every fragment: the basis
    interpolated once per light (a row per light: its mean, then its P components), not per
    fragment (rbf.glsl's RBF_PRECOMPUTED path)."""
    rbf = RBFBasis.from_meta(model.meta)

    def table(directions: np.ndarray) -> np.ndarray:
        rows = np.zeros((max(len(directions), 1), rbf.planes + 1, 3), np.float32)
        for i, direction in enumerate(directions):
            mean, comps = rbf.at(direction)
            rows[i, 0], rows[i, 1:] = mean, comps
        return rows

    return table


register(
    ModelKind(
        "rbf",
        _fit,
        parts=fit_space.parts("rbf"),
        chooses_space=True,
        describe=lambda model: fit_space.describe(model, "rbf"),
        channels=lambda options: len(rbf_channels(options.rbf_planes)),
        in_parts=False,  # its PCA is image-wide: a band alone would find other components
        holds=lambda model: model.rbf_planes > 0,
        textures=TEXTURES,
        light=reference.rbf_light,
        at_lights=reference.rbf_at_lights,
        normals=reference.rbf_surface_normals,
        shader=Shader(
            "rbf.glsl",
            defines=_defines,
            forms=lambda: (
                {"RBF_PLANES": DEFAULT_PLANES, "RBF_LIGHTS": 49},
                {"RBF_PLANES": DEFAULT_PLANES, "RBF_LIGHTS": 64, "RBF_BILINEAR": None, "RBF_RESOLUTION": 8},
            ),
            uniforms=_uniforms,
            tables=_basis_table,
            per_light=_per_light,
        ),
        rank=lambda model: 2,  # after HSH: docs/results.md, "Bases"
    )
)
