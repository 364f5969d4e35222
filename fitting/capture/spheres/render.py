"""Reflective spheres rendered into simulated photos (``cbm simulate --sphere``), true lights known.

Orthographic view (+z toward the camera), a disc light of ``LIGHT_RADIUS_DEG``.  A chrome sphere
mirrors a dim room and the light; a black glossy one is a dark diffuse ball with a narrow lobe
about the mirror direction.  Both highlights clip in an 8-bit photo, as real ones do.  Pixels are
supersampled ``SUPERSAMPLE`` x ``SUPERSAMPLE`` so that outlines and highlights fall between pixels
as in a photograph.
"""

from __future__ import annotations

import math

import numpy as np

from cbm.fitting.capture.spheres.detect import crop_box
from cbm.fitting.capture.spheres.geometry import Sphere, normal_orthographic, reflect

KINDS = ("chrome", "black")
LIGHT_RADIUS_DEG = 3.0
SUPERSAMPLE = 4
LIGHT_RADIANCE = 30.0  # linear; far above white
BLACK_LOBE_DEG = 2.0


def _room(r: np.ndarray) -> np.ndarray:
    """Radiance of the dim room a sphere mirrors, by reflected direction (..., 3): a brighter ceiling."""
    return 0.015 + 0.03 * np.clip(r[..., 2], 0.0, 1.0) + 0.01 * np.clip(r[..., 1], 0.0, 1.0)


def shade(kind: str, normal: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Grey linear radiance (...) of sphere points with unit ``normal`` (..., 3) under ``light`` (3,)."""
    r = reflect(normal, np.array([0.0, 0.0, 1.0]))  # the view ray's mirror direction
    cos = np.clip(r @ light, -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    if kind == "chrome":
        disc = np.clip((LIGHT_RADIUS_DEG - angle) / 0.3 + 0.5, 0.0, 1.0)  # anti-aliased edge, 0.3 degrees
        return 0.8 * (_room(r) + LIGHT_RADIANCE * disc)
    if kind == "black":
        lobe = np.exp(-0.5 * (angle / BLACK_LOBE_DEG) ** 2)
        return 0.02 * np.clip(normal @ light, 0.0, None) + 0.05 * _room(r) + 6.0 * lobe
    raise ValueError(f"sphere kind {kind!r}: choose from {', '.join(KINDS)}")


def composite(image: np.ndarray, sphere: Sphere, kind: str, light: np.ndarray) -> np.ndarray:
    """``image`` (H, W, 3) linear, with ``sphere`` drawn over it (a new array); returns it and the
    sphere's coverage (H, W) in [0, 1]."""
    light = np.asarray(light, np.float64) / np.linalg.norm(light)
    y0, y1, x0, x1 = crop_box(sphere, image.shape[:2])
    s = SUPERSAMPLE
    sub = (np.arange(s) + 0.5) / s - 0.5
    ys = (np.arange(y0, y1)[:, None] + sub[None]).reshape(-1)
    xs = (np.arange(x0, x1)[:, None] + sub[None]).reshape(-1)
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    inside = np.hypot(xx - sphere.cx, yy - sphere.cy) < sphere.r
    value = np.where(inside, shade(kind, normal_orthographic(sphere, xx, yy), light), 0.0)
    hh, ww = y1 - y0, x1 - x0
    cover = inside.reshape(hh, s, ww, s).mean(axis=(1, 3))
    radiance = value.reshape(hh, s, ww, s).mean(axis=(1, 3))
    out = image.copy()
    alpha = np.zeros(image.shape[:2], np.float32)
    alpha[y0:y1, x0:x1] = cover
    patch = out[y0:y1, x0:x1]
    out[y0:y1, x0:x1] = patch * (1.0 - cover[..., None]) + radiance[..., None]
    return out.astype(image.dtype), alpha


def placements(size: int) -> list[tuple[str, Sphere]]:
    """Where ``cbm simulate --sphere`` puts its two spheres on a ``size`` x ``size`` photo: a chrome
    one at the upper left and a black one at the upper right, 12% of the width across each."""
    r = 0.12 * size
    m = math.floor(0.05 * size + r) + 0.3  # off the pixel grid, as a real one is
    return [("chrome", Sphere(m, m + 0.2, r)), ("black", Sphere(size - 1 - m + 0.1, m - 0.15, r))]
