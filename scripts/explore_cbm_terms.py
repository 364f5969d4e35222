"""Measure candidate CBM terms fitted to display values, before any of them becomes a model.

usage: python scripts/explore_cbm_terms.py --synthrti ROOT [--stride 11]
       python scripts/explore_cbm_terms.py --capture TRAIN HELD [--capture TRAIN HELD ...] [--stride 3]

Each variant is fitted per pixel (weighted least squares, clipped samples out) to the photos' stored
display values, on every ``stride``-th pixel, and scored at the held-out lights: mPSNR (mean of each
photo's 8-bit PSNR) on SynthRTI (fit on Dome/, score on Test/ of each development set: Single/Object2
materials 1-8, Multi/Object1 materials 1-9; the other objects are held out and never read), RMSE in
8-bit levels on other captures.  Variants (floats per pixel in brackets):

  hsh9, hsh16           RTIViewer's HSH, per colour (27, 48)
  lrgb16                HSH16 of the luminance (mean of R, G, B) times a chroma (19)
  lrgbc16               ... plus a per-colour constant: light whose colour differs from the direct's (22)
  +peak                 a Gaussian lobe in the light's stereographic coordinates, at the training light
                        of the largest positive residual of the smooth fit, its width per pixel from a
                        grid by training error, its height per colour (+6)
  +dip                  a second lobe at the most negative residual: a shadow's notch (+6)
  pcaKof16              per colour, K coefficients of a basis fitted to the capture: the K principal
                        directions of the pixels' HSH16 renders at the training lights (3K)
  mask*                 the smooth term and the lobe times the CBM's shadow mask (its classifier,
                        eq. 3.4-3.5, fitted by cbm fit to linear radiance; +6 and the softness)
  +bits                 a shadow bit per training light (lit where the luminance is at least
                        SHADOW_SHARE of the smooth fit's, refitted on the lit samples), stored as
                        bits (2 floats for up to 64 lights); at a new light the bits of the VOTERS
                        nearest training lights vote, and the shadowed share shows only the constant
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import load_capture
from cbm.fitting.models import basis

DEV_SETS = ("Single/Object2", "Multi/Object1")
WIDTHS = (0.005, 0.01, 0.02, 0.04, 0.08, 0.16)
VARIANTS = (
    ("hsh9", 9, (), "rgb"),
    ("hsh16", 16, (), "rgb"),
    ("lrgb16", 16, (), "lrgb"),
    ("lrgbc16", 16, (), "lrgbc"),
    ("hsh9+peak", 9, ("peak",), "rgb"),
    ("lrgb16+peak", 16, ("peak",), "lrgb"),
    ("lrgbc16+peak", 16, ("peak",), "lrgbc"),
    ("lrgbc16+peak+dip", 16, ("peak", "dip"), "lrgbc"),
    ("pca9of16", 16, (), "pca9"),
    ("pca9of16+peak", 16, ("peak",), "pca9"),
    ("pca10of16+peak", 16, ("peak",), "pca10"),
    ("lrgbc16+bits", 16, (), "bits"),
    ("lrgbc16+bits+peak", 16, ("peak",), "bits"),
    ("mask*lrgbc16", 16, (), "mask"),
    ("mask*lrgbc16+peak", 16, ("peak",), "mask"),
    ("mask*lrgbc9+peak", 9, ("peak",), "mask"),
)
#: a training sample is in shadow when its luminance is below this share of the smooth fit's
SHADOW_SHARE = 0.6
#: the training lights whose shadow bits vote at a new light, and the vote's angular width (radians)
VOTERS, VOTE_WIDTH = 3, 0.15


def solve(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per-pixel weighted least squares: x (N, P, M), y (N, P, C), w (N, P) -> (P, M, C)."""
    xw = x * w[..., None]
    g = np.einsum("npi,npj->pij", xw, x) + 1e-4 * np.eye(x.shape[2])  # a lobe seen only at clipped lights stays small
    return np.linalg.solve(g, np.einsum("npi,npc->pic", xw, y))


