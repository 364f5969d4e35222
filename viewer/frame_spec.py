"""What the render core is asked to draw: program variants, per-frame settings, output formats.

A :class:`Variant` (mode, component, per-fragment enhancement, the file's CBM forms) picks one
compiled program by its ``#define``s; a :class:`View` holds a frame's settings.  Plain Python and
numpy, no GL: the viewer's state builds these without a context.  The numpy twins of what only the
viewer computes (the diff view's heat map) are here too.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import Enum

import numpy as np

from cbm.fitting.core import colour
from cbm.fitting.core.errors import CbmError
from cbm.fitting.models import basis
from cbm.fitting.models.enhance import MAX_BLUR_RADIUS, Enhance, EnhanceParams
from cbm.fitting.models.model import HSH_TERM_COUNTS
from cbm.fitting.models.settings import CBM_VARIANTS, DIRECT_MODELS, GLOBAL_MODELS, MAX_EXPONENT, CBMSettings
from cbm.fitting.models.views import DEFAULT_PAIR, MODELS, Component, Mode, check_pair
from cbm.viewer.choices import Filter
from cbm.viewer.lights import shader_defines

#: the enhancements computed per fragment (ENHANCE_<NAME> variants); unsharp masking is an image pass
FRAGMENT_ENHANCEMENTS = (Enhance.SPECULAR, Enhance.DIFFUSE_GAIN)


def shader_file(mode: Mode) -> str:
    """The fragment shader that draws ``mode``: ``shaders/<mode>.frag``."""
    return f"{mode.value}.frag"


class Output(Enum):
    """UINT8: display values (exposure, then the capture's colour space); FLOAT: linear radiance."""

    UINT8 = "uint8"
    FLOAT = "float32"

    @property
    def gl_dtype(self) -> str:
        """moderngl's name of the framebuffer format: normalised RGBA8 or RGBA32F."""
        return "f1" if self is Output.UINT8 else "f4"


@dataclass(frozen=True)
class Variant:
    """One compiled program: mode (and for split and diff the pair of models compared), component,
    per-fragment enhancement, and the file's forms of the models shown: CBM's global and direct
    terms, HSH's terms per colour, PTM's RGB form, RBF's components and lights."""

    mode: Mode
    component: Component | None = None
    global_model: str = GLOBAL_MODELS[0]
    direct_model: str = DIRECT_MODELS[0]
    enhance: Enhance | None = None
    hsh_terms: int = HSH_TERM_COUNTS[-1]
    ptm_rgb: bool = False
    rbf_planes: int = 18
    rbf_lights: int = 49
    pair: tuple[str, str] = DEFAULT_PAIR
    rbf_precomputed: bool = False  # directional lights on the plane: m(L), E(L) once per light
    cbm_variant: str = "thesis"  # the file's CBM variant (CBM_VARIANTS); hsh-lobe has one form

    def __post_init__(self) -> None:
        try:
            check_pair(self.pair)
        except ValueError as exc:
            raise CbmError(str(exc)) from None
        if self.enhance is not None:
            check_enhance(self.mode, self.component, self.enhance)
            if self.enhance not in FRAGMENT_ENHANCEMENTS:
                raise ValueError(f"{self.enhance.value} is an image pass, not a program variant")
        if self.component not in self.mode.components_of(self.pair):
            why = ", ".join(f"{m.upper()} has only normals" for m in self.models if m != "cbm")
            raise CbmError(
                f"--model {self.mode.value} has no '{self.component.value}' view ({why}); "
                f"use --model cbm --component {self.component.value}"
            )
        if self.hsh_terms not in HSH_TERM_COUNTS:
            raise CbmError(f"an HSH has {', '.join(map(str, HSH_TERM_COUNTS))} terms per colour, not {self.hsh_terms}")
        if self.cbm_variant not in CBM_VARIANTS:
            raise CbmError(f"unknown CBM variant {self.cbm_variant!r}; known: {', '.join(CBM_VARIANTS)}")
        if self.global_model not in GLOBAL_MODELS or self.direct_model not in DIRECT_MODELS:
            raise CbmError(
                f"unknown CBM form global={self.global_model!r} direct={self.direct_model!r}; "
                f"known: {', '.join(GLOBAL_MODELS)} / {', '.join(DIRECT_MODELS)}"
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
        settings: CBMSettings,
        enhance: Enhance | None = None,
        hsh_terms: int = HSH_TERM_COUNTS[-1],
        ptm_rgb: bool = False,
        rbf_shape: tuple[int, int] = (18, 49),
        pair: tuple[str, str] = DEFAULT_PAIR,
        rbf_precomputed: bool = False,
    ) -> Variant:
        """The variant for a model file; a model's forms only matter (and only count) where it is shown."""
        enhance = enhance if enhance in FRAGMENT_ENHANCEMENTS else None
        shown = mode.models_of(pair)
        forms: dict = {"pair": tuple(pair) if mode.compares else DEFAULT_PAIR}
        if "cbm" in shown:
            forms.update(
                global_model=settings.global_model, direct_model=settings.direct_model, cbm_variant=settings.variant
            )
        if "hsh" in shown:
            forms.update(hsh_terms=hsh_terms)
        if "ptm" in shown:
            forms.update(ptm_rgb=ptm_rgb)
        if "rbf" in shown:
            forms.update(rbf_planes=rbf_shape[0], rbf_lights=rbf_shape[1], rbf_precomputed=rbf_precomputed)
        return cls(mode, component, enhance=enhance, **forms)

    @classmethod
    def every(cls) -> Iterator[Variant]:
        """All distinct variants (what the compile-every-variant test builds): every form with the
        default pair, and every other ordered pair in its default forms."""
        for mode in Mode:
            for component in mode.components:
                forms = (
                    [(g, d) for g in GLOBAL_MODELS for d in DIRECT_MODELS]
                    if "cbm" in mode.models
                    else [(GLOBAL_MODELS[0], DIRECT_MODELS[0])]
                )
                terms = HSH_TERM_COUNTS if "hsh" in mode.models else HSH_TERM_COUNTS[-1:]
                ptm_forms = (False, True) if "ptm" in mode.models else (False,)
                for (g, d), n, rgb in ((f, n, r) for f in forms for n in terms for r in ptm_forms):
                    yield cls(mode, component, g, d, hsh_terms=n, ptm_rgb=rgb)
                    if component is None:
                        for e in FRAGMENT_ENHANCEMENTS:
                            if mode in (Mode.PTM, Mode.CBM) and mode.value in e.models:
                                yield cls(mode, None, g, d, e, ptm_rgb=rgb)
                if "cbm" in mode.models:  # the hsh-lobe variant: one form
                    yield cls(mode, component, cbm_variant="hsh-lobe")
                    if component is None and mode is Mode.CBM:
                        yield cls(mode, None, enhance=Enhance.SPECULAR, cbm_variant="hsh-lobe")
            if "rbf" in mode.models:
                yield cls(mode, rbf_precomputed=True)
            if mode.compares:
                for pair in ((a, b) for a in MODELS for b in MODELS if a != b and (a, b) != DEFAULT_PAIR):
                    yield cls(mode, pair=pair)

    @property
    def defines(self) -> dict[str, None]:
        out: dict[str, None] = {}
        if self.component is not None:
            out[f"COMPONENT_{self.component.name}"] = None
        if self.enhance is not None:
            out[f"ENHANCE_{self.enhance.name}"] = None
        if self.mode.compares:
            out[f"LEFT_{self.pair[0].upper()}"] = None
            out[f"RIGHT_{self.pair[1].upper()}"] = None
        if "cbm" in self.models:
            out[f"GLOBAL_{self.global_model.upper()}"] = None
            out[f"DIRECT_{self.direct_model.upper()}"] = None
            if self.cbm_variant == "hsh-lobe":
                out["CBM_HSH_LOBE"] = None
        if self.ptm_rgb and "ptm" in self.models:
            out["PTM_RGB"] = None
        if self.rbf_precomputed and "rbf" in self.models:
            out["RBF_PRECOMPUTED"] = None
        return out

    @property
    def values(self) -> dict[str, object]:
        """#defines with a value: HSH's terms per colour, RBF's components and lights, where shown."""
        out: dict[str, object] = {}
        if "hsh" in self.models:
            out["HSH_TERMS"] = self.hsh_terms
        if "rbf" in self.models:
            out.update(RBF_PLANES=self.rbf_planes, RBF_LIGHTS=self.rbf_lights)
        return out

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
    """Raise CbmError unless ``enhance`` applies to ``mode`` (PTM or CBM) shown in full colour."""
    if mode not in (Mode.PTM, Mode.CBM):
        raise CbmError(f"--enhance {enhance.value} shows one model: use --model ptm or --model cbm, not {mode.value}")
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
