"""The interactive viewer, driven headlessly: one app window (glfw NULL platform + EGL without a
display) shared by the module, input simulated through ``InputFrame``s and imgui's event queue.

The app owns its window's GL context; these tests make no other context (comparisons with the
headless renderer run on the app's).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path

import moderngl
import numpy as np
import pytest

from cbm.fitting.core.images import read_image, write_exr_rgb
from cbm.fitting.formats.exr.modelfile import read_model
from cbm.fitting.models.views import Mode
from cbm.viewer import app as viewer_app
from cbm.viewer.app import App, AppOptions, resolve_platform, sample_model_file
from cbm.viewer.choices import Platform
from cbm.viewer.headless import render_image
from cbm.viewer.ui import state as st
from cbm.viewer.ui.input import Action, InputFrame, drag_frames, handle_input
from cbm.viewer.ui.state import Geometry, Level, ViewerState, ViewRect

#: a small window, so that frames stay cheap on llvmpipe; the view is right of the 340 px sidebar
WINDOW = (720, 420)
#: 8-bit levels two renders of the same frame may differ by (the same program on the same context
#: should agree exactly; one level leaves room for a driver that rounds differently per draw)
SAME_FRAME_TOL = 1
#: the view drawn into the window's framebuffer against the same view drawn offscreen: with nearest
#: texels, a texel edge that falls on a pixel centre may round to either texel (the two targets take
#: different rasterisation paths: another x offset, a y-inverted EGL surface), so a few rows and
#: columns of pixels may differ entirely
OFFSET_MAX_OFF = 0.02


def same_picture(a: np.ndarray, b: np.ndarray) -> bool:
    """All but OFFSET_MAX_OFF of the pixels within SAME_FRAME_TOL."""
    off = np.abs(a.astype(int) - b).max(axis=-1) > SAME_FRAME_TOL
    return off.mean() <= OFFSET_MAX_OFF


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    folder = tmp_path_factory.mktemp("viewer")
    # a context the session made before (conftest's gl_ctx) must be current again afterwards
    previous = moderngl._store.default_context
    cwd = os.getcwd()
    os.chdir(folder)  # anything written into the working folder (imgui.ini) would land here
    try:
        with App(AppOptions(size=WINDOW, vsync=False, screenshot_dir=folder)) as a:
            a.step(dt=0.0)
            yield a
    finally:
        os.chdir(cwd)
        if previous is not None and not isinstance(previous.mglo, moderngl.InvalidObject):
            previous.__enter__()
    assert not (folder / "imgui.ini").exists(), "imgui wrote imgui.ini into the working folder"


@pytest.fixture(autouse=True)
def fresh(request):
    """Each test starts from the default view, one light, the sample model, no message; GL clean."""
    if "app" not in request.fixturenames:
        yield
        return
    a: App = request.getfixturevalue("app")
    s = a.state
    st.reset_view(s)
    st.reset_lights(s)
    st.set_geometry(s, Geometry.PLANE)
    s.mode, s.component, s.message, s.show_panels, s.show_help = Mode.CBM, None, None, True, False
    s.ic_view = 0
    s.drag_target, s.drag, s.paused, s.requests = st.DragTarget.CAMERA, None, False, []
    assert a.ctx.error == "GL_NO_ERROR"
    yield
    assert a.ctx.error == "GL_NO_ERROR", f"{request.node.name} left a GL error"


def view_rect(a: App) -> ViewRect:
    return a.state.view_rect


def centre(a: App) -> tuple[float, float]:
    return view_rect(a).centre


def run_frames(a: App, frames) -> None:
    for f in frames:
        a.step(inputs=f, dt=0.0)


def settle(a: App, seconds: float = 120.0) -> None:
    """Frames until the work on a capture in the background (reading it, fitting it) is over and
    what came of it is shown."""
    t0 = time.monotonic()
    a.step(dt=0.0)
    while a.state.fitting is not None and time.monotonic() - t0 < seconds:
        a.step(dt=0.0)
    a.step(dt=0.0)


def click(a: App, widget: str) -> None:
    """A click on what the panels drew as ``widget`` (``state.widgets``), as a user makes one: the
    pointer moved there, the button pressed, then let go."""
    import glfw
    from imgui_bundle import imgui

    x0, y0, x1, y1 = a.state.widgets[widget]
    glfw.set_cursor_pos(a.window, (x0 + x1) / 2, (y0 + y1) / 2)
    a.step(dt=0.0)
    imgui.get_io().add_mouse_button_event(0, True)
    a.step(dt=0.0)
    imgui.get_io().add_mouse_button_event(0, False)
    a.step(dt=0.0)


def press(a: App, key) -> None:
    """A key (an ``imgui.Key``) pressed and let go, through imgui's event queue."""
    from imgui_bundle import imgui

    imgui.get_io().add_key_event(key, True)
    a.step(dt=0.0)
    imgui.get_io().add_key_event(key, False)
    a.step(dt=0.0)


def fitted_capture(make_capture, hemisphere_lights, models: tuple[str, ...]) -> tuple[Path, Path]:
    """A capture of 20 photos (its .lp, ``lights.lp``) and its model file beside it, ``lights.exr``,
    fitted with ``models``: (the .lp, the model file)."""
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.jobs.pipeline import FitOptions, fit_capture

    rng = np.random.default_rng(7)
    lp = make_capture([rng.integers(20, 230, (16, 24, 3), dtype=np.uint8) for _ in range(20)], hemisphere_lights(20))
    model, _ = fit_capture(load_capture(lp, progress=False), FitOptions(models=models, progress=False))
    write_model(lp.with_suffix(".exr"), model)
    return lp, lp.with_suffix(".exr").resolve()


# --------------------------------------------------------------------------------------------------
# no window needed


def test_sample_model_is_bundled_and_small():
    with sample_model_file() as path:
        assert path.stat().st_size < 3_200_000
        model = read_model(path)
    assert set(model.models) == {"ptm", "cbm"}
    assert len(model.meta["lights"]) >= 20


def test_platform_follows_the_display():
    assert resolve_platform(Platform.AUTO, {}) is Platform.NULL
    assert resolve_platform(Platform.AUTO, {"DISPLAY": ":99"}) is Platform.AUTO
    assert resolve_platform(Platform.AUTO, {"WAYLAND_DISPLAY": "wayland-0"}) is Platform.AUTO
    assert resolve_platform(Platform.X11, {}) is Platform.X11


def test_light_state_round_trips_directions():
    light = st.LightState()
    for d in [(0.5, 0.5, 0.707), (-0.3, 0.1, 0.9), (0.0, -1.0, 0.2), (0.2, 0.3, -0.5)]:
        light.set_direction(d)
        np.testing.assert_allclose(light.direction, np.asarray(d) / np.linalg.norm(d), atol=1e-12)
    np.testing.assert_allclose(st.LightState().direction, (0.5, 0.5, math.sqrt(0.5)), atol=1e-12)


def test_lights_add_remove_and_limit():
    s = ViewerState()
    while st.add_light(s):
        pass
    assert len(s.lights) == 16 and s.selected == 15 and s.message.level is Level.ERROR
    assert st.remove_light(s, 3) and len(s.lights) == 15 and s.selected == 14
    while st.remove_light(s):
        pass
    assert len(s.lights) == 1  # the last light stays


def test_space_always_does_something_visible():
    """Space with no orbiting light used to tick "pause" only: it now starts the selected light."""
    s = ViewerState()
    s.lights = st.spread_lights(2)
    s.selected = 1
    assert not any(light.animate for light in s.lights)
    handle_input(s, InputFrame(actions=(Action.PAUSE,)), s.view_rect, (1.0, 1.0))
    assert [light.animate for light in s.lights] == [False, True] and not s.paused
    before = s.lights[1].direction.copy()
    st.animate(s, 0.5)
    assert not np.allclose(s.lights[1].direction, before)  # it moved
    handle_input(s, InputFrame(actions=(Action.PAUSE,)), s.view_rect, (1.0, 1.0))
    assert s.paused
    before = s.lights[1].direction.copy()
    st.animate(s, 0.5)
    np.testing.assert_allclose(s.lights[1].direction, before)  # paused: it stays
    handle_input(s, InputFrame(actions=(Action.PAUSE,)), s.view_rect, (1.0, 1.0))
    assert not s.paused


def test_clicking_a_lights_dot_on_the_pad_selects_it_without_moving_it():
    """A press on a light's dot selects it and grabs it where it is (it does not jump to the
    pointer); it then follows the pointer by as much as it moves."""
    s = ViewerState()
    s.lights = st.spread_lights(2)
    s.selected = 0
    centre, radius = (120.0, 140.0), 80.0
    before = s.lights[1].direction.copy()
    dot = st.pad_point(before, centre, radius)
    press = (dot[0] + 4.0, dot[1] - 3.0)  # near the dot, not on its centre
    st.pad_press(s, press, centre, radius)
    st.pad_drag(s, press, centre, radius)  # held still
    assert s.selected == 1
    np.testing.assert_array_equal(s.lights[1].direction, before)
    st.pad_drag(s, (press[0] + 10.0, press[1]), centre, radius)
    np.testing.assert_allclose(
        s.lights[1].direction, st.disk_direction((dot[0] + 10.0, dot[1]), centre, radius), atol=1e-9
    )
    # a press away from every dot points the selected light there at once
    st.pad_press(s, (centre[0], centre[1] - 40.0), centre, radius)
    np.testing.assert_allclose(
        s.lights[1].direction, st.disk_direction((centre[0], centre[1] - 40.0), centre, radius), atol=1e-9
    )


def test_a_small_window_keeps_a_usable_view(app):
    """The panel takes at most 45% of the window's width, so a 520 x 400 window keeps most of it
    for the view (and the panel can still be dragged narrower or wider)."""
    import glfw

    assert ViewerState(window_size=(520, 400)).view_rect.w >= 0.55 * 520
    width = app.state.sidebar_width
    try:
        glfw.set_window_size(app._window, 520, 400)
        app.step(dt=0.0)
        view = app.step(dt=0.0, read_window=True)
        assert view.shape[1] == 520 and app.render_view().shape[1] >= 0.55 * 520
    finally:
        glfw.set_window_size(app._window, *WINDOW)
        app.state.sidebar_width = width
        app.step(dt=0.0)


