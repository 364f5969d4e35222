"""Everything the interactive viewer shows, in one :class:`ViewerState`, and the plain-Python
operations on it (no GL, glfw or imgui here, so tests use them directly).

GUI functions (``cbm.viewer.ui.panels``) and input handlers (``cbm.viewer.ui.input``) change the state;
what needs GL (loading a model or mesh, writing a screenshot) they ask for by appending a
:data:`Request` to ``state.requests``, which the app carries out after the frame's GUI pass.

A light is kept in the view's frame (x right, y up, z toward the viewer), the frame its direction
pad, its readout and a drag in the view show it in, as azimuth (degrees counter-clockwise from +x
in the xy plane) and elevation (degrees above that plane, toward +z), the two numbers its
animation and its pad change: switching the geometry or turning the camera leaves it where the
user set it.  The renderer takes it in the world's (the object's) frame, :meth:`ViewerState.scene_lights`;
on the plane the two frames are the capture's (x image right, y image top, z toward the camera).

Longer than 500 lines on purpose: the state and every plain operation on it stay in one module,
so the viewer's behaviour is read and tested in one place without a window.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cbm.fitting.core.lights import MAX_LIGHTS, azimuth_elevation, direction_of, make_light
from cbm.fitting.models.enhance import Enhance, EnhanceParams
from cbm.fitting.models.model import Model
from cbm.fitting.models.views import DEFAULT_PAIR, Component, Mode, components, models, own_model
from cbm.viewer.camera import OrbitCamera, PlaneCamera
from cbm.viewer.choices import Filter
from cbm.viewer.frame_spec import View, background
from cbm.viewer.lights import PointLight, SceneLight

if TYPE_CHECKING:
    from cbm.fitting.capture.capture import CaptureSpec
#: default window size (width, height), in window pixels
DEFAULT_WINDOW = (1280, 800)
#: sidebar width at start, and its limits when the user drags its edge
SIDEBAR_WIDTH = 340.0
SIDEBAR_LIMITS = (240.0, 640.0)
#: the panel takes at most this share of the window's width (a small window keeps a usable view)
SIDEBAR_SHARE = 0.45


def sidebar_limits(window_width: float) -> tuple[float, float]:
    """(narrowest, widest) the side panel may be in a window ``window_width`` pixels wide."""
    hi = min(SIDEBAR_LIMITS[1], SIDEBAR_SHARE * window_width)
    return min(SIDEBAR_LIMITS[0], hi), hi


#: height of the status bar under the view (window pixels): messages, the frame rate
STATUS_BAR = 24.0
#: seconds an information message stays up (errors stay until dismissed)
INFO_SECONDS = 4.0
#: distance in window pixels within which a press grabs the split divider
DIVIDER_GRAB = 6.0
#: camera limits: orbit distance, plane zoom
DISTANCE_LIMITS = (1.2, 20.0)
ZOOM_LIMITS = (0.25, 64.0)
#: exposure limits in stops
EXPOSURE_LIMITS = (-6.0, 6.0)
#: a dragged light stays this far inside the hemisphere's rim (its z above ~0.1)
RIM = 0.995
#: independent components the IC view offers (FastICA of the view's R, G, B gives three)
IC_VIEWS = 3


class Geometry(Enum):
    """What the model is drawn on."""

    PLANE = "plane"
    TEAPOT = "teapot"
    SPHERE = "sphere"
    FILE = "file"


class DragTarget(Enum):
    """What a plain left-drag in the view moves (shift-drag always moves the selected light)."""

    CAMERA = "camera"
    LIGHT = "light"


class DragKind(Enum):
    """The drag in progress."""

    CAMERA = "camera"
    LIGHT = "light"
    DIVIDER = "divider"


class Level(Enum):
    """What a message is: information (it fades), an error, or a question its buttons answer (both stay)."""

    INFO = "info"
    ERROR = "error"
    QUESTION = "question"


@dataclass(frozen=True)
class Message:
    """A line shown above the panels and over the view: what happened, or what went wrong."""

    text: str
    level: Level = Level.INFO
    at: float = field(default_factory=time.monotonic)

    def expired(self, now: float) -> bool:
        return self.level is Level.INFO and now - self.at > INFO_SECONDS


@dataclass(frozen=True)
class OpenModel:
    path: Path


@dataclass(frozen=True)
class OpenMesh:
    path: Path


@dataclass(frozen=True)
class FitQuestion:
    """A capture opened in place of a model, and what the status bar asks about it: fit it to its
    model file ``model``, or, where that file is there (``holds``: what it holds, in words), open
    it or fit again over it.  ``spec``: the capture as read (None: read when it is fitted);
    ``kind``: what the capture is, in words."""

    capture: Path
    model: Path
    holds: str | None = None
    spec: CaptureSpec | None = None
    kind: str = "a capture"

    @property
    def text(self) -> str:
        if self.holds is None:
            return f"{self.capture} is {self.kind}, not a model: fit it to {self.model.name}?"
        return f"{self.capture} is {self.kind}; its model {self.model} is there: open it?"

    def choices(self) -> tuple[FitChoice, ...]:
        """The answers, the default (Enter) first: open the model where it is there, else fit; "fit
        again" says what it replaces."""
        no = FitChoice("no", None, "leave it: keep the model shown")
        if self.holds is None:
            return FitChoice("fit it", FitCapture(self), f"fit it in the background, then open {self.model}"), no
        replaces = FitChoice(
            f"fit again: replaces {self.model.name} ({self.holds})",
            FitCapture(self, replace=True),
            f"fit again: replaces {self.model}, which holds {self.holds}",
        )
        return FitChoice("open it", OpenModel(self.model), f"open {self.model}"), replaces, no


