"""Commands on captures and fits: simulate, manifest, fit, eval, eval-separation, info, demo, bench.

Longer than 500 lines on purpose: each command's options (most of its lines) sit beside the
function that runs it, the way ``cbm COMMAND --help`` reads them."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cbm.cli.command import (
    CAPTURE,
    JSON,
    MODEL_FILE,
    SCALE,
    Command,
    UsageError,
    arg,
    frame_size,
    model_list,
    out,
    require_suffix,
)
from cbm.cli.lights import SPHERE_OPTIONS, find_capture_lights, report_lights, wants_spheres
from cbm.fitting.formats.exr.modelfile import PRECISIONS
from cbm.fitting.models.basis import LIGHT_BASES
from cbm.fitting.models.model import HSH_TERM_COUNTS
from cbm.fitting.models.settings import (
    CBM_VARIANTS,
    DEFAULT_HSH_TERMS,
    DEFAULT_RBF_PLANES,
    DIRECT_MODELS,
    FIT_SPACES,
    GLOBAL_MODELS,
    HSH_FORMS,
    SHADOW_RULES,
    CBMOptions,
)
from cbm.fitting.simulation.surfaces import SURFACES

#: the CBM's options as cbm fit offers them: their defaults are the dataclass's
CBM = CBMOptions()


def elevation_band(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give LOW,HIGH in degrees, e.g. 10,90") from None
    return lo, hi


def run_simulate(a: argparse.Namespace) -> int:
    from cbm.fitting.simulation.simulate import SimOptions, simulate

    opts = SimOptions(
        surface=a.surface,
        size=a.size,
        n_lights=a.lights,
        n_heldout=a.heldout,
        n_patterns=a.patterns,
        black_level=a.black_level,
        seed=a.seed,
        elevation=a.elevation,
        spheres=a.sphere,
    )
    t0 = time.perf_counter()
    manifest = simulate(a.out, opts)
    print(
        f"wrote {manifest} ({a.lights} lights, {a.heldout} held out, {a.patterns} patterns each) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    print(f"held-out photos: {manifest.parent / 'heldout' / 'heldout.lp'}")
    return 0


def fit_options(a: argparse.Namespace):
    """The :class:`~cbm.fitting.jobs.pipeline.FitOptions` that ``cbm fit``'s options ask for."""
    from cbm.fitting.models.settings import DEFAULT_MODELS, CBMOptions, FitOptions

    cbm_opts = CBMOptions(
        variant=a.cbm_variant,
        global_model=a.global_model,
        direct_model=a.direct_model,
        shadow_rule=a.shadow_rule,
        light_basis=a.light_basis,
        global_alternatives=a.global_alternatives,
    )
    return FitOptions(
        models=a.models or DEFAULT_MODELS,
        rows=a.tile_rows,
        hsh_terms=a.hsh_terms,
        hsh_form=a.hsh_form,
        rbf_planes=a.rbf_planes,
        space=a.space,
        cbm=cbm_opts,
    )


def fit_job(a: argparse.Namespace):
    """The :class:`~cbm.fitting.jobs.fit_job.FitJob` that ``cbm fit``'s options ask for."""
    from cbm.fitting.formats.exr.modelfile import DEFAULT_PRECISION
    from cbm.fitting.jobs import memory
    from cbm.fitting.jobs.fit_job import FitJob

    budget = memory.parse_size(a.memory, "--memory") if a.memory is not None else None
    return FitJob(fit_options(a), a.scale, a.precision or DEFAULT_PRECISION, budget, a.scratch, a.lights)


def fit_job_from_args(fit_args: tuple[str, ...] = ()):
    """The :class:`~cbm.fitting.jobs.fit_job.FitJob` of ``cbm fit CAPTURE ... fit_args`` for any capture
    (``cbm batch --fit-args``): a UsageError for an option that is not a fit's, or for spheres (a
    batch's captures bring their light files)."""
    parser = argparse.ArgumentParser(prog="cbm")
    next(c for c in COMMANDS if c.name == "fit").add_to(parser.add_subparsers(dest="command"))
    try:
        a = parser.parse_args(["fit", "CAPTURE", *fit_args])
    except SystemExit:  # argparse said what is wrong on stderr
        raise UsageError(f"--fit-args {' '.join(fit_args)}: not options of cbm fit (see cbm fit --help)") from None
    if wants_spheres(a):
        raise UsageError("--fit-args: a batch's captures bring their light files; find lights with cbm lights first")
    if a.out is not None:
        raise UsageError("--fit-args: -o is the batch's (each model goes to OUT/<its path>.exr)")
    return fit_job(a)


