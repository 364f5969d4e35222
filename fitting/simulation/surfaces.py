"""Procedural surfaces for the simulator: stand-ins for the thesis's sponge, cloth, granite and sand.

Each is a periodic height field (pixel units) with RGB albedo and Blinn-Phong specular maps, built
deterministically from a seed; :mod:`cbm.fitting.simulation.simulate` lights and photographs them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from cbm.fitting.core.colour import FLOAT
from cbm.fitting.core.errors import CbmError

SURFACES = ("sponge", "cloth", "granite", "sand")
#: the random stream of the user's seed that surfaces draw from (np.random.default_rng([seed, 0]));
#: the simulator's lights, held-out lights and sensor noise use streams 1, 2, 3
SURFACE_STREAM = 0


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
    import scipy.fft  # here, not at import: every cbm command imports this module for SURFACES

    sy, sx = (sigma, sigma) if np.isscalar(sigma) else sigma
    white = rng.standard_normal((size, size)).astype(FLOAT)
    fy = scipy.fft.fftfreq(size).astype(FLOAT)[:, None]
    fx = scipy.fft.rfftfreq(size).astype(FLOAT)[None, :]
    tf = np.exp(-2.0 * math.pi**2 * ((sy * fy) ** 2 + (sx * fx) ** 2))
    out = scipy.fft.irfft2(scipy.fft.rfft2(white) * tf, s=(size, size))
    return ((out - out.mean()) / max(float(out.std()), 1e-12)).astype(FLOAT)  # guard: constant field


def pixel_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) index grids, each float32 of ``shape`` (H, W)."""
    r, c = np.mgrid[0 : shape[0], 0 : shape[1]].astype(FLOAT)
    return r, c


def _cells(rng: np.random.Generator, size: int, spacing: float, k: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Periodic Voronoi cells of random sites about ``spacing`` px apart.

    Returns the distances to the ``k`` nearest sites (size, size, k) and their indices (size, size, k).
    """
    from scipy.spatial import cKDTree

    n_sites = max(int(size * size / spacing**2), k)
    sites = rng.uniform(0.0, size, (n_sites, 2))
    r, c = pixel_grid((size, size))
    tree = cKDTree(sites, boxsize=size)
    dist, idx = tree.query(np.stack([r.ravel(), c.ravel()], axis=1), k=k)
    return dist.reshape(size, size, k).astype(FLOAT), idx.reshape(size, size, k)


def smoothstep(x: np.ndarray) -> np.ndarray:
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
        rim = smoothstep((n - threshold) / 0.3)
        pores = np.maximum(pores, rim * (0.55 + 0.45 * smoothstep((n - threshold) / 1.2)))
    depth = 18.0 + 5.0 * _blurred_noise(rng, size, 10.0)
    height = (
        -np.clip(depth, 6.0, None) * pores + 1.2 * _blurred_noise(rng, size, 6.0) + 0.3 * _blurred_noise(rng, size, 1.0)
    )
    tone = 1.0 + 0.08 * _blurred_noise(rng, size, 3.0)
    albedo = np.array([0.80, 0.62, 0.17], FLOAT) * tone[..., None]
    albedo *= (1.0 - 0.3 * pores)[..., None]  # pore interiors slightly darker (denser fibres)
    ks = (0.10 * (1.0 - pores)).astype(FLOAT)
    return Surface(
        "sponge",
        height.astype(FLOAT),
        albedo.astype(FLOAT),
        ks,
        _constant(size, 14.0),
        np.zeros((size, size, 2), FLOAT),
        (1.0, 1.0, 0.9),
        subsurface=0.45,
        sigma_px=5.0,
        ambient=0.3,
        penumbra_deg=2.0,
        params={"pore_scales_px": [3.5, 1.6], "pore_depth_px": 18.0},
    )


def _cloth(rng: np.random.Generator, size: int) -> Surface:
    """Plain over/under weave of round threads with deep gaps, fibre streaks and satin sheen."""
    period, radius, undulation, half_width = 12.0, 3.5, 1.8, 0.42
    r, c = pixel_grid((size, size))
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
    return Surface(
        "cloth",
        height.astype(FLOAT),
        albedo.astype(FLOAT),
        ks,
        _constant(size, 30.0),
        np.zeros((size, size, 2), FLOAT),
        (1.0, 0.85, 0.75),
        subsurface=0.5,
        sigma_px=4.0,
        ambient=0.3,
        penumbra_deg=2.0,
        params={"thread_period_px": period, "thread_radius_px": radius, "undulation_px": undulation},
    )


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
    pit = (rng.uniform(size=n_sites) < 0.03)[cell] * smoothstep((dist[..., 1] - dist[..., 0] - 0.5) / 1.0)
    height = 0.12 * (mineral[cell] == 1) - 3.0 * pit + 0.05 * _blurred_noise(rng, size, 3.0)
    return Surface(
        "granite",
        height.astype(FLOAT),
        albedo.astype(FLOAT),
        ks,
        shininess,
        spec_tilt,
        (1.0, 1.0, 1.0),
        subsurface=0.15,
        sigma_px=6.0,
        ambient=0.1,
        penumbra_deg=1.5,
        params={"grain_spacing_px": 5.0, "mica_ks": 4.0, "mica_shininess": 300.0, "pit_fraction": 0.03},
    )


def _sand(rng: np.random.Generator, size: int) -> Surface:
    """A bed of overlapping spherical grains of mixed colour: many small sharp shadows, little gloss."""
    from scipy.spatial import cKDTree

    n_grains = int(size * size / 9.0)
    centres = rng.uniform(0.0, size, (n_grains, 2))
    radius = rng.uniform(2.0, 4.5, n_grains)
    lift = rng.uniform(-1.5, 1.5, n_grains)
    r, c = pixel_grid((size, size))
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
    return Surface(
        "sand",
        height.astype(FLOAT),
        albedo.astype(FLOAT),
        ks,
        shininess,
        np.zeros((size, size, 2), FLOAT),
        (1.0, 0.97, 0.92),
        subsurface=0.35,
        sigma_px=4.0,
        ambient=0.35,
        penumbra_deg=2.0,
        params={"grain_radius_px": [2.0, 4.5], "grains": n_grains},
    )


_BUILDERS: dict[str, Callable[[np.random.Generator, int], Surface]] = {
    "sponge": _sponge,
    "cloth": _cloth,
    "granite": _granite,
    "sand": _sand,
}


def make_surface(name: str, size: int, seed: int = 0) -> Surface:
    """Build surface ``name`` (one of :data:`SURFACES`) at ``size`` x ``size`` pixels, deterministic in ``seed``."""
    if name not in _BUILDERS:
        raise CbmError(f"unknown surface '{name}'; choose one of {', '.join(SURFACES)}")
    surface = _BUILDERS[name](np.random.default_rng([seed, SURFACE_STREAM]), size)
    # Multiplicative tone noise can push a bright albedo past 1: keep reflectance physical.
    return replace(surface, albedo=np.clip(surface.albedo, 0.0, 1.0))
