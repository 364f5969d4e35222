"""A model's coefficients as plane images in Deep Zoom pyramids: what a web folder's page reads.

Each model's channels (in its kind's texture order, those the file provides) are quantised with a
scale and offset per channel, value = offset + scale * word / top, the channel's range spanning its
levels (relight clips at the 0.25% and 99.75% quantiles; that measured worse here, up to 18 levels
at a pixel on the sample against 4): 8 bits (top 255) where that is enough, 16 (top 65535, a high
and a low byte) where the renders need them (:func:`choose_bits`).  The bytes go three to an RGB
image, as relight's ``plane_j`` images: the 8-bit channels first, then the 16-bit ones' byte pairs.
Each image is a Deep Zoom image, ``<image>.dzi`` and ``<image>_files/<level>/<column>_<row>.<jpg|png>``,
tiles of :data:`TILE_SIZE` pixels with :data:`OVERLAP` more on each side that has a neighbour
(bilinear filtering across tile seams reads its neighbours' texels), every level from one pixel to
full size as OpenSeadragon and OpenLIME's ``deepzoom1px`` read them, each level the one above it
halved (rounded up) by area averaging.

What the storage may cost is measured on the model's own renders: at 17 lights over the hemisphere
(overhead, four azimuths at 45 and at 20 degrees, eight spread over the disk), on a subsample of
the pixels, against the model's float renders, in 8-bit display levels: RMS :data:`RMSE_BUDGET`,
largest :data:`MAX_BUDGET`.  :func:`choose_bits` widens to 16 bits the channels whose 8 bits cost
most, until the lossless planes are within half of it; :func:`choose_formats` makes JPEG (4:4:4;
YCbCr for a colour triple, else each channel coded apart) each 8-bit image whose JPEG the renders
allow, at the lowest quality of :data:`JPEG_QUALITIES` they allow it beside the others, and PNG
the rest (a 16-bit channel's images are PNG).

:func:`dequantise` is the numpy twin of the shaders' ``QUANTISED_TEXELS`` fetch
(``<model>_textures.glsl``): value = offset + scale * unit, unit = word / top, which the page's
textures hold (RGBA8 for 8-bit channels, RGBA32F where a texture has a 16-bit one).
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import jpeg_bytes
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.relight.tiles import dzi_text
from cbm.fitting.models import registry
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import exposure_to_uint8, render

TILE_SIZE = 256
OVERLAP = 1
#: a colour in a channel's name: cbm.direct.R, hsh.G.c3, ptm.B
_COLOUR = re.compile(r"(^|\.)([RGB])(\.|$)")
#: the JPEG qualities tried, ascending (:func:`choose_formats`)
JPEG_QUALITIES = (80, 85, 90, 95, 98)
#: what the stored planes may add to the model's renders, in 8-bit display levels: their RMS
#: difference (against a held-out photo's error of 5 levels or more, 1 more costs at most 0.2 dB)
#: and the largest (a margin below 8: the check renders a subsample of the pixels at 17 lights)
RMSE_BUDGET = 1.25
MAX_BUDGET = 5.5
#: the pixels the choices render: about this many a side, in whole JPEG blocks (:class:`_Check`)
CHECK_SIDE = 150
#: JPEG's block side: a block's decoded pixels depend on that block alone (4:4:4, no smoothing)
JPEG_BLOCK = 8


@dataclass(frozen=True)
class Planes:
    """One model's stored channels: ``words`` (H, W, n) uint16 (0..255 for an 8-bit channel,
    0..65535 for one of ``wide``), value = offset + scale * word / top."""

    model: str
    channels: tuple[str, ...]
    words: np.ndarray
    scale: np.ndarray
    offset: np.ndarray
    wide: frozenset[str] = field(default_factory=frozenset)

    def top(self, i: int) -> int:
        return 65535 if self.channels[i] in self.wide else 255

    @cached_property
    def _grouping(self) -> tuple[list[tuple[int, str]], int]:
        """(the layout, how many colour-triple images lead it)."""
        narrow = [i for i, c in enumerate(self.channels) if c not in self.wide]
        by_term: dict[str, dict[str, int]] = {}
        for i in narrow:
            m = _COLOUR.search(self.channels[i])
            if m is not None:
                term = self.channels[i][: m.start(2)] + "*" + self.channels[i][m.end(2) :]
                by_term.setdefault(term, {})[m.group(2)] = i
        triples = [[t[c] for c in "RGB"] for t in by_term.values() if len(t) == 3]
        grouped = {i for t in triples for i in t}
        out = [(i, "byte") for t in triples for i in t]
        out += [(i, "byte") for i in narrow if i not in grouped]
        wide = [(i, part) for i, c in enumerate(self.channels) if c in self.wide for part in ("hi", "lo")]
        if wide and len(out) % 3:
            out += [(-1, "pad")] * (3 - len(out) % 3)
        return out + wide, len(triples)

    @property
    def layout(self) -> list[tuple[int, str]]:
        """The image channels in order: (channel index, "byte" | "hi" | "lo" | "pad").  The 8-bit
        channels first: each colour triple (a term's R, G and B) an image of its own, as relight
        groups its planes, then the rest three to an image; then each 16-bit one's two bytes, from
        a new image on."""
        return self._grouping[0]

    def colour(self, j: int) -> bool:
        """Is image j a colour triple (which JPEG codes best in YCbCr, the three being alike)?"""
        return j < self._grouping[1]

    @property
    def count(self) -> int:
        return -(-len(self.layout) // 3)

    def lossless(self, j: int) -> bool:
        """Does image j hold 16-bit bytes (which only PNG keeps)?"""
        return any(part in ("hi", "lo") for _, part in self.layout[3 * j : 3 * j + 3])

    def image(self, j: int) -> np.ndarray:
        """Plane image j, (H, W, 3) uint8 (zeros where it has no channel)."""
        out = np.zeros((*self.words.shape[:2], 3), np.uint8)
        for s, (i, part) in enumerate(self.layout[3 * j : 3 * j + 3]):
            if part == "byte":
                out[..., s] = self.words[..., i]
            elif part == "hi":
                out[..., s] = self.words[..., i] >> 8
            elif part == "lo":
                out[..., s] = self.words[..., i] & 255
        return out

    def from_images(self, images: list[np.ndarray]) -> np.ndarray:
        """The words of (H, W, 3) uint8 images laid out as :meth:`image` makes them."""
        words = np.zeros(self.words.shape, np.uint16)
        for p, (i, part) in enumerate(self.layout):
            b = images[p // 3][..., p % 3].astype(np.uint16)
            if part == "byte" or part == "lo":
                words[..., i] |= b
            elif part == "hi":
                words[..., i] |= b << 8
        return words

    def name(self, j: int) -> str:
        return f"{self.model}_{j}"

    def slots(self) -> dict[str, list]:
        """Texture -> its four slots: [image, channel] of an 8-bit channel, [image, channel, image,
        channel] of a 16-bit one's high and low bytes, or None (the shader reads 0)."""
        where: dict[int, list[int]] = {}
        for p, (i, _) in enumerate(self.layout):
            if i >= 0:
                where.setdefault(i, []).extend([p // 3, p % 3])
        index = {c: i for i, c in enumerate(self.channels)}
        return {
            t: [where[index[c]] if c in index else None for c in slots]
            for t, slots in registry.kind(self.model).textures
            if any(c in index for c in slots)
        }

    def texture_scales(self) -> dict[str, dict]:
        """Texture -> {"scale", "offset"} as vec4s (0 where a slot is empty)."""
        index = {c: i for i, c in enumerate(self.channels)}
        out = {}
        for t, slots in registry.kind(self.model).textures:
            if any(c in index for c in slots):
                out[t] = {
                    k: [float(v[index[c]]) if c in index else 0.0 for c in slots]
                    for k, v in (("scale", self.scale), ("offset", self.offset))
                }
        return out

    def units(self, words: np.ndarray | None = None) -> np.ndarray:
        """word / top per channel, float32: what the page's textures hold."""
        words = self.words if words is None else words
        tops = np.array([self.top(i) for i in range(len(self.channels))], np.float32)
        return words.astype(np.float32) / tops


def channels_of(model: Model, which: str) -> tuple[str, ...]:
    """``which``'s channels the file provides, in its textures' order (an HSH of fewer terms has fewer)."""
    return tuple(c for _, slots in registry.kind(which).textures for c in slots if c and model.provides(c))


def quantise(model: Model, which: str, wide=frozenset()) -> Planes:
    """``which``'s channels quantised over their ranges: 8 bits, 16 for those in ``wide``."""
    names = channels_of(model, which)
    h, w = model.shape
    words = np.empty((h, w, len(names)), np.uint16)
    scale = np.empty(len(names))
    offset = np.empty(len(names))
    for i, c in enumerate(names):
        a = model.channel(c).astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise CbmError(f"channel {c} holds NaN or infinite values; the model is damaged, refit it")
        lo, hi = float(a.min()), float(a.max())
        top = 65535 if c in wide else 255
        span = hi - lo
        scale[i], offset[i] = span, lo
        words[..., i] = np.round((a - lo) / span * top) if span > 0 else 0
    return Planes(which, names, words, scale, offset, frozenset(wide))


def dequantise(units: np.ndarray, scale, offset) -> np.ndarray:
    """Stored units (word / top, (..., n)) back to coefficients, float32: offset + scale * unit
    (the QUANTISED_TEXELS fetch of the shaders)."""
    return np.asarray(offset, np.float32) + np.asarray(scale, np.float32) * np.asarray(units, np.float32)


def extension(fmt: str) -> str:
    """A coding's file name extension: jpg for JPEG (``jpg<quality>``, ``ycc<quality>``), else png."""
    return "png" if fmt == "png" else "jpg"


def encode(image: np.ndarray, fmt: str) -> bytes:
    """An (h, w, 3) uint8 plane image as JPEG, 4:4:4, ``jpg<quality>`` with no colour transform
    (its channels coded apart) or ``ycc<quality>`` in YCbCr (a colour triple), or as PNG (``png``);
    none carries a gamma or a profile."""
    if fmt != "png":
        return jpeg_bytes(image, int(fmt[3:]), ycc=fmt.startswith("ycc"))
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image), "RGB").save(buf, "PNG", compress_level=6)
    return buf.getvalue()


def decode(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def with_words(model: Model, planes: Planes, words: np.ndarray | None = None) -> Model:
    """``model`` with ``planes.model``'s channels replaced by the stored ``words`` (default its own)."""
    values = dequantise(planes.units(words), planes.scale, planes.offset)
    channels = dict(model.channels)
    for i, c in enumerate(planes.channels):
        channels[c] = values[..., i]
    return Model(channels, model.meta, model.path)


class _Check:
    """The model's renders on a sample of its pixels at the check lights, and what stored planes
    cost them (:meth:`cost`: the larger of RMSE / RMSE_BUDGET and largest / MAX_BUDGET).

    The sample is the whole image where it is at most :data:`CHECK_SIDE` a side, else a mosaic of
    whole :data:`JPEG_BLOCK`-pixel blocks on a regular grid, each at its place in the mosaic's own
    block grid: a JPEG of the mosaic decodes to the pixels a JPEG of the whole image decodes to
    there (4:4:4 blocks are coded apart), so :func:`choose_formats` codes the mosaic, not the image."""

    def __init__(self, model: Model, which: str) -> None:
        from cbm.fitting.formats.ptm.display_ptm import check_directions, sample_directions

        h, w = model.shape
        self.rows, self.columns = (_block_grid(n) for n in (h, w))
        self.small = Model({c: self.sample(v) for c, v in model.channels.items()}, model.meta)
        self.which = which
        self.lights = [make_light(d) for d in (*check_directions(), *sample_directions(8, 0.95))]
        self.exact = self.renders(self.small)

    def sample(self, a: np.ndarray) -> np.ndarray:
        """The sample's pixels of an (H, W, ...) array."""
        return np.ascontiguousarray(a[self.rows][:, self.columns])

    def renders(self, m: Model) -> list[np.ndarray]:
        space = m.color_space
        return [exposure_to_uint8(render(m, self.which, [l]), 1.0, space).astype(np.float32) for l in self.lights]

    def cost(self, m: Model) -> float:
        d = [np.abs(a - b) for a, b in zip(self.renders(m), self.exact)]
        rmse = float(np.sqrt(np.mean([np.mean(x * x) for x in d])))
        return max(rmse / RMSE_BUDGET, max(float(x.max()) for x in d) / MAX_BUDGET)

    def planes(self, p: Planes) -> Planes:
        return Planes(p.model, p.channels, self.sample(p.words), p.scale, p.offset, p.wide)


def _block_grid(n: int) -> np.ndarray:
    """The indices sampled along a side of n pixels: all of them where n <= CHECK_SIDE, else those
    of about CHECK_SIDE / JPEG_BLOCK whole blocks spread evenly over the side."""
    blocks = n // JPEG_BLOCK
    if n <= CHECK_SIDE or blocks == 0:
        return np.arange(n)
    chosen = np.unique(np.linspace(0, blocks - 1, -(-CHECK_SIDE // JPEG_BLOCK)).round().astype(int))
    return (chosen[:, None] * JPEG_BLOCK + np.arange(JPEG_BLOCK)).ravel()


def store(model: Model, which: str) -> tuple[Planes, list[str]]:
    """How ``which`` is stored: its planes (:func:`choose_bits`) and each image's format
    (:func:`choose_formats`), both measured by one check of its renders."""
    check = _Check(model, which)
    p = choose_bits(model, which, check)
    return p, choose_formats(model, p, check)


def choose_bits(model: Model, which: str, check: _Check) -> Planes:
    """``which`` quantised with 16 bits for the channels whose 8 bits cost its renders most, as few
    as keep the lossless planes within half the budget (none where 8 bits everywhere are)."""
    wide: set[str] = set()
    p = quantise(check.small, which)
    if check.cost(with_words(check.small, p)) > 0.5:

        def alone(i: int) -> float:  # the cost of channel i at 8 bits, the others exact
            values = dequantise(p.units()[..., i], p.scale[i], p.offset[i])
            return check.cost(Model({**check.small.channels, p.channels[i]: values}, check.small.meta))

        for i in sorted(range(len(p.channels)), key=alone, reverse=True):
            wide.add(p.channels[i])
            trial = quantise(check.small, which, wide)
            if check.cost(with_words(check.small, trial)) <= 0.5:
                break
    return quantise(model, which, frozenset(wide))


def choose_formats(model: Model, planes: Planes, check: _Check) -> list[str]:
    """Per plane image its format: "jpg<quality>", "ycc<quality>" or "png" (see the module docstring).

    Every 8-bit image's sample (:class:`_Check`: whole JPEG blocks, which decode as they do in the
    whole image) is coded at each of :data:`JPEG_QUALITIES`; its sizes stand for the whole
    image's.  First each takes the best quality, the cheapest first, while the renders stay within
    the budget; then each, the largest first, the lowest quality the others leave room for."""
    p = check.planes(planes)
    images = [p.image(j) for j in range(p.count)]
    lossy = [j for j in range(p.count) if not p.lossless(j)]
    coding = {j: "ycc" if p.colour(j) else "jpg" for j in lossy}
    with ThreadPoolExecutor() as pool:
        keys = [(j, q) for j in lossy for q in JPEG_QUALITIES]
        coded = dict(zip(keys, pool.map(lambda key: encode(images[key[0]], f"{coding[key[0]]}{key[1]}"), keys)))
        png = dict(zip(lossy, pool.map(lambda j: len(encode(images[j], "png")), lossy)))
    seen = {key: decode(data) for key, data in coded.items()}

    def cost(chosen: dict[int, int]) -> float:  # image -> quality; the rest lossless
        shown = [seen[j, chosen[j]] if j in chosen else images[j] for j in range(p.count)]
        return check.cost(with_words(check.small, p, p.from_images(shown)))

    def size(j: int, chosen: dict[int, int]) -> int:  # the sample's bytes: what the image's compare as
        return len(coded[j, chosen[j]]) if j in chosen else png[j]

    best = JPEG_QUALITIES[-1]
    chosen: dict[int, int] = {}
    for j in sorted(lossy, key=lambda j: cost({j: best})):
        if cost({**chosen, j: best}) <= 1.0:
            chosen[j] = best
    for j in sorted(lossy, key=lambda j: size(j, chosen), reverse=True):
        for q in JPEG_QUALITIES:
            if q >= chosen.get(j, best + 1):
                break
            if len(coded[j, q]) < size(j, chosen) and cost({**chosen, j: q}) <= 1.0:
                chosen[j] = q
                break
    return [f"{coding[j]}{chosen[j]}" if j in chosen else "png" for j in range(p.count)]


def level_sizes(width: int, height: int) -> list[tuple[int, int]]:
    """Deep Zoom's levels, (width, height) from level 0 (one pixel) to the full size: each level
    the one above halved, rounded up."""
    top = math.ceil(math.log2(max(width, height))) if max(width, height) > 1 else 0
    return [(-(-width // (1 << (top - k))), -(-height // (1 << (top - k)))) for k in range(top + 1)]


def tile_box(size: tuple[int, int], column: int, row: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of tile (column, row)'s pixels in a level of ``size``, its overlap included."""
    w, h = size
    x0, y0 = column * TILE_SIZE, row * TILE_SIZE
    return (
        max(0, x0 - OVERLAP),
        max(0, y0 - OVERLAP),
        min(w, x0 + TILE_SIZE + OVERLAP),
        min(h, y0 + TILE_SIZE + OVERLAP),
    )


def tiles_of(size: tuple[int, int]) -> Iterator[tuple[int, int]]:
    """(column, row) of every tile of a level of ``size``."""
    for row in range(-(-size[1] // TILE_SIZE)):
        for column in range(-(-size[0] // TILE_SIZE)):
            yield column, row


def tile_count(width: int, height: int) -> int:
    """Tiles of one image's pyramid (every level)."""
    return sum(len(list(tiles_of(s))) for s in level_sizes(width, height))


def _pyramid(planes: Planes, j: int) -> Iterator[np.ndarray]:
    """Plane image j at every Deep Zoom level, the full size first: the words of its channels
    halved by area averaging (a 16-bit word as a whole, never its bytes apart), then laid out."""
    import cv2

    indices = sorted({i for i, _ in planes.layout[3 * j : 3 * j + 3] if i >= 0})
    words = planes.words[..., indices]
    sizes = level_sizes(words.shape[1], words.shape[0])
    yield planes.image(j)
    level = words.astype(np.float32)
    for w, h in reversed(sizes[:-1]):
        if level.shape[1] % 2 or level.shape[0] % 2:  # halve exactly: repeat the odd edge
            level = np.pad(level, ((0, level.shape[0] % 2), (0, level.shape[1] % 2), (0, 0)), mode="edge")
        level = cv2.resize(level, (w, h), interpolation=cv2.INTER_AREA).reshape(h, w, len(indices))
        full = np.zeros((h, w, planes.words.shape[2]), np.uint16)
        full[..., indices] = np.round(level).astype(np.uint16)
        yield Planes(planes.model, planes.channels, full, planes.scale, planes.offset, planes.wide).image(j)


def write_pyramid(
    folder: Path, planes: Planes, j: int, fmt: str, pool: ThreadPoolExecutor, tick: Callable[[], None]
) -> None:
    """Write plane image j of ``planes`` as ``folder/<name>.dzi`` and its tiles in ``fmt``."""
    h, w = planes.words.shape[:2]
    name = planes.name(j)
    (folder / f"{name}.dzi").write_text(dzi_text(w, h, extension(fmt), TILE_SIZE, OVERLAP))
    top = len(level_sizes(w, h)) - 1
    jobs = []
    for k, level in zip(range(top, -1, -1), _pyramid(planes, j)):
        d = folder / f"{name}_files" / str(k)
        d.mkdir(parents=True)
        size = (level.shape[1], level.shape[0])
        for column, row in tiles_of(size):
            x0, y0, x1, y1 = tile_box(size, column, row)
            path = d / f"{column}_{row}.{extension(fmt)}"
            jobs.append(pool.submit(lambda p=path, t=level[y0:y1, x0:x1]: p.write_bytes(encode(t, fmt))))
    for job in jobs:
        job.result()
        tick()
