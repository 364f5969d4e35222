"""One capture fitted in row bands, each band (a part) a task of its own, on any worker (``cbm batch``:
a capture too big for one worker's memory, or ``--parts N``).

Every model fitted here is per pixel but for a few image-wide steps, and those are done once for all
parts, so that the parts' model file equals the whole fit's (tests/test_parts.py):

- PTM and HSH: per pixel; a part fits its own rows alone.
- The default CBM (``hsh-lobe``): per pixel, as PTM and HSH, but for its lobe significance, chosen
  once from a few rows of the whole image (:func:`thresholds`) and given to every part.
- The thesis's CBM: the per-light shadow thresholds come from a subsample of row bands of the whole image, as a
  whole fit takes them; :func:`thresholds` reads only those bands and their halo.  The separation's
  floors, the shadow classifier's neighbour windows and the lobe's median filter reach :func:`halo`
  rows beyond a pixel, so a part reads its rows and that halo around them, and keeps its own rows.
  The shadow softness is calibrated on the parts' subsamples put together, which is the whole fit's
  subsample (:func:`assemble`).
- RBF: its PCA is image-wide (its kind is not ``in_parts``): a capture with an RBF is fitted
  whole, in bounded memory (its stack in a scratch file).

A part is a folder of one .npy file per channel, its subsample and a JSON note, written under a
temporary name and renamed when complete, in ``<model>.parts/``: a part done is not fitted again
(a batch run again after a crash goes on), a worker killed mid-part leaves only a temporary folder.
:func:`assemble` streams the parts, memory-mapped, into the model file band by band and removes them.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import CaptureSpec, load_spec
from cbm.fitting.core.atomic import write_text
from cbm.fitting.core.errors import CbmError
from cbm.fitting.numerics.scratch import Scratch

#: parts start on rows of the approximate separation's coarse grid
STEP = 4


@dataclass(frozen=True)
class Setup:
    """What one fit of a capture is asked (:meth:`cbm.fitting.jobs.fit_job.FitJob.setup`): the capture,
    its scale, the fit's options, the precision."""

    spec: CaptureSpec
    scale: float
    options: object  # cbm.fitting.jobs.pipeline.FitOptions (without a scratch)
    precision: str


@dataclass(frozen=True)
class Part:
    """Rows [r0, r1) of the whole image fitted by part ``index``, from ``read``: those rows and the halo."""

    index: int
    rows: tuple[int, int]
    read: tuple[int, int]

    @property
    def name(self) -> str:
        return f"part-{self.index:04d}"


def image_shape(spec: CaptureSpec, scale: float) -> tuple[int, int]:
    """(height, width) of the capture's photos at ``scale``, from the first photo's header."""
    from cbm.fitting.jobs.memory import photo_shape

    shape = photo_shape(spec, scale)
    if shape is None:
        raise CbmError(
            f"{spec.source}: cannot read its first photo's size; a capture fitted in parts needs PNG, "
            "JPEG, TIFF or EXR photos"
        )
    return shape


def splittable(setup: Setup) -> bool:
    """Whether the models asked can be fitted in parts (their kinds' ``in_parts``: not an RBF,
    whose PCA is image-wide)."""
    from cbm.fitting.models.registry import kinds

    known = kinds()
    return all(m in known and known[m].in_parts for m in setup.options.models)


def _thesis_cbm(setup: Setup) -> bool:
    """Whether the fit has the thesis's CBM, the one model here with image-wide steps (the default
    CBM, ``hsh-lobe``, is per pixel as PTM and HSH are)."""
    return "cbm" in setup.options.models and setup.options.cbm.variant == "thesis"


