"""Reference (numpy) rendering of every model, the twin of each GLSL function, and error metrics.

Every ``*_value`` / ``render_*`` function here has a GLSL counterpart in ``shaders/`` with the same
name and formula; ``tests/test_shaders.py`` renders both and compares them.

Metrics are computed in 8-bit display units (0-255 in the capture's colour space), as the thesis
reports them: RMSE, PSNR, and the distribution of absolute differences of Fig. 3.11 (mean,
quartiles, and outliers beyond the box plot's upper whisker, Q3 + 1.5 IQR).
"""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np

from . import basis, colour
from .lights import Light
from .modelfile import Model, PTM_CHANNELS


def ptm_value(coeffs: np.ndarray, lu: float, lv: float) -> np.ndarray:
    """PTM luminance, clamped at zero: max(0, a0 lu^2 + a1 lv^2 + a2 lu lv + a3 lu + a4 lv + a5).

    coeffs : (..., 6) -> (...)
    """
    return np.maximum(basis.biquadratic_value(coeffs, lu, lv), 0.0)


def render_ptm(model: Model, lights: list[Light]) -> np.ndarray:
    """Sum over lights of intensity * colour * chroma * ptm_value.  Returns (H, W, 3) float32 linear."""
    model.require("ptm")
    coeffs = model.stack(PTM_CHANNELS[:6])
    chroma = model.stack(PTM_CHANNELS[6:])
    out = np.zeros(chroma.shape, np.float32)
    for light in lights:
        if light.above:
            lu, lv = light.uv
            out += ptm_value(coeffs, lu, lv)[..., None] * chroma * light.rgb
    return out


RENDERERS = {"ptm": render_ptm}


def render(model: Model, which: str, lights: list[Light], **options) -> np.ndarray:
    """Render ``which`` model ("ptm" or "cbm") of ``model`` under ``lights``: (H, W, 3) linear."""
    return RENDERERS[which](model, lights, **options)


def exposure_to_uint8(img: np.ndarray, exposure: float = 1.0, color_space: str = "srgb") -> np.ndarray:
    """Linear render -> 8-bit image in the capture's colour space."""
    return colour.to_uint8(img * np.float32(exposure), color_space)


# --------------------------------------------------------------------------------------------------
# metrics


@dataclass(frozen=True)
class ErrorStats:
    """Errors of one rendering against one or more photos, in 8-bit display units."""

    rmse: float
    psnr: float
    mean: float
    q25: float
    median: float
    q75: float
    outliers: float  # fraction of samples beyond Q3 + 1.5 IQR (the box plot's outliers)
    p99: float

    def as_dict(self) -> dict:
        return asdict(self)


def display_units(img: np.ndarray, color_space: str) -> np.ndarray:
    """Linear float -> display values 0..255 (not rounded)."""
    return colour.encode(img, color_space) * np.float32(255.0)


def error_stats(rendered: np.ndarray, photo: np.ndarray, color_space: str = "srgb",
                mask: np.ndarray | None = None) -> ErrorStats:
    """Compare linear renders with linear photos (same shape), in 8-bit display units.

    mask : optional bool array of pixels to count (e.g. not saturated in the photo).
    """
    d = np.abs(display_units(rendered, color_space) - display_units(photo, color_space))
    if mask is not None:
        d = d[np.broadcast_to(mask[..., None] if mask.ndim == d.ndim - 1 else mask, d.shape)]
    d = d.ravel().astype(np.float64)
    rmse = float(np.sqrt(np.mean(d * d)))
    # a perfect match has no finite PSNR; report the value of an RMSE of 1/1000 of a step
    psnr = float(20 * np.log10(255.0 / max(rmse, 1e-3)))
    q25, med, q75, p99 = np.percentile(d, [25, 50, 75, 99])
    out = float(np.mean(d > q75 + 1.5 * (q75 - q25)))
    return ErrorStats(rmse, psnr, float(d.mean()), float(q25), float(med), float(q75), out, float(p99))
