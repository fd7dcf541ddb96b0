"""Bridges, each checked with its library's own receiving side over real sockets and files.

The daemon's side is a real ZeroMQ XPUB socket speaking ``vhand.pose/1`` (an XPUB sees the
bridge's subscription arrive, so no pose is sent before the bridge can receive it); one test
runs a real ``vhand serve`` with a simulated glove and a ``vhand bridge osc`` process whose
receiver goes away mid-stream.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq

from tests.endpoints import free_port
from tests.processes import spawn
from vhand_live import wire
from vhand_live.bridges import BridgeCounters, bridge_class, pose_channels, run_bridge
from vhand_live.bridges.base import NUM_CHANNELS, Bridge
from vhand_live.client import ControlClient, PoseStream
from vhand_live.errors import ConfigError
from vhand_live.model.dofs import DOF_NAMES, NUM_DOFS
from vhand_live.model.pose import HandPose

RATE_HZ = 100.0  # the daemon's usual publishing rate


def make_pose(seq: int, hand: str = "right") -> tuple[HandPose, np.ndarray]:
    """A pose whose every value depends on ``seq``, so a mix-up or a reorder shows."""
    rng = np.random.default_rng(seq)
    pose = HandPose(
        rng.uniform(-20.0, 60.0, (1, NUM_DOFS)),
        rng.uniform(-0.3, 0.3, (1, 3)),
        np.array([[np.cos(seq / 10), 0.0, np.sin(seq / 10), 0.0]]),
        hand,  # type: ignore[arg-type]
    )
    return pose, rng.uniform(-0.2, 0.2, (21, 3))


class PoseSource:
    """The daemon's side of the stream: an XPUB on a free loopback port."""

    def __init__(self) -> None:
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.XPUB)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.endpoint = f"tcp://127.0.0.1:{free_port()}"
        self.sock.bind(self.endpoint)

    def wait_for_subscriber(self, timeout_s: float = 10.0) -> None:
        assert self.sock.poll(int(timeout_s * 1000)), "the bridge never subscribed"
        assert self.sock.recv().startswith(b"\x01pose")

    def send(
        self, seq: int, hand: str = "right", stamp: float | None = None, *, per_hand: bool = False
    ) -> dict[str, Any]:
        """One pose on topic ``pose`` (a one-hand sender), or ``pose/<hand>`` as the daemon
        publishes each hand (``per_hand``)."""
        pose, keypoints = make_pose(seq, hand)
        stamp = time.time() if stamp is None else stamp
        topic, payload = wire.encode_pose(
            pose, seq=seq, stamp=stamp, source="test", keypoints_m=keypoints
        )
        if per_hand:
            topic = wire.HAND_POSE_TOPICS[pose.hand]
        self.sock.send_multipart([topic, payload])
        return {"pose": pose, "keypoints": keypoints, "stamp": stamp}

    def stream(self, seqs: range, hand: str = "right") -> list[dict[str, Any]]:
        sent = []
        next_at = time.monotonic()
        for seq in seqs:
            sent.append(self.send(seq, hand))
            next_at += 1.0 / RATE_HZ
            time.sleep(max(0.0, next_at - time.monotonic()))
        return sent

    def close(self) -> None:
        self.sock.close(0)
        self.ctx.term()


@pytest.fixture
def source() -> Iterator[PoseSource]:
    src = PoseSource()
    yield src
    src.close()


@contextlib.contextmanager
def running(bridge: Bridge, source: PoseSource) -> Iterator[Callable[[], BridgeCounters]]:
    """The bridge fed in a thread; yields a function that stops it and returns its counters."""
    stop = threading.Event()
    result: list[BridgeCounters] = []
    thread = threading.Thread(
        target=lambda: result.append(run_bridge(bridge, source.endpoint, stop=stop)), daemon=True
    )
    thread.start()
    source.wait_for_subscriber()

    def finish() -> BridgeCounters:
        stop.set()
        thread.join(10)
        assert not thread.is_alive()
        return result[0]

    try:
        yield finish
    finally:
        stop.set()
        thread.join(10)


