"""``cbm batch``: fit every capture of a folder (or a list) on a Dask cluster."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cbm.cli.command import JSON, Command, UsageError, arg


def run_batch(a: argparse.Namespace) -> int:
    from dataclasses import asdict

    from cbm.cli.capture import fit_job_from_args
    from cbm.fitting.jobs.batch import format_summary, run_batch

    if a.out.exists() and not a.out.is_dir():
        raise UsageError(f"-o {a.out}: is a file; give the folder the models go to")
    if a.parts is not None and a.parts < 1:
        raise UsageError(f"--parts {a.parts}: give 1 or more row bands a capture")

    def started(client) -> None:
        workers = len(client.scheduler_info().get("workers", {}))
        where = a.scheduler or "a local cluster"
        print(f"{where}: {workers} workers; dashboard {client.dashboard_link}", file=sys.stderr, flush=True)

    fit = fit_job_from_args(tuple(a.fit_args))  # a bad option said before any cluster starts
    results = run_batch(
        a.source,
        a.out,
        fit,
        scheduler=a.scheduler,
        workers=a.workers,
        threads=a.threads,
        memory_limit=a.memory_limit,
        retries=a.retries,
        on_start=started,
        parts=a.parts,
    )
    if a.json:
        print(json.dumps({"captures": [asdict(r) for r in results]}, indent=1))
    else:
        print(format_summary(results))
        print(f"summary: {a.out / 'batch.json'}")
    return 1 if any(r.status == "failed" for r in results) else 0


COMMANDS = (
    Command(
        "batch",
        "fit every capture of a folder or list on a Dask cluster",
        "Fit each capture found under SOURCE (every folder with a capture.json, one .lp, or an RTIBuilder "
        "project's assembly-files/) or listed in the text file SOURCE (one capture file or folder a line) "
        "as a Dask task, into OUT/<its path>.exr: an embedded local cluster by default, or --scheduler to "
        "use a running one. Models are written atomically; a rerun skips the captures whose model is "
        "there; a capture that fails is listed with its error in the summary (OUT/batch.json) and the "
        "rest go on; the task of a worker that dies runs again. A capture too big for a worker's memory (or "
        "each, with --parts) is fitted in row bands on several workers (PTM, HSH, CBM; an RBF is fitted "
        "whole). Exits 1 if any capture failed.",
        (
            "cbm batch museum/ -o models/",
            "cbm batch todo.txt -o models/ --scheduler tcp://10.0.0.5:8786 --fit-args --models ptm,hsh",
            "cbm batch big/ -o models/ --parts 8",
        ),
        (
            arg("source", type=Path, help="folder of captures (searched below), or a text file listing them"),
            arg("-o", "--out", type=Path, required=True, help="folder for the model files and batch.json"),
            arg("--scheduler", default=None, help="address of a running Dask scheduler (default: a local cluster)"),
            arg("--workers", type=int, default=None, help="local cluster: worker processes (default: one a core)"),
            arg("--threads", type=int, default=1, help="threads a worker fits with (default 1)"),
            arg(
                "--memory-limit",
                default=None,
                metavar="SIZE",
                help="local cluster: memory of each worker, e.g. 4GB (default: the machine's share a worker)",
            ),
            arg(
                "--retries",
                type=int,
                default=2,
                help="local cluster: times a capture runs again when its worker dies (default 2)",
            ),
            arg(
                "--parts",
                type=int,
                default=None,
                metavar="N",
                help="fit every capture in N row bands spread over the workers (the same model as one fit); "
                "default: only a capture too big for a worker's memory, in as few bands as fit",
            ),
            arg(
                "--fit-args",
                nargs=argparse.REMAINDER,
                default=[],
                metavar="ARG",
                help="options for every cbm fit, e.g. --fit-args --models ptm --precision float32 (last option)",
            ),
            JSON,
        ),
        run_batch,
    ),
)
