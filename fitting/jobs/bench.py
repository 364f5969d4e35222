"""Benchmarks (``cbm bench``): fit time against one pass over the loaded stack, and peak memory.

Benchmarks, not tests: they report numbers for the README, with the machine named.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

from cbm.fitting.capture.capture import Capture, CaptureSpec, LightSpec
from cbm.fitting.capture.files import lp_text
from cbm.fitting.core import colour
from cbm.fitting.core.atomic import output_bytes, write_text
from cbm.fitting.core.errors import CbmError
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models.settings import CBM_VARIANTS, CBMOptions


def machine() -> str:
    """One line naming the CPU and core count."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, numpy {np.__version__}, numba {numba.__version__}"


def synthetic_directions(n_lights: int) -> np.ndarray:
    """(N, 3) light directions of the synthetic captures: a golden-angle spiral, 20-80 degrees up."""
    k = np.arange(n_lights) + 0.5
    elev = np.deg2rad(20 + 60 * (k / n_lights))
    azim = k * np.pi * (3 - np.sqrt(5))
    return np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], axis=1)


def synthetic_photos(size: int, n_lights: int, seed: int = 0, rows: int = 512):
    """The 8-bit sRGB photos (size, size, 3) of a bumpy Lambertian surface with shadows, one light
    at a time, built in row bands of ``rows`` (a 6000x6000 photo never holds its float32 shading)."""
    rng = np.random.default_rng(seed)
    albedo = 0.4 + 0.3 * rng.random((size, size, 3), dtype=np.float32)
    for d in synthetic_directions(n_lights).astype(np.float32):
        img = np.empty((size, size, 3), np.uint8)
        for r0 in range(0, size, rows):
            r1 = min(r0 + rows, size)
            yy, xx = np.mgrid[r0:r1, 0:size].astype(np.float32) / size
            hx = np.cos(40 * xx) * np.sin(31 * yy)
            n = np.stack(
                [-0.4 * np.sin(40 * xx) * np.sin(31 * yy), 0.3 * np.cos(40 * xx) * np.cos(31 * yy), np.ones_like(xx)],
                -1,
            )
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
            shade = np.clip(n @ d, 0, None) * (hx > -0.8 + 0.5 * (1 - d[2]))
            img[r0:r1] = colour.to_uint8(albedo[r0:r1] * shade[..., None] + 0.02)
        yield img


def synthetic_capture(size: int, n_lights: int, seed: int = 0) -> Capture:
    """:func:`synthetic_photos` as a capture in memory."""
    images = np.stack(list(synthetic_photos(size, n_lights, seed)))
    spec = CaptureSpec(
        source=Path("<synthetic>"),
        lights=tuple(LightSpec(tuple(map(float, d)), None) for d in synthetic_directions(n_lights)),
    )
    return Capture(spec, images)


def write_synthetic_capture(folder: Path, size: int, n_lights: int, seed: int = 0, quality: int = 90) -> Path:
    """:func:`synthetic_photos` as JPEG files (quality ``quality``) and their ``dirs.lp`` in ``folder``,
    as a camera would leave them; returns the .lp.  Photos already there (a kept folder) are reused."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    lp = folder / "dirs.lp"
    names = [f"photo{i:03d}.jpg" for i in range(n_lights)]
    text = lp_text(names, synthetic_directions(n_lights))
    if lp.exists() and lp.read_text() == text and all((folder / n).exists() for n in names):
        return lp
    for name, img in zip(names, synthetic_photos(size, n_lights, seed)):
        ok, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
        buf.tofile(folder / name)
    write_text(lp, text)
    return lp


def _one_pass(capture: Capture) -> None:
    """Decode every tile to linear float and take its luminance: the floor any fit pays."""
    for t in capture.tiles():
        colour.grey(t.full)


def _separation_pass(capture: Capture) -> None:
    """The approximate separation alone, as the CBM fit runs it (built once, applied to the row
    bands the fit reads, the threshold subsample and then every band, on the same thread pool),
    with the decoding of those bands."""
    from cbm.fitting.capture.separation import ApproximateSeparation
    from cbm.fitting.models.cbm.fit import read_plan
    from cbm.fitting.numerics.parallel import ordered_map

    approx = ApproximateSeparation(capture)
    bands, sampled = read_plan(capture)
    for _ in ordered_map(lambda band: approx.split(capture.tile(*band)), sampled + bands):
        pass


def _status_kb(field: str) -> int:
    """A memory figure of this process from /proc/self/status, kB (Linux)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(field + ":"))


