"""Finding a sphere's outline and, in each photo, the highlight on it.

Values are grey display values in [0, 1] (the photos' stored values scaled), images (H, W) float32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbm.fitting.capture.spheres.geometry import Sphere
from cbm.fitting.core.errors import CbmError

#: highlights are looked for inside this fraction of the radius (the limb mixes sphere and background)
INNER = 0.96
#: a highlight must stand this far above the sphere's median (display units) ...
MIN_CONTRAST = 0.12
#: ... and this many times the pixel noise (JPEG, sensor, a glossy ball's sparkle)
MIN_CONTRAST_NOISE = 8.0
#: bright specks closer than this (share of the radius) are one highlight, not rivals
MERGE = 0.08
#: a ray finds the limb only where sphere and background differ by this much (display units)
MIN_LIMB_STEP = 0.08
#: a highlight's centre is the weighted centre of its part above this share of its height
CORE = 0.75


@dataclass(frozen=True)
class Highlight:
    """The highlight on one sphere in one photo: sub-pixel centre (image pixels), its height above
    the sphere's own level, the share of the next brightest spot's height, and, where no direction
    can be read from it, why (``problem``)."""

    x: float
    y: float
    contrast: float
    rival: float
    problem: str | None = None

    @property
    def confidence(self) -> float:
        """0..1: a tall, single highlight is 1; faint ones and ones with a rival spot score less."""
        if self.problem:
            return 0.0
        return float(np.clip(self.contrast / 0.4, 0.0, 1.0) * (1.0 - 0.8 * self.rival))


def parse_circle(text: str) -> Sphere:
    """``"cx,cy,r"`` (pixels) -> Sphere."""
    try:
        cx, cy, r = (float(v) for v in text.split(","))
    except ValueError:
        raise CbmError(f"--sphere {text!r}: give cx,cy,r in pixels (e.g. 812,640,95), or auto") from None
    if not all(math.isfinite(v) for v in (cx, cy, r)) or r < 3:
        raise CbmError(f"--sphere {text!r}: the centre must be finite and the radius at least 3 pixels")
    return Sphere(cx, cy, r)


def fit_circle(x: np.ndarray, y: np.ndarray) -> Sphere:
    """Least-squares circle through points (the algebraic fit of Kasa, then geometric refinement)."""
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    d, e, f = np.linalg.lstsq(a, x * x + y * y, rcond=None)[0]
    cx, cy = d / 2.0, e / 2.0
    r = math.sqrt(max(f + cx * cx + cy * cy, 0.0))
    for _ in range(5):  # Gauss-Newton on the distances to the centre
        dx, dy = x - cx, y - cy
        dist = np.maximum(np.hypot(dx, dy), 1e-9)
        jac = np.stack([-dx / dist, -dy / dist, -np.ones_like(x)], axis=1)
        step = np.linalg.lstsq(jac, -(dist - r), rcond=None)[0]
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
    return Sphere(float(cx), float(cy), float(abs(r)))


def outline_from_points(text: str) -> Sphere:
    """``"x1,y1,x2,y2,..."``: points on a sphere's outline.  Three or four give a circle; five or
    more an ellipse (a sphere seen off-axis), used as the circle of the same centre and area."""
    try:
        v = np.array([float(t) for t in text.split(",")], np.float64)
    except ValueError:
        raise CbmError(f"--sphere-points {text!r}: give x1,y1,x2,y2,... in pixels") from None
    if v.size % 2 or v.size < 6 or not np.all(np.isfinite(v)):
        raise CbmError(f"--sphere-points {text!r}: give at least three x,y points on the sphere's outline")
    x, y = v[0::2], v[1::2]
    if len(x) < 5:
        s = fit_circle(x, y)
    else:
        import cv2

        (cx, cy), (d1, d2), _ = cv2.fitEllipse(np.stack([x, y], 1).astype(np.float32))
        s = Sphere(float(cx), float(cy), float(math.sqrt(d1 * d2) / 2.0))
    if not s.r >= 3 or not math.isfinite(s.r):
        raise CbmError(f"--sphere-points {text!r}: the points do not outline a sphere (on a line?)")
    return s


def crop_box(sphere: Sphere, shape: tuple[int, int], margin: float = 1.3) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1): the part of an image within ``margin`` radii (and 2 px) of a sphere's centre;
    the default is what a sphere's detection reads."""
    h, w = shape
    m = margin * sphere.r + 2
    return (
        max(0, int(sphere.cy - m)),
        min(h, int(math.ceil(sphere.cy + m)) + 1),
        max(0, int(sphere.cx - m)),
        min(w, int(math.ceil(sphere.cx + m)) + 1),
    )


