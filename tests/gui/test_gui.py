"""The interactive twin: the action layer on its own, and the real window under Xvfb.

The window tests start their own X server (Xvfb on a free display number), open the GUI in it
with a real OpenGL context (llvmpipe), drive it through its action layer and through ImGui's
input events, and check the pixels it draws.
"""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq
from hypothesis import given
from hypothesis import strategies as st

from tests.processes import spawn
from tests.xserver import private_xvfb
from vhand_live.db import GestureDB
from vhand_live.errors import ConfigError, DatabaseError, PoseError, ProtocolError
from vhand_live.gui.actions import GuiActions
from vhand_live.gui.app import MENU_HEIGHT_PX, GuiApp, Layout
from vhand_live.gui.controls import control_for
from vhand_live.gui.state import PANELS, GuiState
from vhand_live.model.dofs import DOF_INDEX, FINGERS
from vhand_live.model.pose import HandPose
from vhand_live.render.camera import CameraRig
from vhand_live.wire import decode_request, encode_pose, encode_reply

_CURL = {"mcp": 80.0, "pip": 95.0, "dip": 60.0}
BASE_GESTURES = {
    "open": {},
    "fist": {f"{f}_{j}_flex": v for f in FINGERS for j, v in _CURL.items()},
    "point": {f"{f}_{j}_flex": v for f in FINGERS[1:] for j, v in _CURL.items()},
}
SHOTS = Path(os.environ.get("VHAND_GUI_SHOTS", "")) if os.environ.get("VHAND_GUI_SHOTS") else None


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def xvfb() -> Iterator[str]:
    """A private X server for this module's windows; DISPLAY points at it meanwhile."""
    with private_xvfb("1280x800x24", range(90, 190)) as display:
        yield display


def _actions(**kwargs: object) -> GuiActions:
    state = GuiState()
    state.hand.constraints_on = False
    return GuiActions(state, CameraRig.default(), **kwargs)  # type: ignore[arg-type]


