"""`cbm bench --fit`: the table a user reads (timings are benchmarks, never asserted)."""

import re

import pytest

from cbm.fitting.bench import fit_benchmark


@pytest.mark.slow  # ~4 s: every step runs twice, then each fit again in a child process for its peak memory
def test_fit_benchmark_reports_every_step_the_ratio_and_peak_memory():
    table = fit_benchmark(size=48, n_lights=12, repeat=1)
    for step in ("one pass (decode)", "separation (approx.)", "ptm fit", "cbm fit", "cbm fit - separation"):
        assert re.search(rf"^{re.escape(step)}\s+\d+\.\d{{3}}\s", table, re.M), step
    assert re.search(r"cbm fit after separation = \d+\.\d\dx the ptm fit \(target: at most 4x\)", table)
    for model in ("ptm", "cbm"):  # the peak column, measured in a fresh process
        peak = re.search(rf"^{model} fit\s+\S+\s+\S+\s+(\d+)$", table, re.M)
        assert peak and int(peak.group(1)) > 0, model
