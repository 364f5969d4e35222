"""Captures as they come from other tools: RTIBuilder project folders (an .lp naming the Windows
paths of the machine it was made on), photos found by file name in the capture's folder tree, and
a dome's light-only .lp with a folder of photos (``cbm fit photos/ --lights dome.lp``)."""

from __future__ import annotations

import numpy as np
import pytest

from cbm.cli import main
from cbm.fitting.capture import files as capture_files_module
from cbm.fitting.capture.files import photo_files, read_spec
from cbm.fitting.capture.load import load_capture
from cbm.fitting.core.errors import CaptureError
from cbm.fitting.core.images import write_png
from cbm.fitting.formats.exr.modelfile import read_model

N = 8  # lights: enough for a PTM fit


def _level(i: int) -> int:
    """Photo i is flat grey at this level, so a loaded stack shows which file went where."""
    return 30 + 20 * i


def _photo(path, i: int, size: int = 8) -> None:
    img = np.full((size, size, 3), _level(i), np.uint8)
    if path.suffix.lower() in (".jpg", ".jpeg"):
        from PIL import Image

        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(path, quality=95)
    else:
        write_png(path, img)


def _assert_photos(cap, paths, dirs) -> None:
    """The capture holds ``paths`` in this order, lit from ``dirs``."""
    assert [l.image.resolve() for l in cap.spec.lights] == [p.resolve() for p in paths]
    np.testing.assert_allclose(cap.directions, dirs, atol=1e-8)
    levels = cap.stack.reshape(cap.n_lights, -1).mean(axis=1)
    np.testing.assert_allclose(levels, [_level(i) for i in range(len(paths))], atol=2)


def _project(tmp_path, write_lp, dirs, style="windows", name="myproject"):
    """An RTIBuilder project: ``name/jpeg-exports/name_NN.jpg`` and ``name/assembly-files/name.lp``
    whose lines name the photos as ``style`` says; returns (project folder, .lp, photo paths)."""
    root = tmp_path / name
    photos = [root / "jpeg-exports" / f"{name}_{i + 1:02d}.jpg" for i in range(len(dirs))]
    for i, p in enumerate(photos):
        _photo(p, i)
    (root / "assembly-files").mkdir(parents=True)
    (root / "original-captures").mkdir()  # RTIBuilder's raw files: not photos the .lp names
    (root / "original-captures" / "IMG_0001.CR2").write_bytes(b"raw")
    written = {
        "windows": lambda p: f"H:\\RTI_Data\\{name}\\jpeg-exports\\{p.name}",
        "posix": lambda p: f"/Users/someone/RTI/{name}/jpeg-exports/{p.name}",
        "relative": lambda p: f"..\\jpeg-exports\\{p.name}",
    }[style]
    lp = write_lp(root / "assembly-files" / f"{name}.lp", [written(p) for p in photos], dirs)
    return root, lp, photos


