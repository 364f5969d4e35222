"""Colour conventions: sRGB transfer functions, decode tables, the float type.

All fitting happens on linear radiance in float32.  8/16-bit images are sRGB-encoded unless a capture
says otherwise; they are decoded through a lookup table indexed by the stored integer so that a
capture can stay in its native integer type until a tile is fitted.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

FLOAT = np.float32


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1].

    ::

        L = v / 12.92                    if v <= 0.04045
        L = ((v + 0.055) / 1.055)^2.4    otherwise
    """
    v = np.asarray(v, dtype=FLOAT)
    # clip: negative inputs would give a NaN from the fractional power
    vc = np.clip(v, 0.0, None)
    return np.where(vc <= 0.04045, vc / 12.92, ((vc + 0.055) / 1.055) ** 2.4).astype(FLOAT)


def linear_to_srgb(v: np.ndarray) -> np.ndarray:
    """Inverse of :func:`srgb_to_linear`; values clipped to [0, 1] first."""
    v = np.clip(np.asarray(v, dtype=FLOAT), 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1.0 / 2.4) - 0.055).astype(FLOAT)


def encode(v: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """Linear float -> display value in [0, 1] of the given colour space."""
    return linear_to_srgb(v) if color_space == "srgb" else np.clip(np.asarray(v, FLOAT), 0.0, 1.0)


def decode_display(v: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """A model's value fitted to display values -> linear radiance: sRGB-decoded (after a clip at
    1, the brightest display value) in an sRGB capture, unchanged in a linear one."""
    return srgb_to_linear(np.minimum(v, 1.0)) if color_space == "srgb" else np.asarray(v, FLOAT)


def to_uint8(v: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """Linear float -> 8-bit in the given colour space, rounded to nearest."""
    return quantize(v, np.uint8, color_space)


def quantize(linear: np.ndarray, dtype, color_space: str = "srgb") -> np.ndarray:
    """Linear float -> stored integer type (uint8/uint16) in the colour space, rounded to nearest."""
    top = np.iinfo(np.dtype(dtype)).max
    return np.round(encode(linear, color_space) * top).astype(dtype)


@lru_cache(maxsize=8)
def decode_table(dtype_str: str, color_space: str) -> np.ndarray:
    """Table mapping every stored integer of an 8/16-bit image to linear float32."""
    top = np.iinfo(np.dtype(dtype_str)).max
    v = np.arange(top + 1, dtype=np.float64) / top
    table = srgb_to_linear(v) if color_space == "srgb" else v.astype(FLOAT)
    table = table.astype(FLOAT)
    table.setflags(write=False)
    return table


def decode(stored: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """Stored image values (uint8, uint16 or float) -> linear float32 radiance."""
    if stored.dtype.kind == "u":
        table = decode_table(stored.dtype.str, color_space)
        if stored.dtype == np.uint8 and stored.size:
            # OpenCV's table lookup: the same values as table[stored], faster (docs/results.md, 'Choices in the code');
            # imported here: every command imports this module, most never decode a photo
            import cv2

            flat = np.ascontiguousarray(stored).reshape(-1, 1)
            return cv2.LUT(flat, table).reshape(stored.shape)
        return np.take(table, stored)  # 16-bit: take is faster than fancy indexing (docs/results.md)
    return np.asarray(stored, dtype=FLOAT)  # EXR/float data are linear already


def saturation_level(dtype: np.dtype) -> float:
    """Stored value at or above which a sample is clipped (inf for float data)."""
    dtype = np.dtype(dtype)
    return float(np.iinfo(dtype).max) if dtype.kind == "u" else np.inf


def clipped(stored: np.ndarray) -> np.ndarray:
    """(..., 3) stored samples -> (...) bool, True where any channel is saturated (or non-finite)."""
    top = saturation_level(stored.dtype)
    if not np.isfinite(top):
        return ~(np.isfinite(stored[..., 0]) & np.isfinite(stored[..., 1]) & np.isfinite(stored[..., 2]))
    return np.maximum(np.maximum(stored[..., 0], stored[..., 1]), stored[..., 2]) >= top


def grey(rgb: np.ndarray) -> np.ndarray:
    """Luminance used by the LRGB models: the mean of R, G, B (last axis)."""
    # explicit sum of the three planes: numpy's reduction over a length-3 last axis is slower (docs/results.md)
    return (rgb[..., 0] + rgb[..., 1] + rgb[..., 2]) * FLOAT(1.0 / 3.0)
