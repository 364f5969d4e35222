"""Light-direction design matrices shared by every model.

(lu, lv) are the x, y components of the unit vector from the surface toward the light, in the
capture's frame (x image right, y image top, z toward the camera).
"""

from __future__ import annotations

import numpy as np

#: names of the six biquadratic terms, in coefficient order a0..a5
BIQUADRATIC_TERMS = ("lu^2", "lv^2", "lu*lv", "lu", "lv", "1")


def unit(directions: np.ndarray) -> np.ndarray:
    """Normalise (N, 3) directions to unit length (N, 3) float64."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def light_uv(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) light directions -> (lu, lv), each (N,), of the unit vectors."""
    d = unit(directions)
    return d[:, 0], d[:, 1]


def biquadratic(lu: np.ndarray, lv: np.ndarray) -> np.ndarray:
    """The PTM / shadow-classifier basis (thesis eq. 3.5)::

        y = [lu^2, lv^2, lu*lv, lu, lv, 1]

    lu, lv : (...,) -> (..., 6)
    """
    lu = np.asarray(lu)
    lv = np.asarray(lv)
    return np.stack([lu * lu, lv * lv, lu * lv, lu, lv, np.ones_like(lu)], axis=-1)


#: coordinates of the light in the CBM's shadow classifier, specular lobe and global term: "lu_lv"
#: as in the thesis (eq. 3.4-3.11, and every model file written before the choice existed), or the
#: light's stereographic projection (see :func:`light_coords`).  The direct term keeps the light
#: vector itself (Lambert) or (lu, lv) (bilinear), and PTM its (lu, lv).
LIGHT_BASES = ("stereographic", "lu_lv")


def light_coords(lu, lv, light_basis: str = "lu_lv"):
    """The CBM's shadow classifier, specular lobe and global term coordinates of the unit light
    vector whose x, y are (lu, lv).

    stereographic: (lu, lv) / (1 + lz).  The orthographic (lu, lv) squeeze the low lights, where
    cast shadows happen and where tilted facets mirror the camera, against the rim of the unit disc
    (radius cos(elevation)); the stereographic projection keeps them spread out (radius tan of half
    the zenith angle) and maps circles on the hemisphere of lights to circles, which a biquadratic
    boundary and a round Gaussian lobe hold; the global light's broad lobe is fitted better too.  lz is taken
    from lu, lv (unit vector above the
    surface), so both coordinate sets need only (lu, lv).
    """
    if light_basis == "lu_lv":
        return lu, lv
    if light_basis != "stereographic":
        raise ValueError(f"unknown light basis {light_basis!r}; known: {', '.join(LIGHT_BASES)}")
    lz = np.sqrt(np.maximum(1.0 - lu * lu - lv * lv, 0.0))
    return lu / (1.0 + lz), lv / (1.0 + lz)


def direction_coords(directions: np.ndarray, light_basis: str = "lu_lv"):
    """:func:`light_coords` of (N, 3) light directions: (u, v), each (N,)."""
    return light_coords(*light_uv(directions), light_basis)


def biquadratic_value(coeffs: np.ndarray, lu, lv) -> np.ndarray:
    """Evaluate a0 lu^2 + a1 lv^2 + a2 lu lv + a3 lu + a4 lv + a5 for (..., 6) coefficients."""
    c = np.moveaxis(np.asarray(coeffs), -1, 0)
    return c[0] * lu * lu + c[1] * lv * lv + c[2] * lu * lv + c[3] * lu + c[4] * lv + c[5]
