"""Where the CBM loses on the simulated surfaces: its terms swapped for the simulator's truth at the
held-out lights, how well a per-pixel shadow classifier can predict a cast shadow at all, and what a
shadow cast from the surface's integrated heights would give the default CBM.

    python scripts/shadow_oracles.py components MODEL.exr CAPTURE.json HELDOUT.lp
        held-out RMSE (8-bit) of the CBM; with the true shadow mask times its unshadowed direct
        term; with the true global light; with the true direct light (mask x direct + specular);
        without its specular lobe
    python scripts/shadow_oracles.py training MODEL.exr CAPTURE.json HELDOUT.lp
        the classifier retrained on the CBM's own lit labels (least squares on hard labels, ridge
        logistic regression): shadow IoU and held-out RMSE with each mask
    python scripts/shadow_oracles.py families SIMULATED_FOLDER
        classifier families trained on true masks: a capture simulated with many held-out lights
        (``cbm simulate sand -o F --heldout 60 --patterns 0``), 30 of its lights for training, 12 others
        for testing (shadow IoU)
    python scripts/shadow_oracles.py shape MODEL.exr CAPTURE.json HELDOUT.lp [--not-periodic]
        a shadow predicted from the surface's shape: heights integrated from the CBM's normals
        (Frankot-Chellappa; the simulated surfaces are periodic), the light's elevation above their
        horizon (the margin) at every light, and per pixel a logistic regression of the CBM's lit
        labels on [margin, 1] and on [margin, the CBM's classifier q, 1]
    python scripts/shadow_oracles.py select MODEL.exr CAPTURE.json
        five-fold cross-validation over the training lights of the CBM's mask against the logistic
        probability: which a fit could choose for this capture
    python scripts/shadow_oracles.py figure MODEL.exr CAPTURE.json HELDOUT.lp -o PICTURE.png
        the lowest held-out light: the photo, the CBM with its own, the true and the cast mask, and
        their errors
    python scripts/shadow_oracles.py cast CAPTURE.json HELDOUT.lp [--not-periodic] [-o PICTURE.png]
        the default CBM's smooth term (no lobe) under a soft cast shadow: heights integrated from
        photometric-stereo normals, the visibility sigmoid(margin / softness) at every light, the
        smooth term refitted under it; the heights' scale and the softness chosen by five-fold
        cross-validation over the training lights (and, for the headroom, at the held-out lights)
    python scripts/shadow_oracles.py cost
        what the cast shadow would add to a fit, compiled (numba), at 1024x1024 x 30 lights (the
        bench's synthetic capture, the simulated sand's heights): the margins at the training lights
        and the smooth term's per-pixel solve under the visibility, interleaved with the PTM and
        CBM fits, best of 3

MODEL.exr is a fit of the thesis's CBM (``cbm fit --cbm-variant thesis``). The figures are in
docs/results.md ("Where the CBM loses on the simulated surfaces"; ``cast``'s in "The default CBM",
"A cast shadow"). CAPTURE is the training capture (a capture.json or a .lp file).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numba
import numpy as np

from cbm.fitting.capture.files import read_spec
from cbm.fitting.capture.load import load_capture
from cbm.fitting.core import colour
from cbm.fitting.core.images import read_exr_rgb, read_image
from cbm.fitting.evaluation.heldout import capture_lights
from cbm.fitting.evaluation.metrics import error_stats
from cbm.fitting.formats.exr.modelfile import read_model
from cbm.fitting.models import basis
from cbm.fitting.models.cbm import lobe, shadows
from cbm.fitting.models.cbm.fit import separation_of
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import render


def true_lit(truth: Path, i: int) -> np.ndarray:
    return read_image(truth / f"{i:03d}_shadow.png")[..., 0] >= 128  # 255 lit, 0 shadow


def shadow_iou(pred_lit: np.ndarray, lit: np.ndarray) -> float:
    """IoU of the shadowed pixels (as ``cbm eval`` reports it)."""
    union = (~pred_lit | ~lit).sum()
    return float((~pred_lit & ~lit).sum() / union) if union else 1.0


class Held:
    """The CBM's terms at the held-out lights and the photos there."""

    def __init__(self, model: Model, heldout: Path):
        self.model = model
        self.truth = heldout.parent / "truth"
        held = load_capture(heldout)
        self.directions = held.directions
        self.lights = capture_lights(held)
        self.tile = held.tile(0, held.shape[0])
        ch = dict(model.channels)
        ch["cbm.shadow.a5"] = np.full_like(ch["cbm.shadow.a5"], 1e3)  # every pixel lit: the unshadowed direct
        unmasked = Model(ch, model.meta)
        self.terms = [
            {
                "mask": render(model, "cbm", [light], component="shadow")[..., :1],
                "direct": render(unmasked, "cbm", [light], component="direct"),
                "spec": render(model, "cbm", [light], component="specular"),
                "global": render(model, "cbm", [light], component="global"),
            }
            for light in self.lights
        ]

    def rmse(self, images) -> float:
        errs = [
            error_stats(img, self.tile.full[i], self.model.color_space, self.tile.valid[i]).rmse
            for i, img in enumerate(images)
        ]
        return float(np.sqrt(np.mean(np.square(errs))))

    def with_masks(self, masks) -> float:
        return self.rmse(m[..., None] * t["direct"] + t["spec"] + t["global"] for m, t in zip(masks, self.terms))


