"""The daemon under a hostile or careless client: each test replays one attack of issue 14 (or a
first-contact failure of issue 13) against real sockets and a real daemon (in-process, or the
``vhand serve`` process), and checks that the daemon refuses, counts and keeps running, and
that a refused command changes nothing.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zmq

from tests.daemon.test_daemon import (
    ANY,
    ctx,
    daemon_config,
    running,
    send_angles,
)
from tests.endpoints import free_endpoints, free_port
from tests.processes import Child, spawn
from vhand_live import wire
from vhand_live.daemon import ControlClient, Daemon
from vhand_live.daemon.checks import check_record_fields, recording_folder
from vhand_live.daemon.sources import DeviceSource, PlaybackSource, Source
from vhand_live.daemon.status import DaemonStats
from vhand_live.db import GestureDB
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose
from vhand_live.rate_limited_log import RateLimitedLog

__all__ = ["ctx"]


def _serve(logs: Path, *args: str) -> Child:
    return spawn(
        [sys.executable, "-m", "vhand_live.cli", "serve", "--no-render", *args],
        logs=logs,
        name="serve",
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def _stderr_at_exit(proc: Child) -> str:
    """What a ``_serve`` daemon wrote to stderr by the time it exited (killed if it has not
    within 120 s: the timeout is a hang detector, not a time the test measures)."""
    return proc.finish(timeout=120)[1]


# ---------------------------------------------------------------------------------- port clashes
@pytest.mark.parametrize("clash", ["pub", "control", "observe"])
def test_a_port_in_use_exits_2_instead_of_hanging(
    tmp_path: Path, ctx: zmq.Context, clash: str
) -> None:
    """A second daemon on a port in use: one line naming the port, exit status 2. (It used to
    hang in ``zmq_ctx_term`` on the socket whose bind failed; the timeout below is the hang
    detector, not a time the test measures.)"""
    holder = ctx.socket(zmq.PUB)
    holder.setsockopt(zmq.LINGER, 0)
    port = free_port()
    holder.bind(f"tcp://127.0.0.1:{port}")
    endpoints = {"pub": ANY, "control": ANY, "observe": ANY, clash: f"tcp://127.0.0.1:{port}"}
    proc = _serve(
        tmp_path,
        "--database",
        str(tmp_path / "vhand.sqlite"),
        "--source",
        "observation" if clash == "observe" else "none",
        *(arg for key, url in endpoints.items() for arg in (f"--{key}", url)),
    )
    try:
        err = _stderr_at_exit(proc)
    finally:
        holder.close(linger=0)
    assert proc.returncode == 2, err
    assert f"endpoints.{clash}: cannot bind tcp://127.0.0.1:{port}: Address already in use" in err
    assert "(addr=" not in err  # the endpoint is named once, as the README shows the line
    assert "vhand ctl shutdown" in err and f"--{clash}" in err  # what to do about it
    assert "Traceback" not in err


def test_a_failed_start_closes_every_socket(tmp_path: Path, ctx: zmq.Context) -> None:
    """In-process: start() raises the clean error and close() returns (a thread so that a hang
    fails the test instead of stalling it)."""
    holder = ctx.socket(zmq.REP)
    holder.setsockopt(zmq.LINGER, 0)
    port = free_port()
    holder.bind(f"tcp://127.0.0.1:{port}")
    cfg = daemon_config(tmp_path)
    cfg = replace(cfg, endpoints=replace(cfg.endpoints, control=f"tcp://127.0.0.1:{port}"))
    errors: list[BaseException] = []

    def start() -> None:
        try:
            Daemon(cfg).start()
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=start, daemon=True)
    thread.start()
    thread.join(timeout=60)
    holder.close(linger=0)
    assert not thread.is_alive(), "Daemon.start/close hung after a bind error"
    assert len(errors) == 1 and isinstance(errors[0], ConfigError), errors
    assert "endpoints.control: cannot bind" in str(errors[0])


# ---------------------------------------------------------------------------------- stamps
@pytest.mark.parametrize("skew_check", [True, False])
def test_one_stamp_decades_ahead_does_not_freeze_tracking(
    tmp_path: Path, ctx: zmq.Context, skew_check: bool
) -> None:
    """A well-formed observation stamped ~31 years ahead, then normal ones: the published pose
    follows the normal ones. With the clock check on, the odd one is dropped and counted; with
    it off (``max_clock_skew_s = 0``), the smoother restarts on the step back."""
    cfg = daemon_config(tmp_path, spec="observation", max_clock_skew_s=3600.0 if skew_check else 0)
    cfg = replace(cfg, smoothing=replace(cfg.smoothing, enabled=True))
    with running(cfg, ctx) as r:
        obs = r.observer()
        r.wait_pose(lambda m: True, send=lambda: send_angles(obs, {"index_mcp_flex": 10.0}))
        send_angles(obs, {"index_mcp_flex": 10.0}, seq=1, stamp=time.time() + 1e9)
        seq = iter(range(2, 1_000_000))
        # a big step: the filter takes a while to get there, but it must get there
        msg = r.wait_pose(
            lambda m: abs(m.pose.angle("index_mcp_flex")[0] - 50.0) < 1.0,
            send=lambda: send_angles(obs, {"index_mcp_flex": 50.0}, seq=next(seq)),
            timeout_s=30,
        )
        assert msg.stamp < time.time() + 60
        dropped = r.stats()["stats"]["dropped"]
        assert dropped.get("clock", 0) == (1 if skew_check else 0), dropped


def test_status_survives_extreme_seq_values(tmp_path: Path, ctx: zmq.Context) -> None:
    """seq -2**63 and 2**64-1 are refused (outside int64 >= 0); a jump to 2**63-1 is a sender
    restart, not 2**63 missed messages: status keeps answering, counts stay encodable."""
    cfg = daemon_config(tmp_path, spec="observation")
    with running(cfg, ctx) as r:
        obs = r.observer()
        r.wait_pose(lambda m: True, send=lambda: send_angles(obs, {"index_mcp_flex": 5.0}))
        for seq in (-(2**63), 2**64 - 1):
            payload = msgpack.unpackb(
                wire.observation_payload(seq=0, stamp=time.time(), angles_deg={})
            )
            payload["seq"] = seq
            obs.send_multipart([wire.OBSERVATION_TOPIC, msgpack.packb(payload)])
        for seq, flex in ((2**63 - 1, 6.0), (0, 7.0), (2**63 - 1, 8.0), (3, 9.0)):
            send_angles(obs, {"index_mcp_flex": flex}, seq=seq)
        r.wait_pose(lambda m: abs(m.pose.angle("index_mcp_flex")[0] - 9.0) < 1e-6)
        st = r.stats()
        assert st["stats"]["dropped"]["field"] == 2
        assert st["stats"]["observation_restarts"] >= 3
        assert st["stats"]["observations_missed"] < 1_000_000
        assert r.control.request("status")["ok"]


# ---------------------------------------------------------------------------------- big messages
def test_oversized_observations_are_counted(tmp_path: Path, ctx: zmq.Context) -> None:
    """2 MiB: received and counted as oversized. Beyond the hard cap (libzmq cuts the sender's
    connection before the message exists): counted as a disconnect. The stream goes on."""
    cfg = daemon_config(tmp_path, spec="observation")
    with running(cfg, ctx) as r:
        obs = r.observer()
        r.wait_pose(lambda m: True, send=lambda: send_angles(obs, {"index_mcp_flex": 5.0}))
        obs.send_multipart([wire.OBSERVATION_TOPIC, b"\x00" * (2 * 1024 * 1024)])
        send_angles(obs, {"index_mcp_flex": 6.0})
        r.wait_pose(lambda m: abs(m.pose.angle("index_mcp_flex")[0] - 6.0) < 1e-6)
        assert r.stats()["stats"]["dropped"]["oversized"] == 1
        obs.send_multipart(
            [wire.OBSERVATION_TOPIC, b"\x00" * (80 * cfg.endpoints.max_message_bytes)]
        )
        # the sender's PUB reconnects by itself; keep sending until a pose comes through again
        r.wait_pose(
            lambda m: abs(m.pose.angle("index_mcp_flex")[0] - 7.0) < 1e-6,
            send=lambda: send_angles(obs, {"index_mcp_flex": 7.0}),
        )
        deadline = time.monotonic() + 10
        while r.stats()["stats"]["observation_disconnects"] < 1:
            assert time.monotonic() < deadline, r.stats()["stats"]
            time.sleep(0.05)


# ---------------------------------------------------------------------------------- sources
def test_reselecting_observation_never_loses_the_source(tmp_path: Path, ctx: zmq.Context) -> None:
    """set_source observation again and again, and alternating with none: every switch
    succeeds and observations still arrive (a rebind used to race libzmq's async close)."""
    cfg = daemon_config(tmp_path, spec="observation")
    with running(cfg, ctx) as r:
        first = r.daemon.source
        for _ in range(30):
            reply = r.control.request("set_source", source="observation")
            assert reply["ok"], reply
        assert r.daemon.source is first  # the bound socket was kept
        for _ in range(10):
            assert r.control.request("set_source", source="none")["ok"]
            reply = r.control.request("set_source", source="observation")
            assert reply["ok"], reply
            assert r.stats()["source"]["name"] == "observation"
        obs = r.observer()
        r.wait_pose(
            lambda m: abs(m.pose.angle("index_mcp_flex")[0] - 21.0) < 1e-6,
            send=lambda: send_angles(obs, {"index_mcp_flex": 21.0}),
        )


class _FailingSource(Source):
    label = "failing"

    def start(self, pipeline: Any) -> None:
        raise ConfigError("this source cannot start")


def test_a_source_that_cannot_start_leaves_the_previous_one(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/B")
    with running(cfg, ctx) as r:
        r.wait_pose(lambda m: m.source == "playback:asl-letters/B")
        # refused while checking (unknown driver): the playback was never stopped
        before = r.daemon.source
        reply = r.control.request("set_source", source="nodriver:/dev/ttyUSB9")
        assert not reply["ok"] and "unknown glove driver" in reply["error"]
        assert r.daemon.source is before
        # refused while starting: the previous source is started again
        with pytest.raises(ConfigError, match="cannot start"):
            r.daemon.set_source("playback:x/failing", source=_FailingSource())
        assert r.stats()["source"]["name"] == "playback:asl-letters/B"
        seq = r.recv_pose().seq
        r.wait_pose(lambda m: m.seq > seq and m.source == "playback:asl-letters/B")


def test_bad_driver_option_is_refused_before_any_thread_starts(tmp_path: Path) -> None:
    """``analog_max = "big"`` with a simulated glove: a ConfigError from the driver, and the
    simulator never ran (it used to print a thread traceback first)."""
    cfg_file = tmp_path / "big.toml"
    cfg_file.write_text(
        '[source]\nspec = "sim:lucidgloves"\n[source.options]\nanalog_max = "big"\n',
        encoding="utf-8",
    )
    proc = _serve(
        tmp_path,
        "--config",
        str(cfg_file),
        "--database",
        str(tmp_path / "vhand.sqlite"),
        "--pub",
        ANY,
        "--observe",
        ANY,
        "--control",
        ANY,
    )
    err = _stderr_at_exit(proc)
    assert proc.returncode == 2, err
    assert "analog_max" in err and "Traceback" not in err and "Exception in thread" not in err


def test_a_missing_serial_port_waits_for_the_device(caplog: pytest.LogCaptureFixture) -> None:
    """A port that does not exist: one warning naming the port, the OS error and `vhand
    devices`; status ``waiting for device``; the reader keeps trying without a line per try
    (not even at INFO, what ``vhand serve -v`` shows)."""
    port = "/dev/vhand-no-such-port"
    src = DeviceSource(
        "lucidgloves",
        port,
        stats=DaemonStats(),
        rlog=RateLimitedLog(logging.getLogger("test")),
        backoff_initial_s=0.05,
        backoff_max_s=0.1,
    )

    def about_the_port() -> list[logging.LogRecord]:
        return [r for r in caplog.records if port in r.getMessage()]

    with caplog.at_level(logging.INFO, logger="vhand_live"):
        src.start(pipeline=None)  # type: ignore[arg-type]  # no sample can arrive
        try:
            deadline = time.monotonic() + 10
            while not any(r.levelno == logging.WARNING for r in about_the_port()):
                assert time.monotonic() < deadline, "no warning about the missing port"
                time.sleep(0.05)
            time.sleep(0.3)
            early = len(about_the_port())
            time.sleep(1.0)  # about ten more reopen attempts at the 0.1 s backoff
            described = src.describe()
        finally:
            src.stop()
    lines = about_the_port()
    warnings = [r.getMessage() for r in lines if r.levelno >= logging.WARNING]
    assert len(warnings) == 1, warnings
    assert "No such file or directory" in warnings[0] and "vhand devices" in warnings[0]
    assert len([r for r in lines if r.getMessage().endswith(": stopped")]) <= 2
    assert early == len([r for r in lines if not r.getMessage().endswith("stopped")])
    assert described["state"] == "waiting for device"
    assert "No such file or directory" in described["device"]["error"]


# ---------------------------------------------------------------------------------- commands
@pytest.mark.parametrize(
    ("cmd", "fields", "message"),
    [
        ("play", {"name": "asl-letters/C", "speed": math.nan}, "play: speed"),
        ("play", {"name": "asl-letters/C", "speed": 1e308}, "play: speed"),
        ("play", {"name": "asl-letters/C", "speed": 0}, "play: speed"),
        ("play", {"name": "asl-letters/C", "speed": "fast"}, "play: speed"),
        ("play", {"name": "asl-letters/C", "loop": "false"}, "play: loop"),
        ("snapshot", {"group": "mine", "name": "x", "overwrite": "no"}, "overwrite"),
        ("take_start", {"group": "t", "name": "a", "tolerance_deg": math.nan}, "tolerance_deg"),
        ("take_start", {"group": "t", "name": "a", "tolerance_deg": -5}, "tolerance_deg"),
        ("take_start", {"group": "t", "name": "a", "tolerance_deg": math.inf}, "tolerance_deg"),
        ("record_start", {"fps": math.nan}, "record_start: fps"),
        ("record_start", {"fps": math.inf}, "record_start: fps"),
        ("record_start", {"max_frames": 2**62}, "max_frames"),
        ("record_start", {"size": [100000, 10]}, "record_start: size"),
        ("record_start", {"size": "64x48x2"}, "record_start: size"),
        ("record_start", {"cameras": [True]}, "record_start: cameras"),
        ("record_start", {"dir": "../../x"}, "outside the recording folders"),
        ("record_start", {"dir": "/tmp"}, "outside the recording folders"),
        ("record_start", {"dir": "~"}, "outside the recording folders"),
        ("record_start", {"dir": "a\nb"}, "control characters"),
        ("record_start", {"name": "x\ny"}, "record_start: name"),
        ("record_start", {"name": ".."}, "record_start: name"),
        ("record_start", {"prefix": "../p"}, "prefix"),
        ("record_start", {"force": "yes"}, "record_start: force"),
        ("set_camera", {"id": 0, "orbit": {"axis": "y", "angle_deg": math.inf}}, "angle_deg"),
        ("set_camera", {"id": 0, "rotate": {"axis": "w", "angle_deg": 10}}, "axis"),
        ("set_camera", {"id": 0, "position_m": [0, 0, math.nan]}, "position_m"),
        ("set_camera", {"id": 0, "position_m": [1e308, 0, 0]}, "position_m"),
        ("set_camera", {"id": 0, "zoom": 0}, "zoom"),
        ("set_camera", {"id": 0, "fov_y_deg": 500}, "fov_y_deg"),
        ("set_camera", {"id": 0, "position_m": [0, 0, 1], "look_at_m": [0, 0, 1]}, "differ"),
        ("set_camera", {"id": 9, "zoom": 2}, "set_camera: id"),
    ],
)
def test_a_refused_command_changes_nothing(
    tmp_path: Path, ctx: zmq.Context, cmd: str, fields: dict[str, Any], message: str
) -> None:
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/B")
    cfg = replace(cfg, recording=replace(cfg.recording, dir=str(tmp_path / "rec")))
    with running(cfg, ctx) as r:
        r.wait_pose(lambda m: m.source == "playback:asl-letters/B")
        reply = r.control.request(cmd, **fields)
        assert reply["ok"] is False and message in reply["error"], reply
        st = r.stats()
        assert st["source"]["name"] == "playback:asl-letters/B"
        assert st["take"] is None and st["recording"] is None
        assert r.daemon.twin is None  # record_start never got as far as starting the renderer
    assert not (tmp_path / "rec").exists()
    assert not any(p.name == "x" for p in tmp_path.parent.iterdir())
    with GestureDB.open(cfg.database.path) as db:
        assert not db.has_gesture("mine/x")


def test_a_take_is_never_lost(tmp_path: Path, ctx: zmq.Context) -> None:
    """The take's name taken meanwhile (another process saved an animation of that name): the
    save fails, the frames stay, take_stop with another name saves them; at shutdown a refused
    take is saved under a fresh name."""
    motion_times = np.linspace(0, 1, 51)
    poses = HandPose.concatenate(
        HandPose.from_angles({"index_mcp_flex": float(40 * t)}) for t in motion_times
    )
    cfg = daemon_config(tmp_path)
    with running(cfg, ctx) as r:
        r.daemon.set_source(
            "playback:x/y", source=PlaybackSource("x/y", motion_times, poses, loop=True)
        )
        for name in ("first", "second"):
            assert r.control.request("take_start", group="takes", name=name)["ok"]
            r.wait_pose(lambda m: m.seq > 20)
            seq = r.recv_pose().seq
            r.wait_pose(lambda m, seq=seq: m.seq > seq + 5)
            with GestureDB.open(cfg.database.path) as other:
                other.save_take("takes", name, np.array([0.0, 1.0]), poses[:2])
            if name == "second":
                break  # left running: the daemon's close saves it
            reply = r.control.request("take_stop")
            assert not reply["ok"] and "already exists" in reply["error"], reply
            st = r.stats()["take"]
            assert st["error"] and not st["capturing"] and st["frames"] > 5
            assert not r.control.request("take_start", group="takes", name="other")["ok"]
            reply = r.control.request("take_stop", name="first-kept")
            assert reply["ok"], reply
            assert reply["animation"] == "takes/first-kept" and reply["frames"] == st["frames"]
    with GestureDB.open(cfg.database.path) as db:
        names = {a.name for a in db.list_animations("takes")}
    assert "first-kept" in names
    assert any(n.startswith("second-unsaved-") for n in names), names


# ---------------------------------------------------------------------------------- the policy
def test_recording_folder_policy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    home = tmp_path / "home"
    root = home / "recordings"
    shared = tmp_path / "shared"
    outside = tmp_path / "outside"
    for d in (root, shared, outside):
        d.mkdir(parents=True)
    (root / "escape").symlink_to(outside)
    monkeypatch.setenv("HOME", str(home))
    allowed = (shared,)
    assert recording_folder(root, allowed, None, "r1") == (root, "r1")
    assert recording_folder(root, allowed, "sub/deeper", "r1") == (root / "sub" / "deeper", "r1")
    assert recording_folder(root, allowed, "~/recordings/a", "r1")[0] == root / "a"
    assert recording_folder(root, allowed, str(shared / "x"), "r1")[0] == shared / "x"
    for bad in ("../x", "escape", "escape/y", str(outside), "~", "/", "sub/../../x"):
        with pytest.raises(ConfigError, match="outside the recording folders"):
            recording_folder(root, allowed, bad, "r1")
    for bad_name in ("", ".", "..", "a/b", "a\nb", " a", "-x" * 70, 5):
        with pytest.raises(ConfigError, match="record_start: name"):
            recording_folder(root, allowed, None, bad_name)
    checked = check_record_fields({"dir": "s", "fps": 5}, root, allowed, default_name="auto")
    assert checked["dir"] == str(root / "s") and checked["name"] == "auto"


def test_config_refuses_non_finite_numbers(tmp_path: Path) -> None:
    from vhand_live.daemon.config import config_from_mapping

    for table, key in (("twin", "fps"), ("recording", "fps"), ("source", "stale_after_s")):
        for value in (math.inf, math.nan):
            with pytest.raises(ConfigError, match=rf"{table}\.{key}"):
                config_from_mapping({table: {key: value}})
    for table, key, value in (
        ("twin", "fps", 1e9),
        ("recording", "fps", 1e9),
        ("source", "playback_speed", 1e308),
        ("recording", "size", [100_000, 100_000]),
        ("twin", "size", [4, 4]),
    ):
        with pytest.raises(ConfigError, match=rf"{table}\.{key}"):
            config_from_mapping({table: {key: value}})
    cfg = config_from_mapping({"recording": {"allowed_dirs": ["/data/vhand"]}})
    assert cfg.recording.allowed_dirs == ("/data/vhand",)
    with pytest.raises(ConfigError, match=r"recording\.allowed_dirs"):
        config_from_mapping({"recording": {"allowed_dirs": ["a\nb"]}})


def test_refused_set_camera_leaves_the_twin_camera_and_recordings_work(
    tmp_path: Path, ctx: zmq.Context, capsys: pytest.CaptureFixture[str]
) -> None:
    """With the twin running: ``orbit {angle_deg: inf}`` used to turn camera 0's pose into NaN
    (every later record_start failed). Refused fields move nothing; a recording under the root
    works afterwards; ``vhand ctl set_camera`` prints one line, not matrices."""
    from vhand_live import cli

    cfg = daemon_config(tmp_path, spec="playback:asl-letters/A")
    cfg = replace(
        cfg,
        twin=replace(cfg.twin, enabled=True, headless=True, size=(96, 72), fps=20.0),
        recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(64, 48)),
    )
    with running(cfg, ctx) as r:
        deadline = time.monotonic() + 60
        while r.stats()["twin"].get("frames", 0) < 1:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.1)
        before = r.stats()["twin"]["movable_camera"]["world_from_camera"]
        for fields in (
            {"orbit": {"axis": "y", "angle_deg": math.inf}},
            {"position_m": [0.0, 0.1, 0.5], "rotate": {"axis": "y", "angle_deg": math.nan}},
            {"position_m": [0.0, 0.1, 0.5], "zoom": -1},
        ):
            reply = r.control.request("set_camera", id=0, **fields)
            assert reply["ok"] is False, reply
            assert r.stats()["twin"]["movable_camera"]["world_from_camera"] == before
        start = r.control.request("record_start", dir="sub", name="after", max_frames=2)
        assert start["ok"], start
        assert start["path"] == str((tmp_path / "rec" / "sub" / "after").resolve())
        while (r.stats()["twin"].get("recording") or {}).get("written", 0) < 2:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.05)
        assert r.control.request("record_stop")["ok"]
        ep = r.daemon.endpoints["control"]
        assert cli.main(["ctl", "--control", ep, "set_camera", "--id", "0", "--zoom", "1.2"]) == 0
        out = capsys.readouterr().out.strip()
        assert out.startswith("camera 0, at [") and "fov" in out and "\n" not in out
        assert np.all(np.isfinite(r.stats()["twin"]["movable_camera"]["world_from_camera"]))


