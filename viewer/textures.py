"""A model's coefficients as RGBA32F textures, packed per each model's kind
(:func:`cbm.fitting.models.model.textures`), and its tables from the metadata.

The same table generates the shaders' sampler declarations (:func:`sampler_declarations`), so the
loader, the GLSL and the model file cannot disagree about names; the registry generates the pair
dispatch too (:func:`pair_source`: which model's ``shade_<name>()`` LEFT_<MODEL> and RIGHT_<MODEL>
pick).  Rows are flipped on upload: GL's texture row 0 is the bottom of the image (v = 0), the
model's row 0 is its top.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from functools import partial

import moderngl
import numpy as np

from cbm.fitting.models import registry
from cbm.fitting.models.model import Model, textures
from cbm.viewer.choices import Filter


def sampler_declarations(model: str) -> str:
    """GLSL ``uniform sampler2D`` lines for ``model``'s textures, in table order, with their channels."""
    kind = registry.kind(model)
    lines = [f"// generated from the textures of {kind.title}'s ModelKind: texture <- channels (x, y, z, w)"]
    for name, slots in kind.textures:
        lines.append(f"uniform sampler2D {name};  // " + ", ".join(c or "-" for c in slots))
    # a web folder's stored units (cbm.web.planes.dequantise): each texture's fetch is the macro its
    # name makes, value = offset + scale * unit (GLSL ES has no token pasting for texel() to build)
    lines.append("#if defined(QUANTISED_TEXELS)")
    for name, _ in kind.textures:
        lines.append(f"uniform vec4 {name}_scale, {name}_offset;")
        lines.append(f"#define {name}(uv) ({name}_offset + {name}_scale * texture({name}, uv))")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def pair_source() -> str:
    """``pair.glsl``: every model's include where LEFT_<MODEL> or RIGHT_<MODEL> asks for it, and
    ``shade_left()`` / ``shade_right()`` calling that model's ``shade_<name>()``.  The shared
    includes come first, so that a model's own, inside a block its defines switch off, never holds
    the only copy of one."""
    shaded = {name: kind.shader for name, kind in registry.kinds().items() if kind.shader is not None}
    lines = ["// generated from the model registry (viewer/textures.py, pair_source)", ""]
    lines += ['#include "surface.glsl"', '#include "models.glsl"', '#include "enhance_shading.glsl"', ""]
    for name, shader in shaded.items():
        n = name.upper()
        lines += [f"#if defined(LEFT_{n}) || defined(RIGHT_{n})", f'#include "{shader.include}"', "#endif"]
    for side in ("left", "right"):
        s = side.upper()
        lines += ["", f"#if {' || '.join(f'defined({s}_{n.upper()})' for n in shaded)}", f"vec3 shade_{side}() {{"]
        for i, name in enumerate(shaded):
            lines += [f"#{'if' if i == 0 else 'elif'} defined({s}_{name.upper()})", f"    return shade_{name}();"]
        lines += ["#endif", "}", "#endif"]
    return "\n".join(lines) + "\n"


class GeneratedSources(Mapping):
    """The include files made in code: ``<model>_textures.glsl`` for every model, ``pair.glsl``, and
    the include of a model whose kind gives its file's place (``Shader.source``).  Each is made when
    the loader looks it up, alone: a model declared after the renderer was made is found too."""

    @staticmethod
    def _makers() -> dict[str, Callable[[], str]]:
        kinds = registry.kinds()
        out: dict[str, Callable[[], str]] = {f"{m}_textures.glsl": partial(sampler_declarations, m) for m in kinds}
        out["pair.glsl"] = pair_source
        for kind in kinds.values():
            if kind.shader is not None and kind.shader.source is not None:
                out[kind.shader.include] = kind.shader.source.read_text
        return out

    def __getitem__(self, name: str) -> str:
        return self._makers()[name]()

    def __iter__(self) -> Iterator[str]:
        return iter(self._makers())

    def __len__(self) -> int:
        return len(self._makers())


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


def table_texture(ctx: moderngl.Context, table: np.ndarray) -> moderngl.Texture:
    """A (rows, columns, 3) float table as an RGB32F texture of ``columns`` x ``rows`` texels, row
    0 first (read by texelFetch, nearest)."""
    rows, columns, _ = table.shape
    tex = ctx.texture((columns, rows), 3, np.ascontiguousarray(table, np.float32).tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex


class ModelTextures:
    """The packed textures of every model ``model`` holds, uploaded once, by texture name."""

    def __init__(self, ctx: moderngl.Context, model: Model) -> None:
        self.models = tuple(model.models)
        self.size = model.shape[::-1]  # (width, height)
        self.textures: dict[str, moderngl.Texture] = {
            name: float_texture(ctx, model.texture(name, m))
            for m in self.models
            for name, slots in textures()[m]
            if any(model.provides(c) for c in slots if c)  # an HSH of fewer terms has no higher textures
        }
        #: the models' tables from the metadata (the RBF's basis), read by texelFetch: never filtered
        self.tables = {
            name: table_texture(ctx, table)
            for m in self.models
            if registry.kind(m).shader is not None
            for name, table in registry.kind(m).shader.tables(model).items()
        }
        self.textures.update(self.tables)
        self._filter = Filter.NEAREST
        self._mipmapped = False

    @property
    def nbytes(self) -> int:
        """GPU memory of the model's textures (without the mipmaps linear filtering adds)."""
        return sum(t.width * t.height * t.components * 4 for t in self.textures.values())

    def set_filter(self, filt: Filter) -> None:
        """Switch every texture to ``filt`` (mipmaps are built the first time LINEAR is asked for)."""
        if filt is self._filter:
            return
        coefficients = [tex for name, tex in self.textures.items() if name not in self.tables]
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
