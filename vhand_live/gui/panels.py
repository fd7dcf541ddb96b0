"""The control panels, drawn with Dear ImGui; every change goes through :class:`GuiActions`.

One function per panel of the paper's section 4 (Viewing, figure 4; Thumb/Finger/Wrist control,
figure 1; Gestures, figure 6; Animation, figure 7; Recording, figure 8), plus the Hand menu and
the status bar. They read :class:`~vhand_live.gui.state.GuiState` and call the action layer;
they keep no state of their own except ImGui's (which widget is active, text being typed).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final

from imgui_bundle import imgui, imgui_knobs

from vhand_live.gui.actions import FOCUS_RANGE_DEG, GuiActions
from vhand_live.gui.controls import (
    DISPLACEMENT_AXES,
    DISPLACEMENT_RANGE_MM,
    THUMB_CONTROLS,
    WRIST_CONTROLS,
    JointControl,
    finger_controls,
)
from vhand_live.gui.state import AXES, COLOURINGS, DRAW_STYLES, LIGHTINGS, NUM_DISPLAYS, PANELS
from vhand_live.model.dofs import DOF_INDEX, FINGERS
from vhand_live.model.pose import HANDS
from vhand_live.model.skeleton import HAND_SIZE_PRESETS

DIAL_SIZE_PX: Final = 80.0
_KNOB_VARIANT: Final = imgui_knobs.ImGuiKnobVariant_.wiper_dot
# The dial's own number box is off: the typed value goes through the field below it instead.
_KNOB_FLAGS: Final = (
    imgui_knobs.ImGuiKnobFlags_.no_input | imgui_knobs.ImGuiKnobFlags_.value_tooltip
)


# ---------------------------------------------------------------------- joint widgets
def _joint_control(actions: GuiActions, control: JointControl) -> None:
    """A dial (flexion) or slider (abduction) with its value editable as a number below."""
    value = float(actions.state.pose.angles_deg[0, DOF_INDEX[control.dof]])
    imgui.begin_group()
    if control.widget == "dial":
        changed, new = imgui_knobs.knob(
            f"{control.label}##{control.dof}",
            value,
            control.min_deg,
            control.max_deg,
            0.5,
            "%.0f",
            _KNOB_VARIANT,
            DIAL_SIZE_PX,
            _KNOB_FLAGS,
        )
        width = DIAL_SIZE_PX + 16
    else:
        imgui.text(control.label)
        imgui.set_next_item_width(180)
        changed, new = imgui.slider_float(
            f"##{control.dof}_slider", value, control.min_deg, control.max_deg, "%.1f"
        )
        width = 180
    if changed:
        actions.attempt(actions.set_joint, control.dof, new)
    imgui.set_next_item_width(width)
    typed, number = imgui.input_float(
        f"##{control.dof}_value",
        value,
        0.0,
        0.0,
        "%.1f deg",
        imgui.InputTextFlags_.enter_returns_true,
    )
    if typed:
        actions.attempt(actions.set_joint, control.dof, number)
    imgui.end_group()


def _controls_row(actions: GuiActions, controls: tuple[JointControl, ...]) -> None:
    for i, control in enumerate(controls):
        if i:
            imgui.same_line(spacing=18)
        _joint_control(actions, control)


def draw_thumb_panel(actions: GuiActions) -> None:
    """Thumb control: three flexion dials (CMC, MCP, IP) and two abduction sliders."""
    dials = tuple(c for c in THUMB_CONTROLS if c.widget == "dial")
    sliders = tuple(c for c in THUMB_CONTROLS if c.widget == "slider")
    imgui.text("Flexion")
    _controls_row(actions, dials)
    imgui.same_line(spacing=40)
    imgui.begin_group()
    imgui.text("Abduction")
    for control in sliders:
        _joint_control(actions, control)
    imgui.end_group()


def draw_finger_panel(actions: GuiActions) -> None:
    """Finger control: pick a finger, then DIP, PIP, MCP dials and the MCP side slider."""
    imgui.begin_group()
    imgui.text("Finger")
    for finger in FINGERS:
        if imgui.radio_button(finger.capitalize(), actions.state.selected_finger == finger):
            actions.attempt(actions.select_finger, finger)
    imgui.end_group()
    imgui.same_line(spacing=30)
    controls = finger_controls(actions.state.selected_finger)
    imgui.begin_group()
    imgui.text("Flexion: tip (DIP), middle (PIP), base (MCP)")
    _controls_row(actions, controls[:3])
    imgui.end_group()
    imgui.same_line(spacing=40)
    imgui.begin_group()
    imgui.text("Side-to-side")
    _joint_control(actions, controls[3])
    imgui.end_group()


def draw_wrist_panel(actions: GuiActions) -> None:
    """Wrist control: bending, side-to-side, twisting dials and the x, y, z displacements."""
    imgui.begin_group()
    imgui.text("Rotation")
    _controls_row(actions, WRIST_CONTROLS)
    imgui.end_group()
    imgui.same_line(spacing=40)
    imgui.begin_group()
    imgui.text("Displacement (mm)")
    lo, hi = DISPLACEMENT_RANGE_MM
    position = actions.state.pose.root_position_m[0]
    for i, axis in enumerate(DISPLACEMENT_AXES):
        value = float(position[i]) * 1000.0
        imgui.set_next_item_width(180)
        changed, new = imgui.slider_float(f"##{axis}_slider", value, lo, hi, "%.1f")
        if changed:
            actions.attempt(actions.set_displacement, axis, new)
        imgui.same_line()
        imgui.set_next_item_width(90)
        typed, number = imgui.input_float(
            f"{axis}##{axis}_value",
            value,
            0.0,
            0.0,
            "%.1f",
            imgui.InputTextFlags_.enter_returns_true,
        )
        if typed:
            actions.attempt(actions.set_displacement, axis, number)
    imgui.end_group()


# ---------------------------------------------------------------------- viewing
def draw_viewing_panel(actions: GuiActions) -> None:
    """Viewing (figure 4): display area, camera, focus, style, lighting, colours, rotation."""
    viewing = actions.state.viewing
    imgui.begin_group()
    imgui.text("Display area")
    for i in range(NUM_DISPLAYS):
        label = "Large" if i == 0 else f"Small {i}"
        if imgui.radio_button(label, viewing.selected_display == i):
            actions.attempt(actions.select_display, i)
    imgui.end_group()
    imgui.same_line(spacing=30)

    imgui.begin_group()
    display = viewing.displays[viewing.selected_display]
    names = [f"{c.id}: {c.name}" for c in actions.rig]
    imgui.set_next_item_width(220)
    changed, camera = imgui.combo("Select camera", display.camera, names)
    if changed:
        actions.attempt(actions.set_display_camera, camera)
    lo, hi = FOCUS_RANGE_DEG
    imgui.set_next_item_width(220)
    changed, fov = imgui.slider_float(
        "Camera focusing", actions.selected_camera().fov_y_deg, lo, hi, "%.1f deg"
    )
    if changed:
        actions.attempt(actions.set_focus, fov)
    imgui.set_next_item_width(220)
    changed, style = imgui.combo(
        "Drawing style", DRAW_STYLES.index(display.style), list(DRAW_STYLES)
    )
    if changed:
        actions.attempt(actions.set_style, DRAW_STYLES[style])
    imgui.set_next_item_width(220)
    changed, lighting = imgui.combo(
        "Lighting", LIGHTINGS.index(viewing.lighting), ["Phong", "Diffuse"]
    )
    if changed:
        actions.attempt(actions.set_lighting, LIGHTINGS[lighting])
    imgui.set_next_item_width(220)
    changed, colouring = imgui.combo(
        "Colours", COLOURINGS.index(viewing.colouring), ["Skin", "Per finger"]
    )
    if changed:
        actions.attempt(actions.set_colouring, COLOURINGS[colouring])
    _, viewing.skeleton_overlay = imgui.checkbox("Skeleton overlay", viewing.skeleton_overlay)
    imgui.end_group()
    imgui.same_line(spacing=30)

    imgui.begin_group()
    imgui.set_next_item_width(260)
    changed, rgb = imgui.color_edit3("Background", list(viewing.background_rgb))
    if changed:
        actions.attempt(actions.set_background, (rgb[0], rgb[1], rgb[2]))
    imgui.set_next_item_width(80)
    changed, axis = imgui.combo("Rotation axis", AXES.index(viewing.rotation_axis), list(AXES))
    if changed:
        viewing.rotation_axis = AXES[axis]
    changed, dial = imgui_knobs.knob(
        "Camera rot",
        viewing.rotation_dial_deg,
        -180.0,
        180.0,
        1.0,
        "%.0f deg",
        _KNOB_VARIANT,
        DIAL_SIZE_PX,
        _KNOB_FLAGS,
    )
    imgui.text(f"{viewing.rotation_dial_deg:.0f} deg about {viewing.rotation_axis}")
    if imgui.button("Reset camera"):
        actions.attempt(actions.reset_camera)
    if changed:
        actions.attempt(
            actions.rotate_camera, viewing.rotation_axis, dial - viewing.rotation_dial_deg
        )
        viewing.rotation_dial_deg = dial
    imgui.end_group()


# ---------------------------------------------------------------------- gestures
def draw_gestures_panel(actions: GuiActions) -> None:
    """Gestures (figure 6): the group/gesture tree; load, save as, rename, delete, edit."""
    browser = actions.state.gestures
    if actions.db is None:
        imgui.text_disabled("No gesture database is open (vhand gui --db FILE).")
        return
    imgui.begin_child("gesture_list", imgui.ImVec2(320, 0), imgui.ChildFlags_.borders)
    imgui.text("Gesture list view")
    for group, names in browser.tree.items():
        if browser.selected is not None and browser.selected[0] == group:
            imgui.set_next_item_open(True, imgui.Cond_.once)  # show where the selection is
        if imgui.tree_node(f"{group} ({len(names)})##group_{group}"):
            for name in names:
                chosen = browser.selected == (group, name)
                clicked, _ = imgui.selectable(f"{name}##{group}/{name}", chosen)
                if clicked:
                    actions.attempt(actions.load_gesture, group, name)
            imgui.tree_pop()
    imgui.end_child()
    imgui.same_line()
    imgui.begin_group()
    selected = "/".join(browser.selected) if browser.selected else "(none)"
    imgui.text(f"Selected: {selected}")
    if browser.selected_size:
        imgui.text_disabled(f"Hand size: {browser.selected_size}")
    if imgui.button("Load") and browser.selected:
        actions.attempt(actions.load_gesture, *browser.selected)
    imgui.same_line()
    if imgui.button("Edit") and browser.selected:
        actions.attempt(actions.load_gesture, *browser.selected)
        actions.select_panel("Finger control")
    imgui.separator()
    imgui.set_next_item_width(200)
    _, browser.save_group = imgui.input_text("Group", browser.save_group)
    imgui.set_next_item_width(200)
    _, browser.save_name = imgui.input_text("Name", browser.save_name)
    if imgui.button("Save as"):
        actions.attempt(actions.save_gesture, browser.save_group, browser.save_name)
    imgui.same_line()
    if imgui.button("Move to group"):
        actions.attempt(actions.move_gesture, browser.save_group)
    imgui.separator()
    imgui.set_next_item_width(200)
    _, browser.rename_to = imgui.input_text("New name", browser.rename_to)
    if imgui.button("Rename"):
        actions.attempt(actions.rename_gesture, browser.rename_to)
    imgui.same_line()
    if imgui.button("Delete"):
        actions.attempt(actions.request_delete)
    imgui.end_group()
    _delete_confirmation(actions)


def _delete_confirmation(actions: GuiActions) -> None:
    pending = actions.state.gestures.confirm_delete
    if pending is None:
        return
    title = "Delete gesture?##confirm"
    if not imgui.is_popup_open(title):
        imgui.open_popup(title)
    opened, _ = imgui.begin_popup_modal(title, None, imgui.WindowFlags_.always_auto_resize)
    if opened:
        imgui.text(f"Delete {pending[0]}/{pending[1]} from the database?")
        imgui.text_disabled("Animations that use it keep a copy of its pose.")
        if imgui.button("Delete##yes"):
            actions.attempt(actions.confirm_delete)
            imgui.close_current_popup()
        imgui.same_line()
        if imgui.button("Cancel##no"):
            actions.cancel_delete()
            imgui.close_current_popup()
        imgui.end_popup()


# ---------------------------------------------------------------------- animation
def draw_animation_panel(actions: GuiActions) -> None:
    """Animation (figure 7): name, keyframes with start times, copy/insert, delete, play, save."""
    anim = actions.state.animation
    imgui.begin_group()
    imgui.set_next_item_width(180)
    _, anim.group = imgui.input_text("Group##anim", anim.group)
    imgui.set_next_item_width(180)
    _, anim.name = imgui.input_text("Animation name", anim.name)
    _animation_picker(actions)
    imgui.begin_child("keyframes", imgui.ImVec2(320, 0), imgui.ChildFlags_.borders)
    imgui.text("Sequence")
    for i, key in enumerate(anim.keyframes):
        label = key.gesture or "(pose)"
        clicked, _ = imgui.selectable(f"{key.start_s:7.2f} s   {label}##key{i}", anim.selected == i)
        if clicked:
            actions.attempt(actions.select_keyframe, i)
    imgui.end_child()
    imgui.end_group()
    imgui.same_line()
    imgui.begin_group()
    source = _gesture_picker(actions)
    imgui.set_next_item_width(120)
    _, anim.start_time_s = imgui.input_float("Start time (s)", anim.start_time_s, 0.1, 1.0, "%.2f")
    if imgui.button("Copy") and source:
        actions.attempt(actions.copy_gesture, source[0], source[1], anim.start_time_s)
    imgui.same_line()
    if imgui.button("Copy pose"):
        actions.attempt(actions.copy_current_pose, anim.start_time_s)
    imgui.same_line()
    if imgui.button("Del"):
        actions.attempt(actions.delete_keyframe)
    imgui.same_line()
    if imgui.button("Set start") and anim.selected is not None:
        actions.attempt(actions.set_keyframe_start, anim.selected, anim.start_time_s)
    imgui.separator()
    imgui.set_next_item_width(120)
    _, anim.speed = imgui.input_float("Speed X", anim.speed, 0.1, 1.0, "%.2f")
    if anim.playing:
        if imgui.button("Stop"):
            actions.stop()
    elif imgui.button("Display"):
        actions.attempt(actions.play)
    imgui.same_line()
    if imgui.button("Save##anim"):
        actions.attempt(actions.save_animation)
    duration = anim.keyframes[-1].start_s if anim.keyframes else 0.0
    played = f"playing, t = {anim.play_time_s:.2f} s" if anim.playing else "stopped"
    imgui.text(f"{len(anim.keyframes)} keyframes, {duration:.2f} s; {played}")
    imgui.text_disabled(f"Hand size: {actions.animation_size_label()}")
    imgui.end_group()


def _animation_picker(actions: GuiActions) -> None:
    """Open a stored animation in the editor."""
    stored = [(g, n) for g, names in actions.state.gestures.animation_tree.items() for n in names]
    imgui.set_next_item_width(180)
    changed, index = imgui.combo("Open", -1, [f"{g}/{n}" for g, n in stored])
    if changed and 0 <= index < len(stored):
        actions.attempt(actions.load_animation, *stored[index])


def _gesture_picker(actions: GuiActions) -> tuple[str, str] | None:
    """The gesture "Copy" puts in: a combo over the database (shared with the Gestures list)."""
    browser = actions.state.gestures
    keys = [(g, n) for g, names in browser.tree.items() for n in names]
    labels = [f"{g}/{n}" for g, n in keys]
    current = keys.index(browser.selected) if browser.selected in keys else -1
    imgui.set_next_item_width(220)
    changed, index = imgui.combo("Gesture", current, labels)
    if changed and 0 <= index < len(keys):
        actions.select_gesture(*keys[index])
    return browser.selected


# ---------------------------------------------------------------------- recording
def draw_recording_panel(actions: GuiActions) -> None:
    """Recording (figure 8): cameras, image size, names, frames and fps, depth/masks, record."""
    rec = actions.state.recording
    imgui.begin_group()
    imgui.text("Cameras to record")
    for cam in actions.rig:
        changed, on = imgui.checkbox(f"{cam.id}: {cam.name}", rec.cameras[cam.id])
        if changed:
            actions.attempt(actions.set_record_camera, cam.id, on)
    imgui.end_group()
    imgui.same_line(spacing=30)
    imgui.begin_group()
    imgui.set_next_item_width(120)
    _, rec.width = imgui.input_int("Width", rec.width, 0)
    imgui.set_next_item_width(120)
    _, rec.height = imgui.input_int("Height", rec.height, 0)
    imgui.set_next_item_width(240)
    _, rec.out_dir = imgui.input_text("Folder", rec.out_dir)
    imgui.set_next_item_width(240)
    _, rec.prefix = imgui.input_text("File name prefix", rec.prefix)
    if imgui.radio_button("Current pose", rec.source == "pose"):
        rec.source = "pose"
    imgui.same_line()
    if imgui.radio_button("Animation", rec.source == "animation"):
        rec.source = "animation"
    imgui.set_next_item_width(120)
    _, rec.frames = imgui.input_int("Total frames", rec.frames, 1)
    imgui.set_next_item_width(120)
    _, rec.fps = imgui.input_float("Frames per second", rec.fps, 1.0, 5.0, "%.1f")
    _, rec.depth = imgui.checkbox("Depth", rec.depth)
    imgui.same_line()
    _, rec.masks = imgui.checkbox("Masks", rec.masks)
    imgui.same_line()
    _, rec.overwrite = imgui.checkbox("Overwrite", rec.overwrite)
    if rec.running:
        if imgui.button("Cancel"):
            actions.attempt(actions.cancel_recording)
    elif imgui.button("Record"):
        actions.request_record()
    imgui.same_line()
    job = actions.recording_job
    overlay = f"{job.frames_done}/{job.total}" if job is not None else None
    imgui.progress_bar(rec.progress, imgui.ImVec2(200, 0), overlay)
    if rec.message:
        imgui.text_wrapped(rec.message)
    imgui.end_group()


PANEL_DRAWERS: Final = {
    "Viewing": draw_viewing_panel,
    "Thumb control": draw_thumb_panel,
    "Finger control": draw_finger_panel,
    "Wrist control": draw_wrist_panel,
    "Gestures": draw_gestures_panel,
    "Animation": draw_animation_panel,
    "Recording": draw_recording_panel,
}
assert tuple(PANEL_DRAWERS) == PANELS


def draw_tabs(actions: GuiActions) -> None:
    """The tab dialog of the lower half; a requested panel is brought to the front once."""
    state = actions.state
    _edited_hand_choice(actions)
    if imgui.begin_tab_bar("panels"):
        for name, drawer in PANEL_DRAWERS.items():
            flags = imgui.TabItemFlags_.set_selected if state.requested_panel == name else 0
            selected, _ = imgui.begin_tab_item(name, None, flags)
            if selected:
                state.active_panel = name
                drawer(actions)
                imgui.end_tab_item()
        state.requested_panel = None
        imgui.end_tab_bar()


def _edited_hand_choice(actions: GuiActions) -> None:
    """With both hands shown: which one the panels edit (the other stays as it is)."""
    state = actions.state
    if state.other_pose is None:
        return
    imgui.text("Panels edit:")
    for side in HANDS:
        imgui.same_line()
        if imgui.radio_button(f"{side.capitalize()} hand##edit", state.side == side):
            actions.attempt(actions.edit_hand, side)


# ---------------------------------------------------------------------- menu and status
def draw_menu_bar(actions: GuiActions) -> None:
    """Menus on top: the Hand menu (constraints, size, side, reset) and the panels."""
    hand = actions.state.hand
    if not imgui.begin_main_menu_bar():
        return
    if imgui.begin_menu("Hand"):
        clicked, on = imgui.menu_item("Hand constraints", "", hand.constraints_on)
        if clicked:
            actions.attempt(actions.set_constraints, on)
        if imgui.begin_menu("Hand size"):
            # with two hands the menu sizes the edited one; the other keeps its own
            imgui.text_disabled(f"Shown: {actions.size_label()}")
            if actions.state.other_pose is not None:
                imgui.text_disabled(f"Sizing the {actions.state.side} hand")
            for preset in HAND_SIZE_PRESETS:
                if imgui.menu_item(preset, "", hand.size_preset == preset)[0]:
                    actions.attempt(actions.set_hand_size_preset, preset)
            imgui.separator()
            imgui.set_next_item_width(120)
            typed_l, length = imgui.input_float("Length (mm)", hand.custom_length_mm, 0, 0, "%.0f")
            imgui.set_next_item_width(120)
            typed_b, breadth = imgui.input_float(
                "Breadth (mm)", hand.custom_breadth_mm, 0, 0, "%.0f"
            )
            if typed_l or typed_b:
                actions.attempt(actions.set_custom_hand_size, length, breadth)
            imgui.end_menu()
        side = actions.state.side
        both = actions.state.other_pose is not None
        # with both hands shown, choosing a side chooses the hand the panels edit
        verb = "Edit the " if both else ""
        if imgui.menu_item(f"{verb}Right hand", "", side == "right")[0]:
            actions.attempt(actions.set_hand, "right")
        if imgui.menu_item(f"{verb}Left hand", "", side == "left")[0]:
            actions.attempt(actions.set_hand, "left")
        clicked, on = imgui.menu_item("Both hands", "", both)
        if clicked:
            actions.attempt(actions.show_both_hands, on)
        imgui.separator()
        if imgui.menu_item("Reset pose", "", False)[0]:
            actions.reset_pose()
        imgui.end_menu()
    if actions.link is not None and imgui.begin_menu("Daemon"):
        _daemon_menu(actions)
        imgui.end_menu()
    if imgui.begin_menu("Panels"):
        for name in PANELS:
            if imgui.menu_item(name, "", actions.state.active_panel == name)[0]:
                actions.select_panel(name)
        imgui.end_menu()
    imgui.end_main_menu_bar()


def _daemon_menu(actions: GuiActions) -> None:
    state = actions.state
    clicked, follow = imgui.menu_item("Follow the stream", "", state.follow_stream)
    if clicked:
        state.follow_stream = follow
    browser = state.gestures
    if imgui.menu_item(f"Snapshot to {browser.save_group}/{browser.save_name}", "", False)[0]:
        actions.attempt(actions.daemon_snapshot, browser.save_group, browser.save_name)
    if browser.selected and imgui.menu_item(f"Play {'/'.join(browser.selected)}", "", False)[0]:
        actions.attempt(actions.daemon_play, "/".join(browser.selected))
    anim = state.animation
    if imgui.menu_item(f"Play animation {anim.group}/{anim.name}", "", False)[0]:
        actions.attempt(actions.daemon_play, f"{anim.group}/{anim.name}", anim.speed)
    imgui.separator()
    if imgui.menu_item("Start recording", "", False)[0]:
        actions.attempt(actions.daemon_recording, True)
    if imgui.menu_item("Stop recording", "", False)[0]:
        actions.attempt(actions.daemon_recording, False)
    if imgui.menu_item("Start take", "", False)[0]:
        actions.attempt(actions.daemon_take, True)
    if imgui.menu_item("Stop take", "", False)[0]:
        actions.attempt(actions.daemon_take, False)


def draw_status_bar(actions: GuiActions, frame_ms: float) -> None:
    """Source, rate, latency, corrections, recording state; the last message on a second line.

    Each line is cut to the bar's width (with "..."), so that nothing runs off the window's
    edge; the whole message shows as a tooltip while the mouse is over it.
    """
    status = actions.state.status
    latency = "-" if status.latency_ms is None else f"{status.latency_ms:.1f} ms"
    rate = f"{status.rate_hz:.1f} Hz" if status.rate_hz > 0 else "-"
    corrections = len(status.corrections)
    largest = max((abs(v) for v in status.corrections.values()), default=0.0)
    constraints = "on" if actions.state.hand.constraints_on else "off"
    hands = actions.state.shown_hands
    editing = f"editing: {hands[0]} (both shown)   " if len(hands) > 1 else ""
    width = imgui.get_content_region_avail().x
    imgui.text(
        elide(
            f"{editing}source: {status.source}   rate: {rate}   latency: {latency}   "
            f"constraints: {constraints}, {corrections} corrected (max {largest:.1f} deg)   "
            f"recording: {status.recording}   frame: {frame_ms:.1f} ms",
            width,
            text_width,
        )
    )
    if status.message:
        shown = elide(status.message, width, text_width)
        imgui.text_colored(imgui.ImVec4(1.0, 0.85, 0.4, 1.0), shown)
        if shown != status.message and imgui.is_item_hovered():
            imgui.set_tooltip(status.message)


def text_width(text: str) -> float:
    """Width in pixels of ``text`` in the current ImGui font."""
    return float(imgui.calc_text_size(text).x)


ELLIPSIS: Final = "..."


def elide(text: str, max_px: float, width_of: Callable[[str], float]) -> str:
    """``text`` if it fits in ``max_px``, else its longest start that fits with "..." after it
    ("" if not even that fits). ``width_of`` measures a string (the font's metrics)."""
    if width_of(text) <= max_px:
        return text
    lo, hi = 0, len(text)
    while lo < hi:  # the longest prefix whose elided form fits (widths grow with length)
        mid = (lo + hi + 1) // 2
        if width_of(text[:mid] + ELLIPSIS) <= max_px:
            lo = mid
        else:
            hi = mid - 1
    return text[:lo].rstrip() + ELLIPSIS if lo > 0 else ""


def fit_label(candidates: Sequence[str], max_px: float, width_of: Callable[[str], float]) -> str:
    """The first of ``candidates`` (longest first) that fits ``max_px``, else the last elided."""
    for text in candidates:
        if width_of(text) <= max_px:
            return text
    return elide(candidates[-1], max_px, width_of)