@dataclass(frozen=True)
class FitChoice:
    """One answer to a :class:`FitQuestion`: its button's label, what it asks for (None: nothing)
    and what it does, in words (the button's tooltip)."""

    label: str
    request: Request | None
    says: str


@dataclass(frozen=True)
class FitCapture:
    """Fit the capture of ``question`` in the background, write its model file, then open it; over
    a file already there only with ``replace`` (the user chose "fit again", which says so)."""

    question: FitQuestion
    replace: bool = False


@dataclass
class FitJob:
    """Work on a capture running in the background: reading it (``out`` None) or fitting it to
    ``out``; the step it is at and how far that is (0..1)."""

    capture: Path
    out: Path | None = None
    stage: str = "loading"
    fraction: float = 0.0

    @property
    def title(self) -> str:
        return f"reading {self.capture.name}" if self.out is None else f"fitting {self.capture.name} -> {self.out.name}"


@dataclass(frozen=True)
class Finished:
    """What came of background work on a capture (:class:`FitJob`), handed to the window's thread:
    the request to carry out, or the failure to say."""

    job: FitJob
    request: Request | None = None
    error: str | None = None


def finished(state: ViewerState, done: Finished) -> None:
    """The window's thread takes what came of background work: the job ends, its request is asked
    for or its failure said."""
    if state.fitting is done.job:
        state.fitting = None
    if done.error is not None:
        state.error(done.error)
    elif done.request is not None:
        state.requests.append(done.request)


@dataclass(frozen=True)
class Screenshot:
    """Write the view (``with_panels`` False) or the whole window after the panels are drawn.
    ``path`` None: a new time-stamped name in ``ViewerState.screenshot_dir``."""

    with_panels: bool = False
    path: Path | None = None
    native: bool = False  # the view at the model's own resolution (the plane at zoom 1, a texel a pixel)


@dataclass(frozen=True)
class Quit:
    pass


Request = OpenModel | OpenMesh | FitCapture | FitQuestion | Screenshot | Quit

#: files dropped on the window with these suffixes are meshes to draw the model on; anything else is
#: opened as a model (the loader knows by content: a model file, .ptm, .rti, a relight folder)
MESH_SUFFIXES = (".obj", ".ply", ".gltf", ".glb", ".off", ".stl")


def dropped(state: ViewerState, paths: list[str]) -> None:
    """Files dropped on the window: the first is opened (a mesh by its suffix, else a model); more
    than one is said to be too many."""
    if not paths:
        return
    path = Path(paths[0])
    state.requests.append(OpenMesh(path) if path.suffix.lower() in MESH_SUFFIXES else OpenModel(path))
    if len(paths) > 1:
        state.info(f"{len(paths)} files dropped: opening {path.name}, the first")


@dataclass(frozen=True)
class ViewRect:
    """The part of the window the model is drawn in: top-left (x, y), size (w, h), window pixels."""

    x: float
    y: float
    w: float
    h: float

    def contains(self, p: tuple[float, float]) -> bool:
        return self.x <= p[0] < self.x + self.w and self.y <= p[1] < self.y + self.h

    @property
    def centre(self) -> tuple[float, float]:
        return self.x + self.w / 2.0, self.y + self.h / 2.0

    @property
    def radius(self) -> float:
        """Radius of the largest circle inside the rectangle: the hemisphere lights are dragged on."""
        return max(min(self.w, self.h) / 2.0, 1.0)

    def divider_x(self, split: float) -> float:
        return self.x + round(split * self.w)


def angles(d, azimuth_at_pole: float) -> tuple[float, float]:
    """(azimuth, elevation) degrees of a non-zero 3-vector (:func:`azimuth_elevation`); straight up or
    down, where no azimuth is defined, ``azimuth_at_pole`` (the light keeps the one it had)."""
    d = np.asarray(d, np.float64)
    d = d / np.linalg.norm(d)
    az, el = azimuth_elevation(d)
    return (float(az) if math.hypot(d[0], d[1]) > 1e-9 else azimuth_at_pole), float(el)


