"""Load and validate multi-light captures: ``capture.json`` manifests and RTI ``.lp`` light files.

A capture is N photos of one static surface, each lit from one known direction, optionally with
K >= 2 photos per light under shifted checkerboard patterns (for direct/global separation).

Memory: images stay in their stored type (uint8, uint16, or float32 for EXR).  Pattern photos are
reduced on load to their per-pixel lit and unlit levels over the K shifts (all that Nayar's
separation uses; :func:`pattern_extremes`), stored in the same type, so a pattern capture costs 2
stacks, not K.
Fits read the capture tile by tile (:meth:`Capture.tiles`), decoding one band of rows at a time.

Saturated samples (any channel at the top of the stored range, or in EXR non-finite or beyond
:data:`cbm.fitting.core.images.MAX_SAMPLE` in size) are invalid and masked out of every fit.

Hostile input is refused at the boundary, once: ``capture.json`` is parsed safely and checked
against :data:`CAPTURE_SCHEMA` (a JSON Schema); each photo's header size is checked against a pixel
budget and against the first photo's before any pixel is decoded (:class:`_Sizes`).

``scale`` < 1 resamples on load (area averaging); a resampled pixel that covered a saturated
sample stays saturated.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting.core import colour
from cbm.fitting.core.errors import CaptureError
from cbm.fitting.core.progress import Progress
from cbm.fitting.numerics.scratch import release, release_band

#: the approximate separation's coarse grid (:mod:`cbm.fitting.capture.separation`: its shadow floors
#: are taken every this many pixels), on whose rows the parts of a fit in row bands start
GRID_STEP = 4


@dataclass(frozen=True)
class LightSpec:
    """One light of a capture file, before any image is read."""

    direction: tuple[float, float, float]
    image: Path | None
    patterns: tuple[Path, ...] = ()
    where: str = ""  # "file:line" or "file: lights[i]" for error messages


@dataclass(frozen=True)
class CaptureSpec:
    """A parsed capture file: lights, colour space and pattern parameters."""

    source: Path
    lights: tuple[LightSpec, ...]
    color_space: str = "srgb"
    lit_fraction: float = 0.5
    black_level: float = 0.0

    @property
    def has_patterns(self) -> bool:
        return bool(self.lights) and bool(self.lights[0].patterns)

    @property
    def directions(self) -> np.ndarray:
        return np.array([l.direction for l in self.lights], dtype=np.float64)


@dataclass
class Tile:
    """A band of rows ``rows = (r0, r1)`` of every light, decoded to linear float32.

    full : (N, h, W, 3) photo radiance;   valid : (N, h, W) bool, False where saturated.
    lmax, lmin : (N, h, W, 3) max/min over the pattern shifts, or None for plain captures.
    """

    rows: tuple[int, int]
    full: np.ndarray
    valid: np.ndarray
    lmax: np.ndarray | None = None
    lmin: np.ndarray | None = None


@dataclass
class Capture:
    """A loaded capture; arrays in stored type, shapes (N, H, W, 3)."""

    spec: CaptureSpec
    images: np.ndarray | None  # full photos, or None when only patterns were given
    pattern_max: np.ndarray | None = None
    pattern_min: np.ndarray | None = None
    scale: float = 1.0
    notes: list[str] = field(default_factory=list)

    @property
    def stack(self) -> np.ndarray:
        return self.images if self.images is not None else self.pattern_max

    @property
    def n_lights(self) -> int:
        return self.stack.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        return self.stack.shape[1], self.stack.shape[2]

    @property
    def directions(self) -> np.ndarray:
        return self.spec.directions

    @property
    def color_space(self) -> str:
        return self.spec.color_space

    @property
    def has_patterns(self) -> bool:
        return self.pattern_max is not None

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.images, self.pattern_max, self.pattern_min) if a is not None)

    def require_lights(self, unknowns: int, model: str) -> None:
        """Raise if the capture has fewer lights than ``model`` has unknowns per pixel."""
        if self.n_lights < unknowns:
            raise CaptureError(
                f"{self.spec.source}: {self.n_lights} lights, but {model} has {unknowns} unknowns per "
                f"pixel; capture at least {unknowns} lights"
            )

    def decode(self, stored: np.ndarray) -> np.ndarray:
        """Stored values -> linear float32 in this capture's colour space; non-finite (unusable EXR)
        samples become 0 so the maths stays finite (they are masked out as invalid)."""
        out = colour.decode(stored, self.color_space)
        return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0) if stored.dtype.kind == "f" else out

    def photo(self, i: int, rows: tuple[int, int] | None = None) -> np.ndarray:
        """Light ``i``'s full photo, or its ``rows`` (r0, r1), as linear (h, W, 3) float32 (from its
        patterns if it has no photo)."""
        r0, r1 = rows or (0, self.shape[0])
        if self.images is not None:
            out = self.decode(self.images[i, r0:r1])
        else:
            out = self._from_patterns(self.decode(self.pattern_max[i, r0:r1]), self.decode(self.pattern_min[i, r0:r1]))
        self._hand_back(r0, r1, i)
        return out

    def _hand_back(self, r0: int, r1: int, light: int | None = None) -> None:
        """Rows [r0, r1) of the stored photos are decoded: a spilled stack's pages of them go back
        (of every light, or of ``light``)."""
        for stored in (self.images, self.pattern_max, self.pattern_min):
            if stored is None:
                continue
            if light is None:
                release_band(stored, r0, r1)
            else:
                release(stored[light], r0, r1)

    def _from_patterns(self, lmax: np.ndarray, lmin: np.ndarray) -> np.ndarray:
        # lit + unlit patterns see Ld + Lg each scaled by (1 + b) (fitting/capture/separation.py, Nayar et al.)
        return (lmax + lmin) / np.float32(1.0 + self.spec.black_level)

    def tile(self, r0: int, r1: int, space: str = "linear") -> Tile:
        """Decode rows [r0, r1) of every light: ``full`` as linear radiance, or with ``space``
        "display" as the display values of the capture's colour space (8/16-bit photos: their
        stored values scaled to 0..1, read straight from the bytes; the patterns and ``lmax``,
        ``lmin`` stay linear)."""
        lmax = lmin = None
        if self.has_patterns:
            smax = self.pattern_max[:, r0:r1]
            lmax, lmin = self.decode(smax), self.decode(self.pattern_min[:, r0:r1])
            sat = colour.clipped(smax)
            if self.images is not None:
                simg = self.images[:, r0:r1]
                full = self.decode(simg)
                sat |= colour.clipped(simg)
            else:
                full = self._from_patterns(lmax, lmin)
        else:
            simg = self.images[:, r0:r1]
            full = self.decode(simg)
            sat = colour.clipped(simg)
        valid = ~sat
        if space == "display":
            if self.images is not None and self.images.dtype.kind == "u":
                full = colour.decode(self.images[:, r0:r1], "linear")  # stored / max: the display values
            else:
                full = colour.encode(full, self.color_space)
        elif space != "linear":
            raise ValueError(f"space {space!r}: linear or display")
        self._hand_back(r0, r1)
        return Tile((r0, r1), full, valid, lmax, lmin)

    def bands(self, rows: int | None = None) -> list[tuple[int, int]]:
        """Row bands [r0, r1) of ``rows`` rows (default: about 4 MB of float32 each, see
        :func:`tile_rows`), top to bottom."""
        h, w = self.shape
        return band_bounds(h, w, self.n_lights * (3 if self.has_patterns else 1), rows)

    def tiles(self, rows: int | None = None, progress: Progress | None = None) -> Iterator[Tile]:
        """Yield the tiles of :meth:`bands`."""
        for r0, r1 in self.bands(rows):
            yield self.tile(r0, r1)
            if progress is not None:
                progress.advance(r1 - r0)


#: bytes of RGB float32 per tile.  Small tiles keep the fits' temporaries in cache and below
#: glibc's mmap threshold (32 MB), so they reuse heap memory instead of page-faulting fresh pages
#: on every operation, and the fits are faster with them (measured: docs/results.md, 'Choices in the
#: code').
TILE_BYTES = 4 << 20


def band_bounds(height: int, width: int, stacks: int, rows: int | None = None) -> list[tuple[int, int]]:
    """:meth:`Capture.bands` of an image ``height`` x ``width`` of ``stacks`` photos (lights, times
    3 with patterns)."""
    rows = rows or tile_rows(stacks, width)
    return [(r0, min(height, r0 + rows)) for r0 in range(0, height, rows)]


def tile_rows(stacks: int, width: int, budget_bytes: int = TILE_BYTES) -> int:
    """Rows per tile so that ``stacks`` RGB float32 planes of ``width`` fit in ``budget_bytes``."""
    return max(1, budget_bytes // max(1, stacks * width * 3 * 4))