def components(a) -> None:
    held = Held(read_model(a.model), a.heldout)
    n = len(held.lights)
    truths = [true_lit(held.truth, i).astype(np.float32) for i in range(n)]
    tg = [read_exr_rgb(held.truth / f"{i:03d}_global.exr") for i in range(n)]
    td = [read_exr_rgb(held.truth / f"{i:03d}_direct.exr") for i in range(n)]
    t = held.terms
    print(
        f"CBM {held.with_masks(x['mask'][..., 0] for x in t):.2f}  true mask {held.with_masks(truths):.2f}  "
        f"true global {held.rmse(x['mask'] * x['direct'] + x['spec'] + g for x, g in zip(t, tg)):.2f}  "
        f"true direct {held.rmse(d + x['global'] for x, d in zip(t, td)):.2f}  "
        f"no specular {held.rmse(x['mask'] * x['direct'] + x['global'] for x in t):.2f}"
    )


def training(a) -> None:
    model, held, train, y = _labelled(a)
    h, w = train.shape
    lb = model.meta["cbm"]["light_basis"]
    x = basis.biquadratic(*basis.direction_coords(train.directions, lb)).astype(np.float64)
    xh = basis.biquadratic(*basis.direction_coords(held.directions, lb)).astype(np.float64)
    truths = [true_lit(held.truth, i) for i in range(len(held.lights))] if held.truth.is_dir() else None

    def report(name, masks):
        masks = [m.reshape(h, w) for m in masks]
        iou = np.mean([shadow_iou(m >= 0.5, t) for m, t in zip(masks, truths)]) if truths else np.nan
        print(f"{name:32s} shadow IoU {iou:.3f}  RMSE {held.with_masks(masks):.2f}")

    report("CBM", [t["mask"][..., 0] for t in held.terms])
    q = xh @ (np.linalg.pinv(x) @ y)
    report("least squares, hard labels", [np.clip(0.5 + v, 0, 1) for v in q])
    for lam in (0.01, 0.1):
        z = xh @ logistic(x, y, lam)
        report(f"ridge logistic, lambda {lam}", [1 / (1 + np.exp(-v)) for v in z])


def select(a) -> None:
    """Five-fold cross-validation over the training lights: the CBM's classifier (densified labels,
    its calibrated clamp) and the logistic probability, each refitted without a fold's lights and
    rendered at them with the CBM's other terms; the lower error is the mask this capture would
    choose."""
    model = read_model(a.model)
    train, lit = cbm_labels(model, a.capture)
    h, w = train.shape
    n = train.n_lights
    dirs, lb = train.directions, model.meta["cbm"]["light_basis"]
    softness = model.meta["cbm"]["shadow_softness"]
    same = np.stack([shadows.same_state_fraction(lit[k].reshape(h, w)).ravel() for k in range(n)])
    refit = shadows.ShadowTraining.build(dirs, lb).fit(lit, same)
    offset = float(np.median(refit[:, 5] - model.channels["cbm.shadow.a5"].ravel()))  # folded into a5 by the fit
    at_training = Held(model, a.capture)
    x = basis.biquadratic(*basis.direction_coords(dirs, lb)).astype(np.float64)
    y = np.where(lit, 1.0, -1.0)
    errors: dict[str, list[float]] = {"CBM": [], "logistic": []}
    for fold in range(5):
        out = np.arange(fold, n, 5)
        kept = np.setdiff1d(np.arange(n), out)
        c = shadows.ShadowTraining.build(dirs[kept], lb).fit(lit[kept], same[kept]).astype(np.float64)
        masks = {
            "CBM": np.clip(1 + (x[out] @ c.T - offset) / softness, 0, 1),
            "logistic": 1 / (1 + np.exp(-(x[out] @ logistic(x[kept], y[kept], 0.01)))),
        }
        for name, m in masks.items():
            for j, k in enumerate(out):
                t = at_training.terms[k]
                img = m[j].reshape(h, w)[..., None] * t["direct"] + t["spec"] + t["global"]
                tile = at_training.tile
                errors[name].append(error_stats(img, tile.full[k], model.color_space, tile.valid[k]).rmse)
    cv = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errors.items()}
    print(f"cross-validated on the training lights: CBM {cv['CBM']:.2f}, logistic {cv['logistic']:.2f}")