@dataclass
class LightState:
    """One light as the panels edit it.

    azimuth, elevation : degrees (see the module docstring)
    speed              : degrees of azimuth per second while ``animate`` is on
    point, distance    : a point light at ``distance`` along the direction instead of a directional one
    """

    azimuth: float = 45.0
    elevation: float = 45.0
    intensity: float = 1.0
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    enabled: bool = True
    animate: bool = False
    speed: float = 45.0
    point: bool = False
    distance: float = 2.0

    @property
    def direction(self) -> np.ndarray:
        """(3,) unit vector toward the light, in the view's frame."""
        return direction_of(self.azimuth, self.elevation)

    def set_direction(self, d) -> None:
        """Point the light along ``d`` (any non-zero 3-vector in the view's frame)."""
        self.azimuth, self.elevation = angles(d, self.azimuth)

    def scene_light(self, basis: np.ndarray) -> SceneLight:
        """The light the renderer takes, in the world's frame: ``basis`` holds the view's right, up
        and toward-viewer directions in world coordinates as rows (:func:`camera_basis`)."""
        d = np.asarray(basis, np.float64).T @ self.direction
        if self.point:
            return PointLight(tuple(float(v) for v in d * self.distance), self.intensity, self.colour)
        return make_light(d, self.intensity, self.colour)


@dataclass
class FrameStats:
    """Frame time, smoothed (exponential moving average over about 20 frames)."""

    frame_ms: float = 0.0
    frames: int = 0

    def add(self, seconds: float) -> None:
        ms = 1000.0 * seconds
        self.frame_ms = ms if self.frames == 0 else 0.95 * self.frame_ms + 0.05 * ms
        self.frames += 1

    @property
    def fps(self) -> float:
        return 1000.0 / self.frame_ms if self.frame_ms > 0 else 0.0


@dataclass
class ActiveDrag:
    kind: DragKind
    last: tuple[float, float]


@dataclass
class ViewerState:
    """What the viewer shows and how; one per window, passed to every GUI function and handler."""

    model: Model | None = None
    model_name: str = ""
    mode: Mode = Mode.CBM
    component: Component | None = None
    pair: tuple[str, str] = DEFAULT_PAIR  # the models split (left, right) and diff compare
    ic_view: int = 0  # 0: the render; k = 1..IC_VIEWS: independent component k of it, in grey
    exposure_stops: float = 0.0
    filter: Filter = Filter.NEAREST
    split: float = 0.5
    diff_range: float = 0.1
    enhance: Enhance | None = None  # shown where it applies (enhance_options); a mode that cannot drops it
    enhance_params: EnhanceParams = field(default_factory=EnhanceParams)
    lights: list[LightState] = field(default_factory=lambda: [LightState()])
    selected: int = 0
    paused: bool = False
    geometry: Geometry = Geometry.PLANE
    mesh_name: str = "plane"
    orbit: OrbitCamera = field(default_factory=OrbitCamera)
    zoom: float = 1.0
    pan: tuple[float, float] = (0.0, 0.0)
    drag_target: DragTarget = DragTarget.CAMERA
    drag: ActiveDrag | None = None
    pad_grab: PadGrab | None = None  # a press held on the direction pad
    show_panels: bool = True
    show_help: bool = False
    sidebar_width: float = SIDEBAR_WIDTH
    window_size: tuple[int, int] = DEFAULT_WINDOW
    message: Message | None = None
    model_path_input: str = ""
    mesh_path_input: str = ""
    screenshot_dir: Path = field(default_factory=Path.cwd)
    last_screenshot: Path | None = None
    requests: list[Request] = field(default_factory=list)
    stats: FrameStats = field(default_factory=FrameStats)
    gl_renderer: str = ""
    can_browse: bool = False
    dialog: object | None = None  # a pending native file dialog (portable_file_dialogs), polled per frame
    dialog_kind: str = ""
    recent: list[Path] = field(default_factory=list)  # recently opened model files, newest first
    fit_offer: FitQuestion | None = None  # a capture opened as a model: the status bar asks what to do
    widgets: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)  # name -> screen rect
    fitting: FitJob | None = None  # a background fit (FitCapture) in progress
    time: float = 0.0

    # -- derived ------------------------------------------------------------------------------------

    @property
    def view_rect(self) -> ViewRect:
        """Where the model is drawn: right of the sidebar (or from the window's left edge without
        panels), above the status bar."""
        w, h = self.window_size
        lo, hi = sidebar_limits(w)
        left = min(max(self.sidebar_width, lo), hi) if self.show_panels else 0.0
        return ViewRect(left, 0.0, max(w - left, 1.0), max(float(h) - STATUS_BAR, 1.0))

    @property
    def exposure(self) -> float:
        return 2.0**self.exposure_stops

    @property
    def selected_light(self) -> LightState | None:
        return self.lights[self.selected] if 0 <= self.selected < len(self.lights) else None

    @property
    def enhance_options(self) -> tuple[Enhance | None, ...]:
        """Enhancement views of the current mode: those with a form for its model, none for a pair or
        with a component shown."""
        if self.mode.compares or self.component is not None:
            return (None,)
        return (None, *(e for e in Enhance if self.mode.value in e.models))

    def view(self) -> View:
        """The renderer's per-frame settings."""
        enhance = self.enhance if self.enhance in self.enhance_options else None
        return View(
            mode=self.mode,
            component=self.component,
            exposure=self.exposure,
            filter=self.filter,
            split=self.split,
            diff_range=self.diff_range,
            background=background(self.geometry is Geometry.PLANE),
            enhance=enhance,
            enhance_params=self.enhance_params,
            pair=self.pair,
        )

    def camera(self, extent: tuple[float, float]):
        """The camera: the plane seen straight on (zoomed and panned), or the orbit camera."""
        if self.geometry is Geometry.PLANE:
            return PanZoomCamera(extent[0], extent[1], self.zoom, self.pan)
        return self.orbit

    def scene_lights(self) -> list[SceneLight]:
        """The enabled lights as the renderer takes them: in the world's frame, as the view shows them."""
        basis = camera_basis(self)
        return [light.scene_light(basis) for light in self.lights if light.enabled]

    def available_modes(self) -> list[Mode]:
        """Modes the loaded model can show (split and diff: its two models of ``pair``)."""
        have = set(self.model.models) if self.model is not None else set()
        return [m for m in Mode.all() if set(m.models_of(self.pair)) <= have]

    @property
    def components(self) -> tuple[Component | None, ...]:
        """The component views of the mode (for split and diff: those both models of the pair have)."""
        return self.mode.components_of(self.pair)

    def capture_lights(self) -> np.ndarray:
        """(N, 3) light directions of the photos the model was fitted from (empty if unknown)."""
        raw = (self.model.meta.get("lights") if self.model is not None else None) or []
        try:
            arr = np.asarray(raw, np.float64).reshape(-1, 3)
        except ValueError:  # metadata from another tool: show no capture lights rather than fail
            return np.zeros((0, 3))
        return arr

    # -- messages -----------------------------------------------------------------------------------

    def info(self, text: str) -> None:
        self.message = Message(text, Level.INFO)

    def error(self, text: str) -> None:
        self.message = Message(text, Level.ERROR)

    def ask(self, question: FitQuestion) -> None:
        """Put ``question`` in the status bar, with its buttons (:func:`answer`)."""
        self.fit_offer, self.message = question, Message(question.text, Level.QUESTION)


