"""A mutation fuzzer over every reader: valid files made here, mutated, read back.

A development tool, not installed with the package.  ``python scripts/fuzz.py --cases 30000
--seed 0`` (``make fuzz``) writes valid seeds of every kind (an .lp and a capture.json capture,
PNG/JPEG/TIFF/EXR photos, a model EXR, an HP .ptm raw and JPEG-compressed, an HSH .rti, a relight
folder), then mutates one of them per case (byte flips, truncation, inserted garbage, repeated
chunks; for text formats also numbers made huge, negative, non-finite or strings, values of the
wrong type, deep nesting) and reads it the way the commands do.  The contract: only
:class:`~cbm.fitting.core.errors.CbmError` escapes, within a time limit and a memory limit, and a valid
seed is still accepted.  Prints a table of cases, clean errors and failures by kind; exit 1 if
anything failed.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: seconds one case may take before it counts as a hang
CASE_SECONDS = 20
#: the most resident memory the whole campaign may reach (MB): no case decodes a bomb
MEMORY_LIMIT_MB = 1500


class Hang(Exception):
    """A case ran past :data:`CASE_SECONDS`."""


def _alarm(signum, frame):
    raise Hang()


# --------------------------------------------------------------------------------------------------
# valid seeds


def make_seeds(root: Path) -> dict[str, Path]:
    """Write one valid input of every kind under ``root``; returns kind -> path."""
    from cbm.fitting.core.images import write_exr_rgb, write_png
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.formats.ptm.display_ptm import export_ptm
    from cbm.fitting.formats.ptm.ptm_jpeg import write_ptm_jpeg
    from cbm.fitting.formats.ptm.ptmfile import write_ptm
    from cbm.fitting.formats.relight.display_relight import export_relight
    from cbm.fitting.formats.relight.relight import write_relight
    from cbm.fitting.formats.rti.display_rti import export_rti
    from cbm.fitting.formats.rti.rtifile import write_rti
    from cbm.fitting.jobs.pipeline import FitOptions, fit_capture

    rng = np.random.default_rng(0)
    cap = root / "cap"
    cap.mkdir(parents=True)
    n = 10
    k = np.arange(n) + 0.5
    r = 0.9 * np.sqrt(k / n)
    t = k * np.pi * (3 - np.sqrt(5))
    dirs = np.stack([r * np.cos(t), r * np.sin(t), np.sqrt(1 - r * r)], 1)
    lines = [str(n)]
    for i, d in enumerate(dirs):
        shade = np.clip(0.3 + 0.6 * d[2] + rng.normal(0, 0.02, (12, 12, 1)), 0, 1)
        write_png(cap / f"p{i:02d}.png", np.round(shade * np.array([220, 180, 140])).astype(np.uint8))
        lines.append(f"p{i:02d}.png {d[0]:.6f} {d[1]:.6f} {d[2]:.6f}")
    (cap / "dirs.lp").write_text("\n".join(lines) + "\n")
    manifest = {
        "format": "cbm-capture",
        "version": 1,
        "color_space": "srgb",
        "pattern": {"lit_fraction": 0.5, "black_level": 0.0},
        "lights": [{"direction": list(map(float, d)), "image": f"p{i:02d}.png"} for i, d in enumerate(dirs)],
    }
    (cap / "capture.json").write_text(json.dumps(manifest, indent=1))
    from cbm.fitting.capture.load import load_capture

    capture = load_capture(cap / "dirs.lp", progress=False)
    model, _ = fit_capture(capture, FitOptions(models=("ptm", "hsh", "cbm"), progress=False))
    seeds = {"lp": cap / "dirs.lp", "manifest": cap / "capture.json", "png": cap / "p00.png"}
    write_model(root / "model.exr", model)
    seeds["model"] = root / "model.exr"
    img = np.asarray(rng.uniform(0, 1, (12, 12, 3)), np.float32)
    from PIL import Image

    Image.fromarray(np.round(img * 255).astype(np.uint8)).save(root / "photo.jpg", quality=90)
    Image.fromarray(np.round(img * 255).astype(np.uint8)).save(root / "photo.tif")
    write_exr_rgb(root / "photo.exr", img)
    seeds.update(jpeg=root / "photo.jpg", tiff=root / "photo.tif", exr=root / "photo.exr")
    ptm, _ = export_ptm(model)
    write_ptm(root / "m.ptm", ptm)
    write_ptm_jpeg(root / "mj.ptm", ptm)
    rti, _ = export_rti(model, 9, "hsh")
    write_rti(root / "m.rti", rti)
    rf, _ = export_relight(model, "hsh")
    write_relight(root / "web", rf)
    meta = root / "meta"
    meta.mkdir()
    shutil.copy(root / "model.exr", meta / "model.exr")
    seeds["model_meta"] = meta / "model.exr"
    seeds.update(ptm=root / "m.ptm", ptm_jpeg=root / "mj.ptm", rti=root / "m.rti", relight=root / "web" / "info.json")
    return seeds


# --------------------------------------------------------------------------------------------------
# mutations

WEIRD = ["1e400", "-1e308", "1e308", "nan", "NaN", "inf", "-inf", "0", "-0", "1e-320", "999999999999",
         "9" * 5000, "\"x\"", "null", "true", "[]", "{}", "[1,2]", "[null]", "\"" + "a" * 300 + "\""]  # fmt: skip


def mutate_bytes(data: bytes, rnd: random.Random) -> bytes:
    b = bytearray(data)
    op = rnd.randrange(6)
    if op == 0 and b:  # flip bytes
        for _ in range(rnd.randint(1, 8)):
            b[rnd.randrange(len(b))] = rnd.randrange(256)
    elif op == 1:  # truncate
        b = b[: rnd.randrange(len(b) + 1)]
    elif op == 2:  # insert garbage
        at = rnd.randrange(len(b) + 1)
        b[at:at] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 64)))
    elif op == 3 and b:  # repeat a chunk
        i = rnd.randrange(len(b))
        j = min(len(b), i + rnd.randint(1, 256))
        b[j:j] = b[i:j] * rnd.randint(1, 4)
    elif op == 4 and b:  # a run of 0xff or 0x00 (huge sizes in binary headers)
        i = rnd.randrange(len(b))
        b[i : i + 4] = bytes([rnd.choice((0, 255))]) * 4
    else:  # swap two chunks
        if len(b) > 8:
            i, j = sorted(rnd.sample(range(len(b)), 2))
            b = b[:i] + b[j:] + b[i:j]
    return bytes(b)


def mutate_text(text: str, rnd: random.Random) -> str:
    op = rnd.randrange(5)
    tokens = text.split(" ")
    if op == 0:  # a number or word replaced by something strange
        numeric = [i for i, tok in enumerate(tokens) if any(ch.isdigit() for ch in tok)]
        if numeric:
            i = rnd.choice(numeric)
            tail = tokens[i][len(tokens[i].rstrip(",]}\n")) :]
            tokens[i] = rnd.choice(WEIRD) + tail
        return " ".join(tokens)
    if op == 1:  # deep nesting
        depth = rnd.choice((100, 10_000, 100_000))
        return text.replace("[", "[" * depth, 1) + "]" * depth
    if op == 2:  # a quoted value replaced
        parts = text.split('"')
        if len(parts) > 3:
            i = rnd.randrange(1, len(parts) - 1, 2)
            parts[i] = rnd.choice(["image", "x" * 300, "../" * 50 + "a.png", "p00.png\x00", "5", ""])
        return '"'.join(parts)
    if op == 3:  # a line duplicated or dropped
        lines = text.splitlines()
        if lines:
            i = rnd.randrange(len(lines))
            lines.insert(i, lines[i]) if rnd.random() < 0.5 else lines.pop(i)
        return "\n".join(lines) + "\n"
    return mutate_bytes(text.encode(), rnd).decode("utf-8", "replace")


def _mutate_model_meta(path: Path, rnd: random.Random) -> None:
    """Rewrite the model file at ``path`` with its ``cbm`` metadata attribute mutated as text."""
    import numpy as np

    from cbm.fitting.formats.exr.modelfile import META_ATTRIBUTE
    from cbm.fitting.formats.exr.tiled import TiledReader, write_tiled

    with TiledReader(path) as reader:
        channels, text = reader.channels(), reader.attribute(META_ATTRIBUTE)
    write_tiled(path, channels, {META_ATTRIBUTE: mutate_text(text, rnd)}, dict.fromkeys(channels, np.float32))


# --------------------------------------------------------------------------------------------------
# readers, as the commands use them


def _reader(kind: str) -> Callable[[Path], object]:
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.core.images import read_image

    if kind in ("lp", "manifest"):
        return lambda p: load_capture(p, progress=False).tile(0, 1)
    if kind in ("png", "jpeg", "tiff", "exr"):
        return read_image
    if kind == "relight":
        return lambda p: use_model(p.parent)
    return use_model


def use_model(path: Path) -> None:
    """What the commands do with a model file: describe it (``cbm info``) and render each of its
    models at a light (numpy)."""
    import contextlib
    import io

    from cbm.cli.capture import run_info
    from cbm.fitting.core.lights import make_light
    from cbm.fitting.formats.loader import load_any_model
    from cbm.fitting.models.reference import render

    with contextlib.redirect_stdout(io.StringIO()):
        run_info(argparse.Namespace(model_file=path, json=False))
    model = load_any_model(path)
    for m in model.models:
        render(model, m, [make_light((0.3, 0.2, 0.93))])


TEXT_KINDS = ("lp", "manifest", "relight")


def _reset_peak() -> None:
    """Start the process's peak resident memory afresh (Linux: VmHWM), so that the campaign's peak
    is its own and not that of whatever the process did before (a test suite's other tests)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass  # elsewhere the peak counts from the process's start


def _peak_mb() -> float:
    """Peak resident memory since :func:`_reset_peak` (VmHWM), or of the whole process (ru_maxrss)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(cases: int, seed: int, root: Path, out=sys.stdout) -> dict:
    """Fuzz ``cases`` cases; returns {kind: Counter(cases, clean, failed)} and prints failures."""
    from cbm.fitting.core.errors import CbmError

    _reset_peak()
    seeds = make_seeds(root / "seeds")
    rnd = random.Random(seed)
    table: dict[str, Counter] = defaultdict(Counter)
    failures: dict[tuple[str, str], str] = {}
    kinds = sorted(seeds)
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for kind in kinds:  # the valid seeds are accepted
            _reader(kind)(seeds[kind])
        for case in range(cases):
            kind = kinds[case % len(kinds)]
            src = seeds[kind]
            work = root / f"case{case % 4}"
            if work.exists():
                shutil.rmtree(work)
            shutil.copytree(src.parent, work)
            target = work / src.name
            if kind in ("relight", "lp", "manifest") and rnd.random() < 0.3:  # a plane or a photo of it
                others = sorted(p for p in work.iterdir() if p.suffix in (".jpg", ".png"))
                target = rnd.choice(others) if others else target
            if kind == "model_meta":  # the model file's JSON metadata, rewritten mutated
                _mutate_model_meta(target, rnd)
            elif kind in TEXT_KINDS and target.suffix in (".lp", ".json") and rnd.random() < 0.7:
                target.write_text(mutate_text(target.read_text(), rnd), encoding="utf-8", errors="surrogateescape")
            else:
                target.write_bytes(mutate_bytes(target.read_bytes(), rnd))
            table[kind]["cases"] += 1
            signal.alarm(CASE_SECONDS)
            try:
                _reader(kind)(target)
                table[kind]["accepted"] += 1
            except CbmError as exc:
                msg = str(exc)
                if "\n" in msg or not msg:
                    raise AssertionError(f"a CbmError of {len(msg.splitlines())} lines") from None
                table[kind]["clean"] += 1
            except Exception as exc:  # noqa: BLE001  (what the fuzzer is for)
                table[kind]["failed"] += 1
                tb = traceback.extract_tb(exc.__traceback__)[-1]
                key = (type(exc).__name__, f"{Path(tb.filename).name}:{tb.lineno}")
                failures.setdefault(key, f"{kind} case {case}: {type(exc).__name__}: {str(exc)[:160]}")
            finally:
                signal.alarm(0)
    finally:
        signal.signal(signal.SIGALRM, old)
    print(f"{'kind':<10} {'cases':>7} {'accepted':>9} {'clean':>7} {'failed':>7}", file=out)
    for kind in kinds:
        c = table[kind]
        print(f"{kind:<10} {c['cases']:>7} {c['accepted']:>9} {c['clean']:>7} {c['failed']:>7}", file=out)
    total = sum(table.values(), Counter())
    print(f"{'all':<10} {total['cases']:>7} {total['accepted']:>9} {total['clean']:>7} {total['failed']:>7}", file=out)
    peak = _peak_mb()
    print(f"peak resident memory {peak:.0f} MB (limit {MEMORY_LIMIT_MB})", file=out)
    if peak > MEMORY_LIMIT_MB:
        failures[("memory", "campaign")] = f"peak resident memory {peak:.0f} MB over {MEMORY_LIMIT_MB} MB"
    for (name, where), example in sorted(failures.items()):
        print(f"  {name} at {where}: {example}", file=out)
    return {"table": table, "failures": failures, "peak_mb": peak}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python scripts/fuzz.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--cases", type=int, default=30_000)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cbm-fuzz-") as tmp:
        result = run(a.cases, a.seed, Path(tmp))
    print(f"{a.cases} cases, seed {a.seed}, {time.perf_counter() - t0:.0f} s")
    return 1 if result["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
