"""The --light and --out options the real-file check scripts share (check_real_rti.py,
check_real_relight.py): the lights they render at, parsed the same way."""

from __future__ import annotations

import argparse
from pathlib import Path

#: rendered when no --light is given: from above, and from the upper right at 45 degrees
DEFAULT_LIGHTS = ((0.0, 0.0, 1.0), (0.5, 0.5, 0.707))


def parse_light(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a light is LX,LY,LZ (three numbers), not {text!r}") from None
    return x, y, z


def add_light_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--light", action="append", type=parse_light, help="LX,LY,LZ (repeatable)")
    p.add_argument("--out", type=Path, default=Path("."), help="folder for the PNGs (default: here)")


def lights(a: argparse.Namespace) -> list[tuple[float, float, float]]:
    """The lights asked for, or DEFAULT_LIGHTS."""
    return a.light or list(DEFAULT_LIGHTS)


def png_name(stem: str, light: tuple[float, float, float]) -> str:
    """The file a render at ``light`` is written to: <stem>_<lx>_<ly>_<lz>.png."""
    return f"{stem}_{'_'.join(f'{c:g}' for c in light)}.png"
