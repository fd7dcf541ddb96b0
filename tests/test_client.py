"""The daemon's one client (:mod:`vhand_live.client`) and the one rate-limited logger, over real
ZeroMQ sockets on random loopback ports (linger 0)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator

import pytest
import zmq

from vhand_live.client import ControlClient, HandsStream, ObservationSender, PoseStream
from vhand_live.errors import ConfigError, DeviceTimeout, ProtocolError
from vhand_live.model import HandPose
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.wire import (
    HAND_POSE_TOPICS,
    HANDS_TOPIC,
    decode_observation,
    decode_request,
    encode_observation,
    encode_pose,
    encode_reply,
    hands_payload,
)


@pytest.fixture
def context() -> Iterator[zmq.Context]:
    ctx: zmq.Context = zmq.Context()
    yield ctx
    ctx.destroy(linger=0)


def bound(context: zmq.Context, kind: int) -> tuple[zmq.Socket, str]:
    """A socket of the daemon's side, bound to a free loopback port, and its endpoint."""
    sock = context.socket(kind)
    sock.setsockopt(zmq.LINGER, 0)
    if kind == zmq.XPUB:
        sock.setsockopt(zmq.XPUB_VERBOSE, 1)  # every client's subscription, even a repeated one
    port = sock.bind_to_random_port("tcp://127.0.0.1")
    return sock, f"tcp://127.0.0.1:{port}"


@pytest.fixture
def publisher(context: zmq.Context) -> Iterator[tuple[zmq.Socket, str]]:
    """The daemon's side of the pose stream: an XPUB, so a test sees the subscription arrive."""
    pub, endpoint = bound(context, zmq.XPUB)
    yield pub, endpoint
    pub.close(0)


def subscribed(pub: zmq.Socket) -> bytes:
    assert pub.poll(5000), "the client never subscribed"
    return bytes(pub.recv())


def pose_of(hand: str, flex_deg: float) -> HandPose:
    return HandPose.from_angles({"index_pip_flex": flex_deg}, hand=hand)  # type: ignore[arg-type]


def on_topic(topic: bytes, pose: HandPose, seq: int, stamp: float) -> list[bytes]:
    return [topic, encode_pose(pose, seq=seq, stamp=stamp, source="t")[1]]


# ---------------------------------------------------------------------------------- observations
def test_observation_sender_reaches_a_bound_sub_socket_after_its_subscription(
    context: zmq.Context,
) -> None:
    sub, endpoint = bound(context, zmq.SUB)
    sub.setsockopt(zmq.SUBSCRIBE, b"observation")
    received: list[list[bytes]] = []

    def daemon_loop() -> None:
        if sub.poll(10_000):
            received.append(sub.recv_multipart())

    thread = threading.Thread(target=daemon_loop)
    thread.start()
    with ObservationSender(endpoint, context=context) as sender:
        assert sender.wait_for_subscriber(5.0)
        angles = {"index_pip_flex": 30.0}
        assert sender.send(encode_observation(seq=1, stamp=2.0, hand="left", angles_deg=angles))
        thread.join(10.0)
    sub.close(0)
    assert received and received[0][0] == b"observation"
    obs = decode_observation(received[0])
    assert (obs.seq, obs.hand) == (1, "left") and sender.sent == 1


def test_observation_sender_without_a_subscriber_times_out_and_never_blocks(
    context: zmq.Context,
) -> None:
    with ObservationSender("tcp://127.0.0.1:1", context=context) as sender:
        assert not sender.wait_for_subscriber(0.2)
        sender.send([b"observation", b"x"])  # no peer: dropped, never blocks


@pytest.mark.parametrize(
    "make",
    [
        lambda: ObservationSender("localhost:5556"),
        lambda: PoseStream("localhost:5557"),
        lambda: HandsStream("tcp://no such host:5557"),
        lambda: ControlClient("5558"),
    ],
    ids=["sender", "pose stream", "hands stream", "control"],
)
def test_a_bad_endpoint_is_a_config_error_that_shows_the_expected_form(make) -> None:
    with pytest.raises(ConfigError, match="tcp://HOST:PORT"):
        make()


