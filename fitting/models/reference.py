"""The reference (numpy) renderer of every model: the twin of each GLSL function.

Every ``*_value`` / ``render_*`` function here has a GLSL counterpart in ``shaders/`` with the same
name and formula; ``tests/test_shaders.py`` renders both and compares them.

Longer than 500 lines on purpose: the twins of the shaders' model functions are one set, read
beside ``shaders/include/``, as the shaders are; a model's twins split off would part a render from
the normals and the enhancement views it shares with the others.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from cbm.fitting.core import colour
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import Light, light_within_fit
from cbm.fitting.models import basis, registry
from cbm.fitting.models.model import CBM_LOBE_TERMS, PTM_CHANNELS, PTM_RGB_CHANNELS, Model
from cbm.fitting.models.rbf_basis import RBFBasis, rbf_channels
from cbm.fitting.models.registry import LightShader
from cbm.fitting.models.settings import MAX_EXPONENT, CBMSettings
from cbm.fitting.models.views import Component, component_note, components


def sum_lights(shade: LightShader, lights: list[Light], shape: tuple[int, int]) -> np.ndarray:
    """The sum of ``shade`` over ``lights``: (H, W, 3) float32, zero for no light."""
    out = np.zeros((*shape, 3), np.float32)
    for light in lights:
        out += shade(light)
    return out


def ptm_value(coeffs: np.ndarray, lu: float, lv: float) -> np.ndarray:
    """PTM luminance, clamped at zero: max(0, a0 lu^2 + a1 lv^2 + a2 lu lv + a3 lu + a4 lv + a5).

    coeffs : (..., 6) -> (...)
    """
    return np.maximum(basis.biquadratic_value(coeffs, lu, lv), 0.0)


def ptm_light(model: Model, component: Component | None = None) -> LightShader:
    """The PTM of ``model`` as a :data:`LightShader` (its planes gathered once)."""
    model.require("ptm")
    coeffs, chroma = ptm_planes(model)
    linear = to_linear(model, "ptm")
    return lambda light: shade_ptm(coeffs, chroma, [light], linear)


def fit_space(model: Model, name: str) -> str:
    """Where model ``name`` was fitted: "linear" (radiance) or "display" (the stored values, e.g.
    sRGB), from ``meta[name]["space"]`` (default linear)."""
    space = (model.meta.get(name) or {}).get("space", "linear")
    if space not in ("linear", "display"):
        raise CbmError(f"{model.path or 'model'}: {name} fitted in an unknown space {space!r}; refit it")
    return space


def to_linear(model: Model, name: str):
    """The function from model ``name``'s values to linear radiance: None (they are radiance) or
    :func:`cbm.fitting.core.colour.decode_display` in the model's colour space (a display-space fit)."""
    if fit_space(model, name) == "linear":
        return None
    return functools.partial(colour.decode_display, color_space=model.color_space)


def ptm_planes(model: Model) -> tuple[np.ndarray, np.ndarray | None]:
    """A PTM's coefficients and chroma: (H, W, 6) and (H, W, 3) in LRGB form, or (H, W, 3, 6) (a
    polynomial per colour) and None in RGB form (PTM_FORMAT_RGB)."""
    model.require("ptm")
    if model.ptm_form == "lrgb":
        return model.stack(PTM_CHANNELS[:6]), model.stack(PTM_CHANNELS[6:])
    return np.stack([model.stack(PTM_RGB_CHANNELS[6 * c : 6 * c + 6]) for c in range(3)], axis=-2), None


def ptm_luminance(coeffs: np.ndarray) -> np.ndarray:
    """The luminance polynomial (H, W, 6) of :func:`ptm_planes`' coefficients: LRGB's own, or the
    mean of the RGB form's three (what its normals and enhancement views are taken from)."""
    return coeffs if coeffs.ndim == 3 else coeffs.mean(axis=-2)


def ptm_colour(coeffs: np.ndarray, chroma: np.ndarray | None, lu, lv) -> np.ndarray:
    """(H, W, 3) colour of a PTM at (lu, lv) (scalars or (H, W) arrays): chroma * ptm_value (LRGB)
    or each colour's ptm_value (RGB)."""
    if chroma is not None:
        return ptm_value(coeffs, lu, lv)[..., None] * chroma
    return ptm_value(coeffs, np.asarray(lu)[..., None], np.asarray(lv)[..., None])


