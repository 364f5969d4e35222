"""The panels: small GUI functions, each drawing one part of :class:`ViewerState` with imgui.

Each function takes the state, draws its widgets and changes the state in place; anything that
needs GL (opening a file, writing a screenshot) it asks for with a request (see
``cbm.viewer.ui.state``).  The only module of the viewer's UI that calls imgui widgets.

Longer than 500 lines on purpose: one small function per panel of the sidebar, side by side;
they share only the widget helpers at the top.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
from imgui_bundle import ImVec2, ImVec4, imgui, imgui_ctx
from imgui_bundle.im_col32 import IM_COL32

from cbm.fitting.core.lights import MAX_LIGHTS
from cbm.fitting.models import registry
from cbm.fitting.models.enhance import Enhance
from cbm.fitting.models.views import Mode
from cbm.viewer.choices import Filter
from cbm.viewer.frame_spec import heat_value
from cbm.viewer.ui import state as st
from cbm.viewer.ui.input import MOUSE_HELP, describe, keys, near_divider
from cbm.viewer.ui.state import DragKind, DragTarget, Geometry, Level, ViewerState

ERROR_COLOUR = ImVec4(1.0, 0.45, 0.4, 1.0)
INFO_COLOUR = ImVec4(0.6, 0.85, 1.0, 1.0)
#: the status bar's colour of each kind of message; a question is in the normal text colour
MESSAGE_COLOURS = {Level.ERROR: ERROR_COLOUR, Level.INFO: INFO_COLOUR}
#: helpers portable_file_dialogs runs on Linux; without one (and a desktop) it cannot show a dialog
DIALOG_HELPERS = ("zenity", "kdialog", "matedialog", "qarma")


def _note(text: str) -> None:
    """Greyed, wrapped text: hints under widgets."""
    with imgui_ctx.push_text_wrap_pos(0.0):
        imgui.text_disabled(text)


def _number(label: str, value: float, lo: float, hi: float, fmt: str, flags: int = 0) -> tuple[bool, float]:
    """A number in [lo, hi]: drag it sideways, or Ctrl+click (double-click) and type it. (imgui's
    slider drew its handle over the number.) Its frame holds the widest number of the range, its
    unit with it (:func:`_label`)."""
    speed = (hi - lo) / 300.0
    needs = max(_text_width(fmt % v) for v in (lo, hi)) + 2.0 * imgui.get_style().frame_padding.x
    label = _label(label, needs)
    return imgui.drag_float(label, value, speed, lo, hi, fmt, flags | imgui.SliderFlags_.always_clamp)


def _combo(label: str, index: int, names: list[str]) -> tuple[bool, int]:
    """A choice among ``names``, its frame as wide as the widest of them (:func:`_label`)."""
    needs = max(map(_text_width, names)) + 2.0 * imgui.get_style().frame_padding.x + imgui.get_frame_height()
    return imgui.combo(_label(label, needs), index, names)


def _label(label: str, needs: float) -> str:
    """The label for a widget whose frame needs ``needs`` pixels: ``label``, beside it, where the
    panel's label column (:func:`label_room`) leaves the frame that much; else the label on a line
    of its own and the widget under it across the panel ("##" + label, no label beside it)."""
    if imgui.calc_item_width() >= needs:
        return label
    imgui.text(label.split("##")[0])
    imgui.set_next_item_width(RIGHT_EDGE)
    return f"##{label}"


#: an item width that reaches the panel's right edge (a negative one leaves that many pixels)
RIGHT_EDGE = -1e-6


def _text_width(text: str) -> float:
    """Pixels ``text`` takes, what follows "##" in a label not shown."""
    return imgui.calc_text_size(text, True).x


def _box_width(label: str) -> float:
    """Pixels a checkbox or radio button takes with its label."""
    return imgui.get_frame_height() + imgui.get_style().item_inner_spacing.x + _text_width(label)


def _button_width(label: str) -> float:
    return _text_width(label) + 2.0 * imgui.get_style().frame_padding.x


def _flow(width: float) -> None:
    """Put the next item, ``width`` pixels wide, beside the last one where the line has room for
    it, else under it (call right after the last item)."""
    right = imgui.get_cursor_screen_pos().x + imgui.get_content_region_avail().x
    if imgui.get_item_rect_max().x + imgui.get_style().item_spacing.x + width <= right:
        imgui.same_line()


def _fitting(room: float, *captions: str) -> str:
    """The first of ``captions`` (the fullest first) at most ``room`` pixels wide, else the last."""
    return next((c for c in captions if _text_width(c) <= room), captions[-1])


def _fitting_label(room: float, *captions: str) -> str:
    """:func:`_fitting` as a widget's label, its id the fullest caption's whichever is shown."""
    caption = _fitting(room, *captions)
    return caption if caption == captions[0] else f"{caption}###{captions[0]}"


def _button(*captions: str, beside: bool = False) -> bool:
    """A button under the fullest of ``captions`` that fits the panel's width (the fullest in its
    tooltip where it is shortened); ``beside``: on the last item's line where it fits there."""
    pad = 2.0 * imgui.get_style().frame_padding.x
    label = _fitting_label(imgui.get_content_region_avail().x - pad, *captions)
    if beside:
        _flow(_button_width(label))
    pressed = imgui.button(label)
    if label != captions[0]:
        imgui.set_item_tooltip(captions[0])
    return pressed


def azimuth_shown(azimuth: float, decimals: int = 0) -> float:
    """``azimuth`` degrees as shown to ``decimals`` decimals, in [0, 360): 359.7 shows as 0."""
    return round(azimuth, decimals) % 360.0


