"""The model file: one OpenEXR file of named channels (float32, or half floats) plus JSON metadata.

Channels are named per docs/ARCHITECTURE.md (``ptm.a0`` .. ``ptm.a5``, ``ptm.R/G/B``, ``cbm.shadow.a0`` ..,
``cbm.direct.alpha`` ..), so any EXR viewer shows each coefficient as an image.  The header
attribute ``cbm`` holds a JSON document: format, version, conventions, colour space, image size,
fit options and per-model fit errors.  Reading checks that document once, against
:data:`MODEL_META_SCHEMA` (a JSON Schema, :func:`check_schema`), and refuses channels holding
non-finite or absurd (beyond :data:`MAX_COEFFICIENT`) values.

:data:`TEXTURES` is the one table that maps channels to the packed RGBA32F textures the shaders
sample; the GPU loader and the shaders both follow it (``None`` marks an unused slot).

Longer than 500 lines on purpose: the file format in one place (channel names, texture packing,
metadata schema, reading and writing), the one module a reader of the format needs.
"""

from __future__ import annotations

import json
import math
import reprlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting.errors import CbmError, ModelFileError
from cbm.fitting.io.tiled import TiledReader, TiledWriter, write_tiled
from cbm.fitting.numerics.scratch import Scratch, release

# --------------------------------------------------------------------------------------------------
# JSON documents read from files (capture.json, the model's metadata): parsed safely, then checked
# once against a declared JSON Schema (jsonschema), with errors naming the file, the field and what
# was expected


