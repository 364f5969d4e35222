"""Inscribed text from a multi-light capture (thesis §4.3.1).

Carved or painted text of the surface's own colour shows in one photograph only through its
shadows and shading, which change with the light. Taking the ``L`` grey photos as ``L`` mixtures of
``N = H W`` samples, whitening reduces them by PCA to ``n`` (default 3) directions and FastICA
separates ``n`` components (the shading that follows the light direction, the albedo, the relief
that casts shadows); the most text-like one is chosen by the same connected-component classifier as
the colour binarizer (:func:`cbm.fitting.text.binarize.choose`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.text import binarize, ica

_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


@dataclass(frozen=True)
class Inscription:
    components: np.ndarray  # (n, H, W) float 0-255
    choice: binarize.Choice

    @property
    def text_image(self) -> np.ndarray:
        """(H, W) uint8 chosen component with the text dark, the background light."""
        c = self.components[self.choice.component]
        c = c if self.choice.polarity is binarize.Polarity.DARK else 255.0 - c
        return np.round(c).astype(np.uint8)


def grey_mixtures(capture) -> np.ndarray:
    """(L, H W) float64 luminance of every photo of a :class:`cbm.fitting.capture.capture.Capture`."""
    return np.stack([(capture.photo(i) @ _LUMA).ravel() for i in range(capture.n_lights)]).astype(np.float64)


def separate(capture, n_components: int = 3, seed: int = 0) -> Inscription:
    """ICA of the capture's photos; the classifier picks the text component."""
    if capture.n_lights < 2:
        raise CbmError(
            f"{capture.spec.source}: {capture.n_lights} photo; inscription separation needs at least 2 lights"
        )
    n = min(n_components, capture.n_lights)
    h, w = capture.shape
    sep = ica.fastica(grey_mixtures(capture), n_components=n, seed=seed)
    comps = np.stack([binarize.stretch(s).reshape(h, w) for s in sep.sources])
    return Inscription(comps, binarize.choose(comps))