def _parts_fitting(room: float, parts: list[str]) -> str:
    """``parts`` spaced by two spaces where they fit ``room`` pixels, else by one, else as many of
    the first of them as fit so (at least the first)."""
    full = "  ".join(parts)
    if _text_width(full) <= room:
        return full
    for n in range(len(parts), 1, -1):
        text = " ".join(parts[:n])
        if _text_width(text) <= room:
            return text
    return parts[0]


def _u32(r: float, g: float, b: float, a: float = 1.0) -> int:
    return IM_COL32(*(int(round(255 * min(max(v, 0.0), 1.0))) for v in (r, g, b, a)))


def native_dialogs_available(null_platform: bool) -> bool:
    """Can portable_file_dialogs show a dialog here: a desktop session and a helper program?"""
    if null_platform or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    return any(shutil.which(h) for h in DIALOG_HELPERS)


# --------------------------------------------------------------------------------------------------
# the sidebar


def sidebar(state: ViewerState) -> None:
    """All panels, in a column at the window's left edge, as wide as ``state.sidebar_width`` where
    the window leaves the room (``view_rect``); dragging its right edge sets that width."""
    w, h = state.window_size
    lo, hi = st.sidebar_limits(w)
    shown = state.view_rect.x
    imgui.set_next_window_pos(ImVec2(0.0, 0.0), imgui.Cond_.always)
    imgui.set_next_window_size(ImVec2(shown, float(h)), imgui.Cond_.always)
    imgui.set_next_window_size_constraints(ImVec2(lo, float(h)), ImVec2(hi, float(h)))
    flags = (
        imgui.WindowFlags_.no_move
        | imgui.WindowFlags_.no_collapse
        | imgui.WindowFlags_.no_title_bar
        | imgui.WindowFlags_.no_saved_settings
    )
    with imgui_ctx.begin("cbm view##sidebar", None, flags) as window:
        width = float(imgui.get_window_width())
        if abs(width - shown) >= 1.0:  # its edge dragged (imgui keeps whole pixels)
            state.sidebar_width = width
        if window:
            imgui.text("cbm view")
            hint = "H: help   Tab: hide panels"
            _flow(_text_width(hint))
            _note(hint)
            if not disk_pinned(state):  # a short window: the disk scrolls with the Lights panel
                _panels(state)
            else:  # the panels scroll; the light disk stays pinned under them
                pad = pinned_pad_size(state, imgui.get_content_region_avail().x)
                with imgui_ctx.begin_child("##panels", ImVec2(0.0, -pinned_footer(state, pad))):
                    _panels(state)
                imgui.separator_text(f"light {state.selected + 1}" if state.selected_light is not None else "lights")
                direction_pad(state, pad)


def _panels(state: ViewerState) -> None:
    """The panels, one under the other, their widgets leaving their labels the room they need."""
    with imgui_ctx.push_item_width(-label_room()):  # (each window has its own item width)
        _each_panel(state)


def _each_panel(state: ViewerState) -> None:
    model_panel(state)
    view_panel(state)
    lights_panel(state)
    geometry_panel(state)
    screenshot_panel(state)
    stats_panel(state)


#: windows at least this tall keep the light disk pinned under the scrolling panels
PIN_DISK_MIN_HEIGHT = 600.0


def disk_pinned(state: ViewerState) -> bool:
    return state.window_size[1] >= PIN_DISK_MIN_HEIGHT


def pinned_pad_size(state: ViewerState, width: float) -> float:
    """The pinned light disk: the panel's width, at most 280 px, and at most 30% of the window's
    height so that the panels above keep room to scroll."""
    return max(min(width, 280.0, 0.3 * state.window_size[1]), 80.0)


def pinned_footer(state: ViewerState, pad: float) -> float:
    """Pixels under the scrolling panels that the pinned disk takes: its caption, the disk ``pad``
    pixels tall and its note wrapped to the panel's width, imgui's spacing before each."""
    style = imgui.get_style()
    caption = imgui.get_font_size() + 2.0 * style.separator_text_padding.y
    note = imgui.calc_text_size(pad_note(state), False, imgui.get_content_region_avail().x).y
    return caption + pad + note + 3.0 * style.item_spacing.y


#: the labels shown beside widgets in the panels: the widest sets the label column
LABELS = ("component (C)", "IC view (I)", "exposure", "rendering", "divider", "diff range", "left", "right")
LABELS += ("azimuth", "elevation", "x (right)", "y (up)", "intensity", "colour", "zoom", "distance")


def label_room() -> float:
    """Pixels the widest label needs beside its widget (with imgui's spacing before it)."""
    return max(imgui.calc_text_size(label).x for label in LABELS) + 2.0 * imgui.get_style().item_inner_spacing.x


