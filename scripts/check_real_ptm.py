"""Read real .ptm files (raw or JPEG-compressed) and render each, to look at: upright, not mirrored.

usage: python scripts/check_real_ptm.py PATH... [--out DIR]

For each PATH: prints what the reader made of it (format, file format line, size, scales,
biases; for a JPEG .ptm the compression lines of its header), then writes DIR/NAME_top.png (light
from the camera, 0,0,1) and DIR/NAME_left.png (raking light from the left, -0.7,0,0.714) with
``cbm relight``.  Under the raking light, slopes facing left are bright: a relief that reads as
cut in rather than raised, or writing that reads mirrored, means the rows or columns are flipped.
Exit status 1 if any file could not be read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cbm.cli import main as cbm
from cbm.fitting.core.errors import CbmError
from cbm.fitting.formats.ptm.ptmfile import JPEG_FORMATS, read_ptm

LIGHTS = {"top": "0,0,1", "left": "-0.7,0,0.714"}
#: the JPEG header's lines after the biases (cbm.fitting.formats.ptm.ptm_jpeg's docstring)
JPEG_LINES = ("quality", "transforms", "motion x", "motion y", "order", "references", "JPEG sizes", "side info sizes")


def jpeg_lines(path: Path) -> list[str]:
    """The compression lines of a JPEG .ptm's header, as text (for the printout only)."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    lines = head.split(b"\n")
    return [b.decode("ascii", errors="replace").strip() for b in lines[6 : 6 + len(JPEG_LINES)]]


def check(path: Path, out: Path) -> bool:
    try:
        ptm = read_ptm(path)
    except CbmError as exc:
        print(f"{path}: NOT READ: {exc}")
        return False
    h, w = ptm.shape
    print(f"{path}: {ptm.version} {ptm.file_format or ptm.format} -> {ptm.format}, {w}x{h}")
    print(f"  scale {' '.join(f'{s:g}' for s in ptm.scale)}  bias {' '.join(f'{b:g}' for b in ptm.bias)}")
    if ptm.file_format in JPEG_FORMATS:
        for name, line in zip(JPEG_LINES, jpeg_lines(path)):
            print(f"  {name:16s} {line}")
    for tag, light in LIGHTS.items():
        png = out / f"{path.stem}_{tag}.png"
        if cbm(["relight", str(path), "--light", light, "-o", str(png)]) != 0:
            return False
    return True


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=Path("out/check_real_ptm"), help="folder for the PNGs")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    ok = [check(path, a.out) for path in a.paths]
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