@dataclass(frozen=True)
class PanZoomCamera:
    """The plane's orthographic camera (:class:`cbm.viewer.camera.PlaneCamera`), magnified ``zoom``
    times about the world point ``pan``; zoom 1 at (0, 0) is exactly the headless plane view."""

    half_w: float
    half_h: float
    zoom: float = 1.0
    pan: tuple[float, float] = (0.0, 0.0)

    def toward_viewer(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])

    def view_projection(self, aspect: float) -> np.ndarray:
        base = PlaneCamera(self.half_w / self.zoom, self.half_h / self.zoom).view_projection(aspect)
        shift = np.eye(4, dtype=np.float32)
        shift[0, 3], shift[1, 3] = -self.pan[0], -self.pan[1]
        return (base @ shift).astype(np.float32)


# --------------------------------------------------------------------------------------------------
# operations


def view_viewport(state: ViewerState, framebuffer: tuple[int, int]) -> tuple[tuple[int, int], tuple[int, int]]:
    """(origin (GL, y up), size) of the view in whole pixels of a ``framebuffer`` (w, h) the window
    is drawn into (HiDPI: more pixels than the window has): right of the panel, above the status bar."""
    fb_w, fb_h = framebuffer
    win_w, win_h = state.window_size
    sx, sy = fb_w / max(win_w, 1), fb_h / max(win_h, 1)
    x0 = min(int(round(state.view_rect.x * sx)), max(fb_w - 1, 0))
    bar = min(int(round(STATUS_BAR * sy)), max(fb_h - 1, 0))
    return (x0, bar), (max(fb_w - x0, 1), max(fb_h - bar, 1))


def one_to_one_zoom(state: ViewerState) -> float:
    """The plane's zoom at which one texel of the model is one window pixel: at zoom 1 the plane is
    fitted into the view (:class:`cbm.viewer.camera.PlaneCamera`), ``min(view / texture)`` pixels a
    texel."""
    if state.model is None:
        return 1.0
    h, w = state.model.shape
    _, (vw, vh) = view_viewport(state, state.window_size)
    return max(w / vw, h / vh)


