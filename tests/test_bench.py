"""`cbm bench --fit`: the table a user reads (timings are benchmarks, never asserted)."""

import re

import pytest

from cbm.fitting.core.errors import CbmError
from cbm.fitting.jobs.bench import compare_command, export_benchmark, fit_benchmark, process_benchmark


@pytest.mark.slow  # ~4 s: every step runs twice, then each fit again in a child process for its peak memory
def test_fit_benchmark_reports_every_step_the_ratio_and_peak_memory():
    table = fit_benchmark(size=48, n_lights=12, repeat=1)
    steps = ("one pass (decode)", "separation (approx.)", "ptm fit", "cbm fit", "cbm thesis fit", "thesis - separation")
    for step in steps:
        assert re.search(rf"^{re.escape(step)}\s+-?\d+\.\d{{3}}\s", table, re.M), step
    for step in ("one pass (decode)", "ptm fit", "cbm fit", "cbm thesis fit"):  # the cores each step kept busy
        cores = re.search(rf"^{re.escape(step)}\s+\S+\s+\S+\s+(\d+\.\d\d)\s", table, re.M)
        assert cores, step  # a number: CPU time over wall (noisy for steps of a few ms: 10 ms ticks)
    assert re.search(r"^cbm fit = \d+\.\d\dx the ptm fit \(target: at most 3x\)", table, re.M)
    assert re.search(r"cbm thesis fit after separation = -?\d+\.\d\dx the ptm fit \(target: at most 4x\)", table)
    for model in ("ptm", "cbm", "cbm thesis"):  # the peak column, measured in a fresh process
        peak = re.search(rf"^{model} fit\s+\S+\s+\S+\s+\S+\s+(\d+)$", table, re.M)
        assert peak and int(peak.group(1)) > 0, model


def test_process_benchmark_runs_cbm_fit_on_jpegs_and_reports_its_costs(tmp_path):
    table = process_benchmark(40, 10, ["ptm"], repeat=1, folder=tmp_path / "cap", fit_args=("--precision", "half"))
    row = re.search(r"^ptm\s+(\d+\.\d\d)\s+(\d+\.\d\d)\s+(\d+)\s+(\d+\.\d\d)\s+(\d+\.\d)$", table, re.M)
    assert row and float(row.group(1)) > 0 and int(row.group(3)) > 0 and float(row.group(4)) > 0, table
    assert "--precision half" in table
    assert len(list((tmp_path / "cap").glob("*.jpg"))) == 10  # the photos stay where the user asked
    lp = (tmp_path / "cap" / "dirs.lp").read_text().splitlines()
    assert lp[0] == "10" and lp[1].startswith("photo000.jpg ")


def test_process_benchmark_times_another_tools_command_interleaved_and_compares_outputs(tmp_path, capsys):
    import sys

    from cbm.cli import main

    writer = "import sys, pathlib, time; time.sleep(0.2); pathlib.Path(sys.argv[1]).write_bytes(bytes(3_000_000))"
    other = f"{sys.executable} -c '{writer}' {{out}}"
    assert (
        main(
            ["bench", "--process", "--size", "32", "--lights", "8", "--models", "ptm", "--repeat", "2"]
            + ["--keep", str(tmp_path / "cap"), "--compare", other]
        )
        == 0
    )
    table = capsys.readouterr().out
    row = re.search(r"^python\S*\s+(\d+\.\d\d)\s+(\d+\.\d\d)\s+\d+\s+\S+\s+3\.0$", table, re.M)
    assert row and float(row.group(1)) >= 0.2, table  # its own wall time and the 3 MB it wrote
    assert re.search(
        r"^cbm fit --models ptm / python\S*: \d+\.\d\dx the wall time \(medians\), 0\.\d\dx the output$", table, re.M
    ), table
    assert "compared: " in table and "2 interleaved runs" in table
    assert main(["bench", "--fit", "--compare", other]) == 2
    assert "goes with --process" in capsys.readouterr().err
    with pytest.raises(CbmError, match=r"say where the command writes with \{out\}"):
        compare_command("tool {dir}", tmp_path / "dirs.lp", tmp_path / "o")


def test_export_benchmark_times_an_hsh_folder_to_rti_and_ptm_and_their_ratio():
    table = export_benchmark(40, 30, repeat=1)
    assert table.startswith("export benchmark: cbm export of a 40x30 display-space HSH relight folder; ")
    assert re.search(r"^\.rti\s+\d+\.\d\d\s+1\.00$", table, re.M)
    assert re.search(r"^\.ptm\s+\d+\.\d\d\s+\d+\.\d\d$", table, re.M)
