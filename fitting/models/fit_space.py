"""Each linear basis (PTM, HSH, RBF) fitted in its better space for the capture: linear radiance or
the stored display values, whichever renders the capture's own lights better when they are left out.

Neither space wins everywhere: display values weigh the dark samples more and keep a polynomial
from overshooting into shadow, linear radiance adds lights as light adds, which matters for an HSH
on some surfaces (docs/results.md, "Fit space").  :func:`choose` fits the basis in both spaces
:data:`CV_FOLDS` times on the capture's photos but every fifth light, on a subsample of its pixels
(:data:`CV_ROWS` rows spread down the image, at most :data:`CV_PIXELS` pixels), renders the lights
left out and keeps the space whose renders are nearer the photos in display values (the error
people see); the kind's ``default_space`` where the two tie or too few lights are left to fit.  A
fit in row bands (:mod:`cbm.fitting.jobs.parts`) makes the choice once from the same rows of the
whole image (:func:`parts`), so its parts and a whole fit agree.  ``--space`` skips it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from cbm.fitting.capture.capture import Capture, CaptureSpec
from cbm.fitting.core import colour
from cbm.fitting.core.errors import CaptureError
from cbm.fitting.core.lights import make_light
from cbm.fitting.models import registry
from cbm.fitting.models.model import Model

#: the cross-validation of a choice by leaving lights out (this one and the default CBM's lobe
#: significance): folds of the lights, rows spread down the image, at most this many pixels
CV_FOLDS, CV_ROWS, CV_PIXELS = 5, 16, 4096


@dataclass(frozen=True)
class SpaceChoice:
    """The space chosen and what each cost: RMS of the left-out lights' renders against their
    photos, display values 0..1 (None where the capture has too few lights to leave any out)."""

    space: str
    rms: dict[str, float] | None = None

    def as_dict(self) -> dict:
        return {"chosen": self.space, "left_out_rms": self.rms}


def sample_rows(height: int) -> list[tuple[int, int]]:
    """The rows (each as [r, r + 1)) :func:`choose` looks at: :data:`CV_ROWS` spread evenly down
    an image ``height`` rows high (all of a smaller one)."""
    rows = sorted({min(height - 1, int((k + 0.5) * height / CV_ROWS)) for k in range(CV_ROWS)})
    return [(r, r + 1) for r in rows]


@functools.lru_cache(maxsize=1)
def sampled_capture(spec: CaptureSpec, scale: float, height: int) -> Capture:
    """The rows of :func:`sample_rows` of every photo of ``spec`` at ``scale``, one after another:
    what the image-wide steps of a fit in row bands look at (:func:`parts`, the default CBM's lobe
    significance), read once for all of them (:func:`cbm.fitting.jobs.parts.whole_steps` lets it go)."""
    from cbm.fitting.capture.load import load_spec

    return load_spec(spec, scale, rows=sample_rows(height))


def folds(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The :data:`CV_FOLDS` folds of ``n`` lights: (the lights fitted, every fifth left out) each
    (a mask, not ``np.setdiff1d``, which imports ``numpy.ma``: a tenth of a second of a small fit)."""
    out = []
    for f in range(CV_FOLDS):
        left = np.arange(f, n, CV_FOLDS)
        kept = np.ones(n, bool)
        kept[left] = False
        out.append((np.flatnonzero(kept), left))
    return out


def _part(capture: Capture, lights: np.ndarray, rows: np.ndarray, step: int) -> Capture:
    """The capture's ``lights`` on its ``rows``, every ``step``-th column, in memory."""

    def take(a):  # the rows first: a big (or spilled) stack is never copied whole
        return None if a is None else np.ascontiguousarray(a[:, rows][lights][:, :, ::step])

    spec = CaptureSpec(
        capture.spec.source,
        tuple(capture.spec.lights[i] for i in lights),
        capture.spec.color_space,
        capture.spec.lit_fraction,
        capture.spec.black_level,
    )
    return Capture(spec, take(capture.images), take(capture.pattern_max), take(capture.pattern_min), capture.scale)


def choose(capture: Capture, name: str, options, sampled: bool = False) -> SpaceChoice:
    """Basis ``name``'s fit space for ``capture`` (see the module docstring); ``sampled``: the
    capture holds just the rows of :func:`sample_rows`, one after another (a fit in parts)."""
    from cbm.fitting.models.reference import at_lights
    from cbm.fitting.models.settings import FIT_SPACES

    kind = registry.kind(name)
    preferred = kind.default_space
    n = capture.n_lights
    h, w = capture.shape
    rows = np.arange(h) if sampled else np.array([r for r, _ in sample_rows(h)])
    step = max(1, -(-len(rows) * w // CV_PIXELS))
    quiet = replace(options, progress=False, scratch=None)
    everything = _part(capture, np.arange(n), rows, step)
    truth = everything.tile(0, len(rows), "display")
    sse = dict.fromkeys(FIT_SPACES, 0.0)
    count = 0
    for kept, out in folds(n):
        train = _part(everything, kept, np.arange(len(rows)), 1)
        seen = truth.valid[out][..., None]
        count += int(seen.sum()) * 3
        for space in FIT_SPACES:
            try:
                fitted = kind.fit(train, quiet, space, None)
            except CaptureError:  # too few lights left for the basis: nothing to choose by
                return SpaceChoice(preferred)
            model = Model(fitted.channels, {name: fitted.meta, "color_space": capture.color_space})
            renders = at_lights(model, name, [make_light(capture.directions[i]) for i in out])
            shown = colour.encode(np.maximum(renders, 0.0), capture.color_space)
            d = np.clip(shown, 0.0, 1.0) - truth.full[out]
            sse[space] += float((d * d * seen).sum(dtype=np.float64))
    rms = {s: float(np.sqrt(e / max(count, 1))) for s, e in sse.items()}
    best = min(rms, key=lambda s: (rms[s], s != preferred))
    return SpaceChoice(best, rms)


def _whole(name: str):
    def whole(spec: CaptureSpec, scale: float, options, shape: tuple[int, int]) -> SpaceChoice | None:
        if options.space is not None:
            return None
        return choose(sampled_capture(spec, scale, shape[0]), name, options, sampled=True)

    return whole


def parts(name: str) -> registry.PartSteps:
    """Basis ``name``'s image-wide step of a fit in row bands: its space, chosen from the rows of
    :func:`sample_rows` of the whole image; each part's fit is given it as its ``band``."""
    return registry.PartSteps(whole=_whole(name), part=lambda options, step, rows: (options, step))


_WORDS = {"linear": "linear radiance", "display": "display values"}


def describe(model: Model, name: str) -> str | None:
    """The fit space of basis ``name`` of a fitted model file and how it was chosen (``cbm info``,
    the viewer's model panel); None for one imported from an RTI file."""
    fit = model.meta.get("fit")
    if not isinstance(fit, dict) or name not in (fit.get("models") or ()):
        return None
    space = (model.meta.get(name) or {}).get("space")
    if space not in _WORDS:
        return None
    choice = fit[name].get("space") if isinstance(fit.get(name), dict) else None
    if not isinstance(choice, dict):
        return f"fitted to {_WORDS[space]}, as --space said"
    rms = choice.get("left_out_rms")
    if not isinstance(rms, dict) or not all(isinstance(rms.get(s), (int, float)) for s in _WORDS):
        return f"fitted to {_WORDS[space]} (too few lights to leave some out and compare)"
    return (
        f"fitted to {_WORDS[space]}, which rendered its lights better left out (RMS error at them "
        f"{rms['display']:.4f} fitted to display values, {rms['linear']:.4f} to linear radiance)"
    )
