"""Photos in, light directions out: the spheres found (or given), a highlight per photo and sphere,
a direction per photo (spheres averaged, weighted by confidence), near-light positions where two or
more spheres see the light.

The photos are read twice at most: once at a reduced size to find the spheres (only when none is
given), once for the crops around them (photos small enough not to be reduced are read once).
Memory: the reduced photos while the spheres are found, then the crops.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import CaptureSpec, LightSpec
from cbm.fitting.capture.files import lp_text
from cbm.fitting.capture.spheres.detect import (
    Highlight,
    circle_candidates,
    crop_box,
    find_highlight,
    refine_outline,
    visible_fraction,
)
from cbm.fitting.capture.spheres.geometry import (
    Lens,
    Sphere,
    angle_deg,
    light_orthographic,
    light_perspective,
    near_light,
    normal_orthographic,
    sphere_centre,
    view_ray,
)
from cbm.fitting.core.atomic import write_text
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import read_image
from cbm.fitting.core.progress import Progress

LIGHTS_FORMAT, LIGHTS_VERSION = "cbm-lights", 1
#: the spheres are looked for on photos reduced to this many pixels along their longer side
SEARCH_SIDE = 1024
#: a candidate circle is a sphere when its :func:`_score` reaches this
MIN_SCORE = 0.4
#: found spheres whose directions differ from the best one's by more than this (median, degrees)
#: are not spheres
AGREE_DEG = 10.0
#: spheres whose directions for one photo differ by more than this (degrees) halve its confidence
DISAGREE_DEG = 3.0


def grey_display(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) stored photo -> (H, W) float32 grey display values in [0, 1]."""
    from cbm.fitting.core import colour

    if img.dtype.kind == "u":
        v = colour.decode(img, "linear")  # stored / max: the display values, as Capture.tile gives them
    else:
        v = colour.encode(np.nan_to_num(img, nan=0.0, posinf=1.0, neginf=0.0))
    return colour.grey(v)


@dataclass
class PhotoLight:
    """One photo's light: its direction (None where it cannot be read), confidence 0..1, the
    highlight on each sphere, why there is no direction, and the near-light position if any."""

    path: Path
    direction: np.ndarray | None = None
    confidence: float = 0.0
    highlights: list[Highlight | None] = field(default_factory=list)
    problem: str | None = None
    position: np.ndarray | None = None
    spread_deg: float = 0.0  # largest angle between the spheres' directions


@dataclass
class SphereLights:
    photos: list[PhotoLight]
    spheres: list[Sphere]
    lens: Lens | None
    found: bool  # the spheres were found, not given

    @property
    def usable(self) -> list[PhotoLight]:
        return [p for p in self.photos if p.direction is not None]

    @property
    def flagged(self) -> list[PhotoLight]:
        return [p for p in self.photos if p.direction is None]

    def capture_spec(self, source: Path) -> CaptureSpec:
        """The capture of the photos that have a direction (for ``cbm fit --sphere``)."""
        if len(self.usable) == 0:
            raise CbmError(f"{source}: no photo has a highlight on the sphere; no lights to fit")
        return CaptureSpec(
            source,
            tuple(
                LightSpec(tuple(map(float, p.direction)), p.path, (), f"{p.path.name} (sphere)") for p in self.usable
            ),
        )

    def lp_text(self, lp_path: Path) -> str:
        names = [os.path.relpath(p.path, lp_path.parent) for p in self.usable]
        return lp_text(names, np.array([p.direction for p in self.usable]).reshape(-1, 3))

    def document(self) -> dict:
        unit = "sphere radii, camera at the origin" if self.lens else "pixels; x right, y up, z toward the camera"

        def highlight(h: Highlight | None):
            if h is None:
                return None
            return {
                "x": round(h.x, 3) if math.isfinite(h.x) else None,
                "y": round(h.y, 3) if math.isfinite(h.y) else None,
                "contrast": round(h.contrast, 4),
                "confidence": round(h.confidence, 3),
                "problem": h.problem,
            }

        return {
            "format": LIGHTS_FORMAT,
            "version": LIGHTS_VERSION,
            "spheres": [{"cx": s.cx, "cy": s.cy, "r": s.r, "found": self.found} for s in self.spheres],
            "projection": {"model": "perspective", "focal_px": self.lens.focal_px}
            if self.lens
            else {"model": "orthographic"},
            "position_unit": unit,
            "photos": [
                {
                    "image": p.path.name,
                    "direction": None if p.direction is None else [round(float(v), 6) for v in p.direction],
                    "confidence": round(p.confidence, 3),
                    "problem": p.problem,
                    "spheres_spread_deg": round(p.spread_deg, 3),
                    "position": None if p.position is None else [round(float(v), 3) for v in p.position],
                    "highlights": [highlight(h) for h in p.highlights],
                }
                for p in self.photos
            ],
        }

    def write(self, lp_path: Path) -> Path:
        """Write the .lp (photos with a direction) and, beside it, the JSON of every photo; returns it."""
        if not self.usable:
            raise CbmError(f"{lp_path}: not written: no photo has a highlight on the sphere")
        side = lp_path.with_suffix(".json")
        write_text(side, json.dumps(self.document(), indent=1) + "\n")
        write_text(lp_path, self.lp_text(lp_path))
        return side


