"""``cbm lights``: light directions from the reflective spheres in the photos (highlight RTI); and
the sphere options ``cbm fit`` shares."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cbm.cli.command import JSON, Command, Group, UsageError, arg, out, require_suffix


def drop_list(text: str) -> set[int]:
    try:
        return {int(t) for t in text.split(",") if t.strip()}
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give photo numbers, e.g. 12,17 (the first photo is 1)") from None


SPHERE_OPTIONS = Group(
    "spheres (light directions from the highlights on them)",
    (
        arg(
            "--sphere",
            action="append",
            default=None,
            metavar="auto|CX,CY,R",
            help="a sphere's outline in pixels (x right, y down from the top-left pixel); repeat for several; "
            "auto (the default of cbm lights) finds them",
        ),
        arg(
            "--sphere-points",
            action="append",
            default=None,
            metavar="X1,Y1,X2,Y2,...",
            help="points on a sphere's outline: 3-4 give a circle, 5 or more an ellipse; repeat for several",
        ),
        arg("--focal-mm", type=float, default=None, help="lens focal length: perspective view rays (with --sensor-mm)"),
        arg("--sensor-mm", type=float, default=None, help="sensor width in mm (with --focal-mm)"),
        arg("--exif-lens", action="store_true", help="perspective view rays from the lens in the first photo's EXIF"),
        arg("--drop", type=drop_list, default=set(), metavar="N,N,...", help="photo numbers to leave out (from 1)"),
    ),
)


def wants_spheres(a: argparse.Namespace) -> bool:
    return bool(a.sphere or a.sphere_points)


def find_capture_lights(folder: Path, a: argparse.Namespace, progress: bool | None = None):
    """:func:`cbm.fitting.capture.spheres.lights.find_lights` of the photos in ``folder`` as the sphere
    options of ``a`` say; prints which spheres and projection it used."""
    from cbm.fitting.capture.files import photo_files
    from cbm.fitting.capture.spheres.detect import outline_from_points, parse_circle
    from cbm.fitting.capture.spheres.geometry import Lens
    from cbm.fitting.capture.spheres.lights import find_lights, lens_from_exif
    from cbm.fitting.core.errors import CbmError
    from cbm.fitting.core.images import image_size

    if not folder.is_dir():
        raise CbmError(f"{folder}: {'is a file' if folder.exists() else 'not found'}; give the folder of photos")
    photos = photo_files(folder)
    if not photos:
        raise CbmError(f"{folder}: no photos (PNG, JPEG, TIFF or EXR) in this folder")
    given = [s for s in (a.sphere or []) if s.strip().lower() != "auto"]
    if given and len(given) != len(a.sphere or []):
        raise UsageError("--sphere auto finds the spheres: give it alone, or give every sphere as cx,cy,r")
    spheres = [parse_circle(s) for s in given] + [outline_from_points(p) for p in (a.sphere_points or [])]
    if (a.focal_mm is None) != (a.sensor_mm is None):
        raise UsageError("--focal-mm and --sensor-mm go together (the lens's focal length and the sensor's width)")
    size = image_size(photos[0])
    w, h = size if size else (0, 0)
    if a.focal_mm is not None:
        if not (a.focal_mm > 0 and a.sensor_mm > 0):
            raise UsageError("--focal-mm and --sensor-mm must be positive")
        lens, how = Lens.from_mm(a.focal_mm, a.sensor_mm, w, h), "perspective (--focal-mm, --sensor-mm)"
    elif a.exif_lens:
        lens = lens_from_exif(photos[0], w, h)
        if lens is None:
            raise CbmError(f"{photos[0]}: no focal length in its EXIF; give --focal-mm and --sensor-mm")
        how = f"perspective (EXIF of {photos[0].name}: {lens.focal_px:.0f} px focal length)"
    else:
        lens, how = None, "orthographic"
    result = find_lights(photos, spheres or None, lens, a.drop, progress)
    kind = "found" if result.found else "given"
    print(f"{folder}: {len(photos)} photos; spheres ({kind}): {', '.join(map(str, result.spheres))}; view rays {how}")
    return result


def report_lights(result) -> None:
    """One line per photo, then the photos without a direction by name."""
    from cbm.fitting.core.lights import azimuth_elevation

    for i, p in enumerate(result.photos):
        if p.direction is None:
            print(f"{i + 1:4d} {p.path.name:<28} no direction: {p.problem}")
            continue
        az, el = azimuth_elevation(p.direction)
        near = "" if p.position is None else "  near light at " + ",".join(f"{v:.0f}" for v in p.position)
        where = f"az {float(az):6.1f}  el {float(el):5.1f}"
        print(f"{i + 1:4d} {p.path.name:<28} {where}  confidence {p.confidence:.2f}{near}")
    if result.flagged:
        names = "; ".join(f"{p.path.name} ({p.problem})" for p in result.flagged)
        print(f"{len(result.flagged)} photo(s) without a direction, left out of the .lp: {names}")


def run_lights(a: argparse.Namespace) -> int:
    require_suffix(a.out, "-o", (".lp",), "the light file must end in .lp")
    if a.preview is not None:
        require_suffix(a.preview, "--preview", (".png",), "the contact sheet is a PNG")
    result = find_capture_lights(a.photos, a)
    side = result.write(a.out)
    if a.json:
        print(json.dumps(result.document(), indent=1))
    else:
        report_lights(result)
    if a.preview is not None:
        from cbm.fitting.capture.spheres.preview import write_preview

        write_preview(a.preview, result)
        print(f"contact sheet: {a.preview}")
    print(f"wrote {a.out} ({len(result.usable)} lights) and {side} (every photo, with its confidence)")
    return 0


COMMANDS = (
    Command(
        "lights",
        "light directions from the shiny spheres in the photos",
        "Find the reflective (chrome or black glossy) spheres in a folder of RTI photos, or take them as given, "
        "find each photo's highlight on them, and write the light directions as an .lp (with a JSON beside it "
        "holding every photo's confidence, highlights and, with two or more spheres, the light's position).  "
        "Photos whose sphere is shadowed or cut off are named and left out.  Directions: x right, y up, z toward "
        "the camera; orthographic view rays unless a lens is given (--focal-mm and --sensor-mm, or --exif-lens).",
        (
            "cbm lights photos/ -o photos/dirs.lp --preview sheet.png",
            "cbm lights photos/ -o photos/dirs.lp --sphere 2271,665,111 --drop 12,17",
            "cbm fit photos/dirs.lp -o model.exr",
        ),
        (
            arg("photos", type=Path, help="the folder of photos (name order: img2 before img10)"),
            out("the .lp light file to write"),
            arg(
                "--preview",
                type=Path,
                default=None,
                metavar="SHEET.png",
                help="write a contact sheet to check the lights",
            ),
            JSON,
            SPHERE_OPTIONS,
        ),
        run_lights,
        keeps=("out",),
    ),
)
