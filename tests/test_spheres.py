"""Light directions from the spheres in the photos (``cbm lights``, ``cbm fit --sphere``).

The accuracy tests use a simulated highlight-RTI capture: 40 lights from 10 to 90 degrees of
elevation, a chrome and a black glossy sphere beside a textured granite surface, 8-bit sRGB with
sensor noise, re-encoded as JPEG at quality 85.  The true directions and outlines are in sim.json.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cbm.cli import main
from cbm.fitting.capture.files import parse_lp, photo_files
from cbm.fitting.capture.spheres.geometry import (
    Lens,
    Sphere,
    angle_deg,
    highlight_point,
    light_orthographic,
    light_perspective,
    near_light,
    reflect,
    sphere_centre,
)
from cbm.fitting.capture.spheres.lights import find_lights
from cbm.fitting.simulation.simulate import SimOptions, simulate


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _spread_lights(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    el = np.radians(rng.uniform(5, 90, n))
    az = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)


def test_a_highlight_where_the_light_mirrors_into_the_camera_gives_back_the_light():
    sphere = Sphere(312.4, 201.7, 88.3)
    for light in _spread_lights(50):
        x, y = highlight_point(sphere, light)
        np.testing.assert_allclose(light_orthographic(sphere, x, y), light, atol=1e-9)


def _image_outline(centre: np.ndarray, lens: Lens) -> Sphere:
    """The image outline of a unit sphere at ``centre`` (camera frame, looking down -z) as the
    circle through its major axis' ends, the two rays grazing it in the plane of the optical axis."""
    theta = math.acos(-centre[2] / np.linalg.norm(centre))
    half = math.asin(1.0 / np.linalg.norm(centre))
    u = _unit([centre[0], -centre[1]])  # image direction of the centre (image y is down)
    s1, s2 = lens.focal_px * math.tan(theta - half), lens.focal_px * math.tan(theta + half)
    x0, y0 = lens.centre
    return Sphere(x0 + u[0] * (s1 + s2) / 2, y0 + u[1] * (s1 + s2) / 2, (s2 - s1) / 2)


def test_perspective_view_rays_give_the_light_of_a_traced_sphere():
    lens = Lens(900.0, 1200, 800)
    centre = np.array([4.0, -2.5, -18.0])  # off-axis: its image is an ellipse, its rays fan out
    outline = _image_outline(centre, lens)
    np.testing.assert_allclose(sphere_centre(outline, lens), centre, rtol=1e-9)
    for light in _spread_lights(30):
        n = _unit(centre * -1)  # the highlight: the normal halfway between the light and the view there
        for _ in range(200):
            p = centre + n
            n = _unit(light + _unit(-p))
        p = centre + n
        x = lens.centre[0] + lens.focal_px * p[0] / -p[2]
        y = lens.centre[1] - lens.focal_px * p[1] / -p[2]
        np.testing.assert_allclose(reflect(n, _unit(-p)), light, atol=1e-9)
        np.testing.assert_allclose(light_perspective(outline, lens, x, y), light, atol=1e-6)
    # and the orthographic model misreads this off-axis sphere by degrees: perspective matters here
    assert float(angle_deg(light_orthographic(outline, x, y), light)) > 1.0


def test_rays_from_two_spheres_meet_at_a_near_light():
    light = np.array([40.0, -25.0, 300.0])
    points = np.array([[-50.0, 10.0, 30.0], [60.0, -5.0, 28.0], [5.0, 70.0, 25.0]])
    found = near_light(points, _unit(light - points))
    np.testing.assert_allclose(found.position, light, atol=1e-6)
    assert found.spread_px < 1e-6
    far = near_light(points, np.repeat(_unit([[0.2, 0.1, 1.0]]), 3, 0))
    assert far.position is None  # parallel rays: a distant light has no position


@pytest.fixture(scope="module")
def sphere_capture(tmp_path_factory) -> Path:
    """A simulated highlight-RTI capture (sim.json, full/ PNGs) with jpeg/ holding its photos as
    quality-85 JPEGs."""
    root = tmp_path_factory.mktemp("spheres") / "granite"
    opts = SimOptions(
        surface="granite", size=512, n_lights=40, n_heldout=0, n_patterns=0, elevation=(10.0, 90.0), spheres=True
    )
    simulate(root, opts, progress=False)
    (root / "jpeg").mkdir()
    for p in photo_files(root / "full"):
        Image.open(p).save(root / "jpeg" / f"{p.stem}.jpg", quality=85)
    return root


def _truth(root: Path):
    sim = json.loads((root / "sim.json").read_text())
    return np.array(sim["lights"]), {s["kind"]: Sphere(s["cx"], s["cy"], s["r"]) for s in sim["spheres"]}


def _errors(result, lights: np.ndarray, k: int = 0) -> np.ndarray:
    """Angular error (degrees) of sphere ``k``'s own direction for each photo (nan: none)."""
    sphere = result.spheres[k]
    out = []
    for p, true in zip(result.photos, lights):
        h = p.highlights[k]
        out.append(float(angle_deg(light_orthographic(sphere, h.x, h.y), true)) if h.problem is None else np.nan)
    return np.array(out)