def status_bar(state: ViewerState) -> None:
    """The bar under the view, fixed: the last message (errors stay until dismissed, information
    fades after a few seconds, a question stays with its buttons until answered), the frame rate at
    the right. Nothing above it moves when a message comes or goes."""
    w, h = state.window_size
    rect = state.view_rect
    imgui.set_next_window_pos(ImVec2(rect.x, float(h) - st.STATUS_BAR), imgui.Cond_.always)
    imgui.set_next_window_size(ImVec2(rect.w, st.STATUS_BAR), imgui.Cond_.always)
    flags = (
        imgui.WindowFlags_.no_decoration
        | imgui.WindowFlags_.no_move
        | imgui.WindowFlags_.no_saved_settings
        | imgui.WindowFlags_.no_focus_on_appearing
        | imgui.WindowFlags_.no_bring_to_front_on_focus
    )
    with imgui_ctx.push_style_var(imgui.StyleVar_.window_padding, ImVec2(6.0, 3.0)):
        with imgui_ctx.begin("##status", None, flags) as window:
            if not window:
                return
            msg = state.message
            if msg is not None and msg.expired(time.monotonic()):
                state.message = msg = None
            job = state.fitting
            if job is not None:  # a background fit: its progress instead of a message
                imgui.progress_bar(
                    job.fraction, ImVec2(min(rect.w * 0.5, 320.0), 0.0), f"{job.stage} {job.fraction:.0%}"
                )
                imgui.same_line()
                imgui.text(job.title)
                msg = None
            elif state.fit_offer is not None and msg is not None and msg.level is Level.QUESTION:
                fit_answers(state, state.fit_offer)
            style = imgui.get_style()
            dismiss = _button_width("x") + style.item_spacing.x if msg is not None and msg.level is Level.ERROR else 0.0
            needs = _text_width(msg.text) if msg is not None else 0.0
            rate, room = frame_rate_fitting(state, rect.w - imgui.get_cursor_pos_x() - dismiss, needs)
            if msg is not None:
                if msg.level is Level.ERROR and imgui.small_button("x##dismiss"):
                    state.message = None
                if msg.level is Level.ERROR:
                    imgui.same_line()
                text = msg.text
                while text and _text_width(text + "...") > room:  # one line: the end gives way
                    text = text[: max(len(text) - 4, 0)]
                shown = msg.text if needs <= room else text + "..."
                colour = MESSAGE_COLOURS.get(msg.level) or imgui.get_style_color_vec4(imgui.Col_.text)
                with imgui_ctx.push_style_color(imgui.Col_.text, colour):
                    imgui.text(shown)
                if shown != msg.text and imgui.is_item_hovered():
                    wrapped_tooltip(state, msg.text)
            if rate:
                imgui.same_line(max(rect.w - _text_width(rate) - 8.0, 0.0))
                imgui.text_disabled(rate)


def frame_rate_fitting(state: ViewerState, room: float, needs: float) -> tuple[str, float]:
    """The frame rate the status bar shows beside a message ``needs`` pixels wide, in a bar with
    ``room`` pixels left, and the room it leaves the message: in full, shortened, or not at all
    where the message needs the room (the Performance panel shows it too)."""
    fps, ms = state.stats.fps, state.stats.frame_ms
    gap = 2.0 * imgui.get_style().item_spacing.x + 8.0
    rates = (f"{fps:5.1f} fps  {ms:6.2f} ms", f"{fps:.0f} fps")
    for rate in rates:
        left = room - _text_width(rate) - gap
        if needs <= left:
            return rate, left
    return "", room - 8.0


def wrapped_tooltip(state: ViewerState, text: str) -> None:
    """A tooltip for the item hovered, ``text`` wrapped to fit the window (imgui keeps a tooltip
    inside the window; an unwrapped line longer than it runs off)."""
    width = min(state.window_size[0] - 4.0 * imgui.get_style().window_padding.x, 36.0 * imgui.get_font_size())
    with imgui_ctx.begin_tooltip() as shown:
        if shown:
            imgui.push_text_wrap_pos(max(width, 40.0))
            imgui.text_unformatted(text)
            imgui.pop_text_wrap_pos()


def fit_answers(state: ViewerState, question: st.FitQuestion) -> None:
    """The buttons that answer the question in the status bar (its text follows them), each
    saying what it does; Enter, outside a text field, takes the first (the default)."""
    keys = (imgui.Key.enter, imgui.Key.keypad_enter)
    enter = not imgui.get_io().want_text_input and any(imgui.is_key_pressed(k, False) for k in keys)
    for k, choice in enumerate(question.choices()):
        if imgui.small_button(choice.label) or (k == 0 and enter):
            st.answer(state, choice)
        lo, hi = imgui.get_item_rect_min(), imgui.get_item_rect_max()
        state.widgets[f"fit_choice_{k}"] = (lo.x, lo.y, hi.x, hi.y)  # where it is: scripted sessions click it
        if imgui.is_item_hovered(imgui.HoveredFlags_.for_tooltip):
            wrapped_tooltip(state, choice.says)
        imgui.same_line()


#: metadata that marks an imported RTI file, and what to call it
IMPORTED = {"ptm_file": "an HP .ptm", "rti_file": "an HSH .rti", "relight": "a relight web-format folder"}


