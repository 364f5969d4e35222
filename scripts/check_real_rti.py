"""Render real HSH .rti files at a few lights to PNG, for a person to look at.

usage: python scripts/check_real_rti.py FILE.rti... [--light LX,LY,LZ]... [--out DIR]

Reads each file with :func:`cbm.fitting.formats.rti.rtifile.read_rti` and evaluates its hemispherical
harmonics here, independently of the package's own HSH code: the 16 basis functions as
joncooper/rti ``js/rti.coffee`` ``computeWeights`` writes them, and the light handled as RTIViewer
1.1's default HSH rendering does (``defaultrendering.h`` applyHSH): the light normalised,
phi = atan2(ly, lx) in [0, 2 pi), theta = min(acos(lz), pi/2 - 0.04), the sum times 255 clamped to
[0, 255] and truncated to a byte.  Light x is image right, y image top, z toward the viewer; the
PNG's first row is the file's first row (the top).  Default lights: (0, 0, 1) and (0.5, 0.5, 0.707).
Writes DIR/<file stem>_<lx>_<ly>_<lz>.png (DIR: the current folder unless given).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import light_options  # scripts/ is on sys.path when a script runs
import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import write_png
from cbm.fitting.formats.rti.rtifile import read_rti

#: RTIViewer's limit on the light's angle from the normal (defaultrendering.h)
THETA_MAX = math.pi / 2 - 0.04


def hsh_weights(theta: float, phi: float) -> np.ndarray:
    """The 16 HSH basis values at (theta, phi), straight from joncooper/rti's computeWeights."""
    pi, sqrt, cos, sin = math.pi, math.sqrt, math.cos, math.sin
    ct = cos(theta)
    s = sqrt(ct - ct * ct)  # sqrt(cos(theta) - cos(theta)^2)
    q = -ct + ct * ct
    w = [
        1 / sqrt(2 * pi),
        sqrt(6 / pi) * (cos(phi) * s),
        sqrt(3 / (2 * pi)) * (-1 + 2 * ct),
        sqrt(6 / pi) * (s * sin(phi)),
        sqrt(30 / pi) * (cos(2 * phi) * q),
        sqrt(30 / pi) * (cos(phi) * (-1 + 2 * ct) * s),
        sqrt(5 / (2 * pi)) * (1 - 6 * ct + 6 * ct * ct),
        sqrt(30 / pi) * ((-1 + 2 * ct) * s * sin(phi)),
        sqrt(30 / pi) * (q * sin(2 * phi)),
        2 * sqrt(35 / pi) * cos(3 * phi) * (ct - ct * ct) ** 1.5,
        sqrt(210 / pi) * cos(2 * phi) * (-1 + 2 * ct) * q,
        2 * sqrt(21 / pi) * cos(phi) * s * (1 - 5 * ct + 5 * ct * ct),
        sqrt(7 / (2 * pi)) * (-1 + 12 * ct - 30 * ct * ct + 20 * ct * ct * ct),
        2 * sqrt(21 / pi) * s * (1 - 5 * ct + 5 * ct * ct) * sin(phi),
        sqrt(210 / pi) * (-1 + 2 * ct) * q * sin(2 * phi),
        2 * sqrt(35 / pi) * (ct - ct * ct) ** 1.5 * sin(3 * phi),
    ]
    return np.array(w, np.float64)


def light_angles(light: tuple[float, float, float]) -> tuple[float, float]:
    """(theta, phi) of a light as RTIViewer's HSH rendering takes them."""
    v = np.asarray(light, np.float64)
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise CbmError("the light (0, 0, 0) has no direction")
    lx, ly, lz = v / n
    phi = math.atan2(ly, lx)
    if phi < 0:
        phi += 2 * math.pi
    theta = min(math.acos(max(-1.0, min(1.0, lz))), THETA_MAX)
    return theta, phi


def render(coeffs: np.ndarray, light: tuple[float, float, float]) -> np.ndarray:
    """(H, W, 3, T) coefficients under ``light`` -> (H, W, 3) uint8, RTIViewer's clamp and truncation."""
    weights = hsh_weights(*light_angles(light))[: coeffs.shape[3]]
    value = (coeffs.astype(np.float64) @ weights) * 255.0
    return np.clip(value, 0.0, 255.0).astype(np.uint8)  # tobyte(): below 0 -> 0, above 255 -> 255, else truncated


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", type=Path, metavar="FILE")
    light_options.add_light_options(p)
    a = p.parse_args(argv)
    lights = light_options.lights(a)
    try:
        for path in a.files:
            rti = read_rti(path)
            h, w = rti.shape
            print(f"{path}: {w}x{h}, {rti.terms} terms, scale {np.round(rti.scale, 4)}, bias {np.round(rti.bias, 4)}")
            coeffs = rti.coeffs
            for light in lights:
                img = render(coeffs, light)
                name = light_options.png_name(path.stem, light)
                write_png(a.out / name, img)
                theta, phi = light_angles(light)
                print(
                    f"  light {light}: theta {math.degrees(theta):.1f} deg, phi {math.degrees(phi):.1f} deg, "
                    f"mean {img.mean():.1f}, clipped {np.mean(img == 255):.2%} -> {a.out / name}"
                )
    except CbmError as exc:
        print(f"check_real_rti: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