def test_the_capture_spans_40_lights_from_10_to_90_degrees(sphere_capture):
    lights, _ = _truth(sphere_capture)
    el = np.degrees(np.arcsin(lights[:, 2]))
    assert len(lights) >= 40 and el.min() < 12 and el.max() > 80


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["chrome", "black"])
def test_given_sphere_directions_within_half_a_degree(sphere_capture, kind):
    lights, spheres = _truth(sphere_capture)
    result = find_lights(photo_files(sphere_capture / "jpeg"), [spheres[kind]], progress=False)
    err = _errors(result, lights)
    assert not np.isnan(err).any(), [p.problem for p in result.photos if p.problem]
    assert err.mean() <= 0.5 and err.max() <= 2.0, (err.mean(), err.max())


@pytest.mark.slow
def test_found_spheres_have_their_outlines_and_directions_within_half_a_degree(sphere_capture):
    lights, spheres = _truth(sphere_capture)
    result = find_lights(photo_files(sphere_capture / "jpeg"), progress=False)
    assert result.found and len(result.spheres) == 2
    for k, s in enumerate(result.spheres):
        true = min(spheres.values(), key=lambda t: math.hypot(t.cx - s.cx, t.cy - s.cy))
        assert math.hypot(s.cx - true.cx, s.cy - true.cy) < 0.5 and abs(s.r - true.r) < 0.5, (s, true)
        err = _errors(result, lights, k)
        assert err.mean() <= 0.5 and err.max() <= 2.0, (s, err.mean(), err.max())
    both = angle_deg(np.array([p.direction for p in result.photos]), lights)  # the two averaged
    assert both.mean() <= 0.5 and both.max() <= 2.0
    assert all(p.position is None or p.position[2] > 0 for p in result.photos)


@pytest.mark.slow
def test_bright_texture_around_the_spheres_does_not_move_their_outlines_or_lights(sphere_capture, tmp_path):
    """A white speckled stand just outside each sphere (from 1.04 to 1.35 radii) is brighter than
    any highlight's surroundings: the outline must stay the sphere's, the highlight inside it."""
    lights, spheres = _truth(sphere_capture)
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[:512, :512]
    ring = np.zeros((512, 512), bool)
    for s in spheres.values():
        d = np.hypot(xx - s.cx, yy - s.cy) / s.r
        ring |= (d > 1.04) & (d < 1.35)
    speckle = ring & (rng.random((512, 512)) < 0.3)
    photos = tmp_path / "stand"
    photos.mkdir()
    for p in photo_files(sphere_capture / "full"):
        img = np.array(Image.open(p).convert("RGB"))
        img[speckle] = 250
        Image.fromarray(img).save(photos / f"{p.stem}.jpg", quality=85)
    result = find_lights(photo_files(photos), progress=False)
    assert len(result.spheres) == 2
    for k, s in enumerate(result.spheres):
        true = min(spheres.values(), key=lambda t: math.hypot(t.cx - s.cx, t.cy - s.cy))
        assert abs(s.r - true.r) < 0.5, (s, true)
        err = _errors(result, lights, k)
        assert err.mean() <= 0.5 and err.max() <= 2.0, (s, err.mean(), err.max())


def _paint_disc(path: Path, sphere: Sphere, value: int) -> None:
    img = np.array(Image.open(path).convert("RGB"))
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    img[np.hypot(xx - sphere.cx, yy - sphere.cy) <= sphere.r + 1] = value
    Image.fromarray(img).save(path, quality=85)


@pytest.mark.slow
def test_a_shadowed_sphere_is_named_and_gets_no_direction(sphere_capture, tmp_path, capsys):
    lights, spheres = _truth(sphere_capture)
    photos = tmp_path / "photos"
    shutil.copytree(sphere_capture / "jpeg", photos)
    shadowed = photo_files(photos)[7]
    _paint_disc(shadowed, spheres["black"], 9)  # a shadow falls on the sphere: no highlight
    lp = tmp_path / "dirs.lp"
    s = spheres["black"]
    assert main(["lights", str(photos), "-o", str(lp), "--sphere", f"{s.cx},{s.cy},{s.r}"]) == 0
    out = capsys.readouterr().out
    assert shadowed.name in out and "no highlight" in out
    spec = parse_lp(lp)
    names = [l.image.name for l in spec.lights]
    assert shadowed.name not in names and len(names) == len(lights) - 1
    doc = json.loads(lp.with_suffix(".json").read_text())
    entry = next(p for p in doc["photos"] if p["image"] == shadowed.name)
    assert entry["direction"] is None and entry["confidence"] == 0 and "no highlight" in entry["problem"]


