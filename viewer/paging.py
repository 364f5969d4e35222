"""Finer tiles of a big model, paged in where the plane is zoomed (``cbm view`` of a model file larger
than the GPU budget).

The viewer opens such a file at the finest MIP level whose textures fit the budget (the *coarse*
model, always resident: :meth:`cbm.viewer.app.App._load`).  When the plane is zoomed in so far that
a coarse texel spans more than a screen pixel, the visible part of the plane, with a margin, is
read at the level that gives about a texel a pixel, on a thread (:class:`Pager`: only the tiles of
that region are read, :class:`cbm.fitting.formats.exr.modelfile.Region`), and drawn over the coarse level
once it is uploaded (:meth:`cbm.viewer.renderer.Renderer.set_detail`: the shaders map the plane's uv
into the region's textures).  Until then, and as soon as the view leaves the region, the coarse
level is drawn: the picture is never blank, only blurred for the moment a region loads.  The detail
never takes more than the budget left beside the coarse level.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from pathlib import Path

from cbm.fitting.formats.exr.modelfile import Region, read_model, texture_bytes
from cbm.fitting.models.model import Model
from cbm.viewer.camera import letterbox

#: the region read around the visible part: this share of its width and height on every side
MARGIN = 0.5
#: a finer level is read once a coarse texel spans this many screen pixels
MAGNIFICATION = 1.5


@dataclass(frozen=True)
class Detail:
    """A region of the model file at one MIP level: ``crop`` (x, y, w, h) in level-0 pixels, and
    the part of the plane it covers, ``uv`` = (u0, v0, u1, v1) (v up, as the plane's)."""

    level: int
    crop: tuple[int, int, int, int]
    uv: tuple[float, float, float, float]

    def covers(self, uv: tuple[float, float, float, float]) -> bool:
        u0, v0, u1, v1 = self.uv
        eps = 1e-9
        return uv[0] >= u0 - eps and uv[1] >= v0 - eps and uv[2] <= u1 + eps and uv[3] <= v1 + eps

    def uv_transform(self) -> tuple[float, float, float, float]:
        """(offset u, offset v, scale u, scale v): the plane's uv -> this region's texture uv."""
        u0, v0, u1, v1 = self.uv
        su, sv = 1.0 / (u1 - u0), 1.0 / (v1 - v0)
        return (-u0 * su, -v0 * sv, su, sv)


def view_window(
    extent: tuple[float, float], zoom: float, pan: tuple[float, float], viewport: tuple[int, int]
) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) in the plane's world units that the view shows: the plane camera's
    letterboxed window of ``extent`` (half width, half height) / ``zoom`` about ``pan``."""
    hw, hh = letterbox(extent[0] / zoom, extent[1] / zoom, viewport[0] / max(viewport[1], 1))
    return pan[0] - hw, pan[1] - hh, pan[0] + hw, pan[1] + hh


def visible_uv(extent: tuple[float, float], window: tuple[float, float, float, float]) -> tuple[float, ...]:
    """The plane's uv rectangle (u0, v0, u1, v1) a :func:`view_window` shows, clipped to the plane."""

    def u(x: float) -> float:
        return min(1.0, max(0.0, (x + extent[0]) / (2 * extent[0])))

    def v(y: float) -> float:
        return min(1.0, max(0.0, (y + extent[1]) / (2 * extent[1])))

    return u(window[0]), v(window[1]), u(window[2]), v(window[3])


def wanted_detail(
    full: tuple[int, int],
    coarse_level: int,
    textures: int,
    budget: int,
    extent: tuple[float, float],
    window: tuple[float, float, float, float],
    viewport: tuple[int, int],
) -> Detail | None:
    """The region and level to read for the view (None: the coarse level is fine enough).

    ``full``: (w, h) of level 0; ``textures``: packed textures a texel; ``budget``: GPU bytes left
    for the detail; ``window``: :func:`view_window`; ``viewport``: the view's size in pixels."""
    w0, h0 = full
    uv = visible_uv(extent, window)
    if uv[2] <= uv[0]:  # the view is off the plane
        return None
    # screen pixels per level-0 texel: the window's width in plane widths holds that many texels
    px_per_texel0 = viewport[0] / ((window[2] - window[0]) / (2 * extent[0]) * w0)
    if px_per_texel0 * 2**coarse_level <= MAGNIFICATION:
        return None
    level = max(0, min(coarse_level - 1, math.floor(math.log2(max(1.0 / px_per_texel0, 1.0)))))
    du, dv = (uv[2] - uv[0]) * MARGIN, (uv[3] - uv[1]) * MARGIN
    region = (max(0.0, uv[0] - du), max(0.0, uv[1] - dv), min(1.0, uv[2] + du), min(1.0, uv[3] + dv))
    while level < coarse_level:
        f = 2**level
        # level-0 pixels, aligned to the level's texels; rows from the top (v up on the plane)
        x0 = int(math.floor(region[0] * w0 / f)) * f
        x1 = min(w0, int(math.ceil(region[2] * w0 / f)) * f)
        y0 = int(math.floor((1.0 - region[3]) * h0 / f)) * f
        y1 = min(h0, int(math.ceil((1.0 - region[1]) * h0 / f)) * f)
        texels = -(-(x1 - x0) // f) * -(-(y1 - y0) // f)
        if texture_bytes(texels, textures) <= budget:
            uv_read = (x0 / w0, 1.0 - y1 / h0, x1 / w0, 1.0 - y0 / h0)
            return Detail(level, (x0, y0, x1 - x0, y1 - y0), uv_read)
        level += 1
    return None


class Pager:
    """Reads one :class:`Detail` at a time on a thread; :meth:`poll` hands over the last one read."""

    def __init__(self, path: Path, full: tuple[int, int], coarse_level: int, textures: int, budget: int):
        self.path, self.full, self.coarse_level = path, full, coarse_level
        self.textures, self.budget = textures, budget
        self._lock = threading.Lock()
        self._loading: Detail | None = None
        self._done: tuple[Detail, Model] | None = None
        self.error: str | None = None

    def request(self, detail: Detail) -> None:
        """Read ``detail`` unless it is being read (a newer request waits for the read in flight)."""
        with self._lock:
            if self._loading is not None:
                return
            self._loading = detail
        threading.Thread(target=self._read, args=(detail,), daemon=True).start()

    def _read(self, detail: Detail) -> None:
        try:
            model = read_model(self.path, Region(detail.crop, detail.level))
            with self._lock:
                self._done = (detail, model)
        except Exception as exc:  # a damaged tile: the coarse level stays, the status says why
            self.error = f"{self.path.name}: cannot read its level {detail.level} ({exc})"
        finally:
            with self._lock:
                self._loading = None

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._loading is not None

    def poll(self) -> tuple[Detail, Model] | None:
        with self._lock:
            done, self._done = self._done, None
        return done
