"""Open any model file the tools read, recognised by its content: a cbm model file (OpenEXR), an HP
.ptm, an HSH .rti, or a relight / OpenLIME web-format folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.exr.modelfile import Region, read_model
from cbm.fitting.models.model import Model

#: the first bytes of an OpenEXR file
EXR_MAGIC = b"\x76\x2f\x31\x01"
#: what each reader is, for messages
KINDS = "a cbm model file (OpenEXR), an HP .ptm, an HSH .rti, or a relight/OpenLIME folder (info.json)"


#: what a file whose content is not recognised is taken for, by its suffix: its reader then says
#: what is wrong with it (a damaged .ptm is best told so by the .ptm reader)
SUFFIX_KINDS = {".ptm": "ptm", ".rti": "rti", ".hsh": "rti", ".exr": "exr"}

#: the first bytes of the image and archive files people drop on a viewer by mistake, and their names
OTHER_MAGIC = (
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"II*\x00", "a TIFF image"),
    (b"MM\x00*", "a TIFF image"),
    (b"GIF8", "a GIF image"),
    (b"BM", "a BMP image"),
    (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive"),
)


def _holds_capture(folder: Path) -> bool:
    """A capture's folder, as ``cbm fit`` takes one (:func:`cbm.fitting.capture.files.capture_files`):
    a capture.json or .lp files in it, or in its assembly-files/ (an RTIBuilder project folder)."""
    from cbm.fitting.capture.files import capture_files

    try:
        return bool(capture_files(folder)[0])
    except OSError:
        return False


def is_capture(path: str | Path) -> bool:
    """A capture to fit rather than a model to open: an .lp, a capture.json, or a folder holding one
    (and no relight info.json)."""
    path = Path(path)
    if path.is_dir():
        return not (path / "info.json").is_file() and _holds_capture(path)
    return path.is_file() and (path.suffix.lower() == ".lp" or path.name.lower() == "capture.json")


def sniff(path: Path) -> str:
    """What ``path`` holds, by content: "exr", "ptm", "rti", "relight"; failing that by suffix
    (:data:`SUFFIX_KINDS`); a CbmError naming what it found otherwise."""
    if path.is_dir():
        if (path / "info.json").is_file():
            return "relight"
        if _holds_capture(path):
            raise CbmError(
                f"{path}: a capture, not a model: fit it first (cbm fit {path} -o model.exr), then open that"
            )
        raise CbmError(f"{path}: a folder without info.json; cbm opens {KINDS}")
    if not path.is_file():
        raise CbmError(f"{path}: file not found")
    if path.suffix.lower() == ".lp" or path.name.lower() == "capture.json":
        raise CbmError(f"{path}: a capture, not a model: fit it first (cbm fit {path} -o model.exr), then open that")
    with open(path, "rb") as f:
        head = f.read(64)
    if head.startswith(EXR_MAGIC):
        return "exr"
    if head.startswith(b"PTM_1."):
        return "ptm"
    if head.startswith(b"#HSH") or head.lstrip(b"#").startswith(b"HSH"):
        return "rti"
    if path.name == "info.json":
        return "relight"
    if path.suffix.lower() in SUFFIX_KINDS:
        return SUFFIX_KINDS[path.suffix.lower()]
    raise CbmError(f"{path}: {_what_it_is(head)}; cbm opens {KINDS}")


def _what_it_is(head: bytes) -> str:
    """Why a file starting with ``head`` is not opened, in words: what it is where it is a known
    kind (:data:`OTHER_MAGIC`; an image is taken for a photo of a capture), else its first bytes,
    as text where they are printable ASCII, else in hex (never raw bytes)."""
    kind = "a WebP image" if head.startswith(b"RIFF") and head[8:12] == b"WEBP" else None
    kind = kind or next((name for magic, name in OTHER_MAGIC if head.startswith(magic)), None)
    if kind is not None and kind.endswith("image"):
        return f"{kind}, not a model (to relight photos, open their capture's folder or .lp and fit it)"
    if kind is not None:
        return f"{kind}, not a model"
    first = head[:16]
    if first and all(32 <= b < 127 or b in b"\t\r\n" for b in first):
        return f"not a file cbm reads (it starts with '{first.decode('ascii').strip()}')"
    return f"not a file cbm reads (it starts with bytes {first.hex(' ')})"


def load_any_model(path: str | Path, region: Region | None = None) -> Model:
    """A model from any file or folder :func:`sniff` recognises (``.ptm``, ``.rti`` as display-space
    models that render as RTIViewer shows them, a relight folder as relight shows it); ``region``
    (a crop, a MIP level) reads only those tiles of a model file, and crops the others once read."""
    path = Path(path)
    kind = sniff(path)
    if kind in ("ptm", "rti", "relight") and region is not None and region != Region():
        return _cropped(load_any_model(path), region)
    if kind == "ptm":
        from cbm.fitting.formats.ptm.display_ptm import read_ptm_model

        return read_ptm_model(path)
    if kind == "rti":
        from cbm.fitting.formats.rti.display_rti import read_rti_model

        return read_rti_model(path)
    if kind == "relight":
        from cbm.fitting.formats.relight.display_relight import read_relight_model

        return read_relight_model(path)
    return read_model(path, region)


def _cropped(model: Model, region: Region) -> Model:
    """An RTI file's model cut to ``region`` (these formats have no MIP levels: level 0 only)."""
    if region.level:
        raise CbmError(f"--level {region.level}: {model.path} is an RTI file, which has full resolution only")
    h, w = model.shape
    (y0, y1), (x0, x1) = region.window(w, h)
    return Model({k: np.ascontiguousarray(v[y0:y1, x0:x1]) for k, v in model.channels.items()}, model.meta, model.path)
