"""HSH: hemispherical harmonics per colour channel (Gautron et al. 2004), the basis of RTIBuilder,
RTIViewer and relight, fitted to a capture by least squares.

Per pixel and colour c, the radiance under the light with (lu, lv) is ``max(0, sum_i a_ci h_i(lu, lv))``
with ``h`` the first 4, 9 or 16 functions of :func:`cbm.fitting.models.basis.hsh` (order 1, 2, 3).
The design is shared by every pixel: one pseudo-inverse for pixels with every sample usable, batched
normal equations for those with clipped samples (left out, as for PTM).  Rendering:
:func:`cbm.fitting.models.reference.render_hsh`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm.fitting.capture.capture import Capture
from cbm.fitting.core.documents import finite_number
from cbm.fitting.models import basis, fit_space, reference
from cbm.fitting.models.model import HSH_TERM_COUNTS, Model, hsh_channels, hsh_lrgb_channels
from cbm.fitting.models.ptm import fit_tile
from cbm.fitting.models.registry import Fitted, ModelKind, Shader, register, section_schema
from cbm.fitting.models.settings import DEFAULT_HSH_TERMS, HSH_FORMS
from cbm.fitting.numerics.linsolve import masked_lstsq
from cbm.fitting.numerics.parallel import fit_bands
from cbm.fitting.numerics.scratch import Scratch, release

#: terms per colour fitted by default: order 2, as RTIBuilder and relight (27 coefficients in RGB)
DEFAULT_TERMS = DEFAULT_HSH_TERMS


#: the forms an HSH is fitted in: a set of terms per colour, or luminance terms times a chroma
FORMS = HSH_FORMS


@dataclass(frozen=True)
class HSHFit:
    """coeffs : (H, W, 3, terms) per colour, or (H, W, terms) of luminance with chroma (H, W, 3)
    (LRGB form);  rmse : training RMSE in the fit's space."""

    coeffs: np.ndarray
    rmse: float
    chroma: np.ndarray | None = None

    def channels(self) -> dict[str, np.ndarray]:
        terms = self.coeffs.shape[-1]
        if self.chroma is not None:
            planes = [self.coeffs[..., i] for i in range(terms)] + [self.chroma[..., c] for c in range(3)]
            return dict(zip(hsh_lrgb_channels(terms), planes))
        planes = [self.coeffs[..., c, i] for c in range(3) for i in range(terms)]
        return dict(zip(hsh_channels(terms), planes))


def fit_hsh(
    capture: Capture,
    terms: int = DEFAULT_TERMS,
    rows: int | None = None,
    progress: bool | None = None,
    space: str = "linear",
    form: str = "rgb",
    scratch: Scratch | None = None,
) -> HSHFit:
    """Fit an HSH of ``terms`` terms to a capture's full photos, tile by tile; ``space``: "linear"
    radiance or the capture's "display" values (:meth:`Capture.tile`); ``form``: "rgb" (terms per
    colour) or "lrgb" (luminance terms, the mean of R, G, B, and a least-squares chroma as PTM's,
    kept non-negative so that it renders as the RGB form ``chroma_c * L``)."""
    if terms not in HSH_TERM_COUNTS:
        raise ValueError(f"HSH has 4, 9 or 16 terms per colour, not {terms}")
    if form not in FORMS:
        raise ValueError(f"HSH form {form!r}: choose from {', '.join(FORMS)}")
    capture.require_lights(terms, f"HSH with {terms} terms")
    h, w = capture.shape
    design = basis.hsh(*basis.light_uv(capture.directions), terms)
    lrgb = form == "lrgb"
    scratch = scratch or Scratch()  # the outputs: in memory, or spilled (each band handed back)
    coeffs = scratch.empty((h, w, terms) if lrgb else (h, w, 3, terms), np.float32)
    chroma = scratch.empty((h, w, 3), np.float32) if lrgb else None
    d32 = design.astype(np.float32)

    def fit_band(band):
        r0, r1 = band
        t = capture.tile(r0, r1, space)
        n = t.full.shape[0]
        rgb = t.full.reshape(n, -1, 3)
        valid = t.valid.reshape(n, -1)
        if lrgb:
            c, k, _ = fit_tile(rgb, valid, design, residual=False)
            k = np.maximum(k, 0.0)
            coeffs[r0:r1] = c.reshape(r1 - r0, w, terms)
            chroma[r0:r1] = k.reshape(r1 - r0, w, 3)
            release(coeffs, r0, r1)
            release(chroma, r0, r1)
            fitted = np.maximum(d32 @ c.T, 0.0)[..., None] * k  # (N, P, 3)
            r = fitted - rgb
            return float(np.sum(r[valid] ** 2, dtype=np.float64)), int(valid.sum()) * 3
        sse = 0.0
        for c in range(3):
            a = masked_lstsq(design, rgb[..., c], valid)  # (P, terms)
            coeffs[r0:r1, :, c] = a.reshape(r1 - r0, w, terms)
            r = np.maximum(d32 @ a.T, 0.0) - rgb[..., c]  # rendering clamps at 0
            sse += float(np.sum(r[valid] ** 2, dtype=np.float64))
        release(coeffs, r0, r1)
        return sse, int(valid.sum()) * 3

    return HSHFit(coeffs, fit_bands(capture.bands(rows), fit_band, "fitting HSH", progress), chroma)


def _fit(capture: Capture, options, space: str | None, band=None) -> Fitted:
    fit = fit_hsh(capture, options.hsh_terms, options.rows, options.progress, space, options.hsh_form, options.scratch)
    return Fitted(fit.channels(), fit.rmse, {"space": space})


def _channels(options) -> int:
    names = hsh_channels if options.hsh_form == "rgb" else hsh_lrgb_channels
    return len(names(options.hsh_terms))


#: four terms of one colour a texture; a file with fewer than 16 terms leaves the rest out (zero)
TEXTURES = tuple((f"hsh_{c}{k}", tuple(f"hsh.{c}.c{4 * k + i}" for i in range(4))) for c in "RGB" for k in range(4))


def _uniforms(model: Model) -> dict[str, object]:
    return {
        "u_hsh_display": reference.fit_space(model, "hsh") == "display",
        "u_hsh_max_radius": reference.hsh_max_radius(model),
    }


register(
    ModelKind(
        "hsh",
        _fit,
        parts=fit_space.parts("hsh"),
        chooses_space=True,
        describe=lambda model: fit_space.describe(model, "hsh"),
        channels=_channels,
        holds=lambda model: model.hsh_terms > 0,
        textures=TEXTURES,
        schema=section_schema(max_zenith=finite_number("an angle in radians", minimum=0, maximum=4)),
        light=reference.hsh_light,
        at_lights=reference.hsh_at_lights,
        normals=reference.hsh_surface_normals,
        shader=Shader(
            "hsh.glsl",
            defines=lambda model: {"HSH_TERMS": model.hsh_terms or HSH_TERM_COUNTS[-1]},
            forms=lambda: tuple({"HSH_TERMS": n} for n in sorted(HSH_TERM_COUNTS, reverse=True)),
            uniforms=_uniforms,
        ),
        rank=lambda model: 1,  # after the default CBM: docs/results.md, "Bases"
    )
)
