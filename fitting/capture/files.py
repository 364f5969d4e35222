"""Capture files: RTI ``.lp`` light files (an ``.lp``'s photos found by name in its folder tree,
RTIBuilder project folders, a light-only ``.lp`` with a folder of photos) and ``capture.json``
manifests, parsed and validated into a :class:`~cbm.fitting.capture.capture.CaptureSpec` (no pixel
read); ``capture_model_path``, a capture's one default model file.

Hostile input is refused at the boundary, once: ``capture.json`` is parsed safely and checked
against :data:`CAPTURE_SCHEMA` (a JSON Schema); docs/ARCHITECTURE.md describes both formats.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import CaptureSpec, LightSpec
from cbm.fitting.core.documents import check_schema, finite_number, parse_json
from cbm.fitting.core.errors import CaptureError
from cbm.fitting.core.images import EXR_SUFFIX, RASTER_SUFFIXES
from cbm.fitting.core.lights import direction_length

CAPTURE_FORMAT = "cbm-capture"
CAPTURE_VERSION = 1
#: largest magnitude of a light direction's component: directions may be unnormalised positions
#: (millimetres, say), but 1e12 of anything is no light position, and beyond ~1e154 the length overflows
MAX_COMPONENT = 1e12

_PATH = {"type": "string", "minLength": 1, "x-expected": "a file name (a non-empty string)"}
#: ``capture.json`` as :func:`parse_manifest` reads it (format and version are checked before it,
#: with their own messages); docs/ARCHITECTURE.md describes the format
CAPTURE_SCHEMA = {
    "type": "object",
    "x-expected": "a JSON object",
    "required": ["lights"],
    "properties": {
        "version": {"type": "integer", "x-expected": f"the whole number {CAPTURE_VERSION}"},  # true == 1 in Python
        "color_space": {"enum": ["srgb", "linear"], "x-expected": '"srgb" or "linear"'},
        "pattern": {
            "type": ["object", "null"],
            "x-expected": "an object (lit_fraction, black_level, checker) or null",
            "properties": {
                "lit_fraction": finite_number("a number in (0, 1)", exclusiveMinimum=0, exclusiveMaximum=1),
                "black_level": finite_number("a number in [0, 1)", minimum=0, exclusiveMaximum=1),
                "checker": {"type": "integer", "minimum": 1, "x-expected": "a positive whole number (pixels)"},
            },
        },
        "lights": {
            "type": "array",
            "minItems": 1,
            "x-expected": "a non-empty list of lights",
            "items": {
                "type": "object",
                "x-expected": 'an object with a "direction" and an "image" or "patterns"',
                "required": ["direction"],
                "properties": {
                    "direction": {
                        "type": "array",
                        "minItems": 3,
                        "maxItems": 3,
                        "x-expected": "three numbers x, y, z toward the light",
                        "items": finite_number(
                            f"a finite number of size at most {MAX_COMPONENT:g}",
                            minimum=-MAX_COMPONENT,
                            maximum=MAX_COMPONENT,
                        ),
                    },
                    "image": {**_PATH, "type": ["string", "null"], "x-expected": "a file name or null"},
                    "patterns": {
                        "type": ["array", "null"],
                        "items": _PATH,
                        "x-expected": "a list of file names (the pattern photos)",
                    },
                },
            },
        },
    },
}


def _direction(values, where: str) -> tuple[float, float, float]:
    try:
        d = np.asarray([float(v) for v in values], dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise CaptureError(f"{where}: light direction {values!r} is not three numbers") from None
    if d.shape != (3,):
        raise CaptureError(f"{where}: light direction {values!r} is not three numbers")
    if not np.all(np.isfinite(d)):
        raise CaptureError(
            f"{where}: light direction {tuple(float(v) for v in d)} has NaN or infinite components; fix the light file"
        )
    big = float(np.abs(d).max())
    if big > MAX_COMPONENT:
        raise CaptureError(
            f"{where}: light direction {tuple(float(v) for v in d)} has a component larger than {MAX_COMPONENT:g}; "
            "not a light direction or position — fix the light file"
        )
    n = direction_length(d)
    if n == 0.0:
        raise CaptureError(
            f"{where}: light direction {tuple(float(v) for v in d)} is zero or too short to normalise; "
            "give a direction toward the light"
        )
    if d[2] <= 0.0:
        raise CaptureError(
            f"{where}: light direction {tuple(round(v, 4) for v in d)} points at or below the surface "
            f"(z <= 0); z must be toward the camera — check the sign convention or drop this light"
        )
    return tuple(float(v) for v in d / n)


#: how far the search for an .lp's photos by file name goes (:class:`_NameIndex`): this many
#: folder levels below the .lp's folder and below its parent, at most this many folders in all
SEARCH_DEPTH = 2
SEARCH_MAX_FOLDERS = 256


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _name_parts(name: str) -> list[str]:
    """The components of a path written on any system: ``H:\\a\\b.jpg`` -> ``["H:", "a", "b.jpg"]``."""
    return [p for p in name.replace("\\", "/").split("/") if p]


class _NameIndex:
    """The image files of a capture's folder tree by lower-case file name, listed once, on first use.

    Folders searched: the .lp's folder and its parent (the project folder of an RTIBuilder
    ``assembly-files/`` .lp), each down to :data:`SEARCH_DEPTH` levels, breadth first, hidden
    folders skipped, symlinked folders not followed, at most :data:`SEARCH_MAX_FOLDERS` folders.
    """

    def __init__(self, lp: Path):
        self.lp = lp
        folder = lp.parent
        # Path("..").parent is ".": resolve such folders to find their parent
        parent = folder.resolve().parent if folder.name in ("", ".", "..") else folder.parent
        self.roots = [folder] if parent.resolve() == folder.resolve() else [folder, parent]
        self.files: dict[str, list[Path]] | None = None
        self.truncated = False

    def _build(self) -> dict[str, list[Path]]:
        import os

        files: dict[str, list[Path]] = {}
        seen: set[str] = set()
        visited = 0
        for root in self.roots:
            queue = [(root, 0)]
            while queue:
                folder, depth = queue.pop(0)
                key = os.path.realpath(folder)
                if key in seen:
                    continue
                if visited >= SEARCH_MAX_FOLDERS:
                    self.truncated = True
                    return files
                seen.add(key)
                visited += 1
                try:
                    entries = sorted(os.scandir(folder), key=lambda e: e.name)
                except OSError:
                    continue
                for e in entries:
                    if e.name.startswith("."):
                        continue
                    try:
                        if e.is_dir(follow_symlinks=False):
                            if depth < SEARCH_DEPTH:
                                queue.append((Path(e.path), depth + 1))
                        elif e.is_file():
                            files.setdefault(e.name.lower(), []).append(Path(e.path))
                    except OSError:
                        continue
        return files

    def find(self, name: str, where: str) -> Path | None:
        """The one file named like ``name``'s last component (any case), None if there is none.

        Several matches: the one whose folders agree with most of ``name``'s trailing folders
        (``jpeg-exports\\x_01.jpg`` picks ``jpeg-exports/x_01.jpg`` over ``originals/x_01.jpg``);
        a tie is an error naming them.
        """
        if self.files is None:
            self.files = self._build()
        parts = [p.lower() for p in _name_parts(name)]
        found = self.files.get(parts[-1], []) if parts else []
        if len(found) <= 1:
            return found[0] if found else None

        def agreement(path: Path) -> int:
            k = 1
            theirs = [p.lower() for p in path.parts]
            while k < min(len(parts), len(theirs)) and parts[-1 - k] == theirs[-1 - k]:
                k += 1
            return k

        best = max(agreement(p) for p in found)
        top = [p for p in found if agreement(p) == best]
        if len(top) == 1:
            return top[0]
        more = f" and {len(top) - 2} more" if len(top) > 2 else ""
        raise CaptureError(
            f"{where}: '{name}' matches both {top[0]} and {top[1]}{more}; remove the extra copy or write the "
            f"photo's path relative to {self.lp.name}"
        )

    def places(self) -> str:
        roots = ", ".join(str(r) for r in self.roots) + (" and their" if len(self.roots) > 1 else " and its")
        cut = f", stopping after {SEARCH_MAX_FOLDERS} folders" if self.truncated else ""
        return f"{roots} subfolders ({SEARCH_DEPTH} levels down{cut})"


def _resolve(base: Path, name: str, index: _NameIndex, where: str) -> Path:
    """A photo named in a light file: relative to the file's folder (``\\`` read as ``/``), or absolute
    if that exists; else the one file of that name (any case) in the capture's folder tree
    (:class:`_NameIndex`), so an RTIBuilder .lp naming ``H:\\RTI_Data\\x\\jpeg-exports\\x_01.jpg`` finds
    ``x/jpeg-exports/x_01.jpg``."""
    p = Path(name)
    if any(len(part.encode("utf-8", "surrogateescape")) > 255 for part in _name_parts(name)):
        raise CaptureError(f"{where}: image name {name[:40]!r}... is too long (the system allows 255 bytes a name)")
    if p.is_absolute() and p.is_file():
        return p
    candidate = base / name
    parts = _name_parts(name) or [name]
    for path in (candidate, base.joinpath(*parts), base / parts[-1]):
        if path.is_file():
            return path
    found = index.find(name, where)
    if found is not None:
        return found
    leaf = parts[-1]
    elsewhere = p.is_absolute() or re.match(r"[A-Za-z]:[\\/]|\\\\", name)  # a path of this or another machine
    raise CaptureError(
        f"{where}: image {name if elsewhere else candidate} not found, nor a file named {leaf} (any case) in "
        f"{index.places()}; put the photos beside the .lp or in its project folder, or fix the name"
    )


def _lp_rows(path: Path) -> list[tuple[str, str | None, tuple[str, ...]]]:
    """The light lines of an .lp file as (where, file name or None, direction fields).

    Either every line names a photo (``filename x y z``) or none does (``x y z``: a dome's
    light-only file).  The optional first count line must agree with the lines.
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
    rows: list[tuple[str, str | None, tuple[str, ...]]] = []
    for lineno, ln in lines:
        where = f"{path}:{lineno}"
        fields = ln.split()
        if len(fields) == 3 and all(_is_number(f) for f in fields):
            rows.append((where, None, tuple(fields)))
        else:
            parts = ln.rsplit(None, 3)
            if len(parts) != 4:
                raise CaptureError(f"{where}: expected 'filename x y z' (or 'x y z' in a light-only file), got '{ln}'")
            rows.append((where, parts[0], tuple(parts[1:])))
        if (rows[-1][1] is None) != (rows[0][1] is None):
            kind = "'x y z' with no file name" if rows[0][1] is None else "'filename x y z'"
            raise CaptureError(f"{where}: the lines before are {kind}, this one is not: '{ln}'; give every line alike")
    if count is not None and count != len(rows):
        raise CaptureError(
            f"{path}: first line says {count} lights but {len(rows)} light lines follow; "
            f"fix the count or add the missing lines"
        )
    if not rows:
        raise CaptureError(f"{path}: no lights listed")
    return rows


