"""The CBM's steps of a fit in row bands (:mod:`cbm.fitting.jobs.parts`), its kind's
:class:`~cbm.fitting.models.registry.PartSteps`.

- The default CBM (``hsh-lobe``) is per pixel, as PTM and HSH, but for its lobe significance,
  chosen once from a few rows of the whole image (:func:`whole`) and given to every part.
- The thesis's CBM: its per-light shadow thresholds come from a subsample of row bands of the
  whole image, as a whole fit takes them; :func:`whole` reads only those bands and their halo.
  The separation's floors, the shadow classifier's neighbour windows and the lobe's median filter
  reach :func:`halo` rows beyond a pixel, so a part reads its rows and that halo around them, and
  keeps its own rows.  The shadow softness is calibrated on the parts' subsamples put together,
  which is the whole fit's subsample (:func:`assemble`), its offset folded into each part's
  ``cbm.shadow.a5`` as the file is written.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cbm.fitting.capture.capture import GRID_STEP as STEP
from cbm.fitting.capture.capture import CaptureSpec, band_bounds
from cbm.fitting.capture.load import load_spec
from cbm.fitting.models.registry import Assembled, PartRows


def _thesis(options) -> bool:
    return options.cbm.variant == "thesis"


def halo(spec: CaptureSpec, options) -> int:
    """Rows beyond a part's own that its fit depends on: none for the default CBM; for the thesis's
    the separation's (none with patterns: Nayar's is per pixel) and the shadow classifier's windows
    (which also cover the lobe's 3x3 median)."""
    if not _thesis(options):
        return 0
    from cbm.fitting.capture.separation import ApproximateSeparation
    from cbm.fitting.models.cbm import shadows
    from cbm.fitting.models.cbm.fit import LOBE_WINDOW

    separation = 0 if spec.has_patterns else ApproximateSeparation.halo()
    return separation + -(-max(shadows.HALO, LOBE_WINDOW // 2) // STEP) * STEP


def whole(spec: CaptureSpec, scale: float, options, shape: tuple[int, int]):
    """The CBM's image-wide step, as a whole fit takes it, from the rows it samples alone: the
    default CBM's lobe significance (:func:`cbm.fitting.models.cbm.lobe.choose_significance`), or
    the thesis CBM's per-light shadow thresholds (its sampled row bands, each read with the
    separation's halo).  ``shape``: the image's (height, width) at ``scale``."""
    h, w = shape
    if not _thesis(options):
        from cbm.fitting.models.cbm.lobe import choose_significance
        from cbm.fitting.models.fit_space import sampled_capture

        if options.cbm.lobe_significance is not None:
            return options.cbm.lobe_significance
        return choose_significance(sampled_capture(spec, scale, h), sampled=True)
    from cbm.fitting.capture.separation import ApproximateSeparation
    from cbm.fitting.models.cbm.fit import sampled_bands, separation_of, shadow_thresholds

    stacks = len(spec.lights) * (3 if spec.has_patterns else 1)
    sampled = sampled_bands(band_bounds(h, w, stacks, options.rows), w)
    reach = 0 if spec.has_patterns else ApproximateSeparation.halo()
    # the bands with their halo, on the coarse grid's rows, overlapping ones merged
    ranges: list[list[int]] = []
    for r0, r1 in sampled:
        a0 = max(0, r0 - reach) // STEP * STEP
        a1 = min(h, -(-(r1 + reach) // STEP) * STEP)
        if ranges and a0 <= ranges[-1][1]:
            ranges[-1][1] = max(ranges[-1][1], a1)
        else:
            ranges.append([a0, a1])
    capture = load_spec(spec, scale, rows=[tuple(r) for r in ranges])
    local, at = [], 0  # each sampled band's rows in the capture of the ranges one after another
    for a0, a1 in ranges:
        local += [(r0 - a0 + at, r1 - a0 + at) for r0, r1 in sampled if a0 <= r0 and r1 <= a1]
        at += a1 - a0
    split = separation_of(capture)
    return tuple(float(t) for t in shadow_thresholds(capture, local, options.cbm.shadow_rule, split))


def part(options, step, rows: PartRows):
    """(options, band) of one part's fit: the default CBM's options with the whole image's lobe
    significance; for the thesis's the part's :class:`~cbm.fitting.models.cbm.fit.Band`."""
    if _thesis(options):
        from cbm.fitting.models.cbm.fit import Band

        return options, Band(rows.first, rows.height, rows.own, step)
    return replace(options, cbm=replace(options.cbm, lobe_significance=float(step))), None


def pooled(options) -> bool:
    """Whether the parts' errors pool (:func:`assemble` gives None): the default CBM's do."""
    return not _thesis(options)


def assemble(samples: list, directions: np.ndarray, meta: dict, options) -> Assembled | None:
    """The thesis CBM calibrated on the parts' subsamples together (``samples``: each part's
    arrays by name): its shadow softness, training error and the offset folded into each part's
    ``cbm.shadow.a5``; None for the default CBM (its parts' errors pool as PTM's do)."""
    if not _thesis(options):
        return None
    from cbm.fitting.models.cbm.fit import calibrate, fold_offset
    from cbm.fitting.models.settings import CBMSettings

    together = {k: np.concatenate([s[k] for s in samples], axis=1) for k in samples[0]}
    settings = CBMSettings.from_meta(meta)  # the parts' forms, not yet calibrated
    offset, softness, rmse = calibrate(together, directions, settings)
    return Assembled(
        {**meta["cbm"], "shadow_softness": softness},
        rmse,
        {"cbm.shadow.a5": lambda band: fold_offset(band, offset)},
    )
