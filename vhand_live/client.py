"""The one client of the daemon: its pose stream, its observation input and its control endpoint.

Everything that talks to a running ``vhand serve`` goes through this module: the GUI's attached
mode, ``vhand vision`` and its closed-loop check, the twin process, the bridges, ``vhand ctl``
and ``vhand status``, and the tests. It owns the sockets' options, the endpoint errors, the
per-kind drop counters and their rate-limited log. (The latency benches keep a bare SUB: they
stamp a message's arrival before decoding it.)

- :class:`PoseStream` subscribes to the corrected ``vhand.pose/1`` stream. The daemon publishes
  each hand on topic ``pose/right`` or ``pose/left``; a stream follows one hand (``hand=``) or
  both, interleaved as published (the ``pose`` prefix). A one-hand sender that publishes on the
  bare ``pose`` topic is followed by its messages' own ``hand`` field.
- :class:`HandsStream` subscribes to ``hands``: the latest pose of both hands at one instant
  (``vhand.hands/1``).
- :class:`ObservationSender` publishes ``vhand.observation/1`` frames to the daemon's
  observation endpoint (an XPUB, so it can wait for the daemon's subscription instead of
  losing the first frames to ZeroMQ's slow-joiner drop).
- :class:`ControlClient` sends control requests (REQ) with a timeout; a timed-out REQ socket
  cannot send again, so it is rebuilt (the reconnect).

The daemon binds all three endpoints (``tcp://127.0.0.1:5557`` poses, ``:5556`` observations,
``:5558`` control); clients connect, so they may start before or after it.
"""

from __future__ import annotations

import argparse
import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, Generic, TypedDict, TypeVar

import zmq

from vhand_live.errors import ConfigError, DeviceTimeout, ProtocolError
from vhand_live.model.pose import HANDS, Hand, check_hand
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.wire import (
    DEFAULT_CONTROL,
    DEFAULT_OBSERVE,
    DEFAULT_PUB,
    HAND_POSE_TOPICS,
    HANDS_TOPIC,
    OBSERVATION_TOPIC,
    POSE_TOPIC,
    HandsMessage,
    PoseMessage,
    WireError,
    decode_hands,
    decode_pose,
    decode_reply,
    encode_request,
)

if TYPE_CHECKING:
    from typing_extensions import Unpack

log = logging.getLogger(__name__)

Context = zmq.Context[zmq.Socket[bytes]]
Frames = list[bytes]
M = TypeVar("M")

# Frames queued for a slow daemon: a few seconds at camera rate; older ones are dropped by ZeroMQ
# (a twin should show the newest hand, not catch up on a backlog).
OBSERVATION_SEND_HWM = 100
# closing an observation sender gives queued frames this long to reach the daemon (the last
# frames of a short input would be lost otherwise)
OBSERVATION_CLOSE_LINGER_MS = 500
DROP_LOG_PERIOD_S = 5.0
# the topic of the other hand's poses, which a one-hand stream skips without decoding them
_OTHER_HAND_TOPIC: Mapping[Hand, bytes] = {
    hand: HAND_POSE_TOPICS["left" if hand == "right" else "right"] for hand in HANDS
}


def _open(
    context: Context | None,
    kind: int,
    endpoint: str,
    what: str,
    *,
    bind: bool = False,
    options: Mapping[int, int] | None = None,
    curve_server_key: bytes | None = None,
    curve_client_keys: tuple[bytes, bytes] | None = None,
) -> zmq.Socket[bytes]:
    """A socket of ``kind`` (linger 0, then ``options``) on ``context`` (default the
    process-wide one) connected (or bound) to ``endpoint``; a bad endpoint is a
    :class:`ConfigError` naming ``what``.

    Options are set before connecting: ZeroMQ applies a high-water mark to the connections made
    after it is set.
    """
    if not isinstance(endpoint, str) or "://" not in endpoint:
        raise ConfigError(
            f"{what}: expected 'tcp://HOST:PORT' (or ipc://, inproc://), got {endpoint!r}"
        )
    sock: zmq.Socket[bytes] = (context or zmq.Context.instance()).socket(kind)
    sock.setsockopt(zmq.LINGER, 0)
    for option, value in (options or {}).items():
        sock.setsockopt(option, value)
    if curve_server_key is not None and curve_client_keys is not None:
        sock.curve_serverkey = curve_server_key
        sock.curve_publickey, sock.curve_secretkey = curve_client_keys
    try:
        if bind:
            sock.bind(endpoint)
        else:
            sock.connect(endpoint)
    except zmq.ZMQError as exc:
        sock.close(linger=0)
        raise ConfigError(
            f"{what}: expected 'tcp://HOST:PORT' (or ipc://, inproc://), "
            f"got {endpoint!r} ({exc.strerror})"
        ) from None
    return sock


