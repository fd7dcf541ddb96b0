"""The twin with two hands: a real ZeroMQ publisher sends each hand on its own topic
(``pose/right``, ``pose/left``), the twin process's loop pieces drain, draw and record both."""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import zmq

from vhand_live import wire
from vhand_live.daemon.config import TwinConfig
from vhand_live.daemon.twin import _TwinProcess
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose
from vhand_live.recorder import validate_recording
from vhand_live.render.placement import NATURAL_HALF_SPAN_M
from vhand_live.render.renderer import LEFT_LABEL_OFFSET

SIZE = (120, 90)


@pytest.fixture
def twin_and_pub():
    ctx = zmq.Context()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    parent, child = multiprocessing.Pipe()
    # what the daemon hands its twin process: the whole [twin] section
    cfg = asdict(TwinConfig(size=SIZE, cameras=(0,), fps=20.0, headless=True))
    twin = _TwinProcess(cfg, f"tcp://127.0.0.1:{port}", "male-p50", True, child)
    twin.open_renderer()
    try:
        yield twin, pub
    finally:
        twin.renderer.close()
        twin.stream.close()
        twin.ctx.term()
        pub.close()
        ctx.term()
        parent.close()
        child.close()


def publish_until_heard(twin: _TwinProcess, pub: zmq.Socket, frames: list[list[bytes]]) -> None:
    """Send until the twin's SUB shows every hand sent (a new SUB misses the first sends)."""
    sides = {wire.decode_pose(f[1] if f[0] != b"pose" else f).pose.hand for f in frames}
    deadline = time.monotonic() + 20
    while not sides <= set(twin.shown):
        assert time.monotonic() < deadline, "the twin never heard both hands"
        for f in frames:
            pub.send_multipart(f)
        time.sleep(0.05)
        twin.drain()


def hand_frames(topic: bytes, pose: HandPose, seq: int) -> list[bytes]:
    payload = wire.encode_pose(pose, seq=seq, stamp=float(seq), source="test")[1]
    return [topic, payload]


def test_one_pose_call_draws_one_hand_as_before(twin_and_pub) -> None:
    twin, pub = twin_and_pub
    publish_until_heard(
        twin, pub, [wire.encode_pose(HandPose.rest(), seq=1, stamp=1.0, source="t")]
    )
    pose = twin.drawable()
    assert isinstance(pose, HandPose) and pose.hand == "right"
    np.testing.assert_allclose(pose.root_position_m, 0.0)  # one hand is not moved
    mask = twin.renderer.render(pose, twin.rig, cameras=[0], outputs=("mask",))[0].mask
    assert 0 < mask.max() <= 17


def test_two_hand_channels_are_drawn_and_recorded_together(twin_and_pub, tmp_path: Path) -> None:
    twin, pub = twin_and_pub
    right = HandPose.from_angles({"index_mcp_flex": 45.0}, hand="right")
    left = HandPose.from_angles({"middle_pip_flex": 70.0}, hand="left")
    publish_until_heard(
        twin, pub, [hand_frames(b"pose/right", right, 7), hand_frames(b"pose/left", left, 9)]
    )
    pair = twin.drawable()
    assert set(pair) == {"right", "left"}
    assert pair["right"].root_position_m[0, 0] == pytest.approx(-NATURAL_HALF_SPAN_M)
    assert pair["left"].root_position_m[0, 0] == pytest.approx(NATURAL_HALF_SPAN_M)
    twin.draw()
    assert twin.frames == 1
    mask = twin.renderer.render(pair, twin.rig, cameras=[0], outputs=("mask",))[0].mask
    assert (mask[(mask > 0)] <= 17).any() and (mask > LEFT_LABEL_OFFSET + 1).any()
    # the map call replaces one side and keeps the other
    twin.show({"left": HandPose.rest(hand="left")})
    assert twin.drawable()["left"].angles_deg.max() == 0.0
    assert twin.drawable()["right"].angles_deg.max() == 45.0
    with pytest.raises(ConfigError, match="right"):
        twin.show({"right": HandPose.rest(hand="left")})
    twin.record_start(str(tmp_path / "pair"), [0], list(SIZE), 50.0, 2, "live", False, masks=True)
    deadline = time.monotonic() + 30
    while twin.recording["recorder"].stats.submitted < 2:
        assert time.monotonic() < deadline
        twin.record_tick(time.monotonic())
        time.sleep(0.03)
    twin.record_stop()
    rec = validate_recording(tmp_path / "pair")
    assert rec.hands == ["right", "left"]
    frame = rec.frames[0]
    assert set(frame["poses"]) == {"right", "left"}
    # each field per hand from that hand's newest message (the left was set without one)
    assert frame["seq"] == {"right": 7} and frame["stamp"] == {"right": 7.0}


def test_daemon_with_two_hand_channels_records_both_through_the_twin(tmp_path: Path) -> None:
    """``vhand serve --source right=... --source left=...`` with the twin: a recording started
    while both hands stream is a two-hand recording, each hand at its ``[hands.X] size``."""
    from dataclasses import replace

    from tests.daemon.test_hands import serving, two_hands
    from vhand_live.model.kinematics import kinematics_for

    cfg = two_hands(tmp_path, "playback:asl-letters/A", "playback:asl-letters/B")
    left = cfg.hands["left"]
    cfg = replace(
        cfg,
        twin=replace(cfg.twin, enabled=True, headless=True, size=(96, 72), fps=20.0),
        recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(96, 72), fps=10.0),
        hands={**cfg.hands, "left": replace(left, model=replace(left.model, size="female-p5"))},
    )
    ctx = zmq.Context()
    try:
        with serving(cfg, ctx) as (daemon, listener, control):
            listener.wait("right", lambda m: True)
            listener.wait("left", lambda m: True)
            deadline = time.monotonic() + 60
            while daemon.status()["twin"].get("hands") != ["right", "left"]:
                assert time.monotonic() < deadline, daemon.status()["twin"].get("hands")
                time.sleep(0.1)
            start = control.request("record_start", name="pair", cameras=[0, 3], max_frames=3)
            assert start["ok"], start
            while (daemon.status()["twin"].get("recording") or {}).get("submitted", 0) < 3:
                assert time.monotonic() < deadline, daemon.status()["twin"]
                time.sleep(0.05)
            assert control.request("record_stop")["ok"]
    finally:
        ctx.term()
    rec = validate_recording(tmp_path / "rec" / "pair")
    assert rec.hands == ["right", "left"]
    assert all(set(f["poses"]) == {"right", "left"} for f in rec.frames)
    assert set(rec.frames[-1]["seq"]) == {"right", "left"}
    sizes = {"right": "male-p50", "left": "female-p5"}
    assert rec.manifest["hand_size"]["left"] == {"length_mm": 165.0, "breadth_mm": 72.0}
    text = rec.frame_text(rec.frames[-1])
    for side, size in sizes.items():
        pose = HandPose.from_dict(rec.frames[-1]["poses"][side])
        np.testing.assert_allclose(
            text["keypoints_m"][side], kinematics_for(size).keypoints(pose)[0], atol=1e-6
        )
