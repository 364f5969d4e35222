"""The model file: one OpenEXR file of named channels (float32, or half floats) plus JSON metadata.

Channels are named per docs/ARCHITECTURE.md (``ptm.a0`` .. ``ptm.a5``, ``ptm.R/G/B``, ``cbm.shadow.a0`` ..,
``cbm.direct.alpha`` ..), so any EXR viewer shows each coefficient as an image; which models a file
holds, and their channels' packing into textures, each model's kind says
(:mod:`cbm.fitting.models.registry`).  The header
attribute ``cbm`` holds a JSON document: format, version, conventions, colour space, image size,
fit options and per-model fit errors.  Reading checks that document once, against
:func:`model_meta_schema` (a JSON Schema, :func:`check_schema`), and refuses channels holding
non-finite or absurd (beyond :data:`MAX_COEFFICIENT`) values.

"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.core.documents import check_schema, number_list
from cbm.fitting.core.errors import CbmError, ModelFileError
from cbm.fitting.formats.exr.tiled import TiledReader, TiledWriter, write_tiled
from cbm.fitting.models import registry
from cbm.fitting.models.model import Model, textures
from cbm.fitting.numerics.scratch import Scratch, release

_TEXT = {"type": "string", "x-expected": "a string"}
_ERRORS = {"type": ["number", "null"], "x-expected": "a number"}

#: the metadata of a model file (the ``cbm`` header attribute) as far as this code reads it, but for
#: each model's own section (its kind's ``schema``, :func:`model_meta_schema`); format and version
#: are checked before it, with their own messages
_META_SCHEMA = {
    "type": "object",
    "x-expected": "a JSON object",
    "properties": {
        "version": {"type": "integer", "x-expected": "a whole number"},  # true == 1 in Python
        "color_space": {"enum": ["srgb", "linear"], "x-expected": '"srgb" or "linear"'},
        "width": {"type": "integer", "minimum": 1, "x-expected": "a positive whole number"},
        "height": {"type": "integer", "minimum": 1, "x-expected": "a positive whole number"},
        "models": {"type": "array", "items": _TEXT, "x-expected": "a list of model names"},
        "source": {"type": ["string", "null"], "x-expected": "a string or null"},
        "conventions": {"type": "object", "x-expected": "an object"},
        "fit": {"type": "object", "x-expected": "an object"},
        "scale": {"type": ["number", "null"], "format": "finite", "x-expected": "a number or null"},
        "ptm_file": {
            "type": "object",
            "x-expected": "an object describing the imported .ptm",
            "required": ["format", "version"],
            "properties": {
                "format": _TEXT,
                "version": _TEXT,
                "scale": number_list(6, "6 finite numbers (the .ptm's scales)"),
                "bias": number_list(6, "6 finite numbers (the .ptm's biases)"),
            },
        },
        "relight": {
            "type": "object",
            "x-expected": "an object describing the imported relight folder",
            "properties": {
                "type": _TEXT,
                "colorspace": _TEXT,
                "nplanes": {"type": "integer", "x-expected": "an integer"},
            },
        },
        "lights": {
            "type": "array",
            "items": number_list(3, "3 finite numbers (a light direction)"),
            "x-expected": "a list of light directions",
        },
        "errors": {
            "type": "object",
            "x-expected": "an object of fit errors by model",
            "additionalProperties": {
                "anyOf": [_ERRORS, {"type": "object", "additionalProperties": _ERRORS}],
                "x-expected": "an object of numbers (the errors of one model)",
            },
        },
        "rbf_space": _TEXT,
        "hsh_space": _TEXT,
        "ptm_space": _TEXT,
    },
}


def model_meta_schema() -> dict:
    """The JSON Schema of a model file's metadata: the common fields and each model's section."""
    sections = {name: kind.schema for name, kind in registry.kinds().items()}
    return {**_META_SCHEMA, "properties": {**_META_SCHEMA["properties"], **sections}}


#: largest magnitude of a stored coefficient: beyond it renders overflow float32 (3.4e38)
MAX_COEFFICIENT = 1e30

FORMAT = "cbm-model"
VERSION = 1
META_ATTRIBUTE = "cbm"

CONVENTIONS = {
    "light": "unit vector toward the light; x image right, y image top, z toward the camera",
    "lu_lv": "x, y of the light's unit vector",
    "rows": "row 0 is the top of the image",
    "values": "linear radiance; rendering at a captured light reproduces that photo",
}

#: how channels are stored: (type, significant bits kept, None: all of the type's).  float32; half
#: floats (float16: 11 bits, 3 significant digits, half the bytes); compact: every value rounded to
#: 9 significant bits (a relative error of at most 2^-9) in half floats, whose zeroed low bits ZIP
#: stores almost free
PRECISIONS = {"float32": (np.float32, None), "half": (np.float16, None), "compact": (np.float16, 9)}
#: what ``cbm fit`` writes unless told: compact renders the held-out lights of the simulated
#: surfaces and the icon as float32 does (RMSE equal to 0.001 levels; every render within 1.3
#: levels of float32's, 0.18 RMS) from files 3.0-3.4x smaller, 15-18% smaller than half's
#: (docs/results.md)
DEFAULT_PRECISION = "compact"
#: the largest magnitude a half float holds (65504) with room for rounding: a channel with larger
#: values is stored as float32 whatever the precision asked
HALF_LIMIT = 65000.0


def storage_dtype(arr: np.ndarray, precision: str) -> type:
    """The type a channel is stored in: ``precision``'s, unless half is asked and its values would
    overflow a half float (a pixel's coefficient of 1e5 would read back as inf).  Read in bands: a
    memory-mapped channel's pages are handed back as it goes."""
    dtype, _ = PRECISIONS[precision]
    if dtype == np.float16:
        for r0 in range(0, arr.shape[0], 512):
            band = arr[r0 : r0 + 512]
            big = band.size and not np.abs(band).max() <= HALF_LIMIT
            release(arr, r0, r0 + band.shape[0])
            if big:
                return np.float32
    return dtype


def file_attributes(meta: dict, models: list[str], width: int, height: int, precision: str) -> dict[str, str]:
    """The header attributes of a model file: its metadata gains format, version, conventions,
    size, the models held and the precision it was written in."""
    full = {
        "format": FORMAT,
        "version": VERSION,
        "conventions": CONVENTIONS,
        "width": width,
        "height": height,
        "models": models,
        **meta,
    }
    full["format"], full["version"], full["precision"] = FORMAT, VERSION, precision
    return {META_ATTRIBUTE: json.dumps(full, sort_keys=True)}


def write_model(
    path: str | Path,
    model: Model,
    precision: str = DEFAULT_PRECISION,
    scratch: Scratch | None = None,
    replace: bool = True,
) -> None:
    """Write ``model`` atomically, channels in ``precision`` (:data:`PRECISIONS`; per channel,
    :func:`storage_dtype`); metadata as :func:`file_attributes`.  Reading gives float32 whatever
    the precision.  ``scratch`` makes the writer's copy of the first MIP level (a quarter of the
    pixels; default: in memory).  With ``replace`` False a file already at ``path`` stays and a
    CbmError says so."""
    if not model.channels:
        raise ValueError("a model file needs at least one channel")
    h, w = model.shape
    for name, arr in model.channels.items():
        if arr.shape != (h, w):
            raise ValueError(f"channel {name} is {arr.shape}, expected {(h, w)}")
    dtypes = {name: storage_dtype(arr, precision) for name, arr in model.channels.items()}
    attributes = file_attributes(model.meta, model.models, w, h, precision)
    write_tiled(path, model.channels, attributes, dtypes, scratch, PRECISIONS[precision][1], replace)


def model_writer(
    path: str | Path,
    width: int,
    height: int,
    meta: dict,
    dtypes: dict,
    precision: str = DEFAULT_PRECISION,
    scratch: Scratch | None = None,
    replace: bool = True,
    room: int = 0,
) -> TiledWriter:
    """A model file written band by band (:class:`~cbm.fitting.formats.exr.tiled.TiledWriter`: ``write``
    every channel's rows in ``dtypes``' order, then ``close``), for channels that are never whole
    in one place (the parts of a capture fitted in row bands); ``dtypes`` by channel name, as
    :func:`storage_dtype` of each channel's values.  ``room``: bytes the metadata may grow by when
    the writer's ``close`` is given its final form (:func:`writer_attributes`)."""
    attributes = writer_attributes(meta, dtypes, width, height, precision)
    bits = PRECISIONS[precision][1]
    return TiledWriter(
        path, width, height, list(dtypes), list(dtypes.values()), attributes, scratch, bits, replace, room
    )


def writer_attributes(meta: dict, dtypes: dict, width: int, height: int, precision: str) -> dict[str, str]:
    """The header attributes of a :func:`model_writer`'s file of ``dtypes``' channels and metadata
    ``meta``: as it starts, and as it became while its bands were written (its training errors),
    for the writer's ``close``."""
    models = Model({n: np.zeros((1, 1), np.float32) for n in dtypes}, meta).models
    return file_attributes(meta, models, width, height, precision)


def check_coefficients(model: Model, where) -> None:
    """A ModelFileError naming ``where``, the channel and the pixel unless every coefficient is
    finite and at most :data:`MAX_COEFFICIENT` in size (read files, and RTI files imported)."""
    for name, arr in model.channels.items():
        bad = ~(np.abs(arr) <= MAX_COEFFICIENT)  # NaN compares False: caught too
        if bad.any():
            y, x = (int(i) for i in np.argwhere(bad)[0])
            raise ModelFileError(
                f"{where}: channel {name} holds {arr[y, x]} at pixel ({x}, {y}) (row 0 the top); coefficients must "
                f"be finite and at most {MAX_COEFFICIENT:g} in size — the file is damaged"
            )


@dataclass(frozen=True)
class Region:
    """Which part of a model file to read: a crop ``(x, y, w, h)`` in full-resolution pixels (x right,
    y down from the top-left corner; None: all of it) at MIP ``level`` (0: full resolution; each
    level halves the size).  The crop is scaled to the level and clipped to the image."""

    crop: tuple[int, int, int, int] | None = None
    level: int = 0

    def window(self, width: int, height: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """(rows, cols) to read at this level, whose size is ``width`` x ``height``."""
        if self.crop is None:
            return (0, height), (0, width)
        x, y, w, h = self.crop
        f = 2**self.level
        x0, y0 = max(0, x // f), max(0, y // f)
        x1, y1 = min(width, -(-(x + w) // f)), min(height, -(-(y + h) // f))
        if x1 <= x0 or y1 <= y0:
            raise CbmError(f"--crop {x},{y},{w},{h}: outside the model ({width * f}x{height * f} pixels)")
        return (y0, y1), (x0, x1)


def level_for(full: tuple[int, int], wanted: tuple[int, int], levels: int) -> int:
    """The smallest MIP level of a ``full`` (w, h) image still at least ``wanted`` (w, h) in size."""
    level = 0
    while level + 1 < levels and all(f // 2 ** (level + 1) >= n for f, n in zip(full, wanted)):
        level += 1
    return level


#: bytes a texel of a packed texture takes on the GPU (RGBA32F)
TEXEL_BYTES = 16


def texture_bytes(texels: int, textures: int) -> int:
    """GPU memory of ``textures`` packed textures of ``texels`` texels each."""
    return texels * textures * TEXEL_BYTES


def texture_count(names) -> int:
    """The packed textures (each model's kind's ``textures``) a model of these channels uploads."""
    names = set(names)
    return sum(1 for entries in textures().values() for _, slots in entries if any(c in names for c in slots if c))


def level_within(path: str | Path, budget_bytes: int, max_side: int | None = None) -> tuple[int, int, int]:
    """(level, width, height) of the finest MIP level of the model file whose packed textures fit
    ``budget_bytes`` of GPU memory and, if given, ``max_side`` pixels a side (the GL's texture
    limit); the coarsest level if none does."""
    with TiledReader(path) as reader:
        textures = texture_count(reader.names)
        for level in range(reader.levels):
            w, h = reader.size(level)
            fits = texture_bytes(w * h, textures) <= budget_bytes
            if fits and (max_side is None or max(w, h) <= max_side):
                return level, w, h
        return reader.levels - 1, *reader.size(reader.levels - 1)


def read_model(path: str | Path, region: Region | None = None) -> Model:
    """Read a model file, checking that it is ours and of a version this code reads; ``region``
    reads only the tiles of a crop or a smaller MIP level (its metadata then says which:
    ``meta["region"]``)."""
    path = Path(path)
    try:
        with TiledReader(path) as reader:
            raw = reader.attribute(META_ATTRIBUTE)
            channels: dict[str, np.ndarray] = {}
            if raw is not None and (region is None or region == Region()):
                channels = reader.channels()
            elif raw is not None:
                if region.level >= reader.levels:
                    raise CbmError(f"--level {region.level}: {path} has levels 0 to {reader.levels - 1}")
                rows, cols = region.window(*reader.size(region.level))
                data = reader.read(region.level, rows, cols)
                channels = {n: np.ascontiguousarray(data[..., i]) for i, n in enumerate(reader.names)}
    except CbmError as exc:
        raise ModelFileError(str(exc)) from None
    meta = _checked_meta(path, raw)
    if region is not None and region != Region():
        h, w = next(iter(channels.values())).shape
        meta["region"] = {"level": region.level, "crop": list(region.crop) if region.crop else None, "size": [w, h]}
    model = Model({k: v.astype(np.float32, copy=False) for k, v in channels.items()}, meta, path)
    check_coefficients(model, path)
    return _holding_a_model(model)


def held_models(path: str | Path) -> list[str]:
    """The models a model file holds (``read_model(path).models``), from its header alone: its
    channel names and metadata, no pixel read."""
    path = Path(path)
    try:
        with TiledReader(path) as reader:
            names, raw = reader.names, reader.attribute(META_ATTRIBUTE)
    except CbmError as exc:
        raise ModelFileError(str(exc)) from None
    return _holding_a_model(
        Model({n: np.zeros((1, 1), np.float32) for n in names}, _checked_meta(path, raw), path)
    ).models


def _holding_a_model(model: Model) -> Model:
    """``model``, or a ModelFileError where its channels make no complete model."""
    if not model.models:
        raise ModelFileError(
            f"{model.path}: holds no model's complete channel set ({', '.join(registry.names())}); the file is "
            "damaged, refit it"
        )
    return model


def _checked_meta(path: Path, raw) -> dict:
    """The cbm metadata of the model file ``path`` from its header attribute ``raw``, checked: ours,
    of a version this code reads, of :func:`model_meta_schema` (a ModelFileError says what is wrong)."""
    if raw is None:
        raise ModelFileError(
            f"{path}: an OpenEXR file, but not a cbm model (no '{META_ATTRIBUTE}' metadata); make one with cbm fit"
        )
    if not isinstance(raw, (str, bytes)):
        raise ModelFileError(
            f"{path}: the '{META_ATTRIBUTE}' metadata is a {type(raw).__name__}, not JSON text; the file is damaged, "
            "refit it"
        )
    try:
        meta = json.loads(raw if isinstance(raw, str) else raw.decode())
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise ModelFileError(f"{path}: the cbm metadata is not valid JSON; the file is damaged, refit it") from None
    if not isinstance(meta, dict):
        raise ModelFileError(
            f"{path}: the cbm metadata is a JSON {type(meta).__name__}, not an object; the file is damaged, refit it"
        )
    if meta.get("format") != FORMAT:
        raise ModelFileError(f"{path}: metadata format is {meta.get('format')!r}, not {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise ModelFileError(
            f"{path}: model file version {meta.get('version')!r}; this cbm reads version {VERSION} — refit or "
            "upgrade cbm"
        )
    check_schema(meta, model_meta_schema(), f"{path}: metadata", ModelFileError)
    return meta
