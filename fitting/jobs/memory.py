"""How much memory and disk a fit needs, and what it keeps on disk (``cbm fit`` says so up front).

A fit streamed into its model file (:mod:`cbm.fitting.jobs.stream`: PTM, HSH and the default CBM of
JPEG or PNG photos) holds a band of :func:`band_rows` of the stack and of the fitted channels, and
the writer's first MIP level; it never spills.  A fit of a capture loaded whole holds the stack (8
or 16 bits a sample), the fitted channels (float32 until written) and, for the CBM, a shadow mask
per light and the separation's albedo and floors.  All of it stays in memory when it fits the
memory allowed (``--memory``, default what the system has available) beside :data:`WORK_BYTES`;
where it does not, the channels and the CBM's arrays go to scratch files first
(:class:`~cbm.fitting.numerics.scratch.Scratch`: written band by band, read once when the model is
written), then the stack too if it still does not fit, and the plan says why.  Measured:
docs/results.md, "Speed and memory".
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cbm.fitting.capture.capture import CaptureSpec
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import EXR_SUFFIX, image_size

#: what a fit needs beside its stack and (unspilled) outputs: the interpreter, its libraries and the
#: bands in flight on every thread (a model's own more: its kind's ``work_bytes``).  Measured at
#: 6000x6000 x 24 lights: docs/results.md
WORK_BYTES = 640 << 20
#: a fit whose memory plan is printed (below, it is not worth a line)
SAY_BYTES = 1 << 30
GB = 1e9
#: the bytes of the stack a fit streamed band by band (:mod:`cbm.fitting.jobs.stream`) holds in a
#: band at most (whole tiles of the model file, at least one)
BAND_BYTES = 64 << 20


def _asked(options) -> list:
    """The registry's kinds of the models ``options`` asks for (:mod:`cbm.fitting.models.registry`;
    an unknown model is left to the fit to name)."""
    from cbm.fitting.models.registry import kinds

    known = kinds()
    return [known[m] for m in options.models if m in known]


def channels_per_pixel(options) -> int:
    """Channels of the model file the :class:`~cbm.fitting.jobs.pipeline.FitOptions` ask for (each
    model's own count)."""
    return sum(kind.channels(options) for kind in _asked(options))


def work_floats_per_pixel(options, n_lights: int) -> float:
    """Floats per pixel the fits hold beside their channels (the thesis CBM's shadow masks ...)."""
    return sum(kind.work_floats(options, n_lights) for kind in _asked(options))


def sample_bytes(path: Path) -> int:
    """Bytes a sample of this photo takes in the stack: 1 for 8 bits, 2 for 16, 4 for EXR."""
    if path.suffix.lower() == EXR_SUFFIX:
        return 4
    if path.suffix.lower() in (".jpg", ".jpeg"):
        return 1
    from PIL import Image

    try:
        with Image.open(path) as im:
            return 2 if "16" in im.mode or im.mode in ("I", "F") else 1
    except OSError:
        return 1  # the loader says what is wrong with it


def available_bytes() -> int | None:
    """Memory the system has available now (Linux's MemAvailable), None where it does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


@dataclass(frozen=True)
class MemoryPlan:
    stack_bytes: int
    output_bytes: int
    budget_bytes: int | None
    spill_stack: bool
    spill_outputs: bool
    model_bytes: int  # the model file at most (half floats, its MIP levels, before compression)
    work_bytes: int = WORK_BYTES
    #: rows of a fit streamed into its file band by band (:mod:`cbm.fitting.jobs.stream`), of
    #: ``height``; 0: the capture is loaded whole
    band_rows: int = 0
    height: int = 0

    @property
    def memory_bytes(self) -> int:
        if self.band_rows:  # a band of the stack and of the channels, and the writer's MIP level 1
            band = (self.stack_bytes + self.output_bytes) * self.band_rows // max(self.height, 1)
            return self.work_bytes + band + self.model_bytes // 4
        held = (0 if self.spill_stack else self.stack_bytes) + (0 if self.spill_outputs else self.output_bytes)
        return self.work_bytes + held

    @property
    def worth_saying(self) -> bool:
        return self.spills or self.memory_bytes > SAY_BYTES + self.work_bytes

    @property
    def scratch_bytes(self) -> int:
        return (self.stack_bytes if self.spill_stack else 0) + (self.output_bytes if self.spill_outputs else 0)

    @property
    def spills(self) -> bool:
        return self.spill_stack or self.spill_outputs

    @property
    def why(self) -> str:
        """Why it spills, in words ("" where it does not)."""
        if not self.spills:
            return ""
        whole = self.work_bytes + self.stack_bytes + self.output_bytes
        what = "the stack and the fitted channels go" if self.spill_stack else "the fitted channels go"
        return (
            f"{what} to disk: the stack ({size_text(self.stack_bytes)}), the fitted channels "
            f"({size_text(self.output_bytes)}) and the fit's work would take {size_text(whole)}"
        )

    def describe(self, scratch_dir: Path) -> str:
        where = "in memory" if not self.spill_stack else "in a scratch file"
        if self.band_rows:
            where = f"read {self.band_rows} rows at a time"
        line = f"memory: about {size_text(self.memory_bytes)} (the {size_text(self.stack_bytes)} stack {where}"
        if self.budget_bytes is not None:
            line += f"; {size_text(self.budget_bytes)} allowed"
        line += ")"
        if self.spills:
            line += f"; disk: {size_text(self.scratch_bytes)} of scratch under {scratch_dir} ({self.why})"
        return line + f"; model file at most {size_text(self.model_bytes)}"


def size_text(n: int) -> str:
    """Bytes for people: 15 MB, 2.6 GB."""
    return f"{n / GB:.1f} GB" if n >= GB else f"{n / 1e6:.0f} MB"


def _first_photo(spec: CaptureSpec) -> Path | None:
    return next((l.image or (l.patterns[0] if l.patterns else None) for l in spec.lights), None)


def photo_shape(spec: CaptureSpec, scale: float) -> tuple[int, int] | None:
    """(height, width) of the capture's photos at ``scale``, from the first photo's header; None
    when it cannot be read (the loader will say what is wrong with the photo)."""
    first = _first_photo(spec)
    size = image_size(first) if first is not None and first.is_file() else None
    if size is None:
        return None
    w, h = (max(1, round(v * scale)) for v in size)
    return h, w


def band_rows(height: int, row_bytes: int, budget: int | None = None) -> int:
    """Rows a band of a streamed fit holds: whole tiles of the model file within ``budget`` bytes
    of the stack (default :data:`BAND_BYTES`; ``row_bytes`` a row of every photo), at least one
    tile, at most the image."""
    from cbm.fitting.formats.exr.tiled import TILE

    budget = BAND_BYTES if budget is None else budget
    return min(height, max(TILE, budget // max(row_bytes, 1) // TILE * TILE))


def plan_fit(
    spec: CaptureSpec, scale: float, options, budget_bytes: int | None = None, streamed: bool = False
) -> MemoryPlan:
    """The plan for fitting the models a :class:`~cbm.fitting.jobs.pipeline.FitOptions` asks for to
    ``spec``'s photos (their size from the first one's header); ``streamed``: band by band into the
    model file (:mod:`cbm.fitting.jobs.stream`), which never spills."""
    shape = photo_shape(spec, scale)
    if shape is None:  # the loader will say what is wrong with the photo
        return MemoryPlan(0, 0, budget_bytes, False, False, 0)
    h, w = shape
    n = len(spec.lights)
    shots = n * (1 + (2 if spec.has_patterns else 0))
    stack = shots * h * w * 3 * sample_bytes(_first_photo(spec))
    channels = channels_per_pixel(options)
    outputs = int((channels + work_floats_per_pixel(options, n)) * 4 * h * w)
    model = int(channels * 2 * h * w * 4 / 3)
    budget = budget_bytes if budget_bytes is not None else available_bytes()
    work = WORK_BYTES + sum(kind.work_bytes(options) for kind in _asked(options))
    if streamed:
        room = None if budget is None else max(0, budget - work - model // 4) * stack // max(stack + outputs, 1)
        rows = band_rows(h, stack // h, None if room is None or room >= BAND_BYTES else room)
        return MemoryPlan(stack, outputs, budget, False, False, model, work, rows, h)
    # the channels go first where everything does not fit: written band by band, read back once
    spill_outputs = budget is not None and work + stack + outputs > budget
    spill_stack = spill_outputs and work + stack > budget
    return MemoryPlan(stack, outputs, budget, spill_stack, spill_outputs, model, work)


def check_disk(plan: MemoryPlan, scratch_dir: Path, out: Path) -> None:
    """A CbmError, before any work, when the scratch folder or the model's folder has too little room."""
    needs = [(scratch_dir, plan.scratch_bytes + (plan.model_bytes if _same_disk(scratch_dir, out.parent) else 0))]
    if not _same_disk(scratch_dir, out.parent):
        needs.append((out.parent, plan.model_bytes))
    for folder, need in needs:
        if need <= 0:
            continue
        try:
            free = shutil.disk_usage(_existing(folder)).free
        except OSError:
            continue
        if free < need:
            raise CbmError(
                f"{folder}: {free / GB:.1f} GB free, but this fit needs up to {need / GB:.1f} GB there; free some "
                "space, or give --scratch DIR on a larger disk"
            )


def scratch_folder(given: Path | None) -> Path:
    return Path(given) if given is not None else Path(tempfile.gettempdir())


def _existing(folder: Path) -> Path:
    folder = Path(folder).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def _same_disk(a: Path, b: Path) -> bool:
    try:
        return _existing(a).stat().st_dev == _existing(b).stat().st_dev
    except OSError:
        return False


def parse_size(text: str, flag: str = "--memory") -> int:
    """A size such as 4G, 512M, 2.5GB or a count of bytes (the value of ``flag``)."""
    t = text.strip().upper().removesuffix("B")
    units = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    try:
        if t and t[-1] in units:
            value = float(t[:-1]) * units[t[-1]]
        else:
            value = float(t)
    except ValueError:
        value = -1
    if not value > 0:
        raise CbmError(f"{flag} {text}: give a size such as 4G or 512M")
    return int(value)
