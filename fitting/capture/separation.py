"""Direct/global separation of each photo (thesis 3.1).

With patterns: Nayar, Krishnan, Grossberg & Raskar, "Fast separation of direct and global
components of a scene using high frequency illumination", SIGGRAPH 2006,
https://doi.org/10.1145/1141911.1141977.  Per pixel over the K shifted patterns of one light,
Lmax = max and Lmin = min.  With lit fraction alpha and projector black level b::

    Lmax = Ld + alpha Lg + b (1 - alpha) Lg
    Lmin = b Ld + (1 - alpha) Lg + alpha b Lg

a 2x2 linear system per pixel, solved in closed form (b = 0, alpha = 0.5: Ld = Lmax - Lmin,
Lg = 2 Lmin).

Without patterns (plain RTI captures) the split cannot be measured and is approximated; see
:func:`approximate_separation`.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from cbm.fitting.capture.capture import GRID_STEP, Capture, Tile
from cbm.fitting.core.colour import FLOAT
from cbm.fitting.numerics import order_statistics as order
from cbm.fitting.numerics.parallel import halo_bands, ordered_map
from cbm.fitting.numerics.scratch import Scratch, release


def nayar_separation(
    lmax: np.ndarray, lmin: np.ndarray, lit_fraction: float = 0.5, black_level: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Direct and global radiance from the max/min over shifted patterns (any equal shapes).

    Solves [[1, alpha + b(1-alpha)], [b, (1-alpha) + alpha b]] [Ld, Lg]^T = [Lmax, Lmin]^T.
    Both are clipped at 0: noise can make Lmax - Lmin slightly negative in dark pixels.
    """
    a, b = float(lit_fraction), float(black_level)
    m01 = a + b * (1.0 - a)
    m11 = (1.0 - a) + a * b
    det = m11 - b * m01  # = (1 - b)(1 - a) + ... > 0 for b < 1, 0 < a < 1
    ld = (m11 * lmax - m01 * lmin) / det
    lg = (lmin - b * lmax) / det
    return np.maximum(ld, 0.0).astype(FLOAT), np.maximum(lg, 0.0).astype(FLOAT)


