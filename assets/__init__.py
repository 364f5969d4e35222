"""Data shipped with cbm: the teapot's patches, the viewer's sample model, the text classifier's
weights and the real icon capture (``samples/icon``), found through the installed package."""

from __future__ import annotations

from importlib import resources
from importlib.abc import Traversable


def asset(name: str) -> Traversable:
    """The shipped file ``name`` (a path relative to this folder, e.g. ``"teapot.bpt"``)."""
    return resources.files(__name__).joinpath(name)
