"""What the render core is asked to draw: program variants, per-frame settings, output formats.

A :class:`Variant` (mode, component, per-fragment enhancement, the file's forms) picks one
compiled program by its ``#define``s; a :class:`View` holds a frame's settings.  Plain Python and
numpy, no GL: the viewer's state builds these without a context.  The numpy twins of what only the
viewer computes (the diff view's heat map) are here too.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import Enum
from itertools import product

import numpy as np

from cbm.fitting.core import colour
from cbm.fitting.core.errors import CbmError
from cbm.fitting.models import basis, registry
from cbm.fitting.models.enhance import MAX_BLUR_RADIUS, Enhance, EnhanceParams
from cbm.fitting.models.settings import MAX_EXPONENT
from cbm.fitting.models.views import DEFAULT_PAIR, Component, Mode, check_pair, component_note, models
from cbm.viewer.choices import Filter
from cbm.viewer.lights import shader_defines

#: the enhancements computed per fragment (ENHANCE_<NAME> variants); unsharp masking is an image pass
FRAGMENT_ENHANCEMENTS = (Enhance.SPECULAR, Enhance.DIFFUSE_GAIN)


def shader_file(mode: Mode) -> str:
    """The fragment shader that draws ``mode``: ``split.frag`` or ``diff.frag`` for a pair, else
    ``model.frag`` (the model the variant's LEFT_<MODEL> names)."""
    return f"{mode.value}.frag" if mode.compares else "model.frag"


class Output(Enum):
    """UINT8: display values (exposure, then the capture's colour space); FLOAT: linear radiance."""

    UINT8 = "uint8"
    FLOAT = "float32"

    @property
    def gl_dtype(self) -> str:
        """moderngl's name of the framebuffer format: normalised RGBA8 or RGBA32F."""
        return "f1" if self is Output.UINT8 else "f4"


#: a model's form in a program: its #defines as (name, value) pairs (a value of None: a flag)
Form = tuple[tuple[str, object], ...]


def default_form(model: str) -> dict[str, object]:
    """Model ``model``'s first form (its kind's ``Shader.forms``): what a variant compiles without a file's."""
    return dict(next(iter(registry.kind(model).shader.forms())))


@dataclass(frozen=True)
class Variant:
    """One compiled program: mode (and for split and diff the pair of models compared), component,
    per-fragment enhancement, the file's forms of the models shown (each model's #defines, by its
    kind: the CBM's global and direct terms, HSH's terms, PTM's RGB form, RBF's components and
    lights; a model not in ``forms``: its default form), and ``per_light``: the shown models' tables
    computed once per light (directional lights on the plane) where their kinds have one.

    ``forms`` may be given as a mapping, model -> #defines."""

    mode: Mode
    component: Component | None = None
    enhance: Enhance | None = None
    pair: tuple[str, str] = DEFAULT_PAIR
    forms: tuple[tuple[str, Form], ...] = ()
    per_light: bool = False

    def __post_init__(self) -> None:
        try:
            check_pair(self.pair)
        except ValueError as exc:
            raise CbmError(str(exc)) from None
        given = dict(self.forms.items() if isinstance(self.forms, Mapping) else self.forms)
        forms = tuple((m, tuple(dict(given[m] if m in given else default_form(m)).items())) for m in self.models)
        object.__setattr__(self, "pair", tuple(self.pair) if self.mode.compares else DEFAULT_PAIR)
        object.__setattr__(self, "forms", forms)
        if self.enhance is not None:
            check_enhance(self.mode, self.component, self.enhance)
            if self.enhance not in FRAGMENT_ENHANCEMENTS:
                raise ValueError(f"{self.enhance.value} is an image pass, not a program variant")
        if self.component not in self.mode.components_of(self.pair):
            why = ", ".join(f"{registry.kind(m).title} has {component_note(m)}" for m in self.models)
            raise CbmError(
                f"--model {self.mode.value} has no '{self.component.value}' view ({why}); "
                f"use --model cbm --component {self.component.value}"
            )

    @property
    def models(self) -> tuple[str, ...]:
        """The fitted models the program reads."""
        return self.mode.models_of(self.pair)

    @classmethod
    def for_model(
        cls,
        mode: Mode,
        component: Component | None,
        forms: Mapping[str, Mapping[str, object]],
        enhance: Enhance | None = None,
        pair: tuple[str, str] = DEFAULT_PAIR,
        per_light: bool = False,
    ) -> Variant:
        """The variant for a model file: ``forms``, the file's form of each model it holds (its
        kind's ``Shader.defines``, read once per file), of the models shown; an image-pass
        enhancement is no program variant."""
        enhance = enhance if enhance in FRAGMENT_ENHANCEMENTS else None
        shown = {m: forms[m] for m in mode.models_of(pair)}
        return cls(mode, component, enhance, tuple(pair), shown, per_light)

    @classmethod
    def every(cls) -> Iterator[Variant]:
        """All distinct variants (what the compile-every-variant test builds): every model in each of
        its forms, with each component and enhancement it has; the per-light tables where a model
        has them; every ordered pair in its default forms, split and diff."""
        for mode in Mode.all():
            if mode.compares:
                for a, b in ((a, b) for a in models() for b in models() if a != b):
                    yield cls(mode, pair=(a, b))
                # the default pair in every form of both, whole and in the views both have
                left, right = (tuple(registry.kind(m).shader.forms()) for m in DEFAULT_PAIR)
                for fl, fr, component in product(left, right, mode.components):
                    if (fl, fr, component) != (left[0], right[0], None):
                        yield cls(mode, component, forms=dict(zip(DEFAULT_PAIR, (fl, fr))))
                continue
            shader = registry.kind(mode.value).shader
            for form in shader.forms():
                forms = {mode.value: form}
                for component in mode.components:
                    yield cls(mode, component, forms=forms)
                for e in FRAGMENT_ENHANCEMENTS:
                    if mode.value in e.models:
                        yield cls(mode, None, e, forms=forms)
            if shader.per_light is not None:
                yield cls(mode, per_light=True)

    @property
    def defines(self) -> dict[str, None]:
        """The flags: the component, the enhancement, the models shown (LEFT_<MODEL>, and for a pair
        RIGHT_<MODEL>), their forms' flags, their per-light tables."""
        out: dict[str, None] = {}
        if self.component is not None:
            out[f"COMPONENT_{self.component.name}"] = None
        if self.enhance is not None:
            out[f"ENHANCE_{self.enhance.name}"] = None
        out[f"LEFT_{self.models[0].upper()}"] = None
        if self.mode.compares:
            out[f"RIGHT_{self.models[1].upper()}"] = None
        for _, form in self.forms:
            out.update({k: None for k, v in form if v is None})
        if self.per_light:
            out.update({f"{m.upper()}_PRECOMPUTED": None for m in self.models if registry.kind(m).shader.per_light})
        return out

    @property
    def values(self) -> dict[str, object]:
        """#defines with a value: the forms' (HSH's terms per colour, RBF's components and lights)."""
        return {k: v for _, form in self.forms for k, v in form if v is not None}

    @property
    def label(self) -> str:
        valued = {f"{k}={v}": None for k, v in self.values.items()}
        return program_label(shader_file(self.mode), {**self.defines, **valued})


#: linear colour behind meshes, so that black shadows stay visible against it; the plane (texel =
#: pixel) has black around it
MESH_BACKGROUND = (0.02, 0.02, 0.025)
PLANE_BACKGROUND = (0.0, 0.0, 0.0)


def background(on_plane: bool) -> tuple[float, float, float]:
    """What a frame is cleared to where no mesh is drawn."""
    return PLANE_BACKGROUND if on_plane else MESH_BACKGROUND


@dataclass(frozen=True)
class View:
    """Per-frame settings.

    split      : divider position as a fraction of the width (split mode)
    divider_px : divider line width in pixels, 0 for none
    diff_range : display-unit difference |CBM - PTM| that the heat map shows as white (diff mode)
    background : linear colour where no mesh is drawn
    enhance    : an RTIViewer-style enhancement view (PTM or CBM mode, full colour), or None
    enhance_params : its parameters
    pair       : the two models split (left, right) and diff (|right - left|) compare
    """

    mode: Mode = Mode.CBM
    component: Component | None = None
    exposure: float = 1.0
    filter: Filter = Filter.NEAREST
    split: float = 0.5
    divider_px: float = 2.0
    diff_range: float = 0.1
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    enhance: Enhance | None = None
    enhance_params: EnhanceParams = EnhanceParams()
    pair: tuple[str, str] = DEFAULT_PAIR

    def __post_init__(self) -> None:
        if self.enhance is not None:
            check_enhance(self.mode, self.component, self.enhance)

    @property
    def models(self) -> tuple[str, ...]:
        """The fitted models the frame reads."""
        return self.mode.models_of(self.pair)


def check_enhance(mode: Mode, component: Component | None, enhance: Enhance) -> None:
    """Raise CbmError unless ``enhance`` applies to ``mode`` (one of the models it has a form for)
    shown in full colour."""
    if mode.compares:
        raise CbmError(
            f"--enhance {enhance.value} shows one model: use --model {' or --model '.join(enhance.models)}, "
            f"not {mode.value}"
        )
    if mode.value not in enhance.models:
        raise CbmError(
            f"--enhance {enhance.value} reshapes the PTM's biquadratic and has no CBM form; "
            f"use --model ptm (the file needs a PTM)"
        )
    if component is not None:
        raise CbmError(f"--enhance {enhance.value} replaces the full colour; drop --component {component.value}")


def program_label(fragment: str, defines: Mapping[str, object]) -> str:
    """How errors name a program: ``cbm.frag[COMPONENT_SHADOW, GLOBAL_GAUSSIAN, DIRECT_BILINEAR]``."""
    return f"{fragment}[{', '.join(defines) or 'full'}]"


def constant_defines() -> dict[str, object]:
    """#defines every program gets: light block size and kinds, the global term's exponent clamp."""
    return {
        **shader_defines(),
        "MAX_EXPONENT": float(MAX_EXPONENT),
        "MAX_BLUR_RADIUS": MAX_BLUR_RADIUS,
        **normal_lights_glsl(),
    }


def normal_lights_glsl() -> dict[str, str | int]:
    """:data:`cbm.fitting.models.basis.NORMAL_LIGHTS` and the columns of ``NORMAL_PINV`` as GLSL
    vec3 arrays, with their count (the hsh-lobe CBM's normals)."""

    def array(rows) -> str:
        return f"vec3[{len(rows)}](" + ", ".join(f"vec3({', '.join(repr(float(v)) for v in r)})" for r in rows) + ")"

    return {
        "NORMAL_LIGHT_COUNT": len(basis.NORMAL_LIGHTS),
        "NORMAL_LIGHTS": array(basis.NORMAL_LIGHTS),
        "NORMAL_PINV": array(basis.NORMAL_PINV.T),
    }


# --------------------------------------------------------------------------------------------------
# numpy twins of what only the viewer computes


def heat_value(t: np.ndarray) -> np.ndarray:
    """ "Hot" colour map (twin of colour.glsl): (...,) in [0, 1] -> (..., 3) = clip(3t, 3t - 1, 3t - 2)."""
    t = np.asarray(t, np.float32)[..., None] * np.float32(3.0)
    return np.clip(t - np.array([0.0, 1.0, 2.0], np.float32), 0.0, 1.0)


def diff_value(cbm: np.ndarray, ptm: np.ndarray, exposure: float, color_space: str, diff_range: float) -> np.ndarray:
    """Twin of diff.frag: heat map of the largest channel of |encode(cbm) - encode(ptm)| / diff_range.

    cbm, ptm : (H, W, 3) linear renders -> (H, W, 3) display colours.
    """
    e = np.float32(exposure)
    d = np.abs(colour.encode(cbm * e, color_space) - colour.encode(ptm * e, color_space)).max(axis=-1)
    return heat_value(d / np.float32(diff_range))
