"""The readers against mutated inputs: only a one-line CbmError escapes (scripts/fuzz.py; `make fuzz`
runs the long campaign)."""

from __future__ import annotations

import io

import pytest


@pytest.mark.slow
def test_mutated_inputs_give_clean_errors(tmp_path, load_script):
    log = io.StringIO()
    result = load_script("fuzz").run(3000, seed=12345, root=tmp_path, out=log)
    table = result["table"]
    assert sum(c["cases"] for c in table.values()) == 3000
    assert all(c["clean"] > 0 for c in table.values()), log.getvalue()  # every kind is exercised
    assert not result["failures"], log.getvalue()
