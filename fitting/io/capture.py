"""Load and validate multi-light captures: ``capture.json`` manifests and RTI ``.lp`` light files.

A capture is N photos of one static surface, each lit from one known direction, optionally with
K >= 2 photos per light under shifted checkerboard patterns (for direct/global separation).

Memory: images stay in their stored type (uint8, uint16, or float32 for EXR).  Pattern photos are
reduced on load to their per-pixel lit and unlit levels over the K shifts (all that Nayar's
separation uses; :func:`pattern_extremes`), stored in the same type, so a pattern capture costs 2
stacks, not K.
Fits read the capture tile by tile (:meth:`Capture.tiles`), decoding one band of rows at a time.

Saturated samples (any channel at the top of the stored range, or non-finite in EXR) are invalid
and masked out of every fit.  ``scale`` < 1 resamples on load (area averaging); a resampled pixel
that covered a saturated sample stays saturated.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting import colour
from cbm.fitting.errors import CaptureError, CbmError
from cbm.fitting.io.images import read_image
from cbm.fitting.progress import Progress

CAPTURE_FORMAT = "cbm-capture"
CAPTURE_VERSION = 1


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

    def photo(self, i: int) -> np.ndarray:
        """Light ``i``'s full photo as linear (H, W, 3) float32 (from its patterns if it has no photo)."""
        if self.images is not None:
            return self.decode(self.images[i])
        return self._from_patterns(self.decode(self.pattern_max[i]), self.decode(self.pattern_min[i]))

    def _from_patterns(self, lmax: np.ndarray, lmin: np.ndarray) -> np.ndarray:
        # lit + unlit patterns see Ld + Lg each scaled by (1 + b) (fitting/separation.py, Nayar et al.)
        return (lmax + lmin) / np.float32(1.0 + self.spec.black_level)

    def tile(self, r0: int, r1: int) -> Tile:
        """Decode rows [r0, r1) of every light."""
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
        return Tile((r0, r1), full, valid, lmax, lmin)

    def bands(self, rows: int | None = None) -> list[tuple[int, int]]:
        """Row bands [r0, r1) of ``rows`` rows (default: about 4 MB of float32 each, see
        :func:`tile_rows`), top to bottom."""
        h, w = self.shape
        if rows is None:
            rows = tile_rows(self.n_lights * (3 if self.has_patterns else 1), w)
        return [(r0, min(h, r0 + rows)) for r0 in range(0, h, rows)]

    def tiles(self, rows: int | None = None, progress: Progress | None = None) -> Iterator[Tile]:
        """Yield the tiles of :meth:`bands`."""
        for r0, r1 in self.bands(rows):
            yield self.tile(r0, r1)
            if progress is not None:
                progress.advance(r1 - r0)


#: bytes of RGB float32 per tile.  Small tiles keep the fits' temporaries in cache and below
#: glibc's mmap threshold (32 MB), so they reuse heap memory instead of page-faulting fresh pages
#: on every operation.  Measured at 1024x1024 x 30 lights: CBM fit 19.7 s with 32 MB tiles, 14.5 s
#: with 3 MB; PTM 0.77 -> 0.59 s.
TILE_BYTES = 4 << 20


