"""Fit whole collections of captures on a Dask cluster (``cbm batch``).

Every capture found (a folder holding a ``capture.json``, one ``.lp``, or an RTIBuilder project's
``assembly-files/``; or the paths listed in a text file) is one task: the fit job that ``cbm fit``
runs (:func:`cbm.fitting.jobs.fit_job.fit_to_file`, its typed :class:`~cbm.fitting.jobs.fit_job.FitJob`), in
a worker process, to ``OUT/<its path under the root>.exr``.  Why Dask (``dask.distributed``): the same client
runs an embedded local cluster (nothing to set up) or an institution's cluster
(``--scheduler tcp://host:8786``); its scheduler re-runs the task of a worker that dies, and its
dashboard shows the workers at work.

- A model is written under a temporary name and renamed when whole (:mod:`cbm.fitting.core.atomic`),
  so a worker killed mid-task leaves no half-written file; the task runs again elsewhere.
- Finished captures (their model file there) are skipped when the batch is run again; temporary
  files of killed runs are removed first.
- A capture that fails (a damaged photo, a missing light file) is listed with its one-line error in
  the summary (``OUT/batch.json`` and the table printed); the others go on.
- Each worker fits with one thread per Dask thread (``CBM_THREADS``), so workers x threads is the
  cores used.
- A capture too big for a worker's memory (its stack and the fit's outputs beyond
  :data:`WORKER_MEMORY_SHARE` of the smallest worker's limit, and its fit one that does not stream
  into the file within it: :mod:`cbm.fitting.jobs.stream`), or every capture with ``parts``, is
  fitted in row bands spread over the workers (:mod:`cbm.fitting.jobs.parts`): one task for the CBM's
  image-wide step (the thesis's shadow thresholds, the default's lobe significance), one a part,
  one that writes the model; the parts wait in ``OUT/<name>.parts/`` until
  then, and a batch run again fits only the parts missing.  The same model as one fit.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from cbm.fitting.capture.files import capture_file_in
from cbm.fitting.core.atomic import os_error_text, write_text
from cbm.fitting.core.errors import CbmError
from cbm.fitting.jobs.fit_job import FitJob

SUMMARY = "batch.json"


@dataclass(frozen=True)
class Job:
    name: str  # the capture's path under the root: the model file's name
    capture: str  # the capture file (or folder) cbm fit reads
    out: str  # the model file


@dataclass
class Result:
    name: str
    status: str  # "fitted", "skipped" (done before), "failed"
    seconds: float = 0.0
    error: str = ""
    out: str = ""


def find_captures(source: str | Path) -> list[tuple[str, Path]]:
    """(name, capture file) of every capture under the folder ``source`` (not looking inside a
    capture's own folder), or listed one per line
    (a capture file or a folder; blank lines and ``#`` comments left out) in the text file ``source``."""
    source = Path(source)
    if source.is_file():
        found = []
        for line in source.read_text(encoding="utf-8", errors="replace").splitlines():
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            path = Path(text) if Path(text).is_absolute() else source.parent / text
            found.append((_name_of(path), path))
        return _unique(found)
    if not source.is_dir():
        raise CbmError(f"{source}: not found; give a folder of captures or a text file listing them")
    found = []
    seen: set[str] = set()  # real paths walked: folders linked in are followed, a loop of links once
    for here, subdirs, _ in os.walk(source, followlinks=True):
        folder = Path(here)
        real = os.path.realpath(here)
        if real in seen:
            subdirs[:] = []
            continue
        seen.add(real)
        subdirs[:] = sorted(d for d in subdirs if not d.startswith(".") and d != "assembly-files")
        try:
            path = capture_file_in(folder)
        except CbmError:
            continue
        subdirs[:] = []  # a capture's own folders (held-out photos, truth) are part of it
        rel = folder.relative_to(source)
        found.append((str(rel) if str(rel) != "." else source.name, path))
    found.sort()
    return _unique(found)


def _name_of(path: Path) -> str:
    return path.name if path.is_dir() else (path.parent.name or path.stem)


def _unique(found: list[tuple[str, Path]]) -> list[tuple[str, Path]]:
    seen: dict[str, int] = {}
    out = []
    for name, path in found:
        k = seen.get(name, 0)
        seen[name] = k + 1
        out.append((name if k == 0 else f"{name}-{k + 1}", path))
    return out


def plan_jobs(source: str | Path, out: str | Path) -> list[Job]:
    out = Path(out)
    return [Job(name, str(path), str(out / f"{name}.exr")) for name, path in find_captures(source)]


def remove_stale_temporaries(out: Path) -> int:
    """Temporary files a killed run left in ``out`` (``.<name>.<random>.exr``, never a model's own
    name); the count removed."""
    n = 0
    for tmp in out.rglob(".*.exr"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)
            n += 1
    return n


#: the share of a worker's memory limit a fit plans for: Dask's nanny restarts a worker past 95%
WORKER_MEMORY_SHARE = 0.75


def _worker_memory() -> int | None:
    """The memory limit of the Dask worker this runs in (None outside a worker, or unlimited)."""
    try:
        from distributed import get_worker

        limit = get_worker().memory_manager.memory_limit
    except (ImportError, ValueError, AttributeError):
        return None
    return int(limit) if limit else None


def parts_folder(job: Job) -> Path:
    """Where the parts of a capture fitted in row bands wait until its model is written."""
    return Path(job.out).with_suffix(".parts")


def _setup(job: Job, fit: FitJob):
    """The job's fit as a :class:`cbm.fitting.jobs.parts.Setup`, or None when its capture is bad (the
    whole fit's task then says what is wrong)."""
    try:
        return fit.setup(job.capture)
    except (CbmError, OSError):
        return None


def parts_of(job: Job, fit: FitJob, parts: int | None, worker_limit: int | None):
    """(Setup, parts) of a capture to fit in row bands, or None to fit it whole: ``parts`` of them
    if given, else as few as fit in :data:`WORKER_MEMORY_SHARE` of ``worker_limit`` when the whole
    fit does not, streamed into its file or loaded whole (:func:`cbm.fitting.jobs.stream.fits_streamed`,
    :func:`cbm.fitting.jobs.parts.parts_needed`)."""
    from cbm.fitting.jobs import parts as split
    from cbm.fitting.jobs import stream

    if parts == 1 or (parts is None and worker_limit is None):
        return None
    setup = _setup(job, fit)
    if setup is None or not split.splittable(setup):
        return None
    try:
        budget = int(worker_limit * WORKER_MEMORY_SHARE) if parts is None else 0
        if parts is None and stream.fits_streamed(setup, budget):
            return None
        count = parts or split.parts_needed(setup, budget)
        height, _ = split.image_shape(setup.spec, setup.scale)
    except (CbmError, OSError):
        return None
    if count <= 1:
        return None
    return setup, split.plan_parts(height, count, split.halo(setup))


def _threads(threads: int) -> None:
    os.environ["CBM_THREADS"] = str(threads)


def whole_steps_task(setup, threads: int = 1) -> dict:
    """The models' image-wide steps, once for all parts (a Dask task)."""
    from cbm.fitting.jobs import parts

    _threads(threads)
    return parts.whole_steps(setup)


def part_task(setup, part, steps: dict, folder: str, threads: int = 1) -> float:
    """Fit one part (a Dask task); its seconds."""
    from cbm.fitting.jobs import parts

    _threads(threads)
    t0 = time.perf_counter()
    parts.fit_part(setup, part, steps, folder)
    return time.perf_counter() - t0


def assemble_task(job: Job, setup, plan, part_seconds: list[float], threads: int = 1) -> Result:
    """Write the model of a capture fitted in parts (a Dask task); its errors come back as a failed result."""
    from cbm.fitting.jobs import parts

    _threads(threads)
    t0 = time.perf_counter()
    try:
        parts.assemble(setup, plan, parts_folder(job), job.out)
    except (CbmError, OSError) as exc:
        return Result(job.name, "failed", error=str(exc))
    return Result(job.name, "fitted", sum(part_seconds) + time.perf_counter() - t0, out=job.out)


def _worker_limit(client) -> int | None:
    """The smallest memory limit of the cluster's workers (None: unknown or unlimited)."""
    limits = [w.get("memory_limit") or 0 for w in client.scheduler_info().get("workers", {}).values()]
    return min(limits) if limits and min(limits) > 0 else None


def fit_task(job: Job, fit: FitJob, threads: int = 1) -> Result:
    """Fit one capture whole in this process (a Dask worker), planned for the worker's memory
    (:meth:`FitJob.within`); its errors come back as a failed result, never as an exception (the
    batch goes on)."""
    from cbm.fitting.jobs.fit_job import fit_to_file

    _threads(threads)
    fit = fit.within(_worker_memory(), WORKER_MEMORY_SHARE)
    fit = replace(fit, options=replace(fit.options, progress=False))
    t0 = time.perf_counter()
    Path(job.out).parent.mkdir(parents=True, exist_ok=True)
    try:
        fit_to_file(fit.spec(job.capture), job.out, fit)
    except (CbmError, OSError, MemoryError) as exc:
        return Result(job.name, "failed", time.perf_counter() - t0, _first_line(exc))
    except Exception as exc:  # a bug of ours: this capture fails, named, and the batch goes on
        return Result(job.name, "failed", time.perf_counter() - t0, f"internal error {_first_line(exc, True)}")
    return Result(job.name, "fitted", time.perf_counter() - t0, out=job.out)


def _first_line(exc: BaseException, named: bool = False) -> str:
    """An exception's message, its first line (a summary's line each), its type first if ``named``."""
    text = os_error_text(exc) if isinstance(exc, OSError) else str(exc)
    text = (text.splitlines() or [""])[0]
    return f"{type(exc).__name__}: {text}" if named else text


def format_summary(results: list[Result]) -> str:
    width = max([len(r.name) for r in results] + [7])
    lines = [f"{'capture':<{width}}  {'status':<8} {'seconds':>8}  error"]
    for r in results:
        seconds = f"{r.seconds:8.1f}" if r.status == "fitted" else f"{'':>8}"
        lines.append(f"{r.name:<{width}}  {r.status:<8} {seconds}  {r.error}".rstrip())
    counts = {s: sum(r.status == s for r in results) for s in ("fitted", "skipped", "failed")}
    lines.append(", ".join(f"{v} {k}" for k, v in counts.items()))
    return "\n".join(lines)


def write_summary(out: Path, results: list[Result]) -> Path:
    path = out / SUMMARY
    write_text(path, json.dumps({"captures": [asdict(r) for r in results]}, indent=1) + "\n")
    return path


def _submit(client, i: int, job: Job, fit: FitJob, threads: int, parts: int | None, limit: int | None):
    """The future of one capture's :class:`Result` and those of its parts: one task of the whole
    fit (no parts), or the tasks of its parts (:func:`parts_of`) ending in the one that writes the
    model."""
    split = parts_of(job, fit, parts, limit)
    key = f"fit-{i}-{job.name}"
    if split is None:
        return client.submit(fit_task, job, fit, threads, key=key, pure=False), []
    setup, plan = split
    folder = str(parts_folder(job))
    thr = client.submit(whole_steps_task, setup, threads, key=f"whole-steps-{i}-{job.name}", pure=False)
    done = [
        client.submit(part_task, setup, p, thr, folder, threads, key=f"part-{i}-{p.index}-{job.name}", pure=False)
        for p in plan
    ]
    return client.submit(assemble_task, job, setup, plan, done, threads, key=key, pure=False), done


def run_batch(
    source: str | Path,
    out: str | Path,
    fit: FitJob = FitJob(),
    scheduler: str | None = None,
    workers: int | None = None,
    threads: int = 1,
    memory_limit: str | None = None,
    retries: int = 2,
    progress: bool | None = None,
    on_start=None,
    parts: int | None = None,
) -> list[Result]:
    """Fit every capture of ``source`` into ``out`` as ``fit`` says (see the module docstring); ``on_start(client)``
    is called once the cluster is up (the CLI prints the dashboard's address there); ``parts``:
    fit every capture in that many row bands (default: only those too big for a worker)."""
    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    from cbm.fitting.core.progress import Progress

    out = Path(out)
    jobs = plan_jobs(source, out)
    if not jobs:
        raise CbmError(f"{source}: no captures found (a folder with a capture.json, an .lp or assembly-files/)")
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    results: dict[str, Result] = {}
    todo = []
    for job in jobs:
        if Path(job.out).is_file():
            results[job.name] = Result(job.name, "skipped", out=job.out)
            shutil.rmtree(parts_folder(job), ignore_errors=True)  # a run killed as it finished
        else:
            todo.append(job)
    if todo:
        if scheduler:
            cluster = None
            client = Client(scheduler)
        else:
            # a task whose worker dies runs again, up to ``retries`` times (the scheduler's count)
            with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
                cluster = LocalCluster(
                    n_workers=workers or max(1, (os.cpu_count() or 1) // threads),
                    threads_per_worker=threads,
                    processes=True,
                    memory_limit=memory_limit or "auto",
                    dashboard_address=":0",
                )
            client = Client(cluster)
        try:
            if on_start is not None:
                on_start(client)
            limit = _worker_limit(client)
            submitted = [_submit(client, i, job, fit, threads, parts, limit) for i, job in enumerate(todo)]
            by_key = {f.key: job for (f, _), job in zip(submitted, todo)}
            steps = [f for final, done in submitted for f in (*done, final)]  # the bar counts parts too
            label = "fitting captures" + (" and their row bands" if len(steps) > len(submitted) else "")
            with Progress(len(steps), label, progress) as bar:
                for future in as_completed(steps):
                    job = by_key.get(future.key)
                    if job is None:  # a part: its capture's last task says how it went
                        bar.advance()
                        continue
                    try:
                        results[job.name] = future.result()
                    except KilledWorker as exc:  # lost: its workers died more than ``retries`` times
                        results[job.name] = Result(job.name, "failed", error=f"worker lost: {exc}".splitlines()[0])
                    except Exception as exc:  # a part of it could not be fitted: named, and the batch goes on
                        text = str(exc) if isinstance(exc, (CbmError, OSError)) else f"{type(exc).__name__}: {exc}"
                        results[job.name] = Result(job.name, "failed", error=(text.splitlines() or [""])[0])
                    bar.advance()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    remove_stale_temporaries(out)  # of the tasks whose workers died (their reruns wrote the models)
    ordered = [results[j.name] for j in jobs]
    write_summary(out, ordered)
    return ordered
