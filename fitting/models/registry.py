"""The models a fit can make, each declared once, in its own module, as a :class:`ModelKind`:
everything the rest of the system asks of a model.  How it is fitted (whole, or in row bands), how
many channels and working floats a pixel it needs, the values it is fitted to by default; its
channels' packing into textures and its metadata's schema (the model file); whether a model file
holds it; its numpy render, components and normals (the reference renderer); its GLSL entry, the
#defines of a file's form and its uniforms (the render core); its name in the viewer and its rank
among the models a file holds.  The pipeline, the model file, the memory plan, the row-band fits,
the renderers, the viewer and the command line's choices read this registry and name no model.

A model module declares its kind with :func:`register` at import; :func:`kinds` imports the
built-in ones (:data:`BUILTIN`) first, in the order the models are listed everywhere.  Adding a
model is one module (its kind and fit), its shader include and its tests: docs/ARCHITECTURE.md,
"Adding a model".
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cbm.fitting.core.errors import CbmError

if TYPE_CHECKING:
    import numpy as np

    from cbm.fitting.capture.capture import Capture, CaptureSpec
    from cbm.fitting.core.lights import Light
    from cbm.fitting.models.model import Model
    from cbm.fitting.models.settings import FitOptions
    from cbm.fitting.models.views import Component

#: the built-in models, in the order they are listed everywhere, and their modules
BUILTIN = {
    "ptm": "cbm.fitting.models.ptm",
    "hsh": "cbm.fitting.models.hsh",
    "rbf": "cbm.fitting.models.rbf",
    "cbm": "cbm.fitting.models.cbm",
}

#: the schema of a metadata ``space``: the values a model was fitted to
SPACE_SCHEMA = {"enum": ["linear", "display"], "x-expected": '"linear" or "display"'}


def section_schema(**properties: dict) -> dict:
    """The JSON Schema of a model's metadata section: an object with its ``space`` and ``properties``."""
    return {"type": "object", "x-expected": "an object", "properties": {"space": SPACE_SCHEMA, **properties}}


#: a texture's name and the four channels it packs (None: an unused slot)
Texture = tuple[str, tuple["str | None", ...]]


@dataclass(frozen=True)
class Fitted:
    """What a model's fit gives the model file: its channels, its training RMSE (in its fit
    space), its own metadata section (``meta[name]``), what goes into ``meta["fit"][name]`` (None:
    nothing), and the CBM's calibration subsample (a part's share, :mod:`cbm.fitting.jobs.parts`)."""

    channels: dict[str, np.ndarray]
    rmse: float
    meta: dict = field(default_factory=dict)
    fit_meta: dict | None = None
    samples: Any = None


def _no_defines(model: Model) -> dict[str, object]:
    return {}


def _one_form() -> tuple[dict[str, object], ...]:
    return ({},)


def _no_uniforms(model: Model) -> dict[str, object]:
    return {}


@dataclass(frozen=True)
class Shader:
    """A model's GLSL side.  ``include``: its file in ``shaders/include/`` (or at ``source``, a file
    elsewhere), which declares its textures by ``#include "<name>_textures.glsl"`` and defines
    ``vec3 shade_<name>()``, the fragment's linear radiance under the frame's lights.

    defines(model) : the #defines of a file's form (a value of None: a flag), e.g. HSH's terms;
    forms() : every form, the default first (the compile-every-variant test builds each);
    uniforms(model) : the uniforms a file sets (its fit space, its shadow softness, ...);
    tables(model) : float tables from the metadata, uploaded as textures of their name (RBF's
    basis: (rows, columns, 3) arrays, read by texelFetch);
    per_light(model) : the function of the frame's light directions ((N, 3)) giving a table
    (rows, columns, 3) computed once a frame, for directional lights on the plane (texture
    ``<name>_lit``, define ``<NAME>_PRECOMPUTED``), None where the model has none."""

    include: str
    defines: Callable[[Model], dict[str, object]] = _no_defines
    forms: Callable[[], Iterable[dict[str, object]]] = _one_form
    uniforms: Callable[[Model], dict[str, object]] = _no_uniforms
    tables: Callable[[Model], dict[str, np.ndarray]] = lambda model: {}
    per_light: Callable[[Model], Callable[[np.ndarray], np.ndarray]] | None = None
    source: Path | None = None


@dataclass(frozen=True)
class PartRows:
    """A part of a fit in row bands, as a model's fit sees it: the whole image's rows from ``first``
    on are read, of an image ``height`` rows high; ``own`` = (a, b): the part's own rows among those
    read (the others its halo, read only to feed the filters of its own)."""

    first: int
    height: int
    own: tuple[int, int]


@dataclass(frozen=True)
class Assembled:
    """A model's parts put together (:class:`PartSteps` ``assemble``): its metadata section, its
    training RMSE, and per channel a function applied in place to each band of it as the model file
    is written."""

    meta: dict
    rmse: float
    adjust: dict[str, Callable[[np.ndarray], None]] = field(default_factory=dict)


