"""Held-out evaluation, shared by the CLI, the demo and the research scripts:
``evaluate_heldout`` renders each model of a model file at the lights of a held-out capture and
compares with its photos (pooled errors, and mPSNR: the mean of each held-out photo's PSNR), with
the thesis CBM's components against a simulator's truth where it has one; ``heldout_split`` parts
a capture's photos into training and held-out ones (``light_subset`` writes any selection); the
error and separation tables.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.capture.files import lp_text, read_spec
from cbm.fitting.core.atomic import write_text
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import Light, make_light
from cbm.fitting.evaluation.metrics import ErrorStats, error_stats, highlight_recall, sharpness, ssim
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import render
from cbm.fitting.models.settings import GLOBAL_MODELS


def heldout_split(
    source: str | Path, folder: str | Path, every: int = 9, first: int = 4, count: int = 8
) -> tuple[Path, Path]:
    """Split a capture's photos into ``folder/train.lp`` and ``folder/heldout.lp``: every ``every``-th
    light from the ``first`` (at most ``count`` of them) held out, the others for training.

    Image paths are written relative to ``folder``, directions to 9 decimals.  Returns both paths.
    """
    n = len(read_spec(source).lights)
    held = set(range(first, n, every)[:count])
    folder = Path(folder)
    train = light_subset(source, folder / "train.lp", lambda i, _: i not in held)
    return train, light_subset(source, folder / "heldout.lp", lambda i, _: i in held)


def light_subset(source: str | Path, path: str | Path, keep) -> Path:
    """Write ``path``, a light file of the photos of capture ``source`` for which ``keep(index,
    direction)`` is true, their image paths relative to its folder.  Returns ``path``."""
    import os

    spec = read_spec(source)
    path = Path(path)
    base = path.parent.resolve()
    rows = [i for i, light in enumerate(spec.lights) if keep(i, np.asarray(light.direction))]
    if not rows:
        raise CbmError(f"{source}: no light of its {len(spec.lights)} is kept for {path.name}")
    names = [Path(os.path.relpath(spec.lights[i].image.resolve(), base)).as_posix() for i in rows]
    dirs = np.array([spec.lights[i].direction for i in rows])
    write_text(path, lp_text(names, dirs, digits=9))
    return path


def capture_lights(capture: Capture) -> list[Light]:
    """The capture's light directions as unit-intensity white lights."""
    return [make_light(d) for d in capture.directions]


@dataclass
class HeldoutResult:
    """Per model: error statistics over all held-out photos, per light, and image measures."""

    overall: dict[str, ErrorStats]
    per_light: dict[str, list[ErrorStats]]
    renders: dict[str, list[np.ndarray]]  # linear (H, W, 3) per model per light
    photos: list[np.ndarray]
    measures: dict[str, dict[str, float]] = field(default_factory=dict)  # sharpness ratio, SSIM, highlights
    truth: dict[str, object] = field(default_factory=dict)  # shadow IoU, Table 3.1, two lights

    def as_dict(self) -> dict:
        out = {
            m: {
                "overall": s.as_dict(),
                "per_light": [p.as_dict() for p in self.per_light[m]],
                **self.measures.get(m, {}),
            }
            for m, s in self.overall.items()
        }
        return {"models": out, "truth": self.truth}


#: a held-out photo whose mean gradient is below this (8-bit levels a pixel) is flat: a render's
#: sharpness relative to it says nothing (a ratio over ~0), so it is left out of the ratio
FLAT_SHARPNESS = 0.05


def sharpness_ratio(pairs, color_space: str) -> float:
    """Mean over (render, photo) pairs of sharpness(render) / sharpness(photo), leaving out flat
    photos (:data:`FLAT_SHARPNESS`); NaN when every photo is flat."""
    ratios = [sharpness(r, color_space) / s for r, p in pairs if (s := sharpness(p, color_space)) >= FLAT_SHARPNESS]
    return float(np.mean(ratios)) if ratios else float("nan")


