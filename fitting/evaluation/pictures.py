"""Pictures people look at: labelled side-by-side panels of photos and renders."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

LABEL_H = 18


def labelled_row(panels: list[np.ndarray], labels: list[str], gap: int = 4) -> np.ndarray:
    """Place (H, W, 3) uint8 panels left to right with a caption strip above each."""
    h = max(p.shape[0] for p in panels)
    w = sum(p.shape[1] for p in panels) + gap * (len(panels) - 1)
    canvas = Image.new("RGB", (w, h + LABEL_H), (24, 24, 24))
    draw = ImageDraw.Draw(canvas)
    x = 0
    for panel, label in zip(panels, labels):
        canvas.paste(Image.fromarray(panel), (x, LABEL_H))
        draw.text((x + 4, 3), label, fill=(235, 235, 235))
        x += panel.shape[1] + gap
    return np.asarray(canvas)


def stack_rows(rows: list[np.ndarray], gap: int = 4) -> np.ndarray:
    """Stack uint8 images of equal width top to bottom."""
    w = max(r.shape[1] for r in rows)
    out = np.full((sum(r.shape[0] for r in rows) + gap * (len(rows) - 1), w, 3), 24, np.uint8)
    y = 0
    for r in rows:
        out[y : y + r.shape[0], : r.shape[1]] = r
        y += r.shape[0] + gap
    return out