def model_panel(state: ViewerState) -> None:
    """File name, size, metadata and fit errors; open another file."""
    if not imgui.collapsing_header("Model", imgui.TreeNodeFlags_.default_open):
        return
    model = state.model
    if model is not None:
        h, w = model.shape
        meta = model.meta
        imgui.text_wrapped(state.model_name)
        imported = next((kind for key, kind in IMPORTED.items() if key in meta), None)
        values = "display values" if imported else f"{'sRGB' if model.color_space == 'srgb' else 'linear'} photos"
        _note(f"{w} x {h}, {', '.join(registry.kind(m).title for m in model.models)}, {values}")
        source = meta.get("source")
        if imported:
            imgui.text_wrapped(f"imported from {source} ({imported}, display space: as RTI viewers show it)")
        else:
            if source:
                imgui.text_wrapped(f"fitted from {source}")
            imgui.text_wrapped(
                f"{len(state.capture_lights())} capture lights, separation "
                f"{meta.get('separation', '?')}, scale {meta.get('scale', '?')}"
            )
        for name in model.models:
            kind = registry.kind(name)
            if kind.describe(model):
                imgui.text_wrapped(f"{kind.title}: {kind.describe(model)}")
        for name, errors in (meta.get("errors") or {}).items():
            if isinstance(errors, dict):
                text = ", ".join(
                    f"{k} {v:.4f}" if isinstance(v, (int, float)) else f"{k} {v}" for k, v in errors.items()
                )
                imgui.text_wrapped(f"{name.upper()}: {text}")
    _path_opener(
        state,
        "model",
        "Open",
        -60.0,
        "path of a model file (.exr) to open",
        st.OpenModel,
        "Open a cbm model",
        ["OpenEXR model", "*.exr", "All files", "*"],
    )
    if state.recent and imgui.tree_node("Recent files"):
        for k, path in enumerate(state.recent):
            if imgui.selectable(f"{path.name}##recent{k}", False)[0]:
                state.requests.append(st.OpenModel(path))
            imgui.set_item_tooltip(str(path))
        imgui.tree_pop()


def _path_opener(
    state: ViewerState,
    kind: str,
    button: str,
    width: float,
    tooltip: str,
    request,
    dialog_title: str,
    patterns: list[str],
) -> None:
    """A path field (``state.<kind>_path_input``) with an Open button, and Browse... where native
    dialogs exist; opening queues ``request(path)``."""
    attr = f"{kind}_path_input"
    imgui.set_next_item_width(width)
    entered, value = imgui.input_text(f"##{kind}_path", getattr(state, attr), imgui.InputTextFlags_.enter_returns_true)
    setattr(state, attr, value)
    lo, hi = imgui.get_item_rect_min(), imgui.get_item_rect_max()
    state.widgets[f"{kind}_path"] = (lo.x, lo.y, hi.x, hi.y)  # where it is: scripted sessions click it
    imgui.set_item_tooltip(tooltip)
    imgui.same_line()
    if imgui.button(button) or entered:
        st.request_open(state, value, request, kind)
    if state.can_browse and imgui.button(f"Browse...##{kind}") and state.dialog is None:
        _start_dialog(state, kind, dialog_title, patterns)


def pair_panel(state: ViewerState) -> None:
    """The two models split and diff compare, chosen among the file's."""
    have = list(state.model.models)
    left, right = state.pair
    names = [registry.kind(m).title for m in have]
    changed_l, i = _combo("left", have.index(left) if left in have else 0, names)
    changed_r, j = _combo("right", have.index(right) if right in have else 0, names)
    if changed_l or changed_r:
        st.set_pair(state, have[i], have[j])


def view_panel(state: ViewerState) -> None:
    """Mode (every model the registry holds, split, diff), component, exposure, filtering."""
    if not imgui.collapsing_header("View", imgui.TreeNodeFlags_.default_open):
        return
    available = state.available_modes()
    for i, mode in enumerate(Mode.all()):
        if i and i != 4:  # the single models after the first four, on a row of their own
            _flow(_box_width(mode.label))
        imgui.begin_disabled(mode not in available)
        if imgui.radio_button(mode.label, state.mode is mode):
            st.set_mode(state, mode)
        imgui.end_disabled()
        needs = " and ".join(mode.models_of(state.pair))
        imgui.set_item_tooltip(f"key {i + 1}" if mode in available else f"needs {needs}")
    if state.mode.compares and state.model is not None:
        pair_panel(state)
    options = list(state.components)
    names = ["full" if c is None else c.value for c in options]
    changed, index = _combo("component (C)", options.index(state.component), names)
    if changed:
        st.set_component(state, options[index])
    ic_names = ["off", *(f"ICA {k}" for k in range(1, st.IC_VIEWS + 1))]
    changed, k = _combo("IC view (I)", state.ic_view, ic_names)
    if changed:
        st.set_ic_view(state, k)
    imgui.set_item_tooltip("FastICA of the view's R, G, B: one independent component in grey, instead of the render")
    changed, stops = _number("exposure", state.exposure_stops, *st.EXPOSURE_LIMITS, "%+.2f stops")
    if changed:
        st.set_exposure(state, stops)
    room = imgui.get_content_region_avail().x - _box_width("")
    changed, linear = imgui.checkbox(_fitting_label(room, "linear filtering", "linear"), state.filter is Filter.LINEAR)
    if changed:
        state.filter = Filter.LINEAR if linear else Filter.NEAREST
    imgui.set_item_tooltip("off: nearest texels (one texel per pixel at zoom 1, the fastest); on: trilinear")
    if state.mode is Mode.SPLIT:
        _, state.split = _number("divider", state.split, 0.0, 1.0, "%.2f")
        _note(f"{state.pair[0].upper()} left, {state.pair[1].upper()} right; drag the divider in the view")
    if state.mode is Mode.DIFF:
        _, state.diff_range = _number("diff range", state.diff_range, 0.01, 1.0, "%.2f", imgui.SliderFlags_.logarithmic)
        _note(f"white = |{state.pair[1].upper()} - {state.pair[0].upper()}| of this much (display units)")
    enhance_section(state)