def _error(*args, **kw) -> str:
    with pytest.raises(CaptureError) as info:
        load_capture(*args, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


# ---- names that do not resolve beside the .lp ---------------------------------------------------


@pytest.mark.parametrize("style", ["windows", "posix", "relative"])
def test_rtibuilder_lp_finds_its_photos_in_the_project(tmp_path, write_lp, hemisphere_lights, style):
    dirs = hemisphere_lights(N)
    _, lp, photos = _project(tmp_path, write_lp, dirs, style)
    _assert_photos(load_capture(lp), photos, dirs)


def test_project_folder_is_a_capture(tmp_path, write_lp, hemisphere_lights):
    """``cbm fit`` and every place that tells a capture from a model (the viewer's open and drop,
    ``cbm export``) take an RTIBuilder project folder as the capture its assembly-files/ .lp is."""
    from cbm.fitting.formats.loader import is_capture

    dirs = hemisphere_lights(N)
    root, lp, photos = _project(tmp_path, write_lp, dirs)
    assert read_spec(root).source == lp
    _assert_photos(load_capture(root), photos, dirs)
    assert is_capture(root) and is_capture(lp) and not is_capture(root / "jpeg-exports")


def test_names_match_in_any_case(tmp_path, write_lp, hemisphere_lights):
    dirs = hemisphere_lights(3)
    photos = [tmp_path / "shots" / f"img_{i}.jpg" for i in range(3)]
    for i, p in enumerate(photos):
        _photo(p, i)
    lp = write_lp(tmp_path / "lights.lp", ["IMG_0.JPG", "shots\\Img_1.jpg", "C:\\cap\\SHOTS\\img_2.Jpg"], dirs)
    _assert_photos(load_capture(lp), photos, dirs)


def test_a_name_found_twice_is_an_error_naming_both(tmp_path, write_lp, hemisphere_lights):
    dirs = hemisphere_lights(2)
    for i, sub in enumerate(("a", "b")):
        _photo(tmp_path / sub / "x_00.png", i)
    _photo(tmp_path / "a" / "x_01.png", 1)
    lp = write_lp(tmp_path / "lights.lp", ["x_00.png", "x_01.png"], dirs)
    msg = _error(lp)
    assert f"{lp}:2" in msg and str(tmp_path / "a" / "x_00.png") in msg and str(tmp_path / "b" / "x_00.png") in msg


def test_the_folder_named_in_the_lp_breaks_a_tie(tmp_path, write_lp, hemisphere_lights):
    """RTIBuilder's original-captures/ may hold camera JPEGs of the same names as jpeg-exports/:
    the .lp's path says which."""
    dirs = hemisphere_lights(N)
    root, lp, photos = _project(tmp_path, write_lp, dirs)
    for i, p in enumerate(photos):
        _photo(root / "original-captures" / p.name, N - 1 - i)
    _assert_photos(load_capture(root), photos, dirs)


def test_a_missing_photo_is_named_with_where_cbm_looked(tmp_path, write_lp, hemisphere_lights):
    dirs = hemisphere_lights(N)
    root, lp, photos = _project(tmp_path, write_lp, dirs)
    photos[4].unlink()
    msg = _error(root)
    assert f"{lp}:6" in msg and photos[4].name in msg and "not found" in msg
    assert str(lp.parent) in msg and str(root) in msg


def test_the_search_is_bounded(tmp_path, write_lp, hemisphere_lights, monkeypatch):
    dirs = hemisphere_lights(1)
    deep = tmp_path / "cap" / "a" / "b" / "c" / "x.png"  # 3 levels below the .lp's folder
    _photo(deep, 0)
    lp = write_lp(tmp_path / "cap" / "lights.lp", ["x.png"], dirs)
    assert "2 levels down" in _error(lp)
    _photo(tmp_path / "cap" / "a" / "x.png", 0)
    assert load_capture(lp).spec.lights[0].image == tmp_path / "cap" / "a" / "x.png"
    for i in range(5):
        (tmp_path / "cap" / f"0{i}").mkdir()  # listed before a/: the limit is reached first
    monkeypatch.setattr(capture_files_module, "SEARCH_MAX_FOLDERS", 3)
    assert "stopping after 3 folders" in _error(lp)


def test_the_folder_tree_is_listed_once_per_capture(tmp_path, write_lp, hemisphere_lights, monkeypatch):
    import os

    dirs = hemisphere_lights(N)
    root, lp, photos = _project(tmp_path, write_lp, dirs)
    calls = []
    real = os.scandir
    monkeypatch.setattr(os, "scandir", lambda p: calls.append(p) or real(p))
    read_spec(lp)
    # assembly-files/, then the project and its jpeg-exports/ and original-captures/: each once
    assert sorted(map(str, calls)) == sorted(
        map(str, [lp.parent, root, root / "jpeg-exports", root / "original-captures"])
    )


# ---- folders -------------------------------------------------------------------------------------


def test_several_lp_files_in_assembly_files_are_listed(tmp_path, write_lp, hemisphere_lights):
    dirs = hemisphere_lights(N)
    root, lp, _ = _project(tmp_path, write_lp, dirs)
    (lp.parent / "myproject_crop.lp").write_text(lp.read_text())
    msg = _error(root)
    assert str(lp.parent) in msg and "myproject.lp" in msg and "myproject_crop.lp" in msg


def test_a_folder_without_a_capture_file_says_what_to_give(tmp_path):
    _photo(tmp_path / "img1.png", 0)
    msg = _error(tmp_path)
    assert str(tmp_path) in msg and "assembly-files" in msg and "--lights" in msg


# ---- a dome's light-only .lp with a folder of photos ---------------------------------------------


def _dome(tmp_path, dirs):
    lp = tmp_path / "dome.lp"
    lp.write_text(f"{len(dirs)}\n" + "".join(f"{x:.9f} {y:.9f}\t{z:.9f}\n" for x, y, z in dirs))
    return lp


def test_photos_folder_with_light_only_lp(tmp_path, hemisphere_lights):
    dirs = hemisphere_lights(12)
    names = [f"img{i + 1}.png" for i in range(12)]  # img2 before img10: natural order
    for i in np.random.default_rng(0).permutation(12):
        _photo(tmp_path / "photos" / names[i], int(i))
    (tmp_path / "photos" / "notes.txt").write_text("not a photo")
    (tmp_path / "photos" / "._img1.png").write_bytes(b"macOS resource fork")
    (tmp_path / "photos" / "thumbs").mkdir()
    _photo(tmp_path / "photos" / "thumbs" / "img1.png", 0)
    cap = load_capture(tmp_path / "photos", lights=_dome(tmp_path, dirs))
    _assert_photos(cap, [tmp_path / "photos" / n for n in names], dirs)
    assert cap.spec.source == tmp_path / "photos"


def test_photo_files_sort_naturally(tmp_path):
    names = ["img10.png", "IMG3.JPG", "img2.tif", "img01.exr", "img1.jpeg", "img2b.png", "scan.TIFF", "x.txt"]
    for n in names:
        (tmp_path / n).write_bytes(b"")
    assert [p.name for p in photo_files(tmp_path)] == [
        "img01.exr",
        "img1.jpeg",
        "img2.tif",
        "img2b.png",
        "IMG3.JPG",
        "img10.png",
        "scan.TIFF",
    ]


def test_photo_count_must_match_the_lights(tmp_path, hemisphere_lights):
    lp = _dome(tmp_path, hemisphere_lights(6))
    for i in range(5):
        _photo(tmp_path / "photos" / f"p{i}.png", i)
    msg = _error(tmp_path / "photos", lights=lp)
    assert str(tmp_path / "photos") in msg and "5 photos" in msg and str(lp) in msg and "6 lights" in msg


def test_light_only_lp_alone_asks_for_the_photos(tmp_path, hemisphere_lights):
    lp = _dome(tmp_path, hemisphere_lights(3))
    msg = _error(lp)
    assert str(lp) in msg and "--lights" in msg and "folder of photos" in msg


def test_lights_must_be_light_only_and_capture_a_folder(make_capture, hemisphere_lights, tmp_path):
    named = make_capture([np.full((4, 4, 3), 100, np.uint8)] * 3, hemisphere_lights(3))
    msg = _error(named.parent, lights=named)
    assert str(named) in msg and "without --lights" in msg
    dome = _dome(tmp_path, hemisphere_lights(3))
    assert "give the folder that holds the photos" in _error(named, lights=dome)


def test_mixed_lines_are_an_error(tmp_path, hemisphere_lights):
    lp = tmp_path / "mixed.lp"
    lp.write_text("2\n0.1 0.2 0.9\na.png 0.2 0.1 0.9\n")
    assert f"{lp}:3" in _error(lp)


# ---- the command line ----------------------------------------------------------------------------


def test_cli_fits_an_rtibuilder_project_folder(tmp_path, write_lp, hemisphere_lights, capsys):
    dirs = hemisphere_lights(N)
    root, lp, _ = _project(tmp_path, write_lp, dirs)
    out = tmp_path / "m.exr"
    assert main(["fit", str(root), "-o", str(out), "--models", "ptm"]) == 0
    assert capsys.readouterr().out.startswith(f"{lp}: {N} lights, 8x8")
    model = read_model(out)
    np.testing.assert_allclose(model.meta["lights"], dirs, atol=1e-8)


def test_cli_fits_photos_with_lights(tmp_path, hemisphere_lights, capsys):
    dirs = hemisphere_lights(N)
    lp = _dome(tmp_path, dirs)
    for i in range(N):
        _photo(tmp_path / "photos" / f"shot{i + 1}.jpg", i)
    out = tmp_path / "m.exr"
    assert main(["fit", str(tmp_path / "photos"), "--lights", str(lp), "-o", str(out), "--models", "ptm"]) == 0
    assert capsys.readouterr().out.startswith(f"{tmp_path / 'photos'} (lights from {lp}, photos in name order)")
    np.testing.assert_allclose(read_model(out).meta["lights"], dirs, atol=1e-8)
    # errors: one line, exit status 2, no model written
    (tmp_path / "photos" / "shot9.jpg").write_bytes((tmp_path / "photos" / "shot1.jpg").read_bytes())
    out.unlink()
    for argv, words in (
        (["fit", str(tmp_path / "photos"), "--lights", str(lp)], ("9 photos", f"{N} lights")),
        (["fit", str(lp)], (str(lp), "--lights")),
    ):
        assert main([*argv, "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("cbm: ") and "\n" not in err and all(w in err for w in words), err
    assert not out.exists()
