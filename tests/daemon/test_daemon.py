"""The daemon with real sockets: observation and playback sources, control, faults, takes.

Every socket binds a random loopback port (``tcp://127.0.0.1:*``) and closes with linger 0.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zmq

from tests.endpoints import free_endpoints
from tests.processes import Child, spawn
from vhand_live import wire
from vhand_live.client import ControlClient, PoseStream
from vhand_live.daemon import Daemon, DaemonConfig
from vhand_live.daemon.motion import open_close_motion
from vhand_live.daemon.sources import PlaybackSource
from vhand_live.db import GestureDB
from vhand_live.model import DOF_NAMES, HandPose

ANY = "tcp://127.0.0.1:*"


def daemon_config(tmp_path: Path, **source: Any) -> DaemonConfig:
    """A config on random ports, no twin, no smoothing (so angles are exact), a temp database."""
    cfg = DaemonConfig()
    return replace(
        cfg,
        source=replace(cfg.source, **{"spec": "none", **source}),
        endpoints=replace(cfg.endpoints, pub=ANY, observe=ANY, control=ANY),
        twin=replace(cfg.twin, enabled=False),
        smoothing=replace(cfg.smoothing, enabled=False),
        database=replace(cfg.database, path=str(tmp_path / "vhand.sqlite")),
    ).validate()


class Running:
    """A started daemon with its watchdog thread, a subscriber and a control client."""

    def __init__(self, daemon: Daemon, ctx: zmq.Context[zmq.Socket[bytes]]) -> None:
        self.daemon = daemon
        self.ctx = ctx
        self._thread = threading.Thread(target=daemon.run, daemon=True)
        self._thread.start()
        # a queue deep enough for the burst tests: the subscriber must not be what drops
        self.poses = PoseStream(daemon.endpoints["pub"], context=ctx, receive_hwm=100_000)
        # generous: a first record_start waits for the twin process to start (busy machines)
        self.control = ControlClient(daemon.endpoints["control"], context=ctx, timeout_s=60.0)
        self.obs: zmq.Socket[bytes] | None = None

    def observer(self) -> zmq.Socket[bytes]:
        """A PUB socket connected to the daemon's observation SUB (a fake vision system)."""
        if self.obs is None:
            self.obs = self.ctx.socket(zmq.PUB)
            self.obs.setsockopt(zmq.LINGER, 0)
            self.obs.setsockopt(zmq.SNDHWM, 100_000)
            self.obs.connect(self.daemon.endpoints["observe"])
        return self.obs

    def recv_pose(self, timeout_s: float = 5.0) -> wire.PoseMessage:
        msg = self.poses.receive(timeout_s)
        assert not self.poses.dropped, f"the daemon published bad poses: {self.poses.dropped}"
        if msg is None:
            raise TimeoutError("no pose message")
        return msg

    def wait_pose(
        self,
        pred: Callable[[wire.PoseMessage], bool],
        send: Callable[[], None] | None = None,
        timeout_s: float = 10.0,
    ) -> wire.PoseMessage:
        """The first pose satisfying ``pred``, calling ``send`` between polls (slow joiners)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if send is not None:
                send()
            msg = self.poses.receive(0.05)
            if msg is not None and pred(msg):
                return msg
        raise TimeoutError("no matching pose message")

    def stats(self) -> dict[str, Any]:
        reply = self.control.request("status")
        assert reply["ok"], reply
        return reply

    def close(self) -> None:
        self.daemon.stop_requested.set()
        self._thread.join(timeout=5)
        self.control.close()
        self.poses.close()
        if self.obs is not None:
            self.obs.close(linger=0)
        self.daemon.close()


@pytest.fixture
def ctx() -> Iterator[zmq.Context[zmq.Socket[bytes]]]:
    c: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    yield c
    c.destroy(linger=0)  # closes any socket a failed test left open


@contextlib.contextmanager
def running(cfg: DaemonConfig, ctx: zmq.Context[zmq.Socket[bytes]]) -> Iterator[Running]:
    r = Running(Daemon(cfg).start(), ctx)
    try:
        yield r
    finally:
        r.close()


def constrained(daemon: Daemon, pose: HandPose) -> HandPose:
    """What the daemon should publish for ``pose`` (its projection when constraints are on)."""
    engine = daemon.pipeline.engine if daemon.pipeline is not None else None
    return pose if engine is None else engine.project(pose).pose


def send_angles(
    sock: zmq.Socket[bytes],
    angles: dict[str, float],
    seq: int = 0,
    stamp: float | None = None,
    **kw: Any,
) -> None:
    stamp = time.time() if stamp is None else stamp
    sock.send_multipart(wire.encode_observation(seq=seq, stamp=stamp, angles_deg=angles, **kw))


# ---------------------------------------------------------------------------------- observation
def test_observation_angles_are_published(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="observation")
    angles = {"index_mcp_flex": 40.0, "middle_pip_flex": 55.0, "wrist_flex": 10.0}
    with running(cfg, ctx) as r:
        obs = r.observer()
        msg = r.wait_pose(
            lambda m: m.pose.angle("index_mcp_flex")[0] > 1, send=lambda: send_angles(obs, angles)
        )
        assert msg.source == "observation"
        expected = constrained(r.daemon, HandPose.from_angles(angles))
        assert np.allclose(msg.pose.angles_deg, expected.angles_deg, atol=1e-6)
        for name, change in msg.corrections_deg.items():
            assert msg.pose.angle(name)[0] - angles.get(name, 0.0) == pytest.approx(change)
        assert msg.pose.angle("index_mcp_flex")[0] == pytest.approx(40.0)
        assert msg.keypoints_m is not None and msg.keypoints_m.shape == (21, 3)
        # partial observations keep the other DOFs: send only one more angle (numbered after a
        # gap: the daemon counts what it never saw)
        send_angles(obs, {"ring_mcp_flex": 20.0}, seq=10_000)
        later = r.wait_pose(lambda m: m.pose.angle("ring_mcp_flex")[0] > 1)
        assert later.pose.angle("index_mcp_flex")[0] == pytest.approx(40.0)
        assert later.seq > msg.seq
        # the pose is published before its latency is counted: wait for the count
        deadline = time.monotonic() + 10
        while (st := r.stats())["stats"]["latency_ms"]["n"] < 2:
            assert time.monotonic() < deadline, st["stats"]
            time.sleep(0.02)
        assert st["source"]["state"] == "connected"
        assert st["stats"]["published"] >= 2
        assert st["stats"]["observations_missed"] == 10_000 - 1


def test_faults_are_dropped_counted_and_never_fatal(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="observation")
    with running(cfg, ctx) as r:
        obs = r.observer()
        r.wait_pose(lambda m: True, send=lambda: send_angles(obs, {"index_mcp_flex": 5.0}))
        base = r.stats()["stats"]["dropped"]
        good = msgpack.packb(
            {
                "schema": "vhand.observation/1",
                "seq": 1,
                "stamp": time.time(),
                "hand": "right",
                "angles_deg": {"index_mcp_flex": 1.0},
            }
        )
        bad = {
            "malformed": [b"\xc1\xc1not msgpack", msgpack.packb([1, 2])],
            "schema": [msgpack.packb({"schema": "other/1", "seq": 1, "stamp": 1.0})],
            "non_finite": [
                msgpack.packb(
                    {
                        "schema": "vhand.observation/1",
                        "seq": 1,
                        "stamp": 1.0,
                        "angles_deg": {"index_mcp_flex": float("nan")},
                    }
                )
            ],
            "unknown_dof": [
                msgpack.packb(
                    {
                        "schema": "vhand.observation/1",
                        "seq": 1,
                        "stamp": 1.0,
                        "angles_deg": {"index_knuckle": 3.0},
                    }
                )
            ],
            "wrong_hand": [
                msgpack.packb({**msgpack.unpackb(good), "hand": "left"}),
            ],
            # well-formed but stamped ~31 years ahead, or before the daemon's clock by as much
            "clock": [
                msgpack.packb({**msgpack.unpackb(good), "stamp": time.time() + 1e9}),
                msgpack.packb({**msgpack.unpackb(good), "stamp": 1.0}),
            ],
            # no hand: not taken to be a right hand
            "field": [
                msgpack.packb({k: v for k, v in msgpack.unpackb(good).items() if k != "hand"}),
                msgpack.packb({**msgpack.unpackb(good), "seq": -(2**63)}),
                msgpack.packb({**msgpack.unpackb(good), "seq": 2**64 - 1}),
            ],
            "oversized": [b"\x00" * (cfg.endpoints.max_message_bytes + 10)],
        }
        flood = 200
        expected: dict[str, int] = {}
        for kind, payloads in bad.items():
            for i in range(flood):
                obs.send_multipart([wire.OBSERVATION_TOPIC, payloads[i % len(payloads)]])
            expected[kind] = flood
        # wrong frame count is malformed too
        obs.send_multipart([wire.OBSERVATION_TOPIC])
        expected["malformed"] += 1
        # then a good one must still get through
        send_angles(obs, {"index_mcp_flex": 33.0})
        r.wait_pose(lambda m: abs(m.pose.angle("index_mcp_flex")[0] - 33.0) < 1e-6)
        dropped = r.stats()["stats"]["dropped"]
        for kind, n in expected.items():
            assert dropped.get(kind, 0) - base.get(kind, 0) == n, (kind, dropped)
        assert r.daemon.source is not None and r.daemon.source.state == "connected"
        assert r.stats()["stats"]["observation_disconnects"] == 0


def test_stalled_subscriber_does_not_block(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path)
    n = 10 * cfg.endpoints.send_hwm  # far more than the stalled subscriber can queue
    poses = HandPose.from_angles(np.linspace(0, 60, n)[:, None] * np.ones(24))
    with running(cfg, ctx) as r:
        stalled = ctx.socket(zmq.SUB)
        stalled.setsockopt(zmq.LINGER, 0)
        stalled.setsockopt(zmq.RCVHWM, 1)
        stalled.setsockopt(zmq.RCVBUF, 1024)
        stalled.setsockopt(zmq.SUBSCRIBE, b"")
        stalled.connect(r.daemon.endpoints["pub"])
        # both subscribers joined: wait until a probe pose reaches the live one
        probe = PlaybackSource("probe", np.zeros(1), HandPose.rest(), loop=True, hold_fps=50)
        r.daemon.set_source("playback:x/probe", source=probe)
        r.recv_pose()
        time.sleep(0.2)
        r.daemon.set_source("none")
        while r.poses.receive(0.1) is not None:
            pass
        pipeline = r.daemon.pipeline
        assert pipeline is not None
        before = r.daemon.stats.published
        got = 0
        chunk = cfg.endpoints.send_hwm // 4
        for start in range(0, n, chunk):
            for i in range(start, min(start + chunk, n)):
                assert pipeline.submit_pose(time.time(), poses[i], "burst")
            # the live subscriber keeps up (chunks well under its queue); the stalled one
            # never reads, so its queue is full after the first few chunks
            deadline = time.monotonic() + 10
            while got < min(start + chunk, n) and time.monotonic() < deadline:
                if r.poses.receive(0.1) is not None:
                    got += 1
        assert r.daemon.stats.published - before == n
        assert got == n  # the live subscriber lost nothing while the other one stalled
        stalled_got = 0
        while stalled.poll(200):
            stalled.recv_multipart()
            stalled_got += 1
        assert stalled_got < n  # the stalled one did lose messages: dropped for it alone
        stalled.close(linger=0)


def test_stale_when_stream_goes_silent(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="observation", stale_after_s=0.3)
    with running(cfg, ctx) as r:
        obs = r.observer()
        r.wait_pose(lambda m: True, send=lambda: send_angles(obs, {"index_mcp_flex": 12.0}))
        stale = r.wait_pose(lambda m: m.stale)
        assert stale.pose.angle("index_mcp_flex")[0] == pytest.approx(12.0)
        st = r.stats()
        assert st["stale"] is True and st["stats"]["stale_events"] == 1
        assert st["source"]["state"] == "disconnected"
        send_angles(obs, {"index_mcp_flex": 13.0})
        fresh = r.wait_pose(lambda m: not m.stale)
        assert fresh.pose.angle("index_mcp_flex")[0] == pytest.approx(13.0)
        st = r.stats()
        assert st["stale"] is False and st["source"]["state"] == "connected"


# ---------------------------------------------------------------------------------- playback
def test_in_memory_playback_in_order(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path)
    motion = open_close_motion(period_s=1.0)
    times = np.linspace(0, 0.5, 26)
    poses = HandPose.concatenate(motion(float(t)) for t in times)
    with running(cfg, ctx) as r:
        warm = PlaybackSource("warm", np.zeros(1), HandPose.rest(), hold_fps=50)
        r.daemon.set_source("playback:x/warm", source=warm)
        r.recv_pose()
        r.daemon.set_source(
            "playback:x/clip", source=PlaybackSource("x/clip", times, poses, loop=False)
        )
        got = []
        while len(got) < len(times):
            m = r.recv_pose()
            if m.source == "playback:x/clip":
                got.append(m)
        flex = [m.pose.angle("index_mcp_flex")[0] for m in got]
        assert np.allclose(flex, poses.angle("index_mcp_flex"))
        assert all(b.seq == a.seq + 1 for a, b in itertools.pairwise(got))


# ---------------------------------------------------------------------------------- control
def test_control_commands_round_trip(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path)
    with running(cfg, ctx) as r:
        c = r.control
        st = c.request("status")
        assert st["ok"] and st["source"]["name"] == "none"
        assert set(st["endpoints"]) == {"pub", "observe", "control"}
        bad = c.request("fly")
        assert not bad["ok"] and "unknown command" in bad["error"]
        assert not c.request("snapshot", group="mine", name="x")["ok"]  # nothing published yet
        assert not c.request("set_source", source="bogus")["ok"]
        assert not c.request("snapshot")["ok"]  # missing fields -> ok false, not a crash
        # play a built-in gesture from the database
        reply = c.request("play", name="asl-letters/B")
        assert reply["ok"], reply
        with GestureDB.open(cfg.database.path) as db:
            b_pose = constrained(r.daemon, db.get_gesture("asl-letters/B").pose)
        msg = r.wait_pose(lambda m: m.source == "playback:asl-letters/B")
        assert np.allclose(msg.pose.angles_deg, b_pose.angles_deg, atol=1e-6)
        snap = c.request("snapshot", group="mine", name="bee")
        assert snap["ok"], snap
        assert not c.request("snapshot", group="mine", name="bee")["ok"]  # exists
        assert c.request("snapshot", group="mine", name="bee", overwrite=True)["ok"]
        # take: capture the playback of an animation
        assert c.request("play", name="asl-words/green", loop=False)["ok"]
        assert c.request("take_start", group="takes", name="green1")["ok"]
        assert not c.request("take_start", group="takes", name="again")["ok"]
        deadline = time.monotonic() + 10
        while r.stats()["take"]["frames"] <= 10:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        stop = c.request("take_stop")
        assert stop["ok"], stop
        assert stop["frames"] > 10 and stop["keyframes"] >= 2
        assert not c.request("take_stop")["ok"]
        assert c.request("set_source", source="observation")["ok"]
        assert r.stats()["source"]["name"] == "observation"
        assert r.daemon.endpoints["observe"].startswith("tcp://127.0.0.1:")
        malformed = ctx.socket(zmq.REQ)
        malformed.setsockopt(zmq.LINGER, 0)
        malformed.connect(r.daemon.endpoints["control"])
        malformed.send(b"\xc1 not msgpack")
        assert malformed.poll(5000)
        assert msgpack.unpackb(malformed.recv())["ok"] is False
        malformed.close(linger=0)
        assert r.stats()["stats"]["dropped"]["control"] == 1
    db = GestureDB.open(cfg.database.path)
    assert np.allclose(db.get_gesture("mine/bee").pose.angles_deg, b_pose.angles_deg)
    take = db.get_animation("takes/green1")
    assert take.kind == "take" and take.duration_s > 0
    db.close()


def test_take_finalised_on_close(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path)
    motion = open_close_motion(period_s=0.5)
    times = np.linspace(0, 1, 51)
    poses = HandPose.concatenate(motion(float(t)) for t in times)
    with running(cfg, ctx) as r:
        assert r.control.request("take_start", group="takes", name="onclose")["ok"]
        r.daemon.set_source("playback:x/y", source=PlaybackSource("x/y", times, poses, loop=False))
        r.wait_pose(lambda m: m.seq >= 40)
    with GestureDB.open(cfg.database.path) as db:
        anim = db.get_animation("takes/onclose")
        assert anim.kind == "take" and len(anim.keyframes) >= 3


# ---------------------------------------------------------------------------------- the process
def _serve(tmp_path: Path, *args: str) -> tuple[Child, dict[str, str]]:
    ports = free_endpoints()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = spawn(
        [
            sys.executable,
            "-m",
            "vhand_live.cli",
            "serve",
            "--no-render",
            "--database",
            str(tmp_path / "vhand.sqlite"),
            "--pub",
            ports["pub"],
            "--observe",
            ports["observe"],
            "--control",
            ports["control"],
            *args,
        ],
        logs=tmp_path,
        name="serve",
        env=env,
    )
    return proc, ports


def _wait_ready(proc: Child, control: str, ctx: zmq.Context) -> ControlClient:
    client = ControlClient(control, context=ctx, timeout_s=1.0)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.tail()
        with contextlib.suppress(TimeoutError):
            if client.request("status")["ok"]:
                return client
    raise TimeoutError("daemon did not come up")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_serve_exits_cleanly_on_signal_and_saves_take(
    tmp_path: Path, ctx: zmq.Context, sig: int
) -> None:
    proc, ports = _serve(tmp_path, "--source", "playback:asl-words/good-bye")
    client = _wait_ready(proc, ports["control"], ctx)
    assert client.request("take_start", group="takes", name="sig")["ok"]
    time.sleep(0.5)
    client.close()
    proc.send_signal(sig)
    out, err = proc.finish(timeout=20)
    assert proc.returncode == 0, err
    assert "poses on " + ports["pub"] in out
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        assert db.get_animation("takes/sig").kind == "take"


def test_kill_9_during_take_leaves_database_valid(tmp_path: Path, ctx: zmq.Context) -> None:
    proc, ports = _serve(tmp_path, "--source", "playback:asl-words/green")
    client = _wait_ready(proc, ports["control"], ctx)
    deadline = time.monotonic() + 10
    while not client.request("snapshot", group="mine", name="before")["ok"]:
        assert time.monotonic() < deadline
    assert client.request("take_start", group="takes", name="killed")["ok"]
    time.sleep(0.3)
    client.close()
    proc.kill()
    proc.finish(timeout=20)
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        assert db.integrity_check() == "ok"
        assert db.has_gesture("asl-letters/A") and db.has_gesture("mine/before")
        assert not db.has_animation("takes/killed")


# ---------------------------------------------------------------------------------- gloves
def test_simulated_glove_through_pty_end_to_end(tmp_path: Path, ctx: zmq.Context) -> None:
    from vhand_live.devices.calibration import Calibration

    pose = HandPose.from_angles(
        {
            "index_mcp_flex": 45.0,
            "index_pip_flex": 50.0,
            "middle_mcp_flex": 20.0,
            "ring_mcp_flex": 60.0,
            "ring_pip_flex": 70.0,
            "thumb_mcp_flex": 20.0,
        }
    )
    cfg = daemon_config(tmp_path, spec="sim:lucidgloves", sim_rate_hz=200.0, stale_after_s=0.3)
    r = Running(Daemon(cfg, sim_motion=lambda t: pose).start(), ctx)
    try:
        msg = r.wait_pose(lambda m: m.pose.angle("ring_mcp_flex")[0] > 10)
        assert msg.source == "sim:lucidgloves"
        _, mask = Calibration.default_for("lucidgloves").to_angles(
            np.zeros(len(r.daemon.source.device.channel_names))
        )  # type: ignore[union-attr]
        expected = constrained(r.daemon, pose).angles_deg[0]
        got = msg.pose.angles_deg[0]
        # the glove measures what its calibration maps; 12-bit ADC steps and the curl model
        # limit agreement to a few degrees
        assert np.all(np.abs(got - expected)[mask] < 6.0), (got - expected)[mask]
        st = r.stats()
        assert st["source"]["state"] == "connected"
        assert st["source"]["device"]["samples"] > 0
        sim = r.daemon.source.sim  # type: ignore[union-attr]
        # garbage on the line: counted by the driver, the daemon keeps publishing
        bad_before = st["source"]["device"]["bad_frames"]
        sim.inject("garbage")
        seq = r.recv_pose().seq
        r.wait_pose(lambda m: m.seq > seq + 20)
        # unplug: disconnected, held pose marked stale; replug: reconnects and streams again
        sim.inject("unplug")
        stale = r.wait_pose(lambda m: m.stale)
        assert np.allclose(stale.pose.angles_deg, msg.pose.angles_deg, atol=6.0)
        deadline = time.monotonic() + 10
        while r.stats()["source"]["state"] != "disconnected":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert r.stats()["stale"] is True
        sim.inject("replug")
        fresh = r.wait_pose(lambda m: not m.stale, timeout_s=20)
        assert fresh.seq > stale.seq
        st = r.stats()
        assert st["source"]["state"] == "connected" and st["stale"] is False
        assert st["source"]["device"]["reconnects"] >= 1
        assert st["source"]["device"]["bad_frames"] + st["source"]["device"]["resyncs"] > bad_before
    finally:
        r.close()


# ---------------------------------------------------------------------------------- vision
def test_fake_vision_keypoints_are_fitted_and_constrained(tmp_path: Path, ctx: zmq.Context) -> None:
    from vhand_live.model import kinematics_for

    truth = HandPose.from_angles(
        {
            "index_mcp_flex": 30.0,
            "index_pip_flex": 40.0,
            "index_dip_flex": 26.0,
            "middle_mcp_flex": 35.0,
            "middle_pip_flex": 45.0,
            "middle_dip_flex": 30.0,
            "ring_mcp_flex": 40.0,
            "ring_pip_flex": 50.0,
            "ring_dip_flex": 33.0,
            "pinky_mcp_flex": 45.0,
            "pinky_pip_flex": 55.0,
            "pinky_dip_flex": 36.0,
        },
        position_m=(0.05, -0.02, 0.4),
        quaternion_wxyz=(0.9, 0.1, 0.3, 0.0),
    )
    keypoints = kinematics_for("male-p50").keypoints(truth)[0]
    cfg = daemon_config(tmp_path, spec="observation")
    with running(cfg, ctx) as r:
        obs = r.observer()

        def send() -> None:
            obs.send_multipart(
                wire.encode_observation(seq=1, stamp=time.time(), keypoints_m=keypoints)
            )

        msg = r.wait_pose(lambda m: m.pose.angle("ring_pip_flex")[0] > 20, send=send, timeout_s=30)
        # the fit reproduces the keypoints and the angles that made them (they are feasible)
        assert msg.keypoints_m is not None
        err_m = np.linalg.norm(msg.keypoints_m - keypoints, axis=1)
        assert err_m.max() < 0.01, err_m
        expected = constrained(r.daemon, truth).angles_deg[0]
        flex = [
            i
            for i, n in enumerate(DOF_NAMES)
            if n.endswith("_flex") and "wrist" not in n and "thumb" not in n
        ]
        assert np.all(np.abs(msg.pose.angles_deg[0][flex] - expected[flex]) < 5.0)
        assert np.allclose(msg.pose.root_position_m[0], truth.root_position_m[0], atol=0.01)
        # garbage keypoints (not a hand) are dropped and counted as a failed fit
        obs.send_multipart(
            wire.encode_observation(seq=2, stamp=time.time(), keypoints_m=np.zeros((21, 3)))
        )
        deadline = time.monotonic() + 10
        while r.stats()["stats"]["dropped"].get("fit", 0) < 1:
            assert time.monotonic() < deadline, r.stats()["stats"]["dropped"]
            time.sleep(0.05)


# palm toward the camera, fingers up, 45 cm ahead (OpenCV camera frame); also the truth of
# tests/daemon/test_alignment.py
TRUTH_IN_CAMERA = HandPose.from_angles(
    {
        "index_mcp_flex": 20.0,
        "middle_mcp_flex": 25.0,
        "ring_mcp_flex": 30.0,
        "pinky_mcp_flex": 35.0,
        "ring_pip_flex": 30.0,
        "pinky_pip_flex": 40.0,
    },
    position_m=(0.01, 0.05, 0.45),
    quaternion_wxyz=(0.0, 1.0, 0.0, 0.0),
)


def test_pixel_keypoints_with_a_camera_are_lifted_fitted_and_placed(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    from vhand_live.model import kinematics_for

    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    # the camera's pose is the identity, so its OpenCV frame is the world (x right, y down,
    # z ahead; see tests/daemon/test_alignment.py for others)
    truth = TRUTH_IN_CAMERA
    kp_cam = kinematics_for("male-p50").keypoints(truth)[0]
    px = (kp_cam @ K.T)[:, :2] / kp_cam[:, 2:3]
    camera = wire.CameraModel(K=K, size=(640, 480), world_from_camera=np.eye(4))
    cfg = daemon_config(tmp_path, spec="observation", landmarks="joints")
    with running(cfg, ctx) as r:
        obs = r.observer()

        def send() -> None:
            obs.send_multipart(
                wire.encode_observation(seq=1, stamp=time.time(), keypoints_px=px, camera=camera)
            )

        msg = r.wait_pose(
            lambda m: abs(m.pose.root_position_m[0, 2]) > 0.1, send=send, timeout_s=30
        )
        assert msg.keypoints_m is not None
        reproj = (msg.keypoints_m @ K.T)[:, :2] / msg.keypoints_m[:, 2:3]
        err_px = np.linalg.norm(reproj - px, axis=1)
        assert np.median(err_px) < 6.0, err_px
        # depth comes from the hand's known size: the wrist lands near the truth
        assert np.linalg.norm(msg.pose.root_position_m[0] - truth.root_position_m[0]) < 0.05


def test_a_failing_stage_is_counted_and_the_stream_goes_on(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    cfg = daemon_config(tmp_path)
    with running(cfg, ctx) as r:
        pipeline = r.daemon.pipeline
        assert pipeline is not None

        def broken_sink(p: object) -> None:
            raise RuntimeError("broken capture sink")

        pipeline.add_sink("broken", broken_sink)
        r.daemon.set_source(
            "playback:x/hold",
            source=PlaybackSource("x/hold", np.zeros(1), HandPose.rest(), hold_fps=100),
        )
        first = r.recv_pose()
        r.wait_pose(lambda m: m.seq > first.seq + 5)
        assert r.stats()["stats"]["dropped"]["internal"] >= 5
        assert r.daemon.source is not None and r.daemon.source.state == "connected"


def test_glove_calibration_profile_from_config(tmp_path: Path) -> None:
    from vhand_live.daemon.sources import DeviceSource
    from vhand_live.daemon.status import DaemonStats
    from vhand_live.devices.calibration import Calibration, save_profile
    from vhand_live.rate_limited_log import RateLimitedLog

    profile = save_profile(Calibration.default_for("lucidgloves"), tmp_path / "mine.toml")
    src = DeviceSource(
        "lucidgloves",
        "loop://",
        stats=DaemonStats(),
        rlog=RateLimitedLog(logging.getLogger("test")),
        calibration_file=str(profile),
    )
    loaded = src._calibration()
    channels = np.linspace(0, 4095, len(loaded.to_dict()["channels"]))
    a, mask = loaded.to_angles(channels)
    b, mask_b = Calibration.default_for("lucidgloves").to_angles(channels)
    assert np.allclose(a, b) and np.array_equal(mask, mask_b)


def test_published_poses_are_feasible_after_smoothing(tmp_path: Path, ctx: zmq.Context) -> None:
    """A jittery stream far outside the constraints, smoothed: every published pose satisfies
    them, and ``corrections_deg`` is the projection's change to the smoothed pose."""
    from vhand_live.smoothing.one_euro import PoseSmoother

    cfg = daemon_config(tmp_path, spec="observation")
    cfg = replace(cfg, smoothing=replace(cfg.smoothing, enabled=True))
    rng = np.random.default_rng(7)
    # index flexed, its neighbours hyperextended (inter-finger), DIP against PIP, beyond limits
    base = HandPose.from_angles(
        {
            "index_mcp_flex": 88.0,
            "middle_mcp_flex": -28.0,
            "ring_mcp_flex": -25.0,
            "index_pip_flex": 120.0,
            "index_dip_flex": -8.0,
            "middle_mcp_abd": 14.0,
            "pinky_mcp_abd": 25.0,
            "ring_mcp_abd": -12.0,
        }
    ).angles_deg[0]
    t0 = time.time()
    n = 200
    stream = base + rng.normal(0.0, 8.0, (n, len(DOF_NAMES)))
    rest = dict.fromkeys(DOF_NAMES, 0.0)
    with running(cfg, ctx) as r:
        pipeline = r.daemon.pipeline
        assert pipeline is not None and pipeline.engine is not None
        engine = pipeline.engine
        obs = r.observer()
        # the rest pose at one stamp until the subscriber hears it (repeats do not advance time)
        r.wait_pose(lambda m: True, send=lambda: send_angles(obs, rest, stamp=t0))
        for k in range(n):
            angles = dict(zip(DOF_NAMES, stream[k].tolist(), strict=True))
            send_angles(obs, angles, seq=k + 1, stamp=t0 + 0.01 * (k + 1))
        got: dict[float, wire.PoseMessage] = {}
        deadline = time.monotonic() + 30
        while len(got) < n:
            assert time.monotonic() < deadline, f"{len(got)} of {n} poses received"
            msg = r.recv_pose()
            if msg.stamp > t0:
                got[msg.stamp] = msg
        smoother = PoseSmoother(
            min_cutoff=cfg.smoothing.min_cutoff_hz,
            beta=cfg.smoothing.beta,
            d_cutoff=cfg.smoothing.d_cutoff_hz,
        )
        smoother(HandPose.rest(), t0)
        infeasible_before = 0
        for k, stamp in enumerate(sorted(got)):
            msg = got[stamp]
            assert engine.is_feasible(msg.pose, tol_deg=1e-6).all(), (
                k,
                engine.violation_deg(msg.pose),
            )
            smoothed = smoother(HandPose.from_angles(stream[k]), stamp).angles_deg
            infeasible_before += int(not engine.is_feasible(smoothed)[0])
            expected = engine.project_angles(smoothed)
            assert np.allclose(msg.pose.angles_deg, expected, atol=1e-6), k
            change = expected[0] - smoothed[0]
            moved = {DOF_NAMES[j] for j in np.flatnonzero(np.abs(change) > 1e-9)}
            assert set(msg.corrections_deg) == moved, k
            for name, value in msg.corrections_deg.items():
                assert value == pytest.approx(change[DOF_NAMES.index(name)], abs=1e-6)
        # the filter's output really left the constraints: the projection had work to do
        assert infeasible_before > n // 2
