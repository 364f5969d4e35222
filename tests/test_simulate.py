"""Tests for the procedural capture simulator (small sizes, few lights: fast)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbm.fitting.core.colour import decode, grey
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import read_exr_rgb, read_image
from cbm.fitting.simulation.simulate import (
    SimOptions,
    _normals,
    checker_patterns,
    heldout_lights,
    render_truth,
    simulate,
    training_lights,
    visibility,
)
from cbm.fitting.simulation.surfaces import SURFACES, make_surface

SMALL = dict(size=64, n_lights=3, n_heldout=2, n_patterns=4)


def _light(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    """A small sponge capture: the manifest path."""
    return simulate(tmp_path_factory.mktemp("sim") / "sponge", SimOptions(**SMALL), progress=False)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout(capture: Path):
    root = capture.parent
    manifest = json.loads(capture.read_text())
    assert manifest["format"] == "cbm-capture" and manifest["version"] == 1
    assert manifest["color_space"] == "srgb"
    assert manifest["pattern"] == {"lit_fraction": 0.5, "black_level": 0.0, "checker": 8}
    assert len(manifest["lights"]) == 3
    for i, entry in enumerate(manifest["lights"]):
        assert entry["image"] == f"full/{i:03d}.png"
        assert entry["patterns"] == [f"patterns/{i:03d}_{k:02d}.png" for k in range(4)]
        for rel in [entry["image"], *entry["patterns"]]:
            img = read_image(root / rel)
            assert img.shape == (64, 64, 3) and img.dtype == np.uint8
        for part in ("direct", "global"):
            assert read_exr_rgb(root / f"truth/{i:03d}_{part}.exr").shape == (64, 64, 3)

    lp = (root / "lights.lp").read_text().splitlines()
    assert lp[0] == "3"
    for line, entry in zip(lp[1:], manifest["lights"]):
        name, *xyz = line.split()
        assert name == entry["image"]
        np.testing.assert_allclose([float(v) for v in xyz], entry["direction"], atol=1e-6)

    held = (root / "heldout/heldout.lp").read_text().splitlines()
    assert held[0] == "2" and len(held) == 3
    for line in held[1:]:
        name = line.split()[0]
        assert read_image(root / "heldout" / name).shape == (64, 64, 3)
        stem = name.removesuffix(".png")
        for part in ("direct", "global"):
            assert (root / f"heldout/truth/{stem}_{part}.exr").is_file()

    sim = json.loads((root / "sim.json").read_text())
    assert sim["format"] == "cbm-sim" and sim["surface"]["name"] == "sponge" and sim["seed"] == 0
    assert sim["options"]["n_patterns"] == 4
    np.testing.assert_allclose(sim["lights"], [e["direction"] for e in manifest["lights"]])
    assert not list(root.rglob(".*"))  # no temporary files left behind


def test_no_patterns(tmp_path: Path):
    manifest = json.loads(
        simulate(tmp_path / "plain", SimOptions(**{**SMALL, "n_patterns": 0}), progress=False).read_text()
    )
    assert all("patterns" not in e for e in manifest["lights"])
    assert not (tmp_path / "plain/patterns").exists()


def test_deterministic_by_seed(tmp_path: Path, capture: Path):
    again = simulate(tmp_path / "again", SimOptions(**SMALL), progress=False).parent
    first, second = _files(capture.parent), _files(again)
    assert first.keys() == second.keys()
    assert all(first[k] == second[k] for k in first)
    other = _files(simulate(tmp_path / "other", SimOptions(**SMALL, seed=1), progress=False).parent)
    assert other["full/000.png"] != first["full/000.png"]
    np.testing.assert_array_equal(make_surface("cloth", 32, 5).height, make_surface("cloth", 32, 5).height)


def test_render_truth_matches_files(capture: Path):
    root = capture.parent
    manifest = json.loads(capture.read_text())
    lights = np.array([e["direction"] for e in manifest["lights"]])
    direct, glob = render_truth(SimOptions(**SMALL), lights)
    assert direct.shape == glob.shape == (3, 64, 64, 3) and direct.dtype == glob.dtype == np.float32
    assert (direct >= 0).all() and (glob > 0).all()
    # truth EXRs are float16
    np.testing.assert_allclose(read_exr_rgb(root / "truth/001_direct.exr"), direct[1], rtol=2e-3, atol=1e-4)
    np.testing.assert_allclose(read_exr_rgb(root / "truth/001_global.exr"), glob[1], rtol=2e-3, atol=1e-4)
    # the photo is truth + noise, in sRGB
    photo = decode(read_image(root / "full/001.png"))
    assert abs(float(photo.mean()) - float((direct[1] + glob[1]).mean())) < 0.01


def test_lights():
    train = training_lights(30, seed=0)
    np.testing.assert_array_equal(train, training_lights(30, seed=0))
    assert not np.array_equal(train, training_lights(30, seed=1))
    held = heldout_lights(6, train, seed=0)
    np.testing.assert_array_equal(held, heldout_lights(6, train, seed=0))
    for lights in (train, held):
        np.testing.assert_allclose(np.linalg.norm(lights, axis=1), 1.0, atol=1e-5)
        assert (lights[:, 2] > 0).all()
    el_train = np.degrees(np.arcsin(train[:, 2]))
    el_held = np.degrees(np.arcsin(held[:, 2]))
    assert el_train.min() >= 14.9 and el_train.max() <= 80.1
    assert el_train.min() < el_held.min() and el_held.max() < el_train.max()  # interpolation
    angle_to_train = np.degrees(np.arccos(np.clip(held @ train.T, -1, 1))).min(axis=1)
    assert (angle_to_train > 3.0).all()
    azimuth = np.degrees(np.arctan2(train[:, 1], train[:, 0])) % 360
    assert np.diff(np.sort(azimuth)).max() < 60  # all around the hemisphere


def test_conventions():
    """x right, y up (row 0 = top), z out: normals, shadows and the projected checker agree."""
    ramp = np.tile(np.arange(16, dtype=np.float32)[:, None], (1, 16))  # rises toward the image bottom
    assert (_normals(ramp)[2:-2, :, 1] > 0).all()  # so it faces the top (+y)

    pillar = np.zeros((32, 32), np.float32)
    pillar[15:17, 15:17] = 10.0
    from_right = visibility(pillar, _light(30, 0))
    assert from_right[15, 8] < 0.05 and from_right[15, 24] == 1.0  # shadow falls to the left (-x)
    from_top = visibility(pillar, _light(30, 90))
    assert from_top[24, 15] < 0.05 and from_top[8, 15] == 1.0  # shadow falls toward the bottom (-y)

    flat = np.zeros((32, 32), np.float32)
    raised = np.full((32, 32), 8.0, np.float32)
    base = checker_patterns(flat, _light(45, 0), 2, 8)
    np.testing.assert_array_equal(base[0] + base[1], 1.0)  # K = 2: complementary
    # raised by one square and lit at 45 degrees from +x: the checker lands one square over
    np.testing.assert_array_equal(checker_patterns(raised, _light(45, 0), 2, 8)[0], base[1])


def test_patterns_light_every_pixel():
    height = make_surface("sand", 64, 0).height
    pats = checker_patterns(height, _light(35, 120), 8, 8, black_level=0.1)
    assert set(np.unique(pats)) == {np.float32(0.1), np.float32(1.0)}
    np.testing.assert_array_equal(pats.max(axis=0), 1.0)
    np.testing.assert_array_equal(pats.min(axis=0), np.float32(0.1))


@pytest.mark.parametrize("noise, tol_direct, tol_global", [(0.0, 0.08, 0.2), (0.75, 0.2, 0.35)])
def test_nayar_separation_recovers_truth(tmp_path: Path, noise: float, tol_direct: float, tol_global: float):
    opts = SimOptions(**{**SMALL, "n_lights": 2, "n_heldout": 0, "n_patterns": 8, "noise": noise})
    root = simulate(tmp_path / "sep", opts, progress=False).parent
    for i in range(2):
        stack = np.stack([decode(read_image(root / f"patterns/{i:03d}_{k:02d}.png")) for k in range(8)])
        lmax, lmin = stack.max(axis=0), stack.min(axis=0)
        direct = read_exr_rgb(root / f"truth/{i:03d}_direct.exr")
        glob = read_exr_rgb(root / f"truth/{i:03d}_global.exr")
        assert np.abs((lmax - lmin) - direct).mean() < tol_direct * direct.mean()
        assert np.abs(2 * lmin - glob).mean() < tol_global * glob.mean()


def test_global_share():
    lights = training_lights(4, 0)
    for name in ("sponge", "cloth", "sand"):
        direct, glob = render_truth(SimOptions(surface=name, size=64), lights)
        share = glob.mean() / (direct + glob).mean()
        assert 0.15 < share < 0.4, (name, share)


def test_sponge_has_sharp_shadows():
    surf = make_surface("sponge", 64, 0)
    vis = visibility(surf.height, _light(20, 30), surf.penumbra_deg)
    shadowed = (vis < 0.05).mean()
    partial = ((vis >= 0.05) & (vis <= 0.95)).mean()
    assert shadowed > 0.25
    assert partial < 0.2 * shadowed  # transitions are quick


def test_granite_highlights_saturate():
    lights = training_lights(30, 0)
    direct, glob = render_truth(SimOptions(surface="granite", size=64), lights)
    total = direct + glob
    per_light = (total > 1.0).mean(axis=(1, 2, 3))
    assert per_light.max() > 0 and (per_light == 0).any()  # sharp: a fleck glints at some lights only
    # dark biotite flecks: a good share of lit, unshadowed pixels are far darker than the median
    overhead = grey(total[-1])
    assert (overhead < 0.25 * np.median(overhead)).mean() > 0.1


def test_all_surfaces_build():
    for name in SURFACES:
        s = make_surface(name, 32, 0)
        assert s.height.shape == (32, 32) and s.albedo.shape == (32, 32, 3)
        assert s.height.dtype == s.albedo.dtype == np.float32
        assert np.isfinite(s.height).all() and (s.albedo >= 0).all() and (s.albedo <= 1).all()
    with pytest.raises(CbmError):
        SimOptions(surface="velvet")


def test_refuses_foreign_directory(tmp_path: Path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(CbmError, match="not empty"):
        simulate(foreign, SimOptions(**SMALL), progress=False)
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(CbmError):
        simulate(a_file, SimOptions(**SMALL), progress=False)


def test_overwrites_previous_simulation(tmp_path: Path):
    out = tmp_path / "sim"
    simulate(out, SimOptions(**{**SMALL, "n_lights": 4}), progress=False)
    assert (out / "full/003.png").exists()
    manifest = json.loads(simulate(out, SimOptions(**SMALL), progress=False).read_text())
    assert len(manifest["lights"]) == 3
    assert not (out / "full/003.png").exists() and not (out / "truth/003_direct.exr").exists()
