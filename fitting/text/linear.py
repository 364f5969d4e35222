"""A linear model on standardised features, kept as JSON in ``assets/``: ``w . (f - mean) / std + b``.

The text classifier of the thesis's binarizer and the default binarizer's picker are both one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError


@dataclass(frozen=True)
class LinearModel:
    weights: np.ndarray
    bias: float
    mean: np.ndarray
    std: np.ndarray

    def apply(self, x: np.ndarray) -> np.ndarray:
        return ((np.atleast_2d(x) - self.mean) / self.std) @ self.weights + self.bias

    def to_json(self, features: tuple[str, ...], **info) -> str:
        return json.dumps(
            {
                "features": list(features),
                "weights": self.weights.tolist(),
                "bias": self.bias,
                "mean": self.mean.tolist(),
                "std": self.std.tolist(),
                **info,
            },
            indent=1,
        )

    @classmethod
    def read(cls, path: Path, features: tuple[str, ...], what: str, script: str):
        """The model in ``path``, whose features must be ``features``; errors name ``what`` and the
        ``script`` that makes it."""
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise CbmError(f"{path}: cannot read the {what} ({exc}); rerun {script}") from None
        if d.get("features") != list(features):
            raise CbmError(f"{path}: {what} features {d.get('features')} differ from {list(features)}; rerun {script}")
        try:
            return cls(
                np.array(d["weights"], float), float(d["bias"]), np.array(d["mean"], float), np.array(d["std"], float)
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CbmError(f"{path}: not a {what} ({exc}); rerun {script}") from None