def evaluate_heldout(
    model: Model,
    heldout: Capture,
    models: tuple[str, ...] | None = None,
    keep_renders: bool = False,
    truth_dir: Path | None = None,
) -> HeldoutResult:
    """Render each model at the held-out lights and compare with the held-out photos.

    ``truth_dir`` (a simulation's ``heldout/truth``) adds the measures that need the true
    components: shadow IoU, the global models against the true global (Table 3.1), and two lights
    at once against the sum of two photos (Fig. 3.13).
    """
    if heldout.shape != model.shape:
        raise CbmError(
            f"{heldout.spec.source}: held-out photos are {heldout.shape[1]}x{heldout.shape[0]} but the model is "
            f"{model.shape[1]}x{model.shape[0]}; fit and evaluate at one --scale"
        )
    models = tuple(models or model.models)
    for m in models:
        model.require(m)
    tile = heldout.tile(0, heldout.shape[0])
    lights = capture_lights(heldout)
    cs = model.color_space
    renders = {m: [render(model, m, [l]) for l in lights] for m in models}
    per_light = {m: [error_stats(r, tile.full[i], cs, tile.valid[i]) for i, r in enumerate(renders[m])] for m in models}
    overall = {m: error_stats(np.stack(renders[m]), tile.full, cs, tile.valid) for m in models}
    measures = {}
    for m in models:
        pairs = list(zip(renders[m], tile.full))
        measures[m] = {
            # PSNR as the field reports it: the mean over the held-out photos of each one's PSNR
            "psnr_mean": float(np.mean([s.psnr for s in per_light[m]])),
            "sharpness_ratio": sharpness_ratio(pairs, cs),
            "ssim": float(np.mean([ssim(r, p, cs) for r, p in pairs])),
            "highlight_recall": float(np.mean([highlight_recall(r, p, cs) for r, p in pairs])),
        }
    result = HeldoutResult(
        overall, per_light, renders if keep_renders else {}, list(tile.full) if keep_renders else [], measures
    )
    if truth_dir is not None and Path(truth_dir).is_dir():
        result.truth = _truth_measures(model, models, lights, tile.full, Path(truth_dir))
    return result


def _truth_image(path: Path, shape: tuple[int, int], read, skipped: list[str]) -> np.ndarray | None:
    """``read(path)`` when it is a readable image of ``shape`` (H, W); else None, and why in ``skipped``."""
    if not path.is_file():
        skipped.append(f"{path.name}: missing")
        return None
    try:
        img = read(path)
    except CbmError as exc:
        skipped.append(str(exc))
        return None
    if img.shape[:2] != shape:
        skipped.append(f"{path.name}: {img.shape[1]}x{img.shape[0]}, not {shape[1]}x{shape[0]}")
        return None
    return img


def _truth_measures(model: Model, models, lights: list[Light], photos: np.ndarray, truth_dir: Path) -> dict:
    """The measures against a simulator's true components in ``truth_dir`` (``NNN_shadow.png``,
    ``NNN_global.exr``), each from the files that are there and fit; ``out["skipped"]`` lists the
    rest (a ``truth/`` folder of something else is then skipped, not an error)."""
    from cbm.fitting.core.images import read_exr_rgb, read_image

    cs = model.color_space
    out: dict[str, object] = {}
    skipped: list[str] = []
    if "cbm" in models and model.cbm_variant == "thesis":  # the variant with a shadow term and a global shape
        ious = []
        for i, light in enumerate(lights):
            true_shadow = _truth_image(truth_dir / f"{i:03d}_shadow.png", model.shape, read_image, skipped)
            if true_shadow is not None:
                true_shadow = true_shadow[..., 0] < 128
                ours = render(model, "cbm", [light], component="shadow")[..., 0] < 0.5
                union = (true_shadow | ours).sum()
                ious.append(float((true_shadow & ours).sum() / union) if union else 1.0)
        if ious:
            out["shadow_iou"] = float(np.mean(ious))
        table = {}
        truths = [
            _truth_image(truth_dir / f"{i:03d}_global.exr", model.shape, read_exr_rgb, skipped)
            for i in range(len(lights))
        ]
        for gm in GLOBAL_MODELS:
            view = global_view(model, gm)
            if view is None:
                continue
            errs = [
                error_stats(render(view, "cbm", [light], component="global"), truth, cs).rmse
                for light, truth in zip(lights, truths)
                if truth is not None
            ]
            if errs:
                table[gm] = float(np.mean(errs))
        if table:
            out["global_rmse"] = table
    if skipped:
        out["skipped"] = skipped
    if len(lights) >= 2:
        # two lights at once (Fig. 3.13): the pair farthest apart, against the sum of their photos
        d = np.array([l.direction for l in lights])
        i, j = np.unravel_index(np.argmin(d @ d.T), (len(d), len(d)))
        both = photos[i] + photos[j]
        out["two_lights"] = {
            "lights": [int(i), int(j)],
            **{m: error_stats(render(model, m, [lights[i], lights[j]]), both, cs).rmse for m in models},
        }
    return out


def global_view(model: Model, global_model: str) -> Model | None:
    """The model with its global term replaced by a stored alternative (or itself), or None."""
    from cbm.fitting.models.cbm.fit import alternative_channels

    main = model.meta.get("cbm", {}).get("global_model", "gaussian")
    if global_model == main:
        return model
    names = alternative_channels(global_model)
    if not all(n in model.channels for n in names):
        return None
    channels = dict(model.channels)
    channels.update({f"cbm.global.{c}": model.channels[n] for c, n in zip("abcdekRGB", names)})
    meta = {**model.meta, "cbm": {**model.meta.get("cbm", {}), "global_model": global_model}}
    return Model(channels, meta, model.path)