def is_light_only(path: str | Path) -> bool:
    """Whether an .lp file lists light directions without photo names (a dome's ``x y z`` file)."""
    return _lp_rows(Path(path))[0][1] is None


def parse_lp(path: Path) -> CaptureSpec:
    """Parse an RTI light-position file: optional count line, then ``filename x y z`` per line.

    Tabs or spaces; blank lines and trailing blanks ignored; file names may contain spaces (the last
    three fields are the direction).  A count that disagrees with the lines is an error.  Photos are
    found as :func:`_resolve` says; one that is not found is an error here.  A light-only file
    (``x y z`` lines) needs its photos from a folder: :func:`read_spec` with ``lights``.
    """
    path = Path(path)
    rows = _lp_rows(path)
    if rows[0][1] is None:
        raise CaptureError(
            f"{path}: lists light directions but no photo names; give the folder of photos as the capture and "
            f"this file as its lights (cbm fit PHOTOS_FOLDER --lights {path})"
        )
    index = _NameIndex(path)
    lights = tuple(
        LightSpec(_direction(fields, where), _resolve(path.parent, name, index, where), (), where)
        for where, name, fields in rows
    )
    return CaptureSpec(path, lights)


#: what :func:`photo_files` takes from a folder: the suffixes :func:`read_image` reads
PHOTO_SUFFIXES = frozenset(RASTER_SUFFIXES | {EXR_SUFFIX})


