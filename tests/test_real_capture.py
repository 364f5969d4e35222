"""The real 72-photo capture (assets/samples/icon): loads, fits, relights; PTM and
CBM errors on 8 held-out lights."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.capture.load import load_capture
from cbm.fitting.evaluation.heldout import evaluate_heldout, format_table, heldout_split
from cbm.fitting.evaluation.metrics import error_stats
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture


@pytest.fixture(scope="module")
def real_fit(tmp_path_factory, real_capture):
    train, held = heldout_split(real_capture, tmp_path_factory.mktemp("real"))
    cap = load_capture(train, scale=0.5)  # 201x198: keeps the suite fast; the README has full size
    model, _ = fit_capture(cap, FitOptions(progress=False))
    return model, load_capture(held, scale=0.5)


def test_real_capture_fits_and_relights(real_fit, tmp_path, real_capture):
    model, held = real_fit
    assert model.models == ["ptm", "cbm"]
    for name, arr in model.channels.items():
        assert np.isfinite(arr).all(), name
    result = evaluate_heldout(model, held)
    print("\n" + format_table(result, "icon, 8 held-out lights, scale 0.5"))
    # both must beat the light-independent guess (the mean training photo at every held-out light):
    # this icon's varnish makes brightness jump between neighbouring lights, so errors stay large
    train, _ = heldout_split(real_capture, tmp_path)
    mean_photo = load_capture(train, scale=0.5).tile(0, held.shape[0]).full.mean(axis=0)
    baseline = error_stats(
        np.broadcast_to(mean_photo, held.tile(0, held.shape[0]).full.shape), held.tile(0, held.shape[0]).full
    ).rmse
    for m in ("ptm", "cbm"):
        assert result.overall[m].rmse < baseline, (m, result.overall[m].rmse, baseline)
    # the default CBM follows the varnish's gloss where PTM's biquadratic cannot: at most 0.75 of its error
    assert result.overall["cbm"].rmse <= 0.75 * result.overall["ptm"].rmse
