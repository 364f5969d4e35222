"""Benchmarks (``cbm bench``): fit time against one pass over the loaded stack, and peak memory.

Benchmarks, not tests: they report numbers for the README, with the machine named.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time

import numba
import numpy as np

from cbm.fitting import colour
from cbm.fitting.io.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.pipeline import FitOptions, fit_capture


def machine() -> str:
    """One line naming the CPU and core count."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, numpy {np.__version__}, numba {numba.__version__}"


def synthetic_capture(size: int, n_lights: int, seed: int = 0) -> Capture:
    """An 8-bit sRGB capture of a bumpy Lambertian surface with shadows, built in memory."""
    rng = np.random.default_rng(seed)
    k = np.arange(n_lights) + 0.5
    elev = np.deg2rad(20 + 60 * (k / n_lights))
    azim = k * np.pi * (3 - np.sqrt(5))  # golden-angle spiral
    dirs = np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], axis=1)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    hx = np.cos(40 * xx) * np.sin(31 * yy)
    n = np.stack(
        [-0.4 * np.sin(40 * xx) * np.sin(31 * yy), 0.3 * np.cos(40 * xx) * np.cos(31 * yy), np.ones_like(xx)], -1
    )
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    albedo = 0.4 + 0.3 * rng.random((size, size, 3), dtype=np.float32)
    images = np.empty((n_lights, size, size, 3), np.uint8)
    for i, d in enumerate(dirs):
        shade = np.clip(n @ d.astype(np.float32), 0, None) * (hx > -0.8 + 0.5 * (1 - d[2]))
        images[i] = colour.to_uint8(albedo * shade[..., None] + 0.02)
    spec = CaptureSpec(
        source=__import__("pathlib").Path("<synthetic>"),
        lights=tuple(LightSpec(tuple(map(float, d)), None) for d in dirs),
    )
    return Capture(spec, images)


def _one_pass(capture: Capture) -> None:
    """Decode every tile to linear float and take its luminance: the floor any fit pays."""
    for t in capture.tiles():
        colour.grey(t.full)


def _separation_pass(capture: Capture) -> None:
    """The approximate separation alone, as the CBM fit runs it (built once, applied to the row
    bands the fit reads, the threshold subsample and then every band, on the same thread pool),
    with the decoding of those bands."""
    from cbm.fitting.models.cbm.fit import read_plan
    from cbm.fitting.numerics.parallel import ordered_map
    from cbm.fitting.separation import ApproximateSeparation

    approx = ApproximateSeparation(capture)
    bands, sampled = read_plan(capture)
    for _ in ordered_map(lambda band: approx.split(capture.tile(*band)), sampled + bands):
        pass


def _status_kb(field: str) -> int:
    """A memory figure of this process from /proc/self/status, kB (Linux)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(field + ":"))


def _peak_child(size: int, n_lights: int, model: str) -> None:
    """In a fresh interpreter: build the capture, reset the peak-RSS mark, fit ``model`` once and
    print the peak resident memory it added, MB.  Counts everything the fit holds (numpy, OpenCV,
    numba's arrays and its kernels' machine code), which tracemalloc does not see."""
    cap = synthetic_capture(size, n_lights)
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # VmHWM := VmRSS
    base = _status_kb("VmRSS")
    fit_capture(cap, FitOptions(models=(model,), progress=False))
    print((_status_kb("VmHWM") - base) / 1024.0)


def _fit_peak_mb(size: int, n_lights: int, model: str) -> float | None:
    """:func:`_peak_child` in a subprocess; None where /proc is not there to ask (not Linux)."""
    code = f"from cbm.fitting.bench import _peak_child; _peak_child({size}, {n_lights}, {model!r})"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    try:
        return float(run.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return None


#: the CBM fit after separation, against the PTM fit (with its normals): at most this many times
CBM_TARGET = 4.0


def fit_benchmark(size: int = 1024, n_lights: int = 30, repeat: int = 3, models=("ptm", "cbm")) -> str:
    """Fit time per model beside one pass over the stack, and the peak resident memory of each fit
    (:func:`_peak_child`).

    Each repeat runs every step once, one after the other, and each step reports its best time:
    on a shared machine whose speed drifts, interleaving keeps the ratios between steps fair.
    """
    cap = synthetic_capture(size, n_lights)
    steps = {"one pass (decode)": lambda: _one_pass(cap)}
    if "cbm" in models:
        steps["separation (approx.)"] = lambda: _separation_pass(cap)
    for m in models:
        opts = FitOptions(models=(m,), progress=False)
        steps[f"{m} fit"] = lambda opts=opts: fit_capture(cap, opts)
    best = dict.fromkeys(steps, np.inf)
    for fn in steps.values():  # once untimed: numba's kernels load (or compile) on first use
        fn()
    for _ in range(max(1, repeat)):
        for name, fn in steps.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    peaks = {f"{m} fit": _fit_peak_mb(size, n_lights, m) for m in models}
    one = best["one pass (decode)"]
    lines = [
        f"fit benchmark: {size}x{size} x {n_lights} lights, uint8 stack {cap.nbytes / 1e6:.0f} MB; {machine()}",
        f"{'step':<22} {'best s':>8} {'x pass':>8} {'peak MB':>9}",
    ]
    for name, sec in best.items():
        peak = f"{peaks[name]:9.0f}" if peaks.get(name) is not None else f"{'':>9}"
        lines.append(f"{name:<22} {sec:8.3f} {sec / one:8.2f} {peak}")
    if "cbm" in models:
        after = best["cbm fit"] - best["separation (approx.)"]
        lines.append(f"{'cbm fit - separation':<22} {after:8.3f} {after / one:8.2f} {'':>9}")
        if "ptm" in models:
            lines.append(
                f"cbm fit after separation = {after / best['ptm fit']:.2f}x the ptm fit "
                f"(target: at most {CBM_TARGET:g}x)"
            )
    lines.append(
        f"best of {max(1, repeat)} interleaved repeats; peak MB: the most resident memory a first fit in a "
        "fresh process adds to the loaded stack"
    )
    return "\n".join(lines)
