"""Cameras as numpy matrices: an orbit camera (perspective) and the plane's orthographic view.

World frame: x right, y up, z toward the default viewer; on the plane this is the capture's frame
(x image right, y image top, z toward the camera), so world light directions are capture ones.
Matrices are row-major numpy (4, 4) float32 acting on column vectors; the program transposes them
for GL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cbm.fitting.core.errors import CbmError


class Camera(Protocol):
    """What the renderer needs of a camera."""

    def view_projection(self, aspect: float) -> np.ndarray:
        """(4, 4) clip-from-world matrix for a viewport of width / height ``aspect``."""

    def toward_viewer(self) -> np.ndarray:
        """(3,) unit vector from the scene's centre toward the viewer."""


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(4, 4) view matrix: camera at ``eye`` looking at ``target``, ``up`` roughly up."""
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    if np.linalg.norm(s) < 1e-9:  # looking straight along up: any perpendicular will do
        s = np.cross(f, np.array([0.0, 0.0, 1.0]))
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """(4, 4) OpenGL perspective projection."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def orthographic(half_w: float, half_h: float, near: float, far: float) -> np.ndarray:
    """(4, 4) OpenGL orthographic projection of [-half_w, half_w] x [-half_h, half_h]."""
    m = np.eye(4)
    m[0, 0], m[1, 1] = 1.0 / half_w, 1.0 / half_h
    m[2, 2], m[2, 3] = -2.0 / (far - near), -(far + near) / (far - near)
    return m


@dataclass(frozen=True)
class OrbitCamera:
    """Perspective camera on a sphere around ``target``.

    azimuth   : degrees about the world y axis; 0 looks from +z, 90 from +x
    elevation : degrees above the xz plane
    distance  : from ``target`` (meshes are normalised to a unit bounding sphere)

    The default looks from the front left, so the default light (upper right front) models the
    mesh instead of lighting it flat from the viewer's direction.
    """

    azimuth: float = -35.0
    elevation: float = 15.0
    distance: float = 3.2
    fov_y: float = 40.0
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    near: float = 0.05
    far: float = 100.0

    def toward_viewer(self) -> np.ndarray:
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        return np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])

    def eye(self) -> np.ndarray:
        return np.asarray(self.target, float) + self.distance * self.toward_viewer()

    def view(self) -> np.ndarray:
        return look_at(self.eye(), np.asarray(self.target, float), np.array([0.0, 1.0, 0.0]))

    def view_projection(self, aspect: float) -> np.ndarray:
        return (perspective(self.fov_y, aspect, self.near, self.far) @ self.view()).astype(np.float32)


def letterbox(half_w: float, half_h: float, aspect: float) -> tuple[float, float]:
    """The half width and height a viewport of ``aspect`` (width / height) shows of the rectangle
    [-half_w, half_w] x [-half_h, half_h] fitted into it, the longer way bounded."""
    if half_w / half_h >= aspect:
        return half_w, half_w / aspect
    return half_h * aspect, half_h


@dataclass(frozen=True)
class PlaneCamera:
    """Orthographic view down -z of the plane [-half_w, half_w] x [-half_h, half_h], fitted
    into the viewport (letterboxed when the aspects differ): one texel is one pixel when the
    viewport has the texture's size."""

    half_w: float
    half_h: float

    def toward_viewer(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])

    def view_projection(self, aspect: float) -> np.ndarray:
        return orthographic(*letterbox(self.half_w, self.half_h, aspect), -10.0, 10.0).astype(np.float32)


def parse_camera(text: str) -> OrbitCamera:
    """Parse ``az,el,dist`` (degrees, degrees, distance), the --camera syntax."""
    try:
        az, el, dist = (float(v) for v in text.split(","))
    except ValueError:
        raise CbmError(
            f"--camera '{text}': expected az,el,dist (degrees, degrees, distance), e.g. -35,15,3.2"
        ) from None
    if not (math.isfinite(az) and math.isfinite(el) and math.isfinite(dist)) or dist <= 0 or abs(el) >= 90:
        raise CbmError(f"--camera '{text}': need a finite azimuth, |elevation| < 90 and distance > 0")
    return OrbitCamera(az, el, dist)