def visible_fraction(sphere: Sphere, shape: tuple[int, int]) -> float:
    """Share of the sphere's disc inside the image."""
    y0, y1, x0, x1 = crop_box(sphere, shape, 1.0)
    if y1 <= y0 or x1 <= x0:
        return 0.0
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = np.hypot(xx - sphere.cx, yy - sphere.cy) <= sphere.r
    return float(inside.sum() / (math.pi * sphere.r * sphere.r))


def find_highlight(crop: np.ndarray, sphere: Sphere, origin: tuple[int, int], shape: tuple[int, int]) -> Highlight:
    """The highlight on ``sphere`` in ``crop`` (grey display values of the image rows/columns from
    ``origin`` = (y0, x0), of an image of ``shape``): the weighted centre of the bright spot around
    the brightest point inside the sphere, above ``CORE`` of its height over the sphere's median.
    Bright specks within ``MERGE`` radii of each other count as one spot (a glossy ball's sparkle)."""
    import cv2

    y0, x0 = origin
    h, w = crop.shape
    crop = crop.astype(np.float32)
    smooth = cv2.GaussianBlur(crop, (0, 0), max(0.7, sphere.r / 120.0))
    yy, xx = np.mgrid[0:h, 0:w]
    dist = np.hypot(xx + x0 - sphere.cx, yy + y0 - sphere.cy)
    inside = dist <= INNER * sphere.r
    if inside.sum() < 12:
        return Highlight(float("nan"), float("nan"), 0.0, 0.0, "the sphere is outside the photo")
    level = float(np.median(smooth[inside]))
    noise = 1.4826 * float(np.median(np.abs(crop - smooth)[inside]))  # pixel noise: JPEG, sensor, sparkle
    peak_idx = int(np.argmax(np.where(inside, smooth, -np.inf)))
    py, px = divmod(peak_idx, w)
    contrast = float(smooth[py, px]) - level
    if contrast < max(MIN_CONTRAST, MIN_CONTRAST_NOISE * noise):
        return Highlight(float("nan"), float("nan"), max(contrast, 0.0), 0.0, "no highlight on the sphere (in shadow?)")
    # the spot: the part of the brightest point's neighbourhood above CORE of its height (a glow
    # beside a sharp highlight, the lit ground mirrored next to the light, stays out)
    thr = level + CORE * contrast
    _, core = cv2.connectedComponents(((smooth >= thr) & inside).astype(np.uint8), connectivity=8)
    blob = core == core[py, px]
    wgt = np.where(blob, smooth - thr, 0.0)
    cx = float((wgt * xx).sum() / wgt.sum()) + x0
    cy = float((wgt * yy).sum() / wgt.sum()) + y0
    # rivals: other bright spots (above half the height) not within MERGE radii of this one
    above = (smooth >= level + 0.5 * contrast) & inside
    reach = max(1, int(round(MERGE * sphere.r)))
    merged = cv2.dilate(above.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1,) * 2))
    n, labels = cv2.connectedComponents(merged, connectivity=8)
    others = [float(smooth[(labels == k) & above].max()) - level for k in range(1, n) if k != labels[py, px]]
    rival = max(others, default=0.0) / contrast
    # the brightest point at the edge of the searched disc, or at the photo's border: the highlight's
    # middle may lie beyond it
    edge = max(2.0, 0.03 * sphere.r)
    if dist[py, px] >= INNER * sphere.r - edge:
        return Highlight(cx, cy, contrast, rival, "the highlight is cut off at the sphere's edge")
    by, bx = np.nonzero(blob)
    if (
        np.any(by + y0 == 0)
        or np.any(bx + x0 == 0)
        or np.any(by + y0 == shape[0] - 1)
        or np.any(bx + x0 == shape[1] - 1)
    ):
        return Highlight(cx, cy, contrast, rival, "the highlight is cut off by the photo's border")
    return Highlight(cx, cy, contrast, rival)