def families(a) -> None:
    root = Path(a.folder) / "heldout"
    dirs = read_spec(root / "heldout.lp").directions
    n = len(dirs)
    lit = np.stack([true_lit(root / "truth", i).ravel() for i in range(n)])
    rng = np.random.default_rng(0)
    test = rng.choice(n, 12, replace=False)
    train = np.setdiff1d(np.arange(n), test)[:30]
    pixels = rng.choice(lit.shape[1], min(20_000, lit.shape[1]), replace=False)
    y = np.where(lit[:, pixels], 1.0, -1.0)
    elev, azim = np.arcsin(np.clip(dirs[:, 2], -1, 1)), np.arctan2(dirs[:, 1], dirs[:, 0])

    def horizon(k):  # lit where the elevation is above a horizon of k azimuth harmonics
        return np.stack([elev, np.ones(n)] + [f(j * azim) for j in range(1, k + 1) for f in (np.cos, np.sin)], 1)

    designs = {
        "biquadratic, stereographic": basis.biquadratic(*basis.direction_coords(dirs, "stereographic")),
        "biquadratic, (lu, lv)": basis.biquadratic(*basis.direction_coords(dirs, "lu_lv")),
        "horizon, 2 harmonics": horizon(2),
        "horizon, 3 harmonics": horizon(3),
    }
    t = y[test] > 0
    for name, x in designs.items():
        x = x.astype(np.float64)
        ls = x[test] @ (np.linalg.pinv(x[train]) @ y[train]) > 0
        lg = x[test] @ logistic(x[train], y[train], 1e-3) > 0
        print(
            f"{name:28s} least squares IoU {np.mean([shadow_iou(p, q) for p, q in zip(ls, t)]):.3f}  "
            f"logistic IoU {np.mean([shadow_iou(p, q) for p, q in zip(lg, t)]):.3f}"
        )
    near = y[train][np.argmax(dirs[test] @ dirs[train].T, axis=1)] > 0
    print(f"{'nearest training light':28s} IoU {np.mean([shadow_iou(p, q) for p, q in zip(near, t)]):.3f}")


def integrate_normals(n: np.ndarray, periodic: bool = True) -> np.ndarray:
    """Heights (H, W) in pixel units, rows downward, of a surface with unit normals ``n`` (x right,
    y up, z out): Frankot and Chellappa's least-squares integration, in Fourier space, of the
    central-difference gradients; a surface that is not periodic is mirrored first (its gradients
    odd across the mirror)."""
    nz = np.maximum(n[..., 2], 0.05)
    gx, grow = -n[..., 0] / nz, n[..., 1] / nz  # dh/dx; dh/drow = -dh/dy
    if not periodic:
        rows, cols = gx.shape
        gx = np.block([[gx, -gx[:, ::-1]], [gx[::-1], -gx[::-1, ::-1]]])
        grow = np.block([[grow, grow[:, ::-1]], [-grow[::-1], -grow[::-1, ::-1]]])
        return _fourier_heights(gx, grow)[:rows, :cols]
    return _fourier_heights(gx, grow)