# ---------------------------------------------------------------------------------- pose stream
def test_pose_stream_skips_bad_messages_and_older_stamps(
    context: zmq.Context, publisher: tuple[zmq.Socket, str]
) -> None:
    pub, endpoint = publisher
    with PoseStream(endpoint, context=context) as stream:
        assert subscribed(pub) == b"\x01pose"
        pose = HandPose.from_angles({"index_pip_flex": 45})
        pub.send_multipart([b"pose", b"\xc1not msgpack"])
        pub.send_multipart(encode_pose(pose, seq=1, stamp=10.0, source="t"))
        pub.send_multipart(encode_pose(pose, seq=2, stamp=11.0, source="t"))
        msg = stream.wait_for_stamp(11.0, 5.0)
        assert msg is not None and msg.seq == 2
        assert msg.pose.angle("index_pip_flex")[0] == 45.0
        assert stream.dropped == {"malformed": 1} and stream.received == 2
        assert stream.receive(0.05) is None


def test_a_one_hand_stream_follows_its_hand_among_both_interleaved(
    context: zmq.Context, publisher: tuple[zmq.Socket, str]
) -> None:
    """Per-hand topics and a one-hand sender's bare ``pose`` topic: a left stream hands out the
    left poses only, in order; a stream of both hands hands out everything as sent."""
    pub, endpoint = publisher
    left = PoseStream(endpoint, hand="left", context=context)
    both = PoseStream(endpoint, context=context)
    try:
        subscribed(pub), subscribed(pub)
        sent = [
            on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 10.0), 1, 1.0),
            on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 20.0), 1, 1.0),
            on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 11.0), 2, 2.0),
            on_topic(b"pose", pose_of("left", 21.0), 2, 2.0),
            on_topic(b"pose", pose_of("right", 12.0), 3, 3.0),
        ]
        for frames in sent:
            pub.send_multipart(frames)
        got = [left.receive(5.0), left.receive(5.0)]
        assert [(m.pose.hand, m.seq) for m in got if m is not None] == [("left", 1), ("left", 2)]
        assert got[1] is not None and got[1].pose.angle("index_pip_flex")[0] == 21.0
        assert left.receive(0.2) is None and left.other_hand == 3
        everything = [both.receive(5.0) for _ in sent]
        assert [(m.pose.hand, m.seq) for m in everything if m is not None] == [
            ("right", 1),
            ("left", 1),
            ("right", 2),
            ("left", 2),
            ("right", 3),
        ]
        # the right hand's next pose, skipping the left one in between (a vision bridge
        # waiting for the hand it sent)
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 22.0), 3, 9.0))
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 13.0), 4, 9.0))
        msg = both.wait_for_stamp(9.0, 5.0, hand="right")
        assert msg is not None and (msg.pose.hand, msg.seq) == ("right", 4)
        # the left pose it read on the way is held, not lost: it comes out next
        held = both.receive(0.0)
        assert held is not None and (held.pose.hand, held.seq) == ("left", 3)
        assert both.receive(0.2) is None
    finally:
        left.close()
        both.close()