def default_model_file(a: argparse.Namespace) -> None:
    """``-o`` not given: the capture's own model file (:func:`~cbm.fitting.capture.files.capture_model_path`),
    the one the viewer opens and fits it to."""
    from cbm.fitting.capture.files import capture_model_path

    if a.out is None:
        a.out = capture_model_path(a.capture)


def run_fit(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.files import read_spec
    from cbm.fitting.jobs.fit_job import fit_to_file

    require_suffix(a.out, "-o", (".exr",), "the model file must end in .exr")
    job = fit_job(a)
    if wants_spheres(a):
        if a.lights is not None:
            raise UsageError("--lights gives the directions and --sphere finds them: give one of the two")
        found = find_capture_lights(a.capture, a)
        if found.flagged:
            report_lights(found)
        lights_lp = a.out.with_name(a.out.stem + ".lights.lp")
        found.write(lights_lp)
        spec = found.capture_spec(a.capture)
        lit = f" (lights from the spheres: {lights_lp})"
    else:
        spec = read_spec(a.capture, a.lights)
        lit = f" (lights from {a.lights}, photos in name order)" if a.lights is not None else ""
    done = fit_to_file(spec, a.out, job, say=lambda text: print(text, flush=True), lit=lit)
    print("\n".join(done.lines()))
    return 0


def run_eval(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.evaluation.heldout import evaluate_heldout, format_table
    from cbm.fitting.formats.exr.modelfile import read_model

    model = read_model(a.model_file)
    held = load_capture(a.heldout, scale=float(model.meta.get("scale", 1.0)))
    truth = a.truth if a.truth is not None else held.spec.source.parent / "truth"
    result = evaluate_heldout(model, held, keep_renders=a.images is not None, truth_dir=truth)
    if a.images is not None:
        write_comparisons(a.images, model, result)
    if a.json:
        print(
            json.dumps(
                {
                    "model_file": str(a.model_file),
                    "heldout": str(a.heldout),
                    "lights": held.n_lights,
                    "results": result.as_dict(),
                },
                indent=2,
            )
        )
    else:
        print(format_table(result, f"{a.model_file} vs {held.n_lights} held-out photos ({a.heldout}); 8-bit units"))
        if a.images is not None:
            print(f"side-by-side images in {a.images}")
    return 0


def write_comparisons(folder: Path, model, result) -> list[np.ndarray]:
    """Write photo | model renders for each held-out light into ``folder``; returns the pictures."""
    from cbm.fitting.core.images import write_png
    from cbm.fitting.evaluation.pictures import labelled_row
    from cbm.fitting.models.reference import exposure_to_uint8

    rows = []
    cs = model.color_space
    for i, photo in enumerate(result.photos):
        panels = [exposure_to_uint8(photo, 1.0, cs)]
        labels = ["held-out photo"]
        for m, imgs in result.renders.items():
            panels.append(exposure_to_uint8(imgs[i], 1.0, cs))
            labels.append(f"{m.upper()}  RMSE {result.per_light[m][i].rmse:.1f}")
        rows.append(labelled_row(panels, labels))
        write_png(folder / f"heldout_{i:02d}.png", rows[-1])
    return rows


def run_eval_separation(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.evaluation.heldout import format_separation, separation_report

    cap = load_capture(a.capture)
    truth = a.truth if a.truth is not None else cap.spec.source.parent / "truth"
    report = separation_report(cap, truth)
    print(
        json.dumps(report, indent=2)
        if a.json
        else format_separation(report, f"{a.capture}: direct/global separation over {cap.n_lights} lights")
    )
    return 0


def run_manifest(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.files import manifest_from_lp
    from cbm.fitting.core.atomic import write_text

    doc = manifest_from_lp(a.lp, a.out, "linear" if a.linear else "srgb")
    write_text(a.out, json.dumps(doc, indent=1) + "\n")
    print(
        f'wrote {a.out} ({len(doc["lights"])} lights); add "patterns": [...] to a light to give it projector patterns'
    )
    return 0


def run_info(a: argparse.Namespace) -> int:
    from collections import Counter

    from cbm.fitting.formats.exr.modelfile import PRECISIONS, Region
    from cbm.fitting.formats.exr.tiled import TiledReader
    from cbm.fitting.formats.loader import load_any_model, sniff

    storage = None
    if sniff(a.model_file) == "exr":  # its coarsest level: the metadata without reading the pixels
        with TiledReader(a.model_file) as r:
            kinds = ", ".join(f"{n} {k}" for k, n in sorted(Counter(r.formats).items()))
            layout = f"tiled {r.tile}x{r.tile}, {r.levels} MIP levels" if r.tile else "scanline, one level"
            storage = f"{a.model_file.stat().st_size / 1e6:.1f} MB, {layout}, channels {kinds}"
            model = load_any_model(a.model_file, Region(level=r.levels - 1))
            bits = PRECISIONS.get(model.meta.get("precision"), (None, None))[1]
            if bits is not None:
                storage += f" ({model.meta['precision']}: values rounded to {bits} significant bits)"
            w, h = r.width, r.height
        model.meta.pop("region", None)
    else:
        model = load_any_model(a.model_file)
        h, w = model.shape
    if a.json:
        print(json.dumps({"channels": sorted(model.channels), **model.meta}, indent=2))
        return 0
    m = model.meta
    print(
        f"{a.model_file}: {w}x{h}, models {', '.join(model.models)}, colour space {model.color_space}, "
        f"format {m.get('format')} v{m.get('version')}"
    )
    if storage:
        print(f"  file: {storage}")
    if "relight" in m:
        r = m["relight"]
        print(
            f"  imported from {m.get('source')} (relight {r.get('type')}/{r.get('colorspace')}, "
            f"{r.get('nplanes')} planes; display space, renders as relight shows it)"
        )
    elif "rti_file" in m:
        print(
            f"  imported from {m.get('source')} (HSH .rti, {model.hsh_terms} terms per colour; display space, "
            "renders as RTIViewer shows it)"
        )
    elif "ptm_file" in m:
        print(
            f"  imported from {m.get('source')} ({m['ptm_file']['format']} {m['ptm_file']['version']}; "
            "display space, renders as RTIViewer shows it)"
        )
    else:
        print(
            f"  fitted from {m.get('source')} ({len(m.get('lights', []))} lights, scale {m.get('scale')}, "
            f"separation {m.get('separation')})"
        )
    from cbm.fitting.models import registry

    for name in model.models:
        if registry.kind(name).describe(model):
            print(f"  {name} form: {registry.kind(name).describe(model)}")
    for name, err in m.get("errors", {}).items():
        if isinstance(err, dict):
            print(f"  {name}: " + ", ".join(f"{k} {v:.4f}" if v is not None else f"{k} -" for k, v in err.items()))
        else:
            print(f"  {name}: {err:.4f}" if err is not None else f"  {name}: -")
    print(f"  {len(model.channels)} channels: " + ", ".join(sorted(model.channels)))
    return 0


def run_bench(a: argparse.Namespace) -> int:
    if not (a.fit or a.render or a.process or a.export):
        raise UsageError("say what to benchmark: --fit, --process, --export, --render or more than one")
    if a.compare and not a.process:
        raise UsageError("--compare times another tool beside cbm fit: it goes with --process")
    if a.fit or a.process or a.export:
        from cbm.fitting.jobs import bench
    if a.fit:
        print(bench.fit_benchmark(a.size, a.lights, a.repeat))
    if a.process:
        from cbm.fitting.jobs.memory import parse_size

        limit = parse_size(a.memory_limit, "--memory-limit") if a.memory_limit else None
        models = a.models or ["ptm", "ptm,cbm"]
        compare = tuple(a.compare or ())
        print(bench.process_benchmark(a.size, a.lights, models, a.repeat, a.keep, a.fit_args, limit, compare))
    if a.export:
        width, height = a.export_size
        print(bench.export_benchmark(width, height, a.repeat))
    if a.render:
        from cbm.viewer.bench_render import render_benchmark

        print(render_benchmark())
    return 0


def icon_capture() -> Path:
    """The bundled real capture (72 photos of a painted icon)."""
    from cbm.assets import asset

    return Path(str(asset("samples/icon/dirs.lp")))


def spheres_demo(out_dir: Path) -> str:
    """Simulate a highlight-RTI capture (a chrome and a black sphere beside granite, 40 lights from
    10 to 90 degrees, 8-bit sRGB photos), find its spheres and lights, and say how far they
    are from the truth; writes the contact sheet.  Returns the summary."""
    from cbm.fitting.capture.files import photo_files
    from cbm.fitting.capture.spheres.geometry import angle_deg
    from cbm.fitting.capture.spheres.lights import find_lights
    from cbm.fitting.capture.spheres.preview import write_preview
    from cbm.fitting.simulation.simulate import SimOptions, simulate

    print("== spheres: simulating 512x512 photos with a chrome and a black sphere, 40 lights at 10-90 degrees")
    opts = SimOptions(
        surface="granite", size=512, n_lights=40, n_heldout=0, n_patterns=0, elevation=(10.0, 90.0), spheres=True
    )
    manifest = simulate(out_dir / "captures" / "spheres", opts)
    found = find_lights(photo_files(manifest.parent / "full"))
    write_preview(out_dir / "spheres_sheet.png", found)
    truth = np.array(json.loads((manifest.parent / "sim.json").read_text())["lights"])
    has = [p.direction is not None for p in found.photos]
    err = angle_deg(np.array([p.direction for p in found.usable]), truth[has])
    text = (
        f"spheres (cbm lights on simulated photos): {len(found.spheres)} spheres found, {len(found.usable)} of "
        f"{len(truth)} lights; angle to the true light: mean {err.mean():.2f}, max {err.max():.2f} degrees"
    )
    print(text + f"\ncontact sheet: {out_dir / 'spheres_sheet.png'}")
    return text


def run_demo(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.core.atomic import write_text
    from cbm.fitting.core.images import write_png
    from cbm.fitting.evaluation.heldout import evaluate_heldout, format_table, heldout_split
    from cbm.fitting.evaluation.pictures import stack_rows
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
    from cbm.fitting.models.settings import CBMOptions
    from cbm.fitting.simulation.simulate import SimOptions, simulate

    surfaces = [s.strip() for s in a.surfaces.split(",") if s.strip()]
    tables = []
    for surface in surfaces:
        print(f"== {surface}: simulating {a.size}x{a.size}, 30 lights + 6 held out")
        manifest = simulate(a.out / "captures" / surface, SimOptions(surface=surface, size=a.size))
        cap = load_capture(manifest)
        held = load_capture(manifest.parent / "heldout" / "heldout.lp")
        truth = manifest.parent / "heldout" / "truth"
        model, _ = fit_capture(cap)
        write_model(a.out / f"{surface}.exr", model)
        result = evaluate_heldout(model, held, keep_renders=True, truth_dir=truth)
        rows = write_comparisons(a.out / surface, model, result)
        write_png(a.out / f"{surface}_heldout.png", stack_rows(rows[:3]))
        tables.append(format_table(result, f"{surface}: held-out error, 8-bit units"))
        print(tables[-1])
        # the thesis's CBM (chapter 3), with its shadow mask and its three global models against the truth
        thesis, _ = fit_capture(
            cap, FitOptions(models=("cbm",), cbm=CBMOptions(variant="thesis", global_alternatives=True))
        )
        write_model(a.out / f"{surface}_thesis.exr", thesis)
        result = evaluate_heldout(thesis, held, truth_dir=truth)
        tables.append(format_table(result, f"{surface}, the thesis's CBM (--cbm-variant thesis): held-out error"))
        print(tables[-1])
    tables.append(spheres_demo(a.out))
    if not a.no_icon:
        print(f"== icon: the real capture {icon_capture()}, 8 of its 72 lights held out")
        train_lp, held_lp = heldout_split(icon_capture(), a.out / "icon")
        model, _ = fit_capture(load_capture(train_lp))
        write_model(a.out / "icon.exr", model)
        result = evaluate_heldout(model, load_capture(held_lp), keep_renders=True)
        rows = write_comparisons(a.out / "icon", model, result)
        write_png(a.out / "icon_heldout.png", stack_rows(rows[:3]))
        tables.append(format_table(result, "icon (real capture): held-out error, 8-bit units"))
        print(tables[-1])
        thesis, _ = fit_capture(load_capture(train_lp), FitOptions(models=("cbm",), cbm=CBMOptions(variant="thesis")))
        result = evaluate_heldout(thesis, load_capture(held_lp))
        tables.append(format_table(result, "icon, the thesis's CBM (--cbm-variant thesis): held-out error"))
        print(tables[-1])
    write_text(a.out / "errors.txt", "\n\n".join(tables) + "\n")
    print(
        f"\nimages: {a.out}/<name>_heldout.png (photo | models), per light in {a.out}/<name>/; "
        f"table: {a.out}/errors.txt; models: {a.out}/<name>.exr (the thesis's CBM: <surface>_thesis.exr)"
    )
    return 0


COMMANDS = (
    Command(
        "simulate",
        "write a simulated capture with known truth",
        "Simulate a multi-light capture of a procedural surface (with projector patterns, held-out photos "
        "and the true direct/global components).",
        (
            "cbm simulate sponge -o caps/sponge --size 256 --lights 30 --patterns 16",
            "cbm simulate granite -o caps/spheres --size 512 --lights 40 --patterns 0 --elevation 10,90 --sphere",
        ),
        (
            arg("surface", choices=SURFACES),
            out("output folder (new, or a previous simulation)"),
            arg("--size", type=int, default=256, help="width and height in pixels (default 256)"),
            arg("--lights", type=int, default=30, help="training lights (default 30)"),
            arg("--heldout", type=int, default=6, help="held-out lights (default 6)"),
            arg(
                "--patterns",
                type=int,
                default=16,
                help="shifted checkerboards per light, 0 for a plain capture (default 16)",
            ),
            arg("--black-level", type=float, default=0.0, help="projector black level b (default 0)"),
            arg(
                "--elevation",
                type=elevation_band,
                default=(15.0, 80.0),
                metavar="LOW,HIGH",
                help="elevation band of the training lights, degrees (default 15,80)",
            ),
            arg(
                "--sphere",
                action="store_true",
                help="draw a chrome and a black glossy sphere in every photo (their outlines go in sim.json), "
                "for cbm lights",
            ),
            arg("--seed", type=int, default=0),
        ),
        run_simulate,
    ),
    Command(
        "fit",
        "fit models to a capture and write a model file",
        "Fit PTM and CBM (or the --models asked) to a capture.json or RTI .lp capture; write one OpenEXR "
        "model file.  An .lp's "
        "photos are found beside it, or by file name in its folder, its parent and their subfolders (an "
        "RTIBuilder project folder, whose .lp names Windows paths, works as it is).  A dome's light-only .lp "
        "(a count, then 'x y z' lines) goes with --lights, the capture then being the folder of photos.",
        (
            "cbm fit caps/sponge/capture.json -o sponge.exr",
            "cbm fit photos/dirs.lp  (writes photos/dirs.exr)",
            "cbm fit photos/dirs.lp -o icon.exr --scale 0.5",
            "cbm fit rtibuilder_project/ -o project.exr",
            "cbm fit photos/ --lights dome.lp -o m.exr",
            "cbm fit caps/sponge/capture.json -o sponge_thesis.exr --cbm-variant thesis",
        ),
        (
            CAPTURE,
            out(
                "model file to write (.exr; default: the capture's own, beside its .lp and named after it, "
                "or named after the folder of its capture.json or photos)",
                required=False,
            ),
            arg(
                "--lights",
                type=Path,
                default=None,
                metavar="LIGHTS.lp",
                help="a light-only .lp (a count, then one 'x y z' line per light, as domes ship it); CAPTURE is "
                "then the folder of photos, taken in name order (img2 before img10), one per light",
            ),
            arg(
                "--models",
                type=model_list,
                default=None,
                help="comma-separated models to fit, of ptm, hsh, rbf, cbm (default ptm,cbm)",
            ),
            arg(
                "--hsh-terms",
                type=int,
                default=DEFAULT_HSH_TERMS,
                choices=HSH_TERM_COUNTS,
                help=f"HSH terms per colour: {', '.join(map(str, HSH_TERM_COUNTS))} (default {DEFAULT_HSH_TERMS})",
            ),
            arg(
                "--space",
                default=None,
                choices=FIT_SPACES,
                help="fit PTM, HSH and RBF to linear radiance or to the stored (display, e.g. sRGB) values as RTI "
                "tools do (default: for each basis the one that renders the capture's own lights better when they "
                "are left out, recorded in the file: cbm info shows it); the CBM's variant sets its space "
                "(hsh-lobe: display, thesis: linear)",
            ),
            arg(
                "--hsh-form",
                default=HSH_FORMS[0],
                choices=HSH_FORMS,
                help="HSH: terms per colour (rgb, default, as RTIBuilder and relight) or luminance terms times "
                "a per-pixel chroma (lrgb, a third of the coefficients)",
            ),
            arg(
                "--rbf-planes",
                type=int,
                default=DEFAULT_RBF_PLANES,
                help=f"RBF: principal components kept per pixel (default {DEFAULT_RBF_PLANES}; a multiple of 3 for "
                "relight's format)",
            ),
            SCALE,
            arg(
                "--precision",
                default=None,
                choices=list(PRECISIONS),
                help="how the model file stores its channels: compact (default: half floats rounded to 9 significant "
                "bits; held-out error as float32's, files ~3x smaller), half (11 bits) or float32",
            ),
            arg("--tile-rows", type=int, default=None, help="rows per fitting tile (default: ~4 MB per tile)"),
            arg(
                "--memory",
                default=None,
                metavar="SIZE",
                help="memory the fit may use, e.g. 4G (default: what the system has available); a stack that "
                "does not fit beside the fit's work is kept in a scratch file",
            ),
            arg(
                "--scratch",
                type=Path,
                default=None,
                metavar="DIR",
                help="folder for the scratch files of a big fit (default: the system's temporary folder)",
            ),
            arg(
                "--cbm-variant",
                dest="cbm_variant",
                default=CBM.variant,
                choices=CBM_VARIANTS,
                help="CBM terms: hsh-lobe (default: an HSH direct term, order 3 from 40 lights, a specular lobe "
                "and a coloured constant, fitted to display values; measured best on held-out lights) or thesis "
                "(chapter 3: "
                "shadow classifier, direct term, lobe and global term on the separated light; --global, "
                "--direct, --shadows, --light-basis and --global-alternatives choose its forms)",
            ),
            arg(
                "--global",
                dest="global_model",
                default=CBM.global_model,
                choices=GLOBAL_MODELS,
                help=f"CBM global-light model (thesis eq. 3.8-3.11; default {CBM.global_model})",
            ),
            arg(
                "--global-alternatives",
                action="store_true",
                help="also store the other two global models (for cbm eval's Table 3.1)",
            ),
            arg(
                "--direct",
                dest="direct_model",
                default=CBM.direct_model,
                choices=DIRECT_MODELS,
                help="CBM direct term: alpha lu + beta lv + gamma lz (lambert, default: measured better) "
                "or alpha lu + beta lv + gamma (bilinear, eq. 3.6)",
            ),
            arg(
                "--shadows",
                dest="shadow_rule",
                default=CBM.shadow_rule,
                choices=SHADOW_RULES,
                help="shadow binarization: Otsu on each pixel's ratio to its own level (relative) or on the "
                "direct image (otsu)",
            ),
            arg(
                "--light-basis",
                dest="light_basis",
                default=CBM.light_basis,
                choices=LIGHT_BASES,
                help="light coordinates of the shadow classifier, specular lobe and global term: the light's "
                "stereographic projection (default: measured better) or (lu, lv) as in the thesis",
            ),
            SPHERE_OPTIONS,
        ),
        run_fit,
        keeps=("out",),
        defaults=default_model_file,
    ),
    Command(
        "eval",
        "error table against held-out photos",
        "Render each model at the lights of a held-out capture and compare with its photos (8-bit units: "
        "RMSE, PSNR, and the distribution of absolute differences).",
        ("cbm eval sponge.exr caps/sponge/heldout/heldout.lp --images out/eval",),
        (
            arg("model_file", type=Path, help="model file (.exr)"),
            arg("heldout", type=Path, help=".lp or capture.json of photos NOT used in the fit"),
            JSON,
            arg("--images", type=Path, default=None, help="folder for side-by-side photo | model images"),
            arg(
                "--truth",
                type=Path,
                default=None,
                help="folder of true components (NNN_global.exr, NNN_shadow.png); default: truth/ beside HELDOUT",
            ),
        ),
        run_eval,
    ),
    Command(
        "eval-separation",
        "measure the approximate separation on a simulated capture",
        "On a simulated capture with patterns and true components, compare the approximate direct/global "
        "separation (from the full photos only) and Nayar's (from the patterns) with the truth and with "
        "each other.",
        ("cbm simulate sponge -o caps/sponge", "cbm eval-separation caps/sponge/capture.json"),
        (
            arg("capture", type=Path, help="capture.json of a simulated capture (with patterns)"),
            arg(
                "--truth",
                type=Path,
                default=None,
                help="folder of true components (default: truth/ beside the capture)",
            ),
            JSON,
        ),
        run_eval_separation,
    ),
    Command(
        "manifest",
        "write a capture.json for the photos of an .lp file",
        "Write a capture.json manifest listing the photos and light directions of an RTI .lp file (paths "
        "relative to the manifest), so projector patterns can be added to an existing capture: give each "
        'light a "patterns" list of K >= 2 photos.',
        ("cbm manifest photos/dirs.lp -o photos/capture.json",),
        (
            arg("lp", type=Path, help="the RTI light-position file"),
            out("capture.json to write"),
            arg("--linear", action="store_true", help="the photos are linear (default: sRGB)"),
        ),
        run_manifest,
    ),
    Command(
        "info",
        "describe a model file",
        "Print a model file's size, models, channels and fit metadata.",
        ("cbm info sponge.exr",),
        (MODEL_FILE, JSON),
        run_info,
    ),
    Command(
        "bench",
        "benchmarks (fit time and memory, GPU render time)",
        "Time the fits on a synthetic capture and report peak memory and the CBM's cost after separation "
        "against PTM's (--fit); time whole cbm fit processes on synthetic JPEG photos, with their peak memory, "
        "CPU use and model file size (--process); time whole cbm export processes from an HSH web folder to "
        ".rti and .ptm (--export); time GPU frames of PTM and CBM against the numpy renderer (--render).",
        (
            "cbm bench --fit --size 1024 --lights 30",
            "cbm bench --process --size 320 --lights 49 --models ptm --models ptm,cbm",
            "cbm bench --process --size 1024 --lights 40 --models ptm --compare 'relight-cli -b lptm -p 9 {dir} {out}'",
            "cbm bench --export --export-size 1733x2158",
            "cbm bench --render",
        ),
        (
            arg("--fit", action="store_true", help="benchmark fitting"),
            arg("--process", action="store_true", help="benchmark whole cbm fit processes on JPEG photos"),
            arg(
                "--models",
                action="append",
                default=None,
                help="--process: models of one cbm fit run, e.g. ptm or ptm,cbm; repeat for more runs (default both)",
            ),
            arg("--keep", type=Path, default=None, help="--process: keep the generated photos here, reused next time"),
            arg(
                "--compare",
                action="append",
                default=None,
                metavar="COMMAND",
                help="--process: another tool's command, run interleaved with cbm's on the same photos and measured "
                "alike; {dir} is the photos' folder, {lp} their dirs.lp, {out} where it writes (repeat for more)",
            ),
            arg(
                "--memory-limit",
                default=None,
                metavar="SIZE",
                help="--process: run each fit in a memory cgroup of this size, e.g. 4G (Linux, root), and say so "
                "to the fit (--memory)",
            ),
            arg(
                "--fit-args",
                nargs="+",
                default=(),
                metavar="ARG",
                help="--process: options for every cbm fit run, e.g. --fit-args=--precision=half (last option)",
            ),
            arg(
                "--export",
                action="store_true",
                help="benchmark whole cbm export processes: an HSH web folder to .rti (a copy) and to .ptm (a refit)",
            ),
            arg(
                "--export-size",
                type=frame_size,
                default=(1733, 2158),
                metavar="WxH",
                help="--export: width and height of the HSH folder (default 1733x2158)",
            ),
            arg("--render", action="store_true", help="benchmark GPU rendering (512-2048 px, 1-16 lights)"),
            arg("--size", type=int, default=1024, help="--fit, --process: width and height of the synthetic capture"),
            arg("--lights", type=int, default=30, help="--fit, --process: number of lights of the synthetic capture"),
            arg(
                "--repeat",
                type=int,
                default=3,
                help="--fit, --process, --export: repeats, each running every step once; each step reports its best "
                "(--export: its median)",
            ),
        ),
        run_bench,
    ),
    Command(
        "demo",
        "simulate, fit and evaluate the bundled default",
        "The main job on the bundled data: simulate captures of four surfaces and take the real icon capture "
        "(assets/samples/icon, 8 of its 72 lights held out), fit them, relight at the held-out lights, write "
        "side-by-side images and the error tables.",
        ("cbm demo --out out",),
        (
            arg("--out", type=Path, default=Path("out")),
            arg(
                "--surfaces", default=",".join(SURFACES), help="comma-separated simulated surfaces (default: all four)"
            ),
            arg("--size", type=int, default=256, help="simulated width and height (default 256)"),
            arg("--no-icon", action="store_true", help="leave out the real icon capture"),
        ),
        run_demo,
    ),
)
