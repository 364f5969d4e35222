"""A generated scene-text benchmark with known masks (stands in for the thesis's ICDAR 2003 subset).

Each sample is one word rendered with a TrueType font found on this machine (``/usr/share/fonts``;
Pillow's built-in scalable font if there is none) in a colour of its own over a textured surface of
another colour, then lit. Groups (thesis Fig. 4.2 and Fig. 4.13):

``shadow``      a cast shadow with a soft edge (one or two half-planes) darkens part of the word
``reflection``  a blurred, tinted image of something else (a window, a sky gradient) is added on top,
                as seen on glass or gloss
``specular``    one or two highlights of the light source, bright enough to clip
``failure``     the thesis's failure cases: text of the background's own colour (only lighter or
                darker, Fig. 4.13a) and words whose letters have different colours (Fig. 4.13b), under
                a shadow or a highlight

The wider benchmark (:data:`WIDE_GROUPS`) covers the rest of chapter 4's setting, each group in both
polarities (dark letters on a lighter ground and light on a darker one, half each), letters 18-80 px
high, framed loosely or tightly (a margin of 0.05-1.8 letter heights: a word photographed, not only a
word box), grounds of blotches, grain and speckle:

``cast-shadow``   one or two cast shadows across the letters, over a textured ground
``highlight``     one or two clipping specular highlights over a textured ground
``relief``        engraved or embossed letters of (nearly) the ground's colour, lit from the side
                  (15-40 degrees up): the shading of their walls is the text
``rough-ground``  a strongly textured, noisy ground (sensor noise up to 2%), sometimes a shadow or a
                  highlight as well

:data:`TRAINING_SEED` makes the words the picker is trained on; any other seed (the default 0)
makes words it has not seen.

Images are composed in linear radiance and written as sRGB uint8, like a photograph. The truth mask is
the glyph coverage >= 50 %. Everything is drawn from ``numpy.random.default_rng`` seeded by
``(seed, group, index)``, so a sample does not change when ``n`` grows; the set is deterministic for a
given font collection (another machine's fonts give other, equally valid, samples).

Scoring (thesis Fig. 4.9): text pixels are positives;
``precision = TP / (TP + FP)``, ``recall = TP / (TP + FN)``, ``F = 100 * 2PR / (P + R)``, computed per
image and averaged over the images of a group (the thesis reports averages).
"""

from __future__ import annotations

import glob
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage

from cbm.fitting.core.colour import srgb_to_linear

GROUPS = ("shadow", "reflection", "specular", "failure")
#: groups of complex backgrounds the method is meant for (the "overall" row averages these)
MAIN_GROUPS = GROUPS[:3]
#: the wider benchmark's groups (module docstring); its "overall" row averages all of them
WIDE_GROUPS = ("cast-shadow", "highlight", "relief", "rough-ground")
#: the seed of the generated words the text picker and classifier are trained on
TRAINING_SEED = 1000

WORDS = (
    "EXIT",
    "Coffee",
    "HOTEL",
    "market",
    "STOP",
    "Garden",
    "OPEN",
    "police",
    "Station",
    "BANK",
    "Pizza",
    "london",
    "TAXI",
    "Museum",
    "sale",
    "Street",
    "PARK",
    "Bakery",
    "ticket",
    "CINEMA",
    "Library",
    "fresh",
    "Office",
    "ROAD",
    "bridge",
    "Quick",
    "NORTH",
    "winter",
    "Books",
    "CLOSED",
    "Tower",
    "river",
    "Square",
    "PHARMACY",
    "glass",
    "Theatre",
    "ENTRY",
    "lights",
    "Harbour",
    "MAIN",
)

#: thesis Table 4.1 (ICDAR 2003 subset): precision, recall, F-score
THESIS_TABLE = {
    "ica-thesis": (0.86, 0.83, 83.60),
    "otsu": (0.68, 0.75, 69.17),
    "sauvola": (0.63, 0.81, 66.94),
    "kittler": (0.66, 0.76, 64.33),
    "niblack": (0.70, 0.76, 71.32),
    "mrf": (0.79, 0.86, 80.38),
}

_SKIP_FONTS = ("ExtraLight", "Math", "Light", "Thin", "Emoji", "Symbol")


@dataclass(frozen=True)
class Sample:
    """``image`` (H, W, 3) uint8 sRGB; ``mask`` (H, W) bool, True on text."""

    image: np.ndarray
    mask: np.ndarray
    group: str
    kind: str
    word: str