def test_channel_row_is_angles_keypoints_position_quaternion() -> None:
    pose, keypoints = make_pose(3)
    msg = wire.decode_pose(
        wire.encode_pose(pose, seq=3, stamp=1.0, source="s", keypoints_m=keypoints)
    )
    row = pose_channels(msg)
    assert row.shape == (NUM_CHANNELS,) == (94,)
    np.testing.assert_array_equal(row[:24], pose.angles_deg[0])
    np.testing.assert_array_equal(row[24:87], keypoints.reshape(-1))
    np.testing.assert_array_equal(row[87:90], pose.root_position_m[0])
    np.testing.assert_array_equal(row[90:], pose.root_quaternion_wxyz[0])
    bare = wire.decode_pose(wire.encode_pose(pose, seq=3, stamp=1.0, source="s"))
    assert np.isnan(pose_channels(bare)[24:87]).all()


def test_unknown_bridge_and_missing_options_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown bridge 'vrpn'; choose one of lsl, mcap"):
        bridge_class("vrpn")
    with pytest.raises(ConfigError, match="HOST:PORT"):
        bridge_class("osc")("localhost")
    with pytest.raises(ConfigError, match=r"1\.\.65535"):
        bridge_class("osc")("127.0.0.1:70000")
    existing = tmp_path / "x.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(ConfigError, match="exists; pass --force"):
        bridge_class("mcap")(existing)
    assert existing.read_bytes() == b"keep me"
    with pytest.raises(ConfigError, match="exactly one of"):
        bridge_class("rerun")(out=tmp_path / "a.rrd", spawn=True)
    with pytest.raises(ConfigError, match="--rate"):
        bridge_class("lsl")(nominal_rate_hz=float("nan"))


def test_osc_receiver_gets_every_pose_in_order_with_its_values(source: PoseSource) -> None:
    from pythonosc.dispatcher import Dispatcher
    from pythonosc.osc_server import ThreadingOSCUDPServer

    received: list[tuple[str, tuple[Any, ...]]] = []
    dispatcher = Dispatcher()
    dispatcher.map("/vhand/*", lambda address, *args: received.append((address, args)))
    server = ThreadingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    port = server.server_address[1]
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        bridge = bridge_class("osc")(f"127.0.0.1:{port}")
        with running(bridge, source) as finish:
            sent = source.stream(range(100, 160))
            deadline = time.monotonic() + 5
            while len(received) < 5 * len(sent) and time.monotonic() < deadline:
                time.sleep(0.02)
            counters = finish()
    finally:
        server.shutdown()
        server.server_close()
    assert counters.received == counters.sent == len(sent) and counters.seq_gaps == 0
    by_address: dict[str, list[tuple[Any, ...]]] = {}
    for address, args in received:
        by_address.setdefault(address, []).append(args)
    assert sorted(by_address) == [
        f"/vhand/right/{k}" for k in sorted(("angles", "keypoints", "root", "seq", "stamp"))
    ]
    assert [args[0] for args in by_address["/vhand/right/seq"]] == list(range(100, 160))
    for args, expected in zip(by_address["/vhand/right/angles"], sent, strict=True):
        np.testing.assert_allclose(args, expected["pose"].angles_deg[0], rtol=1e-6, atol=1e-5)
    for args, expected in zip(by_address["/vhand/right/keypoints"], sent, strict=True):
        np.testing.assert_allclose(args, expected["keypoints"].reshape(-1), atol=1e-7)
    for args, expected in zip(by_address["/vhand/right/root"], sent, strict=True):
        pose = expected["pose"]
        want = np.concatenate([pose.root_position_m[0], pose.root_quaternion_wxyz[0]])
        np.testing.assert_allclose(args, want, atol=1e-6)
    assert [a[0] for a in by_address["/vhand/right/stamp"]] == [s["stamp"] for s in sent]