def natural_key(name: str) -> tuple:
    """Sort key of a file name with its digit runs compared as numbers: img2 < img10; case ignored,
    ties (img01, img1; IMG1, img1) broken by the plain name."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)], name


def photo_files(folder: str | Path) -> list[Path]:
    """The photos in ``folder`` (not its subfolders): files with a suffix of :data:`PHOTO_SUFFIXES`,
    any case, hidden files (``._x.jpg`` of macOS) left out, in :func:`natural_key` order."""
    folder = Path(folder)
    try:
        entries = list(folder.iterdir())
    except OSError as exc:
        raise CaptureError(f"{folder}: cannot list the photos folder ({exc.strerror})") from None
    photos = [p for p in entries if p.suffix.lower() in PHOTO_SUFFIXES and not p.name.startswith(".") and p.is_file()]
    return sorted(photos, key=lambda p: natural_key(p.name))


def photos_with_lights(folder: str | Path, lights: str | Path) -> CaptureSpec:
    """A capture of the photos in ``folder`` (:func:`photo_files`: name order, img2 before img10) lit
    from the directions of the light-only .lp ``lights``, the i-th photo by the i-th light."""
    folder, lights = Path(folder), Path(lights)
    if not lights.is_file():
        raise CaptureError(f"{lights}: light file not found")
    if lights.suffix.lower() != ".lp":
        raise CaptureError(f"{lights}: not an .lp light file; give the dome's .lp (a count, then 'x y z' lines)")
    if not folder.is_dir():
        what = "is a file" if folder.exists() else "not found"
        raise CaptureError(f"{folder}: {what}; with --lights {lights}, give the folder that holds the photos")
    rows = _lp_rows(lights)
    if rows[0][1] is not None:
        raise CaptureError(
            f"{lights}: names its photos ('filename x y z'); give it as the capture itself, without --lights"
        )
    photos = photo_files(folder)
    if len(photos) != len(rows):
        kinds = sorted({p.suffix.lower() for p in photos})
        found = f"{len(photos)} photos ({', '.join(kinds)})" if photos else "no photos (PNG, JPEG, TIFF or EXR)"
        raise CaptureError(
            f"{folder}: {found} but {lights} lists {len(rows)} lights; the folder must hold exactly one photo "
            f"per light, nothing else"
        )
    specs = tuple(
        LightSpec(_direction(fields, where), photo, (), where) for (where, _, fields), photo in zip(rows, photos)
    )
    return CaptureSpec(folder, specs)


def parse_manifest(path: Path) -> CaptureSpec:
    """Parse a ``capture.json`` manifest (format in docs/ARCHITECTURE.md)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read manifest ({exc.strerror})") from None
    doc = parse_json(data, path, CaptureError, "manifest")
    if not isinstance(doc, dict) or doc.get("format") != CAPTURE_FORMAT:
        raise CaptureError(f'{path}: not a cbm capture manifest (expected "format": "{CAPTURE_FORMAT}")')
    if doc.get("version") != CAPTURE_VERSION:
        raise CaptureError(
            f"{path}: manifest version {doc.get('version')!r} is not supported (this cbm reads version "
            f"{CAPTURE_VERSION})"
        )
    check_schema(doc, CAPTURE_SCHEMA, path, CaptureError)  # from here on every field has its type
    cs = doc.get("color_space", "srgb")
    pattern = doc.get("pattern") or {}
    alpha = float(pattern.get("lit_fraction", 0.5))
    black = float(pattern.get("black_level", 0.0))
    lights = []
    for i, item in enumerate(doc["lights"]):
        where = f"{path}: lights[{i}]"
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


