"""Commands that relight a model: relight (numpy reference), render (GPU, headless), view (window).

GL is imported only inside ``run_render`` and ``run_view``; building their parsers loads none.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cbm.cli.command import (
    COMPARE,
    CROP,
    EXPOSURE,
    LEVEL,
    MESH,
    MODEL_CHOICES,
    MODEL_FILE,
    Arg,
    Command,
    Group,
    UsageError,
    arg,
    component,
    default_pair,
    default_view,
    frame_size,
    lights,
    mode,
    out,
    read_region,
    require_suffix,
)
from cbm.fitting.core.lights import MAX_LIGHTS
from cbm.fitting.models.enhance import Enhance, EnhanceParams
from cbm.fitting.models.views import Component, own_model, values
from cbm.viewer.choices import Filter, Platform


def run_relight(a: argparse.Namespace) -> int:
    from cbm.fitting.core.images import write_png
    from cbm.fitting.core.lights import parse_light
    from cbm.fitting.formats.loader import load_any_model
    from cbm.fitting.models.reference import exposure_to_uint8, render

    require_suffix(a.out, "-o", (".png",), "write a .png")
    parsed = [parse_light(t) for t in a.light]
    if len(parsed) > MAX_LIGHTS:
        raise UsageError(f"{len(parsed)} lights given; at most {MAX_LIGHTS}")
    model = load_any_model(a.model_file, read_region(a))
    which = a.model or own_model(model)
    model.require(which)
    img = render(model, which, parsed, component=a.component)
    # a normal map stores (n + 1) / 2 as is; everything else is radiance in the model's colour space
    normals = a.component == Component.NORMALS.value
    space = "linear" if normals else model.color_space
    write_png(a.out, exposure_to_uint8(img, 1.0 if normals else a.exposure, space))
    print(f"wrote {a.out}")
    return 0


def run_render(a: argparse.Namespace) -> int:
    from cbm.fitting.core.images import write_png
    from cbm.fitting.core.lights import parse_light
    from cbm.fitting.formats.loader import load_any_model
    from cbm.viewer.camera import parse_camera
    from cbm.viewer.choices import Filter
    from cbm.viewer.gl import context
    from cbm.viewer.headless import render_image, render_orbit

    require_suffix(a.out, "-o", (".png",), "write a .png")
    parsed = [parse_light(t) for t in a.light] if a.light else None
    camera = parse_camera(a.camera) if a.camera else None
    filt = Filter(a.filter) if a.filter else None
    model = load_any_model(a.model_file, read_region(a, a.size))
    view_mode = a.model or default_view(model, a.enhance)
    params = EnhanceParams(a.kd, a.ks, a.exponent, a.gain, a.amount, a.sigma)
    with context.standalone() as ctx:
        options = dict(
            mode=view_mode,
            size=a.size,
            mesh=a.mesh,
            camera=camera,
            exposure=a.exposure,
            component=a.component,
            filter=filt,
            ctx=ctx,
            enhance=a.enhance,
            enhance_params=params,
            pair=default_pair(model.models, a.compare),
        )
        if a.orbit_lights is not None:
            paths = render_orbit(model, a.out, a.orbit_lights, a.frames, parsed[0] if parsed else None, **options)
            print(f"wrote {len(paths)} frames {paths[0]} .. {paths[-1]} on {context.renderer_name(ctx)}")
        else:
            img = render_image(model, lights=parsed, **options)
            write_png(a.out, img)
            view = view_mode + ("/" + a.component if a.component else "") + ("/" + a.enhance if a.enhance else "")
            print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0]}, {view}, {a.mesh}) on {context.renderer_name(ctx)}")
    return 0


def run_view(a: argparse.Namespace) -> int:
    if not 1 <= a.lights <= MAX_LIGHTS:
        raise UsageError(f"--lights {a.lights}: choose 1 to {MAX_LIGHTS}")
    if a.screenshot is not None:
        require_suffix(a.screenshot, "--screenshot", (".png",), "write a .png")
    if a.with_panels and a.screenshot is None:
        raise UsageError("--with-panels goes with --screenshot OUT.png")
    if a.exposure <= 0:
        raise UsageError(f"--exposure {a.exposure}: must be positive")
    frames = a.frames
    if frames is None and (a.screenshot is not None or a.fps):
        frames = 100 if a.fps else 2
    if frames is not None and frames < 1:
        raise UsageError(f"--frames {frames}: need at least one frame")

    from cbm.fitting.models.views import Mode
    from cbm.viewer import app as viewer_app
    from cbm.viewer.ui.state import DEFAULT_WINDOW

    platform = Platform(a.platform)
    if frames is None and a.bench_drag is None and viewer_app.resolve_platform(platform) is Platform.NULL:
        raise UsageError(
            "no display to show a window on (DISPLAY and WAYLAND_DISPLAY are unset, or --platform "
            "null): run it on a desktop, under xvfb-run, or as a scripted run: --frames N "
            "--screenshot OUT.png"
        )
    from cbm.fitting.jobs.memory import parse_size

    options = viewer_app.AppOptions(
        model_path=a.model_file,
        size=a.size or DEFAULT_WINDOW,
        gpu_budget=parse_size(a.gpu_budget, "--gpu-budget"),
        mode=Mode(a.mode) if a.mode else None,
        component=Component(a.component) if a.component else None,
        lights=a.lights,
        animate=a.animate,
        mesh=a.mesh,
        exposure=a.exposure,
        platform=platform,
        compare=a.compare,
    )
    if a.bench_drag is not None:
        b = viewer_app.run_drag_bench(options, a.bench_drag)
        ms = np.array(b.frame_ms)
        small = sum(size != b.view_size for size in b.render_sizes)
        print(
            f"light drag, {len(ms)} frames: input to frame on screen median {np.median(ms):.1f} ms, "
            f"95% {np.percentile(ms, 95):.1f} ms, max {ms.max():.1f} ms; {small} of them rendered at a reduced "
            f"size (budget {viewer_app.DRAG_BUDGET_MS:.0f} ms); window {b.window_size[0]}x{b.window_size[1]}, "
            f"view {b.view_size[0]}x{b.view_size[1]}; {b.gl_renderer}"
        )
        return 0
    if frames is None:
        viewer_app.run(options)
        return 0
    result = viewer_app.run_scripted(options, frames, a.screenshot, a.with_panels)
    lights = f"{a.lights} light{'s' if a.lights != 1 else ''}"
    if a.screenshot is not None:
        shown = "window with panels" if a.with_panels else "view"
        print(f"wrote {a.screenshot} ({shown}, {result.mode}, {lights})")
    if a.fps:
        w, h = result.window_size
        vw, vh = result.view_size
        ms = 1000.0 / result.fps if result.fps else 0.0
        print(
            f"{result.fps:.1f} fps ({ms:.1f} ms/frame) over {max(result.frames - 1, 1)} frames after the first "
            f"({result.first_frame_ms:.0f} ms, shader compilation); {result.mode}, {lights}, "
            f"window {w}x{h}, view {vw}x{vh}; {result.gl_renderer}"
        )
    return 0


_ENHANCE = EnhanceParams()


def enhance_param(name: str, help: str) -> Arg:
    """``--NAME``: the enhancement parameter :class:`EnhanceParams`.NAME, its default said in the help."""
    default = getattr(_ENHANCE, name)
    return arg(f"--{name}", type=float, default=default, help=f"{help} (default {default:g})")


COMMANDS = (
    Command(
        "relight",
        "render a model under new lights (numpy reference)",
        "Render a model file under one or more lights with the numpy reference renderer.",
        (
            "cbm relight sponge.exr --model ptm --light 0.5,0.2,0.84 --light -0.3,0,0.95,0.5 -o relit.png",
            "cbm relight big.exr --model cbm --light 0.5,0.2,0.84 --crop 2000,1500,800,600 -o detail.png",
        ),
        (
            MODEL_FILE,
            arg(
                "--model",
                default=None,
                choices=MODEL_CHOICES,
                help="which model to render (default: the file's own model, the best it holds)",
            ),
            lights(required=True),
            component("render one CBM term (normals: any model) instead of the whole model"),
            CROP,
            LEVEL,
            EXPOSURE,
            out("PNG to write"),
        ),
        run_relight,
    ),
    Command(
        "render",
        "render a model on the GPU (headless)",
        "Render a model file with the GPU renderer (EGL; llvmpipe without a GPU) on the plane (texel = "
        "pixel), the Utah teapot, a sphere or a mesh file with UVs.",
        (
            "cbm render sponge.exr -o relit.png --light 0.5,0.2,0.84 --light=-0.3,0,0.95,0.5",
            "cbm render sponge.exr -o split.png --model split",
            "cbm render sponge.exr -o pot.png --mesh teapot --camera=-35,15,3.2",
            "cbm render sponge.exr -o orbit.png --orbit-lights 3 --frames 36",
            "cbm render sponge.exr -o spec.png --model ptm --enhance specular --exponent 40",
            "cbm render big.exr -o preview.png --size 800x800   # reads the MIP level of ~800 px only",
        ),
        (
            MODEL_FILE,
            out("PNG to write (with --orbit-lights: OUT_0000.png ...)"),
            COMPARE,
            mode(
                "--model",
                "cbm, ptm, split (PTM left, CBM right) or diff (heat map of |CBM - PTM|); "
                "default cbm, or ptm for a file without CBM (a .ptm)",
            ),
            component("show one CBM term instead of the relit colour (PTM has only normals)"),
            MESH,
            arg(
                "--size",
                type=frame_size,
                default=None,
                metavar="WxH",
                help="frame size (default: the model's size on the plane, 800x600 on meshes)",
            ),
            CROP,
            LEVEL,
            lights(" (default one at 0.5,0.5,0.707)"),
            arg(
                "--camera",
                default=None,
                metavar="AZ,EL,DIST",
                help="orbit camera: azimuth and elevation in degrees, distance (default -35,15,3.2 on meshes; "
                "the plane is seen straight on, texel = pixel, unless this is given)",
            ),
            EXPOSURE,
            arg(
                "--filter",
                default=None,
                choices=values(Filter),
                help="texture filtering (default nearest on the plane, linear on meshes)",
            ),
            arg(
                "--orbit-lights",
                type=int,
                default=None,
                metavar="N",
                help="write a sequence: N lights (the first --light or the default, 1/N intensity each) "
                "circling once around the view direction",
            ),
            arg("--frames", type=int, default=36, help="frames of the --orbit-lights sequence (default 36)"),
            Group(
                "enhancement views (RTIViewer's)",
                (
                    arg(
                        "--enhance",
                        default=None,
                        choices=values(Enhance),
                        help="specular: Blinn-Phong on the fitted normals (PTM or CBM); diffuse-gain: the PTM's "
                        "curvature exaggerated (PTM only); unsharp: the rendered image sharpened (PTM or CBM)",
                    ),
                    enhance_param("kd", "specular: diffuse weight"),
                    enhance_param("ks", "specular: specular weight"),
                    enhance_param("exponent", "specular: exponent"),
                    enhance_param("gain", "diffuse-gain: gain g, 1 to 10"),
                    enhance_param("amount", "unsharp: strength"),
                    enhance_param("sigma", "unsharp: blur sigma in pixels"),
                ),
            ),
        ),
        run_render,
    ),
    Command(
        "view",
        "interactive viewer (window with panels)",
        "Open a model file in a window: CBM, PTM, split or diff views and components,\n"
        "up to 16 lights (drag them, animate them), plane / teapot / sphere / mesh files,\n"
        "screenshots.  Press H in the window for the keys.  Without a display the window is\n"
        "made on glfw's NULL platform with EGL, so scripted runs (--frames) work headless.",
        (
            "cbm view                       # the bundled sample model",
            "cbm view sponge.exr --mode split --lights 2 --animate",
            "cbm view sponge.exr --frames 3 --screenshot shot.png --with-panels --mode split",
            "cbm view --frames 200 --fps --mode split",
        ),
        (
            arg(
                "model_file",
                type=Path,
                nargs="?",
                default=None,
                help="model file (.exr or .ptm); default: the bundled sample",
            ),
            COMPARE,
            mode(
                "--mode",
                "cbm (default; ptm for a file without CBM, such as a .ptm), ptm, split (PTM left, CBM right) or diff",
            ),
            component("show one CBM term instead of the relit colour"),
            arg(
                "--lights",
                type=int,
                default=1,
                metavar="N",
                help="start with N lights spread around the pole, 1/N intensity each (1-16, default 1)",
            ),
            arg("--animate", action="store_true", help="the lights orbit from the start"),
            MESH,
            EXPOSURE,
            arg("--size", type=frame_size, default=None, metavar="WxH", help="window size (default 1280x800)"),
            arg(
                "--gpu-budget",
                default="512M",
                metavar="SIZE",
                help="GPU memory the model's textures may take (default 512M); a model needing more opens at "
                "the finest MIP level that fits",
            ),
            arg(
                "--platform",
                default="auto",
                choices=values(Platform),
                help="glfw platform; auto: null (EGL, no window on screen) when DISPLAY and WAYLAND_DISPLAY "
                "are unset, else the desktop's",
            ),
            arg(
                "--frames",
                type=int,
                default=None,
                metavar="N",
                help="scripted run: draw N frames (animation advancing 1/30 s each) and exit",
            ),
            arg(
                "--screenshot",
                type=Path,
                default=None,
                metavar="OUT.png",
                help="after the scripted frames, write the view (or with --with-panels the whole window) as PNG",
            ),
            arg("--with-panels", action="store_true", help="the screenshot includes the panels"),
            arg("--fps", action="store_true", help="print the frame rate of the scripted frames"),
            arg(
                "--bench-drag",
                type=int,
                default=None,
                metavar="FRAMES",
                help="drag a light across the view in FRAMES frames and print how long each input took to reach "
                "the screen (a benchmark; the window closes when it is done)",
            ),
        ),
        run_view,
    ),
)