def enhance_section(state: ViewerState) -> None:
    """RTIViewer's rendering modes under their names (Default, Diffuse Gain, Specular Enhancement,
    Normals, Image Unsharp Masking) in one list, and the parameters of the one shown; one the
    current model and mode cannot show is there, disabled, its tooltip saying whose it is."""
    now = st.rendering_mode(state)
    if not imgui.begin_combo("rendering", now):
        imgui.set_item_tooltip("RTIViewer's rendering modes; the enhancements are for PTM or CBM mode")
        lo, hi = imgui.get_item_rect_min(), imgui.get_item_rect_max()
        state.widgets["rendering"] = (lo.x, lo.y, hi.x, hi.y)  # where it is: scripted sessions click it
    else:
        for name, why_not in st.rendering_mode_choices(state):
            imgui.begin_disabled(why_not is not None)
            if imgui.selectable(name, name == now)[0]:
                st.set_rendering_mode(state, name)
            imgui.end_disabled()
            if why_not is not None and imgui.is_item_hovered(imgui.HoveredFlags_.allow_when_disabled):
                imgui.set_tooltip(why_not)
            lo, hi = imgui.get_item_rect_min(), imgui.get_item_rect_max()
            state.widgets[f"rendering:{name}"] = (lo.x, lo.y, hi.x, hi.y)
        imgui.end_combo()
    current = state.enhance if state.enhance in state.enhance_options else None
    p = state.enhance_params
    if current is Enhance.SPECULAR:
        _, kd = _number("kd", p.kd, 0.0, 1.0, "%.2f")
        _, ks = _number("ks", p.ks, 0.0, 1.0, "%.2f")
        _, exponent = _number("exponent", p.exponent, 1.0, 150.0, "%.0f", imgui.SliderFlags_.logarithmic)
        p = dataclasses.replace(p, kd=kd, ks=ks, exponent=exponent)
    elif current is Enhance.DIFFUSE_GAIN:
        _, gain = _number("gain", p.gain, 1.0, 10.0, "%.1f")
        p = dataclasses.replace(p, gain=gain)
    elif current is Enhance.UNSHARP:
        _, amount = _number("amount", p.amount, 0.0, 4.0, "%.2f")
        _, sigma = _number("sigma (px)", p.sigma, 0.5, 5.0, "%.1f")
        p = dataclasses.replace(p, amount=amount, sigma=sigma)
    state.enhance_params = p


def lights_panel(state: ViewerState) -> None:
    """The lights: add, remove, select; the selected one's direction pad, colour, intensity, animation."""
    if not imgui.collapsing_header("Lights", imgui.TreeNodeFlags_.default_open):
        return
    imgui.begin_disabled(len(state.lights) >= MAX_LIGHTS)
    if _button("Add (A)"):
        st.add_light(state)
    imgui.end_disabled()
    imgui.begin_disabled(len(state.lights) <= 1)
    if _button("Remove (Del)", beside=True):
        st.remove_light(state)
    imgui.end_disabled()
    if _button("Reset##lights", beside=True):
        st.reset_lights(state)
    _flow(_box_width("pause"))
    _, state.paused = imgui.checkbox("pause", state.paused)
    for i, light in enumerate(state.lights):
        with imgui_ctx.push_id(i):
            _, light.enabled = imgui.checkbox("##on", light.enabled)
            imgui.same_line()
            r, g, b = light.colour
            imgui.color_button("##swatch", ImVec4(r, g, b, 1.0), imgui.ColorEditFlags_.no_tooltip)
            imgui.same_line()
            az, el = light.azimuth, light.elevation
            parts = [f"{i + 1:2d}", f"az {azimuth_shown(az):3.0f}", f"el {el:3.0f}", f"x{light.intensity:.2f}"]
            parts += ["orbit"] * light.animate + ["point"] * light.point
            label = _parts_fitting(imgui.get_content_region_avail().x, parts)
            if imgui.selectable(label, i == state.selected)[0]:
                state.selected = i
            if label != "  ".join(parts):
                imgui.set_item_tooltip("  ".join(parts))
    light = state.selected_light
    if light is None:
        return
    if disk_pinned(state):
        room = imgui.get_content_region_avail().x - 2.0 * imgui.get_style().separator_text_padding.x
        name = f"light {state.selected + 1}"
        imgui.separator_text(_fitting(room, f"{name} (its disk is pinned below)", f"{name} (disk below)", name))
    else:
        imgui.separator_text(f"light {state.selected + 1}")
        direction_pad(state, min(imgui.get_content_region_avail().x, 280.0))
    moved_az, az = _number("azimuth", light.azimuth, 0.0, 360.0, "%.1f deg")  # in the pad's frame: the view's
    moved_el, el = _number("elevation", light.elevation, -90.0, 90.0, "%.1f deg")
    if moved_az or moved_el:
        light.azimuth, light.elevation = az, el
    x, y, _ = light.direction
    moved_x, x = _number("x (right)", float(x), -1.0, 1.0, "%.3f")
    moved_y, y = _number("y (up)", float(y), -1.0, 1.0, "%.3f")
    if moved_x or moved_y:
        st.set_light_xy(light, x, y)
    _, light.intensity = _number("intensity", light.intensity, 0.0, 4.0, "%.2f")
    changed, colour = imgui.color_edit3("colour", list(light.colour), imgui.ColorEditFlags_.float)
    if changed:
        light.colour = tuple(float(c) for c in colour)
    _, light.animate = imgui.checkbox("orbit", light.animate)
    imgui.same_line()
    imgui.set_next_item_width(-1.0)
    _, light.speed = _number("##speed", light.speed, -180.0, 180.0, "%.0f deg/s")
    _, light.point = imgui.checkbox("point light", light.point)
    if light.point:
        imgui.same_line()
        imgui.set_next_item_width(-1.0)
        _, light.distance = _number("##distance", light.distance, 0.5, 10.0, "at %.2f")