def test_a_refused_recording_leaves_no_renderer_running(tmp_path: Path, ctx: zmq.Context) -> None:
    """--no-render: record_start starts a display-less twin; when the recorder refuses the
    folder (it holds someone's files), that twin is stopped again."""
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/B")
    cfg = replace(cfg, recording=replace(cfg.recording, dir=str(tmp_path / "rec")))
    taken = tmp_path / "rec" / "taken"
    taken.mkdir(parents=True)
    (taken / "notes.txt").write_text("not a recording", encoding="utf-8")
    with running(cfg, ctx) as r:
        # the twin process starts first (spawn, imports, OpenGL): slow on a busy machine
        with ControlClient(r.daemon.endpoints["control"], context=ctx, timeout_s=60) as slow:
            reply = slow.request("record_start", name="taken", size=[64, 48])
        assert reply["ok"] is False and "not empty" in reply["error"], reply
        assert r.daemon.twin is None and r.stats()["twin"] == {"state": "off"}
    assert [p.name for p in taken.iterdir()] == ["notes.txt"]


def test_an_oversized_control_request_gets_a_reply(tmp_path: Path, ctx: zmq.Context) -> None:
    """2 MiB on the control socket: an ``ok: false`` reply and a count, not a connection cut
    that leaves the client waiting for its timeout."""
    with running(daemon_config(tmp_path), ctx) as r:
        req = ctx.socket(zmq.REQ)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(r.daemon.endpoints["control"])
        req.send(wire.encode_request("status", padding="x" * (2 * 1024 * 1024)))
        assert req.poll(30_000), "no reply to an oversized request"
        reply = wire.decode_reply(req.recv())
        req.close(linger=0)
        assert reply["ok"] is False and "limit" in reply["error"], reply
        assert r.stats()["stats"]["dropped"]["control"] == 1


