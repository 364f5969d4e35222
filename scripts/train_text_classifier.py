"""Train the linear text/non-text classifier of the ICA binarizer and write assets/text_classifier.json.

Training data: generated word images (cbm.fitting.text.benchmark) with a seed different from the one
``cbm eval-text`` uses by default (0), so the benchmark is not scored on its own training set. For
every image, each of the 12 Otsu candidates of its FastICA components (2 representations x 3
components x 2 polarities) is labelled text when it
is the best candidate (highest F-score after cleaning) and scores F > 50, non-text otherwise.
Logistic regression (class-balanced, L2) by gradient descent on standardised features.

usage: python scripts/train_text_classifier.py [--n 60] [--seed 1000] [--out assets/text_classifier.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cbm.fitting.text import benchmark, binarize  # noqa: E402


def dataset(n: int, seed: int):
    feats, labels, fscores, groups = [], [], [], []
    for s in benchmark.generate(n, seed):
        comps = binarize.components(s.image)
        cands = binarize.candidates(comps)
        f = [benchmark.scores(binarize.clean(m), s.mask)[2] for m, _, _ in cands]
        best = int(np.argmax(f))
        for k, (m, _, _) in enumerate(cands):
            feats.append(binarize.cc_features(m))
            labels.append(1.0 if (k == best and f[k] > 50) else 0.0)
        fscores.append(f)
        groups.append(s.group)
    return np.array(feats), np.array(labels), np.array(fscores), groups


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-2, steps: int = 4000, lr: float = 0.5):
    mean, std = x.mean(0), x.std(0)
    std = np.where(std > 1e-9, std, 1.0)  # a constant feature: leave it unscaled, weight ~0
    z = (x - mean) / std
    wpos = 0.5 / max(y.mean(), 1e-9)
    wneg = 0.5 / max(1 - y.mean(), 1e-9)
    sw = np.where(y > 0, wpos, wneg) / len(y)
    w, b = np.zeros(z.shape[1]), 0.0
    for _ in range(steps):
        p = 1 / (1 + np.exp(-(z @ w + b)))
        g = sw * (p - y)
        w -= lr * (z.T @ g + l2 * w)
        b -= lr * g.sum()
    return binarize.TextClassifier(w, float(b), mean, std)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="images per benchmark group (default 60)")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=binarize.classifier_path())
    a = ap.parse_args(argv)
    x, y, f, groups = dataset(a.n, a.seed)
    clf = fit_logistic(x, y)
    s = clf.score(x).reshape(f.shape)
    picked = f[np.arange(len(f)), np.argmax(s, axis=1)]
    best = f.max(axis=1)
    main_rows = np.array([g in benchmark.MAIN_GROUPS for g in groups])
    info = {
        "trained_on": f"cbm.fitting.text.benchmark.generate(n={a.n}, seed={a.seed})",
        "images": len(f),
        "picked_best_fraction": float(np.mean(picked >= best - 1.0)),
        "mean_f_picked_main": float(picked[main_rows].mean()),
        "mean_f_oracle_main": float(best[main_rows].mean()),
    }
    a.out.write_text(clf.to_json(**info) + "\n")
    print(
        f"wrote {a.out}: " + ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
