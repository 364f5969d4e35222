"""The main jobs' edges: a held-out evaluation beside a truth/ folder that is not (all) a simulator's."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.fitting.capture.load import load_capture
from cbm.fitting.core.images import write_png
from cbm.fitting.evaluation.heldout import evaluate_heldout, format_table, heldout_split
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models.settings import CBMOptions
from cbm.fitting.simulation.simulate import SimOptions, simulate


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    manifest = simulate(
        tmp_path_factory.mktemp("sim") / "cap",
        SimOptions(surface="sponge", size=40, n_lights=14, n_heldout=3, n_patterns=0),
    )
    # the thesis's CBM: the variant with a shadow mask and a global term to hold against the truth
    model, _ = fit_capture(load_capture(manifest), FitOptions(progress=False, cbm=CBMOptions(variant="thesis")))
    return manifest.parent / "heldout", model


def test_truth_folder_of_something_else_is_skipped_not_fatal(simulated, tmp_path):
    heldout, model = simulated
    held = load_capture(heldout / "heldout.lp")
    full = evaluate_heldout(model, held, truth_dir=heldout / "truth")
    assert "skipped" not in full.truth and "shadow_iou" in full.truth and "global_rmse" in full.truth
    # a user's own truth/ folder: a photo under a truth name, a damaged file, a wrong size, the rest absent
    other = tmp_path / "truth"
    other.mkdir()
    (other / "000_shadow.png").write_bytes(b"not a png")
    write_png(other / "001_shadow.png", np.zeros((5, 7, 3), np.uint8))
    write_png(other / "002_shadow.png", np.full(model.shape + (3,), 255, np.uint8))
    result = evaluate_heldout(model, held, truth_dir=other)
    assert result.overall["cbm"].rmse == full.overall["cbm"].rmse  # the errors do not depend on truth/
    skipped = result.truth["skipped"]
    assert any("000_shadow.png" in s for s in skipped) and any("7x5" in s for s in skipped)
    assert sum("_global.exr: missing" in s for s in skipped) == 3
    assert "global_rmse" not in result.truth and "shadow_iou" in result.truth  # from the one usable mask
    assert "truth files skipped (5)" in format_table(result)


def test_heldout_split_every_ninth_light(real_capture, tmp_path):
    from cbm.fitting.capture.files import read_spec

    train, held = heldout_split(real_capture, tmp_path / "split")
    lights = read_spec(real_capture).lights
    t, h = read_spec(train).lights, read_spec(held).lights
    assert [x.image.name for x in h] == [lights[i].image.name for i in range(4, 72, 9)]  # 8 lights
    assert len(t) == 64 and not {x.image for x in t} & {x.image for x in h}
    assert all(x.image.is_file() for x in t + h)  # paths relative to the split's folder resolve
    np.testing.assert_allclose([x.direction for x in h], [lights[i].direction for i in range(4, 72, 9)], atol=1e-8)


def test_sharpness_ratio_leaves_out_flat_photos():
    from cbm.fitting.evaluation.heldout import sharpness_ratio

    rng = np.random.default_rng(0)
    textured = rng.uniform(0.1, 0.9, (20, 20, 3)).astype(np.float32)
    flat = np.full((20, 20, 3), 0.4, np.float32)
    noisy = flat + rng.normal(0, 0.01, flat.shape).astype(np.float32)
    assert sharpness_ratio([(textured, textured)], "srgb") == pytest.approx(1.0)
    # a flat photo against a render with a little noise: no ratio over a near-zero gradient
    assert sharpness_ratio([(textured, textured), (noisy, flat)], "srgb") == pytest.approx(1.0)
    assert np.isnan(sharpness_ratio([(noisy, flat)], "srgb"))


def test_fits_without_compiled_kernels_never_load_numba():
    """A PTM, HSH or RBF fit pays no compiled-kernel start-up (about a second): numba is never imported."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "import numpy as np\n"
        "from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec\n"
        "from cbm.fitting.jobs.pipeline import FitOptions, fit_capture\n"
        "rng = np.random.default_rng(0)\n"
        "dirs = [(np.cos(a) * 0.6, np.sin(a) * 0.6, 0.8) for a in np.linspace(0, 6, 12)]\n"
        "spec = CaptureSpec(source=Path('<test>'), lights=tuple(LightSpec(d, None) for d in dirs))\n"
        "cap = Capture(spec, rng.integers(0, 255, (12, 16, 16, 3), dtype=np.uint8))\n"
        "model, _ = fit_capture(cap, FitOptions(models=('ptm', 'hsh', 'rbf'), progress=False))\n"
        "assert 'ptm.a0' in model.channels, sorted(model.channels)\n"
        "print('numba' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