def test_on_a_mesh_the_drag_the_pad_and_the_readout_share_the_views_frame():
    """On meshes Shift+drag, the pad and the readout share one frame, the view's: a drag to the
    view's right edge reads az 0 and a low elevation, and puts the pad's dot at its right edge."""
    s = ViewerState(window_size=(800, 600))
    st.set_geometry(s, Geometry.TEAPOT)
    s.orbit = dataclasses.replace(s.orbit, azimuth=70.0, elevation=25.0)  # turned away from the object's axes
    rect = s.view_rect
    cx, cy = rect.centre
    for f in drag_frames((cx, cy), (cx + rect.radius * 0.98, cy), shift=True):
        handle_input(s, f, rect, (1.0, 1.0))
    light = s.lights[0]
    az, el = light.azimuth, light.elevation
    assert (az < 1.0 or az > 359.0) and el < 15.0, (az, el)  # the readout: from the view's right
    centre, radius = (100.0, 100.0), 80.0
    x, y = st.pad_point(light.direction, centre, radius)
    assert x > centre[0] + 0.9 * radius and abs(y - centre[1]) < 1.0  # the pad: at its right edge
    world = st.world_direction(s, light)  # the renderer's, in the object's frame
    assert not np.allclose(world, light.direction)
    np.testing.assert_allclose(s.scene_lights()[0].direction, world, atol=1e-9)
    st.set_light_xy(light, 0.6, -0.0)  # typed x / y, in the same frame
    np.testing.assert_allclose(light.direction, (0.6, 0.0, 0.8), atol=1e-9)
    st.set_light_xy(light, 3.0, 4.0)  # beyond the rim: on it
    np.testing.assert_allclose(light.direction, (0.6, 0.8, 0.0), atol=1e-9)


def test_drag_in_the_view_points_the_selected_light():
    s = ViewerState(window_size=(800, 600))
    rect = s.view_rect
    cx, cy = rect.centre
    for f in drag_frames((cx, cy), (cx + rect.radius * 0.6, cy), shift=True):
        handle_input(s, f, rect, (1.0, 1.0))
    np.testing.assert_allclose(s.lights[0].direction, (0.6, 0.0, 0.8), atol=1e-9)
    assert s.drag is None


# --------------------------------------------------------------------------------------------------
# the app


def test_opens_the_sample_and_draws_panels(app):
    window = app.step(dt=0.0, read_window=True)
    view = app.render_view()
    h, w = WINDOW[1], WINDOW[0]
    assert window.shape == (h, w, 3)
    x0, bar = w - view.shape[1], round(st.STATUS_BAR)
    assert view.shape[0] == h - bar and x0 == round(app.state.view_rect.x)
    # the view part of the window is the view (no overlay in plain CBM mode), the status bar under it
    assert same_picture(window[: h - bar, x0:], view)
    assert view.std() > 5.0  # the model is there, not a cleared screen
    panel = window[:, :x0]
    assert len(np.unique(panel.reshape(-1, 3), axis=0)) > 20  # text and widgets, not a blank panel
    # without panels the view fills the window's width, and the panel region shows the model instead
    app.state.show_panels = False
    bare = app.step(dt=0.0, read_window=True)
    assert same_picture(bare[: h - bar], app.render_view())
    assert np.abs(bare[: h - bar, :x0].astype(int) - panel[: h - bar]).mean() > 10.0
    app.state.show_panels = True


def test_an_unchanged_view_is_drawn_from_the_cache_without_rendering(app, monkeypatch):
    """A frame whose view is unchanged (typing, hovering, the panels) draws the last render instead
    of rendering the whole model again, so typed characters never wait on a render; any change of
    the view renders it again."""
    calls = []
    draw = app.renderer.draw
    monkeypatch.setattr(app.renderer, "draw", lambda *a, **k: calls.append(1) or draw(*a, **k))
    first = app.step(dt=0.0, read_window=True)
    n = len(calls)
    again = app.step(dt=0.0, read_window=True)
    assert len(calls) == n and same_picture(again, first)  # nothing changed: no render, same picture
    app.state.lights[0].azimuth += 30.0
    moved = app.step(dt=0.0, read_window=True)
    assert len(calls) == n + 1 and not same_picture(moved, first)  # a changed light renders again
    x0, h = round(app.state.view_rect.x), round(app.state.view_rect.h)
    assert same_picture(moved[:h, x0:], app.render_view())  # and what is shown is the render
    app.state.lights[0].azimuth -= 30.0


def test_a_drag_renders_smaller_frames_past_its_budget_then_refines(app, monkeypatch):
    """While a light is dragged and a full render takes longer than the budget, the view
    is rendered at a reduced size (drawn stretched); when the drag ends it is rendered in full."""
    monkeypatch.setattr(viewer_app, "DRAG_BUDGET_MS", 1e-3)  # every render is "too slow"
    app.view_cache.forget()
    app.step(dt=0.0)
    app.view_cache.forget()
    app.step(dt=0.0)  # a timed full render
    full = app.view_cache.size
    rect = app.state.view_rect
    cx, cy = rect.centre
    frames = drag_frames((cx, cy), (cx + 0.5 * rect.radius, cy), steps=4, shift=True)
    sizes = []
    for f in frames:
        app.step(f, dt=0.0)
        sizes.append(app.view_cache.size)
    assert all(w < full[0] and h < full[1] for w, h in sizes[1:-1])  # while dragging: smaller
    app.step(dt=0.0)
    assert app.view_cache.size == full  # refined once it ends


def test_messages_go_to_the_status_bar_and_move_no_control(app):
    """Messages show in the fixed bar under the view, never at the top of the panel, where they
    pushed every control down (a click meant for the Open field collapsed a section): the panel is
    the same picture with or without one."""
    h = WINDOW[1]
    bar = round(st.STATUS_BAR)
    app.state.message = None
    app.step(dt=0.0)
    before = app.step(dt=0.0, read_window=True)
    x0 = round(app.state.view_rect.x)
    app.state.error("kept sample.exr: /no/such/file.exr: file not found")
    after = app.step(dt=0.0, read_window=True)
    np.testing.assert_array_equal(after[:, : x0 - 8], before[:, : x0 - 8])  # the panel did not move
    changed = np.abs(after.astype(int) - before).sum(axis=-1) > 30
    rows = np.nonzero(changed[:, x0:].any(axis=1))[0]
    assert rows.size and rows.min() >= h - bar  # the message is in the bar, under the view
    app.state.message = None


