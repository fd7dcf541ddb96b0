"""The GUI's action layer: every operation a widget can trigger, as a plain method.

The panels never change state themselves; they call these methods, which validate, change
:class:`~vhand_live.gui.state.GuiState` and talk to the constraint engine, the camera rig, the
gesture database, the recorder and (attached mode) the daemon. Because nothing here draws, a
test can script a whole session (build a gesture, save it, build an animation, play it, record
it) and then render frames to prove the widgets show the result.

Errors are :class:`~vhand_live.errors.VHandError` subclasses; :meth:`GuiActions.attempt` is what
the widgets use to turn one into a status-bar message instead of a crash.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from vhand_live.checks import (
    CONFIG_ERROR,
    POSE_ERROR,
    check_array,
    check_choice,
    check_int,
    check_number,
    raising,
)
from vhand_live.db.names import check_name, join_key
from vhand_live.errors import (
    ConfigError,
    DatabaseError,
    PoseError,
    RecordingError,
    VHandError,
)
from vhand_live.gui.controls import DISPLACEMENT_AXES, DISPLACEMENT_RANGE_MM, control_for
from vhand_live.gui.recording import BackgroundRecording, RecordingPlan
from vhand_live.gui.state import (
    AXES,
    COLOURINGS,
    DRAW_STYLES,
    LIGHTINGS,
    NUM_DISPLAYS,
    PANELS,
    GuiState,
)
from vhand_live.model.dofs import DOF_INDEX, FINGERS
from vhand_live.model.pose import Hand, HandPose, check_hand
from vhand_live.model.skeleton import HandSize, hand_size

if TYPE_CHECKING:
    from vhand_live.constraints import ConstraintEngine
    from vhand_live.db import AnimationPlayer, GestureDB
    from vhand_live.db.records import Animation
    from vhand_live.gui.daemon_link import DaemonLink
    from vhand_live.gui.skins import HandSkins
    from vhand_live.render.camera import CameraRig

log = logging.getLogger(__name__)
T = TypeVar("T")

# The "Camera focusing" slider's range: field of view in degrees (narrow = zoomed in).
FOCUS_RANGE_DEG = (5.0, 90.0)
# Mouse orbit on the movable camera: degrees per pixel of drag.
ORBIT_DEG_PER_PX = 0.4
# what the small animation display plays until the Animation panel holds an animation
SHOWCASE_ANIMATION = "asl-words/good-bye"


class GuiActions:
    """Operations on a :class:`GuiState`.

    Parameters
    ----------
    state : the state the panels draw.
    rig : the nine-camera rig the display areas show (camera 0 movable).
    db : an open gesture database, or ``None`` (the gesture/animation panels then say so).
    constraints : the constraint engine used while the hand constraints are on; default one
        built from ``ConstraintConfig.interactive()``.
    link : a :class:`~vhand_live.gui.daemon_link.DaemonLink` when attached to a daemon.
    """

    def __init__(
        self,
        state: GuiState,
        rig: CameraRig,
        *,
        db: GestureDB | None = None,
        constraints: ConstraintEngine | None = None,
        link: DaemonLink | None = None,
    ) -> None:
        self.state = state
        self.rig = rig
        self.db = db
        self.link = link
        self.skins: HandSkins | None = None  # the window's, set by GuiApp (for recording)
        self.recording_job: BackgroundRecording | None = None
        self._constraints = constraints
        self._player: AnimationPlayer | None = None
        self._showcase: tuple[tuple[Any, ...], AnimationPlayer | None, str] | None = None
        # the hand the user wants the panels to edit (edit_hand, set_hand); the stream of a
        # daemon shows another only while that one is the only hand it publishes
        self.edit_side: Hand = state.side
        if db is not None:
            self.refresh_tree()

    # ------------------------------------------------------------------ helpers
    def attempt(self, action: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
        """Run an action for a widget: a :class:`VHandError` becomes the status message."""
        try:
            result = action(*args, **kwargs)
        except VHandError as exc:
            self.state.status.message = f"error: {exc}"
            log.info("GUI action %s failed: %s", getattr(action, "__name__", action), exc)
            return None
        return result

    def _say(self, message: str) -> None:
        self.state.status.message = message

    @property
    def constraints(self) -> ConstraintEngine:
        """The constraint engine used while the hand constraints are on (built on first use)."""
        if self._constraints is None:
            from vhand_live.constraints import ConstraintConfig, ConstraintEngine

            self._constraints = ConstraintEngine(ConstraintConfig.interactive())
        return self._constraints

    def _need_db(self) -> GestureDB:
        if self.db is None:
            raise DatabaseError("no gesture database is open (start with --db FILE)")
        return self.db

    def hand_size(self) -> HandSize:
        """The hand size chosen in the Hand menu: the edited hand's."""
        h = self.state.hand
        if h.size_preset is not None:
            return hand_size(h.size_preset)
        return HandSize(h.custom_length_mm, h.custom_breadth_mm)

    def hand_sizes(self) -> dict[Hand, HandSize]:
        """Each hand's size as drawn and stored: the edited hand's is the Hand menu's, the
        other's its own (:attr:`HandSettings.other_size`) or else the same."""
        edited = self.hand_size()
        other = self.state.hand.other_size or edited
        side = self.state.side
        return {
            "right": edited if side == "right" else other,
            "left": edited if side == "left" else other,
        }

    def _sizes_of(self, hands: Sequence[Hand]) -> dict[Hand, HandSize]:
        """The ``{hand: size}`` a gesture or animation of ``hands`` is stored with."""
        sizes = self.hand_sizes()
        return {hand: sizes[hand] for hand in hands}

    def size_label(self) -> str:
        """The shown hands' sizes as the Hand menu shows them: ``193 x 88 mm``, or each
        hand's when a pair's differ (``right 193 x 88 mm, left 180 x 78 mm``)."""
        from vhand_live.db.records import size_text

        return size_text(self._sizes_of(sorted(self.state.shown_hands, key=_right_first)))

    def _set_menu_size(self, size: HandSize) -> None:
        """Put ``size`` into the Hand menu: its preset when it is one, else a custom size."""
        from vhand_live.model.skeleton import HAND_SIZE_PRESETS

        h = self.state.hand
        h.size_preset = next((n for n, p in HAND_SIZE_PRESETS.items() if p == size), None)
        h.custom_length_mm, h.custom_breadth_mm = size.length_mm, size.breadth_mm

    def _show_sizes(self, sizes: Mapping[Hand, HandSize]) -> None:
        """Show each hand at its size in ``sizes`` (a stored pair's, a daemon's channels'):
        the edited one's goes into the Hand menu, the other's is kept as its own."""
        side = self.state.side
        other: Hand = "left" if side == "right" else "right"
        self._set_menu_size(sizes[side])
        self.state.hand.other_size = sizes[other] if sizes[other] != sizes[side] else None

    def _resize_edited(self, size: HandSize) -> None:
        """The Hand menu's new size: the edited hand's. With both hands shown the other keeps
        the size it had; one hand shown, the menu sizes the hand on screen."""
        h = self.state.hand
        if self.state.other_pose is not None and h.other_size is None:
            h.other_size = self.hand_size()
        h.size_preset = None
        h.custom_length_mm, h.custom_breadth_mm = size.length_mm, size.breadth_mm
        if h.other_size == size:
            h.other_size = None

    # ------------------------------------------------------------------ panels
    def select_panel(self, name: str) -> None:
        """Bring a control panel's tab to the front on the next frame."""
        check_choice(name, "panel", PANELS, error=CONFIG_ERROR)
        self.state.requested_panel = name
        self.state.active_panel = name

    # ------------------------------------------------------------------ joints
    def set_pose(self, pose: HandPose, *, active: str | None = None) -> None:
        """Show ``pose`` (one pose); with constraints on, it is made natural first."""
        if len(pose) != 1:
            raise PoseError(f"the GUI shows one pose at a time, got a batch of {len(pose)}")
        if self.state.hand.constraints_on:
            engine = self.constraints
            result = engine.project(pose) if active is None else engine.apply(pose, active)
            pose = result.pose
            self.state.status.corrections = result.changed(0)
        else:
            self.state.status.corrections = {}
        self.state.pose = pose
        self._drive_daemon()

    def set_joint(self, dof: str, value_deg: float) -> float:
        """Set one joint angle (a dial, slider or typed value); returns the value kept.

        With constraints on, the engine moves the joint's dependants (``apply(active=dof)``)
        and may limit the joint itself; the kept value is what the widgets show next frame.
        """
        if dof not in DOF_INDEX:
            raise PoseError(f"unknown joint {dof!r}")
        value = check_number(value_deg, f"{dof} (degrees)", error=POSE_ERROR)
        control = control_for(dof)
        value = min(max(value, control.min_deg), control.max_deg)
        angles = self.state.pose.angles_deg.copy()
        angles[0, DOF_INDEX[dof]] = value
        self.set_pose(self.state.pose.replace(angles_deg=angles), active=dof)
        return float(self.state.pose.angles_deg[0, DOF_INDEX[dof]])

    def set_displacement(self, axis: str, value_mm: float) -> None:
        """Move the wrist (the root) along a world axis, millimetres."""
        check_choice(axis, "displacement axis", DISPLACEMENT_AXES, error=CONFIG_ERROR)
        lo, hi = DISPLACEMENT_RANGE_MM
        value = check_number(value_mm, "displacement (mm)", error=POSE_ERROR)
        pos = self.state.pose.root_position_m.copy()
        pos[0, DISPLACEMENT_AXES.index(axis)] = min(max(value, lo), hi) / 1000.0
        self.state.pose = self.state.pose.replace(root_position_m=pos)
        self._drive_daemon()

    def reset_pose(self) -> None:
        """Back to the flat rest hand (same side)."""
        self.state.pose = HandPose.rest(hand=self.state.pose.hand)
        self.state.status.corrections = {}
        self._drive_daemon()

    def _drive_daemon(self) -> None:
        """Attached with "Follow the stream" off: an edited pose becomes the daemon's held
        pose (``set_pose``; the link limits the rate, the latest edit wins)."""
        if self.link is not None and not self.state.follow_stream:
            self.link.send_pose(self.state.pose)

    def select_finger(self, finger: str) -> None:
        """Choose the finger the Finger control panel drives."""
        check_choice(finger, "finger", FINGERS, error=CONFIG_ERROR)
        self.state.selected_finger = finger

    # ------------------------------------------------------------------ hand menu
    def set_constraints(self, on: bool) -> None:
        """Hand constraints on (joints drive their dependants) or off (free joints)."""
        self.state.hand.constraints_on = bool(on)
        if on:
            self.set_pose(self.state.pose)

    def set_hand_size_preset(self, preset: str) -> None:
        """One of the ANSUR II presets (``female-p5`` ... ``male-p95``)."""
        size = hand_size(preset)
        self._resize_edited(size)
        self.state.hand.size_preset = preset

    def set_custom_hand_size(self, length_mm: float, breadth_mm: float) -> None:
        """A custom hand length and breadth (validated like :class:`HandSize`)."""
        self._resize_edited(HandSize(float(length_mm), float(breadth_mm)))

    def set_hand(self, side: str) -> None:
        """Show a right or a left hand (the same angles, mirrored); with both hands shown, the
        control panels edit that hand instead (:meth:`edit_hand`)."""
        hand = check_hand(side)
        if self.state.other_pose is not None:
            self.edit_hand(hand)
            return
        self.edit_side = hand
        self.state.pose = self.state.pose.replace(hand=hand)

    # ------------------------------------------------------------------ two hands
    def edit_hand(self, side: str) -> None:
        """Choose the hand the control panels (and the Gestures and Animation panels) edit.

        With both hands shown the two swap roles: the chosen one becomes :attr:`GuiState.pose`,
        the other stays on screen as it is. With one hand this is :meth:`set_hand`.
        """
        hand = check_hand(side)
        state = self.state
        self.edit_side = hand
        if hand == state.side:
            return
        if state.other_pose is None:
            self.set_hand(hand)
            return
        state.pose, state.other_pose = state.other_pose, state.pose
        h = state.hand
        if h.other_size is not None:  # the sizes swap with the hands: the menu sizes this one
            edited = self.hand_size()
            self._set_menu_size(h.other_size)
            h.other_size = edited
        state.status.corrections = {}
        self._say(f"editing the {hand} hand")

    def show_both_hands(self, on: bool) -> None:
        """Show the other hand too (at rest, a shoulder width from the edited one), or only the
        edited hand. Attached to a daemon that runs two hands, the stream shows both anyway."""
        state = self.state
        if not on:
            state.other_pose = None
            state.hand.other_size = None  # the hand left with its own size
            return
        if state.other_pose is None:
            other: Hand = "left" if state.side == "right" else "right"
            state.other_pose = HandPose.rest(hand=other)
            self._frame_pair()

    def shown_poses(self) -> HandPose | dict[Hand, HandPose]:
        """The pose on screen as stored: the edited hand's, or ``{hand: pose}`` of both."""
        state = self.state
        if state.other_pose is None:
            return state.pose
        return {state.side: state.pose, state.other_pose.hand: state.other_pose}

    def drawn_hands(self) -> HandPose | dict[Hand, HandPose]:
        """What the display areas draw: the edited pose, or both hands placed as a pair (a hand
        without a root of its own in the natural posture, see
        :func:`~vhand_live.render.placement.place_pair`)."""
        shown = self.shown_poses()
        if isinstance(shown, HandPose):
            return shown
        from vhand_live.render.placement import place_pair

        return place_pair(shown)

    def _frame_pair(self) -> None:
        """Both hands just appeared: a rig the user has not moved becomes the two-hand rig
        (the default box scaled to frame a pair), as the daemon's twin does."""
        from vhand_live.render.camera import CameraRig
        from vhand_live.render.placement import pair_rig

        size = self.rig[0].size
        default = CameraRig.default(size=size)
        untouched = len(default) == len(self.rig) and all(
            np.allclose(mine.world_from_camera, theirs.world_from_camera)
            and mine.fov_y_deg == theirs.fov_y_deg
            for mine, theirs in zip(self.rig.cameras, default.cameras, strict=True)
        )
        if untouched:
            pair = pair_rig(size)
            self.rig.cameras[:] = pair.cameras
            self.rig.box = pair.box

    # ------------------------------------------------------------------ viewing
    def _camera_index(self, camera: int) -> int:
        return check_int(camera, "camera", 0, len(self.rig) - 1, error=CONFIG_ERROR)

    def select_display(self, index: int) -> None:
        """Choose the display area the Viewing panel's settings apply to."""
        self.state.viewing.selected_display = check_int(
            index, "display area", 0, NUM_DISPLAYS - 1, error=CONFIG_ERROR
        )

    def _display(self) -> Any:
        v = self.state.viewing
        return v.displays[v.selected_display]

    def set_display_camera(self, camera: int) -> None:
        """Bind the selected display area to one of the nine cameras."""
        self._display().camera = self._camera_index(camera)

    def selected_camera(self) -> Any:
        """The rig camera the selected display area shows."""
        return self.rig[self._display().camera]

    def set_focus(self, fov_y_deg: float) -> None:
        """The "Camera focusing" slider: the selected display's camera field of view."""
        lo, hi = FOCUS_RANGE_DEG
        self.selected_camera().focus(min(max(float(fov_y_deg), lo), hi))

    def set_style(self, style: str) -> None:
        """Drawing style of the selected display area: solid, lines or points."""
        self._display().style = check_choice(
            style, "drawing style", DRAW_STYLES, error=CONFIG_ERROR
        )

    def set_lighting(self, lighting: str) -> None:
        """Phong (with highlights) or diffuse lighting, for every display area."""
        self.state.viewing.lighting = check_choice(
            lighting, "lighting", LIGHTINGS, error=CONFIG_ERROR
        )

    def set_colouring(self, colouring: str) -> None:
        """Skin colour or one colour per finger."""
        self.state.viewing.colouring = check_choice(
            colouring, "colours", COLOURINGS, error=CONFIG_ERROR
        )

    def set_background(self, rgb: tuple[float, float, float]) -> None:
        """Background colour of the virtual environment, components 0..1."""
        r, g, b = (
            check_number(c, f"background component {i}", 0.0, 1.0, error=CONFIG_ERROR)
            for i, c in enumerate(check_array(rgb, "background", (3,), error=CONFIG_ERROR))
        )
        self.state.viewing.background_rgb = (r, g, b)

    def rotate_camera(self, axis: str, angle_deg: float) -> None:
        """The "Camera rot" dial: turn the selected display's camera about its own axis."""
        self.state.viewing.rotation_axis = check_choice(
            axis, "rotation axis", AXES, error=CONFIG_ERROR
        )
        self.selected_camera().rotate(axis, float(angle_deg))

    def reset_camera(self) -> None:
        """Put the selected display's camera back where the default rig has it."""
        from vhand_live.render.camera import CameraRig

        index = self._display().camera
        self.rig.cameras[index] = CameraRig.default()[index]
        self.state.viewing.rotation_dial_deg = 0.0

    def orbit_movable(self, dx_px: float, dy_px: float) -> None:
        """Mouse drag on a display showing camera 0: orbit it around the hand."""
        cam = self.rig[0]
        if dx_px:
            cam.orbit("y", -dx_px * ORBIT_DEG_PER_PX)
        if dy_px:
            cam.orbit("x", dy_px * ORBIT_DEG_PER_PX)

    def zoom_movable(self, wheel_steps: float) -> None:
        """Mouse wheel on a display showing camera 0: zoom (one step = 10 %)."""
        cam = self.rig[0]
        cam.zoom(1.1**wheel_steps)
        lo, hi = FOCUS_RANGE_DEG
        cam.focus(min(max(cam.fov_y_deg, lo), hi))

    # ------------------------------------------------------------------ gestures
    def refresh_tree(self) -> None:
        """Re-read the database's groups, gestures and animations into the tree."""
        db = self._need_db()
        tree: dict[str, list[str]] = {}
        anims: dict[str, list[str]] = {}
        for group in db.list_groups():
            tree[group.name] = []
            anims[group.name] = []
        for gesture in db.list_gestures():
            tree[gesture.group].append(gesture.name)
        for animation in db.list_animations():
            anims[animation.group].append(animation.name)
        self.state.gestures.tree = tree
        self.state.gestures.animation_tree = anims

    def select_gesture(self, group: str, name: str) -> None:
        """Click in the gesture list: select it (for load, rename, delete, copy); the panel
        shows its hand size (each hand's when a pair's differ)."""
        from vhand_live.db.records import size_text

        browser = self.state.gestures
        browser.selected = (group, name)
        browser.rename_to = name
        browser.save_group, browser.save_name = group, name
        browser.selected_size = ""
        if self.db is not None and self.db.has_gesture(join_key(group, name)):
            browser.selected_size = size_text(self.db.get_gesture(join_key(group, name)).hand_sizes)

    def load_gesture(self, group: str, name: str) -> None:
        """Show a stored gesture; the control panels then fine-tune it."""
        gesture = self._need_db().get_gesture(join_key(group, name))
        self.select_gesture(group, name)
        state = self.state
        poses = gesture.poses
        if len(poses) == 2:  # a two-hand gesture shows both; the edited side stays edited
            other: Hand = "left" if state.side == "right" else "right"
            first_pair = state.other_pose is None
            state.pose, state.other_pose = poses[state.side], poses[other]
            self._show_sizes(gesture.hand_sizes)  # each hand as stored, as its pose is
            if first_pair:
                self._frame_pair()
        else:  # one hand goes onto the edited hand, whose side and size it takes
            state.pose = gesture.pose.replace(hand=state.pose.hand)
        state.status.corrections = {}
        self._say(f"loaded {group}/{name} (stored hand size {state.gestures.selected_size})")

    def save_gesture(self, group: str, name: str) -> None:
        """Store the current pose as ``group/name`` (the group is created if new); with both
        hands shown, a two-hand gesture."""
        db = self._need_db()
        db.save_gesture(
            group,
            name,
            self.shown_poses(),
            hand_size=self._sizes_of(self.state.shown_hands),  # each hand's own
            overwrite=True,
        )
        self.refresh_tree()
        self.select_gesture(group, name)
        self._say(f"saved {group}/{name}")

    def rename_gesture(self, new_name: str) -> None:
        """Rename the selected gesture within its group."""
        selected = self._selected_gesture()
        self._need_db().move_gesture(join_key(*selected), join_key(selected[0], new_name))
        self.refresh_tree()
        self.select_gesture(selected[0], new_name)
        self._say(f"renamed {selected[0]}/{selected[1]} to {new_name}")

    def move_gesture(self, new_group: str) -> None:
        """Move the selected gesture to another group."""
        group, name = self._selected_gesture()
        self._need_db().move_gesture(join_key(group, name), join_key(new_group, name))
        self.refresh_tree()
        self.select_gesture(new_group, name)

    def request_delete(self) -> None:
        """The Delete button: ask for confirmation before deleting the selected gesture."""
        self.state.gestures.confirm_delete = self._selected_gesture()

    def confirm_delete(self) -> None:
        """The confirmation's "Delete": delete the gesture that was asked about.

        Animations that use it keep a copy of its pose (``detach``), so they play on unchanged.
        """
        pending = self.state.gestures.confirm_delete
        if pending is None:
            raise DatabaseError("no delete is awaiting confirmation")
        self.state.gestures.confirm_delete = None
        self._need_db().delete_gesture(join_key(*pending), detach=True)
        if self.state.gestures.selected == pending:
            self.state.gestures.selected = None
        self.refresh_tree()
        self._say(f"deleted {pending[0]}/{pending[1]}")

    def cancel_delete(self) -> None:
        """The confirmation's "Cancel"."""
        self.state.gestures.confirm_delete = None

    def _selected_gesture(self) -> tuple[str, str]:
        selected = self.state.gestures.selected
        if selected is None:
            raise DatabaseError("select a gesture in the list first")
        return selected

    # ------------------------------------------------------------------ animation
    def new_animation(self, name: str, group: str | None = None) -> None:
        """Start a new, empty animation."""
        anim = self.state.animation
        anim.name = check_name("animation", name)
        if group is not None:
            anim.group = check_name("group", group)
        anim.keyframes = []
        anim.selected = None
        self.stop()

    def copy_gesture(self, group: str, name: str, start_s: float) -> None:
        """The "Copy" button: put a gesture into the animation at a start time.

        It goes right after the selected keyframe (or at the end when none is selected); its
        start time must lie strictly between its neighbours'.
        """
        from vhand_live.db.records import Keyframe

        gesture = self._need_db().get_gesture(join_key(group, name))
        key = f"{group}/{name}"
        if gesture.pair_pose is not None:  # a two-hand gesture makes a two-hand keyframe
            keyframe = Keyframe(float(start_s), gesture.pose, key, gesture.pair_pose)
        else:
            keyframe = Keyframe(float(start_s), gesture.pose.replace(hand=self.state.side), key)
        anim = self.state.animation
        index = len(anim.keyframes) if anim.selected is None else anim.selected + 1
        frames = list(anim.keyframes)
        frames.insert(index, keyframe)
        self._check_times(frames)
        anim.keyframes = frames
        anim.selected = index

    def copy_current_pose(self, start_s: float) -> None:
        """Put the pose on screen (not a stored gesture) into the animation; with both hands
        shown, a two-hand keyframe."""
        from vhand_live.db.records import Keyframe

        anim = self.state.animation
        index = len(anim.keyframes) if anim.selected is None else anim.selected + 1
        frames = list(anim.keyframes)
        frames.insert(index, Keyframe.of_hands(float(start_s), self.shown_poses()))
        self._check_times(frames)
        anim.keyframes = frames
        anim.selected = index

    def select_keyframe(self, index: int | None) -> None:
        """Click in the sequence: the keyframe to delete, retime, or insert after."""
        anim = self.state.animation
        if index is not None and not 0 <= index < len(anim.keyframes):
            raise DatabaseError(f"keyframe {index} does not exist ({len(anim.keyframes)} frames)")
        anim.selected = index
        if index is not None:
            anim.start_time_s = anim.keyframes[index].start_s

    def delete_keyframe(self) -> None:
        """The "Del" button: remove the selected keyframe."""
        anim = self.state.animation
        if anim.selected is None:
            raise DatabaseError("select a keyframe in the sequence first")
        frames = list(anim.keyframes)
        del frames[anim.selected]
        anim.keyframes = frames
        anim.selected = min(anim.selected, len(frames) - 1) if frames else None

    def set_keyframe_start(self, index: int, start_s: float) -> None:
        """Change a keyframe's start time (it must stay between its neighbours)."""
        from dataclasses import replace

        anim = self.state.animation
        self.select_keyframe(index)
        frames = list(anim.keyframes)
        frames[index] = replace(frames[index], start_s=float(start_s))
        self._check_times(frames)
        anim.keyframes = frames
        anim.start_time_s = float(start_s)

    @staticmethod
    def _check_times(frames: list[Any]) -> None:
        from vhand_live.db.records import check_keyframes

        check_keyframes(frames)

    def _animation_hands(self) -> tuple[Hand, ...]:
        """The hands the edited animation holds: its first keyframe's, or the edited side's
        while it has none."""
        anim = self.state.animation
        return tuple(anim.keyframes[0].poses) if anim.keyframes else (self.state.side,)

    def edited_animation(self) -> Animation:
        """The animation being edited as a database value (raises if it has no keyframes)."""
        from vhand_live.db.records import Animation, row_sizes

        anim = self.state.animation
        hands = self._animation_hands()
        size, pair_size = row_sizes(hands, self._sizes_of(hands), "animation")
        return Animation(
            anim.group,
            anim.name,
            tuple(anim.keyframes),
            hand_size=size,
            pair_hand_size=pair_size,
        )

    def animation_size_label(self) -> str:
        """The edited animation's hand size(s) as the Animation panel shows them (what
        :meth:`save_animation` stores)."""
        from vhand_live.db.records import size_text

        return size_text(self._sizes_of(self._animation_hands()))

    def play(self, speed: float | None = None) -> None:
        """The "Display" button: play the edited animation at "Speed X"."""
        anim = self.state.animation
        if speed is not None:
            anim.speed = check_number(
                speed, "speed (a multiplier)", 0.0, above=True, error=raising(DatabaseError)
            )
        self._player = self.edited_animation().player(
            anim.speed, project=self.state.hand.constraints_on
        )
        anim.playing = True
        anim.play_time_s = 0.0
        self._show_played(0.0)

    def stop(self) -> None:
        """Stop playback (the hand keeps the last shown pose)."""
        self.state.animation.playing = False
        self._player = None

    def tick(self, dt_s: float) -> None:
        """Advance playback by ``dt_s`` seconds of wall-clock time and follow a background
        recording (called every frame)."""
        self._follow_recording()
        anim = self.state.animation
        if not anim.playing or self._player is None:
            return
        anim.play_time_s += max(float(dt_s), 0.0)
        self._show_played(anim.play_time_s)
        if self._player.finished(anim.play_time_s):
            self.stop()

    def _show_played(self, t_s: float) -> None:
        """Show the playing animation at ``t_s``: its hand, or both hands of a two-hand one
        (the edited side stays the edited side)."""
        assert self._player is not None
        state = self.state
        poses = self._player.poses_at(t_s)
        if len(poses) == 1:
            (played,) = poses.values()
            if state.other_pose is not None and played.hand == state.other_pose.hand:
                state.other_pose = played  # a one-hand animation of the hand not edited
            else:
                state.pose = played
            return
        first_pair = state.other_pose is None
        other: Hand = "left" if state.side == "right" else "right"
        state.pose, state.other_pose = poses[state.side], poses[other]
        if first_pair:
            self._frame_pair()

    def showcase(self, t_s: float) -> tuple[HandPose, str] | None:
        """The pose at ``t_s`` of the small lower-right animation display (the paper's figure 1)
        and what it shows: the animation being edited, looped, once it has two keyframes;
        before that the built-in :data:`SHOWCASE_ANIMATION` from the database; None if neither.
        """
        anim = self.state.animation
        edited = len(anim.keyframes) >= 2
        # what the shown animation depends on (poses as bytes: arrays do not compare as keys)
        frames = tuple(
            (k.start_s, k.pose.angles_deg.tobytes(), k.pose.hand) for k in anim.keyframes
        )
        key = (edited, frames if edited else None, tuple(self.hand_sizes().items()))
        if self._showcase is None or self._showcase[0] != key:
            self._showcase = (key, *self._showcase_player(edited))
        _, player, label = self._showcase
        if player is None:
            return None
        return player.pose_at(t_s), label

    def _showcase_player(self, edited: bool) -> tuple[AnimationPlayer | None, str]:
        if edited:
            anim = self.state.animation
            player = self.edited_animation().player(loop=True, project=False)
            return player, f"{anim.group}/{anim.name}"
        if self.db is not None and self.db.has_animation(SHOWCASE_ANIMATION):
            stored = self.db.get_animation(SHOWCASE_ANIMATION)
            return stored.player(loop=True, project=False), SHOWCASE_ANIMATION
        return None, ""

    def save_animation(self, group: str | None = None, name: str | None = None) -> None:
        """The "Save" button: store the edited animation as ``group/name``."""
        anim = self.state.animation
        if group is not None:
            anim.group = group
        if name is not None:
            anim.name = name
        edited = self.edited_animation()
        self._need_db().save_animation(
            edited.group,
            edited.name,
            edited.keyframes,
            hand_size=edited.hand_sizes,
            overwrite=True,
        )
        self.refresh_tree()
        self._say(f"saved animation {anim.group}/{anim.name} ({len(anim.keyframes)} keyframes)")

    def load_animation(self, group: str, name: str) -> None:
        """Open a stored animation in the editor."""
        stored = self._need_db().get_animation(join_key(group, name))
        anim = self.state.animation
        anim.group, anim.name = stored.group, stored.name
        anim.keyframes = list(stored.keyframes)
        anim.selected = None
        self.stop()
        if len(stored.hands) == 2:  # saved again, it keeps each hand's stored size
            self._show_sizes(stored.hand_sizes)

    # ------------------------------------------------------------------ attached mode
    def _need_link(self) -> DaemonLink:
        if self.link is None:
            raise ConfigError("not attached to a daemon (start with --attach)")
        return self.link

    def poll_daemon(self) -> dict[Hand, Any]:
        """Once per frame while attached: send an edit the link held back, then show what the
        stream brought (the newest pose of each hand; returned).

        Following the stream, the edited hand's pose goes to :attr:`GuiState.pose` and the other
        hand's to :attr:`GuiState.other_pose`; while only one hand streams, the panels edit that
        one (as a one-hand daemon always did). A failed send goes to the status bar: the frame
        must go on.
        """
        link = self._need_link()
        state, status = self.state, self.state.status
        try:
            link.flush_pose()
        except VHandError as exc:
            status.message = f"error: {exc}"
        newest = link.poll()
        if newest:
            shown = newest.get(state.side) or next(iter(newest.values()))
            status.source = f"daemon {link.pub} ({shown.source or 'unnamed source'})"
            status.rate_hz = link.rate_hz(shown.pose.hand)
            # Both stamps are the daemon's Unix-epoch clock (vhand.pose/1).
            status.latency_ms = max(time.time() - shown.published, 0.0) * 1000.0
            if state.follow_stream and not state.animation.playing:
                self._show_streamed(newest, one_hand=len(link.hands_heard) == 1)
            return newest
        quiet = link.silent_for_s()
        if quiet is not None:
            waited = "no poses yet" if link.received == 0 else "no poses"
            status.source = f"daemon {link.pub}: {waited} for {quiet:.0f} s"
            status.rate_hz = 0.0
        return newest

    def _show_streamed(self, newest: dict[Hand, Any], *, one_hand: bool) -> None:
        state = self.state
        first_pair = state.other_pose is None
        if one_hand:  # the streamed hand replaces whatever was shown
            shown = {hand: message.pose for hand, message in newest.items()}
        else:
            shown = {state.pose.hand: state.pose}
            if state.other_pose is not None:
                shown[state.other_pose.hand] = state.other_pose
            shown.update((hand, message.pose) for hand, message in newest.items())
        # the hand the user chose, once it streams (a hand may be heard a moment before the other)
        edited = self.edit_side if self.edit_side in shown else next(iter(shown))
        state.pose = shown.pop(edited)
        state.other_pose = next(iter(shown.values()), None)
        if edited in newest:
            state.status.corrections = dict(newest[edited].corrections_deg)
        if first_pair and state.other_pose is not None:
            self._frame_pair()
            self._adopt_daemon_sizes()

    def _adopt_daemon_sizes(self) -> None:
        """A daemon's two hands just appeared: show each at the size its channel runs
        (``status``: ``hands.X.size``, the twin's ``[hands.X] size``), so that the hands drawn
        and saved here are the twin's. A reply without them keeps the Hand menu's size."""
        try:
            reply = self._need_link().request("status")
            sizes: dict[Hand, HandSize] = {
                check_hand(hand): hand_size(entry["size"]) for hand, entry in reply["hands"].items()
            }
        except (VHandError, KeyError, TypeError, AttributeError) as exc:
            log.info("the daemon's hand sizes are unknown (%s): %r", type(exc).__name__, exc)
            self._say("the daemon's status names no hand sizes: both hands at the Hand menu's")
            return
        if set(sizes) == {"right", "left"}:
            self._show_sizes(sizes)

    def _hand_field(self) -> dict[str, Any]:
        """``hand`` for a hand-specific command: the edited hand when the daemon runs two (one
        hand takes the command without it)."""
        link = self._need_link()
        return {"hand": self.state.side} if len(link.hands_heard) > 1 else {}

    def daemon_command(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """Send a control command to the attached daemon; the reply map."""
        reply: dict[str, Any] = self._need_link().request(cmd, **fields)
        self._say(f"daemon: {cmd} ok")
        return reply

    def daemon_snapshot(self, group: str, name: str) -> None:
        """Ask the daemon to store its current pose as ``group/name`` (in its database)."""
        self.daemon_command(
            "snapshot", group=group, name=name, overwrite=True, **self._hand_field()
        )
        if self.db is not None:
            self.refresh_tree()

    def daemon_play(self, key: str, speed: float = 1.0) -> None:
        """Make the daemon play a gesture or animation ``GROUP/NAME`` as its source."""
        self.daemon_command("play", name=key, speed=float(speed), **self._hand_field())

    def daemon_recording(self, on: bool) -> None:
        """Start or stop the daemon's live recording (it writes on the daemon's machine)."""
        if on:
            reply = self.daemon_command("record_start")
            self.state.status.recording = f"daemon recording to {reply.get('path', '?')}"
        else:
            self.daemon_command("record_stop")
            self.state.status.recording = "idle"

    def daemon_take(self, on: bool, group: str = "takes", name: str = "take-1") -> None:
        """Start capturing the daemon's stream as an animation, or stop and store it."""
        if on:
            self.daemon_command("take_start", group=group, name=name, **self._hand_field())
        else:
            self.daemon_command("take_stop")
            if self.db is not None:
                self.refresh_tree()

    # ------------------------------------------------------------------ recording
    def set_record_camera(self, camera: int, on: bool) -> None:
        """Tick or untick a camera in the Recording panel."""
        self.state.recording.cameras[self._camera_index(camera)] = bool(on)

    def request_record(self) -> None:
        """The Record button: start the recording in the background (an error is shown on the
        status bar instead of raised)."""
        self.attempt(self.start_recording)

    def recording_plan(self) -> RecordingPlan:
        """The Recording panel's settings, validated and copied into a :class:`RecordingPlan`.

        Records the current pose (one frame) or, when the source is ``animation``, the edited
        animation on the paper's stopped clock: ``frames`` frames at ``fps`` (frame ``i`` shows
        playback time ``i / fps`` at the animation's speed), none skipped however slow.
        """
        from vhand_live.recorder import MANIFEST_NAME, frame_times
        from vhand_live.render import RenderStyle

        rec = self.state.recording
        cameras = tuple(i for i, on in enumerate(rec.cameras) if on)
        if not cameras:
            raise RecordingError("tick at least one camera to record")
        if not (16 <= rec.width <= 8192 and 16 <= rec.height <= 8192):
            raise RecordingError(
                f"image size must be 16..8192 pixels each way, got {rec.width}x{rec.height}"
            )
        poses: HandPose | dict[Hand, HandPose]
        if rec.source == "animation":
            times = frame_times(int(rec.frames), float(rec.fps))
            animation = self.edited_animation()
            by_hand = animation.hand_poses_at(
                times * self.state.animation.speed, project=self.state.hand.constraints_on
            )
            if len(by_hand) == 1:
                poses = next(iter(by_hand.values()))
            else:
                from vhand_live.render.placement import place_pair

                poses = place_pair(by_hand)  # placed as the display areas draw them
            source: dict[str, Any] = {
                "animation": animation.key,
                "speed": self.state.animation.speed,
            }
        else:
            times = frame_times(1, float(rec.fps))
            poses = self.drawn_hands()  # both hands when both are shown, placed as drawn
            source = {"gui": "current pose"}
        if (Path(rec.out_dir) / MANIFEST_NAME).exists() and not rec.overwrite:
            raise RecordingError(
                f"{rec.out_dir} already holds a recording; tick Overwrite to replace it"
            )
        viewing = self.state.viewing
        return RecordingPlan(
            poses=poses,
            times_s=times,
            rig=self.rig.with_size((rec.width, rec.height)),
            cameras=cameras,
            out_dir=Path(rec.out_dir),
            prefix=rec.prefix,
            fps=float(rec.fps),
            style=RenderStyle(
                lighting=viewing.lighting,
                colors=viewing.colouring,
                background_rgb=viewing.background_rgb,
            ),
            depth=rec.depth,
            masks=rec.masks,
            hand_size=self._recorded_size(poses),
            source=source,
            overwrite=rec.overwrite,
        )

    def _recorded_size(
        self, poses: HandPose | dict[Hand, HandPose]
    ) -> HandSize | dict[Hand, HandSize]:
        """The recording's ``hand_size``: the hand's, or each hand's of a pair whose sizes
        differ (the manifest then names both)."""
        hands: Sequence[Hand] = (poses.hand,) if isinstance(poses, HandPose) else tuple(poses)
        sizes = self._sizes_of(hands)
        if len(set(sizes.values())) == 1:
            return next(iter(sizes.values()))
        return sizes

    def start_recording(self) -> BackgroundRecording:
        """Start the Recording panel's recording on a worker thread; returns at once.

        The settings are checked here (a bad one raises and starts nothing); the frames are
        rendered by the worker's own offscreen renderer, with the window's skin when there is
        one. :meth:`tick` follows its progress; :meth:`cancel_recording` stops it.
        """
        if self.recording_job is not None:
            raise RecordingError("a recording is already running: wait for it or cancel it")
        plan = self.recording_plan()
        meshes = []
        if self.skins is not None and self.skins.has_template():
            meshes = [self.skins.mesh(hand, plan.size_of(hand)) for hand in plan.hands]
        self.recording_job = BackgroundRecording(plan, meshes)
        rec = self.state.recording
        rec.running, rec.progress = True, 0.0
        self.state.status.recording = f"recording frame 0/{plan.total}"
        self._say(f"recording {plan.total} frame(s) to {plan.out_dir}")
        return self.recording_job

    def cancel_recording(self) -> None:
        """The Cancel button: stop the running recording after its current frame; the frames
        written so far stay, listed in a manifest marked ``interrupted``."""
        if self.recording_job is None:
            raise RecordingError("no recording is running")
        self.recording_job.cancel()
        self.state.status.recording = "cancelling"

    def record(self) -> Path:
        """Record from the Recording panel's settings and wait for it; returns the manifest
        (scripts; the window uses :meth:`start_recording`). Raises what stopped it."""
        job = self.start_recording()
        job.wait()
        self._follow_recording()
        if job.error is not None:
            raise job.error
        return job.manifest

    def _follow_recording(self) -> None:
        """Show the running recording's progress; once it ended, its outcome."""
        job = self.recording_job
        if job is None:
            return
        rec = self.state.recording
        done, total = job.frames_done, job.total
        rec.progress = done / total
        if job.running:
            if self.state.status.recording != "cancelling":
                self.state.status.recording = f"recording frame {done}/{total}"
            return
        job.wait()
        self.recording_job = None
        rec.running = False
        self.state.status.recording = "idle"
        if job.error is not None:
            rec.message = f"recording failed: {job.error}"
            self._say(f"error: {job.error}")
            return
        rec.last_manifest = str(job.manifest)
        cameras = len(job.plan.cameras)
        if job.cancelled:
            rec.message = (
                f"cancelled: {job.frames_written} of {total} frame(s) x {cameras} camera(s) "
                f"kept in {job.plan.out_dir} (marked interrupted)"
            )
        else:
            rec.message = (
                f"wrote {job.frames_written} frame(s) x {cameras} camera(s) to {job.plan.out_dir}"
            )
        self._say(rec.message)


def _right_first(hand: Hand) -> bool:
    return hand != "right"


__all__ = ["FOCUS_RANGE_DEG", "GuiActions"]