def direction_pad(state: ViewerState, size: float) -> None:
    """The hemisphere of directions seen from above (x right, y up, centre = +z): drag a point on
    it to aim the selected light; a press near another light's dot selects that light first.
    Grey dots: the lights of the photos the model was fitted from."""
    size = max(size, 80.0)
    origin = imgui.get_cursor_screen_pos()
    imgui.invisible_button("##direction_pad", ImVec2(size, size))
    cx, cy = origin.x + size / 2.0, origin.y + size / 2.0
    radius = size / 2.0 - 6.0

    def to_screen(d) -> tuple[float, float]:  # d in the world's frame, shown in the view's
        return st.pad_point(st.view_direction(state, d), (cx, cy), radius)

    mouse = imgui.get_io().mouse_pos
    if imgui.is_item_activated():
        st.pad_press(state, (mouse.x, mouse.y), (cx, cy), radius)
    elif imgui.is_item_active():
        st.pad_drag(state, (mouse.x, mouse.y), (cx, cy), radius)
    if imgui.is_item_deactivated():
        state.pad_grab = None
    dl = imgui.get_window_draw_list()
    dl.add_circle_filled(ImVec2(cx, cy), radius, _u32(0.12, 0.13, 0.16), 64)
    taken = light_marks(state, (cx, cy), radius)
    for elevation in (30.0, 60.0):
        r = radius * math.cos(math.radians(elevation))
        dl.add_circle(ImVec2(cx, cy), r, _u32(0.3, 0.3, 0.35), 48)
        text = f"{elevation:.0f}"  # elevation, degrees
        size = imgui.calc_text_size(text)
        x, y, _, _ = ring_label_box((cx, cy), r, (size.x, size.y), taken)
        dl.add_text(ImVec2(x, y), _u32(0.5, 0.5, 0.55), text)
    dl.add_circle(ImVec2(cx, cy), radius, _u32(0.6, 0.6, 0.65), 64, 1.5)
    dl.add_line(ImVec2(cx - radius, cy), ImVec2(cx + radius, cy), _u32(0.3, 0.3, 0.35))
    dl.add_line(ImVec2(cx, cy - radius), ImVec2(cx, cy + radius), _u32(0.3, 0.3, 0.35))
    for d in state.capture_lights():
        if st.view_direction(state, d)[2] > 0:
            dl.add_circle_filled(ImVec2(*to_screen(d)), 2.0, _u32(0.55, 0.55, 0.55, 0.8))
    for i, lt in enumerate(state.lights):
        d = lt.direction
        p = ImVec2(*st.pad_point(d, (cx, cy), radius))
        col = _u32(*lt.colour, 1.0 if lt.enabled else 0.35)
        if d[2] > 0 and lt.enabled:
            dl.add_circle_filled(p, 5.0, col)
        else:  # off, or below the surface (lights nothing on the plane): a ring only
            dl.add_circle(p, 5.0, col, 0, 1.5)
        if i == state.selected:
            dl.add_circle(p, 8.0, _u32(1.0, 1.0, 1.0), 0, 1.5)
        dl.add_text(ImVec2(p.x + 7.0, p.y - 7.0), _u32(0.85, 0.85, 0.85), str(i + 1))
    _note(pad_note(state))


#: where on its ring an elevation's label may go (degrees counter-clockwise from the pad's right),
#: the first clear of every light's dot and number taken
RING_LABEL_ANGLES = (90.0, 135.0, 45.0, 180.0, 0.0, 225.0, 315.0, 270.0)
#: half the size of the box a light's dot and its selection ring take on the pad (pixels)
DOT_REACH = 9.0

Box = tuple[float, float, float, float]


def light_marks(state: ViewerState, centre: tuple[float, float], radius: float) -> list[Box]:
    """The boxes (x0, y0, x1, y1) each light's dot and number take on the pad."""
    boxes = []
    for i, lt in enumerate(state.lights):
        x, y = st.pad_point(lt.direction, centre, radius)
        w, h = imgui.calc_text_size(str(i + 1))
        boxes.append((x - DOT_REACH, y - DOT_REACH, x + DOT_REACH, y + DOT_REACH))
        boxes.append((x + 7.0, y - 7.0, x + 7.0 + w, y - 7.0 + h))  # its number, as direction_pad draws it
    return boxes


def ring_label_box(centre: tuple[float, float], r: float, size: tuple[float, float], taken: list[Box]) -> Box:
    """The box of a ring's label (``size`` pixels) just inside the ring of radius ``r``: where the first
    of :data:`RING_LABEL_ANGLES` leaves it clear of every box ``taken`` (the lights'), else at the top."""

    def box(angle: float) -> Box:  # just inside the ring, centred on its radius at ``angle``
        a, inside = math.radians(angle), r - 0.5 * max(size) - 2.0
        x, y = centre[0] + inside * math.cos(a) - 0.5 * size[0], centre[1] - inside * math.sin(a) - 0.5 * size[1]
        return x, y, x + size[0], y + size[1]

    def clear(b: Box) -> bool:
        return all(b[2] <= t[0] or t[2] <= b[0] or b[3] <= t[1] or t[3] <= b[1] for t in taken)

    return next((b for b in map(box, RING_LABEL_ANGLES) if clear(b)), box(RING_LABEL_ANGLES[0]))


def pad_note(state: ViewerState) -> str:
    """The note under the direction pad: its axes."""
    return "x right, y up, centre toward the camera" + ("" if state.geometry is Geometry.PLANE else " (the view's)")