def test_asking_a_two_hand_stream_for_one_hand_holds_the_other_hands_newest_pose(
    context: zmq.Context, publisher: tuple[zmq.Socket, str]
) -> None:
    """``receive_hand`` reads past the other hand's poses; it keeps the newest of them (the
    older ones it counts in ``held_replaced``) for the next call that asks for that hand."""
    pub, endpoint = publisher
    with PoseStream(endpoint, context=context) as stream:
        subscribed(pub)
        for seq in (1, 2, 3):
            pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", seq), seq, seq))
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 50), 1, 4.0))
        right = stream.receive_hand(5.0, "right")
        assert right is not None and (right.pose.hand, right.seq) == ("right", 1)
        assert stream.held_replaced == 2 and stream.wait(0.0)
        left = stream.receive_hand(0.0, "left")  # held: no waiting
        assert left is not None and (left.pose.hand, left.seq) == ("left", 3)
        assert left.pose.angle("index_pip_flex")[0] == 3.0
        assert stream.receive_hand(0.2, "left") is None and not stream.wait(0.0)
        # a held pose also leads what drain and newest return
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 4), 4, 5.0))
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 51), 2, 5.0))
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 5), 5, 6.0))
        assert stream.receive_hand(5.0, "right") is not None
        deadline = time.monotonic() + 5.0
        drained: list = []
        while len(drained) < 2 and time.monotonic() < deadline:
            stream.wait(0.1)
            drained += stream.drain()
        assert [(m.pose.hand, m.seq) for m in drained] == [("left", 4), ("left", 5)]
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 6), 6, 7.0))
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 52), 3, 7.0))
        assert stream.receive_hand(5.0, "right") is not None
        assert {h: m.seq for h, m in stream.newest().items()} == {"left": 6}
        assert stream.received == 9 and stream.held_replaced == 2  # every one sent


def test_newest_keeps_the_latest_pose_of_each_hand(
    context: zmq.Context, publisher: tuple[zmq.Socket, str]
) -> None:
    pub, endpoint = publisher
    with PoseStream(endpoint, context=context) as stream:
        subscribed(pub)
        for seq in range(1, 6):
            pub.send_multipart(
                on_topic(HAND_POSE_TOPICS["right"], pose_of("right", seq), seq, float(seq))
            )
            if seq <= 3:
                pub.send_multipart(
                    on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 40 + seq), seq, float(seq))
                )
        deadline = time.monotonic() + 5.0
        newest: dict = {}
        while (newest.get("right") is None or newest["right"].seq < 5) and (
            time.monotonic() < deadline
        ):
            stream.wait(0.1)
            newest.update(stream.newest())
        assert newest["right"].seq == 5 and newest["left"].seq == 3
        assert newest["left"].pose.angle("index_pip_flex")[0] == 43.0
        assert stream.newest() == {}  # nothing new arrived


def test_collect_reads_now_and_newest_decodes_only_the_latest_of_each_hand(
    context: zmq.Context, publisher: tuple[zmq.Socket, str]
) -> None:
    """``collect`` empties the socket without decoding (a renderer calls it often); ``newest``
    then decodes one message per topic; receive/drain still see what collect kept."""
    pub, endpoint = publisher
    with PoseStream(endpoint, context=context) as stream:
        subscribed(pub)
        sent = 0
        for seq in range(1, 8):
            pub.send_multipart(
                on_topic(HAND_POSE_TOPICS["right"], pose_of("right", seq), seq, float(seq))
            )
            sent += 1
        pub.send_multipart([HAND_POSE_TOPICS["left"], b"\x01\x02", b"extra"])  # malformed
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 40), 1, 1.0))
        deadline = time.monotonic() + 5.0
        read = 0
        while read < sent + 2 and time.monotonic() < deadline:
            stream._readable(0.1)
            read += stream.collect()
        assert read == sent + 2
        assert stream.received == 0  # nothing decoded yet
        assert stream.skipped == sent - 1  # the right hand's older poses
        assert stream.dropped  # the malformed one is counted when read
        newest = stream.newest()
        assert {h: m.seq for h, m in newest.items()} == {"right": 7, "left": 1}
        assert stream.received == 2  # one decode per topic
        assert stream.newest() == {}
        # what collect keeps is not lost to the other ways of reading
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 8), 8, 8.0))
        deadline = time.monotonic() + 5.0
        while not stream.collect() and time.monotonic() < deadline:
            stream._readable(0.1)
        got = stream.receive(0.0)
        assert got is not None and got.seq == 8
        # and a held pose (another hand read past by receive_hand) stays ahead of collected ones
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 41), 2, 9.0))
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["right"], pose_of("right", 9), 9, 9.0))
        right = stream.receive_hand(5.0, "right")
        assert right is not None and right.seq == 9  # the left pose is held
        pub.send_multipart(on_topic(HAND_POSE_TOPICS["left"], pose_of("left", 42), 3, 10.0))
        deadline = time.monotonic() + 5.0
        while not stream.collect() and time.monotonic() < deadline:
            stream._readable(0.1)
        assert stream.wait(0.0)
        drained = stream.drain()
        # the held pose was replaced by the newer collected one of the same hand
        assert [(m.pose.hand, m.seq) for m in drained] == [("left", 3)]
        assert stream.held_replaced == 1