@pytest.mark.slow
def test_a_sphere_cut_off_by_the_frame_reads_only_the_highlights_inside(sphere_capture, tmp_path):
    lights, spheres = _truth(sphere_capture)
    photos = tmp_path / "cut"
    photos.mkdir()
    cut = int(spheres["chrome"].cx)  # the left half of the chrome sphere is outside the photos
    for p in photo_files(sphere_capture / "jpeg"):
        Image.open(p).crop((cut, 0, 512, 512)).save(photos / p.name, quality=95)
    s = spheres["chrome"]
    given = Sphere(s.cx - cut, s.cy, s.r)
    result = find_lights(photo_files(photos), [given], progress=False)
    hx = np.array([highlight_point(given, l)[0] for l in lights])
    for p, x, true in zip(result.photos, hx, lights):
        if x < 0:  # the highlight is outside the photo: no direction, and a reason
            assert p.direction is None and p.problem, (p.path.name, x)
        elif x > 3:
            assert p.direction is not None and float(angle_deg(p.direction, true)) < 2.0, (p.path.name, x, p.problem)
    assert sum(x < 0 for x in hx) >= 5


@pytest.mark.slow
def test_cbm_lights_writes_the_lp_the_json_and_a_contact_sheet(sphere_capture, tmp_path, capsys):
    lights, _ = _truth(sphere_capture)
    lp, sheet = tmp_path / "out" / "dirs.lp", tmp_path / "sheet.png"
    assert main(["lights", str(sphere_capture / "jpeg"), "-o", str(lp), "--preview", str(sheet), "--drop", "3,5"]) == 0
    out = capsys.readouterr().out
    assert "left out (--drop)" in out and "spheres (found)" in out
    spec = parse_lp(lp)  # the .lp names the photos relative to itself: it loads as a capture
    assert len(spec.lights) == len(lights) - 2
    keep = [i for i in range(len(lights)) if i not in (2, 4)]
    assert float(angle_deg(spec.directions, lights[keep]).max()) < 2.0
    doc = json.loads(lp.with_suffix(".json").read_text())
    assert len(doc["photos"]) == len(lights) and all(0 <= p["confidence"] <= 1 for p in doc["photos"])
    img = Image.open(sheet)
    assert img.size[0] >= 512 and img.size[1] > 512


@pytest.mark.slow
def test_fit_with_sphere_auto_fits_the_photos_with_the_found_lights(sphere_capture, tmp_path, capsys):
    from cbm.fitting.formats.exr.modelfile import read_model

    lights, _ = _truth(sphere_capture)
    out = tmp_path / "m.exr"
    assert (
        main(
            [
                "fit",
                str(sphere_capture / "full"),
                "--sphere",
                "auto",
                "--models",
                "ptm",
                "-o",
                str(out),
                "--scale",
                "0.5",
            ]
        )
        == 0
    )
    model = read_model(out)
    fitted = np.array(model.meta["lights"])
    assert float(angle_deg(_unit(fitted), lights).max()) < 2.0
    assert (tmp_path / "m.lights.lp").is_file() and (tmp_path / "m.lights.json").is_file()


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--sphere", "1,2"], ["--sphere", "cx,cy,r"]),
        (["--sphere", "auto", "--sphere", "10,10,5"], ["auto"]),
        (["--sphere-points", "1,2,3,4"], ["three"]),
        (["--drop", "99", "--sphere", "100,100,40"], ["--drop", "1 to"]),
        (["--focal-mm", "50"], ["--sensor-mm"]),
        (["--sphere", "5000,5000,40"], ["quarter"]),
    ],
)
def test_bad_sphere_options_fail_in_one_line(sphere_capture, tmp_path, capsys, extra, words):
    lp = tmp_path / "dirs.lp"
    assert main(["lights", str(sphere_capture / "jpeg"), "-o", str(lp), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cbm: ") and "\n" not in err and all(w in err for w in words), err
    assert not lp.exists()


def test_photos_without_a_sphere_or_no_folder_fail_in_one_line(tmp_path, capsys):
    caps = tmp_path / "plain"
    simulate(caps, SimOptions(surface="sponge", size=96, n_lights=12, n_heldout=0, n_patterns=0), progress=False)
    for folder, words in ((caps / "full", "no sphere found"), (tmp_path / "nothing", "not found")):
        assert main(["lights", str(folder), "-o", str(tmp_path / "d.lp")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("cbm: ") and words in err and "\n" not in err
    assert not (tmp_path / "d.lp").exists()


def test_simulate_sphere_and_elevation_options(tmp_path, capsys):
    out = tmp_path / "sim"
    argv = ["simulate", "cloth", "-o", str(out), "--size", "64", "--lights", "12", "--heldout", "0", "--patterns", "0"]
    assert main([*argv, "--sphere", "--elevation", "10,90"]) == 0
    sim = json.loads((out / "sim.json").read_text())
    assert [s["kind"] for s in sim["spheres"]] == ["chrome", "black"]
    el = np.degrees(np.arcsin(np.array(sim["lights"])[:, 2]))
    assert el.min() >= 10 and el.max() <= 90
    capsys.readouterr()
    assert main([*argv, "--elevation", "50,20"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cbm: ") and "LOW,HIGH" in err and "\n" not in err
