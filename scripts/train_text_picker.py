"""Train the default text binarizer's picker and write assets/text_picker.json.

usage: python scripts/train_text_picker.py KAIST_FOLDER [--generated 20] [--wide 40] [--l2 0.001]
                                            [--temperature 2] [--folds 5]

Training data: every word crop of the KAIST Scene Text Database's development categories
(:data:`cbm.fitting.text.kaist.DEV_CATEGORIES`; the others are held out and never read here), and
generated words (:mod:`cbm.fitting.text.benchmark`, :data:`~cbm.fitting.text.benchmark.TRAINING_SEED`:
not the benchmark's seed 0), of Table 4.1's groups and of the wider benchmark's.  Each
crop's candidate masks (:func:`cbm.fitting.text.picker.candidate_masks`) are described by their
features and labelled with their F-score against the truth, and the picker
(:class:`cbm.fitting.text.picker.Picker`) learns to rank each crop's candidates by it.  Before the
final fit on everything, a K-fold cross-validation over the KAIST photos (all words of a photo in
one fold) reports the mean F and the share of crops under F 20 that the picker would get on photos
it has not seen.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cbm.fitting.text import benchmark, picker
from cbm.fitting.text.kaist import DEV_CATEGORIES, read_kaist


def labelled(image: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cands, feats = picker.described(image)
    return feats, np.array([benchmark.scores(c.mask, truth)[2] for c in cands])


def cross_validate(real, generated, folds: int, **training) -> np.ndarray:
    """F-score of the candidate picked for each real crop by a picker trained without its photo."""
    photos = sorted({p for p, _, _ in real})
    fold_of = {p: i % folds for i, p in enumerate(np.random.default_rng(0).permutation(photos))}
    out = np.empty(len(real))
    for k in range(folds):
        train = [(x, f) for p, x, f in real if fold_of[p] != k] + generated
        model = picker.Picker.fit(train, **training)
        for i, (p, x, f) in enumerate(real):
            if fold_of[p] == k:
                out[i] = f[int(np.argmax(model.predict(x)))]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kaist", type=Path, help="the KAIST database's English folder (or one above it)")
    ap.add_argument("--generated", type=int, default=20, help="generated words per Table 4.1 group (default 20)")
    ap.add_argument("--wide", type=int, default=40, help="generated words per wider-benchmark group (default 40)")
    ap.add_argument("--l2", type=float, default=1e-3, help="weight decay (default 0.001)")
    ap.add_argument("--temperature", type=float, default=2.0, help="of the F-scores' softmax (default 2)")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=picker.picker_path())
    a = ap.parse_args(argv)
    crops = read_kaist(a.kaist, DEV_CATEGORIES).crops
    real = [(f"{c.category}/{c.photo}", *labelled(c.image, c.truth)) for c in crops]
    words = benchmark.generate(a.generated, benchmark.TRAINING_SEED, benchmark.GROUPS)
    words += benchmark.generate(a.wide, benchmark.TRAINING_SEED, benchmark.WIDE_GROUPS)
    generated = [labelled(s.image, s.mask) for s in words]
    training = {"l2": a.l2, "temperature": a.temperature}
    cv = cross_validate(real, generated, a.folds, **training)
    best = np.array([f.max() for _, _, f in real])
    print(
        f"{len(real)} KAIST crops ({', '.join(DEV_CATEGORIES)}), {len(generated)} generated words; "
        f"{a.folds}-fold cross-validated over photos: mean F {cv.mean():.1f}, F < 20 on {100 * np.mean(cv < 20):.1f}% "
        f"(best candidate of each crop: {best.mean():.1f})"
    )
    model = picker.Picker.fit([(x, f) for _, x, f in real] + generated, **training)
    a.out.write_text(
        model.to_json(
            trained_on={
                "kaist_categories": list(DEV_CATEGORIES),
                "kaist_crops": len(real),
                "generated": len(generated),
                "generated_per_group": {"table_4_1": a.generated, "wide": a.wide},
            },
            training=training,
            cross_validated={
                "folds": a.folds,
                "mean_f": round(float(cv.mean()), 2),
                "under_20": round(float(np.mean(cv < 20)), 4),
            },
        )
        + "\n"
    )
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