class ApproximateSeparation:
    """Direct/global split of plain photos from the surface's own shadows ("shadow floor").

    Nayar's method needs a pattern that leaves some points unlit while their neighbours are lit.
    A rough surface does this to itself: under each light some points are in cast shadow and
    receive only global light, and global light varies slowly across the surface (it comes from
    inter-reflection and sub-surface scattering over a neighbourhood).  So for light n::

        A(p)   = median_n I_n(p)                    # albedo-like per-pixel scale (per channel)
        r_n    = I_n / A                            # brightness relative to the pixel's usual
        S_n    = blur_sigma(minfilter_w(r_n))       # the local shadow floor, spatially smooth
        G_n    = min(A * S_n, f_max * I_n)          # global estimate; D_n = I_n - G_n

    Dividing by A first keeps dark albedo (paint, flecks) from reading as shadow.  Where a window
    holds no shadowed point the floor overestimates global light, which ``f_max`` (the largest
    fraction of a photo counted as global) bounds.  f_max = 0.6: on the simulator 0.3 tracks the
    true global better (its surfaces hold 10-30% global light), but on the real icon capture 0.6
    gives the lower held-out CBM error (17.9 vs 21.8 RMSE at half size), and real data decide.  The smooth
    fields S_n are stored at 1/``step``
    resolution, so the estimate costs far less memory than a float copy of the capture.
    Measured against simulated truth, beside Nayar's separation, by ``cbm eval-separation``.
    """

    def __init__(
        self,
        capture: Capture,
        window: int = 9,
        sigma: float | None = None,
        max_fraction: float = 0.6,
        step: int = GRID_STEP,
        scratch: Scratch | None = None,
    ):
        self.window = int(window)
        self.sigma = float(sigma if sigma is not None else window)
        self.max_fraction = float(max_fraction)
        self.step = int(step)
        n = capture.n_lights
        h, w = capture.shape
        self.shape = (h, w)
        scratch = scratch or Scratch()  # albedo and floors: in memory, or spilled with the fit's outputs
        # per-pixel median over lights, channel by channel, tile by tile
        self.albedo = scratch.empty((h, w, 3), FLOAT)

        def median(band):
            r0, r1 = band
            t = capture.tile(r0, r1)
            # clipped somewhere: the median of the rest
            self.albedo[r0:r1] = order.median(t.full, t.valid[..., None])
            release(self.albedo, r0, r1)

        for _ in ordered_map(median, capture.bands()):
            pass
        self.floor = scratch.empty((n, -(-h // self.step), -(-w // self.step), 3), FLOAT)
        for _ in ordered_map(lambda i: self._floor(capture, i), range(n)):
            pass

    @staticmethod
    def halo(window: int = 9, sigma: float | None = None, step: int = GRID_STEP) -> int:
        """Rows beyond a band that its direct and global depend on, a multiple of ``step``: a band
        of a capture read with this many rows more on each side (from a multiple of ``step``)
        separates as the whole capture does.  A pixel's floor is the bilinear mix of two coarse
        rows, each the blur (ndimage's radius: 4 sigma) of coarse rows that are minima over the
        window's rows."""
        radius = int(4.0 * float(sigma if sigma is not None else window) / step + 0.5)
        return (radius + 1) * step + -(-(int(window) // 2) // step) * step

    def _safe(self, r0: int, r1: int) -> np.ndarray:
        """The albedo of rows [r0, r1), where a pixel black under most lights has no scale: the
        floor there is taken as 0."""
        return np.maximum(self.albedo[r0:r1], 1e-6)

    #: rows of a photo the floor is computed on at once (a multiple of every step used)
    FLOOR_ROWS = 256

    def _floor(self, capture: Capture, i: int) -> None:
        """Light ``i``'s smooth shadow floor on the coarse grid: the minimum at full resolution, in
        row bands with the window's halo (the same minimum as over the whole photo), then the blur
        on the grid (the field is smooth, so blurring 1/step^2 of the pixels is enough)."""
        h = self.shape[0]
        step = self.step
        rows = max(step, self.FLOOR_ROWS // step * step)
        coarse = np.empty(self.floor.shape[1:], FLOAT)
        kernel = np.ones((self.window, self.window), np.uint8)
        for r0, r1, a0, a1 in halo_bands(h, rows, self.window // 2):
            # OpenCV's erosion is the same minimum (edges replicated, as mode="nearest"), faster than
            # ndimage.minimum_filter (docs/results.md, 'Choices in the code')
            r = cv2.erode(capture.photo(i, (a0, a1)) / self._safe(a0, a1), kernel, borderType=cv2.BORDER_REPLICATE)
            coarse[r0 // step : -(-r1 // step)] = r[r0 - a0 : r1 - a0 : step, ::step]
        self.floor[i] = ndimage.gaussian_filter(coarse, sigma=(self.sigma / step,) * 2 + (0,), mode="nearest")
        release(self.floor[i], 0, coarse.shape[0])
        release(self.albedo, 0, h)

    def _floor_rows(self, r0: int, r1: int) -> np.ndarray:
        """Bilinear upsampling of the stored floors to rows [r0, r1): (N, r1-r0, W, 3).

        Output pixel (x, y) samples the coarse grid at (x / step, y / step), the last coarse row
        and column repeated past the edge: OpenCV's affine warp with that inverse map (its
        interpolation weights come from a 1/32 table, which holds the k / step weights of an
        integer step of 1, 2, 4, 8, 16 or 32 exactly), faster than numpy broadcasting (docs/results.md,
        'Choices in the code').
        """
        w = self.shape[1]
        s = float(self.step)
        inverse = np.array([[1.0 / s, 0.0, 0.0], [0.0, 1.0 / s, r0 / s]])
        out = np.empty((self.floor.shape[0], r1 - r0, w, 3), FLOAT)
        for n, coarse in enumerate(self.floor):
            out[n] = cv2.warpAffine(
                coarse,
                inverse,
                (w, r1 - r0),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_REPLICATE,
            )
        return out

    def split(self, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
        """Direct and global (N, h, W, 3) for one tile of the capture."""
        r0, r1 = tile.rows
        g = self.albedo[r0:r1][None] * self._floor_rows(r0, r1)
        release(self.albedo, r0, r1)
        g = np.minimum(g, self.max_fraction * tile.full)
        return tile.full - g, g


def separate_tile(
    capture: Capture, tile: Tile, approx: ApproximateSeparation | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Direct and global (N, h, W, 3) of one tile: Nayar with patterns, else ``approx``."""
    if tile.lmax is not None:
        return nayar_separation(tile.lmax, tile.lmin, capture.spec.lit_fraction, capture.spec.black_level)
    if approx is None:
        raise ValueError("a plain capture needs an ApproximateSeparation")
    return approx.split(tile)
