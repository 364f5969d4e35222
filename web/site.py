"""``cbm export MODEL --format web -o SITE/``: a static folder any web server serves as it is.

What it holds::

    index.html, cbm.css, js/*.js   the page: ES modules shipped in this package (web/static/), no build step
    manifest.json                  the image's size, its models, their views, uniforms and tables, the
                                   programs' sources, each texture's scale and offset
    planes/<model>_<j>.dzi, planes/<model>_<j>_files/L/C_R.jpg|png
                                   each model's channels, three to an 8-bit image, each image a
                                   Deep Zoom pyramid (:mod:`cbm.web.planes`); the manifest says
                                   which image and channel each texture's slot is

The programs are the desktop's: ``mesh.vert`` and ``model.frag`` through the shader loader for
WebGL2 (GLSL ES 3.00), each model in its file's form, with ``QUANTISED_TEXELS`` (the textures hold
the stored units); a model with a per-light table (the RBF's basis at each light) has it drawn by
its ``<name>_lit.frag`` pass once per frame.  A view (a component, an enhancement) is its
``#define`` flags, which the page puts after the source's first line, so each model's source ships
once.
"""

from __future__ import annotations

import json
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_folder
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import MAX_LIGHTS
from cbm.fitting.core.progress import Progress
from cbm.fitting.models import registry
from cbm.fitting.models.enhance import EnhanceParams
from cbm.fitting.models.model import Model
from cbm.fitting.models.views import Mode, own_model
from cbm.viewer.frame_spec import FRAGMENT_ENHANCEMENTS, Variant, constant_defines
from cbm.viewer.gl.shaders import ShaderLoader
from cbm.viewer.lights import BLOCK_DTYPE
from cbm.viewer.textures import GeneratedSources
from cbm.web import planes

FORMAT = "cbm-web"
VERSION = 1
MANIFEST = "manifest.json"
#: what the page's files are (web/static/), copied into every site
STATIC = ("index.html", "cbm.css", "js")
#: the flag every web program compiles with: the textures hold stored units, dequantised per channel
QUANTISED = "QUANTISED_TEXELS"


def static_root():
    return resources.files("cbm.web").joinpath("static")


def _flags(variant: Variant) -> dict[str, object]:
    return {**variant.defines, **variant.values}


def model_views(model: Model, name: str, loader: ShaderLoader) -> tuple[str, list[dict]]:
    """``name``'s fragment source (its file's form) and the views the page offers of it: the full
    model, each component it has, each per-fragment enhancement that applies; a view's ``defines``
    are the flags it adds to the source."""
    kind = registry.kind(name)
    form = {name: kind.shader.defines(model)}
    mode = Mode(name)
    base = Variant(mode, forms=form)
    source = loader.load("model.frag", {**constant_defines(), QUANTISED: None, **_flags(base)}, "webgl2").text

    def added(variant: Variant) -> list[str]:
        return [k for k in variant.defines if k not in base.defines]

    # with a per-light table, the full model reads it (the page draws it on the GPU, <name>_lit.frag)
    lit = kind.shader.per_light is not None
    views = [{"id": "model", "label": kind.title, "defines": added(Variant(mode, forms=form, per_light=lit))}]
    for component in mode.components:
        if component is not None:
            label = component.value.capitalize()
            views.append(
                {"id": component.value, "label": label, "defines": added(Variant(mode, component, forms=form))}
            )
    for enhance in FRAGMENT_ENHANCEMENTS:
        if name in enhance.models:
            label = enhance.value.replace("-", " ").capitalize() + " enhancement"
            defines = added(Variant(mode, None, enhance, forms=form))
            views.append({"id": f"enhance-{enhance.value}", "label": label, "defines": defines})
    return source, views


