"""The interactive viewer (``cbm view``): a glfw window, a moderngl context made from it, imgui's
native backends, and the one render core (:class:`cbm.viewer.renderer.Renderer`).

Per frame (:meth:`App.step`): events -> imgui frame -> input handlers and panels change the
:class:`~cbm.viewer.ui.state.ViewerState` -> requests (open a file, screenshots) -> lights animate ->
the renderer draws the model into the view rectangle of the window's framebuffer -> imgui draws
the panels over it -> screenshots are read back -> buffers swap.

Without a display (no ``DISPLAY`` / ``WAYLAND_DISPLAY``) the window is made on glfw's NULL
platform with an EGL context (Mesa llvmpipe without a GPU), so scripted runs and tests work on
headless machines; under X (or Xvfb) glfw's native platform is used.  glfw is the one imgui_bundle
bundles: ``imgui_bundle`` is imported first, which points the ``glfw`` package at its library.

Longer than 500 lines on purpose: :class:`App` is one object that owns a window's whole lifetime
(glfw window, GL context, imgui context and backends, renderer, overlay); its steps share that
state, and a split would pass it around instead of holding it.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import ClassVar

import imgui_bundle  # noqa: F401  (first: makes the glfw package load imgui_bundle's libglfw)

# isort: split
import glfw  # after imgui_bundle, see above
import moderngl
import numpy as np
from imgui_bundle import imgui

from cbm.assets import asset
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import write_png
from cbm.fitting.formats.loader import is_capture, load_any_model
from cbm.fitting.models.model import Model
from cbm.fitting.models.views import Component, Mode, own_model
from cbm.viewer.choices import Platform
from cbm.viewer.component_overlay import IC_INTERVAL, ComponentOverlay
from cbm.viewer.frame_spec import Output
from cbm.viewer.gl import context as glcontext
from cbm.viewer.gl.painter import TexturePainter
from cbm.viewer.meshes import Mesh, load_mesh, plane, sphere, teapot
from cbm.viewer.paging import Pager, view_window, visible_uv, wanted_detail
from cbm.viewer.renderer import Renderer
from cbm.viewer.ui import panels
from cbm.viewer.ui import state as st
from cbm.viewer.ui.input import (
    MAX_INPUT_PASSES,
    InputFrame,
    handle_input,
    input_queued,
    new_frame_one_key_change,
    read_imgui_input,
)
from cbm.viewer.ui.state import Geometry, ViewerState
from cbm.viewer.view_cache import ViewCache

SAMPLE_ASSET = "sample.exr"
GLSL_VERSION = "#version 330"
#: seconds the interactive loop sleeps waiting for events when nothing moves
IDLE_WAIT = 0.25
#: the step of animated time in scripted runs (deterministic frames): 30 frames per second
SCRIPT_DT = 1.0 / 30.0


def resolve_platform(requested: Platform = Platform.AUTO, environ: dict | None = None) -> Platform:
    """AUTO -> NULL without ``DISPLAY`` and ``WAYLAND_DISPLAY``, else AUTO (glfw chooses)."""
    env = os.environ if environ is None else environ
    if requested is Platform.AUTO and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        return Platform.NULL
    return requested


@contextlib.contextmanager
def sample_model_file() -> Iterator[Path]:
    """The bundled sample model (PTM + CBM of the real icon capture at 201x198, half floats), as a file."""
    with resources.as_file(asset(SAMPLE_ASSET)) as path:
        if not path.is_file():
            raise CbmError(f"the bundled sample model {path} is missing; reinstall cbm or pass a model file")
        yield path


def default_ini_file() -> Path:
    """Where imgui keeps window positions between sessions: the user's config folder."""
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "cbm" / "imgui.ini"


#: GPU memory a model's textures may take (cbm view --gpu-budget): a model file that needs more is
#: shown at the finest MIP level that fits
DEFAULT_GPU_BUDGET = 512 << 20


@dataclass(frozen=True)
class AppOptions:
    """How the viewer starts.

    model_path  : model file; None opens the bundled sample
    size        : window size in window pixels
    lights      : that many lights spread around the pole (1 / lights intensity each)
    animate     : the lights orbit from the start
    mesh        : plane, teapot, sphere or a mesh file
    ini_file    : imgui's settings file; None keeps no settings file at all
    sync_frames : wait for the GPU at the end of every frame (honest frame times in scripted runs)
    reuse_view  : a frame whose view did not change draws the last render again (ViewCache); scripted
                  runs render every frame, so that their frame times are the render's
    """

    model_path: Path | None = None
    size: tuple[int, int] = st.DEFAULT_WINDOW
    gpu_budget: int = DEFAULT_GPU_BUDGET  # bytes of model textures; a bigger model opens at a MIP level
    mode: Mode | None = None  # None: CBM, or PTM for a file without CBM
    compare: tuple[str, str] | None = None  # split and diff: None, PTM | CBM or the file's first two
    component: Component | None = None
    lights: int = 1
    animate: bool = False
    mesh: str = "plane"
    exposure: float = 1.0
    platform: Platform = Platform.AUTO
    ini_file: Path | None = None
    screenshot_dir: Path | None = None
    vsync: bool = True
    sync_frames: bool = False
    reuse_view: bool = True
    visible: bool = True
    title: str = "cbm view"


