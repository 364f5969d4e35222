"""The model registry: a model declared once (a ModelKind) is fitted, planned for and split into
row bands, written and read back, rendered in numpy and GLSL and offered by the command line, by
code that names no model (the viewer's half: tests/test_viewer.py)."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.capture.files import read_spec
from cbm.fitting.capture.load import load_capture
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


def test_a_model_declared_in_a_test_alone_is_fitted_written_read_and_rendered_by_every_part(
    toy_model, make_capture, hemisphere_lights, tmp_path, cli_ctx, capsys
):
    """The toy model of conftest, declared in the test and nowhere else: ``cbm fit --models toy``
    writes it, the file reads back holding it, the numpy renderer and the GLSL render core draw it
    alike, and ``cbm render --model toy`` and ``cbm relight --model toy`` take it."""
    from cbm.cli import main
    from cbm.fitting.core.colour import to_uint8
    from cbm.fitting.core.lights import make_light
    from cbm.fitting.formats.exr.modelfile import read_model
    from cbm.fitting.models.reference import render
    from cbm.viewer.headless import render_image

    rng = np.random.default_rng(3)
    albedo = rng.uniform(0.2, 0.8, (16, 20, 3))
    dirs = hemisphere_lights(10)
    photos = [to_uint8(albedo * d[2], "srgb") for d in dirs]
    lp = make_capture(photos, dirs)
    out = tmp_path / "toy.exr"
    assert main(["fit", str(lp), "--models", "toy", "-o", str(out), "--precision", "float32"]) == 0
    model = read_model(out)
    assert model.models == ["toy"] and model.meta["toy"] == {"space": "linear"}
    fitted = model.stack(("toy.R", "toy.G", "toy.B"))
    assert np.abs(fitted - albedo).max() < 0.01  # 8-bit photos of an exact albedo

    light = make_light((0.3, -0.2, 0.93))
    numpy_render = render(model, "toy", [light])
    assert np.allclose(numpy_render, fitted * light.direction[2], atol=1e-6)
    gpu = render_image(model, "toy", [light], ctx=cli_ctx).astype(int)
    assert np.abs(gpu - to_uint8(numpy_render, "srgb").astype(int)).max() <= 1

    png = tmp_path / "toy.png"
    assert main(["render", str(out), "--model", "toy", "--light", "0.3,-0.2,0.93", "-o", str(png)]) == 0
    assert main(["relight", str(out), "--light", "0.3,-0.2,0.93", "-o", str(tmp_path / "relit.png")]) == 0
    assert main(["info", str(out)]) == 0 and "toy" in capsys.readouterr().out
