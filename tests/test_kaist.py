"""``cbm eval-text --kaist``: word crops of the KAIST Scene Text Database's layout, scored.

The database itself is not in the repository (no licence); these tests build photos in its layout
(a photo, an XML naming it with its word boxes, a .bmp mask whose red channel marks text).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cbm.cli import main
from cbm.fitting.text import benchmark
from cbm.fitting.text.kaist import MARGIN, crop_window, read_kaist

XML = """<?xml version="1.0" encoding="utf-8"?>
<images><image><imageName>{name}</imageName><resolution x="{w}" y="{h}" />
<words>{words}</words></image></images>
"""


def _photo(folder: Path, stem: str, samples, windows_name: bool = False) -> list[tuple[int, int, int, int]]:
    """A 160 x 360 photo holding the generated word images, its mask and XML; returns the boxes."""
    folder.mkdir(parents=True, exist_ok=True)
    photo = np.full((160, 360, 3), 200, np.uint8)
    mask = np.zeros((160, 360, 3), np.uint8)
    boxes = []
    for k, s in enumerate(samples):
        h, w = s.mask.shape
        y, x = 10 + 75 * (k % 2), 10
        photo[y : y + h, x : x + w] = s.image
        mask[y : y + h, x : x + w, 0] = np.where(s.mask, 255, 0)
        ys, xs = np.nonzero(s.mask)
        boxes.append((x + xs.min(), y + ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    Image.fromarray(photo).save(folder / f"{stem}.JPG", quality=95)
    Image.fromarray(mask).save(folder / f"{stem}.bmp")
    words = "".join(f'<word x="{x}" y="{y}" width="{w}" height="{h}"></word>' for x, y, w, h in boxes)
    name = f"image\\\\1-1\\\\{stem}.jpg" if windows_name else f"{stem}.JPG"
    (folder / f"{stem}.xml").write_text(XML.format(name=name, w=360, h=160, words=words), encoding="utf-8")
    return boxes


@pytest.fixture(scope="module")
def kaist_folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("kaist") / "English"
    words = benchmark.generate(2, seed=7, groups=("shadow", "reflection"))
    _photo(root / "Digital_Camera" / "(E.S)A-shadow", "DSC001", words[:2])
    _photo(root / "Mobile_Phone" / "(E.M)B-indoor", "P002", words[2:], windows_name=True)
    lone = root / "Digital_Camera" / "(E.S)A-shadow"
    (lone / "DSC009.xml").write_text(XML.format(name="DSC009.JPG", w=10, h=10, words=""), encoding="utf-8")
    return root


def test_word_boxes_are_cropped_with_their_margin(kaist_folder):
    data = read_kaist(kaist_folder)
    assert len(data.crops) == 4 and {c.category for c in data.crops} == {"(E.S)A-shadow", "(E.M)B-indoor"}
    assert any("DSC009" in s and "no photo" in s for s in data.skipped)
    c = data.crops[0]
    assert c.truth.any() and c.image.shape[:2] == c.truth.shape
    y0, y1, x0, x1 = crop_window((50, 40, 100, 20), (160, 360))
    assert (y0, y1, x0, x1) == (40 - 2, 60 + 2, 48, 152) and round(MARGIN * 20) == 2
    assert [c.category for c in read_kaist(kaist_folder, ("(E.M)B-indoor",)).crops] == ["(E.M)B-indoor"] * 2


def test_eval_text_kaist_prints_the_table_and_the_worst_crops(kaist_folder, tmp_path, capsys, monkeypatch):
    sheet = tmp_path / "worst.png"
    argv = ["eval-text", "--kaist", str(kaist_folder), "--methods", "ica,otsu", "--sheet", str(sheet)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "KAIST word crops: 4 from 2 photos" in out and "Otsu" in out and "1 photos skipped" in out
    img = np.asarray(Image.open(sheet))
    assert img.shape[0] > 2 * 48 and img.shape[2] == 3
    monkeypatch.chdir(tmp_path)  # without --sheet, the sheet goes to the current folder
    assert main(["eval-text", "--kaist", str(kaist_folder), "--methods", "otsu", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["crops"] == 4 and 0 <= d["methods"]["otsu"]["f"] <= 100
    assert d["worst_crops_sheet"] == "kaist_worst.png" and (tmp_path / "kaist_worst.png").is_file()


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--kaist", "/no/such/folder"], ["not found"]),
        (["--kaist", "{root}", "--categories", "(E.S)Z-none"], ["no KAIST XML files"]),
        (["--kaist", "{root}", "--methods", "magic"], ["--methods"]),
        (["--sheet", "x.png"], ["--kaist"]),
        (["--kaist", "{root}", "--sheet", "x.jpg"], ["PNG"]),
    ],
)
def test_bad_kaist_arguments_fail_in_one_line(kaist_folder, capsys, extra, words):
    argv = ["eval-text", *[e.format(root=kaist_folder) for e in extra]]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cbm: ") and "\n" not in err and all(w in err for w in words), err


def test_a_broken_xml_is_named(tmp_path, capsys):
    (tmp_path / "cat").mkdir()
    (tmp_path / "cat" / "a.xml").write_text("<images><image>", encoding="utf-8")
    assert main(["eval-text", "--kaist", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "a.xml" in err and "not a KAIST XML file" in err


def test_a_word_box_the_mask_leaves_unmarked_is_left_out_and_counted(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    words = benchmark.generate(1, seed=3, groups=("shadow",))
    folder = tmp_path / "English" / "(E.S)A-shadow"
    _photo(folder, "DSC100", words)
    xml = folder / "DSC100.xml"
    xml.write_text(xml.read_text().replace("</words>", '<word x="200" y="100" width="60" height="30"></word></words>'))
    data = read_kaist(tmp_path)
    assert len(data.crops) == 1 and data.unmarked == 1
    assert main(["eval-text", "--kaist", str(tmp_path), "--methods", "otsu"]) == 0
    assert "1 word boxes left out: their mask marks no text" in capsys.readouterr().out
