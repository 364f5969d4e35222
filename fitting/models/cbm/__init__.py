"""The component-based model (thesis chapter 3): the fit (:mod:`.fit`), its shadow classifier
(:mod:`.shadows`), its direct, specular and global terms (:mod:`.terms`) and compiled kernels
(:mod:`.kernels`)."""

from __future__ import annotations

from dataclasses import replace

from cbm.fitting.models.model import CBM_VARIANT_CHANNELS
from cbm.fitting.models.registry import Fitted, ModelKind, register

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
    )
)