def _limb_points(image: np.ndarray, sphere: Sphere, origin: tuple[int, int], rays: int):
    """Along ``rays`` rays from the centre, the first strong edge going outward (a peak of the
    profile's slope of at least a third of the ray's steepest, at least MIN_LIMB_STEP over two
    pixels; to a fraction of a pixel by a parabola through the peak): the sphere's inside is
    smooth, so the first edge is its limb, whatever lies beyond (texture, a bright stand);
    (x, y, usable) per ray."""
    from scipy import ndimage

    y0, x0 = origin
    step = 0.25
    t = np.arange(0.7 * sphere.r, 1.3 * sphere.r, step)
    ang = np.linspace(0.0, 2 * math.pi, rays, endpoint=False)
    xs = sphere.cx - x0 + np.cos(ang)[:, None] * t[None]
    ys = sphere.cy - y0 + np.sin(ang)[:, None] * t[None]
    h, w = image.shape
    ok = np.all((xs >= 0) & (xs <= w - 1) & (ys >= 0) & (ys <= h - 1), axis=1)
    prof = ndimage.map_coordinates(image.astype(np.float64), [ys, xs], order=1, mode="nearest")
    prof = ndimage.gaussian_filter1d(prof, 0.5 / step, axis=1)
    slope = np.abs(np.gradient(prof, step, axis=1))  # per pixel
    peak = (slope[:, 1:-1] >= slope[:, :-2]) & (slope[:, 1:-1] > slope[:, 2:])
    strong = peak & (slope[:, 1:-1] >= np.maximum(slope.max(axis=1, keepdims=True) / 3, MIN_LIMB_STEP / 2))
    usable = ok & strong.any(axis=1)
    k = np.argmax(strong, axis=1) + 1  # the first strong peak
    rows = np.arange(rays)
    g0, g1, g2 = slope[rows, k - 1], slope[rows, k], slope[rows, np.minimum(k + 1, len(t) - 1)]
    denom = g0 - 2 * g1 + g2
    frac = np.where(denom < 0, 0.5 * (g0 - g2) / np.where(denom < 0, denom, -1.0), 0.0)
    radius = t[k] + step * np.clip(frac, -0.5, 0.5)
    return sphere.cx + np.cos(ang) * radius, sphere.cy + np.sin(ang) * radius, usable


def refine_outline(image: np.ndarray, sphere: Sphere, origin: tuple[int, int] = (0, 0), rays: int = 360) -> Sphere:
    """The outline to a fraction of a pixel: limb points (:func:`_limb_points`) on rays from the
    centre, a circle fitted to them, the points off it dropped (a highlight, an occluder, a dark
    patch of background); three times, the rays cast again from the new centre."""
    s = sphere
    for _ in range(3):
        ex, ey, keep = _limb_points(image, s, origin, rays)
        if keep.sum() < 16:
            return s
        # start from the median distance to the current centre (outliers do not pull it), then
        # alternate circle fits and rejections
        dist = np.hypot(ex - s.cx, ey - s.cy)
        keep &= np.abs(dist - np.median(dist[keep])) < max(0.05 * s.r, 1.0)
        if keep.sum() < 16:
            return s
        fit = fit_circle(ex[keep], ey[keep])
        for _ in range(4):
            res = np.hypot(ex - fit.cx, ey - fit.cy) - fit.r
            spread = 1.4826 * np.median(np.abs(res[keep])) + 0.02
            keep &= np.abs(res) < max(3.0 * spread, 0.3)
            if keep.sum() < 16:
                break
            fit = fit_circle(ex[keep], ey[keep])
        if abs(fit.r - s.r) > 0.25 * s.r or math.hypot(fit.cx - s.cx, fit.cy - s.cy) > 0.25 * s.r:
            return s  # not this circle's limb: keep what we had
        s = fit
    return s


def circle_candidates(image: np.ndarray, max_candidates: int = 12) -> list[Sphere]:
    """Circles in a grey image (OpenCV's Hough transform, both of its variants): candidate outlines."""
    import cv2

    u8 = np.clip(image * 255.0 + 0.5, 0, 255).astype(np.uint8)
    u8 = cv2.GaussianBlur(u8, (0, 0), 1.5)
    side = min(image.shape)
    lo, hi = max(6, int(0.02 * side)), int(0.5 * side)
    found = []
    for method, p1, p2 in ((cv2.HOUGH_GRADIENT_ALT, 100, 0.6), (cv2.HOUGH_GRADIENT, 200, 40)):
        c = cv2.HoughCircles(u8, method, 1.5, lo, param1=p1, param2=p2, minRadius=lo, maxRadius=hi)
        if c is not None:
            found += [Sphere(float(x), float(y), float(r)) for x, y, r in c[0][:max_candidates]]
    return found
