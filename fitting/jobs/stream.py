"""A fit streamed into its model file: a band of the photos' rows read, fitted and written as its
tiles before the next band is read, so the fit holds one band of the stack and of the fitted
channels, never the whole, and needs no scratch file however large the capture.

It is the fit in row bands of :mod:`cbm.fitting.jobs.parts` done in one process, in order: each
model's image-wide step first (:func:`~cbm.fitting.jobs.parts.whole_steps`, from rows sampled down
the image), then every band given it, so the model file is the one a whole fit writes.  It serves
the models whose bands need nothing of the rows around them and whose errors pool (their kinds'
``parts``: PTM, HSH, the default CBM; not an RBF, whose PCA is image-wide, nor the thesis CBM),
of captures of JPEG or PNG photos at their stored size (:class:`~cbm.fitting.capture.load.RowReader`);
any other fit loads its capture whole (:func:`cbm.fitting.jobs.fit_job.fit_to_file` decides).

The model file's header is written before its first tile, but the training errors are known only
after the last: the header keeps room for them and they are put in place once every level is
written (:func:`~cbm.fitting.formats.exr.tiled.amend_attribute`).  A channel whose values turn
out too large for a half float (stored as float32 then, :func:`~cbm.fitting.formats.exr.modelfile.storage_dtype`)
starts the fit again with that channel in float32.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import RowReader
from cbm.fitting.core.progress import Progress
from cbm.fitting.jobs.parts import Setup, part_options, whole_steps
from cbm.fitting.jobs.pipeline import FitReport, compile_notice, fit_capture, peak_rss_mb

#: bytes of header room for each model's training error, whose digits are known only at the end
ROOM_PER_MODEL = 64


def streams(setup: Setup) -> bool:
    """Whether ``setup``'s models can be fitted band by band straight into the file (see the module
    docstring), its photos being of a type :class:`RowReader` reads (which judges them when it
    opens them)."""
    from cbm.fitting.models.registry import kinds

    known = kinds()
    asked = [known.get(m) for m in setup.options.models]
    return (
        setup.scale == 1.0
        and RowReader.takes(setup.spec)
        and all(k is not None and k.in_parts for k in asked)
        and all(k.parts.halo(setup.spec, setup.options) == 0 and k.parts.pooled(setup.options) for k in asked)
    )


def fits_streamed(setup: Setup, budget_bytes: int) -> bool:
    """Whether ``setup``'s fit streams into its file (:func:`streams`) in ``budget_bytes`` of memory."""
    from cbm.fitting.jobs import memory

    if not streams(setup):
        return False
    plan = memory.plan_fit(setup.spec, setup.scale, setup.options, budget_bytes, streamed=True)
    return plan.memory_bytes <= budget_bytes


class HalfOverflow(Exception):
    """A band's channel holds values a half float cannot: the fit starts again with it in float32."""

    def __init__(self, channel: str):
        super().__init__(channel)
        self.channel = channel


@dataclass
class Streamed:
    """What a streamed fit made: the fits' report (each model's seconds and training error pooled
    over the bands), the model's metadata, and the seconds spent reading the photos and writing
    the file (on threads of their own, beside the fit)."""

    report: FitReport
    meta: dict
    read_seconds: float = 0.0
    write_seconds: float = 0.0


def fit_streamed(
    setup: Setup, reader: RowReader, out: str | Path, rows: int, replace_file: bool = True, progress=None
) -> Streamed:
    """Fit ``setup``'s capture, read by ``reader`` (from its top row) in bands of ``rows``, into the
    model file ``out`` (atomically; over a file there only with ``replace_file``).  A fit started
    again (:class:`HalfOverflow`) rewinds the reader."""
    floats: set = set()
    while True:
        try:
            return _fit(setup, reader, Path(out), rows, replace_file, progress, floats)
        except HalfOverflow as exc:
            floats.add(exc.channel)
            reader.rewind()


def _fit(setup, reader, out, rows, replace_file, progress, floats) -> Streamed:
    from cbm.fitting.formats.exr.modelfile import PRECISIONS, model_writer, storage_dtype, writer_attributes
    from cbm.fitting.models.registry import PartRows, kinds

    h, w = reader.shape
    steps = whole_steps(setup) if rows < h else None  # one band: its fit is a whole fit
    known = kinds()
    done = Streamed(FitReport(), {})
    squares: dict[str, float] = {}
    writer = names = dtypes = None

    def read():
        t0 = time.perf_counter()
        capture = reader.read(rows)
        done.read_seconds += time.perf_counter() - t0
        return capture

    def write(planes: list[np.ndarray]) -> None:
        t0 = time.perf_counter()
        writer.write(planes)
        done.write_seconds += time.perf_counter() - t0

    label = f"fitting {', '.join(known[m].title for m in setup.options.models)}"
    try:
        # one band read ahead and one written behind the band being fitted, each on a thread
        with (
            compile_notice(setup.options),
            Progress(h, label, progress) as bar,
            ThreadPoolExecutor(1) as reading,
            ThreadPoolExecutor(1) as writing,
        ):
            ahead, behind = reading.submit(read), None
            for r0 in range(0, h, rows):
                capture = ahead.result()
                ahead = reading.submit(read) if r0 + rows < h else None  # (the future holds its band)
                n = capture.shape[0]
                options, bands = setup.options, {}
                if steps is not None:
                    options, bands = part_options(setup, steps, PartRows(r0, h, (0, n)))
                model, report = fit_capture(capture, replace(options, scratch=None, progress=False), bands)
                del capture
                for m, sec in report.seconds.items():
                    done.report.seconds[m] = done.report.seconds.get(m, 0.0) + sec
                    squares[m] = squares.get(m, 0.0) + n * report.rmse[m] ** 2
                if writer is None:
                    names = list(model.channels)
                    store = PRECISIONS[setup.precision][0]
                    dtypes = {c: np.float32 if c in floats else store for c in names}
                    done.meta = model.meta
                    done.meta["fit"]["scale"] = setup.scale
                    room = ROOM_PER_MODEL * len(report.rmse)
                    writer = model_writer(out, w, h, done.meta, dtypes, setup.precision, None, replace_file, room)
                for c in names:
                    if dtypes[c] == np.float16 and storage_dtype(model.channels[c], setup.precision) != np.float16:
                        raise HalfOverflow(c)
                if behind is not None:
                    behind.result()
                behind = writing.submit(write, [model.channels[c] for c in names])
                bar.advance(n)
            done.report.rmse = {m: math.sqrt(s / h) for m, s in squares.items()}
            done.meta["errors"] = {m: {"train_rmse": r} for m, r in done.report.rmse.items()}
            with Progress(1, f"writing {out.name}", enabled=False):  # the step, as a window shows it
                behind.result()
                t1 = time.perf_counter()
                writer.close(writer_attributes(done.meta, dtypes, w, h, setup.precision))
                done.write_seconds += time.perf_counter() - t1
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    done.report.peak_mb = peak_rss_mb()
    return done