def test_a_fit_spilled_to_disk_gives_the_same_model_as_in_memory(tmp_path):
    """With the stack and the outputs in memory-mapped scratch files (pages handed back band by band),
    every model's coefficients are bit for bit those of the fit in memory, and the files go after."""
    from cbm.fitting.formats.exr.modelfile import read_model, write_model
    from cbm.fitting.numerics.scratch import Scratch
    from cbm.fitting.simulation.simulate import SimOptions, simulate

    manifest = simulate(tmp_path / "cap", SimOptions(surface="sponge", size=48, n_lights=14, n_heldout=1, n_patterns=0))
    options = FitOptions(models=("ptm", "hsh", "rbf", "cbm"), rows=5, progress=False)
    plain, _ = fit_capture(load_capture(manifest), options)
    with Scratch(spill=True, folder=tmp_path) as scratch:
        cap = load_capture(manifest, scratch=scratch)
        assert isinstance(cap.images, np.memmap)
        spilled, _ = fit_capture(cap, FitOptions(**{**options.__dict__, "scratch": scratch}))
        assert any(isinstance(a, np.memmap) or isinstance(a.base, np.memmap) for a in spilled.channels.values())
        write_model(tmp_path / "m.exr", spilled, "float32")
        assert len(list(tmp_path.glob("cbm-scratch-*/*.bin"))) > 10
    assert not list(tmp_path.glob("cbm-scratch-*"))
    back = read_model(tmp_path / "m.exr")
    assert set(back.channels) == set(plain.channels)
    for name, arr in plain.channels.items():
        assert np.array_equal(back.channels[name], arr), name


def test_the_scratch_folder_of_a_killed_fit_is_removed_by_the_next(tmp_path):
    import subprocess
    import sys

    from cbm.fitting.numerics.scratch import Scratch

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    orphan = tmp_path / f"cbm-scratch-{dead.stdout.strip()}-abcd"
    orphan.mkdir()
    (orphan / "a1.bin").write_bytes(b"x" * 100)
    with Scratch(spill=True, folder=tmp_path) as scratch:
        live = scratch.empty((4, 4))
        assert live.shape == (4, 4) and not orphan.exists()
        assert len(list(tmp_path.glob("cbm-scratch-*"))) == 1  # its own, named by this process


def _lambertian(dirs: np.ndarray, size: int = 40) -> list[np.ndarray]:
    """8-bit sRGB photos of a smooth Lambertian surface lit from ``dirs``, no point in shadow."""
    from cbm.fitting.core import colour

    y, x = np.mgrid[0:size, 0:size] / size
    n = np.stack([0.25 * np.sin(6 * x), 0.25 * np.cos(5 * y), np.ones_like(x)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    albedo = np.stack([0.5 + 0.3 * x, 0.6 - 0.2 * y, 0.4 + 0.1 * x * y], -1)
    return [colour.to_uint8(albedo * np.clip(n @ d, 0, None)[..., None] * 0.9) for d in dirs]


def test_every_model_renders_the_icons_photos_below_its_lights_nearer_than_its_functions_there(real_capture, tmp_path):
    """Fitted to the icon's photos lit from 25 degrees up, each model renders the photos lit from
    below 20 degrees (10 of them, down to 6 degrees) nearer as the light raised to its lowest and
    dimmed than its fitted functions evaluated there (the same file without its lights)."""
    from cbm.fitting.core.lights import azimuth_elevation
    from cbm.fitting.evaluation.heldout import light_subset
    from cbm.fitting.models.model import Model

    def elevation(d):
        return float(azimuth_elevation(np.asarray(d) / np.linalg.norm(d))[1])

    fit = light_subset(real_capture, tmp_path / "fit.lp", lambda _, d: elevation(d) >= 25)
    held = light_subset(real_capture, tmp_path / "held.lp", lambda _, d: elevation(d) < 20)
    c, t = load_capture(fit, scale=0.25, progress=False), load_capture(held, scale=0.25, progress=False)
    assert t.n_lights == 10 and c.directions[:, 2].min() > np.sin(np.radians(24))
    model = fit_capture(c, FitOptions(models=("ptm", "hsh", "rbf", "cbm"), progress=False))[0]
    bare = Model(model.channels, {k: v for k, v in model.meta.items() if k != "lights"})
    assert bare.lowest_light_z == 0.0
    raised, extrapolated = evaluate_heldout(model, t).measures, evaluate_heldout(bare, t).measures
    for m in model.models:
        assert raised[m]["psnr_mean"] > extrapolated[m]["psnr_mean"] + 1.0, (m, raised[m], extrapolated[m])


def test_each_basis_is_fitted_in_the_space_that_renders_lights_left_out_better(
    make_capture, hemisphere_lights, real_capture, tmp_path
):
    def fits(train, held, scale=1.0):
        c, t = load_capture(train, scale=scale, progress=False), load_capture(held, scale=scale, progress=False)
        for m in ("ptm", "hsh"):
            chosen = fit_capture(c, FitOptions(models=(m,), progress=False))[0]
            forced = {
                s: evaluate_heldout(fit_capture(c, FitOptions(models=(m,), space=s, progress=False))[0], t)
                for s in ("linear", "display")
            }
            better = max(forced, key=lambda s: forced[s].measures[m]["psnr_mean"])
            yield m, chosen.meta[m]["space"], better, chosen.meta["fit"][m]["space"]

    # light adds as light in radiance: a Lambertian surface out of shadow is linear in the light
    dirs = hemisphere_lights(40, seed=3)
    dirs = dirs[dirs[:, 2] > 0.6]
    images = _lambertian(dirs)
    train = make_capture(images[::2], dirs[::2], "train")
    held = make_capture(images[1::2], dirs[1::2], "held")
    for m, space, better, choice in fits(train, held):
        assert space == better == "linear", (m, choice)
        assert choice["chosen"] == "linear" and choice["left_out_rms"]["linear"] < choice["left_out_rms"]["display"]
    # the icon's varnish, shadows and highlights: display values
    train, held = heldout_split(real_capture, tmp_path / "split")
    for m, space, better, choice in fits(train, held, scale=0.25):
        assert space == better == "display", (m, choice)
