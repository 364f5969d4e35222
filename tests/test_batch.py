"""`cbm batch`: a collection fitted on a 2-worker local Dask cluster, as sequential fits would, a
worker killed mid-task, a damaged capture listed, a rerun skipping what is done."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from cbm.cli import main
from cbm.cli.capture import fit_job_from_args
from cbm.fitting.formats.exr.modelfile import read_model
from cbm.fitting.jobs.batch import find_captures, run_batch
from cbm.fitting.simulation.simulate import SimOptions, simulate

pytestmark = pytest.mark.slow  # a Dask cluster starts in each test (~3 s)

#: the fits the batches here are asked for, as ``--fit-args`` gives them
PTM = fit_job_from_args(("--models", "ptm"))
PTM_CBM = fit_job_from_args(("--models", "ptm,cbm"))


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    root = tmp_path_factory.mktemp("museum")
    for i, name in enumerate(("coin", "drawers/tablet", "drawers/seal")):
        simulate(root / name, SimOptions(surface="granite", size=64, n_lights=16, n_heldout=0, n_patterns=0, seed=i))
    bad = root / "drawers" / "broken"
    bad.mkdir()
    (bad / "dirs.lp").write_text("2\nmissing.png 0 0 1\nalso.png 0.5 0 0.8\n")
    return root


def _same(a, b):
    ma, mb = read_model(a), read_model(b)
    return set(ma.channels) == set(mb.channels) and all(
        np.array_equal(ma.channels[k], mb.channels[k]) for k in ma.channels
    )


def test_captures_are_found_under_the_folder_and_named_by_their_path(collection):
    names = [n for n, _ in find_captures(collection)]
    assert names == ["coin", "drawers/broken", "drawers/seal", "drawers/tablet"]


def test_a_batch_matches_sequential_fits_lists_failures_and_skips_on_rerun(collection, tmp_path):
    out = tmp_path / "models"
    results = run_batch(collection, out, PTM, workers=2, progress=False)
    status = {r.name: r.status for r in results}
    assert status == {
        "coin": "fitted",
        "drawers/broken": "failed",
        "drawers/seal": "fitted",
        "drawers/tablet": "fitted",
    }
    broken = next(r for r in results if r.name == "drawers/broken")
    assert "missing.png" in broken.error and "\n" not in broken.error
    # the same coefficients as cbm fit of each capture on its own
    assert (
        main(["fit", str(collection / "coin" / "capture.json"), "--models", "ptm", "-o", str(tmp_path / "c.exr")]) == 0
    )
    assert _same(out / "coin.exr", tmp_path / "c.exr")
    summary = json.loads((out / "batch.json").read_text())
    assert [c["status"] for c in summary["captures"]] == ["fitted", "failed", "fitted", "fitted"]
    again = run_batch(collection, out, PTM, workers=2, progress=False)
    assert {r.name: r.status for r in again} == {
        **status,
        "coin": "skipped",
        "drawers/seal": "skipped",
        "drawers/tablet": "skipped",
    }


def test_captures_fitted_in_row_bands_across_workers_match_whole_fits(collection, tmp_path):
    out = tmp_path / "models"
    results = run_batch(collection, out, PTM_CBM, workers=2, progress=False, parts=3)
    assert {r.name: r.status for r in results if r.name != "drawers/broken"} == dict.fromkeys(
        ("coin", "drawers/seal", "drawers/tablet"), "fitted"
    )
    args = ["--models", "ptm,cbm", "-o", str(tmp_path / "c.exr")]
    assert main(["fit", str(collection / "coin" / "capture.json"), *args]) == 0
    assert _same(out / "coin.exr", tmp_path / "c.exr")
    assert not list(out.rglob("*.parts"))  # the parts go once the model is written


@pytest.mark.parametrize("parts", [None, 3], ids=["whole", "in parts"])
def test_a_worker_killed_mid_task_costs_a_retry_never_a_half_written_file(collection, tmp_path, parts):
    out = tmp_path / "models"
    killed = []

    def kill_a_busy_worker(client):
        pids = client.run(os.getpid)  # worker address -> its process

        def watch():
            deadline = time.time() + 60
            while time.time() < deadline and not killed:
                busy = [w for w, keys in client.processing().items() if keys]
                if busy:
                    time.sleep(0.3)  # well into the fit
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                time.sleep(0.05)

        threading.Thread(target=watch, daemon=True).start()

    results = run_batch(collection, out, PTM_CBM, workers=2, progress=False, on_start=kill_a_busy_worker, parts=parts)
    assert killed, "no worker was busy to kill"
    assert {r.name: r.status for r in results if r.name != "drawers/broken"} == dict.fromkeys(
        ("coin", "drawers/seal", "drawers/tablet"), "fitted"
    )
    assert not [p for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".parts"]  # nothing half-written
    for name in ("coin", "drawers/seal", "drawers/tablet"):
        read_model(out / f"{name}.exr")  # every model whole and readable


def test_a_fit_in_a_worker_plans_for_the_worker_s_memory():
    assert PTM.within(4_000_000_000, 0.75).memory == 3_000_000_000
    given = fit_job_from_args(("--models", "ptm", "--memory", "1G"))
    assert given.within(4_000_000_000, 0.75).memory == given.memory == 1 << 30  # the user's word stands
    assert PTM.within(None, 0.75) == PTM  # not in a worker, or no limit


def test_batch_fit_options_are_cbm_fits_and_a_wrong_one_is_said_before_any_worker_starts(tmp_path, capsys):
    assert fit_job_from_args(("--models", "ptm")) == PTM
    assert main(["batch", str(tmp_path), "-o", str(tmp_path / "m"), "--fit-args", "--no-such-option"]) == 2
    assert "--fit-args --no-such-option: not options of cbm fit" in capsys.readouterr().err
    assert main(["batch", str(tmp_path), "-o", str(tmp_path / "m"), "--fit-args", "--sphere", "auto"]) == 2
    assert "find lights with cbm lights first" in capsys.readouterr().err


def test_folders_linked_into_the_collection_are_followed_once(collection, tmp_path):
    (tmp_path / "linked").symlink_to(collection / "coin", target_is_directory=True)
    (tmp_path / "loop").mkdir()
    (tmp_path / "loop" / "back").symlink_to(tmp_path, target_is_directory=True)
    assert [n for n, _ in find_captures(tmp_path)] == ["linked"]
