"""Write docs/text_binarization.png: generated word images of each group (rows) and the masks of the
truth and of every method (columns: image, truth, then binarize.METHODS in order).

usage: python scripts/text_figures.py [--seed 0] [--per-group 2] [--out docs/text_binarization.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cbm.fitting.core.images import write_png  # noqa: E402
from cbm.fitting.text import benchmark, binarize, segment  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--per-group", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "text_binarization.png")
    a = ap.parse_args(argv)
    samples = [benchmark.make_sample(a.seed, g, i) for g in benchmark.MAIN_GROUPS for i in range(a.per_group)]
    kinds: dict[str, benchmark.Sample] = {}
    for i in range(50):  # failure rows: the first word of each failure kind
        s = benchmark.make_sample(a.seed, "failure", i)
        kinds.setdefault(s.kind, s)
    samples += [kinds[k] for k in sorted(kinds)]
    h = max(s.image.shape[0] for s in samples)
    w = max(s.image.shape[1] for s in samples)
    cols = 2 + len(binarize.METHODS)
    gap = 4
    canvas = np.full((len(samples) * (h + gap), cols * (w + gap), 3), 96, np.uint8)
    for r, s in enumerate(samples):
        tiles = [s.image, binarize.to_png(s.mask)] + [
            binarize.to_png(segment.binarize(s.image, m)) for m in binarize.METHODS
        ]
        for c, t in enumerate(tiles):
            y, x = r * (h + gap), c * (w + gap)
            canvas[y : y + t.shape[0], x : x + t.shape[1]] = t
    write_png(a.out, canvas)
    print(
        f"wrote {a.out}: rows {', '.join(f'{s.group}/{s.kind}' for s in samples)}; "
        f"columns image, truth, {', '.join(binarize.METHODS)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
