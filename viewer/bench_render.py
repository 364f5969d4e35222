"""Render benchmark (``cbm bench --render``): GPU ms per frame for PTM, CBM, HSH and RBF beside the numpy twin.

Frames are drawn on the plane at texel = pixel into the 8-bit target; each is synced with
``glFinish`` and the median of several is reported, PTM and CBM frames alternating (the first draw
of a program, which JIT-compiles the shader on llvmpipe, is not counted).  The numpy time is one
``render_ptm`` / ``render_cbm`` of
the same frame.  Every heading names the GL renderer.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence

import moderngl

from cbm.fitting.jobs.bench import machine
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import render
from cbm.fitting.models.views import Mode
from cbm.fitting.simulation.synthetic import synthetic_model
from cbm.viewer.camera import PlaneCamera
from cbm.viewer.frame_spec import Output, View
from cbm.viewer.gl import context as glcontext
from cbm.viewer.gl.context import describe, renderer_name
from cbm.viewer.headless import DEFAULT_LIGHT
from cbm.viewer.lights import orbit_lights
from cbm.viewer.meshes import plane
from cbm.viewer.renderer import Renderer

SIZES = (512, 1024, 2048)
LIGHT_COUNTS = (1, 4, 16)
FRAMES = 9


def _frame_ms(
    renderer: Renderer, lights, views: dict[str, View], camera, size: tuple[int, int], frames: int
) -> dict[str, float]:
    """Median ms per frame of each view; the views' frames alternate, so that a machine whose
    speed drifts (shared CPUs) slows them alike and their ratio holds."""
    for view in views.values():  # the first draw of a program JIT-compiles it: not counted
        renderer.draw(lights, view, camera, size, Output.UINT8)
        renderer.finish()
    times: dict[str, list[float]] = {name: [] for name in views}
    for _ in range(frames):
        for name, view in views.items():
            t0 = time.perf_counter()
            renderer.draw(lights, view, camera, size, Output.UINT8)
            renderer.finish()
            times[name].append(time.perf_counter() - t0)
    return {name: 1000.0 * statistics.median(t) for name, t in times.items()}


def _numpy_ms(model: Model, which: str, lights) -> float:
    t0 = time.perf_counter()
    render(model, which, lights)
    return 1000.0 * (time.perf_counter() - t0)


def render_benchmark(
    sizes: Sequence[int] = SIZES,
    light_counts: Sequence[int] = LIGHT_COUNTS,
    frames: int = FRAMES,
    with_numpy: bool = True,
) -> str:
    """The benchmark table as text: one line per (size, lights); PTM, CBM (the default variant and
    the thesis's), HSH and RBF on the GPU, PTM and CBM in numpy."""
    with glcontext.standalone() as ctx:
        return _benchmark(ctx, sizes, light_counts, frames, with_numpy)


def _benchmark(
    ctx: moderngl.Context, sizes: Sequence[int], light_counts: Sequence[int], frames: int, with_numpy: bool
) -> str:
    tag = renderer_name(ctx).split()[0]  # "llvmpipe", or the GPU's first word, on every line
    lines = [
        f"render benchmark on {describe(ctx)}",
        f"  CPU: {machine()}; median of {frames} frames, glFinish after each; plane, texel = pixel, 8-bit out",
        f"{'size':>6} {'lights':>6} {'PTM ms':>8} {'CBM ms':>8} {'thesis ms':>9} {'HSH ms':>8} {'RBF ms':>8} "
        f"{'CBM/PTM':>8} {'CBM fps':>8} {'numpy PTM ms':>13} {'numpy CBM ms':>13}  renderer",
    ]
    views = {m: View(mode=Mode(m)) for m in ("ptm", "cbm", "hsh", "rbf")}
    with Renderer(ctx) as renderer:
        for size in sizes:
            thesis = synthetic_model(size, extra=("hsh", "rbf"))  # the thesis's CBM
            model = synthetic_model(size, extra=("hsh", "rbf", "lobe"))  # the default CBM (hsh-lobe)
            mesh = plane(size, size)
            renderer.set_mesh(mesh)
            camera = PlaneCamera(*mesh.extent())
            rings = {n: orbit_lights(DEFAULT_LIGHT, n, 0.3) for n in light_counts}
            renderer.set_model(thesis)
            old = {
                n: _frame_ms(renderer, rings[n], {"cbm": views["cbm"]}, camera, (size, size), frames)
                for n in light_counts
            }
            renderer.set_model(model)
            gpu = {n: _frame_ms(renderer, rings[n], views, camera, (size, size), frames) for n in light_counts}
            for n in light_counts:  # numpy after the GPU frames of this size, so as not to disturb them
                cpu = " ".join(
                    f"{_numpy_ms(model, m, rings[n]):13.0f}" if with_numpy else f"{'-':>13}" for m in ("ptm", "cbm")
                )
                g = gpu[n]
                lines.append(
                    f"{size:>6} {n:>6} {g['ptm']:8.1f} {g['cbm']:8.1f} {old[n]['cbm']:9.1f} {g['hsh']:8.1f} "
                    f"{g['rbf']:8.1f} {g['cbm'] / g['ptm']:8.2f} {1000.0 / g['cbm']:8.1f} {cpu}  {tag}"
                )
    return "\n".join(lines)
