"""Every command on every kind of file with no --model: the file's own model (the best it holds),
normal maps from any model, and outputs that are replaced only when the user says so."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from cbm.cli import COMMANDS, build_parser, main
from cbm.cli.command import UsageError
from cbm.fitting.core.images import read_image
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import surface_normals
from cbm.fitting.models.views import own_model
from cbm.fitting.simulation.synthetic import synthetic_model
from cbm.viewer.app import sample_model_file

LIGHT = "0.3,-0.2,0.93"


@pytest.fixture(scope="module")
def files(tmp_path_factory, real_capture) -> dict[str, Path]:
    """Every kind of file the commands open, made from the real icon capture at a tenth of its
    size: model files of all four models, of HSH alone and of RBF alone; its .ptm and .rti
    exports; relight folders of each basis; and the bundled sample."""
    d = tmp_path_factory.mktemp("files")
    out = {}
    for name, models in (("all.exr", "ptm,hsh,rbf,cbm"), ("hsh.exr", "hsh"), ("rbf.exr", "rbf")):
        assert main(["fit", str(real_capture), "-o", str(d / name), "--models", models, "--scale", "0.1"]) == 0
        out[name] = d / name
    for name, extra in (("icon.ptm", []), ("icon.rti", [])) + tuple(
        (f"web_{m}", ["--format", "relight", "--model", m]) for m in ("ptm", "hsh", "rbf")
    ):
        assert main(["export", str(d / "all.exr"), "-o", str(d / name), *extra]) == 0
        out[name] = d / name
    with sample_model_file() as sample:
        out["sample.exr"] = d / "sample.exr"
        shutil.copy(sample, out["sample.exr"])
    return out


#: the model each file's commands use when no --model is given
OWN = {
    "all.exr": "cbm",
    "hsh.exr": "hsh",
    "rbf.exr": "rbf",
    "icon.ptm": "ptm",
    "icon.rti": "hsh",
    "web_ptm": "ptm",
    "web_hsh": "hsh",
    "web_rbf": "rbf",
    "sample.exr": "cbm",
}


@pytest.mark.parametrize("name", OWN)
def test_relight_with_no_model_renders_the_files_own_model(files, tmp_path, name):
    f = files[name]
    assert own_model(load_any_model(f)) == OWN[name]
    assert main(["relight", str(f), "--light", LIGHT, "-o", str(tmp_path / "own.png")]) == 0
    assert main(["relight", str(f), "--light", LIGHT, "--model", OWN[name], "-o", str(tmp_path / "asked.png")]) == 0
    np.testing.assert_array_equal(read_image(tmp_path / "own.png"), read_image(tmp_path / "asked.png"))


@pytest.mark.parametrize("name", OWN)
def test_a_normal_map_comes_from_any_file_with_no_model_given(files, tmp_path, capsys, name):
    capsys.readouterr()
    assert main(["export", str(files[name]), "--normals", str(tmp_path / "n.png")]) == 0
    assert f"normals from the {OWN[name].upper()}" in capsys.readouterr().out
    n = read_image(tmp_path / "n.png").astype(float) / 127.5 - 1.0
    assert np.median(n[..., 2]) > 0.8  # a painted panel faces the camera
    assert np.abs(np.linalg.norm(n, axis=-1) - 1.0).mean() < 0.02  # unit vectors, as 8 bits hold them


@pytest.mark.parametrize("which", ["hsh", "rbf"])
def test_hsh_and_rbf_normals_follow_the_surface(which):
    """On a bumpy Lambertian checkerboard whose normals are known (the thesis CBM's direct term is
    albedo times the normal), HSH's and RBF's normals agree with them to a few degrees."""
    model = synthetic_model(48, 64, extra=("hsh", "rbf"))
    truth = surface_normals(model, "cbm")
    angle = np.degrees(np.arccos(np.clip((surface_normals(model, which) * truth).sum(-1), -1.0, 1.0)))
    assert angle.mean() < {"hsh": 1.0, "rbf": 3.0}[which] and angle.max() < 6.0


def test_the_own_model_is_the_best_a_file_holds():
    """The default CBM, then HSH, RBF, the thesis's CBM, PTM (their order at held-out lights)."""

    class Holds:
        def __init__(self, models, variant=None):
            self.models, self.cbm_variant = models, variant

    assert own_model(Holds(["ptm", "cbm", "hsh", "rbf"], "hsh-lobe")) == "cbm"
    assert own_model(Holds(["ptm", "cbm", "hsh", "rbf"], "thesis")) == "hsh"
    assert own_model(Holds(["ptm", "cbm", "rbf"], "thesis")) == "rbf"
    assert own_model(Holds(["ptm", "cbm"], "thesis")) == "cbm"
    assert own_model(Holds(["ptm"])) == "ptm"
    with pytest.raises(ValueError):
        own_model(Holds([]))


