"""Render benchmark (``cbm bench --render``): GPU ms per frame for PTM and CBM beside the numpy twin.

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
import numpy as np

from cbm.fitting.bench import machine
from cbm.fitting.io.modelfile import CBM_CHANNELS, PTM_CHANNELS, Model
from cbm.fitting.models.reference import render
from cbm.fitting.models.views import Mode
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


def synthetic_model(height: int, width: int | None = None, seed: int = 0) -> Model:
    """A plausible PTM + CBM model of a bumpy two-colour checkerboard (8 x 8 cells): Lambertian
    direct term, shadows on the side of each bump facing away from the light, a specular lobe on
    the warm cells and a weak Gaussian global term, built in memory.

    Deterministic for a given size and seed; used by the benchmark and the golden-image test.
    """
    width = width or height
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    x, y = (x + 0.5) / width, (y + 0.5) / height
    phase = rng.uniform(0, 2 * np.pi, 2).astype(np.float32)
    nx = 0.6 * np.sin(2 * np.pi * 12 * x + phase[0]) * np.cos(2 * np.pi * 9 * y)
    ny = 0.6 * np.cos(2 * np.pi * 10 * x) * np.sin(2 * np.pi * 14 * y + phase[1])
    norm = np.sqrt(nx * nx + ny * ny + 1.0)
    nx, ny, nz = nx / norm, ny / norm, 1.0 / norm
    warm = ((np.floor(8 * x) + np.floor(8 * y)) % 2).astype(np.float32)
    tint = warm[..., None] * np.float32([1.0, 0.62, 0.38]) + (1 - warm[..., None]) * np.float32([0.42, 0.6, 1.0])
    rho = 0.3 + 0.15 * warm
    zero, one = np.zeros_like(nx), np.ones_like(nx)
    g = 0.03 * rho  # global term ~ g exp(-(lu^2 + lv^2)) ~ g (1 - lu^2 - lv^2): PTM = unshadowed direct + that
    planes = [-g, -g, zero, rho * nx, rho * ny, rho * nz + g]
    planes += [tint[..., i] for i in range(3)]
    planes += [zero, zero, zero, 3.0 * nx, 3.0 * ny, np.full_like(nx, 0.6)]  # shadow classifier
    planes += [rho * nx, rho * ny, rho * nz]  # direct (bilinear)
    planes += [0.5 * warm, 2 * nx * nz, 2 * ny * nz, np.full_like(nx, 0.08)]  # specular lobe
    planes += [one, one, zero, zero, zero, np.log(g)]  # Gaussian global
    planes += [tint[..., i] for i in range(3)] + [tint[..., i] ** 2 for i in range(3)] + [one] * 3
    channels = {name: np.ascontiguousarray(p, dtype=np.float32) for name, p in zip(PTM_CHANNELS + CBM_CHANNELS, planes)}
    meta = {
        "color_space": "srgb",
        "cbm": {"global_model": "gaussian", "direct_model": "bilinear", "shadow_softness": 0.5},
    }
    return Model(channels, meta)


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
    """The benchmark table as text: one line per (size, lights), PTM and CBM, GPU and numpy."""
    with glcontext.standalone() as ctx:
        return _benchmark(ctx, sizes, light_counts, frames, with_numpy)


def _benchmark(
    ctx: moderngl.Context, sizes: Sequence[int], light_counts: Sequence[int], frames: int, with_numpy: bool
) -> str:
    tag = renderer_name(ctx).split()[0]  # "llvmpipe", or the GPU's first word, on every line
    lines = [
        f"render benchmark on {describe(ctx)}",
        f"  CPU: {machine()}; median of {frames} frames, glFinish after each; plane, texel = pixel, 8-bit out",
        f"{'size':>6} {'lights':>6} {'PTM ms':>8} {'CBM ms':>8} {'CBM/PTM':>8} {'CBM fps':>8} "
        f"{'numpy PTM ms':>13} {'numpy CBM ms':>13}  renderer",
    ]
    views = {m: View(mode=Mode(m)) for m in ("ptm", "cbm")}
    with Renderer(ctx) as renderer:
        for size in sizes:
            model = synthetic_model(size)
            renderer.set_model(model)
            mesh = plane(size, size)
            renderer.set_mesh(mesh)
            camera = PlaneCamera(*mesh.extent())
            rings = {n: orbit_lights(DEFAULT_LIGHT, n, 0.3) for n in light_counts}
            gpu = {n: _frame_ms(renderer, rings[n], views, camera, (size, size), frames) for n in light_counts}
            for n in light_counts:  # numpy after the GPU frames of this size, so as not to disturb them
                cpu = " ".join(f"{_numpy_ms(model, m, rings[n]):13.0f}" if with_numpy else f"{'-':>13}" for m in views)
                g = gpu[n]
                lines.append(
                    f"{size:>6} {n:>6} {g['ptm']:8.1f} {g['cbm']:8.1f} {g['cbm'] / g['ptm']:8.2f} "
                    f"{1000.0 / g['cbm']:8.1f} {cpu}  {tag}"
                )
    return "\n".join(lines)
