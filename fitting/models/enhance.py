"""RTIViewer-style enhancement views: numpy twins of ``shaders/include/enhance.glsl`` and
``shaders/unsharp.frag``.

Three views, as RTIViewer names them:

- specular enhancement: a Blinn-Phong lobe on the fitted normals (both models);
- diffuse gain: the PTM's curvature exaggerated about its maximum (PTM only);
- image unsharp masking: the rendered image sharpened (both models).

Lights are (lu, lv, lz) in the surface's tangent frame and the viewer is along the normal of the
plane, v = (0, 0, 1), as RTIViewer views its image head-on.

References
----------
Malzbender, T., Gelb, D., Wolters, H. "Polynomial Texture Maps", SIGGRAPH 2001, section 4
(specular enhancement, diffuse gain), https://doi.org/10.1145/383259.383320
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from cbm.fitting.core import colour
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import Light
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import (
    cbm_planes,
    cbm_surface_normals,
    direct_hsh_value,
    direct_value,
    global_value,
    ptm_colour,
    ptm_luminance,
    ptm_planes,
    shade_ptm,
    to_linear,
)
from cbm.fitting.models.settings import CBMSettings


class Enhance(Enum):
    """An enhancement view (``ENHANCE_<NAME>`` define for the per-fragment ones)."""

    SPECULAR = "specular"
    DIFFUSE_GAIN = "diffuse-gain"
    UNSHARP = "unsharp"

    @property
    def models(self) -> tuple[str, ...]:
        """The models it applies to: diffuse gain reshapes the PTM's biquadratic, so PTM only."""
        return ("ptm",) if self is Enhance.DIFFUSE_GAIN else ("ptm", "cbm")


#: the largest unsharp-mask kernel radius (pixels) the shader's weight array holds
MAX_BLUR_RADIUS = 16


@dataclass(frozen=True)
class EnhanceParams:
    """Parameters of the enhancement views, with RTIViewer's defaults (its SpecularEnhancement:
    kd 0.4, ks 0.7, exponent 75 of 1..150; DiffuseGain: gain 2 of 1..10; UnsharpMasking: gain 1).

    kd, ks, exponent : specular enhancement;  gain : diffuse gain g (1..10, 1 = the PTM itself);
    amount, sigma    : unsharp mask strength and Gaussian blur sigma in pixels (RTIViewer smooths
                       with repeated small filters instead; sigma 2 is our choice)
    """

    kd: float = 0.4
    ks: float = 0.7
    exponent: float = 75.0
    gain: float = 2.0
    amount: float = 1.0
    sigma: float = 2.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.gain <= 10.0:
            raise CbmError(f"--gain {self.gain}: diffuse gain takes 1 to 10 (1 shows the PTM unchanged)")
        if not 0.0 < self.sigma <= MAX_BLUR_RADIUS / 3.0:
            raise CbmError(f"--sigma {self.sigma}: choose a blur sigma in (0, {MAX_BLUR_RADIUS / 3.0:.2f}] pixels")
        if self.exponent <= 0.0:
            raise CbmError(f"--exponent {self.exponent}: the specular exponent must be positive")


def specular_enhance_value(n: np.ndarray, l, albedo: np.ndarray, kd: float, ks: float, exponent: float) -> np.ndarray:
    """Blinn-Phong shading of one light on the fitted normals (RTIViewer's specular enhancement)::

        h   = normalize(l + v),  v = (0, 0, 1)
        rgb = kd * albedo * max(n . l, 0) + ks * max(n . h, 0)^exponent

    (RTIViewer's own SpecularEnhancement writes (kd * rgb + ks * max(n . h, 0)^exponent) * L(lu, lv),
    both terms scaled by the LRGB PTM's luminance under the light; here the diffuse part is Lambert
    shading of the albedo instead, which works the same for both models.)
    n : (..., 3) unit normals;  l : (3,) or (..., 3) unit light;  albedo : (..., 3) -> (..., 3)
    """
    l = np.asarray(l, np.float32)
    h = l + np.array([0.0, 0.0, 1.0], np.float32)
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)  # |l + v| > 0 for any light above the plane
    ndl = np.maximum(np.sum(n * l, axis=-1), 0.0)[..., None]
    ndh = np.maximum(np.sum(n * h, axis=-1), 0.0)[..., None]
    return np.float32(kd) * albedo * ndl + np.float32(ks) * ndh ** np.float32(exponent)


def diffuse_gain_coeffs(coeffs: np.ndarray, lu0, lv0, gain: float) -> np.ndarray:
    """Diffuse gain (Malzbender 2001, eq. 8): the quadratic terms times g, the value and gradient
    at (lu0, lv0) kept::

        a0' = g a0,  a1' = g a1,  a2' = g a2
        a3' = (1 - g)(2 a0 lu0 + a2 lv0) + a3
        a4' = (1 - g)(2 a1 lv0 + a2 lu0) + a4
        a5' = (1 - g)(a0 lu0^2 + a1 lv0^2 + a2 lu0 lv0) + (a3 - a3') lu0 + (a4 - a4') lv0 + a5

    so L'(l) = L(l0) + grad L(l0) . (l - l0) + g (L(l) - L(l0) - grad L(l0) . (l - l0)).  (lu0, lv0)
    is the PTM's maximum, where the normal points (:func:`cbm.fitting.models.ptm.ptm_normals`' x, y).
    coeffs : (..., 6);  lu0, lv0 : (...) -> (..., 6)
    """
    a0, a1, a2, a3, a4, a5 = np.moveaxis(np.asarray(coeffs, np.float32), -1, 0)
    g = np.float32(gain)
    b3 = (1 - g) * (2 * a0 * lu0 + a2 * lv0) + a3
    b4 = (1 - g) * (2 * a1 * lv0 + a2 * lu0) + a4
    b5 = (1 - g) * (a0 * lu0 * lu0 + a1 * lv0 * lv0 + a2 * lu0 * lv0) + (a3 - b3) * lu0 + (a4 - b4) * lv0 + a5
    return np.stack([g * a0, g * a1, g * a2, b3, b4, b5], axis=-1).astype(np.float32)


