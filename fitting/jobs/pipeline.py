"""The fit pipeline, shared by the fit job, the demo and the benchmarks: ``fit_capture`` turns a
loaded capture into a :class:`~cbm.fitting.models.model.Model` holding every requested model, each
fitted by its kind in the registry, in its fit space (the held-out evaluation is
:mod:`cbm.fitting.evaluation.heldout`'s).
"""

from __future__ import annotations

import contextlib
import resource
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.progress import Progress
from cbm.fitting.models import fit_space
from cbm.fitting.models.model import Model
from cbm.fitting.models.registry import kinds
from cbm.fitting.models.settings import FIT_SPACES, FitOptions


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass
class FitReport:
    seconds: dict[str, float] = field(default_factory=dict)
    rmse: dict[str, float] = field(default_factory=dict)
    peak_mb: float = 0.0
    #: a part's share of each model's calibration subsample (``Fitted.samples``), by model
    samples: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


def compile_notice(options: FitOptions):
    """The first fit after an install compiles the kernels (the models whose kinds are ``compiled``;
    the others never load numba, a second of start-up): a notice says so, or the bar seems stuck."""
    known = kinds()
    if not any(known[m].compiled for m in options.models if m in known):
        return contextlib.nullcontext()
    from cbm.fitting.numerics import kernels

    return kernels.compile_notice(sys.stderr.isatty() if options.progress is None else bool(options.progress))


def fit_capture(
    capture: Capture, options: FitOptions = FitOptions(), bands: dict | None = None
) -> tuple[Model, FitReport]:
    """Fit every model in ``options.models``; returns the model and a timing/error report.
    ``bands``: the capture is a band of rows of a bigger one, fitted as a part of it; by model, what
    its kind's ``parts.part`` gives its fit of the part (:mod:`cbm.fitting.jobs.parts`)."""
    known = kinds()
    unknown = [m for m in options.models if m not in known]
    if unknown:
        raise CbmError(f"--models: unknown model {', '.join(unknown)}; choose from {', '.join(known)}")
    if options.space is not None and options.space not in FIT_SPACES:
        raise CbmError(f"--space {options.space}: choose from {', '.join(FIT_SPACES)}")
    channels: dict[str, np.ndarray] = {}
    report = FitReport()
    sections: dict = {}  # meta[model]: each model's own
    extra: dict = {}  # meta["fit"][model]
    with compile_notice(options):
        for name in options.models:
            kind = known[name]
            # the step running, as a window shows it, from the start: before the model's own bar
            with Progress(1, f"fitting {kind.title}", enabled=False):
                t0 = time.perf_counter()
                band = (bands or {}).get(name)
                choice = None
                if kind.chooses_space and options.space is None:
                    # a linear basis in its better space for this capture (a part's is the whole's)
                    choice = band if band is not None else fit_space.choose(capture, name, options)
                    space, band = choice.space, None
                else:
                    space = None if kind.default_space is None else options.space or kind.default_space
                fitted = kind.fit(capture, options, space, band)
                channels.update(fitted.channels)
                sections[name] = fitted.meta
                if choice is not None:
                    extra[name] = {**(fitted.fit_meta or {}), "space": choice.as_dict()}
                elif fitted.fit_meta is not None:
                    extra[name] = fitted.fit_meta
                if fitted.samples is not None:
                    report.samples[name] = fitted.samples
                report.rmse[name] = fitted.rmse
            report.seconds[name] = time.perf_counter() - t0
    report.peak_mb = peak_rss_mb()
    meta = {
        **sections,
        "color_space": capture.color_space,
        "source": str(capture.spec.source),
        "scale": capture.scale,
        "lights": [list(map(float, d)) for d in capture.directions],
        "fit": {"models": list(options.models), **extra},
        # in each model's fit space (meta[model]["space"]): linear radiance or display values
        "errors": {m: {"train_rmse": r} for m, r in report.rmse.items()},
        "separation": "nayar" if capture.has_patterns else "approximate",
    }
    return Model(channels, meta), report