def zoom_one_to_one(state: ViewerState) -> None:
    """Z: the plane at 1:1, keeping its pan (meshes have no texel size on screen)."""
    if state.geometry is not Geometry.PLANE:
        state.info("1:1 zoom is for the plane (G cycles the geometry)")
        return
    z = one_to_one_zoom(state)
    state.zoom = float(min(z, ZOOM_LIMITS[1]))  # below the wheel's limit if a small model needs it
    state.info(f"zoom 1:1 ({state.zoom:.2f}x)")


def spread_lights(n: int, elevation: float = 45.0, intensity: float | None = None) -> list[LightState]:
    """``n`` lights evenly around the pole from azimuth 45 degrees, each of 1 / n the intensity
    (the total stays that of one light, as ``cbm render --orbit-lights``)."""
    n = max(1, min(int(n), MAX_LIGHTS))
    each = 1.0 / n if intensity is None else intensity
    return [LightState(azimuth=(45.0 + 360.0 * k / n) % 360.0, elevation=elevation, intensity=each) for k in range(n)]


def add_light(state: ViewerState) -> bool:
    """Add a light (at most MAX_LIGHTS), turned 137.5 degrees from the selected one; select it."""
    if len(state.lights) >= MAX_LIGHTS:
        state.error(f"at most {MAX_LIGHTS} lights")
        return False
    base = state.selected_light or LightState()
    state.lights.append(dataclasses.replace(base, azimuth=(base.azimuth + 137.5) % 360.0, enabled=True))
    state.selected = len(state.lights) - 1
    return True


def remove_light(state: ViewerState, index: int | None = None) -> bool:
    """Remove light ``index`` (default the selected one); the last light stays."""
    index = state.selected if index is None else index
    if len(state.lights) <= 1 or not 0 <= index < len(state.lights):
        return False
    del state.lights[index]
    state.selected = min(
        state.selected if state.selected < index else max(state.selected - 1, 0), len(state.lights) - 1
    )
    return True


def toggle_animation(state: ViewerState) -> None:
    """Space: pause or resume the orbiting lights; with none orbiting, start the selected light
    orbiting (all enabled lights if none is selected), so that the key always does something."""
    if not any(light.animate and light.enabled for light in state.lights):
        chosen = [state.selected_light] if state.selected_light is not None else state.lights
        for light in chosen:
            light.animate = True
        state.paused = False
        state.info("the light orbits (Space pauses it)")
        return
    state.paused = not state.paused
    state.info("light animation paused" if state.paused else "light animation resumed")


def animate(state: ViewerState, dt: float) -> None:
    """Advance time by ``dt`` seconds: animated lights orbit the pole at their speed."""
    state.time += dt
    if state.paused:
        return
    for light in state.lights:
        if light.animate and light.enabled:
            light.azimuth = (light.azimuth + light.speed * dt) % 360.0


def set_mode(state: ViewerState, mode: Mode) -> None:
    """Switch mode, dropping a component view the new mode lacks; refuse modes the model cannot show."""
    if mode not in state.available_modes():
        have = ", ".join(state.model.models) if state.model is not None else "nothing"
        needs = " and ".join(m.upper() for m in mode.models_of(state.pair))
        state.error(f"{mode.value} needs {needs}; this model holds {have}")
        return
    before = rendering_mode(state)
    state.mode = mode
    if state.component not in state.components:
        state.component = None
    dropped = back_to_default(state, before)
    if dropped:
        state.info(dropped)


def set_pair(state: ViewerState, left: str, right: str) -> None:
    """Compare ``left`` and ``right`` in split and diff; refuse a pair the model does not hold."""
    have = state.model.models if state.model is not None else []
    if left == right or left not in have or right not in have:
        state.error(f"compare two different models of this file ({', '.join(have)}), not {left} and {right}")
        return
    state.pair = (left, right)
    if state.component not in state.components:
        state.component = None


#: RTIViewer's rendering modes under its own names: (name, enhancement view, component view)
RENDERING_MODES = (
    ("Default", None, None),
    ("Diffuse Gain", Enhance.DIFFUSE_GAIN, None),
    ("Specular Enhancement", Enhance.SPECULAR, None),
    ("Normals", None, Component.NORMALS),
    ("Image Unsharp Masking", Enhance.UNSHARP, None),
)


def rendering_mode_models(name: str) -> tuple[str, ...]:
    """The models whose views RTIViewer's rendering mode ``name`` is (an enhancement's, or those
    with its component view)."""
    _, enhance, component = next(m for m in RENDERING_MODES if m[0] == name)
    if enhance is not None:
        return enhance.models
    return tuple(m for m in models() if component in components(m))


def _owners(models: tuple[str, ...]) -> str:
    """("ptm", "cbm") -> "PTM's and CBM's"."""
    return " and ".join(f"{m.upper()}'s" for m in models)


