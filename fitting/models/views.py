"""What a renderer can show: the model modes and the component views.

One definition for the numpy reference renderer, the GPU render core, the viewer and the command
line (whose choices are these values).
"""

from __future__ import annotations

from enum import Enum

#: the fitted models a model file can hold, by the names a user types
MODELS = ("ptm", "hsh", "rbf", "cbm")


class Mode(Enum):
    """What a frame shows: one model, both side by side, or a heat map of their difference."""

    CBM = "cbm"
    PTM = "ptm"
    SPLIT = "split"
    DIFF = "diff"
    HSH = "hsh"
    RBF = "rbf"

    @property
    def models(self) -> tuple[str, ...]:
        """The fitted models this mode reads."""
        single = {Mode.CBM: ("cbm",), Mode.PTM: ("ptm",), Mode.HSH: ("hsh",), Mode.RBF: ("rbf",)}
        return single.get(self, ("ptm", "cbm"))

    @property
    def components(self) -> tuple[Component | None, ...]:
        """Component views available: every CBM term; anything showing PTM has only normals; HSH none."""
        if self in (Mode.HSH, Mode.RBF):
            return (None,)
        return (None, *Component) if self is Mode.CBM else (None, Component.NORMALS)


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
