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
    boundary and a round Gaussian lobe hold; the global light's broad lobe is fitted better too.
    lz is taken from lu, lv (unit vector above the surface), so both coordinate sets need only
    (lu, lv).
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


#: HSH orders and their term counts (order k: (k + 1)^2 terms)
HSH_TERMS = {1: 4, 2: 9, 3: 16}


def hsh(lu, lv, terms: int = 16) -> np.ndarray:
    """Hemispherical harmonics (Gautron et al. 2004), the basis of RTIBuilder's and RTIViewer's HSH::

        z = cos(theta) = sqrt(1 - lu^2 - lv^2),  phi = atan2(lv, lu),  s = sqrt(z - z^2)
        h0  = 1 / sqrt(2 pi)
        h1  = sqrt(6 / pi) cos(phi) s            h2  = sqrt(3 / (2 pi)) (2 z - 1)
        h3  = sqrt(6 / pi) sin(phi) s
        h4  = sqrt(30 / pi) cos(2 phi) (z^2 - z)  h5  = sqrt(30 / pi) cos(phi) (2 z - 1) s
        h6  = sqrt(5 / (2 pi)) (6 z^2 - 6 z + 1)  h7  = sqrt(30 / pi) sin(phi) (2 z - 1) s
        h8  = sqrt(30 / pi) sin(2 phi) (z^2 - z)
        h9  = 2 sqrt(35 / pi) cos(3 phi) s^3      h10 = sqrt(210 / pi) cos(2 phi) (2 z - 1) (z^2 - z)
        h11 = 2 sqrt(21 / pi) cos(phi) s (5 z^2 - 5 z + 1)
        h12 = sqrt(7 / (2 pi)) (20 z^3 - 30 z^2 + 12 z - 1)
        h13 = 2 sqrt(21 / pi) sin(phi) s (5 z^2 - 5 z + 1)
        h14 = sqrt(210 / pi) sin(2 phi) (2 z - 1) (z^2 - z)
        h15 = 2 sqrt(35 / pi) sin(3 phi) s^3

    The multiple-angle terms come from cos(phi) = lu / r, sin(phi) = lv / r (r = sqrt(lu^2 + lv^2);
    phi = 0 straight overhead, where every term it multiplies is 0).  lu, lv : (...,) -> (..., terms),
    the first ``terms`` (4, 9 or 16) of the list.
    """
    if terms not in HSH_TERMS.values():
        raise ValueError(f"HSH has 4, 9 or 16 terms, not {terms}")
    lu = np.asarray(lu, np.float64)
    lv = np.asarray(lv, np.float64)
    r = np.sqrt(lu * lu + lv * lv)
    # overhead (r = 0) phi is undefined and every phi term is multiplied by s = 0: take phi = 0
    safe = np.where(r > 1e-12, r, 1.0)
    c1, s1 = np.where(r > 1e-12, lu / safe, 1.0), np.where(r > 1e-12, lv / safe, 0.0)
    c2, s2 = c1 * c1 - s1 * s1, 2.0 * c1 * s1
    c3, s3 = c1 * (4.0 * c1 * c1 - 3.0), s1 * (3.0 - 4.0 * s1 * s1)
    z = np.sqrt(np.clip(1.0 - lu * lu - lv * lv, 0.0, 1.0))
    s = np.sqrt(np.maximum(z - z * z, 0.0))
    zz, t = z * z - z, 2.0 * z - 1.0
    pi = np.pi
    h = [
        np.full_like(z, 1.0 / np.sqrt(2 * pi)),
        np.sqrt(6 / pi) * c1 * s,
        np.sqrt(3 / (2 * pi)) * t,
        np.sqrt(6 / pi) * s1 * s,
        np.sqrt(30 / pi) * c2 * zz,
        np.sqrt(30 / pi) * c1 * t * s,
        np.sqrt(5 / (2 * pi)) * (6 * z * z - 6 * z + 1),
        np.sqrt(30 / pi) * s1 * t * s,
        np.sqrt(30 / pi) * s2 * zz,
        2 * np.sqrt(35 / pi) * c3 * s**3,
        np.sqrt(210 / pi) * c2 * t * zz,
        2 * np.sqrt(21 / pi) * c1 * s * (5 * z * z - 5 * z + 1),
        np.sqrt(7 / (2 * pi)) * (20 * z**3 - 30 * z * z + 12 * z - 1),
        2 * np.sqrt(21 / pi) * s1 * s * (5 * z * z - 5 * z + 1),
        np.sqrt(210 / pi) * s2 * t * zz,
        2 * np.sqrt(35 / pi) * s3 * s**3,
    ]
    return np.stack(h[:terms], axis=-1)


def _normal_lights() -> np.ndarray:
    """(25, 3): the lights the hsh-lobe CBM's normals are read at (:func:`cbm.fitting.models.reference.hsh_normals`):
    straight overhead, 8 at 60 degrees of elevation and 16 at 30, evenly round."""
    rings = [(90.0, 1), (60.0, 8), (30.0, 16)]
    out = []
    for elevation, count in rings:
        e = np.radians(elevation)
        for k in range(count):
            a = 2 * np.pi * (k + 0.5) / count
            out.append((np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)))
    return np.array(out)


#: :func:`_normal_lights` and the pseudo-inverse (3, 25) of their directions: the least-squares
#: Lambertian fit of values at them (the shaders get the same numbers, viewer/frame_spec.py)
NORMAL_LIGHTS = _normal_lights()
NORMAL_PINV = np.linalg.pinv(NORMAL_LIGHTS)