def _fourier_heights(gx: np.ndarray, grow: np.ndarray) -> np.ndarray:
    h, w = gx.shape
    sx = np.sin(2 * np.pi * np.fft.fftfreq(w))[None, :]
    sy = np.sin(2 * np.pi * np.fft.fftfreq(h))[:, None]
    den = sx**2 + sy**2
    den[0, 0] = 1.0
    f = (-1j * sx * np.fft.fft2(gx) - 1j * sy * np.fft.fft2(grow)) / den
    f[0, 0] = 0.0
    return np.real(np.fft.ifft2(f)).astype(np.float32)


def horizon_margin(height: np.ndarray, light: np.ndarray, periodic: bool = True) -> np.ndarray:
    """The light's elevation above each pixel's horizon toward it (radians; < 0: cast shadow), the
    height field marched as the simulator marches it."""
    from cbm.fitting.simulation.simulate import horizon_elevation

    light = np.asarray(light, np.float64)
    rho = math.hypot(light[0], light[1])
    if rho < 1e-9:
        return np.full(height.shape, np.pi / 2, np.float32)
    elev = math.atan2(light[2], rho)
    return (elev - horizon_elevation(height, light, elev, periodic)).astype(np.float32)


def logistic(x: np.ndarray, y: np.ndarray, lam: float, iters: int = 15) -> np.ndarray:
    """Ridge logistic regression per pixel, Newton's method: features ``x`` (N, P, F), or (N, F)
    shared by every pixel; labels ``y`` (N, P) of +-1; weights (F, P)."""
    if x.ndim == 2:
        x = np.broadcast_to(x[:, None, :], (x.shape[0], y.shape[1], x.shape[1]))
    w = np.zeros((x.shape[2], x.shape[1]))
    for _ in range(iters):
        s = 1.0 / (1.0 + np.exp(np.clip(np.einsum("npf,fp->np", x, w) * y, -30, 30)))
        g = -np.einsum("npf,np->fp", x, y * s) + lam * w
        hess = np.einsum("np,npf,npg->pfg", s * (1 - s), x, x) + lam * np.eye(x.shape[2])
        w -= np.linalg.solve(hess, g.T[..., None])[..., 0].T
    return w


def cbm_labels(model: Model, capture: Path):
    """The training capture and the CBM's own lit labels (N, P) of it."""
    train = load_capture(capture)
    direct = separation_of(train)(train.tile(0, train.shape[0]))[0]
    rule = model.meta["fit"]["cbm"].get("shadow_rule", "relative")
    stat = shadows.shadow_statistic(colour.grey(direct), rule, train.directions)
    return train, stat > np.array(model.meta["fit"]["cbm"]["thresholds"])[:, None]


def _labelled(a):
    """The model, its terms at the held-out lights, the training capture and the CBM's lit labels
    of it as +-1 (N, P)."""
    model = read_model(a.model)
    train, lit = cbm_labels(model, a.capture)
    return model, Held(model, a.heldout), train, np.where(lit, 1.0, -1.0)


def shape_masks(a, held: Held, model: Model, train, y, with_q: bool) -> tuple[list[np.ndarray], np.ndarray]:
    """The masks (H, W) at the held-out lights cast from the integrated heights (see ``shape``),
    and the normals."""
    from cbm.fitting.models.reference import cbm_normals, cbm_planes

    h, w = train.shape
    planes = cbm_planes(model)
    normals = cbm_normals(planes["direct"])
    periodic = not a.not_periodic
    height = integrate_normals(normals, periodic)
    lb = model.meta["cbm"]["light_basis"]
    coeffs = planes["shadow"].reshape(-1, 6).T.astype(np.float64)

    def features(dirs):
        m = np.stack([horizon_margin(height, d, periodic).ravel() for d in dirs]).astype(np.float64)
        cols = [m] + ([basis.biquadratic(*basis.direction_coords(dirs, lb)) @ coeffs] if with_q else [])
        return np.stack(cols + [np.ones_like(m)], -1)

    wgt = logistic(features(train.directions), y, 0.01, iters=20)
    logit = np.einsum("npf,fp->np", features(held.directions), wgt)
    return [(1.0 / (1.0 + np.exp(-v))).reshape(h, w) for v in logit], normals


