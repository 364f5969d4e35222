"""Headless rendering: one call from a model to an 8-bit image, or to a numbered PNG sequence.

Both build the same :class:`cbm.viewer.renderer.Renderer` the interactive app uses, on a standalone
EGL context (made here unless the caller passes one).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import moderngl
import numpy as np

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import write_png
from cbm.fitting.core.lights import MAX_LIGHTS, Light, make_light
from cbm.fitting.models.enhance import Enhance, EnhanceParams
from cbm.fitting.models.model import Model
from cbm.fitting.models.views import DEFAULT_PAIR, Component, Mode
from cbm.viewer.camera import Camera, OrbitCamera, PlaneCamera
from cbm.viewer.choices import Filter
from cbm.viewer.frame_spec import Output, View, background
from cbm.viewer.gl import context as glcontext
from cbm.viewer.lights import SceneLight, orbit_lights
from cbm.viewer.meshes import Mesh, get_mesh
from cbm.viewer.renderer import Renderer

DEFAULT_LIGHT = make_light((0.5, 0.5, 0.707))
#: frame size on meshes other than the plane (the plane defaults to the texture's size)
DEFAULT_MESH_SIZE = (800, 600)


@dataclass(frozen=True)
class Shot:
    """Everything about a frame except its lights, with defaults resolved for the mesh."""

    mesh: Mesh
    camera: Camera
    size: tuple[int, int]
    view: View


def make_shot(
    model: Model,
    mode: str | Mode = Mode.CBM,
    size: tuple[int, int] | None = None,
    mesh: str | Mesh = "plane",
    camera: Camera | None = None,
    exposure: float = 1.0,
    component: str | Component | None = None,
    filter: Filter | None = None,
    enhance: str | Enhance | None = None,
    enhance_params: EnhanceParams = EnhanceParams(),
    pair: tuple[str, str] = DEFAULT_PAIR,
) -> Shot:
    """Resolve defaults: the plane is seen orthographically at the texture's size, texel = pixel,
    nearest-filtered; other meshes at 800x600 through an orbit camera, trilinear-filtered.
    ``enhance`` selects an enhancement view (cbm.fitting.models.enhance.Enhance) with ``enhance_params``;
    ``pair`` the two models split and diff compare."""
    h, w = model.shape
    mesh = get_mesh(mesh, (w, h)) if isinstance(mesh, str) else mesh
    is_plane = mesh.name == "plane"
    if camera is None:
        camera = PlaneCamera(*mesh.extent()) if is_plane else OrbitCamera()
    if size is None:
        size = (w, h) if is_plane else DEFAULT_MESH_SIZE
    if size[0] <= 0 or size[1] <= 0:
        raise CbmError(f"--size {size[0]}x{size[1]}: width and height must be positive")
    view = View(
        mode=Mode(mode),
        component=None if component is None else Component(component),
        exposure=float(exposure),
        filter=filter or (Filter.NEAREST if is_plane and isinstance(camera, PlaneCamera) else Filter.LINEAR),
        background=background(is_plane),
        enhance=None if enhance is None else Enhance(enhance),
        enhance_params=enhance_params,
        pair=tuple(pair),
    )
    return Shot(mesh, camera, (int(size[0]), int(size[1])), view)


@contextlib.contextmanager
def renderer_for(model: Model, ctx: moderngl.Context | None = None) -> Iterator[Renderer]:
    """A renderer holding ``model``, on ``ctx`` or on a standalone context made (and freed) here."""
    with contextlib.ExitStack() as stack:
        if ctx is None:
            ctx = stack.enter_context(glcontext.standalone())
        renderer = stack.enter_context(Renderer(ctx))
        renderer.set_model(model)
        yield renderer


def render_image(
    model: Model,
    mode: str | Mode = Mode.CBM,
    lights: Sequence[SceneLight] | None = None,
    *,
    ctx: moderngl.Context | None = None,
    **shot,
) -> np.ndarray:
    """Render ``model`` once: (H, W, 3) uint8 in the capture's colour space.

    lights default to one at (0.5, 0.5, 0.707); ``shot`` is :func:`make_shot`'s options (size, mesh,
    camera, exposure, component, filter, enhance, enhance_params, pair) and defaults.
    """
    shot = make_shot(model, mode, **shot)
    with renderer_for(model, ctx) as renderer:
        renderer.set_mesh(shot.mesh)
        return renderer.render(list(lights or [DEFAULT_LIGHT]), shot.view, shot.camera, shot.size, Output.UINT8)


def frame_path(out: Path, index: int) -> Path:
    """OUT.png -> OUT_0000.png, OUT_0001.png, ..."""
    return out.with_name(f"{out.stem}_{index:04d}{out.suffix}")


def render_orbit(
    model: Model,
    out: str | Path,
    n_lights: int,
    frames: int,
    base: Light | None = None,
    mode: str | Mode = Mode.CBM,
    *,
    ctx: moderngl.Context | None = None,
    **shot,
) -> list[Path]:
    """Write ``frames`` PNGs (``OUT_0000.png`` ...) of ``n_lights`` copies of ``base`` circling the
    direction toward the viewer once, evenly spaced, each at 1 / n_lights of its intensity.
    ``shot`` as :func:`render_image`'s."""
    if not 1 <= n_lights <= MAX_LIGHTS:
        raise CbmError(f"--orbit-lights {n_lights}: choose 1 to {MAX_LIGHTS}")
    if frames < 1:
        raise CbmError(f"--frames {frames}: need at least one frame")
    out = Path(out)
    shot = make_shot(model, mode, **shot)
    base = base or DEFAULT_LIGHT
    paths = []
    with renderer_for(model, ctx) as renderer:
        renderer.set_mesh(shot.mesh)
        for f in range(frames):
            lights = orbit_lights(base, n_lights, 2.0 * math.pi * f / frames, shot.camera.toward_viewer())
            path = frame_path(out, f)
            write_png(path, renderer.render(lights, shot.view, shot.camera, shot.size, Output.UINT8))
            paths.append(path)
    return paths
