"""The ``cbm`` command line: the only module that knows every subcommand.

Every command exits 0 on success, 2 with a one-line ``cbm: ...`` message on bad input, and never
leaves a partial output file (all writers are atomic).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _positive_scale(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not (0.0 < v <= 1.0):
        raise argparse.ArgumentTypeError("must be in (0, 1]; 0.5 halves width and height")
    return v


def _models(text: str) -> tuple[str, ...]:
    return tuple(m.strip().lower() for m in text.split(",") if m.strip())


def _parser() -> argparse.ArgumentParser:
    ex = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(
        prog="cbm", formatter_class=ex,
        description="Relightable textures: fit PTM and the component-based model (CBM) from multi-light "
                    "photographs, relight them, evaluate them on held-out lights.",
        epilog="example:\n  cbm simulate sponge -o caps/sponge\n  cbm fit caps/sponge/capture.json -o sponge.exr\n"
               "  cbm eval sponge.exr caps/sponge/heldout/heldout.lp")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    s = sub.add_parser("simulate", formatter_class=ex, help="write a simulated capture with known truth",
                       description="Simulate a multi-light capture of a procedural surface (with projector "
                                   "patterns, held-out photos and the true direct/global components).",
                       epilog="example:\n  cbm simulate sponge -o caps/sponge --size 256 --lights 30 --patterns 16")
    s.add_argument("surface", choices=["sponge", "cloth", "granite", "sand"])
    s.add_argument("-o", "--out", required=True, type=Path, help="output folder (new, or a previous simulation)")
    s.add_argument("--size", type=int, default=256, help="width and height in pixels (default 256)")
    s.add_argument("--lights", type=int, default=30, help="training lights (default 30)")
    s.add_argument("--heldout", type=int, default=6, help="held-out lights (default 6)")
    s.add_argument("--patterns", type=int, default=16, help="shifted checkerboards per light, 0 for a plain capture (default 16)")
    s.add_argument("--black-level", type=float, default=0.0, help="projector black level b (default 0)")
    s.add_argument("--seed", type=int, default=0)

    f = sub.add_parser("fit", formatter_class=ex, help="fit models to a capture and write a model file",
                       description="Fit PTM (and CBM) to a capture.json or RTI .lp capture; write one OpenEXR model file.",
                       epilog="example:\n  cbm fit caps/sponge/capture.json -o sponge.exr\n"
                              "  cbm fit photos/dirs.lp -o icon.exr --scale 0.5")
    f.add_argument("capture", type=Path, help="capture.json, an .lp file, or a folder holding one")
    f.add_argument("-o", "--out", required=True, type=Path, help="model file to write (.exr)")
    f.add_argument("--models", type=_models, default=None, help="comma-separated models to fit (default: all)")
    f.add_argument("--scale", type=_positive_scale, default=1.0, help="downsample photos on load, e.g. 0.25 for a quick look")
    f.add_argument("--tile-rows", type=int, default=None, help="rows per fitting tile (default: ~4 MB per tile)")
    f.add_argument("--global", dest="global_model", default="gaussian", choices=["gaussian", "biquadratic", "paraboloid"],
                   help="CBM global-light model (thesis eq. 3.8-3.11; default gaussian)")
    f.add_argument("--global-alternatives", action="store_true",
                   help="also store the other two global models (for cbm eval's Table 3.1)")
    f.add_argument("--direct", dest="direct_model", default="lambert", choices=["lambert", "bilinear"],
                   help="CBM direct term: alpha lu + beta lv + gamma lz (lambert, default: measured better) "
                        "or alpha lu + beta lv + gamma (bilinear, eq. 3.6)")
    f.add_argument("--shadows", dest="shadow_rule", default="relative", choices=["relative", "otsu"],
                   help="shadow binarization: Otsu on each pixel's ratio to its own level (relative) or on the direct image (otsu)")
    f.add_argument("--light-basis", dest="light_basis", default="stereographic", choices=["stereographic", "lu_lv"],
                   help="light coordinates of the shadow classifier, specular lobe and global term: the light's "
                        "stereographic projection (default: measured better) or (lu, lv) as in the thesis")

    r = sub.add_parser("relight", formatter_class=ex, help="render a model under new lights (numpy reference)",
                       description="Render a model file under one or more lights with the numpy reference renderer.",
                       epilog="example:\n  cbm relight sponge.exr --model ptm --light 0.5,0.2,0.84 --light -0.3,0,0.95,0.5 -o relit.png")
    r.add_argument("model_file", type=Path)
    r.add_argument("--model", default="ptm", help="which model to render (ptm or cbm)")
    r.add_argument("--light", action="append", required=True, metavar="X,Y,Z[,I[,R,G,B]]",
                   help="light toward direction x,y,z with intensity I and colour; repeat to add lights")
    r.add_argument("--component", default=None, choices=["direct", "global", "shadow", "specular", "normals"],
                   help="render one CBM term (normals also for PTM) instead of the whole model")
    r.add_argument("--exposure", type=float, default=1.0)
    r.add_argument("-o", "--out", required=True, type=Path, help="PNG to write")

    e = sub.add_parser("eval", formatter_class=ex, help="error table against held-out photos",
                       description="Render each model at the lights of a held-out capture and compare with its photos "
                                   "(8-bit units: RMSE, PSNR, and the distribution of absolute differences).",
                       epilog="example:\n  cbm eval sponge.exr caps/sponge/heldout/heldout.lp --images out/eval")
    e.add_argument("model_file", type=Path)
    e.add_argument("heldout", type=Path, help=".lp or capture.json of photos NOT used in the fit")
    e.add_argument("--json", action="store_true", help="print machine-readable JSON instead of a table")
    e.add_argument("--images", type=Path, default=None, help="folder for side-by-side photo | model images")
    e.add_argument("--truth", type=Path, default=None,
                   help="folder of true components (NNN_global.exr, NNN_shadow.png); default: truth/ beside HELDOUT")

    es = sub.add_parser("eval-separation", formatter_class=ex, help="measure the approximate separation on a simulated capture",
                        description="On a simulated capture with patterns and true components, compare the approximate "
                                    "direct/global separation (from the full photos only) and Nayar's (from the patterns) "
                                    "with the truth and with each other.",
                        epilog="example:\n  cbm simulate sponge -o caps/sponge\n  cbm eval-separation caps/sponge/capture.json")
    es.add_argument("capture", type=Path, help="capture.json of a simulated capture (with patterns)")
    es.add_argument("--truth", type=Path, default=None, help="folder of true components (default: truth/ beside the capture)")
    es.add_argument("--json", action="store_true")

    mf = sub.add_parser("manifest", formatter_class=ex, help="write a capture.json for the photos of an .lp file",
                        description="Write a capture.json manifest listing the photos and light directions of an RTI "
                                    ".lp file (paths relative to the manifest), so projector patterns can be added "
                                    "to an existing capture: give each light a \"patterns\" list of K >= 2 photos.",
                        epilog="example:\n  cbm manifest photos/dirs.lp -o photos/capture.json")
    mf.add_argument("lp", type=Path, help="the RTI light-position file")
    mf.add_argument("-o", "--out", required=True, type=Path, help="capture.json to write")
    mf.add_argument("--linear", action="store_true", help="the photos are linear (default: sRGB)")

    i = sub.add_parser("info", formatter_class=ex, help="describe a model file",
                       description="Print a model file's size, models, channels and fit metadata.",
                       epilog="example:\n  cbm info sponge.exr")
    i.add_argument("model_file", type=Path)
    i.add_argument("--json", action="store_true")

    _add_render_parser(sub, ex)
    _add_view_parser(sub, ex)
    _add_rti_parsers(sub, ex)
    _add_text_parsers(sub, ex)

    b = sub.add_parser("bench", formatter_class=ex, help="benchmarks (fit time and memory, GPU render time)",
                       description="Time the fits on a synthetic capture and report peak memory and the CBM's "
                                   "cost after separation against PTM's (--fit); time GPU frames of PTM and CBM "
                                   "against the numpy renderer (--render).",
                       epilog="example:\n  cbm bench --fit --size 1024 --lights 30\n  cbm bench --render")
    b.add_argument("--fit", action="store_true", help="benchmark fitting")
    b.add_argument("--render", action="store_true", help="benchmark GPU rendering (512-2048 px, 1-16 lights)")
    b.add_argument("--size", type=int, default=1024, help="--fit: width and height of the synthetic capture")
    b.add_argument("--lights", type=int, default=30, help="--fit: number of lights of the synthetic capture")
    b.add_argument("--repeat", type=int, default=3,
                   help="--fit: repeats, each running every step once; each step reports its best")

    d = sub.add_parser("demo", formatter_class=ex, help="simulate, fit and evaluate the bundled default",
                       description="The main job on the bundled default: simulate captures, fit them, relight at "
                                   "held-out lights, write side-by-side images and the error table.",
                       epilog="example:\n  cbm demo --out out")
    d.add_argument("--out", type=Path, default=Path("out"))
    d.add_argument("--surfaces", default="sponge,cloth,granite,sand", help="comma-separated simulated surfaces (default: all four)")
    d.add_argument("--size", type=int, default=256)
    return p


# --------------------------------------------------------------------------------------------------


def cmd_simulate(a) -> int:
    from fitting.simulate import SimOptions, simulate

    opts = SimOptions(surface=a.surface, size=a.size, n_lights=a.lights, n_heldout=a.heldout,
                      n_patterns=a.patterns, black_level=a.black_level, seed=a.seed)
    t0 = time.perf_counter()
    manifest = simulate(a.out, opts)
    print(f"wrote {manifest} ({a.lights} lights, {a.heldout} held out, {a.patterns} patterns each) in {time.perf_counter() - t0:.1f} s")
    print(f"held-out photos: {manifest.parent / 'heldout' / 'heldout.lp'}")
    return 0


def cmd_fit(a) -> int:
    from fitting.capture import load_capture
    from fitting.modelfile import write_model
    from fitting.pipeline import FitOptions, fit_capture, AVAILABLE_MODELS

    if a.out.suffix.lower() != ".exr":
        raise _UsageError(f"-o {a.out}: the model file must end in .exr")
    t0 = time.perf_counter()
    cap = load_capture(a.capture, scale=a.scale)
    h, w = cap.shape
    print(f"{cap.spec.source}: {cap.n_lights} lights, {w}x{h}, {cap.stack.dtype}, "
          f"{'patterns (Nayar separation)' if cap.has_patterns else 'no patterns (approximate separation)'}; "
          f"stack {cap.nbytes / 1e6:.0f} MB in {time.perf_counter() - t0:.1f} s")
    from fitting.cbm import CBMOptions

    cbm_opts = CBMOptions(global_model=a.global_model, direct_model=a.direct_model, shadow_rule=a.shadow_rule,
                          light_basis=a.light_basis,
                          global_alternatives=a.global_alternatives)
    model, report = fit_capture(cap, FitOptions(models=a.models or AVAILABLE_MODELS, rows=a.tile_rows, cbm=cbm_opts))
    model.meta["fit"]["scale"] = a.scale
    write_model(a.out, model)
    for m, sec in report.seconds.items():
        print(f"  {m}: {sec:.2f} s, training RMSE {report.rmse[m]:.4f} (linear)")
    print(f"wrote {a.out} (peak memory {report.peak_mb:.0f} MB)")
    return 0


def cmd_relight(a) -> int:
    from fitting.evaluate import exposure_to_uint8, render
    from fitting.fileio import write_png
    from fitting.lights import MAX_LIGHTS, parse_light
    from fitting.ptmfile import load_any_model

    if a.out.suffix.lower() != ".png":
        raise _UsageError(f"-o {a.out}: write a .png")
    lights = [parse_light(t) for t in a.light]
    if len(lights) > MAX_LIGHTS:
        raise _UsageError(f"{len(lights)} lights given; at most {MAX_LIGHTS}")
    model = load_any_model(a.model_file)
    model.require(a.model)
    img = render(model, a.model, lights, component=a.component)
    # a normal map stores (n + 1) / 2 as is; everything else is radiance in the model's colour space
    space = "linear" if a.component == "normals" else model.color_space
    write_png(a.out, exposure_to_uint8(img, a.exposure if a.component != "normals" else 1.0, space))
    print(f"wrote {a.out}")
    return 0


def cmd_eval(a) -> int:
    from fitting.capture import load_capture
    from fitting.modelfile import read_model
    from fitting.pipeline import evaluate_heldout, format_table

    model = read_model(a.model_file)
    held = load_capture(a.heldout, scale=float(model.meta.get("scale", 1.0)))
    truth = a.truth if a.truth is not None else held.spec.source.parent / "truth"
    result = evaluate_heldout(model, held, keep_renders=a.images is not None, truth_dir=truth)
    if a.images is not None:
        _write_comparisons(a.images, model, result)
    if a.json:
        print(json.dumps({"model_file": str(a.model_file), "heldout": str(a.heldout), "lights": held.n_lights,
                          "results": result.as_dict()}, indent=2))
    else:
        print(format_table(result, f"{a.model_file} vs {held.n_lights} held-out photos ({a.heldout}); 8-bit units"))
        if a.images is not None:
            print(f"side-by-side images in {a.images}")
    return 0


def _write_comparisons(folder: Path, model, result) -> list[np.ndarray]:
    """Write photo | model renders for each held-out light into ``folder``; returns the pictures."""
    from fitting.evaluate import exposure_to_uint8
    from fitting.fileio import write_png
    from fitting.pictures import labelled_row

    rows = []
    cs = model.color_space
    for i, photo in enumerate(result.photos):
        panels = [exposure_to_uint8(photo, 1.0, cs)]
        labels = ["held-out photo"]
        for m, imgs in result.renders.items():
            panels.append(exposure_to_uint8(imgs[i], 1.0, cs))
            labels.append(f"{m.upper()}  RMSE {result.per_light[m][i].rmse:.1f}")
        path = folder / f"heldout_{i:02d}.png"
        rows.append(labelled_row(panels, labels))
        write_png(path, rows[-1])
    return rows


def cmd_eval_separation(a) -> int:
    from fitting.capture import load_capture
    from fitting.pipeline import format_separation, separation_report

    cap = load_capture(a.capture)
    truth = a.truth if a.truth is not None else cap.spec.source.parent / "truth"
    report = separation_report(cap, truth)
    print(json.dumps(report, indent=2) if a.json else
          format_separation(report, f"{a.capture}: direct/global separation over {cap.n_lights} lights"))
    return 0


def cmd_manifest(a) -> int:
    from fitting.capture import manifest_from_lp
    from fitting.fileio import atomic_output

    doc = manifest_from_lp(a.lp, a.out, "linear" if a.linear else "srgb")
    with atomic_output(a.out) as tmp:
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {a.out} ({len(doc['lights'])} lights); add \"patterns\": [...] to a light to give it projector patterns")
    return 0


def cmd_info(a) -> int:
    from fitting.ptmfile import load_any_model

    model = load_any_model(a.model_file)
    if a.json:
        print(json.dumps({"channels": sorted(model.channels), **model.meta}, indent=2))
        return 0
    h, w = model.shape
    m = model.meta
    print(f"{a.model_file}: {w}x{h}, models {', '.join(model.models)}, colour space {model.color_space}, "
          f"format {m.get('format')} v{m.get('version')}")
    if "ptm_file" in m:
        print(f"  imported from {m.get('source')} ({m['ptm_file']['format']} {m['ptm_file']['version']}; display space, "
              f"renders as RTIViewer shows it)")
    else:
        print(f"  fitted from {m.get('source')} ({len(m.get('lights', []))} lights, scale {m.get('scale')}, separation {m.get('separation')})")
    if "cbm" in model.models:
        from fitting.evaluate import CBMSettings

        print(f"  cbm form: {CBMSettings.from_meta(m).describe()}")
    for name, err in m.get("errors", {}).items():
        print(f"  {name}: " + ", ".join(f"{k} {v:.4f}" for k, v in err.items()))
    print(f"  {len(model.channels)} channels: " + ", ".join(sorted(model.channels)))
    return 0


def cmd_bench(a) -> int:
    from fitting import bench

    if not (a.fit or a.render):
        raise _UsageError("say what to benchmark: --fit, --render or both")
    if a.fit:
        print(bench.fit_benchmark(a.size, a.lights, a.repeat))
    if a.render:
        from viewer.bench_render import render_benchmark

        print(render_benchmark())
    return 0


def cmd_demo(a) -> int:
    from fitting.capture import load_capture
    from fitting.modelfile import write_model
    from fitting.pictures import stack_rows
    from fitting.fileio import write_png
    from fitting.pipeline import FitOptions, evaluate_heldout, fit_capture, format_table
    from fitting.simulate import SimOptions, simulate
    from fitting.cbm import CBMOptions

    surfaces = [s.strip() for s in a.surfaces.split(",") if s.strip()]
    tables = []
    for surface in surfaces:
        print(f"== {surface}: simulating {a.size}x{a.size}, 30 lights + 6 held out")
        manifest = simulate(a.out / "captures" / surface, SimOptions(surface=surface, size=a.size))
        cap = load_capture(manifest)
        model, _ = fit_capture(cap, FitOptions(cbm=CBMOptions(global_alternatives=True)))
        model_path = a.out / f"{surface}.exr"
        write_model(model_path, model)
        held = load_capture(manifest.parent / "heldout" / "heldout.lp")
        result = evaluate_heldout(model, held, keep_renders=True, truth_dir=manifest.parent / "heldout" / "truth")
        rows = _write_comparisons(a.out / surface, model, result)
        sheet = a.out / f"{surface}_heldout.png"
        write_png(sheet, stack_rows(rows[:3]))
        table = format_table(result, f"{surface}: held-out error, 8-bit units")
        print(table)
        tables.append(table)
    (a.out / "errors.txt").write_text("\n\n".join(tables) + "\n")
    print(f"\nimages: {a.out}/<surface>_heldout.png (photo | models), per light in {a.out}/<surface>/; "
          f"table: {a.out}/errors.txt; models: {a.out}/<surface>.exr")
    return 0


# --- render (GPU) ---


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WxH, e.g. 800x600") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"'{text}': width and height must be positive")
    return w, h


def _add_render_parser(sub, ex) -> None:
    from fitting.enhance import Enhance, EnhanceParams
    from viewer.renderer import Component, Mode
    from viewer.textures import Filter

    r = sub.add_parser("render", formatter_class=ex, help="render a model on the GPU (headless)",
                       description="Render a model file with the GPU renderer (EGL; llvmpipe without a GPU) on the "
                                   "plane (texel = pixel), the Utah teapot, a sphere or a mesh file with UVs.",
                       epilog="example:\n  cbm render sponge.exr -o relit.png --light 0.5,0.2,0.84 --light=-0.3,0,0.95,0.5\n"
                              "  cbm render sponge.exr -o split.png --model split\n"
                              "  cbm render sponge.exr -o pot.png --mesh teapot --camera=-35,15,3.2\n"
                              "  cbm render sponge.exr -o orbit.png --orbit-lights 3 --frames 36\n"
                              "  cbm render sponge.exr -o spec.png --model ptm --enhance specular --exponent 40")
    r.add_argument("model_file", type=Path)
    r.add_argument("-o", "--out", required=True, type=Path, help="PNG to write (with --orbit-lights: OUT_0000.png ...)")
    r.add_argument("--model", default=None, choices=[m.value for m in Mode],
                   help="cbm, ptm, split (PTM left, CBM right) or diff (heat map of |CBM - PTM|); "
                        "default cbm, or ptm for a file without CBM (a .ptm)")
    r.add_argument("--component", default=None, choices=[c.value for c in Component],
                   help="show one CBM term instead of the relit colour (PTM has only normals)")
    r.add_argument("--mesh", default="plane", help="plane (default), teapot, sphere, or an OBJ/PLY/glTF file with UVs")
    r.add_argument("--size", type=_size, default=None, metavar="WxH",
                   help="frame size (default: the model's size on the plane, 800x600 on meshes)")
    r.add_argument("--light", action="append", default=None, metavar="X,Y,Z[,I[,R,G,B]]",
                   help="light toward direction x,y,z with intensity I and colour; repeat to add lights "
                        "(default one at 0.5,0.5,0.707)")
    r.add_argument("--camera", default=None, metavar="AZ,EL,DIST",
                   help="orbit camera: azimuth and elevation in degrees, distance (default -35,15,3.2 on meshes; "
                        "the plane is seen straight on, texel = pixel, unless this is given)")
    r.add_argument("--exposure", type=float, default=1.0)
    r.add_argument("--filter", default=None, choices=[f.value for f in Filter],
                   help="texture filtering (default nearest on the plane, linear on meshes)")
    r.add_argument("--orbit-lights", type=int, default=None, metavar="N",
                   help="write a sequence: N lights (the first --light or the default, 1/N intensity each) "
                        "circling once around the view direction")
    r.add_argument("--frames", type=int, default=36, help="frames of the --orbit-lights sequence (default 36)")
    d = EnhanceParams()
    e = r.add_argument_group("enhancement views (RTIViewer's)")
    e.add_argument("--enhance", default=None, choices=[v.value for v in Enhance],
                   help="specular: Blinn-Phong on the fitted normals (PTM or CBM); diffuse-gain: the PTM's "
                        "curvature exaggerated (PTM only); unsharp: the rendered image sharpened (PTM or CBM)")
    e.add_argument("--kd", type=float, default=d.kd, help=f"specular: diffuse weight (default {d.kd})")
    e.add_argument("--ks", type=float, default=d.ks, help=f"specular: specular weight (default {d.ks})")
    e.add_argument("--exponent", type=float, default=d.exponent, help=f"specular: exponent (default {d.exponent:g})")
    e.add_argument("--gain", type=float, default=d.gain, help=f"diffuse-gain: gain g, 1 to 10 (default {d.gain:g})")
    e.add_argument("--amount", type=float, default=d.amount, help=f"unsharp: strength (default {d.amount:g})")
    e.add_argument("--sigma", type=float, default=d.sigma, help=f"unsharp: blur sigma in pixels (default {d.sigma:g})")


def cmd_render(a) -> int:
    from fitting.enhance import EnhanceParams
    from fitting.fileio import write_png
    from fitting.lights import parse_light
    from fitting.ptmfile import load_any_model
    from viewer.camera import parse_camera
    from viewer.gl import context
    from viewer.headless import render_image, render_orbit
    from viewer.textures import Filter

    if a.out.suffix.lower() != ".png":
        raise _UsageError(f"-o {a.out}: write a .png")
    lights = [parse_light(t) for t in a.light] if a.light else None
    camera = parse_camera(a.camera) if a.camera else None
    filt = Filter(a.filter) if a.filter else None
    model = load_any_model(a.model_file)
    # default cbm, or ptm for a file without CBM (a .ptm) or for the PTM-only diffuse gain
    mode = a.model or ("ptm" if "cbm" not in model.models or (a.enhance == "diffuse-gain" and "ptm" in model.models)
                       else "cbm")
    params = EnhanceParams(a.kd, a.ks, a.exponent, a.gain, a.amount, a.sigma)
    with context.standalone() as ctx:
        options = dict(mode=mode, size=a.size, mesh=a.mesh, camera=camera, exposure=a.exposure,
                       component=a.component, filter=filt, ctx=ctx, enhance=a.enhance, enhance_params=params)
        if a.orbit_lights is not None:
            paths = render_orbit(model, a.out, a.orbit_lights, a.frames, lights[0] if lights else None, **options)
            print(f"wrote {len(paths)} frames {paths[0]} .. {paths[-1]} on {context.renderer_name(ctx)}")
        else:
            img = render_image(model, lights=lights, **options)
            write_png(a.out, img)
            view = mode + ("/" + a.component if a.component else "") + ("/" + a.enhance if a.enhance else "")
            print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0]}, {view}, "
                  f"{a.mesh}) on {context.renderer_name(ctx)}")
    return 0


# --- end render ---


# --- view (interactive) ---


def _add_view_parser(sub, ex) -> None:
    from viewer.renderer import Component, Mode

    v = sub.add_parser("view", formatter_class=ex, help="interactive viewer (window with panels)",
                       description="Open a model file in a window: CBM, PTM, split or diff views and components,\n"
                                   "up to 16 lights (drag them, animate them), plane / teapot / sphere / mesh files,\n"
                                   "screenshots.  Press H in the window for the keys.  Without a display the window is\n"
                                   "made on glfw's NULL platform with EGL, so scripted runs (--frames) work headless.",
                       epilog="example:\n  cbm view                       # the bundled sample model\n"
                              "  cbm view sponge.exr --mode split --lights 2 --animate\n"
                              "  cbm view sponge.exr --frames 3 --screenshot shot.png --with-panels --mode split\n"
                              "  cbm view --frames 200 --fps --mode split")
    v.add_argument("model_file", type=Path, nargs="?", default=None, help="model file (.exr); default: the bundled sample")
    v.add_argument("--mode", default=None, choices=[m.value for m in Mode],
                   help="cbm (default; ptm for a file without CBM, such as a .ptm), ptm, split (PTM left, CBM right) or diff")
    v.add_argument("--component", default=None, choices=[c.value for c in Component],
                   help="show one CBM term instead of the relit colour")
    v.add_argument("--lights", type=int, default=1, metavar="N",
                   help="start with N lights spread around the pole, 1/N intensity each (1-16, default 1)")
    v.add_argument("--animate", action="store_true", help="the lights orbit from the start")
    v.add_argument("--mesh", default="plane", help="plane (default), teapot, sphere, or an OBJ/PLY/glTF file with UVs")
    v.add_argument("--exposure", type=float, default=1.0)
    v.add_argument("--size", type=_size, default=None, metavar="WxH", help="window size (default 1280x800)")
    v.add_argument("--platform", default="auto", choices=["auto", "x11", "wayland", "null"],
                   help="glfw platform; auto: null (EGL, no window on screen) when DISPLAY and WAYLAND_DISPLAY "
                        "are unset, else the desktop's")
    v.add_argument("--frames", type=int, default=None, metavar="N",
                   help="scripted run: draw N frames (animation advancing 1/30 s each) and exit")
    v.add_argument("--screenshot", type=Path, default=None, metavar="OUT.png",
                   help="after the scripted frames, write the view (or with --with-panels the whole window) as PNG")
    v.add_argument("--with-panels", action="store_true", help="the screenshot includes the panels")
    v.add_argument("--fps", action="store_true", help="print the frame rate of the scripted frames")


def cmd_view(a) -> int:
    from fitting.lights import MAX_LIGHTS

    if not 1 <= a.lights <= MAX_LIGHTS:
        raise _UsageError(f"--lights {a.lights}: choose 1 to {MAX_LIGHTS}")
    if a.screenshot is not None and a.screenshot.suffix.lower() != ".png":
        raise _UsageError(f"--screenshot {a.screenshot}: write a .png")
    if a.with_panels and a.screenshot is None:
        raise _UsageError("--with-panels goes with --screenshot OUT.png")
    if a.exposure <= 0:
        raise _UsageError(f"--exposure {a.exposure}: must be positive")
    frames = a.frames
    if frames is None and (a.screenshot is not None or a.fps):
        frames = 100 if a.fps else 2
    if frames is not None and frames < 1:
        raise _UsageError(f"--frames {frames}: need at least one frame")

    from viewer import app as viewer_app
    from viewer.renderer import Component, Mode
    from viewer.ui.state import DEFAULT_WINDOW

    platform = viewer_app.Platform(a.platform)
    if frames is None and viewer_app.resolve_platform(platform) is viewer_app.Platform.NULL:
        raise _UsageError("no display to show a window on (DISPLAY and WAYLAND_DISPLAY are unset, or --platform null): "
                     "run it on a desktop, under xvfb-run, or as a scripted run: --frames N --screenshot OUT.png")
    options = viewer_app.AppOptions(
        model_path=a.model_file, size=a.size or DEFAULT_WINDOW, mode=Mode(a.mode) if a.mode else None,
        component=Component(a.component) if a.component else None, lights=a.lights, animate=a.animate,
        mesh=a.mesh, exposure=a.exposure, platform=platform)
    if frames is None:
        viewer_app.run(options)
        return 0
    result = viewer_app.run_scripted(options, frames, a.screenshot, a.with_panels)
    if a.screenshot is not None:
        print(f"wrote {a.screenshot} ({'window with panels' if a.with_panels else 'view'}, {result.mode}, {a.lights} lights)")
    if a.fps:
        w, h = result.window_size
        vw, vh = result.view_size
        print(f"{result.fps:.1f} fps ({1000.0 / result.fps if result.fps else 0.0:.1f} ms/frame) over "
              f"{max(result.frames - 1, 1)} frames after the first ({result.first_frame_ms:.0f} ms, shader compilation); "
              f"{result.mode}, {a.lights} lights, window {w}x{h}, view {vw}x{vh}; {result.gl_renderer}")
    return 0


# --- end view ---


# --- rti files ---


def _add_rti_parsers(sub, ex) -> None:
    x = sub.add_parser("export", formatter_class=ex, help="write an RTI .ptm file and/or a normal map",
                       description="Write a model (or a capture, or a .ptm) as an HP PTM file for RTIViewer and "
                                   "other RTI tools.  A .ptm lives in display space: from a model, a display-space "
                                   "PTM is fitted per pixel to the model's own renders (sRGB 0-255) at 64 light "
                                   "directions over the hemisphere; from a capture (.lp, capture.json), straight to "
                                   "its photos.  Prints the refit and quantisation errors.  --normals writes a "
                                   "normal map (R = x right, G = y up, B = z toward the camera; PNG (n+1)/2 8-bit, "
                                   "EXR raw float).",
                       epilog="example:\n  cbm export icon.exr -o icon.ptm\n"
                              "  cbm export icon.exr -o icon_rgb.ptm --format rgb --model cbm\n"
                              "  cbm export photos/dirs.lp -o icon.ptm\n"
                              "  cbm export icon.exr --normals icon_normals.png --normals-from cbm")
    x.add_argument("source", type=Path, help="model file (.exr), RTI file (.ptm), or a capture (.lp, capture.json, folder)")
    x.add_argument("-o", "--out", type=Path, default=None, help=".ptm file to write")
    x.add_argument("--format", dest="ptm_format", default="lrgb", choices=["lrgb", "rgb"],
                   help="PTM_FORMAT_LRGB (6 coefficients + RGB, default) or PTM_FORMAT_RGB (6 per channel)")
    x.add_argument("--model", default="ptm", choices=["ptm", "cbm"],
                   help="which model's renders the .ptm is fitted to (default ptm)")
    x.add_argument("--normals", type=Path, default=None, metavar="OUT.png|OUT.exr", help="normal map to write")
    x.add_argument("--normals-from", default="ptm", choices=["ptm", "cbm"],
                   help="normals from the PTM maximum (default) or the CBM direct term")

    m = sub.add_parser("import", formatter_class=ex, help="convert an RTI .ptm file to a model file",
                       description="Read an HP PTM file (PTM_FORMAT_LRGB or PTM_FORMAT_RGB, raw, version 1.1 or 1.2) "
                                   "and write a PTM-only model file.  It stays in display space, so every renderer "
                                   "here shows it as RTIViewer does.  cbm relight, render and info also read a .ptm "
                                   "directly.",
                       epilog="example:\n  cbm import coin.ptm -o coin.exr\n  cbm relight coin.ptm --light 0.5,0.3,0.8 -o lit.png")
    m.add_argument("ptm_file", type=Path, help=".ptm file to read")
    m.add_argument("-o", "--out", required=True, type=Path, help="model file to write (.exr)")


def _is_capture(path: Path) -> bool:
    return path.is_dir() or path.suffix.lower() in (".lp", ".json")


def cmd_export(a) -> int:
    from fitting.capture import load_capture
    from fitting.ptmfile import (FORMATS, NORMAL_SUFFIXES, export_ptm, load_any_model, normal_map,
                                 write_normal_map, write_ptm)

    if a.out is None and a.normals is None:
        raise _UsageError("say what to write: -o OUT.ptm, --normals OUT.png|OUT.exr, or both")
    if a.out is not None and a.out.suffix.lower() != ".ptm":
        raise _UsageError(f"-o {a.out}: the RTI file must end in .ptm")
    if a.normals is not None and a.normals.suffix.lower() not in NORMAL_SUFFIXES:
        raise _UsageError(f"--normals {a.normals}: write a .png (8-bit) or .exr (float) normal map")
    capture = _is_capture(a.source)
    if capture and a.normals is not None:
        raise _UsageError(f"--normals needs a model file, not the capture {a.source}; fit it first with cbm fit")
    source = load_capture(a.source) if capture else load_any_model(a.source)
    if a.out is not None:
        ptm, report = export_ptm(source, FORMATS[a.ptm_format], a.model)
        write_ptm(a.out, ptm)
        h, w = ptm.shape
        print(f"wrote {a.out} ({ptm.format}, {w}x{h}, {a.out.stat().st_size / 1e6:.1f} MB)")
        print("\n".join(report.lines()))
    if a.normals is not None:
        write_normal_map(a.normals, normal_map(source, a.normals_from))
        print(f"wrote {a.normals} (normals from the {a.normals_from.upper()}: R = x right, G = y up, B = z toward the camera)")
    return 0


def cmd_import(a) -> int:
    from fitting.modelfile import write_model
    from fitting.ptmfile import read_ptm_model

    if a.out.suffix.lower() != ".exr":
        raise _UsageError(f"-o {a.out}: the model file must end in .exr")
    model = read_ptm_model(a.ptm_file)
    write_model(a.out, model)
    h, w = model.shape
    info = model.meta["ptm_file"]
    print(f"wrote {a.out} ({w}x{h} PTM from {info['format']} {info['version']}, display space: renders as RTIViewer shows it)")
    for name, value in model.meta.get("errors", {}).get("ptm", {}).items():
        print(f"  {name}: {value:.2f}")
    return 0


# --- end rti files ---


# --- text (ICA) ---


def _add_text_parsers(sub, ex) -> None:
    from fitting.text.binarize import METHODS

    bz = sub.add_parser("binarize", formatter_class=ex, help="binarize scene text (ICA of the colour channels)",
                        description="Binarize a word image: black text on white. 'ica' (default) separates the R, G, B "
                                    "channels into independent components, thresholds each by Otsu and keeps the "
                                    "component a connected-component classifier finds most text-like (thesis §4.2); "
                                    "'bss' does the same with second-order (SVD) separation; the others are the "
                                    "grey-level baselines of Table 4.1.",
                        epilog="example:\n  cbm binarize word.jpg -o word_mask.png\n"
                               "  cbm binarize word.jpg -o word_mask.png --components out/ics\n"
                               "  cbm binarize word.jpg -o word_otsu.png --method otsu")
    bz.add_argument("image", type=Path, help="colour image (PNG, JPEG, TIFF)")
    bz.add_argument("-o", "--out", required=True, type=Path, help="mask PNG to write (text 0, background 255)")
    bz.add_argument("--method", default="ica", choices=METHODS)
    bz.add_argument("--components", type=Path, default=None, metavar="DIR",
                    help="also write the independent components to DIR (ic_0..2.png from sRGB, ic_3..5.png from linear values)")

    et = sub.add_parser("eval-text", formatter_class=ex, help="Table 4.1 on generated word images",
                        description="Generate word images with known masks (shadow, reflection, specular, and the "
                                    "thesis's failure cases) and print pixel precision, recall and F-score of every "
                                    "method beside the thesis's numbers on ICDAR 2003.",
                        epilog="example:\n  cbm eval-text\n  cbm eval-text --n 50 --seed 3 --json")
    et.add_argument("--n", type=int, default=25, help="images per group (default 25)")
    et.add_argument("--seed", type=int, default=0, help="benchmark seed (default 0; the classifier was trained on 1000)")
    et.add_argument("--json", action="store_true", help="print machine-readable JSON instead of a table")

    ins = sub.add_parser("inscription", formatter_class=ex, help="bring out inscribed text from a multi-light capture",
                         description="ICA over the grey photos of a multi-light capture (PCA-reduced to --n "
                                     "components while whitening); write the most text-like component, text dark "
                                     "(thesis §4.3.1).",
                         epilog="example:\n  cbm inscription photos/dirs.lp -o text.png\n"
                                "  cbm inscription photos/dirs.lp -o text.png --mask text_mask.png --components out/ics --scale 0.5")
    ins.add_argument("capture", type=Path, help="capture.json, an .lp file, or a folder holding one")
    ins.add_argument("-o", "--out", required=True, type=Path, help="PNG of the chosen component")
    ins.add_argument("--mask", type=Path, default=None, help="also write its binarization (text 0, background 255)")
    ins.add_argument("--components", type=Path, default=None, metavar="DIR", help="also write every component to DIR")
    ins.add_argument("--n", dest="n_components", type=int, default=3, help="components to separate (default 3)")
    ins.add_argument("--scale", type=_positive_scale, default=1.0, help="downsample photos on load")

    ed = sub.add_parser("edges", formatter_class=ex, help="Canny edges on the text's independent component",
                        description="Canny on the grey image and on the most text-like independent component of the "
                                    "R, G, B channels (thesis §4.3.2, Fig. 4.19): the component has cast shadows "
                                    "separated out, so its edges follow the text. Hysteresis thresholds 0.5 and 1 x "
                                    "the Otsu threshold of each input, after a 1-pixel Gaussian blur.",
                        epilog="example:\n  cbm edges word.jpg -o edges.png\n"
                               "  cbm edges word.jpg -o edges_mask.png --mask --components out/ics")
    ed.add_argument("image", type=Path, help="colour image (PNG, JPEG, TIFF)")
    ed.add_argument("-o", "--out", required=True, type=Path,
                    help="PNG to write: image | Canny | ICA + Canny side by side (or, with --mask, the ICA edges alone)")
    ed.add_argument("--mask", action="store_true", help="write only the ICA + Canny edge mask (white edges on black)")
    ed.add_argument("--components", type=Path, default=None, metavar="DIR", help="also write the independent components to DIR")

    sm = sub.add_parser("shadow-mask", formatter_class=ex, help="shadow mask of a single photo (ICA of log R, G, B)",
                        description="Separate log R, log G, log B into independent components; the one following "
                                    "log-luminance and not log-chromaticity is the shadow, split by Otsu "
                                    "(thesis §4.3.3, Fig. 4.20). Writes black shadows on white.",
                        epilog="example:\n  cbm shadow-mask photo.jpg -o shadow.png\n"
                               "  cbm shadow-mask photo.jpg -o shadow.png --component shadow_ic.png")
    sm.add_argument("image", type=Path, help="colour image (PNG, JPEG, TIFF)")
    sm.add_argument("-o", "--out", required=True, type=Path, help="mask PNG to write (shadow 0, lit 255)")
    sm.add_argument("--component", type=Path, default=None, help="also write the shadow component (grey, shadow dark)")


def _grey_png(c) -> "np.ndarray":
    import numpy as np

    return np.repeat(np.round(c).astype(np.uint8)[:, :, None], 3, axis=2)


def cmd_binarize(a) -> int:
    from fitting.fileio import read_image, write_png
    from fitting.text import binarize

    img = read_image(a.image)
    if a.method in ("ica", "bss"):
        comps = binarize.components(img, "fastica" if a.method == "ica" else "svd")
        choice = binarize.choose(comps)
        mask = choice.mask
        if a.components is not None:
            a.components.mkdir(parents=True, exist_ok=True)
            for k, c in enumerate(comps):
                write_png(a.components / f"ic_{k}.png", _grey_png(c))
        note = f"component {choice.component} of {len(comps)}, {choice.polarity.value} text"
    else:
        if a.components is not None:
            raise _UsageError("--components is only for --method ica or bss (the baselines have no components)")
        mask = binarize.binarize(img, a.method)
        note = a.method
    write_png(a.out, binarize.to_png(mask))
    print(f"wrote {a.out} ({note}; {100 * mask.mean():.1f}% text pixels)")
    return 0


def cmd_eval_text(a) -> int:
    import shutil

    from fitting.text import benchmark, binarize

    if a.n < 1:
        raise _UsageError(f"--n {a.n}: need at least one image per group")
    samples = benchmark.generate(a.n, a.seed)
    methods = {m: (lambda im, m=m: binarize.binarize(im, m)) for m in binarize.METHODS}
    result = benchmark.evaluate(samples, methods)
    ocr = None if shutil.which("tesseract") else (
        "OCR word accuracy (Table 4.2) is not reported: no OCR engine (tesseract) is installed.")
    if a.json:
        print(json.dumps({"n_per_group": a.n, "seed": a.seed, "methods": result,
                          "thesis": benchmark.THESIS_TABLE, "ocr": ocr}, indent=1))
    else:
        print(benchmark.format_table(result, a.n, a.seed, ocr))
    return 0


def cmd_inscription(a) -> int:
    from fitting.capture import load_capture
    from fitting.fileio import write_png
    from fitting.text import binarize, inscription

    if a.n_components < 1:
        raise _UsageError(f"--n {a.n_components}: need at least one component")
    cap = load_capture(a.capture, a.scale)
    res = inscription.separate(cap, a.n_components)
    write_png(a.out, _grey_png(res.text_image))
    if a.mask is not None:
        write_png(a.mask, binarize.to_png(res.choice.mask))
    if a.components is not None:
        a.components.mkdir(parents=True, exist_ok=True)
        for k, c in enumerate(res.components):
            write_png(a.components / f"ic_{k}.png", _grey_png(c))
    print(f"wrote {a.out} (component {res.choice.component} of {len(res.components)} from {cap.n_lights} photos, "
          f"{res.choice.polarity.value} text)")
    return 0


def cmd_edges(a) -> int:
    from fitting.fileio import read_image, write_png
    from fitting.text import applications

    img = read_image(a.image)
    e = applications.ica_edges(img)
    write_png(a.out, applications.edges_png(e.ica) if a.mask else applications.edges_picture(img, e))
    if a.components is not None:
        a.components.mkdir(parents=True, exist_ok=True)
        for k, c in enumerate(e.components):
            write_png(a.components / f"ic_{k}.png", _grey_png(c))
    print(f"wrote {a.out} (Canny {int(e.plain.sum())} edge pixels, ICA component {e.index} + Canny {int(e.ica.sum())})")
    return 0


def cmd_shadow_mask(a) -> int:
    from fitting.fileio import read_image, write_png
    from fitting.text import applications, binarize

    r = applications.shadow_mask(read_image(a.image))
    write_png(a.out, binarize.to_png(r.mask))
    if a.component is not None:
        write_png(a.component, _grey_png(binarize.stretch(r.component)))
    print(f"wrote {a.out} (component {r.index} of 3; {100 * r.mask.mean():.1f}% in shadow)")
    return 0


# --- end text ---


COMMANDS = {"simulate": cmd_simulate, "fit": cmd_fit, "relight": cmd_relight, "render": cmd_render,
            "eval": cmd_eval, "info": cmd_info, "eval-separation": cmd_eval_separation, "manifest": cmd_manifest, "bench": cmd_bench, "demo": cmd_demo,
            "view": cmd_view, "export": cmd_export, "import": cmd_import,
            "binarize": cmd_binarize, "eval-text": cmd_eval_text, "inscription": cmd_inscription,
            "edges": cmd_edges, "shadow-mask": cmd_shadow_mask}


class _UsageError(Exception):
    """A bad combination of command-line arguments, reported like a CbmError."""



#: options whose values are comma-separated numbers that may start with a minus sign
_NUMERIC_LISTS = ("--light", "--camera")


def _attach_negative_values(argv: list[str]) -> list[str]:
    """``--light -0.3,0,0.95`` -> ``--light=-0.3,0,0.95``: argparse would read the value as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if tok in _NUMERIC_LISTS and nxt[:1] == "-" and nxt[1:2].replace(".", "0").isdigit():
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    from fitting.errors import CbmError

    args = _parser().parse_args(_attach_negative_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        return COMMANDS[args.command](args)
    except (CbmError, _UsageError) as exc:
        print(f"cbm: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cbm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