def shape(a) -> None:
    model, held, train, y = _labelled(a)
    truths = [true_lit(held.truth, i) for i in range(len(held.lights))] if held.truth.is_dir() else None
    print(f"CBM                          RMSE {held.with_masks(t['mask'][..., 0] for t in held.terms):.2f}")
    for name, with_q in (("[margin, 1]", False), ("[margin, q, 1]", True)):
        masks, normals = shape_masks(a, held, model, train, y, with_q)
        facing = [(normals @ np.asarray(light.direction)) > 0.05 for light in held.lights]  # attached shadows
        iou = np.mean([shadow_iou((m >= 0.5) & f, t) for m, f, t in zip(masks, facing, truths)]) if truths else np.nan
        print(f"logistic on {name:16s} shadow IoU {iou:.3f}  RMSE {held.with_masks(masks):.2f}")


#: the cast shadow's image-wide choices: the integrated heights' scale (0: no shadow) and the
#: visibility's softness (degrees of margin per unit of logit)
CAST_SCALES, CAST_SOFTNESS = (0.0, 0.5, 1.0, 1.5, 2.0), (3.0, 6.0, 10.0)


def photometric_normals(linear: np.ndarray, directions: np.ndarray, keep: float = 0.6) -> np.ndarray:
    """Unit normals (H, W, 3) of a Lambertian fit to each pixel's brightest ``keep`` of its
    samples (linear luminance (N, H, W); the darker ones are the likeliest shadowed)."""
    n, h, w = linear.shape
    lum = linear.reshape(n, -1).astype(np.float64)
    use = (lum >= np.quantile(lum, 1.0 - keep, axis=0)).astype(np.float64)
    a = np.einsum("np,ni,nj->pij", use, directions, directions) + 1e-6 * np.eye(3)
    g = np.linalg.solve(a, np.einsum("np,ni->pi", use * lum, directions)[..., None])[..., 0]
    g[:, 2] = np.maximum(g[:, 2], 1e-6)
    return (g / np.linalg.norm(g, axis=1, keepdims=True)).reshape(h, w, 3)


def smooth_under(display: np.ndarray, vis: np.ndarray, h: np.ndarray, vis_at: np.ndarray, h_at: np.ndarray):
    """The default CBM's smooth term (its HSH and penalty, :mod:`cbm.fitting.models.cbm.lobe`)
    refitted under a visibility: luminance = vis * (h c) + g per pixel, then each colour
    a_c (vis * h c) + b_c; rendered as display values at the lights of ``vis_at`` / ``h_at``.
    display (N, P, 3); vis (N, P); h (N, M); returns (K, P, 3)."""
    n, m = h.shape
    pen = np.append(lobe.penalty_weights(n, m) ** 2, 0.0)  # the constant unpenalised
    x = np.concatenate([vis[..., None] * h[:, None, :], np.ones((n, vis.shape[1], 1))], -1)  # (N, P, M+1)
    lum = colour.grey(display)
    coef = np.linalg.solve(np.einsum("npi,npj->pij", x, x) + np.diag(pen), np.einsum("npi,np->pi", x, lum)[..., None])[
        ..., 0
    ]
    shade, shade_at = (v * (hh @ coef[:, :m].T) for v, hh in ((vis, h), (vis_at, h_at)))  # (., P)
    s0, s1 = shade.mean(0), (shade * shade).mean(0)
    var = np.maximum(s1 - s0 * s0, 1e-9)[:, None]
    a = ((shade[..., None] * display).mean(0) - s0[:, None] * display.mean(0)) / var
    b = display.mean(0) - a * s0[:, None]
    return np.clip(a[None] * shade_at[..., None] + b[None], 0.0, 1.0)


