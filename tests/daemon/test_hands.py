"""Two hands in one daemon: config, the wire (``pose/<hand>``, ``hands``), two simulated gloves
on two ptys, a two-handed observation stream, identity tracking and control routing.

Real parts: simulated gloves speaking their wire protocol through pseudo-terminals, ZeroMQ
sockets on random loopback ports (linger 0), the real pipelines.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq

from vhand_live import wire
from vhand_live.cli import build_parser
from vhand_live.commands.serve import config_from_args
from vhand_live.commands.status import format_status
from vhand_live.daemon import ControlClient, Daemon, DaemonConfig
from vhand_live.daemon.config import config_from_mapping, with_overrides
from vhand_live.daemon.hands import ObservationRouter
from vhand_live.daemon.pipeline import Pipeline
from vhand_live.daemon.status import DaemonStats
from vhand_live.db import GestureDB
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose, kinematics_for
from vhand_live.model.skeleton import HAND_SIZE_PRESETS
from vhand_live.rate_limited_log import RateLimitedLog

ANY = "tcp://127.0.0.1:*"


def base_config(tmp_path: Path) -> DaemonConfig:
    cfg = DaemonConfig()
    return replace(
        cfg,
        source=replace(cfg.source, spec="none", sim_rate_hz=200.0, stale_after_s=0.3),
        endpoints=replace(cfg.endpoints, pub=ANY, observe=ANY, control=ANY),
        twin=replace(cfg.twin, enabled=False),
        smoothing=replace(cfg.smoothing, enabled=False),
        database=replace(cfg.database, path=str(tmp_path / "vhand.sqlite")),
    )


def two_hands(tmp_path: Path, right: str, left: str) -> DaemonConfig:
    """``vhand serve --source right=RIGHT --source left=LEFT`` on top of the test config."""
    argv = ["serve", "--source", f"right={right}", "--source", f"left={left}"]
    args = build_parser().parse_args(argv)
    cfg: DaemonConfig = config_from_args(args, base=base_config(tmp_path))
    return cfg


class Listener:
    """A subscriber to ``pose`` (both hands, by prefix) and ``hands``, collecting on a thread."""

    def __init__(self, ctx: zmq.Context[zmq.Socket[bytes]], endpoint: str) -> None:
        self.sub = ctx.socket(zmq.SUB)
        self.sub.setsockopt(zmq.LINGER, 0)
        self.sub.setsockopt(zmq.RCVHWM, 100_000)
        self.sub.setsockopt(zmq.SUBSCRIBE, wire.POSE_TOPIC)
        self.sub.setsockopt(zmq.SUBSCRIBE, wire.HANDS_TOPIC)
        self.sub.connect(endpoint)
        self.poses: dict[str, list[tuple[bytes, wire.PoseMessage]]] = {"right": [], "left": []}
        self.hands: list[wire.HandsMessage] = []
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.sub.poll(20):
                continue
            frames = self.sub.recv_multipart()
            with self.lock:
                if frames[0] == wire.HANDS_TOPIC:
                    self.hands.append(wire.decode_hands(frames))
                else:
                    msg = wire.decode_pose(frames)
                    self.poses[msg.pose.hand].append((frames[0], msg))

    def wait(self, hand: str, pred: Any, timeout_s: float = 20.0) -> wire.PoseMessage:
        deadline = time.monotonic() + timeout_s
        seen = 0
        while time.monotonic() < deadline:
            with self.lock:
                new = self.poses[hand][seen:]
                seen += len(new)
            for _, msg in new:
                if pred(msg):
                    return msg
            time.sleep(0.02)
        raise TimeoutError(f"no matching {hand} pose")

    def count(self, hand: str) -> int:
        with self.lock:
            return len(self.poses[hand])

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sub.close(linger=0)


@pytest.fixture
def ctx() -> Iterator[zmq.Context[zmq.Socket[bytes]]]:
    c: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    yield c
    c.destroy(linger=0)


@contextlib.contextmanager
def serving(
    cfg: DaemonConfig, ctx: zmq.Context[zmq.Socket[bytes]], **kwargs: Any
) -> Iterator[tuple[Daemon, Listener, ControlClient]]:
    daemon = Daemon(cfg, **kwargs).start()
    watchdog = threading.Thread(target=daemon.run, daemon=True)
    watchdog.start()
    listener = Listener(ctx, daemon.endpoints["pub"])
    control = ControlClient(daemon.endpoints["control"], context=ctx, timeout_s=60.0)
    try:
        yield daemon, listener, control
    finally:
        daemon.stop_requested.set()
        watchdog.join(timeout=5)
        control.close()
        listener.close()
        daemon.close()


# ------------------------------------------------------------------------------------ config
def test_named_sources_make_one_channel_per_hand_and_a_bare_source_stays_one_hand(
    tmp_path: Path,
) -> None:
    cfg = two_hands(tmp_path, "sim:lucidgloves", "observation")
    hands = cfg.hand_configs()
    assert list(hands) == ["right", "left"]
    assert hands["right"].source.spec == "sim:lucidgloves" and hands["right"].source.hand == "right"
    assert hands["left"].source.spec == "observation" and hands["left"].source.hand == "left"
    # what [source] says besides the spec is each hand's default
    assert hands["left"].source.sim_rate_hz == 200.0
    one = with_overrides(base_config(tmp_path), source="sim:lucidgloves")
    assert list(one.hand_configs()) == ["right"] and one.hand_configs()["right"] is one
    with pytest.raises(ConfigError, match="names its hand"):
        with_overrides(base_config(tmp_path), source=["right=manual", "manual"])
    with pytest.raises(ConfigError, match="given twice"):
        with_overrides(base_config(tmp_path), source=["left=manual", "left=none"])


def test_hand_tables_carry_their_own_source_size_smoothing_and_constraints() -> None:
    cfg = config_from_mapping(
        {
            "source": {"stale_after_s": 0.7},
            "smoothing": {"min_cutoff_hz": 2.0},
            "hands": {
                "right": {"spec": "sim:lucidgloves", "size": "female-p50"},
                "left": {
                    "spec": "observation",
                    "smoothing": {"beta": 0.5},
                    "constraints": {"enabled": False},
                },
            },
        }
    )
    right, left = cfg.hand_configs()["right"], cfg.hand_configs()["left"]
    assert right.model.size == "female-p50" and left.model.size == "male-p50"
    assert right.source.stale_after_s == left.source.stale_after_s == 0.7
    assert left.smoothing.beta == 0.5 and left.smoothing.min_cutoff_hz == 2.0
    assert right.smoothing.beta == DaemonConfig().smoothing.beta
    assert right.constraints.enabled and not left.constraints.enabled
    with pytest.raises(ConfigError, match=r"hands\.middle"):
        config_from_mapping({"hands": {"middle": {"spec": "none"}}})
    with pytest.raises(ConfigError, match=r"hands\.left: model\.size"):
        config_from_mapping({"hands": {"left": {"size": "giant"}}})
    with pytest.raises(ConfigError, match=r"hands.right.sim_rate"):
        config_from_mapping({"hands": {"right": {"sim_rate": 3}}})


# ------------------------------------------------------------------------------------ wire
def _pose_payload(hand: str, seq: int, stamp: float) -> bytes:
    pose = HandPose.rest(hand=hand)  # type: ignore[arg-type]
    return wire.encode_pose(pose, seq=seq, stamp=stamp, source="test")[1]


def test_hands_message_round_trips_and_checks_each_pose() -> None:
    payload = wire.hands_payload(7, 12.5, {"right": _pose_payload("right", 3, 12.5), "left": None})
    msg = wire.decode_hands([wire.HANDS_TOPIC, payload])
    assert (msg.seq, msg.stamp) == (7, 12.5)
    assert msg.right is not None and msg.right.seq == 3 and msg.right.pose.hand == "right"
    assert msg.left is None and msg.pose("left") is None
    both = wire.decode_hands(
        wire.hands_payload(
            8,
            13.0,
            {"right": _pose_payload("right", 4, 12.9), "left": _pose_payload("left", 9, 13.0)},
        )
    )
    assert both.left is not None and both.left.seq == 9 and both.left.stamp == 13.0
    # a right slot holding a left pose, a bad pose inside, a wrong schema: refused
    with pytest.raises(wire.WireError, match="right: holds a pose of the left hand"):
        wire.decode_hands(wire.hands_payload(1, 0.0, {"right": _pose_payload("left", 1, 0.0)}))
    with pytest.raises(wire.WireError, match="left: schema"):
        wire.decode_hands(wire.hands_payload(1, 0.0, {"left": wire.pack({"schema": "x"})}))
    with pytest.raises(wire.WireError, match=r"vhand\.hands/1"):
        wire.decode_hands(wire.pack({"schema": wire.POSE_SCHEMA}))


def test_decode_pose_accepts_the_per_hand_topics_only() -> None:
    payload = _pose_payload("left", 1, 0.0)
    assert wire.decode_pose([b"pose/left", payload]).pose.hand == "left"
    assert wire.decode_pose([b"pose", payload]).seq == 1
    with pytest.raises(wire.WireError, match="topic"):
        wire.decode_pose([b"pose/middle", payload])


# ------------------------------------------------------------------------------------ gloves
def test_two_gloves_on_two_ptys_one_unplugged_while_the_other_streams_without_a_gap(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, "sim:lucidgloves", "sim:lucidgloves")
    with serving(cfg, ctx) as (daemon, listener, control):
        right_src, left_src = daemon.channels["right"].source, daemon.channels["left"].source
        assert right_src is not None and left_src is not None and right_src is not left_src
        assert right_src.url != left_src.url  # type: ignore[attr-defined]
        listener.wait("right", lambda m: m.seq > 20)
        first_left = listener.wait("left", lambda m: m.seq > 20)
        assert first_left.pose.hand == "left"
        status = control.request("status")
        assert status["hands"]["right"]["source"]["state"] == "connected"
        assert status["hands"]["left"]["source"]["state"] == "connected"
        start = listener.count("right")
        left_src.sim.inject("unplug")  # type: ignore[attr-defined]
        stale = listener.wait("left", lambda m: m.stale)
        deadline = time.monotonic() + 10
        while control.request("status")["hands"]["left"]["source"]["state"] != "disconnected":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        during = listener.count("right")
        left_src.sim.inject("replug")  # type: ignore[attr-defined]
        fresh = listener.wait("left", lambda m: not m.stale and m.seq > stale.seq)
        listener.wait("right", lambda m: m.seq > 0)  # keeps streaming after the replug
        time.sleep(0.2)
        # what the listener got first, then the counts: every pose it holds was published
        # before the status was asked for (the other order races the still-streaming glove)
        with listener.lock:
            right = list(listener.poses["right"])
            left = list(listener.poses["left"])
            hands = list(listener.hands)
        status = control.request("status")
    # the right glove streamed all along: every seq from before the unplug on, no gap
    seqs = [m.seq for _, m in right[start:]]
    assert len(seqs) > during - start > 10
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert not any(m.stale for _, m in right)
    assert {topic for topic, _ in right} == {b"pose/right"}
    assert {topic for topic, _ in left} == {b"pose/left"}
    assert fresh.seq > stale.seq
    assert status["hands"]["left"]["source"]["state"] == "connected"
    assert status["hands"]["left"]["source"]["device"]["reconnects"] >= 1
    # each hand counts its own poses and latency
    for hand in ("right", "left"):
        hand_stats = status["hands"][hand]["stats"]
        assert hand_stats["published"] >= len([1 for _, m in (right if hand == "right" else left)])
        assert hand_stats["latency_ms"]["n"] > 0
    # the top level counts both hands (and the unused stream): their sum, read a moment later
    assert status["stats"]["published"] >= sum(
        status["hands"][hand]["stats"]["published"] for hand in ("right", "left")
    )
    assert status["stats"]["hands"] == ["right", "left"]
    # one hands message per published pose, each with the latest of both hands
    assert [h.seq for h in hands] == list(range(hands[0].seq, hands[0].seq + len(hands)))
    late = [h for h in hands if h.right is not None and h.left is not None]
    assert late and all(h.right.pose.hand == "right" for h in late)  # type: ignore[union-attr]
    assert any(h.left.stale for h in late)  # type: ignore[union-attr]
    for h in late:
        newest = h.right if h.stamp == h.right.stamp else h.left  # type: ignore[union-attr]
        assert newest is not None and newest.stamp == h.stamp


# ------------------------------------------------------------------------------------ control
def test_hand_specific_commands_take_hand_and_refuse_to_guess_with_two_running(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, "manual", "manual")
    with serving(cfg, ctx) as (daemon, listener, control):
        for cmd, fields in (
            ("set_pose", {"angles_deg": {"index_pip_flex": 30.0}}),
            ("set_source", {"source": "none"}),
            ("play", {"name": "asl-words/green"}),
            ("haptics", {"force_feedback": [0, 0, 0, 0, 0]}),
        ):
            reply = control.request(cmd, **fields)
            assert not reply["ok"] and "give hand = 'right' or 'left'" in reply["error"], reply
        reply = control.request("set_pose", hand="middle", angles_deg={"index_pip_flex": 30.0})
        assert not reply["ok"] and "hand must be 'right' or 'left'" in reply["error"]
        reply = control.request("set_pose", hand="left", angles_deg={"index_pip_flex": 40.0})
        assert reply["ok"], reply
        held = reply["angles_deg"]["index_pip_flex"]  # as the constraints projected it
        assert abs(held - 40.0) < 10
        msg = listener.wait("left", lambda m: m.seq >= reply["seq"])
        assert msg.pose.hand == "left" and abs(msg.pose.angle("index_pip_flex")[0] - held) < 1e-6
        right = daemon.channels["right"].pipeline.latest()
        assert right is not None and abs(right.pose.angle("index_pip_flex")[0] - held) > 5
        reply = control.request("set_source", source="none", hand="right")
        assert reply["ok"] and reply["hand"] == "right"
        status = control.request("status")
        assert status["hands"]["right"]["source"]["name"] == "none"
        assert status["hands"]["left"]["source"]["name"] == "manual"
        text = format_status(status)  # what `vhand status` prints: a line per hand
        assert "source      right none" in text and "source      left  manual" in text
        assert "rates       left  input" in text
        reply = control.request("snapshot", group="g", name="left", hand="left")
        assert reply["ok"], reply
        assert abs(reply["angles_deg"]["index_pip_flex"] - held) < 1e-6


def test_a_snapshot_without_hand_stores_both_running_hands_as_one_two_hand_gesture(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, "manual", "manual")
    with serving(cfg, ctx) as (daemon, listener, control):
        held = {}
        for hand, flex in (("right", 20.0), ("left", 60.0)):
            reply = control.request("set_pose", hand=hand, angles_deg={"index_pip_flex": flex})
            assert reply["ok"], reply
            held[hand] = reply["angles_deg"]["index_pip_flex"]
            listener.wait(hand, lambda m, seq=reply["seq"]: m.seq >= seq)
        reply = control.request("snapshot", group="mine", name="pair")
        assert reply["ok"], reply
        assert "note" not in reply  # both hands at one size: the gesture keeps it whole
        assert reply["hand"] is None and reply["hands"] == ["right", "left"]
        assert set(reply["seq"]) == {"right", "left"}
        gesture = daemon.db.get_gesture("mine/pair")
        assert gesture.hands == ("right", "left")
        for hand in ("right", "left"):
            stored = gesture.poses[hand]
            assert stored.hand == hand
            assert abs(stored.angle("index_pip_flex")[0] - held[hand]) < 1e-6
            assert reply["angles_deg"][hand]["index_pip_flex"] == pytest.approx(held[hand])
        # the same name again needs overwrite; one hand alone is still a one-hand gesture
        again = control.request("snapshot", group="mine", name="pair")
        assert not again["ok"] and "already exists" in again["error"]
        reply = control.request("snapshot", group="mine", name="lefty", hand="left")
        assert reply["ok"] and reply["hand"] == "left", reply
        assert daemon.db.get_gesture("mine/lefty").hands == ("left",)


def _sized(folder: Path, tables: dict[str, Any]) -> DaemonConfig:
    """The TOML tables given, on random ports with no twin and a database in ``folder``."""
    return config_from_mapping(
        {
            "endpoints": {"pub": ANY, "observe": ANY, "control": ANY},
            "twin": {"enabled": False},
            "smoothing": {"enabled": False},
            "database": {"path": str(folder / "vhand.sqlite")},
            **tables,
        }
    )


def test_a_snapshot_stores_the_hand_size_the_daemon_runs_each_hand_at(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    """``[model] size`` / ``[hands.X] size`` go into the stored gesture (it used to store the
    default size, male-p50, whatever the hand ran at); a two-hand gesture keeps each hand's own
    size (it used to keep the right hand's for both), and the reply gives both."""
    (tmp_path / "one").mkdir()
    one = _sized(tmp_path / "one", {"model": {"size": "female-p5"}, "source": {"spec": "manual"}})
    with serving(one, ctx) as (_, listener, control):
        listener.wait("right", lambda m: True)
        reply = control.request("snapshot", group="mine", name="small")
        assert reply["ok"] and "note" not in reply, reply
    hands = {"right": {"spec": "manual", "size": "male-p95"}}
    hands["left"] = {"spec": "manual", "size": "female-p50"}
    (tmp_path / "two").mkdir()
    two = _sized(tmp_path / "two", {"hands": hands})
    with serving(two, ctx) as (_, listener, control):
        for hand in ("right", "left"):
            listener.wait(hand, lambda m: True)
        pair = control.request("snapshot", group="mine", name="pair")
        assert pair["ok"] and "note" not in pair, pair
        assert pair["hand_sizes"] == {
            hand: {"length_mm": size.length_mm, "breadth_mm": size.breadth_mm}
            for hand, size in (
                ("right", HAND_SIZE_PRESETS["male-p95"]),
                ("left", HAND_SIZE_PRESETS["female-p50"]),
            )
        }
        for hand in ("right", "left"):
            reply = control.request("snapshot", group="mine", name=hand, hand=hand)
            assert reply["ok"] and "note" not in reply and "hand_sizes" not in reply, reply
    # read back from the SQLite files, by a store of their own
    with GestureDB.open(tmp_path / "one" / "vhand.sqlite") as db:
        assert db.get_gesture("mine/small").hand_size == HAND_SIZE_PRESETS["female-p5"]
    with GestureDB.open(tmp_path / "two" / "vhand.sqlite") as db:
        assert db.get_gesture("mine/pair").hand_sizes == {
            "right": HAND_SIZE_PRESETS["male-p95"],
            "left": HAND_SIZE_PRESETS["female-p50"],
        }
        assert db.get_gesture("mine/pair").hand_size == HAND_SIZE_PRESETS["male-p95"]
        assert db.get_gesture("mine/right").hand_size == HAND_SIZE_PRESETS["male-p95"]
        assert db.get_gesture("mine/left").hand_size == HAND_SIZE_PRESETS["female-p50"]


def test_a_two_hand_snapshot_refuses_while_one_hand_has_published_nothing(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, "manual", "none")
    with serving(cfg, ctx) as (daemon, listener, control):
        listener.wait("right", lambda m: True)
        reply = control.request("snapshot", group="mine", name="half")
        assert not reply["ok"]
        assert reply["error"] == (
            "no pose of the left hand has been published yet; nothing to snapshot of both "
            "hands (hand = 'right' stores the right hand alone)"
        )
        assert not daemon.db.has_gesture("mine/half")  # refused: nothing stored
        reply = control.request("snapshot", group="mine", name="half", hand="right")
        assert reply["ok"], reply
        assert daemon.db.get_gesture("mine/half").hands == ("right",)


def test_one_hand_status_keeps_its_fields_and_adds_hands(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = with_overrides(base_config(tmp_path), source="manual")
    with serving(cfg, ctx) as (_, listener, control):
        reply = control.request("set_pose", angles_deg={"index_pip_flex": 20.0})
        assert reply["ok"], reply
        listener.wait("right", lambda m: abs(m.pose.angle("index_pip_flex")[0] - 20.0) < 1)
        status = control.request("status")
        assert status["hand"] == "right" and status["source"]["name"] == "manual"
        assert list(status["hands"]) == ["right"]
        assert status["hands"]["right"]["seq"] == status["seq"]
        with listener.lock:
            assert {topic for topic, _ in listener.poses["right"]} == {b"pose/right"}
            assert listener.hands and all(h.left is None for h in listener.hands)


# ------------------------------------------------------------------------------------ vision
def test_one_observation_stream_feeds_both_hands_and_drops_an_unobserved_hand(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, "observation", "observation")
    with serving(cfg, ctx) as (daemon, listener, control):
        assert daemon.channels["right"].source is daemon.channels["left"].source
        obs = ctx.socket(zmq.PUB)
        obs.setsockopt(zmq.LINGER, 0)
        obs.connect(daemon.endpoints["observe"])
        seq = iter(range(1_000_000))

        def send(hand: str, flex: float) -> None:
            obs.send_multipart(
                wire.encode_observation(
                    seq=next(seq),
                    stamp=time.time(),
                    hand=hand,
                    angles_deg={"index_pip_flex": flex},
                )
            )

        def both() -> None:
            send("right", 10.0)
            send("left", 40.0)

        deadline = time.monotonic() + 20
        while listener.count("left") == 0 or listener.count("right") == 0:
            assert time.monotonic() < deadline
            both()
            time.sleep(0.05)
        right = listener.wait("right", lambda m: m.seq > 0)
        left = listener.wait("left", lambda m: m.seq > 0)
        # each hand got its own messages (the constraints may move an angle a few degrees)
        assert abs(right.pose.angle("index_pip_flex")[0] - 10.0) < 6
        assert abs(left.pose.angle("index_pip_flex")[0] - 40.0) < 12
        # the left hand leaves the stream: its messages are dropped and counted
        assert control.request("set_source", source="none", hand="left")["ok"]
        before = control.request("status")["stats"]["dropped"].get("wrong_hand", 0)
        for _ in range(5):
            send("left", 44.0)
        deadline = time.monotonic() + 10
        while control.request("status")["stats"]["dropped"].get("wrong_hand", 0) < before + 5:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        status = control.request("status")
        assert status["hands"]["right"]["source"]["name"] == "observation"
        assert status["hands"]["right"]["source"]["state"] == "connected"
        # a hand that no longer runs is nil in the hands messages that follow
        with listener.lock:
            seen = len(listener.hands)
        deadline = time.monotonic() + 10
        while True:
            send("right", 12.0)
            with listener.lock:
                later = listener.hands[seen:]
            if later:
                break
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert later[-1].left is None and later[-1].right is not None
        # and joins it again: the stream it shares with the right hand, not a second socket
        assert control.request("set_source", source="observation", hand="left")["ok"]
        assert daemon.channels["right"].source is daemon.channels["left"].source
        obs.close(linger=0)


def _hand_keypoints(hand: str, x_m: float, flex: float) -> np.ndarray:
    pose = HandPose.rest(hand=hand)  # type: ignore[arg-type]
    angles = pose.angles_deg.copy()
    angles[0, 5:] += flex  # a pose of its own, so the shapes differ a little
    pose = pose.replace(angles_deg=angles, root_position_m=np.array([x_m, 0.0, 0.0]))
    return np.asarray(kinematics_for().keypoints(pose)[0])


def test_identity_tracking_keeps_each_hand_on_its_side_when_the_labels_swap() -> None:
    cfg = DaemonConfig()
    stats, rlog = DaemonStats(), RateLimitedLog(logging.getLogger("test"), 5.0)
    pipelines = {
        hand: Pipeline(
            replace(cfg, source=replace(cfg.source, hand=hand)),
            None,
            stats,
            rlog,
        )
        for hand in ("right", "left")
    }
    router = ObservationRouter(stats, rlog, track=True)
    for pipeline in pipelines.values():
        router.add(pipeline)
    right_kp, left_kp = _hand_keypoints("right", 0.2, 5.0), _hand_keypoints("left", -0.2, 15.0)
    t0 = 1000.0
    for frame in range(12):
        # frames 6.. arrive with the detector's labels swapped (mirrored input)
        swapped = frame >= 6
        stamp = t0 + frame / 30
        for claimed, keypoints in (("right", right_kp), ("left", left_kp)):
            label = ("left" if claimed == "right" else "right") if swapped else claimed
            obs = wire.Observation(seq=frame, stamp=stamp, hand=label, keypoints_m=keypoints)  # type: ignore[arg-type]
            assert router.submit_observation(obs, stamp)
        for hand, x_m in (("right", 0.2), ("left", -0.2)):
            latest = pipelines[hand].latest()
            assert latest is not None and latest.pose.hand == hand
            assert abs(latest.pose.root_position_m[0, 0] - x_m) < 0.05, (frame, hand)
    assert router.reassigned == 12
    # without tracking the labels decide: the swapped frames move each hand to the other side
    untracked = ObservationRouter(stats, rlog, track=False)
    for pipeline in pipelines.values():
        untracked.add(pipeline)
    obs = wire.Observation(seq=99, stamp=t0 + 1, hand="left", keypoints_m=right_kp)
    assert untracked.submit_observation(obs, t0 + 1)
    latest = pipelines["left"].latest()
    assert latest is not None and latest.pose.root_position_m[0, 0] > 0.1


# ------------------------------------------------------------------------------------ playback
BOOK = "asl-two-handed/book"


def _same_instant_pairs(listener: Listener) -> list[tuple[wire.PoseMessage, wire.PoseMessage]]:
    """The (right, left) pose messages published with one stamp, in order."""
    with listener.lock:
        left_by_stamp = {m.stamp: m for _, m in listener.poses["left"]}
        return [
            (m, left_by_stamp[m.stamp])
            for _, m in listener.poses["right"]
            if m.stamp in left_by_stamp
        ]


def test_play_of_a_two_handed_animation_drives_both_hands_from_one_clock(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, "none", "none")
    cfg = replace(
        cfg,
        hands={
            h: replace(s, source=replace(s.source, playback_fps=20.0)) for h, s in cfg.hands.items()
        },
    )
    with serving(cfg, ctx) as (daemon, listener, control):
        reply = control.request("play", name=BOOK, loop=False)
        assert reply["ok"], reply
        assert reply["hands"] == ["right", "left"] and reply["hand"] is None
        frames = reply["frames"]
        listener.wait("left", lambda m: True)
        deadline = time.monotonic() + 20
        while len(_same_instant_pairs(listener)) < frames and time.monotonic() < deadline:
            time.sleep(0.05)
        pairs = _same_instant_pairs(listener)
        # every frame of the animation reached both hands with one stamp, and nothing else did
        assert len(pairs) == frames == listener.count("right") == listener.count("left")
        source = daemon.channels["right"].source
        assert source is daemon.channels["left"].source
        status = control.request("status")
        assert status["hands"]["left"]["source"]["name"] == f"playback:{BOOK}"
        assert status["hands"]["right"]["source"]["hands"] == ["right", "left"]
        # the frames are the animation's, each hand its own side: at the keyframes, the keyframe
        anim = daemon.db.get_animation(BOOK)
        times, expected = anim.sample_hands(fps=20.0)
        engine = daemon.channels["right"].pipeline.engine
        assert engine is not None
        for i, (right, left) in enumerate(pairs):
            for side, msg in (("right", right), ("left", left)):
                want = expected[side][i]
                assert msg.pose.hand == side
                np.testing.assert_allclose(
                    msg.pose.angles_deg, engine.project(want).pose.angles_deg, atol=1e-6
                )
                np.testing.assert_allclose(
                    msg.pose.root_position_m, want.root_position_m, atol=1e-9
                )
        for key in anim.keyframes:
            i = int(np.argmin(np.abs(times - key.start_s)))
            assert abs(times[i] - key.start_s) < 1e-9
            for side, msg in zip(("right", "left"), pairs[i], strict=True):
                np.testing.assert_allclose(
                    msg.pose.root_position_m, key.poses[side].root_position_m, atol=1e-9
                )
                np.testing.assert_allclose(
                    msg.pose.root_quaternion_wxyz, key.poses[side].root_quaternion_wxyz, atol=1e-9
                )
        # the hands are apart (BOOK holds them palm to palm, each at its own side of x = 0)
        assert pairs[0][0].pose.root_position_m[0, 0] < 0 < pairs[0][1].pose.root_position_m[0, 0]
        # a hands message carries both poses of one instant
        with listener.lock:
            together = [
                h
                for h in listener.hands
                if h.right is not None and h.left is not None and h.right.stamp == h.left.stamp
            ]
        assert len(together) >= frames - 1


def test_a_hand_leaving_a_two_handed_playback_leaves_the_other_playing(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = two_hands(tmp_path, f"playback:{BOOK}", f"playback:{BOOK}")
    with serving(cfg, ctx) as (daemon, listener, control):
        # both hands name the same two-handed playback: one source, one clock
        source = daemon.channels["right"].source
        assert source is not None and source is daemon.channels["left"].source
        listener.wait("left", lambda m: m.seq > 5)
        reply = control.request("set_pose", hand="left", angles_deg={"index_pip_flex": 40.0})
        assert reply["ok"], reply
        assert daemon.channels["left"].source is not source
        seen = listener.count("right")
        listener.wait("right", lambda m: m.seq > seen + 10)
        left = listener.wait("left", lambda m: m.source == "manual")
        assert left.pose.hand == "left"
        # one hand played alone: its own side of the pair
        reply = control.request("play", name=BOOK, hand="left", loop=False)
        assert reply["ok"] and reply["hands"] == ["left"], reply
        # a one-hand animation without hand, with two running: still refused
        reply = control.request("play", name="asl-words/green")
        assert not reply["ok"] and "give hand" in reply["error"]


def test_a_bare_playback_source_of_a_two_handed_sign_runs_both_hands(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    cfg = with_overrides(base_config(tmp_path), source=f"playback:{BOOK}")
    with serving(cfg, ctx) as (daemon, listener, _control):
        assert list(daemon.channels) == ["right", "left"]
        assert daemon.channels["right"].source is daemon.channels["left"].source
        listener.wait("right", lambda m: True)
        listener.wait("left", lambda m: True)
        deadline = time.monotonic() + 20
        while not _same_instant_pairs(listener) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _same_instant_pairs(listener)


# ------------------------------------------------------------------------------------ takes
def test_a_take_with_two_hands_running_captures_both_and_reloads_from_the_database(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    from vhand_live.db import GestureDB

    cfg = two_hands(tmp_path, "sim:lucidgloves", "none")
    with serving(cfg, ctx) as (_daemon, listener, control):
        listener.wait("right", lambda m: m.seq > 5)
        # a take of the hands that run: the right glove streams, the left plays a gesture
        reply = control.request("play", name="asl-letters/B", hand="left")
        assert reply["ok"], reply
        listener.wait("left", lambda m: m.seq > 2)
        reply = control.request("take_start", group="takes", name="pair", tolerance_deg=0.5)
        assert reply["ok"] and reply["hands"] == ["right", "left"] and reply["hand"] is None
        listener.wait("left", lambda m: m.seq > 20)
        start = listener.count("right")
        listener.wait("right", lambda m: m.seq > start + 150)
        status = control.request("status")
        assert status["take"]["hands"] == ["right", "left"] and status["take"]["frames"] > 150
        assert "take        takes/pair (right and left hands): " in format_status(status)
        reply = control.request("take_stop")
        assert reply["ok"], reply
        assert reply["hands"] == ["right", "left"]
        assert reply["frames"]["right"] > 100 and reply["frames"]["left"] > 10
        with listener.lock:
            published = {h: [m for _, m in listener.poses[h]] for h in ("right", "left")}
    with GestureDB.open(str(tmp_path / "vhand.sqlite"), seed=False) as db:
        take = db.get_animation("takes/pair")
    assert take.kind == "take" and take.hands == ("right", "left")
    assert take.source == "right=sim:lucidgloves, left=playback:asl-letters/B"
    assert len(take.keyframes) == reply["keyframes"] >= 2
    left_held = published["left"][-1].pose.angles_deg[0]
    right_angles = np.concatenate([m.pose.angles_deg for m in published["right"]])
    for key in take.keyframes:
        assert key.pair_pose is not None
        # the left hand held one gesture: every keyframe holds it
        np.testing.assert_allclose(key.poses["left"].angles_deg[0], left_held, atol=1e-6)
        # each right keyframe is one of the glove's published poses or between two of them:
        # within the tolerance of the published stream's range at each angle
        right = key.poses["right"].angles_deg[0]
        assert np.all(right >= right_angles.min(axis=0) - 0.5)
        assert np.all(right <= right_angles.max(axis=0) + 0.5)
    # the right hand moved during the take, and its keyframes follow the motion
    spread = np.ptp([k.poses["right"].angles_deg[0] for k in take.keyframes], axis=0)
    assert spread.max() > 10


def _take(daemon: Daemon, control: ControlClient, name: str, hand: str | None = None) -> Any:
    """A take of ``hand`` (none: every hand that runs) over a few frames of each."""
    reply = control.request("take_start", group="takes", name=name, hand=hand)
    assert reply["ok"], reply
    _captured(daemon, 5)
    return control.request("take_stop")


def _captured(daemon: Daemon, frames: int, timeout_s: float = 20.0) -> None:
    """Wait until the running take holds ``frames`` frames of each of its hands."""
    deadline = time.monotonic() + timeout_s
    take = daemon.take
    assert take is not None
    while min(len(t.stamps) for t in take.tracks.values()) < frames:
        assert time.monotonic() < deadline, "the take captured too few frames"
        time.sleep(0.02)


def test_a_take_stores_the_hand_size_the_daemon_runs_each_hand_at(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    """``[model] size`` / ``[hands.X] size`` go into the stored take (it used to store the
    default size, male-p50, whatever the hand ran at), also for a take saved at shutdown; a
    two-hand take keeps each hand's own size (it used to keep the right hand's for both)."""
    (tmp_path / "one").mkdir()
    glove = {"spec": "sim:lucidgloves", "sim_rate_hz": 200.0}
    one = _sized(tmp_path / "one", {"model": {"size": "female-p5"}, "source": glove})
    with serving(one, ctx) as (daemon, _, control):
        reply = _take(daemon, control, "small")
        assert reply["ok"] and "note" not in reply, reply
    hands = {"right": {**glove, "size": "male-p95"}, "left": {**glove, "size": "female-p50"}}
    (tmp_path / "two").mkdir()
    two = _sized(tmp_path / "two", {"hands": hands})
    with serving(two, ctx) as (daemon, _, control):
        pair = _take(daemon, control, "pair")
        assert pair["ok"] and pair["hands"] == ["right", "left"] and "note" not in pair, pair
        assert pair["hand_sizes"]["left"]["length_mm"] == HAND_SIZE_PRESETS["female-p50"].length_mm
        assert pair["hand_sizes"]["right"]["length_mm"] == HAND_SIZE_PRESETS["male-p95"].length_mm
        for hand in ("right", "left"):
            reply = _take(daemon, control, hand, hand=hand)
            assert reply["ok"] and reply["hands"] == [hand] and "note" not in reply, reply
        # a take still running at shutdown is saved by the daemon's close
        reply = control.request("take_start", group="takes", name="at-close", hand="left")
        assert reply["ok"], reply
        _captured(daemon, 5)
    # read back from the SQLite files, by a store of their own
    with GestureDB.open(tmp_path / "one" / "vhand.sqlite") as db:
        assert db.get_animation("takes/small").hand_size == HAND_SIZE_PRESETS["female-p5"]
    with GestureDB.open(tmp_path / "two" / "vhand.sqlite") as db:
        assert db.get_animation("takes/pair").hands == ("right", "left")
        assert db.get_animation("takes/pair").hand_sizes == {
            "right": HAND_SIZE_PRESETS["male-p95"],
            "left": HAND_SIZE_PRESETS["female-p50"],
        }
        assert db.get_animation("takes/right").hand_size == HAND_SIZE_PRESETS["male-p95"]
        assert db.get_animation("takes/left").hand_size == HAND_SIZE_PRESETS["female-p50"]
        assert db.get_animation("takes/at-close").hand_size == HAND_SIZE_PRESETS["female-p50"]


def test_play_and_playback_sources_take_names_as_the_command_line_does(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    """``play`` and ``playback:`` names match case-insensitively and a typo gets a suggestion,
    as the README promises for names (``asl-letters/a`` is ``asl-letters/A``)."""
    cfg = two_hands(tmp_path, "manual", "manual")
    with serving(cfg, ctx) as (_, _listener, control):
        reply = control.request("play", name="ASL-two-handed/BOOK")
        assert reply["ok"], reply
        assert reply["hands"] == ["right", "left"] and reply["hand"] is None  # both, one clock
        assert reply["source"] == "playback:asl-two-handed/book"
        reply = control.request("play", name="asl-letters/a", hand="left")
        assert reply["ok"] and reply["source"] == "playback:asl-letters/A", reply
        reply = control.request("play", name="asl-leters/B", hand="left")
        assert not reply["ok"] and "did you mean 'asl-letters/B'" in reply["error"], reply
        reply = control.request("play", name="nope", hand="left")
        assert not reply["ok"] and reply["error"].startswith("playback: expected GROUP/NAME")
        reply = control.request("set_source", source="playback:basic/FIST", hand="right")
        assert reply["ok"], reply
        status = control.request("status")["hands"]
        assert status["left"]["source"]["name"] == "playback:asl-letters/A"
        assert status["right"]["source"]["name"] == "playback:basic/fist"
