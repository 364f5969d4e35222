"""Procedural capture simulator: known-truth captures of the surfaces of :mod:`cbm.fitting.simulation.surfaces`.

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
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.fft

from cbm.fitting.capture.files import lp_text, manifest_document
from cbm.fitting.capture.spheres.render import composite, placements
from cbm.fitting.core.atomic import write_text
from cbm.fitting.core.colour import FLOAT, grey, to_uint8
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import write_exr_rgb, write_png
from cbm.fitting.core.progress import Progress
from cbm.fitting.simulation.surfaces import SURFACES, Surface, make_surface, pixel_grid, smoothstep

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
# (stream 0, SURFACE_STREAM, is the surface's)
_STREAM_LIGHTS, _STREAM_HELDOUT, _STREAM_SENSOR = 1, 2, 3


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
    elevation: tuple[float, float] = ELEVATION_RANGE_DEG  # training lights' band, degrees
    spheres: bool = False  # a chrome and a black glossy sphere in every photo (highlight RTI)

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
        lo, hi = self.elevation
        if not 0.0 < lo < hi <= 90.0:
            raise CbmError(f"elevation {lo:g},{hi:g}: give LOW,HIGH degrees with 0 < LOW < HIGH <= 90")


# --------------------------------------------------------------------------------------------------
# Lights


def _elevation_deg(lights: np.ndarray) -> np.ndarray:
    """(N, 3) unit directions -> (N,) elevations above the surface plane, degrees."""
    return np.degrees(np.arcsin(np.clip(lights[:, 2], -1.0, 1.0)))


def _directions(z: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Heights z and azimuths phi -> (N, 3) unit vectors, rounded to 6 decimals (what the files carry)."""
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.round(np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1), 6)


def training_lights(n: int, seed: int = 0, elevation: tuple[float, float] = ELEVATION_RANGE_DEG) -> np.ndarray:
    """(n, 3) training light directions: a jittered spiral, uniform in solid angle over the
    ``elevation`` band (degrees; 15-80 by default).

    Ordered by rising elevation; deterministic in ``seed``.
    """
    rng = np.random.default_rng([seed, _STREAM_LIGHTS])
    z_lo, z_hi = np.sin(np.radians(elevation))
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


def horizon_elevation(height: np.ndarray, light: np.ndarray, lowest: float, periodic: bool = True) -> np.ndarray:
    """Elevation (radians, (H, W)) of each pixel's horizon toward ``light``'s azimuth: the height
    field (pixel units; periodic, or else its edges repeated beyond it) marched toward the light
    one pixel per step with bilinear sampling, keeping the highest slope, as far as an occluder
    could rise above the elevation ``lowest`` (clamped at 1 degree so the march stays bounded for
    grazing lights; one period at most)."""
    light = np.asarray(light, dtype=np.float64)
    rho = math.hypot(light[0], light[1])
    h, w = height.shape
    rise = float(height.max() - height.min())
    d_max = min(int(math.ceil(rise / math.tan(max(lowest, math.radians(1.0))))), max(h, w))
    step_c, step_r = light[0] / rho, -light[1] / rho  # toward the light; rows grow downward
    pad = d_max + 2
    padded = np.pad(height, pad, mode="wrap" if periodic else "edge")
    horizon = np.full(height.shape, -np.inf, FLOAT)
    for d in range(1, d_max + 1):
        sr, sc = d * step_r, d * step_c
        ir, ic = math.floor(sr), math.floor(sc)
        fr, fc = FLOAT(sr - ir), FLOAT(sc - ic)
        r0, c0 = pad + ir, pad + ic
        top = padded[r0 : r0 + h, c0 : c0 + w] * (1 - fc) + padded[r0 : r0 + h, c0 + 1 : c0 + 1 + w] * fc
        bottom = (
            padded[r0 + 1 : r0 + 1 + h, c0 : c0 + w] * (1 - fc) + padded[r0 + 1 : r0 + 1 + h, c0 + 1 : c0 + 1 + w] * fc
        )
        np.maximum(horizon, ((top * (1 - fr) + bottom * fr) - height) * FLOAT(1.0 / d), out=horizon)
    return np.arctan(horizon)