def rendering_mode_choices(state: ViewerState) -> list[tuple[str, str | None]]:
    """Every RTIViewer rendering mode in RTIViewer's order, with why the current model and mode
    cannot show it, in words (None: they can)."""
    out = []
    for name, enhance, component in RENDERING_MODES:
        shown = enhance is None or (not state.mode.compares and state.mode.value in enhance.models)
        shown = shown and (component is None or component in state.components)
        out.append((name, None if shown else _why_not_shown(state, name)))
    return out


def _why_not_shown(state: ViewerState, name: str) -> str:
    models = rendering_mode_models(name)
    modes = " or ".join(m.upper() for m in models)
    have = state.model.models if state.model is not None else []
    where = f"switch to {modes} mode" if set(models) & set(have) else f"this file holds no {modes}"
    return f"{name} is {_owners(models)}: {where}"


def rendering_modes(state: ViewerState) -> list[str]:
    """The RTIViewer rendering modes the current model and mode can show, in RTIViewer's order."""
    return [name for name, why_not in rendering_mode_choices(state) if why_not is None]


def back_to_default(state: ViewerState, before: str) -> str | None:
    """After a change of mode: where the rendering mode ``before`` can no longer be shown, show
    Default instead (the enhancement is dropped) and return that in words, else None."""
    if before == "Default" or rendering_mode(state) != "Default":
        return None
    state.enhance = None
    return f"{before.lower()} is {_owners(rendering_mode_models(before))}; back to Default"


def rendering_mode(state: ViewerState) -> str:
    """The RTIViewer name of what is shown ("Default" for the full render and CBM's own components)."""
    if state.component is Component.NORMALS:
        return "Normals"
    enhance = state.enhance if state.enhance in state.enhance_options else None
    return next(name for name, e, c in RENDERING_MODES if e is enhance and c is None)


def set_rendering_mode(state: ViewerState, name: str) -> None:
    """Show RTIViewer's rendering mode ``name`` (one of :func:`rendering_modes`)."""
    _, enhance, component = next(m for m in RENDERING_MODES if m[0] == name)
    state.component, state.enhance = component, enhance


def set_component(state: ViewerState, component: Component | None) -> None:
    if component not in state.components:
        state.error(f"{state.mode.value} has no {component.value} view; only the CBM has its terms")
        return
    state.component = component


def cycle_component(state: ViewerState) -> None:
    options = state.components
    state.component = options[(options.index(state.component) + 1) % len(options)]


def set_ic_view(state: ViewerState, k: int) -> None:
    """Show independent component ``k`` (1..IC_VIEWS) of the view instead of the render; 0: the render."""
    if not 0 <= k <= IC_VIEWS:
        state.error(f"independent component {k}: the view has {IC_VIEWS} (0 shows the render)")
        return
    state.ic_view = k


def cycle_ic_view(state: ViewerState) -> None:
    """I: off, IC 1, IC 2, IC 3, off."""
    state.ic_view = (state.ic_view + 1) % (IC_VIEWS + 1)


def set_exposure(state: ViewerState, stops: float) -> None:
    state.exposure_stops = float(np.clip(stops, *EXPOSURE_LIMITS))


def reset_camera(state: ViewerState) -> None:
    """The camera (orbit, zoom and pan) back to its start; information shown about the view it had
    ("zoom 1:1") goes with it."""
    state.orbit = OrbitCamera()
    state.zoom, state.pan = 1.0, (0.0, 0.0)
    if state.message is not None and state.message.level is Level.INFO:
        state.message = None


def reset_view(state: ViewerState) -> None:
    """R: camera, exposure and divider back to their defaults (lights stay)."""
    reset_camera(state)
    state.exposure_stops = 0.0
    state.split = 0.5


def reset_lights(state: ViewerState) -> None:
    state.lights = [LightState()]
    state.selected = 0


def set_geometry(state: ViewerState, geometry: Geometry, mesh_name: str | None = None) -> None:
    """Draw on ``geometry``; the filter follows, as in ``cbm render``: nearest on the plane (one
    texel per pixel at zoom 1, and the fastest), trilinear on meshes where texels shrink and grow.
    The lights stay as the view shows them (they are kept in its frame)."""
    state.geometry = geometry
    state.mesh_name = mesh_name or geometry.value
    state.filter = Filter.NEAREST if geometry is Geometry.PLANE else Filter.LINEAR
    state.drag = None


def model_loaded(state: ViewerState, model: Model, name: str) -> None:
    """Take ``model`` (already uploaded by the app); keep the mode if it can show it, and the
    rendering mode where the mode it shows can (:func:`back_to_default` says when not)."""
    before = rendering_mode(state)
    state.model, state.model_name = model, name
    if not set(state.pair) <= set(model.models) and len(model.models) >= 2:
        state.pair = DEFAULT_PAIR if set(DEFAULT_PAIR) <= set(model.models) else (model.models[0], model.models[1])
    said = []
    if state.mode not in state.available_modes():
        state.mode = Mode(own_model(model))
        said.append(f"{name} holds only {', '.join(model.models)}: showing {state.mode.value}")
    if state.component not in state.components:
        state.component = None
    said.append(back_to_default(state, before))
    if any(said):
        state.info("; ".join(filter(None, said)))
    state.zoom, state.pan = 1.0, (0.0, 0.0)