def cast_scores(capture: Path, heldout: Path, periodic: bool = True, keep: dict | None = None) -> dict:
    """For each (heights' scale, softness) of :data:`CAST_SCALES` x :data:`CAST_SOFTNESS` (scale 0:
    no shadow), the smooth term under the cast shadow (:func:`smooth_under`): its five-fold
    cross-validation error over the training lights (summed squares of display values, every few
    pixels) and its held-out RMSE and mean PSNR (8-bit, as ``cbm eval``).  ``keep``, a dict: filled
    with each one's held-out renders (linear, (K, H, W, 3)) and visibility ((K, H, W)), the held-out
    photos' tile, their directions and the colour space."""
    train, held = load_capture(capture), load_capture(heldout)
    rows, cols = train.shape
    photos = held.tile(0, rows)
    d = train.tile(0, rows, "display").full.reshape(train.n_lights, -1, 3).astype(np.float64)
    height = integrate_normals(photometric_normals(colour.grey(train.tile(0, rows).full), train.directions), periodic)
    terms = lobe.direct_terms(train.n_lights)
    ht, hh = (basis.hsh(*basis.light_uv(dirs), terms) for dirs in (train.directions, held.directions))
    margins = {
        (s, which): np.degrees(np.stack([horizon_margin(height * s, light, periodic).ravel() for light in dirs]))
        for s in CAST_SCALES[1:]
        for which, dirs in (("train", train.directions), ("held", held.directions))
    }

    def vis(scale, soft, which):
        if scale == 0.0:
            return np.ones(((train if which == "train" else held).n_lights, d.shape[1]))
        return 1.0 / (1.0 + np.exp(-margins[scale, which] / soft))

    # the cross-validation's folds leave lights out of the smooth term, not of the heights
    take = slice(None, None, max(1, d.shape[1] // 16384))

    def cv(v):
        err = 0.0
        for fold in range(5):
            out = np.arange(fold, train.n_lights, 5)
            inn = np.setdiff1d(np.arange(train.n_lights), out)
            pred = smooth_under(d[inn][:, take], v[inn][:, take], ht[inn], v[out][:, take], ht[out])
            err += float(((pred - d[out][:, take]) ** 2).sum())
        return err

    scores = {}
    for c in [(0.0, 1.0)] + [(s, t) for s in CAST_SCALES[1:] for t in CAST_SOFTNESS]:
        v, v_held = vis(*c, "train"), vis(*c, "held")
        pred = smooth_under(d, v, ht, v_held, hh)
        linear = colour.decode_display(pred, train.color_space).reshape(held.n_lights, rows, cols, 3)
        if keep is not None:
            keep.setdefault("renders", {})[c] = linear
            keep.setdefault("visibility", {})[c] = v_held.reshape(held.n_lights, rows, cols)
        stats = [
            error_stats(linear[i], photos.full[i], train.color_space, photos.valid[i]) for i in range(held.n_lights)
        ]
        scores[c] = (
            cv(v),
            float(np.sqrt(np.mean([s.rmse**2 for s in stats]))),
            float(np.mean([s.psnr for s in stats])),
        )
    if keep is not None:
        keep.update(photos=photos, directions=held.directions, color_space=train.color_space)
    return scores


def cast(a) -> None:
    kept = {} if a.figure else None
    scores = cast_scores(a.capture, a.heldout, not a.not_periodic, kept)
    for (s, t), (e, r, p) in scores.items():
        print(f"scale {s:3.1f} softness {t:4.1f} deg   CV {e:10.1f}   held-out RMSE {r:.2f}  PSNR {p:.2f} dB")
    chosen = min(scores, key=lambda c: scores[c][0])
    best = min(scores, key=lambda c: scores[c][1])

    def said(c):
        return f"RMSE {scores[c][1]:.2f}, PSNR {scores[c][2]:.2f} dB"

    print(
        f"no shadow {said((0.0, 1.0))}; chosen by CV {chosen}: {said(chosen)}; "
        f"at the held-out lights' best {best}: {said(best)}"
    )
    if a.figure:
        cast_figure(kept, chosen, a.figure)


def cast_figure(kept: dict, chosen, out: Path) -> None:
    """``out``: at the lowest held-out light, the photo, the smooth term alone and under the cast
    shadow (RMSE at this light), above the cast visibility and each render's error (heat map, 0 to
    64 levels); the middle of the image, twice as large."""
    i = int(np.argmin(kept["directions"][:, 2]))
    cs, photo_linear = kept["color_space"], kept["photos"].full[i]
    photo = colour.encode(photo_linear, cs)
    top, bottom, labels, under = (
        [photo],
        [kept["visibility"][chosen][i][..., None].repeat(3, -1)],
        ["held-out photo"],
        [],
    )
    for name, c in (("smooth term alone", (0.0, 1.0)), ("under the cast shadow", chosen)):
        render = kept["renders"][c][i]
        img = colour.encode(render, cs)
        top.append(img)
        bottom.append(_error_heat(img, photo))
        labels.append(f"{name} ({error_stats(render, photo_linear, cs).rmse:.1f})")
        under.append(f"error: {name}")
    _write_middles(out, (top, labels), (bottom, ["cast visibility"] + under))
    print(f"wrote {out} (held-out light {i}, {np.degrees(np.arcsin(kept['directions'][i, 2])):.0f} degrees up)")


def _error_heat(img: np.ndarray, photo: np.ndarray) -> np.ndarray:
    """A render's error against the photo (display values), as a heat map from 0 to 64 levels."""
    from cbm.viewer.frame_spec import heat_value

    return heat_value(np.abs(img - photo).max(-1) * 255 / 64.0)


def _write_middles(out: Path, *rows: tuple[list[np.ndarray], list[str]]) -> None:
    """Write a picture of labelled rows of images (0..1), each cropped to the middle of the image
    and shown twice as large."""
    from cbm.fitting.core.images import write_png
    from cbm.fitting.evaluation.pictures import labelled_row, stack_rows

    h, w = rows[0][0][0].shape[:2]
    crop = (slice(h // 4, h // 4 + h // 2), slice(w // 4, w // 4 + w // 2))

    def panel(x):
        return np.clip(x[crop] * 255 + 0.5, 0, 255).astype(np.uint8).repeat(2, 0).repeat(2, 1)

    write_png(out, stack_rows([labelled_row([panel(x) for x in images], names) for images, names in rows]))


# The two per-pixel steps a fit with the cast shadow would add (``cost``), compiled as plainly as the
# project's kernels are: the margins (radians) of ``height`` at ``dirs`` (the simulator's march,
# edges repeated) into ``out`` (K, P), and the smooth term's penalised least squares under ``vis``
# (N, P) on ``design`` (N, M) and a constant, by Cholesky, into ``out`` (P, M + 1).


@numba.njit(parallel=True, fastmath=True)
def cast_margins(height, dirs, out):
    h, w = height.shape
    rise = height.max() - height.min()
    for k in range(dirs.shape[0]):
        rho = math.hypot(dirs[k, 0], dirs[k, 1])
        elev = math.atan2(dirs[k, 2], rho)
        steps = min(int(math.ceil(rise / math.tan(max(elev, 0.0175)))), max(h, w))
        sc, sr = dirs[k, 0] / rho, -dirs[k, 1] / rho
        for r in numba.prange(h):
            for c in range(w):
                best = -1e9
                for d in range(1, steps + 1):
                    rr = min(max(r + d * sr, 0.0), h - 1.001)
                    cc = min(max(c + d * sc, 0.0), w - 1.001)
                    ir, ic = int(rr), int(cc)
                    fr, fc = rr - ir, cc - ic
                    top = height[ir, ic] * (1 - fc) + height[ir, ic + 1] * fc
                    bottom = height[ir + 1, ic] * (1 - fc) + height[ir + 1, ic + 1] * fc
                    best = max(best, (top * (1 - fr) + bottom * fr - height[r, c]) / d)
                out[k, r * w + c] = elev - math.atan(best)


@numba.njit(parallel=True, fastmath=True)
def solve_under_visibility(lum, vis, design, pen, out):
    n, p = lum.shape
    m = design.shape[1] + 1
    for j in numba.prange(p):
        a = np.zeros((m, m))
        b = np.zeros(m)
        x = np.empty(m)
        for k in range(n):
            v = vis[k, j]
            y = lum[k, j]
            for i in range(m - 1):
                x[i] = v * design[k, i]
            x[m - 1] = 1.0
            for i in range(m):
                b[i] += x[i] * y
                for q in range(i + 1):
                    a[i, q] += x[i] * x[q]
        for i in range(m):
            a[i, i] += pen[i]
        for i in range(m):  # Cholesky, in place, then the two triangular solves
            for q in range(i + 1):
                t = a[i, q]
                for u in range(q):
                    t -= a[i, u] * a[q, u]
                if i == q:
                    a[i, i] = math.sqrt(max(t, 1e-12))
                else:
                    a[i, q] = t / a[q, q]
        for i in range(m):
            t = b[i]
            for u in range(i):
                t -= a[i, u] * x[u]
            x[i] = t / a[i, i]
        for i in range(m - 1, -1, -1):
            t = x[i]
            for u in range(i + 1, m):
                t -= a[u, i] * out[j, u]
            out[j, i] = t / a[i, i]


def cost(a) -> None:
    import time

    from cbm.fitting.jobs import bench
    from cbm.fitting.jobs.pipeline import fit_capture
    from cbm.fitting.simulation.surfaces import make_surface

    size, n = 1024, 30
    capture = bench.synthetic_capture(size, n)
    dirs = np.ascontiguousarray(capture.directions)
    height = make_surface("sand", size, 0).height.astype(np.float64)
    lum = np.ascontiguousarray(colour.grey(capture.tile(0, size, "display").full).reshape(n, -1), np.float64)
    design = np.ascontiguousarray(basis.hsh(*basis.light_uv(dirs), lobe.direct_terms(n)), np.float64)
    pen = np.append(lobe.penalty_weights(n, design.shape[1]) ** 2, 0.0)
    vis = np.ones_like(lum)  # the cost does not depend on its values
    marg, coef = np.empty((n, size * size)), np.empty((size * size, design.shape[1] + 1))
    cast_margins(height[:8, :8].copy(), dirs, np.empty((n, 64)))  # compile
    solve_under_visibility(lum[:, :8].copy(), vis[:, :8].copy(), design, pen, np.empty((8, coef.shape[1])))
    steps = {
        "PTM fit": lambda: fit_capture(capture, bench._fit_options("ptm")),
        "CBM fit": lambda: fit_capture(capture, bench._fit_options("cbm")),
        "margins": lambda: cast_margins(height, dirs, marg),
        "solve under V": lambda: solve_under_visibility(lum, vis, design, pen, coef),
    }
    best = dict.fromkeys(steps, np.inf)
    for _ in range(3):
        for name, step in steps.items():
            t = time.perf_counter()
            step()
            best[name] = min(best[name], time.perf_counter() - t)
    print(f"sand heights: {np.ptp(height):.1f} pixels high; {size}x{size}, {n} lights")
    for name, t in best.items():
        print(f"{name:14s} {t:6.3f} s  {t / best['PTM fit']:5.2f}x PTM")


def figure(a) -> None:
    """``a.out``: at the lowest held-out light, the photo and the CBM with its own, the true and the
    cast mask, above the true mask and each render's error (heat map, 0 to 64 levels)."""
    model, held, train, y = _labelled(a)
    i = int(np.argmin(held.directions[:, 2]))
    t = held.terms[i]
    cast, _ = shape_masks(a, held, model, train, y, True)
    masks = {"CBM": t["mask"][..., 0], "true mask": true_lit(held.truth, i).astype(np.float32), "cast mask": cast[i]}
    cs = model.color_space
    photo = colour.encode(held.tile.full[i], cs)
    top, bottom = [photo], [masks["true mask"][..., None].repeat(3, -1)]
    labels, under = ["held-out photo"], []
    for name, m in masks.items():
        render = m[..., None] * t["direct"] + t["spec"] + t["global"]
        img = colour.encode(render, cs)
        top.append(img)
        bottom.append(_error_heat(img, photo))
        labels.append(f"{name} ({error_stats(render, held.tile.full[i], cs).rmse:.1f})")
        under.append(f"error: {name}")
    _write_middles(a.out, (top, labels), (bottom, ["true shadow mask"] + under))
    print(f"wrote {a.out} (held-out light {i}, {np.degrees(np.arcsin(held.directions[i, 2])):.0f} degrees up)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    for name in ("components", "training", "shape", "figure"):
        s = sub.add_parser(name)
        s.add_argument("model", type=Path)
        s.add_argument("capture", type=Path)
        s.add_argument("heldout", type=Path)
        if name in ("shape", "figure"):
            s.add_argument("--not-periodic", action="store_true", help="a real capture: mirrored, edges repeated")
        if name == "figure":
            s.add_argument("-o", "--out", type=Path, required=True, help="the picture (.png)")
    sub.add_parser("families").add_argument("folder", type=Path)
    sub.add_parser("cost")
    s = sub.add_parser("cast")
    s.add_argument("capture", type=Path)
    s.add_argument("heldout", type=Path)
    s.add_argument("--not-periodic", action="store_true", help="a real capture: mirrored, edges repeated")
    s.add_argument("-o", "--figure", type=Path, help="a picture (.png) of the lowest held-out light")
    s = sub.add_parser("select")
    s.add_argument("model", type=Path)
    s.add_argument("capture", type=Path)
    a = p.parse_args()
    commands = {"components": components, "training": training, "families": families, "shape": shape}
    {**commands, "figure": figure, "select": select, "cast": cast, "cost": cost}[a.what](a)


if __name__ == "__main__":
    main()
