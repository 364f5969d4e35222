"""The main jobs, shared by the CLI, the demo and the benchmarks: fit a capture, evaluate it.

``fit_capture`` turns a loaded capture into a :class:`~fitting.modelfile.Model` holding every
requested model; ``evaluate_heldout`` renders each model at the lights of a held-out capture and
compares with its photos.
"""

from __future__ import annotations

import resource
import time
from dataclasses import dataclass, field

import numpy as np

from . import ptm
from .capture import Capture
from .cbm import CBMOptions, fit_cbm
from .errors import CbmError
from .evaluate import ErrorStats, error_stats, render
from .lights import Light, make_light
from .modelfile import Model

AVAILABLE_MODELS = ("ptm", "cbm")


@dataclass
class FitOptions:
    models: tuple[str, ...] = AVAILABLE_MODELS
    rows: int | None = None  # tile height; None: about 32 MB of float32 per tile
    progress: bool | None = None
    cbm: CBMOptions = field(default_factory=CBMOptions)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass
class FitReport:
    seconds: dict[str, float] = field(default_factory=dict)
    rmse: dict[str, float] = field(default_factory=dict)
    peak_mb: float = 0.0


def fit_capture(capture: Capture, options: FitOptions = FitOptions()) -> tuple[Model, FitReport]:
    """Fit every model in ``options.models``; returns the model and a timing/error report."""
    unknown = [m for m in options.models if m not in AVAILABLE_MODELS]
    if unknown:
        raise CbmError(f"--models: unknown model {', '.join(unknown)}; choose from {', '.join(AVAILABLE_MODELS)}")
    channels: dict[str, np.ndarray] = {}
    report = FitReport()
    extra: dict = {}
    meta_cbm: dict = {}
    for name in options.models:
        t0 = time.perf_counter()
        if name == "ptm":
            fit = ptm.fit_ptm(capture, options.rows, options.progress)
            channels.update(fit.channels())
            normals = ptm.ptm_normals(fit.coeffs)
            for i, c in enumerate("xyz"):
                channels[f"ptm.normal.{c}"] = normals[..., i]
            report.rmse[name] = fit.rmse
        elif name == "cbm":
            cbm_opts = CBMOptions(**{**options.cbm.__dict__, "rows": options.rows, "progress": options.progress})
            fit = fit_cbm(capture, cbm_opts)
            channels.update(fit.channels)
            channels.update(fit.extra)
            extra["cbm"] = {"shadow_rule": cbm_opts.shadow_rule, "thresholds": fit.thresholds}
            meta_cbm = fit.meta()
            report.rmse[name] = fit.rmse
        report.seconds[name] = time.perf_counter() - t0
    report.peak_mb = peak_rss_mb()
    meta = {
        **({"cbm": meta_cbm} if "cbm" in options.models else {}),
        "color_space": capture.color_space,
        "source": str(capture.spec.source),
        "scale": capture.scale,
        "lights": [list(map(float, d)) for d in capture.directions],
        "fit": {"models": list(options.models), **extra},
        "errors": {m: {"train_rmse_linear": r} for m, r in report.rmse.items()},
        "separation": "nayar" if capture.has_patterns else "approximate",
    }
    return Model(channels, meta), report


def capture_lights(capture: Capture) -> list[Light]:
    """The capture's light directions as unit-intensity white lights."""
    return [make_light(d) for d in capture.directions]


@dataclass
class HeldoutResult:
    """Per model: error statistics over all held-out photos, and per light."""

    overall: dict[str, ErrorStats]
    per_light: dict[str, list[ErrorStats]]
    renders: dict[str, list[np.ndarray]]  # linear (H, W, 3) per model per light
    photos: list[np.ndarray]

    def as_dict(self) -> dict:
        return {m: {"overall": s.as_dict(), "per_light": [p.as_dict() for p in self.per_light[m]]}
                for m, s in self.overall.items()}


def evaluate_heldout(model: Model, heldout: Capture, models: tuple[str, ...] | None = None,
                     keep_renders: bool = False) -> HeldoutResult:
    """Render each model at the held-out lights and compare with the held-out photos."""
    if heldout.shape != model.shape:
        raise CbmError(
            f"{heldout.spec.source}: held-out photos are {heldout.shape[1]}x{heldout.shape[0]} but the model is "
            f"{model.shape[1]}x{model.shape[0]}; fit and evaluate at one --scale")
    models = tuple(models or model.models)
    for m in models:
        model.require(m)
    tile = heldout.tile(0, heldout.shape[0])
    photos = list(tile.full)
    renders = {m: [] for m in models}
    per_light = {m: [] for m in models}
    for i, light in enumerate(capture_lights(heldout)):
        for m in models:
            img = render(model, m, [light])
            per_light[m].append(error_stats(img, photos[i], model.color_space, tile.valid[i]))
            if keep_renders:
                renders[m].append(img)
    overall = {}
    for m in models:
        imgs = renders[m] if keep_renders else [render(model, m, [l]) for l in capture_lights(heldout)]
        overall[m] = error_stats(np.stack(imgs), tile.full, model.color_space, tile.valid)
    return HeldoutResult(overall, per_light, renders, photos if keep_renders else [])


def format_table(result: HeldoutResult, title: str = "") -> str:
    """The held-out error table (8-bit units), one row per model."""
    head = f"{'model':<6} {'RMSE':>7} {'PSNR':>7} {'mean':>7} {'Q25':>7} {'median':>7} {'Q75':>7} {'P99':>7} {'outliers':>9}"
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for m, s in result.overall.items():
        lines.append(f"{m:<6} {s.rmse:7.2f} {s.psnr:7.2f} {s.mean:7.2f} {s.q25:7.2f} {s.median:7.2f} "
                     f"{s.q75:7.2f} {s.p99:7.2f} {100 * s.outliers:8.2f}%")
    return "\n".join(lines)
