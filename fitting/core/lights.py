"""Light sources for relighting: direction, intensity, colour, and the command-line syntax."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbm.fitting.core.errors import CbmError

MAX_LIGHTS = 16


@dataclass(frozen=True)
class Light:
    """A directional light: unit ``direction`` toward the light, ``intensity`` and linear ``colour``."""

    direction: tuple[float, float, float]
    intensity: float = 1.0
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def uv(self) -> tuple[float, float]:
        x, y, _ = self.direction
        return x, y

    @property
    def above(self) -> bool:
        """Lights at or below the surface plane (z <= 0) contribute nothing."""
        return self.direction[2] > 0.0

    @property
    def rgb(self) -> np.ndarray:
        """(3,) float32 radiance scale: intensity times colour."""
        return np.asarray(self.colour, dtype=np.float32) * np.float32(self.intensity)


def azimuth_elevation(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth (degrees from +x, counter-clockwise, 0-360) and elevation (degrees above the plane) of
    unit directions (..., 3)."""
    d = np.asarray(d, np.float64)
    az = np.degrees(np.arctan2(d[..., 1], d[..., 0])) % 360.0
    return az, np.degrees(np.arcsin(np.clip(d[..., 2], -1.0, 1.0)))


def direction_of(azimuth: float, elevation: float) -> np.ndarray:
    """(3,) unit direction of (azimuth, elevation) degrees: the inverse of :func:`azimuth_elevation`."""
    az, el = math.radians(azimuth), math.radians(elevation)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def within_fit(direction: np.ndarray, lowest_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Where a model is evaluated for light from ``direction`` (..., 3) unit vectors, and how much
    of it arrives: a light below ``lowest_z`` (the z of the lowest light the model was fitted to,
    :attr:`cbm.fitting.models.model.Model.lowest_light_z`; 0: no limit) is raised to that elevation
    at its own azimuth and dimmed by z / ``lowest_z`` (its cosine on a level surface: zero at the
    horizon), so that no fitted function is evaluated where no photo told it anything.  Lights at or
    above it are returned as they are, scale 1; one below the surface gets scale 0.  Returns
    (directions (..., 3), scales (...)).  The twin of ``within_fit`` in ``shaders/include/lights.glsl``."""
    d = np.asarray(direction, np.float64)
    z = d[..., 2]
    low = z < lowest_z
    scale = np.where(low, np.maximum(z, 0.0) / max(lowest_z, 1e-12), 1.0)
    r = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-12)
    across = d[..., :2] * (math.sqrt(max(1.0 - lowest_z * lowest_z, 0.0)) / r)[..., None]  # same azimuth
    raised = np.concatenate([across, np.full_like(z, lowest_z)[..., None]], -1)
    return np.where(low[..., None], raised, d), scale


def light_within_fit(light: Light, lowest_z: float) -> Light:
    """``light`` as :func:`within_fit` has a model see it: raised to ``lowest_z`` and dimmed below it."""
    if light.direction[2] >= lowest_z:
        return light
    d, scale = within_fit(np.asarray(light.direction), lowest_z)
    return Light(tuple(float(v) for v in d), light.intensity * float(scale), light.colour)


def direction_length(d: np.ndarray) -> float:
    """The length of a finite (3,) float64 vector, computed so that it cannot overflow; 0.0 for a
    vector too short to normalise exactly: one whose largest component is zero or subnormal (below
    the smallest normal float64, where a quotient keeps too few significant bits to be a unit
    vector: [1e-320, 0, 1e-320] would normalise to a length of 1.0002)."""
    big = float(np.abs(d).max())
    if big < np.finfo(np.float64).tiny:
        return 0.0
    return big * float(np.linalg.norm(d / big))  # scaled first: the length cannot overflow


def make_light(direction, intensity: float = 1.0, colour=(1.0, 1.0, 1.0)) -> Light:
    """Build a light, normalising ``direction``; raises CbmError for a zero, too short to normalise
    (:func:`direction_length`) or non-finite vector."""
    d = np.asarray(direction, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or direction_length(d) == 0.0:
        raise CbmError(f"light direction {tuple(direction)} is not a non-zero 3-vector long enough to normalise")
    n = direction_length(d)
    d = d / n
    return Light(tuple(float(v) for v in d), float(intensity), tuple(float(v) for v in colour))


def parse_light(text: str) -> Light:
    """Parse ``x,y,z[,intensity[,r,g,b]]`` (the --light syntax)."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (3, 4, 7) or not all(math.isfinite(v) for v in vals):
        raise CbmError(f"--light '{text}': expected x,y,z[,intensity[,r,g,b]] with numbers, e.g. 0.3,0.4,0.87,1.0")
    intensity = vals[3] if len(vals) > 3 else 1.0
    colour = tuple(vals[4:7]) if len(vals) == 7 else (1.0, 1.0, 1.0)
    return make_light(vals[:3], intensity, colour)