def test_another_tools_file_asked_for_a_model_it_lacks_says_what_to_ask_for(files, tmp_path, capsys):
    capsys.readouterr()
    assert main(["relight", str(files["icon.rti"]), "--model", "ptm", "--light", LIGHT, "-o", str(tmp_path / "x.png")])
    err = capsys.readouterr().err
    assert "has no PTM coefficients (it holds: hsh); give --model hsh" in err and "refit" not in err
    assert main(["relight", str(files["hsh.exr"]), "--model", "ptm", "--light", LIGHT, "-o", str(tmp_path / "x.png")])
    assert "refit with cbm fit --models ptm" in capsys.readouterr().err  # a fitted file can be refitted


def test_an_existing_model_or_export_is_replaced_only_when_the_user_says_so(files, tmp_path, capsys, real_capture):
    model = tmp_path / "m.exr"
    shutil.copy(files["all.exr"], model)
    before = model.read_bytes()
    fit = ["fit", str(real_capture), "-o", str(model), "--models", "ptm", "--scale", "0.1"]
    capsys.readouterr()
    assert main(fit) == 2
    assert f"{model} exists; give --force to replace it" in capsys.readouterr().err
    assert model.read_bytes() == before and load_any_model(model).models == ["ptm", "hsh", "rbf", "cbm"]
    normals = tmp_path / "n.png"
    normals.write_bytes(b"mine")
    assert main(["export", str(model), "--normals", str(normals)]) == 2 and normals.read_bytes() == b"mine"
    assert main(["import", str(files["icon.rti"]), "-o", str(model)]) == 2 and model.read_bytes() == before

    # a person at a terminal is asked; only a yes replaces
    parsed = build_parser().parse_args(fit)
    with pytest.raises(UsageError, match="exists"):
        COMMANDS["fit"].check_outputs(parsed, lambda question: "n")
    asked = []
    COMMANDS["fit"].check_outputs(parsed, lambda question: asked.append(question) or "y")
    assert asked == [f"{model} exists: replace it? [y/N] "]

    assert main([*fit, "--force"]) == 0
    assert isinstance(load_any_model(model), Model) and load_any_model(model).models == ["ptm"]


def test_a_fit_with_no_output_writes_the_captures_own_model_file_once(make_capture, hemisphere_lights, capsys):
    """``cbm fit dirs.lp`` writes ``dirs.exr`` beside it (the file the viewer opens for that
    capture, :func:`capture_model_path`), and a second fit refuses to replace it unasked."""
    from cbm.fitting.capture.files import capture_model_path

    rng = np.random.default_rng(4)
    lp = make_capture([rng.integers(20, 230, (8, 10, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))
    for capture in (lp, lp.parent):
        assert capture_model_path(capture) == lp.with_suffix(".exr").resolve()
    assert main(["fit", str(lp), "--models", "ptm"]) == 0
    assert lp.with_suffix(".exr").is_file() and f"wrote {lp.with_suffix('.exr').resolve()}" in capsys.readouterr().out
    before = lp.with_suffix(".exr").read_bytes()
    assert main(["fit", str(lp.parent), "--models", "ptm"]) == 2
    assert "exists; give --force" in capsys.readouterr().err and lp.with_suffix(".exr").read_bytes() == before


@pytest.mark.parametrize("which", ["ptm", "hsh", "rbf", "cbm"])
def test_renders_at_many_lights_are_each_lights_own_render(which):
    """An export's samples (every model at many lights, one picture each; one matrix product for
    HSH and RBF) are the model rendered at each light alone, below-surface lights black."""
    from cbm.fitting.core.lights import make_light
    from cbm.fitting.models.reference import at_lights, render

    model = synthetic_model(12, 10, extra=("hsh", "rbf", "lobe"))
    dirs = [(0.3, -0.2, 0.93), (-0.7, 0.1, 0.7), (0.0, 0.0, 1.0), (0.5, 0.5, -0.7), (0.9, 0.0, 0.436)]
    lights = [make_light(np.array(d) / np.linalg.norm(d), 1.0 + 0.5 * k) for k, d in enumerate(dirs)]
    many = at_lights(model, which, lights)
    assert many.shape == (len(lights), 12, 10, 3) and np.all(many[3] == 0.0)
    for k, light in enumerate(lights):
        np.testing.assert_allclose(many[k], render(model, which, [light]), rtol=1e-5, atol=1e-6)
