"""A model's coefficients as RGBA32F textures, packed per :data:`cbm.fitting.models.model.TEXTURES`.

The same table generates the shaders' sampler declarations (:func:`sampler_declarations`), so the
loader, the GLSL and the model file cannot disagree about names.  Rows are flipped on upload:
GL's texture row 0 is the bottom of the image (v = 0), the model's row 0 is its top.
"""

from __future__ import annotations

import moderngl
import numpy as np

from cbm.fitting.models.model import TEXTURES, Model
from cbm.fitting.models.rbf import RBFBasis
from cbm.viewer.choices import Filter


def sampler_declarations(model: str) -> str:
    """GLSL ``uniform sampler2D`` lines for ``model``'s textures, in table order, with their channels."""
    lines = [f"// generated from cbm.fitting.models.model.TEXTURES[{model!r}]: texture <- channels (x, y, z, w)"]
    for name, slots in TEXTURES[model]:
        lines.append(f"uniform sampler2D {name};  // " + ", ".join(c or "-" for c in slots))
    return "\n".join(lines) + "\n"


def generated_sources() -> dict[str, str]:
    """Generated include files: ``<model>_textures.glsl`` for every model in the table."""
    return {f"{model}_textures.glsl": sampler_declarations(model) for model in TEXTURES}


def float_texture(ctx: moderngl.Context, image: np.ndarray) -> moderngl.Texture:
    """An (H, W, 4) float array (row 0 = top) as an RGBA32F texture, nearest-filtered, clamped."""
    h, w, c = image.shape
    if c != 4:
        raise ValueError(f"float_texture wants (H, W, 4), got {image.shape}")
    data = np.ascontiguousarray(image[::-1], dtype=np.float32)  # GL row 0 is the image's bottom
    tex = ctx.texture((w, h), 4, data.tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


class ModelTextures:
    """The packed textures of every model ``model`` holds, uploaded once, by texture name."""

    def __init__(self, ctx: moderngl.Context, model: Model) -> None:
        self.models = tuple(model.models)
        self.size = model.shape[::-1]  # (width, height)
        self.textures: dict[str, moderngl.Texture] = {
            name: float_texture(ctx, model.texture(name, m))
            for m in self.models
            for name, slots in TEXTURES[m]
            if any(model.provides(c) for c in slots if c)  # an HSH of fewer terms has no higher textures
        }
        #: the model's RBF basis, read from its metadata once (None when it holds no RBF)
        self.rbf: RBFBasis | None = None
        if "rbf" in self.models:
            self.rbf = RBFBasis.from_meta(model.meta)
            self.textures["rbf_basis"] = self._rbf_basis(ctx, self.rbf)
        self._filter = Filter.NEAREST
        self._mipmapped = False

    @property
    def nbytes(self) -> int:
        """GPU memory of the model's textures (without the mipmaps linear filtering adds)."""
        return sum(t.width * t.height * t.components * 4 for t in self.textures.values())

    @property
    def rbf_shape(self) -> tuple[int, int]:
        """(components, capture lights) of the basis texture ``rbf_basis`` (a placeholder without RBF)."""
        return (18, 49) if self.rbf is None else (self.rbf.planes, len(self.rbf.lights))

    @staticmethod
    def _rbf_basis(ctx: moderngl.Context, rbf: RBFBasis) -> moderngl.Texture:
        """The RBF's shared basis as an RGB32F texture: a column per capture light; row 0 its
        direction, row 1 the mean, row 2 + p component p (read by texelFetch in rbf.glsl)."""
        n = len(rbf.lights)
        rows = np.concatenate([rbf.lights[None], rbf.mean[None], rbf.components]).astype(np.float32)
        tex = ctx.texture((n, rbf.planes + 2), 3, np.ascontiguousarray(rows).tobytes(), dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return tex

    def set_filter(self, filt: Filter) -> None:
        """Switch every texture to ``filt`` (mipmaps are built the first time LINEAR is asked for)."""
        if filt is self._filter:
            return
        coefficients = [tex for name, tex in self.textures.items() if name != "rbf_basis"]  # read by texelFetch
        if filt is Filter.LINEAR and not self._mipmapped:
            for tex in coefficients:
                tex.build_mipmaps()
            self._mipmapped = True
        mode = (
            (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            if filt is Filter.LINEAR
            else (moderngl.NEAREST, moderngl.NEAREST)
        )
        for tex in coefficients:
            tex.filter = mode
        self._filter = filt

    def release(self) -> None:
        for tex in self.textures.values():
            tex.release()
        self.textures.clear()