def _peak_child(size: int, n_lights: int, model: str, variant: str = CBM_VARIANTS[0]) -> None:
    """In a fresh interpreter: build the capture, reset the peak-RSS mark, fit ``model`` once and
    print the peak resident memory it added, MB.  Counts everything the fit holds (numpy, OpenCV,
    numba's arrays and its kernels' machine code), which tracemalloc does not see."""
    cap = synthetic_capture(size, n_lights)
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # VmHWM := VmRSS
    base = _status_kb("VmRSS")
    fit_capture(cap, _fit_options(model, variant))
    print((_status_kb("VmHWM") - base) / 1024.0)


def _fit_options(model: str, variant: str = CBM_VARIANTS[0]) -> FitOptions:
    return FitOptions(models=(model,), progress=False, cbm=CBMOptions(variant=variant))


def _fit_peak_mb(size: int, n_lights: int, model: str, variant: str = CBM_VARIANTS[0]) -> float | None:
    """:func:`_peak_child` in a subprocess; None where /proc is not there to ask (not Linux)."""
    code = f"from cbm.fitting.jobs.bench import _peak_child; _peak_child({size}, {n_lights}, {model!r}, {variant!r})"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    try:
        return float(run.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return None


#: the CBM fit against the PTM fit (with its normals): at most this many times (the default
#: variant; the thesis's after its separation: THESIS_TARGET)
CBM_TARGET = 3.0
THESIS_TARGET = 4.0


def fit_benchmark(size: int = 1024, n_lights: int = 30, repeat: int = 3, models=("ptm", "cbm")) -> str:
    """Fit time per model beside one pass over the stack, and the peak resident memory of each fit
    (:func:`_peak_child`); with the CBM, its thesis variant too, and the separation that variant runs.

    Each repeat runs every step once, one after the other, and each step reports its best time:
    on a shared machine whose speed drifts, interleaving keeps the ratios between steps fair.
    """
    cap = synthetic_capture(size, n_lights)
    steps = {"one pass (decode)": lambda: _one_pass(cap)}
    fits = {f"{m} fit": (m, CBM_VARIANTS[0]) for m in models}
    if "cbm" in models:
        steps["separation (approx.)"] = lambda: _separation_pass(cap)
        fits["cbm thesis fit"] = ("cbm", "thesis")
    for name, (m, variant) in fits.items():
        opts = _fit_options(m, variant)
        steps[name] = lambda opts=opts: fit_capture(cap, opts)
    best = dict.fromkeys(steps, np.inf)
    cores = dict.fromkeys(steps, 0.0)  # CPU time over wall of the best run: the cores kept busy
    for fn in steps.values():  # once untimed: numba's kernels load (or compile) on first use
        fn()
    for _ in range(max(1, repeat)):
        for name, fn in steps.items():
            t0, c0 = time.perf_counter(), os.times()
            fn()
            wall, c1 = time.perf_counter() - t0, os.times()
            if wall < best[name]:
                best[name] = wall
                cores[name] = (c1.user - c0.user + c1.system - c0.system) / max(wall, 1e-9)
    peaks = {name: _fit_peak_mb(size, n_lights, m, variant) for name, (m, variant) in fits.items()}
    one = best["one pass (decode)"]
    lines = [
        f"fit benchmark: {size}x{size} x {n_lights} lights, uint8 stack {cap.nbytes / 1e6:.0f} MB; {machine()}",
        f"{'step':<22} {'best s':>8} {'x pass':>8} {'CPU cores':>10} {'peak MB':>9}",
    ]
    for name, sec in best.items():
        peak = f"{peaks[name]:9.0f}" if peaks.get(name) is not None else f"{'':>9}"
        lines.append(f"{name:<22} {sec:8.3f} {sec / one:8.2f} {cores[name]:10.2f} {peak}")
    if "cbm" in models:
        after = best["cbm thesis fit"] - best["separation (approx.)"]
        lines.append(f"{'thesis - separation':<22} {after:8.3f} {after / one:8.2f} {'':>10} {'':>9}")
        if "ptm" in models:
            ptm_s = best["ptm fit"]
            lines.append(f"cbm fit = {best['cbm fit'] / ptm_s:.2f}x the ptm fit (target: at most {CBM_TARGET:g}x)")
            lines.append(
                f"cbm thesis fit after separation = {after / ptm_s:.2f}x the ptm fit "
                f"(target: at most {THESIS_TARGET:g}x)"
            )
    lines.append(
        f"best of {max(1, repeat)} interleaved repeats; CPU cores: user + system time over wall of that run; "
        "peak MB: the most resident memory a first fit in a fresh process adds to the loaded stack"
    )
    return "\n".join(lines)


class MemoryCgroup:
    """A memory cgroup of ``limit`` bytes for benchmark runs (Linux, root): a process started with
    :meth:`enter` as its ``preexec_fn`` is killed by the kernel if it holds more (page cache is
    reclaimed first).  cgroup v2 (memory.max) or v1 (memory.limit_in_bytes)."""

    ROOTS = (("/sys/fs/cgroup", "memory.max"), ("/sys/fs/cgroup/memory", "memory.limit_in_bytes"))

    def __init__(self, limit: int):
        for root, knob in self.ROOTS:
            if os.path.exists(os.path.join(root, knob)) or os.path.exists(os.path.join(root, "cgroup.subtree_control")):
                path = os.path.join(root, f"cbm-bench-{os.getpid()}")
                try:
                    os.makedirs(path, exist_ok=True)
                    with open(os.path.join(path, knob), "w") as f:
                        f.write(str(int(limit)))
                except OSError:
                    continue
                self.path, self.limit = path, limit
                return
        raise CbmError("--memory-limit needs a writable cgroup memory controller (Linux, run as root)")

    def enter(self) -> None:
        with open(os.path.join(self.path, "cgroup.procs"), "w") as f:
            f.write(str(os.getpid()))

    def close(self) -> None:
        try:
            os.rmdir(self.path)
        except OSError:
            pass


#: runs argv[2:] in a child of its own and writes the child's peak RSS (kB), user and system seconds
#: to argv[1]: a command forked straight from the benchmark would count the benchmark's own pages,
#: which the fork copies before the exec, as its peak (the kernel keeps the larger), so it is forked
#: from this small process instead, whose pages are what that floor is then
_MEASURE = (
    "import os, sys\n"
    "pid = os.fork()\n"
    "if pid == 0:\n"
    "    try:\n"
    "        os.execvp(sys.argv[2], sys.argv[2:])\n"
    "    except OSError as e:\n"
    "        print(f'{sys.argv[2]}: {e.strerror}', file=sys.stderr)\n"
    "        os._exit(127)\n"
    "_, status, u = os.wait4(pid, 0)\n"
    "open(sys.argv[1], 'w').write(f'{u.ru_maxrss} {u.ru_utime} {u.ru_stime}')\n"
    "sys.exit(os.waitstatus_to_exitcode(status))\n"
)


def _timed_process(cmd: list[str], cgroup: MemoryCgroup | None = None) -> tuple[float, float, float, str]:
    """Run ``cmd`` (in ``cgroup`` if given); its wall seconds, peak resident memory (MB), CPU use (user
    + system over wall, 1.0 = one core busy) and its output's tail.  A failing command is a CbmError
    with that tail."""
    import tempfile

    with tempfile.NamedTemporaryFile(prefix="cbm-bench-usage-", suffix=".txt") as usage:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-S", "-c", _MEASURE, usage.name, *cmd],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            preexec_fn=cgroup.enter if cgroup else None,
        )
        out = proc.stdout.read().decode(errors="replace")
        proc.wait()
        wall = time.perf_counter() - t0
        tail = "\n".join(out.strip().splitlines()[-3:])
        if proc.returncode != 0:
            raise CbmError(f"{' '.join(cmd)} failed ({proc.returncode}): {tail}")
        maxrss, utime, stime = (float(v) for v in Path(usage.name).read_text().split())
    return wall, maxrss / 1024.0, (utime + stime) / wall, tail


