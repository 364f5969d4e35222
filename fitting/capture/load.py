"""Captures loaded: the photos of a :class:`~cbm.fitting.capture.capture.CaptureSpec` read in their
stored type (uint8, uint16, or float32 for EXR), resampled on load when ``scale`` < 1 (area
averaging; a resampled pixel that covered a saturated sample stays saturated), pattern photos
reduced to their per-pixel lit and unlit levels (:func:`pattern_extremes`).  Each photo's header
size is checked against a pixel budget and against the first photo's before any pixel is decoded
(:class:`_Sizes`).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.capture.files import read_spec
from cbm.fitting.core import colour
from cbm.fitting.core.errors import CaptureError, CbmError
from cbm.fitting.core.images import image_size, read_image, undecodable
from cbm.fitting.core.progress import Progress
from cbm.fitting.numerics.parallel import ordered_map, workers
from cbm.fitting.numerics.scratch import Scratch, release


def _resample(img: np.ndarray, scale: float) -> np.ndarray:
    """Area-average resample, keeping the stored type; saturated samples stay saturated."""
    import cv2

    h, w = img.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    out = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    top = colour.saturation_level(img.dtype)
    if np.isfinite(top):
        sat = colour.clipped(img).astype(np.float32)
        if sat.any():
            # float area average > 0: the output pixel covered at least one clipped sample
            out[cv2.resize(sat, size, interpolation=cv2.INTER_AREA) > 0] = img.dtype.type(top)
    return out


def pattern_extremes(shots: np.ndarray, color_space: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel lit and unlit levels (Lmax, Lmin) of K pattern shots (K, H, W, 3), stored type.

    Nayar's Lmax/Lmin are the max and min over the shifts.  With sensor noise the max of K noisy
    samples is biased up and the min down (about 2.8 sigma apart for K = 16), which moves light from
    the global into the direct part.  So for K >= 4 the samples are split at the midpoint of their
    range and each level is the mean of its side, averaged in linear radiance and stored back in
    the shots' type: the mean of every lit (unlit) shot instead of its most extreme one.  A pixel
    clipped in any shot keeps its clipped maximum.
    """
    if shots.shape[0] < 4:
        return shots.max(axis=0), shots.min(axis=0)
    lin = colour.decode(shots, color_space)
    mid = 0.5 * (lin.max(axis=0) + lin.min(axis=0))
    upper = lin >= mid
    n_up = upper.sum(axis=0)
    hi = np.where(upper, lin, 0).sum(axis=0) / np.maximum(n_up, 1)
    lo = np.where(upper, 0, lin).sum(axis=0) / np.maximum(shots.shape[0] - n_up, 1)
    lo = np.where(n_up == shots.shape[0], hi, lo)  # all shots equal: both levels are that value
    if shots.dtype.kind != "u":
        return hi.astype(shots.dtype), lo.astype(shots.dtype)
    hi, lo = colour.quantize(hi, shots.dtype, color_space), colour.quantize(lo, shots.dtype, color_space)
    hi[colour.clipped(shots.max(axis=0))] = np.iinfo(shots.dtype).max
    return hi, lo


class _Stack:
    """Fills an (N, H, W, 3) array light by light, checking every image against the first; made by
    ``scratch`` (a spilling one keeps it in a file, each photo's pages handed back once stored)."""

    def __init__(self, n: int, scratch: Scratch | None = None):
        self.n = n
        self.array: np.ndarray | None = None
        self.first: Path | None = None
        self.scratch = scratch or Scratch()

    def put(self, i: int, img: np.ndarray, path: Path) -> None:
        if self.array is None:
            self.array = self.scratch.empty((self.n,) + img.shape, img.dtype)
            self.first = path
        if img.shape != self.array.shape[1:]:
            h, w = img.shape[:2]
            H, W = self.array.shape[1:3]
            raise CaptureError(
                f"{path}: image is {w}x{h} but {self.first} is {W}x{H}; all photos of a capture must have one size"
            )
        if img.dtype != self.array.dtype:
            raise CaptureError(
                f"{path}: stored as {img.dtype} but {self.first} as {self.array.dtype}; save all photos with "
                "one bit depth"
            )
        self.array[i] = img
        release(self.array[i], 0, img.shape[0])


class _Sizes:
    """The size the first photo's header declares; every later photo's header is compared with it
    before that photo is decoded (a 30000x30000 JPEG among 200x200 photos is refused unread)."""

    def __init__(self):
        self.first: Path | None = None
        self.size: tuple[int, int] | None = None

    def check(self, path: Path, where: str) -> None:
        try:
            size = image_size(path) if path.is_file() else None  # missing: read_image says so
        except OSError:
            size = None  # a name too long ...: read_image says so
        except CbmError as exc:
            raise CaptureError(f"{exc} (listed at {where})") from None
        if size is None:
            return
        if self.size is None:
            self.first, self.size = path, size
        elif size != self.size:
            (w, h), (W, H) = size, self.size
            raise CaptureError(
                f"{path}: image is {w}x{h} but {self.first} is {W}x{H}; all photos of a capture must have one "
                f"size (listed at {where})"
            )


