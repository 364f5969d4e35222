"""Tiled, MIP-mapped OpenEXR files of many channels, written in row bands and read by level and region.

The model file's layout (OpenImageIO writes and reads it: the OpenEXR Python bindings write whole
images only and cannot read MIP levels):

- one tiled part of :data:`TILE` x :data:`TILE` tiles, ZIP-compressed, every channel of the model;
  each channel half or float32 (:func:`write_tiled` takes the type per channel), optionally rounded
  to fewer significant bits first (:func:`round_significant`: ZIP then stores less);
- MIP levels down to 1x1 (OpenEXR's MIPMAP_LEVELS, sizes rounded down), each level the 2x2 mean of
  the one above (coefficients of a linear basis average as their renders do), so a viewer can draw
  a coarse level of a big model first and a renderer read only the tiles of a crop;
- string attributes (the cbm metadata) in the header.

:class:`TiledWriter` takes rows top to bottom in bands of any height and never holds more than a
band of level 0 (level 1 goes to a :class:`~cbm.fitting.numerics.scratch.Scratch` array, the smaller
levels stay in memory: 1/16 of the image and less).  The file is written under a temporary name
and renamed when complete (:func:`~cbm.fitting.core.atomic.atomic_output`).
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_output
from cbm.fitting.core.errors import CbmError
from cbm.fitting.numerics.parallel import ordered_map
from cbm.fitting.numerics.scratch import Scratch, release

TILE = 128
#: rows written (and prepared on a thread) at once: whole tiles
BAND = 4 * TILE
_TYPES = {np.dtype(np.float16): "half", np.dtype(np.float32): "float"}


def _oiio():
    import OpenImageIO

    return OpenImageIO


def _error_text(source) -> str:
    """``source.geterror()`` (OpenImageIO's module, ImageInput or ImageOutput); a message that is not
    UTF-8 (a damaged file's bytes quoted in it) cannot come back as text, and says so."""
    try:
        return source.geterror()
    except UnicodeDecodeError:
        return "its error message is not readable text"


def _reason(source) -> str:
    """OpenImageIO's error of ``source`` (:func:`_error_text`) as one short clause: its last line,
    without the file's name."""
    text = _error_text(source)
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


def halve(planes: list[np.ndarray], size: tuple[int, int]) -> list[np.ndarray]:
    """The next level's rows of (R, W) planes, R even (or the image's last rows): the 2x2 mean,
    ``size`` = (w, h) of the next level (an odd last column or row is left out, as OpenEXR's
    rounding down does; a level one pixel high or wide halves along the other axis only)."""
    import cv2

    w2 = size[0]
    r, w = planes[0].shape
    r2 = max(1, r // 2) if r > 1 else 1
    out = []
    for p in planes:
        a = np.asarray(p[: max(1, r // 2 * 2), : max(1, w2 * 2)], np.float32)
        if a.shape[0] >= 2 and a.shape[1] >= 2:  # OpenCV's area mean is the 2x2 mean at exactly half
            out.append(cv2.resize(a, (w2, r2), interpolation=cv2.INTER_AREA))
        else:
            if a.shape[0] >= 2:
                a = 0.5 * (a[0::2] + a[1::2])
            if a.shape[1] >= 2:
                a = 0.5 * (a[:, 0::2] + a[:, 1::2])
            out.append(np.ascontiguousarray(a))
    return out


def round_significant(a: np.ndarray, bits: int) -> np.ndarray:
    """float32 ``a`` rounded to the nearest value of ``bits`` significant bits (1 to 23: a relative
    error of at most 2^-bits; float32 has 24, a half float 11), ties away from zero: the low bits
    of the mantissa zeroed, which compress to nothing.  A copy."""
    a = np.ascontiguousarray(a, np.float32)
    drop = 24 - bits
    u = a.view(np.uint32) + np.uint32(1 << (drop - 1))  # a carry into the exponent rounds up a binade
    u &= np.uint32((0xFFFFFFFF << drop) & 0xFFFFFFFF)
    return u.view(np.float32)


def interleave(planes: list[np.ndarray], dtype, bits: int | None = None) -> np.ndarray:
    """(R, W) planes -> (R, W, C) pixels of ``dtype``, each value first rounded to ``bits``
    significant bits if given (:func:`round_significant`) (OpenCV's merge: faster than numpy's stack,
    docs/results.md, 'Choices in the code')."""
    import cv2

    planes = [np.ascontiguousarray(p if bits is None else round_significant(p, bits), dtype) for p in planes]
    return planes[0][..., None] if len(planes) == 1 else cv2.merge(planes)


def _append(level: np.ndarray, filled: int, rows: np.ndarray) -> int:
    """Store ``rows`` of a MIP level after its first ``filled`` rows (the image's last odd row of the
    level above makes none: the rows past the level's height are left out); the rows now filled."""
    n = min(rows.shape[0], level.shape[0] - filled)
    level[filled : filled + n] = rows[:n]
    release(level, filled, filled + n)
    return filled + n


class TiledWriter:
    """Write a tiled MIP-mapped EXR of ``names`` channels (``dtypes``: np.float16 or np.float32 each;
    every value of every level rounded to ``bits`` significant bits if given, :func:`round_significant`) and
    string ``attributes``, band by band: :meth:`write` rows in order, then :meth:`close`; over a file
    at ``path`` only with ``replace`` (:func:`~cbm.fitting.core.atomic.atomic_output`).  ``room``:
    bytes of spaces after each attribute's text, so that :meth:`close` can put in its final text
    (what is known only once every band is written) where the header already is."""

    def __init__(
        self,
        path: str | Path,
        width: int,
        height: int,
        names: list[str],
        dtypes: list,
        attributes: dict[str, str] | None = None,
        scratch: Scratch | None = None,
        bits: int | None = None,
        replace: bool = True,
        room: int = 0,
    ):
        oiio = _oiio()
        self.bits = bits
        self.path = Path(path)
        self.names, self.width, self.height = list(names), width, height
        self.formats = [_TYPES[np.dtype(d)] for d in dtypes]
        #: the pixels handed to OpenImageIO: half when every channel is (it converts the rest)
        self.dtype = np.float16 if "float" not in self.formats else np.float32
        self.attributes = {k: v + " " * room for k, v in (attributes or {}).items()}
        self.sizes = level_sizes(width, height)
        self._stack = contextlib.ExitStack()
        self._tmp = self._stack.enter_context(atomic_output(self.path, replace))
        self._out = oiio.ImageOutput.create(str(self._tmp))
        if self._out is None:
            raise CbmError(f"{self.path}: cannot write OpenEXR ({_reason(oiio)})")
        self._open(0, "Create")
        self._next = 0  # the next row of level 0 to write
        self._pending: list[np.ndarray] | None = None  # planes of rows waiting for a whole band of tiles
        w1, h1 = self.sizes[1] if len(self.sizes) > 1 else (0, 0)
        self._level1 = (scratch or Scratch()).empty((h1, w1, len(names)), self.dtype)
        self._filled1 = 0

    def _spec(self, level: int):
        oiio = _oiio()
        w, h = self.sizes[level]
        spec = oiio.ImageSpec(w, h, len(self.names), "half" if self.dtype == np.float16 else "float")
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
            raise CbmError(f"{self.path}: cannot write OpenEXR ({_reason(self._out)})")

    def _put(self, level: int, y0: int, pixels: np.ndarray) -> None:
        w = self.sizes[level][0]
        if not self._out.write_tiles(0, w, y0, y0 + pixels.shape[0], 0, 1, np.ascontiguousarray(pixels, self.dtype)):
            raise CbmError(f"{self.path}: writing failed ({_reason(self._out)})")

    def prepare(self, planes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """Level 0's pixels (R, W, C) of a band of planes and its rows of level 1 (None for a 1x1
        image): the work of :meth:`write` that needs no file, so bands can be prepared on threads."""
        top = interleave(planes, self.dtype, self.bits)
        half = interleave(halve(planes, self.sizes[1]), self.dtype, self.bits) if len(self.sizes) > 1 else None
        return top, half

    def commit(self, top: np.ndarray, half: np.ndarray | None) -> None:
        """Write a prepared band (:meth:`prepare`) of whole tiles, or the image's last rows."""
        self._put(0, self._next, top)
        if half is not None:  # whole bands are even (TILE is), but for the image's last rows
            self._filled1 = _append(self._level1, self._filled1, half)
        self._next += top.shape[0]

    def write(self, planes: list[np.ndarray]) -> None:
        """Append rows of level 0: one (R, W) plane per channel, in channel order, in bands of any
        height (rows short of a whole tile wait for the next band)."""
        if len(planes) != len(self.names) or any(p.shape[1:] != (self.width,) for p in planes):
            raise ValueError(f"{len(planes)} planes, expected {len(self.names)} of width {self.width}")
        if self._pending is not None:
            planes = [np.concatenate([a, b]) for a, b in zip(self._pending, planes)]
            self._pending = None
        count = planes[0].shape[0]
        whole = count if self._next + count == self.height else (count // TILE) * TILE
        if whole < count:
            self._pending = [p[whole:].copy() for p in planes]
        if whole:
            self.commit(*self.prepare([p[:whole] for p in planes]))

    def close(self, attributes: dict[str, str] | None = None) -> None:
        """Write the smaller levels and put the file in place, its string ``attributes`` replaced
        by these texts (each within its written text and ``room``: :func:`amend_attribute`)."""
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
                    below = np.empty((h2, w2, len(self.names)), self.dtype)
                filled = 0
                for y0 in range(0, h, BAND):
                    band = np.asarray(above[y0 : y0 + BAND])
                    self._put(level, y0, band)
                    if below is not None:
                        planes = [band[..., i] for i in range(band.shape[2])]
                        filled = _append(
                            below, filled, interleave(halve(planes, self.sizes[level + 1]), self.dtype, self.bits)
                        )
                    release(above, y0, min(h, y0 + BAND))
                above = below
            if not self._out.close():
                raise CbmError(f"{self.path}: writing failed ({_reason(self._out)})")
            # OpenEXR completes the file (its tile offsets) only when the output object goes: before
            # the rename, or the file under its name is cut short while the writer lives
            self._out = None
            for name, text in (attributes or {}).items():
                amend_attribute(self._tmp, name, text)
        except BaseException:
            self.abort()
            raise
        self._stack.close()

    def abort(self) -> None:
        """Leave nothing behind (the temporary file goes)."""
        with contextlib.suppress(Exception):
            self._out.close()
        self._out = None
        with contextlib.suppress(BaseException):  # the temporary file goes
            self._stack.__exit__(CbmError, CbmError("aborted"), None)


def amend_attribute(path: str | Path, name: str, text: str) -> None:
    """Put ``text`` in place of string attribute ``name`` in the header of the OpenEXR file at
    ``path`` (one part, as :class:`TiledWriter` writes), padded with spaces to the length written:
    nothing else in the file moves.  A ValueError where the header has no such attribute or the
    text is longer than the one written."""
    import struct

    data = text.encode()
    with open(path, "r+b") as f:
        magic, _ = struct.unpack("<ii", f.read(8))
        if magic != 20000630:
            raise ValueError(f"{path}: not an OpenEXR file")

        def word() -> bytes:
            out = bytearray()
            while (c := f.read(1)) not in (b"\0", b""):
                out += c
            return bytes(out)

        while key := word():
            kind = word()
            (size,) = struct.unpack("<i", f.read(4))
            if key.decode() == name and kind == b"string":
                if len(data) > size:
                    raise ValueError(f"{path}: attribute {name} has {size} bytes, {len(data)} to write")
                f.write(data + b" " * (size - len(data)))
                return
            f.seek(size, 1)
    raise ValueError(f"{path}: no string attribute {name}")


def write_tiled(
    path: str | Path,
    channels: dict[str, np.ndarray],
    attributes: dict[str, str],
    dtypes: dict,
    scratch: Scratch | None = None,
    bits: int | None = None,
    replace: bool = True,
) -> None:
    """Write (H, W) ``channels`` (each stored as ``dtypes[name]``, rounded to ``bits`` significant
    bits if given) as a tiled MIP-mapped EXR, band by band (channels may be memory-mapped: each band's pages
    are released once written); ``scratch`` makes the copy of MIP level 1, ``replace`` lets it go
    over a file at ``path`` (:class:`TiledWriter`)."""
    names = list(channels)
    h, w = next(iter(channels.values())).shape
    writer = TiledWriter(path, w, h, names, [dtypes[n] for n in names], attributes, scratch, bits, replace)

    def prepare(band: tuple[int, int]):
        r0, r1 = band
        pixels = writer.prepare([channels[n][r0:r1] for n in names])
        for n in names:
            release(channels[n], r0, r1)
        return pixels

    try:  # bands of whole tiles prepared on the thread pool while the file compresses the last one
        for pixels in ordered_map(prepare, [(r0, min(h, r0 + BAND)) for r0 in range(0, h, BAND)]):
            writer.commit(*pixels)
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
                raise CbmError(f"{self.path}: not a readable OpenEXR file ({_reason(oiio)})")
            spec = self._in.spec()
            self.names = list(spec.channelnames)
        except UnicodeDecodeError:  # a channel name or the file's error text, not UTF-8
            raise CbmError(f"{self.path}: its header holds names that are not UTF-8; the file is damaged") from None
        self.width, self.height = spec.width, spec.height
        self.tile = spec.tile_width  # 0: a scanline file
        formats = list(spec.channelformats) or [spec.format] * len(self.names)
        self.formats = [str(f) for f in formats]  # "half" or "float" per channel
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
            raise CbmError(f"{self.path}: cannot read its pixels ({_reason(self._in)}); the file is damaged")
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