def process_benchmark(
    size: int,
    n_lights: int,
    model_sets: list[str],
    repeat: int = 3,
    folder: Path | None = None,
    fit_args=(),
    memory_limit: int | None = None,
    compare: tuple[str, ...] = (),
) -> str:
    """Whole ``cbm fit`` processes, as a user runs them (start-up, JPEG decode and the model file's
    writing included), on :func:`write_synthetic_capture` JPEGs: per model set (``"ptm"``,
    ``"ptm,cbm"``) the best and the median wall time of ``repeat`` interleaved runs, the most
    resident memory and CPU use of any run, and the model file's size.  ``folder`` keeps the photos
    (reused next time); ``fit_args`` go to every ``cbm fit``; ``memory_limit`` (bytes) runs each in a
    memory cgroup of that size and tells the fit (``--memory``).  ``compare``: other tools' commands
    (:func:`compare_command`) run interleaved with cbm's on the same photos, measured alike (their
    output's size: the file or folder they write), each model set's median wall over theirs."""
    cgroup = MemoryCgroup(memory_limit) if memory_limit else None
    if memory_limit:
        fit_args = (*fit_args, "--memory", str(memory_limit))
    try:
        return _process_runs(size, n_lights, model_sets, repeat, folder, fit_args, cgroup, compare)
    finally:
        if cgroup is not None:
            cgroup.close()