def _read(path: Path, where: str, scale: float, sizes: _Sizes | None = None) -> np.ndarray:
    if sizes is not None:
        sizes.check(path, where)
    try:
        img = read_image(path)
    except CbmError as exc:
        raise CaptureError(f"{exc} (listed at {where})") from None
    return _resample(img, scale) if scale != 1.0 else img


def load_capture(
    path: str | Path,
    scale: float = 1.0,
    progress: bool | None = None,
    lights: str | Path | None = None,
    scratch: Scratch | None = None,
) -> Capture:
    """Read and validate a capture (:func:`read_spec`: ``lights`` is a light-only .lp for a folder of
    photos); see the module docstring for memory and saturation rules."""
    return load_spec(read_spec(path, lights), scale, progress, scratch)


def _rows_of(img: np.ndarray, rows: list[tuple[int, int]] | None, path: Path) -> np.ndarray:
    """The row ranges ``rows`` of a photo, one after another (None: the whole photo)."""
    if rows is None:
        return img
    if any(not 0 <= a < b <= img.shape[0] for a, b in rows):
        raise CaptureError(f"{path}: rows {rows} are not all within its {img.shape[0]} rows")
    return np.concatenate([img[a:b] for a, b in rows]) if len(rows) > 1 else img[rows[0][0] : rows[0][1]].copy()


def load_spec(
    spec: CaptureSpec,
    scale: float = 1.0,
    progress: bool | None = None,
    scratch: Scratch | None = None,
    rows: list[tuple[int, int]] | None = None,
) -> Capture:
    """Read the photos of a parsed capture (:func:`load_capture` of a capture file); the stacks are
    made by ``scratch`` (default: in memory).  ``rows``: only those row ranges [a, b) of every photo
    (after ``scale``), one after another, as a capture of their height (a band of a capture fitted
    in parts, :mod:`cbm.fitting.jobs.parts`)."""
    if not (0.0 < scale <= 1.0) or not math.isfinite(scale):
        raise CaptureError(f"--scale {scale}: must be in (0, 1]; 0.5 halves width and height")
    n = len(spec.lights)
    images = _Stack(n, scratch) if spec.lights[0].image is not None else None
    pmax, pmin = (_Stack(n, scratch), _Stack(n, scratch)) if spec.has_patterns else (None, None)
    work = sum((l.image is not None) + len(l.patterns) for l in spec.lights)
    sizes = _Sizes()
    with Progress(work, "loading", progress) as bar:
        if images is not None:
            # every header first (a photo of another size is refused before any is decoded), then
            # the photos decoded on every core, stored in order
            for light in spec.lights:
                sizes.check(light.image, light.where)

            def read(light: LightSpec) -> np.ndarray:
                return _rows_of(_read(light.image, light.where, scale), rows, light.image)

            for i, (light, img) in enumerate(zip(spec.lights, ordered_map(read, spec.lights))):
                images.put(i, img, light.image)
                bar.advance()
        for i, light in enumerate(spec.lights):
            if light.patterns:
                shots = []
                for p in light.patterns:
                    img = _rows_of(_read(p, light.where, scale, sizes), rows, p)
                    if shots and img.shape != shots[0].shape:
                        raise CaptureError(
                            f"{p}: pattern image size {img.shape[1]}x{img.shape[0]} differs from "
                            f"{light.patterns[0]}; all photos of a capture must have one size"
                        )
                    shots.append(img)
                    bar.advance()
                hi, lo = pattern_extremes(np.stack(shots), spec.color_space)
                pmax.put(i, hi, light.patterns[0])
                pmin.put(i, lo, light.patterns[0])
    cap = Capture(
        spec, images.array if images else None, pmax.array if pmax else None, pmin.array if pmin else None, scale
    )
    if images is not None and pmax is not None and images.array.shape != pmax.array.shape:
        raise CaptureError(f"{spec.source}: photos and pattern photos differ in size or bit depth; all must match")
    return cap


#: photos a :class:`RowReader` reads row by row: those whose decoders go down the image in order
#: (libjpeg, libpng) and give what :func:`~cbm.fitting.core.images.read_image` gives
ROW_SUFFIXES = {".jpg", ".jpeg", ".png"}
#: most photos a :class:`RowReader` holds open at once (each an open file and a decoder)
ROW_PHOTOS = 400


