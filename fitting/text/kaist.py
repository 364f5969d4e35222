"""Word crops of the KAIST Scene Text Database (its English part), for ``cbm eval-text --kaist``.

The database (Lee et al., KAIST 2010) holds photos (``*.JPG``), one XML file per photo naming it
and its word boxes (``<word x= y= width= height=>``), and a bitmap mask per photo (``*.bmp``, text
where the red channel is >= 128). Each word box is cropped with a margin of 10% of its height on
every side (clipped to the photo); the crop's truth is the mask in the same window. Photos whose
mask or image is missing are skipped and listed; word boxes where the mask marks no text (the
database marks some words of a photo only) are left out and counted. Nothing of the database is in this repository
(it states no licence): give the folder.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path, PureWindowsPath

import numpy as np

from cbm.fitting.core.errors import CbmError

#: margin around each word box, as a share of its height
MARGIN = 0.10
#: text pixels of a KAIST mask: red channel at least this
TEXT_RED = 128
#: the categories the picker is trained and tuned on; the others are held out for evaluation
DEV_CATEGORIES = ("(E.S)A-shadow", "(E.S)C-outdoor1", "(E.S)D-indoor", "(E.M)B-indoor")
#: crops smaller than this (pixels, either side) are left out: too small to binarize
MIN_SIDE = 8


@dataclass(frozen=True)
class Crop:
    """One word: its photo's category (the folder), name, box index, RGB crop and text truth."""

    category: str
    photo: str
    index: int
    image: np.ndarray  # (h, w, 3) uint8
    truth: np.ndarray  # (h, w) bool

    @property
    def name(self) -> str:
        return f"{self.category}/{self.photo}#{self.index}"


@dataclass
class KaistSet:
    crops: list[Crop]
    skipped: list[str]  # photos left out, with the reason
    unmarked: int = 0  # word boxes whose mask marks no text (left out)