def shade_ptm(coeffs: np.ndarray, chroma: np.ndarray | None, lights: list[Light], linear=None) -> np.ndarray:
    """Sum over lights above the surface of intensity * colour * :func:`ptm_colour` (taken to
    linear radiance by ``linear``, :func:`to_linear`, for a display-space fit).

    coeffs, chroma : as :func:`ptm_planes` -> (H, W, 3) float32 linear.
    """
    out = np.zeros(coeffs.shape[:2] + (3,), np.float32)
    for light in lights:
        if light.above:
            v = ptm_colour(coeffs, chroma, *light.uv)
            out += (v if linear is None else linear(v)) * light.rgb
    return out


def ptm_normals(coeffs: np.ndarray) -> np.ndarray:
    """Surface normals from the light direction that maximises each pixel's PTM (Malzbender 2001)::

        lu0 = (a2 a4 - 2 a1 a3) / (4 a0 a1 - a2^2)
        lv0 = (a2 a3 - 2 a0 a4) / (4 a0 a1 - a2^2)
        n   = (lu0, lv0, sqrt(1 - lu0^2 - lv0^2))

    Where the biquadratic has no maximum (Hessian not negative definite) the Lambertian reading of
    the linear terms is used instead: a3 ~ rho nx, a4 ~ rho ny, a5 ~ rho nz.
    coeffs : (..., 6) -> (..., 3) unit normals (x right, y up, z toward the camera).
    """
    c = np.asarray(coeffs, np.float32)
    a0, a1, a2, a3, a4, a5 = (c[..., k] for k in range(6))
    det = 4.0 * a0 * a1 - a2 * a2
    has_max = (a0 < 0) & (det > 1e-12)
    inv = 1.0 / np.where(has_max, det, 1.0)  # avoid dividing by ~0 where the branch is not taken
    n = np.empty(c.shape[:-1] + (3,), np.float32)
    lu0 = (a2 * a4 - 2.0 * a1 * a3) * inv
    lv0 = (a2 * a3 - 2.0 * a0 * a4) * inv
    r2 = lu0 * lu0 + lv0 * lv0
    # a maximum outside the unit disk is pulled onto its rim: a grazing normal, z = 0 exactly
    # (sqrt(1 - |l0|^2) of the rescaled l0 would turn float32 rounding into ~1e-4; the shader agrees)
    outside = r2 > 1.0
    shrink = np.where(outside, 1.0 / np.sqrt(np.maximum(r2, 1.0)), 1.0)
    lu0 *= shrink
    lv0 *= shrink
    nz = np.where(outside, 0.0, np.sqrt(np.maximum(1.0 - r2, 0.0)))
    n[..., 0] = np.where(has_max, lu0, a3)
    n[..., 1] = np.where(has_max, lv0, a4)
    n[..., 2] = np.where(has_max, nz, np.maximum(a5, 1e-6))
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return n


def ptm_surface_normals(model: Model) -> np.ndarray:
    """The normals of a PTM: :func:`ptm_normals` of its luminance polynomial.  (H, W, 3)"""
    return ptm_normals(ptm_luminance(ptm_planes(model)[0]))


# --------------------------------------------------------------------------------------------------
# CBM (thesis chapter 3): shadow mask x direct + specular + global, per light


def shadow_classifier_value(coeffs: np.ndarray, lu, lv, light_basis: str = "lu_lv") -> np.ndarray:
    """The biquadratic shadow classifier (eq. 3.4-3.5) at the light (lu, lv)::

        (u, v) = basis.light_coords(lu, lv, light_basis)
        q = a0 u^2 + a1 v^2 + a2 u v + a3 u + a4 v + a5      (trained on lit +1 / shadow -1)

    coeffs : (..., 6) -> (...)
    """
    return basis.biquadratic_value(coeffs, *basis.light_coords(lu, lv, light_basis))


def shadow_mask_value(coeffs: np.ndarray, lu, lv, softness: float, light_basis: str = "lu_lv") -> np.ndarray:
    """Soft shadow mask (Algorithm 1, Fig. 3.8): m = clamp(1 + q / softness, 0, 1), q from
    :func:`shadow_classifier_value`.  1 on the lit side (q > 0), falling linearly to 0 at distance
    ``softness`` into the shadow side.  coeffs : (..., 6) -> (...)
    """
    q = shadow_classifier_value(coeffs, lu, lv, light_basis)
    return np.clip(1.0 + q / np.float32(softness), 0.0, 1.0)


