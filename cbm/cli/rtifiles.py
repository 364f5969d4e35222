"""Commands for RTI interchange files: export (.ptm, .rti, normal maps) and import (.ptm, .rti)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cbm.cli.command import MODEL_CHOICES, Command, UsageError, arg, out, require_suffix
from cbm.fitting.formats.ptm.ptmfile import FORMATS
from cbm.fitting.models.model import HSH_TERM_COUNTS
from cbm.fitting.models.normals import NORMAL_SUFFIXES
from cbm.fitting.models.settings import DEFAULT_HSH_TERMS, DEFAULT_RBF_PLANES
from cbm.fitting.models.views import own_model


def is_capture(path: Path) -> bool:
    if path.name == "info.json" or (path.is_dir() and (path / "info.json").is_file()):
        return False  # a relight folder
    return path.is_dir() or path.suffix.lower() in (".lp", ".json")


def rendered_model(source, preferred: str) -> str:
    """The model whose renders an export is fitted to when --model is not given: ``preferred`` if
    the source holds it (a capture's photos need none), else the file's own model (:func:`own_model`)."""
    models = getattr(source, "models", None)
    if models is None or preferred in models:
        return preferred
    return own_model(source)


def relight_basis(source) -> str:
    """The basis a relight folder gets when --model is not given: RBF if the source holds one (a
    capture's photos: RBF, relight's own default), else HSH, else PTM."""
    models = getattr(source, "models", None)
    if models is None or "rbf" in models:
        return "rbf"
    return "hsh" if "hsh" in models else "ptm"


#: what -o cannot be for --format relight (a folder)
FILE_SUFFIXES = (".ptm", ".rti", ".hsh", ".exr", ".json", ".png", ".jpg", ".jpeg")


def run_export(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.formats.loader import load_any_model
    from cbm.fitting.formats.ptm.display_ptm import export_ptm
    from cbm.fitting.formats.ptm.ptmfile import write_ptm
    from cbm.fitting.formats.rti.display_rti import export_rti
    from cbm.fitting.formats.rti.rtifile import write_rti
    from cbm.fitting.models.normals import normal_map, write_normal_map

    if a.out is None and a.normals is None:
        raise UsageError("say what to write: -o OUT.ptm|OUT.rti|FOLDER, --normals OUT.png|OUT.exr, or both")
    if a.ptm_format == "web":
        return _export_web(a)
    relight = a.ptm_format == "relight"
    if a.out is not None and relight:
        if a.out.suffix.lower() in FILE_SUFFIXES:
            raise UsageError(f"-o {a.out}: --format relight writes a folder (info.json, plane_N.jpg); give its name")
    elif a.out is not None:
        what = "write an RTI file: OUT.ptm (PTM), OUT.rti (HSH), or a relight folder with --format relight"
        require_suffix(a.out, "-o", (".ptm", ".rti"), what)
    if a.rbf_planes is not None and not (relight and a.out is not None):
        raise UsageError("--rbf-planes is for a relight folder: --format relight -o FOLDER --model rbf")
    if a.layout != "image" and not (relight and a.out is not None):
        raise UsageError(f"--layout {a.layout} is for a relight folder: --format relight -o FOLDER")
    if relight and a.model == "cbm":
        raise UsageError(
            "--format relight holds a PTM, HSH or RBF basis: give --model ptm, hsh or rbf (fitted to the CBM's "
            "renders where the model has no such model)"
        )
    if a.normals is not None:
        require_suffix(a.normals, "--normals", NORMAL_SUFFIXES, "write a .png (8-bit) or .exr (float) normal map")
    capture = is_capture(a.source)
    if capture and a.normals is not None:
        raise UsageError(f"--normals needs a model file, not the capture {a.source}; fit it first with cbm fit")
    source = load_capture(a.source) if capture else load_any_model(a.source)
    rti = a.out is not None and a.out.suffix.lower() == ".rti" and not relight
    if relight:
        which = a.model or relight_basis(source)
    else:
        which = a.model or rendered_model(source, "hsh" if rti else "ptm")
    if a.rbf_planes is not None and which != "rbf":
        raise UsageError(f"--rbf-planes is for --model rbf, not {which}")
    if a.out is not None and relight:
        from cbm.fitting.core.atomic import output_bytes
        from cbm.fitting.formats.relight.display_relight import export_relight
        from cbm.fitting.formats.relight.relight import write_relight

        folder, report = export_relight(source, which, a.rbf_planes)
        write_relight(a.out, folder, layout=a.layout)
        size = output_bytes(a.out)
        print(
            f"wrote {a.out}/ (relight {folder.type}/{folder.colorspace}, {folder.nplanes} planes, "
            f"{folder.width}x{folder.height}, {a.layout} layout, {size / 1e6:.1f} MB)"
        )
        print("\n".join(report.lines()))
    elif a.out is not None and not rti:
        ptm, report = export_ptm(source, FORMATS[a.ptm_format], which)
        write_ptm(a.out, ptm)
        h, w = ptm.shape
        print(f"wrote {a.out} ({ptm.format}, {w}x{h}, {a.out.stat().st_size / 1e6:.1f} MB)")
        print("\n".join(report.lines()))
    elif a.out is not None:
        hsh, report = export_rti(source, a.hsh_terms, which)
        write_rti(a.out, hsh)
        h, w = hsh.shape
        print(f"wrote {a.out} (HSH, {hsh.terms} terms per colour, {w}x{h}, {a.out.stat().st_size / 1e6:.1f} MB)")
        print("\n".join(report.lines()))
    if a.normals is not None:
        source_of_normals = a.normals_from or own_model(source)
        write_normal_map(a.normals, normal_map(source, source_of_normals))
        print(
            f"wrote {a.normals} (normals from the {source_of_normals.upper()}: R = x right, G = y up, "
            "B = z toward the camera)"
        )
    return 0


def _export_web(a: argparse.Namespace) -> int:
    from cbm.cli.web import export_web

    if a.out is None or a.out.suffix.lower() in FILE_SUFFIXES:
        raise UsageError("--format web writes a folder (index.html, manifest.json, planes/): give its name with -o")
    given = [f for f, v in (("--model", a.model), ("--rbf-planes", a.rbf_planes), ("--normals", a.normals)) if v]
    if a.layout != "image":
        given.append("--layout")
    if given:
        raise UsageError(f"{given[0]} is not for --format web, which publishes every model the file holds")
    if is_capture(a.source):
        raise UsageError(f"--format web needs a model file, not the capture {a.source}; fit it first with cbm fit")
    return export_web(a.source, a.out)


def run_import(a: argparse.Namespace) -> int:
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.formats.loader import load_any_model, sniff

    require_suffix(a.out, "-o", (".exr",), "the model file must end in .exr")
    if sniff(a.rti_file) == "exr":
        raise UsageError(f"{a.rti_file} is already a model file (OpenEXR); cbm reads it as it is")
    model = load_any_model(a.rti_file)
    write_model(a.out, model, "float32")  # the file's coefficients exactly as read
    h, w = model.shape
    if "ptm_file" in model.meta:
        info = model.meta["ptm_file"]
        what = f"PTM from {info['format']} {info['version']}"
    elif "relight" in model.meta:
        info = model.meta["relight"]
        what = f"{info['type'].upper()} ({info['colorspace']}, {info['nplanes']} planes) from a relight folder"
    else:
        what = f"HSH of {model.hsh_terms} terms per colour from an .rti"
    viewer = "relight" if "relight" in model.meta else "RTIViewer"
    print(f"wrote {a.out} ({w}x{h} {what}, display space: renders as {viewer} shows it)")
    for name, value in model.meta.get("errors", {}).get("ptm", {}).items():
        print(f"  {name}: {value:.2f}")
    return 0


COMMANDS = (
    Command(
        "export",
        "write an RTI .ptm file and/or a normal map",
        "Write a model (or a capture, or a .ptm) as an HP PTM file for RTIViewer and other RTI tools.  A "
        ".ptm lives in display space: from a model, a display-space PTM is fitted per pixel to the model's "
        "own renders (sRGB 0-255) at 64 light directions over the hemisphere; from a capture (.lp, "
        "capture.json), straight to its photos.  Prints the refit and quantisation errors.  --format relight "
        "-o FOLDER writes a relight/OpenLIME web folder (info.json, plane_N.jpg) of a PTM (18 planes), HSH "
        "(27) or RBF (a display-space PCA, --rbf-planes) basis, chosen by --model (default: RBF if the model "
        "has one, else HSH, else PTM).  --normals writes a normal map (R = x right, G = y up, B = z toward "
        "the camera; PNG (n+1)/2 8-bit, EXR raw float).  --format web -o FOLDER writes a static web folder of "
        "every model the file holds (index.html, manifest.json, 8-bit Deep Zoom tiles), which any web server "
        "serves as it is (cbm serve FOLDER).",
        (
            "cbm export icon.exr -o icon.ptm",
            "cbm export icon.exr -o icon_rgb.ptm --format rgb --model cbm",
            "cbm export photos/dirs.lp -o icon.ptm",
            "cbm export icon.exr --format relight --model rbf -o icon_web/",
            "cbm export big.exr --format relight --layout deepzoom -o big_web/",
            "cbm export icon.exr --format web -o icon_site/",
            "cbm export icon.exr --normals icon_normals.png --normals-from cbm",
        ),
        (
            arg(
                "source", type=Path, help="model file (.exr), RTI file (.ptm), or a capture (.lp, capture.json, folder)"
            ),
            out(".ptm (PTM) or .rti (HSH) file, or the folder of --format relight, to write", required=False),
            arg(
                "--format",
                dest="ptm_format",
                default="lrgb",
                choices=[*FORMATS, "relight", "web"],
                help=".ptm: PTM_FORMAT_LRGB (6 coefficients + RGB, default) or PTM_FORMAT_RGB (6 per channel); "
                "relight: a relight/OpenLIME web folder (-o FOLDER); web: every model of the file, the CBM "
                "included, as a page with deep zoom (-o FOLDER; open it with cbm serve FOLDER)",
            ),
            arg(
                "--layout",
                default="image",
                choices=("image", "deepzoom"),
                help="--format relight: plane_N.jpg (image, default), or each plane a Deep Zoom tile pyramid of "
                "256-pixel tiles (deepzoom, plane_N.dzi + plane_N_files/), as OpenLIME opens big images",
            ),
            arg(
                "--model",
                default=None,
                choices=MODEL_CHOICES,
                help="which model's renders the file is fitted to (default: the file's own kind, PTM for "
                ".ptm and HSH for .rti, where the model has it; else the best model it holds); for --format "
                "relight the basis (ptm, hsh, rbf), fitted to that model's renders, or the CBM's where the model "
                "lacks it",
            ),
            arg(
                "--rbf-planes",
                type=int,
                default=None,
                help="--format relight --model rbf: principal components (a multiple of 3, default "
                f"{DEFAULT_RBF_PLANES})",
            ),
            arg(
                "--hsh-terms",
                type=int,
                default=DEFAULT_HSH_TERMS,
                choices=HSH_TERM_COUNTS,
                help=f".rti: HSH terms per colour (default {DEFAULT_HSH_TERMS}; RTIViewer reads 4 and 9)",
            ),
            arg("--normals", type=Path, default=None, metavar="OUT.png|OUT.exr", help="normal map to write"),
            arg(
                "--normals-from",
                default=None,
                choices=MODEL_CHOICES,
                help="the model the normals are taken from: PTM's maximum, the CBM's or HSH's and RBF's "
                "Lambertian fit to their renders (default: the file's own model, the best it holds)",
            ),
        ),
        run_export,
        keeps=("out", "normals"),
    ),
    Command(
        "import",
        "convert an RTI file (.ptm, .rti) to a model file",
        "Read an HP PTM file (PTM_FORMAT_LRGB or _RGB, raw or JPEG-compressed, version 1.1 or 1.2) or an HSH "
        ".rti (RTIBuilder's) and write a model file of its one model.  It stays in display space, so every "
        "renderer here shows it as RTIViewer does.  cbm relight, render, view, info and export also read these "
        "files directly (recognised by their content, not their name).",
        (
            "cbm import coin.ptm -o coin.exr",
            "cbm import vase.rti -o vase.exr",
            "cbm relight vase.rti --model hsh --light 0.5,0.3,0.8 -o lit.png",
        ),
        (arg("rti_file", type=Path, help=".ptm or .rti file to read"), out("model file to write (.exr)")),
        run_import,
        keeps=("out",),
    ),
)
