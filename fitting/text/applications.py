"""Applications of the colour-channel ICA (thesis §4.3.2-4.3.3): edge detection on the most
text-like independent component, and shadow masks from a single photo.

Edges (Fig. 4.19): Canny on the grey image finds the text's edges and every luminance step beside
them (cast-shadow boundaries, texture). The text component of the R, G, B channels (chosen by the
connected-component classifier of :mod:`cbm.fitting.text.binarize`) has the shadow separated out, so
Canny on it keeps the word boundaries and drops most of the rest.

Shadows (Fig. 4.20): a cast shadow scales the radiance of every channel by the same factor, so in
log R, log G, log B it adds one binary source along ``(1, 1, 1)``; its log-chromaticities
``log(R/G)`` and ``log(B/G)`` are unchanged. ICA of the log channels separates that source; the
shadow component is the one that follows log-luminance and not log-chromaticity, thresholded by Otsu.

References
----------
J. Canny, "A computational approach to edge detection", IEEE PAMI 8(6):679-698, 1986.
https://doi.org/10.1109/TPAMI.1986.4767851
G. D. Finlayson, S. D. Hordley, C. Lu and M. S. Drew, "On the removal of shadows from images",
IEEE PAMI 28(1):59-68, 2006 (thesis ref. [16]). https://doi.org/10.1109/TPAMI.2006.18
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from cbm.fitting.text import binarize, ica, threshold

#: Canny hysteresis thresholds as multiples of the Otsu threshold ``t`` of the (lightly blurred)
#: 0-255 input, ``lo = 0.5 t``, ``hi = t`` (M. Fang et al., "The study on an application of Otsu
#: method in Canny operator", ISIP 2009): a step must be about as large as the split between the
#: image's two grey-level classes, so text/background steps pass and texture ripples do not
CANNY_LO, CANNY_HI = 0.5, 1.0
#: Gaussian blur (pixels) before Canny: separation amplifies 8-bit and sensor noise
EDGE_SIGMA = 1.0
#: darkest linear value the log is taken of (an 8-bit step): keeps log finite on black pixels
_LOG_FLOOR = 1.0 / 255.0


def canny(grey: np.ndarray) -> np.ndarray:
    """(H, W) bool Canny edges of a 0-255 grey image, thresholds ``CANNY_LO/HI x`` its Otsu threshold
    after a Gaussian blur of ``EDGE_SIGMA`` (OpenCV's ``cv2.Canny``, 3x3 Sobel, L2 gradient)."""
    import cv2

    g = ndimage.gaussian_filter(np.asarray(grey, np.float64), EDGE_SIGMA)
    u8 = np.clip(np.round(g), 0, 255).astype(np.uint8)
    t = float(threshold.otsu_threshold(np.bincount(u8.ravel(), minlength=256)))
    # floor at 1 grey level: Otsu of a mostly black image can be 0, and thresholds of 0 mark everything
    lo, hi = max(1.0, CANNY_LO * t), max(2.0, CANNY_HI * t)
    return cv2.Canny(u8, lo, hi, L2gradient=True) > 0


@dataclass(frozen=True)
class Edges:
    plain: np.ndarray  # (H, W) bool, Canny on the grey image
    ica: np.ndarray  # (H, W) bool, Canny on the chosen independent component
    component: np.ndarray  # (H, W) float 0-255, the component Canny ran on
    components: np.ndarray  # (k, H, W) float 0-255, all independent components
    index: int  # which of ``components`` was chosen


def ica_edges(image: np.ndarray, seed: int = 0) -> Edges:
    """Canny on the grey image vs Canny on the most text-like independent component of its
    R, G, B channels (thesis Fig. 4.19). ``image`` : (H, W, 3) uint8/uint16/float 0-1."""
    comps = binarize.components(image, seed=seed)
    choice = binarize.choose(comps)
    comp = comps[choice.component]
    return Edges(canny(binarize.threshold_grey(image)), canny(comp), comp, comps, choice.component)


def _log_rgb(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) float64 log of the linear radiance (sRGB decoded for integer images)."""
    from cbm.fitting.core.colour import srgb_to_linear

    image = binarize._check_image(image)
    f = binarize.to_float01(image)
    lin = srgb_to_linear(f) if image.dtype.kind in "ui" else f
    # clip: log of 0 (black, clipped shadows) is -inf
    return np.log(np.clip(np.asarray(lin, np.float64), _LOG_FLOOR, None))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    d = np.sqrt((a * a).sum() * (b * b).sum())
    # guard: a constant channel (grey image's chromaticity) correlates with nothing
    return float((a * b).sum() / d) if d > 0 else 0.0


@dataclass(frozen=True)
class ShadowMask:
    mask: np.ndarray  # (H, W) bool, True in shadow
    component: np.ndarray  # (H, W) float64, the shadow component, oriented so shadow is low
    index: int  # which source of the separation it is
    scores: np.ndarray  # (3,) |corr with log L| - max |corr with log chromaticity|


def shadow_mask(image: np.ndarray, seed: int = 0, sigma: float = 1.0) -> ShadowMask:
    """Shadow mask of one photo from ICA of its log R, G, B (thesis §4.3.3, Fig. 4.20).

    Rule: with ``l = (log R + log G + log B) / 3`` (log-luminance) and the log-chromaticities
    ``c1 = log R - log G``, ``c2 = log B - log G``, each source ``s_i`` scores

    ::

        score_i = |corr(s_i, l)| - max(|corr(s_i, c1)|, |corr(s_i, c2)|)

    the best scoring source is the shadow, signed so it correlates positively with ``l``; after a
    Gaussian blur of ``sigma`` pixels, Otsu splits it and the dark class is the shadow.
    """
    v = _log_rgb(image)
    h, w, _ = v.shape
    x = v.reshape(-1, 3).T
    sep = ica.fastica(x, seed=seed)
    lum = x.mean(axis=0)
    c1, c2 = x[0] - x[1], x[2] - x[1]
    scores = np.array([abs(_corr(s, lum)) - max(abs(_corr(s, c1)), abs(_corr(s, c2))) for s in sep.sources])
    k = int(np.argmax(scores))
    s = sep.sources[k] * (1.0 if _corr(sep.sources[k], lum) >= 0 else -1.0)
    comp = s.reshape(h, w)
    g = binarize.stretch(ndimage.gaussian_filter(comp, sigma) if sigma > 0 else comp)
    t = threshold.global_threshold(g, "otsu")
    return ShadowMask(threshold.apply(g, t, threshold.Polarity.DARK), comp, k, scores)


def edges_png(mask: np.ndarray) -> np.ndarray:
    """White edges (255) on black, (H, W, 3) uint8."""
    g = np.where(np.asarray(mask, bool), 255, 0).astype(np.uint8)
    return np.repeat(g[:, :, None], 3, axis=2)


def edges_picture(image: np.ndarray, edges: Edges) -> np.ndarray:
    """(image | Canny | ICA + Canny) side by side, uint8, captions above (thesis Fig. 4.19)."""
    from cbm.fitting.evaluation.pictures import labelled_row

    f = binarize.to_float01(binarize._check_image(image))
    rgb = np.clip(np.round(f * 255), 0, 255).astype(np.uint8)
    return labelled_row(
        [rgb, edges_png(edges.plain), edges_png(edges.ica)],
        ["image", f"Canny ({edges.plain.sum()} px)", f"ICA {edges.index} + Canny ({edges.ica.sum()} px)"],
    )


#: pixels the viewer's component view fits its unmixing on (a regular stride through the image);
#: applying the unmixing to every pixel is cheap, the fixed-point iterations are not
VIEW_SAMPLES = 1 << 16


def component_view(
    rgb: np.ndarray, index: int, seed: int = 0, max_samples: int = VIEW_SAMPLES, mask: np.ndarray | None = None
) -> np.ndarray:
    """Independent component ``index`` (0, 1, 2) of an (H, W, 3) float image's R, G, B as (H, W)
    float32 grey in 0..1 (the viewer's IC view): symmetric FastICA (``seed``) fitted on at most
    ``max_samples`` pixels (every k-th), applied to all, signed to correlate positively with the
    channel mean (so it reads like the image), stretched between its 0.5 and 99.5 percentiles.
    With ``mask`` (H, W) bool, only its pixels are separated and stretched; the others are 0 (the
    background around a model is no part of its picture).
    Raises :class:`CbmError` when the image has fewer than ``index + 1`` independent directions."""
    from cbm.fitting.core.errors import CbmError

    rgb = np.asarray(rgb, np.float64)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise CbmError(f"the component view wants an (H, W, 3) image, got shape {rgb.shape}")
    h, w, _ = rgb.shape
    if mask is not None:
        inside = np.asarray(mask, bool).reshape(-1)
        if inside.sum() < 8:
            raise CbmError("the model covers too little of the view for its components; zoom in")
        out = np.zeros(h * w, np.float32)
        out[inside] = component_view(rgb.reshape(-1, 1, 3)[inside], index, seed, max_samples).reshape(-1)
        return out.reshape(h, w)
    x = rgb.reshape(-1, 3).T
    step = max(1, -(-x.shape[1] // max_samples))
    sep = ica.fastica(x[:, ::step], seed=seed)
    if not 0 <= index < len(sep.sources):
        raise CbmError(
            f"the view has {len(sep.sources)} independent component(s) (a grey or flat picture has fewer "
            f"than 3); there is no component {index + 1}"
        )
    s = sep.unmixing[index] @ (x - sep.mean[:, None])
    s = s if _corr(s, x.mean(axis=0)) >= 0 else -s
    return (binarize.stretch(s) / 255.0).astype(np.float32).reshape(h, w)
