"""What 8-bit planes cost each model at held-out lights: the measurement a web export's precision
per channel is chosen by (8-bit images with a scale and bias per plane, as relight stores them, or
16-bit where 8 lose too much).

usage: python scripts/web_precision.py [CAPTURE.lp] [--scale S] [--budget DB]

The capture (default: the bundled icon) is split as ``cbm demo`` splits it (every ninth light from
the fifth held out), every model fitted on the rest (PTM, HSH 9, RBF 18, the default CBM, the
thesis's CBM).  Each model's channels are then quantised to 8 bits, per channel: ``lo``, ``hi`` its
0.25% and 99.75% quantiles (relight's, values outside clipped), a value ``lo + q (hi - lo) / 255``.
Printed, per model: the mean held-out PSNR (each photo's PSNR, averaged) of the float model, its
change with every channel at 8 bits, each channel group's change alone at 8 bits (the rest float),
and the groups a greedy choice keeps at 16 bits to stay within ``--budget`` dB (default 0.3) of the
float model, with the change then.  8 bits here is the stored value's precision alone: a JPEG of the
planes adds its own loss, a PNG none.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import load_capture
from cbm.fitting.evaluation.heldout import capture_lights, heldout_split
from cbm.fitting.evaluation.metrics import error_stats
from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import render
from cbm.fitting.models.settings import CBMOptions

QUANTILE = 0.0025


def quantised(plane: np.ndarray, bits: int) -> np.ndarray:
    """``plane`` stored in ``bits`` with its quantiles' scale and bias, read back as float32."""
    lo, hi = np.quantile(plane[:: max(1, plane.size // 1_000_000)], [QUANTILE, 1.0 - QUANTILE])
    if not hi - lo > 1e-9:
        return np.full_like(plane, lo)
    top = 2**bits - 1
    q = np.round((np.clip(plane, lo, hi) - lo) / (hi - lo) * top)
    return (lo + q * (hi - lo) / top).astype(np.float32)


def group(name: str) -> str:
    """A channel's group: its name without the colour or term index (``hsh.R.c3`` -> ``hsh.c``)."""
    parts = [p for p in name.split(".") if p not in ("R", "G", "B", "L")]
    return ".".join(p.rstrip("0123456789") for p in parts)


def mpsnr(model: Model, which: str, lights, photos: np.ndarray, valid: np.ndarray) -> float:
    return float(
        np.mean(
            [
                error_stats(render(model, which, [l]), p, model.color_space, v).psnr
                for l, p, v in zip(lights, photos, valid)
            ]
        )
    )


def with_bits(model: Model, bits: dict[str, int]) -> Model:
    """``model`` with the channels of each group in ``bits`` quantised to that many bits."""
    channels = {n: (quantised(a, bits[group(n)]) if group(n) in bits else a) for n, a in model.channels.items()}
    return Model(channels, model.meta, model.path)


def main(argv: list[str] | None = None) -> int:
    from cbm.assets import asset

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("capture", nargs="?", type=Path, default=None)
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--budget", type=float, default=0.3)
    a = p.parse_args(argv)
    source = a.capture or Path(str(asset("samples/icon/dirs.lp")))
    with tempfile.TemporaryDirectory() as tmp:
        train, held = heldout_split(source, tmp)
        capture = load_capture(train, scale=a.scale, progress=False)
        heldout = load_capture(held, scale=a.scale, progress=False)
        tile = heldout.tile(0, heldout.shape[0])
        lights = capture_lights(heldout)
        runs = {
            "ptm": FitOptions(models=("ptm",), progress=False),
            "hsh": FitOptions(models=("hsh",), progress=False),
            "rbf": FitOptions(models=("rbf",), progress=False),
            "cbm": FitOptions(models=("cbm",), progress=False),
            "cbm thesis": FitOptions(models=("cbm",), progress=False, cbm=CBMOptions(variant="thesis")),
        }
        print(f"{source}: {capture.shape[1]}x{capture.shape[0]}, {len(lights)} held-out lights, budget {a.budget} dB")
        for label, options in runs.items():
            model, _ = fit_capture(capture, options)
            which = options.models[0]
            groups = sorted({group(n) for n in model.channels})
            exact = mpsnr(model, which, lights, tile.full, tile.valid)
            all8 = exact - mpsnr(with_bits(model, dict.fromkeys(groups, 8)), which, lights, tile.full, tile.valid)
            alone = {g: exact - mpsnr(with_bits(model, {g: 8}), which, lights, tile.full, tile.valid) for g in groups}
            bits = dict.fromkeys(groups, 8)
            loss = all8
            for g in sorted(groups, key=lambda g: -alone[g]):  # the costliest groups to 16 bits first
                if loss <= a.budget:
                    break
                bits[g] = 16
                loss = exact - mpsnr(with_bits(model, bits), which, lights, tile.full, tile.valid)
            wide = [g for g in groups if bits[g] == 16]
            print(
                f"{label:10s} float {exact:6.2f} dB; all 8-bit {-all8:+.3f} dB; alone: "
                + ", ".join(f"{g} {-alone[g]:+.3f}" for g in groups)
                + f"; 16-bit: {', '.join(wide) or 'none'} ({-loss:+.3f} dB)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
