"""relight / OpenLIME folders in the tiled layouts: deepzoom written and read, tarzoom and itarzoom
read (built here as OpenLIME's LayoutTiles.js reads them), tiles with overlap, and damaged folders
refused in one line naming the file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cbm.cli import main
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.formats.relight import tiles
from cbm.fitting.formats.relight.relight import RelightFile, read_relight, write_relight
from cbm.fitting.models.reference import render

H, W = 300, 600  # 3 x 2 tiles of 256 at full size, a pyramid of 3 levels (600, 300, 150 wide)


def _planes(seed: int = 0, n: int = 9) -> np.ndarray:
    """(H, W, n) uint8 smooth coefficient planes, with an edge so that tiles' seams would show."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W] / np.array([H, W])[:, None, None]
    out = np.stack([np.sin(2 * np.pi * (rng.uniform(0.5, 2) * x + rng.uniform(0.5, 2) * y)) for _ in range(n)], -1)
    out[H // 3 :, W // 2 :] *= -1
    return np.clip(128 + 100 * out, 0, 255).astype(np.uint8)


def _ptm(seed: int = 0) -> RelightFile:
    n = 18
    return RelightFile("ptm", "rgb", _planes(seed, n), np.full(n, 1.0 / 64), np.full(n, 0.5))


@pytest.fixture
def folders(tmp_path) -> dict[str, Path]:
    """The same PTM folder in the image layout and in deepzoom."""
    rf = _ptm()
    out = {layout: tmp_path / layout for layout in ("image", "deepzoom")}
    for layout, folder in out.items():
        write_relight(folder, rf, layout=layout)
    return out


def test_a_deepzoom_folder_is_a_pyramid_openlime_reads_and_holds_the_plain_layouts_planes(folders):
    dz = folders["deepzoom"]
    assert not (dz / "plane_0.jpg").exists() and (dz / "plane_5.dzi").is_file()
    dzi = (dz / "plane_0.dzi").read_text()
    assert 'TileSize="256"' in dzi and 'Overlap="0"' in dzi and f'Width="{W}"' in dzi and f'Height="{H}"' in dzi
    levels = sorted(int(p.name) for p in (dz / "plane_0_files").iterdir())
    assert levels == [0, 1, 2]  # OpenLIME's deepzoom: level 0 one tile, the last full size
    assert sorted(p.name for p in (dz / "plane_0_files" / "2").iterdir()) == [
        f"{x}_{y}.jpg" for x in range(3) for y in range(2)
    ]
    assert Image.open(dz / "plane_0_files" / "0" / "0_0.jpg").size == (W // 4, H // 4)
    plain, tiled = read_relight(folders["image"]), read_relight(dz)
    assert tiled.layout == "deepzoom" and plain.layout == "image"
    # JPEG blocks never straddle a 256-pixel tile's edge: the tiles hold the plain layout's pixels
    assert np.array_equal(tiled.planes, plain.planes)


def test_every_command_that_opens_a_folder_opens_a_deepzoom_one(folders, tmp_path, capsys):
    light = make_light((0.3, 0.2, 0.93))
    a, b = (load_any_model(folders[k]) for k in ("image", "deepzoom"))
    assert np.array_equal(render(a, "ptm", [light]), render(b, "ptm", [light]))
    for cmd in (
        ["info", str(folders["deepzoom"])],
        ["relight", str(folders["deepzoom"]), "--light", "0.3,0.2,0.93", "-o", str(tmp_path / "r.png")],
    ):
        assert main(cmd) == 0, capsys.readouterr().err
    assert main(["import", str(folders["deepzoom"]), "-o", str(tmp_path / "m.exr")]) == 0


def _tarzoom_from(dz: Path, out: Path, interleaved: bool, planes: int) -> None:
    """``dz``'s tiles as OpenLIME's tarzoom (plane_j.tzi/.tzb) or itarzoom (planes.tzi/.tzb)."""
    out.mkdir()
    shutil.copy(dz / "info.json", out / "info.json")
    levels = sorted(int(p.name) for p in (dz / "plane_0_files").iterdir())

    def tiles_of(j):  # level by level from the one-tile level, row by row
        for level in levels:
            d = dz / f"plane_{j}_files" / str(level)
            cols = 1 + max(int(p.stem.split("_")[0]) for p in d.iterdir())
            rows = 1 + max(int(p.stem.split("_")[1]) for p in d.iterdir())
            for y in range(rows):
                for x in range(cols):
                    yield (d / f"{x}_{y}.jpg").read_bytes()

    head = {"nlevels": len(levels), "format": "jpg", "overlap": 0, "width": W, "height": H, "tilesize": 256}
    if interleaved:
        every = [list(tiles_of(j)) for j in range(planes)]
        blobs = [every[j][i] for i in range(len(every[0])) for j in range(planes)]
        names, extra = [("planes", blobs)], {"mode": "interleaved", "stride": planes}
    else:
        names, extra = [(f"plane_{j}", list(tiles_of(j))) for j in range(planes)], {}
    for name, blobs in names:
        offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs])]).tolist()
        (out / f"{name}.tzb").write_bytes(b"".join(blobs))
        (out / f"{name}.tzi").write_text(json.dumps({**head, **extra, "offsets": offsets}))


