"""``cbm lights --preview``: a contact sheet to check the lights at a glance.

One tile per photo and sphere (the crop around the sphere, the found highlight circled, the photo's
number, azimuth and elevation; a red frame and the reason where it has no direction), then a plot of
every direction on the hemisphere seen from above (rings at 30 and 60 degrees of elevation).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cbm.fitting.capture.spheres.detect import crop_box
from cbm.fitting.capture.spheres.lights import SphereLights, grey_display
from cbm.fitting.core.atomic import atomic_output
from cbm.fitting.core.images import read_image
from cbm.fitting.core.lights import azimuth_elevation

TILE = 128
PLOT = 512
COLUMNS = 8


def _tile(grey: np.ndarray, lights: SphereLights, i: int, k: int):
    from PIL import Image, ImageDraw

    s = lights.spheres[k]
    y0, y1, x0, x1 = crop_box(s, grey.shape)
    crop = Image.fromarray(np.clip(grey[y0:y1, x0:x1] * 255 + 0.5, 0, 255).astype(np.uint8)).convert("RGB")
    f = TILE / max(crop.size)
    crop = crop.resize((max(1, round(crop.size[0] * f)), max(1, round(crop.size[1] * f))))
    tile = Image.new("RGB", (TILE, TILE + 28), (24, 24, 24))
    tile.paste(crop, (0, 0))
    d = ImageDraw.Draw(tile)
    d.ellipse(
        [(s.cx - s.r - x0) * f, (s.cy - s.r - y0) * f, (s.cx + s.r - x0) * f, (s.cy + s.r - y0) * f],
        outline=(60, 140, 255),
    )
    p = lights.photos[i]
    h = p.highlights[k] if p.highlights else None
    if h is not None and math.isfinite(h.x):
        hx, hy = (h.x - x0) * f, (h.y - y0) * f
        colour = (255, 60, 60) if h.problem else (60, 255, 90)
        d.ellipse([hx - 6, hy - 6, hx + 6, hy + 6], outline=colour, width=2)
    if p.direction is not None:
        az, el = azimuth_elevation(p.direction)
        label = f"{i + 1} az {float(az):.0f} el {float(el):.0f}"
        d.text((3, TILE + 2), label, fill=(230, 230, 230))
        d.text((3, TILE + 14), f"conf {p.confidence:.2f}", fill=(170, 170, 170))
    else:
        d.rectangle([0, 0, TILE - 1, TILE + 27], outline=(255, 40, 40), width=3)
        d.text((3, TILE + 2), f"{i + 1} no direction", fill=(255, 90, 90))
        d.text((3, TILE + 14), (p.problem or "")[:22], fill=(255, 150, 150))
    return tile


def _hemisphere(lights: SphereLights):
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (PLOT, PLOT), (16, 16, 16))
    d = ImageDraw.Draw(img)
    c, rad = PLOT / 2, PLOT / 2 - 24
    for el in (0, 30, 60):
        r = rad * math.cos(math.radians(el))
        d.ellipse([c - r, c - r, c + r, c + r], outline=(80, 80, 80))
        d.text((c + 3, c - r + 2), f"{el}", fill=(120, 120, 120))
    d.line([c - rad, c, c + rad, c], fill=(50, 50, 50))
    d.line([c, c - rad, c, c + rad], fill=(50, 50, 50))
    for i, p in enumerate(lights.photos):
        if p.direction is None:
            continue
        x, y = c + rad * p.direction[0], c - rad * p.direction[1]  # seen from above: y up
        g = int(80 + 175 * p.confidence)
        d.ellipse([x - 4, y - 4, x + 4, y + 4], fill=(255, g, 60))
        d.text((x + 5, y - 5), str(i + 1), fill=(200, 200, 200))
    d.text((6, 6), "light directions, seen from above (x right, y up)", fill=(200, 200, 200))
    return img


def write_preview(path: Path, lights: SphereLights) -> None:
    """Write the contact sheet (PNG) of ``lights`` to ``path``, atomically."""
    from PIL import Image

    tiles = []
    for i, p in enumerate(lights.photos):
        grey = grey_display(read_image(p.path))
        tiles += [_tile(grey, lights, i, k) for k in range(len(lights.spheres))]
    cols = min(COLUMNS * max(1, len(lights.spheres)), max(len(tiles), 1))
    rows = math.ceil(len(tiles) / cols)
    th = TILE + 28
    sheet = Image.new("RGB", (max(cols * TILE, PLOT), rows * th + PLOT), (0, 0, 0))
    for j, t in enumerate(tiles):
        sheet.paste(t, ((j % cols) * TILE, (j // cols) * th))
    sheet.paste(_hemisphere(lights), (0, rows * th))
    with atomic_output(path) as tmp:
        sheet.save(tmp, format="PNG")