def _reduced(g: np.ndarray, factor: int) -> np.ndarray:
    import cv2

    if factor == 1:
        return g
    h, w = g.shape
    return cv2.resize(g, (w // factor, h // factor), interpolation=cv2.INTER_AREA)


def _score(sphere: Sphere, stack: list[np.ndarray]) -> float:
    """How much a candidate outline looks like a sphere's, 0..1: the share of the photos with a
    highlight on it, less for highlights with rival spots (a textured patch has many), for ones
    beyond 0.75 radii (a light above the horizon lights a sphere within 0.71), and unless the
    highlights go around the centre (in at least 9 of 12 sectors) as the lights go around."""
    shape = stack[0].shape
    y0, y1, x0, x1 = crop_box(sphere, shape)
    hs = [find_highlight(g[y0:y1, x0:x1], sphere, (y0, x0), shape) for g in stack]
    ok = [h for h in hs if h.problem is None]
    if len(ok) < 2:
        return 0.0
    rho = np.array([math.hypot(h.x - sphere.cx, h.y - sphere.cy) / sphere.r for h in ok])
    angles = [math.atan2(h.y - sphere.cy, h.x - sphere.cx) for h, r in zip(ok, rho) if r > 0.2]
    sectors = len({int((a + math.pi) / (2 * math.pi) * 12) % 12 for a in angles})
    rival = float(np.mean([h.rival for h in ok]))
    return len(ok) / len(stack) * (1.0 - rival) ** 0.5 * float(np.mean(rho < 0.75)) * min(1.0, sectors / 9)


def find_spheres(stack: list[np.ndarray], max_spheres: int = 4) -> list[Sphere]:
    """The spheres in a stack of grey photos: circles of the median photo (their outlines refined)
    on which the photos' highlights move, best first, none overlapping another."""
    med = np.median(np.stack(stack), axis=0).astype(np.float32)
    outlines = [refine_outline(med, c) for c in circle_candidates(med)]
    scored = sorted(((_score(c, stack), c) for c in outlines), key=lambda t: -t[0])
    chosen: list[Sphere] = []
    for score, c in scored:
        if score < MIN_SCORE or len(chosen) == max_spheres:
            break
        if all(math.hypot(c.cx - s.cx, c.cy - s.cy) > c.r + s.r for s in chosen):
            chosen.append(c)
    return chosen


def find_lights(
    photos: list[Path],
    spheres: list[Sphere] | None = None,
    lens: Lens | None = None,
    drop: set[int] = frozenset(),
    progress: bool | None = None,
) -> SphereLights:
    """Light directions of ``photos`` from the highlights on ``spheres`` (None: find them).
    ``drop``: 1-based photo numbers to leave out."""
    if not photos:
        raise CbmError("no photos to find lights in")
    bad = sorted(i for i in drop if not 1 <= i <= len(photos))
    if bad:
        raise CbmError(f"--drop {','.join(map(str, bad))}: photos are numbered 1 to {len(photos)}")
    found = spheres is None
    first = grey_display(read_image(photos[0]))
    shape = first.shape
    full: list[np.ndarray] | None = None  # the photos already read at full size (found at factor 1)
    if found:
        factor = max(1, math.ceil(max(shape) / SEARCH_SIDE))
        small = []
        with Progress(len(photos), "finding spheres", progress) as bar:
            for i, p in enumerate(photos):
                g = first if i == 0 else _load(p, shape)
                small.append(_reduced(g, factor))
                bar.advance()
        spheres = [
            Sphere(s.cx * factor + (factor - 1) / 2, s.cy * factor + (factor - 1) / 2, s.r * factor)
            for s in find_spheres(small)
        ]
        full = small if factor == 1 else None  # small photos: read once, not again for the crops
        del small
        if not spheres:
            raise CbmError(
                f"{photos[0].parent}: no sphere found (no circle on which the highlight moves from photo to "
                f"photo); give it with --sphere cx,cy,r or --sphere-points"
            )
    for s in spheres:
        if visible_fraction(s, shape) < 0.25:
            raise CbmError(
                f"sphere {s}: less than a quarter of it is inside the {shape[1]}x{shape[0]} photos; check cx,cy,r"
            )
    boxes = [crop_box(s, shape) for s in spheres]
    crops: list[list[np.ndarray]] = [[] for _ in spheres]
    with Progress(len(photos), "reading highlights", progress) as bar:
        for i, p in enumerate(photos):
            g = full[i] if full is not None else first if i == 0 else _load(p, shape)
            for k, (y0, y1, x0, x1) in enumerate(boxes):
                crops[k].append(g[y0:y1, x0:x1].copy())
            bar.advance()
    del full
    if found:  # the outline to a fraction of a pixel, from the median crop (highlights averaged out)
        spheres = [refine_outline(np.median(np.stack(c), 0), s, b[::2]) for s, c, b in zip(spheres, crops, boxes)]
    highlights = [
        [find_highlight(crops[k][i], s, boxes[k][::2], shape) for k, s in enumerate(spheres)]
        for i in range(len(photos))
    ]
    if found:
        keep = _agreeing(spheres, highlights)
        spheres = [s for s, k in zip(spheres, keep) if k]
        highlights = [[h for h, k in zip(row, keep) if k] for row in highlights]
    out = [PhotoLight(p) for p in photos]
    for i, pl in enumerate(out):
        if i + 1 in drop:
            pl.problem = "left out (--drop)"
            continue
        pl.highlights = highlights[i]
        _combine(pl, spheres, lens)
    return SphereLights(out, spheres, lens, found)


def _agreeing(spheres: list[Sphere], highlights: list[list[Highlight]]) -> list[bool]:
    """Which found spheres see the same lights as the best one (the first): a median angle within
    AGREE_DEG between their directions (a near light moves them apart a little; a circle of
    texture that is no sphere disagrees by tens of degrees)."""
    keep = [True]
    for k in range(1, len(spheres)):
        angles = [
            angle_deg(
                light_orthographic(spheres[0], row[0].x, row[0].y), light_orthographic(spheres[k], row[k].x, row[k].y)
            )
            for row in highlights
            if row[0].problem is None and row[k].problem is None
        ]
        keep.append(bool(angles) and float(np.median(angles)) <= AGREE_DEG)
    return keep


def _load(path: Path, shape: tuple[int, int]) -> np.ndarray:
    g = grey_display(read_image(path))
    if g.shape != shape:
        raise CbmError(
            f"{path}: {g.shape[1]}x{g.shape[0]} pixels, the first photo {shape[1]}x{shape[0]}; all photos of a "
            f"capture must have one size"
        )
    return g


def _combine(pl: PhotoLight, spheres: list[Sphere], lens: Lens | None) -> None:
    """The photo's direction from its spheres' highlights, and the light's position where two or
    more see it from far enough apart."""
    dirs, weights, points = [], [], []
    for s, h in zip(spheres, pl.highlights):
        if h.problem is not None:
            continue
        if lens is None:
            d = light_orthographic(s, h.x, h.y)
            n = normal_orthographic(s, h.x, h.y)
            points.append(np.array([s.cx, -s.cy, 0.0]) + s.r * n)
        else:
            d = light_perspective(s, lens, h.x, h.y)
            half = d - view_ray(lens, h.x, h.y)  # light + view: the normal at the highlight
            points.append(sphere_centre(s, lens) + half / np.linalg.norm(half))
        dirs.append(d / np.linalg.norm(d))
        weights.append(max(h.confidence, 1e-3))
    if not dirs:
        pl.problem = next(h.problem for h in pl.highlights)
        return
    dirs_a = np.array(dirs)
    mean = (np.array(weights)[:, None] * dirs_a).sum(0)
    pl.direction = mean / np.linalg.norm(mean)
    pl.confidence = float(np.average(weights, weights=weights))
    if len(dirs) > 1:
        pl.spread_deg = float(np.max(angle_deg(dirs_a[:, None], dirs_a[None])))
        if pl.spread_deg > DISAGREE_DEG:
            pl.confidence *= 0.5
        pl.position = near_light(np.array(points), dirs_a).position


#: EXIF tags (in the Exif IFD) a lens is read from
_EXIF_IFD, _FOCAL, _FOCAL_35MM, _PLANE_XRES, _PLANE_UNIT, _PIXEL_X = 0x8769, 0x920A, 0xA405, 0xA20E, 0xA210, 0xA002
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


def lens_from_exif(photo: Path, width: int, height: int) -> Lens | None:
    """The lens of a photo from its EXIF: the focal length over the sensor's width (from the focal
    plane resolution), else the 35 mm equivalent focal length over 36 mm; None without either."""
    from PIL import Image

    try:
        with Image.open(photo) as im:
            exif = im.getexif().get_ifd(_EXIF_IFD)
    except (OSError, ValueError, SyntaxError):
        return None
    try:
        focal = float(exif.get(_FOCAL, 0) or 0)
        xres, unit = float(exif.get(_PLANE_XRES, 0) or 0), int(exif.get(_PLANE_UNIT, 2) or 2)
        pixels = float(exif.get(_PIXEL_X, width) or width)
        if focal > 0 and xres > 0 and unit in _UNIT_MM:
            return Lens.from_mm(focal, pixels / xres * _UNIT_MM[unit], width, height)
        f35 = float(exif.get(_FOCAL_35MM, 0) or 0)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return Lens.from_mm(f35, 36.0, width, height) if f35 > 0 else None