def direct_value(coeffs: np.ndarray, lu, lv, lz, direct_model: str = "bilinear") -> np.ndarray:
    """Unshadowed direct luminance, clamped at 0 (eq. 3.6)::

        bilinear: max(0, alpha lu + beta lv + gamma)
        lambert:  max(0, alpha lu + beta lv + gamma lz)     ((alpha, beta, gamma) = albedo * normal)

    coeffs : (..., 3) -> (...)
    """
    c = np.moveaxis(np.asarray(coeffs), -1, 0)
    last = lz if direct_model == "lambert" else 1.0
    return np.maximum(c[0] * lu + c[1] * lv + c[2] * last, 0.0)


def specular_value(coeffs: np.ndarray, lu, lv, light_basis: str = "lu_lv") -> np.ndarray:
    """Specular lobe (eq. 3.7)::

        (u, v) = basis.light_coords(lu, lv, light_basis)
        S = eta exp(-((u - mu_x)^2 + (v - mu_y)^2) / delta)

    coeffs : (..., 4) = (eta, mu_x, mu_y, delta), delta > 0 -> (...)
    """
    eta, mx, my, delta = np.moveaxis(np.asarray(coeffs), -1, 0)
    u, v = basis.light_coords(lu, lv, light_basis)
    r2 = (u - mx) ** 2 + (v - my) ** 2
    return eta * np.exp(-r2 / np.maximum(delta, 1e-6))  # delta is stored > 0; the guard mirrors the shader


def global_value(coeffs: np.ndarray, lu, lv, global_model: str = "gaussian", light_basis: str = "lu_lv") -> np.ndarray:
    """Global luminance (eq. 3.8-3.11); coeffs (..., 6) = (a, b, c, d, e, k), at the light's
    (u, v) = basis.light_coords(lu, lv, light_basis)::

        gaussian:    exp(k - (a u^2 + b v^2 + c u v + d u + e v))      (K = e^k)
        biquadratic: max(0, a u^2 + b v^2 + c u v + d u + e v + k)
        paraboloid:  the biquadratic with c = 0 (stored so), 5 coefficients
    """
    a, b, c, d, e, k = np.moveaxis(np.asarray(coeffs), -1, 0)
    lu, lv = basis.light_coords(lu, lv, light_basis)
    quad = a * lu * lu + b * lv * lv + c * lu * lv + d * lu + e * lv
    if global_model == "gaussian":
        return np.exp(np.minimum(k - quad, MAX_EXPONENT))
    return np.maximum(quad + k, 0.0)


def direct_hsh_value(coeffs: np.ndarray, lu, lv) -> np.ndarray:
    """The hsh-lobe variant's direct luminance: sum_i c_i h_i(lu, lv) over the 16 hemispherical
    harmonics (:func:`cbm.fitting.models.basis.hsh`), not clamped (the variant clamps its sum of
    terms).  coeffs : (..., 16) -> (...)"""
    h = basis.hsh(lu, lv, CBM_LOBE_TERMS).astype(np.float32)
    return np.asarray(coeffs) @ h if h.ndim == 1 else (np.asarray(coeffs) * h).sum(-1)


def cbm_planes(model: Model) -> dict[str, np.ndarray]:
    """The CBM coefficient groups as (H, W, k) arrays (the hsh-lobe variant's direct term has 16
    coefficients, and it has no shadow or global shape)."""
    model.require("cbm")
    if model.cbm_variant == "hsh-lobe":
        return {
            "direct": model.stack([f"cbm.direct.c{i}" for i in range(CBM_LOBE_TERMS)]),
            "spec": model.stack(["cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta"]),
            **{f"{t}_rgb": model.stack([f"cbm.{t}.{c}" for c in "RGB"]) for t in ("direct", "global", "spec")},
        }
    return {
        "shadow": model.stack([f"cbm.shadow.a{i}" for i in range(6)]),
        "direct": model.stack(["cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma"]),
        "spec": model.stack(["cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta"]),
        "global": model.stack([f"cbm.global.{c}" for c in "abcdek"]),
        "direct_rgb": model.stack([f"cbm.direct.{c}" for c in "RGB"]),
        "global_rgb": model.stack([f"cbm.global.{c}" for c in "RGB"]),
        "spec_rgb": model.stack([f"cbm.spec.{c}" for c in "RGB"]),
    }


