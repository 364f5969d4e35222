"""The viewer's choices that the command line offers: texture filter, glfw platform.

Plain enums, with no GL, glfw or imgui behind them, so ``cbm render --help`` and ``cbm view
--help`` build their parsers without loading any.
"""

from __future__ import annotations

from enum import Enum


class Filter(Enum):
    """Texture filtering: NEAREST keeps one texel per pixel exact on the plane; LINEAR is
    trilinear (mipmapped), for meshes where texels shrink and grow on screen."""

    NEAREST = "nearest"
    LINEAR = "linear"


class Platform(Enum):
    """glfw platform: AUTO picks NULL (+ EGL) when no display is set, else glfw's own choice."""

    AUTO = "auto"
    X11 = "x11"
    WAYLAND = "wayland"
    NULL = "null"
