"""Fit whole collections of captures on a Dask cluster (``cbm batch``).

Every capture found (a folder holding a ``capture.json``, one ``.lp``, or an RTIBuilder project's
``assembly-files/``; or the paths listed in a text file) is one task: ``cbm fit`` of it, in a worker
process, to ``OUT/<its path under the root>.exr``.  Why Dask (``dask.distributed``): the same client
runs an embedded local cluster (nothing to set up) or an institution's cluster
(``--scheduler tcp://host:8786``); its scheduler re-runs the task of a worker that dies, and its
dashboard shows the workers at work.

- A model is written under a temporary name and renamed when whole (:mod:`cbm.fitting.io.atomic`),
  so a worker killed mid-task leaves no half-written file; the task runs again elsewhere.
- Finished captures (their model file there) are skipped when the batch is run again; temporary
  files of killed runs are removed first.
- A capture that fails (a damaged photo, a missing light file) is listed with its one-line error in
  the summary (``OUT/batch.json`` and the table printed); the others go on.
- Each worker fits with one thread per Dask thread (``CBM_THREADS``), so workers x threads is the
  cores used.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from cbm.fitting.errors import CbmError
from cbm.fitting.io.atomic import write_text
from cbm.fitting.io.capture import capture_file_in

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


def with_memory(fit_args: tuple[str, ...], worker_limit: int | None) -> tuple[str, ...]:
    """``fit_args`` with ``--memory`` at :data:`WORKER_MEMORY_SHARE` of the worker's limit, unless
    given: a capture whose stack does not fit beside the fit's work then keeps it in a scratch file,
    instead of growing until the nanny kills the worker (again on every retry)."""
    if worker_limit is None or any(a == "--memory" or a.startswith("--memory=") for a in fit_args):
        return tuple(fit_args)
    return (*fit_args, "--memory", str(int(worker_limit * WORKER_MEMORY_SHARE)))


def fit_job(job: Job, fit_args: tuple[str, ...], threads: int = 1) -> Result:
    """Run ``cbm fit`` of one capture in this process (a Dask worker); its errors come back as a
    failed result, never as an exception (the batch goes on)."""
    import contextlib
    import io

    from cbm.cli import main

    os.environ["CBM_THREADS"] = str(threads)
    fit_args = with_memory(fit_args, _worker_memory())
    t0 = time.perf_counter()
    err, log = io.StringIO(), io.StringIO()
    Path(job.out).parent.mkdir(parents=True, exist_ok=True)
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(log):
        try:
            rc = main(["fit", job.capture, "-o", job.out, *fit_args])  # no bar: stderr is not a terminal
        except SystemExit as exc:  # argparse: a bad option among fit_args
            rc = exc.code if isinstance(exc.code, int) else 2
        except Exception as exc:  # a bug of ours: this capture fails, named, and the batch goes on
            print(f"cbm: internal error {type(exc).__name__}: {exc}", file=sys.stderr)
            rc = 1
    seconds = time.perf_counter() - t0
    if rc == 0:
        return Result(job.name, "fitted", seconds, out=job.out)
    lines = [l for l in err.getvalue().splitlines() if l.strip()]
    reason = lines[-1].removeprefix("cbm: ") if lines else f"cbm fit exited with {rc}"
    return Result(job.name, "failed", seconds, reason)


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


def run_batch(
    source: str | Path,
    out: str | Path,
    fit_args: tuple[str, ...] = (),
    scheduler: str | None = None,
    workers: int | None = None,
    threads: int = 1,
    memory_limit: str | None = None,
    retries: int = 2,
    progress: bool | None = None,
    on_start=None,
) -> list[Result]:
    """Fit every capture of ``source`` into ``out`` (see the module docstring); ``on_start(client)``
    is called once the cluster is up (the CLI prints the dashboard's address there)."""
    import dask
    from distributed import Client, LocalCluster, as_completed

    from cbm.fitting.progress import Progress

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
            futures = [
                client.submit(fit_job, job, tuple(fit_args), threads, key=f"fit-{i}-{job.name}", pure=False)
                for i, job in enumerate(todo)
            ]
            by_key = {f.key: job for f, job in zip(futures, todo)}
            with Progress(len(futures), "fitting captures", progress) as bar:
                for future in as_completed(futures):
                    job = by_key[future.key]
                    try:
                        results[job.name] = future.result()
                    except Exception as exc:  # lost: its workers died more than ``retries`` times
                        results[job.name] = Result(job.name, "failed", error=f"worker lost: {exc}".splitlines()[0])
                    bar.advance()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    remove_stale_temporaries(out)  # of the tasks whose workers died (their reruns wrote the models)
    ordered = [results[j.name] for j in jobs]
    write_summary(out, ordered)
    return ordered