# ------------------------------------------------------------------------------ subscriptions
class SubscriptionOptions(TypedDict, total=False):
    """The keyword options every stream takes (see :class:`PoseStream`)."""

    context: Context | None
    receive_hwm: int | None
    curve_server_key: bytes | None
    curve_client_keys: tuple[bytes, bytes] | None


class _Subscription(ABC, Generic[M]):
    """A SUB socket on the daemon's PUB endpoint that decodes, counts and drops bad messages.

    A stream class names its topics and its decoder; the options are :class:`SubscriptionOptions`.
    """

    what = "pose endpoint"
    topics: ClassVar[tuple[bytes, ...]]

    def __init__(
        self,
        endpoint: str = DEFAULT_PUB,
        *,
        context: Context | None = None,
        receive_hwm: int | None = None,
        curve_server_key: bytes | None = None,
        curve_client_keys: tuple[bytes, bytes] | None = None,
    ) -> None:
        self.endpoint = endpoint
        self._socket = _open(
            context,
            zmq.SUB,
            endpoint,
            self.what,
            options=None if receive_hwm is None else {zmq.RCVHWM: receive_hwm},
            curve_server_key=curve_server_key,
            curve_client_keys=curve_client_keys,
        )
        for topic in self.topics:
            self._socket.setsockopt(zmq.SUBSCRIBE, topic)
        self.received = 0  # valid messages handed out
        self.dropped: dict[str, int] = {}  # bad messages per fault kind (wire.FAULT_KINDS)
        self._rlog = RateLimitedLog(log, DROP_LOG_PERIOD_S)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    @abstractmethod
    def _decode(self, frames: Frames) -> M:
        """The checked message of ``frames``; raises :class:`WireError`."""

    def _wanted(self, frames: Frames) -> bool:
        """False for a message this stream skips before decoding it (the other hand's)."""
        return True

    def _accept(self, message: M) -> bool:
        """False for a decoded message this stream does not follow."""
        return True

    def _decoded(self, frames: Frames) -> M | None:
        """The message of ``frames``, or None (counted, logged at most once per period)."""
        if not self._wanted(frames):
            return None
        try:
            message = self._decode(frames)
        except WireError as exc:
            self.dropped[exc.kind] = self.dropped.get(exc.kind, 0) + 1
            self._rlog.warning(exc.kind, "dropped a bad message from %s: %s", self.endpoint, exc)
            return None
        if not self._accept(message):
            return None
        self.received += 1
        return message

    def _readable(self, timeout_s: float) -> bool:
        """Block until the socket has a message (or ``timeout_s`` passed); True when it has."""
        return bool(self._socket.poll(max(0, int(timeout_s * 1000)), zmq.POLLIN))

    def wait(self, timeout_s: float) -> bool:
        """Block until a message can be read (or ``timeout_s`` passed); True when one can."""
        return self._readable(timeout_s)

    def receive(self, timeout_s: float) -> M | None:
        """The next valid message, or None when none came within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            if not self._readable(deadline - time.monotonic()):
                return None
            message = self._decoded(self._socket.recv_multipart())
            if message is not None:
                return message

    def drain(self, max_messages: int | None = None) -> list[M]:
        """Every valid message waiting now, oldest first (at most ``max_messages`` read);
        never blocks."""
        out: list[M] = []
        read = 0
        while max_messages is None or read < max_messages:
            try:
                frames = self._socket.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            read += 1
            message = self._decoded(frames)
            if message is not None:
                out.append(message)
        return out

    def close(self) -> None:
        self._socket.close(linger=0)

    def __enter__(self) -> _Subscription[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PoseStream(_Subscription[PoseMessage]):
    """The daemon's corrected ``vhand.pose/1`` stream (default ``tcp://127.0.0.1:5557``).

    Parameters
    ----------
    endpoint : the daemon's PUB endpoint.
    hand : follow this hand only (``"right"`` or ``"left"``); None follows both, interleaved as
        they are published.
    context : a ZeroMQ context to share; default the process-wide instance.
    receive_hwm : the socket's receive high-water mark (ZeroMQ's default when None).
    curve_server_key, curve_client_keys : CURVE keys for a daemon that allows remote clients.

    Malformed messages are counted per fault kind in :attr:`dropped`, logged at most every few
    seconds, and skipped; :attr:`other_hand` counts the other hand's messages a one-hand stream
    skipped.

    A stream of both hands that is asked for one (:meth:`receive_hand`, :meth:`wait_for_stamp`
    with ``hand``) holds the newest pose of the other hand it reads meanwhile instead of losing
    it: the next :meth:`receive_hand` of that hand, :meth:`receive`, :meth:`drain` or
    :meth:`newest` hands it out first. A held pose replaced by a newer one of its hand before
    anyone asked is counted in :attr:`held_replaced`.
    """

    # the ``pose`` prefix also with ``hand``: a sender on the bare ``pose`` topic names its hand
    # only inside the message
    topics = (POSE_TOPIC,)

    def __init__(
        self,
        endpoint: str = DEFAULT_PUB,
        *,
        hand: Hand | None = None,
        **options: Unpack[SubscriptionOptions],
    ) -> None:
        self.hand = None if hand is None else check_hand(hand)
        self.other_hand = 0
        # the newest pose of each hand read while another hand was asked for, oldest first
        self._held: dict[Hand, PoseMessage] = {}
        self.held_replaced = 0
        # collect(): the newest message of each topic read since, not decoded yet, and how
        # many older ones it let go undecoded
        self._collected: dict[bytes, Frames] = {}
        self.skipped = 0
        super().__init__(endpoint, **options)

    def _decode(self, frames: Frames) -> PoseMessage:
        return decode_pose(frames)

    def _wanted(self, frames: Frames) -> bool:
        if self.hand is not None and frames and frames[0] == _OTHER_HAND_TOPIC[self.hand]:
            self.other_hand += 1
            return False
        return True

    def _accept(self, message: PoseMessage) -> bool:
        if self.hand is not None and message.pose.hand != self.hand:
            self.other_hand += 1
            return False
        return True

    def _hold(self, message: PoseMessage) -> None:
        hand = message.pose.hand
        if self._held.pop(hand, None) is not None:
            self.held_replaced += 1
        self._held[hand] = message

    def _decode_collected(self) -> list[PoseMessage]:
        """The valid messages among what :meth:`collect` kept (now given up)."""
        collected = list(self._collected.values())
        self._collected.clear()
        return [m for m in map(self._decoded, collected) if m is not None]

    def _hold_collected(self) -> None:
        """Decode what :meth:`collect` kept into the held poses (newer than those held)."""
        for message in self._decode_collected():
            self._hold(message)

    def wait(self, timeout_s: float) -> bool:
        """As :meth:`_Subscription.wait`; at once True while a pose is held."""
        self._hold_collected()
        return bool(self._held) or self._readable(timeout_s)

    def receive(self, timeout_s: float) -> PoseMessage | None:
        """The next valid pose of either hand this stream follows (a held one first), or None
        when none came within ``timeout_s``."""
        self._hold_collected()
        if self._held:
            return self._held.pop(next(iter(self._held)))
        return super().receive(timeout_s)

    def receive_hand(self, timeout_s: float, hand: Hand | None) -> PoseMessage | None:
        """The next valid pose of ``hand`` (any hand this stream follows when None); the other
        hand's poses read meanwhile are held, the newest of them, for the next call."""
        if hand is None:
            return self.receive(timeout_s)
        self._hold_collected()
        held = self._held.pop(hand, None)
        if held is not None:
            return held
        deadline = time.monotonic() + timeout_s
        while True:
            message = super().receive(max(0.0, deadline - time.monotonic()))
            if message is None or message.pose.hand == hand:
                return message
            self._hold(message)

    def drain(self, max_messages: int | None = None) -> list[PoseMessage]:
        """Every valid pose waiting now (held ones first), oldest first (at most
        ``max_messages`` read from the socket); never blocks."""
        self._hold_collected()
        held = list(self._held.values())
        self._held.clear()
        return held + super().drain(max_messages)

    def wait_for_stamp(
        self, stamp: float, timeout_s: float, hand: Hand | None = None
    ) -> PoseMessage | None:
        """The first pose (of ``hand`` when given) whose source ``stamp`` is at least ``stamp``;
        older ones are skipped.

        A newer stamp means the daemon coalesced our frames and answered a later one: that is
        the pose to show. None when nothing came within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.receive_hand(max(0.0, deadline - time.monotonic()), hand)
            if msg is None or msg.stamp >= stamp:
                return msg

    def collect(self) -> int:
        """Read every message waiting now and keep the newest of each topic, undecoded, for
        :meth:`newest`; never blocks; returns how many were read.

        For a renderer that shows the latest hand: collecting often keeps each read short (a
        frame's backlog of a 1 kHz stream is ~33 messages), and decoding (~0.2 ms a message,
        its checks included) happens once a frame, in :meth:`newest`. What it reads past is
        gone for the other ways of reading too (counted in ``skipped``): a stream that must
        see every pose uses :meth:`receive` or :meth:`drain` alone.
        """
        read = 0
        while True:
            try:
                frames = self._socket.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return read
            read += 1
            if len(frames) == 2:
                topic = bytes(frames[0])
                if self._collected.pop(topic, None) is not None:  # the dict keeps the newest last
                    self.skipped += 1
                self._collected[topic] = frames
            else:
                self._decoded(frames)  # counted as malformed

    def newest(self) -> dict[Hand, PoseMessage]:
        """The newest pose of each hand that arrived since the last call (including what
        :meth:`collect` kept); never blocks.

        Only the newest message of each topic is decoded: a renderer that shows the latest hand
        does not pay for decoding the backlog it skips.
        """
        self.collect()
        out: dict[Hand, PoseMessage] = dict(self._held)  # older than anything read now
        self._held.clear()
        for message in self._decode_collected():
            out[message.pose.hand] = message
        return out

    def __enter__(self) -> PoseStream:
        return self


class HandsStream(_Subscription[HandsMessage]):
    """The daemon's ``hands`` stream: after every published pose of either hand, the latest pose
    of both (``vhand.hands/1``; a hand that does not run is None). Parameters as
    :class:`PoseStream` (without ``hand``)."""

    topics = (HANDS_TOPIC,)

    def _decode(self, frames: Frames) -> HandsMessage:
        return decode_hands(frames)

    def __enter__(self) -> HandsStream:
        return self


# ------------------------------------------------------------------------------ observations
class ObservationSender:
    """Publishes ``vhand.observation/1`` frames to the daemon's observation endpoint.

    Parameters
    ----------
    endpoint : where the daemon's SUB socket listens (default ``tcp://127.0.0.1:5556``).
    bind : bind instead of connect (for a subscriber that connects to us).
    context : a ZeroMQ context to share; default the process-wide instance.

    The socket is an XPUB (a PUB that also hands up the peers' subscriptions): ZeroMQ drops what
    a PUB sends before a subscriber's subscription has arrived, and with XPUB the sender can wait
    for that moment (:meth:`wait_for_subscriber`) instead of guessing with a sleep.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_OBSERVE,
        *,
        bind: bool = False,
        context: Context | None = None,
    ) -> None:
        self.endpoint = endpoint
        self._socket = _open(
            context,
            zmq.XPUB,
            endpoint,
            "observation endpoint",
            bind=bind,
            options={zmq.SNDHWM: OBSERVATION_SEND_HWM},
        )
        self._subscribed = False
        self.sent = 0
        self.queue_full = 0  # frames dropped because the daemon fell behind

    def _drain_subscriptions(self, timeout_ms: int) -> None:
        while self._socket.poll(timeout_ms, zmq.POLLIN):
            event = self._socket.recv()
            if event[:1] == b"\x01" and OBSERVATION_TOPIC.startswith(event[1:]):
                self._subscribed = True
            timeout_ms = 0

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """Block until a peer subscribes to ``observation`` (or to everything); True if one did.

        Messages sent before that moment would be dropped silently by ZeroMQ.
        """
        deadline = time.monotonic() + timeout_s
        while not self._subscribed:
            left_ms = int((deadline - time.monotonic()) * 1000)
            if left_ms <= 0:
                break
            self._drain_subscriptions(min(left_ms, 100))
        return self._subscribed

    def send(self, frames: Sequence[bytes]) -> bool:
        """Send one ``[topic, payload]`` message; never blocks (a full queue drops it: False)."""
        try:
            self._socket.send_multipart(list(frames), flags=zmq.NOBLOCK)
        except zmq.Again:
            self.queue_full += 1
            log.debug("observation queue full; frame dropped")
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        """Close, giving queued observations a moment to reach the daemon."""
        self._socket.close(linger=OBSERVATION_CLOSE_LINGER_MS)

    def __enter__(self) -> ObservationSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------ control
