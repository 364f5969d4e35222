"""The models a fit can make, each declared once, in its own module, as a :class:`ModelKind`: how
it is fitted, how many channels and working floats a pixel it needs, whether it fits in row bands,
whether it runs compiled kernels, the values it is fitted to by default.  The pipeline
(:func:`cbm.fitting.jobs.pipeline.fit_capture`), the memory plan (:mod:`cbm.fitting.jobs.memory`) and the
row-band fits (:mod:`cbm.fitting.jobs.parts`) read this registry and name no model.

A model module declares its kind with :func:`register` at import; :func:`kinds` imports the
built-in ones (:data:`BUILTIN`) first, in the order the models are listed everywhere.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from cbm.fitting.core.errors import CbmError

if TYPE_CHECKING:
    import numpy as np

    from cbm.fitting.capture.capture import Capture
    from cbm.fitting.models.settings import FitOptions
#: the built-in models, in the order they are listed everywhere (views.MODELS), and their modules
BUILTIN = {
    "ptm": "cbm.fitting.models.ptm",
    "hsh": "cbm.fitting.models.hsh",
    "rbf": "cbm.fitting.models.rbf",
    "cbm": "cbm.fitting.models.cbm",
}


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


@dataclass(frozen=True)
class ModelKind:
    """One model, as the fit and its plans see it.

    fit(capture, options, space, band) : the model fitted (``space``: the values it is fitted to,
    None where the model's options choose, ``band``: a part of a bigger capture or None);
    channels(options) : the model file's channels a pixel;  work_floats(options, n_lights) : floats
    a pixel the fit holds beside them;  work_bytes(options) : what its fit needs beyond the
    common working memory;  in_parts : whether it fits in row bands as it fits whole;
    compiled : whether its fit runs compiled (numba) kernels;  default_space : the values it is
    fitted to unless ``--space`` says (None: its options say, as the CBM's variant does)."""

    name: str
    fit: Callable[[Capture, FitOptions, str | None, Any], Fitted]
    channels: Callable[[FitOptions], int]
    work_floats: Callable[[FitOptions, int], float] = lambda options, n_lights: 0.0
    work_bytes: Callable[[FitOptions], int] = lambda options: 0
    in_parts: bool = True
    compiled: bool = False
    #: the stored (display) values, as RTI tools fit them: measured better at held-out lights than
    #: linear radiance for PTM, HSH and RBF (docs/results.md, "Fit space")
    default_space: str | None = "display"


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


def kind(name: str) -> ModelKind:
    """The model ``name``; a CbmError lists the models there are."""
    known = kinds()
    if name not in known:
        raise CbmError(f"--models: unknown model {name}; choose from {', '.join(known)}")
    return known[name]
