"""Lights for the GPU: point lights beside fitting's directional ones, and the std140 light block.

The uniform block ``Lights`` of ``shaders/include/lights.glsl`` is packed from one numpy
structured dtype, :data:`BLOCK_DTYPE`; :func:`check_block` compares its size with the block size
the driver reports for a program, so a change on either side fails loudly instead of shifting
every field.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import MAX_LIGHTS, Light, make_light


@dataclass(frozen=True)
class PointLight:
    """A light at ``position`` (world space); its direction varies over the surface.

    There is no distance falloff: like a directional light, its radiance scale is intensity * colour.
    """

    position: tuple[float, float, float]
    intensity: float = 1.0
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def rgb(self) -> np.ndarray:
        """(3,) float32 radiance scale: intensity times colour."""
        return np.asarray(self.colour, dtype=np.float32) * np.float32(self.intensity)


SceneLight = Light | PointLight

#: one light: vec4 vector (homogeneous: direction, 0 or position, 1), vec4 rgb (colour * intensity, a unused)
LIGHT_DTYPE = np.dtype([("vector", "<f4", (4,)), ("rgb", "<f4", (4,))])
#: the std140 block: Light u_lights[MAX_LIGHTS]; int u_light_count; int u_directional_count;
#: padded to a multiple of 16 bytes
BLOCK_DTYPE = np.dtype(
    [("lights", LIGHT_DTYPE, (MAX_LIGHTS,)), ("count", "<i4"), ("directional", "<i4"), ("_pad", "<i4", (2,))]
)
BLOCK_NAME = "Lights"


def shader_defines() -> dict[str, int]:
    """The #defines lights.glsl needs."""
    return {"MAX_LIGHTS": MAX_LIGHTS}


def pack_lights(lights: Sequence[SceneLight]) -> bytes:
    """The ``Lights`` block for ``lights`` (at most MAX_LIGHTS), as bytes: directional lights
    first, then point lights (the shaders loop over each kind separately)."""
    if len(lights) > MAX_LIGHTS:
        raise CbmError(f"{len(lights)} lights given; at most {MAX_LIGHTS}")
    directional = [l for l in lights if not isinstance(l, PointLight)]
    points = [l for l in lights if isinstance(l, PointLight)]
    block = np.zeros((), BLOCK_DTYPE)
    for i, light in enumerate(directional + points):
        block["lights"][i]["vector"] = (
            (*light.position, 1.0) if isinstance(light, PointLight) else (*light.direction, 0.0)
        )
        block["lights"][i]["rgb"][:3] = light.rgb
    block["count"] = len(lights)
    block["directional"] = len(directional)
    return block.tobytes()


def check_block(size: int, program_label: str) -> None:
    """Raise unless the driver's block ``size`` (bytes) equals :data:`BLOCK_DTYPE`'s itemsize."""
    if size != BLOCK_DTYPE.itemsize:
        raise RuntimeError(
            f"program {program_label}: uniform block {BLOCK_NAME} is {size} bytes, "
            f"cbm.viewer.lights.BLOCK_DTYPE packs {BLOCK_DTYPE.itemsize}: update one to match the other"
        )


def orbit_lights(base: Light, n: int, angle: float, axis: Sequence[float] = (0.0, 0.0, 1.0)) -> list[Light]:
    """``n`` copies of ``base`` spread evenly around ``axis``, all turned by ``angle`` radians.

    Each gets intensity ``base.intensity / n`` so the total light stays that of ``base``.
    """
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    d = np.asarray(base.direction, np.float64)
    out = []
    for k in range(n):
        t = angle + 2.0 * math.pi * k / n
        # Rodrigues' rotation of d about a by t
        r = d * math.cos(t) + np.cross(a, d) * math.sin(t) + a * np.dot(a, d) * (1.0 - math.cos(t))
        out.append(make_light(r, base.intensity / n, base.colour))
    return out