def cbm_normals(direct: np.ndarray) -> np.ndarray:
    """Normals from the direct term: normalize(alpha, beta, max(gamma, 1e-6)); (..., 3) -> (..., 3).

    Exact for ``--direct lambert`` (its coefficients are albedo * normal); a reading of the light
    gradient for the bilinear form.
    """
    n = np.concatenate([direct[..., :2], np.maximum(direct[..., 2:3], 1e-6)], axis=-1)
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)


def lambertian_normals(value_at: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Normals by photometric stereo on a model's renders: ``value_at(l)``, the (..., 3) linear
    radiance at each unit light l of :data:`cbm.fitting.models.basis.NORMAL_LIGHTS`, averaged over
    the colours and fitted by least squares with rho n . l (the pseudo-inverse ``basis.NORMAL_PINV``),
    then as :func:`cbm_normals`.  One light at a time: memory of two images, whatever the lights.
    -> (..., 3)"""
    n = None
    for light, column in zip(basis.NORMAL_LIGHTS, basis.NORMAL_PINV.T.astype(np.float32)):
        term = colour.grey(value_at(light))[..., None] * column
        n = term if n is None else n + term
    return cbm_normals(n)


def hsh_normals(
    coeffs: np.ndarray, direct_rgb: np.ndarray, global_rgb: np.ndarray, color_space: str = "srgb"
) -> np.ndarray:
    """Normals of the hsh-lobe CBM: :func:`lambertian_normals` of its diffuse part
    max(0, direct_rgb * D + global_rgb) (D: :func:`direct_hsh_value`), decoded to linear radiance.
    (A linear reading of the terms would be bent toward the zenith by the display encoding; the
    direct term alone is meaningless where the fit gave the light to the constant.)
    coeffs : (..., 16), the colours (..., 3) -> (..., 3)"""

    def diffuse(light: np.ndarray) -> np.ndarray:
        d = direct_hsh_value(coeffs, light[0], light[1])[..., None]
        return colour.decode_display(np.maximum(d * direct_rgb + global_rgb, 0.0), color_space)

    return lambertian_normals(diffuse)


def cbm_surface_normals(p: dict[str, np.ndarray], color_space: str = "srgb") -> np.ndarray:
    """The normals of a CBM from its :func:`cbm_planes`: :func:`cbm_normals` of the thesis's direct
    term, :func:`hsh_normals` of the hsh-lobe variant's."""
    if p["direct"].shape[-1] == CBM_LOBE_TERMS:
        return hsh_normals(p["direct"], p["direct_rgb"], p["global_rgb"], color_space)
    return cbm_normals(p["direct"])


def cbm_model_normals(model: Model) -> np.ndarray:
    """The normals of the CBM ``model`` holds: :func:`cbm_surface_normals` of its planes.  (H, W, 3)"""
    return cbm_surface_normals(cbm_planes(model), model.color_space)


def normals_rgb(n: np.ndarray) -> np.ndarray:
    """Normal map encoding, as a linear image: RGB = (n + 1) / 2."""
    return ((n + 1.0) * 0.5).astype(np.float32)


def cbm_light(model: Model, component: Component | None = None) -> LightShader:
    """The CBM of ``model`` (or its ``component``) as a :data:`LightShader` (its planes gathered once)."""
    p = cbm_planes(model)
    if model.cbm_variant == "hsh-lobe":
        return lambda light: render_cbm_lobe(p, [light], component, model.color_space)
    st = CBMSettings.of(model)
    return lambda light: thesis_cbm_light(p, st, light, component)


def thesis_cbm_light(
    p: dict[str, np.ndarray], st: CBMSettings, light: Light, component: Component | None
) -> np.ndarray:
    """One light's term of :func:`render_cbm` for the thesis's variant (planes ``p`` of
    :func:`cbm_planes`, its settings ``st``): (H, W, 3), zero for a light at or below the surface."""
    shape = p["direct_rgb"].shape
    if not light.above:
        return np.zeros(shape, np.float32)
    lu, lv = light.uv
    lz = light.direction[2]
    m = shadow_mask_value(p["shadow"], lu, lv, st.shadow_softness, st.light_basis)[..., None]
    if component is Component.SHADOW:
        return np.broadcast_to(m, shape) * light.rgb
    terms = {
        Component.DIRECT: lambda: (
            p["direct_rgb"] * (m * direct_value(p["direct"], lu, lv, lz, st.direct_model)[..., None])
        ),
        Component.SPECULAR: lambda: p["spec_rgb"] * specular_value(p["spec"], lu, lv, st.light_basis)[..., None],
        Component.GLOBAL: lambda: (
            p["global_rgb"] * global_value(p["global"], lu, lv, st.global_model, st.light_basis)[..., None]
        ),
    }
    contrib = terms[component]() if component is not None else sum(t() for t in terms.values())
    return contrib * light.rgb


def render_cbm_lobe(
    p: dict[str, np.ndarray], lights: list[Light], component: Component | None, color_space: str
) -> np.ndarray:
    """The hsh-lobe variant: sum over lights of intensity * colour * decode_display(max(0, direct_rgb
    * D + global_rgb + spec_rgb * S)), D : :func:`direct_hsh_value`, S : :func:`specular_value` (in
    stereographic coordinates); it is always fitted to display values, decoded in the model's
    ``color_space``, as the shader does.  A ``component`` shows its term alone, decoded; it has no
    shadow term ("shadow": 1, all lit)."""
    out = np.zeros(p["direct_rgb"].shape, np.float32)
    for light in lights:
        if not light.above:
            continue
        if component is Component.SHADOW:
            out += np.float32(1.0) * light.rgb
            continue
        lu, lv = light.uv
        v = np.zeros(out.shape, np.float32)
        if component in (None, Component.DIRECT):
            v += p["direct_rgb"] * direct_hsh_value(p["direct"], lu, lv)[..., None]
        if component in (None, Component.SPECULAR):
            v += p["spec_rgb"] * specular_value(p["spec"], lu, lv, "stereographic")[..., None]
        if component in (None, Component.GLOBAL):
            v += p["global_rgb"]
        out += colour.decode_display(np.maximum(v, 0.0), color_space) * light.rgb
    return out


# --------------------------------------------------------------------------------------------------
# HSH: one set of hemispherical-harmonic terms per colour channel


def hsh_value(coeffs: np.ndarray, lu: float, lv: float) -> np.ndarray:
    """HSH radiance of each colour, clamped at zero: max(0, sum_i c_i h_i(lu, lv)) with h the basis
    of :func:`cbm.fitting.models.basis.hsh`.

    coeffs : (..., 3, terms) -> (..., 3)
    """
    c = np.asarray(coeffs)
    weights = basis.hsh(lu, lv, c.shape[-1]).astype(np.float32)
    return np.maximum(c @ weights, 0.0)


def hsh_coeffs(model: Model) -> np.ndarray:
    """The model's HSH coefficients as (H, W, 3, terms) float32 (an LRGB one expanded per colour)."""
    model.require("hsh")
    n = model.hsh_terms
    # an LRGB HSH as the RGB one it equals: chroma_c * max(L, 0) = max(chroma_c * L, 0), chroma >= 0
    return np.stack([np.stack([model.channel(f"hsh.{c}.c{i}") for i in range(n)], -1) for c in "RGB"], axis=-2)


def hsh_max_radius(model: Model) -> float:
    """The largest |(lu, lv)| the model's HSH is evaluated at: sin of its ``meta["hsh"]["max_zenith"]``
    (RTIViewer limits the zenith angle of an imported .rti's light), 1 for no limit."""
    zenith = (model.meta.get("hsh") or {}).get("max_zenith")
    return 1.0 if zenith is None else float(np.sin(zenith))


def limit_zenith(lu: float, lv: float, max_radius: float) -> tuple[float, float]:
    """(lu, lv) moved toward the pole so that its radius is at most ``max_radius`` (same azimuth)."""
    r = float(np.hypot(lu, lv))
    return (lu, lv) if r <= max_radius else (lu * max_radius / r, lv * max_radius / r)


def hsh_surface_normals(model: Model) -> np.ndarray:
    """The normals of an HSH: :func:`lambertian_normals` of its radiance (:func:`hsh_value`, decoded
    where it was fitted to display values) at the normal lights, where no zenith limit applies (it
    limits a viewer's light, not the surface).  (H, W, 3)"""
    coeffs = hsh_coeffs(model)
    linear = to_linear(model, "hsh") or (lambda v: v)
    return lambertian_normals(lambda light: linear(hsh_value(coeffs, light[0], light[1])))


def hsh_light(model: Model, component: Component | None = None) -> LightShader:
    """The HSH of ``model`` as a :data:`LightShader` (its coefficients gathered once)."""
    many = hsh_at_lights(model)
    return lambda light: many([light])[0]


def hsh_at_lights(model: Model) -> Callable[[list[Light]], np.ndarray]:
    """The HSH of ``model`` at each of a list of lights (:func:`hsh_value` of each light's zenith-
    limited (lu, lv), decoded, times the light), in one matrix product: (N, H, W, 3), zero for a
    light at or below the surface; its coefficients gathered once."""
    coeffs = hsh_coeffs(model)
    terms, r = coeffs.shape[-1], hsh_max_radius(model)
    linear = to_linear(model, "hsh") or (lambda v: v)

    def shade(lights: list[Light]) -> np.ndarray:
        uv = np.array([limit_zenith(*light.uv, r) for light in lights], np.float64).reshape(-1, 2)
        above = np.array([light.above for light in lights], np.float32)
        weights = basis.hsh(uv[:, 0], uv[:, 1], terms).astype(np.float32) * above[:, None]  # (N, terms)
        v = weights @ coeffs.reshape(-1, terms).T  # (N, H W 3)
        v = linear(np.maximum(v, 0.0, out=v).reshape(len(lights), *coeffs.shape[:-1]))
        v *= _rgbs(lights)
        return v

    return shade


# --------------------------------------------------------------------------------------------------
# RBF: a PCA of the samples, its basis interpolated over the capture's lights


def rbf_value(coeffs: np.ndarray, mean: np.ndarray, components: np.ndarray) -> np.ndarray:
    """max(0, m(L) + sum_p c_p E_p(L)) per colour (:mod:`cbm.fitting.models.rbf`).

    coeffs : (..., P);  mean : (3,) m(L);  components : (P, 3) E(L) -> (..., 3)
    """
    return np.maximum(mean.astype(np.float32) + coeffs @ components.astype(np.float32), 0.0)


def rbf_parts(model: Model):
    """The RBF of ``model``: (coeffs (H, W, P), its :class:`~cbm.fitting.models.rbf.RBFBasis`, the
    function from its values to linear radiance)."""
    model.require("rbf")
    rbf = RBFBasis.from_meta(model.meta)
    coeffs = model.stack(rbf_channels(model.rbf_planes))
    if coeffs.shape[-1] != rbf.planes:
        raise CbmError(f"{model.path or 'model'}: {coeffs.shape[-1]} RBF channels for {rbf.planes} components; refit")
    return coeffs, rbf, to_linear(model, "rbf") or (lambda v: v)


def rbf_surface_normals(model: Model) -> np.ndarray:
    """The normals of an RBF: :func:`lambertian_normals` of its radiance (:func:`rbf_value`, decoded
    where it was fitted to display values) at the normal lights.  (H, W, 3)"""
    coeffs, rbf, linear = rbf_parts(model)
    return lambertian_normals(lambda light: linear(rbf_value(coeffs, *rbf.at(light))))


def rbf_light(model: Model, component: Component | None = None) -> LightShader:
    """The RBF of ``model`` as a :data:`LightShader` (its coefficients and basis gathered once)."""
    many = rbf_at_lights(model)
    return lambda light: many([light])[0]


def rbf_at_lights(model: Model) -> Callable[[list[Light]], np.ndarray]:
    """The RBF of ``model`` at each of a list of lights (:func:`rbf_value` with the basis at each
    light, decoded, times the light), in one matrix product: (N, H, W, 3), zero for a light at or
    below the surface; its coefficients and basis gathered once."""
    coeffs, rbf, linear = rbf_parts(model)
    planes = coeffs.shape[-1]

    def shade(lights: list[Light]) -> np.ndarray:
        n = len(lights)
        means, components = np.zeros((n, 3), np.float32), np.zeros((n, planes, 3), np.float32)
        for k, light in enumerate(lights):
            if light.above:
                means[k], components[k] = rbf.at(light.direction)
        v = coeffs.reshape(-1, planes) @ np.moveaxis(components, 1, 0).reshape(planes, 3 * n) + means.reshape(-1)
        v = np.moveaxis(np.maximum(v, 0.0, out=v).reshape(*coeffs.shape[:-1], n, 3), -2, 0)
        above = np.array([light.above for light in lights], np.float32)[:, None, None, None]
        return linear(v) * (above * _rgbs(lights))

    return shade


def surface_normals(model: Model, which: str) -> np.ndarray:
    """(H, W, 3) unit normals (x right, y up, z toward the camera) of model ``which`` of ``model``,
    by its kind's ``normals``: PTM's light of maximum (:func:`ptm_normals`), the CBM's
    (:func:`cbm_surface_normals`), HSH's and RBF's Lambertian fit to their renders."""
    model.require(which)
    return registry.kind(which).normals(model)


def _rgbs(lights: list[Light]) -> np.ndarray:
    """(N, 1, 1, 3): each light's intensity times its colour, to scale (N, H, W, 3) renders."""
    return np.array([light.rgb for light in lights], np.float32).reshape(-1, 1, 1, 3)


def at_lights(model: Model, which: str, lights: list[Light], component: str | Component | None = None) -> np.ndarray:
    """Model ``which`` of ``model`` rendered at each of ``lights`` alone, one picture each (an
    export's samples): (N, H, W, 3) linear, as ``render(model, which, [light])`` for each light;
    its planes gathered once, and one matrix product for all of them where the model is linear
    (its kind's ``at_lights``)."""
    component = None if component is None else Component(component)
    if component is Component.NORMALS:
        raise ValueError("normals do not depend on the light: use surface_normals")
    model.require(which)
    kind = registry.kind(which)
    lights = seen_lights(model, lights)
    if component is None and kind.at_lights is not None:
        return kind.at_lights(model)(lights)
    shade = kind.light(model, component)
    return np.stack([shade(light) for light in lights]) if lights else np.zeros((0, *model.shape, 3), np.float32)


def render(model: Model, which: str, lights: list[Light], component: str | Component | None = None) -> np.ndarray:
    """Model ``which`` of ``model`` (any in the registry) under ``lights``: the sum over the lights
    (each as :func:`seen_lights` has it) of its kind's one-light render, or one ``component`` of it
    (one its kind has; "normals": RGB = (n + 1) / 2 of its normals).  (H, W, 3) float32 linear."""
    component = None if component is None else Component(component)  # ValueError names an unknown one
    model.require(which)
    kind = registry.kind(which)
    if component not in components(which):
        raise CbmError(
            f"{kind.title} has no '{component.value}' component ({component_note(which)}); "
            f"use --model cbm for {component.value}"
        )
    if component is Component.NORMALS:
        return normals_rgb(kind.normals(model))
    return sum_lights(kind.light(model, component), seen_lights(model, lights), model.shape)


def seen_lights(model: Model, lights: list[Light]) -> list[Light]:
    """``lights`` as every model of ``model`` is evaluated at them: each below the lowest light it
    was fitted to raised to that elevation and dimmed (:func:`cbm.fitting.core.lights.within_fit`,
    the shaders' SUM_LIGHTS)."""
    lowest = model.lowest_light_z
    return [light_within_fit(light, lowest) for light in lights]


def render_ptm(model: Model, lights: list[Light], component: str | Component | None = None) -> np.ndarray:
    """:func:`render` of the PTM: sum over lights of intensity * colour * chroma * ptm_value (LRGB),
    or each colour's ptm_value (RGB); ``component`` "normals": the PTM-maximum normals."""
    return render(model, "ptm", lights, component)


def render_cbm(model: Model, lights: list[Light], component: str | Component | None = None) -> np.ndarray:
    """:func:`render` of the CBM: sum over lights of intensity * colour * (direct_rgb * m * D +
    spec_rgb * S + global_rgb * G) (:func:`cbm_light`), or one ``component``: "direct" (m * D),
    "global", "shadow" (m, grey), "specular", "normals" (light-independent, RGB = (n + 1) / 2)."""
    return render(model, "cbm", lights, component)


def render_hsh(model: Model, lights: list[Light], component: str | Component | None = None) -> np.ndarray:
    """:func:`render` of the HSH: sum over lights above the surface of intensity * colour *
    hsh_value, each light's zenith angle limited as :func:`hsh_max_radius` says."""
    return render(model, "hsh", lights, component)


def render_rbf(model: Model, lights: list[Light], component: str | Component | None = None) -> np.ndarray:
    """:func:`render` of the RBF: sum over lights above the surface of intensity * colour *
    rbf_value at the light."""
    return render(model, "rbf", lights, component)


def exposure_to_uint8(img: np.ndarray, exposure: float = 1.0, color_space: str = "srgb") -> np.ndarray:
    """Linear render -> 8-bit image in the capture's colour space."""
    return colour.to_uint8(img * np.float32(exposure), color_space)