def lobe(uv: np.ndarray, centre: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(N, P) Gaussian lobes of (P,) widths at (P, 2) centres, for lights at uv (N, 2)."""
    return np.exp(-(((uv[:, None, :] - centre[None]) ** 2).sum(-1)) / width[None])


class Fit:
    """One variant fitted to display values d (N, P, 3) with weights w (N, P) at lights uv (N, 2)."""

    def __init__(self, h: np.ndarray, d: np.ndarray, w: np.ndarray, uv: np.ndarray, lobes, form: str):
        n, p, _ = d.shape
        lum = d.mean(-1, keepdims=True)
        hb = np.broadcast_to(h[:, None, :], (n, p, h.shape[1]))
        resid = (lum - np.einsum("npm,pmc->npc", hb, solve(hb, lum, w)))[..., 0]
        self.centres = [uv[np.argmax(resid if k == "peak" else -resid, axis=0)] for k in lobes]
        self.form, self.terms = form, h.shape[1]
        best = np.full(p, np.inf)
        for width in WIDTHS:
            widths = np.full(p, width)
            coef = self._solve(hb, d, lum, w, [lobe(uv, c, widths) for c in self.centres])
            err = (
                ((np.clip(self._eval(hb, [lobe(uv, c, widths) for c in self.centres], coef), 0, 1) - d) ** 2).sum(2) * w
            ).sum(0)
            better = err < best
            if np.isinf(best).all():
                self.coef, self.widths = coef, widths.copy()
            else:
                for a, b in zip(self.coef, coef):
                    a[better] = b[better]
                self.widths[better] = width
            best = np.minimum(err, best)

    def _design(self, hb, smooth, lobes):
        extra = [np.ones_like(smooth)[..., None]] if self.form == "lrgbc" else []
        return np.concatenate([smooth[..., None], *extra, *(g[..., None] for g in lobes)], -1)

    def _solve(self, hb, d, lum, w, lobes):
        x = np.concatenate([hb, *(g[..., None] for g in lobes)], -1)
        if self.form == "rgb":
            return (solve(x, d, w),)
        cl = solve(x, lum, w)[..., 0]
        smooth = np.einsum("npm,pm->np", hb, cl[:, : self.terms])
        return cl, solve(self._design(hb, smooth, lobes), d, w)

    def _eval(self, hb, lobes, coef):
        if self.form == "rgb":
            return np.einsum("npm,pmc->npc", np.concatenate([hb, *(g[..., None] for g in lobes)], -1), coef[0])
        smooth = np.einsum("npm,pm->np", hb, coef[0][:, : self.terms])
        return np.einsum("npm,pmc->npc", self._design(hb, smooth, lobes), coef[1])

    def render(self, h: np.ndarray, uv: np.ndarray) -> np.ndarray:
        hb = np.broadcast_to(h[:, None, :], (h.shape[0], self.widths.size, h.shape[1]))
        return np.clip(self._eval(hb, [lobe(uv, c, self.widths) for c in self.centres], self.coef), 0, 1)


def levels(v: np.ndarray) -> np.ndarray:
    return np.round(np.clip(v, 0, 1) * 255)


def run(train_path: Path, held_path: Path, stride: int) -> dict[str, np.ndarray]:
    """Each variant's held-out renders (N, P, 3) and the photos, on every ``stride``-th pixel."""
    train, held = load_capture(train_path), load_capture(held_path)
    h = train.shape[0]
    t = train.tile(0, h, "display")
    d = t.full.reshape(train.n_lights, -1, 3)[:, ::stride].astype(np.float64)
    w = t.valid.reshape(train.n_lights, -1)[:, ::stride].astype(np.float64)
    photos = held.tile(0, h, "display").full.reshape(held.n_lights, -1, 3)[:, ::stride].astype(np.float64)
    (lu, lv), (hu, hv) = basis.light_uv(train.directions), basis.light_uv(held.directions)
    uv = np.stack(basis.light_coords(lu, lv, "stereographic"), -1)
    uv_held = np.stack(basis.light_coords(hu, hv, "stereographic"), -1)
    out = {"photos": photos}
    masks = None
    for name, terms, lobes, form in VARIANTS:
        h, h_held = basis.hsh(lu, lv, terms), basis.hsh(hu, hv, terms)
        if form.startswith("pca"):
            b = capture_basis(h, d, w, int(form[3:]))
            h, h_held, form = h @ b.T, h_held @ b.T, "rgb"
        if form == "bits":
            out[name] = shadow_bits(h, h_held, d, w, uv, uv_held, train.directions, held.directions, lobes)
            continue
        if form == "mask":
            if masks is None:
                masks = cbm_masks(train, (lu, lv), (hu, hv), stride)
            out[name] = masked(h, h_held, d, w, uv, uv_held, *masks, lobes)
            continue
        f = Fit(h, d, w, uv, lobes, form)
        out[name] = f.render(h_held, uv_held)
    return out


def cbm_masks(train, train_uv, held_uv, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """The CBM's soft shadow masks (N, P) at the training and the held-out lights, on every
    ``stride``-th pixel: its classifier fitted by ``cbm fit`` (linear radiance)."""
    from cbm.fitting.models.cbm.fit import fit_cbm
    from cbm.fitting.models.reference import shadow_mask_value
    from cbm.fitting.models.settings import CBMOptions

    fit = fit_cbm(train, CBMOptions(progress=False))
    coeffs = np.stack([fit.channels[f"cbm.shadow.a{i}"].ravel()[::stride] for i in range(6)], -1)
    s, basis_name = fit.settings.shadow_softness, fit.settings.light_basis
    return tuple(
        np.stack([shadow_mask_value(coeffs, u, v, s, basis_name) for u, v in zip(*lights)]).astype(np.float64)
        for lights in (train_uv, held_uv)
    )


def masked(h, h_held, d, w, uv, uv_held, m, m_held, lobes) -> np.ndarray:
    """Held-out renders of m * (k_c smooth + lobe_c) + g_c, the smooth term fitted through the mask."""
    n, p, _ = d.shape
    lum = d.mean(-1, keepdims=True)
    mh = m[..., None] * h[:, None, :]
    ones = np.ones((n, p, 1))
    c = solve(np.concatenate([mh, ones], -1), lum, w)[:, :-1, 0]  # (P, M): the lit surface's smooth term
    smooth, smooth_held = np.einsum("npm,pm->np", mh, c), m_held * (h_held @ c.T)
    design, design_held = [smooth, np.ones_like(smooth)], [smooth_held, np.ones_like(smooth_held)]
    if not lobes:
        return design_render(design, design_held, d, w)
    centre = uv[np.argmax(lum[..., 0] - smooth, axis=0)]
    return lobe_render(design, design_held, m, m_held, centre, uv, uv_held, d, w)


def design_render(design, design_held, d, w) -> np.ndarray:
    """Held-out renders (N', P, 3) of the per-pixel least-squares fit of d on the (N, P) columns
    ``design``, evaluated on ``design_held``."""
    coef = solve(np.stack(design, -1), d, w)
    return np.clip(np.einsum("npm,pmc->npc", np.stack(design_held, -1), coef), 0, 1)


def lobe_render(design, design_held, gate, gate_held, centre, uv, uv_held, d, w) -> np.ndarray:
    """:func:`design_render` with a lobe at ``centre`` (P, 2) times ``gate`` as one more column, its
    width per pixel the one of WIDTHS with the least training error."""
    p = d.shape[1]
    best, rows = np.full(p, np.inf), None
    for width in WIDTHS:
        g, gh = lobe(uv, centre, np.full(p, width)), lobe(uv_held, centre, np.full(p, width))
        x = np.stack([*design, gate * g], -1)
        coef = solve(x, d, w)
        err = (((np.clip(np.einsum("npm,pmc->npc", x, coef), 0, 1) - d) ** 2).sum(2) * w).sum(0)
        pred = np.einsum("npm,pmc->npc", np.stack([*design_held, gate_held * gh], -1), coef)
        rows = pred if rows is None else np.where((err < best)[None, :, None], pred, rows)
        best = np.minimum(best, err)
    return np.clip(rows, 0, 1)


def shadow_bits(h, h_held, d, w, uv, uv_held, dirs, dirs_held, lobes) -> np.ndarray:
    """Held-out renders (N', P, 3) of the lrgbc form with a shadow bit per training light (see the
    module docstring): render = lit * (k_c smooth + lobe_c) + g_c."""
    n, p, _ = d.shape
    lum = d.mean(-1)
    hb = np.broadcast_to(h[:, None, :], (n, p, h.shape[1]))
    lit = np.ones((n, p))
    for _ in range(3):  # the shadowed samples out of the smooth fit, then flagged again
        c = solve(hb, lum[..., None], w * lit)[..., 0]
        smooth = np.einsum("npm,pm->np", hb, c)
        lit = (lum >= SHADOW_SHARE * smooth).astype(np.float64)
    ang = np.arccos(np.clip(dirs_held @ dirs.T, -1, 1))  # (N', N)
    near = np.argsort(ang, axis=1)[:, :VOTERS]
    vw = np.exp(-((np.take_along_axis(ang, near, 1) / VOTE_WIDTH) ** 2)) + 1e-12
    vote = np.einsum("hk,hkp->hp", vw / vw.sum(1, keepdims=True), lit[near])  # (N', P) lit share
    smooth_held = h_held @ c.T
    design = [lit * smooth, np.ones_like(smooth)]
    design_held = [vote * smooth_held, np.ones_like(smooth_held)]
    if not lobes:
        return design_render(design, design_held, d, w)
    centre = uv[np.argmax(np.where(lit > 0, lum - smooth, -np.inf), axis=0)]
    return lobe_render(design, design_held, lit, vote, centre, uv, uv_held, d, w)


def capture_basis(h: np.ndarray, d: np.ndarray, w: np.ndarray, k: int) -> np.ndarray:
    """(k, M): the k functions of the basis h (N, M) that render this capture's training photos
    best: the principal directions of every pixel's and colour's least-squares render at the
    training lights (which lie in the span of h), written back as coefficients of h."""
    n, p, _ = d.shape
    hb = np.broadcast_to(h[:, None, :], (n, p, h.shape[1]))
    c = solve(hb, d, w)  # (P, M, 3)
    renders = np.moveaxis(c, 2, 1).reshape(-1, h.shape[1]) @ h.T  # (3P, N)
    _, _, vt = np.linalg.svd(renders, full_matrices=False)  # uncentred: the mean render is kept
    return vt[:k] @ np.linalg.pinv(h).T  # (k, N) light-space directions -> (k, M) coefficients


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthrti", type=Path, default=None)
    ap.add_argument("--capture", nargs=2, type=Path, action="append", default=[], metavar=("TRAIN", "HELD"))
    ap.add_argument("--stride", type=int, default=None, help="every k-th pixel (default 11 on SynthRTI, 3 else)")
    ap.add_argument("--variants", default=None, help="comma-separated names (default: all)")
    a = ap.parse_args(argv)
    global VARIANTS
    if a.variants:
        wanted = a.variants.split(",")
        VARIANTS = tuple(v for v in VARIANTS if v[0] in wanted)
    names = [v[0] for v in VARIANTS]
    if a.synthrti is not None:
        rows = {}
        for group in DEV_SETS:
            for s in sorted((a.synthrti / group).glob("material*"), key=lambda p: int(p.name[8:])):
                r = run(s / "Dome" / "dirs.lp", s / "Test" / "dirs.lp", a.stride or 11)
                p = levels(r["photos"])
                rows[f"{group}/{s.name}"] = [
                    np.mean(
                        [
                            20 * np.log10(255 / max(np.sqrt(np.mean((levels(x) - y) ** 2)), 1e-3))
                            for x, y in zip(r[n], p)
                        ]
                    )
                    for n in names
                ]
                print(
                    f"{group}/{s.name}: " + "  ".join(f"{n} {v:.2f}" for n, v in zip(names, rows[f"{group}/{s.name}"])),
                    flush=True,
                )
        print("mean mPSNR: " + "  ".join(f"{n} {v:.2f}" for n, v in zip(names, np.mean(list(rows.values()), 0))))
    for train, held in a.capture:
        r = run(train, held, a.stride or 3)
        p = levels(r["photos"])
        print(
            f"{train}: RMSE " + "  ".join(f"{n} {np.sqrt(np.mean((levels(r[n]) - p) ** 2)):.2f}" for n in names),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
