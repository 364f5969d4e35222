"""Procedural capture simulator: known-truth stand-ins for the thesis's sponge, cloth, granite and sand.

A surface is a periodic height field (pixel units) with RGB albedo and Blinn-Phong specular maps.  For
a light ``l`` (unit, toward the light; x right, y up, z toward the camera; orthographic camera looking
down -z) it is rendered as

    D = exposure * V * (albedo * max(0, n.l) + ks * max(0, n_s.h)^shininess * tint)
    G = exposure * albedo * (ss * blur_sigma(albedo * E * P) + ambient * mean(albedo * E * P))

with ``V`` the cast-shadow visibility of a small disc light (marching the height field toward the
light), ``E = V * max(0, n.l)`` the direct irradiance, ``P`` the projected pattern (1 for a full
photo) and ``blur_sigma`` a periodic Gaussian standing in for sub-surface scattering and short-range
inter-reflection; the mean term is the far-field inter-reflection.  A pattern photo is
``D * P_k + G[P_k]``: its global part is only approximately ``lit_fraction * G``, as in a real
capture, so Nayar's separation is approximate too.  Photos go through a sensor model (read + shot
noise, 8-bit sRGB with clipping).

Everything is vectorised over pixels; Python loops run over lights, patterns and march steps only.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import scipy.fft
from scipy.spatial import cKDTree

from cbm.fitting.colour import FLOAT, grey, to_uint8
from cbm.fitting.errors import CbmError
from cbm.fitting.io.atomic import write_text
from cbm.fitting.io.capture import lp_text, manifest_document
from cbm.fitting.io.images import write_exr_rgb, write_png
from cbm.fitting.progress import Progress

SURFACES = ("sponge", "cloth", "granite", "sand")

#: Elevation band of the training lights, degrees above the surface plane.
ELEVATION_RANGE_DEG = (15.0, 80.0)
#: Linear value of the median pixel under an overhead light (sRGB about 137: mid-range).
MID_GREY = 0.25
#: Signal (linear) at which shot-noise variance equals read-noise variance.
SHOT_KNEE = 0.1

SIM_FORMAT = "cbm-sim"
SIM_VERSION = 1

_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
# Independent random streams derived from the user's seed (np.random.default_rng([seed, stream])).
_STREAM_SURFACE, _STREAM_LIGHTS, _STREAM_HELDOUT, _STREAM_SENSOR = 0, 1, 2, 3


@dataclass(frozen=True)
class SimOptions:
    """What to simulate.  ``noise`` is the read-noise std in 8-bit linear units (shot noise scales with it;
    0 gives a noise-free, only quantised, sensor).  ``n_patterns`` = 0 writes no pattern photos."""

    surface: str = "sponge"
    size: int = 256
    n_lights: int = 30
    n_heldout: int = 6
    n_patterns: int = 16
    checker: int = 8
    black_level: float = 0.0
    noise: float = 0.75
    seed: int = 0

    def __post_init__(self) -> None:
        if self.surface not in SURFACES:
            raise CbmError(f"unknown surface '{self.surface}'; choose one of {', '.join(SURFACES)}")
        if self.size < 16:
            raise CbmError(f"size {self.size} is too small; use at least 16 pixels")
        if self.n_lights < 1 or self.n_heldout < 0:
            raise CbmError("need at least one training light and a non-negative number of held-out lights")
        if self.n_patterns == 1 or self.n_patterns < 0:
            raise CbmError(f"n_patterns {self.n_patterns}: use 0 (no patterns) or at least 2 shifted checkerboards")
        if self.checker < 1:
            raise CbmError(f"checker square {self.checker} px: must be at least 1")
        if not 0.0 <= self.black_level < 1.0:
            raise CbmError(f"black level {self.black_level}: must be in [0, 1)")
        if self.noise < 0:
            raise CbmError(f"noise {self.noise}: must be >= 0")


@dataclass(frozen=True)
class Surface:
    """A procedural material sample; maps are (H, W) or (H, W, C), periodic in both axes."""

    name: str
    height: np.ndarray  # (H, W) float32, pixel units, larger = nearer the camera
    albedo: np.ndarray  # (H, W, 3) float32 diffuse reflectance
    ks: np.ndarray  # (H, W) float32 specular strength
    shininess: np.ndarray  # (H, W) float32 Blinn-Phong exponent
    spec_tilt: np.ndarray  # (H, W, 2) float32 extra slope (d/dx, d/dy_up) of the specular facet (mica flakes)
    spec_tint: tuple[float, float, float]
    subsurface: float  # weight of the blurred (short-range) global term
    sigma_px: float  # its Gaussian radius, pixels
    ambient: float  # weight of the far-field inter-reflection term
    penumbra_deg: float  # angular radius of the light (half the shadow transition width)
    params: dict = field(default_factory=dict)  # generator parameters, for sim.json


# --------------------------------------------------------------------------------------------------
# Procedural building blocks (all periodic, so shadows, blur and weave wrap around without seams)


def _blurred_noise(rng: np.random.Generator, size: int, sigma: float | tuple[float, float]) -> np.ndarray:
    """Periodic Gaussian-filtered white noise, zero mean, unit std: (size, size) float32.

    ``sigma`` in pixels, one value or (along y, along x) for streaks.
    """
    sy, sx = (sigma, sigma) if np.isscalar(sigma) else sigma
    white = rng.standard_normal((size, size)).astype(FLOAT)
    fy = scipy.fft.fftfreq(size).astype(FLOAT)[:, None]
    fx = scipy.fft.rfftfreq(size).astype(FLOAT)[None, :]
    tf = np.exp(-2.0 * math.pi**2 * ((sy * fy) ** 2 + (sx * fx) ** 2))
    out = scipy.fft.irfft2(scipy.fft.rfft2(white) * tf, s=(size, size))
    return ((out - out.mean()) / max(float(out.std()), 1e-12)).astype(FLOAT)  # guard: constant field


def _pixel_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) index grids, each float32 of ``shape`` (H, W)."""
    r, c = np.mgrid[0:shape[0], 0:shape[1]].astype(FLOAT)
    return r, c