def compare_command(template: str, lp: Path, out: Path) -> list[str]:
    """Another tool's command line from ``template``: ``{lp}`` the capture's ``dirs.lp``, ``{dir}``
    its folder of photos, ``{out}`` where it writes (a file or a folder; gone before each run), e.g.
    ``relight-cli -b lptm -p 9 {dir} {out}``.  A template naming no ``{out}`` is refused: its
    output could not be measured."""
    import shlex

    if "{out}" not in template:
        raise CbmError(
            f"--compare {template!r}: say where the command writes with {{out}}, e.g. 'tool {{dir}} {{out}}'"
        )
    try:
        words = shlex.split(template)
    except ValueError as exc:
        raise CbmError(f"--compare {template!r}: {exc}") from None
    return [w.replace("{lp}", str(lp)).replace("{dir}", str(lp.parent)).replace("{out}", str(out)) for w in words]


def _process_runs(size, n_lights, model_sets, repeat, folder, fit_args, cgroup, compare=()) -> str:
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(prefix="cbm-bench-") as tmp:
        lp = write_synthetic_capture(folder or Path(tmp) / "capture", size, n_lights)
        stack_mb = size * size * 3 * n_lights / 1e6
        commands: dict[str, tuple[list[str], Path]] = {}
        for m in model_sets:
            out = Path(tmp) / f"{m.replace(',', '+')}.exr"
            commands[m] = ([sys.executable, "-m", "cbm", "fit", str(lp), "--models", m, "-o", str(out), *fit_args], out)
        for k, template in enumerate(compare):
            out = Path(tmp) / f"compared{k}"
            cmd = compare_command(template, lp, out)
            commands[f"{Path(cmd[0]).name} ({k + 1})" if len(compare) > 1 else Path(cmd[0]).name] = (cmd, out)
        runs: dict[str, list[tuple[float, float, float]]] = {name: [] for name in commands}
        sizes = {}
        for _ in range(max(1, repeat)):
            for name, (cmd, out) in commands.items():
                if out.is_dir():
                    shutil.rmtree(out)
                elif out.exists():
                    out.unlink()
                runs[name].append(_timed_process(cmd, cgroup if name in model_sets else None)[:3])
                sizes[name] = output_bytes(out) / 1e6
    lines = [
        f"process benchmark: cbm fit of {size}x{size} x {n_lights} JPEG photos (8-bit stack {stack_mb:.0f} MB); "
        f"{machine()}",
        f"{'run':<14} {'best s':>8} {'median s':>9} {'peak MB':>9} {'CPU cores':>10} {'output MB':>10}",
    ]
    medians = {name: float(np.median([x[0] for x in r])) for name, r in runs.items()}
    for name, r in runs.items():
        wall, peak, cpu = min(x[0] for x in r), max(x[1] for x in r), max(x[2] for x in r)
        lines.append(f"{name:<14} {wall:8.2f} {medians[name]:9.2f} {peak:9.0f} {cpu:10.2f} {sizes[name]:10.1f}")
    others = [name for name in runs if name not in model_sets]
    for m in model_sets:
        for o in others:
            ratio, files = medians[m] / medians[o], sizes[m] / max(sizes[o], 1e-9)
            lines.append(f"cbm fit --models {m} / {o}: {ratio:.2f}x the wall time (medians), {files:.2f}x the output")
    extra = f", fit options {' '.join(fit_args)}" if fit_args else ""
    if cgroup is not None:
        extra += f", each cbm fit in a memory cgroup of {cgroup.limit / 1e9:.1f} GB"
    if others:
        extra += "; compared: " + "; ".join(" ".join(commands[o][0]) for o in others)
    lines.append(
        f"{max(1, repeat)} interleaved runs, whole processes{extra}; peak MB and CPU cores (user + system time over "
        "wall) the most of any run"
    )
    return "\n".join(lines)