def test_split_shows_ptm_left_and_cbm_right(app):
    run_frames(app, [InputFrame(actions=(Mode.SPLIT, Action.ADD_LIGHT))])
    s = app.state
    assert s.mode is Mode.SPLIT and len(s.lights) == 2
    s.split = 0.4
    s.lights[1].colour = (1.0, 0.7, 0.4)
    app.step(dt=0.0)
    view = app.render_view().astype(int)
    h, w = view.shape[:2]
    camera = s.camera(app.extent)
    expected = {
        m: render_image(s.model, m, s.scene_lights(), size=(w, h), camera=camera, filter=s.filter, ctx=app.ctx).astype(
            int
        )
        for m in ("ptm", "cbm")
    }
    x = round(0.4 * w)
    half = int(math.ceil(s.view().divider_px / 2.0)) + 1  # the divider line, whole pixels either side
    left, right = view[:, : x - half], view[:, x + half :]
    assert np.abs(left - expected["ptm"][:, : x - half]).max() <= SAME_FRAME_TOL
    assert np.abs(right - expected["cbm"][:, x + half :]).max() <= SAME_FRAME_TOL
    # and the two models really differ there, so the halves are not interchangeable
    assert np.abs(left - expected["cbm"][:, : x - half]).mean() > 1.0
    assert (view[h // 2, x - 1 : x + 1] == 255).all()  # the white divider (drawn on the plane)


def test_dragging_a_light_changes_the_picture(app):
    before = app.render_view()
    cx, cy = centre(app)
    r = view_rect(app).radius
    run_frames(app, drag_frames((cx, cy), (cx - 0.7 * r, cy + 0.3 * r), shift=True))
    d = app.state.lights[0].direction
    np.testing.assert_allclose(d[:2], (-0.7, -0.3), atol=0.02)
    after = app.render_view()
    assert np.abs(after.astype(int) - before).mean() > 3.0
    # light-drag mode: a plain drag moves the light too
    run_frames(app, [InputFrame(actions=(Action.LIGHT_DRAG,))])
    run_frames(app, drag_frames((cx, cy), (cx + 0.5 * r, cy - 0.5 * r)))
    np.testing.assert_allclose(app.state.lights[0].direction[:2], (0.5, 0.5), atol=0.02)
    assert app.state.pan == (0.0, 0.0)  # the camera stayed


def test_camera_drag_pans_and_wheel_zooms_the_plane(app):
    cx, cy = centre(app)
    run_frames(app, drag_frames((cx, cy), (cx + 40, cy)))
    assert app.state.pan[0] < 0 and app.state.pan[1] == pytest.approx(0.0)
    run_frames(app, [InputFrame(mouse=(cx, cy), wheel=2.0)])
    assert app.state.zoom == pytest.approx(1.15**2)
    run_frames(
        app,
        [
            InputFrame(mouse=(cx, cy), pressed=True, down=True, double_clicked=True),
            InputFrame(mouse=(cx, cy), released=True),
        ],
    )
    assert app.state.zoom == 1.0 and app.state.pan == (0.0, 0.0)


def test_divider_follows_the_mouse(app):
    run_frames(app, [InputFrame(actions=(Mode.SPLIT,))])
    rect = view_rect(app)
    x = rect.divider_x(0.5)
    run_frames(app, drag_frames((x, rect.y + 100), (x + 0.25 * rect.w, rect.y + 120)))
    assert app.state.split == pytest.approx(0.75, abs=0.01)


def test_animated_second_light_moves(app):
    run_frames(app, [InputFrame(actions=(Action.ADD_LIGHT,))])
    first, second = app.state.lights
    second.animate, second.speed = True, 90.0
    az0, az1 = first.azimuth, second.azimuth
    before = app.render_view()
    app.step(dt=0.5)
    assert second.azimuth == pytest.approx((az1 + 45.0) % 360.0)
    assert first.azimuth == az0
    assert np.abs(app.render_view().astype(int) - before).mean() > 1.0
    app.state.paused = True
    app.step(dt=0.5)
    assert second.azimuth == pytest.approx((az1 + 45.0) % 360.0)


def test_keys_from_imgui_events(app):
    from imgui_bundle import imgui

    io = imgui.get_io()
    for key, expect in ((imgui.Key._3, Mode.SPLIT), (imgui.Key._2, Mode.PTM), (imgui.Key._4, Mode.DIFF)):
        io.add_key_event(key, True)
        app.step(dt=0.0)
        io.add_key_event(key, False)
        app.step(dt=0.0)
        assert app.state.mode is expect
    without = app.step(dt=0.0, read_window=True)
    io.add_key_event(imgui.Key.h, True)
    app.step(dt=0.0)
    io.add_key_event(imgui.Key.h, False)
    app.step(dt=0.0)
    assert app.state.show_help
    with_help = app.step(dt=0.0, read_window=True)
    h, w = with_help.shape[:2]
    middle = (slice(h // 3, 2 * h // 3), slice(w // 3, 2 * w // 3))
    assert np.abs(with_help[middle].astype(int) - without[middle]).mean() > 5.0  # the help window
    run_frames(app, [InputFrame(actions=(Action.CLOSE,))])
    assert not app.state.show_help


def test_plus_typed_with_shift_brightens_as_equals_and_the_keypad_do(app):
    """+ is Shift+= on most keyboards: with Shift held the = key raises the exposure a quarter stop,
    as = alone and the keypad's + do."""
    from imgui_bundle import imgui

    io, s = imgui.get_io(), app.state
    for key, shift in ((imgui.Key.equal, True), (imgui.Key.equal, False), (imgui.Key.keypad_add, True)):
        before = s.exposure_stops
        if shift:
            io.add_key_event(imgui.Key.mod_shift, True)
        io.add_key_event(key, True)
        io.add_input_character(ord("+" if shift or key is imgui.Key.keypad_add else "="))
        io.add_key_event(key, False)
        io.add_key_event(imgui.Key.mod_shift, False)
        app.step(dt=0.0)
        assert s.exposure_stops == before + 0.25, (key, shift)


def test_shift_drag_through_glfw_and_imgui(app):
    """The whole input path: the window's cursor (glfw), a button and Shift (imgui's event queue),
    read back by ``read_imgui_input`` into the same handlers."""
    import glfw
    from imgui_bundle import imgui

    io = imgui.get_io()
    cx, cy = centre(app)
    r = view_rect(app).radius
    io.add_key_event(imgui.Key.mod_shift, True)
    glfw.set_cursor_pos(app.window, cx, cy)
    app.step(dt=0.0)
    io.add_mouse_button_event(0, True)
    app.step(dt=0.0)
    assert app.state.drag is not None and app.state.drag.kind is st.DragKind.LIGHT
    for k in range(1, 4):
        glfw.set_cursor_pos(app.window, cx, cy - 0.2 * k * r)
        app.step(dt=0.0)
    io.add_mouse_button_event(0, False)
    io.add_key_event(imgui.Key.mod_shift, False)
    app.step(dt=0.0)
    assert app.state.drag is None
    np.testing.assert_allclose(app.state.lights[0].direction, (0.0, 0.6, 0.8), atol=0.01)


def leave_the_path_field(app: App) -> None:
    """Esc, then a click in the view off its centre (where other tests press: no double-click)."""
    import glfw
    from imgui_bundle import imgui

    io = imgui.get_io()
    io.add_key_event(imgui.Key.escape, True)
    io.add_key_event(imgui.Key.escape, False)
    corner = view_rect(app)
    glfw.set_cursor_pos(app.window, corner.x + 20.0, corner.y + 20.0)
    io.add_mouse_button_event(0, True)
    io.add_mouse_button_event(0, False)
    for _ in range(3):
        app.step(dt=0.0)
    app.state.model_path_input = ""


def queue_typing(text: str) -> None:
    """Queue ``text`` as glfw's backend does a keyboard's: a letter or digit is its key's press, its
    character, its key's release; other characters come as characters alone."""
    from imgui_bundle import imgui

    io = imgui.get_io()
    for ch in text:
        key = getattr(imgui.Key, ch.lower() if ch.isalpha() else f"_{ch}", None) if ch.isalnum() else None
        if key is not None:
            io.add_key_event(key, True)
        io.add_input_character(ord(ch))
        if key is not None:
            io.add_key_event(key, False)


def test_a_typed_path_and_a_quick_ctrl_a_land_in_the_field_within_two_frames(app):
    """A burst queued while one frame renders, as a busy view leaves it: Ctrl held over that frame
    and let go between A's press and release, then a 38-character path typed key by key. The next
    frame takes it all: Ctrl+A selects the old path, the typed one replaces it."""
    import glfw
    from imgui_bundle import imgui

    s, io = app.state, imgui.get_io()
    app.step(dt=0.0)
    x0, y0, x1, y1 = s.widgets["model_path"]
    s.model_path_input = "old/path.exr"
    glfw.set_cursor_pos(app.window, (x0 + x1) / 2, (y0 + y1) / 2)
    app.step(dt=0.0)  # the pointer is over the field
    io.add_mouse_button_event(0, True)
    io.add_mouse_button_event(0, False)
    app.step(dt=0.0)
    typed = "/home/user/captures/coin-2024/coin.exr"
    io.add_key_event(imgui.Key.mod_ctrl, True)
    app.step(dt=0.0)
    io.add_key_event(imgui.Key.a, True)
    io.add_key_event(imgui.Key.mod_ctrl, False)
    io.add_key_event(imgui.Key.a, False)
    queue_typing(typed)
    for _ in range(2):
        app.step(dt=0.0)
    assert s.model_path_input == typed
    leave_the_path_field(app)


def test_typed_path_goes_to_the_field_never_to_hotkeys_even_in_one_burst(app):
    """A click on the Open field, Ctrl+A and a path full of hotkey letters queued at once, as a slow
    frame sees them: every character lands in the field, in order, and no hotkey fires."""
    import glfw
    from imgui_bundle import imgui

    s = app.state
    app.step(dt=0.0)
    x0, y0, x1, y1 = s.widgets["model_path"]
    s.model_path_input = "old/path.exr"
    io = imgui.get_io()
    before = (s.geometry, s.mode, s.ic_view, s.show_panels, s.component, len(s.lights))
    glfw.set_cursor_pos(app.window, (x0 + x1) / 2, (y0 + y1) / 2)
    app.step(dt=0.0)  # the pointer is over the field
    typed = "g1ic/teapot/a4.exr"  # G: geometry, 1: CBM, I: IC view, C: component, A: add light, 4: diff
    io.add_mouse_button_event(0, True)
    io.add_mouse_button_event(0, False)
    io.add_key_event(imgui.Key.mod_ctrl, True)
    io.add_key_event(imgui.Key.a, True)
    io.add_key_event(imgui.Key.a, False)
    io.add_key_event(imgui.Key.mod_ctrl, False)
    for ch in typed:
        io.add_input_character(ord(ch))
    app.step(dt=0.0)
    assert s.model_path_input == typed  # Ctrl+A selected the old path; the new one replaced it
    assert (s.geometry, s.mode, s.ic_view, s.show_panels, s.component, len(s.lights)) == before
    leave_the_path_field(app)


def test_the_panels_labels_fit_beside_their_widgets(app):
    """Widgets leave the widest label its room beside them, whatever the panel's width (imgui's
    default gave widgets 65% of it and cut the labels: "independent co...")."""
    from imgui_bundle import imgui

    from cbm.viewer.ui import panels

    app.step(dt=0.0)
    room = panels.label_room()  # the widgets leave this much: every label fits, whatever the width
    assert all(imgui.calc_text_size(label).x < room for label in panels.LABELS)
    assert room < 0.5 * st.SIDEBAR_LIMITS[0]  # and the widgets keep most of even the narrowest panel
    x0, y0, x1, y1 = app.state.widgets["model_path"]
    assert x1 <= app.state.view_rect.x  # inside the panel


@dataclasses.dataclass(frozen=True)
class Drawn:
    """A text a panel drew: the widget, the text, how wide it is drawn and how wide its room is
    (window pixels), and the window it is in."""

    widget: str
    text: str
    width: float
    room: float
    window: str
    scrolls: bool  # the window scrolls (it holds more than it shows)

    @property
    def fits(self) -> bool:
        return self.width <= self.room + 0.5


class DrawnTexts:
    """Stands in for imgui in the panels module and records each text its widgets draw: a label
    from its item's left edge to the window's right edge; a value (a number, a combo's choice)
    inside its frame; and whether its window scrolls. ``open_all``: every collapsing header is
    drawn open."""

    LABELLED = ("text", "text_disabled", "text_wrapped", "button", "small_button", "radio_button")
    LABELLED += ("checkbox", "selectable", "combo", "drag_float", "color_edit3", "input_text")
    LABELLED += ("collapsing_header", "separator_text", "tree_node")

    def __init__(self, real, open_all: bool = False) -> None:
        self.real, self.open_all, self.drawn = real, open_all, []

    def __getattr__(self, name: str):
        attr = getattr(self.real, name)
        return self._recording(name, attr) if name in self.LABELLED else attr

    def _lead(self, widget: str) -> float:
        """Pixels from a row-wide item's left edge to its text."""
        style = self.real.get_style()
        if widget in ("collapsing_header", "tree_node"):
            return self.real.get_font_size() + 2.0 * style.frame_padding.x
        return style.separator_text_padding.x if widget == "separator_text" else 0.0

    def _recording(self, widget: str, call):
        real = self.real

        def drawn(*args, **kwargs):
            if widget == "collapsing_header" and self.open_all:
                real.set_next_item_open(True, real.Cond_.always)
            window = real.internal.get_current_window()
            right = window.work_rect.max.x
            frame = real.calc_item_width()
            out = call(*args, **kwargs)
            lo, hi = real.get_item_rect_min(), real.get_item_rect_max()
            label = str(args[0]).split("##")[0]
            if widget in ("selectable", "collapsing_header", "separator_text", "tree_node"):
                end = lo.x + self._lead(widget) + real.calc_text_size(label).x
            else:
                end = hi.x if label or widget.startswith("text") else lo.x
            scrolls = window.scroll_max.y > 0.0
            self.drawn.append(Drawn(widget, label, end - lo.x, right - lo.x, window.name, scrolls))
            value = self._value(widget, args)
            if value is not None:
                pad = 2.0 * real.get_style().frame_padding.x
                room = frame - (real.get_frame_height() if widget == "combo" else 0.0)
                width = real.calc_text_size(value).x + pad
                self.drawn.append(Drawn(widget, value, width, room, window.name, scrolls))
            return out

        return drawn

    @staticmethod
    def _value(widget: str, args) -> str | None:
        if widget == "drag_float":
            return args[5] % args[1]
        if widget == "combo":
            return str(args[2][args[1]])
        return None

    def cut(self) -> list[Drawn]:
        return [d for d in self.drawn if not d.fits]


def texts_drawn(app: App, monkeypatch, open_all: bool = True) -> DrawnTexts:
    """The texts of one frame of the panels (after three to settle a new window size)."""
    from cbm.viewer.ui import panels

    for _ in range(3):
        app.step(dt=0.0)
    recorder = DrawnTexts(panels.imgui, open_all)
    monkeypatch.setattr(panels, "imgui", recorder)
    try:
        app.step(dt=0.0)
    finally:
        monkeypatch.setattr(panels, "imgui", recorder.real)
    return recorder


@pytest.fixture
def window_size(app, monkeypatch):
    """Set the window's size (restored afterwards, the headers closed as they start)."""
    import glfw

    def resize(w: int, h: int) -> None:
        glfw.set_window_size(app.window, w, h)
        app.step(dt=0.0)
        assert app.state.window_size == (w, h)

    yield resize
    glfw.set_window_size(app.window, *WINDOW)
    from cbm.viewer.ui import panels

    closed = DrawnTexts(panels.imgui)
    closed._recording = lambda widget, call: (
        (lambda *a, **k: (closed.real.set_next_item_open(bool(a[1:]), closed.real.Cond_.always), call(*a, **k))[1])
        if widget == "collapsing_header"
        else call
    )
    monkeypatch.setattr(panels, "imgui", closed)
    app.step(dt=0.0)
    monkeypatch.setattr(panels, "imgui", closed.real)
    app.step(dt=0.0)


def test_the_panel_regains_its_width_when_the_window_grows_again(app, window_size, monkeypatch):
    """A window made narrower narrows the panel; grown again, the panel is as wide as before and
    every label beside its widget fits."""
    window_size(520, 400)
    assert app.state.view_rect.x <= st.SIDEBAR_SHARE * 520
    window_size(1280, 800)
    drawn = texts_drawn(app, monkeypatch)
    assert app.state.view_rect.x == st.SIDEBAR_WIDTH
    assert drawn.cut() == []


@pytest.mark.parametrize(
    "size, geometry",
    [
        ((1280, 800), Geometry.PLANE),
        ((1280, 800), Geometry.TEAPOT),
        ((520, 400), Geometry.PLANE),
        ((360, 280), Geometry.PLANE),
    ],
)
def test_every_text_the_panels_draw_fits_its_room(app, window_size, monkeypatch, size, geometry):
    """Every label, caption, number and choice the panels draw is whole: wrapped or shortened to
    the panel's width, numbers with their units, at the default window, a small one and a tiny one."""
    from cbm.viewer.ui import panels

    s = app.state
    s.lights = st.spread_lights(2)
    s.lights[1].animate, s.lights[1].point, s.selected = True, True, 1
    st.set_mode(s, Mode.SPLIT)
    st.set_geometry(s, geometry)
    window_size(*size)
    drawn = texts_drawn(app, monkeypatch)
    assert drawn.cut() == []
    if panels.disk_pinned(s):  # the panels scroll above the disk; the disk and its caption never do
        assert not any(d.scrolls for d in drawn.drawn if d.window == "cbm view##sidebar")


def test_a_scripted_session_loses_and_misroutes_no_input(app, tmp_path, make_capture, hemisphere_lights):
    """One session through the real input path (glfw's window and cursor, imgui's event queue,
    several events per frame as a busy machine delivers them): type a path and open it with Enter,
    resize, keys, a Shift+drag, Shift+= and the geometries, Z and R, a photo and a fitted capture
    typed in, resize back. Every step does what it should, nothing else, and nothing is overwritten."""
    import shutil

    import glfw
    from imgui_bundle import imgui
    from PIL import Image

    io, s = imgui.get_io(), app.state

    def frames(n: int = 4) -> None:
        for _ in range(n):
            app.step(dt=0.0)

    def press(*keys) -> None:
        for k in keys:
            io.add_key_event(k, True)
            io.add_key_event(k, False)
        frames(2 * len(keys) + 2)

    def click(x: float, y: float) -> None:
        glfw.set_cursor_pos(app.window, x, y)
        frames(1)
        io.add_mouse_button_event(0, True)
        io.add_mouse_button_event(0, False)
        frames(2)

    def typed(path: Path, quick_ctrl: bool = False) -> None:
        """A click on the Open field, Ctrl+A (``quick_ctrl``: Ctrl let go before A), ``path`` typed
        and Enter, as a user does, then a few frames."""
        x0, y0, x1, y1 = s.widgets["model_path"]
        click((x0 + x1) / 2, (y0 + y1) / 2)
        io.add_key_event(imgui.Key.mod_ctrl, True)  # select what the field holds
        io.add_key_event(imgui.Key.a, True)
        for key in (imgui.Key.mod_ctrl, imgui.Key.a) if quick_ctrl else (imgui.Key.a, imgui.Key.mod_ctrl):
            io.add_key_event(key, False)
        for ch in str(path):
            io.add_input_character(ord(ch))
        io.add_key_event(imgui.Key.enter, True)
        io.add_key_event(imgui.Key.enter, False)
        frames(3)

    with viewer_app.sample_model_file() as sample:
        other = tmp_path / "other.exr"
        shutil.copy(sample, other)
    try:
        glfw.set_window_size(app.window, 900, 720)  # 1. a taller window: the Open field in sight
        frames()
        assert s.window_size == (900, 720)
        assert s.widgets["model_path"][3] < 720 - 0.3 * 720  # 2. a typed path: above the pinned light disk
        typed(other)
        for _ in range(len(str(other)) + 20):
            app.step(dt=0.0)
            if s.model_name == "other.exr":
                break
        assert s.model_name == "other.exr" and s.geometry is Geometry.PLANE and s.mode is Mode.CBM
        glfw.set_window_size(app.window, 640, 400)  # 3. a smaller window
        frames()
        assert s.window_size == (640, 400) and app.render_view().shape[1] == 640 - round(s.view_rect.x)
        # 4. a click in the view (away from where the drag starts, or the drag's press would make it
        # a double-click, which resets the camera instead): keys are hotkeys again
        vx, vy = view_rect(app).centre
        click(vx + 0.3 * view_rect(app).radius, vy + 0.3 * view_rect(app).radius)
        press(imgui.Key._3, imgui.Key.i)
        assert s.mode is Mode.SPLIT and s.ic_view == 1
        press(imgui.Key.i, imgui.Key.i, imgui.Key.i, imgui.Key._1)
        assert s.mode is Mode.CBM and s.ic_view == 0
        cx, cy = view_rect(app).centre  # 5. Shift+drag the light to the top of the view
        r = view_rect(app).radius
        io.add_key_event(imgui.Key.mod_shift, True)
        glfw.set_cursor_pos(app.window, cx, cy)
        frames(1)
        io.add_mouse_button_event(0, True)
        frames(1)
        for k in range(1, 4):
            glfw.set_cursor_pos(app.window, cx, cy - 0.2 * k * r)
            frames(1)
        io.add_mouse_button_event(0, False)
        io.add_key_event(imgui.Key.mod_shift, False)
        frames(2)
        np.testing.assert_allclose(s.lights[0].direction, (0.0, 0.6, 0.8), atol=0.01)
        stops = s.exposure_stops  # 6. + typed as Shift+=
        io.add_key_event(imgui.Key.mod_shift, True)
        io.add_key_event(imgui.Key.equal, True)
        io.add_input_character(ord("+"))
        io.add_key_event(imgui.Key.equal, False)
        io.add_key_event(imgui.Key.mod_shift, False)
        frames(2)
        assert s.exposure_stops == stops + 0.25
        for geometry in (Geometry.TEAPOT, Geometry.SPHERE, Geometry.PLANE):  # 7. G: the light stays set
            press(imgui.Key.g)
            assert s.geometry is geometry
            np.testing.assert_allclose(s.lights[0].direction, (0.0, 0.6, 0.8), atol=0.01)
        press(imgui.Key.z)  # 8. Z then R: what Z said goes with the zoom
        assert "1:1" in s.message.text and s.zoom != 1.0
        press(imgui.Key.r)
        assert s.zoom == 1.0 and (s.message is None or "1:1" not in s.message.text)

        photo = tmp_path / "IMG_0001.jpg"  # 9. a photo typed in: said in words, the model kept
        Image.fromarray(np.full((8, 8, 3), 90, np.uint8)).save(photo)
        typed(photo, quick_ctrl=True)
        settle(app)
        assert s.model_name == "other.exr" and s.message.level is Level.ERROR
        assert "a JPEG image, not a model" in s.message.text and "\\x" not in s.message.text
        s.message = None
        lp, model = fitted_capture(make_capture, hemisphere_lights, ("ptm", "hsh"))  # 10. a fitted capture
        before = model.read_bytes()
        typed(lp, quick_ctrl=True)
        settle(app)
        assert s.message.level is Level.QUESTION and s.fit_offer.choices()[0].label == "open it"
        vx, vy = view_rect(app).centre
        click(vx + 0.3 * view_rect(app).radius, vy + 0.3 * view_rect(app).radius)  # out of the field
        press(imgui.Key.enter)  # the default: open it
        settle(app)
        assert s.model_name == model.name and model.read_bytes() == before and s.mode is Mode.HSH
    finally:
        glfw.set_window_size(app.window, *WINDOW)  # 11. and back: the panel as wide as it was
        frames()
        s.model_path_input = ""
    assert s.window_size == WINDOW and s.view_rect.x == min(st.SIDEBAR_WIDTH, st.sidebar_limits(WINDOW[0])[1])
    with viewer_app.sample_model_file() as sample:
        assert app.open_model(sample)


def test_components_and_meshes_render(app):
    s = app.state
    run_frames(app, [InputFrame(actions=(Action.NEXT_COMPONENT,))])
    assert s.component is not None
    st.set_mode(s, Mode.PTM)
    assert s.component is None  # PTM has no direct/global... views
    st.set_mode(s, Mode.CBM)
    run_frames(app, [InputFrame(actions=(Action.NEXT_GEOMETRY,))])
    assert s.geometry is Geometry.TEAPOT
    app.step(dt=0.0)
    pot = app.render_view()
    assert pot.std() > 5.0
    cx, cy = centre(app)
    az = s.orbit.azimuth
    run_frames(app, drag_frames((cx, cy), (cx + 50, cy)))
    assert s.orbit.azimuth == pytest.approx(az - 20.0)
    assert np.abs(app.render_view().astype(int) - pot).mean() > 1.0


def test_bad_files_keep_the_current_model(app, tmp_path):
    model = app.state.model
    garbage = tmp_path / "garbage.exr"
    garbage.write_bytes(b"this is not an OpenEXR file")
    foreign = tmp_path / "photo.exr"
    write_exr_rgb(foreign, np.full((4, 4, 3), 0.5, np.float32))
    for path in (tmp_path / "missing.exr", garbage, foreign):
        app.state.requests.append(st.OpenModel(path))
        window = app.step(dt=0.0, read_window=True)
        assert app.state.model is model
        msg = app.state.message
        assert msg is not None and msg.level is Level.ERROR and str(path) in msg.text
        assert window.std() > 5.0  # still drawing
    app.state.requests.append(st.OpenMesh(tmp_path / "nothing.obj"))
    app.step(dt=0.0)
    assert app.state.geometry is Geometry.PLANE and app.state.message.level is Level.ERROR


def test_diff_mode_shows_its_colour_scale(app):
    """Diff mode draws its colour scale: the shader's heat map from 0 to the diff range (the gain,
    in 8-bit levels), at the view's lower right."""
    from cbm.viewer.frame_spec import heat_value
    from cbm.viewer.ui import panels

    s = app.state
    s.mode = Mode.DIFF
    window = app.step(dt=0.0, read_window=True)
    x0, y0, x1, y1 = panels.legend_box(s)
    y = int((y0 + y1) / 2)
    for frac in (0.1, 0.3, 0.5, 0.7, 0.9):
        x = int(x0 + frac * (x1 - x0))
        want = heat_value(np.array((int((x - x0) / (x1 - x0) * panels.LEGEND_STEPS) + 0.5) / panels.LEGEND_STEPS))
        np.testing.assert_allclose(window[y, x], 255 * want, atol=3)
    s.mode = Mode.CBM


def test_open_says_what_a_folder_an_lp_or_an_empty_field_is(app, tmp_path, real_capture):
    """A folder, an empty field and an .lp opened as a model each say what they are and what to do
    (never "file not found" or a raw OpenEXR error); the model shown stays."""
    model = app.state.model
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        (empty, Level.ERROR, "a folder without info.json"),
        (real_capture, Level.QUESTION, "is a capture, not a model: fit it to dirs.exr?"),
        (real_capture.parent, Level.QUESTION, "is a capture, not a model: fit it to dirs.exr?"),
    ]
    for path, level, words in cases:
        app.state.requests.append(st.OpenModel(path))
        settle(app)
        msg = app.state.message
        assert app.state.model is model and msg.level is level and words in msg.text, msg.text
    assert app.state.fit_offer.capture == real_capture.parent  # the status bar asks whether to fit it
    click(app, "fit_choice_1")  # no
    assert app.state.fit_offer is None and app.state.message is None
    st.request_open(app.state, "   ", st.OpenModel, "model")
    assert not app.state.requests and "type the path of a model file" in app.state.message.text


def test_a_capture_opened_is_fitted_in_the_background_then_shown(app, make_capture, hemisphere_lights):
    """An .lp opened in the viewer is offered to be fitted; the fit runs in a
    thread while the window keeps drawing, with its progress in the status bar; then it opens."""
    import time as _time

    rng = np.random.default_rng(5)
    lp = make_capture([rng.integers(20, 230, (24, 32, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))
    app.state.requests.append(st.OpenModel(lp))
    settle(app)
    assert app.state.fit_offer.capture == lp and app.state.fit_offer.model == lp.with_suffix(".exr").resolve()
    click(app, "fit_choice_0")  # fit it
    seen, t0 = [], _time.monotonic()
    while app.state.model_name != "lights.exr" and _time.monotonic() - t0 < 120:
        if app.state.fitting is not None:
            seen.append((app.state.fitting.stage, app.state.fitting.fraction))
        app.step(dt=0.0)  # the window stays live meanwhile
    assert app.state.model_name == "lights.exr" and (lp.parent / "lights.exr").is_file()
    assert app.state.model.shape == (24, 32) and app.state.fitting is None
    assert seen and all(0.0 <= f <= 1.0 for _, f in seen)  # progress was shown while it ran
    with viewer_app.sample_model_file() as sample:  # the next tests expect the sample
        assert app.open_model(sample)


def test_rtiviewers_rendering_modes_under_their_own_names(app):
    """RTIViewer's rendering modes in one list, by its names; each shows what it says."""
    from cbm.fitting.models.enhance import Enhance
    from cbm.fitting.models.views import Component

    s = app.state
    st.set_mode(s, Mode.PTM)
    assert st.rendering_modes(s) == [
        "Default",
        "Diffuse Gain",
        "Specular Enhancement",
        "Normals",
        "Image Unsharp Masking",
    ]
    pictures = {}
    for name in st.rendering_modes(s):
        st.set_rendering_mode(s, name)
        assert st.rendering_mode(s) == name
        pictures[name] = app.render_view().astype(int)
    assert s.component is None and s.enhance is Enhance.UNSHARP
    st.set_rendering_mode(s, "Normals")
    assert s.component is Component.NORMALS and s.enhance is None
    for name, picture in pictures.items():  # five different pictures
        assert all(np.abs(picture - other).mean() > 0.5 for o, other in pictures.items() if o != name), name
    st.set_rendering_mode(s, "Default")
    st.set_mode(s, Mode.SPLIT)
    assert st.rendering_modes(s) == ["Default", "Normals"]  # the enhancements are views of PTM or CBM alone
    st.set_mode(s, Mode.CBM)


def test_z_zooms_the_plane_to_one_texel_a_pixel(app):
    """Z zooms to 1:1: the middle of the view is then the model rendered at its own
    size (headless, one pixel a texel), pixel for pixel."""
    s = app.state
    run_frames(app, [InputFrame(actions=(Action.ZOOM_ONE,))])
    h, w = s.model.shape
    view = app.render_view().astype(int)
    assert s.zoom == pytest.approx(max(w / view.shape[1], h / view.shape[0])) and "1:1" in s.message.text
    native = render_image(s.model, s.mode, s.scene_lights(), size=(w, h), ctx=app.ctx).astype(int)
    y0, x0 = (view.shape[0] - h) // 2, (view.shape[1] - w) // 2
    middle = view[y0 + 2 : y0 + h - 2, x0 + 2 : x0 + w - 2]
    assert np.abs(middle - native[2:-2, 2:-2]).mean() < 1.0
    run_frames(app, [InputFrame(actions=(Action.RESET,))])
    assert s.zoom == 1.0 and s.message is None  # what Z said went with its zoom


def test_a_file_dropped_on_the_window_is_opened(app, tmp_path):
    """A file dragged and dropped onto the window (glfw's drop callback) is opened."""
    import shutil

    with viewer_app.sample_model_file() as sample:
        dropped = tmp_path / "dropped.exr"
        shutil.copy(sample, dropped)
    app._on_drop(None, [str(dropped), str(tmp_path / "second.exr")])
    assert app.state.message.text.startswith("2 files dropped: opening dropped.exr")
    app.step(dt=0.0)
    assert app.state.model_name == "dropped.exr" and "opened" in app.state.message.text
    s = ViewerState()
    st.dropped(s, ["/data/bust.OBJ"])
    assert s.requests == [st.OpenMesh(Path("/data/bust.OBJ"))]


def test_a_folder_of_photos_is_fitted_with_the_lights_of_its_spheres(app, tmp_path):
    """A folder holding only photos, a chrome and a black sphere in them, is
    offered to be fitted; its lights come from the spheres."""
    import json
    import time as _time

    from cbm.fitting.capture.spheres.geometry import angle_deg
    from cbm.fitting.simulation.simulate import SimOptions, simulate

    opts = SimOptions(surface="cloth", size=256, n_lights=16, n_heldout=0, n_patterns=0, elevation=(20.0, 80.0))
    simulate(tmp_path / "sim", dataclasses.replace(opts, spheres=True), progress=False)
    photos = tmp_path / "sim" / "full"
    app.state.requests.append(st.OpenModel(photos))
    settle(app)
    assert app.state.fit_offer.capture == photos and "lights from the spheres" in app.state.message.text
    click(app, "fit_choice_0")  # fit it
    t0 = _time.monotonic()
    while app.state.model_name != "full.exr" and _time.monotonic() - t0 < 120:
        app.step(dt=0.0)
    assert app.state.model_name == "full.exr", app.state.message
    truth = np.array(json.loads((tmp_path / "sim" / "sim.json").read_text())["lights"])
    got = np.array(app.state.model.meta["lights"])
    assert len(got) == len(truth) and float(angle_deg(got / np.linalg.norm(got, axis=1)[:, None], truth).max()) < 2.0
    with viewer_app.sample_model_file() as sample:
        assert app.open_model(sample)


def test_opening_a_capture_whose_model_is_there_opens_that_model_unchanged(app, make_capture, hemisphere_lights):
    """A capture whose model file is there, fitted with PTM, HSH, RBF and CBM, dropped on the
    window: the status bar asks first whether to open that model, and Enter takes that default.
    The model opens, nothing is fitted, and the file stays as it was, byte for byte; "fit again"
    says what it would replace."""
    from imgui_bundle import imgui

    s = app.state
    lp, model = fitted_capture(make_capture, hemisphere_lights, ("ptm", "hsh", "rbf", "cbm"))
    before = model.read_bytes()
    app._on_drop(None, [str(lp)])
    settle(app)
    assert s.message.level is Level.QUESTION and s.fitting is None
    first, again, _ = s.fit_offer.choices()
    assert first.label == "open it" and s.fit_offer.model == model
    assert again.says == f"fit again: replaces {model}, which holds PTM, HSH, RBF, CBM"
    press(app, imgui.Key.enter)
    settle(app)
    assert s.model_name == model.name and set(s.model.models) == {"ptm", "hsh", "rbf", "cbm"}
    assert s.fitting is None and s.fit_offer is None and model.read_bytes() == before
    with viewer_app.sample_model_file() as sample:
        assert app.open_model(sample)


def test_one_capture_has_one_model_file_whichever_way_it_is_opened(app, make_capture, hemisphere_lights):
    """A capture's folder and its .lp name one model file (beside the .lp, named after it), as a
    folder and its capture.json do (named after the folder)."""
    from cbm.fitting.capture.files import capture_model_path, manifest_from_lp
    from cbm.fitting.core.atomic import write_text

    rng = np.random.default_rng(3)
    lp = make_capture(
        [rng.integers(20, 230, (8, 8, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8), "capture_copy"
    )
    asked = []
    for path in (lp.parent, lp):
        app.state.requests.append(st.OpenModel(path))
        settle(app)
        asked.append(app.state.fit_offer.model)
        assert app.state.message.text.endswith("fit it to lights.exr?"), app.state.message.text
    assert asked == [lp.with_suffix(".exr").resolve()] * 2
    click(app, "fit_choice_1")  # no
    sponge = lp.parent.parent / "sponge"
    sponge.mkdir()
    write_text(sponge / "capture.json", json.dumps(manifest_from_lp(lp, sponge / "capture.json")))
    model = (sponge / "sponge.exr").resolve()
    assert capture_model_path(sponge) == capture_model_path(sponge / "capture.json") == model


def test_fit_again_replaces_the_model_only_once_chosen_after_the_question_that_names_it(
    app, make_capture, hemisphere_lights
):
    """A fit asked for without "fit again" leaves a model file that is there as it was; "fit again",
    whose words say which file it replaces and what that holds, replaces it."""
    from cbm.fitting.formats.exr.modelfile import held_models

    s = app.state
    lp, model = fitted_capture(make_capture, hemisphere_lights, ("ptm", "hsh"))
    before = model.read_bytes()
    s.requests.append(st.OpenModel(lp))
    settle(app)
    question = s.fit_offer
    s.requests.append(st.FitCapture(question))  # a fit, not "fit again"
    settle(app)
    assert model.read_bytes() == before and s.message.level is Level.ERROR and str(model) in s.message.text
    s.requests.append(st.OpenModel(lp))
    settle(app)
    assert s.fit_offer.choices()[1].label == "fit again: replaces lights.exr (PTM, HSH)"
    assert model.read_bytes() == before  # asked, not yet answered
    click(app, "fit_choice_1")
    t0 = time.monotonic()
    while s.model_name != model.name and time.monotonic() - t0 < 120:
        app.step(dt=0.0)
    assert s.model_name == model.name and held_models(model) == ["ptm", "cbm"] and model.read_bytes() != before
    with viewer_app.sample_model_file() as sample:
        assert app.open_model(sample)


def test_a_folder_of_photos_without_light_directions_says_so_instead_of_offering_a_fit(app, tmp_path):
    """A folder of photos with no .lp, no capture.json and no shiny sphere in them: what is missing
    is said, and no fit is offered (it would fail)."""
    from cbm.fitting.core.images import write_png

    rng = np.random.default_rng(11)
    folder = tmp_path / "holiday"
    folder.mkdir()
    for i in range(6):
        write_png(folder / f"IMG_{i:04d}.png", rng.integers(0, 255, (40, 60, 3), dtype=np.uint8))
    model = app.state.model
    app.state.requests.append(st.OpenModel(folder))
    settle(app)
    msg = app.state.message
    assert app.state.fit_offer is None and app.state.model is model and msg.level is Level.ERROR, msg
    assert "no light directions for its 6 photos" in msg.text and "no capture.json or .lp file" in msg.text
    assert "no sphere found" in msg.text


def test_a_fits_progress_names_the_step_running(app, make_capture, hemisphere_lights, monkeypatch):
    """While the CBM's fit prepares (its lobes' significance chosen) the status bar says the CBM is
    fitting, not that the PTM is at 100%; while the file is written, that it is written."""
    from cbm.fitting.formats.exr.tiled import TiledWriter
    from cbm.fitting.models.cbm import lobe

    rng = np.random.default_rng(5)
    lp = make_capture([rng.integers(20, 230, (16, 24, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))
    shown = {}
    choose, close = lobe.choose_significance, TiledWriter.close

    def choosing(*args, **kwargs):
        shown["choosing the CBM's significance"] = app.state.fitting.stage
        return choose(*args, **kwargs)

    def writing(*args, **kwargs):  # the file's last MIP levels written and the file put in place
        shown["writing"] = app.state.fitting.stage
        return close(*args, **kwargs)

    monkeypatch.setattr(lobe, "choose_significance", choosing)
    monkeypatch.setattr(TiledWriter, "close", writing)
    app.state.requests.append(st.OpenModel(lp))
    settle(app)
    click(app, "fit_choice_0")  # fit it
    settle(app)
    assert app.state.model_name == "lights.exr", app.state.message
    assert shown == {"choosing the CBM's significance": "fitting CBM", "writing": "writing lights.exr"}
    with viewer_app.sample_model_file() as sample:
        assert app.open_model(sample)


def test_a_question_is_drawn_in_the_text_colour_and_an_error_in_red(app, make_capture, hemisphere_lights):
    """The status bar's question (fit a capture?) is in the normal text colour, an error in red."""
    rng = np.random.default_rng(2)
    lp = make_capture([rng.integers(20, 230, (8, 8, 3), dtype=np.uint8) for _ in range(8)], hemisphere_lights(8))

    def red_pixels() -> int:
        bar = app.step(dt=0.0, read_window=True)[-round(st.STATUS_BAR) :, round(app.state.view_rect.x) :].astype(int)
        return int(np.sum((bar[..., 0] > 180) & (bar[..., 1] < 140) & (bar[..., 2] < 140)))

    app.state.requests.append(st.OpenModel(lp))
    settle(app)
    assert red_pixels() == 0 and app.state.message.text.endswith("fit it to lights.exr?")
    app.state.error("a failure")
    assert red_pixels() > 20
    app.state.fit_offer = app.state.message = None


def test_switching_geometry_and_orbiting_keep_the_light_where_the_user_set_it(app):
    """Az 45, el 45 set on the plane; G pressed through the teapot, the sphere and back, the camera
    orbited on each: the light is still at az 45, el 45 as the view shows it, as the panel reads it."""
    from imgui_bundle import imgui

    from cbm.fitting.core.lights import azimuth_elevation

    s = app.state
    light = s.lights[0]
    light.azimuth, light.elevation = 45.0, 45.0  # what the panel's azimuth and elevation set

    def as_shown() -> tuple[float, float]:
        """The light the renderer gets, seen from the camera: the direction the view shows."""
        az, el = azimuth_elevation(st.camera_basis(s) @ np.asarray(s.scene_lights()[0].direction))
        return float(az), float(el)

    cx, cy = centre(app)
    seen = []
    for _ in range(4):  # plane -> teapot -> sphere -> plane -> teapot
        press(app, imgui.Key.g)
        seen.append((s.geometry, as_shown(), (light.azimuth, light.elevation)))
        run_frames(app, drag_frames((cx, cy), (cx + 60.0, cy - 30.0)))  # orbits (on the plane: pans)
        seen.append((s.geometry, as_shown(), (light.azimuth, light.elevation)))
    assert {g for g, _, _ in seen} == {Geometry.PLANE, Geometry.TEAPOT, Geometry.SPHERE}
    for geometry, shown, panel in seen:
        assert shown == pytest.approx((45.0, 45.0), abs=0.1), geometry
        assert panel == pytest.approx((45.0, 45.0), abs=0.1), geometry


def test_a_mode_that_cannot_show_the_enhancement_drops_it_and_says_so(app):
    """Diffuse Gain (the PTM's) in PTM mode, then 1 (CBM): the view goes back to Default and the
    status bar says why; the rendering list keeps Diffuse Gain, disabled, saying whose it is."""
    from imgui_bundle import imgui

    s = app.state
    press(app, imgui.Key._2)
    st.set_rendering_mode(s, "Diffuse Gain")  # as the rendering list sets it
    assert s.mode is Mode.PTM and st.rendering_mode(s) == "Diffuse Gain"
    press(app, imgui.Key._1)
    assert s.mode is Mode.CBM and st.rendering_mode(s) == "Default" and s.enhance is None
    assert s.message.text == "diffuse gain is PTM's; back to Default"
    scroll_to(app, "rendering")
    click(app, "rendering")  # the list opens
    assert dict(st.rendering_mode_choices(s))["Diffuse Gain"] == "Diffuse Gain is PTM's: switch to PTM mode"
    click(app, "rendering:Diffuse Gain")  # disabled: nothing changes
    assert st.rendering_mode(s) == "Default" and s.mode is Mode.CBM
    press(app, imgui.Key.escape)
    scroll_the_panel(app, 50.0)  # back to its top


def scroll_the_panel(a: App, notches: float) -> None:
    """The wheel turned over the side panel (down: negative)."""
    import glfw
    from imgui_bundle import imgui

    glfw.set_cursor_pos(a.window, 0.5 * a.state.view_rect.x, 0.5 * a.state.window_size[1])
    a.step(dt=0.0)
    imgui.get_io().add_mouse_wheel_event(0.0, notches)
    for _ in range(2):
        a.step(dt=0.0)


def scroll_to(a: App, widget: str) -> None:
    """The side panel scrolled down, a notch at a time, until ``widget`` is in the window."""
    for _ in range(40):
        if a.state.widgets[widget][3] < a.state.window_size[1] - 8.0:
            return
        scroll_the_panel(a, -0.25)


def test_opened_files_are_remembered_newest_first(app, tmp_path):
    """Recent files are kept across sessions (under $XDG_CONFIG_HOME, the
    test run's own folder here), offered in the Model panel."""
    import os
    import shutil

    assert str(st.recent_file()).startswith(os.environ["CBM_TEST_CONFIG"])  # never the user's home
    with viewer_app.sample_model_file() as sample:
        first, second = tmp_path / "first.exr", tmp_path / "second.exr"
        shutil.copy(sample, first)
        shutil.copy(sample, second)
    for path in (first, second, first):
        assert app.open_model(path)
    assert app.state.recent[:2] == [first.resolve(), second.resolve()]  # no duplicate, newest first
    assert st.load_recent()[:2] == [first.resolve(), second.resolve()]  # a new session gets them
    bad = tmp_path / "recent.json"
    bad.write_text("{not json")
    assert st.load_recent(bad) == []


def test_opening_another_model(app, tmp_path):
    from cbm.fitting.formats.exr.modelfile import read_model, write_model
    from cbm.fitting.models.model import PTM_CHANNELS, Model

    h, w = 24, 40
    ptm_only = Model(
        {
            c: np.full((h, w), 0.3 if c.startswith("ptm.a5") or c[-1] in "RGB" else 0.0, np.float32)
            for c in PTM_CHANNELS
        },
        {"color_space": "srgb"},
    )
    path = tmp_path / "flat.exr"
    write_model(path, ptm_only)
    with sample_model_file() as sample:
        sample_path = sample
    app.state.mode = Mode.SPLIT
    app.state.requests.append(st.OpenModel(path))
    app.step(dt=0.0)
    try:
        assert app.state.model.shape == (h, w) and app.state.model_name == "flat.exr"
        assert app.state.mode is Mode.PTM  # split needs CBM too
        run_frames(app, [InputFrame(actions=(Mode.CBM,))])
        assert app.state.mode is Mode.PTM and app.state.message.level is Level.ERROR
        assert app.render_view().std() > 1.0  # the flat plane, letterboxed in black
    finally:
        app.state.requests.append(st.OpenModel(sample_path))
        app.step(dt=0.0)
    assert app.state.model.shape == read_model(sample_path).shape and app.state.model.models == ["ptm", "cbm"]


def test_screenshot_keys_write_pngs(app, tmp_path):
    app.state.screenshot_dir = tmp_path
    run_frames(app, [InputFrame(actions=(Action.SCREENSHOT,))])
    run_frames(app, [InputFrame(actions=(Action.SCREENSHOT_PANELS,))])
    shots = sorted(tmp_path.glob("*.png"))
    assert len(shots) == 2, shots
    sizes = {p.name.endswith("-panels.png"): read_image(p).shape for p in shots}
    assert sizes[True] == (WINDOW[1], WINDOW[0], 3)
    rect = view_rect(app)
    assert sizes[False] == (int(rect.h), int(rect.w), 3)  # the view: right of the panel, above the status bar
    # Ctrl+S: the view at the model's own resolution, whatever the zoom
    app.state.zoom = 3.0
    run_frames(app, [InputFrame(actions=(Action.SCREENSHOT_NATIVE,))])
    native = sorted(tmp_path.glob("*-native.png"))
    h, w = app.state.model.shape
    assert len(native) == 1 and read_image(native[0]).shape == (h, w, 3) and app.state.zoom == 3.0
    want = render_image(app.state.model, app.state.mode, app.state.scene_lights(), size=(w, h), ctx=app.ctx)
    assert np.abs(read_image(native[0]).astype(int) - want).mean() < 1.0
    app.state.zoom = 1.0


def test_a_model_declared_in_a_test_alone_is_listed_shown_and_keyed_in_the_viewer(
    app, toy_model, make_capture, hemisphere_lights, tmp_path, monkeypatch
):
    """The toy model of conftest, declared nowhere but in the test: a file holding it opens in it,
    the View panel offers it by its label, a number key selects it, the help lists it, and the view
    draws its render."""
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.core.colour import to_uint8
    from cbm.fitting.formats.exr.modelfile import write_model
    from cbm.fitting.jobs.pipeline import FitOptions, fit_capture
    from cbm.viewer.ui.input import apply_action, describe, keys

    rng = np.random.default_rng(4)
    albedo = rng.uniform(0.2, 0.8, (24, 32, 3))
    dirs = hemisphere_lights(8)
    lp = make_capture([to_uint8(albedo * d[2], "srgb") for d in dirs], dirs)
    model, _ = fit_capture(load_capture(lp, progress=False), FitOptions(models=("ptm", "toy"), progress=False))
    path = tmp_path / "toy.exr"
    write_model(path, model, "float32")
    s = app.state
    s.requests.append(st.OpenModel(path))
    app.step(dt=0.0)
    assert s.model.models == ["ptm", "toy"] and Mode("toy") in s.available_modes()
    toy_key = next(b for b in keys() if b.action is Mode("toy"))
    assert describe(toy_key.action) == "Toy"
    apply_action(s, toy_key.action)
    assert s.mode is Mode("toy")
    drawn = texts_drawn(app, monkeypatch)
    assert any(d.widget == "radio_button" and d.text == "Toy" for d in drawn.drawn)
    toy_view = app.step(dt=0.0, read_window=True)
    apply_action(s, Mode.PTM)
    ptm_view = app.step(dt=0.0, read_window=True)
    assert toy_view.std() > 1.0 and np.abs(toy_view.astype(int) - ptm_view).mean() > 0.1  # its own render
    with sample_model_file() as sample:  # the next tests' model again, while the toy is declared
        s.requests.append(st.OpenModel(sample))
        app.step(dt=0.0)
    assert s.model.models == ["ptm", "cbm"] and "toy" not in s.pair


# --------------------------------------------------------------------------------------------------
# the command line


@pytest.mark.gl
def test_cbm_view_bench_drag_reports_input_to_screen_times(capsys):
    # another App in this process, as test_cbm_view_scripted_run: after the tests of the shared window
    from cbm.cli import main

    assert main(["view", "--bench-drag", "8", "--size", "480x320"]) == 0
    out = capsys.readouterr().out
    assert (
        out.startswith("light drag, ")
        and "input to frame on screen median" in out
        and "window 480x320, view 264x296" in out
    )


@pytest.mark.gl
def test_cbm_view_scripted_run(tmp_path, monkeypatch, capsys):
    from cbm.cli import main

    monkeypatch.chdir(tmp_path)
    shot = tmp_path / "split.png"
    args = [
        "view",
        "--frames",
        "3",
        "--screenshot",
        str(shot),
        "--mode",
        "split",
        "--lights",
        "2",
        "--animate",
        "--size",
        "640x360",
        "--fps",
    ]
    assert main(args + ["--with-panels"]) == 0
    out = capsys.readouterr().out
    assert "fps" in out and "wrote" in out
    panels = read_image(shot)
    assert panels.shape == (360, 640, 3)
    assert main(args) == 0
    view = read_image(shot)
    assert view.shape[0] == 360 - round(st.STATUS_BAR) and view.shape[1] < 640
    assert np.abs(panels[: view.shape[0], 640 - view.shape[1] :].astype(int) - view).mean() < 3.0  # overlays differ
    assert not (tmp_path / "imgui.ini").exists()


@pytest.mark.gl
def test_cbm_view_errors(tmp_path, capsys):
    from cbm.cli import main

    assert main(["view", "--lights", "17", "--frames", "1"]) == 2
    assert main(["view", str(tmp_path / "missing.exr"), "--frames", "1"]) == 2
    assert main(["view", "--with-panels"]) == 2
    assert main(["view", "--platform", "null"]) == 2  # interactive, but nowhere to show the window
    err = capsys.readouterr().err
    assert "--lights 17" in err and "missing.exr" in err and "--with-panels" in err and "no display" in err


def test_enhancement_views_render(app):
    from cbm.fitting.models.enhance import Enhance

    s = app.state
    st.set_mode(s, Mode.PTM)
    app.step(dt=0.0)
    plain = app.render_view().astype(int)
    for enhance in (Enhance.SPECULAR, Enhance.DIFFUSE_GAIN, Enhance.UNSHARP):
        s.enhance = enhance
        app.step(dt=0.0)  # draws the panels' enhance section too
        assert np.abs(app.render_view().astype(int) - plain).mean() > 0.1, enhance
    st.set_mode(s, Mode.SPLIT)
    assert s.view().enhance is None  # kept in the state, not shown where it does not apply
    app.step(dt=0.0)
    s.enhance = Enhance.DIFFUSE_GAIN
    st.set_mode(s, Mode.CBM)
    assert s.view().enhance is None  # PTM only
    app.step(dt=0.0)
    s.enhance = None


@pytest.mark.gl
def test_cbm_view_opens_a_ptm_file_in_ptm_mode(tmp_path, capsys):
    from cbm.cli import main

    ptm = tmp_path / "sample.ptm"
    with sample_model_file() as sample:
        assert main(["export", str(sample), "-o", str(ptm)]) == 0
    shot = tmp_path / "ptm.png"
    assert main(["view", str(ptm), "--frames", "2", "--screenshot", str(shot)]) == 0
    assert "view, ptm," in capsys.readouterr().out  # no --mode: a file without CBM shows its PTM
    assert read_image(shot).std() > 1.0


@pytest.mark.gl
@pytest.mark.parametrize("fmt, own", [("rti", "hsh"), ("relight", "rbf"), ("exr", "cbm")])
def test_cbm_view_opens_a_file_in_its_own_model(tmp_path, capsys, fmt, own):
    """No --mode: an HSH .rti shows its HSH, an RBF web folder its RBF, a model file its CBM."""
    from cbm.cli import main

    with sample_model_file() as sample:
        if fmt == "exr":
            path = sample
        else:
            path = tmp_path / ("icon.rti" if fmt == "rti" else "web")
            extra = ["--format", "relight", "--model", "rbf"] if fmt == "relight" else []
            assert main(["export", str(sample), "-o", str(path), *extra]) == 0
        shot = tmp_path / "view.png"
        capsys.readouterr()
        assert main(["view", str(path), "--frames", "2", "--screenshot", str(shot)]) == 0
    assert f"view, {own}," in capsys.readouterr().out
    assert read_image(shot).std() > 1.0


def test_independent_component_view(app):
    """I shows IC 1..3 of the view's R, G, B in place of the render: the grey drawn is the numpy
    FastICA component of the rendered view (same seed), up to sign; a changed light recomputes it."""
    from cbm.fitting.text.applications import component_view

    s = app.state
    s.zoom = 0.7  # a black border around the model
    h, w = WINDOW[1], WINDOW[0]
    plain = app.step(dt=0.0, read_window=True)
    x0 = w - app.render_view().shape[1]
    body = slice(0, h - round(st.STATUS_BAR) - 40)  # above the overlay's caption line
    run_frames(app, [InputFrame(actions=(Action.NEXT_IC,))])
    assert s.ic_view == 1
    for k in (1, 2, 3):
        st.set_ic_view(s, k)
        shown = app.step(dt=0.0, read_window=True)
        view = app.render_view()
        assert np.abs(shown[:, x0:].astype(int) - plain[:, x0:]).mean() > 5.0  # the screenshot changed
        assert np.ptp(shown[body, x0:], axis=-1).max() == 0  # grey
        image, covered = app.view_and_coverage()
        np.testing.assert_array_equal(image, view)
        want = component_view(view.astype(np.float32) / 255.0, k - 1, mask=covered)
        got = shown[body, x0:, 0].astype(np.float32) / 255.0
        inside = covered[body]
        err = min(np.abs(got - want[body])[inside].mean(), np.abs(got - (1.0 - want[body]))[inside].mean())
        assert err < 0.01, (k, err)
        # the border around the model stays black (an IC view must not tint it)
        assert covered.any() and (~inside).sum() > 1000 and (shown[body, x0:][~inside] == 0).all()
    # a moved light changes the view and so the component (the app's cache is keyed by the lights)
    before = app.components.grey.copy()
    s.lights[0].azimuth += 90.0
    app.components.interval = 0.0
    app.step(dt=0.0)
    assert np.abs(app.components.grey - before).mean() > 0.005
    app.components.interval = viewer_app.IC_INTERVAL
    run_frames(app, [InputFrame(actions=(Action.NEXT_IC,))])
    assert s.ic_view == 0
    s.zoom = 1.0
    st.set_ic_view(s, 4)
    assert s.ic_view == 0 and s.message.level is Level.ERROR


def test_a_model_bigger_than_the_gpu_budget_opens_at_a_mip_level_within_it(app, tmp_path):
    from cbm.fitting.formats.exr.modelfile import texture_count, write_model
    from cbm.fitting.models.model import PTM_CHANNELS, Model

    rng = np.random.default_rng(3)
    channels = {n: rng.uniform(0.1, 0.5, (400, 300)).astype(np.float32) for n in PTM_CHANNELS}
    path = tmp_path / "big.exr"
    write_model(path, Model(channels, {"color_space": "srgb"}))
    full = 400 * 300 * texture_count(PTM_CHANNELS) * 16
    budget = full * 3 // 5  # level 0 does not fit; level 1 (a quarter of the texels) in half the budget does
    saved = app.options
    try:
        app.options = dataclasses.replace(saved, gpu_budget=budget)
        assert app.open_model(path)
        assert app.state.model.shape == (200, 150) and "level 1 of 300x400" in app.state.model_name
        assert app.renderer._textures.nbytes <= budget
        app.step(dt=0.0)  # and it draws
        app.options = dataclasses.replace(saved, gpu_budget=full)
        assert app.open_model(path) and app.state.model.shape == (400, 300)  # within the budget: whole
        assert app.renderer._textures.nbytes == full
    finally:
        app.options = saved


def test_a_zoomed_big_model_pages_in_its_finer_tiles_and_looks_as_if_loaded_whole(app, tmp_path):
    """Opened at a coarse MIP level (half the budget), a zoomed view reads the finer tiles of what it
    shows on a thread and then draws exactly what the whole model would; GPU memory stays in budget."""
    from cbm.fitting.formats.exr.modelfile import texture_count, write_model
    from cbm.fitting.models.model import PTM_CHANNELS, Model

    rng = np.random.default_rng(5)
    channels = {n: rng.uniform(0.0, 0.4, (384, 512)).astype(np.float32) for n in PTM_CHANNELS}
    path = tmp_path / "big.exr"
    write_model(path, Model(channels, {"color_space": "srgb"}), "float32")
    budget = 512 * 384 * texture_count(PTM_CHANNELS) * 16 * 2 // 5  # level 0 does not fit; level 1 does
    saved = app.options

    def view(zoom: float, pan: tuple[float, float]) -> np.ndarray:
        app.state.zoom, app.state.pan = zoom, pan
        image = app.step(dt=0.0, read_window=True)
        (x0, bar), _ = st.view_viewport(app.state, app.state.window_size)
        return image[: image.shape[0] - bar, x0:]

    try:
        app.options = dataclasses.replace(saved, gpu_budget=budget)
        assert app.open_model(path)
        assert app.state.model.shape == (96, 128)  # level 2: the coarse level takes at most half the budget
        view(7.3, (0.3137, -0.2071))
        for _ in range(200):  # the region is read on a thread
            if app.renderer.detail_key is not None:
                break
            time.sleep(0.02)
            view(7.3, (0.3137, -0.2071))
        detail = app.renderer.detail_key
        assert detail is not None and detail.level == 0
        assert app.renderer.texture_bytes <= budget
        paged = view(7.3, (0.3137, -0.2071))
        app.options = dataclasses.replace(saved, gpu_budget=1 << 30)
        assert app.open_model(path) and app.state.model.shape == (384, 512)  # the whole model
        whole = view(7.3, (0.3137, -0.2071))
        assert paged.shape == whole.shape and same_picture(paged, whole)
        app.options = dataclasses.replace(saved, gpu_budget=budget)
        assert app.open_model(path)
        view(1.0, (0.0, 0.0))
        assert app.renderer.detail_key is None  # unzoomed: the coarse level is a texel a pixel
    finally:
        app.options = saved


def test_a_long_message_keeps_its_words_in_a_narrow_window_and_its_tooltip_inside_it(app, window_size, monkeypatch):
    """At 520 x 400 the status bar gives a message the room the frame rate took (the Performance
    panel shows that too); hovered, its whole text is a tooltip wrapped inside the window."""
    import glfw

    window_size(520, 400)
    text = "kept sample.exr: /home/user/photos/IMG_0001.jpg: a JPEG image, not a model (to relight photos, open"
    text += " their capture's folder or .lp and fit it); cbm opens a cbm model file (OpenEXR) or an HP .ptm"
    app.state.error(text)
    drawn = texts_drawn(app, monkeypatch, open_all=False)
    shown = next(d.text for d in drawn.drawn if d.window == "##status" and d.text.startswith("kept"))
    assert (
        len(shown) >= 30
        and shown.endswith("...")
        and not any("fps" in d.text for d in drawn.drawn if d.window == "##status")
    )
    from imgui_bundle import imgui

    x, y = app.state.view_rect.x + 80.0, 400 - st.STATUS_BAR / 2  # the pointer over the message
    glfw.set_cursor_pos(app.window, x, y)
    imgui.get_io().add_mouse_pos_event(x, y)  # as glfw tells imgui when the pointer enters the window
    for _ in range(3):
        app.step(dt=0.0)

    tips = [w for w in imgui.get_current_context().windows if w.name.startswith("##Tooltip") and w.active]
    assert len(tips) == 1
    tip = tips[0]
    assert tip.pos.x >= 0.0 and tip.pos.x + tip.size.x <= 520.0 and tip.size.y > 2 * imgui.get_font_size()
    app.state.message = None


def test_an_imported_files_values_are_called_display_values_not_linear(app, tmp_path, monkeypatch):
    """A .ptm opened is labelled with what its values are (display values, as RTI viewers show
    them), not with the "linear" its metadata keeps for the renderer's encode."""
    from cbm.cli import main

    ptm = tmp_path / "sample.ptm"
    with viewer_app.sample_model_file() as sample:
        assert main(["export", str(sample), "-o", str(ptm)]) == 0
        assert app.open_model(ptm)
        texts = [d.text for d in texts_drawn(app, monkeypatch, open_all=False).drawn]
        assert app.open_model(sample)
        own = [d.text for d in texts_drawn(app, monkeypatch, open_all=False).drawn]
    assert any(t.endswith(", PTM, display values") for t in texts) and not any(", linear" in t for t in texts)
    assert any(t.endswith(", PTM, CBM, sRGB photos") for t in own), own


def test_the_pads_elevation_labels_keep_clear_of_a_light_on_their_ring(app):
    """A light at the top of the 60-degree ring, where that ring's label was drawn: the label moves
    along its ring to a place clear of the light's dot and number."""
    from imgui_bundle import imgui

    from cbm.viewer.ui import panels

    s = app.state
    s.lights[0].azimuth, s.lights[0].elevation = 90.0, 60.0
    centre, radius = (150.0, 150.0), 130.0
    imgui.new_frame()  # text sizes need a frame
    try:
        taken = panels.light_marks(s, centre, radius)
    finally:
        imgui.end_frame()
    r = radius * math.cos(math.radians(60.0))
    top = (centre[0] + 3.0, centre[1] - r + 1.0, centre[0] + 17.0, centre[1] - r + 14.0)
    box = panels.ring_label_box(centre, r, (14.0, 13.0), taken)

    def overlaps(a, b) -> bool:
        return not (a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1])

    assert any(overlaps(top, t) for t in taken)  # where it was: under the light
    assert not any(overlaps(box, t) for t in taken)
    assert abs(math.dist(((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), centre) - r) < 12.0  # by its ring


def test_a_light_at_azimuth_359_7_is_listed_at_0_not_360(app, monkeypatch):
    """The Lights list rounds an azimuth to whole degrees within 0-359: 359.7 reads "az   0"."""
    s = app.state
    s.lights[0].azimuth = 359.7
    texts = [d.text for d in texts_drawn(app, monkeypatch).drawn if d.widget == "selectable"]
    assert any("az   0" in t for t in texts) and not any("az 360" in t for t in texts), texts