class ControlClient:
    """A REQ client of the daemon's control endpoint (default ``tcp://127.0.0.1:5558``).

    Parameters
    ----------
    endpoint : the daemon's control REP endpoint.
    timeout_s : how long a command may take before it fails with :class:`DeviceTimeout`.
    context : a ZeroMQ context to share; default one of its own (terminated by :meth:`close`).
    curve_server_key, curve_client_keys : CURVE keys (see :func:`curve_keys`).

    A REQ socket that timed out cannot send again, so each timeout rebuilds the socket.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_CONTROL,
        *,
        timeout_s: float = 2.0,
        context: Context | None = None,
        curve_server_key: bytes | None = None,
        curve_client_keys: tuple[bytes, bytes] | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.timeout_ms = int(timeout_s * 1000)
        self._own_context = context is None
        self._ctx: Context = context or zmq.Context()
        self._curve = (curve_server_key, curve_client_keys)
        try:
            self._sock = self._connect()
        except ConfigError:
            if self._own_context:
                self._ctx.term()
            raise

    def _connect(self) -> zmq.Socket[bytes]:
        server_key, client_keys = self._curve
        return _open(
            self._ctx,
            zmq.REQ,
            self.endpoint,
            "control endpoint",
            curve_server_key=server_key,
            curve_client_keys=client_keys,
        )

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """Send one command; the reply map (``ok`` false replies are returned, not raised)."""
        self._sock.send(encode_request(cmd, **fields))
        if not self._sock.poll(self.timeout_ms, zmq.POLLIN):
            self._sock.close(linger=0)
            self._sock = self._connect()
            raise DeviceTimeout(
                f"no reply from the daemon at {self.endpoint} within {self.timeout_ms} ms "
                "(is `vhand serve` running there?)"
            )
        return decode_reply(self._sock.recv())

    def command(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """Send one command; the reply of an accepted one, else :class:`ProtocolError`
        with the daemon's reason."""
        reply = self.request(cmd, **fields)
        if not reply.get("ok"):
            raise ProtocolError(f"daemon refused {cmd}: {reply.get('error', 'no reason given')}")
        return reply

    def close(self) -> None:
        self._sock.close(linger=0)
        if self._own_context:
            self._ctx.term()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def curve_keys(args: argparse.Namespace) -> dict[str, Any]:
    """Client keyword arguments (``curve_server_key``, ``curve_client_keys``) from the
    ``--server-key`` / ``--client-cert`` certificate files of ``args``; empty without them."""
    server_file = getattr(args, "server_key", None)
    client_file = getattr(args, "client_cert", None)
    if not server_file and not client_file:
        return {}
    if not (server_file and client_file):
        raise ConfigError("--server-key and --client-cert go together (CURVE)")
    import zmq.auth

    try:
        server_public, _ = zmq.auth.load_certificate(server_file)
        client_public, client_secret = zmq.auth.load_certificate(client_file)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read a CURVE certificate: {exc}") from None
    if client_secret is None:
        raise ConfigError(f"--client-cert: {client_file} has no secret key")
    return {
        "curve_server_key": server_public,
        "curve_client_keys": (client_public, client_secret),
    }


__all__ = [
    "ControlClient",
    "HandsStream",
    "ObservationSender",
    "PoseStream",
    "curve_keys",
]
