"""A capture fitted in row bands (parts, each reading its rows and halo alone): the same model file
as one fit of the whole, with and without patterns; parts done are not fitted again."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.capture.files import read_spec
from cbm.fitting.formats.exr.modelfile import read_model
from cbm.fitting.jobs import parts
from cbm.fitting.simulation.simulate import SimOptions, simulate


def _fit_whole(src, out, models, variant="hsh-lobe"):
    from cbm.cli import main

    assert main(["fit", str(src), "-o", str(out), "--models", ",".join(models), "--cbm-variant", variant]) == 0


def _fit_in_parts(src, out, models, count, folder, variant="hsh-lobe"):
    from cbm.cli.capture import fit_job_from_args

    setup = fit_job_from_args(("--models", ",".join(models), "--cbm-variant", variant)).setup(src)
    h, _ = parts.image_shape(setup.spec, setup.scale)
    plan = parts.plan_parts(h, count, parts.halo(setup))
    thr = parts.whole_steps(setup)
    for p in plan:
        parts.fit_part(setup, p, thr, folder)
    parts.assemble(setup, plan, folder, out)
    return plan


def _assert_same_model(a, b):
    ma, mb = read_model(a), read_model(b)
    assert sorted(ma.channels) == sorted(mb.channels)
    for name in ma.channels:
        assert np.array_equal(ma.channels[name], mb.channels[name]), name
    assert ma.meta.get("cbm") == mb.meta.get("cbm")
    assert ma.meta["fit"] == mb.meta["fit"]


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["hsh-lobe", "thesis"])
def test_the_real_icon_in_three_parts_is_the_whole_fit(real_capture, tmp_path, variant):
    models = ("ptm", "hsh", "cbm")
    _fit_whole(real_capture, tmp_path / "whole.exr", models, variant)
    plan = _fit_in_parts(real_capture, tmp_path / "parts.exr", models, 3, tmp_path / "p", variant)
    assert len(plan) == 3
    if variant == "thesis":  # its separation and classifier reach beyond a pixel: halos read
        assert all(p.read[0] < p.rows[0] or p.rows[0] == 0 for p in plan)
    else:  # per pixel
        assert all(p.read == p.rows for p in plan)
    _assert_same_model(tmp_path / "whole.exr", tmp_path / "parts.exr")
    assert not (tmp_path / "p").exists()  # the parts go once the model is written


def test_a_capture_with_patterns_in_four_parts_is_the_whole_fit(tmp_path):
    simulate(tmp_path / "cap", SimOptions(surface="sand", size=96, n_lights=12, n_heldout=0, n_patterns=4, seed=3))
    src = tmp_path / "cap" / "capture.json"
    _fit_whole(src, tmp_path / "whole.exr", ("ptm", "cbm"), "thesis")
    _fit_in_parts(src, tmp_path / "parts.exr", ("ptm", "cbm"), 4, tmp_path / "p", "thesis")
    _assert_same_model(tmp_path / "whole.exr", tmp_path / "parts.exr")


def test_parts_done_are_kept_and_missing_ones_refused(tmp_path):
    simulate(tmp_path / "cap", SimOptions(surface="granite", size=64, n_lights=10, n_heldout=0, n_patterns=0))
    from cbm.cli.capture import fit_job_from_args

    setup = fit_job_from_args(("--models", "ptm")).setup(tmp_path / "cap" / "capture.json")
    plan = parts.plan_parts(64, 2, parts.halo(setup))
    assert parts.halo(setup) == 0 and [p.rows for p in plan] == [(0, 32), (32, 64)]
    first = parts.fit_part(setup, plan[0], {}, tmp_path / "p")
    stamp = (first / "ptm.a0.npy").stat().st_mtime_ns
    parts.fit_part(setup, plan[0], {}, tmp_path / "p")  # a rerun: kept as it is
    assert (first / "ptm.a0.npy").stat().st_mtime_ns == stamp
    with pytest.raises(parts.CbmError, match="part-0001 are not fitted"):
        parts.assemble(setup, plan, tmp_path / "p", tmp_path / "m.exr")
    assert not (tmp_path / "m.exr").exists()


def test_a_capture_beyond_a_worker_s_memory_needs_parts_that_each_fit(tmp_path):
    from cbm.cli.capture import fit_job_from_args
    from cbm.fitting.jobs import memory

    simulate(tmp_path / "cap", SimOptions(surface="granite", size=256, n_lights=8, n_heldout=0, n_patterns=0))
    setup = fit_job_from_args(("--models", "ptm,cbm", "--cbm-variant", "thesis")).setup(
        tmp_path / "cap" / "capture.json"
    )
    whole = memory.plan_fit(setup.spec, 1.0, setup.options)
    per_row = (whole.stack_bytes + whole.output_bytes) / 256
    budget = int(whole.work_bytes + per_row * (64 + 2 * parts.halo(setup)))  # room for 64 rows and the halo
    count = parts.parts_needed(setup, budget)
    assert count == 4
    for p in parts.plan_parts(256, count, parts.halo(setup)):
        assert whole.work_bytes + per_row * (p.read[1] - p.read[0]) <= budget
    assert parts.parts_needed(setup, 10 * whole.memory_bytes) == 1
    assert parts.parts_needed(setup, whole.work_bytes + int(per_row * 2 * parts.halo(setup))) == 0  # halo alone
    rbf = fit_job_from_args(("--models", "ptm,rbf")).setup(tmp_path / "cap" / "capture.json")
    assert not parts.splittable(rbf) and parts.splittable(setup)
    assert read_spec(tmp_path / "cap" / "capture.json").lights == setup.spec.lights


def test_a_capture_whose_fit_streams_within_a_worker_s_memory_is_not_split(tmp_path, monkeypatch):
    from cbm.cli.capture import fit_job_from_args
    from cbm.fitting.jobs import batch, memory

    simulate(tmp_path / "cap", SimOptions(surface="granite", size=256, n_lights=8, n_heldout=0, n_patterns=0))
    fit = fit_job_from_args(("--models", "ptm,cbm"))
    setup = fit.setup(tmp_path / "cap" / "capture.json")
    monkeypatch.setattr(memory, "BAND_BYTES", 1)  # two bands of 128 rows
    streamed = memory.plan_fit(setup.spec, 1.0, setup.options, streamed=True)
    whole = memory.plan_fit(setup.spec, 1.0, setup.options, streamed.memory_bytes)
    assert streamed.band_rows == 128 and whole.spills  # loaded whole, it would not fit
    job = batch.Job("cap", str(tmp_path / "cap" / "capture.json"), str(tmp_path / "cap.exr"))
    limit = -(-streamed.memory_bytes // batch.WORKER_MEMORY_SHARE)  # the share of it the fit may use
    assert batch.parts_of(job, fit, None, int(limit) + 1) is None
    per_row = (whole.stack_bytes + whole.output_bytes) / 256
    tight = whole.work_bytes + per_row * 64  # parts of 64 rows fit; a band of 128 does not
    split = batch.parts_of(job, fit, None, int(tight / batch.WORKER_MEMORY_SHARE))
    assert split is not None and len(split[1]) == 4