def camera_basis(state: ViewerState) -> np.ndarray:
    """(3, 3) rows: the view's right, up and toward-viewer directions in world coordinates."""
    if state.geometry is Geometry.PLANE:
        return np.eye(3)
    return state.orbit.view()[:3, :3]


def view_direction(state: ViewerState, d: np.ndarray) -> np.ndarray:
    """A world (the object's) direction, a capture's light, in the view's frame (right, up, toward
    the viewer): the frame of the direction pad, the readout and the drag alike, on every geometry
    (the plane's is the world's)."""
    return camera_basis(state) @ np.asarray(d, np.float64)


def world_direction(state: ViewerState, light: LightState) -> np.ndarray:
    """A light's direction in the world's (the object's) frame, as the renderer takes it."""
    return camera_basis(state).T @ light.direction


def set_light_xy(light: LightState, x: float, y: float) -> None:
    """Point ``light`` at (x, y) of the pad, the view's frame, above the surface (z >= 0): the
    typed x/y entry RTI users know. A point beyond the rim is taken on it."""
    r = math.hypot(x, y)
    if r > 1.0:
        x, y = x / r, y / r
    light.set_direction(np.array([x, y, math.sqrt(max(1.0 - x * x - y * y, 0.0))]))


def disk_direction(p: tuple[float, float], centre: tuple[float, float], radius: float) -> np.ndarray:
    """The unit direction a point ``p`` (window pixels, y down) picks on a disk of the hemisphere
    seen from above (centre straight up, +z; x right, y up): (u, v, sqrt(1 - u^2 - v^2)) with
    (u, v) the offset in radii, kept just inside the rim (``RIM``) so it never grazes."""
    u, v = (p[0] - centre[0]) / radius, (centre[1] - p[1]) / radius
    r = math.hypot(u, v)
    if r > RIM:
        u, v = u * RIM / r, v * RIM / r
    return np.array([u, v, math.sqrt(max(1.0 - u * u - v * v, 0.0))])


def request_open(state: ViewerState, text: str, request, kind: str) -> None:
    """The Open button of a path field: queue ``request(path)``, or say what to type when the field
    is empty (an Open that did nothing looked broken)."""
    if not text.strip():
        state.error(f"type the path of a {kind} file to open" + (", or use Browse..." if state.can_browse else ""))
        return
    state.requests.append(request(Path(text.strip()).expanduser()))


#: a press within this many pixels of a light's dot on the direction pad grabs that light
PAD_PICK_PX = 9.0


@dataclass(frozen=True)
class PadGrab:
    """A press held on the direction pad: the grabbed dot's offset from the pointer, and where the
    press was (the light keeps its direction until the pointer moves from there)."""

    offset: tuple[float, float]
    press: tuple[float, float]


def pad_point(d: np.ndarray, centre: tuple[float, float], radius: float) -> tuple[float, float]:
    """Where direction ``d`` sits on the direction pad (window pixels, y down)."""
    return centre[0] + radius * float(d[0]), centre[1] - radius * float(d[1])


def pad_press(state: ViewerState, mouse: tuple[float, float], centre: tuple[float, float], radius: float) -> None:
    """A press on the direction pad. On a light's dot (within PAD_PICK_PX) it selects that light and
    grabs it where it is: it does not move until the pointer does, and then by as much. Elsewhere
    the selected light jumps to the press."""
    dots = [pad_point(light.direction, centre, radius) for light in state.lights]
    near = min(range(len(dots)), default=None, key=lambda i: math.dist(dots[i], mouse))
    if near is not None and math.dist(dots[near], mouse) < PAD_PICK_PX:
        state.selected = near
        state.pad_grab = PadGrab((dots[near][0] - mouse[0], dots[near][1] - mouse[1]), mouse)
        return
    state.pad_grab = PadGrab((0.0, 0.0), mouse)
    if state.selected_light is not None:
        state.selected_light.set_direction(disk_direction(mouse, centre, radius))


def pad_drag(state: ViewerState, mouse: tuple[float, float], centre: tuple[float, float], radius: float) -> None:
    """The pointer held on the direction pad: the grabbed light follows it, once it has moved."""
    grab, light = state.pad_grab, state.selected_light
    if grab is None or light is None or mouse == grab.press:
        return
    light.set_direction(disk_direction((mouse[0] + grab.offset[0], mouse[1] + grab.offset[1]), centre, radius))