# ------------------------------------------------------------------ a daemon that logs a lot
FLOOD = 2000  # refused requests, a line of ~190 bytes each in the log: ~380 KiB


def _refused_requests(ctx: zmq.Context, control: str, timeout_s: float) -> int:
    """Send up to :data:`FLOOD` requests whose ``cmd`` is not a string, one after the other; how
    many were answered (it stops at the first that gets no answer within ``timeout_s``)."""
    req = ctx.socket(zmq.REQ)
    req.setsockopt(zmq.LINGER, 0)
    req.connect(control)
    try:
        for n in range(FLOOD):
            req.send(msgpack.packb({"cmd": [f"not a command {n} " * 8]}))
            if not req.poll(int(timeout_s * 1000)):
                return n
            reply = wire.decode_reply(req.recv())
            assert reply["ok"] is False and "'cmd' string" in reply["error"], reply
        return FLOOD
    finally:
        req.close(linger=0)


def _status_when_up(ctx: zmq.Context, control: str, exited: Callable[[], object]) -> dict:
    with ControlClient(control, context=ctx, timeout_s=1.0) as client:
        deadline = time.monotonic() + 120  # a hang detector: a loaded machine starts slowly
        while time.monotonic() < deadline:
            assert exited() is None, "the daemon exited"
            with contextlib.suppress(TimeoutError):
                return client.request("status")
    raise TimeoutError("the daemon did not come up")


