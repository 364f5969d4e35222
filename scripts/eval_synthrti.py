"""Evaluate every basis on SynthRTI sets: fit on Dome/ (49 lights), held-out PSNR on Test/ (20).

usage: python scripts/eval_synthrti.py SYNTHRTI_ROOT [--sets Single/Object2 Multi/Object1]
                                       [--protocol dome|raking] [--json out.json] [--figure SET OUT.png]

SYNTHRTI_ROOT is a copy of the public SynthRTI benchmark (github Univr-RTI/SynthRTI; it has no
licence, so nothing of it is in this repository).  Each set ``<object>/materialN`` holds ``Dome/``
(photos + dirs.lp, fitted) and ``Test/`` (photos + dirs.lp, held out).  The development sets are
Single/Object2 (materials 1-8) and Multi/Object1 (materials 1-9); the other objects are held out
for evaluation and must not be used to tune anything.

For each set and basis (PTM, HSH of 9 and 16 terms, RBF, each fitted in linear radiance and in the
stored sRGB values, and PTM, HSH and RBF in the space ``cbm fit`` chooses; the CBM, its default
variant and the thesis's), prints the mean over the held-out photos of each photo's PSNR (8-bit
RGB, as RTI papers report it) and the fit time; then the mean over sets, how often HSH beats PTM,
how often the chosen space is the better one, and on how many sets the default CBM beats the best of
HSH (9 or 16 terms) and RBF, each in its better space for that set.

``--protocol raking`` asks for light where no photo was: the fit sees only Dome's lights at 30
degrees of elevation and above (31 of its 49: the rings at 30, 50, 70 and 90), the held-out photos
are Test's at 20 degrees (8), below the lowest light fitted; the summary then counts the sets on
which the default CBM beats every other fit.

``--figure SET OUT.png`` draws set SET's first held-out photo under the protocol beside the HSH
(in the space ``cbm fit`` chooses) and the default CBM fitted to its fit lights, and stops (the
picture holds SynthRTI's photo: keep it out of the repository).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import load_capture
from cbm.fitting.core.lights import azimuth_elevation
from cbm.fitting.evaluation.heldout import evaluate_heldout, light_subset
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models.settings import CBMOptions

DEV_SETS = ("Single/Object2", "Multi/Object1")
BASES = ("ptm", "hsh", "rbf")
#: the raking protocol: Dome's lights fitted from this elevation up, Test's held out at this one (degrees)
RAKING_FIT_FROM = 30.0
RAKING_AT = 20.0


def elevation(direction) -> float:
    return float(azimuth_elevation(direction / np.linalg.norm(direction))[1])


def split(folder: Path, protocol: str, scratch: Path) -> tuple[Path, Path]:
    """The light files fitted and held out of a set under ``protocol``."""
    dome, test = folder / "Dome" / "dirs.lp", folder / "Test" / "dirs.lp"
    if protocol == "dome":
        return dome, test
    for sub in ("Dome", "Test"):
        (scratch / sub).mkdir()
    fit = light_subset(dome, scratch / "Dome" / "fit.lp", lambda _, d: elevation(d) >= RAKING_FIT_FROM - 0.5)
    return fit, light_subset(test, scratch / "Test" / "raking.lp", lambda _, d: abs(elevation(d) - RAKING_AT) < 0.5)


def sets_under(root: Path, groups) -> list[Path]:
    out = []
    for g in groups:
        out += sorted((root / g).glob("material*"), key=lambda p: int(p.name.removeprefix("material")))
    return [s for s in out if (s / "Dome" / "dirs.lp").is_file() and (s / "Test" / "dirs.lp").is_file()]


def evaluate_set(folder: Path, protocol: str = "dome") -> dict:
    with tempfile.TemporaryDirectory() as scratch:
        fit, held = split(folder, protocol, Path(scratch))
        return evaluate_split(load_capture(fit), load_capture(held))


def evaluate_split(dome, test) -> dict:
    row: dict = {}
    runs = [(m, s, {}) for s in ("linear", "display") for m in BASES]
    runs += [("hsh", s, {"hsh_terms": 16}) for s in ("linear", "display")]
    runs += [(m, "chosen", {}) for m in BASES]  # the space cbm fit chooses by leaving lights out
    runs += [("cbm", None, {}), ("cbm", None, {"cbm": CBMOptions(variant="thesis")})]
    for m, space, extra in runs:
        t0 = time.perf_counter()
        forced = None if space == "chosen" else space
        model, _ = fit_capture(dome, FitOptions(models=(m,), space=forced, progress=False, **extra))
        seconds = time.perf_counter() - t0
        result = evaluate_heldout(model, test)
        key = f"{m}{extra.get('hsh_terms', '')}/{space}" if space else "cbm thesis" if extra else "cbm"
        row[key] = {"psnr_mean": result.measures[m]["psnr_mean"], "psnr_pooled": result.overall[m].psnr,
                    "rmse": result.overall[m].rmse, "seconds": seconds}  # fmt: skip
    return row


def figure(folder: Path, protocol: str, out: Path) -> None:
    from cbm.fitting.core.images import write_png
    from cbm.fitting.core.lights import make_light
    from cbm.fitting.models.reference import exposure_to_uint8, render

    with tempfile.TemporaryDirectory() as scratch:
        fit, held = split(folder, protocol, Path(scratch))
        dome, test = load_capture(fit, progress=False), load_capture(held, progress=False)
        light = make_light(test.directions[0])
        panels = [exposure_to_uint8(test.photo(0), 1.0, test.color_space)]
        for m in ("hsh", "cbm"):
            model, _ = fit_capture(dome, FitOptions(models=(m,), progress=False))
            panels.append(exposure_to_uint8(render(model, m, [light]), 1.0, model.color_space))
    gap = np.full((panels[0].shape[0], 8, 3), 255, np.uint8)
    write_png(out, np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1))
    print(f"wrote {out}: photo | HSH | CBM at {np.round(test.directions[0], 3).tolist()}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", type=Path)
    p.add_argument("--sets", nargs="+", default=list(DEV_SETS))
    p.add_argument("--protocol", choices=("dome", "raking"), default="dome")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--figure", nargs=2, metavar=("SET", "OUT"), default=None)
    a = p.parse_args()
    if a.figure:
        figure(a.root / a.figure[0], a.protocol, Path(a.figure[1]))
        return 0
    table = {}
    for folder in sets_under(a.root, a.sets):
        name = str(folder.relative_to(a.root))
        table[name] = evaluate_set(folder, a.protocol)
        cells = "  ".join(f"{k} {v['psnr_mean']:.2f}" for k, v in table[name].items())
        print(f"{name}: {cells}", flush=True)
    keys = list(next(iter(table.values())))
    print("mean over sets: " + "  ".join(f"{k} {np.mean([r[k]['psnr_mean'] for r in table.values()]):.2f}"
                                         for k in keys))  # fmt: skip
    for space in ("linear", "display"):
        wins = sum(r[f"hsh/{space}"]["psnr_mean"] > r[f"ptm/{space}"]["psnr_mean"] for r in table.values())
        print(f"HSH beats PTM ({space}) on {wins} of {len(table)} sets")
    for m in BASES:
        psnr = {s: [r[f"{m}/{s}"]["psnr_mean"] for r in table.values()] for s in ("linear", "display", "chosen")}
        right = sum(c >= max(a, b) - 1e-9 for a, b, c in zip(psnr["linear"], psnr["display"], psnr["chosen"]))
        gain = np.mean(psnr["chosen"]) - np.mean(psnr["display"])
        print(f"{m}: the chosen space the better on {right} of {len(table)} sets, {gain:+.2f} dB against display")
    rivals = [k for k in keys if k.startswith(("hsh", "rbf")) and not k.endswith("/chosen")]
    best = {n: max(r[k]["psnr_mean"] for k in rivals) for n, r in table.items()}
    wins = [n for n, r in table.items() if r["cbm"]["psnr_mean"] > best[n]]
    print(
        f"CBM beats the best of HSH (9, 16 terms) and RBF, each in its better space, on {len(wins)} of "
        f"{len(table)} sets; mean {np.mean([r['cbm']['psnr_mean'] for r in table.values()]):.2f} against the "
        f"per-set best's {np.mean(list(best.values())):.2f}"
    )
    others = [k for k in keys if k != "cbm"]
    ahead = [n for n, r in table.items() if all(r["cbm"]["psnr_mean"] > r[k]["psnr_mean"] for k in others)]
    print(f"CBM beats every other fit on {len(ahead)} of {len(table)} sets")
    if a.json:
        a.json.write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