def test_lsl_inlet_resolves_each_hand_by_name_with_values_and_lsl_timestamps(
    source: PoseSource,
) -> None:
    import pylsl

    bridge = bridge_class("lsl")(nominal_rate_hz=RATE_HZ, source_prefix=f"test-{free_port()}")
    with running(bridge, source) as finish:
        source.send(0, "right")
        source.send(0, "left")
        streams = {
            hand: pylsl.resolve_bypred(
                f"name='vhand-{hand}' and source_id='{bridge.source_prefix}-{hand}'", timeout=10
            )
            for hand in ("right", "left")
        }
        assert all(len(found) == 1 for found in streams.values()), streams
        inlet = pylsl.StreamInlet(streams["right"][0])
        inlet.open_stream(timeout=10)
        age_s = 0.25
        sent = []
        for seq in range(1, 41):
            sent.append(source.send(seq, "right", stamp=time.time() - age_s))
            time.sleep(1.0 / RATE_HZ)
        samples: list[list[float]] = []
        stamps: list[float] = []
        deadline = time.monotonic() + 10
        while len(samples) < len(sent) and time.monotonic() < deadline:
            chunk, chunk_stamps = inlet.pull_chunk(timeout=0.5)
            samples += chunk
            stamps += chunk_stamps
        lsl_minus_unix = pylsl.local_clock() - time.time()
        info = inlet.info()
        finish()
    assert info.type() == "Mocap" and info.channel_count() == 94
    assert info.nominal_srate() == RATE_HZ
    first = info.desc().child("channels").child("channel")
    assert (first.child_value("label"), first.child_value("unit")) == ("thumb_cmc_flex", "degrees")
    assert len(samples) == len(sent)
    for values, expected in zip(samples, sent, strict=True):
        np.testing.assert_allclose(
            values[:24], expected["pose"].angles_deg[0], rtol=1e-6, atol=1e-4
        )
        np.testing.assert_allclose(values[24:87], expected["keypoints"].reshape(-1), atol=1e-6)
    # each sample carries its pose's source stamp (Unix time) mapped onto LSL's clock
    assert all(later > earlier for earlier, later in itertools.pairwise(stamps))
    for lsl_stamp, expected in zip(stamps, sent, strict=True):
        assert lsl_stamp - expected["stamp"] == pytest.approx(lsl_minus_unix, abs=0.005)


def test_mcap_log_reads_back_in_order_with_foxglove_schemas(
    source: PoseSource, tmp_path: Path
) -> None:
    from mcap.reader import make_reader

    out = tmp_path / "live.mcap"
    with running(bridge_class("mcap")(out), source) as finish:
        sent = source.stream(range(50))
        time.sleep(0.3)
        counters = finish()
    assert counters.sent == len(sent)
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, "the file was not finished"
        messages = [
            (schema, channel, message) for schema, channel, message in reader.iter_messages()
        ]
    topics = [channel.topic for _, channel, _ in messages]
    assert topics == ["/vhand/right/pose", "/vhand/right/scene", "/tf"] * len(sent)
    assert {channel.topic: schema.name for schema, channel, _ in messages} == {
        "/vhand/right/pose": "vhand.pose/1",
        "/vhand/right/scene": "foxglove.SceneUpdate",
        "/tf": "foxglove.FrameTransform",
    }
    poses = [json.loads(m.data) for _, c, m in messages if c.topic.endswith("/pose")]
    assert [p["seq"] for p in poses] == list(range(50))
    for body, expected in zip(poses, sent, strict=True):
        assert list(body["angles_deg"]) == list(DOF_NAMES)
        np.testing.assert_array_equal(
            list(body["angles_deg"].values()), expected["pose"].angles_deg[0]
        )
    scene = json.loads(next(m.data for _, c, m in messages if c.topic.endswith("/scene")))
    entity = scene["entities"][0]
    assert len(entity["spheres"]) == 21 and len(entity["lines"][0]["points"]) == 40
    assert entity["spheres"][5]["pose"]["position"]["x"] == sent[0]["keypoints"][5, 0]
    tf = json.loads(next(m.data for _, c, m in messages if c.topic == "/tf"))
    assert tf["rotation"]["w"] == sent[0]["pose"].root_quaternion_wxyz[0, 0]