def geometry_panel(state: ViewerState) -> None:
    """Plane, teapot, sphere or a mesh file; the camera; what a drag moves."""
    lead = imgui.get_font_size() + 2.0 * imgui.get_style().frame_padding.x  # the header's arrow
    room = imgui.get_content_region_avail().x - lead
    if not imgui.collapsing_header(_fitting_label(room, "Geometry and camera", "Geometry")):
        return
    for i, geometry in enumerate((Geometry.PLANE, Geometry.TEAPOT, Geometry.SPHERE)):
        if i:
            _flow(_box_width(geometry.value))
        if imgui.radio_button(geometry.value, state.geometry is geometry):
            st.set_geometry(state, geometry)
    if state.geometry is Geometry.FILE:
        imgui.text(f"mesh: {state.mesh_name}")
    _path_opener(
        state,
        "mesh",
        "Open mesh",
        -96.0,
        "OBJ, PLY or glTF file with texture coordinates",
        st.OpenMesh,
        "Open a mesh with UVs",
        ["Meshes", "*.obj *.ply *.glb *.gltf", "All files", "*"],
    )
    imgui.text("drag moves:")
    for target in DragTarget:
        _flow(_box_width(target.value))
        if imgui.radio_button(target.value, state.drag_target is target):
            state.drag_target = target
    _flow(_text_width("(L)"))
    imgui.text_disabled("(L)")
    if state.geometry is Geometry.PLANE:
        changed, zoom = _number("zoom", state.zoom, *st.ZOOM_LIMITS, "%.2fx", imgui.SliderFlags_.logarithmic)
        if changed:
            state.zoom = zoom
    else:
        cam = state.orbit
        ch1, az = _number("azimuth##cam", cam.azimuth, -180.0, 180.0, "%.1f deg")
        ch2, el = _number("elevation##cam", cam.elevation, -85.0, 85.0, "%.1f deg")
        ch3, dist = _number("distance", cam.distance, *st.DISTANCE_LIMITS, "%.2f")
        if ch1 or ch2 or ch3:
            state.orbit = dataclasses.replace(cam, azimuth=az, elevation=el, distance=dist)
    if _button("Reset camera (double-click)", "Reset camera"):
        st.reset_camera(state)


def screenshot_panel(state: ViewerState) -> None:
    if not imgui.collapsing_header("Screenshot"):
        return
    folder = str(state.screenshot_dir)
    changed, folder = imgui.input_text("folder", folder)
    if changed:
        state.screenshot_dir = Path(folder).expanduser()
    if _button("View (S)"):
        state.requests.append(st.Screenshot(with_panels=False))
    if _button("With panels (Shift+S)", "Panels (Shift+S)", beside=True):
        state.requests.append(st.Screenshot(with_panels=True))
    if _button("At the model's resolution (Ctrl+S)", "Model's resolution (Ctrl+S)", "Native (Ctrl+S)"):
        state.requests.append(st.Screenshot(native=True))
    if state.last_screenshot is not None:
        imgui.text_wrapped(f"last: {state.last_screenshot}")


def stats_panel(state: ViewerState) -> None:
    if not imgui.collapsing_header("Performance", imgui.TreeNodeFlags_.default_open):
        return
    rect = state.view_rect
    fps, ms = state.stats.fps, state.stats.frame_ms
    room = imgui.get_content_region_avail().x
    imgui.text(_fitting(room, f"{fps:6.1f} fps   {ms:6.2f} ms / frame", f"{fps:.1f} fps  {ms:.1f} ms"))
    on = len(state.scene_lights())
    _note(f"view {int(rect.w)} x {int(rect.h)}, {on} light{'s' if on != 1 else ''} on")
    imgui.text_wrapped(state.gl_renderer)


# --------------------------------------------------------------------------------------------------
# over the view


def view_overlay(state: ViewerState) -> None:
    """Drawn over the model, under the panels: split labels and divider grip, the hemisphere while
    a light is dragged, the drag mode."""
    rect = state.view_rect
    dl = imgui.get_background_draw_list()
    io = imgui.get_io()
    mouse = (io.mouse_pos.x, io.mouse_pos.y)
    white, dim = _u32(1.0, 1.0, 1.0), _u32(0.0, 0.0, 0.0, 0.55)
    if state.mode is Mode.SPLIT:
        x = rect.divider_x(state.split)
        cy = rect.y + rect.h / 2.0
        dl.add_rect_filled(ImVec2(x - 5.0, cy - 18.0), ImVec2(x + 5.0, cy + 18.0), white, 3.0)
        for label, lx in (("PTM", x - 44.0), ("CBM", x + 12.0)):
            dl.add_rect_filled(ImVec2(lx - 4.0, rect.y + 6.0), ImVec2(lx + 32.0, rect.y + 24.0), dim, 3.0)
            dl.add_text(ImVec2(lx, rect.y + 8.0), white, label)
        if state.drag is None and near_divider(state, rect, mouse) and not io.want_capture_mouse:
            imgui.set_mouse_cursor(imgui.MouseCursor_.resize_ew)
    if state.drag is not None and state.drag.kind is DragKind.LIGHT:
        cx, cy = rect.centre
        dl.add_circle(ImVec2(cx, cy), rect.radius * st.RIM, _u32(1.0, 1.0, 1.0, 0.35), 96, 1.0)
        light = state.selected_light
        if light is not None:
            local = light.direction
            p = ImVec2(cx + rect.radius * float(local[0]), cy - rect.radius * float(local[1]))
            dl.add_circle_filled(p, 6.0, _u32(*light.colour))
            dl.add_circle(p, 9.0, white, 0, 1.5)
    if state.mode is Mode.DIFF:
        diff_legend(state, dl)
    lines = []
    if state.drag_target is DragTarget.LIGHT:
        lines.append("light-drag mode (L)")
    if state.component is not None:
        lines.append(f"{state.mode.label}: {state.component.value}")
    if state.ic_view:
        lines.append(f"independent component {state.ic_view} of the view's R, G, B (I)")
    for k, text in enumerate(lines):
        y = rect.y + rect.h - 24.0 * (len(lines) - k)
        size = imgui.calc_text_size(text)
        dl.add_rect_filled(ImVec2(rect.x + 6.0, y), ImVec2(rect.x + 14.0 + size.x, y + 20.0), dim, 3.0)
        dl.add_text(ImVec2(rect.x + 10.0, y + 3.0), white, text)


