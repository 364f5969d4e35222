"""One fit job: a capture fitted into a model file (the memory plan, the fit streamed band by band
into the file where the models and photos allow, else loaded whole with its scratch files, the
atomic write), run the same way by ``cbm fit``, by ``cbm batch``'s Dask workers and by the
viewer's background fit.  Its options are typed (:class:`FitJob`, a frozen dataclass that
travels to workers as it is); its failures are exceptions (:class:`~cbm.fitting.core.errors.CbmError`
naming the file and the fault, OSError); what a terminal shows as it goes (the memory plan, the
loaded capture) goes to a ``say`` callback; the steps' progress to :mod:`cbm.fitting.core.progress`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from cbm.fitting.capture.capture import CaptureError, CaptureSpec
from cbm.fitting.capture.files import capture_files, photo_files, read_spec
from cbm.fitting.capture.load import RowReader, load_spec
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.progress import Progress
from cbm.fitting.formats.exr.modelfile import DEFAULT_PRECISION, write_model
from cbm.fitting.jobs import memory, stream
from cbm.fitting.jobs.parts import Setup
from cbm.fitting.jobs.pipeline import FitOptions, FitReport, fit_capture, peak_rss_mb
from cbm.fitting.numerics.scratch import Scratch


@dataclass(frozen=True)
class FitJob:
    """What a fit of a capture into a model file is asked.

    options : the fits (``scratch`` is the job's to make);  scale : the photos' scale before the
    fit;  precision : the model file's (:data:`~cbm.fitting.formats.exr.modelfile.PRECISIONS`);  memory :
    bytes the fit may use (None: what the system has available);  scratch : the folder of scratch
    files (None: the system's temporary folder);  lights : a light-only .lp for a folder of photos.
    """

    options: FitOptions = field(default_factory=FitOptions)
    scale: float = 1.0
    precision: str = DEFAULT_PRECISION
    memory: int | None = None
    scratch: Path | None = None
    lights: Path | None = None

    def spec(self, capture: str | Path) -> CaptureSpec:
        """The capture at ``capture`` as this job reads it (with its light-only .lp, if any)."""
        return read_spec(capture, self.lights)

    def setup(self, capture: str | Path) -> Setup:
        """This job's fit of ``capture`` as a :class:`cbm.fitting.jobs.parts.Setup` (to fit in row bands)."""
        return self.setup_of(self.spec(capture))

    def setup_of(self, spec: CaptureSpec) -> Setup:
        """This job's fit of the parsed capture ``spec`` as a :class:`cbm.fitting.jobs.parts.Setup`."""
        return Setup(spec, self.scale, self.options, self.precision)

    def within(self, limit: int | None, share: float) -> FitJob:
        """This job planned for ``share`` of ``limit`` bytes (a worker's memory) where it names no
        memory of its own: a stack that does not fit beside the fit's work then goes to a scratch
        file instead of growing until the worker is killed."""
        if limit is None or self.memory is not None:
            return self
        return replace(self, memory=int(limit * share))


@dataclass(frozen=True)
class FitDone:
    """What a fit job made: the model file ``out``, the fits' report, the model's metadata, the
    seconds spent loading the photos and writing the file, and the peak memory (MB)."""

    out: Path
    report: FitReport
    meta: dict
    load_seconds: float
    write_seconds: float
    peak_mb: float

    def lines(self) -> list[str]:
        """What ``cbm fit`` prints once done: each model's time and training error, the file."""
        out = []
        for m, sec in self.report.seconds.items():
            space = (self.meta.get(m) or {}).get("space", "linear")
            out.append(f"  {m}: {sec:.2f} s, training RMSE {self.report.rmse[m]:.4f} ({space} values)")
        size = self.out.stat().st_size / 1e6
        out.append(f"wrote {self.out} ({size:.0f} MB in {self.write_seconds:.1f} s; peak memory {self.peak_mb:.0f} MB)")
        return out


def fit_to_file(
    spec: CaptureSpec,
    out: str | Path,
    job: FitJob = FitJob(),
    replace_file: bool = True,
    say: Callable[[str], None] | None = None,
    lit: str = "",
) -> FitDone:
    """Fit the capture ``spec`` as ``job`` asks and write its model file ``out`` atomically (over
    a file there only with ``replace_file``: else a CbmError says it is there and it stays):
    band by band into the file (:mod:`cbm.fitting.jobs.stream`) where its models and photos
    allow, else loaded whole.  The memory plan decides what goes to scratch files and is said
    (``say``) where it is worth a line, then the capture (``lit``: where its lights came from, in
    words)."""
    out = Path(out)
    say = say or (lambda text: None)
    t0 = time.perf_counter()
    setup = job.setup_of(spec)
    reader = RowReader.open(spec) if stream.streams(setup) else None
    plan = memory.plan_fit(spec, job.scale, job.options, job.memory, streamed=reader is not None)
    scratch_dir = memory.scratch_folder(job.scratch)
    if plan.worth_saying:
        say(plan.describe(scratch_dir))
    memory.check_disk(plan, scratch_dir, out)
    if reader is not None:
        with reader:
            return _fit_streamed(setup, reader, plan, out, job, replace_file, say, lit)
    with Scratch(plan.spill_stack, scratch_dir) as stack_scratch, Scratch(plan.spill_outputs, scratch_dir) as scratch:
        cap = load_spec(spec, scale=job.scale, progress=job.options.progress, scratch=stack_scratch)
        loaded = time.perf_counter() - t0
        h, w = cap.shape
        separation = "patterns (Nayar separation)" if cap.has_patterns else "no patterns (approximate separation)"
        say(
            f"{cap.spec.source}{lit}: {cap.n_lights} lights, {w}x{h}, {cap.stack.dtype}, {separation}; "
            f"stack {cap.nbytes / 1e6:.0f} MB in {loaded:.1f} s"
        )
        model, report = fit_capture(cap, replace(job.options, scratch=scratch))
        model.meta["fit"]["scale"] = job.scale
        del cap  # the photos are done with: their memory is the model file's while it is written
        t1 = time.perf_counter()
        with Progress(1, f"writing {out.name}", enabled=False):  # the step, as a window shows it
            write_model(out, model, job.precision, scratch, replace=replace_file)
        written = time.perf_counter() - t1
    return FitDone(out, report, model.meta, loaded, written, peak_rss_mb())


def _fit_streamed(
    setup: Setup, reader: RowReader, plan: memory.MemoryPlan, out: Path, job: FitJob, replace_file: bool, say, lit: str
) -> FitDone:
    """:func:`fit_to_file` of a capture read and fitted band by band into its file (:mod:`cbm.fitting.jobs.stream`),
    as ``plan`` says."""
    h, w = reader.shape
    stack = memory.size_text(plan.stack_bytes)
    held = (
        f"stack {stack}" if plan.band_rows >= h else f"stack {stack}, read and fitted {plan.band_rows} rows at a time"
    )
    say(
        f"{setup.spec.source}{lit}: {len(setup.spec.lights)} lights, {w}x{h}, {reader.dtype.name}, no patterns "
        f"(approximate separation); {held}"
    )
    done = stream.fit_streamed(setup, reader, out, plan.band_rows, replace_file, job.options.progress)
    return FitDone(out, done.report, done.meta, done.read_seconds, done.write_seconds, peak_rss_mb())


def read_capture_spec(path: str | Path, progress: bool | None = None) -> CaptureSpec:
    """The capture at ``path`` as a fit takes it: :func:`read_spec` of a capture file or of a
    folder holding one; a folder of photos alone, lit as the shiny spheres in them say
    (:func:`cbm.fitting.capture.spheres.lights.find_lights`).  A CaptureError says what is missing."""
    from cbm.fitting.capture.spheres.lights import find_lights

    folder = Path(path)
    if not folder.is_dir() or capture_files(folder)[0]:
        return read_spec(folder)
    photos = photo_files(folder)
    if not photos:
        raise CaptureError(f"{folder}: no capture.json, .lp file or photos (PNG, JPEG, TIFF or EXR) here")
    try:
        return find_lights(photos, progress=progress).capture_spec(folder)
    except CbmError as exc:
        raise CaptureError(
            f"{folder}: no light directions for its {len(photos)} photos: no capture.json or .lp file here, and "
            f"none from spheres in the photos ({exc})"
        ) from None