def point_light_at(state: ViewerState, rect: ViewRect, p: tuple[float, float]) -> None:
    """Point the selected light toward window point ``p``, as RTI viewers do: the view's inscribed
    circle is the hemisphere of directions seen from the camera (:func:`disk_direction`), its
    centre straight toward the viewer."""
    light = state.selected_light
    if light is not None:
        light.set_direction(disk_direction(p, rect.centre, rect.radius))


def orbit_by(state: ViewerState, dx: float, dy: float) -> None:
    """Turn the orbit camera by a drag of (dx, dy) window pixels (0.4 degrees a pixel)."""
    cam = state.orbit
    state.orbit = dataclasses.replace(
        cam,
        azimuth=(cam.azimuth - 0.4 * dx + 180.0) % 360.0 - 180.0,
        elevation=float(np.clip(cam.elevation + 0.4 * dy, -85.0, 85.0)),
    )


def _pixel_scale(state: ViewerState, rect: ViewRect, extent: tuple[float, float]) -> tuple[float, float]:
    """World units per window pixel on the plane, along x and y."""
    m = state.camera(extent).view_projection(rect.w / rect.h)
    return 2.0 / (rect.w * float(m[0, 0])), 2.0 / (rect.h * float(m[1, 1]))


def pan_by(state: ViewerState, rect: ViewRect, extent: tuple[float, float], dx: float, dy: float) -> None:
    """Move the plane with a drag of (dx, dy) window pixels (y down)."""
    sx, sy = _pixel_scale(state, rect, extent)
    state.pan = (state.pan[0] - dx * sx, state.pan[1] + dy * sy)


def zoom_by(
    state: ViewerState, rect: ViewRect, extent: tuple[float, float], wheel: float, at: tuple[float, float] | None = None
) -> None:
    """Wheel ``wheel`` notches: the orbit camera moves closer, or the plane magnifies about the
    point under the pointer ``at`` (default the view's centre), which stays put."""
    factor = 1.15**wheel
    if state.geometry is not Geometry.PLANE:
        d = float(np.clip(state.orbit.distance / factor, *DISTANCE_LIMITS))
        state.orbit = dataclasses.replace(state.orbit, distance=d)
        return
    at = at or rect.centre
    sx, sy = _pixel_scale(state, rect, extent)
    cx, cy = rect.centre
    # world point under the pointer before and after: keep it fixed
    px, py = state.pan[0] + (at[0] - cx) * sx, state.pan[1] - (at[1] - cy) * sy
    zoom = float(np.clip(state.zoom * factor, *ZOOM_LIMITS))
    ratio = state.zoom / zoom
    state.zoom = zoom
    state.pan = (px - (at[0] - cx) * sx * ratio, py + (at[1] - cy) * sy * ratio)


def answer(state: ViewerState, choice: FitChoice) -> None:
    """The user's answer to the question in the status bar: carry out ``choice``, the question goes."""
    state.fit_offer, state.message = None, None
    if choice.request is not None:
        state.requests.append(choice.request)


#: how many recently opened files the Model panel offers
RECENT_FILES = 8


def recent_file() -> Path:
    """Where the recently opened files are kept: $XDG_CONFIG_HOME/cbm/recent.json (~/.config)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "cbm" / "recent.json"


def load_recent(path: Path | None = None) -> list[Path]:
    """The recently opened files, newest first; an unreadable or foreign file gives none."""
    path = recent_file() if path is None else path
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return [Path(p) for p in data.get("files", []) if isinstance(p, str)][:RECENT_FILES]
    except (OSError, ValueError, AttributeError):
        return []


def remember(state: ViewerState, opened: Path, path: Path | None = None) -> None:
    """Put ``opened`` first in the recent files and save them (atomically; a failure to save is
    said, never fatal)."""
    from cbm.fitting.core.atomic import write_text
    from cbm.fitting.core.errors import CbmError

    opened = Path(opened).resolve()
    state.recent = [opened, *(p for p in state.recent if p != opened)][:RECENT_FILES]
    try:
        write_text(
            recent_file() if path is None else path, json.dumps({"files": [str(p) for p in state.recent]}) + "\n"
        )
    except CbmError as exc:
        state.error(f"recent files not saved: {exc}")


def screenshot_path(state: ViewerState, with_panels: bool, native: bool = False) -> Path:
    """A new name in the screenshot folder: cbm-<model>-<mode>-YYYYmmdd-HHMMSS[-panels|-native][-N].png."""
    stem = Path(state.model_name).stem or "view"
    tail = "-panels" if with_panels else "-native" if native else ""
    base = f"cbm-{stem}-{state.mode.value}-{time.strftime('%Y%m%d-%H%M%S')}{tail}"
    path = state.screenshot_dir / f"{base}.png"
    k = 1
    while path.exists():
        path = state.screenshot_dir / f"{base}-{k}.png"
        k += 1
    return path
