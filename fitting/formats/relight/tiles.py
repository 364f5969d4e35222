"""The tiled layouts of relight / OpenLIME folders: each plane image (``plane_j``, three coefficient
planes in its R, G, B) as a pyramid of tiles instead of one ``plane_j.jpg``.

As OpenLIME reads them (``src/LayoutTiles.js``) and relight writes them::

    deepzoom   plane_j.dzi        <Image TileSize="256" Overlap="0" Format="jpg"><Size Width= Height=/>
               plane_j_files/L/X_Y.jpg   level L, column X, row Y; the highest level is full size,
                                          each one below half of it (rounded down); OpenLIME's
                                          "deepzoom" starts at the level of one tile, Deep Zoom's
                                          own ("deepzoom1px") at one pixel: both read here
    tarzoom    plane_j.tzi        {"tilesize", "overlap", "width", "height", "nlevels", "format",
                                   "offsets": [...]}  (JSON)
               plane_j.tzb        every tile's JPEG, one after another: tile i is bytes
                                   offsets[i] .. offsets[i + 1]; tiles numbered level by level from
                                   the one-tile level 0, row by row within a level
    itarzoom   planes.tzi / .tzb  the same, every plane image interleaved: tile i of image j is
                                   entry i * stride + j ("stride": the number of images)

A tile of size ``tilesize`` carries ``overlap`` more pixels on each side that has a neighbour.
Only the full-size level is read (cbm builds its own MIP levels); every tile's size is checked
against the layout before it is placed, and every size against info.json's.  ``write_deepzoom``
writes OpenLIME's deepzoom (the one-tile level first, no overlap), which OpenLIME opens as it
opens relight's.
"""

from __future__ import annotations

import io
import json
import math
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import ModelFileError

TILE_SIZE = 256
LAYOUTS = ("image", "deepzoom", "tarzoom", "itarzoom")
#: the largest descriptor read (a .dzi is a few hundred bytes; a .tzi lists every tile's offset)
MAX_DESCRIPTOR_BYTES = 64 << 20
#: a tile's side, at most, as OpenLIME and Deep Zoom use them (256 and 254 typical)
MAX_TILE = 4096


def layout_of(folder: Path) -> str:
    """The layout of a relight folder: ``image`` (plane_0.jpg), ``deepzoom``, ``tarzoom`` or
    ``itarzoom``, by the files its first plane image has; ``image`` when none is there (its reader
    then says plane_0.jpg is missing)."""
    if (folder / "plane_0.jpg").is_file():
        return "image"
    if (folder / "plane_0.dzi").is_file():
        return "deepzoom"
    if (folder / "plane_0.tzi").is_file():
        return "tarzoom"
    if (folder / "planes.tzi").is_file():
        return "itarzoom"
    return "image"


def _fail(path: Path, what: str) -> ModelFileError:
    return ModelFileError(f"{path}: {what}")


def _descriptor(path: Path) -> bytes:
    if not path.is_file():
        raise _fail(path, "missing; the folder's nplanes needs it")
    if path.stat().st_size > MAX_DESCRIPTOR_BYTES:
        raise _fail(path, f"over {MAX_DESCRIPTOR_BYTES >> 20} MB; not a tile index")
    return path.read_bytes()


def _attribute(text: str, name: str, path: Path) -> str:
    m = re.search(rf"""\b{name}\s*=\s*["']([^"']*)["']""", text)
    if m is None:
        raise _fail(path, f"no {name}; not a Deep Zoom descriptor (.dzi)")
    return m.group(1)


def _whole(value, name: str, path: Path, lo: int, hi: int) -> int:
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise _fail(path, f"{name} is {value!r}, not a whole number") from None
    if isinstance(value, (bool, float)) or not lo <= v <= hi:
        raise _fail(path, f"{name} is {value!r}; expected a whole number in {lo}..{hi}")
    return v