def _cells(rng: np.random.Generator, size: int, spacing: float, k: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Periodic Voronoi cells of random sites about ``spacing`` px apart.

    Returns the distances to the ``k`` nearest sites (size, size, k) and their indices (size, size, k).
    """
    n_sites = max(int(size * size / spacing**2), k)
    sites = rng.uniform(0.0, size, (n_sites, 2))
    r, c = _pixel_grid((size, size))
    tree = cKDTree(sites, boxsize=size)
    dist, idx = tree.query(np.stack([r.ravel(), c.ravel()], axis=1), k=k)
    return dist.reshape(size, size, k).astype(FLOAT), idx.reshape(size, size, k)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """3x^2 - 2x^3 on x clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _constant(size: int, value: float) -> np.ndarray:
    """A (size, size) float32 map filled with ``value``."""
    return np.full((size, size), value, FLOAT)


def _sponge(rng: np.random.Generator, size: int) -> Surface:
    """Foam: round pores of two sizes (thresholded noise) with steep walls, deep and dark inside."""
    pores = np.zeros((size, size), FLOAT)  # 0 on the foam's top surface, 1 deep inside a pore
    for sigma, threshold in ((3.5, 0.55), (1.6, 0.9)):
        n = _blurred_noise(rng, size, sigma)
        # The rim spans 0.3 noise units (under a pixel at these scales): sharp rims, sharp cast shadows;
        # the floor keeps sinking toward the pore's centre.
        rim = _smoothstep((n - threshold) / 0.3)
        pores = np.maximum(pores, rim * (0.55 + 0.45 * _smoothstep((n - threshold) / 1.2)))
    depth = 18.0 + 5.0 * _blurred_noise(rng, size, 10.0)
    height = -np.clip(depth, 6.0, None) * pores + 1.2 * _blurred_noise(rng, size, 6.0) \
        + 0.3 * _blurred_noise(rng, size, 1.0)
    tone = 1.0 + 0.08 * _blurred_noise(rng, size, 3.0)
    albedo = np.array([0.80, 0.62, 0.17], FLOAT) * tone[..., None]
    albedo *= (1.0 - 0.3 * pores)[..., None]  # pore interiors slightly darker (denser fibres)
    ks = (0.10 * (1.0 - pores)).astype(FLOAT)
    return Surface("sponge", height.astype(FLOAT), albedo.astype(FLOAT), ks, _constant(size, 14.0),
                   np.zeros((size, size, 2), FLOAT), (1.0, 1.0, 0.9),
                   subsurface=0.45, sigma_px=5.0, ambient=0.3, penumbra_deg=2.0,
                   params={"pore_scales_px": [3.5, 1.6], "pore_depth_px": 18.0})


def _cloth(rng: np.random.Generator, size: int) -> Surface:
    """Plain over/under weave of round threads with deep gaps, fibre streaks and satin sheen."""
    period, radius, undulation, half_width = 12.0, 3.5, 1.8, 0.42
    r, c = _pixel_grid((size, size))
    # gentle periodic distortion so the weave is not machine-perfect
    xs = c + 1.5 * _blurred_noise(rng, size, 20.0)
    ys = (size - 1 - r) + 1.5 * _blurred_noise(rng, size, 20.0)

    def thread(across: np.ndarray, along: np.ndarray, sign: float) -> tuple[np.ndarray, np.ndarray]:
        """Height of the threads running along ``along``: (H, W), and the thread index (H, W)."""
        i = np.floor(across / period)
        u = across / period - i - 0.5
        j = np.floor(along / period)
        parity = np.where((i + j) % 2 == 0, 1.0, -1.0)  # warp over where i+j even, weft over elsewhere
        wave = sign * undulation * parity * np.cos(math.pi * (along / period - j - 0.5))
        profile = np.sqrt(np.clip(1.0 - (u / half_width) ** 2, 0.0, None))
        return np.where(profile > 0, radius * profile + wave, -np.inf), i

    warp_h, warp_i = thread(xs, ys, +1.0)  # vertical threads (run along y)
    weft_h, weft_i = thread(ys, xs, -1.0)  # horizontal threads (run along x)
    floor = -(radius + 2.0 * undulation + 1.0)
    on_warp = warp_h >= weft_h
    fibre_v = _blurred_noise(rng, size, (5.0, 0.6))  # streaks along y on warp threads
    fibre_h = _blurred_noise(rng, size, (0.6, 5.0))
    fibre = np.where(on_warp, fibre_v, fibre_h)
    height = np.maximum(np.maximum(warp_h, weft_h), floor) + 0.25 * fibre
    in_gap = np.isinf(np.maximum(warp_h, weft_h))
    warp_col = np.array([0.60, 0.07, 0.09], FLOAT)  # crimson
    weft_col = np.array([0.78, 0.52, 0.14], FLOAT)  # gold
    # each thread its own dye lot: +-10 %
    lot_warp = 1.0 + 0.1 * np.cos(2.4 * warp_i + rng.uniform(0, 2 * math.pi))
    lot_weft = 1.0 + 0.1 * np.cos(1.7 * weft_i + rng.uniform(0, 2 * math.pi))
    albedo = np.where(on_warp[..., None], warp_col * lot_warp[..., None], weft_col * lot_weft[..., None])
    albedo = albedo * (1.0 + 0.12 * fibre)[..., None] * np.where(in_gap, 0.6, 1.0)[..., None]
    ks = np.where(in_gap, 0.0, 0.35).astype(FLOAT)
    return Surface("cloth", height.astype(FLOAT), albedo.astype(FLOAT), ks, _constant(size, 30.0),
                   np.zeros((size, size, 2), FLOAT), (1.0, 0.85, 0.75),
                   subsurface=0.5, sigma_px=4.0, ambient=0.3, penumbra_deg=2.0,
                   params={"thread_period_px": period, "thread_radius_px": radius, "undulation_px": undulation})


def _granite(rng: np.random.Generator, size: int) -> Surface:
    """Polished granite: flat, speckled mineral grains (dark biotite flecks), tilted mica flakes that glint."""
    dist, idx = _cells(rng, size, spacing=5.0)
    n_sites = int(idx.max()) + 1
    #                    pink feldspar        grey quartz          white feldspar      black biotite
    palette = np.array([[0.62, 0.40, 0.34], [0.52, 0.53, 0.55], [0.80, 0.78, 0.73], [0.035, 0.035, 0.04]], FLOAT)
    mineral = rng.choice(4, size=n_sites, p=[0.35, 0.30, 0.15, 0.20])
    shade = rng.uniform(0.85, 1.15, n_sites).astype(FLOAT)
    cell = idx[..., 0]
    speckle = 1.0 + 0.06 * _blurred_noise(rng, size, 0.7)
    albedo = palette[mineral[cell]] * (shade[cell] * speckle)[..., None]
    # Mica: most biotite and a few white grains are flakes with their own tilt and a mirror-like lobe.
    mica = ((mineral == 3) & (rng.uniform(size=n_sites) < 0.7)) | ((mineral == 2) & (rng.uniform(size=n_sites) < 0.2))
    tilt_deg = rng.uniform(3.0, 30.0, n_sites)
    tilt_az = rng.uniform(0.0, 2 * math.pi, n_sites)
    slope = np.tan(np.radians(tilt_deg)) * mica
    spec_tilt = np.stack([slope * np.cos(tilt_az), slope * np.sin(tilt_az)], axis=-1)[cell].astype(FLOAT)
    is_mica = mica[cell]
    ks = np.where(is_mica, 4.0, 0.05).astype(FLOAT)  # mica saturates the sensor; the polish is faint
    shininess = np.where(is_mica, 300.0, 250.0).astype(FLOAT)
    # Relief: quartz stands proud after polishing; a few plucked grains leave small pits.
    pit = (rng.uniform(size=n_sites) < 0.03)[cell] * _smoothstep((dist[..., 1] - dist[..., 0] - 0.5) / 1.0)
    height = (0.12 * (mineral[cell] == 1) - 3.0 * pit + 0.05 * _blurred_noise(rng, size, 3.0))
    return Surface("granite", height.astype(FLOAT), albedo.astype(FLOAT), ks, shininess, spec_tilt,
                   (1.0, 1.0, 1.0), subsurface=0.15, sigma_px=6.0, ambient=0.1, penumbra_deg=1.5,
                   params={"grain_spacing_px": 5.0, "mica_ks": 4.0, "mica_shininess": 300.0, "pit_fraction": 0.03})


def _sand(rng: np.random.Generator, size: int) -> Surface:
    """A bed of overlapping spherical grains of mixed colour: many small sharp shadows, little gloss."""
    n_grains = int(size * size / 9.0)
    centres = rng.uniform(0.0, size, (n_grains, 2))
    radius = rng.uniform(2.0, 4.5, n_grains)
    lift = rng.uniform(-1.5, 1.5, n_grains)
    r, c = _pixel_grid((size, size))
    dist, idx = cKDTree(centres, boxsize=size).query(np.stack([r.ravel(), c.ravel()], axis=1), k=8)
    dist, idx = dist.reshape(size, size, 8), idx.reshape(size, size, 8)
    cap = np.sqrt(np.clip(radius[idx] ** 2 - dist**2, 0.0, None))
    cap_h = np.where(cap > 0, lift[idx] + cap, -np.inf)  # grains not covering the pixel drop out
    top = np.argmax(cap_h, axis=-1)
    grain = np.take_along_axis(idx, top[..., None], axis=-1)[..., 0]
    floor = -3.0
    height = np.maximum(np.take_along_axis(cap_h, top[..., None], axis=-1)[..., 0], floor)
    #                    tan                 dark               reddish            white quartz
    palette = np.array([[0.72, 0.54, 0.34], [0.24, 0.19, 0.16], [0.70, 0.38, 0.22], [0.86, 0.82, 0.74]], FLOAT)
    kind = rng.choice(4, size=n_grains, p=[0.72, 0.09, 0.11, 0.08])
    shade = rng.uniform(0.8, 1.15, n_grains).astype(FLOAT)
    on_floor = height <= floor
    albedo = palette[kind[grain]] * shade[grain][..., None] * np.where(on_floor, 0.7, 1.0)[..., None]
    albedo *= (1.0 + 0.05 * _blurred_noise(rng, size, 0.8))[..., None]
    glint = (kind == 3) & (rng.uniform(size=n_grains) < 0.5)  # some quartz grains have a glassy face
    ks = np.where(glint[grain] & ~on_floor, 0.5, 0.04).astype(FLOAT)
    shininess = np.where(glint[grain], 150.0, 12.0).astype(FLOAT)
    return Surface("sand", height.astype(FLOAT), albedo.astype(FLOAT), ks, shininess,
                   np.zeros((size, size, 2), FLOAT), (1.0, 0.97, 0.92),
                   subsurface=0.35, sigma_px=4.0, ambient=0.35, penumbra_deg=2.0,
                   params={"grain_radius_px": [2.0, 4.5], "grains": n_grains})


_BUILDERS: dict[str, Callable[[np.random.Generator, int], Surface]] = {
    "sponge": _sponge, "cloth": _cloth, "granite": _granite, "sand": _sand}


def make_surface(name: str, size: int, seed: int = 0) -> Surface:
    """Build surface ``name`` (one of :data:`SURFACES`) at ``size`` x ``size`` pixels, deterministic in ``seed``."""
    if name not in _BUILDERS:
        raise CbmError(f"unknown surface '{name}'; choose one of {', '.join(SURFACES)}")
    surface = _BUILDERS[name](np.random.default_rng([seed, _STREAM_SURFACE]), size)
    # Multiplicative tone noise can push a bright albedo past 1: keep reflectance physical.
    return replace(surface, albedo=np.clip(surface.albedo, 0.0, 1.0))


# --------------------------------------------------------------------------------------------------
# Lights


def _elevation_deg(lights: np.ndarray) -> np.ndarray:
    """(N, 3) unit directions -> (N,) elevations above the surface plane, degrees."""
    return np.degrees(np.arcsin(np.clip(lights[:, 2], -1.0, 1.0)))


def _directions(z: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Heights z and azimuths phi -> (N, 3) unit vectors, rounded to 6 decimals (what the files carry)."""
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.round(np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1), 6)


def training_lights(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) training light directions: a jittered spiral, uniform in solid angle over 15-80 degrees.

    Ordered by rising elevation; deterministic in ``seed``.
    """
    rng = np.random.default_rng([seed, _STREAM_LIGHTS])
    z_lo, z_hi = np.sin(np.radians(ELEVATION_RANGE_DEG))
    t = (np.arange(n) + 0.5 + rng.uniform(-0.3, 0.3, n)) / n
    phi = np.arange(n) * _GOLDEN_ANGLE + rng.uniform(-0.2, 0.2, n)
    return _directions(z_lo + (z_hi - z_lo) * t, phi)


def heldout_lights(n: int, training: np.ndarray, seed: int = 0) -> np.ndarray:
    """(n, 3) held-out light directions in the gaps between the ``training`` (M, 3) lights.

    Candidates are drawn inside the training elevation band (a margin in from its edges, so fits are
    tested on interpolation) and picked greedily farthest from the training lights and from each other.
    """
    rng = np.random.default_rng([seed, _STREAM_HELDOUT])
    el = _elevation_deg(training)
    margin = min(3.0, (el.max() - el.min()) / 4.0)
    z_lo, z_hi = np.sin(np.radians([el.min() + margin, el.max() - margin]))
    n_cand = 64 * max(n, 1)
    cand = _directions(rng.uniform(z_lo, z_hi, n_cand), rng.uniform(0.0, 2 * math.pi, n_cand))
    nearest = (cand @ training.T).max(axis=1)  # cosine to the closest light so far
    chosen: list[int] = []
    for _ in range(n):
        best = int(np.argmin(nearest))
        chosen.append(best)
        nearest = np.maximum(nearest, cand @ cand[best])
    return cand[chosen]


# --------------------------------------------------------------------------------------------------
# Rendering


def _normals(height: np.ndarray, extra_slope: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (H, W, 3) of a periodic height field, in the x-right / y-up / z-out frame.

    ``extra_slope`` (H, W, 2) adds (d/dx, d/dy_up) to the surface slope (tilted flakes).
    """
    dh_dx = 0.5 * (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1))
    # rows grow downward, y grows upward: d/dy_up = -d/drow
    dh_dy = -0.5 * (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0))
    if extra_slope is not None:
        dh_dx = dh_dx + extra_slope[..., 0]
        dh_dy = dh_dy + extra_slope[..., 1]
    n = np.stack([-dh_dx, -dh_dy, np.ones_like(height)], axis=-1)
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(FLOAT)


def visibility(height: np.ndarray, light: np.ndarray, penumbra_deg: float = 2.0) -> np.ndarray:
    """Cast-shadow visibility (H, W) in [0, 1] of a disc light of angular radius ``penumbra_deg``.

    Marches the periodic height field (pixel units) toward the light one pixel per step with bilinear
    sampling, keeping the highest horizon slope; visibility is a smooth step of the light's elevation
    above that horizon, from 0 (light fully below it) to 1 (fully above) over 2 * penumbra_deg.
    """
    light = np.asarray(light, dtype=np.float64)
    rho = math.hypot(light[0], light[1])
    elev = math.atan2(light[2], rho)
    half = math.radians(penumbra_deg)
    if rho < 1e-9 or elev - half >= math.pi / 2:  # overhead: no horizon can block it
        return np.ones(height.shape, FLOAT)
    h, w = height.shape
    # Beyond this distance no occluder can rise above the light's lower edge (elevation clamped at
    # 1 degree so the march stays bounded for grazing lights; one period is the most that matters).
    rise = float(height.max() - height.min())
    d_max = min(int(math.ceil(rise / math.tan(max(elev - half, math.radians(1.0))))), max(h, w))
    step_c, step_r = light[0] / rho, -light[1] / rho  # toward the light; rows grow downward
    pad = d_max + 2
    padded = np.pad(height, pad, mode="wrap")
    horizon = np.full(height.shape, -np.inf, FLOAT)
    for d in range(1, d_max + 1):
        sr, sc = d * step_r, d * step_c
        ir, ic = math.floor(sr), math.floor(sc)
        fr, fc = FLOAT(sr - ir), FLOAT(sc - ic)
        r0, c0 = pad + ir, pad + ic
        top = padded[r0:r0 + h, c0:c0 + w] * (1 - fc) + padded[r0:r0 + h, c0 + 1:c0 + 1 + w] * fc
        bottom = padded[r0 + 1:r0 + 1 + h, c0:c0 + w] * (1 - fc) + padded[r0 + 1:r0 + 1 + h, c0 + 1:c0 + 1 + w] * fc
        np.maximum(horizon, ((top * (1 - fr) + bottom * fr) - height) * FLOAT(1.0 / d), out=horizon)
    horizon_elev = np.arctan(horizon)
    return _smoothstep((elev - horizon_elev + half) / (2.0 * half)).astype(FLOAT)


#: direct irradiance (cosine x visibility) below which a point counts as in shadow in the truth masks
SHADOW_IRRADIANCE = 0.05


def true_lit_mask(irr: np.ndarray) -> np.ndarray:
    """(H, W) uint8 truth mask from direct irradiance: 255 lit, 0 in cast or attached shadow."""
    return np.where(irr >= SHADOW_IRRADIANCE, 255, 0).astype(np.uint8)


class _Scene:
    """A surface ready to render: normals, blur kernel and the exposure that makes photos mid-grey."""

    def __init__(self, surface: Surface):
        self.surface = surface
        size = surface.height.shape
        self.normal = _normals(surface.height)
        self.spec_normal = _normals(surface.height, surface.spec_tilt)
        fy = scipy.fft.fftfreq(size[0]).astype(FLOAT)[:, None]
        fx = scipy.fft.rfftfreq(size[1]).astype(FLOAT)[None, :]
        self._blur_tf = np.exp(-2.0 * math.pi**2 * surface.sigma_px**2 * (fy**2 + fx**2)).astype(FLOAT)
        self.exposure = 1.0
        d, g = self.render(np.array([0.0, 0.0, 1.0]))
        # guard: an all-black surface would divide by zero
        self.exposure = MID_GREY / max(float(np.median(grey(d + g))), 1e-6)

    def irradiance(self, light: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Direct diffuse irradiance E (H, W) and specular reflectance S (H, W) for a unit light (3,)."""
        s = self.surface
        light = np.asarray(light, np.float64)
        light = (light / np.linalg.norm(light)).astype(FLOAT)
        if light[2] <= 0:  # a light at or below the horizon contributes nothing (docs/ARCHITECTURE.md, conventions)
            zero = np.zeros(s.height.shape, FLOAT)
            return zero, zero
        vis = visibility(s.height, light, s.penumbra_deg)
        cos_in = self.normal @ light
        irr = vis * np.maximum(cos_in, 0.0)
        half = light + np.array([0.0, 0.0, 1.0], FLOAT)  # view is (0, 0, 1)
        half /= np.linalg.norm(half)
        cos_h = np.maximum(self.spec_normal @ half, 0.0)
        # lit side only: a facet facing away from the light gets no highlight
        spec = np.where(cos_in > 0, vis * s.ks * cos_h ** s.shininess, 0.0)
        return irr.astype(FLOAT), spec.astype(FLOAT)

    def direct(self, irr: np.ndarray, spec: np.ndarray) -> np.ndarray:
        """Direct radiance (H, W, 3) from :meth:`irradiance`'s E and S."""
        s = self.surface
        return (self.exposure * (s.albedo * irr[..., None]
                                 + spec[..., None] * np.asarray(s.spec_tint, FLOAT))).astype(FLOAT)

    def global_(self, irr: np.ndarray, pattern: np.ndarray | None = None) -> np.ndarray:
        """Global radiance (H, W, 3) when the direct irradiance E (H, W) is modulated by ``pattern`` (H, W)."""
        s = self.surface
        lit = irr if pattern is None else irr * pattern
        reflected = s.albedo * lit[..., None]  # (H, W, 3) light leaving each point diffusely
        near = scipy.fft.irfft2(scipy.fft.rfft2(reflected, axes=(0, 1)) * self._blur_tf[..., None],
                                s=lit.shape, axes=(0, 1))
        far = reflected.mean(axis=(0, 1))
        return (self.exposure * s.albedo * (s.subsurface * near + s.ambient * far)).astype(FLOAT)

    def render(self, light: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free direct and global (H, W, 3) each under full illumination from ``light`` (3,)."""
        irr, spec = self.irradiance(light)
        return self.direct(irr, spec), self.global_(irr)


def checker_patterns(height: np.ndarray, light: np.ndarray, n: int, square: int,
                     black_level: float = 0.0) -> np.ndarray:
    """(n, H, W) float32 values of ``n`` x-shifted checkerboards projected along ``light`` onto the surface.

    A surface point (x, y_up, h) sees the checker at its projection along the light onto z = 0,
    (x - h lx/lz, y_up - h ly/lz); pattern i is shifted by i * 2 * square / n px in x, so each pixel
    is lit (1) in some patterns and dark (``black_level``) in the others.
    """
    light = np.asarray(light, np.float64)
    if light[2] <= 0:
        raise ValueError(f"light {light.tolist()} is at or below the horizon: nothing to project")
    r, c = _pixel_grid(height.shape)
    u = c - height * FLOAT(light[0] / light[2])
    v = (height.shape[0] - 1 - r) - height * FLOAT(light[1] / light[2])
    row_parity = np.floor(v / square).astype(np.int64)
    shifts = np.arange(n) * (2.0 * square / n)
    parity = (np.floor((u[None] - shifts[:, None, None].astype(FLOAT)) / square).astype(np.int64) + row_parity) % 2
    return np.where(parity == 0, FLOAT(1.0), FLOAT(black_level))


def render_truth(opts: SimOptions, lights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free linear direct and global images, each (N, H, W, 3) float32, for (N, 3) ``lights``."""
    scene = _Scene(make_surface(opts.surface, opts.size, opts.seed))
    pairs = [scene.render(l) for l in np.asarray(lights, np.float64)]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def sensor(radiance: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """Linear radiance (H, W, 3) -> 8-bit sRGB (H, W, 3) uint8 with read + shot noise, clipped at 255.

    Noise std (linear) = noise/255 * sqrt(1 + signal / SHOT_KNEE).
    """
    if noise <= 0:
        return to_uint8(radiance)
    # clip: negative signal has no shot noise
    std = FLOAT(noise / 255.0) * np.sqrt(1.0 + np.maximum(radiance, 0.0) * FLOAT(1.0 / SHOT_KNEE))
    return to_uint8(radiance + std * rng.standard_normal(radiance.shape, dtype=FLOAT))


# --------------------------------------------------------------------------------------------------
# Writing a capture

_OWN_DIRS = ("full", "patterns", "truth", "heldout")
_OWN_FILES = ("capture.json", "lights.lp")


def _prepare_dir(out_dir: Path) -> None:
    """Create ``out_dir``, or clear a previous simulation there; refuse anything else that is not empty."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CbmError(f"{out_dir}: exists and is not a directory; choose another output path")
    out_dir.mkdir(parents=True, exist_ok=True)
    if not any(out_dir.iterdir()):
        return
    marker = out_dir / "sim.json"
    try:
        ours = json.loads(marker.read_text(encoding="utf-8")).get("format") == SIM_FORMAT
    except (OSError, ValueError, AttributeError):
        ours = False
    if not ours:
        raise CbmError(f"{out_dir}: directory is not empty and holds no simulation; choose an empty or new directory")
    # The manifest goes first, so an interrupted clean-up never leaves a capture.json over stale images.
    for name in _OWN_FILES:
        (out_dir / name).unlink(missing_ok=True)
    for name in _OWN_DIRS:
        shutil.rmtree(out_dir / name, ignore_errors=True)


def simulate(out_dir: str | Path, opts: SimOptions = SimOptions(), progress: bool | None = None) -> Path:
    """Render a full synthetic capture of ``opts.surface`` into ``out_dir``; returns the capture.json path.

    Layout (paths relative to ``out_dir``): ``capture.json`` (native manifest), ``lights.lp`` (the full
    photos as an RTI light file), ``full/NNN.png``, ``patterns/NNN_KK.png``, ``truth/NNN_{direct,global}.exr``,
    ``heldout/heldout.lp``, ``heldout/NNN.png``, ``heldout/truth/NNN_{direct,global}.exr``,
    ``heldout/truth/NNN_shadow.png`` (255 lit, 0 shadow), ``sim.json``.
    ``sim.json`` is written first and ``capture.json`` last: a capture.json means the capture is complete.
    """
    out_dir = Path(out_dir)
    _prepare_dir(out_dir)
    surface = make_surface(opts.surface, opts.size, opts.seed)
    scene = _Scene(surface)
    train = training_lights(opts.n_lights, opts.seed)
    held = heldout_lights(opts.n_heldout, train, opts.seed)
    write_text(out_dir / "sim.json", json.dumps({
        "format": SIM_FORMAT, "version": SIM_VERSION, "options": asdict(opts),
        "surface": {"name": surface.name, "params": surface.params, "subsurface": surface.subsurface,
                    "sigma_px": surface.sigma_px, "ambient": surface.ambient,
                    "penumbra_deg": surface.penumbra_deg, "spec_tint": list(surface.spec_tint),
                    "exposure": scene.exposure},
        "seed": opts.seed, "lights": train.tolist(), "heldout": held.tolist(),
        "sensor": {"read_noise_8bit": opts.noise, "shot_knee": SHOT_KNEE, "mid_grey": MID_GREY},
    }, indent=1) + "\n")

    rng = np.random.default_rng([opts.seed, _STREAM_SENSOR])
    entries = []
    with Progress(len(train) + len(held), f"sim {opts.surface}", enabled=progress) as bar:
        for i, light in enumerate(train):
            irr, spec = scene.irradiance(light)
            direct, glob = scene.direct(irr, spec), scene.global_(irr)
            entry = {"direction": light.tolist(), "image": f"full/{i:03d}.png"}
            write_png(out_dir / entry["image"], sensor(direct + glob, rng, opts.noise))
            if opts.n_patterns:
                pats = checker_patterns(surface.height, light, opts.n_patterns, opts.checker, opts.black_level)
                entry["patterns"] = [f"patterns/{i:03d}_{k:02d}.png" for k in range(opts.n_patterns)]
                for name, pat in zip(entry["patterns"], pats):
                    photo = direct * pat[..., None] + scene.global_(irr, pat)
                    write_png(out_dir / name, sensor(photo, rng, opts.noise))
            write_exr_rgb(out_dir / f"truth/{i:03d}_direct.exr", direct, half=True)
            write_exr_rgb(out_dir / f"truth/{i:03d}_global.exr", glob, half=True)
            entries.append(entry)
            bar.advance()
        for i, light in enumerate(held):
            irr, spec = scene.irradiance(light)
            direct, glob = scene.direct(irr, spec), scene.global_(irr)
            write_png(out_dir / f"heldout/{i:03d}.png", sensor(direct + glob, rng, opts.noise))
            write_exr_rgb(out_dir / f"heldout/truth/{i:03d}_direct.exr", direct, half=True)
            write_exr_rgb(out_dir / f"heldout/truth/{i:03d}_global.exr", glob, half=True)
            write_png(out_dir / f"heldout/truth/{i:03d}_shadow.png", true_lit_mask(irr))
            bar.advance()

    write_text(out_dir / "heldout/heldout.lp", lp_text([f"{i:03d}.png" for i in range(len(held))], held))
    write_text(out_dir / "lights.lp", lp_text([e["image"] for e in entries], train))
    manifest = out_dir / "capture.json"
    pattern = {"lit_fraction": 0.5, "black_level": opts.black_level, "checker": opts.checker}
    write_text(manifest, json.dumps(manifest_document(entries, "srgb", pattern), indent=1) + "\n")
    return manifest
