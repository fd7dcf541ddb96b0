"""The ZeroMQ edges of the vision bridge: observations out, corrected poses back.

The daemon *binds* its observation SUB socket (``tcp://127.0.0.1:5556``) and its pose PUB socket
(``tcp://127.0.0.1:5557``); the bridge *connects* to both, so several vision systems can feed
one daemon and the bridge can start before or after it.

The observation socket is an XPUB (a PUB that also hands up the peers' subscriptions): ZeroMQ
drops what a PUB sends before a subscriber's subscription has arrived, and with XPUB the bridge
can wait for that moment (:meth:`ObservationPublisher.wait_for_subscriber`) instead of guessing
with a sleep.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any

import zmq

from vhand_live.errors import ConfigError
from vhand_live.wire import (
    DEFAULT_OBSERVE,
    DEFAULT_PUB,
    OBSERVATION_TOPIC,
    POSE_TOPIC,
    PoseMessage,
    WireError,
    decode_pose,
)

log = logging.getLogger(__name__)

# Frames queued for a slow daemon: a few seconds at camera rate; older ones are dropped by ZeroMQ
# (a twin should show the newest hand, not catch up on a backlog).
SEND_HWM = 100
LOG_EVERY_S = 5.0
CLOSE_LINGER_MS = 500


def _check_endpoint(endpoint: str) -> str:
    if not isinstance(endpoint, str) or "://" not in endpoint:
        raise ConfigError(f"ZeroMQ endpoint must look like tcp://HOST:PORT, got {endpoint!r}")
    return endpoint


class ObservationPublisher:
    """Publishes ``vhand.observation/1`` frames to the daemon's observation endpoint.

    Parameters
    ----------
    endpoint : where the daemon's SUB socket listens (default ``tcp://127.0.0.1:5556``).
    bind : bind instead of connect (for a subscriber that connects to us).
    context : a ZeroMQ context to share; default the process-wide instance.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_OBSERVE,
        *,
        bind: bool = False,
        context: zmq.Context[Any] | None = None,
    ) -> None:
        self.endpoint = _check_endpoint(endpoint)
        ctx = context or zmq.Context.instance()
        self._socket = ctx.socket(zmq.XPUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.SNDHWM, SEND_HWM)
        self._subscribed = False
        self.sent = 0
        try:
            if bind:
                self._socket.bind(endpoint)
            else:
                self._socket.connect(endpoint)
        except zmq.ZMQError as exc:
            self._socket.close(0)
            raise ConfigError(f"cannot open observation endpoint {endpoint!r}: {exc}") from None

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

    def send(self, frames: Sequence[bytes]) -> None:
        """Send one ``[topic, payload]`` message; never blocks (a full queue drops it)."""
        try:
            self._socket.send_multipart(list(frames), flags=zmq.NOBLOCK)
            self.sent += 1
        except zmq.Again:
            log.debug("observation queue full; frame dropped")

    def close(self) -> None:
        """Close, giving queued observations a moment to reach the daemon (the last frames of a
        short input would be lost otherwise)."""
        self._socket.close(linger=CLOSE_LINGER_MS)

    def __enter__(self) -> ObservationPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PoseSubscriber:
    """Receives the daemon's corrected ``vhand.pose/1`` stream (default ``tcp://127.0.0.1:5557``).

    Malformed messages are counted per fault kind in :attr:`dropped`, logged at most every few
    seconds, and skipped.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_PUB,
        *,
        context: zmq.Context[Any] | None = None,
    ) -> None:
        self.endpoint = _check_endpoint(endpoint)
        ctx = context or zmq.Context.instance()
        self._socket = ctx.socket(zmq.SUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.SUBSCRIBE, POSE_TOPIC)
        self.dropped: dict[str, int] = {}
        self._last_log = 0.0
        try:
            self._socket.connect(endpoint)
        except zmq.ZMQError as exc:
            self._socket.close(0)
            raise ConfigError(f"cannot connect to pose endpoint {endpoint!r}: {exc}") from None

    def receive(self, timeout_s: float) -> PoseMessage | None:
        """The next valid pose message, or None when none came within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left_ms = max(0, int((deadline - time.monotonic()) * 1000))
            if not self._socket.poll(left_ms, zmq.POLLIN):
                return None
            frames = self._socket.recv_multipart()
            try:
                return decode_pose(frames)
            except WireError as exc:
                self.dropped[exc.kind] = self.dropped.get(exc.kind, 0) + 1
                now = time.monotonic()
                if now - self._last_log > LOG_EVERY_S:
                    self._last_log = now
                    log.warning("dropped a bad pose message (%s): %s", exc.kind, exc)

    def wait_for_stamp(self, stamp: float, timeout_s: float) -> PoseMessage | None:
        """The first pose whose source ``stamp`` is at least ``stamp``; older ones are skipped.

        A newer stamp means the daemon coalesced our frames and answered a later one: that is
        the pose to show. None when nothing came within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.receive(max(0.0, deadline - time.monotonic()))
            if msg is None or msg.stamp >= stamp:
                return msg

    def close(self) -> None:
        self._socket.close(0)

    def __enter__(self) -> PoseSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
