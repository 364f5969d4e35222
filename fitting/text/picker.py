"""The default text binarizer: many candidate masks, the one a learned picker expects to be best.

Candidates (:func:`candidate_masks`, all cleaned by :func:`cbm.fitting.text.binarize.clean`):

* the 12 Otsu masks of the image's independent components (the thesis's, :func:`binarize.candidates`);
* Otsu and Sauvola masks, both polarities, of seven colour channels: grey (BT.601), R, G, B, Lab's
  a and b, HSV's saturation (28 masks). A plain threshold is one of them, so the rule for when to
  prefer a plain threshold is the picker's own: when its expected F-score is the highest.

Each candidate is described by :func:`candidate_features` (its connected components, the image
gradient along its outline, stroke width regularity, how far it fills the crop, the colour
contrast between text and the rest, its kind and polarity) and the picker, a linear score of
those features and their pairwise products trained to rank each image's candidates by their
F-scores, keeps the highest.  The weights
(``assets/text_picker.json``) are made by ``scripts/train_text_picker.py`` from real word crops of
the KAIST database's development categories and generated words.

Word crops are expected (the text spanning most of the crop, as a word box with a small margin
gives it), as in the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import ndimage

from cbm.fitting.text import binarize, threshold
from cbm.fitting.text.linear import LinearModel
from cbm.fitting.text.threshold import Polarity

#: kinds of candidate (one-hot features): ICA component, grey Otsu, colour-channel Otsu, Sauvola
KINDS = ("ica", "grey_otsu", "channel_otsu", "sauvola")
#: the continuous features, then the kind one-hot and the polarity
CONTINUOUS = (
    *binarize.FEATURES,
    "edge_support",
    "stroke_cv",
    "height_span",
    "width_span",
    "margin_share",
    "colour_contrast",
    "text_colour_spread",
    "box_fill",
    "box_lines",
    "box_letters",
    "off_line",
)
FEATURES = (*CONTINUOUS, *(f"kind_{k}" for k in KINDS), "dark_text")
#: a candidates' sheet draws crops at least this high and its rows at least this wide (pixels)
SHEET_HEIGHT, SHEET_WIDTH = 64, 420
#: the candidates a sheet draws (the best ones)
SHEET_TOP = 6
#: the crop's margin the picker was trained with (KAIST word boxes, 10% of their height)
CROP_MARGIN = 0.10


def _u8(image: np.ndarray) -> np.ndarray:
    """An (H, W, 3) image as 8-bit (OpenCV's colour conversions want it)."""
    if image.dtype == np.uint8:
        return image
    return np.clip(binarize.to_float01(image) * 255 + 0.5, 0, 255).astype(np.uint8)


def _lab(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(_u8(image), cv2.COLOR_RGB2LAB).astype(np.float64)


#: the colour channels thresholded, in :func:`_channels`' order
CHANNEL_NAMES = ("grey", "R", "G", "B", "Lab a", "Lab b", "HSV saturation")


def _channels(image: np.ndarray, lab: np.ndarray) -> list[np.ndarray]:
    """Seven (H, W) 0-255 channels: grey, R, G, B, Lab a, Lab b (of ``lab``), HSV saturation."""
    import cv2

    u8 = _u8(image)
    f = u8.astype(np.float64)
    hsv = cv2.cvtColor(u8, cv2.COLOR_RGB2HSV).astype(np.float64)
    return [binarize.threshold_grey(u8), f[..., 0], f[..., 1], f[..., 2], lab[..., 1], lab[..., 2], hsv[..., 1]]


@dataclass(frozen=True)
class Candidate:
    mask: np.ndarray  # cleaned
    kind: str
    polarity: Polarity
    source: str = ""  # what was thresholded, in words: "Otsu on Lab a", "component 2 of the sRGB values"


def candidate_masks(image: np.ndarray, lab: np.ndarray | None = None) -> list[Candidate]:
    """Every candidate text mask of an (H, W, 3) image (see the module docstring); ``lab``: its Lab
    colours if already converted (:class:`Context` has them)."""
    comps = binarize.components(image)
    reps = [{"srgb": "sRGB"}.get(r, r) for r in binarize.REPRESENTATIONS]
    out = [
        Candidate(binarize.clean(m), "ica", pol, f"Otsu on component {i % 3 + 1} of the {reps[i // 3]} values")
        for m, i, pol in binarize.candidates(comps)
    ]
    for j, ch in enumerate(_channels(image, _lab(image) if lab is None else lab)):
        ch = ndimage.gaussian_filter(ch, binarize.SMOOTH_SIGMA)
        t = threshold.global_threshold(ch, "otsu")
        name = CHANNEL_NAMES[j]
        for pol in Polarity:
            kind = "grey_otsu" if j == 0 else "channel_otsu"
            out.append(Candidate(binarize.clean(threshold.apply(ch, t, pol)), kind, pol, f"Otsu on {name}"))
            flipped = threshold.flip_for_light_text(ch, pol)
            sauvola = binarize.clean(flipped < threshold.sauvola_threshold(flipped))
            out.append(Candidate(sauvola, "sauvola", pol, f"Sauvola on {name}"))
    return out


@dataclass(frozen=True)
class Context:
    """What the features need of the image: gradient magnitude of the grey image, Lab colours."""

    gradient: np.ndarray
    lab: np.ndarray

    @staticmethod
    def of(image: np.ndarray) -> Context:
        g = ndimage.gaussian_filter(binarize.threshold_grey(image), 1.0)
        return Context(np.hypot(ndimage.sobel(g, 0), ndimage.sobel(g, 1)), _lab(image))


def candidate_features(c: Candidate, ctx: Context) -> np.ndarray:
    """(len(FEATURES),) features of a candidate: :func:`binarize.cc_features`, then

    ``edge_support``        mean gradient on the mask's outline over the image's mean gradient
    ``stroke_cv``           std / mean of the distance to the background inside the mask
    ``height_span``, ``width_span``  the mask's 2-98 percentile extent over the crop's
    ``margin_share``        share of the mask in the crop's margin (outside the word box)
    ``colour_contrast``     Lab distance of the mean text and background colours / 100
    ``text_colour_spread``  mean Lab std of the text pixels / 50
    and, whatever the crop's framing (a word photographed with a wide margin as well as a tight
    word box; :func:`_framing_free`):
    ``box_fill``            share of the mask's own 2-98 percentile box that it fills
    ``box_lines``           that box's height over the median component height (a line: about 1)
    ``box_letters``         its width over the median component width times the component count
    ``off_line``            share of the mask farther than a median component height from the
                            components' (area-weighted) mean row
    and the kind (one-hot) and polarity (1: dark text).
    """
    import cv2

    m = c.mask
    h, w = m.shape
    base = binarize.cc_features(m)
    n = int(m.sum())
    if 0 < n < m.size:
        u8 = m.astype(np.uint8)
        k = np.ones((3, 3), np.uint8)
        outline = (cv2.dilate(u8, k) - cv2.erode(u8, k)) > 0
        edge = float(ctx.gradient[outline].mean() / (ctx.gradient.mean() + 1e-6))
        dist = ndimage.distance_transform_edt(m)[m]
        stroke = float(dist.std() / (dist.mean() + 1e-6))
        ys, xs = np.nonzero(m)
        hspan = float((np.percentile(ys, 98) - np.percentile(ys, 2)) / h)
        wspan = float((np.percentile(xs, 98) - np.percentile(xs, 2)) / w)
        my, mx = int(h * CROP_MARGIN / (1 + 2 * CROP_MARGIN)), int(w * CROP_MARGIN / (1 + 2 * CROP_MARGIN))
        inner = np.zeros_like(m)
        inner[my : h - my, mx : w - mx] = True
        margin = float((m & ~inner).sum() / n)
        contrast = float(np.linalg.norm(ctx.lab[m].mean(0) - ctx.lab[~m].mean(0)) / 100)
        spread = float(ctx.lab[m].std(0).mean() / 50)
    else:
        edge, stroke, hspan, wspan, margin, contrast, spread = 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0
    kind = np.eye(len(KINDS))[KINDS.index(c.kind)]
    return np.concatenate(
        [
            base,
            [edge, stroke, hspan, wspan, margin, contrast, spread],
            _framing_free(m),
            kind,
            [c.polarity == Polarity.DARK],
        ]
    )


def _framing_free(m: np.ndarray) -> list[float]:
    """``box_fill``, ``box_lines``, ``box_letters``, ``off_line`` of a mask (see
    :func:`candidate_features`); an empty or full mask, or one of specks only, gets those of a blob."""
    if not 0 < int(m.sum()) < m.size:
        return [1.0, 5.0, 5.0, 1.0]
    _, area, hgt, wid, cy, _ = binarize.component_boxes(m)
    ys, xs = np.nonzero(m)
    y0, y1 = np.percentile(ys, [2, 98])
    x0, x1 = np.percentile(xs, [2, 98])
    inside = (ys >= y0) & (ys <= y1) & (xs >= x0) & (xs <= x1)
    fill = min(float(inside.sum() / max((y1 - y0 + 1) * (x1 - x0 + 1), 1)), 1.0)
    if area.size == 0:
        return [fill, 5.0, 5.0, 1.0]
    med_h, med_w = float(np.median(hgt)), float(np.median(wid))
    lines = min(float((y1 - y0 + 1) / med_h), 10.0)
    letters = min(float((x1 - x0 + 1) / (med_w * area.size)), 10.0)
    off = float(np.mean(np.abs(ys - float(np.average(cy, weights=area))) > med_h))
    return [fill, lines, letters, off]


def expand(x: np.ndarray) -> np.ndarray:
    """(N, F) features -> (N, F + C (C + 1) / 2): with the pairwise products of the continuous ones."""
    x = np.atleast_2d(x)
    c = x[:, : len(CONTINUOUS)]
    i, j = np.triu_indices(c.shape[1])
    return np.concatenate([x, c[:, i] * c[:, j]], axis=1)


class Picker(LinearModel):
    """A linear score of a candidate's expanded, standardised features; the highest-scoring
    candidate of an image is its text."""

    def predict(self, features: np.ndarray) -> np.ndarray:
        return self.apply(expand(features))

    @staticmethod
    def fit(
        groups: list[tuple[np.ndarray, np.ndarray]],
        l2: float = 1e-3,
        temperature: float = 2.0,
        steps: int = 300,
        rate: float = 0.05,
    ) -> Picker:
        """Train on ``groups``, one (features (N, F), F-scores (N,)) pair per image, listwise
        (ListNet, Cao et al. 2007): the softmax of each image's scores is pulled toward the softmax
        of its F-scores over ``temperature`` (cross-entropy, plus ``l2`` times half the squared
        weights), by ``steps`` of Adam from zero.  Only the order of an image's candidates
        matters, which is what picking needs; deterministic."""
        xs = [expand(x) for x, _ in groups]
        every = np.concatenate(xs)
        mean, std = every.mean(0), every.std(0)
        std = np.where(std > 1e-9, std, 1.0)
        zs = [(x - mean) / std for x in xs]
        targets = []
        for _, f in groups:
            q = np.exp((f - f.max()) / temperature)
            targets.append(q / q.sum())
        w = np.zeros(every.shape[1])
        m, v = np.zeros_like(w), np.zeros_like(w)
        for t in range(1, steps + 1):
            g = l2 * w
            for z, q in zip(zs, targets):
                s = z @ w
                p = np.exp(s - s.max())
                g += z.T @ (p / p.sum() - q) / len(zs)
            m = 0.9 * m + 0.1 * g
            v = 0.999 * v + 0.001 * g * g
            w -= rate * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-8)
        return Picker(w, 0.0, mean, std)

    def to_json(self, **info) -> str:
        return super().to_json(FEATURES, **info)

    @staticmethod
    def load(path: Path | None = None) -> Picker:
        path = picker_path() if path is None else Path(path)
        return Picker.read(path, FEATURES, "text picker", "scripts/train_text_picker.py")


def picker_path() -> Path:
    from cbm.assets import asset

    return Path(str(asset("text_picker.json")))


@lru_cache(maxsize=1)
def default_picker() -> Picker:
    return Picker.load()


def described(image: np.ndarray) -> tuple[list[Candidate], np.ndarray]:
    """The candidates of an image and their (N, len(FEATURES)) features."""
    ctx = Context.of(image)
    cands = candidate_masks(image, ctx.lab)  # (one Lab conversion for the channels and the features)
    return cands, np.stack([candidate_features(c, ctx) for c in cands])


@dataclass(frozen=True)
class Ranking:
    """An image's candidates, their features and the picker's scores, best first."""

    candidates: list[Candidate]
    features: np.ndarray  # (N, len(FEATURES))
    scores: np.ndarray  # (N,)
    picker: Picker

    @property
    def best(self) -> Candidate:
        return self.candidates[0]


def rank(image: np.ndarray, picker: Picker | None = None) -> Ranking:
    """Every candidate of ``image`` scored by the picker, the highest (the one it picks) first."""
    model = picker or default_picker()
    cands, feats = described(image)
    scores = model.predict(feats)
    order = np.argsort(-scores, kind="stable")
    return Ranking([cands[i] for i in order], feats[order], scores[order], model)


def pick(image: np.ndarray, picker: Picker | None = None) -> Candidate:
    """The candidate with the highest expected F-score."""
    return rank(image, picker).best


def contributions(picker: Picker, a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """How much each feature gives to candidate a's lead over candidate b (features (F,) each):
    the picker's score is linear in the expanded features, so the lead is a sum of one term per
    feature and per pairwise product; a product's term is shared equally by its two features.  The
    values sum to score(a) - score(b)."""
    terms = picker.weights * ((expand(a) - expand(b))[0] / picker.std)
    out = dict.fromkeys(FEATURES, 0.0)
    for k, name in enumerate(FEATURES):
        out[name] += float(terms[k])
    i, j = np.triu_indices(len(CONTINUOUS))
    for t, (p, q) in zip(terms[len(FEATURES) :], zip(i, j)):
        out[CONTINUOUS[p]] += float(t) / 2
        out[CONTINUOUS[q]] += float(t) / 2
    return out


def explain(ranking: Ranking, top: int = 10, reasons: int = 4) -> str:
    """The candidates the picker ranked (the best ``top``) and why the winner won: its lead over
    the runner-up and the features that gave most of it, with both candidates' values."""
    n = len(ranking.candidates)
    lines = [f"candidates ranked by the picker ({min(top, n)} best of {n}):"]
    lines.append(f"  {'rank':>4}  {'score':>6}  {'text':5}  {'pixels':>6}  candidate")
    for k, (c, sc) in enumerate(zip(ranking.candidates[:top], ranking.scores[:top]), start=1):
        lines.append(f"  {k:>4}  {sc:>6.2f}  {c.polarity.value:5}  {100 * c.mask.mean():>5.1f}%  {c.source}")
    if len(ranking.candidates) > 1:
        lead = float(ranking.scores[0] - ranking.scores[1])
        parts = contributions(ranking.picker, ranking.features[0], ranking.features[1])
        decided = sorted(parts, key=lambda n: -parts[n])[:reasons]
        lines.append(f"it won by {lead:.2f} over the runner-up; the features that gave most of the lead:")
        for n in decided:
            i = FEATURES.index(n)
            lines.append(
                f"  {n:20s} {ranking.features[0, i]:8.3f} against {ranking.features[1, i]:8.3f}  "
                f"({parts[n]:+.2f} of the score)"
            )
    return "\n".join(lines)


def sheet(image: np.ndarray, ranking: Ranking, top: int = SHEET_TOP) -> np.ndarray:
    """A picture of the image above its ``top`` best candidates (black text on white), each
    labelled with its rank, score and source: (H, W, 3) uint8."""
    from cbm.fitting.evaluation.pictures import labelled_row, stack_rows

    zoom = max(1, -(-SHEET_HEIGHT // image.shape[0]))  # small crops drawn larger, pixels kept

    def panel(a: np.ndarray) -> np.ndarray:
        a = np.repeat(np.repeat(a, zoom, 0), zoom, 1)
        return np.pad(a, ((0, 0), (0, max(0, SHEET_WIDTH - a.shape[1])), (0, 0)), constant_values=24)

    rows = [labelled_row([panel(_u8(image))], ["the image"])]
    for k, (c, sc) in enumerate(zip(ranking.candidates[:top], ranking.scores[:top]), start=1):
        mask = np.repeat(np.where(c.mask, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)
        rows.append(labelled_row([panel(mask)], [f"{k}. score {sc:.2f}: {c.source}, {c.polarity.value} text"]))
    return stack_rows(rows)
