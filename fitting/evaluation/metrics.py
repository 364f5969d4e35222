"""Error metrics of renders against photos, in 8-bit display units.

Computed as the thesis reports them (0-255 in the capture's colour space): RMSE, PSNR, and the
distribution of absolute differences of Fig. 3.11 (mean, quartiles, and outliers beyond the box
plot's upper whisker, Q3 + 1.5 IQR); SSIM, sharpness and highlight recall beside them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cbm.fitting.core import colour

#: an error of more than this many 8-bit levels counts as gross (a visibly wrong pixel)
GROSS_ERROR = 25.0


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
    gross: float  # fraction of samples off by more than GROSS_ERROR levels: one yardstick for all models

    def as_dict(self) -> dict:
        return asdict(self)


def display_units(img: np.ndarray, color_space: str) -> np.ndarray:
    """Linear float -> display values 0..255 (not rounded)."""
    return colour.encode(img, color_space) * np.float32(255.0)


def error_stats(
    rendered: np.ndarray, photo: np.ndarray, color_space: str = "srgb", mask: np.ndarray | None = None
) -> ErrorStats:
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
    return ErrorStats(
        rmse,
        psnr,
        float(d.mean()),
        float(q25),
        float(med),
        float(q75),
        out,
        float(p99),
        float(np.mean(d > GROSS_ERROR)),
    )


def _grey_display(img: np.ndarray, color_space: str) -> np.ndarray:
    return colour.grey(display_units(img, color_space)).astype(np.float64)


def sharpness(img: np.ndarray, color_space: str = "srgb") -> float:
    """Mean gradient magnitude (central differences) of the grey display image, 8-bit units/px."""
    g = _grey_display(img, color_space)
    gy, gx = np.gradient(g)
    return float(np.mean(np.hypot(gx, gy)))


def ssim(a: np.ndarray, b: np.ndarray, color_space: str = "srgb") -> float:
    """Mean structural similarity of the grey display images (Wang et al. 2004, Gaussian window
    sigma 1.5, K1 0.01, K2 0.03, L 255), https://doi.org/10.1109/TIP.2003.819861."""
    from scipy.ndimage import gaussian_filter

    x, y = _grey_display(a, color_space), _grey_display(b, color_space)

    def f(v: np.ndarray) -> np.ndarray:
        return gaussian_filter(v, 1.5, truncate=3.5)

    mx, my = f(x), f(y)
    vx, vy, cxy = f(x * x) - mx * mx, f(y * y) - my * my, f(x * y) - mx * my
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    return float(s.mean())


def highlight_recall(render: np.ndarray, photo: np.ndarray, color_space: str = "srgb") -> float:
    """Fraction of the photo's highlights (its brightest 0.5% of pixels) that the render also
    shows among its brightest 2%: are the highlights where the photo has them?"""
    gp, gr = _grey_display(photo, color_space), _grey_display(render, color_space)
    hl = gp >= np.percentile(gp, 99.5)
    return float(np.mean(gr[hl] >= np.percentile(gr, 98)))