def _lp_files(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.suffix.lower() == ".lp" and p.is_file()), key=lambda p: p.name)


def capture_files(folder: Path) -> tuple[list[Path], Path]:
    """The capture files a folder may stand for, and the folder they are in: its ``capture.json``,
    else its .lp files, else those of its ``assembly-files/`` (an RTIBuilder project folder)."""
    if (folder / "capture.json").is_file():
        return [folder / "capture.json"], folder
    found, where = _lp_files(folder), folder
    if not found:
        sub = [p for p in folder.iterdir() if p.name.lower() == "assembly-files" and p.is_dir()]
        if sub:
            found, where = _lp_files(sub[0]), sub[0]
    return found, where


def capture_file_in(folder: Path) -> Path:
    """The capture file a folder stands for: its ``capture.json``, else its one .lp file, else the one
    .lp of its ``assembly-files/`` (an RTIBuilder project folder)."""
    found, where = capture_files(folder)
    if len(found) == 1:
        return found[0]
    if found:
        names = ", ".join(p.name for p in found)
        raise CaptureError(f"{where}: {len(found)} .lp files ({names}); give the one to use")
    raise CaptureError(
        f"{folder}: no capture.json or .lp file here or in assembly-files/; give the capture file, or, if this "
        f"folder holds the photos, the dome's light file with --lights LIGHTS.lp"
    )


