"""A model file's coefficients in memory: :class:`Model`, (H, W) float32 channels by name and
the metadata, and the channel names of each model (``ptm.a0`` .., ``hsh.R.c0`` .., ``cbm.direct.c0``
..) of the built-in models, which their fits, numpy twins and the other tools' formats share.  Which
models a file holds, and how its channels pack into the textures the shaders sample
(:func:`textures`), each model's kind says (:mod:`cbm.fitting.models.registry`).  Reading and writing
the file is :mod:`cbm.fitting.formats.exr.modelfile`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.models import registry

#: a PTM in LRGB form: one biquadratic of luminance, times a per-pixel RGB chroma
PTM_CHANNELS = tuple(f"ptm.a{i}" for i in range(6)) + ("ptm.R", "ptm.G", "ptm.B")
#: a PTM in RGB form (PTM_FORMAT_RGB): one biquadratic per colour channel, ``ptm.R.a0`` .. ``ptm.B.a5``
PTM_RGB_CHANNELS = tuple(f"ptm.{c}.a{i}" for c in "RGB" for i in range(6))
CBM_CHANNELS = (
    tuple(f"cbm.shadow.a{i}" for i in range(6))
    + ("cbm.direct.alpha", "cbm.direct.beta", "cbm.direct.gamma")
    + ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")
    + tuple(f"cbm.global.{c}" for c in "abcdek")
    + tuple(f"cbm.direct.{c}" for c in "RGB")
    + tuple(f"cbm.global.{c}" for c in "RGB")
    + tuple(f"cbm.spec.{c}" for c in "RGB")
)
#: the default CBM (``hsh-lobe``, :mod:`cbm.fitting.models.cbm.lobe`): the direct term's 16 HSH terms
#: ``cbm.direct.c0`` .., the lobe (eta, centre, width), and the direct, global and specular colours;
#: no shadow classifier and no global shape (its global term is a constant)
CBM_LOBE_TERMS = 16
CBM_LOBE_CHANNELS = (
    tuple(f"cbm.direct.c{i}" for i in range(CBM_LOBE_TERMS))
    + ("cbm.spec.eta", "cbm.spec.mu_x", "cbm.spec.mu_y", "cbm.spec.delta")
    + tuple(f"cbm.direct.{c}" for c in "RGB")
    + tuple(f"cbm.global.{c}" for c in "RGB")
    + tuple(f"cbm.spec.{c}" for c in "RGB")
)
#: the CBM's variants and their channels (``cbm fit --cbm-variant``)
CBM_VARIANT_CHANNELS = {"hsh-lobe": CBM_LOBE_CHANNELS, "thesis": CBM_CHANNELS}
#: HSH (hemispherical harmonics), one set of terms per colour channel: ``hsh.R.c0`` .. ``hsh.B.c15``;
#: a file holds the first 4, 9 or 16 terms of each (order 1, 2 or 3)
HSH_TERM_COUNTS = (4, 9, 16)


def hsh_channels(terms: int) -> tuple[str, ...]:
    """The channels of an HSH of ``terms`` terms per colour: R's terms, then G's, then B's."""
    return tuple(f"hsh.{c}.c{i}" for c in "RGB" for i in range(terms))


def hsh_lrgb_channels(terms: int) -> tuple[str, ...]:
    """The channels of an HSH in LRGB form: the luminance's terms ``hsh.L.c0`` .., then the chroma
    ``hsh.R``, ``hsh.G``, ``hsh.B``; it renders as the RGB form with terms ``chroma_c * L_i``."""
    return tuple(f"hsh.L.c{i}" for i in range(terms)) + ("hsh.R", "hsh.G", "hsh.B")


#: RBF (a PCA of the samples, interpolated over the lights): per pixel the coefficients ``rbf.c0`` ..
#: of at most this many components; the shared basis is in the metadata (``meta["rbf"]``)
RBF_MAX_PLANES = 48


def textures() -> dict[str, tuple[tuple[str, tuple[str | None, ...]], ...]]:
    """Model -> its packed textures in order (texture name, 4 channel names or None), each model's
    ``ModelKind.textures``: the one table that maps channels to the RGBA32F textures the shaders
    sample (their sampler order); the GPU loader and the shaders' generated declarations follow it."""
    return {name: kind.textures for name, kind in registry.kinds().items()}