def halo(setup: Setup) -> int:
    """Rows beyond a part's own that its fit depends on: none for PTM, HSH and the default CBM; for
    the thesis's CBM the separation's (none with patterns: Nayar's is per pixel) and the shadow
    classifier's windows (which also cover the lobe's 3x3 median)."""
    if not _thesis_cbm(setup):
        return 0
    from cbm.fitting.capture.separation import ApproximateSeparation
    from cbm.fitting.models.cbm import shadows
    from cbm.fitting.models.cbm.fit import LOBE_WINDOW

    separation = 0 if setup.spec.has_patterns else ApproximateSeparation.halo()
    return separation + -(-max(shadows.HALO, LOBE_WINDOW // 2) // STEP) * STEP


def plan_parts(height: int, count: int, halo_rows: int) -> list[Part]:
    """``count`` parts of about equal height (their bounds on multiples of :data:`STEP`), each read
    with ``halo_rows`` more on either side (within the image)."""
    count = max(1, min(count, height // STEP or 1))
    bounds = [0] + [round(k * height / count / STEP) * STEP for k in range(1, count)] + [height]
    return [
        Part(k, (r0, r1), (max(0, r0 - halo_rows), min(height, r1 + halo_rows)))
        for k, (r0, r1) in enumerate(zip(bounds, bounds[1:]))
    ]


def parts_needed(setup: Setup, budget_bytes: int) -> int:
    """The fewest parts whose each fits in ``budget_bytes`` with its stack and outputs in memory; 1
    when the whole capture does; 0 when even thin parts would not (the halo alone is too big)."""
    from cbm.fitting.jobs import memory

    plan = memory.plan_fit(setup.spec, setup.scale, setup.options, budget_bytes)
    if not plan.spill_stack:
        return 1
    h, _ = image_shape(setup.spec, setup.scale)
    per_row = (plan.stack_bytes + plan.output_bytes) / h
    rows = (budget_bytes - plan.work_bytes) / per_row - 2 * halo(setup)
    if rows < 4 * STEP:
        return 0
    return math.ceil(h / rows)


def thresholds(setup: Setup) -> tuple[float, ...] | float | None:
    """The CBM's image-wide step, as a whole fit takes it, from the rows it samples alone: the
    thesis CBM's per-light shadow thresholds (its sampled row bands, each read with the separation's
    halo), or the default CBM's lobe significance (:func:`cbm.fitting.models.cbm.lobe.choose_significance`);
    None without a CBM."""
    if "cbm" in setup.options.models and not _thesis_cbm(setup):
        from cbm.fitting.models.cbm.lobe import choose_significance, sample_rows

        if setup.options.cbm.lobe_significance is not None:
            return setup.options.cbm.lobe_significance
        h, _ = image_shape(setup.spec, setup.scale)
        return choose_significance(load_spec(setup.spec, setup.scale, rows=sample_rows(h)), sampled=True)
    if not _thesis_cbm(setup):
        return None
    from cbm.fitting.capture.capture import band_bounds
    from cbm.fitting.capture.separation import ApproximateSeparation
    from cbm.fitting.models.cbm.fit import sampled_bands, separation_of, shadow_thresholds

    h, w = image_shape(setup.spec, setup.scale)
    stacks = len(setup.spec.lights) * (3 if setup.spec.has_patterns else 1)
    sampled = sampled_bands(band_bounds(h, w, stacks, setup.options.rows), w)
    reach = 0 if setup.spec.has_patterns else ApproximateSeparation.halo()
    # the bands with their halo, on the coarse grid's rows, overlapping ones merged
    ranges: list[list[int]] = []
    for r0, r1 in sampled:
        a0 = max(0, r0 - reach) // STEP * STEP
        a1 = min(h, -(-(r1 + reach) // STEP) * STEP)
        if ranges and a0 <= ranges[-1][1]:
            ranges[-1][1] = max(ranges[-1][1], a1)
        else:
            ranges.append([a0, a1])
    capture = load_spec(setup.spec, setup.scale, rows=[tuple(r) for r in ranges])
    local, at = [], 0  # each sampled band's rows in the capture of the ranges one after another
    for a0, a1 in ranges:
        local += [(r0 - a0 + at, r1 - a0 + at) for r0, r1 in sampled if a0 <= r0 and r1 <= a1]
        at += a1 - a0
    split = separation_of(capture)
    return tuple(float(t) for t in shadow_thresholds(capture, local, setup.options.cbm.shadow_rule, split))


def _done(folder: Path, part: Part) -> bool:
    return (folder / part.name / "part.json").is_file()


def fit_part(setup: Setup, part: Part, thr: tuple[float, ...] | None, folder: str | Path) -> Path:
    """Fit ``part`` (its rows and halo read alone) into ``folder/<part name>/``, atomically; a part
    already there is kept.  Returns its folder."""
    from cbm.fitting.formats.exr.modelfile import storage_dtype
    from cbm.fitting.jobs.pipeline import fit_capture
    from cbm.fitting.models.cbm.fit import Band

    folder = Path(folder)
    done = folder / part.name
    if _done(folder, part):
        return done
    h, _ = image_shape(setup.spec, setup.scale)
    capture = load_spec(setup.spec, setup.scale, rows=[part.read])
    a = part.rows[0] - part.read[0]
    own = (a, a + part.rows[1] - part.rows[0])
    options = setup.options
    band = None
    if _thesis_cbm(setup):
        band = Band(part.read[0], h, own, thr)
    elif thr is not None:  # the default CBM: the whole image's lobe significance
        options = replace(options, cbm=replace(options.cbm, lobe_significance=float(thr)))
    with Scratch() as scratch:
        model, report = fit_capture(capture, replace(options, scratch=scratch, progress=False), band)
        del capture
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{part.name}.{os.getpid()}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        dtypes = {}
        for name, arr in model.channels.items():
            rows = np.ascontiguousarray(arr[own[0] : own[1]])
            np.save(tmp / f"{name}.npy", rows)
            dtypes[name] = np.dtype(storage_dtype(rows, setup.precision)).name
        if report.cbm_samples is not None:
            np.savez(tmp / "samples.npz", **report.cbm_samples)
        note = {"rows": list(part.rows), "meta": model.meta, "rmse": report.rmse, "dtypes": dtypes}
        write_text(tmp / "part.json", json.dumps(note))
    try:
        tmp.rename(done)
    except OSError:  # a retry of this part finished first: its folder stands
        shutil.rmtree(tmp, ignore_errors=True)
        if not _done(folder, part):
            raise
    return done


def assemble(setup: Setup, parts: list[Part], folder: str | Path, out: str | Path) -> None:
    """Write the model file ``out`` from the parts in ``folder`` (every part fitted), then remove
    them: the CBM calibrated on the parts' subsamples together (its offset folded into each part's
    a5 as it is written), training errors the parts' pooled by pixel count."""
    from cbm.fitting.formats.exr.modelfile import model_writer
    from cbm.fitting.formats.exr.tiled import BAND
    from cbm.fitting.jobs import memory
    from cbm.fitting.models.settings import CBMSettings

    folder = Path(folder)
    missing = [p.name for p in parts if not _done(folder, p)]
    if missing:
        raise CbmError(f"{folder}: parts {', '.join(missing)} are not fitted; run the batch again")
    notes = [json.loads((folder / p.name / "part.json").read_text()) for p in parts]
    meta = notes[0]["meta"]
    names = list(notes[0]["dtypes"])
    dtypes = {n: np.float32 if any(x["dtypes"][n] == "float32" for x in notes) else np.float16 for n in names}
    sizes = [p.rows[1] - p.rows[0] for p in parts]
    errors = {
        m: math.sqrt(sum(s * x["rmse"][m] ** 2 for s, x in zip(sizes, notes)) / sum(sizes))
        for m in notes[0]["rmse"]
        if m != "cbm" or not _thesis_cbm(setup)
    }
    offset = None
    if _thesis_cbm(setup):
        from cbm.fitting.models.cbm.fit import calibrate, fold_offset

        loaded = [np.load(folder / p.name / "samples.npz") for p in parts]
        samples = {k: np.concatenate([s[k] for s in loaded], axis=1) for k in loaded[0].files}
        settings = CBMSettings.from_meta(meta)  # the parts' forms, not yet calibrated
        offset, softness, errors["cbm"] = calibrate(samples, np.asarray(setup.spec.directions), settings)
        meta["cbm"] = {**meta["cbm"], "shadow_softness": softness}
    meta["errors"] = {m: {"train_rmse": errors[m]} for m in notes[0]["rmse"]}
    meta["fit"]["scale"] = setup.scale
    h, w = image_shape(setup.spec, setup.scale)
    with Scratch(True, memory.scratch_folder(None)) as scratch:  # the writer's copy of MIP level 1
        writer = model_writer(out, w, h, meta, dtypes, setup.precision, scratch)
        try:
            for p in parts:
                planes = [np.load(folder / p.name / f"{n}.npy", mmap_mode="r") for n in names]
                for r0 in range(0, p.rows[1] - p.rows[0], BAND):  # the writer's own bands of whole tiles
                    band = [np.array(x[r0 : r0 + BAND]) for x in planes]
                    if offset is not None:
                        fold_offset(band[names.index("cbm.shadow.a5")], offset)
                    writer.write(band)
        except BaseException:
            writer.abort()
            raise
        writer.close()
    shutil.rmtree(folder, ignore_errors=True)