class Grid:
    """The full-size level of a tile pyramid: ``width`` x ``height`` in tiles of ``tile`` pixels
    and ``overlap`` more on each side with a neighbour; ``levels`` from the one-tile level."""

    def __init__(self, width: int, height: int, tile: int, overlap: int, path: Path) -> None:
        if not 1 <= tile <= MAX_TILE or not 0 <= overlap < tile:
            raise _fail(path, f"tile size {tile} with overlap {overlap}; expected 1..{MAX_TILE}, overlap below it")
        self.width, self.height, self.tile, self.overlap = width, height, tile, overlap
        self.columns, self.rows = -(-width // tile), -(-height // tile)
        self.levels = math.ceil(math.log2(max(width, height) / tile)) + 1 if max(width, height) > tile else 1

    def counts(self) -> list[int]:
        """Tiles of each level, the one-tile level first (OpenLIME's numbering of a tarzoom)."""
        w, h, out = self.width, self.height, []
        for _ in range(self.levels):
            out.append(-(-w // self.tile) * -(-h // self.tile))
            w, h = w >> 1, h >> 1
        return out[::-1]

    def box(self, x: int, y: int) -> tuple[int, int, int, int]:
        """(x0, y0, w, h) of tile (x, y)'s own pixels in the image."""
        x0, y0 = x * self.tile, y * self.tile
        return x0, y0, min(self.tile, self.width - x0), min(self.tile, self.height - y0)

    def place(self, out: np.ndarray, x: int, y: int, rgb: np.ndarray, where: str) -> None:
        """Tile (x, y)'s decoded pixels into ``out`` (H, W, 3), its overlap cut; its size checked."""
        x0, y0, w, h = self.box(x, y)
        left, top = (self.overlap if x > 0 else 0), (self.overlap if y > 0 else 0)
        right, bottom = (self.overlap if x < self.columns - 1 else 0), (self.overlap if y < self.rows - 1 else 0)
        want = (h + top + bottom, w + left + right)
        if rgb.shape[:2] != want:
            raise ModelFileError(f"{where}: a {rgb.shape[1]}x{rgb.shape[0]} tile; the layout needs {want[1]}x{want[0]}")
        out[y0 : y0 + h, x0 : x0 + w] = rgb[top : top + h, left : left + w]


def _decode_tile(data: bytes, where: str) -> np.ndarray:
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(io.BytesIO(data)) as im:
                if im.format != "JPEG" or im.mode != "RGB":
                    raise ModelFileError(f"{where}: a {im.format} {im.mode} image; relight tiles are RGB JPEGs")
                if max(im.size) > 2 * MAX_TILE:
                    raise ModelFileError(f"{where}: a {im.size[0]}x{im.size[1]} tile; tiles are at most {MAX_TILE}")
                im.load()
                return np.asarray(im)
    except (OSError, Image.DecompressionBombError, ValueError, SyntaxError) as exc:
        raise ModelFileError(f"{where}: the tile does not decode ({exc}); the folder is damaged") from None


def _check_size(grid_w: int, grid_h: int, w: int, h: int, path: Path) -> None:
    if (grid_w, grid_h) != (w, h):
        raise _fail(path, f"{grid_w}x{grid_h}, but info.json says {w}x{h}")


def _deepzoom(folder: Path, j: int, w: int, h: int) -> tuple[Grid, Callable[[int, int], tuple[bytes, str]]]:
    path = folder / f"plane_{j}.dzi"
    text = _descriptor(path).decode("utf-8", "replace")
    fmt = _attribute(text, "Format", path).lower()
    if fmt not in ("jpg", "jpeg"):
        raise _fail(path, f"tiles in format {fmt!r}; cbm reads JPEG tiles")
    grid = Grid(
        _whole(_attribute(text, "Width", path), "Width", path, 1, 1 << 20),
        _whole(_attribute(text, "Height", path), "Height", path, 1, 1 << 20),
        _whole(_attribute(text, "TileSize", path), "TileSize", path, 1, MAX_TILE),
        _whole(_attribute(text, "Overlap", path), "Overlap", path, 0, MAX_TILE),
        path,
    )
    _check_size(grid.width, grid.height, w, h, path)
    files = folder / f"plane_{j}_files"
    levels = [int(p.name) for p in files.iterdir() if p.is_dir() and p.name.isdigit()] if files.is_dir() else []
    if not levels:
        raise _fail(files, "missing or holding no level folders (0, 1, ...)")
    full = files / str(max(levels))  # the highest level is full size (one-tile or one-pixel numbering alike)

    def tile(x: int, y: int) -> tuple[bytes, str]:
        p = full / f"{x}_{y}.{fmt}"
        if not p.is_file():
            raise _fail(p, "missing; the full-size level needs every tile")
        return p.read_bytes(), str(p)

    return grid, tile


def _tarzoom_index(path: Path) -> dict:
    try:
        doc = json.loads(_descriptor(path))
    except (ValueError, RecursionError):
        raise _fail(path, "not valid JSON; a tarzoom index (.tzi) is a JSON object") from None
    if not isinstance(doc, dict):
        raise _fail(path, "not a JSON object; a tarzoom index (.tzi) is one")
    fmt = str(doc.get("format", "jpg")).lower()
    if fmt not in ("jpg", "jpeg"):
        raise _fail(path, f"tiles in format {fmt!r}; cbm reads JPEG tiles")
    offsets = doc.get("offsets")
    if not isinstance(offsets, list) or not all(isinstance(o, int) and not isinstance(o, bool) for o in offsets):
        raise _fail(path, "'offsets' is not a list of whole numbers")
    if any(b < a for a, b in zip(offsets, offsets[1:])) or (offsets and offsets[0] < 0):
        raise _fail(path, "'offsets' do not rise; the index is damaged")
    return doc


def _tarzoom(index: Path, doc: dict, w: int, h: int, stride: int, j: int):
    """The full-size grid and tile reader of image ``j`` of the tarzoom index ``doc`` (read from
    ``index``), whose tiles hold ``stride`` images each (1: one image a .tzb)."""
    grid = Grid(
        _whole(doc.get("width"), "width", index, 1, 1 << 20),
        _whole(doc.get("height"), "height", index, 1, 1 << 20),
        _whole(doc.get("tilesize"), "tilesize", index, 1, MAX_TILE),
        _whole(doc.get("overlap", 0), "overlap", index, 0, MAX_TILE),
        index,
    )
    _check_size(grid.width, grid.height, w, h, index)
    counts = grid.counts()
    levels = doc.get("nlevels", len(counts))
    if levels != len(counts):
        raise _fail(index, f"nlevels is {levels!r}; a {w}x{h} pyramid of {grid.tile}-pixel tiles has {len(counts)}")
    offsets = doc["offsets"]
    if len(offsets) != sum(counts) * stride + 1:
        raise _fail(
            index, f"{len(offsets)} offsets; {sum(counts)} tiles x {stride} images need {sum(counts) * stride + 1}"
        )
    body = index.with_suffix(".tzb")
    if not body.is_file():
        raise _fail(body, "missing; the tiles of its .tzi are in it")
    if body.stat().st_size < offsets[-1]:
        raise _fail(body, f"{body.stat().st_size} bytes; its index needs {offsets[-1]}: the file is truncated")
    first = sum(counts[:-1])  # the full-size level is the last

    def tile(x: int, y: int) -> tuple[bytes, str]:
        k = (first + y * grid.columns + x) * stride + j
        with body.open("rb") as handle:
            handle.seek(offsets[k])
            return handle.read(offsets[k + 1] - offsets[k]), f"{body} tile {k}"

    return grid, tile


#: one plane image of a tiled layout: its full-size grid, and its tile (x, y) as (JPEG bytes, where)
Source = tuple[Grid, Callable[[int, int], tuple[bytes, str]]]


def plane_sources(folder: Path, layout: str, count: int, w: int, h: int) -> list[Source]:
    """The ``count`` plane images of a tiled ``layout``, every descriptor read and checked against
    info.json's ``w`` x ``h`` (before anything is allocated from those sizes); no tile read yet."""
    if layout == "deepzoom":
        return [_deepzoom(folder, j, w, h) for j in range(count)]
    if layout == "tarzoom":
        return [_tarzoom(p, _tarzoom_index(p), w, h, 1, 0) for p in (folder / f"plane_{j}.tzi" for j in range(count))]
    if layout == "itarzoom":  # one index for every image
        index = folder / "planes.tzi"
        doc = _tarzoom_index(index)
        stride = doc.get("stride", count)
        if stride != count:
            raise _fail(index, f"stride {stride!r}; the folder's nplanes needs {count} images a tile")
        return [_tarzoom(index, doc, w, h, count, j) for j in range(count)]
    raise ValueError(f"not a tiled layout: {layout}")


def assemble(source: Source) -> np.ndarray:
    """A plane image, (H, W, 3) uint8, from its full-size level's tiles (each checked, its overlap cut)."""
    grid, tile = source
    image = np.empty((grid.height, grid.width, 3), np.uint8)
    for y in range(grid.rows):
        for x in range(grid.columns):
            data, where = tile(x, y)
            grid.place(image, x, y, _decode_tile(data, where), where)
    return image


def _levels(image: np.ndarray, grid: Grid) -> list[np.ndarray]:
    """The pyramid of ``image``, the one-tile level first: each level half the next (rounded down),
    by area averaging."""
    import cv2

    out = [image]
    w, h = image.shape[1], image.shape[0]
    for _ in range(grid.levels - 1):
        w, h = max(1, w >> 1), max(1, h >> 1)
        out.append(cv2.resize(out[-1], (w, h), interpolation=cv2.INTER_AREA))
    return out[::-1]


def dzi_text(width: int, height: int, fmt: str, tile: int, overlap: int) -> str:
    """A Deep Zoom descriptor (.dzi) of a ``width`` x ``height`` image in tiles of ``tile`` pixels."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<Image xmlns="http://schemas.microsoft.com/deepzoom/2008" Format="{fmt}" Overlap="{overlap}" '
        f'TileSize="{tile}">\n  <Size Width="{width}" Height="{height}"/>\n</Image>\n'
    )


def write_deepzoom(folder: Path, images: list[np.ndarray], encode: Callable[[np.ndarray], bytes]) -> None:
    """Write the plane images ``images`` ((H, W, 3) uint8 each) into ``folder`` as OpenLIME's
    deepzoom: ``plane_j.dzi`` and ``plane_j_files/L/X_Y.jpg``, tiles of :data:`TILE_SIZE`, no
    overlap, level 0 the one-tile level; ``encode`` makes a tile's JPEG bytes."""
    for j, image in enumerate(images):
        h, w = image.shape[:2]
        grid = Grid(w, h, TILE_SIZE, 0, folder)
        (folder / f"plane_{j}.dzi").write_text(dzi_text(w, h, "jpg", TILE_SIZE, 0))
        for level, img in enumerate(_levels(image, grid)):
            lh, lw = img.shape[:2]
            d = folder / f"plane_{j}_files" / str(level)
            d.mkdir(parents=True)
            for y in range(-(-lh // TILE_SIZE)):
                for x in range(-(-lw // TILE_SIZE)):
                    tile = img[y * TILE_SIZE : (y + 1) * TILE_SIZE, x * TILE_SIZE : (x + 1) * TILE_SIZE]
                    (d / f"{x}_{y}.jpg").write_bytes(encode(np.ascontiguousarray(tile)))
