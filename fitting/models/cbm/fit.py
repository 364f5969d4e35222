"""The CBM fit (thesis chapter 3): a capture in, 19 coefficients per pixel plus chroma out.

Per light, each photo is separated into direct and global light (:mod:`cbm.fitting.capture.separation`).  The
direct part is modelled as a soft shadow mask (6, :mod:`.shadows`) times a direct term (3:
Lambertian by default, or the bilinear eq. 3.6) plus a specular lobe (4); the global part as a
Gaussian of the light direction (6) (:mod:`.terms`).
Rendering: :func:`cbm.fitting.models.reference.render_cbm`.

The fit reads the capture once, tile by tile, after a look at a subsample of its rows (the shadow
thresholds are per light, over the whole image).  Memory stays bounded by the stored stack plus,
per light, a bool shadow mask (the classifier then needs every mask's neighbourhoods).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.capture.separation import ApproximateSeparation, separate_tile
from cbm.fitting.core import colour
from cbm.fitting.core.progress import Progress
from cbm.fitting.models.cbm import shadows, terms
from cbm.fitting.models.model import CBM_CHANNELS
from cbm.fitting.models.ptm import fit_chroma
from cbm.fitting.models.reference import direct_value, global_value, shadow_classifier_value, specular_value
from cbm.fitting.models.settings import GLOBAL_MODELS, CBMOptions, CBMSettings
from cbm.fitting.numerics import order_statistics as order
from cbm.fitting.numerics.parallel import halo_bands, ordered_map
from cbm.fitting.numerics.scratch import Scratch, release, release_band

N_UNKNOWNS = 6  # the largest per-pixel system (classifier, global); fewer lights cannot fit CBM
#: the per-light shadow thresholds come from about this many pixels (whole row bands, spread
#: evenly down the image; all rows of a smaller image): thresholds from a part of the bands classify
#: nearly all samples as the whole image's do (measured: docs/results.md, 'Choices in the code').
THRESHOLD_PIXELS = 131_072


@dataclass
class CBMFit:
    channels: dict[str, np.ndarray]
    settings: CBMSettings
    rmse: float  # training RMSE (linear) on a pixel subsample
    thresholds: list[float] = field(default_factory=list)
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # alternative global models
    #: a part's fit (:class:`Band`): its share of the calibration subsample (uncalibrated: the
    #: shadow offset is not yet in a5, and the softness and rmse wait for :func:`calibrate`)
    samples: dict[str, np.ndarray] | None = None

    def meta(self) -> dict:
        if not self.settings.thesis:  # one form, fitted to display values
            return {
                "variant": self.settings.variant,
                "light_basis": self.settings.light_basis,
                "space": "display",
                "lobe_significance": self.settings.lobe_significance,
            }
        return {
            "variant": "thesis",
            "global_model": self.settings.global_model,
            "direct_model": self.settings.direct_model,
            "shadow_softness": self.settings.shadow_softness,
            "light_basis": self.settings.light_basis,
        }


def alternative_channels(global_model: str) -> tuple[str, ...]:
    """Extra channel names holding an alternative global model: ``cbm.global_<model>.<a..k, R, G, B>``."""
    return tuple(f"cbm.global_{global_model}.{c}" for c in "abcdekRGB")


#: samples (pixels x lights) the shadow softness is calibrated on: 6000 pixels at 30 lights, fewer
#: with more lights (at least MIN_CALIBRATION_PIXELS): with many lights fewer pixels choose the same
#: (offset, softness) for less time (measured: docs/results.md, 'Choices in the code').
CALIBRATION_SAMPLES = 180_000
MIN_CALIBRATION_PIXELS = 1_000


@dataclass(frozen=True)
class Band:
    """A capture of some rows of a bigger one, fitted as one part of a fit split into row bands
    (:mod:`cbm.fitting.jobs.parts`): it holds the whole image's rows from ``first`` on, of a whole image
    ``height`` rows high; its rows ``own`` = (a, b) are the part's, the others its halo (they only
    feed the filters of the own rows); ``thresholds`` are the whole image's per-light shadow
    thresholds (:func:`shadow_thresholds`)."""

    first: int
    height: int
    own: tuple[int, int]
    thresholds: tuple[float, ...]


class _Subsample:
    """A fixed subsample of about ``target`` pixels kept across tiles to calibrate the shadow
    softness and report the training error: every ``stride``-th pixel of the whole image (of
    ``band``'s own rows when the capture is a band of it), so that the bands' subsamples, one after
    another, are the whole image's."""

    def __init__(self, h: int, w: int, target: int = 6_000, band: Band | None = None):
        self.w = w
        self.first = band.first if band else 0
        self.own = band.own if band else (0, h)
        self.stride = max(1, ((band.height if band else h) * w) // target)
        self.parts: dict[str, list[np.ndarray]] = {}
        self.flat: list[np.ndarray] = []

    def take(self, tile_first_pixel: int, n_pixels: int) -> np.ndarray:
        start = (-(tile_first_pixel + self.first * self.w)) % self.stride
        idx = np.arange(start, n_pixels, self.stride)
        at = tile_first_pixel + idx
        keep = (at >= self.own[0] * self.w) & (at < self.own[1] * self.w)
        idx, at = idx[keep], at[keep]
        self.flat.append(at)
        return idx

    def refresh(self, name: str, plane: np.ndarray) -> None:
        """Re-read channel ``name`` at the subsample's pixels from its final (H, W) plane (a spilled
        plane's pages go back after)."""
        self.parts[name] = [plane.ravel()[np.concatenate(self.flat)][None]]
        release(plane, 0, plane.shape[0])

    def add(self, **arrays) -> None:
        for k, v in arrays.items():
            self.parts.setdefault(k, []).append(v)

    def get(self, key: str) -> np.ndarray:
        return np.concatenate(self.parts[key], axis=1)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array kept, by name: (1 or N, pixels, ...)."""
        return {k: self.get(k) for k in self.parts}


def sampled_bands(bands: list[tuple[int, int]], width: int) -> list[tuple[int, int]]:
    """The row bands of an image (all of them, top to bottom) the shadow thresholds come from:
    every k-th, about :data:`THRESHOLD_PIXELS` pixels."""
    return bands[:: max(1, round(bands[-1][1] * width / THRESHOLD_PIXELS))]


def read_plan(capture: Capture, rows: int | None = None) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """The row bands [r0, r1) a fit reads: all of them, and the subsample for the thresholds."""
    bands = capture.bands(rows)
    return bands, sampled_bands(bands, capture.shape[1])


def shadow_thresholds(capture: Capture, bands: list[tuple[int, int]], rule: str, split, progress=None) -> np.ndarray:
    """The per-light shadow thresholds (N,): Otsu's, over the shadow statistic of the direct parts
    (``split(tile)`` -> direct, global) of the row ``bands`` of ``capture``."""
    hist = shadows.threshold_histogram(capture.n_lights, rule)

    def counts(band: tuple[int, int]) -> np.ndarray:
        direct = split(capture.tile(*band))[0]
        return hist.counts(shadows.shadow_statistic(colour.grey(direct), rule, capture.directions))

    for (r0, r1), c in zip(bands, ordered_map(counts, bands)):
        hist.add_counts(c)
        if progress is not None:
            progress.advance(r1 - r0)
    return hist.thresholds()


def separation_of(capture: Capture, scratch: Scratch | None = None):
    """``split(tile)`` -> direct, global (N, P, 3) of a capture: Nayar's with patterns, else the
    approximate separation (built here: it reads the capture once)."""
    n = capture.n_lights
    approx = None if capture.has_patterns else ApproximateSeparation(capture, scratch=scratch)

    def split(tile):
        d, g = separate_tile(capture, tile, approx)
        return d.reshape(n, -1, 3), g.reshape(n, -1, 3)

    return split


def fit_cbm(
    capture: Capture, options: CBMOptions = CBMOptions(), scratch: Scratch | None = None, band: Band | None = None
) -> CBMFit:
    """Fit the CBM to a capture (with patterns: Nayar separation; without: the approximation).  The
    image-sized arrays (outputs, shadow masks, the separation's albedo) are made by ``scratch``
    (default: in memory); a spilling one gets each band's pages back once the band is done.
    ``band``: the capture is a band of a bigger one, fitted as one part (:class:`Band`): the fit
    is left uncalibrated, its subsample in ``samples`` (:func:`calibrate` of every part's)."""
    capture.require_lights(N_UNKNOWNS, "CBM")
    n = capture.n_lights
    h, w = capture.shape
    dirs = capture.directions
    scratch = scratch or Scratch()
    split = separation_of(capture, scratch)
    bands, sampled = read_plan(capture, options.rows)
    if band is not None:
        sampled = []  # the whole image's thresholds come with the band
    with Progress(sum(r1 - r0 for r0, r1 in sampled) + 2 * h, "fitting CBM", options.progress) as bar:
        # the shadow statistic on a subsample of row bands: per-light Otsu thresholds
        if band is None:
            thr = shadow_thresholds(capture, sampled, options.shadow_rule, split, bar)[:, None]
        else:
            thr = np.asarray(band.thresholds, np.float64)[:, None]
        # one read of the capture: binary masks and every coefficient but the classifier's
        lit = scratch.empty((n, h, w), bool)
        ddesign = terms.direct_design(dirs, options.direct_model)
        prior = terms.width_prior(dirs, options.light_basis)
        models = (options.global_model,) + tuple(
            m for m in GLOBAL_MODELS if options.global_alternatives and m != options.global_model
        )
        out = {name: scratch.empty((h, w), np.float32) for name in CBM_CHANNELS}
        extra = {name: scratch.empty((h, w), np.float32) for m in models[1:] for name in alternative_channels(m)}
        sub = _Subsample(h, w, max(MIN_CALIBRATION_PIXELS, CALIBRATION_SAMPLES // n), band)
        flag_sigmas = terms.SPECULAR_SIGMAS["nayar" if capture.has_patterns else "approximate"]

        def fit_band(rows):
            r0, r1 = rows
            tile = capture.tile(r0, r1)
            d, g = split(tile)
            valid = tile.valid.reshape(n, -1)
            dl, gl = colour.grey(d), colour.grey(g)
            sorted_dl = order.sort_over_lights(dl)
            lit_t = shadows.shadow_statistic(dl, options.shadow_rule, dirs, sorted_dl) > thr
            lit[:, r0:r1] = lit_t.reshape(n, r1 - r0, w)
            release_band(lit, r0, r1)
            planes = _fit_tile(
                d,
                g,
                dl,
                gl,
                valid,
                lit_t,
                shadows.reference_level(dl, sorted_dl),
                dirs,
                ddesign,
                prior,
                models,
                flag_sigmas,
                options.light_basis,
            )
            for name, arr in planes.items():
                plane = (out if name in out else extra)[name]
                plane[r0:r1] = arr.reshape(r1 - r0, w)
                release(plane, r0, r1)
            return tile, valid, planes

        for (r0, r1), (tile, valid, planes) in zip(bands, ordered_map(fit_band, bands)):
            idx = sub.take(r0 * w, (r1 - r0) * w)
            sub.add(
                full=tile.full.reshape(n, -1, 3)[:, idx],
                valid=valid[:, idx],
                **{k: v[idx][None] for k, v in planes.items() if k in out},
            )
            bar.advance(r1 - r0)
        # the classifier, from the masks and their neighbour fractions (eq. 3.3; no photos needed),
        # the fractions band by band (never all of them at once: 2 bytes a sample)
        training = shadows.ShadowTraining.build(dirs, options.light_basis)

        def classify(rows):
            r0, r1 = rows
            same = np.empty((n, r1 - r0, w), np.uint16)
            for k in range(n):
                shadows.same_state_fraction(lit[k], out=same[k], rows=rows)
            coeffs = training.fit(lit[:, r0:r1].reshape(n, -1), same.reshape(n, -1))
            release_band(lit, r0, r1)
            for i in range(6):
                out[f"cbm.shadow.a{i}"][r0:r1] = coeffs[:, i].reshape(r1 - r0, w)
                release(out[f"cbm.shadow.a{i}"], r0, r1)

        classify_bands = capture.bands(max(bands[0][1] - bands[0][0], shadows.CLASSIFY_MIN_ROWS))
        for (r0, r1), _ in zip(classify_bands, ordered_map(classify, classify_bands)):
            bar.advance(r1 - r0)
    for name in SHADOW_CHANNELS:
        sub.refresh(name, out[name])
    for name, plane in zip(
        LOBE_CHANNELS, ordered_map(lambda name: smooth_lobe(out[name], scratch.empty((h, w))), LOBE_CHANNELS)
    ):
        out[name] = plane
        sub.refresh(name, plane)
    settings = CBMSettings(options.global_model, options.direct_model, light_basis=options.light_basis)
    thresholds = [float(t) for t in thr[:, 0]]
    if band is not None:
        return CBMFit(out, settings, float("nan"), thresholds, extra, sub.arrays())
    offset, softness, rmse = calibrate(sub.arrays(), dirs, settings)
    fold_offset(out["cbm.shadow.a5"], offset)
    return CBMFit(out, replace(settings, shadow_softness=softness), rmse, thresholds, extra)


def calibrate(samples: dict[str, np.ndarray], dirs: np.ndarray, settings: CBMSettings) -> tuple[float, float, float]:
    """The shadow (offset, softness) whose renders at the training lights best match the photos on
    the calibration subsample (:class:`_Subsample` arrays: ``full``, ``valid`` and every channel but
    the alternatives), and the training RMSE (linear) with them."""
    parts = _render_parts(samples, dirs, settings)
    cal = shadows.SoftnessCalibration()
    cal.add(*parts, samples["full"], samples["valid"])
    offset, softness = cal.best()
    return offset, softness, _training_rmse(samples, parts, offset, softness)


def fold_offset(a5: np.ndarray, offset: float, rows: int = 512) -> None:
    """m = clamp(1 + (q - offset) / s): the calibrated offset folded into the classifier's constant
    term, in place, band by band (a spilled plane's pages handed back)."""
    for r0 in range(0, a5.shape[0], rows):
        r1 = min(a5.shape[0], r0 + rows)
        a5[r0:r1] -= np.float32(offset)
        release(a5, r0, r1)


SHADOW_CHANNELS = tuple(f"cbm.shadow.a{i}" for i in range(6))
LOBE_CHANNELS = ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")
#: window of the median filter over the lobe parameters (pixels)
LOBE_WINDOW = 3  # OpenCV's float median takes 3 or 5


def smooth_lobe(plane: np.ndarray, out: np.ndarray | None = None, rows: int = 256) -> np.ndarray:
    """Median of a lobe parameter over LOBE_WINDOW x LOBE_WINDOW pixels, into ``out`` (default: a
    new array), in bands of ``rows`` with the window's halo (a spilled plane's pages go back).

    Gloss varies smoothly across a surface and a highlight covers more than one pixel, while lobes
    fitted pixel by pixel to noisy residuals scatter their centres and heights, which sparkles at
    new lights.  The median lowers the held-out error and the excess sharpness on the real icon and
    the simulated surfaces (measured: docs/results.md, 'Choices in the code').
    """
    import cv2

    out = np.empty(plane.shape, np.float32) if out is None else out
    for r0, r1, a0, a1 in halo_bands(plane.shape[0], rows, LOBE_WINDOW // 2):
        # OpenCV's median (edges replicated, as ndimage's mode="nearest"): the same values, far faster
        # (measured: docs/results.md, 'Choices in the code')
        band = cv2.medianBlur(np.ascontiguousarray(plane[a0:a1], np.float32), LOBE_WINDOW)
        out[r0:r1] = band[r0 - a0 : r1 - a0]
        release(plane, a0, a1)
        release(out, r0, r1)
    return out


def _fit_tile(
    d, g, dl, gl, valid, lit, level, dirs, ddesign, prior, models, flag_sigmas, light_basis
) -> dict[str, np.ndarray]:
    """All coefficient planes (P,) of one tile but the classifier's, by channel name."""
    direct, spec, sigma = terms.fit_direct(dl, lit, valid, ddesign, level, flag_sigmas)
    direct_rgb, tint, resid = terms.direct_colour(d, dl, ddesign, direct, lit & valid & ~spec, spec)
    lobe = terms.fit_specular(resid, spec, dirs, prior, sigma, light_basis)
    planes: dict[str, np.ndarray] = {}
    planes.update(zip(("cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma"), direct.T))
    planes.update(zip(("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta"), lobe.T))
    planes.update({f"cbm.direct.{c}": direct_rgb[:, i] for i, c in enumerate("RGB")})
    planes.update({f"cbm.spec.{c}": tint[:, i] for i, c in enumerate("RGB")})
    for k, model in enumerate(models):
        coeffs = terms.fit_global(gl, valid, dirs, model, light_basis)
        fitted = terms.global_at_lights(coeffs, dirs, model, light_basis)  # (N, P)
        chroma, _ = fit_chroma(g, fitted, valid, residual=False)
        names = [f"cbm.global.{c}" for c in "abcdekRGB"] if k == 0 else list(alternative_channels(model))
        planes.update(zip(names, np.concatenate([coeffs, chroma], axis=1).T))
    return planes


def _render_parts(samples: dict[str, np.ndarray], dirs: np.ndarray, settings: CBMSettings):
    """On the subsample at the training lights: classifier values q (N, P), the unshadowed direct
    colour (N, P, 3) and the rest of the render, specular + global (N, P, 3)."""

    lu, lv, lz = (dirs[:, i][:, None] for i in range(3))
    p = {k: v[0] for k, v in samples.items() if k.startswith("cbm.")}

    def stack(names: list[str]) -> np.ndarray:
        return np.stack([p[n] for n in names], axis=-1)[None]

    def rgb(group: str) -> np.ndarray:
        return stack([f"cbm.{group}.{c}" for c in "RGB"])

    q = shadow_classifier_value(stack([f"cbm.shadow.a{i}" for i in range(6)]), lu, lv, settings.light_basis)
    d_hat = direct_value(
        stack(["cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma"]), lu, lv, lz, settings.direct_model
    )
    spec = specular_value(
        stack(["cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta"]), lu, lv, settings.light_basis
    )
    glob = global_value(
        stack([f"cbm.global.{c}" for c in "abcdek"]), lu, lv, settings.global_model, settings.light_basis
    )
    return q, rgb("direct") * d_hat[..., None], rgb("spec") * spec[..., None] + rgb("global") * glob[..., None]


def _training_rmse(samples: dict[str, np.ndarray], parts, offset: float, softness: float) -> float:
    """RMSE (linear) of the full CBM render against the training photos on the subsample, from
    :func:`_render_parts` before the offset was folded into the classifier (q is linear in a5)."""
    q, direct, rest = parts
    m = np.clip(1.0 + (q - np.float32(offset)) / np.float32(softness), 0.0, 1.0)
    valid = samples["valid"][..., None]
    r = (direct * m[..., None] + rest - samples["full"]) * valid
    return float(np.sqrt(np.sum(r * r) / max(3 * valid.sum(), 1)))
