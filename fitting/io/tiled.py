"""Tiled, MIP-mapped OpenEXR files of many channels, written in row bands and read by level and region.

The model file's layout (OpenImageIO writes and reads it: the OpenEXR Python bindings write whole
images only and cannot read MIP levels):

- one tiled part of :data:`TILE` x :data:`TILE` tiles, ZIP-compressed, every channel of the model;
  each channel half or float32 (:func:`write_tiled` takes the type per channel);
- MIP levels down to 1x1 (OpenEXR's MIPMAP_LEVELS, sizes rounded down), each level the 2x2 mean of
  the one above (coefficients of a linear basis average as their renders do), so a viewer can draw
  a coarse level of a big model first and a renderer read only the tiles of a crop;
- string attributes (the cbm metadata) in the header.

:class:`TiledWriter` takes rows top to bottom in bands of any height and never holds more than a
band of level 0 (level 1 goes to a :class:`~cbm.fitting.numerics.scratch.Scratch` array, the smaller
levels stay in memory: 1/16 of the image and less).  The file is written under a temporary name
and renamed when complete (:func:`~cbm.fitting.io.atomic.atomic_output`).
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from cbm.fitting.errors import CbmError
from cbm.fitting.io.atomic import atomic_output
from cbm.fitting.numerics.scratch import Scratch, release

TILE = 128
_TYPES = {np.dtype(np.float16): "half", np.dtype(np.float32): "float"}


def _oiio():
    import OpenImageIO

    return OpenImageIO


def _reason(text: str) -> str:
    """OpenImageIO's error text as one short clause: its last line, without the file's name."""
    lines = [l.strip() for l in text.strip().splitlines() if l.strip()]
    if not lines:
        return "unknown format"
    last = lines[-1]
    if last.startswith("EXR Error (") and "): " in last:
        last = last.split("): ", 1)[1]
    return last


def level_sizes(width: int, height: int) -> list[tuple[int, int]]:
    """(width, height) of every MIP level, OpenEXR's rule: halved and rounded down until 1x1."""
    sizes = [(width, height)]
    while sizes[-1] != (1, 1):
        w, h = sizes[-1]
        sizes.append((max(1, w // 2), max(1, h // 2)))
    return sizes


def reduce(rows: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The next level's rows from an even number of rows (R, W, C): the 2x2 mean, ``size`` = (w, h)
    of the next level cropping the odd last column (and, at 1-pixel levels, repeating)."""
    w2 = size[0]
    r, w = rows.shape[:2]
    if r == 1 or w == 1:  # a level one pixel high or wide: only the other axis halves
        a = rows.astype(np.float32)
        if r > 1:
            a = 0.5 * (a[0 : r // 2 * 2 : 2] + a[1 : r // 2 * 2 : 2])
        if w > 1:
            a = 0.5 * (a[:, 0 : w2 * 2 : 2] + a[:, 1 : w2 * 2 : 2])
        return a
    a = rows[: r // 2 * 2, : w2 * 2].astype(np.float32)
    return 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])


class TiledWriter:
    """Write a tiled MIP-mapped EXR of ``names`` channels (``dtypes``: np.float16 or np.float32 each)
    and string ``attributes``, band by band: :meth:`write` rows in order, then :meth:`close`."""

    def __init__(
        self,
        path: str | Path,
        width: int,
        height: int,
        names: list[str],
        dtypes: list,
        attributes: dict[str, str] | None = None,
        scratch: Scratch | None = None,
    ):
        oiio = _oiio()
        self.path = Path(path)
        self.names, self.width, self.height = list(names), width, height
        self.formats = [_TYPES[np.dtype(d)] for d in dtypes]
        self.attributes = attributes or {}
        self.sizes = level_sizes(width, height)
        self._stack = contextlib.ExitStack()
        self._tmp = self._stack.enter_context(atomic_output(self.path))
        self._out = oiio.ImageOutput.create(str(self._tmp))
        if self._out is None:
            raise CbmError(f"{self.path}: cannot write OpenEXR ({_reason(oiio.geterror())})")
        self._open(0, "Create")
        self._next = 0  # the next row of level 0 to write
        self._pending: np.ndarray | None = None  # rows waiting for a whole band of tiles
        self._scratch = scratch or Scratch()
        w1, h1 = self.sizes[1] if len(self.sizes) > 1 else (0, 0)
        kind = np.float16 if "float" not in self.formats else np.float32
        self._level1 = self._scratch.empty((h1, w1, len(names)), kind)
        self._filled1 = 0

    def _spec(self, level: int):
        oiio = _oiio()
        w, h = self.sizes[level]
        spec = oiio.ImageSpec(w, h, len(self.names), "half" if "float" not in self.formats else "float")
        spec.channelnames = tuple(self.names)
        spec.channelformats = tuple(oiio.TypeDesc(f) for f in self.formats)
        spec.tile_width = spec.tile_height = TILE
        spec.attribute("compression", "zip")
        spec.attribute("textureformat", "Plain Texture")  # OpenImageIO's word for MIPMAP_LEVELS
        if level == 0:
            for k, v in self.attributes.items():
                spec.attribute(k, v)
        return spec

    def _open(self, level: int, mode: str) -> None:
        if not self._out.open(str(self._tmp), self._spec(level), mode):
            raise CbmError(f"{self.path}: cannot write OpenEXR ({_reason(self._out.geterror())})")

    def _put(self, level: int, y0: int, rows: np.ndarray) -> None:
        w = self.sizes[level][0]
        if not self._out.write_tiles(0, w, y0, y0 + rows.shape[0], 0, 1, np.ascontiguousarray(rows, np.float32)):
            raise CbmError(f"{self.path}: writing failed ({_reason(self._out.geterror())})")

    def write(self, rows: np.ndarray) -> None:
        """Append rows (R, W, C) of level 0, in channel order."""
        if rows.shape[1:] != (self.width, len(self.names)):
            raise ValueError(f"rows of shape {rows.shape}, expected (R, {self.width}, {len(self.names)})")
        if self._pending is not None:
            rows = np.concatenate([self._pending, rows])
            self._pending = None
        end = self._next + rows.shape[0]
        whole = rows.shape[0] if end == self.height else (rows.shape[0] // TILE) * TILE
        if whole < rows.shape[0]:
            self._pending = rows[whole:].copy()
        if whole:
            self._put(0, self._next, rows[:whole])
            if len(self.sizes) > 1:  # whole bands are even (TILE is), but for the image's last rows
                half = reduce(rows[:whole], self.sizes[1])
                n = min(half.shape[0], self._level1.shape[0] - self._filled1)
                self._level1[self._filled1 : self._filled1 + n] = half[:n]
                self._filled1 += n
            self._next += whole

    def close(self) -> None:
        """Write the smaller levels and put the file in place."""
        if self._next != self.height:
            raise ValueError(f"{self._next} of {self.height} rows written")
        try:
            above = self._level1
            for level in range(1, len(self.sizes)):
                w, h = self.sizes[level]
                self._open(level, "AppendMIPLevel")
                below = None
                if level + 1 < len(self.sizes):
                    w2, h2 = self.sizes[level + 1]
                    below = np.empty((h2, w2, len(self.names)), np.float32)
                step = max(TILE, (TILE * 64) // max(1, w // TILE) // TILE * TILE)  # bands of a few MB
                filled = 0
                for y0 in range(0, h, step):
                    band = np.asarray(above[y0 : y0 + step], np.float32)
                    self._put(level, y0, band)
                    if below is not None:
                        part = reduce(band, self.sizes[level + 1])
                        n = min(part.shape[0], below.shape[0] - filled)
                        below[filled : filled + n] = part[:n]
                        filled += n
                    release(above, y0, min(h, y0 + step))
                above = below
            if not self._out.close():
                raise CbmError(f"{self.path}: writing failed ({_reason(self._out.geterror())})")
        except BaseException:
            self.abort()
            raise
        self._stack.close()

    def abort(self) -> None:
        """Leave nothing behind (the temporary file goes)."""
        with contextlib.suppress(Exception):
            self._out.close()
        with contextlib.suppress(BaseException):  # the temporary file goes
            self._stack.__exit__(CbmError, CbmError("aborted"), None)


def write_tiled(path: str | Path, channels: dict[str, np.ndarray], attributes: dict[str, str], dtypes: dict) -> None:
    """Write (H, W) ``channels`` (each stored as ``dtypes[name]``) as a tiled MIP-mapped EXR, band by
    band (channels may be memory-mapped: each band's pages are released once written)."""
    names = list(channels)
    h, w = next(iter(channels.values())).shape
    writer = TiledWriter(path, w, h, names, [dtypes[n] for n in names], attributes)
    try:
        for r0 in range(0, h, TILE * 4):
            r1 = min(h, r0 + TILE * 4)
            writer.write(np.stack([channels[n][r0:r1] for n in names], axis=-1))
            for n in names:
                release(channels[n], r0, r1)
    except BaseException:
        writer.abort()
        raise
    writer.close()


class TiledReader:
    """An EXR's channels by level and region (any EXR OpenImageIO reads: tiled or scanline)."""

    def __init__(self, path: str | Path):
        oiio = _oiio()
        self.path = Path(path)
        if not self.path.is_file():
            raise CbmError(f"{self.path}: file not found")
        try:
            self._in = oiio.ImageInput.open(str(self.path))
            if self._in is None:
                raise CbmError(f"{self.path}: not a readable OpenEXR file ({_reason(oiio.geterror())})")
            spec = self._in.spec()
            self.names = list(spec.channelnames)
        except UnicodeDecodeError:  # a channel name or the file's error text, not UTF-8
            raise CbmError(f"{self.path}: its header holds names that are not UTF-8; the file is damaged") from None
        self.width, self.height = spec.width, spec.height
        self.levels = 1
        while self._in.seek_subimage(0, self.levels):
            self.levels += 1
        self._in.seek_subimage(0, 0)

    def attribute(self, name: str):
        """The header's attribute ``name`` (a string attribute as str), None where it has none."""
        try:
            return self._in.spec().getattribute(name)
        except UnicodeDecodeError:
            raise CbmError(f"{self.path}: its '{name}' attribute is not UTF-8 text; the file is damaged") from None

    def size(self, level: int = 0) -> tuple[int, int]:
        """(width, height) of ``level``."""
        if not self._in.seek_subimage(0, level):
            raise CbmError(f"{self.path}: has no MIP level {level}")
        s = self._in.spec()
        return s.width, s.height

    def read(self, level: int = 0, rows: tuple[int, int] | None = None, cols: tuple[int, int] | None = None):
        """(h, w, C) float32 of a region of ``level`` (default: all of it)."""
        w, h = self.size(level)
        y0, y1 = rows or (0, h)
        x0, x1 = cols or (0, w)
        spec = self._in.spec()
        c = len(self.names)
        if spec.tile_width:  # whole tiles are read (tile-aligned bounds, or the image's edge), then cropped
            tw, th = spec.tile_width, spec.tile_height
            ty0, tx0 = y0 // th * th, x0 // tw * tw
            ty1, tx1 = min(h, -(-y1 // th) * th), min(w, -(-x1 // tw) * tw)
            data = self._in.read_tiles(0, level, tx0, tx1, ty0, ty1, 0, 1, 0, c, "float")
            if data is not None:
                data = data.reshape(ty1 - ty0, tx1 - tx0, c)[y0 - ty0 : y1 - ty0, x0 - tx0 : x1 - tx0]
        else:
            data = self._in.read_scanlines(0, level, y0, y1, 0, 0, c, "float")
            if data is not None:
                data = data.reshape(y1 - y0, w, c)[:, x0:x1]
        if data is None:
            raise CbmError(f"{self.path}: cannot read its pixels ({_reason(self._in.geterror())}); the file is damaged")
        return data

    def channels(self, level: int = 0, band: int = 512) -> dict[str, np.ndarray]:
        """Every channel of ``level`` as (H, W) float32, read in bands (the file is never held twice)."""
        w, h = self.size(level)
        out = {n: np.empty((h, w), np.float32) for n in self.names}
        for r0 in range(0, h, band):
            data = self.read(level, (r0, min(h, r0 + band)))
            for i, n in enumerate(self.names):
                out[n][r0 : r0 + data.shape[0]] = data[..., i]
        return out

    def close(self) -> None:
        self._in.close()

    def __enter__(self) -> TiledReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