@dataclass
class FrameTimes:
    """Seconds of work per frame (from events handled to buffers swapped)."""

    seconds: list[float] = field(default_factory=list)

    def fps(self, skip: int = 1) -> float:
        """Mean frames per second, leaving out the first ``skip`` frames (shader compilation)."""
        kept = self.seconds[skip:] or self.seconds
        return len(kept) / sum(kept) if kept and sum(kept) > 0 else 0.0


class App:
    """One viewer window.  ``with App(options) as app: app.step() ...``; :func:`run` loops.

    Several may be open in one process (tests do): each step makes its window's GL context and
    its imgui context current, and glfw is shut down when the last window closes.
    """

    #: windows open in this process (glfw is one library per process: terminate after the last)
    _windows_open: ClassVar[int] = 0

    def __init__(self, options: AppOptions = AppOptions()) -> None:
        self.options = options
        self.platform = resolve_platform(options.platform)
        self._glfw_errors: list[str] = []
        self._imgui = None
        self._window = None
        self._readback: moderngl.Framebuffer | None = None
        self.times = FrameTimes()
        self.quit = False
        self._from_fit: queue.SimpleQueue = queue.SimpleQueue()  # what came of background work (Finished)
        self._fit_thread: threading.Thread | None = None
        self._full_render_ms = 0.0  # the last full-size render of the view (drag frames shrink past the budget)
        self._renders = 0
        self._pager: Pager | None = None  # a big model's finer tiles (viewer/paging.py)
        try:
            self._window = self._open_window()
            self.ctx = self._detect_context()
            self.renderer = Renderer(self.ctx)
            self.painter = TexturePainter(self.ctx)  # one program for both pictures kept below
            self.components = ComponentOverlay(self.painter, 0.0 if options.sync_frames else IC_INTERVAL)
            self.view_cache = ViewCache(self.painter)
            self._start_imgui()
            self.state = self._initial_state()
        except BaseException:
            self.close()
            raise

    # -- window, context, imgui --------------------------------------------------------------------

    def _on_glfw_error(self, code: int, description: bytes) -> None:
        text = description.decode(errors="replace") if isinstance(description, bytes) else str(description)
        self._glfw_errors.append(f"{text} (glfw error {code:#x})")

    def _on_drop(self, _window, paths) -> None:
        """Files dropped on the window (glfw's drop callback): opened on the next frame."""
        st.dropped(self.state, [str(p) for p in paths])

    def _open_window(self):
        glfw.set_error_callback(self._on_glfw_error)
        hint = {
            Platform.AUTO: glfw.ANY_PLATFORM,
            Platform.X11: glfw.PLATFORM_X11,
            Platform.WAYLAND: glfw.PLATFORM_WAYLAND,
            Platform.NULL: glfw.PLATFORM_NULL,
        }[self.platform]
        glfw.init_hint(glfw.PLATFORM, hint)
        if not glfw.init():
            raise CbmError(
                f"cannot start glfw on the {self.platform.value} platform ({self._last_glfw_error()}); "
                f"without a display run with --platform null (EGL), or under Xvfb (xvfb-run cbm view)"
            )
        # the NULL platform has no native context API: EGL (surfaceless Mesa / the GPU's driver).
        # On X11 or Wayland try the native API first, EGL second.
        apis = (
            [glfw.EGL_CONTEXT_API]
            if self.platform is Platform.NULL
            else [glfw.NATIVE_CONTEXT_API, glfw.EGL_CONTEXT_API]
        )
        w, h = self.options.size
        for api in apis:
            glfw.default_window_hints()
            glfw.window_hint(glfw.CONTEXT_CREATION_API, api)
            glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
            glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
            glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
            glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
            glfw.window_hint(glfw.DEPTH_BITS, 24)
            glfw.window_hint(glfw.SCALE_TO_MONITOR, True)
            glfw.window_hint(glfw.VISIBLE, self.options.visible)
            window = glfw.create_window(int(w), int(h), self.options.title, None, None)
            if window:
                App._windows_open += 1
                glfw.make_context_current(window)
                glfw.swap_interval(1 if self.options.vsync else 0)
                return window
        raise CbmError(
            f"cannot open a {w}x{h} OpenGL 3.3 window on the {self.platform.value} platform "
            f"({self._last_glfw_error()}); install the GL stack: sudo apt-get install -y "
            f"{' '.join(glcontext.GL_PACKAGES)}"
        )

    def _detect_context(self) -> moderngl.Context:
        """The moderngl context of the window's (current) GL context.

        ``moderngl.create_context()`` goes through glcontext's GLX detection as soon as any other
        moderngl context exists (a headless one made earlier in the process), and that fails for
        an EGL window; moderngl's default loader finds the current context through EGL, then GLX.
        """
        try:
            moderngl.init_context()
            ctx = moderngl.get_context()
        except Exception as exc:  # the loader raises bare Exceptions / RuntimeErrors
            raise CbmError(
                f"cannot use the window's OpenGL context ({' '.join(str(exc).split())}); install the "
                f"GL stack: sudo apt-get install -y {' '.join(glcontext.GL_PACKAGES)}"
            ) from None
        if ctx.version_code < glcontext.REQUIRED_GL:
            version = ctx.version_code
            ctx.release()
            raise CbmError(f"the window's OpenGL is {version // 100}.{version % 100 // 10}; the shaders need 3.3")
        return ctx

    def _last_glfw_error(self) -> str:
        return self._glfw_errors[-1] if self._glfw_errors else "no reason given"

    def _start_imgui(self) -> None:
        self._imgui = imgui.create_context()
        imgui.set_current_context(self._imgui)  # create_context makes only a process's first one current
        io = imgui.get_io()
        ini = self.options.ini_file
        if ini is not None:
            ini.parent.mkdir(parents=True, exist_ok=True)
        io.set_ini_filename(str(ini) if ini is not None else "")  # never imgui.ini in the working folder
        imgui.style_colors_dark()
        scale = max(glfw.get_window_content_scale(self._window)[0], 1.0)
        if scale > 1.0:
            style = imgui.get_style()
            style.scale_all_sizes(scale)
            style.font_scale_dpi = scale
        address = ctypes.cast(self._window, ctypes.c_void_p).value
        imgui.backends.glfw_init_for_opengl(address, True)
        imgui.backends.opengl3_init(GLSL_VERSION)
        glfw.set_drop_callback(self._window, self._on_drop)  # imgui's backend leaves drops to us

    def _initial_state(self) -> ViewerState:
        o = self.options
        state = ViewerState(
            window_size=tuple(glfw.get_window_size(self._window)),
            screenshot_dir=o.screenshot_dir or Path.cwd(),
            can_browse=panels.native_dialogs_available(self.platform is Platform.NULL),
            gl_renderer=glcontext.describe(self.ctx),
            recent=st.load_recent(),
        )
        self.state = state
        state.sidebar_width *= max(glfw.get_window_content_scale(self._window)[0], 1.0)
        self._meshes: dict[str, Mesh] = {}
        if o.model_path is None:
            with sample_model_file() as path:
                model = load_any_model(path)
            name, pager = f"{SAMPLE_ASSET} (bundled sample)", None
        else:
            model, name, pager = self._load(Path(o.model_path))
        self._take_model(model, name, pager)
        if o.compare is not None:
            if not set(o.compare) <= set(model.models):
                raise CbmError(f"--compare {','.join(o.compare)}: {name} holds only {', '.join(model.models)}")
            state.pair = tuple(o.compare)
        mode = o.mode or Mode(own_model(model))
        if mode not in state.available_modes():
            raise CbmError(f"--mode {mode.value}: {name} holds only {', '.join(model.models)}")
        st.set_mode(state, mode)
        if o.component is not None:
            if o.component not in state.components:
                why = "only the CBM has its terms"
                raise CbmError(f"--component {o.component.value}: {mode.value} has no such view ({why})")
            state.component = o.component
        state.exposure_stops = math.log2(o.exposure) if o.exposure > 0 else 0.0
        state.lights = st.spread_lights(o.lights)
        for light in state.lights:
            light.animate = o.animate
        if o.mesh in ("plane", "teapot", "sphere"):
            st.set_geometry(state, Geometry(o.mesh))
        else:
            mesh = load_mesh(o.mesh)
            self._meshes[mesh.name] = mesh
            st.set_geometry(state, Geometry.FILE, mesh.name)
        state.message = None
        return state

    # -- models and meshes -------------------------------------------------------------------------

    def _load(self, path: Path) -> tuple[Model, str, Pager | None]:
        """A model file, at the finest MIP level whose textures fit the GPU budget and the GL's
        texture size (an RTI file whole); its name for the status bar says which level; the pager
        of its finer tiles when it is not at level 0."""
        from cbm.fitting.formats.exr.modelfile import Region, level_within, texture_bytes, texture_count
        from cbm.fitting.formats.loader import sniff

        if sniff(path) != "exr":
            return load_any_model(path), path.name, None
        limit = int(self.ctx.info["GL_MAX_TEXTURE_SIZE"])
        # the coarse level whole in half the budget, the finer tiles of a zoomed view in the rest
        level, w, h = level_within(path, self.options.gpu_budget, limit)
        if level > 0:
            level, w, h = level_within(path, self.options.gpu_budget // 2, limit)
        if level == 0:
            return load_any_model(path), path.name, None
        model = load_any_model(path, Region(level=level))
        full = (int(model.meta.get("width", w)), int(model.meta.get("height", h)))
        textures = texture_count(model.channels)
        left = self.options.gpu_budget - texture_bytes(w * h, textures)  # what the finer tiles may take
        pager = Pager(path, full, level, textures, left)
        return model, f"{path.name}, level {level} of {full[0]}x{full[1]}", pager

    def _take_model(self, model: Model, name: str, pager: Pager | None = None) -> None:
        self.renderer.set_model(model)
        self._pager = pager
        h, w = model.shape
        self._plane = plane(w, h)
        st.model_loaded(self.state, model, name)

    def open_model(self, path: Path) -> bool:
        """Open a model file; on any problem keep the current model and show why. A capture (.lp,
        capture.json, its folder, a folder of photos) is asked about instead (:meth:`ask_about_capture`)."""
        state = self.state
        state.fit_offer = None
        if is_capture(path) or _photo_folder(Path(path)):
            self.ask_about_capture(Path(path))
            return False
        try:
            model, name, pager = self._load(Path(path))
            limit = int(self.ctx.info["GL_MAX_TEXTURE_SIZE"])
            if max(model.shape) > limit:
                h, w = model.shape
                raise CbmError(
                    f"{path}: {w}x{h} is larger than this GL's textures ({limit} pixels a side); "
                    f"refit it with cbm fit --scale"
                )
        except CbmError as exc:
            state.error(f"kept {state.model_name}: {exc}")
            return False
        previous, previous_name, previous_pager = state.model, state.model_name, self._pager
        state.message = None
        try:
            self._take_model(model, name, pager)
        except Exception as exc:  # the upload failed (GL out of memory...): back to the model we had
            self._take_model(previous, previous_name, previous_pager)
            state.error(f"kept {previous_name}: cannot upload {path} ({exc})")
            return False
        if state.message is None:  # (model_loaded may have said which mode it fell back to)
            state.info(f"opened {path}")
        st.remember(state, Path(path))
        return True

    def ask_about_capture(self, capture: Path) -> None:
        """Ask in the status bar what to do with a capture opened as a model. Where its model file
        (:func:`~cbm.fitting.capture.files.capture_model_path`) is there: open it, or fit again over
        it; else, once the capture reads as a fit reads it (in the background: its lights may come
        from spheres in the photos), fit it. What keeps it from a fit is said instead."""
        from cbm.fitting.capture.files import capture_model_path
        from cbm.fitting.jobs.fit_job import read_capture_spec

        state = self.state
        kind = "a capture" if is_capture(capture) else "a folder of photos (lights from the spheres in them)"
        try:
            model = capture_model_path(capture)
        except CbmError as exc:
            state.error(f"kept {state.model_name}: {exc}")
            return
        if model.exists():
            state.ask(st.FitQuestion(capture, model, _what_it_holds(model), kind=kind))
            return

        def read() -> st.FitQuestion:
            return st.FitQuestion(capture, model, spec=read_capture_spec(capture, progress=False), kind=kind)

        self._in_background(st.FitJob(capture), read)

    def fit_capture(self, question: st.FitQuestion, replace: bool = False) -> None:
        """Fit the capture of ``question`` (PTM and CBM, as ``cbm fit``) in the background, write its
        model file (over one there only with ``replace``: the user chose "fit again"), then open it."""
        from cbm.fitting.jobs.fit_job import FitJob, fit_to_file, read_capture_spec
        from cbm.fitting.jobs.pipeline import FitOptions

        out = question.model
        if out.exists() and not replace:
            self.state.error(f"{out} is there now; open the capture again to open it or fit again over it")
            return

        def work() -> st.OpenModel:
            spec = question.spec or read_capture_spec(question.capture, progress=False)
            fit_to_file(spec, out, FitJob(FitOptions(progress=False)), replace_file=replace)
            return st.OpenModel(out)

        self._in_background(st.FitJob(question.capture, out), work)

    def _in_background(self, job: st.FitJob, work: Callable[[], st.Request]) -> None:
        """Run ``work`` in a thread of its own, the window staying live with ``job``'s progress in the
        status bar (its steps' :class:`~cbm.fitting.core.progress.Progress`). The thread hands back what
        came of it through one queue (:class:`~cbm.viewer.ui.state.Finished`): the window's thread
        carries out the request it returns, or says its failure, and ends the job."""
        from cbm.fitting.core.progress import listen

        state = self.state
        if state.fitting is not None:
            state.error(f"still {state.fitting.title}; wait for it to end")
            return
        state.fitting = job

        def report(label: str, done: int, total: int) -> None:
            job.stage, job.fraction = label, done / max(total, 1)

        def run() -> None:
            try:
                with listen(report):
                    self._from_fit.put(st.Finished(job, request=work()))
            except (CbmError, OSError, MemoryError) as exc:
                self._from_fit.put(st.Finished(job, error=f"{job.title} failed: {exc}"))
            except BaseException as exc:  # a bug of ours: said, and the window goes on
                self._from_fit.put(st.Finished(job, error=f"{job.title} failed: {type(exc).__name__}: {exc}"))
                raise

        self._fit_thread = threading.Thread(target=run, name="cbm-fit", daemon=True)
        self._fit_thread.start()

    def open_mesh(self, path: Path) -> bool:
        try:
            mesh = load_mesh(path)
        except CbmError as exc:
            self.state.error(f"kept {self.state.mesh_name}: {exc}")
            return False
        self._meshes[mesh.name] = mesh
        st.set_geometry(self.state, Geometry.FILE, mesh.name)
        self.state.info(f"opened {path} ({len(mesh.faces)} triangles)")
        return True

    def mesh(self) -> Mesh:
        g = self.state.geometry
        if g is Geometry.PLANE:
            return self._plane
        if g is Geometry.FILE:
            return self._meshes[self.state.mesh_name]
        if g.value not in self._meshes:
            self._meshes[g.value] = teapot() if g is Geometry.TEAPOT else sphere()
        return self._meshes[g.value]

    @property
    def extent(self) -> tuple[float, float]:
        """Half width and height of the plane (what the plane camera fits into the view)."""
        return self._plane.extent()

    # -- frames ------------------------------------------------------------------------------------

    def _framebuffer_view(self) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
        """(framebuffer size, view origin (GL, y up), view size) in framebuffer pixels."""
        fb = tuple(glfw.get_framebuffer_size(self._window))
        return (fb, *st.view_viewport(self.state, fb))

    def step(
        self, inputs: InputFrame | None = None, dt: float | None = None, read_window: bool = False, wait: float = 0.0
    ) -> np.ndarray | None:
        """One frame.  ``inputs``: this frame's input (default: what imgui got from glfw);
        ``dt``: seconds of animation (default: imgui's frame time); ``read_window``: return the
        window as drawn, panels included, (H, W, 3) uint8; ``wait``: block up to that long for events."""
        if wait > 0:
            glfw.wait_events_timeout(wait)
        else:
            glfw.poll_events()
        t0 = time.perf_counter()
        state = self.state
        state.window_size = tuple(glfw.get_window_size(self._window))
        if glfw.window_should_close(self._window):
            self.quit = True
        self._make_current()
        elapsed = self._take_input(inputs)
        shots = self._carry_out_requests()
        st.animate(state, min(elapsed, 0.25) if dt is None else dt)
        fb_size, origin, size = self._framebuffer_view()
        screen = self.ctx.screen
        screen.viewport = (0, 0, *fb_size)
        screen.use()
        screen.clear(0.06, 0.06, 0.07, 1.0)
        self._page(size)
        key = self.view_key(size)
        if self.options.reuse_view:
            scale = self._drag_scale()
            fbo = self.view_cache.target(key, size, scale)
            if fbo is not None:
                t = time.perf_counter()
                self._draw_view(target=fbo, origin=(0, 0), size=self.view_cache.size)
                self.ctx.finish()  # the render's own time decides the next drag frame's size
                if scale == 1.0 and self._renders:  # (the first compiles the shaders: not its time)
                    self._full_render_ms = 1000.0 * (time.perf_counter() - t)
                self._renders += 1
            self.view_cache.draw(screen, origin, size)
        else:
            self._draw_view(target=screen, origin=origin, size=size)
        if state.ic_view:
            self._draw_component_view(screen, origin, size, key)
        screen.viewport = (0, 0, *fb_size)
        screen.use()
        imgui.render()
        imgui.backends.opengl3_render_draw_data(imgui.get_draw_data())
        window_image = self.read_window() if read_window or any(s.with_panels for s in shots) else None
        for shot in shots:
            self._write_screenshot(shot, window_image if shot.with_panels else None)
        if self.options.sync_frames:
            self.ctx.finish()
        glfw.swap_buffers(self._window)
        seconds = time.perf_counter() - t0
        if self.options.sync_frames:  # scripted runs: every frame's time, for the fps report
            self.times.seconds.append(seconds)
        state.stats.add(seconds)
        return window_image if read_window else None

    def _take_input(self, inputs: InputFrame | None) -> float:
        """The frame's input and panels: ``inputs`` in one imgui frame, or (None) every event imgui
        has queued, in as many imgui frames as its key changes need (each frame's panels drawn,
        only the last one's rendered), so that typing keeps up however long the view takes to
        render. Returns the seconds imgui's frames spanned."""
        state, elapsed = self.state, 0.0
        for k in range(1 if inputs is not None else MAX_INPUT_PASSES):
            if k:
                imgui.end_frame()
            imgui.backends.opengl3_new_frame()
            imgui.backends.glfw_new_frame()
            new_frame_one_key_change()
            elapsed += imgui.get_io().delta_time
            handle_input(state, read_imgui_input() if inputs is None else inputs, state.view_rect, self.extent)
            panels.draw_ui(state)
            if not input_queued():
                break
        return elapsed

    def _draw_view(
        self,
        target: moderngl.Framebuffer | None,
        origin: tuple[int, int],
        size: tuple[int, int],
        background: tuple[float, float, float] | None = None,
    ) -> np.ndarray | None:
        """The model in the view: into ``target`` at ``origin``, or offscreen (returned) for None;
        ``background`` replaces the view's where no model is drawn."""
        state = self.state
        lights = state.scene_lights()
        view = state.view() if background is None else dataclasses.replace(state.view(), background=background)
        try:
            self.renderer.set_mesh(self.mesh())
            camera = state.camera(self.extent)
            if target is None:
                return self.renderer.render(lights, view, camera, size, Output.UINT8)
            self.renderer.draw(lights, view, camera, size, Output.UINT8, target=target, origin=origin)
        except CbmError as exc:  # e.g. a mode the model cannot show: say so, show what it can
            self.view_cache.forget()
            state.error(str(exc))
            state.mode, state.component = state.available_modes()[0], None
        return None

    def _drag_scale(self) -> float:
        """1, or less while a light or the camera is dragged and a full render took longer than
        DRAG_BUDGET_MS: the share of the view's width and height to render so that it fits."""
        state = self.state
        dragging = state.drag is not None or state.pad_grab is not None
        if not dragging or self._full_render_ms <= DRAG_BUDGET_MS:
            return 1.0
        return max(0.25, math.sqrt(DRAG_BUDGET_MS / self._full_render_ms))

    def view_key(self, size: tuple[int, int]) -> tuple:
        """Everything the rendered view depends on: the view's settings, lights, camera, geometry
        and mesh, model and size (a frame with the same key looks the same)."""
        state = self.state
        return (
            repr(state.view()),
            repr(state.scene_lights()),
            repr(state.camera(self.extent)),
            state.geometry,
            state.mesh_name,
            id(self.mesh()),
            id(state.model),
            self.renderer.detail_key,
            size,
        )

    def _page(self, size: tuple[int, int]) -> None:
        """A big model's finer tiles where the plane is zoomed (viewer/paging.py): the region read
        is drawn once uploaded; the coarse level while it loads and once the view leaves it."""
        pager, state = self._pager, self.state
        if pager is None:
            return
        if pager.error:
            state.error(pager.error)
            pager.error = None
        if state.geometry is not Geometry.PLANE:
            self.renderer.set_detail(None)
            return
        window = view_window(self.extent, state.zoom, state.pan, size)
        uv = visible_uv(self.extent, window)
        want = wanted_detail(pager.full, pager.coarse_level, pager.textures, pager.budget, self.extent, window, size)
        current = self.renderer.detail_key
        done = pager.poll()
        if done is not None and done[0].covers(uv) and want is not None and done[0].level <= want.level:
            self.renderer.set_detail(done[1], done[0].uv_transform(), key=done[0])
            current = done[0]
        if current is not None and (want is None or not current.covers(uv)):
            self.renderer.set_detail(None)  # the coarse level, until the region the view needs is read
            current = None
        if want is not None and (current is None or current.level > want.level):
            pager.request(want)  # (a coarser region that covers the view stays until then)

    def _draw_component_view(
        self, screen: moderngl.Framebuffer, origin: tuple[int, int], size: tuple[int, int], view_key: tuple
    ) -> None:
        """The IC view over the view rectangle (see :class:`ComponentOverlay`); ``view_key``: this
        frame's :meth:`view_key`."""
        state = self.state
        key = (state.ic_view, *view_key)

        try:
            self.components.update(key, size, lambda: self.view_and_coverage(size), state.ic_view - 1)
        except CbmError as exc:  # a grey or flat view has fewer components: say so, show the render
            state.error(f"IC view off: {exc}")
            state.ic_view = 0
            return
        self.components.draw(screen, origin, size)

    def _make_current(self) -> None:
        glfw.make_context_current(self._window)
        imgui.set_current_context(self._imgui)

    def view_and_coverage(self, size: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The view (H, W, 3) uint8 and where the model covers it (H, W) bool: the pixels that stay
        the same when the background changes (drawn twice)."""
        self._make_current()
        size = self._framebuffer_view()[2] if size is None else size
        image = self._draw_view(None, (0, 0), size)
        other = self._draw_view(None, (0, 0), size, background=(1.0, 0.0, 1.0))
        if image is None or other is None:
            raise CbmError(self.state.message.text if self.state.message else "nothing to render")
        return image, np.all(image == other, axis=-1)

    def render_native(self) -> np.ndarray:
        """The view at the model's own resolution, (H, W, 3) uint8 for an H x W model: on the plane
        at zoom 1 and no pan (one texel a pixel), on a mesh a frame of the model's size."""
        self._make_current()
        h, w = self.state.model.shape
        state = self.state
        saved = state.zoom, state.pan
        state.zoom, state.pan = 1.0, (0.0, 0.0)
        try:
            image = self._draw_view(None, (0, 0), (w, h))
        finally:
            state.zoom, state.pan = saved
        if image is None:
            raise CbmError(state.message.text if state.message else "nothing to render")
        return image

    def render_view(self) -> np.ndarray:
        """The view as it is now, without panels or overlays: (H, W, 3) uint8 at the view's size."""
        self._make_current()
        _, _, size = self._framebuffer_view()
        image = self._draw_view(None, (0, 0), size)
        if image is None:
            raise CbmError(self.state.message.text if self.state.message else "nothing to render")
        return image

    def read_window(self) -> np.ndarray:
        """The window's framebuffer as drawn so far this frame (panels included), (H, W, 3) uint8,
        row 0 at the top.  Copied through an offscreen framebuffer: moderngl's read of the default
        framebuffer selects a colour attachment, which GL refuses there."""
        fb_size = tuple(glfw.get_framebuffer_size(self._window))
        if self._readback is None or self._readback.size != fb_size:
            if self._readback is not None:
                self._readback.color_attachments[0].release()
                self._readback.release()
            self._readback = self.ctx.framebuffer([self.ctx.renderbuffer(fb_size, 4)])
        self.ctx.copy_framebuffer(self._readback, self.ctx.screen)
        data = self._readback.read(components=3)
        self.ctx.screen.use()
        return np.frombuffer(data, np.uint8).reshape(fb_size[1], fb_size[0], 3)[::-1].copy()

    def _carry_out_requests(self) -> list[st.Screenshot]:
        """Open what was asked for now; return the screenshots, taken once the frame is drawn."""
        shots = []
        while not self._from_fit.empty():
            st.finished(self.state, self._from_fit.get())
        requests, self.state.requests = self.state.requests, []
        for request in requests:
            if isinstance(request, st.OpenModel):
                self.open_model(request.path)
            elif isinstance(request, st.OpenMesh):
                self.open_mesh(request.path)
            elif isinstance(request, st.FitCapture):
                self.fit_capture(request.question, request.replace)
            elif isinstance(request, st.FitQuestion):
                self.state.ask(request)
            elif isinstance(request, st.Screenshot):
                shots.append(request)
            elif isinstance(request, st.Quit):
                self.quit = True
        return shots

    def _write_screenshot(self, shot: st.Screenshot, window_image: np.ndarray | None) -> None:
        path = shot.path or st.screenshot_path(self.state, shot.with_panels, shot.native)
        try:
            image = window_image if shot.with_panels else self.render_native() if shot.native else self.render_view()
            write_png(path, image)
        except (CbmError, OSError) as exc:
            self.state.error(f"screenshot not written: {exc}")
            return
        self.state.last_screenshot = Path(path)
        self.state.info(f"wrote {path} ({image.shape[1]}x{image.shape[0]})")

    # -- life --------------------------------------------------------------------------------------

    @property
    def window(self):
        """The glfw window (tests move its cursor: ``glfw.set_cursor_pos(app.window, x, y)``)."""
        return self._window

    def should_close(self) -> bool:
        return self.quit or bool(self._window and glfw.window_should_close(self._window))

    def idle(self) -> bool:
        """Nothing moves: no animated light, no drag (the loop may then wait for events)."""
        s = self.state
        moving = not s.paused and any(l.animate and l.enabled for l in s.lights)
        return not moving and s.drag is None and s.dialog is None and s.fitting is None

    def close(self) -> None:
        """Free everything (safe to call twice)."""
        if self._window is not None:
            glfw.make_context_current(self._window)
        if self._imgui is not None:
            imgui.set_current_context(self._imgui)
            imgui.backends.opengl3_shutdown()
            imgui.backends.glfw_shutdown()
            imgui.destroy_context(self._imgui)
            self._imgui = None
        if getattr(self, "renderer", None) is not None:
            if self._readback is not None:
                self._readback.color_attachments[0].release()
                self._readback.release()
                self._readback = None
            self.renderer.release()
            self.renderer = None
        if getattr(self, "components", None) is not None:
            self.components.release()
            self.components = None
        if getattr(self, "view_cache", None) is not None:
            self.view_cache.release()
            self.view_cache = None
        if getattr(self, "painter", None) is not None:
            self.painter.release()
            self.painter = None
        if getattr(self, "ctx", None) is not None:
            self.ctx.release()
            self.ctx = None
        if self._window is not None:
            glfw.destroy_window(self._window)
            self._window = None
            App._windows_open -= 1
        if App._windows_open == 0:
            glfw.terminate()

    def __enter__(self) -> App:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScriptResult:
    frames: int
    fps: float
    first_frame_ms: float
    view_size: tuple[int, int]
    window_size: tuple[int, int]
    gl_renderer: str
    screenshot: Path | None
    mode: str  # the view mode shown (the default resolves per model)


def _photo_folder(path: Path) -> bool:
    """A folder of photos and nothing that makes it a capture or a model (no .lp, capture.json or
    info.json): fitted with its lights from the spheres in the photos."""
    from cbm.fitting.capture.files import photo_files

    if not path.is_dir() or is_capture(path) or (path / "info.json").is_file():
        return False
    try:
        return bool(photo_files(path))
    except CbmError:
        return False


def _what_it_holds(model: Path) -> str:
    """The models a model file holds, in words ("PTM, CBM, HSH"), or that it holds none cbm reads."""
    from cbm.fitting.formats.exr.modelfile import held_models

    try:
        return ", ".join(m.upper() for m in held_models(model))
    except CbmError as exc:
        return f"no model cbm reads ({exc})"


#: a drag's frames render at a reduced size when a full render takes longer than this (ms)
DRAG_BUDGET_MS = 30.0


def run_scripted(
    options: AppOptions,
    frames: int,
    screenshot: Path | None = None,
    with_panels: bool = False,
    on_frame: Callable[[App, int], None] | None = None,
) -> ScriptResult:
    """Draw ``frames`` frames (animated time advancing 1/30 s each), write ``screenshot`` of the
    last one (the view, or with its panels the whole window), and report the frame rate."""
    if frames < 1:
        raise CbmError(f"--frames {frames}: need at least one frame")
    options = dataclasses.replace(options, vsync=False, sync_frames=True, reuse_view=False)
    with App(options) as app:
        image = None
        for k in range(frames):
            if on_frame is not None:
                on_frame(app, k)
            last = k == frames - 1
            image = app.step(dt=SCRIPT_DT, read_window=last and screenshot is not None and with_panels)
        if screenshot is not None:
            write_png(screenshot, image if with_panels else app.render_view())
        _, _, view = app._framebuffer_view()
        return ScriptResult(
            frames,
            app.times.fps(),
            1000.0 * app.times.seconds[0],
            view,
            app.state.window_size,
            app.state.gl_renderer,
            screenshot,
            app.state.mode.value,
        )


@dataclass(frozen=True)
class DragBench:
    """Milliseconds from each input of a light drag to its frame on screen (handled, rendered,
    drawn, swapped; the GPU waited for), and the size the frames were rendered at."""

    frame_ms: tuple[float, ...]
    render_sizes: tuple[tuple[int, int], ...]
    window_size: tuple[int, int]
    view_size: tuple[int, int]
    gl_renderer: str


def run_drag_bench(options: AppOptions, steps: int = 60) -> DragBench:
    """Drag the selected light with Shift across the view in ``steps`` frames, as a user would, the
    window working as it does interactively (the view kept, drag frames shrunk past the budget)."""
    from cbm.viewer.ui.input import drag_frames

    if steps < 2:
        raise CbmError(f"--bench-drag {steps}: need at least two frames")
    options = dataclasses.replace(options, vsync=False, sync_frames=True, reuse_view=True)
    with App(options) as app:
        for _ in range(3):  # shaders compiled, then full renders timed
            app.view_cache.forget()
            app.step(dt=0.0)
        rect = app.state.view_rect
        cx, cy = rect.centre
        frames = drag_frames((cx - 0.8 * rect.radius, cy), (cx + 0.8 * rect.radius, cy), steps=steps, shift=True)
        times, sizes = [], []
        for f in frames:
            t = time.perf_counter()
            app.step(f, dt=0.0)
            times.append(1000.0 * (time.perf_counter() - t))
            sizes.append(app.view_cache.size)
        return DragBench(
            tuple(times), tuple(sizes), app.state.window_size, app._framebuffer_view()[2], app.state.gl_renderer
        )


def run(options: AppOptions) -> None:
    """The interactive loop, until the window closes (or Ctrl+Q)."""
    options = dataclasses.replace(options, ini_file=options.ini_file or default_ini_file())
    with App(options) as app:
        while not app.should_close():
            app.step(wait=IDLE_WAIT if app.idle() else 0.0)