@dataclass(frozen=True)
class PartSteps:
    """What a model fitted in row bands (:mod:`cbm.fitting.jobs.parts`) needs beyond its per-pixel
    fit, so that the parts make the model a whole fit makes; the defaults: nothing (PTM, HSH).

    halo(spec, options) : rows beyond a part's own its fit reads;  whole(spec, scale, options,
    shape) : its image-wide step, from the rows it samples alone (None: none);  part(options, step,
    rows) : (options, band) of a part's fit given that step (``band`` reaches its fit);
    assemble(samples, directions, meta, options) : the parts put together from their subsamples
    (each part's ``Fitted.samples``), an :class:`Assembled`, or None to pool the parts' errors;
    pooled(options) : whether ``assemble`` gives None (then each part can be written as it is
    fitted, :mod:`cbm.fitting.jobs.stream`)."""

    halo: Callable[[CaptureSpec, FitOptions], int] = lambda spec, options: 0
    whole: Callable[[CaptureSpec, float, FitOptions, tuple[int, int]], Any] = lambda spec, scale, options, shape: None
    part: Callable[[FitOptions, Any, PartRows], tuple[FitOptions, Any]] = lambda options, step, rows: (options, None)
    assemble: Callable[[list, np.ndarray, dict, FitOptions], Assembled | None] = (
        lambda samples, directions, meta, options: None
    )
    pooled: Callable[[FitOptions], bool] = lambda options: True


#: one light's (H, W, 3) linear render of a model, its intensity and colour included (zero for a
#: light at or below the surface)
LightShader = Callable[["Light"], "np.ndarray"]


@dataclass(frozen=True)
class ModelKind:
    """One model, as the whole system sees it.

    Fit.  fit(capture, options, space, band) : the model fitted (``space``: the values it is fitted
    to, None where the model's options choose, ``band``: a part of a bigger capture or None);
    channels(options) : the model file's channels a pixel;  work_floats(options, n_lights) : floats
    a pixel the fit holds beside them;  work_bytes(options) : what its fit needs beyond the
    common working memory;  in_parts : whether it fits in row bands as it fits whole, with
    ``parts`` (:class:`PartSteps`) for its image-wide steps;
    compiled : whether its fit runs compiled (numba) kernels;  default_space : the values it is
    fitted to unless ``--space`` says (None: its options say, as the CBM's variant does);
    chooses_space : whether, unless ``--space`` says, its space is the one that suits the capture
    (:mod:`cbm.fitting.models.fit_space`), ``default_space`` where leaving lights out cannot tell.

    File.  holds(model) : whether a model file's channels (and metadata) hold this model;
    textures : its channels packed four a texture, the shaders' sampler order;  schema : the JSON
    Schema of its metadata section ``meta[name]``.

    Render.  light(model, component) : its numpy render under one light (a :data:`LightShader`,
    its planes gathered once), the whole model or one ``component``;  at_lights(model) : a
    function of many lights giving one render each, where that is cheaper than one light at a time
    (None: light by light);  normals(model) : (H, W, 3) unit normals;  components : the component
    views it has (None: the whole model);  shader : its GLSL side (:class:`Shader`).

    Show.  label : its name in the viewer and in messages;  rank(model) : the order a file's own
    model is chosen in, lower first (the measured order of held-out quality, docs/results.md);
    describe(model) : a line on the file's form of it (``cbm info``, the viewer's model panel), or
    None."""

    name: str
    fit: Callable[[Capture, FitOptions, str | None, Any], Fitted]
    channels: Callable[[FitOptions], int]
    work_floats: Callable[[FitOptions, int], float] = lambda options, n_lights: 0.0
    work_bytes: Callable[[FitOptions], int] = lambda options: 0
    in_parts: bool = True
    parts: PartSteps = PartSteps()
    compiled: bool = False
    #: the stored (display) values, as RTI tools fit them: better at held-out lights than linear
    #: radiance for PTM, HSH and RBF on most captures (docs/results.md, "Fit space")
    default_space: str | None = "display"
    chooses_space: bool = False
    holds: Callable[[Model], bool] = lambda model: False
    textures: tuple[Texture, ...] = ()
    schema: dict = field(default_factory=section_schema)
    light: Callable[[Model, Component | None], LightShader] | None = None
    at_lights: Callable[[Model], Callable[[list[Light]], np.ndarray]] | None = None
    normals: Callable[[Model], np.ndarray] | None = None
    components: tuple = (None, "normals")
    shader: Shader | None = None
    label: str = ""
    rank: Callable[[Model], float] = lambda model: float("inf")
    describe: Callable[[Model], str | None] = lambda model: None

    @property
    def title(self) -> str:
        """Its label, or its name in capitals."""
        return self.label or self.name.upper()


_KINDS: dict[str, ModelKind] = {}


def register(kind: ModelKind) -> ModelKind:
    """Declare ``kind`` (a model module does, at import); returns it."""
    _KINDS[kind.name] = kind
    return kind


def kinds() -> dict[str, ModelKind]:
    """Every model declared, the built-in ones first in their order: name -> kind."""
    for module in BUILTIN.values():
        importlib.import_module(module)
    order = list(BUILTIN)
    return {n: _KINDS[n] for n in sorted(_KINDS, key=lambda n: order.index(n) if n in order else len(order))}


def names() -> tuple[str, ...]:
    """The names of every model declared, in their order (the command line's choices)."""
    return tuple(kinds())


def known(name: str) -> bool:
    """Whether ``name`` is a model: built in, or declared (without importing the built-in ones)."""
    return name in BUILTIN or name in _KINDS


def kind(name: str) -> ModelKind:
    """The model ``name``; a CbmError lists the models there are."""
    known_kinds = kinds()
    if name not in known_kinds:
        raise CbmError(f"--models: unknown model {name}; choose from {', '.join(known_kinds)}")
    return known_kinds[name]
