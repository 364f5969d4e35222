"""Evaluate every basis on SynthRTI sets: fit on Dome/ (49 lights), held-out PSNR on Test/ (20).

usage: python scripts/eval_synthrti.py SYNTHRTI_ROOT [--sets Single/Object2 Multi/Object1] [--json out.json]

SYNTHRTI_ROOT is a copy of the public SynthRTI benchmark (github Univr-RTI/SynthRTI; it has no
licence, so nothing of it is in this repository).  Each set ``<object>/materialN`` holds ``Dome/``
(photos + dirs.lp, fitted) and ``Test/`` (photos + dirs.lp, held out).  The development sets are
Single/Object2 (materials 1-8) and Multi/Object1 (materials 1-9); the other objects are held out
for evaluation and must not be used to tune anything.

For each set and basis (PTM, HSH of 9 and 16 terms, RBF, each fitted in linear radiance and in the
stored sRGB values; the CBM, its default variant and the thesis's), prints the mean over the
held-out photos of each photo's PSNR (8-bit RGB, as RTI papers report it) and the fit time; then
the mean over sets, how often HSH beats PTM, and on how many sets the default CBM beats the best of
HSH (9 or 16 terms) and RBF, each in its better space for that set.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import load_capture
from cbm.fitting.evaluation.heldout import evaluate_heldout
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models.settings import CBMOptions

DEV_SETS = ("Single/Object2", "Multi/Object1")
BASES = ("ptm", "hsh", "rbf")


def sets_under(root: Path, groups) -> list[Path]:
    out = []
    for g in groups:
        out += sorted((root / g).glob("material*"), key=lambda p: int(p.name.removeprefix("material")))
    return [s for s in out if (s / "Dome" / "dirs.lp").is_file() and (s / "Test" / "dirs.lp").is_file()]


def evaluate_set(folder: Path) -> dict:
    dome, test = load_capture(folder / "Dome" / "dirs.lp"), load_capture(folder / "Test" / "dirs.lp")
    row: dict = {}
    runs = [(m, s, {}) for s in ("linear", "display") for m in BASES]
    runs += [("hsh", s, {"hsh_terms": 16}) for s in ("linear", "display")]
    runs += [("cbm", None, {}), ("cbm", None, {"cbm": CBMOptions(variant="thesis")})]
    for m, space, extra in runs:
        t0 = time.perf_counter()
        model, _ = fit_capture(dome, FitOptions(models=(m,), space=space, progress=False, **extra))
        seconds = time.perf_counter() - t0
        result = evaluate_heldout(model, test)
        key = f"{m}{extra.get('hsh_terms', '')}/{space}" if space else "cbm thesis" if extra else "cbm"
        row[key] = {"psnr_mean": result.measures[m]["psnr_mean"], "psnr_pooled": result.overall[m].psnr,
                    "rmse": result.overall[m].rmse, "seconds": seconds}  # fmt: skip
    return row


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", type=Path)
    p.add_argument("--sets", nargs="+", default=list(DEV_SETS))
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    table = {}
    for folder in sets_under(a.root, a.sets):
        name = str(folder.relative_to(a.root))
        table[name] = evaluate_set(folder)
        cells = "  ".join(f"{k} {v['psnr_mean']:.2f}" for k, v in table[name].items())
        print(f"{name}: {cells}", flush=True)
    keys = list(next(iter(table.values())))
    print("mean over sets: " + "  ".join(f"{k} {np.mean([r[k]['psnr_mean'] for r in table.values()]):.2f}"
                                         for k in keys))  # fmt: skip
    for space in ("linear", "display"):
        wins = sum(r[f"hsh/{space}"]["psnr_mean"] > r[f"ptm/{space}"]["psnr_mean"] for r in table.values())
        print(f"HSH beats PTM ({space}) on {wins} of {len(table)} sets")
    rivals = [k for k in keys if k.startswith(("hsh", "rbf"))]
    best = {n: max(r[k]["psnr_mean"] for k in rivals) for n, r in table.items()}
    wins = [n for n, r in table.items() if r["cbm"]["psnr_mean"] > best[n]]
    print(
        f"CBM beats the best of HSH (9, 16 terms) and RBF, each in its better space, on {len(wins)} of "
        f"{len(table)} sets; mean {np.mean([r['cbm']['psnr_mean'] for r in table.values()]):.2f} against the "
        f"per-set best's {np.mean(list(best.values())):.2f}"
    )
    if a.json:
        a.json.write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