def blur_weights(sigma: float) -> np.ndarray:
    """The unsharp mask's 1-D Gaussian kernel: radius ceil(3 sigma), weights exp(-x^2 / 2 sigma^2)
    normalised to sum 1.  (2 r + 1,) float32, r <= MAX_BLUR_RADIUS."""
    r = int(np.ceil(3.0 * sigma))
    x = np.arange(-r, r + 1, dtype=np.float64)
    w = np.exp(-x * x / (2.0 * sigma * sigma))
    return (w / w.sum()).astype(np.float32)


def unsharp_value(img: np.ndarray, amount: float, sigma: float) -> np.ndarray:
    """Image unsharp masking: out = img + amount * (img - blur(img)), per channel.

    blur : the separable :func:`blur_weights` kernel along rows, then columns, edges repeated
    (``scipy.ndimage.convolve1d`` mode "nearest"; the shader clamps its texel fetches the same way).
    img : (H, W, C) -> (H, W, C) float32
    """
    from scipy.ndimage import convolve1d

    w = blur_weights(sigma)
    img = np.asarray(img, np.float32)
    blurred = convolve1d(convolve1d(img, w, axis=1, mode="nearest"), w, axis=0, mode="nearest")
    return img + np.float32(amount) * (img - blurred)


# --------------------------------------------------------------------------------------------------
# whole renders (twins of the ENHANCE_* variants of ptm.glsl / cbm.glsl)


def ptm_albedo(coeffs: np.ndarray, chroma: np.ndarray | None, n: np.ndarray) -> np.ndarray:
    """PTM colour under a light from the normal's direction: :func:`ptm_colour` at (nx, ny)."""
    return ptm_colour(coeffs, chroma, n[..., 0], n[..., 1])


def cbm_albedo(p: dict[str, np.ndarray], st: CBMSettings, n: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """CBM colour under a light from the normal's direction, without shadow mask or specular lobe:
    direct_rgb * D(n) + global_rgb * G(n) (the unshadowed diffuse part of the model); for the
    hsh-lobe variant max(0, direct_rgb * D(n) + global_rgb), decoded from its display values."""
    if not st.thesis:
        v = np.maximum(
            p["direct_rgb"] * direct_hsh_value(p["direct"], n[..., 0], n[..., 1])[..., None] + p["global_rgb"], 0
        )
        return colour.decode_display(v, color_space)
    d = direct_value(p["direct"], n[..., 0], n[..., 1], n[..., 2], st.direct_model)[..., None]
    g = global_value(p["global"], n[..., 0], n[..., 1], st.global_model, st.light_basis)[..., None]
    return p["direct_rgb"] * d + p["global_rgb"] * g


def _specular_sum(n, albedo, lights: list[Light], params: EnhanceParams) -> np.ndarray:
    out = np.zeros(albedo.shape, np.float32)
    for light in lights:
        if light.above:
            out += specular_enhance_value(n, light.direction, albedo, params.kd, params.ks, params.exponent) * light.rgb
    return out


def render_enhanced(
    model: Model, which: str, lights: list[Light], enhance: Enhance, params: EnhanceParams = EnhanceParams()
) -> np.ndarray:
    """Twin of the GPU's specular-enhancement and diffuse-gain views: (H, W, 3) linear radiance.

    (Unsharp masking works on the displayed image; see :func:`unsharp_value`.)
    """
    from cbm.fitting.models.reference import ptm_normals

    if which not in enhance.models:
        raise CbmError(
            f"--enhance {enhance.value} applies to {' and '.join(enhance.models)} only, not {which}; use --model ptm"
        )
    if enhance is Enhance.UNSHARP:
        raise ValueError("unsharp masking sharpens a render: use unsharp_value on render(...)")
    if which == "cbm":
        p = cbm_planes(model)
        n = cbm_surface_normals(p, model.color_space)
        albedo = cbm_albedo(p, CBMSettings.of(model), n, model.color_space)
        return _specular_sum(n, albedo, lights, params)
    coeffs, chroma = ptm_planes(model)
    linear = to_linear(model, "ptm")
    n = ptm_normals(ptm_luminance(coeffs))
    if enhance is Enhance.SPECULAR:
        albedo = ptm_albedo(coeffs, chroma, n)
        return _specular_sum(n, albedo if linear is None else linear(albedo), lights, params)
    # the RGB form: each colour's polynomial gains about the luminance's maximum
    lu0, lv0 = (n[..., k] if chroma is not None else n[..., k, None] for k in (0, 1))
    return shade_ptm(diffuse_gain_coeffs(coeffs, lu0, lv0, params.gain), chroma, lights, linear)
