"""Normal maps of a model (any model: PTM, HSH, RBF or CBM), and their files.

Normal maps (:func:`normal_map`, :func:`write_normal_map`): R = x (image right), G = y (image
top), B = z (toward the camera); PNG as round((n + 1) / 2 * 255) in 8 bits, no sRGB; EXR as the raw
float components of n.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import write_exr_rgb, write_png
from cbm.fitting.models.model import Model
from cbm.fitting.models.views import own_model

NORMAL_SUFFIXES = (".png", ".exr")


def normal_map(model: Model, source: str | None = None) -> np.ndarray:
    """(H, W, 3) float32 unit normals (x right, y up, z toward the camera) of model ``source`` of
    ``model`` (:func:`cbm.fitting.models.reference.surface_normals`), by default the file's own
    model (:func:`cbm.fitting.models.views.own_model`)."""
    from cbm.fitting.models.reference import surface_normals

    return surface_normals(model, source or own_model(model))


def write_normal_map(path: str | Path, normals: np.ndarray) -> None:
    """Write (H, W, 3) unit normals: PNG as round((n + 1) / 2 * 255) 8-bit (no sRGB), EXR as raw n."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        write_png(path, np.clip(np.round((normals + 1.0) * 127.5), 0, 255).astype(np.uint8))
    elif suffix == ".exr":
        write_exr_rgb(path, normals.astype(np.float32))
    else:
        raise CbmError(f"{path}: write a normal map as .png (8-bit) or .exr (float)")
