"""Normal maps of a model: from the PTM maximum or the CBM direct term, and their files.

Normal maps (:func:`normal_map`, :func:`write_normal_map`): R = x (image right), G = y (image
top), B = z (toward the camera); PNG as round((n + 1) / 2 * 255) in 8 bits, no sRGB; EXR as the raw
float components of n.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cbm.fitting.errors import CbmError
from cbm.fitting.io.images import write_exr_rgb, write_png
from cbm.fitting.io.modelfile import Model

NORMAL_SOURCES = ("ptm", "cbm")
NORMAL_SUFFIXES = (".png", ".exr")


def normal_map(model: Model, source: str = "ptm") -> np.ndarray:
    """(H, W, 3) float32 unit normals (x right, y up, z toward the camera) of ``model``:

    ptm: the light direction maximising the PTM (:func:`cbm.fitting.models.ptm.ptm_normals`);
    cbm: the CBM (:func:`cbm.fitting.models.reference.cbm_surface_normals`).
    """
    from cbm.fitting.models.ptm import ptm_normals
    from cbm.fitting.models.reference import cbm_planes, cbm_surface_normals, ptm_luminance, ptm_planes

    if source == "ptm":
        return ptm_normals(ptm_luminance(ptm_planes(model)[0]))
    if source == "cbm":
        return cbm_surface_normals(cbm_planes(model), model.color_space)
    raise ValueError(f"unknown normal source {source!r}; choose from {', '.join(NORMAL_SOURCES)}")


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
