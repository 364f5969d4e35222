"""Open any model file the tools read: a cbm model file (.exr) or an RTI .ptm file."""

from __future__ import annotations

from pathlib import Path

from cbm.fitting.io.modelfile import Model, read_model
from cbm.fitting.io.ptmfile import PTM_SUFFIX


def load_any_model(path: str | Path) -> Model:
    """A model from a cbm model file (.exr) or an RTI .ptm file, by the file's suffix."""
    path = Path(path)
    if path.suffix.lower() == PTM_SUFFIX:
        from cbm.fitting.models.display_ptm import read_ptm_model

        return read_ptm_model(path)
    return read_model(path)