def _read_rgb(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise CbmError(f"{path}: cannot read this image ({exc})") from None


def _beside(folder: Path, name: str) -> Path | None:
    """The file ``name`` in ``folder``, its case ignored (the XML says DSC01.JPG, the disk dsc01.jpg)."""
    exact = folder / name
    if exact.is_file():
        return exact
    low = name.lower()
    return next((p for p in folder.iterdir() if p.name.lower() == low and p.is_file()), None)


def word_boxes(xml_path: Path) -> tuple[str, list[tuple[int, int, int, int]]]:
    """(image name, [(x, y, width, height)]) of a KAIST XML file."""
    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise CbmError(f"{xml_path}: not a KAIST XML file ({exc})") from None
    image = root.find(".//imageName")
    if image is None or not (image.text or "").strip():
        raise CbmError(f"{xml_path}: no <imageName>; is this a KAIST XML file?")
    boxes = []
    for w in root.iter("word"):
        try:
            boxes.append(tuple(int(float(w.get(k, "nan"))) for k in ("x", "y", "width", "height")))
        except ValueError:
            raise CbmError(f"{xml_path}: a <word> without numeric x, y, width, height") from None
    return PureWindowsPath(image.text.strip()).name, boxes  # some name a Windows path: image\\1-1\\x.jpg


def crop_window(box: tuple[int, int, int, int], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1) of a word box with its margin, inside a photo of ``shape`` (h, w)."""
    x, y, bw, bh = box
    m = int(math.ceil(MARGIN * bh))
    h, w = shape
    return max(0, y - m), min(h, y + bh + m), max(0, x - m), min(w, x + bw + m)


def read_kaist(folder: str | Path, categories: tuple[str, ...] | None = None) -> KaistSet:
    """Every word crop under ``folder`` (searched recursively for KAIST XML files), from the
    categories (folder names, e.g. ``(E.S)A-shadow``) in ``categories`` if given."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CbmError(f"{folder}: {'is a file' if folder.exists() else 'not found'}; give the KAIST folder")
    xmls = sorted(folder.rglob("*.xml"), key=lambda p: str(p).lower())
    if categories is not None:
        wanted = {c.lower() for c in categories}
        xmls = [p for p in xmls if p.parent.name.lower() in wanted]
    if not xmls:
        what = f" in the categories {', '.join(categories)}" if categories else ""
        raise CbmError(f"{folder}: no KAIST XML files{what}; give the folder holding the database's English part")
    crops, skipped, unmarked = [], [], 0
    for xml_path in xmls:
        name, boxes = word_boxes(xml_path)
        img_path = _beside(xml_path.parent, name)
        mask_path = _beside(xml_path.parent, Path(name).stem + ".bmp")
        if img_path is None or mask_path is None:
            skipped.append(f"{xml_path.parent.name}/{name}: no {'photo' if img_path is None else 'mask'}")
            continue
        img, mask = _read_rgb(img_path), _read_rgb(mask_path)[..., 0] >= TEXT_RED
        if img.shape[:2] != mask.shape:
            skipped.append(f"{xml_path.parent.name}/{name}: mask size differs from the photo's")
            continue
        for i, box in enumerate(boxes):
            y0, y1, x0, x1 = crop_window(box, img.shape[:2])
            if y1 - y0 < MIN_SIDE or x1 - x0 < MIN_SIDE:
                continue
            truth = mask[y0:y1, x0:x1]
            if not truth.any():  # the database marks some words only: no truth here, nothing to score
                unmarked += 1
                continue
            crops.append(Crop(xml_path.parent.name, name, i, img[y0:y1, x0:x1], truth))
    return KaistSet(crops, skipped, unmarked)


@dataclass
class KaistResult:
    """Per method: each crop's (precision, recall, F) and its binarization."""

    scores: dict[str, np.ndarray]  # method -> (n_crops, 3)
    masks: dict[str, list[np.ndarray]]


def evaluate(crops: list[Crop], methods: dict, progress: bool | None = None) -> KaistResult:
    """Score every method (name -> ``f(image) -> text mask``) on every crop."""
    from cbm.fitting.core.progress import Progress
    from cbm.fitting.text.benchmark import scores

    out = {m: [] for m in methods}
    masks = {m: [] for m in methods}
    with Progress(len(crops) * len(methods), "binarizing word crops", progress) as bar:
        for c in crops:
            for name, fn in methods.items():
                m = np.asarray(fn(c.image), bool)
                out[name].append(scores(m, c.truth))
                masks[name].append(m)
                bar.advance()
    return KaistResult({k: np.array(v).reshape(-1, 3) for k, v in out.items()}, masks)


def format_table(result: KaistResult, crops: list[Crop], labels: dict[str, str]) -> str:
    """Mean P, R, F per method, over all crops and per category, and the share of crops under F 20."""
    cats = sorted({c.category for c in crops})
    head = f"{'method':26s}{'all crops':>22s}{'F<20':>7s}" + "".join(f"{c[:18]:>20s}" for c in cats)
    lines = [
        f"KAIST word crops: {len(crops)} from {len({c.category + c.photo for c in crops})} photos (box + "
        f"{100 * MARGIN:.0f}% of its height each side); pixel P, R, F per crop, averaged",
        head,
        f"{'':26s}{'P     R     F':>22s}{'':>7s}" + "".join(f"{'F':>20s}" for _ in cats),
    ]
    for m, s in result.scores.items():
        per = "".join(f"{s[[c.category == k for c in crops], 2].mean():>20.1f}" for k in cats)
        lines.append(
            f"{labels.get(m, m):26s}{s[:, 0].mean():>10.2f}{s[:, 1].mean():>6.2f}{s[:, 2].mean():>6.1f}"
            f"{100 * np.mean(s[:, 2] < 20):>6.1f}%" + per
        )
    return "\n".join(lines)


def worst_sheet(result: KaistResult, crops: list[Crop], per_method: int = 8, height: int = 48) -> np.ndarray:
    """(H, W, 3) uint8 contact sheet: for each method a row of its ``per_method`` worst crops, each as
    photo | truth | its mask (text black), scaled to ``height`` pixels."""
    import cv2

    def fit(img: np.ndarray) -> np.ndarray:
        h, w = img.shape[:2]
        return cv2.resize(img, (max(1, round(w * height / h)), height), interpolation=cv2.INTER_AREA)

    def grey(mask: np.ndarray) -> np.ndarray:
        return np.repeat(np.where(mask, 0, 255).astype(np.uint8)[..., None], 3, 2)

    rows = []
    for m, s in result.scores.items():
        tiles = []
        for i in np.argsort(s[:, 2], kind="stable")[:per_method]:
            c = crops[i]
            trio = np.concatenate([fit(c.image), fit(grey(c.truth)), fit(grey(result.masks[m][i]))], axis=1)
            tiles += [trio, np.full((height, 6, 3), 90, np.uint8)]
        row = np.concatenate(tiles, axis=1)
        label = np.full((18, row.shape[1], 3), 30, np.uint8)
        cv2.putText(
            label,
            f"{m}: worst {per_method} (photo | truth | result)",
            (4, 13),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (230, 230, 230),
            1,
            cv2.LINE_AA,
        )
        rows.append(np.concatenate([label, row], axis=0))
    width = max(r.shape[1] for r in rows)
    return np.concatenate([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0))) for r in rows], axis=0)
