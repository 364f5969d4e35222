"""Text binarization by name (``cbm binarize --method``): the default ``ica`` (components ranked by
the trained picker, :mod:`cbm.fitting.text.picker`), the thesis's pipeline (``ica-thesis``, ``bss``:
:mod:`cbm.fitting.text.binarize`) and the colour-channel thresholds.  Above both the picker and the
pipeline it picks from, so neither imports the other's user."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.text.binarize import TextClassifier, baseline, choose, components
from cbm.fitting.text.methods import METHODS
from cbm.fitting.text.picker import pick


def binarize(image: np.ndarray, method: str = "ica", classifier: TextClassifier | None = None) -> np.ndarray:
    """(H, W) bool text mask of an (H, W, 3) image by ``method`` (one of :data:`METHODS`)."""
    if method not in METHODS:
        raise CbmError(f"unknown binarization method '{method}'; choose one of {', '.join(METHODS)}")
    if method == "ica":
        return pick(image).mask
    if method in ("ica-thesis", "bss"):
        return choose(components(image, "fastica" if method == "ica-thesis" else "svd"), classifier).mask
    return baseline(image, method)


def method(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """:func:`binarize` with ``method=name``: one image in, one mask out (for the benchmark)."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(METHODS)}")
    return functools.partial(binarize, method=name)