@lru_cache(maxsize=1)
def font_files() -> tuple[str, ...]:
    """TrueType/OpenType fonts under /usr/share/fonts, sorted (empty: use Pillow's default)."""
    found = sorted(
        set(
            glob.glob("/usr/share/fonts/**/*.ttf", recursive=True)
            + glob.glob("/usr/share/fonts/**/*.otf", recursive=True)
        )
    )
    return tuple(f for f in found if not any(s in f for s in _SKIP_FONTS))


@lru_cache(maxsize=64)
def _font(path: str | None, size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size) if path is None else ImageFont.truetype(path, size)


def _glyphs(word: str, font_path: str | None, size: int, margin: int) -> list[np.ndarray]:
    """Per-letter coverage (H, W) float in [0, 1] of ``word``, cropped to its box plus ``margin``."""
    from PIL import Image, ImageDraw

    font = _font(font_path, size)
    w = int(font.getlength(word)) + 4 * size
    h = 3 * size
    layers = []
    x = size
    for ch in word:
        im = Image.new("L", (w, h), 0)
        ImageDraw.Draw(im).text((x, size), ch, fill=255, font=font)
        x += font.getlength(ch)
        layers.append(np.asarray(im, dtype=np.float64) / 255.0)
    total = np.maximum.reduce(layers)
    ys, xs = np.nonzero(total > 0.05)
    y0, y1 = max(ys.min() - margin, 0), min(ys.max() + margin + 1, h)
    x0, x1 = max(xs.min() - margin, 0), min(xs.max() + margin + 1, w)
    return [layer[y0:y1, x0:x1] for layer in layers]


def _colour(rng: np.random.Generator, lum: float) -> np.ndarray:
    """A saturated-ish linear RGB colour of roughly luminance ``lum``."""
    c = rng.uniform(0.05, 1.0, 3)
    c[rng.integers(3)] *= rng.uniform(0.1, 0.5)  # push away from grey
    y = c @ np.array([0.2126, 0.7152, 0.0722])
    return np.clip(c * lum / max(y, 1e-3), 0.005, 1.0)