def read_spec(path: str | Path, lights: str | Path | None = None) -> CaptureSpec:
    """Parse a capture: ``capture.json``, a ``.lp`` file, or a folder standing for one
    (:func:`capture_file_in`); with ``lights`` (a light-only .lp), ``path`` is the folder of photos
    (:func:`photos_with_lights`)."""
    path = Path(path)
    if lights is not None:
        return photos_with_lights(path, lights)
    if path.is_dir():
        path = capture_file_in(path)
    if not path.is_file():
        raise CaptureError(f"{path}: capture file not found")
    if path.suffix.lower() == ".lp":
        return parse_lp(path)
    if path.suffix.lower() == ".json":
        return parse_manifest(path)
    raise CaptureError(f"{path}: unknown capture file type; give a capture.json or an RTI .lp file")


def capture_model_path(path: str | Path) -> Path:
    """The model file a capture is fitted to unless told otherwise, one whichever way the capture
    is named (its folder, its .lp, its capture.json): beside its .lp, named after it (``dirs.lp`` ->
    ``dirs.exr``); beside a ``capture.json``, named after its folder (``sponge/sponge.exr``); beside
    a folder of photos that holds no capture file (lights from spheres), named after it
    (``photos.exr`` next to ``photos/``, out of the photos).  A folder stands for its capture file
    (:func:`capture_file_in`: a CaptureError where it holds several .lp files)."""
    source = Path(path).resolve()
    if source.is_dir() and capture_files(source)[0]:
        source = capture_file_in(source)
    if source.is_dir():
        return source.with_name(f"{source.name}.exr")
    if source.suffix.lower() == ".lp":
        return source.with_suffix(".exr")
    return source.parent / f"{source.parent.name}.exr"
