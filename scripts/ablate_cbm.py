"""The thesis CBM's choices on SynthRTI sets: each fit option against its default, mean per-photo PSNR.

usage: python scripts/ablate_cbm.py SYNTHRTI_ROOT [--sets Single/Object2 Multi/Object1]

Fits the thesis's CBM (``--cbm-variant thesis``) on each set's Dome/ photos with its default
options and with one choice changed at a time (the thesis's bilinear direct term, its Otsu on the
direct image, its (lu, lv) light coordinates), and prints the mean over Test/'s held-out photos of
each photo's PSNR.  Tune only on the development sets (the default ``--sets``); see
scripts/eval_synthrti.py for the data.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import load_capture
from cbm.fitting.evaluation.heldout import evaluate_heldout
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models.settings import CBMOptions

DEV_SETS = ("Single/Object2", "Multi/Object1")
VARIANTS = {
    "default": {},
    "direct bilinear": {"direct_model": "bilinear"},
    "shadows otsu": {"shadow_rule": "otsu"},
    "light basis lu_lv": {"light_basis": "lu_lv"},
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", type=Path)
    p.add_argument("--sets", nargs="+", default=list(DEV_SETS))
    a = p.parse_args()
    table: dict[str, dict[str, float]] = {}
    for group in a.sets:
        for folder in sorted((a.root / group).glob("material*"), key=lambda s: int(s.name.removeprefix("material"))):
            dome, test = load_capture(folder / "Dome" / "dirs.lp"), load_capture(folder / "Test" / "dirs.lp")
            row = {}
            for name, change in VARIANTS.items():
                opts = FitOptions(
                    models=("cbm",), cbm=CBMOptions(variant="thesis", progress=False, **change), progress=False
                )
                model, _ = fit_capture(dome, opts)
                row[name] = evaluate_heldout(model, test).measures["cbm"]["psnr_mean"]
            name = str(folder.relative_to(a.root))
            table[name] = row
            print(f"{name}: " + "  ".join(f"{k} {v:.2f}" for k, v in row.items()), flush=True)
    print("mean over sets: " + "  ".join(f"{k} {np.mean([r[k] for r in table.values()]):.2f}" for k in VARIANTS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