@pytest.mark.parametrize("interleaved", [False, True], ids=["tarzoom", "itarzoom"])
def test_a_tarzoom_or_itarzoom_folder_holds_the_same_planes(folders, tmp_path, interleaved):
    out = tmp_path / "tar"
    _tarzoom_from(folders["deepzoom"], out, interleaved, 6)
    rf = read_relight(out)
    assert rf.layout == ("itarzoom" if interleaved else "tarzoom")
    assert np.array_equal(rf.planes, read_relight(folders["image"]).planes)


def test_tiles_with_overlap_are_cut_to_their_own_pixels(folders, tmp_path):
    """Deep Zoom's own numbering (level 0 a pixel) with a pixel of overlap on every inner edge."""
    out = tmp_path / "overlap"
    out.mkdir()
    shutil.copy(folders["image"] / "info.json", out)
    images = [np.asarray(Image.open(folders["image"] / f"plane_{j}.jpg")) for j in range(6)]
    for j, image in enumerate(images):
        (out / f"plane_{j}.dzi").write_text(
            f'<Image TileSize="254" Overlap="1" Format="jpg"><Size Width="{W}" Height="{H}"/></Image>'
        )
        full = out / f"plane_{j}_files" / "10"  # ceil(log2(600)) = 10: the one-pixel numbering's full size
        full.mkdir(parents=True)
        (out / f"plane_{j}_files" / "9").mkdir()  # a coarser level, not read
        for y in range(-(-H // 254)):
            for x in range(-(-W // 254)):
                x0, y0 = max(0, x * 254 - 1), max(0, y * 254 - 1)
                x1, y1 = min(W, (x + 1) * 254 + 1), min(H, (y + 1) * 254 + 1)
                Image.fromarray(image[y0:y1, x0:x1]).save(
                    full / f"{x}_{y}.jpg", "PNG" if j == 0 else "JPEG", quality=100, subsampling=0
                )
    with pytest.raises(CbmError, match=r"0_0.jpg: a PNG RGB image; relight tiles are RGB JPEGs"):
        read_relight(out)
    for p in (out / "plane_0_files" / "10").iterdir():  # as JPEGs of best quality
        Image.open(p).convert("RGB").save(p, "JPEG", quality=100, subsampling=0)
    err = np.abs(read_relight(out).planes.astype(int) - np.concatenate(images, axis=-1))
    assert err.max() <= 4 and err.mean() < 0.5  # re-encoded tiles; a tile a pixel off would be tens of levels


DAMAGED = {
    "missing tile": (lambda f: (f / "plane_1_files" / "2" / "2_1.jpg").unlink(), "2_1.jpg: missing"),
    "no levels": (lambda f: shutil.rmtree(f / "plane_0_files"), "plane_0_files: missing or holding no level"),
    "dzi size": (
        lambda f: (f / "plane_0.dzi").write_text(
            (f / "plane_0.dzi").read_text().replace(f'Width="{W}"', 'Width="640"')
        ),
        f"plane_0.dzi: 640x{H}, but info.json says {W}x{H}",
    ),
    "dzi png": (
        lambda f: (f / "plane_0.dzi").write_text((f / "plane_0.dzi").read_text().replace('"jpg"', '"png"')),
        "tiles in format 'png'",
    ),
    "not a dzi": (lambda f: (f / "plane_0.dzi").write_text("hello"), "no Format; not a Deep Zoom descriptor"),
    "small tile": (
        lambda f: Image.new("RGB", (100, 44)).save(f / "plane_0_files" / "2" / "2_1.jpg", "JPEG"),
        "2_1.jpg: a 100x44 tile; the layout needs 88x44",
    ),
}


@pytest.mark.parametrize("case", list(DAMAGED))
def test_a_damaged_deepzoom_folder_is_refused_naming_the_file(folders, capsys, case):
    damage, message = DAMAGED[case]
    damage(folders["deepzoom"])
    assert main(["info", str(folders["deepzoom"])]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cbm: ") and err.count("\n") == 1 and message in err, err


def test_a_truncated_or_misindexed_tarzoom_is_refused(folders, tmp_path):
    out = tmp_path / "tar"
    _tarzoom_from(folders["deepzoom"], out, False, 6)
    body = (out / "plane_2.tzb").read_bytes()
    (out / "plane_2.tzb").write_bytes(body[: len(body) // 2])
    with pytest.raises(CbmError, match=r"plane_2.tzb: \d+ bytes; its index needs \d+: the file is truncated"):
        read_relight(out)
    index = json.loads((out / "plane_1.tzi").read_text())
    (out / "plane_1.tzi").write_text(json.dumps({**index, "offsets": index["offsets"][:-3]}))
    with pytest.raises(CbmError, match=r"plane_1.tzi: 7 offsets; 9 tiles x 1 images need 10"):
        read_relight(out)
    (out / "plane_0.tzi").write_text(json.dumps({**index, "offsets": index["offsets"][::-1]}))
    with pytest.raises(CbmError, match=r"plane_0.tzi: 'offsets' do not rise"):
        read_relight(out)


def test_export_writes_a_deepzoom_folder_with_layout(tmp_path, capsys):
    from cbm.assets import asset

    out = tmp_path / "web"
    assert (
        main(["export", str(asset("sample.exr")), "--format", "relight", "--layout", "deepzoom", "-o", str(out)]) == 0
    )
    assert "deepzoom layout" in capsys.readouterr().out and tiles.layout_of(out) == "deepzoom"
    assert main(["export", str(asset("sample.exr")), "--layout", "deepzoom", "-o", str(tmp_path / "x.ptm")]) == 2
    assert "--layout deepzoom is for a relight folder" in capsys.readouterr().err


RELIGHT_MADE = Path(__file__).parent / "data" / "relight_tiled"


@pytest.mark.parametrize("layout", ["tarzoom", "itarzoom"])
def test_relights_own_tarzoom_and_itarzoom_folders_open_and_render_as_the_plain_one(layout, tmp_path):
    """Folders that relight's own layout code wrote (tests/data/relight_tiled/README.md) from the
    plain folder of ``_ptm()``: read as the planes it tiled (within its second JPEG encoding, at 95),
    the two layouts alike, and rendered by ``cbm relight`` within a level of the plain folder."""
    rf = read_relight(RELIGHT_MADE / layout)
    assert rf.layout == layout and rf.type == "ptm"
    d = np.abs(rf.planes.astype(np.float64) - _ptm().planes)
    assert d.mean() < 1.0 and d.max() <= 12
    assert np.array_equal(rf.planes, read_relight(RELIGHT_MADE / "tarzoom").planes)
    plain = tmp_path / "plain"
    write_relight(plain, _ptm(), layout="image")
    renders = []
    for folder in (RELIGHT_MADE / layout, plain):
        out = tmp_path / f"{folder.name}.png"
        assert main(["relight", str(folder), "--light", "0.4,0.3,0.866", "-o", str(out)]) == 0
        renders.append(np.asarray(Image.open(out)).astype(np.float64))
    assert np.abs(renders[0] - renders[1]).mean() < 1.0