#: the diff legend's colour bar: width, height (window pixels) and how many steps it is drawn in
LEGEND_SIZE = (200.0, 12.0)
LEGEND_STEPS = 50


def legend_box(state: ViewerState) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of the diff legend's colour bar: the view's lower right corner."""
    rect = state.view_rect
    x1, y1 = rect.x + rect.w - 14.0, rect.y + rect.h - 12.0
    return x1 - LEGEND_SIZE[0], y1 - LEGEND_SIZE[1], x1, y1


def diff_legend(state: ViewerState, dl) -> None:
    """Diff mode's colour scale: the heat map (:func:`cbm.viewer.frame_spec.heat_value`, as the
    shader draws it) from no difference to ``diff_range``, labelled in 8-bit levels; the range is
    the View panel's "diff range" (the gain)."""
    x0, y0, x1, y1 = legend_box(state)
    dl.add_rect_filled(ImVec2(x0 - 8.0, y0 - 22.0), ImVec2(x1 + 8.0, y1 + 6.0), _u32(0.0, 0.0, 0.0, 0.6), 3.0)
    step = (x1 - x0) / LEGEND_STEPS
    for i, rgb in enumerate(heat_value((np.arange(LEGEND_STEPS) + 0.5) / LEGEND_STEPS)):
        dl.add_rect_filled(ImVec2(x0 + i * step, y0), ImVec2(x0 + (i + 1) * step + 0.5, y1), _u32(*map(float, rgb)))
    white = _u32(1.0, 1.0, 1.0)
    top = state.diff_range * 255.0
    for frac, label in ((0.0, "0"), (0.5, f"{top / 2:.0f}"), (1.0, f"{top:.0f} levels")):
        size = imgui.calc_text_size(label)
        x = min(max(x0 + frac * (x1 - x0) - size.x / 2.0, x0 - 6.0), x1 + 6.0 - size.x)
        dl.add_text(ImVec2(x, y0 - 18.0), white, label)


def help_overlay(state: ViewerState) -> None:
    """H / F1: every key (:func:`~cbm.viewer.ui.input.keys`) and the mouse gestures."""
    if not state.show_help:
        return
    w, h = state.window_size
    imgui.set_next_window_pos(ImVec2(w / 2.0, h / 2.0), imgui.Cond_.always, ImVec2(0.5, 0.5))
    flags = (
        imgui.WindowFlags_.always_auto_resize | imgui.WindowFlags_.no_saved_settings | imgui.WindowFlags_.no_collapse
    )
    with imgui_ctx.begin("Viewer controls (H)", True, flags) as window:
        if window.opened is False:
            state.show_help = False
        if window:
            with imgui_ctx.begin_table("keys", 2, imgui.TableFlags_.row_bg) as table:
                if table:
                    for binding in keys():
                        imgui.table_next_column()
                        imgui.text(binding.label)
                        imgui.table_next_column()
                        imgui.text(describe(binding.action))
                    for gesture, what in MOUSE_HELP:
                        imgui.table_next_column()
                        imgui.text(gesture)
                        imgui.table_next_column()
                        imgui.text(what)


def draw_ui(state: ViewerState) -> None:
    """The whole interface of one frame."""
    poll_dialog(state)
    if state.show_panels:
        sidebar(state)
    status_bar(state)
    view_overlay(state)
    help_overlay(state)


# --------------------------------------------------------------------------------------------------
# native file dialogs (portable_file_dialogs), only where a desktop can show them


def _start_dialog(state: ViewerState, kind: str, title: str, filters: list[str]) -> None:
    from imgui_bundle import portable_file_dialogs as pfd

    start = str(state.model.path.parent) if state.model is not None and state.model.path else str(Path.cwd())
    try:
        state.dialog = pfd.open_file(title, start, filters)
        state.dialog_kind = kind
    except Exception as exc:  # the native helper failed to start: keep the path field
        state.can_browse = False
        state.error(f"cannot show a file dialog ({exc}); type the path and press Open")


def poll_dialog(state: ViewerState) -> None:
    """Turn a finished dialog's choice into an open request (never waits)."""
    if state.dialog is None or not state.dialog.ready(0):
        return
    chosen = state.dialog.result()
    kind, state.dialog, state.dialog_kind = state.dialog_kind, None, ""
    if chosen:
        path = Path(chosen[0])
        if kind == "model":
            state.model_path_input = str(path)
            state.requests.append(st.OpenModel(path))
        else:
            state.mesh_path_input = str(path)
            state.requests.append(st.OpenMesh(path))