def _non_blank(image: np.ndarray) -> bool:
    """More than a flat fill: many distinct colours and real contrast."""
    flat = image.reshape(-1, 3)
    distinct = len(np.unique(flat[:: max(len(flat) // 20000, 1)], axis=0))
    return distinct > 8 and float(flat.std()) > 8.0


def _save(name: str, image: np.ndarray) -> None:
    if SHOTS is not None:
        from PIL import Image

        SHOTS.mkdir(parents=True, exist_ok=True)
        Image.fromarray(image).save(SHOTS / f"{name}.png")


# ---------------------------------------------------------------------- pure layer
def test_layout_has_one_large_and_four_small_displays_above_the_panels() -> None:
    layout = Layout.for_window(1280, 800)
    large, *small = layout.displays
    assert len(small) == 4
    assert all(large.w * large.h > 2 * s.w * s.h for s in small)
    for i, a in enumerate(layout.displays):
        assert a.y + a.h <= layout.panels.y
        for b in layout.displays[i + 1 :]:
            overlap_x = min(a.x + a.w, b.x + b.w) - max(a.x, b.x)
            overlap_y = min(a.y + a.h, b.y + b.h) - max(a.y, b.y)
            assert overlap_x <= 0 or overlap_y <= 0
    assert layout.panels.y + layout.panels.h == layout.status.y


@given(st.integers(640, 4096), st.integers(480, 4096))
def test_layout_fills_any_window_without_overlap(width: int, height: int) -> None:
    layout = Layout.for_window(width, height)
    rects = (*layout.displays, layout.panels, layout.animation, layout.status)
    for i, a in enumerate(rects):
        assert a.w > 0 and a.h > 0
        assert a.x >= 0 and a.x + a.w <= width and a.y >= 0 and a.y + a.h <= height
        for b in rects[i + 1 :]:
            overlap_x = min(a.x + a.w, b.x + b.w) - max(a.x, b.x)
            overlap_y = min(a.y + a.h, b.y + b.h) - max(a.y, b.y)
            assert overlap_x <= 0 or overlap_y <= 0
    covered = sum(r.w * r.h for r in rects)
    assert covered >= 0.97 * width * (height - MENU_HEIGHT_PX)  # rounding leaves slivers only


@given(st.sampled_from(sorted(DOF_INDEX)), st.floats(-1e6, 1e6))
def test_set_joint_keeps_any_value_within_its_controls_range(dof: str, value: float) -> None:
    actions = _actions()
    control = control_for(dof)
    kept = actions.set_joint(dof, value)
    assert control.min_deg <= kept <= control.max_deg
    assert kept == pytest.approx(min(max(value, control.min_deg), control.max_deg))


def test_bad_viewing_settings_are_refused_and_change_nothing() -> None:
    actions = _actions()
    before = (actions.state.viewing.selected_display, actions.state.viewing.background_rgb)
    with pytest.raises(ConfigError, match=r"^display area must be an integer in \[0, "):
        actions.select_display(99)
    with pytest.raises(ConfigError, match=r"^background component 1 must be a number in \[0, 1\]"):
        actions.set_background((0.5, 1.5, 0.0))
    with pytest.raises(ConfigError, match=r"^background must be a list of 3 numbers"):
        actions.set_background((0.5, 0.5))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^lighting must be 'phong' or 'diffuse', got 'neon'"):
        actions.set_lighting("neon")
    with pytest.raises(DatabaseError, match=r"^speed \(a multiplier\) must be a number > 0"):
        actions.play(0.0)
    assert (actions.state.viewing.selected_display, actions.state.viewing.background_rgb) == before


def test_set_joint_keeps_the_value_within_the_controls_range() -> None:
    actions = _actions()
    assert actions.set_joint("index_pip_flex", 60.0) == 60.0
    assert actions.set_joint("index_pip_flex", 500.0) == 110.0  # PIP range 0..110
    assert actions.state.pose.angles_deg[0, DOF_INDEX["index_pip_flex"]] == 110.0
    with pytest.raises(PoseError, match="unknown joint"):
        actions.set_joint("index_pop_flex", 1.0)
    with pytest.raises(PoseError, match="finite"):
        actions.set_joint("index_mcp_flex", float("nan"))
    assert actions.attempt(actions.set_joint, "nope", 1.0) is None
    assert "unknown joint" in actions.state.status.message


def test_wrist_displacement_moves_the_root_in_millimetres() -> None:
    actions = _actions()
    actions.set_displacement("y", 25.0)
    assert actions.state.pose.root_position_m[0].tolist() == pytest.approx([0.0, 0.025, 0.0])
    with pytest.raises(ConfigError):
        actions.set_displacement("w", 1.0)


def test_viewing_actions_change_the_selected_displays_camera() -> None:
    actions = _actions()
    actions.select_display(2)
    actions.set_display_camera(5)
    assert actions.state.viewing.displays[2].camera == 5
    before = actions.rig[5].world_from_camera.copy()
    actions.rotate_camera("z", 30.0)
    after = actions.rig[5].world_from_camera
    assert np.allclose(before[:3, 3], after[:3, 3])  # rotation in place
    assert not np.allclose(before[:3, :3], after[:3, :3])
    actions.set_focus(20.0)
    assert actions.rig[5].fov_y_deg == pytest.approx(20.0)
    actions.reset_camera()
    default = CameraRig.default()[5]
    assert np.allclose(actions.rig[5].world_from_camera, before)
    assert actions.rig[5].fov_y_deg == pytest.approx(default.fov_y_deg)
    actions.set_style("points")
    assert [d.style for d in actions.state.viewing.displays].count("points") == 1
    with pytest.raises(ConfigError):
        actions.set_display_camera(9)
    with pytest.raises(ConfigError):
        actions.set_style("wireframe")
    with pytest.raises(ConfigError):
        actions.set_background((1.0, 2.0, 0.0))


def test_hand_menu_size_and_side() -> None:
    actions = _actions()
    actions.set_hand_size_preset("female-p5")
    assert actions.hand_size().length_mm == 165.0
    actions.set_custom_hand_size(200.0, 90.0)
    assert actions.state.hand.size_preset is None
    assert (actions.hand_size().length_mm, actions.hand_size().breadth_mm) == (200.0, 90.0)
    with pytest.raises(ConfigError):
        actions.set_custom_hand_size(20.0, 90.0)
    actions.set_hand("left")
    assert actions.state.pose.hand == "left"


def test_orbit_moves_the_movable_camera_around_the_hand() -> None:
    actions = _actions()
    cam = actions.rig[0]
    centre = cam.look_at_m
    radius = np.linalg.norm(cam.position_m - centre)
    start = cam.position_m
    actions.orbit_movable(50.0, -20.0)
    assert not np.allclose(cam.position_m, start)
    assert np.linalg.norm(cam.position_m - centre) == pytest.approx(radius)
    fov = cam.fov_y_deg
    actions.zoom_movable(2.0)
    assert cam.fov_y_deg < fov


# ---------------------------------------------------------------------- the window
@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GestureDB]:
    database = GestureDB.open(tmp_path_factory.mktemp("db") / "gestures.db", seed=False)
    for name, angles in BASE_GESTURES.items():
        database.save_gesture("base", name, HandPose.from_angles(angles))
    try:
        yield database
    finally:
        database.close()


@pytest.fixture(scope="module")
def app(xvfb: str, db: GestureDB) -> Iterator[GuiApp]:
    gui = GuiApp(_actions(db=db), visible=True, vsync=False)
    try:
        yield gui
    finally:
        gui.close()


def _frames(app: GuiApp, n: int = 3) -> None:
    for _ in range(n):
        app.frame()


def _until_recorded(app: GuiApp, limit_s: float = 300.0) -> int:
    """Run frames until the background recording has ended; how many frames that took."""
    deadline = time.monotonic() + limit_s  # a guard against a hang, not a timing assertion
    frames = 0
    while app.state.recording.running:
        assert time.monotonic() < deadline, "the recording did not end"
        app.frame()
        frames += 1
    return frames


def test_every_panel_draws_non_blank_content(app: GuiApp) -> None:
    gui = app
    actions: GuiActions = gui.actions
    actions.set_joint("index_pip_flex", 70.0)
    shots = {}
    for panel in PANELS:
        actions.select_panel(panel)
        _frames(gui)
        assert actions.state.active_panel == panel
        layout = gui.layout()
        image = gui.screenshot(layout.panels)
        assert _non_blank(image), panel
        shots[panel] = image
        _save(f"panel-{panel.split()[0].lower()}", gui.screenshot())
    # each tab shows something of its own
    images = list(shots.values())
    for i, a in enumerate(images):
        for b in images[i + 1 :]:
            assert np.mean(np.any(a != b, axis=2)) > 0.01


def test_display_areas_show_the_hand_from_their_cameras(app: GuiApp) -> None:
    gui = app
    actions: GuiActions = gui.actions
    _frames(gui)
    layout = gui.layout()
    bg = np.array(actions.state.viewing.background_rgb) * 255
    for rect in layout.displays:
        image = gui.screenshot(rect).astype(float)
        inner = image[24:-4, 4:-4]  # below the caption, inside the selection border
        hand = np.linalg.norm(inner - bg, axis=2) > 40
        assert 30 < hand.sum() < 0.5 * hand.size
    # idle frames reuse the rendered views; a change renders them again
    rendered = gui.displays_rendered
    _frames(gui, 3)
    assert gui.displays_rendered == rendered
    before = gui.screenshot(layout.displays[0])
    actions.set_joint("index_mcp_flex", 60.0)
    _frames(gui, 1)
    assert gui.displays_rendered == rendered + 1
    assert np.mean(np.any(gui.screenshot(layout.displays[0]) != before, axis=2)) > 0.002
    # a new background colour reaches every display area
    actions.set_background((0.9, 0.1, 0.1))
    _frames(gui, 2)
    corner = gui.screenshot(layout.displays[3])[-6, -6]
    assert corner.tolist() == pytest.approx([230, 26, 26], abs=2)
    actions.set_background((0.18, 0.22, 0.28))


def test_widgets_drive_the_actions_through_real_input_events(app: GuiApp) -> None:
    """Click a tab, a radio button and a number field, type a value: the state follows."""
    import glfw

    gui = app
    actions: GuiActions = gui.actions
    platform = gui.platform
    panels = gui.layout().panels
    actions.state.hand.constraints_on = False
    actions.select_panel("Viewing")
    _frames(gui, 2)

    def click(x: float, y: float) -> None:
        platform._on_cursor(None, x, y)
        _frames(gui, 1)
        platform._on_button(None, 0, glfw.PRESS, 0)
        _frames(gui, 1)
        platform._on_button(None, 0, glfw.RELEASE, 0)
        _frames(gui, 1)

    # Positions in the lower panel (ImGui's built-in font and default style are fixed):
    click(panels.x + 225, panels.y + 17)  # the "Finger control" tab
    assert actions.state.active_panel == "Finger control"
    click(panels.x + 20, panels.y + 82)  # the "Middle" radio button
    assert actions.state.selected_finger == "middle"
    click(panels.x + 265, panels.y + 160)  # the PIP value field (selects its text)
    for ch in "45":
        platform._on_char(None, ord(ch))
        _frames(gui, 1)
    platform._on_key(gui.window, glfw.KEY_ENTER, 0, glfw.PRESS, 0)
    _frames(gui, 1)
    platform._on_key(gui.window, glfw.KEY_ENTER, 0, glfw.RELEASE, 0)
    _frames(gui, 1)
    assert actions.state.pose.angle("middle_pip_flex")[0] == pytest.approx(45.0)


def test_mouse_drag_on_the_movable_camera_orbits_it(app: GuiApp) -> None:
    gui = app
    actions: GuiActions = gui.actions
    platform = gui.platform
    layout = gui.layout()
    rect = layout.displays[0]
    assert actions.state.viewing.displays[0].camera == 0
    start = actions.rig[0].position_m
    x, y = rect.x + rect.w / 2, rect.y + rect.h / 2
    platform._on_cursor(None, x, y)
    _frames(gui, 1)
    platform._on_button(None, 0, 1, 0)  # glfw.PRESS
    _frames(gui, 1)
    for step in range(1, 6):
        platform._on_cursor(None, x + 12 * step, y)
        _frames(gui, 1)
    platform._on_button(None, 0, 0, 0)  # glfw.RELEASE
    _frames(gui, 1)
    assert not np.allclose(actions.rig[0].position_m, start)
    assert actions.state.viewing.selected_display == 0
    # a click on a small display area selects it for the Viewing panel
    small = layout.displays[4]
    platform._on_cursor(None, small.x + small.w / 2, small.y + small.h / 2)
    _frames(gui, 1)
    platform._on_button(None, 0, 1, 0)
    _frames(gui, 1)
    platform._on_button(None, 0, 0, 0)
    _frames(gui, 1)
    assert actions.state.viewing.selected_display == 4
    actions.select_display(0)
    platform._on_cursor(None, x, y)
    _frames(gui, 1)
    fov = actions.rig[0].fov_y_deg
    platform._on_scroll(None, 0.0, 1.0)
    _frames(gui, 1)
    assert actions.rig[0].fov_y_deg < fov


def test_constraints_on_move_the_dependants_of_a_joint() -> None:
    actions = _actions()
    actions.set_constraints(True)
    kept = actions.set_joint("index_pip_flex", 90.0)
    dip = actions.state.pose.angles_deg[0, DOF_INDEX["index_dip_flex"]]
    assert kept == pytest.approx(90.0)
    assert dip > 20.0  # the DIP follows the PIP (hand_reference.yaml DIP_from_PIP)
    assert "index_dip_flex" in actions.state.status.corrections
    actions.set_constraints(False)
    actions.set_joint("index_dip_flex", 0.0)
    assert actions.state.pose.angles_deg[0, DOF_INDEX["index_dip_flex"]] == 0.0
    assert actions.state.status.corrections == {}


def test_gesture_crud_through_the_actions(db: GestureDB) -> None:
    actions = _actions(db=db)
    assert actions.state.gestures.tree["base"] == ["fist", "open", "point"]
    actions.load_gesture("base", "fist")
    assert actions.state.pose.allclose(db.get_gesture("base/fist").pose)
    actions.set_joint("thumb_ip_flex", 12.5)
    actions.save_gesture("crud", "mine")
    assert db.get_gesture("crud/mine").pose.angle("thumb_ip_flex")[0] == 12.5
    assert actions.state.gestures.tree["crud"] == ["mine"]
    actions.rename_gesture("renamed")
    assert actions.state.gestures.tree["crud"] == ["renamed"]
    actions.move_gesture("crud-2")
    assert actions.state.gestures.tree["crud"] == []
    assert actions.state.gestures.selected == ("crud-2", "renamed")
    actions.move_gesture("crud")
    actions.request_delete()
    assert actions.state.gestures.confirm_delete == ("crud", "renamed")
    actions.cancel_delete()
    assert db.has_gesture("crud/renamed")
    actions.request_delete()
    actions.confirm_delete()
    assert not db.has_gesture("crud/renamed")
    assert actions.state.gestures.selected is None
    with pytest.raises(DatabaseError):
        actions.confirm_delete()
    with pytest.raises(DatabaseError):
        actions.rename_gesture("x")  # nothing selected


def test_animation_editing_keeps_start_times_ordered(db: GestureDB) -> None:
    actions = _actions(db=db)
    actions.new_animation("edit-me", group="edits")
    actions.copy_gesture("base", "open", 0.0)
    actions.copy_gesture("base", "fist", 1.0)
    actions.select_keyframe(0)
    actions.copy_gesture("base", "point", 0.5)  # inserted after the selected keyframe
    labels = [k.gesture for k in actions.state.animation.keyframes]
    assert labels == ["base/open", "base/point", "base/fist"]
    with pytest.raises(DatabaseError):
        actions.set_keyframe_start(1, 2.0)  # would pass the keyframe after it
    actions.set_keyframe_start(1, 0.25)
    actions.delete_keyframe()
    assert [k.start_s for k in actions.state.animation.keyframes] == [0.0, 1.0]
    actions.save_animation()
    actions.new_animation("other")
    assert actions.state.animation.keyframes == []
    assert "edit-me" in actions.state.gestures.animation_tree["edits"]
    actions.load_animation("edits", "edit-me")
    assert [k.start_s for k in actions.state.animation.keyframes] == [0.0, 1.0]
    actions.play(speed=2.0)
    actions.tick(0.25)  # 0.5 s of animation time at speed 2
    expected = actions.edited_animation().poses_at([0.5], project=False)
    assert actions.state.pose.allclose(expected, atol=1e-9)
    actions.tick(1.0)
    assert not actions.state.animation.playing
    assert actions.state.pose.allclose(db.get_gesture("base/fist").pose)


# ---------------------------------------------------------------------- attached mode
@pytest.fixture
def fake_daemon() -> Iterator[tuple[str, str, zmq.Socket, list[tuple[str, dict]]]]:
    """A real PUB socket and a REP thread on random loopback ports, speaking the wire format."""
    ctx = zmq.Context()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    pub_port = pub.bind_to_random_port("tcp://127.0.0.1")
    rep = ctx.socket(zmq.REP)
    rep.setsockopt(zmq.LINGER, 0)
    rep_port = rep.bind_to_random_port("tcp://127.0.0.1")
    requests: list[tuple[str, dict]] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            if not rep.poll(20):
                continue
            cmd, fields = decode_request(rep.recv())
            requests.append((cmd, fields))
            if cmd == "record_start":
                rep.send(encode_reply(True, path="/tmp/daemon-rec"))
            elif cmd == "status":  # each hand channel's size, as a two-hand daemon reports it
                sizes = {"right": {"size": "male-p95"}, "left": {"size": "female-p5"}}
                rep.send(encode_reply(True, hands=sizes))
            elif cmd == "play" and fields.get("name") == "no/such":
                rep.send(encode_reply(False, "no gesture or animation no/such"))
            else:
                rep.send(encode_reply(True))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{pub_port}", f"tcp://127.0.0.1:{rep_port}", pub, requests
    finally:
        stop.set()
        thread.join(timeout=5)
        rep.close(linger=0)
        pub.close(linger=0)
        ctx.term()


@pytest.fixture
def attached(fake_daemon: tuple) -> Iterator[tuple[GuiActions, Any, zmq.Socket, list]]:
    """Actions attached to the fake daemon through a real link: (actions, link, pub, requests)."""
    from vhand_live.gui.daemon_link import DaemonLink

    pub_endpoint, control_endpoint, pub, requests = fake_daemon
    link = DaemonLink(pub_endpoint, control_endpoint, timeout_s=2.0)
    try:
        yield _actions(link=link), link, pub, requests
    finally:
        link.close()


def test_attached_mode_shows_the_stream_and_sends_commands(attached: tuple) -> None:
    actions, link, pub, requests = attached
    pose = HandPose.from_angles({"index_pip_flex": 42.0, "index_dip_flex": 28.0})
    deadline = time.monotonic() + 10.0
    seq = 0
    while link.received < 3 and time.monotonic() < deadline:  # slow-joiner: resend
        seq += 1
        pub.send_multipart(
            encode_pose(
                pose,
                seq=seq,
                stamp=time.time(),
                source="sim:test",
                corrections_deg={"index_dip_flex": -1.5},
            )
        )
        pub.send_multipart([b"pose", b"\xc1 not msgpack"])
        time.sleep(0.02)
        actions.poll_daemon()
    assert link.received >= 3 and link.dropped >= 1
    assert actions.state.pose.allclose(pose)
    assert actions.state.status.corrections == {"index_dip_flex": -1.5}
    assert "sim:test" in actions.state.status.source
    assert actions.state.status.rate_hz > 0 and actions.state.status.latency_ms is not None
    actions.daemon_recording(True)
    assert "/tmp/daemon-rec" in actions.state.status.recording
    actions.daemon_snapshot("live", "grab")
    with pytest.raises(ProtocolError, match="no gesture or animation"):
        actions.daemon_play("no/such")
    assert [c for c, _ in requests] == ["record_start", "snapshot", "play"]
    assert requests[1][1] == {"group": "live", "name": "grab", "overwrite": True}
    # a silent stream is reported on the status bar
    link._last_seen -= 10.0
    actions.poll_daemon()
    assert "no poses for" in actions.state.status.source
    assert actions.state.status.rate_hz == 0.0
    # not following: the stream no longer moves the hand
    actions.state.follow_stream = False
    actions.reset_pose()
    pub.send_multipart(encode_pose(pose, seq=seq + 1, stamp=time.time(), source="sim:test"))
    time.sleep(0.1)
    actions.poll_daemon()
    assert actions.state.pose.allclose(HandPose.rest())


def test_attached_edits_drive_the_daemon_when_not_following(attached: tuple) -> None:
    """Follow the stream off: joint edits become ``set_pose`` requests, at most one per
    interval, the latest edit winning; following the stream, edits stay local."""
    actions, link, _pub, requests = attached
    actions.set_joint("index_pip_flex", 30.0)  # following: nothing is sent
    assert requests == []
    actions.state.follow_stream = False
    actions.set_joint("index_pip_flex", 40.0)
    assert [c for c, _ in requests] == ["set_pose"]
    sent = HandPose.from_dict(requests[0][1])
    assert sent.allclose(actions.state.pose)
    assert sent.angle("index_pip_flex")[0] == 40.0
    # within the interval (held there: the test must not depend on the clock): edits wait,
    # and only the newest is sent once the interval has passed
    link._last_pose_sent = float("inf")
    for value in (50.0, 60.0, 70.0):
        actions.set_joint("index_pip_flex", value)
    actions.set_displacement("y", 15.0)
    assert len(requests) == 1
    link._last_pose_sent = -float("inf")
    actions.poll_daemon()
    assert [c for c, _ in requests] == ["set_pose", "set_pose"]
    latest = HandPose.from_dict(requests[1][1])
    assert latest.angle("index_pip_flex")[0] == 70.0
    assert latest.root_position_m[0, 1] == pytest.approx(0.015)
    actions.poll_daemon()  # nothing new waits: nothing more is sent
    assert len(requests) == 2 and link.poses_sent == 2


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_attached_to_a_real_daemon(tmp_path: Path) -> None:
    """`vhand serve` playing a stored gesture; the GUI shows it and switches what it plays."""
    from vhand_live.gui.daemon_link import DaemonLink

    database = GestureDB.open(tmp_path / "daemon.db", seed=False)
    for name, angles in BASE_GESTURES.items():
        database.save_gesture("base", name, HandPose.from_angles(angles))
    database.close()
    pub, observe, control = (f"tcp://127.0.0.1:{_free_port()}" for _ in range(3))
    daemon = spawn(
        [
            sys.executable,
            "-m",
            "vhand_live.cli",
            "serve",
            "--source",
            "playback:base/fist",
            "--no-render",
            "--pub",
            pub,
            "--observe",
            observe,
            "--control",
            control,
            "--database",
            str(tmp_path / "daemon.db"),
            "--seconds",
            "60",
        ],
        logs=tmp_path,
        name="serve",
    )
    link = DaemonLink(pub, control, timeout_s=20.0)
    actions = _actions(link=link)
    try:
        deadline = time.monotonic() + 60.0
        while link.received < 5 and time.monotonic() < deadline and daemon.poll() is None:
            actions.poll_daemon()
            time.sleep(0.02)
        assert link.received >= 5, daemon.stderr()
        fist = BASE_GESTURES["fist"]
        assert actions.state.pose.angle("ring_pip_flex")[0] == pytest.approx(
            fist["ring_pip_flex"], abs=1.0
        )
        assert "playback:base/fist" in actions.state.status.source
        assert 0.0 < actions.state.status.rate_hz < 10_000.0
        assert actions.daemon_command("status")["ok"] is True
        actions.daemon_play("base/open")
        deadline = time.monotonic() + 20.0
        while actions.state.pose.angle("ring_pip_flex")[0] > 1.0 and time.monotonic() < deadline:
            actions.poll_daemon()
            time.sleep(0.02)
        assert actions.state.pose.angle("ring_pip_flex")[0] == pytest.approx(0.0, abs=1.0)
        with pytest.raises(ProtocolError, match="refused play"):
            actions.daemon_play("base/no-such-gesture")
    finally:
        link.close()
        daemon.stop(timeout=30)


# ---------------------------------------------------------------------- the command
def test_vhand_gui_command_opens_the_window_and_saves_a_screenshot(
    xvfb: str, tmp_path: Path
) -> None:
    shot = tmp_path / "gui.png"
    env = dict(os.environ, DISPLAY=xvfb)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "vhand_live.cli",
            "gui",
            "--db",
            str(tmp_path / "g.db"),
            "--seconds",
            "1",
            "--panel",
            "viewing",
            "--hand-size",
            "180x80",
            "--screenshot",
            str(shot),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=100,
    )
    assert result.returncode == 0, result.stderr
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("RGB"))
    assert image.shape == (800, 1280, 3)
    assert _non_blank(image)


def test_vhand_gui_rejects_bad_options_with_one_line(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "vhand_live.cli", "gui", "--size", "12"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "--size must be WIDTHxHEIGHT" in result.stderr.strip().splitlines()[-1]
    result = subprocess.run(
        [sys.executable, "-m", "vhand_live.cli", "gui", "--hand-size", "180y80"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "LENGTHxBREADTH" in result.stderr.strip().splitlines()[-1]
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run(
        [sys.executable, "-m", "vhand_live.cli", "gui", "--db", str(tmp_path / "g.db")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "vhand gui: error: no display: set DISPLAY (or run under xvfb-run) to open the window"
    )


# ---------------------------------------------------------------------- the scripted session
def test_scripted_session_builds_saves_plays_and_records(
    app: GuiApp, db: GestureDB, tmp_path: Path
) -> None:
    """The acceptance session: a gesture, an animation of two keyframes, playback, 3 frames."""
    from vhand_live.recorder import validate_recording

    gui = app
    actions: GuiActions = gui.actions
    state = actions.state
    state.hand.constraints_on = True
    actions.reset_pose()

    # 1. build a gesture with the Finger/Thumb/Wrist controls and save it (Gestures panel)
    actions.select_panel("Finger control")
    for finger in ("middle", "ring", "pinky"):
        actions.select_finger(finger)
        actions.set_joint(f"{finger}_mcp_flex", 80.0)
        actions.set_joint(f"{finger}_pip_flex", 95.0)
        _frames(gui, 1)
    actions.select_panel("Thumb control")
    actions.set_joint("thumb_mcp_flex", 40.0)
    actions.select_panel("Wrist control")
    actions.set_joint("wrist_flex", 20.0)
    _frames(gui, 2)
    built = state.pose
    actions.select_panel("Gestures")
    actions.save_gesture("session", "point-up")
    _frames(gui, 2)
    stored = db.get_gesture("session/point-up")
    assert stored.pose.allclose(built)
    assert stored.pose.angle("ring_pip_flex")[0] == pytest.approx(95.0)
    assert stored.pose.angle("ring_dip_flex")[0] > 20.0  # the constraints moved the DIP along
    assert state.gestures.tree["session"] == ["point-up"]

    # 2. a two-keyframe animation: open hand at 0 s, the new gesture at 1 s; save it
    actions.select_panel("Animation")
    actions.new_animation("open-to-point", group="session")
    actions.copy_gesture("base", "open", 0.0)
    actions.copy_gesture("session", "point-up", 1.0)
    _frames(gui, 2)
    actions.save_animation()
    saved = db.get_animation("session/open-to-point")
    assert [k.start_s for k in saved.keyframes] == [0.0, 1.0]
    assert [k.gesture for k in saved.keyframes] == ["base/open", "session/point-up"]

    # 3. play it ("Display") at Speed X 4 through real frames until it ends
    actions.play(speed=4.0)
    seen = []
    for _ in range(400):
        gui.frame()
        seen.append(state.pose.angle("middle_mcp_flex")[0])
        if not state.animation.playing:
            break
    assert not state.animation.playing
    assert seen[-1] == pytest.approx(80.0, abs=1e-6)
    assert any(1.0 < v < 79.0 for v in seen)  # in-between poses were shown
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(seen))

    # 4. record three frames of the animation from two cameras (Recording panel)
    actions.select_panel("Recording")
    rec = state.recording
    rec.source = "animation"
    rec.frames, rec.fps = 3, 8.0  # t = 0, 0.125, 0.25 s at speed 4 -> 0, 0.5, 1.0 s
    rec.width, rec.height = 160, 120
    rec.out_dir = str(tmp_path / "take")
    rec.prefix = "session"
    actions.set_record_camera(3, True)
    actions.request_record()
    _until_recorded(gui)
    assert rec.last_manifest == str(tmp_path / "take" / "manifest.json"), state.status.message
    recording = validate_recording(tmp_path / "take")
    assert recording.camera_ids == [0, 3]
    assert len(recording.frames) == 3
    poses = recording.poses()
    assert poses[0].allclose(db.get_gesture("base/open").pose, atol=1e-6)
    assert poses[2].allclose(saved.poses_at([1.0]), atol=1e-6)
    assert 1.0 < poses.angle("middle_mcp_flex")[1] < 79.0
    assert rec.progress == 1.0
    images = [recording.path(recording.frames[i]["images"]["3"]) for i in range(3)]
    from PIL import Image

    first, last = (np.asarray(Image.open(p).convert("RGB")) for p in (images[0], images[2]))
    assert first.shape == (120, 160, 3) and _non_blank(first)
    assert np.mean(np.any(first != last, axis=2)) > 0.01  # the hand moved between frames
    _save("session-recording", gui.screenshot())

    # a second Record into the same folder is refused, with the reason on the status bar
    actions.request_record()
    _frames(gui, 1)
    assert "already holds a recording; tick Overwrite" in state.status.message
    rec.overwrite, rec.frames = True, 1
    actions.request_record()
    _until_recorded(gui)
    assert len(validate_recording(tmp_path / "take").frames) == 1


def test_the_layout_follows_a_resized_window(app: GuiApp) -> None:
    import glfw

    gui = app
    window = gui.window
    glfw.set_window_size(window, 1024, 700)
    try:
        deadline = time.monotonic() + 5.0
        while gui.size() != (1024, 700) and time.monotonic() < deadline:
            _frames(gui, 1)
        assert gui.size() == (1024, 700)
        layout = gui.layout()
        image = gui.screenshot()
        assert image.shape == (700, 1024, 3)
        assert layout.status.y + layout.status.h == 700
        for rect in layout.displays:
            assert _non_blank(image[rect.y : rect.y + rect.h, rect.x : rect.x + rect.w])
    finally:
        glfw.set_window_size(window, 1280, 800)
        deadline = time.monotonic() + 5.0
        while gui.size() != (1280, 800) and time.monotonic() < deadline:
            _frames(gui, 1)


def test_hand_menu_changes_reach_the_renderer(app: GuiApp) -> None:
    gui = app
    actions: GuiActions = gui.actions
    layout = gui.layout()
    before = gui.screenshot(layout.displays[0])
    actions.set_hand_size_preset("female-p5")
    actions.set_hand("left")
    try:
        after = gui.screenshot(layout.displays[0])
        assert gui.renderer.hand_size.length_mm == 165.0
        assert _non_blank(after)
        assert np.mean(np.any(after != before, axis=2)) > 0.01
    finally:
        actions.set_hand_size_preset("male-p50")
        actions.set_hand("right")


# ---------------------------------------------------------------------- first-use fixes
def test_publish_rate_is_the_rate_that_arrives_not_a_mean_of_inverse_intervals() -> None:
    """A 100/s stream with jittered send times (5 and 15 ms apart in turn) reads 100 Hz; the
    mean of 1/interval it replaced read 133 Hz."""
    from vhand_live.gui.daemon_link import PublishRate

    rate = PublishRate(window_s=1.0)
    t = 1000.0
    for i in range(400):
        t += 0.005 if i % 2 else 0.015
        rate.add(t)
    assert rate.hz == pytest.approx(100.0, rel=0.02)
    rate.add(t - 50.0)  # the sender restarted with an earlier clock: no negative span
    assert rate.hz == 0.0


@given(st.floats(1.0, 2000.0), st.integers(3, 300))
def test_publish_rate_of_an_even_stream_is_its_rate(hz: float, n: int) -> None:
    from vhand_live.gui.daemon_link import PublishRate

    rate = PublishRate(window_s=10.0)
    for i in range(n):
        rate.add(5.0 + i / hz)
    assert rate.hz == pytest.approx(hz, rel=1e-6)


@given(st.text(min_size=0, max_size=80), st.integers(0, 600))
def test_elide_fits_the_width_and_keeps_a_start_of_the_text(text: str, max_px: int) -> None:
    from vhand_live.gui.panels import ELLIPSIS, elide

    def width_of(s: str) -> float:
        return 7.0 * len(s)

    out = elide(text, max_px, width_of)
    assert width_of(out) <= max_px
    if width_of(text) <= max_px:
        assert out == text
    elif out:
        assert out.endswith(ELLIPSIS) and text.startswith(out[: -len(ELLIPSIS)])


def test_small_window_labels_fit_their_display_areas(app: GuiApp) -> None:
    """At 800x600 every display area's label fits inside the area (no label runs into the
    next one), and a long daemon message is cut to the status bar's width."""
    import glfw
    from imgui_bundle import imgui

    gui = app
    glfw.set_window_size(gui.window, 800, 600)
    try:
        deadline = time.monotonic() + 5.0
        while gui.size() != (800, 600) and time.monotonic() < deadline:
            _frames(gui, 1)
        assert gui.size() == (800, 600)
        gui.actions.state.status.message = "daemon refused record_start: " + "x" * 300
        _frames(gui, 2)
        layout = gui.layout()
        assert len(gui.display_labels) == len(layout.displays)
        for label, rect in zip(gui.display_labels, layout.displays, strict=True):
            assert label and imgui.calc_text_size(label).x <= rect.w - 12, (label, rect)
        assert any("camera" in label for label in gui.display_labels)  # not all cut short
        from vhand_live.gui.panels import elide, text_width

        shown = elide(gui.actions.state.status.message, layout.status.w - 16, text_width)
        assert shown.endswith("...") and imgui.calc_text_size(shown).x <= layout.status.w
    finally:
        gui.actions.state.status.message = ""
        glfw.set_window_size(gui.window, 1280, 800)
        deadline = time.monotonic() + 5.0
        while gui.size() != (1280, 800) and time.monotonic() < deadline:
            _frames(gui, 1)


def test_the_small_animation_display_plays_an_animated_hand(app: GuiApp) -> None:
    """The paper's lower-right display: with an animation in the editor it plays it, looped,
    in its own rectangle right of the panels; the picture changes as time passes."""
    gui = app
    actions: GuiActions = gui.actions
    actions.stop()
    actions.new_animation("showcase", group="edits")
    actions.copy_gesture("base", "open", 0.0)
    actions.copy_gesture("base", "fist", 1.0)
    rect = gui.layout().animation
    assert rect.x >= gui.layout().panels.x + gui.layout().panels.w
    before = gui.animation_frames
    first = gui.screenshot(rect)
    deadline = time.monotonic() + 10.0
    changed = False
    while not changed and time.monotonic() < deadline:
        time.sleep(0.2)
        changed = bool(np.mean(np.any(gui.screenshot(rect) != first, axis=2)) > 0.01)
    assert changed
    assert gui.animation_frames > before
    assert _non_blank(first)
    assert gui.animation_label == f"{actions.state.animation.group}/{actions.state.animation.name}"


# ---------------------------------------------------------------------- background recording
def _two_keyframe_animation(actions: GuiActions) -> None:
    actions.stop()
    actions.reset_pose()
    actions.new_animation("bg-take", group="edits")
    actions.copy_current_pose(0.0)
    actions.set_joint("index_mcp_flex", 70.0)
    actions.copy_current_pose(1.0)


def _record_settings(actions: GuiActions, out_dir: Path, frames: int) -> None:
    rec = actions.state.recording
    rec.cameras = [c == 0 for c in range(len(rec.cameras))]
    rec.source, rec.frames, rec.fps = "animation", frames, 30.0
    rec.width, rec.height = 64, 48
    rec.out_dir, rec.prefix, rec.overwrite = str(out_dir), "bg", False


def test_the_action_layer_records_in_the_background_without_a_window(tmp_path: Path) -> None:
    """No window, no GL context on this thread: the worker renders with its own EGL context."""
    from vhand_live.errors import RecordingError
    from vhand_live.recorder import validate_recording

    actions = _actions()
    _two_keyframe_animation(actions)
    _record_settings(actions, tmp_path / "take", frames=4)
    job = actions.start_recording()
    assert actions.state.recording.running
    with pytest.raises(RecordingError, match="already running"):
        actions.start_recording()  # one at a time, refused before anything is touched
    seen = []
    deadline = time.monotonic() + 300.0  # a guard against a hang, not a timing assertion
    while actions.state.recording.running:
        assert time.monotonic() < deadline, "the recording did not end"
        actions.tick(0.0)
        seen.append(actions.state.recording.progress)
        time.sleep(0.01)
    assert job.frames_done == 4 and job.error is None and not job.cancelled
    assert seen[-1] == 1.0 and all(b >= a for a, b in itertools.pairwise(seen))
    assert actions.state.status.recording == "idle"
    assert actions.state.recording.message.startswith("wrote 4 frame(s) x 1 camera(s)")
    recording = validate_recording(tmp_path / "take")
    assert recording.manifest["status"] == "complete"
    assert len(recording.frames) == 4
    assert (
        recording.poses().angle("index_mcp_flex")[3] > recording.poses().angle("index_mcp_flex")[0]
    )
    with pytest.raises(RecordingError, match="no recording is running"):
        actions.cancel_recording()


def test_the_window_keeps_drawing_while_it_records_and_cancel_keeps_the_frames_written(
    app: GuiApp, tmp_path: Path
) -> None:
    """A long recording runs while the window draws frames (its views re-rendered as the pose
    moves); the progress advances; Cancel ends it as "interrupted" with a manifest that lists
    exactly the frames on disk, every one of them complete."""
    from vhand_live.recorder import validate_recording
    from vhand_live.recorder.storage import listed_files

    gui = app
    actions: GuiActions = gui.actions
    _two_keyframe_animation(actions)
    planned = 400
    _record_settings(actions, tmp_path / "long", frames=planned)
    actions.select_panel("Recording")
    _frames(gui, 1)  # the window's skin is built: the recording is handed it
    rendered_before = gui.displays_rendered
    actions.request_record()
    job = actions.recording_job
    assert job is not None, actions.state.status.message
    progress_seen: list[int] = []
    ui_frames = 0
    deadline = time.monotonic() + 300.0  # a guard against a hang, not a timing assertion
    while job.running and (ui_frames < 5 or job.frames_done < 3):
        assert time.monotonic() < deadline, "the recording made no progress"
        actions.set_joint("middle_mcp_flex", float(ui_frames % 60))  # the views must redraw
        gui.frame()
        ui_frames += 1
        progress_seen.append(job.frames_done)
    assert job.running, "the recording ended before it could be cancelled"
    assert ui_frames >= 5 and gui.displays_rendered >= rendered_before + 5
    assert progress_seen[-1] > progress_seen[0]  # the progress advanced while the UI ticked
    assert actions.state.status.recording.startswith("recording frame ")
    actions.cancel_recording()
    _until_recorded(gui)
    assert job.cancelled and job.error is None
    state = actions.state
    assert state.status.recording == "idle"
    assert state.recording.message.startswith(f"cancelled: {job.frames_written} of {planned}")
    recording = validate_recording(tmp_path / "long")  # every listed file there and decodable
    assert recording.manifest["status"] == "interrupted"
    kept = len(recording.frames)
    assert kept == job.frames_written and progress_seen[-1] <= kept < planned
    assert [f["index"] for f in recording.frames] == list(range(kept))
    assert recording.times_s() == pytest.approx(np.arange(kept) / 30.0)
    on_disk = {
        p.relative_to(recording.folder).as_posix()
        for p in recording.folder.rglob("*")
        if p.is_file() and p.name != "manifest.json"
    }
    assert on_disk == set(listed_files(recording.manifest))  # no frame half-written or unlisted


def test_a_new_hand_size_adapts_the_window_skin_instead_of_rebuilding_it(app: GuiApp) -> None:
    """The Hand menu's size change moves the built skin's vertices (resize_mesh) and gives the
    renderer new buffers; no skin is built, for either hand."""
    from vhand_live.render.mesh import _build_right, build_hand_mesh
    from vhand_live.render.mesh_resize import resize_mesh

    gui = app
    actions: GuiActions = gui.actions
    actions.set_hand_size_preset("male-p50")
    actions.set_hand("right")
    layout = gui.layout()
    before = gui.screenshot(layout.displays[0])
    template = build_hand_mesh("male-p50")  # the skin the window built first (cached)
    builds = _build_right.cache_info()
    try:
        actions.set_hand_size_preset("female-p5")
        small = gui.screenshot(layout.displays[0])
        shown = gui.renderer.mesh("right")
        expected = resize_mesh(template, "female-p5")
        assert shown.size.length_mm == 165.0
        np.testing.assert_allclose(shown.vertices_m, expected.vertices_m, atol=1e-9)
        assert np.array_equal(shown.faces, template.faces)
        assert np.mean(np.any(small != before, axis=2)) > 0.01 and _non_blank(small)
        actions.set_hand("left")
        left = gui.screenshot(layout.displays[0])
        mirrored = resize_mesh(template.mirrored(), "female-p5")
        np.testing.assert_allclose(
            gui.renderer.mesh("left").vertices_m, mirrored.vertices_m, atol=1e-9
        )
        assert _non_blank(left)
        after = _build_right.cache_info()
        assert (after.hits + after.misses) == (builds.hits + builds.misses)  # nothing built
    finally:
        actions.set_hand_size_preset("male-p50")
        actions.set_hand("right")


def test_use_meshes_takes_one_mesh_per_hand_each_at_its_size() -> None:
    """What the window hands its renderer is checked before the renderer drops its meshes; a
    right and a left mesh of two sizes give each hand its own."""
    from vhand_live.render import Renderer
    from vhand_live.render.mesh import build_hand_mesh
    from vhand_live.render.mesh_resize import resize_mesh

    right = build_hand_mesh("male-p50")
    small = resize_mesh(right, "female-p5")
    with Renderer.offscreen((64, 48), hand_size="male-p50") as renderer:
        with pytest.raises(ConfigError, match="one mesh per hand"):
            renderer.use_meshes([right, small])
        assert renderer.hand_size == right.size  # unchanged by the refused call
        renderer.use_meshes([small, right.mirrored()])
        assert renderer.hand_sizes == {"right": small.size, "left": right.size}
        renderer.use_meshes([small, small.mirrored()])
        assert renderer.hand_size == small.size
        assert renderer.mesh("left").num_vertices == right.num_vertices
        image = renderer.render(HandPose.rest(), CameraRig.default().with_size((64, 48)))
        assert _non_blank(next(iter(image.values())).rgb)


# ---------------------------------------------------------------------- two hands
def _index_pip(pose: HandPose) -> float:
    return float(pose.angle("index_pip_flex")[0])


def test_both_hands_the_panels_edit_the_chosen_one_and_save_a_pair(tmp_path: Path) -> None:
    """Standalone: "Both hands" shows a left hand beside the right one; the panels edit the
    hand chosen, the other keeps its pose; a pair saves and loads as a two-hand gesture."""
    database = GestureDB.open(tmp_path / "pairs.db", seed=False)
    try:
        actions = _actions(db=database)
        default_camera_0 = actions.rig[0].world_from_camera.copy()
        actions.show_both_hands(True)
        state = actions.state
        assert state.shown_hands == ("right", "left") and state.other_pose is not None
        # the rig nobody moved becomes the two-hand rig, which frames the pair
        assert not np.allclose(actions.rig[0].world_from_camera, default_camera_0)
        drawn = actions.drawn_hands()
        assert isinstance(drawn, dict) and set(drawn) == {"right", "left"}
        # the person's right hand on the world's -x side, a shoulder width from the left
        right_x, left_x = drawn["right"].root_position_m[0, 0], drawn["left"].root_position_m[0, 0]
        assert right_x < 0.0 < left_x and left_x - right_x == pytest.approx(0.39)
        actions.set_joint("index_pip_flex", 50.0)
        actions.edit_hand("left")
        assert state.side == "left" and state.other_pose.hand == "right"
        actions.set_joint("index_pip_flex", 20.0)
        assert _index_pip(state.pose) == 20.0 and _index_pip(state.other_pose) == 50.0
        actions.set_hand("right")  # with both shown the Hand menu's side picks the edited hand
        assert state.side == "right" and _index_pip(state.pose) == 50.0
        assert state.other_pose.hand == "left" and _index_pip(state.other_pose) == 20.0
        actions.save_gesture("pairs", "both")
        stored = database.get_gesture("pairs/both")
        assert stored.hands == ("right", "left")
        assert _index_pip(stored.poses["left"]) == 20.0
        actions.show_both_hands(False)
        assert state.other_pose is None and isinstance(actions.drawn_hands(), HandPose)
        # a fresh window editing the left hand loads the pair with the left hand edited
        fresh = _actions(db=database)
        fresh.set_hand("left")
        fresh.load_gesture("pairs", "both")
        assert fresh.state.side == "left" and _index_pip(fresh.state.pose) == 20.0
        assert fresh.state.other_pose is not None and _index_pip(fresh.state.other_pose) == 50.0
    finally:
        database.close()


def test_a_moved_rig_is_kept_when_the_second_hand_appears() -> None:
    actions = _actions()
    actions.orbit_movable(40.0, 0.0)
    moved = actions.rig[0].world_from_camera.copy()
    actions.show_both_hands(True)
    assert np.allclose(actions.rig[0].world_from_camera, moved)
    with pytest.raises(PoseError, match="hand must be"):
        actions.edit_hand("middle")


def _send_hands(pub: zmq.Socket, seq: int, right_deg: float, left_deg: float) -> None:
    from vhand_live.wire import HAND_POSE_TOPICS

    for hand, value in (("right", right_deg), ("left", left_deg)):
        pose = HandPose.from_angles({"index_pip_flex": value}, hand=hand)  # type: ignore[arg-type]
        payload = encode_pose(pose, seq=seq, stamp=time.time(), source=f"sim:{hand}")[1]
        pub.send_multipart([HAND_POSE_TOPICS[hand], payload])


def _stream_both_until_heard(actions: GuiActions, link: Any, pub: zmq.Socket, seq: int) -> int:
    """Publish both hands (right 30, left 60 degrees) until the link has heard both (a new SUB
    misses the first sends); returns the last seq sent."""
    deadline = time.monotonic() + 10.0
    while link.hands_heard != {"right", "left"} and time.monotonic() < deadline:
        seq += 1
        _send_hands(pub, seq, 30.0, 60.0)
        time.sleep(0.02)
        actions.poll_daemon()
    state = actions.state
    assert state.side == "right" and _index_pip(state.pose) == pytest.approx(30.0)
    assert state.other_pose is not None and _index_pip(state.other_pose) == pytest.approx(60.0)
    return seq


def test_attached_to_two_hands_shows_both_and_commands_name_the_edited_hand(
    attached: tuple,
) -> None:
    """A daemon publishing both hands on pose/right and pose/left: the edited hand follows its
    own topic, the other is shown beside it; hand-specific commands carry the edited hand."""
    actions, link, pub, requests = attached
    state = actions.state
    seq = _stream_both_until_heard(actions, link, pub, 0)
    assert "sim:right" in state.status.source
    actions.edit_hand("left")
    seq += 1
    _send_hands(pub, seq, 35.0, 65.0)
    deadline = time.monotonic() + 10.0
    while _index_pip(state.pose) != pytest.approx(65.0) and time.monotonic() < deadline:
        time.sleep(0.02)
        actions.poll_daemon()
    assert state.side == "left" and _index_pip(state.other_pose) == pytest.approx(35.0)
    assert "sim:left" in state.status.source
    actions.daemon_snapshot("live", "left-grab")
    actions.daemon_play("base/fist")
    state.follow_stream = False
    actions.set_joint("index_pip_flex", 10.0)
    # the pair's first sight asked for the channels' sizes (status); the rest name the hand
    assert [c for c, _ in requests] == ["status", "snapshot", "play", "set_pose"]
    assert all(fields["hand"] == "left" for _, fields in requests[1:])
    assert HandPose.from_dict(requests[3][1]).hand == "left"


def test_attached_to_a_left_hand_daemon_edits_the_left_hand(attached: tuple) -> None:
    from vhand_live.wire import HAND_POSE_TOPICS

    actions, link, pub, requests = attached
    pose = HandPose.from_angles({"index_pip_flex": 45.0}, hand="left")
    deadline = time.monotonic() + 10.0
    while link.received < 2 and time.monotonic() < deadline:
        payload = encode_pose(pose, seq=link.received + 1, stamp=time.time(), source="s")[1]
        pub.send_multipart([HAND_POSE_TOPICS["left"], payload])
        time.sleep(0.02)
        actions.poll_daemon()
    assert actions.state.side == "left" and actions.state.other_pose is None
    assert actions.state.pose.allclose(pose)
    actions.daemon_snapshot("live", "one")  # one hand runs: no hand field needed
    assert requests[-1][1] == {"group": "live", "name": "one", "overwrite": True}


def test_the_display_areas_draw_both_hands(app: GuiApp) -> None:
    gui = app
    actions: GuiActions = gui.actions
    layout = gui.layout()
    bg = np.array(actions.state.viewing.background_rgb) * 255

    def hand_columns() -> np.ndarray:
        image = gui.screenshot(layout.displays[0]).astype(float)[24:-4, 4:-4]
        return np.flatnonzero((np.linalg.norm(image - bg, axis=2) > 40).any(axis=0))

    saved = list(actions.rig.cameras)
    one = hand_columns()
    actions.show_both_hands(True)
    try:
        _frames(gui)
        two = hand_columns()
        width = gui.screenshot(layout.displays[0]).shape[1] - 8
        _save("two-hands", gui.screenshot())
        # camera 0 faces the signer: the right hand on the image's left, the left on its right
        assert two.min() < 0.35 * width and two.max() > 0.65 * width
        assert len(two) > len(one)
    finally:
        actions.show_both_hands(False)
        actions.rig.cameras[:] = saved
        _frames(gui)


def test_recording_the_current_pose_with_both_hands_shown_records_the_pair(
    tmp_path: Path,
) -> None:
    from vhand_live.recorder import validate_recording

    actions = _actions()
    actions.show_both_hands(True)
    actions.set_joint("index_pip_flex", 60.0)  # the right hand, the one edited
    _record_settings(actions, tmp_path / "pair", frames=1)
    actions.state.recording.source = "pose"
    manifest = actions.record()
    recording = validate_recording(manifest.parent)
    assert recording.two_hands and sorted(recording.hands) == ["left", "right"]
    assert recording.poses("right").angle("index_pip_flex")[0] == pytest.approx(60.0)
    assert recording.poses("left").angle("index_pip_flex")[0] == pytest.approx(0.0)


def test_a_two_hand_animation_is_built_played_and_recorded_with_both_hands(
    tmp_path: Path,
) -> None:
    from vhand_live.recorder import validate_recording

    database = GestureDB.open(tmp_path / "pairs.db", seed=False)
    try:
        actions = _actions(db=database)
        state = actions.state
        actions.show_both_hands(True)
        actions.copy_current_pose(0.0)  # both at rest
        actions.set_joint("index_pip_flex", 80.0)  # right
        actions.edit_hand("left")
        actions.set_joint("thumb_ip_flex", 40.0)
        actions.copy_current_pose(1.0)
        frames = state.animation.keyframes
        assert [tuple(k.poses) for k in frames] == [("right", "left")] * 2
        assert frames[1].pose.hand == "right" and frames[1].pair_pose is not None
        database.save_gesture("one", "hand", HandPose.rest())
        with pytest.raises(DatabaseError, match="same hands"):
            actions.copy_gesture("one", "hand", 2.0)  # one hand into a two-hand animation
        actions.save_animation("pairs", "wave")
        assert database.get_animation("pairs/wave").hands == ("right", "left")
        actions.reset_pose()
        actions.play()
        actions.tick(0.5)  # halfway: each hand halfway to its own second keyframe
        assert state.side == "left" and state.other_pose is not None
        assert float(state.pose.angle("thumb_ip_flex")[0]) == pytest.approx(20.0)
        assert _index_pip(state.other_pose) == pytest.approx(40.0)
        assert _index_pip(state.pose) == pytest.approx(0.0)
        actions.tick(1.0)
        assert not state.animation.playing
        _record_settings(actions, tmp_path / "wave", frames=3)
        recording = validate_recording(actions.record().parent)
        assert recording.two_hands
        right = recording.poses("right").angle("index_pip_flex")
        assert right[0] == pytest.approx(0.0) and right[-1] > right[0]
    finally:
        database.close()


def test_the_chosen_hand_is_edited_once_it_streams_after_the_other(attached: tuple) -> None:
    """The left hand is heard first (alone, the panels edit it); once the right hand streams
    too, the panels edit the right hand again, the hand this window was asked to edit."""
    from vhand_live.wire import HAND_POSE_TOPICS

    actions, link, pub, _requests = attached
    state = actions.state
    left = HandPose.from_angles({"index_pip_flex": 60.0}, hand="left")
    deadline = time.monotonic() + 10.0
    while "left" not in link.hands_heard and time.monotonic() < deadline:
        payload = encode_pose(left, seq=1, stamp=time.time(), source="s")[1]
        pub.send_multipart([HAND_POSE_TOPICS["left"], payload])
        time.sleep(0.02)
        actions.poll_daemon()
    assert state.side == "left" and state.other_pose is None
    _stream_both_until_heard(actions, link, pub, 1)  # and the right hand is edited again


# ---------------------------------------------------------------------- each hand's size
def _mm(preset: str) -> dict[str, float]:
    from vhand_live.model.skeleton import HAND_SIZE_PRESETS

    size = HAND_SIZE_PRESETS[preset]
    return {"length_mm": size.length_mm, "breadth_mm": size.breadth_mm}


def test_a_pair_keeps_each_hands_own_size_saved_loaded_animated_and_recorded(
    tmp_path: Path,
) -> None:
    """With both hands shown the Hand menu sizes the edited hand; a two-hand gesture and
    animation store each hand's size, load back with each hand at it (the Gestures panel and
    the Hand menu name both), and a recording of the pair names each hand's size."""
    from vhand_live.model.skeleton import HAND_SIZE_PRESETS as SIZES
    from vhand_live.recorder import validate_recording

    big, small, default = SIZES["male-p95"], SIZES["female-p5"], SIZES["male-p50"]

    def mm(size: Any) -> str:
        return f"{size.length_mm:.0f} x {size.breadth_mm:.0f} mm"

    pair_text = f"right {mm(big)}, left {mm(small)}"
    database = GestureDB.open(tmp_path / "sizes.db", seed=False)
    try:
        actions = _actions(db=database)
        actions.show_both_hands(True)
        actions.set_hand_size_preset("male-p95")  # the right hand, edited; the left keeps its
        assert actions.hand_sizes() == {"right": big, "left": default}
        actions.edit_hand("left")
        assert actions.hand_size() == default and actions.state.hand.size_preset == "male-p50"
        actions.set_hand_size_preset("female-p5")
        assert actions.hand_sizes() == {"right": big, "left": small}
        assert actions.size_label() == pair_text
        actions.save_gesture("pairs", "sized")
        stored = database.get_gesture("pairs/sized")
        assert stored.hand_sizes == {"right": big, "left": small}
        assert actions.state.gestures.selected_size == pair_text
        actions.copy_current_pose(0.0)
        actions.set_joint("thumb_ip_flex", 40.0)
        actions.copy_current_pose(1.0)
        assert actions.animation_size_label() == pair_text
        actions.save_animation("pairs", "sized-wave")
        assert database.get_animation("pairs/sized-wave").hand_sizes == {
            "right": big,
            "left": small,
        }
        # recording the pair on screen: each hand at its size, both named in the manifest
        _record_settings(actions, tmp_path / "pair", frames=1)
        actions.state.recording.source = "pose"
        recording = validate_recording(actions.record().parent)
        assert recording.manifest["hand_size"] == {
            "right": _mm("male-p95"),
            "left": _mm("female-p5"),
        }
        # one hand shown: one size, the menu's (as before)
        actions.show_both_hands(False)
        actions.save_gesture("pairs", "one")
        assert database.get_gesture("pairs/one").hand_sizes == {"left": small}

        # a fresh window (default size, editing the right hand) loads the pair as stored
        fresh = _actions(db=database)
        fresh.load_gesture("pairs", "sized")
        assert fresh.hand_sizes() == {"right": big, "left": small}
        assert fresh.hand_size() == big and fresh.state.hand.size_preset == "male-p95"
        assert pair_text in fresh.state.status.message
        fresh.edit_hand("left")  # the sizes swap with the hands: the menu shows the left's
        assert fresh.hand_size() == small and fresh.hand_sizes()["right"] == big
        fresh.save_gesture("pairs", "again")
        assert database.get_gesture("pairs/again").hand_sizes == {"right": big, "left": small}
        # a stored two-hand animation opened in the editor and saved again keeps its sizes
        other = _actions(db=database)
        other.load_animation("pairs", "sized-wave")
        assert other.edited_animation().hand_sizes == {"right": big, "left": small}
        other.save_animation("pairs", "copied-wave")
        assert database.get_animation("pairs/copied-wave").hand_sizes == {
            "right": big,
            "left": small,
        }
        # a one-hand gesture goes onto the edited hand at the menu's size
        fresh.load_gesture("pairs", "one")
        assert fresh.state.gestures.selected_size == mm(small)
        assert fresh.hand_sizes()["left"] == small
    finally:
        database.close()


def test_attached_to_two_hands_the_pair_takes_the_twins_sizes(
    attached: tuple, tmp_path: Path
) -> None:
    """A two-hand daemon's hands are shown and saved at its channels' sizes (status
    ``hands.X.size``), not at the window's Hand menu size."""
    from vhand_live.model.skeleton import HAND_SIZE_PRESETS as SIZES

    actions, link, pub, requests = attached
    assert actions.hand_sizes() == {"right": SIZES["male-p50"], "left": SIZES["male-p50"]}
    _stream_both_until_heard(actions, link, pub, 0)
    assert [c for c, _ in requests] == ["status"]
    twin = {"right": SIZES["male-p95"], "left": SIZES["female-p5"]}
    assert actions.hand_sizes() == twin
    database = GestureDB.open(tmp_path / "attached.db", seed=False)
    try:
        actions.db = database
        actions.save_gesture("live", "pair")
        assert database.get_gesture("live/pair").hand_sizes == twin
    finally:
        database.close()


def test_the_display_areas_draw_each_hand_at_its_size(app: GuiApp) -> None:
    """The window's renderer draws the pair at the two hands' own sizes (adapted skins)."""
    from vhand_live.model.skeleton import HAND_SIZE_PRESETS as SIZES

    gui = app
    actions: GuiActions = gui.actions
    layout = gui.layout()
    saved = list(actions.rig.cameras)
    actions.show_both_hands(True)
    try:
        _frames(gui)
        same = gui.screenshot(layout.displays[0])
        actions.edit_hand("left")
        actions.set_hand_size_preset("female-p5")
        _frames(gui)
        assert gui.renderer.hand_sizes == {"right": SIZES["male-p50"], "left": SIZES["female-p5"]}
        assert gui.renderer.mesh("left").size == SIZES["female-p5"]
        sized = gui.screenshot(layout.displays[0])
        assert _non_blank(sized) and np.mean(np.any(sized != same, axis=2)) > 0.005
    finally:
        actions.edit_hand("right")
        actions.show_both_hands(False)
        actions.set_hand_size_preset("male-p50")
        actions.rig.cameras[:] = saved
        _frames(gui)
