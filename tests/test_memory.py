"""A fit's memory plan: what it says up front, what spills to scratch files, and that a spilled fit
writes the model a fit in memory writes."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.cli import main
from cbm.fitting.capture.files import read_spec
from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.exr.modelfile import read_model
from cbm.fitting.jobs.memory import check_disk, parse_size, plan_fit
from cbm.fitting.jobs.pipeline import FitOptions
from cbm.fitting.simulation.simulate import SimOptions, simulate


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return simulate(
        tmp_path_factory.mktemp("cap") / "cap",
        SimOptions(surface="sand", size=48, n_lights=14, n_heldout=0, n_patterns=0),
    )


def test_sizes_read_as_people_write_them():
    assert parse_size("4G") == 4 << 30 and parse_size("512M") == 512 << 20 and parse_size("2.5GB") == int(2.5 * 2**30)
    assert parse_size("1000") == 1000
    for bad in ("lots", "-3G", "0", ""):
        with pytest.raises(CbmError, match=r"--memory .*: give a size such as 4G"):
            parse_size(bad)


def test_the_plan_counts_the_stack_and_spills_it_past_the_memory_allowed(capture):
    spec = read_spec(capture)
    plan = plan_fit(spec, 1.0, FitOptions(models=("ptm", "cbm")))
    assert plan.stack_bytes == 14 * 48 * 48 * 3  # 8-bit photos, one byte a sample
    assert not plan.spill_stack and not plan.spill_outputs and not plan.worth_saying
    tight = plan_fit(spec, 1.0, FitOptions(models=("ptm", "cbm")), 1 << 20)
    assert tight.spill_stack and tight.scratch_bytes >= tight.stack_bytes and tight.worth_saying
    assert "in a scratch file" in tight.describe(capture.parent) and "1.0 GB allowed" not in tight.describe(
        capture.parent
    )
    assert plan_fit(spec, 0.5, FitOptions(models=("ptm",))).stack_bytes == 14 * 24 * 24 * 3


def test_nothing_goes_to_disk_while_the_whole_fit_fits_the_memory_allowed(tmp_path):
    from PIL import Image

    Image.new("RGB", (3000, 3000)).save(tmp_path / "big.png")  # 9 MP: the header is what the plan reads
    (tmp_path / "dirs.lp").write_text("20\n" + "".join(f"big.png 0.{i:02d} 0.1 0.9\n" for i in range(20)))
    spec = read_spec(tmp_path / "dirs.lp")
    options = FitOptions(models=("ptm", "cbm"))
    roomy = plan_fit(spec, 1.0, options, 64 << 30)
    assert roomy.output_bytes > 1 << 30 and not roomy.spills and roomy.scratch_bytes == 0
    assert "disk:" not in roomy.describe(tmp_path)
    whole = roomy.work_bytes + roomy.stack_bytes + roomy.output_bytes
    tight = plan_fit(spec, 1.0, options, whole - 1)  # the channels go, the stack stays
    assert tight.spill_outputs and not tight.spill_stack and tight.scratch_bytes == tight.output_bytes
    said = tight.describe(tmp_path)
    assert "the fitted channels go to disk: the stack" in said and "would take" in said, said
    tighter = plan_fit(spec, 1.0, options, roomy.work_bytes + roomy.stack_bytes - 1)
    assert tighter.spill_outputs and tighter.spill_stack and "the stack and the fitted channels go" in tighter.why


def test_a_disk_too_small_is_refused_before_any_work(capture, monkeypatch):
    import shutil

    plan = plan_fit(read_spec(capture), 1.0, FitOptions(models=("ptm", "cbm")), 1 << 20)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10**12, 10**12 - 10, 10))
    with pytest.raises(CbmError, match=r"GB free, but this fit needs up to .* --scratch DIR"):
        check_disk(plan, capture.parent, capture.parent / "m.exr")


def test_a_fit_loaded_whole_whose_photos_spill_to_scratch_writes_the_same_model(capture, tmp_path, capsys):
    whole = ["--models", "ptm,rbf"]  # an RBF's PCA is image-wide: its capture is loaded whole
    assert main(["fit", str(capture), "-o", str(tmp_path / "a.exr"), *whole]) == 0
    assert not capsys.readouterr().out.startswith("memory:")  # a small fit is not worth a plan line
    tight = ["--memory", "1M", "--scratch", str(tmp_path)]
    assert main(["fit", str(capture), "-o", str(tmp_path / "b.exr"), *whole, *tight]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("memory: ") and "stack in a scratch file" in first and str(tmp_path) in first
    a, b = read_model(tmp_path / "a.exr"), read_model(tmp_path / "b.exr")
    assert all(np.array_equal(a.channels[k], b.channels[k]) for k in a.channels)
    assert not list(tmp_path.glob("cbm-scratch-*"))  # the scratch files are gone