@pytest.mark.timeout(600)
def test_a_daemon_logging_more_than_a_pipe_holds_answers_with_its_stderr_in_a_file(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    """Every refused request logged (``[log] rate_limit_s`` of a microsecond), hundreds of KiB
    of them: with stderr in a file (``tests.processes.spawn``) the daemon answers every one
    and then ``status``; with stderr in a pipe nobody reads (what the tests' helpers did), it
    stops answering once the pipe is full, until the pipe is read."""
    config = tmp_path / "vhand.toml"
    config.write_text("[log]\nrate_limit_s = 1e-6\n", encoding="utf-8")  # < a round trip

    def serve_args(folder: Path) -> tuple[list[str], str]:
        ports = free_endpoints()
        args = [sys.executable, "-m", "vhand_live.cli", "serve", "--no-render"]
        args += ["--config", str(config), "--database", str(folder / "vhand.sqlite")]
        args += [a for name, ep in ports.items() for a in (f"--{name}", ep)]
        return args, ports["control"]

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    args, control = serve_args(tmp_path)
    child = spawn(args, logs=tmp_path, name="serve", env=env)
    try:
        assert _status_when_up(ctx, control, child.poll)["ok"]
        assert _refused_requests(ctx, control, timeout_s=60.0) == FLOOD
        status = _status_when_up(ctx, control, child.poll)
        assert status["ok"] and status["stats"]["dropped"]["control"] == FLOOD, status
        logged = child.stderr()
        assert logged.count("bad control request") == FLOOD
        _, err = child.stop()
    finally:
        child.kill_all()
    assert child.returncode == 0, err

    # the problem it solves: the same daemon with its stderr in a pipe read only at the end
    (tmp_path / "piped").mkdir()
    args, control = serve_args(tmp_path / "piped")
    piped = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    stream = piped.stderr
    assert stream is not None
    drained: list[bytes] = []
    try:
        capacity = fcntl.fcntl(stream.fileno(), fcntl.F_GETPIPE_SZ)
        assert len(logged.encode()) > 4 * capacity  # what the daemon would write: 4 pipes full
        assert _status_when_up(ctx, control, piped.poll)["ok"]
        # blocked on a full pipe for good: the timeout only tells when to stop waiting
        answered = _refused_requests(ctx, control, timeout_s=15.0)
        assert answered < FLOOD, "the daemon answered everything: its pipe never filled"
        reader = threading.Thread(target=lambda: drained.append(stream.read()))
        reader.start()  # now someone reads the pipe: the daemon goes on
        assert _status_when_up(ctx, control, piped.poll)["ok"]
        piped.terminate()
        piped.wait(60)
        reader.join(60)
        assert not reader.is_alive(), "the daemon's stderr was not closed at its exit"
    finally:
        if piped.poll() is None:
            piped.kill()
            piped.wait()
        stream.close()
    # the daemon stopped with the pipe full (a line waits for room for all of it, and a few
    # bytes of each of the pipe's pages stay empty) and wrote the line it waited with later
    assert len(drained[0]) > 0.9 * capacity
    assert drained[0].count(b"bad control request") > answered


def test_a_take_survives_a_jump_of_the_source_clock(tmp_path: Path, ctx: zmq.Context) -> None:
    """Stamps jump 1000 s ahead (inside the clock check) and come back: every frame stays on
    the take's timeline (it used to flatten everything after the jump onto one instant, and the
    database then dropped those frames as out of order)."""
    with running(daemon_config(tmp_path), ctx) as r:
        pipeline = r.daemon.pipeline
        assert pipeline is not None
        assert r.control.request("take_start", group="takes", name="jump")["ok"]
        t0 = time.time()
        stamps = [t0 + 0.02 * k for k in range(10)] + [t0 + 1000.0]
        stamps += [t0 + 0.2 + 0.02 * k for k in range(10)]
        for k, stamp in enumerate(stamps):
            angles = np.zeros(24)
            angles[5] = 2.0 * k  # index_mcp_flex: a ramp, so that keyframes differ
            assert pipeline.submit_angles(stamp, angles, "test")
            time.sleep(0.005)
        reply = r.control.request("take_stop")
        assert reply["ok"], reply
        assert reply["frames"] == len(stamps)
        assert reply["duration_s"] < 60.0
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        times = [k.start_s for k in db.get_animation("takes/jump").keyframes]
    assert times == sorted(times) and len(times) >= 2
