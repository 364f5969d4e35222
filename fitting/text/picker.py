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
)
FEATURES = (*CONTINUOUS, *(f"kind_{k}" for k in KINDS), "dark_text")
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


def candidate_masks(image: np.ndarray, lab: np.ndarray | None = None) -> list[Candidate]:
    """Every candidate text mask of an (H, W, 3) image (see the module docstring); ``lab``: its Lab
    colours if already converted (:class:`Context` has them)."""
    comps = binarize.components(image)
    out = [Candidate(binarize.clean(m), "ica", pol) for m, _, pol in binarize.candidates(comps)]
    for j, ch in enumerate(_channels(image, _lab(image) if lab is None else lab)):
        ch = ndimage.gaussian_filter(ch, binarize.SMOOTH_SIGMA)
        t = threshold.global_threshold(ch, "otsu")
        for pol in Polarity:
            out.append(
                Candidate(binarize.clean(threshold.apply(ch, t, pol)), "grey_otsu" if j == 0 else "channel_otsu", pol)
            )
            flipped = threshold.flip_for_light_text(ch, pol)
            out.append(Candidate(binarize.clean(flipped < threshold.sauvola_threshold(flipped)), "sauvola", pol))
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
        [base, [edge, stroke, hspan, wspan, margin, contrast, spread], kind, [c.polarity == Polarity.DARK]]
    )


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


def pick(image: np.ndarray, picker: Picker | None = None) -> Candidate:
    """The candidate with the highest expected F-score."""
    cands, feats = described(image)
    return cands[int(np.argmax((picker or default_picker()).predict(feats)))]
