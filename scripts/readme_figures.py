"""Regenerate the README's pictures of fitted models (docs/*.png) from the runs that give its tables.

usage: python scripts/readme_figures.py DEMO_DIR [--docs docs]

DEMO_DIR: the output of ``cbm demo --out DEMO_DIR`` (the four simulated surfaces and the real icon:
``icon.exr`` fitted without its held-out lights, ``icon/train.lp`` and ``icon/heldout_NN.png``).
Writes sponge_heldout.png and cloth_heldout.png (first held-out light), icon_heldout.png (first two),
icon_enhance.png (plain and RTIViewer's three enhancement views, PTM above CBM, half size),
icon_normals.png and teapot_sponge_cbm.png, all by the cbm command line's own renderers.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from cbm.fitting.core.images import write_png
from cbm.fitting.evaluation.pictures import labelled_row, stack_rows

LIGHT = "0.5,0.5,0.707"


def cbm(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "cbm", *args], check=True, stdout=subprocess.DEVNULL)


def png(path: Path) -> np.ndarray:
    """A written 8-bit PNG as (H, W, 3) uint8, as stored."""
    return np.asarray(Image.open(path).convert("RGB"))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("demo", type=Path)
    p.add_argument("--docs", type=Path, default=Path("docs"))
    a = p.parse_args()
    icon = a.demo / "icon"
    for surface in ("sponge", "cloth"):
        write_png(a.docs / f"{surface}_heldout.png", png(a.demo / surface / "heldout_00.png"))
    write_png(a.docs / "icon_heldout.png", stack_rows([png(icon / f"heldout_{i:02d}.png") for i in (0, 1)]))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        half = tmp / "icon_half.exr"
        cbm("fit", str(icon / "train.lp"), "-o", str(half), "--scale", "0.5")
        rows = []
        for model in ("ptm", "cbm"):
            panels, labels = [], []
            for enhance, label in (
                (None, "plain"),
                ("specular", "specular enhancement"),
                ("diffuse-gain", "diffuse gain"),
                ("unsharp", "unsharp mask"),
            ):
                if model == "cbm" and enhance == "diffuse-gain":  # a PTM-only view
                    panels.append(np.full_like(panels[0], 24))
                    labels.append("CBM: (no diffuse gain)")
                    continue
                out = tmp / f"{model}_{enhance}.png"
                cbm(
                    "render",
                    str(half),
                    "--model",
                    model,
                    "--light",
                    LIGHT,
                    "-o",
                    str(out),
                    *(["--enhance", enhance] if enhance else []),
                )
                panels.append(png(out))
                labels.append(f"{model.upper()}: {label}")
            rows.append(labelled_row(panels, labels))
        write_png(a.docs / "icon_enhance.png", stack_rows(rows))
        cbm(
            "render",
            str(a.demo / "icon.exr"),
            "--model",
            "ptm",
            "--component",
            "normals",
            "-o",
            str(a.docs / "icon_normals.png"),
        )
        cbm(
            "render",
            str(a.demo / "sponge.exr"),
            "--mesh",
            "teapot",
            "--model",
            "cbm",
            "--light=0.5,0.4,0.77",
            "--camera=-35,15,3.2",
            "-o",
            str(a.docs / "teapot_sponge_cbm.png"),
        )
    print(f"pictures in {a.docs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