def test_bridges_carry_both_hands_of_a_two_hand_daemon_apart(
    source: PoseSource, tmp_path: Path
) -> None:
    """Both hands interleaved on ``pose/right`` and ``pose/left`` (each with its own ``seq``):
    the MCAP log holds each hand on its own channels, every pose in order, and the bridge counts
    no gap although the two hands' seqs interleave."""
    from mcap.reader import make_reader

    out = tmp_path / "pair.mcap"
    sent: dict[str, list[dict[str, Any]]] = {"right": [], "left": []}
    with running(bridge_class("mcap")(out), source) as finish:
        for seq in range(40):
            for hand, offset in (("right", 0), ("left", 1000)):
                sent[hand].append(source.send(offset + seq, hand, per_hand=True))
            time.sleep(1.0 / RATE_HZ)
        time.sleep(0.3)
        counters = finish()
    assert counters.received == counters.sent == 80 and counters.seq_gaps == 0
    with out.open("rb") as f:
        messages = [(c.topic, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages()]
    for hand, offset in (("right", 0), ("left", 1000)):
        poses = [body for topic, body in messages if topic == f"/vhand/{hand}/pose"]
        assert [p["seq"] for p in poses] == [offset + i for i in range(40)]
        assert {p["hand"] for p in poses} == {hand}
        for body, expected in zip(poses, sent[hand], strict=True):
            np.testing.assert_array_equal(
                list(body["angles_deg"].values()), expected["pose"].angles_deg[0]
            )
        scenes = [body for topic, body in messages if topic == f"/vhand/{hand}/scene"]
        assert len(scenes) == 40 and scenes[0]["entities"][0]["id"] == f"vhand-{hand}"
    frames = {body["child_frame_id"] for topic, body in messages if topic == "/tf"}
    assert frames == {"right_wrist", "left_wrist"}


def test_rerun_recording_holds_keypoints_and_angles_per_seq(
    source: PoseSource, tmp_path: Path
) -> None:
    from rerun.chunk import RrdReader

    out = tmp_path / "live.rrd"
    with running(bridge_class("rerun")(out=out), source) as finish:
        sent = source.stream(range(10, 30))
        time.sleep(0.3)
        finish()
    keypoints: dict[int, Any] = {}
    angles: dict[int, Any] = {}
    for chunk in RrdReader(out).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if str(chunk.entity_path) == "/hands/right/keypoints":
            for seq, pts in zip(
                batch.column("seq").to_pylist(),
                batch.column("Points3D:positions").to_pylist(),
                strict=True,
            ):
                keypoints[seq] = pts
        if str(chunk.entity_path) == "/hands/right/angles_deg":
            for seq, values in zip(
                batch.column("seq").to_pylist(),
                batch.column("Scalars:scalars").to_pylist(),
                strict=True,
            ):
                angles[seq] = values
    assert sorted(keypoints) == sorted(angles) == list(range(10, 30))
    for seq, expected in zip(range(10, 30), sent, strict=True):
        np.testing.assert_allclose(keypoints[seq], expected["keypoints"], atol=1e-6)
        np.testing.assert_allclose(angles[seq], expected["pose"].angles_deg[0], rtol=1e-12)


def test_osc_receiver_going_away_disturbs_neither_the_bridge_nor_the_daemon(tmp_path: Path) -> None:
    """A real daemon with a simulated glove, a real `vhand bridge osc` process; the OSC
    receiver closes mid-stream: the daemon's own subscriber sees no gap and the bridge goes on."""
    pub = f"tcp://127.0.0.1:{free_port()}"
    control = f"tcp://127.0.0.1:{free_port()}"
    observe = f"tcp://127.0.0.1:{free_port()}"
    osc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    osc.bind(("127.0.0.1", 0))
    osc.settimeout(90)  # the bridge process imports and connects on a loaded machine
    osc_port = osc.getsockname()[1]
    base = [sys.executable, "-m", "vhand_live.cli"]
    daemon = spawn(
        [*base, "serve", "--source", "sim:lucidgloves", "--no-render", "--pub", pub,
         "--control", control, "--observe", observe, "--db", str(tmp_path / "g.db")],
        logs=tmp_path, name="serve",
    )  # fmt: skip
    client = ControlClient(control, timeout_s=1.0)
    deadline = time.monotonic() + 90  # a cold numba cache compiles first
    while time.monotonic() < deadline:
        assert daemon.poll() is None, daemon.tail()
        with contextlib.suppress(TimeoutError):
            if client.request("status")["ok"]:
                break
    client.close()
    bridge = spawn(
        [*base, "bridge", "osc", "--pub", pub, "--target", f"127.0.0.1:{osc_port}"],
        logs=tmp_path, name="bridge",
    )  # fmt: skip
    poses = PoseStream(pub)
    try:
        assert osc.recv(65536).startswith(b"#bundle"), "the bridge sent nothing"
        osc.close()  # the receiver disappears: datagrams now hit a closed port
        seqs = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            msg = poses.receive(1.0)
            if msg is not None:
                seqs.append(msg.seq)
        assert len(seqs) > 100, "the daemon stopped publishing"
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "the daemon's stream has a gap"
        assert bridge.poll() is None, "the bridge died when its receiver went away"
    finally:
        poses.close()
        for proc in (bridge, daemon):
            proc.terminate()
        bridge_err = bridge.finish(timeout=20)[1]
        daemon.finish(timeout=30)
    counters = json.loads(bridge_err.strip().splitlines()[-1].split("stopped; ", 1)[1])
    assert (
        counters["received"] > 100
        and counters["sent"] + counters["send_errors"] == counters["received"]
    )
