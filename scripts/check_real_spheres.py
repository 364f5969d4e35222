"""Compare ``cbm lights`` on a real highlight-RTI capture with the capture's own light file.

usage: python scripts/check_real_spheres.py PHOTOS/ REFERENCE.lp [--sphere CX,CY,R | --sphere auto] [--exif-lens]

Runs the light finder of ``cbm lights`` (same sphere options) on the photos of PHOTOS/ and prints,
per photo and overall, the angle between its direction and the one REFERENCE.lp gives the photo of
the same name (RTIBuilder's or RelightLab's output for the same photos), and the mean elevation
difference.  Used for the real-capture table of docs/results.md; the captures are not in this
repository (see there for where they come from).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cbm.cli.lights import SPHERE_OPTIONS, find_capture_lights
from cbm.fitting.capture.spheres.geometry import angle_deg
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import azimuth_elevation


def reference_lights(path: Path) -> dict[str, np.ndarray]:
    """name -> unit direction of an .lp's 'name x y z' lines (names by their last path part)."""
    out = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines()[1:]:
        parts = line.split()
        if len(parts) >= 4:
            d = np.array([float(v) for v in parts[1:4]])
            out[Path(parts[0].replace("\\", "/")).name] = d / np.linalg.norm(d)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("photos", type=Path)
    p.add_argument("reference", type=Path)
    for a in SPHERE_OPTIONS.args:
        a.add_to(p)
    a = p.parse_args()
    try:
        found = find_capture_lights(a.photos, a, progress=False)
    except CbmError as exc:
        print(f"cbm: {exc}", file=sys.stderr)
        return 2
    ref = reference_lights(a.reference)
    errs, d_el = [], []
    for i, photo in enumerate(found.photos):
        r = ref.get(photo.path.name)
        if r is None or photo.direction is None:
            print(f"{i + 1:4d} {photo.path.name:<28} {'not in the reference' if r is None else photo.problem}")
            continue
        e = float(angle_deg(photo.direction, r))
        el, el_ref = float(azimuth_elevation(photo.direction)[1]), float(azimuth_elevation(r)[1])
        errs.append(e)
        d_el.append(el - el_ref)
        print(f"{i + 1:4d} {photo.path.name:<28} el {el:5.1f} (reference {el_ref:5.1f})  angle {e:5.2f}")
    if errs:
        e = np.array(errs)
        print(
            f"{len(e)} of {len(found.photos)} photos: angle to the reference mean {e.mean():.2f}, median "
            f"{np.median(e):.2f}, max {e.max():.2f} degrees; elevation difference mean {np.mean(d_el):+.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