def _jsonable(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    return float(value)


def manifest(model: Model, stored: dict[str, tuple[planes.Planes, list[str]]]) -> dict:
    """The page's description of ``model`` (see the module docstring); ``stored``: each model's
    plane images and their formats."""
    h, w = model.shape
    loader = ShaderLoader(generated=GeneratedSources())
    vertex = loader.load("mesh.vert", constant_defines(), "webgl2").text
    screen = loader.load("screen.vert", constant_defines(), "webgl2").text
    models = []
    for name in sorted(model.models, key=lambda m: registry.kind(m).rank(model)):
        kind = registry.kind(name)
        source, views = model_views(model, name, loader)
        tables = {
            t: {"rows": int(a.shape[0]), "columns": int(a.shape[1]), "data": [float(v) for v in a.reshape(-1)]}
            for t, a in kind.shader.tables(model).items()
        }
        light_pass = None
        if kind.shader.per_light is not None:
            columns = kind.shader.per_light(model)(np.array([[0.0, 0.0, 1.0]])).shape[1]
            defines = {**constant_defines(), **kind.shader.defines(model)}
            light_pass = {
                "fragment": loader.load(f"{name}_lit.frag", defines, "webgl2").text,
                "texture": f"{name}_lit",
                "columns": int(columns),
            }
        p, formats = stored[name]
        models.append(
            {
                "name": name,
                "label": kind.title,
                "describe": kind.describe(model) if kind.describe else "",
                "fragment": source,
                "views": views,
                "images": [
                    {"name": p.name(j), "format": planes.extension(f), "coding": f, "lossless": p.lossless(j)}
                    for j, f in enumerate(formats)
                ],
                "slots": p.slots(),
                "wide": sorted(p.wide),
                # the file's lowest light (lights.glsl) with the model's own: the page sets a model's for its passes
                "uniforms": {
                    k: _jsonable(v)
                    for k, v in {"u_lowest_lz": model.lowest_light_z, **kind.shader.uniforms(model)}.items()
                },
                "tables": tables,
                "light_pass": light_pass,
            }
        )
    params = EnhanceParams()
    return {
        "format": FORMAT,
        "version": VERSION,
        "width": w,
        "height": h,
        "color_space": model.color_space,
        "own_model": own_model(model),
        "tile_size": planes.TILE_SIZE,
        "overlap": planes.OVERLAP,
        "levels": len(planes.level_sizes(w, h)),
        "max_lights": MAX_LIGHTS,
        "lights_block_bytes": BLOCK_DTYPE.itemsize,
        "vertex": vertex,
        "screen_vertex": screen,
        "models": models,
        "planes": {t: v for p, _ in stored.values() for t, v in p.texture_scales().items()},
        "enhance": {"kd": params.kd, "ks": params.ks, "exponent": params.exponent, "gain": params.gain},
        "source": model.path.name if model.path is not None else "",
    }


def _writable(folder: Path) -> None:
    """Refuse a target that is a file, or a non-empty folder that is not a web folder (cbm replaces
    one of its own whole)."""
    if not folder.exists() and not folder.is_symlink():
        return
    if not folder.is_dir() or folder.is_symlink():
        raise CbmError(
            f"{folder}: exists and is not a folder; a web export writes a folder (index.html, manifest.json)"
        )
    names = {p.name for p in folder.iterdir()}
    if names and MANIFEST not in names:
        raise CbmError(f"{folder}: a folder that is not empty and holds no {MANIFEST}; give a new or empty folder")
    foreign = sorted(names - {MANIFEST, "planes", *STATIC})
    if foreign:
        raise CbmError(
            f"{folder}: holds {foreign[0]!r}, not only a web folder's files; give a new or empty folder "
            "(cbm replaces a web folder whole)"
        )


def copy_static(folder: Path) -> None:
    """The page's files (index.html, cbm.css, js/) into ``folder``."""
    root = static_root()
    for name in STATIC:
        with resources.as_file(root.joinpath(name)) as src:
            if Path(src).is_dir():
                shutil.copytree(src, folder / name)
            else:
                shutil.copyfile(src, folder / name)


def write_site(folder: str | Path, model: Model, progress: bool | None = None) -> dict:
    """Write ``model`` as a web folder at ``folder``, atomically (a web folder there is replaced
    whole, anything else refused); returns the manifest."""
    folder = Path(folder)
    _writable(folder)
    h, w = model.shape
    stored = {}
    for m in model.models:
        stored[m] = planes.store(model, m)
    total = sum(p.count for p, _ in stored.values()) * planes.tile_count(w, h)
    with atomic_folder(folder) as tmp, Progress(total, "writing tiles", progress) as bar:
        (tmp / "planes").mkdir()
        with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            for p, formats in stored.values():
                for j, fmt in enumerate(formats):
                    planes.write_pyramid(tmp / "planes", p, j, fmt, pool, lambda: bar.advance(1))
        doc = manifest(model, stored)
        (tmp / MANIFEST).write_text(json.dumps(doc), encoding="utf-8")
        copy_static(tmp)
    return doc


def stored_model(folder: str | Path, model: Model) -> Model:
    """``model`` with each model's channels as the web folder at ``folder`` stores them: its
    full-size tiles decoded, assembled and dequantised (what the page reads, in numpy)."""
    folder = Path(folder)
    doc = json.loads((folder / MANIFEST).read_text())
    size, top = (doc["width"], doc["height"]), doc["levels"] - 1
    for entry in doc["models"]:
        p = planes.quantise(model, entry["name"], frozenset(entry["wide"]))
        images = []
        for image in entry["images"]:
            full = np.zeros((size[1], size[0], 3), np.uint8)
            for c, r in planes.tiles_of(size):
                x0, y0, x1, y1 = planes.tile_box(size, c, r)
                tile = folder / "planes" / f"{image['name']}_files" / str(top) / f"{c}_{r}.{image['format']}"
                full[y0:y1, x0:x1] = planes.decode(tile.read_bytes())
            images.append(full)
        model = planes.with_words(model, p, p.from_images(images))
    return model