class RowReader:
    """The photos of a capture (no pattern photos, at their stored size) read a band of rows at a
    time, top to bottom, every photo's decoder left open between bands: a fit in row bands
    (:mod:`cbm.fitting.jobs.stream`) holds one band of the stack, never the whole, and decodes each
    photo once.  OpenImageIO's scanline reading, on every core; the pixels are those of
    :func:`~cbm.fitting.core.images.read_image` (both are libjpeg's and libpng's, no colour
    conversion).  :meth:`open` gives None for a capture it cannot read so (pattern photos, another
    type, a photo its decoder does not open): :func:`load_spec` loads that one whole and says
    what is wrong with it."""

    def __init__(self, spec: CaptureSpec, inputs: list, format: str, height: int, width: int):
        self.spec, self._inputs, self._format = spec, inputs, format
        self.shape = (height, width)
        self.dtype = np.dtype(_DTYPES[format])
        self._next = 0

    @staticmethod
    def takes(spec: CaptureSpec) -> bool:
        """Whether ``spec``'s photos are of the kind a row reader reads, from their names alone (no
        pattern photos, JPEG or PNG, at most :data:`ROW_PHOTOS`); :meth:`open` judges their files."""
        lights = spec.lights
        return (
            not spec.has_patterns
            and 0 < len(lights) <= ROW_PHOTOS
            and all(l.image is not None and l.image.suffix.lower() in ROW_SUFFIXES for l in lights)
        )

    @classmethod
    def open(cls, spec: CaptureSpec) -> RowReader | None:
        if not cls.takes(spec):
            return None
        sizes = _Sizes()
        for light in spec.lights:
            sizes.check(light.image, light.where)  # a photo of another size is refused unread
        inputs = _open_rows(spec)
        if inputs is None:
            return None
        first = inputs[0].spec()
        return cls(spec, inputs, str(first.format), first.height, first.width)

    def rewind(self) -> None:
        """Start again from the top row (every photo opened anew)."""
        self.close()
        inputs = _open_rows(self.spec)
        if inputs is None or inputs[0].spec().height != self.shape[0]:
            _close_all(inputs or [])
            raise CaptureError(f"{self.spec.source}: its photos changed while they were read; fit it again")
        self._inputs, self._next = inputs, 0

    def _rows(self, k: int, r0: int, r1: int) -> np.ndarray:
        inp, light = self._inputs[k], self.spec.lights[k]
        n = inp.spec().nchannels
        pixels = inp.read_scanlines(0, 0, r0, r1, 0, 0, 3 if n >= 3 else 1, self._format)
        if pixels is None or inp.geterror():
            raise CaptureError(f"{undecodable(light.image)} (listed at {light.where})")
        pixels = pixels.reshape(r1 - r0, self.shape[1], -1)
        return np.repeat(pixels, 3, axis=2) if pixels.shape[2] == 1 else pixels

    def read(self, rows: int) -> Capture:
        """The next ``rows`` rows of every photo (fewer at the bottom), as a capture of their height."""
        r0 = self._next
        r1 = min(self.shape[0], r0 + rows)
        stack = np.empty((len(self._inputs), r1 - r0, self.shape[1], 3), self.dtype)

        def put(k: int) -> None:
            stack[k] = self._rows(k, r0, r1)

        # the decoders on every core; no BLAS limit (decoding uses none), which a fit running beside
        # this read on another thread would see lifted as the read ends
        with ThreadPoolExecutor(workers()) as pool:
            list(pool.map(put, range(len(self._inputs))))
        self._next = r1
        return Capture(self.spec, stack)

    def close(self) -> None:
        _close_all(self._inputs)
        self._inputs = []

    def __enter__(self) -> RowReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_DTYPES = {"uint8": np.uint8, "uint16": np.uint16}


def _open_rows(spec: CaptureSpec) -> list | None:
    """Every photo of ``spec`` open for :class:`RowReader`, or None (all closed again) where one is
    not a photo it reads as :func:`~cbm.fitting.core.images.read_image` does: one its decoder does
    not open, a CMYK JPEG, a type but 8 or 16 bits, photos of more than one type."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # a PNG's colours as stored, not times its alpha
    inputs: list = []
    try:
        for light in spec.lights:
            inp = oiio.ImageInput.open(str(light.image), config)
            if inp is None:
                oiio.geterror()  # taken: the loader says what is wrong with the photo
                break
            inputs.append(inp)
            found = inp.spec()
            if found.nchannels == 4 and light.image.suffix.lower() != ".png":  # a CMYK JPEG
                break
            if found.format not in (oiio.UINT8, oiio.UINT16) or found.nchannels not in (1, 2, 3, 4):
                break
            if found.format != inputs[0].spec().format:
                break
        else:
            return inputs
    except BaseException:
        _close_all(inputs)
        raise
    _close_all(inputs)
    return None


def _close_all(inputs: list) -> None:
    for inp in inputs:
        inp.close()