def visibility(height: np.ndarray, light: np.ndarray, penumbra_deg: float = 2.0) -> np.ndarray:
    """Cast-shadow visibility (H, W) in [0, 1] of a disc light of angular radius ``penumbra_deg``: a
    smooth step of the light's elevation above the horizon (:func:`horizon_elevation`), from 0
    (light fully below it) to 1 (fully above) over 2 * penumbra_deg."""
    light = np.asarray(light, dtype=np.float64)
    rho = math.hypot(light[0], light[1])
    elev = math.atan2(light[2], rho)
    half = math.radians(penumbra_deg)
    if rho < 1e-9 or elev - half >= math.pi / 2:  # overhead: no horizon can block it
        return np.ones(height.shape, FLOAT)
    # beyond the light's lower edge no occluder can rise
    horizon_elev = horizon_elevation(height, light, elev - half)
    return smoothstep((elev - horizon_elev + half) / (2.0 * half)).astype(FLOAT)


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
        spec = np.where(cos_in > 0, vis * s.ks * cos_h**s.shininess, 0.0)
        return irr.astype(FLOAT), spec.astype(FLOAT)

    def direct(self, irr: np.ndarray, spec: np.ndarray) -> np.ndarray:
        """Direct radiance (H, W, 3) from :meth:`irradiance`'s E and S."""
        s = self.surface
        return (self.exposure * (s.albedo * irr[..., None] + spec[..., None] * np.asarray(s.spec_tint, FLOAT))).astype(
            FLOAT
        )

    def global_(self, irr: np.ndarray, pattern: np.ndarray | None = None) -> np.ndarray:
        """Global radiance (H, W, 3) when the direct irradiance E (H, W) is modulated by ``pattern`` (H, W)."""
        s = self.surface
        lit = irr if pattern is None else irr * pattern
        reflected = s.albedo * lit[..., None]  # (H, W, 3) light leaving each point diffusely
        near = scipy.fft.irfft2(
            scipy.fft.rfft2(reflected, axes=(0, 1)) * self._blur_tf[..., None], s=lit.shape, axes=(0, 1)
        )
        far = reflected.mean(axis=(0, 1))
        return (self.exposure * s.albedo * (s.subsurface * near + s.ambient * far)).astype(FLOAT)

    def render(self, light: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free direct and global (H, W, 3) each under full illumination from ``light`` (3,)."""
        irr, spec = self.irradiance(light)
        return self.direct(irr, spec), self.global_(irr)


def checker_patterns(
    height: np.ndarray, light: np.ndarray, n: int, square: int, black_level: float = 0.0
) -> np.ndarray:
    """(n, H, W) float32 values of ``n`` x-shifted checkerboards projected along ``light`` onto the surface.

    A surface point (x, y_up, h) sees the checker at its projection along the light onto z = 0,
    (x - h lx/lz, y_up - h ly/lz); pattern i is shifted by i * 2 * square / n px in x, so each pixel
    is lit (1) in some patterns and dark (``black_level``) in the others.
    """
    light = np.asarray(light, np.float64)
    if light[2] <= 0:
        raise ValueError(f"light {light.tolist()} is at or below the horizon: nothing to project")
    r, c = pixel_grid(height.shape)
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
    train = training_lights(opts.n_lights, opts.seed, opts.elevation)
    held = heldout_lights(opts.n_heldout, train, opts.seed)
    spheres = placements(opts.size) if opts.spheres else []

    def draw_spheres(direct: np.ndarray, light: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The spheres over the surface's direct light, and (H, W, 1) how much of the surface is
        still seen (its global light is hidden under the spheres; theirs is in their direct)."""
        seen = np.ones(direct.shape[:2] + (1,), FLOAT)
        for kind, sphere in spheres:
            direct, cover = composite(direct, sphere, kind, light)
            seen *= 1.0 - cover[..., None]
        return direct, seen

    write_text(
        out_dir / "sim.json",
        json.dumps(
            {
                "format": SIM_FORMAT,
                "version": SIM_VERSION,
                "options": asdict(opts),
                "surface": {
                    "name": surface.name,
                    "params": surface.params,
                    "subsurface": surface.subsurface,
                    "sigma_px": surface.sigma_px,
                    "ambient": surface.ambient,
                    "penumbra_deg": surface.penumbra_deg,
                    "spec_tint": list(surface.spec_tint),
                    "exposure": scene.exposure,
                },
                "seed": opts.seed,
                "lights": train.tolist(),
                "heldout": held.tolist(),
                "sensor": {"read_noise_8bit": opts.noise, "shot_knee": SHOT_KNEE, "mid_grey": MID_GREY},
                "spheres": [{"kind": k, "cx": q.cx, "cy": q.cy, "r": q.r} for k, q in spheres],
            },
            indent=1,
        )
        + "\n",
    )

    rng = np.random.default_rng([opts.seed, _STREAM_SENSOR])
    entries = []
    with Progress(len(train) + len(held), f"sim {opts.surface}", enabled=progress) as bar:
        for i, light in enumerate(train):
            irr, spec = scene.irradiance(light)
            direct, seen = draw_spheres(scene.direct(irr, spec), light)
            glob = scene.global_(irr) * seen
            entry = {"direction": light.tolist(), "image": f"full/{i:03d}.png"}
            write_png(out_dir / entry["image"], sensor(direct + glob, rng, opts.noise))
            if opts.n_patterns:
                pats = checker_patterns(surface.height, light, opts.n_patterns, opts.checker, opts.black_level)
                entry["patterns"] = [f"patterns/{i:03d}_{k:02d}.png" for k in range(opts.n_patterns)]
                for name, pat in zip(entry["patterns"], pats):
                    photo = direct * pat[..., None] + scene.global_(irr, pat) * seen
                    write_png(out_dir / name, sensor(photo, rng, opts.noise))
            write_exr_rgb(out_dir / f"truth/{i:03d}_direct.exr", direct, half=True)
            write_exr_rgb(out_dir / f"truth/{i:03d}_global.exr", glob, half=True)
            entries.append(entry)
            bar.advance()
        for i, light in enumerate(held):
            irr, spec = scene.irradiance(light)
            direct, seen = draw_spheres(scene.direct(irr, spec), light)
            glob = scene.global_(irr) * seen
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
