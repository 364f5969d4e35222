"""The forms a CBM can take (global, direct, light basis) and the per-file settings that name them."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from cbm.fitting.core.errors import CbmError
from cbm.fitting.models import basis

if TYPE_CHECKING:
    from cbm.fitting.numerics.scratch import Scratch
GLOBAL_MODELS = ("gaussian", "biquadratic", "paraboloid")
DIRECT_MODELS = ("bilinear", "lambert")
#: the CBM's variants (``cbm fit --cbm-variant``), the default first: ``hsh-lobe``
#: (:mod:`cbm.fitting.models.cbm.lobe`: an order-3 HSH direct term, a specular lobe and a constant
#: global term, fitted to display values) and ``thesis`` (chapter 3: a shadow classifier times a
#: Lambert direct term, a lobe and a Gaussian global term, fitted to linear radiance after separation)
CBM_VARIANTS = ("hsh-lobe", "thesis")
#: how a light's shadow threshold is chosen from its direct image (:mod:`cbm.fitting.models.cbm.shadows`)
SHADOW_RULES = ("relative", "otsu")
#: HSH terms a colour fitted unless asked (order 2; the choices: model.HSH_TERM_COUNTS)
DEFAULT_HSH_TERMS = 9
#: an HSH's forms: terms per colour (as RTIBuilder and relight), or luminance terms times a chroma
HSH_FORMS = ("rgb", "lrgb")
#: RBF principal components kept per pixel unless asked (a multiple of 3, as relight's format needs)
DEFAULT_RBF_PLANES = 18
#: the values PTM, HSH and RBF may be fitted to: linear radiance, or the photos' stored display values
FIT_SPACES = ("linear", "display")
#: largest exponent of the Gaussian global term: e^10 is far above any radiance, and the clamp keeps
#: a badly conditioned pixel from overflowing to inf (the shaders clamp the same way)
MAX_EXPONENT = 10.0


@dataclass(frozen=True)
class CBMSettings:
    """Per-file CBM settings held in the model's metadata (``meta["cbm"]``)."""

    global_model: str = "gaussian"
    direct_model: str = "bilinear"
    shadow_softness: float = 0.5
    light_basis: str = "lu_lv"  # files without the key were fitted in (lu, lv)
    variant: str = "thesis"  # files without the key hold the thesis's CBM
    lobe_significance: float | None = None  # hsh-lobe: the one its fit chose (cbm.fitting.models.cbm.lobe)

    @property
    def thesis(self) -> bool:
        return self.variant == "thesis"

    def describe(self) -> str:
        """One line naming the forms, for people: ``lambert direct, gaussian global, ...``."""
        if not self.thesis:
            return "hsh-lobe: HSH direct term, specular lobe and constant global term, fitted to display values"
        return (
            f"{self.direct_model} direct, {self.global_model} global, light terms in {self.light_basis} "
            f"coordinates, shadow softness {self.shadow_softness:.3g}"
        )

    @classmethod
    def of(cls, model) -> CBMSettings:
        """The settings of a :class:`~cbm.fitting.models.model.Model` holding a CBM: its metadata's
        (:meth:`from_meta`), with the variant its channels hold (``Model.cbm_variant``: the
        metadata's when its channels are all there), so that every renderer draws the same one."""
        return replace(cls.from_meta(model.meta), variant=model.cbm_variant or "thesis")

    @classmethod
    def from_meta(cls, meta: dict) -> CBMSettings:
        c = meta.get("cbm", {})
        if not isinstance(c, dict):
            raise CbmError(f"model file's CBM settings are a {type(c).__name__}, not an object; refit")
        softness = c.get("shadow_softness", 0.5)
        if isinstance(softness, bool) or not isinstance(softness, (int, float)) or not 0 < softness <= 1e6:
            raise CbmError(f"model file's CBM shadow_softness is {softness!r}, not a number above 0; refit")
        for key, known in (("global_model", GLOBAL_MODELS), ("direct_model", DIRECT_MODELS)):
            if c.get(key, known[0]) not in known:
                raise CbmError(
                    f"model file's CBM {key} {c[key]!r} is not one this cbm knows ({', '.join(known)}); upgrade "
                    "cbm or refit"
                )
        if c.get("variant", "thesis") not in CBM_VARIANTS:
            raise CbmError(
                f"model file's CBM variant {c['variant']!r} is not one this cbm knows ({', '.join(CBM_VARIANTS)}); "
                "upgrade cbm or refit"
            )
        if c.get("light_basis", "lu_lv") not in basis.LIGHT_BASES:
            raise CbmError(
                f"model file's light basis {c['light_basis']!r} is not one this cbm knows "
                f"({', '.join(basis.LIGHT_BASES)}); upgrade cbm or refit"
            )
        return cls(
            c.get("global_model", "gaussian"),
            c.get("direct_model", "bilinear"),
            float(c.get("shadow_softness", 0.5)),
            c.get("light_basis", "lu_lv"),
            c.get("variant", "thesis"),
            c.get("lobe_significance"),
        )


@dataclass(frozen=True)
class CBMOptions:
    """How ``cbm fit`` fits the CBM (command-line choices); kept apart from the fit so that naming them
    loads none of the compiled kernels."""

    variant: str = CBM_VARIANTS[0]
    #: the hsh-lobe fit's lobe significance; None: chosen per capture (a fit in parts passes the
    #: whole image's choice to each part)
    lobe_significance: float | None = None
    # the thesis variant's forms (the hsh-lobe variant has one form)
    global_model: str = "gaussian"
    direct_model: str = "lambert"  # measured better than bilinear on all four simulated surfaces
    shadow_rule: str = "relative"
    light_basis: str = "stereographic"  # shadows, lobes, global: measured better than (lu, lv) (README)
    global_alternatives: bool = False  # also fit the other two global models (Table 3.1)
    rows: int | None = None
    progress: bool | None = None

    def __post_init__(self):
        for value, allowed, flag in (
            (self.variant, CBM_VARIANTS, "--cbm-variant"),
            (self.global_model, GLOBAL_MODELS, "--global"),
            (self.direct_model, DIRECT_MODELS, "--direct"),
            (self.shadow_rule, SHADOW_RULES, "--shadows"),
            (self.light_basis, basis.LIGHT_BASES, "--light-basis"),
        ):
            if value not in allowed:
                raise CbmError(f"{flag} {value}: choose one of {', '.join(allowed)}")


#: the models ``cbm fit`` fits unless told (``--models``); those it can fit are the registry's
#: (:func:`cbm.fitting.models.registry.kinds`), PTM, HSH and RBF each in the space that suits the
#: capture (:mod:`cbm.fitting.models.fit_space`) unless ``--space`` says
DEFAULT_MODELS = ("ptm", "cbm")


@dataclass(frozen=True)
class FitOptions:
    models: tuple[str, ...] = DEFAULT_MODELS
    rows: int | None = None  # tile height; None: about 4 MB per tile (capture.TILE_BYTES)
    hsh_terms: int = DEFAULT_HSH_TERMS
    hsh_form: str = HSH_FORMS[0]  # or lrgb: luminance terms times a chroma
    rbf_planes: int = DEFAULT_RBF_PLANES
    space: str | None = None  # linear or display for ptm, hsh, rbf; None: chosen per capture (fit_space)
    progress: bool | None = None
    cbm: CBMOptions = field(default_factory=CBMOptions)
    #: makes the image-sized arrays of the fits (None: in memory); a spilling one keeps them in
    #: memory-mapped files, so that a fit's memory does not grow with the image (memory.plan_fit)
    scratch: Scratch | None = None