def format_table(result: HeldoutResult, title: str = "") -> str:
    """The held-out error table (8-bit units), one row per model, and the truth measures."""
    head = (
        f"{'model':<6} {'RMSE':>6} {'PSNR':>6} {'mPSNR':>6} {'mean':>6} {'Q25':>6} {'median':>6} {'Q75':>6} {'P99':>6} "
        f"{'outliers':>8} {'>25':>6} {'sharp':>6} {'SSIM':>6} {'hilite':>6}"
    )
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for m, s in result.overall.items():
        x = result.measures.get(m, {})
        lines.append(
            f"{m:<6} {s.rmse:6.2f} {s.psnr:6.2f} {x.get('psnr_mean', np.nan):6.2f} "
            f"{s.mean:6.2f} {s.q25:6.2f} {s.median:6.2f} "
            f"{s.q75:6.2f} {s.p99:6.2f} {100 * s.outliers:7.2f}% {100 * s.gross:5.2f}% "
            f"{x.get('sharpness_ratio', np.nan):6.2f} "
            f"{x.get('ssim', np.nan):6.3f} {x.get('highlight_recall', np.nan):6.2f}"
        )
    lines.append(
        "PSNR: of all photos pooled; mPSNR: the mean of each photo's PSNR (as RTI papers report it);\n"
        "outliers: beyond the box plot's whisker (Q3 + 1.5 IQR, Fig. 3.11); >25: off by more than 25 levels;\n"
        "sharp: mean gradient of render / photo; hilite: share of the photo's highlights the render shows"
    )
    t = result.truth
    if "shadow_iou" in t:
        lines.append(f"shadow IoU of the CBM mask with the true shadows: {t['shadow_iou']:.3f}")
    if "global_rmse" in t:
        lines.append(
            "global term vs true global (Table 3.1), RMSE 8-bit: "
            + ", ".join(f"{k} {v:.2f}" for k, v in t["global_rmse"].items())
        )
    if "two_lights" in t:
        tl = t["two_lights"]
        lines.append(
            f"two lights at once (held-out {tl['lights'][0]} + {tl['lights'][1]}) vs sum of photos, RMSE: "
            + ", ".join(f"{m} {tl[m]:.2f}" for m in result.overall)
        )
    if "skipped" in t:
        s = t["skipped"]
        lines.append(f"truth files skipped ({len(s)}): " + "; ".join(s[:3]) + ("; ..." if len(s) > 3 else ""))
    return "\n".join(lines)


def separation_report(capture: Capture, truth_dir: Path) -> dict:
    """Direct/global from the approximate separation (full photos only) and from Nayar's (the
    patterns) against the simulator's truth, and against each other: RMSE in 8-bit units and
    the mean absolute error relative to the mean true component, averaged over lights."""
    from cbm.fitting.capture.separation import ApproximateSeparation, nayar_separation
    from cbm.fitting.core.images import read_exr_rgb

    if not capture.has_patterns:
        raise CbmError(
            f"{capture.spec.source}: no pattern photos; separation is measured on a capture that has them "
            f"(cbm simulate ... --patterns 16)"
        )
    missing = truth_dir / "000_direct.exr"
    if not missing.is_file():
        raise CbmError(f"{missing}: no true components here; give the truth/ folder of a simulated capture")
    approx = ApproximateSeparation(capture)
    tile = capture.tile(0, capture.shape[0])
    a_d, a_g = approx.split(tile)
    n_d, n_g = nayar_separation(tile.lmax, tile.lmin, capture.spec.lit_fraction, capture.spec.black_level)
    cs = capture.color_space
    rows: dict[str, dict[str, list[float]]] = {}
    for i in range(capture.n_lights):
        t_d = read_exr_rgb(truth_dir / f"{i:03d}_direct.exr")
        t_g = read_exr_rgb(truth_dir / f"{i:03d}_global.exr")
        for name, (x, y) in {
            "approximate vs truth": ((a_d[i], a_g[i]), (t_d, t_g)),
            "nayar vs truth": ((n_d[i], n_g[i]), (t_d, t_g)),
            "approximate vs nayar": ((a_d[i], a_g[i]), (n_d[i], n_g[i])),
        }.items():
            r = rows.setdefault(name, {"direct_rmse": [], "global_rmse": [], "direct_rel": [], "global_rel": []})
            for comp, a, b in (("direct", x[0], y[0]), ("global", x[1], y[1])):
                r[f"{comp}_rmse"].append(error_stats(a, b, cs).rmse)
                r[f"{comp}_rel"].append(float(np.abs(a - b).mean() / max(float(b.mean()), 1e-9)))
    return {name: {k: float(np.mean(v)) for k, v in r.items()} for name, r in rows.items()}


def format_separation(report: dict, title: str) -> str:
    lines = [title, f"{'':<22} {'direct RMSE':>11} {'global RMSE':>11} {'direct rel':>10} {'global rel':>10}"]
    for name, r in report.items():
        lines.append(
            f"{name:<22} {r['direct_rmse']:11.2f} {r['global_rmse']:11.2f} "
            f"{100 * r['direct_rel']:9.1f}% {100 * r['global_rel']:9.1f}%"
        )
    lines.append("RMSE in 8-bit display units; rel: mean |error| / mean of the reference component")
    return "\n".join(lines)