@dataclass
class Model:
    """A fitted model file in memory: (H, W) float32 channels by name, and the metadata."""

    channels: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
    path: Path | None = None

    @classmethod
    def imported(cls, channels: dict[str, np.ndarray], meta: dict, source: str | Path | None) -> Model:
        """A model of coefficients imported from another format's file ``source``: each plane made
        float32 and C-contiguous, as the textures upload it."""
        planes = {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}
        return cls(planes, meta, Path(source) if source is not None else None)

    @property
    def lowest_light_z(self) -> float:
        """z of the lowest light the file's models were fitted to (``meta["lights"]``, unit vectors
        toward the lights), where a renderer stops extrapolating (:func:`cbm.fitting.core.lights.within_fit`);
        0 where the file does not say (another tool's file) or a light was at or below the surface."""
        lights = self.meta.get("lights")
        if not lights:
            return 0.0
        d = np.asarray(lights, np.float64).reshape(-1, 3)
        z = d[:, 2] / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        return max(float(z.min()), 0.0)

    @property
    def models(self) -> list[str]:
        """The models this holds, in the registry's order: each kind's ``holds``."""
        return [name for name, kind in registry.kinds().items() if kind.holds(self)]

    @property
    def cbm_variant(self) -> str | None:
        """The CBM variant this model holds ("hsh-lobe", "thesis"), None for no CBM: the one its
        metadata names (none: the thesis's) when its channels are all there, else the one whose are."""
        held = [v for v, names in CBM_VARIANT_CHANNELS.items() if all(n in self.channels for n in names)]
        settings = self.meta.get("cbm")
        named = settings.get("variant", "thesis") if isinstance(settings, dict) else "thesis"
        return named if named in held else next(iter(held), None)

    @property
    def rbf_planes(self) -> int:
        """Components of the RBF this model holds (its channels ``rbf.c0`` .. and ``meta["rbf"]``), 0 for none."""
        if "rbf" not in self.meta:
            return 0
        n = 0
        while f"rbf.c{n}" in self.channels:
            n += 1
        return n

    @property
    def ptm_form(self) -> str | None:
        """ "lrgb" (luminance times chroma), "rgb" (a polynomial per colour), or None for no PTM."""
        if all(c in self.channels for c in PTM_CHANNELS):
            return "lrgb"
        return "rgb" if all(c in self.channels for c in PTM_RGB_CHANNELS) else None

    @property
    def hsh_form(self) -> str | None:
        """ "rgb" (terms per colour), "lrgb" (luminance terms times chroma), or None for no HSH."""
        if any(all(c in self.channels for c in hsh_channels(n)) for n in HSH_TERM_COUNTS):
            return "rgb"
        if any(all(c in self.channels for c in hsh_lrgb_channels(n)) for n in HSH_TERM_COUNTS):
            return "lrgb"
        return None

    @property
    def hsh_terms(self) -> int:
        """Terms per colour of the HSH this model holds (4, 9 or 16), 0 for none."""
        names = {"rgb": hsh_channels, "lrgb": hsh_lrgb_channels}.get(self.hsh_form)
        return 0 if names is None else max(n for n in HSH_TERM_COUNTS if all(c in self.channels for c in names(n)))

    def provides(self, name: str) -> bool:
        """True if channel ``name`` is stored, or follows from those stored (an LRGB HSH's RGB terms)."""
        return name in self.channels or self._lrgb_hsh_term(name) is not None

    def channel(self, name: str) -> np.ndarray:
        """Channel ``name``, stored or (an LRGB HSH's ``hsh.R.c3`` = ``hsh.R * hsh.L.c3``) derived."""
        if name in self.channels:
            return self.channels[name]
        parts = self._lrgb_hsh_term(name)
        if parts is None:
            raise KeyError(name)
        return self.channels[parts[0]] * self.channels[parts[1]]

    def _lrgb_hsh_term(self, name: str) -> tuple[str, str] | None:
        p = name.split(".")
        if len(p) == 3 and p[0] == "hsh" and p[1] in "RGB" and f"hsh.L.{p[2]}" in self.channels:
            if f"hsh.{p[1]}" in self.channels:
                return f"hsh.{p[1]}", f"hsh.L.{p[2]}"
        return None

    @property
    def shape(self) -> tuple[int, int]:
        return next(iter(self.channels.values())).shape

    @property
    def color_space(self) -> str:
        return self.meta.get("color_space", "srgb")

    @property
    def from_other_tool(self) -> bool:
        """True for a model read from another tool's file (.ptm, .rti, a relight folder): it holds
        that file's one model and cannot be refitted from it."""
        return any(k in self.meta for k in ("ptm_file", "rti_file", "relight"))

    def require(self, model: str) -> None:
        """A CbmError unless this holds ``model``, saying what it holds and what to do: ask for a
        model it has (another tool's file) or refit with ``model`` (a fitted model file)."""
        if model not in self.models:
            where = self.path or "model"
            held = ", ".join(self.models) or "none"
            if self.from_other_tool and self.models:
                todo = f"give --model {self.models[0]}, or leave --model out for the file's own"
            else:
                todo = f"refit with cbm fit --models {model}"
            raise CbmError(f"{where}: has no {model.upper()} coefficients (it holds: {held}); {todo}")

    def stack(self, names) -> np.ndarray:
        """Channels ``names`` stacked on the last axis: (H, W, len(names))."""
        return np.stack([self.channels[n] for n in names], axis=-1)

    def texture(self, name: str, model: str) -> np.ndarray:
        """The packed (H, W, 4) float32 texture ``name`` of ``model`` per its kind's ``textures``."""
        slots = dict(registry.kind(model).textures)[name]
        h, w = self.shape
        out = np.zeros((h, w, 4), np.float32)
        for i, ch in enumerate(slots):
            if ch is not None and self.provides(ch):  # absent: a higher HSH term, zero
                out[..., i] = self.channel(ch)
        return out
