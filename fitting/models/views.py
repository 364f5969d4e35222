"""What a renderer can show: the model modes and the component views.

One definition for the numpy reference renderer, the GPU render core, the viewer and the command
line (whose choices are these values).
"""

from __future__ import annotations

from enum import Enum
from typing import Protocol

#: the fitted models a model file can hold, by the names a user types
MODELS = ("ptm", "hsh", "rbf", "cbm")


#: the pair split and diff compare unless told otherwise (left, right)
DEFAULT_PAIR = ("ptm", "cbm")

#: the order a file's own model is chosen in, best first: (model, CBM variant or None for any).
#: The default CBM, HSH, RBF, the thesis's CBM, PTM: their order of mean held-out PSNR on the
#: SynthRTI development sets (docs/results.md, "Bases" and "The default CBM").
OWN_MODEL_ORDER = (("cbm", "hsh-lobe"), ("hsh", None), ("rbf", None), ("cbm", None), ("ptm", None))


class HoldsModels(Protocol):
    """What :func:`own_model` reads of a model file (:class:`cbm.fitting.models.model.Model`)."""

    @property
    def models(self) -> list[str]: ...

    @property
    def cbm_variant(self) -> str | None: ...


def own_model(model: HoldsModels) -> str:
    """The model every command renders, exports and takes normals from, and the viewer shows, when
    none is asked for: the best ``model`` holds, in the order of :data:`OWN_MODEL_ORDER`."""
    for name, variant in OWN_MODEL_ORDER:
        if name in model.models and variant in (None, model.cbm_variant):
            return name
    raise ValueError(f"a model file holds one of {', '.join(MODELS)}; this one holds none")


class Mode(Enum):
    """What a frame shows: one model, two side by side (split), or a heat map of their difference
    (diff); which two is the view's ``pair``."""

    CBM = "cbm"
    PTM = "ptm"
    SPLIT = "split"
    DIFF = "diff"
    HSH = "hsh"
    RBF = "rbf"

    @property
    def compares(self) -> bool:
        """True for the modes that show two models (split, diff)."""
        return self in (Mode.SPLIT, Mode.DIFF)

    def models_of(self, pair: tuple[str, str] = DEFAULT_PAIR) -> tuple[str, ...]:
        """The fitted models this mode reads: its own, or ``pair`` for split and diff."""
        return tuple(pair) if self.compares else (self.value,)

    @property
    def models(self) -> tuple[str, ...]:
        """The fitted models this mode reads with the default pair."""
        return self.models_of()

    def components_of(self, pair: tuple[str, str] = DEFAULT_PAIR) -> tuple[Component | None, ...]:
        """Component views available: those every model shown has (CBM every term, the others
        normals)."""
        shown = [COMPONENTS[m] for m in self.models_of(pair)]
        return tuple(c for c in shown[0] if all(c in s for s in shown[1:]))

    @property
    def components(self) -> tuple[Component | None, ...]:
        return self.components_of()


def check_pair(pair) -> tuple[str, str]:
    """``pair`` as two different model names, or a ValueError saying what is wrong."""
    pair = tuple(pair)
    if len(pair) != 2 or pair[0] == pair[1] or not all(m in MODELS for m in pair):
        raise ValueError(f"compare two different models of {', '.join(MODELS)}, not {','.join(pair)}")
    return pair


class Component(Enum):
    """One term of the model instead of the full relit colour (``COMPONENT_<NAME>`` define)."""

    DIRECT = "direct"
    GLOBAL = "global"
    SHADOW = "shadow"
    SPECULAR = "specular"
    NORMALS = "normals"


def values(enum: type[Enum]) -> list[str]:
    """The names a user types for each member (command-line choices)."""
    return [m.value for m in enum]


#: the component views each model has
COMPONENTS: dict[str, tuple[Component | None, ...]] = {
    "cbm": (None, *Component),
    "ptm": (None, Component.NORMALS),
    "hsh": (None, Component.NORMALS),
    "rbf": (None, Component.NORMALS),
}