def test_hands_stream_gives_both_hands_of_one_instant(
    context: zmq.Context, publisher: tuple[zmq.Socket, str]
) -> None:
    pub, endpoint = publisher
    with HandsStream(endpoint, context=context) as stream:
        assert subscribed(pub) == b"\x01hands"
        right = encode_pose(pose_of("right", 5.0), seq=7, stamp=3.0, source="t")[1]
        pub.send_multipart([HANDS_TOPIC, b"\x80"])  # an empty map: no schema
        pub.send_multipart([HANDS_TOPIC, hands_payload(1, 3.0, {"right": right, "left": None})])
        msg = stream.receive(5.0)
        assert msg is not None and msg.left is None and msg.right is not None
        assert (msg.seq, msg.right.seq) == (1, 7) and stream.dropped == {"schema": 1}


# ---------------------------------------------------------------------------------- control
def test_control_client_times_out_rebuilds_its_socket_and_raises_refusals(
    context: zmq.Context,
) -> None:
    rep, endpoint = bound(context, zmq.REP)
    with ControlClient(endpoint, timeout_s=0.2, context=context) as client:
        with pytest.raises(DeviceTimeout, match="no reply"):
            client.request("status")  # nobody answers
        assert rep.poll(5000)
        rep.recv()  # the request of the abandoned socket
        rep.send(encode_reply(True))  # goes nowhere: that socket is gone

        def answer(ok: bool) -> None:
            assert rep.poll(5000)
            cmd, fields = decode_request(rep.recv())
            rep.send(encode_reply(ok, None if ok else f"no {fields['name']}", echo=cmd))

        client.timeout_ms = 5000
        thread = threading.Thread(target=lambda: (answer(True), answer(False)))
        thread.start()
        assert client.command("play", name="a/b")["echo"] == "play"
        with pytest.raises(ProtocolError, match="daemon refused play: no x/y"):
            client.command("play", name="x/y")
        thread.join(5)
    rep.close(0)


# ---------------------------------------------------------------------------------- the logger
def test_rate_limited_log_reports_each_kind_once_per_period_with_the_count_skipped(
    caplog: pytest.LogCaptureFixture,
) -> None:
    logger = logging.getLogger("vhand_live.test_rate_limited_log")
    rlog = RateLimitedLog(logger, period_s=3600.0)  # nothing repeats within the test
    with caplog.at_level(logging.WARNING, logger=logger.name):
        assert rlog.warning("decode", "bad frame %d", 1)
        assert not rlog.warning("decode", "bad frame %d", 2)
        assert not rlog.warning("decode", "bad frame %d", 3)
        assert rlog.warning("link", "lost")  # another kind has its own period
    assert [r.getMessage() for r in caplog.records] == ["decode: bad frame 1", "link: lost"]
    assert rlog.skipped("decode") == 2 and rlog.skipped("link") == 0
    rlog.period_s = 0.0  # the period has passed: the next report says what was held back
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger=logger.name):
        assert rlog.warning("decode", "bad frame %d", 4)
    assert caplog.records[0].getMessage() == (
        "decode: bad frame 4 (2 more of this kind since the last report)"
    )
    assert rlog.skipped("decode") == 0
    always = RateLimitedLog(logger, period_s=0.0)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger=logger.name):
        assert always.warning("decode", "one") and always.warning("decode", "two")
    assert [r.getMessage() for r in caplog.records] == ["decode: one", "decode: two"]
