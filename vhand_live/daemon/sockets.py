"""ZeroMQ sockets of the daemon: binding (loopback by default, CURVE when remote), the publisher.

One :class:`zmq.Context` per daemon. Every socket is created with ``linger = 0`` so that closing
never waits for a peer; the publisher's high-water mark bounds the queue of each subscriber,
and a full queue drops messages for that subscriber only (ZeroMQ PUB semantics), so a stalled
subscriber can never block the hot path.
"""

from __future__ import annotations

import errno
import logging
import struct
import threading
import time
from collections.abc import Mapping
from pathlib import Path

import msgpack
import zmq

from vhand_live.daemon.config import EndpointConfig
from vhand_live.errors import ConfigError
from vhand_live.model.pose import Hand
from vhand_live.wire import HAND_POSE_TOPICS, HANDS_SCHEMA, HANDS_TOPIC, POSE_TOPIC

log = logging.getLogger(__name__)
BIND_RETRY_STEP_S = 0.01
# Received messages up to this many times ``endpoints.max_message_bytes`` are read and refused
# by their size (counted); libzmq refuses larger ones by cutting the sender's connection.
HARD_CAP_FACTOR = 64


def _is_loopback(url: str) -> bool:
    from vhand_live.daemon.config import check_endpoint

    try:
        check_endpoint(url, "", allow_remote=False)
    except ConfigError:
        return False
    return True


class SocketFactory:
    """Creates and binds the daemon's sockets on one context, applying CURVE when configured.

    With ``curve_server_secret_file`` (a ``zmq.auth`` certificate with a secret key) and
    ``curve_clients_dir`` (public certificates of the clients allowed in), every bound socket is
    a CURVE server and an authenticator thread admits only the listed clients.
    """

    def __init__(self, endpoints: EndpointConfig) -> None:
        self.endpoints = endpoints
        self.context = zmq.Context()
        self._auth: object | None = None
        self._curve: tuple[bytes, bytes] | None = None
        self._allowed: set[bytes] = set()
        self.internal_client: tuple[bytes, bytes] | None = None
        if endpoints.curve_server_secret_file:
            self._setup_curve(endpoints)

    @property
    def server_public_key(self) -> bytes | None:
        """The CURVE public key clients must know (None without CURVE)."""
        return None if self._curve is None else self._curve[0]

    def callback(self, domain: str, client_key: bytes) -> bool:
        """The authenticator's question: may this client (z85 public key) connect?"""
        return client_key in self._allowed

    def _setup_curve(self, ep: EndpointConfig) -> None:
        import zmq.auth
        from zmq.auth.thread import ThreadAuthenticator

        if not zmq.has("curve"):
            raise ConfigError(
                "endpoints.curve_server_secret_file: this libzmq has no CURVE support"
            )
        try:
            public, secret = zmq.auth.load_certificate(ep.curve_server_secret_file)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"endpoints.curve_server_secret_file: {exc}") from None
        if not secret:
            raise ConfigError(
                "endpoints.curve_server_secret_file: "
                f"{ep.curve_server_secret_file} has no secret key"
            )
        if not Path(ep.curve_clients_dir).is_dir():
            raise ConfigError(f"endpoints.curve_clients_dir: not a folder: {ep.curve_clients_dir}")
        self._allowed = set(zmq.auth.load_certificates(ep.curve_clients_dir))
        if not self._allowed:
            raise ConfigError(
                f"endpoints.curve_clients_dir: no public key files in {ep.curve_clients_dir}"
            )
        # the daemon's own twin process connects with a key made for this run only
        twin_public, twin_secret = zmq.curve_keypair()
        self._allowed.add(twin_public)
        self.internal_client = (twin_public, twin_secret)
        auth = ThreadAuthenticator(self.context)
        auth.start()
        auth.configure_curve_callback(domain="*", credentials_provider=self)
        self._auth = auth
        self._curve = (public, secret)

    def socket(self, kind: int) -> zmq.Socket[bytes]:
        sock: zmq.Socket[bytes] = self.context.socket(kind)
        sock.setsockopt(zmq.LINGER, 0)
        if self._curve is not None:
            sock.curve_server = True
            sock.curve_publickey, sock.curve_secretkey = self._curve
        return sock

    def bind(
        self, sock: zmq.Socket[bytes], url: str, key: str, *, retry_in_use_s: float = 0.0
    ) -> str:
        """Bind ``sock`` to ``url``; returns the endpoint actually bound (``:*`` resolved).

        On failure ``sock`` is closed (linger 0) before the :class:`ConfigError` is raised: a
        socket left open would make :meth:`close` wait for it forever in ``zmq_ctx_term``.
        ``retry_in_use_s`` retries "address in use" for that long: libzmq closes a listener
        asynchronously (on its I/O thread), so a port this process has just released may still
        be held for a few milliseconds.
        """
        if self._curve is None and not _is_loopback(url):
            log.warning(
                "%s: %s accepts any client on the network; set endpoints.curve_* to admit only "
                "known clients",
                key,
                url,
            )
        deadline = time.monotonic() + retry_in_use_s
        while True:
            try:
                sock.bind(url)
                break
            except zmq.ZMQError as exc:
                if exc.errno == errno.EADDRINUSE and time.monotonic() < deadline:
                    time.sleep(BIND_RETRY_STEP_S)
                    continue
                sock.close(linger=0)
                hint = ""
                if exc.errno == errno.EADDRINUSE:  # most often a daemon or demo left running
                    flag = key.rsplit(".", 1)[-1]
                    hint = (
                        "; another vhand serve or vhand demo? `vhand status` shows it, `vhand ctl "
                        f"shutdown` stops it, or give this one another --{flag}"
                    )
                # pyzmq's own text repeats the address
                reason = zmq.strerror(exc.errno) if exc.errno is not None else str(exc)
                raise ConfigError(f"{key}: cannot bind {url}: {reason}{hint}") from None
        last = sock.getsockopt(zmq.LAST_ENDPOINT)
        return last.decode() if isinstance(last, bytes) else str(last)

    def close(self) -> None:
        if self._auth is not None:
            self._auth.stop()  # type: ignore[attr-defined]
            self._auth = None
        self.context.term()


