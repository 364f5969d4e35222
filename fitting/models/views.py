"""What a renderer can show: the model modes and the component views.

One definition for the numpy reference renderer, the GPU render core, the viewer and the command
line (whose choices are these values).  The models come from the registry
(:mod:`cbm.fitting.models.registry`); this module names none but the pair compared by default.
"""

from __future__ import annotations

from enum import Enum
from typing import Protocol

from cbm.fitting.models import registry

#: the pair split and diff compare unless told otherwise (left, right)
DEFAULT_PAIR = ("ptm", "cbm")

#: the modes that show two models: the pair side by side, or a heat map of their difference
COMPARES = ("split", "diff")


def models() -> tuple[str, ...]:
    """The fitted models a model file can hold, by the names a user types (the registry's)."""
    return registry.names()


class HoldsModels(Protocol):
    """What :func:`own_model` reads of a model file (:class:`cbm.fitting.models.model.Model`)."""

    @property
    def models(self) -> list[str]: ...


def own_model(model: HoldsModels) -> str:
    """The model every command renders, exports and takes normals from, and the viewer shows, when
    none is asked for: the best ``model`` holds, by each kind's rank (lowest first)."""
    held = model.models
    if not held:
        raise ValueError(f"a model file holds one of {', '.join(models())}; this one holds none")
    return min(held, key=lambda name: registry.kind(name).rank(model))


class Mode:
    """What a frame shows: one model (its name), two side by side (split), or a heat map of their
    difference (diff); which two is the view's ``pair``.  One object per name (``Mode("cbm") is
    Mode.CBM``); ``Mode.all()`` lists them in the viewer's order."""

    _made: dict[str, Mode] = {}
    CBM: Mode
    PTM: Mode
    HSH: Mode
    RBF: Mode
    SPLIT: Mode
    DIFF: Mode

    def __new__(cls, value: str | Mode) -> Mode:
        if isinstance(value, Mode):
            return value
        made = cls._made.get(value)
        if made is None:
            if value not in COMPARES and not (isinstance(value, str) and registry.known(value)):
                raise ValueError(f"{value!r} is not a mode; choose from {', '.join(m.value for m in cls.all())}")
            made = super().__new__(cls)
            made._value = value
            cls._made[value] = made
        return made

    def __reduce__(self):
        return Mode, (self._value,)

    def __repr__(self) -> str:
        return f"Mode({self._value!r})"

    @property
    def value(self) -> str:
        return self._value

    @property
    def name(self) -> str:
        return self._value.upper().replace("-", "_")

    @classmethod
    def all(cls) -> list[Mode]:
        """Every mode in the viewer's order (its keys 1, 2, ...): the default pair's models (the
        CBM, then the PTM), split and diff, then the other models in the registry's order."""
        first = [*reversed(DEFAULT_PAIR), *COMPARES]
        return [cls(v) for v in first] + [cls(m) for m in models() if m not in first]

    @property
    def compares(self) -> bool:
        """True for the modes that show two models (split, diff)."""
        return self._value in COMPARES

    @property
    def label(self) -> str:
        """Its name on screen: the model's label, or Split / Diff."""
        return self._value.capitalize() if self.compares else registry.kind(self._value).title

    def models_of(self, pair: tuple[str, str] = DEFAULT_PAIR) -> tuple[str, ...]:
        """The fitted models this mode reads: its own, or ``pair`` for split and diff."""
        return tuple(pair) if self.compares else (self._value,)

    @property
    def models(self) -> tuple[str, ...]:
        """The fitted models this mode reads with the default pair."""
        return self.models_of()

    def components_of(self, pair: tuple[str, str] = DEFAULT_PAIR) -> tuple[Component | None, ...]:
        """Component views available: those every model shown has (CBM every term, the others
        normals)."""
        shown = [components(m) for m in self.models_of(pair)]
        return tuple(c for c in shown[0] if all(c in s for s in shown[1:]))

    @property
    def components(self) -> tuple[Component | None, ...]:
        return self.components_of()


Mode.CBM, Mode.PTM, Mode.HSH, Mode.RBF = (Mode(m) for m in ("cbm", "ptm", "hsh", "rbf"))
Mode.SPLIT, Mode.DIFF = Mode("split"), Mode("diff")


def check_pair(pair) -> tuple[str, str]:
    """``pair`` as two different model names, or a ValueError saying what is wrong."""
    pair = tuple(pair)
    known = models()
    if len(pair) != 2 or pair[0] == pair[1] or not all(m in known for m in pair):
        raise ValueError(f"compare two different models of {', '.join(known)}, not {','.join(pair)}")
    return pair


class Component(Enum):
    """One term of the model instead of the full relit colour (``COMPONENT_<NAME>`` define)."""

    DIRECT = "direct"
    GLOBAL = "global"
    SHADOW = "shadow"
    SPECULAR = "specular"
    NORMALS = "normals"


def values(enum) -> list[str]:
    """The names a user types for each member (command-line choices): of an Enum, or of the modes."""
    return [m.value for m in (enum.all() if enum is Mode else enum)]


def components(model: str) -> tuple[Component | None, ...]:
    """The component views model ``model`` has (None: the whole model), from its kind."""
    return tuple(None if c is None else Component(c) for c in registry.kind(model).components)


def component_note(model: str) -> str:
    """What component views model ``model`` has, for a message: "only normals", or "direct, global, ..."."""
    views = [c.value for c in components(model) if c is not None]
    return "only normals" if views == ["normals"] else ", ".join(views) or "no components"
