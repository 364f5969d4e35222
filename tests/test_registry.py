"""The model registry: a model declared once (a ModelKind) is fitted, planned for and split into
row bands by code that names no model."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.capture.capture import load_capture, read_spec
from cbm.fitting.jobs import memory, parts
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models import registry
from cbm.fitting.models.registry import Fitted, ModelKind


def _mean_photo(capture, options, space, band=None) -> Fitted:
    """A toy model: each pixel's mean over the photos, one channel."""
    rows = [t.full.mean(axis=(0, 3)) for t in capture.tiles()]
    mean = np.concatenate(rows, axis=0).astype(np.float32)
    return Fitted({"toy.mean": mean}, float(mean.std()), {"space": space, "note": "a toy"})


@pytest.fixture
def toy(monkeypatch):
    kind = ModelKind("toy", _mean_photo, channels=lambda options: 1, in_parts=False)
    registry.kinds()  # the built-in ones first
    monkeypatch.setitem(registry._KINDS, "toy", kind)
    return kind


def test_a_model_declared_in_the_registry_is_fitted_planned_and_kept_whole(toy, make_capture, hemisphere_lights):
    rng = np.random.default_rng(1)
    lp = make_capture([rng.integers(20, 230, (12, 10, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))
    assert list(registry.kinds()) == ["ptm", "hsh", "rbf", "cbm", "toy"]
    model, report = fit_capture(load_capture(lp, progress=False), FitOptions(models=("ptm", "toy"), progress=False))
    assert model.channels["toy.mean"].shape == (12, 10) and "ptm.a0" in model.channels
    assert model.meta["toy"] == {"space": "display", "note": "a toy"} and model.meta["fit"]["models"] == ["ptm", "toy"]
    assert report.rmse["toy"] > 0 and "toy" in report.seconds
    options = FitOptions(models=("ptm", "toy"))
    assert memory.channels_per_pixel(options) == memory.channels_per_pixel(FitOptions(models=("ptm",))) + 1
    setup = parts.Setup(read_spec(lp), 1.0, options, "float32")
    assert not parts.splittable(setup) and parts.splittable(
        parts.Setup(read_spec(lp), 1.0, FitOptions(("ptm",)), "float32")
    )


def test_an_unknown_model_is_named_with_those_there_are(make_capture, hemisphere_lights):
    from cbm.fitting.core.errors import CbmError

    rng = np.random.default_rng(2)
    lp = make_capture([rng.integers(20, 230, (6, 6, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))
    with pytest.raises(CbmError, match="unknown model nope; choose from ptm, hsh, rbf, cbm"):
        fit_capture(load_capture(lp, progress=False), FitOptions(models=("nope",), progress=False))
