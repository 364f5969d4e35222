"""The component-based model (thesis chapter 3): the fit (:mod:`.fit`), its shadow classifier
(:mod:`.shadows`), its direct, specular and global terms (:mod:`.terms`) and compiled kernels
(:mod:`.kernels`)."""

from __future__ import annotations

from dataclasses import replace

from cbm.fitting.core.documents import finite_number
from cbm.fitting.models import reference
from cbm.fitting.models.cbm import parts
from cbm.fitting.models.model import CBM_VARIANT_CHANNELS, Model
from cbm.fitting.models.registry import Fitted, ModelKind, PartSteps, Shader, register, section_schema
from cbm.fitting.models.settings import CBM_VARIANTS, DIRECT_MODELS, GLOBAL_MODELS, CBMSettings

#: what the thesis variant's fit needs beyond the common working memory: its kernels, the masks of
#: a band's neighbourhoods, the calibration subsample (docs/results.md, "Speed and memory")
THESIS_WORK_BYTES = 1280 << 20


def _fit(capture, options, space: str | None = None, band=None) -> Fitted:
    """The CBM's variant that ``options.cbm`` names; ``space`` is its variant's own."""
    # imported here: their compiled kernels take a second to load
    from cbm.fitting.models.cbm.fit import fit_cbm
    from cbm.fitting.models.cbm.lobe import fit_lobe

    cbm_opts = replace(options.cbm, rows=options.rows, progress=options.progress)
    fit_meta = None
    if cbm_opts.variant == "thesis":
        fit = fit_cbm(capture, cbm_opts, options.scratch, band)
        fit_meta = {"shadow_rule": cbm_opts.shadow_rule, "thresholds": fit.thresholds}
    else:  # per pixel: given the lobe significance (a part's options), a band fits as the whole
        fit = fit_lobe(capture, cbm_opts, options.scratch)
    return Fitted({**fit.channels, **fit.extra}, fit.rmse, fit.meta(), fit_meta, fit.samples)


def _thesis(options) -> bool:
    return options.cbm.variant == "thesis"


#: the CBM's textures: the thesis's shadow classifier, direct term, lobe and global shape, or the
#: default's 16 direct terms (four a texture; a file has one direct form), and the terms' colours
TEXTURES = (
    ("cbm_shadow0", ("cbm.shadow.a0", "cbm.shadow.a1", "cbm.shadow.a2", "cbm.shadow.a3")),
    ("cbm_shadow1", ("cbm.shadow.a4", "cbm.shadow.a5", None, None)),
    ("cbm_direct", ("cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma", None)),
    *((f"cbm_direct_hsh{k}", tuple(f"cbm.direct.c{4 * k + i}" for i in range(4))) for k in range(4)),
    ("cbm_spec", ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")),
    ("cbm_global0", ("cbm.global.a", "cbm.global.b", "cbm.global.c", "cbm.global.d")),
    ("cbm_global1", ("cbm.global.e", "cbm.global.k", None, None)),
    ("cbm_direct_rgb", ("cbm.direct.R", "cbm.direct.G", "cbm.direct.B", None)),
    ("cbm_global_rgb", ("cbm.global.R", "cbm.global.G", "cbm.global.B", None)),
    ("cbm_spec_rgb", ("cbm.spec.R", "cbm.spec.G", "cbm.spec.B", None)),
)

#: ``meta["cbm"]``: the settings :class:`~cbm.fitting.models.settings.CBMSettings` reads
SCHEMA = section_schema(
    global_model={"enum": list(GLOBAL_MODELS), "x-expected": "a global model"},
    direct_model={"enum": list(DIRECT_MODELS), "x-expected": '"bilinear" or "lambert"'},
    shadow_softness=finite_number("a finite number above 0", exclusiveMinimum=0, maximum=1e6),
    light_basis={"type": "string", "x-expected": "a string"},
    variant={"enum": list(CBM_VARIANTS), "x-expected": '"hsh-lobe" or "thesis"'},
    lobe_significance=finite_number("a finite number", minimum=0),
)


def _defines(model: Model) -> dict[str, object]:
    """The thesis's global and direct forms (the default CBM compiles with the first of each)."""
    st = CBMSettings.of(model)
    return _form(st.global_model, st.direct_model, st.variant)


def _form(global_model: str, direct_model: str, variant: str) -> dict[str, object]:
    out: dict[str, object] = {f"GLOBAL_{global_model.upper()}": None, f"DIRECT_{direct_model.upper()}": None}
    return {**out, "CBM_HSH_LOBE": None} if variant == "hsh-lobe" else out


def _forms() -> tuple[dict[str, object], ...]:
    thesis = tuple(_form(g, d, "thesis") for g in GLOBAL_MODELS for d in DIRECT_MODELS)
    return (*thesis, _form(GLOBAL_MODELS[0], DIRECT_MODELS[0], "hsh-lobe"))


def _uniforms(model: Model) -> dict[str, object]:
    st = CBMSettings.of(model)
    return {"u_shadow_softness": float(st.shadow_softness), "u_light_stereographic": st.light_basis == "stereographic"}


register(
    ModelKind(
        "cbm",
        _fit,
        channels=lambda options: len(CBM_VARIANT_CHANNELS[options.cbm.variant]),
        # the thesis's bool shadow mask a light and the separation's albedo and floors (1/16 of the pixels)
        work_floats=lambda options, n: (n / 4 + 3 + n * 3 / 16) if _thesis(options) else 0.0,
        work_bytes=lambda options: THESIS_WORK_BYTES if _thesis(options) else 0,
        compiled=True,
        default_space=None,
        parts=PartSteps(parts.halo, parts.whole, parts.part, parts.assemble, parts.pooled),
        holds=lambda model: model.cbm_variant is not None,
        textures=TEXTURES,
        schema=SCHEMA,
        light=reference.cbm_light,
        normals=reference.cbm_model_normals,
        components=(None, "direct", "global", "shadow", "specular", "normals"),
        shader=Shader("cbm.glsl", defines=_defines, forms=_forms, uniforms=_uniforms),
        # the default CBM first, the thesis's after RBF: docs/results.md, "Bases" and "The default CBM"
        rank=lambda model: 0 if model.cbm_variant == "hsh-lobe" else 3,
        describe=lambda model: CBMSettings.of(model).describe(),
    )
)