def _finite(value) -> bool:
    """The ``"format": "finite"`` of the schemas: a number that is not NaN, infinite, or an integer
    too large for a float (10^400)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return True
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _format_checker():
    import jsonschema

    checker = jsonschema.FormatChecker(formats=())
    checker.checks("finite")(_finite)
    return checker


def parse_json(data: str | bytes, source, error: type[CbmError] = CbmError, what: str = "file") -> object:
    """``data`` as JSON, or ``error`` naming ``source``: not UTF-8, not JSON, nested too deep
    (Python's recursion limit), an integer of more digits than Python converts (4300)."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
    except UnicodeDecodeError as exc:
        raise error(f"{source}: not UTF-8 text (byte {exc.start}); save the {what} as UTF-8") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{source}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise error(f"{source}: not valid JSON for cbm: nested too deep") from None
    except ValueError as exc:  # Python's limit on the digits of an integer
        raise error(f"{source}: not valid JSON for cbm ({exc})") from None


def _shown(value) -> str:
    """``value`` for a message: JSON for a scalar, short either way."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**15:
        return f"an integer of {len(str(abs(value)))} digits"
    try:
        text = json.dumps(value)
    except (ValueError, TypeError, RecursionError):
        r = reprlib.Repr()
        r.maxlevel, r.maxstring, r.maxother, r.maxlist, r.maxdict = 2, 40, 40, 4, 4
        text = r.repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def field_path(parts) -> str:
    """``["lights", 2, "direction"]`` -> ``lights[2].direction``."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "the document"


def check_schema(doc: object, schema: dict, source, error: type[CbmError] = CbmError) -> None:
    """Raise ``error`` ``<source>: <field>: expected <what>, got <value>`` for the first place
    where ``doc`` breaks ``schema`` (a JSON Schema, draft 2020-12; ``"x-expected"`` of a field's
    schema says in words what it must be)."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema, format_checker=_format_checker())
    try:
        errors = list(validator.iter_errors(doc))
        # the first fault in the document's order (items by index), then jsonschema's pick inside it
        key = lambda e: [(0, p, "") if isinstance(p, int) else (1, 0, str(p)) for p in e.absolute_path]  # noqa: E731
        err = jsonschema.exceptions.best_match([min(errors, key=key)]) if errors else None
    except RecursionError:
        raise error(f"{source}: nested too deep to be a cbm file") from None
    if err is None:
        return
    where = field_path(err.absolute_path)
    if err.validator == "required":
        missing = next((k for k in err.validator_value if k not in err.instance), err.validator_value[0])
        raise error(f"{source}: {where}: {missing!r} is missing; it is required")
    expected = err.schema.get("x-expected") if isinstance(err.schema, dict) else None
    raise error(f"{source}: {where}: expected {expected or err.message}, got {_shown(err.instance)}")


def finite_number(expected: str = "a finite number", **bounds) -> dict:
    """The schema of a finite number (``bounds``: JSON Schema's minimum, exclusiveMaximum, ...)."""
    return {"type": "number", "format": "finite", "x-expected": expected, **bounds}


def number_list(n: int, expected: str) -> dict:
    """The schema of a list of ``n`` finite numbers."""
    return {
        "type": "array",
        "minItems": n,
        "maxItems": n,
        "items": finite_number(),
        "x-expected": expected,
    }


_SPACE = {"enum": ["linear", "display"], "x-expected": '"linear" or "display"'}
_TEXT = {"type": "string", "x-expected": "a string"}
_ERRORS = {"type": ["number", "null"], "x-expected": "a number"}

#: the metadata of a model file (the ``cbm`` header attribute) as far as this code reads it;
#: format and version are checked before it, with their own messages
MODEL_META_SCHEMA = {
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
        "cbm": {
            "type": "object",
            "x-expected": "an object of CBM settings",
            "properties": {
                "global_model": {"enum": ["gaussian", "biquadratic", "paraboloid"], "x-expected": "a global model"},
                "direct_model": {"enum": ["bilinear", "lambert"], "x-expected": '"bilinear" or "lambert"'},
                "shadow_softness": finite_number("a finite number above 0", exclusiveMinimum=0, maximum=1e6),
                "light_basis": _TEXT,
                "space": _SPACE,
                "variant": {"enum": ["hsh-lobe", "thesis"], "x-expected": '"hsh-lobe" or "thesis"'},
                "lobe_significance": finite_number("a finite number", minimum=0),
            },
        },
        **{m: {"type": "object", "x-expected": "an object", "properties": {"space": _SPACE}} for m in ("ptm", "rbf")},
        "hsh": {
            "type": "object",
            "x-expected": "an object",
            "properties": {"space": _SPACE, "max_zenith": finite_number("an angle in radians", minimum=0, maximum=4)},
        },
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

#: a PTM in LRGB form: one biquadratic of luminance, times a per-pixel RGB chroma
PTM_CHANNELS = tuple(f"ptm.a{i}" for i in range(6)) + ("ptm.R", "ptm.G", "ptm.B")
#: a PTM in RGB form (PTM_FORMAT_RGB): one biquadratic per colour channel, ``ptm.R.a0`` .. ``ptm.B.a5``
PTM_RGB_CHANNELS = tuple(f"ptm.{c}.a{i}" for c in "RGB" for i in range(6))
CBM_CHANNELS = (
    tuple(f"cbm.shadow.a{i}" for i in range(6))
    + ("cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma")
    + ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")
    + tuple(f"cbm.global.{c}" for c in "abcdek")
    + tuple(f"cbm.direct.{c}" for c in "RGB")
    + tuple(f"cbm.global.{c}" for c in "RGB")
    + tuple(f"cbm.spec.{c}" for c in "RGB")
)
#: the default CBM (``hsh-lobe``, :mod:`cbm.fitting.models.cbm.lobe`): the direct term's 16 HSH terms
#: ``cbm.direct.c0`` .., the lobe (eta, centre, width), and the direct, global and specular colours;
#: no shadow classifier and no global shape (its global term is a constant)
CBM_LOBE_TERMS = 16
CBM_LOBE_CHANNELS = (
    tuple(f"cbm.direct.c{i}" for i in range(CBM_LOBE_TERMS))
    + ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")
    + tuple(f"cbm.direct.{c}" for c in "RGB")
    + tuple(f"cbm.global.{c}" for c in "RGB")
    + tuple(f"cbm.spec.{c}" for c in "RGB")
)
#: the CBM's variants and their channels (``cbm fit --cbm-variant``)
CBM_VARIANT_CHANNELS = {"hsh-lobe": CBM_LOBE_CHANNELS, "thesis": CBM_CHANNELS}
#: HSH (hemispherical harmonics), one set of terms per colour channel: ``hsh.R.c0`` .. ``hsh.B.c15``;
#: a file holds the first 4, 9 or 16 terms of each (order 1, 2 or 3)
HSH_TERM_COUNTS = (4, 9, 16)


def hsh_channels(terms: int) -> tuple[str, ...]:
    """The channels of an HSH of ``terms`` terms per colour: R's terms, then G's, then B's."""
    return tuple(f"hsh.{c}.c{i}" for c in "RGB" for i in range(terms))


def hsh_lrgb_channels(terms: int) -> tuple[str, ...]:
    """The channels of an HSH in LRGB form: the luminance's terms ``hsh.L.c0`` .., then the chroma
    ``hsh.R``, ``hsh.G``, ``hsh.B``; it renders as the RGB form with terms ``chroma_c * L_i``."""
    return tuple(f"hsh.L.c{i}" for i in range(terms)) + ("hsh.R", "hsh.G", "hsh.B")


#: RBF (a PCA of the samples, interpolated over the lights): per pixel the coefficients ``rbf.c0`` ..
#: of at most this many components; the shared basis is in the metadata (``meta["rbf"]``)
RBF_MAX_PLANES = 48


#: model -> ordered (texture name, 4 channel names or None); the shaders' sampler order
TEXTURES: dict[str, tuple[tuple[str, tuple[str | None, ...]], ...]] = {
    "ptm": (
        ("ptm_coef0", ("ptm.a0", "ptm.a1", "ptm.a2", "ptm.a3")),
        ("ptm_coef1", ("ptm.a4", "ptm.a5", None, None)),
        ("ptm_rgb", ("ptm.R", "ptm.G", "ptm.B", None)),
        # the RGB form: each colour's six coefficients in two textures (a PTM has one form or the other)
        *(
            (
                f"ptm_{c}{k}",
                tuple(f"ptm.{c}.a{i}" for i in range(4 * k, 4 * k + 4))
                if k == 0
                else (f"ptm.{c}.a4", f"ptm.{c}.a5", None, None),
            )
            for c in "RGB"
            for k in range(2)
        ),
    ),
    "cbm": (
        ("cbm_shadow0", ("cbm.shadow.a0", "cbm.shadow.a1", "cbm.shadow.a2", "cbm.shadow.a3")),
        ("cbm_shadow1", ("cbm.shadow.a4", "cbm.shadow.a5", None, None)),
        ("cbm_direct", ("cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma", None)),
        # the hsh-lobe variant's direct term: four terms a texture (a file has one direct form)
        *((f"cbm_direct_hsh{k}", tuple(f"cbm.direct.c{4 * k + i}" for i in range(4))) for k in range(4)),
        ("cbm_spec", ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")),
        ("cbm_global0", ("cbm.global.a", "cbm.global.b", "cbm.global.c", "cbm.global.d")),
        ("cbm_global1", ("cbm.global.e", "cbm.global.k", None, None)),
        ("cbm_direct_rgb", ("cbm.direct.R", "cbm.direct.G", "cbm.direct.B", None)),
        ("cbm_global_rgb", ("cbm.global.R", "cbm.global.G", "cbm.global.B", None)),
        ("cbm_spec_rgb", ("cbm.spec.R", "cbm.spec.G", "cbm.spec.B", None)),
    ),
    # four components a texture; the basis they weight is uploaded from the metadata (viewer/textures.py)
    "rbf": tuple((f"rbf_c{k}", tuple(f"rbf.c{4 * k + i}" for i in range(4))) for k in range(RBF_MAX_PLANES // 4)),
    # four terms of one colour a texture; a file with fewer than 16 terms leaves the rest out (zero)
    "hsh": tuple((f"hsh_{c}{k}", tuple(f"hsh.{c}.c{4 * k + i}" for i in range(4))) for c in "RGB" for k in range(4)),
}


@dataclass
class Model:
    """A fitted model file in memory: (H, W) float32 channels by name, and the metadata."""

    channels: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
    path: Path | None = None

    @classmethod
    def imported(cls, channels: dict[str, np.ndarray], meta: dict, source: str | Path | None) -> Model:
        """A model of coefficients imported from another format's file ``source``: each plane made
        float32 and C-contiguous, as the textures upload it."""
        planes = {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}
        return cls(planes, meta, Path(source) if source is not None else None)

    @property
    def models(self) -> list[str]:
        held = ["ptm"] if self.ptm_form else []
        if self.cbm_variant:
            held.append("cbm")
        if self.hsh_terms:
            held.append("hsh")
        if self.rbf_planes:
            held.append("rbf")
        return held

    @property
    def cbm_variant(self) -> str | None:
        """The CBM variant this model holds ("hsh-lobe", "thesis"), None for no CBM: the one its
        metadata names (none: the thesis's) when its channels are all there, else the one whose are."""
        held = [v for v, names in CBM_VARIANT_CHANNELS.items() if all(n in self.channels for n in names)]
        settings = self.meta.get("cbm")
        named = settings.get("variant", "thesis") if isinstance(settings, dict) else "thesis"
        return named if named in held else next(iter(held), None)

    @property
    def rbf_planes(self) -> int:
        """Components of the RBF this model holds (its channels ``rbf.c0`` .. and ``meta["rbf"]``), 0 for none."""
        if "rbf" not in self.meta:
            return 0
        n = 0
        while f"rbf.c{n}" in self.channels:
            n += 1
        return n

    @property
    def ptm_form(self) -> str | None:
        """ "lrgb" (luminance times chroma), "rgb" (a polynomial per colour), or None for no PTM."""
        if all(c in self.channels for c in PTM_CHANNELS):
            return "lrgb"
        return "rgb" if all(c in self.channels for c in PTM_RGB_CHANNELS) else None

    @property
    def hsh_form(self) -> str | None:
        """ "rgb" (terms per colour), "lrgb" (luminance terms times chroma), or None for no HSH."""
        if any(all(c in self.channels for c in hsh_channels(n)) for n in HSH_TERM_COUNTS):
            return "rgb"
        if any(all(c in self.channels for c in hsh_lrgb_channels(n)) for n in HSH_TERM_COUNTS):
            return "lrgb"
        return None

    @property
    def hsh_terms(self) -> int:
        """Terms per colour of the HSH this model holds (4, 9 or 16), 0 for none."""
        names = {"rgb": hsh_channels, "lrgb": hsh_lrgb_channels}.get(self.hsh_form)
        return 0 if names is None else max(n for n in HSH_TERM_COUNTS if all(c in self.channels for c in names(n)))

    def provides(self, name: str) -> bool:
        """True if channel ``name`` is stored, or follows from those stored (an LRGB HSH's RGB terms)."""
        return name in self.channels or self._lrgb_hsh_term(name) is not None

    def channel(self, name: str) -> np.ndarray:
        """Channel ``name``, stored or (an LRGB HSH's ``hsh.R.c3`` = ``hsh.R * hsh.L.c3``) derived."""
        if name in self.channels:
            return self.channels[name]
        parts = self._lrgb_hsh_term(name)
        if parts is None:
            raise KeyError(name)
        return self.channels[parts[0]] * self.channels[parts[1]]

    def _lrgb_hsh_term(self, name: str) -> tuple[str, str] | None:
        p = name.split(".")
        if len(p) == 3 and p[0] == "hsh" and p[1] in "RGB" and f"hsh.L.{p[2]}" in self.channels:
            if f"hsh.{p[1]}" in self.channels:
                return f"hsh.{p[1]}", f"hsh.L.{p[2]}"
        return None

    @property
    def shape(self) -> tuple[int, int]:
        return next(iter(self.channels.values())).shape

    @property
    def color_space(self) -> str:
        return self.meta.get("color_space", "srgb")

    @property
    def from_other_tool(self) -> bool:
        """True for a model read from another tool's file (.ptm, .rti, a relight folder): it holds
        that file's one model and cannot be refitted from it."""
        return any(k in self.meta for k in ("ptm_file", "rti_file", "relight"))

    def require(self, model: str) -> None:
        """A CbmError unless this holds ``model``, saying what it holds and what to do: ask for a
        model it has (another tool's file) or refit with ``model`` (a fitted model file)."""
        if model not in self.models:
            where = self.path or "model"
            held = ", ".join(self.models) or "none"
            if self.from_other_tool and self.models:
                todo = f"give --model {self.models[0]}, or leave --model out for the file's own"
            else:
                todo = f"refit with cbm fit --models {model}"
            raise CbmError(f"{where}: has no {model.upper()} coefficients (it holds: {held}); {todo}")

    def stack(self, names) -> np.ndarray:
        """Channels ``names`` stacked on the last axis: (H, W, len(names))."""
        return np.stack([self.channels[n] for n in names], axis=-1)

    def texture(self, name: str, model: str) -> np.ndarray:
        """The packed (H, W, 4) float32 texture ``name`` of ``model`` per :data:`TEXTURES`."""
        slots = dict(TEXTURES[model])[name]
        h, w = self.shape
        out = np.zeros((h, w, 4), np.float32)
        for i, ch in enumerate(slots):
            if ch is not None and self.provides(ch):  # absent: a higher HSH term, zero
                out[..., i] = self.channel(ch)
        return out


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
) -> TiledWriter:
    """A model file written band by band (:class:`~cbm.fitting.io.tiled.TiledWriter`: ``write``
    every channel's rows in ``dtypes``' order, then ``close``), for channels that are never whole
    in one place (the parts of a capture fitted in row bands); ``dtypes`` by channel name, as
    :func:`storage_dtype` of each channel's values."""
    models = Model({n: np.zeros((1, 1), np.float32) for n in dtypes}, meta).models
    attributes = file_attributes(meta, models, width, height, precision)
    bits = PRECISIONS[precision][1]
    return TiledWriter(path, width, height, list(dtypes), list(dtypes.values()), attributes, scratch, bits)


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
    """The packed textures (:data:`TEXTURES`) a model of these channels uploads."""
    names = set(names)
    return sum(1 for entries in TEXTURES.values() for _, slots in entries if any(c in names for c in slots if c))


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
            f"{model.path}: holds neither a complete PTM nor a complete CBM channel set; the file is damaged, refit it"
        )
    return model


def _checked_meta(path: Path, raw) -> dict:
    """The cbm metadata of the model file ``path`` from its header attribute ``raw``, checked: ours,
    of a version this code reads, of :data:`MODEL_META_SCHEMA` (a ModelFileError says what is wrong)."""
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
    check_schema(meta, MODEL_META_SCHEMA, f"{path}: metadata", ModelFileError)
    return meta