def tile_rows(stacks: int, width: int, budget_bytes: int = TILE_BYTES) -> int:
    """Rows per tile so that ``stacks`` RGB float32 planes of ``width`` fit in ``budget_bytes``."""
    return max(1, budget_bytes // max(1, stacks * width * 3 * 4))


# --------------------------------------------------------------------------------------------------
# capture files


def _direction(values, where: str) -> tuple[float, float, float]:
    try:
        d = np.asarray([float(v) for v in values], dtype=np.float64)
    except (TypeError, ValueError):
        raise CaptureError(f"{where}: light direction {values!r} is not three numbers") from None
    if d.shape != (3,):
        raise CaptureError(f"{where}: light direction {values!r} is not three numbers")
    if not np.all(np.isfinite(d)):
        raise CaptureError(f"{where}: light direction {tuple(d)} has NaN or infinite components; fix the light file")
    n = float(np.linalg.norm(d))
    if n == 0.0:
        raise CaptureError(f"{where}: light direction is the zero vector; give a direction toward the light")
    if d[2] <= 0.0:
        raise CaptureError(
            f"{where}: light direction {tuple(round(v, 4) for v in d)} points at or below the surface "
            f"(z <= 0); z must be toward the camera — check the sign convention or drop this light"
        )
    return tuple(float(v) for v in d / n)


def _resolve(base: Path, name: str) -> Path:
    """A path from a light file: relative to the file; Windows absolute paths fall back to the base name."""
    p = Path(name)
    if p.is_absolute() and p.exists():
        return p
    candidate = base / name
    if candidate.exists():
        return candidate
    leaf = name.replace("\\", "/").rsplit("/", 1)[-1]
    if (base / leaf).exists():
        return base / leaf
    return candidate  # reported as missing when it is read


def parse_lp(path: Path) -> CaptureSpec:
    """Parse an RTI light-position file: optional count line, then ``filename x y z`` per line.

    Tabs or spaces; blank lines and trailing blanks ignored; file names may contain spaces (the last
    three fields are the direction).  A count that disagrees with the lines is an error.
    """
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read light file ({exc.strerror})") from None
    lines = [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if not lines:
        raise CaptureError(f"{path}: light file is empty; expected a count line, then 'filename x y z' lines")
    count = None
    first = lines[0][1].split()
    if len(first) == 1:
        try:
            count = int(first[0])
        except ValueError:
            raise CaptureError(
                f"{path}:{lines[0][0]}: expected a light count or 'filename x y z', got '{lines[0][1]}'"
            ) from None
        lines = lines[1:]
    lights = []
    for lineno, ln in lines:
        parts = ln.rsplit(None, 3)
        where = f"{path}:{lineno}"
        if len(parts) != 4:
            raise CaptureError(f"{where}: expected 'filename x y z', got '{ln}'")
        lights.append(LightSpec(_direction(parts[1:], where), _resolve(path.parent, parts[0]), (), where))
    if count is not None and count != len(lights):
        raise CaptureError(
            f"{path}: first line says {count} lights but {len(lights)} image lines follow; "
            f"fix the count or add the missing lines"
        )
    if not lights:
        raise CaptureError(f"{path}: no lights listed")
    return CaptureSpec(path, tuple(lights))


def parse_manifest(path: Path) -> CaptureSpec:
    """Parse a ``capture.json`` manifest (format in docs/ARCHITECTURE.md)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read manifest ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise CaptureError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("format") != CAPTURE_FORMAT:
        raise CaptureError(f'{path}: not a cbm capture manifest (expected "format": "{CAPTURE_FORMAT}")')
    if doc.get("version") != CAPTURE_VERSION:
        raise CaptureError(
            f"{path}: manifest version {doc.get('version')!r} is not supported (this cbm reads version "
            f"{CAPTURE_VERSION})"
        )
    cs = doc.get("color_space", "srgb")
    if cs not in ("srgb", "linear"):
        raise CaptureError(f'{path}: color_space must be "srgb" or "linear", not {cs!r}')
    pattern = doc.get("pattern") or {}
    alpha = float(pattern.get("lit_fraction", 0.5))
    black = float(pattern.get("black_level", 0.0))
    if not (0.0 < alpha < 1.0) or not (0.0 <= black < 1.0):
        raise CaptureError(f"{path}: pattern lit_fraction must be in (0, 1) and black_level in [0, 1)")
    raw = doc.get("lights")
    if not isinstance(raw, list) or not raw:
        raise CaptureError(f'{path}: "lights" must be a non-empty list')
    lights = []
    for i, item in enumerate(raw):
        where = f"{path}: lights[{i}]"
        if not isinstance(item, dict) or "direction" not in item:
            raise CaptureError(f'{where}: each light needs a "direction"')
        image = item.get("image")
        patterns = item.get("patterns") or []
        if image is None and not patterns:
            raise CaptureError(f'{where}: give an "image", "patterns", or both')
        if patterns and len(patterns) < 2:
            raise CaptureError(
                f"{where}: {len(patterns)} pattern image; separation needs K >= 2 shifted patterns per light"
            )
        lights.append(
            LightSpec(
                _direction(item["direction"], where),
                path.parent / image if image is not None else None,
                tuple(path.parent / p for p in patterns),
                where,
            )
        )
    with_pat = {bool(l.patterns) for l in lights}
    with_img = {l.image is not None for l in lights}
    if len(with_pat) > 1 or len(with_img) > 1:
        raise CaptureError(
            f"{path}: some lights have patterns (or images) and others do not; give them for every light or none"
        )
    return CaptureSpec(path, tuple(lights), cs, alpha, black)


def manifest_from_lp(lp: str | Path, manifest: str | Path, color_space: str = "srgb") -> dict:
    """A ``capture.json`` document for the photos of an RTI ``.lp`` file, paths relative to
    ``manifest``'s folder, so that projector patterns can be added to an existing capture (give
    each light a ``"patterns"`` list).  The .lp is validated as :func:`load_capture` would."""
    import os

    spec = parse_lp(Path(lp))
    base = Path(manifest).resolve().parent
    for light in spec.lights:
        if not light.image.is_file():
            raise CaptureError(f"{light.image}: image not found (listed at {light.where})")
    entries = [
        {"direction": list(l.direction), "image": Path(os.path.relpath(l.image.resolve(), base)).as_posix()}
        for l in spec.lights
    ]
    return manifest_document(entries, color_space)


def manifest_document(lights: list[dict], color_space: str = "srgb", pattern: dict | None = None) -> dict:
    """A ``capture.json`` document of this cbm's format and version: ``lights`` as its entries
    (``direction``, ``image``, ``patterns``), ``pattern`` the projector's (default lit fraction 0.5,
    black level 0)."""
    return {
        "format": CAPTURE_FORMAT,
        "version": CAPTURE_VERSION,
        "color_space": color_space,
        "pattern": pattern if pattern is not None else {"lit_fraction": 0.5, "black_level": 0.0},
        "lights": lights,
    }


def lp_text(names: list[str], directions: np.ndarray, digits: int = 6) -> str:
    """An RTI .lp file: the count, then one ``name x y z`` line per light."""
    rows = [f"{name} {x:.{digits}f} {y:.{digits}f} {z:.{digits}f}" for name, (x, y, z) in zip(names, directions)]
    return "\n".join([str(len(rows)), *rows]) + "\n"


def read_spec(path: str | Path) -> CaptureSpec:
    """Parse a capture file: ``capture.json``, a ``.lp`` file, or a folder holding one of them."""
    path = Path(path)
    if path.is_dir():
        found = [path / "capture.json"] if (path / "capture.json").is_file() else sorted(path.glob("*.lp"))
        if len(found) != 1:
            raise CaptureError(f"{path}: expected one capture.json or one .lp file in this folder, found {len(found)}")
        path = found[0]
    if not path.is_file():
        raise CaptureError(f"{path}: capture file not found")
    if path.suffix.lower() == ".lp":
        return parse_lp(path)
    if path.suffix.lower() == ".json":
        return parse_manifest(path)
    raise CaptureError(f"{path}: unknown capture file type; give a capture.json or an RTI .lp file")


# --------------------------------------------------------------------------------------------------
# images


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
    """Fills an (N, H, W, 3) array light by light, checking every image against the first."""

    def __init__(self, n: int):
        self.n = n
        self.array: np.ndarray | None = None
        self.first: Path | None = None

    def put(self, i: int, img: np.ndarray, path: Path) -> None:
        if self.array is None:
            self.array = np.empty((self.n,) + img.shape, dtype=img.dtype)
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


def _read(path: Path, where: str, scale: float) -> np.ndarray:
    try:
        img = read_image(path)
    except CbmError as exc:
        raise CaptureError(f"{exc} (listed at {where})") from None
    return _resample(img, scale) if scale != 1.0 else img


def load_capture(path: str | Path, scale: float = 1.0, progress: bool | None = None) -> Capture:
    """Read and validate a capture; see the module docstring for memory and saturation rules."""
    if not (0.0 < scale <= 1.0) or not math.isfinite(scale):
        raise CaptureError(f"--scale {scale}: must be in (0, 1]; 0.5 halves width and height")
    spec = read_spec(path)
    n = len(spec.lights)
    images = _Stack(n) if spec.lights[0].image is not None else None
    pmax, pmin = (_Stack(n), _Stack(n)) if spec.has_patterns else (None, None)
    work = sum((l.image is not None) + len(l.patterns) for l in spec.lights)
    with Progress(work, "loading", progress) as bar:
        for i, light in enumerate(spec.lights):
            if images is not None:
                images.put(i, _read(light.image, light.where, scale), light.image)
                bar.advance()
            if light.patterns:
                shots = []
                for p in light.patterns:
                    img = _read(p, light.where, scale)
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
