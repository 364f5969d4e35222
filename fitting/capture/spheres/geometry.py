"""Sphere geometry: from a highlight's position in the image to the light's direction.

Image coordinates are pixels, x to the right and y down, pixel centres at integers.  Directions are
unit vectors toward the light in the capture's frame: x right, y up, z toward the camera (the .lp
convention).  A sphere's image is a circle (centre, radius) in the orthographic model, where every
view ray is -z; with a lens (:class:`Lens`) the view rays fan out from the camera centre and the
circle stands for the cone of rays that grazes the sphere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sphere:
    """A sphere's outline in the image: centre (cx, cy) and radius r, pixels."""

    cx: float
    cy: float
    r: float

    def __str__(self) -> str:
        return f"{self.cx:.1f},{self.cy:.1f},{self.r:.1f}"


@dataclass(frozen=True)
class Lens:
    """A pinhole camera: focal length in pixels, principal point at the image centre."""

    focal_px: float
    width: int
    height: int

    @classmethod
    def from_mm(cls, focal_mm: float, sensor_mm: float, width: int, height: int) -> Lens:
        """``sensor_mm`` is the sensor's width, along the image's ``width`` pixels."""
        return cls(focal_mm / sensor_mm * width, width, height)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0


def reflect(normal: np.ndarray, view: np.ndarray) -> np.ndarray:
    """Mirror ``view`` (unit, toward the camera) about ``normal`` (unit): the light's direction."""
    return 2.0 * np.sum(normal * view, axis=-1, keepdims=True) * normal - view


def normal_orthographic(sphere: Sphere, x, y) -> np.ndarray:
    """(..., 3) outward normals of the sphere at image points (x, y) inside its outline."""
    nx = (np.asarray(x, np.float64) - sphere.cx) / sphere.r
    ny = -(np.asarray(y, np.float64) - sphere.cy) / sphere.r
    nz = np.sqrt(np.clip(1.0 - nx * nx - ny * ny, 0.0, None))
    return np.stack(np.broadcast_arrays(nx, ny, nz), axis=-1)


def light_orthographic(sphere: Sphere, x, y) -> np.ndarray:
    """(..., 3) light directions of highlights at (x, y): the view (+z) mirrored about the normal."""
    n = normal_orthographic(sphere, x, y)
    return reflect(n, np.array([0.0, 0.0, 1.0]))


def view_ray(lens: Lens, x, y) -> np.ndarray:
    """(..., 3) unit view rays from the camera through image points (x, y); the camera looks down -z."""
    x0, y0 = lens.centre
    dx, dy = np.broadcast_arrays(np.asarray(x, np.float64) - x0, y0 - np.asarray(y, np.float64))
    d = np.stack([dx, dy, np.full_like(dx, -lens.focal_px)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def sphere_centre(sphere: Sphere, lens: Lens) -> np.ndarray:
    """The sphere's centre (3,) in the camera frame, in units of its radius.

    The outline is the image of the cone of rays tangent to the sphere; along the line from the
    principal point through the outline's centre its two ends are the rays at angles a1 and a2 off
    the axis.  The cone's axis, toward the centre, is at (a1 + a2) / 2, its half-angle b is
    (a2 - a1) / 2, and the centre lies 1 / sin(b) radii away.
    """
    x0, y0 = lens.centre
    ox, oy = sphere.cx - x0, sphere.cy - y0
    dist = math.hypot(ox, oy)
    ux, uy = (ox / dist, oy / dist) if dist > 1e-9 else (1.0, 0.0)
    a1, a2 = math.atan((dist - sphere.r) / lens.focal_px), math.atan((dist + sphere.r) / lens.focal_px)
    theta, half = (a1 + a2) / 2.0, (a2 - a1) / 2.0
    axis = np.array([math.sin(theta) * ux, -math.sin(theta) * uy, -math.cos(theta)])
    return axis / math.sin(half)


def light_perspective(sphere: Sphere, lens: Lens, x, y) -> np.ndarray:
    """(..., 3) light directions of highlights at (x, y) seen through ``lens``: each view ray meets
    the sphere, and its reverse is mirrored about the normal there.  Rays that miss the sphere (a
    point outside the outline) are taken at the sphere's grazing edge."""
    c = sphere_centre(sphere, lens)
    d = view_ray(lens, x, y)
    dc = d @ c
    t = dc - np.sqrt(np.clip(dc * dc - (c @ c - 1.0), 0.0, None))
    n = t[..., None] * d - c
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return reflect(n, -d)


def highlight_point(sphere: Sphere, light: np.ndarray) -> tuple[float, float]:
    """Where the highlight of a distant light (unit direction) lies on the sphere, orthographically:
    the normal halfway between the light and the view.  The inverse of :func:`light_orthographic`."""
    h = np.asarray(light, np.float64) + np.array([0.0, 0.0, 1.0])
    h /= np.linalg.norm(h)
    return sphere.cx + sphere.r * h[0], sphere.cy - sphere.r * h[1]


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors, degrees (rows of ``a`` and ``b``)."""
    cos = np.sum(np.asarray(a) * np.asarray(b), axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@dataclass(frozen=True)
class NearLight:
    """A light's position from the rays of two or more spheres' highlights (image-plane pixels, z
    toward the camera), or None where the rays are too close to parallel to meet."""

    position: np.ndarray | None
    spread_px: float  # rms distance of the rays from the position


def near_light(points: np.ndarray, directions: np.ndarray, min_angle_deg: float = 2.0) -> NearLight:
    """Least-squares meeting point of rays from ``points`` (K, 3) along ``directions`` (K, 3): the
    point nearest all of them.  Rays within ``min_angle_deg`` of parallel say only that the light is
    far (position None)."""
    if len(points) < 2 or float(np.max(angle_deg(directions[:, None], directions[None]))) < min_angle_deg:
        return NearLight(None, float("nan"))
    proj = np.eye(3)[None] - directions[:, :, None] * directions[:, None, :]  # (K, 3, 3)
    x = np.linalg.solve(proj.sum(0), np.einsum("kij,kj->i", proj, points))
    off = np.einsum("kij,kj->ki", proj, x[None] - points)
    if np.any(np.sum((x[None] - points) * directions, axis=1) <= 0):  # behind a sphere: no meeting point
        return NearLight(None, float("nan"))
    return NearLight(x, float(np.sqrt(np.mean(np.sum(off * off, axis=1)))))
