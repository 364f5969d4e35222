"""Keyboard and mouse: one :class:`InputFrame` per frame in, changes to the state out.

:func:`read_imgui_input` takes a frame's input from imgui (which the glfw backend feeds);
:func:`handle_input` applies any :class:`InputFrame`, so tests simulate drags, wheels and keys by
handing it frames of their own.  Keys go through :func:`keys`, the one table that the help overlay
lists too.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from cbm.fitting.models import registry
from cbm.fitting.models.views import DEFAULT_PAIR, Mode
from cbm.viewer.ui import state as st
from cbm.viewer.ui.state import DragKind, DragTarget, Geometry, ViewerState, ViewRect


class Action(Enum):
    NEXT_COMPONENT = "next component (direct, global, shadow, specular, normals)"
    NEXT_IC = "independent components of the view: off, IC 1, IC 2, IC 3"
    SCREENSHOT = "screenshot of the view"
    SCREENSHOT_PANELS = "screenshot of the window, panels included"
    SCREENSHOT_NATIVE = "screenshot at the model's own resolution (one texel a pixel)"
    RESET = "reset camera, exposure and divider"
    ZOOM_ONE = "zoom 1:1 on the plane: one texel a screen pixel"
    HELP = "this help"
    PANELS = "show / hide the panels"
    LIGHT_DRAG = "drag mode: camera / light"
    PAUSE = "pause / resume light animation (start the selected light orbiting if none does)"
    ADD_LIGHT = "add a light"
    REMOVE_LIGHT = "remove the selected light"
    NEXT_LIGHT = "select the next light"
    PREVIOUS_LIGHT = "select the previous light"
    BRIGHTER = "exposure +1/4 stop"
    DARKER = "exposure -1/4 stop"
    NEXT_GEOMETRY = "next geometry (plane, teapot, sphere)"
    CLOSE = "close help / dismiss message"
    QUIT = "quit"


@dataclass(frozen=True)
class KeyBinding:
    """``keys``: imgui key names (``imgui.Key`` attributes), any of which triggers ``action``;
    ``shift`` / ``ctrl``: the modifier must be held (True), must not be (False), or may be either
    (None: a character typed with Shift on some keyboards and without on others, + among them)."""

    keys: tuple[str, ...]
    label: str
    action: Action | Mode
    shift: bool | None = False
    ctrl: bool | None = False

    def takes(self, shift: bool, ctrl: bool) -> bool:
        """Does the binding fire with these modifiers held?"""
        return self.shift in (None, shift) and self.ctrl in (None, ctrl)


#: the keys of everything but the modes (:func:`keys` adds those)
KEYS: tuple[KeyBinding, ...] = (
    KeyBinding(("c",), "C", Action.NEXT_COMPONENT),
    KeyBinding(("i",), "I", Action.NEXT_IC),
    KeyBinding(("s", "f12"), "S / F12", Action.SCREENSHOT),
    KeyBinding(("s", "f12"), "Shift+S / Shift+F12", Action.SCREENSHOT_PANELS, shift=True),
    KeyBinding(("s",), "Ctrl+S", Action.SCREENSHOT_NATIVE, ctrl=True),
    KeyBinding(("r",), "R", Action.RESET),
    KeyBinding(("z",), "Z", Action.ZOOM_ONE),
    KeyBinding(("h", "f1"), "H / F1", Action.HELP),
    KeyBinding(("tab",), "Tab", Action.PANELS),
    KeyBinding(("l",), "L", Action.LIGHT_DRAG),
    KeyBinding(("space",), "Space", Action.PAUSE),
    KeyBinding(("a", "insert"), "A / Insert", Action.ADD_LIGHT),
    KeyBinding(("delete",), "Delete", Action.REMOVE_LIGHT),
    KeyBinding(("right_bracket",), "]", Action.NEXT_LIGHT),
    KeyBinding(("left_bracket",), "[", Action.PREVIOUS_LIGHT),
    KeyBinding(("equal", "keypad_add"), "+ / =", Action.BRIGHTER, shift=None),  # + is Shift+= on most keyboards
    KeyBinding(("minus", "keypad_subtract"), "-", Action.DARKER),
    KeyBinding(("g",), "G", Action.NEXT_GEOMETRY),
    KeyBinding(("escape",), "Esc", Action.CLOSE),
    KeyBinding(("q",), "Ctrl+Q", Action.QUIT, ctrl=True),
)


def keys() -> tuple[KeyBinding, ...]:
    """Every key binding: 1, 2, ... for the modes in their order (``Mode.all()``: every model the
    registry holds, split and diff), then :data:`KEYS`."""
    modes = tuple(KeyBinding((f"_{i + 1}",), str(i + 1), mode) for i, mode in enumerate(Mode.all()[:9]))
    return (*modes, *KEYS)


def describe(action: Action | Mode) -> str:
    """What a key does, in words (the help overlay's second column)."""
    if isinstance(action, Action):
        return action.value
    left, right = (registry.kind(m).title for m in DEFAULT_PAIR)
    compares = {"split": f"split: {left} left, {right} right", "diff": f"diff: heat map of |{right} - {left}|"}
    return compares.get(action.value, action.label)


#: mouse gestures, for the help overlay
MOUSE_HELP: tuple[tuple[str, str], ...] = (
    ("drag", "orbit the camera (meshes) / pan (plane); in light-drag mode (L): move the light"),
    ("Shift+drag", "move the selected light: the view is its hemisphere, centre = toward you"),
    ("right or middle drag", "move the selected light / pan the plane"),
    ("drag the divider", "move the split between PTM and CBM"),
    ("wheel", "zoom"),
    ("double-click", "reset the camera"),
)


@dataclass(frozen=True)
class InputFrame:
    """One frame's input in window pixels (y down).

    pressed / released: the button changed this frame; down: it is held.  ``light_button``:
    the right or middle button (always moves the light on meshes, pans the plane).
    ``captured_mouse`` / ``captured_keys``: the panels have them (hovered widget, text field).
    """

    mouse: tuple[float, float] = (0.0, 0.0)
    pressed: bool = False
    down: bool = False
    released: bool = False
    double_clicked: bool = False
    other_pressed: bool = False
    other_down: bool = False
    wheel: float = 0.0
    shift: bool = False
    ctrl: bool = False
    actions: tuple[Action | Mode, ...] = ()
    captured_mouse: bool = False
    captured_keys: bool = False


def apply_action(state: ViewerState, action: Action | Mode) -> None:
    """What a key does (the help overlay lists them from :func:`keys`): a mode's key shows it."""
    if isinstance(action, Mode):
        st.set_mode(state, action)
    elif action is Action.NEXT_COMPONENT:
        st.cycle_component(state)
    elif action is Action.NEXT_IC:
        st.cycle_ic_view(state)
    elif action is Action.SCREENSHOT:
        state.requests.append(st.Screenshot(with_panels=False))
    elif action is Action.SCREENSHOT_PANELS:
        state.requests.append(st.Screenshot(with_panels=True))
    elif action is Action.SCREENSHOT_NATIVE:
        state.requests.append(st.Screenshot(native=True))
    elif action is Action.RESET:
        st.reset_view(state)
    elif action is Action.ZOOM_ONE:
        st.zoom_one_to_one(state)
    elif action is Action.HELP:
        state.show_help = not state.show_help
    elif action is Action.PANELS:
        state.show_panels = not state.show_panels
    elif action is Action.LIGHT_DRAG:
        state.drag_target = DragTarget.LIGHT if state.drag_target is DragTarget.CAMERA else DragTarget.CAMERA
        state.info(f"drag moves the {state.drag_target.value}")
    elif action is Action.PAUSE:
        st.toggle_animation(state)
    elif action is Action.ADD_LIGHT:
        st.add_light(state)
    elif action is Action.REMOVE_LIGHT:
        st.remove_light(state)
    elif action in (Action.NEXT_LIGHT, Action.PREVIOUS_LIGHT):
        step = 1 if action is Action.NEXT_LIGHT else -1
        state.selected = (state.selected + step) % len(state.lights)
    elif action in (Action.BRIGHTER, Action.DARKER):
        st.set_exposure(state, state.exposure_stops + (0.25 if action is Action.BRIGHTER else -0.25))
    elif action is Action.NEXT_GEOMETRY:
        order = [Geometry.PLANE, Geometry.TEAPOT, Geometry.SPHERE]
        current = order.index(state.geometry) if state.geometry in order else -1
        st.set_geometry(state, order[(current + 1) % len(order)])
    elif action is Action.CLOSE:
        if state.show_help:
            state.show_help = False
        else:
            state.message = None
    elif action is Action.QUIT:
        state.requests.append(st.Quit())


def near_divider(state: ViewerState, rect: ViewRect, p: tuple[float, float]) -> bool:
    """Is ``p`` on the split divider (split mode only)?"""
    return state.mode is Mode.SPLIT and rect.contains(p) and abs(p[0] - rect.divider_x(state.split)) <= st.DIVIDER_GRAB


def handle_input(state: ViewerState, inp: InputFrame, rect: ViewRect, extent: tuple[float, float]) -> None:
    """Apply one frame of input to ``state``; ``rect`` is the view, ``extent`` the plane's half size."""
    if not inp.captured_keys:
        for action in inp.actions:
            apply_action(state, action)
    p = inp.mouse
    inside = rect.contains(p) and not inp.captured_mouse
    plane = state.geometry is Geometry.PLANE
    if inp.double_clicked and inside and not near_divider(state, rect, p):
        st.reset_camera(state)
        state.drag = None
        return
    if inp.pressed and inside:
        if near_divider(state, rect, p):
            kind = DragKind.DIVIDER
        elif inp.shift or state.drag_target is DragTarget.LIGHT:
            kind = DragKind.LIGHT
            st.point_light_at(state, rect, p)
        else:
            kind = DragKind.CAMERA
        state.drag = st.ActiveDrag(kind, p)
    elif inp.other_pressed and inside:
        kind = DragKind.CAMERA if plane else DragKind.LIGHT
        if kind is DragKind.LIGHT:
            st.point_light_at(state, rect, p)
        state.drag = st.ActiveDrag(kind, p)
    elif state.drag is not None and (inp.down or inp.other_down):
        dx, dy = p[0] - state.drag.last[0], p[1] - state.drag.last[1]
        if state.drag.kind is DragKind.DIVIDER:
            state.split = min(max((p[0] - rect.x) / rect.w, 0.0), 1.0)
        elif state.drag.kind is DragKind.LIGHT:
            st.point_light_at(state, rect, p)
        elif plane:
            st.pan_by(state, rect, extent, dx, dy)
        else:
            st.orbit_by(state, dx, dy)
        state.drag.last = p
    if state.drag is not None and (
        inp.released or not (inp.down or inp.other_down or inp.pressed or inp.other_pressed)
    ):
        state.drag = None
    if inp.wheel and inside:
        st.zoom_by(state, rect, extent, inp.wheel, p)


def drag_frames(
    start: tuple[float, float], end: tuple[float, float], steps: int = 4, shift: bool = False, other: bool = False
) -> list[InputFrame]:
    """Input frames of a drag from ``start`` to ``end`` with the left button (``other``: the right),
    pressed on the first frame, moved in ``steps``, released on the last (for tests and scripts)."""
    frames = [
        InputFrame(mouse=start, pressed=not other, down=not other, other_pressed=other, other_down=other, shift=shift)
    ]
    for k in range(1, steps + 1):
        t = k / steps
        p = (start[0] + t * (end[0] - start[0]), start[1] + t * (end[1] - start[1]))
        frames.append(InputFrame(mouse=p, down=not other, other_down=other, shift=shift))
    frames.append(InputFrame(mouse=end, released=True, shift=shift))
    return frames


#: the most imgui frames one viewer frame runs to take the input queued since the last
MAX_INPUT_PASSES = 256


def new_frame_one_key_change() -> None:
    """``imgui.new_frame()`` handed imgui's queued input up to its second key event; the events from
    there wait in the queue for the next frame. Every key change is then seen by a frame of its
    own, with the characters typed after it: a shortcut sees its modifiers (Ctrl+A with Ctrl let go
    before A), a key tapped within one frame is pressed in one and released in the next."""
    from imgui_bundle import imgui

    queue = imgui.get_current_context().input_events_queue
    keys = [i for i, event in enumerate(queue) if event.type == imgui.internal.InputEventType.key]
    cut = keys[1] if len(keys) > 1 else len(queue)
    held = type(queue)()  # a copy of the events from the cut (the queue's items are views into it)
    for i in range(cut, len(queue)):
        held.push_back(queue[i])
    for _ in range(cut, len(queue)):
        queue.pop_back()
    imgui.new_frame()
    for event in held:  # after what imgui left of this frame's part, in their order
        queue.push_back(event)


def input_queued() -> bool:
    """Does imgui's queue hold input no frame has taken yet?"""
    from imgui_bundle import imgui

    return len(imgui.get_current_context().input_events_queue) > 0


def read_imgui_input() -> InputFrame:
    """This frame's input as imgui has it (call between ``imgui.new_frame()`` and the panels)."""
    from imgui_bundle import imgui

    io = imgui.get_io()
    ctrl, shift = io.key_ctrl, io.key_shift
    actions = []
    for binding in keys():
        if binding.takes(shift, ctrl) and any(imgui.is_key_pressed(getattr(imgui.Key, k), False) for k in binding.keys):
            actions.append(binding.action)
    pos = io.mouse_pos
    right = imgui.MouseButton_.right.value
    middle = imgui.MouseButton_.middle.value
    return InputFrame(
        mouse=(float(pos.x), float(pos.y)),
        pressed=imgui.is_mouse_clicked(0),
        down=imgui.is_mouse_down(0),
        released=imgui.is_mouse_released(0),
        double_clicked=imgui.is_mouse_double_clicked(0),
        other_pressed=imgui.is_mouse_clicked(right) or imgui.is_mouse_clicked(middle),
        other_down=imgui.is_mouse_down(right) or imgui.is_mouse_down(middle),
        wheel=float(io.mouse_wheel),
        shift=shift,
        ctrl=ctrl,
        actions=tuple(actions),
        captured_mouse=io.want_capture_mouse,
        captured_keys=io.want_capture_keyboard or io.want_text_input,
    )