def _distinct_colours(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Background and text colours that differ in luminance and chromaticity (angle > 20 deg in RGB)."""
    for _ in range(100):
        # scene text is made to be read: luminance ratio 2.5-6 between text and background
        lb = rng.uniform(0.06, 0.6)
        ratio = rng.uniform(2.5, 6.0)
        lt = lb * ratio if lb * ratio < 0.8 else lb / ratio
        bg, fg = _colour(rng, lb), _colour(rng, lt)
        cos = bg @ fg / (np.linalg.norm(bg) * np.linalg.norm(fg))
        if cos < np.cos(np.deg2rad(20)):
            return bg, fg
    return bg, fg


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    n = ndimage.gaussian_filter(rng.standard_normal(shape), sigma, mode="wrap")
    return n / max(n.std(), 1e-9)


def _half_plane(rng: np.random.Generator, shape: tuple[int, int], soft: float) -> np.ndarray:
    """1 inside a random half-plane crossing the image, 0 outside, with an edge ``soft`` px wide."""
    h, w = shape
    ang = rng.uniform(0, 2 * np.pi)
    cx, cy = rng.uniform(0.25, 0.75) * w, rng.uniform(0.2, 0.8) * h
    yy, xx = np.mgrid[0:h, 0:w]
    d = (xx - cx) * np.cos(ang) + (yy - cy) * np.sin(ang)
    return 1.0 / (1.0 + np.exp(-d / max(soft, 0.3)))


def _shadow(rng, shape) -> np.ndarray:
    """(H, W, 1) shading factor: 1 lit, 0.15-0.6 in the shadow."""
    s = np.ones(shape)
    for _ in range(rng.integers(1, 3)):
        s *= 1.0 - (1.0 - rng.uniform(0.15, 0.6)) * _half_plane(rng, shape, rng.uniform(0.5, 3.0))
    return np.maximum(s, 0.12)[:, :, None]


def _highlight(rng, shape) -> np.ndarray:
    """(H, W, 1) additive specular highlights (white), peaks 0.3-0.9 (bright parts clip at 1)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.zeros(shape)
    for _ in range(rng.integers(1, 3)):
        cx, cy = rng.uniform(0.15, 0.85) * w, rng.uniform(0.2, 0.8) * h
        sx, sy = rng.uniform(0.08, 0.25) * w, rng.uniform(0.15, 0.4) * h
        out += rng.uniform(0.3, 0.9) * np.exp(-0.5 * (((xx - cx) / sx) ** 2 + ((yy - cy) / sy) ** 2))
    return out[:, :, None]


def _reflection(rng, shape) -> np.ndarray:
    """(H, W, 3) an added, blurred, tinted reflection: window panes or a sky gradient."""
    h, w = shape
    tint = _colour(rng, 1.0) * 0.5 + 0.5
    if rng.random() < 0.5:
        yy, xx = np.mgrid[0:h, 0:w]
        ang = rng.uniform(-0.6, 0.6)
        u = (xx * np.cos(ang) + yy * np.sin(ang)) / rng.uniform(18, 45)
        field = (np.sin(2 * np.pi * u + rng.uniform(0, 6)) > rng.uniform(-0.3, 0.3)).astype(float)
        field = ndimage.gaussian_filter(field, rng.uniform(1.0, 3.0))
    else:
        field = np.clip(0.5 + 0.5 * _smooth_noise(rng, shape, rng.uniform(6, 14)), 0, 1.5)
    return rng.uniform(0.08, 0.35) * field[:, :, None] * tint[None, None, :]


def _polar_colours(rng: np.random.Generator, dark_text: bool, chromatic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Ground and letter colours (linear RGB), the letters 2-5 times darker or lighter; near-grey
    pairs (a tint of at most 15% per channel) unless ``chromatic``."""
    lb = rng.uniform(0.25, 0.6) if dark_text else rng.uniform(0.04, 0.15)
    ratio = rng.uniform(2.0, 5.0)
    lt = lb / ratio if dark_text else min(lb * ratio, 0.85)
    if chromatic:
        return _colour(rng, lb), _colour(rng, lt)
    return np.clip(lb * rng.uniform(0.85, 1.15, 3), 0, 1), np.clip(lt * rng.uniform(0.85, 1.15, 3), 0, 1)


def _ground(rng: np.random.Generator, shape: tuple[int, int], strength: float) -> np.ndarray:
    """(H, W) albedo factor of a textured ground: blotches, grain (wood, brushed metal) half the
    time, and speckle, their amplitude ``strength``."""
    t = 1.0 + strength * 0.6 * _smooth_noise(rng, shape, rng.uniform(3, 10))
    if rng.random() < 0.5:
        h, w = shape
        yy, xx = np.mgrid[0:h, 0:w]
        ang = rng.uniform(-0.4, 0.4)
        u = (yy * np.cos(ang) + xx * np.sin(ang)) / rng.uniform(2, 6)
        t = t + strength * 0.4 * np.sin(2 * np.pi * u + 2 * _smooth_noise(rng, shape, 8))
    t = t + strength * 0.5 * _smooth_noise(rng, shape, rng.uniform(0.6, 1.2))
    return np.clip(t, 0.2, None)


def _side_lit(rng: np.random.Generator, cover: np.ndarray, size: int) -> np.ndarray:
    """(H, W, 1) shading of engraved or embossed letters (heights from their blurred coverage, a
    depth of 0.05-0.15 letter heights) under a light 15-40 degrees up: 1 on the level ground."""
    depth = rng.uniform(0.5, 1.5) * size / 10 * (1 if rng.random() < 0.5 else -1)
    gy, gx = np.gradient(depth * ndimage.gaussian_filter(cover, rng.uniform(0.8, 2.0)))
    n = np.stack([-gx, gy, np.ones_like(cover)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(15, 40))
    light = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    return (0.25 + 0.75 * np.clip(n @ light, 0, None) / np.sin(el))[:, :, None]


def _photograph(rng: np.random.Generator, radiance: np.ndarray, noise: float) -> np.ndarray:
    """Lens blur, sensor noise (``noise`` of full scale), clipping and sRGB: the 8-bit photo."""
    from cbm.fitting.core.colour import linear_to_srgb

    radiance = ndimage.gaussian_filter(radiance, (0.5, 0.5, 0))
    radiance = radiance + rng.normal(0, noise, radiance.shape)
    return np.round(np.clip(linear_to_srgb(np.clip(radiance, 0, 1).astype(np.float32)), 0, 1) * 255).astype(np.uint8)


def _wide_sample(seed: int, group: str, index: int) -> Sample:
    """One deterministic sample of a :data:`WIDE_GROUPS` group (the module docstring)."""
    rng = np.random.default_rng([seed, 10 + WIDE_GROUPS.index(group), index])
    word = WORDS[rng.integers(len(WORDS))]
    fonts = font_files()
    font = fonts[rng.integers(len(fonts))] if fonts else None
    size = int(rng.integers(18, 81))
    glyphs = _glyphs(word, font, size, margin=int(max(4, size * rng.uniform(0.05, 1.8))))
    cover = np.clip(np.sum(glyphs, axis=0), 0, 1)
    shape = cover.shape
    dark = bool(rng.random() < 0.5)
    bg, fg = _polar_colours(rng, dark, bool(rng.random() < 0.5))
    rough = group == "rough-ground"
    ground = _ground(rng, shape, rng.uniform(0.3, 0.7) if rough else rng.uniform(0.1, 0.4))
    shading = 1.0
    if group == "relief":  # the letters' own colour at most a little darker than the ground's
        fg = bg * rng.uniform(0.6, 1.0) if rng.random() < 0.7 else bg
        shading = _side_lit(rng, cover, size)
    a = cover[:, :, None]
    letters = fg[None, None, :] * (1 + 0.05 * _smooth_noise(rng, shape, 2.0))[:, :, None]
    albedo = bg[None, None, :] * ground[:, :, None] * (1 - a) + letters * a
    radiance = albedo * shading * (1.0 + 0.15 * _smooth_noise(rng, shape, 20.0)[:, :, None])
    if group == "cast-shadow" or (rough and rng.random() < 0.5):
        radiance = radiance * _shadow(rng, shape) * 1.6
    if group == "highlight" or (rough and rng.random() < 0.5):
        radiance = radiance + _highlight(rng, shape)
    img = _photograph(rng, radiance, rng.uniform(0.003, 0.02 if rough else 0.008))
    return Sample(img, cover >= 0.5, group, "dark text" if dark else "light text", word)


def make_sample(seed: int, group: str, index: int) -> Sample:
    """One deterministic sample of ``group`` (of :data:`GROUPS` or :data:`WIDE_GROUPS`)."""
    if group in WIDE_GROUPS:
        return _wide_sample(seed, group, index)
    if group not in GROUPS:
        raise ValueError(f"unknown group {group!r}")
    rng = np.random.default_rng([seed, GROUPS.index(group), index])
    word = WORDS[rng.integers(len(WORDS))]
    fonts = font_files()
    font = fonts[rng.integers(len(fonts))] if fonts else None
    size = int(rng.integers(30, 46))
    glyphs = _glyphs(word, font, size, margin=int(rng.integers(8, 16)))
    cover = np.clip(np.sum(glyphs, axis=0), 0, 1)
    shape = cover.shape
    bg, fg = _distinct_colours(rng)
    kind = group
    colours = [fg] * len(glyphs)
    if group == "failure":
        kind = "same-colour" if rng.random() < 0.5 else "multi-colour"
        if kind == "same-colour":
            fg = bg * rng.choice([rng.uniform(0.35, 0.6), rng.uniform(1.6, 2.2)])
            colours = [np.clip(fg, 0, 1)] * len(glyphs)
        else:
            colours = [_colour(rng, rng.uniform(0.1, 0.6)) for _ in glyphs]
    # albedo: textured background, letters composited by coverage
    tex = 1.0 + rng.uniform(0.05, 0.2) * _smooth_noise(rng, shape, rng.uniform(1.5, 5.0))
    albedo = bg[None, None, :] * tex[:, :, None]
    for g, c in zip(glyphs, colours):
        a = g[:, :, None]
        albedo = albedo * (1 - a) + c[None, None, :] * (1 + 0.05 * _smooth_noise(rng, shape, 2.0))[:, :, None] * a
    light = 1.0 + 0.15 * _smooth_noise(rng, shape, 20.0)[:, :, None]  # gentle uneven lighting
    radiance = albedo * light
    effect = group if group != "failure" else ("shadow" if rng.random() < 0.5 else "specular")
    if effect == "shadow":
        radiance = radiance * _shadow(rng, shape) * 1.6
    elif effect == "reflection":
        radiance = radiance + _reflection(rng, shape)
    elif effect == "specular":
        radiance = radiance + _highlight(rng, shape)
    return Sample(_photograph(rng, radiance, 0.004), cover >= 0.5, group, kind, word)


def generate(n: int, seed: int = 0, groups: tuple[str, ...] = GROUPS) -> list[Sample]:
    """``n`` samples of each group in ``groups``."""
    return [make_sample(seed, g, i) for g in groups for i in range(n)]


def scores(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Pixel-level (precision, recall, F-score in %) of a text mask (thesis Fig. 4.9).

    Empty prediction: precision 0 (nothing was found); F is 0 whenever P + R = 0.
    """
    pred, truth = np.asarray(pred, bool), np.asarray(truth, bool)
    tp = float(np.sum(pred & truth))
    npred, ntrue = float(pred.sum()), float(truth.sum())
    p = tp / npred if npred else 0.0
    r = tp / ntrue if ntrue else 0.0
    f = 100.0 * 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


def evaluate(samples: list[Sample], methods: dict[str, callable], overall: tuple[str, ...] = MAIN_GROUPS) -> dict:
    """``{method: {group: {"precision", "recall", "f", "n"}}}`` with an ``overall`` entry over the
    groups ``overall`` (Table 4.1's :data:`MAIN_GROUPS`; the wider benchmark's all of
    :data:`WIDE_GROUPS`). ``methods`` map names to ``f(image) -> text mask``."""
    out: dict = {}
    for name, fn in methods.items():
        per: dict[str, list] = {}
        for s in samples:
            per.setdefault(s.group, []).append(scores(fn(s.image), s.mask))
        rows = {g: v for g, v in per.items()}
        rows["overall"] = [x for g in overall for x in per.get(g, [])]
        out[name] = {
            g: {
                "precision": float(np.mean([x[0] for x in v])),
                "recall": float(np.mean([x[1] for x in v])),
                "f": float(np.mean([x[2] for x in v])),
                "n": len(v),
            }
            for g, v in rows.items()
            if v
        }
    return out


def grey(image: np.ndarray) -> np.ndarray:
    """(H, W) grey level 0-255 of an sRGB uint8 image (ITU-R BT.601 luma, as the baselines use)."""
    return np.asarray(image, dtype=np.float64) @ np.array([0.299, 0.587, 0.114])


def linear(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 linear radiance of an sRGB uint8 image."""
    return srgb_to_linear(np.asarray(image, dtype=np.float32) / 255.0)


LABELS = {
    "ica": "ICA + picker",
    "ica-thesis": "Proposed (ICA)",
    "bss": "Proposed (SVD BSS)",
    "otsu": "Otsu",
    "sauvola": "Sauvola",
    "kittler": "Kittler",
    "niblack": "Niblack",
}


def format_table(result: dict, n: int, seed: int, ocr_note: str | None = None, wide: bool = False) -> str:
    """Thesis Table 4.1 layout: P, R, F per method and group, with the thesis's ICDAR 2003 numbers;
    ``wide``: the wider benchmark's groups (:data:`WIDE_GROUPS`), which the thesis has no numbers for."""
    order = WIDE_GROUPS if wide else GROUPS
    groups = [g for g in (*order, "overall") if any(g in r for r in result.values())]
    thesis = "" if wide else f"{'thesis (ICDAR 2003)':>24s}"
    head = f"{'method':20s}" + "".join(f"{g:>20s}" for g in groups) + thesis
    sub = f"{'':20s}" + "".join(f"{'P    R     F':>20s}" for _ in groups) + ("" if wide else f"{'P    R     F':>24s}")
    part = "the words the picker was trained on" if seed == TRAINING_SEED else "words no method was trained on"
    title = (
        f"The wider benchmark (pixel level; {n} per group, seed {seed}: {part}; overall = every group)"
        if wide
        else (
            f"Table 4.1 on generated word images (pixel level; {n} per group, seed {seed}; overall = "
            f"{', '.join(MAIN_GROUPS)})"
        )
    )
    lines = [title, head, sub]
    for m, rows in result.items():
        cells = "".join(
            f"{rows[g]['precision']:>9.2f}{rows[g]['recall']:>5.2f}{rows[g]['f']:>6.1f}" if g in rows else f"{'-':>20s}"
            for g in groups
        )
        t = THESIS_TABLE.get(m)
        ref = "" if wide else (f"{t[0]:>13.2f}{t[1]:>5.2f}{t[2]:>6.1f}" if t else f"{'-':>24s}")
        lines.append(f"{LABELS.get(m, m):20s}{cells}{ref}")
    lines.append(
        "P, R: mean per-image precision and recall of text pixels; F = 100 * 2PR / (P + R) per image, averaged "
        "(thesis Fig. 4.9)."
        + (
            ""
            if wide
            else " The failure group (same-colour text, multi-coloured text; Fig. 4.13) is kept out of overall."
        )
    )
    if not wide:
        lines.append("thesis also reports MRF [35]: P .79 R .86 F 80.4 (not implemented here).")
    if ocr_note:
        lines.append(ocr_note)
    return "\n".join(lines)
