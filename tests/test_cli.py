"""The cbm command line as a user drives it: happy path on a small simulated capture, one-line
errors with exit status 2 for bad input, and no output file left behind on failure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbm.cli import COMMANDS, build_parser, main
from cbm.fitting.core.images import read_image
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.exr.modelfile import read_model
from cbm.fitting.models.reference import exposure_to_uint8, render_cbm


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    assert (
        main(
            [
                "simulate",
                "sponge",
                "-o",
                str(root / "cap"),
                "--size",
                "48",
                "--lights",
                "14",
                "--heldout",
                "3",
                "--patterns",
                "4",
            ]
        )
        == 0
    )
    manifest = json.loads((root / "cap" / "capture.json").read_text())
    assert len(manifest["lights"]) == 14 and (root / "cap" / "heldout" / "heldout.lp").is_file()
    return root / "cap"


@pytest.fixture(scope="module")
def small_model(small_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "m.exr"
    assert main(["fit", str(small_capture / "capture.json"), "-o", str(out)]) == 0
    model = read_model(out)
    assert model.models == ["ptm", "cbm"] and model.shape == (48, 48)
    return out


def test_every_command_has_help_with_an_example(capsys):
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in COMMANDS:
        text = sub.choices[name].format_help()
        assert "example:" in text and f"cbm {name}" in text, name


@pytest.fixture(scope="module")
def thesis_model(small_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("thesis") / "m.exr"
    assert main(["fit", str(small_capture / "capture.json"), "-o", str(out), "--cbm-variant", "thesis"]) == 0
    assert read_model(out).cbm_variant == "thesis"
    return out


@pytest.mark.parametrize("variant", ["hsh-lobe", "thesis"])
def test_fit_eval_relight_info(small_capture, small_model, thesis_model, tmp_path, capsys, variant):
    small_model = thesis_model if variant == "thesis" else small_model
    assert main(["info", str(small_model)]) == 0
    out = capsys.readouterr().out
    form = "light terms in stereographic coordinates" if variant == "thesis" else "hsh-lobe: HSH direct term"
    assert "models ptm, cbm" in out and form in out
    assert "ptm form: fitted to display values, which rendered its lights better left out (RMS error at them" in out
    held = small_capture / "heldout" / "heldout.lp"
    assert main(["eval", str(small_model), str(held), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["results"]["models"]) == {"ptm", "cbm"}
    # the simulator's truth was found beside heldout.lp; the shadow mask is the thesis's alone
    assert ("shadow_iou" in report["results"]["truth"]) == (variant == "thesis")
    assert "two_lights" in report["results"]["truth"]
    png = tmp_path / "relit.png"
    assert (
        main(
            [
                "relight",
                str(small_model),
                "--model",
                "cbm",
                "--light",
                "-0.3,0.2,0.9",
                "--light",
                "0.5,0,0.86,0.5",
                "-o",
                str(png),
            ]
        )
        == 0
    )
    assert capsys.readouterr().out.strip() == f"wrote {png}"
    assert png.is_file()
    # the picture is the model under both lights (the second at half intensity), as the library renders it
    model = read_model(small_model)
    want = exposure_to_uint8(
        render_cbm(model, [make_light((-0.3, 0.2, 0.9)), make_light((0.5, 0, 0.86), 0.5)]), 1.0, model.color_space
    )
    np.testing.assert_array_equal(read_image(png), want)
    mask = tmp_path / "mask.png"
    assert (
        main(
            [
                "relight",
                str(small_model),
                "--model",
                "cbm",
                "--component",
                "shadow",
                "--light",
                "0.3,0.2,0.9",
                "-o",
                str(mask),
            ]
        )
        == 0
    )
    assert capsys.readouterr().out.strip() == f"wrote {mask}"
    shadow = read_image(mask)
    assert shadow.shape == (48, 48, 3) and np.ptp(shadow, axis=-1).max() == 0  # grey: a mask, not a colour render
    if variant == "thesis":
        assert shadow.max() == 255 and shadow.min() < 128  # the sponge's cast shadows: lit and shadowed pixels
    else:
        assert shadow.min() == 255  # no shadow term: lit everywhere


def _fails(argv, capsys, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cbm: ") and "\n" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_bad_inputs_give_one_line_and_no_output(
    small_capture, small_model, tmp_path, capsys, make_capture, hemisphere_lights
):
    out = tmp_path / "out.exr"
    # a capture whose image is missing
    lp = make_capture([np.full((4, 4, 3), 100, np.uint8)] * 8, hemisphere_lights(8))
    (lp.parent / "img03.png").unlink()
    _fails(["fit", str(lp), "-o", str(out)], capsys, str(lp.parent / "img03.png"), "not found", f"{lp}:5")
    # too few lights for the models
    lp2 = make_capture([np.full((4, 4, 3), 100, np.uint8)] * 4, hemisphere_lights(4), folder="four")
    _fails(["fit", str(lp2), "-o", str(out)], capsys, f"{lp2}: 4 lights", "6 unknowns")
    _fails(
        ["fit", str(small_capture / "capture.json"), "-o", str(tmp_path / "m.png")],
        capsys,
        f"-o {tmp_path / 'm.png'}",
        ".exr",
    )
    _fails(
        ["relight", str(small_model), "--light", "1,2", "-o", str(tmp_path / "r.png")], capsys, "--light '1,2'", "x,y,z"
    )
    truth = small_capture / "heldout" / "truth" / "000_direct.exr"
    _fails(["info", str(truth)], capsys, f"{truth}: ", "not a cbm model")
    _fails(
        ["fit", str(small_capture / "capture.json"), "-o", str(out), "--scale", "0.5", "--models", "xyz"],
        capsys,
        "--models",
        "unknown model xyz",
    )
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".exr", ".png")) == []


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fit", "c.json", "-o", "m.exr", "--scale", "2"], "cbm fit: error: argument --scale: must be in (0, 1]"),
        (
            ["fit", "c.json", "-o", "m.exr", "--scale", "half"],
            "cbm fit: error: argument --scale: 'half' is not a number",
        ),
        (["relight", "m.exr", "-o", "r.png"], "cbm relight: error: the following arguments are required: --light"),
        (["fitt", "c.json"], "cbm: error: argument COMMAND: invalid choice: 'fitt'"),
    ],
)
def test_malformed_arguments_exit_2_with_the_usage(tmp_path, capsys, monkeypatch, argv, message):
    """argparse refuses what it cannot parse before any command runs: exit status 2, the usage
    and the offending argument on stderr, nothing written."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: cbm") and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_manifest_from_an_lp_loads_the_same_capture(tmp_path, capsys, real_capture):
    from cbm.fitting.capture.load import load_capture

    out = tmp_path / "sub" / "capture.json"
    assert main(["manifest", str(real_capture), "-o", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {out} (72 lights)")
    a, b = load_capture(real_capture, scale=0.25), load_capture(out, scale=0.25)
    np.testing.assert_allclose(a.directions, b.directions, atol=1e-12)
    np.testing.assert_array_equal(a.stack, b.stack)
    doc = json.loads(out.read_text())
    assert doc["lights"][0]["image"].startswith("../")  # relative to the manifest, not absolute


def test_cbm_fit_with_no_options_asks_for_the_fits_own_defaults():
    """The command line's defaults are the options' dataclasses' (said once, in the library)."""
    from cbm.cli.capture import fit_job_from_args
    from cbm.fitting.jobs.fit_job import FitJob

    assert fit_job_from_args(()) == FitJob()