def write_synthetic_hsh_folder(folder: Path, width: int, height: int, seed: int = 0) -> Path:
    """A relight web folder of a display-space 9-term HSH, ``width`` x ``height``, its planes smooth
    waves and noise as a real surface's are neither (JPEG planes cost what real ones cost), written
    through an HSH ``.rti`` as ``cbm export --format relight`` writes it.  Returns the folder."""
    from cbm.fitting.formats.relight.display_relight import export_relight
    from cbm.fitting.formats.relight.relight import write_relight
    from cbm.fitting.formats.rti.display_rti import read_rti_model
    from cbm.fitting.formats.rti.rtifile import RTIFile, write_rti

    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    codes = np.empty((height, width, 3, 9), np.uint8)
    for t in range(9):
        for c in range(3):
            wave = 0.5 + 0.3 * np.sin(x / (40 + 7 * t) + c) * np.cos(y / (55 + 5 * t))
            codes[..., c, t] = np.clip((wave + rng.normal(0.0, 0.05, wave.shape)) * 255, 0, 255)
    scale = np.array([1.0] + [0.6] * 3 + [0.3] * 5, np.float32)
    bias = np.array([0.0] + [-0.3] * 3 + [-0.15] * 5, np.float32)
    rti = folder.with_suffix(".rti")
    write_rti(rti, RTIFile(codes, scale, bias))
    write_relight(folder, export_relight(read_rti_model(rti), "hsh")[0])
    return folder


#: the formats ``cbm bench --export`` writes, the copy first (its time is the others' yardstick)
EXPORT_FORMATS = (".rti", ".ptm")


def export_benchmark(width: int, height: int, repeat: int = 3) -> str:
    """Whole ``cbm export`` processes from a display-space HSH relight folder
    (:func:`write_synthetic_hsh_folder`) to an HSH ``.rti`` (a copy of its coefficients) and to an
    LRGB ``.ptm`` (a display-space PTM fitted to its renders at 64 lights), interleaved: each one's
    median wall time of ``repeat`` runs and its ratio to the ``.rti``'s."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="cbm-bench-") as tmp:
        source = write_synthetic_hsh_folder(Path(tmp) / "hsh", width, height)
        runs: dict[str, list[float]] = {s: [] for s in EXPORT_FORMATS}
        for _ in range(max(1, repeat)):
            for suffix in EXPORT_FORMATS:
                cmd = [sys.executable, "-m", "cbm", "export", str(source), "-o", str(Path(tmp) / f"out{suffix}")]
                runs[suffix].append(_timed_process([*cmd, "--force"])[0])
    medians = {s: float(np.median(r)) for s, r in runs.items()}
    lines = [f"export benchmark: cbm export of a {width}x{height} display-space HSH relight folder; {machine()}"]
    lines.append(f"{'to':<6} {'median s':>9} {'x .rti':>7}")
    for suffix, t in medians.items():
        lines.append(f"{suffix:<6} {t:9.2f} {t / medians['.rti']:7.2f}")
    lines.append(f"median wall of {max(1, repeat)} interleaved runs, whole processes")
    return "\n".join(lines)