# plain ints: pyzmq's flag enums cost an enum ``__or__`` per frame on the hot path
_SEND_MORE = int(zmq.NOBLOCK | zmq.SNDMORE)
_SEND_LAST = int(zmq.NOBLOCK)


class HandsPayloads:
    """``vhand.hands/1`` payloads, byte for byte :func:`vhand_live.wire.hands_payload`'s (which
    stays their definition; ``tests/daemon/test_payload.py`` holds the two equal), from bytes
    packed once: per message only ``seq`` and ``stamp`` are packed (``hands_payload`` packs
    eight values and builds two lists: ~35 us a message, a quarter of the daemon's
    per-sample CPU at 1,000 samples/s)."""

    def __init__(self) -> None:
        pack = msgpack.Packer(use_bin_type=True).pack
        self._pack_int = msgpack.Packer(use_bin_type=True).pack
        # fixmap of 5: schema, seq, stamp, right, left (the order of wire.HANDS_ORDER)
        self._head = bytes([0x80 | 5]) + pack("schema") + pack(HANDS_SCHEMA) + pack("seq")
        self._stamp = struct.Struct(f">{len(pack('stamp'))}sBd")  # "stamp", float 64 marker
        self._stamp_key = pack("stamp")
        self._right, self._left, self._nil = pack("right"), pack("left"), pack(None)

    def payload(self, seq: int, stamp: float, poses: Mapping[Hand, bytes | None]) -> bytes:
        """The payload of ``hands_payload(seq, stamp, poses)``."""
        right, left = poses.get("right"), poses.get("left")
        return b"".join(
            (
                self._head,
                self._pack_int(int(seq)),
                self._stamp.pack(self._stamp_key, 0xCB, float(stamp)),
                self._right,
                self._nil if right is None else right,
                self._left,
                self._nil if left is None else left,
            )
        )


class PosePublisher:
    """The PUB socket of corrected poses; :meth:`send` never blocks.

    Each hand's pose goes out on ``pose/<hand>``, followed by a ``vhand.hands/1`` message on
    ``hands`` with the latest pose of every hand. ``send`` is called from the thread of each
    hand's source, under that hand's pipeline lock; a lock of its own keeps the socket to one
    thread at a time (ZeroMQ's rule) and the hands message in step with the poses.
    """

    def __init__(self, factory: SocketFactory) -> None:
        ep = factory.endpoints
        self._sock = factory.socket(zmq.PUB)
        self._sock.setsockopt(zmq.SNDHWM, ep.send_hwm)
        self.endpoint = factory.bind(self._sock, ep.pub, "endpoints.pub")
        self._lock = threading.Lock()
        self._latest: dict[Hand, bytes | None] = {}
        self._hands = HandsPayloads()
        self.hands_seq = 0
        self.hands_dropped = 0

    def send(self, payload: bytes, hand: Hand | None = None, stamp: float = 0.0) -> bool:
        """Publish one pose payload of ``hand`` (stamped ``stamp``), then the hands message;
        False when the socket refused the pose (counted by the caller). Without ``hand`` the
        payload goes out on ``pose`` alone."""
        topic = POSE_TOPIC if hand is None else HAND_POSE_TOPICS[hand]
        sock = self._sock
        with self._lock:
            # frame by frame: send_multipart's per-frame checks cost more than the sends here.
            # A PUB socket never refuses the second frame once it took the first (a full
            # queue drops the whole message for that subscriber), so a message goes out whole.
            try:
                sock.send(topic, _SEND_MORE)
            except zmq.Again:
                return False
            sock.send(payload, _SEND_LAST)
            if hand is not None:
                self._latest[hand] = payload
                self.hands_seq += 1
                hands = self._hands.payload(self.hands_seq, stamp, self._latest)
                try:
                    sock.send(HANDS_TOPIC, _SEND_MORE)
                except zmq.Again:
                    self.hands_dropped += 1
                else:
                    sock.send(hands, _SEND_LAST)
        return True

    def forget(self, hand: Hand) -> None:
        """``hand`` stopped publishing: later hands messages carry nil for it."""
        with self._lock:
            self._latest.pop(hand, None)

    def close(self) -> None:
        self._sock.close(linger=0)
