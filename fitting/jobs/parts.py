"""One capture fitted in row bands, each band (a part) a task of its own, on any worker (``cbm batch``:
a capture too big for one worker's memory, or ``--parts N``).

Every model fitted here is per pixel but for a few image-wide steps, and those are done once for all
parts, so that the parts' model file equals the whole fit's (tests/test_parts.py).  What a model
needs beyond its per-pixel fit is its kind's :class:`~cbm.fitting.models.registry.PartSteps`: the
rows beyond a part's own its fit reads (:func:`halo`), its image-wide step from the rows it samples
alone (:func:`whole_steps`), what a part's fit is given of it (:func:`fit_part`), and how the parts
are put together (:func:`assemble`).  PTM and HSH need none; the CBM's are
:mod:`cbm.fitting.models.cbm.parts`; a model whose kind is not ``in_parts`` (the RBF: its PCA is
image-wide) is fitted whole, in bounded memory (its stack in a scratch file).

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

from cbm.fitting.capture.capture import GRID_STEP, CaptureSpec
from cbm.fitting.capture.load import load_spec
from cbm.fitting.core.atomic import write_text
from cbm.fitting.core.errors import CbmError
from cbm.fitting.numerics.scratch import Scratch

#: parts start on rows of the approximate separation's coarse grid
STEP = GRID_STEP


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


def _kinds(setup: Setup) -> dict:
    from cbm.fitting.models.registry import kind

    return {m: kind(m) for m in setup.options.models}


def halo(setup: Setup) -> int:
    """Rows beyond a part's own that its fit depends on: the most any model asked needs (its
    kind's ``parts.halo``; none for PTM, HSH and the default CBM)."""
    return max((k.parts.halo(setup.spec, setup.options) for k in _kinds(setup).values()), default=0)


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
    if not plan.spills:
        return 1
    h, _ = image_shape(setup.spec, setup.scale)
    per_row = (plan.stack_bytes + plan.output_bytes) / h
    rows = (budget_bytes - plan.work_bytes) / per_row - 2 * halo(setup)
    if rows < 4 * STEP:
        return 0
    return math.ceil(h / rows)


def whole_steps(setup: Setup) -> dict:
    """Each model's image-wide step, as a whole fit takes it, from the rows it samples alone (its
    kind's ``parts.whole``: the thesis CBM's per-light shadow thresholds, the default CBM's lobe
    significance), by model; the models without one are left out."""
    from cbm.fitting.models.fit_space import sampled_capture

    shape = image_shape(setup.spec, setup.scale)
    steps = {m: k.parts.whole(setup.spec, setup.scale, setup.options, shape) for m, k in _kinds(setup).items()}
    sampled_capture.cache_clear()  # the sampled rows are done with
    return {m: s for m, s in steps.items() if s is not None}


def _done(folder: Path, part: Part) -> bool:
    return (folder / part.name / "part.json").is_file()


def part_options(setup: Setup, steps: dict, rows) -> tuple[object, dict]:
    """(options, bands) of the fit of a part of ``rows`` (a :class:`~cbm.fitting.models.registry.PartRows`):
    each model's kind given its image-wide step of ``steps`` (:func:`whole_steps`) by its ``parts.part``."""
    options, bands = setup.options, {}
    for m, kind in _kinds(setup).items():
        options, bands[m] = kind.parts.part(options, steps.get(m), rows)
    return options, bands


def fit_part(setup: Setup, part: Part, steps: dict, folder: str | Path) -> Path:
    """Fit ``part`` (its rows and halo read alone) into ``folder/<part name>/``, atomically, each
    model given its image-wide step of ``steps`` (:func:`whole_steps`); a part already there is
    kept.  Returns its folder."""
    from cbm.fitting.formats.exr.modelfile import storage_dtype
    from cbm.fitting.jobs.pipeline import fit_capture
    from cbm.fitting.models.registry import PartRows

    folder = Path(folder)
    done = folder / part.name
    if _done(folder, part):
        return done
    h, _ = image_shape(setup.spec, setup.scale)
    capture = load_spec(setup.spec, setup.scale, rows=[part.read])
    a = part.rows[0] - part.read[0]
    own = (a, a + part.rows[1] - part.rows[0])
    options, bands = part_options(setup, steps, PartRows(part.read[0], h, own))
    with Scratch() as scratch:
        model, report = fit_capture(capture, replace(options, scratch=scratch, progress=False), bands)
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
        for m, samples in report.samples.items():
            np.savez(tmp / f"samples-{m}.npz", **samples)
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
    them: training errors the parts' pooled by pixel count, or a model's own from its kind's
    ``parts.assemble`` (the thesis CBM calibrated on the parts' subsamples together, its offset
    folded into each part's a5 as it is written)."""
    from cbm.fitting.formats.exr.modelfile import model_writer
    from cbm.fitting.formats.exr.tiled import BAND
    from cbm.fitting.jobs import memory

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
        m: math.sqrt(sum(s * x["rmse"][m] ** 2 for s, x in zip(sizes, notes)) / sum(sizes)) for m in notes[0]["rmse"]
    }
    adjust: dict = {}  # channel -> what is done to each band of it as it is written
    for m, kind in _kinds(setup).items():
        files = [folder / p.name / f"samples-{m}.npz" for p in parts]
        samples = [dict(np.load(f)) for f in files] if all(f.is_file() for f in files) else []
        together = kind.parts.assemble(samples, np.asarray(setup.spec.directions), meta, setup.options)
        if together is not None:
            meta[m], errors[m] = together.meta, together.rmse
            adjust.update(together.adjust)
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
                    for name, change in adjust.items():
                        change(band[names.index(name)])
                    writer.write(band)
        except BaseException:
            writer.abort()
            raise
        writer.close()
    shutil.rmtree(folder, ignore_errors=True)
