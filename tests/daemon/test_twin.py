"""The live twin process (offscreen EGL) and recordings driven by control commands."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
import zmq
from hypothesis import given
from hypothesis import strategies as st

from tests.daemon.test_daemon import ctx, daemon_config, running
from tests.endpoints import free_endpoints
from tests.processes import spawn
from vhand_live.client import PoseStream
from vhand_live.db import GestureDB
from vhand_live.recorder import validate_recording

__all__ = ["ctx"]


def test_twin_renders_and_records_offscreen(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="playback:asl-words/green")
    cfg = replace(
        cfg,
        twin=replace(cfg.twin, enabled=True, headless=True, size=(160, 120), fps=20.0),
        recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(96, 72), fps=10.0),
    )
    with running(cfg, ctx) as r:
        c = r.control
        deadline = time.monotonic() + 60
        while r.stats()["twin"].get("frames", 0) < 3:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.1)
        twin = r.stats()["twin"]
        assert twin["state"] == "offscreen" and twin["window"] is False
        start = c.request("record_start", name="take1", cameras=[0, 3, 5], max_frames=4)
        assert start["ok"], start
        assert not c.request("record_start", name="again")["ok"]
        while (r.stats()["twin"]["recording"] or {}).get("submitted", 0) < 4:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        moved = c.request("set_camera", id=0, position_m=[0.0, 0.1, 0.5])
        assert moved["ok"], moved
        assert moved["camera"]["id"] == 0
        assert not c.request("set_camera", id=0, wobble=1)["ok"]
        stop = c.request("record_stop")
        assert stop["ok"], stop
        assert stop["written"] == 4 and stop["dropped"] == 0
        assert not c.request("record_stop")["ok"]
    folder = tmp_path / "rec" / "take1"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["schema"] == "vhand.recording/1"
    assert [cam["id"] for cam in manifest["cameras"]] == [0, 3, 5]
    assert len(manifest["frames"]) == 4
    assert len(list(folder.glob("*.png"))) == 12
    validate_recording(folder)
    # no depth images asked for, but depth was rendered: visibility is the depth test's
    text = json.loads((folder / manifest["frames"][0]["text"]).read_text())
    assert {view["visibility_rule"] for view in text["cameras"]} == {"depth"}


def test_recording_finalised_on_close(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/A")
    cfg = replace(cfg, recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(64, 48)))
    with running(cfg, ctx) as r:  # --no-render: the recording starts a display-less twin
        assert r.control.request("record_start", name="open", cameras=[1])["ok"]
        deadline = time.monotonic() + 60
        while (r.stats()["twin"].get("recording") or {}).get("written", 0) < 2:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.05)
    manifest = json.loads((tmp_path / "rec" / "open" / "manifest.json").read_text())
    assert manifest["frames"] and manifest.get("status", "complete") == "complete"


@pytest.fixture
def xvfb_display() -> Iterator[str]:
    """A private Xvfb server; its display name (e.g. ``:93``)."""
    for number in range(90, 140):
        if (
            not Path(f"/tmp/.X11-unix/X{number}").exists()
            and not Path(f"/tmp/.X{number}-lock").exists()
        ):
            break
    proc = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 20
    while not Path(f"/tmp/.X11-unix/X{number}").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "Xvfb did not start"
        time.sleep(0.05)
    try:
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_twin_opens_a_window_when_a_display_exists(
    tmp_path: Path, ctx: zmq.Context, xvfb_display: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DISPLAY", xvfb_display)
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/B")
    cfg = replace(
        cfg, twin=replace(cfg.twin, enabled=True, size=(160, 120), cameras=(0, 1, 2, 5, 6))
    )
    with running(cfg, ctx) as r:
        deadline = time.monotonic() + 60
        while r.stats()["twin"].get("frames", 0) < 2:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.1)
        twin = r.stats()["twin"]
        assert twin["state"] == "window" and twin["window"] is True
        assert twin["cameras"] == [0, 1, 2, 5, 6]


def test_demo_runs_headless_writes_recording_and_take_and_shows_both_hands_sign(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    """BOOK in both hands from one clock first (the left hand's first poses), recorded with both
    hands, then the left hand rests and the glove spells; the twin draws both."""
    from vhand_live.client import ControlClient
    from vhand_live.commands.demo import PAIR_SIGN

    ports = free_endpoints()
    env = dict(os.environ, VHAND_DB=str(tmp_path / "demo.sqlite"), PYTHONUNBUFFERED="1")
    env.pop("DISPLAY", None)
    poses = PoseStream(ports["pub"], context=ctx)
    control = ControlClient(ports["control"], context=ctx, timeout_s=2.0)
    proc = spawn(
        [
            sys.executable,
            "-m",
            "vhand_live.cli",
            "demo",
            "--seconds",
            "20",
            *(a for name, ep in ports.items() for a in (f"--{name}", ep)),
        ],
        logs=tmp_path,
        name="demo",
        cwd=tmp_path,
        env=env,
    )
    # each hand's sources in the order they came, and each hand's stamps of the sign
    sources: dict[str, list[str]] = {"right": [], "left": []}
    sign_stamps: dict[str, set[float]] = {"right": set(), "left": set()}
    twin_hands: list[str] = []
    deadline = time.monotonic() + 300  # a hang detector, not a measured time
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            msg = poses.receive(0.1)
            if msg is None:
                continue
            if sources[msg.pose.hand][-1:] != [msg.source]:
                sources[msg.pose.hand].append(msg.source)
            if msg.source == f"playback:{PAIR_SIGN}":
                sign_stamps[msg.pose.hand].add(msg.stamp)
                if not twin_hands:
                    with contextlib.suppress(TimeoutError):
                        twin_hands = control.request("status")["twin"].get("hands", [])
                        twin_hands = twin_hands if len(twin_hands) == 2 else []
        out, err = proc.finish(timeout=90)
    finally:
        poses.close()
        control.close()
        proc.kill_all()
    assert proc.returncode == 0, err
    # the sign is not taken for a silent source (stale) at its end, and nothing failed
    assert "playback" not in err and "Traceback" not in err, err
    sign = f"playback:{PAIR_SIGN}"
    assert sources["right"] == [sign, "sim:lucidgloves"], sources
    assert sources["left"] == [sign, "manual"], sources  # at rest while the glove spells
    # one clock: the right and the left pose of each frame carry one stamp
    both = sign_stamps["right"] & sign_stamps["left"]
    assert len(both) >= 5 and len(both) >= 0.8 * len(sign_stamps["right"]), sign_stamps
    assert twin_hands == ["right", "left"]
    assert "twin:            offscreen" in out and "stopped cleanly" in out
    assert f"  {PAIR_SIGN:<20} both hands from one clock" in out, out
    folder = tmp_path / "vhand-demo" / "recording"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert [c["id"] for c in manifest["cameras"]] == [0, 3, 5]
    assert len(manifest["frames"]) >= 1
    # the recording is of both hands signing BOOK
    assert manifest["hands"] == ["right", "left"]
    for frame in manifest["frames"]:
        assert set(frame["poses"]) == {"right", "left"}
        assert frame["source"] == {"right": sign, "left": sign}
    validate_recording(folder)
    with GestureDB.open(tmp_path / "demo.sqlite") as db:
        takes = [a for a in db.list_animations("demo") if a.kind == "take"]
        assert len(takes) == 1 and len(takes[0].keyframes) >= 2
        assert takes[0].hands == ("right",)  # the glove's pass alone


def test_live_recording_decides_visibility_by_depth(tmp_path: Path, ctx: zmq.Context) -> None:
    """``record_start`` with ``depth`` and ``masks``: those images are written, and a keypoint
    hidden behind the hand (the thumb tip of a fist, from a back corner camera) is marked not
    visible although it projects inside the image."""
    cfg = daemon_config(tmp_path, spec="playback:basic/fist")
    cfg = replace(cfg, recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(96, 72)))
    with running(cfg, ctx) as r:
        bad = r.control.request("record_start", name="x", depth="yes")
        assert not bad["ok"] and "depth must be true or false" in bad["error"]
        start = r.control.request(
            "record_start", name="fist", cameras=[0, 5], max_frames=2, depth=True, masks=True
        )
        assert start["ok"], start
        deadline = time.monotonic() + 60
        while (r.stats()["twin"].get("recording") or {}).get("written", 0) < 2:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.05)
        assert r.control.request("record_stop")["ok"]
    folder = tmp_path / "rec" / "fist"
    validate_recording(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["outputs"]["depth"] is True and manifest["outputs"]["masks"] is True
    frame = manifest["frames"][0]
    for kind in ("depth", "masks"):
        assert sorted(frame[kind]) == ["0", "5"], frame
        assert all((folder / name).is_file() for name in frame[kind].values())
    text = json.loads((folder / frame["text"]).read_text())
    assert [view["visibility_rule"] for view in text["cameras"]] == ["depth", "depth"]
    thumb_tip = 4  # MediaPipe order
    back = frame["keypoints_px"]["5"]
    u, v = back["uv"][thumb_tip]
    assert 0 <= u < 96 and 0 <= v < 72  # inside the image: only the depth test hides it
    assert back["visible"][thumb_tip] is False
    assert frame["keypoints_px"]["0"]["visible"][thumb_tip] is True  # seen from the front


def test_record_start_defaults_to_the_twins_image_size(tmp_path: Path, ctx: zmq.Context) -> None:
    """Without ``size`` (and no ``[recording] size``), a live recording is the twin's size, so
    the hand fills the images as it fills the twin (it used to be a fixed 320x240)."""
    from vhand_live.daemon.config import RecordingConfig
    from vhand_live.daemon.twin import recording_params

    cfg = daemon_config(tmp_path, spec="playback:asl-letters/A")
    assert cfg.recording.size == RecordingConfig().size == ()
    cfg = replace(
        cfg,
        twin=replace(cfg.twin, size=(80, 60)),
        recording=replace(cfg.recording, dir=str(tmp_path / "rec")),
    )
    with running(cfg, ctx) as r:  # --no-render: the recording starts a display-less twin
        assert r.control.request("record_start", name="twin-size", cameras=[0])["ok"]
        deadline = time.monotonic() + 60
        while (r.stats()["twin"].get("recording") or {}).get("written", 0) < 1:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.05)
        assert r.control.request("record_stop")["ok"]
    manifest = json.loads((tmp_path / "rec" / "twin-size" / "manifest.json").read_text())
    assert [cam["size"] for cam in manifest["cameras"]] == [[80, 60]]
    # a [recording] size, and a record_start size, still win
    fixed = RecordingConfig(size=(96, 72))
    assert recording_params(fixed, {}, twin_size=(80, 60))["size"] == [96, 72]
    assert recording_params(fixed, {"size": [32, 24]}, twin_size=(80, 60))["size"] == [32, 24]


def twin_threads(pid: int) -> dict[int, str]:
    """Thread id -> thread name of a running process."""
    tasks = Path(f"/proc/{pid}/task")
    return {int(t.name): (t / "comm").read_text().strip() for t in tasks.iterdir()}


@pytest.mark.parametrize(
    ("priority", "render_threads", "frame_pieces"),
    [("idle", 0, 32), ("low", 2, 1), ("normal", 0, 5)],
)
def test_twin_threads_run_at_the_configured_priority(
    priority: str, render_threads: int, frame_pieces: int
) -> None:
    """``[twin] priority`` reaches every thread of the twin process, those started before the
    setting (numpy's OpenBLAS workers) and after it (the renderer's, ZeroMQ's); ``render_threads``
    is the number of llvmpipe raster threads (0: the twin rasterises on its own thread);
    ``frame_pieces`` the parts of each frame's work (Renderer.set_frame_pieces)."""
    from vhand_live.daemon.config import TwinConfig
    from vhand_live.daemon.twin import TWIN_NICENESS, LiveTwin

    cfg = TwinConfig(
        headless=True,
        size=(64, 48),
        fps=10.0,
        priority=priority,
        render_threads=render_threads,
        frame_pieces=frame_pieces,
    )
    twin = LiveTwin(cfg, free_endpoints()["pub"], hand_size="male-p50")
    twin.start()
    try:
        assert twin.wait_ready(120.0)
        status = twin.describe()
        assert status["priority"] == priority and status["render_threads"] == render_threads
        assert status["frame_pieces"] == frame_pieces
        pid = twin._process.pid
        assert pid is not None
        threads = twin_threads(pid)
        assert len(threads) > 1  # the renderer and ZeroMQ started threads of their own
        raster = sorted(name for name in threads.values() if name.startswith("llvmpipe"))
        assert len(raster) == render_threads, threads
        own_nice = os.getpriority(os.PRIO_PROCESS, 0)
        for tid, name in threads.items():
            policy = os.sched_getscheduler(tid)
            nice = os.getpriority(os.PRIO_PROCESS, tid)
            if name.endswith(":disk$0"):  # Mesa's shader-cache writer lowers itself further
                assert policy in (os.SCHED_BATCH, os.SCHED_IDLE), (tid, name)
            elif priority == "idle":
                assert policy == os.SCHED_IDLE, (tid, name)
            else:
                assert policy == os.SCHED_OTHER, (tid, name)
                assert nice == own_nice + (TWIN_NICENESS if priority == "low" else 0), (tid, name)
    finally:
        twin.stop()


@given(
    period_s=st.floats(1e-3, 1.0),
    lateness=st.lists(st.floats(0.0, 0.99), min_size=1, max_size=200),
)
def test_twin_frames_keep_the_frame_clock(period_s: float, lateness: list[float]) -> None:
    """Frames drawn late by less than a period keep twin.fps on average: the n-th frame is due
    n periods after the first, however late the ones before it were drawn."""
    from vhand_live.daemon.twin import next_frame_due

    due = 0.0
    for n, late in enumerate(lateness, start=1):
        due = next_frame_due(due, due + late * period_s, period_s)
        assert due == pytest.approx(n * period_s, rel=1e-9, abs=1e-12)


def test_a_twin_frame_more_than_a_period_late_skips_the_missed_ones() -> None:
    from vhand_live.daemon.twin import next_frame_due

    assert next_frame_due(1.0, 1.35, 0.1) == pytest.approx(1.45)  # not 1.1, 1.2, 1.3 at once
    assert next_frame_due(1.0, 1.1, 0.1) == pytest.approx(1.2)  # exactly a period late
