"""The cbm command line as a user drives it: happy path on a small simulated capture, one-line
errors with exit status 2 for bad input, and no output file left behind on failure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import hemisphere_lights
from cbm.cli import COMMANDS, build_parser, main


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "sponge", "-o", str(root / "cap"), "--size", "48", "--lights", "14",
                 "--heldout", "3", "--patterns", "4"]) == 0
    return root / "cap"


@pytest.fixture(scope="module")
def small_model(small_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "m.exr"
    assert main(["fit", str(small_capture / "capture.json"), "-o", str(out)]) == 0
    return out


def test_every_command_has_help_with_an_example(capsys):
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in COMMANDS:
        text = sub.choices[name].format_help()
        assert "example:" in text and f"cbm {name}" in text, name


def test_fit_eval_relight_info(small_capture, small_model, tmp_path, capsys):
    assert main(["info", str(small_model)]) == 0
    out = capsys.readouterr().out
    assert "models ptm, cbm" in out and "light terms in stereographic coordinates" in out
    held = small_capture / "heldout" / "heldout.lp"
    assert main(["eval", str(small_model), str(held), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["results"]["models"]) == {"ptm", "cbm"}
    assert "shadow_iou" in report["results"]["truth"]  # the simulator's truth was found beside heldout.lp
    png = tmp_path / "relit.png"
    assert main(["relight", str(small_model), "--model", "cbm", "--light", "-0.3,0.2,0.9",
                 "--light", "0.5,0,0.86,0.5", "-o", str(png)]) == 0
    assert png.is_file()
    assert main(["relight", str(small_model), "--model", "cbm", "--component", "shadow",
                 "--light", "0.3,0.2,0.9", "-o", str(tmp_path / "mask.png")]) == 0


def _fails(argv, capsys, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cbm: ") and "\n" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_bad_inputs_give_one_line_and_no_output(small_capture, small_model, tmp_path, capsys, make_capture):
    out = tmp_path / "out.exr"
    # a capture whose image is missing
    lp = make_capture([np.full((4, 4, 3), 100, np.uint8)] * 8, hemisphere_lights(8))
    (lp.parent / "img03.png").unlink()
    _fails(["fit", str(lp), "-o", str(out)], capsys, "img03.png", "not found")
    # too few lights for the models
    lp2 = make_capture([np.full((4, 4, 3), 100, np.uint8)] * 4, hemisphere_lights(4), folder="four")
    _fails(["fit", str(lp2), "-o", str(out)], capsys, "4 lights")
    _fails(["fit", str(small_capture / "capture.json"), "-o", str(tmp_path / "m.png")], capsys, ".exr")
    _fails(["relight", str(small_model), "--light", "1,2", "-o", str(tmp_path / "r.png")], capsys, "x,y,z")
    _fails(["info", str(small_capture / "heldout" / "truth" / "000_direct.exr")], capsys, "not a cbm model")
    _fails(["fit", str(small_capture / "capture.json"), "-o", str(out), "--scale", "0.5", "--models", "xyz"],
           capsys, "unknown model")
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".exr", ".png")) == []


def test_manifest_from_an_lp_loads_the_same_capture(tmp_path, capsys):
    from conftest import REAL_CAPTURE
    from cbm.fitting.io.capture import load_capture

    out = tmp_path / "sub" / "capture.json"
    assert main(["manifest", str(REAL_CAPTURE), "-o", str(out)]) == 0
    a, b = load_capture(REAL_CAPTURE, scale=0.25), load_capture(out, scale=0.25)
    np.testing.assert_allclose(a.directions, b.directions, atol=1e-12)
    np.testing.assert_array_equal(a.stack, b.stack)
    doc = json.loads(out.read_text())
    assert doc["lights"][0]["image"].startswith("../")  # relative to the manifest, not absolute
