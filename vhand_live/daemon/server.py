"""The daemon: sockets, the active source, the pipeline, the live twin, takes and recordings.

:class:`Daemon` owns every part and the control commands that steer them. ``vhand serve`` builds
one from a :class:`~vhand_live.daemon.config.DaemonConfig`, calls :meth:`Daemon.start`, then
:meth:`Daemon.run` until SIGINT/SIGTERM (or the ``shutdown`` command), then :meth:`Daemon.close`,
which finalises recordings and takes, commits the database and closes the sockets.

Threads: each hand's active source's thread runs that hand's hot path (see
:mod:`vhand_live.daemon.pipeline`; one or two hand channels, :mod:`vhand_live.daemon.hands`);
the control thread answers requests; the caller's thread runs :meth:`Daemon.run`, a watchdog
that marks a silent source's pose stale. The twin renders in a process of its own
(:mod:`vhand_live.daemon.twin`), so OpenGL never holds this process's interpreter lock.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from vhand_live.checks import CONFIG_ERROR, check_bool, check_number, check_str
from vhand_live.daemon.checks import (
    PLAY_SPEED_RANGE,
    TAKE_TOLERANCE_RANGE_DEG,
    check_camera_fields,
    check_record_fields,
    expand_folder,
)
from vhand_live.daemon.config import DaemonConfig, SourceSpec, parse_source
from vhand_live.daemon.control import ControlServer
from vhand_live.daemon.hands import HandChannel, ObservationRouter, select_channel
from vhand_live.daemon.pipeline import Pipeline, PublishedPose
from vhand_live.daemon.sockets import PosePublisher, SocketFactory
from vhand_live.daemon.sources import (
    DeviceSource,
    ObservationSource,
    PlaybackSource,
    SimulatedSource,
    Source,
)
from vhand_live.daemon.status import DaemonStats, summed_snapshot
from vhand_live.errors import ConfigError, DatabaseError, PoseError, VHandError
from vhand_live.model.pose import HANDS, Hand, HandPose
from vhand_live.model.skeleton import HandSize, hand_size
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.vision.alignment import MovableCamera

log = logging.getLogger("vhand_live.daemon")
# how long binding the observation endpoint again retries "address in use" (see set_source)
OBSERVE_REBIND_RETRY_S = 2.0
# how long the first request to a new twin process waits for it to start
TWIN_START_TIMEOUT_S = 60.0
RECORD_START_TIMEOUT_S = 30.0
# a take's source stamps may run ahead of the daemon's arrival times by this much (queueing,
# bursts) before the step is taken to be a jump of the source's clock
TAKE_CLOCK_JUMP_S = 1.0

COMMANDS = (
    "status",
    "set_source",
    "play",
    "snapshot",
    "take_start",
    "take_stop",
    "record_start",
    "record_stop",
    "set_camera",
    "set_pose",
    "haptics",
    "shutdown",
)


class TakeTrack:
    """One hand's frames of a take. Its sink only appends (it runs on that hand's hot path);
    the arrays are built at the end. The hand's first frame is placed at its arrival after
    the take's start, so the tracks of two hands share one timeline."""

    def __init__(self, started_monotonic: float) -> None:
        self.started = started_monotonic
        self.stamps: list[float] = []  # seconds from the take's start, never decreasing
        self.angles: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []
        self.quaternions: list[np.ndarray] = []
        self.source = ""
        self._last_stamp = 0.0
        self._last_arrival = 0.0
        self.capturing = True

    def append(self, p: PublishedPose) -> None:
        if p.stale or not self.capturing:
            return
        now = time.monotonic()
        if self.stamps:
            step = p.stamp - self._last_stamp
            waited = now - self._last_arrival
            if not 0.0 <= step <= waited + TAKE_CLOCK_JUMP_S:
                # the source's clock stepped back or jumped ahead (a reset, one bad stamp):
                # the daemon's own clock bridges the step, so no frame falls off the timeline
                step = waited
            self.stamps.append(self.stamps[-1] + step)
        else:
            self.stamps.append(now - self.started)
        self._last_stamp, self._last_arrival = p.stamp, now
        self.angles.append(p.pose.angles_deg[0])
        self.positions.append(p.pose.root_position_m[0])
        self.quaternions.append(p.pose.root_quaternion_wxyz[0])
        self.source = p.source

    def poses(self, hand: Hand) -> HandPose:
        return HandPose(
            np.stack(self.angles), np.stack(self.positions), np.stack(self.quaternions), hand
        )


class Take:
    """A capture of the published stream of one hand or both, kept in memory until
    :meth:`Daemon.take_stop`: a :class:`TakeTrack` per hand."""

    def __init__(
        self, group: str, name: str, tolerance_deg: float, hands: tuple[Hand, ...] = ("right",)
    ) -> None:
        self.group = group
        self.name = name
        self.tolerance_deg = tolerance_deg
        self.started = time.time()
        started = time.monotonic()
        self.tracks: dict[Hand, TakeTrack] = {hand: TakeTrack(started) for hand in hands}
        self.error = ""  # why its save failed

    @property
    def hands(self) -> tuple[Hand, ...]:
        return tuple(self.tracks)

    @property
    def frames(self) -> int:
        """Frames captured, of every hand."""
        return sum(len(track.stamps) for track in self.tracks.values())

    @property
    def capturing(self) -> bool:
        """False once stopped (a take whose save failed waits in memory)."""
        return any(track.capturing for track in self.tracks.values())

    def stop(self) -> None:
        for track in self.tracks.values():
            track.capturing = False

    @property
    def source(self) -> str:
        """Where the frames came from: the source, or ``right=..., left=...``."""
        sources = {hand: t.source for hand, t in self.tracks.items() if t.source}
        if len(set(sources.values())) <= 1:
            return next(iter(sources.values()), "")
        return ", ".join(f"{hand}={source}" for hand, source in sources.items())

    @property
    def key(self) -> str:
        return f"{self.group}/{self.name}"


class Daemon:
    """The running daemon (see the module docstring).

    Parameters
    ----------
    cfg : validated configuration.
    sim_motion : ``t_s -> HandPose`` for ``sim:`` sources; default the built-in ASL sequence
        (:func:`vhand_live.daemon.motion.asl_motion`).
    """

    def __init__(
        self, cfg: DaemonConfig, *, sim_motion: Callable[[float], HandPose] | None = None
    ) -> None:
        self.cfg = cfg
        self.stats = DaemonStats()
        self.rlog = RateLimitedLog(log, cfg.log.rate_limit_s)
        self.sim_motion = sim_motion
        self.factory: SocketFactory | None = None
        self.publisher: PosePublisher | None = None
        self.hand_configs = cfg.hand_configs()
        self.channels: dict[Hand, HandChannel] = {}  # right first; built by start()
        # the observation stream feeds the hands through this when two hands run
        self.router: ObservationRouter | None = None
        self.control: ControlServer | None = None
        self._sim_motions: dict[Hand, Callable[[float], HandPose]] = {}
        # the two-hand playbacks already logged as played one-sided (each logged once)
        self._one_sided_logged: set[str] = set()
        self.twin: Any | None = None
        self.take: Take | None = None
        self.recording: str | None = None
        self._db: Any | None = None
        self._commands = threading.RLock()
        self.stop_requested = threading.Event()
        self.endpoints: dict[str, str] = {}
        # camera 0 (paper section 5) has one owner, shared by the hands' pipelines (either may
        # align it), moved by set_camera and sent to the twin
        self.camera0 = MovableCamera(cfg.twin.size)
        self._alignment_sent = 0  # the camera0.version the twin has
        self._closed = False
        self._observe_released = False  # an observation socket of ours was closed
        self._twin_ready = False  # the twin process has answered once
        # resolved once: a later change of the working directory does not move the recordings
        self.recording_root = expand_folder(cfg.recording.dir)
        self.recording_allowed = tuple(expand_folder(d) for d in cfg.recording.allowed_dirs)

    # ------------------------------------------------------------------ life cycle
    def start(self) -> Daemon:
        """Bind the sockets, start control, the source and the twin; raises on a bad setup."""
        try:
            self.factory = SocketFactory(self.cfg.endpoints)
            # the sockets first: a port in use fails at once, not after the kernels compile
            self.publisher = PosePublisher(self.factory)
            self.control = ControlServer(self.factory, self.handle, self.stats, self.rlog)
            self.hand_configs = self._hand_configs_for(self.cfg)
            for hand, hand_cfg in self.hand_configs.items():
                # two hands: each counts its own pipeline and glove (its latency, its drops;
                # no counter shared by two hot threads); the daemon's counts the stream
                stats = self.stats if len(self.hand_configs) == 1 else DaemonStats()
                channel = HandChannel(
                    Pipeline(hand_cfg, self.publisher, stats, self.rlog, self.camera0)
                )
                channel.pipeline.warm_up()
                self.channels[hand] = channel
            if len(self.channels) > 1:
                self.router = ObservationRouter(
                    self.stats, self.rlog, track=self.cfg.source.track_hands
                )
            self.endpoints = {
                "pub": self.publisher.endpoint,
                "control": self.control.endpoint,
                "observe": self.cfg.endpoints.observe,
            }
            self.control.start()
            self._finalise_killed_recordings()
            self._start_sources()
            if self.cfg.twin.enabled:
                self._start_twin()
            # what start-up allocated lives as long as the daemon: keep it out of the
            # collector's scans, so that a collection on the hot path stays short
            gc.collect()
            gc.freeze()
        except BaseException:
            self.close()
            raise
        return self

    def _finalise_killed_recordings(self) -> None:
        """Recordings under the recordings folder that a killed twin left ``recording`` are
        marked ``interrupted`` (with their complete frames listed) and logged."""
        from vhand_live.recorder.manifest import finalise_interrupted_under

        finalise_interrupted_under(self.recording_root)

    def _start_sources(self) -> None:
        """Each hand's configured source; a two-hand playback that both hands name (or that a
        bare ``--source playback:...`` names, see :meth:`_hand_configs_for`) plays both from
        one clock."""
        specs = {hand: parse_source(c.cfg.source.spec) for hand, c in self.channels.items()}
        pair = len(specs) == 2 and len(set(specs.values())) == 1
        if pair and self._two_handed_playback(next(iter(specs.values()))):
            self._start_pair(next(iter(specs.values())))
            return
        for hand, spec in specs.items():
            self.set_source(spec, hand=hand)

    def _hand_configs_for(self, cfg: DaemonConfig) -> dict[Hand, DaemonConfig]:
        """The hand channels to run: ``cfg``'s, and with a one-hand config whose source plays a
        two-hand gesture or animation, both hands (the other with the same settings)."""
        configs = cfg.hand_configs()
        if len(configs) == 1 and not cfg.hands:
            only = next(iter(configs.values()))
            if self._two_handed_playback(parse_source(only.source.spec)):
                return {
                    hand: replace(only, source=replace(only.source, hand=hand)) for hand in HANDS
                }
        return configs

    # ------------------------------------------------------------------ the first hand
    @property
    def primary(self) -> HandChannel | None:
        """The first hand channel (right when both run): what the one-hand fields of
        ``status``, the twin and camera alignment follow."""
        return next(iter(self.channels.values()), None)

    @property
    def pipeline(self) -> Pipeline | None:
        return self.primary.pipeline if self.primary is not None else None

    @property
    def source(self) -> Source | None:
        return self.primary.source if self.primary is not None else None

    @property
    def source_spec(self) -> SourceSpec:
        return self.primary.source_spec if self.primary is not None else SourceSpec("none")

    @property
    def source_label(self) -> str:
        """The source of each hand, for banners: ``sim:lucidgloves`` or ``right=..., left=...``."""
        if len(self.channels) <= 1:
            return self.source_spec.label
        return ", ".join(f"{h}={c.source_spec.label}" for h, c in self.channels.items())

    def channel(self, hand: object = None, command: str = "command") -> HandChannel:
        """The channel ``hand`` names (default: the only one; see :func:`select_channel`)."""
        return select_channel(self.channels, hand, command)

    def run(self, seconds: float | None = None, tick_s: float = 0.05) -> None:
        """Watch the sources until :attr:`stop_requested` is set (or ``seconds`` pass)."""
        deadline = None if seconds is None else time.monotonic() + seconds
        while not self.stop_requested.wait(tick_s):
            if deadline is not None and time.monotonic() >= deadline:
                break
            self._push_camera_alignment()
            for channel in list(self.channels.values()):
                self._watch(channel)

    def _watch(self, channel: HandChannel) -> None:
        """Mark the hand's pose stale when its source went silent."""
        pipeline, source = channel.pipeline, channel.source
        stale_after = channel.cfg.source.stale_after_s
        if source is None:
            return
        held = pipeline.latest()
        if held is None or held.stale or pipeline.seconds_since_input <= stale_after:
            return
        if isinstance(source, ObservationSource) and not self._observed_elsewhere(channel):
            # a silent stream is as good as an unplugged glove; set before the stale pose
            # is published, so a client that receives it reads a matching status
            source.state = "disconnected"
        if pipeline.mark_stale():
            log.warning(
                "%s: no data for %.1f s; holding the last pose (stale)",
                source.label if len(self.channels) == 1 else f"{channel.hand}: {source.label}",
                stale_after,
            )

    def _observed_elsewhere(self, channel: HandChannel) -> bool:
        """True when another hand shares ``channel``'s observation stream and is not silent."""
        for other in self.channels.values():
            if (
                other is not channel
                and other.source is channel.source
                and other.pipeline.seconds_since_input <= other.cfg.source.stale_after_s
            ):
                return True
        return False

    def _push_camera_alignment(self) -> None:
        """Hand a newly aligned movable camera to the twin (off the hot path: the pipeline
        only leaves it in camera 0's owner, :attr:`camera0`, which every hand's pipeline shares)."""
        pipeline, twin = self.pipeline, self.twin
        if pipeline is None or twin is None:
            return
        version, camera = self.camera0.version, self.camera0.aligned
        if camera is None or version == self._alignment_sent:
            return
        try:
            twin.align_camera(camera.to_dict())
        except VHandError as exc:
            self.rlog.warning("camera_alignment", f"the twin's camera 0 was not aligned: {exc}")
            return
        self._alignment_sent = version

    def close(self) -> None:
        """Finalise takes and recordings, commit and close the database, close the sockets."""
        if self._closed:
            return
        self._closed = True
        if self.control is not None:
            # first, and without the command lock: a command still running finishes (it holds
            # the lock), and no new one starts while the parts below are taken down
            self.control.stop()
        with self._commands:
            # the two hands may share one observation source: each source stopped once
            for source in {id(c.source): c.source for c in self.channels.values()}.values():
                if source is not None:
                    source.stop()
            if self.take is not None:
                self._save_take_on_close()
            if self.twin is not None:
                # stopping the twin finalises a running recording (manifest written)
                summary = self.twin.stop()
                if summary is not None:
                    log.info("recording finalised: %s", summary)
                self.recording = None
            if self.publisher is not None:
                self.publisher.close()
            if self._db is not None:
                self._db.close()
                self._db = None
            if self.factory is not None:
                self.factory.close()

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ parts on demand
    @property
    def db(self) -> Any:
        """The gesture database, opened on first use (``database.path`` or the default)."""
        if self._db is None:
            from vhand_live.db import GestureDB

            self._db = GestureDB.open(self.cfg.database.target or None)
        return self._db

    def _start_twin(self, display: bool = True) -> None:
        from vhand_live.daemon.twin import LiveTwin

        assert self.publisher is not None and self.factory is not None
        server_key, client = self.factory.server_public_key, self.factory.internal_client
        primary = self.primary
        assert primary is not None
        # the twin draws every hand it hears, each at its own [hands.X] size
        sizes: str | dict[Hand, str] = (
            primary.cfg.model.size
            if len(self.channels) == 1
            else {hand: channel.cfg.model.size for hand, channel in self.channels.items()}
        )
        self.twin = LiveTwin(
            self.cfg.twin,
            self.publisher.endpoint,
            hand_size=sizes,
            display=display,
            curve=None if server_key is None or client is None else (server_key, *client),
            hand=primary.hand,
        )
        self.twin.start()
        self._twin_ready = False
        self._alignment_sent = 0  # a new twin has the default camera 0

    def _ready_twin(self) -> Any:
        """The twin, once it answers: a new twin process first starts Python and opens its
        renderer, which on a busy machine takes longer than a request's usual timeout."""
        assert self.twin is not None
        if not self._twin_ready:
            self.twin.request("status", timeout_s=TWIN_START_TIMEOUT_S)
            self._twin_ready = True
        return self.twin

    def sim_motion_for(self, hand: Hand) -> Callable[[float], HandPose]:
        """The motion a ``sim:`` source of ``hand`` plays: the one given, else the built-in ASL
        sequence (made once per hand, so the demo reads the same object's labels)."""
        if self.sim_motion is not None:
            return self.sim_motion
        if hand not in self._sim_motions:
            from vhand_live.daemon.motion import asl_motion

            self._sim_motions[hand] = asl_motion(self.db, hand=hand)
        return self._sim_motions[hand]

    def _make_source(self, spec: SourceSpec, channel: HandChannel) -> Source | None:
        src = channel.cfg.source
        assert self.factory is not None
        if spec.kind == "none":
            return None
        if spec.kind == "observation":
            return ObservationSource(
                self.factory,
                self.stats,
                self.rlog,
                max_clock_skew_s=src.max_clock_skew_s,
                # this daemon may have just closed the port; libzmq releases it asynchronously
                retry_in_use_s=OBSERVE_REBIND_RETRY_S if self._observe_released else 0.0,
            )
        if spec.kind == "manual":
            from vhand_live.daemon.manual import ManualSource

            return ManualSource(self._current_pose(channel), hold_fps=src.playback_fps)
        # a real glove and a simulated one are read, reconnected and calibrated alike
        glove: dict[str, Any] = {
            "stats": channel.stats,
            "rlog": self.rlog,
            "backoff_initial_s": src.reconnect_min_s,
            "backoff_max_s": src.reconnect_max_s,
            "options": src.options,
            "calibration_file": src.calibration,
        }
        if spec.kind == "device":
            return DeviceSource(spec.driver, spec.target, **glove)
        if spec.kind == "sim":
            return SimulatedSource(
                spec.driver, self.sim_motion_for(channel.hand), rate_hz=src.sim_rate_hz, **glove
            )
        return self._playback(
            spec.target, channel, loop=src.playback_loop, speed=src.playback_speed
        )

    def _current_pose(self, channel: HandChannel) -> HandPose:
        """The hand's last published pose (what a manual source starts from), or the rest pose."""
        latest = channel.pipeline.latest()
        return latest.pose if latest is not None else HandPose.rest(hand=channel.hand)

    def _playback(
        self, key: str, channel: HandChannel, *, loop: bool, speed: float
    ) -> PlaybackSource:
        """A playback of the gesture or animation ``key``, with every hand it holds (started
        on one channel it plays that channel's hand; see :meth:`_start_pair`)."""
        db = self.db
        fps = channel.cfg.source.playback_fps
        key = self._stored_playback_name(key)
        if db.has_animation(key):  # named as stored (the lookup may ignore case)
            animation = db.get_animation(key)
            times, poses = animation.sample_hands(fps=fps, speed=1.0)
            return PlaybackSource(animation.key, times, poses, loop=loop, speed=speed, hold_fps=fps)
        if db.has_gesture(key):
            gesture = db.get_gesture(key)
            return PlaybackSource(gesture.key, np.zeros(1), gesture.poses, loop=True, hold_fps=fps)
        raise ConfigError(f"playback: no gesture or animation named {key!r} in the database")

    def _stored_playback_name(self, key: str) -> str:
        """The stored animation or gesture ``key`` means, as the command line reads names: the
        exact name, else its only case-insensitive match; a miss suggests a close name."""
        from vhand_live.db.names import resolve_name

        db = self.db
        try:
            if db.has_animation(key) or db.has_gesture(key):
                return key
            known = [a.key for a in db.list_animations()] + [g.key for g in db.list_gestures()]
            return resolve_name("gesture or animation", key, known)
        except DatabaseError as exc:  # not GROUP/NAME, or no such name
            raise ConfigError(f"playback: {exc}") from None

    def _two_handed_playback(self, spec: SourceSpec) -> bool:
        """True when ``spec`` plays a gesture or animation of the database that holds both
        hands (a missing name is not: making the source reports it)."""
        if spec.kind != "playback":
            return False
        db = self.db
        try:
            key = self._stored_playback_name(spec.target)
        except ConfigError:
            return False
        for has, get in ((db.has_animation, db.get_animation), (db.has_gesture, db.get_gesture)):
            if has(key):
                return len(get(key).hands) == 2
        return False

    def _start_pair(self, spec: SourceSpec, source: PlaybackSource | None = None) -> None:
        """Play a two-hand gesture or animation into both hand channels from one clock.

        As :meth:`set_source` for one hand: the playback is made and checked first; if it
        then fails to start, each hand's previous source is started again."""
        with self._commands:
            channels = list(self.channels.values())
            new = source or self._playback(
                spec.target,
                channels[0],
                loop=channels[0].cfg.source.playback_loop,
                speed=channels[0].cfg.source.playback_speed,
            )
            if set(new.hands) != set(self.channels):
                raise ConfigError(
                    f"{new.label} holds the {' and '.join(new.hands)} hand; both hands run"
                )
            old_specs = {c.hand: c.source_spec for c in channels}
            for channel in channels:
                self._release(channel)
                channel.pipeline.reset_smoothing()
            try:
                new.start_hands({c.hand: c.pipeline for c in channels})
            except Exception:
                new.stop()
                for channel in channels:
                    self._restore_source(old_specs[channel.hand], channel)
                raise
            for channel in channels:
                channel.source, channel.source_spec = new, spec
            log.info("right and left: source %s (one clock)", spec.label)

    def set_source(
        self,
        spec_text: str | SourceSpec,
        source: Source | None = None,
        *,
        hand: object = None,
    ) -> None:
        """Switch ``hand``'s channel (default: the only one) to another source, stopping its
        current one first.

        The new source is checked (:meth:`Source.prepare`) before the current one stops; if it
        then fails to start, the previous source is started again: a refused switch leaves the
        hand with the source it had. With two hands the observation stream is one socket:
        a second hand selecting it joins the running stream.
        """
        spec = spec_text if isinstance(spec_text, SourceSpec) else parse_source(spec_text, "source")
        with self._commands:
            channel = self.channel(hand, "set_source")
            current = channel.source
            if source is None and spec.kind == "observation":
                stream = self._observation_stream()
                if stream is not None and stream is current:
                    # selected again: keep the bound socket (closing it and binding anew races
                    # libzmq's asynchronous close of the listener); only the stream starts afresh
                    stream.restart_sequence()
                    channel.pipeline.reset_smoothing()
                    if self.router is not None:
                        self.router.reset()
                    log.info("source: %s (kept)", spec.label)
                    return
                if stream is not None:
                    self._release(channel)
                    channel.pipeline.reset_smoothing()
                    assert self.router is not None
                    self.router.add(channel.pipeline)
                    channel.source, channel.source_spec = stream, spec
                    log.info("%s: source %s (joined the other hand's)", channel.hand, spec.label)
                    return
            new = source if source is not None else self._make_source(spec, channel)
            if new is not None:
                try:
                    new.prepare()
                except BaseException:
                    new.stop()
                    raise
            old_spec = channel.source_spec
            self._release(channel)
            channel.pipeline.reset_smoothing()
            if new is None and self.publisher is not None:
                self.publisher.forget(channel.hand)
            if new is not None:
                try:
                    self._start_source(new, channel)
                except Exception:
                    new.stop()
                    self._restore_source(old_spec, channel)
                    raise
            channel.source, channel.source_spec = new, spec
            log.info(
                "source: %s" if len(self.channels) == 1 else f"{channel.hand}: source %s",
                spec.label,
            )

    def _observation_stream(self) -> ObservationSource | None:
        """The running observation source of any hand (there is at most one)."""
        for channel in self.channels.values():
            if isinstance(channel.source, ObservationSource):
                return channel.source
        return None

    def _release(self, channel: HandChannel) -> None:
        """Take ``channel``'s source away from it: stopped, unless the other hand still reads
        the same observation stream."""
        current = channel.source
        channel.source, channel.source_spec = None, SourceSpec("none")
        if self.router is not None:
            self.router.remove(channel.hand)
        if current is None:
            return
        if any(other.source is current for other in self.channels.values()):
            if isinstance(current, PlaybackSource):
                current.detach(channel.hand)  # the other hand of the pair plays on
            return
        current.stop()
        self._observe_released |= isinstance(current, ObservationSource)

    def _start_source(self, new: Source, channel: HandChannel) -> None:
        """Start ``new`` feeding ``channel`` (through the router for an observation stream
        when two hands run)."""
        if isinstance(new, ObservationSource) and self.router is not None:
            self.router.add(channel.pipeline)
            try:
                new.start(self.router)
            except BaseException:
                self.router.remove(channel.hand)
                raise
        else:
            new.start(channel.pipeline)
        if isinstance(new, ObservationSource):
            self.endpoints["observe"] = new.endpoint

    def _restore_source(self, spec: SourceSpec, channel: HandChannel) -> None:
        """Start a source of ``spec`` again after another failed to start (logged if not)."""
        if spec.kind == "none":
            return
        try:
            restored = self._make_source(spec, channel)
            if restored is not None:
                self._start_source(restored, channel)
        except VHandError as exc:
            log.error("the previous source %s could not be started again: %s", spec.label, exc)
            return
        channel.source, channel.source_spec = restored, spec
        log.warning("kept the previous source %s", spec.label)

    # ------------------------------------------------------------------ control commands
    def handle(self, cmd: str, fields: dict[str, Any]) -> Mapping[str, Any]:
        """Answer one control command (see :data:`COMMANDS`)."""
        method = getattr(self, f"cmd_{cmd}", None) if cmd in COMMANDS else None
        if method is None:
            raise ConfigError(f"unknown command {cmd!r}; expected one of: {', '.join(COMMANDS)}")
        with self._commands:
            result: Mapping[str, Any] = method(**fields)
            return result

    def status(self) -> dict[str, Any]:
        """The ``status`` reply (also printed by ``vhand status``): the first hand's fields at
        the top (the whole story with one hand), every hand's under ``hands``."""
        hands = {hand: channel.describe() for hand, channel in self.channels.items()}
        if len(self.channels) > 1:
            for hand, channel in self.channels.items():
                hands[hand]["stats"] = channel.stats.snapshot()
        idle: dict[str, Any] = {
            "hand": self.cfg.source.hand,
            "source": {"name": "none", "state": "none"},
            "stale": False,
            "seq": 0,
            "constraints": False,
            "smoothing": False,
        }
        first = next(iter(hands.values()), idle)
        # with two hands the daemon's own counters hold the shared stream only: the top-level
        # figures sum it and every hand's, so they are the daemon's whole traffic (with one
        # hand, its channel counts into the daemon's own)
        parts = [
            self.stats,
            *(c.stats for c in self.channels.values() if c.stats is not self.stats),
        ]
        stats = summed_snapshot(parts)
        stats["hands"] = list(self.channels)
        return {
            "hand": first["hand"],
            "source": first["source"],
            "stale": first["stale"],
            "seq": first["seq"],
            "hands": hands,
            "endpoints": dict(self.endpoints),
            "stats": stats,
            "constraints": first["constraints"],
            "camera_aligned": self._camera_aligned(),
            "aligned_camera": self._aligned_camera(),
            "smoothing": first["smoothing"],
            "twin": self.twin.describe() if self.twin is not None else {"state": "off"},
            "take": None
            if self.take is None
            else {
                "name": self.take.key,
                "frames": self.take.frames,
                "hands": list(self.take.hands),
                "capturing": self.take.capturing,
                "error": self.take.error or None,
            },
            "recording": self.recording,
        }

    def _camera_aligned(self) -> bool:
        """True once camera 0 is aligned with a vision camera (in the twin too, if one runs)."""
        pipeline = self.pipeline
        if pipeline is None or self.camera0.aligned is None:
            return False
        return self.twin is None or self._alignment_sent == self.camera0.version

    def _aligned_camera(self) -> dict[str, Any] | None:
        """The aligned camera 0 of the status reply: intrinsics, size, pose and its origin."""
        pipeline = self.pipeline
        camera = self.camera0.aligned if pipeline is not None else None
        if pipeline is None or camera is None:
            return None
        return {
            "K": camera.K.tolist(),
            "size": list(camera.size),
            "world_from_camera": camera.world_from_camera.tolist(),
            "pose_from": "observation" if self.camera0.from_observation else "movable camera",
        }

    def cmd_status(self) -> dict[str, Any]:
        return self.status()

    def cmd_shutdown(self) -> dict[str, Any]:
        self.stop_requested.set()
        return {"stopping": True}

    def _plays_both(self, hand: object, spec: SourceSpec) -> bool:
        """A command without ``hand`` while two hands run, naming a two-hand playback."""
        return hand is None and len(self.channels) == 2 and self._two_handed_playback(spec)

    def cmd_set_source(self, source: str, hand: str | None = None) -> dict[str, Any]:
        spec = parse_source(source, "set_source: source")
        if self._plays_both(hand, spec):
            self._start_pair(spec)
            return {"source": spec.label, "hand": None, "hands": list(self.channels)}
        channel = self.channel(hand, "set_source")
        self.set_source(spec, hand=channel.hand)
        reply: dict[str, Any] = {"source": channel.source_spec.label, "hand": channel.hand}
        if hand is None and isinstance(channel.source, PlaybackSource):
            self._note_one_sided(reply, channel.source, "set_source")
        return reply

    def cmd_play(
        self, name: str, loop: bool | None = None, speed: float = 1.0, hand: str | None = None
    ) -> dict[str, Any]:
        """Play a gesture or animation: into the hand named (its side of a two-hand one), or,
        without ``hand`` while two hands run, a two-hand one into both from one clock."""
        check_str(name, "play: name", plain=True, error=CONFIG_ERROR)
        spec = SourceSpec("playback", target=name)
        both = self._plays_both(hand, spec)
        channel = next(iter(self.channels.values())) if both else self.channel(hand, "play")
        src_cfg = channel.cfg.source
        loop = (
            src_cfg.playback_loop
            if loop is None
            else check_bool(loop, "play: loop", error=CONFIG_ERROR)
        )
        speed = check_number(speed, "play: speed", *PLAY_SPEED_RANGE, error=CONFIG_ERROR)
        src = self._playback(name, channel, loop=loop, speed=speed)
        if both:
            self._start_pair(spec, src)
        else:
            self.set_source(spec, source=src, hand=channel.hand)
        reply = {
            "source": src.label,
            "hand": None if both else channel.hand,
            "hands": list(src.playing_hands),
            "frames": len(src.times_s),
            "duration_s": src.duration_s,
        }
        if hand is None:
            self._note_one_sided(reply, src, "play")
        return reply

    def _note_one_sided(self, reply: dict[str, Any], src: PlaybackSource, cmd: str) -> None:
        """A two-hand playback started on a one-hand daemon: ``reply``'s ``note`` says which
        side is not played (else the missing hand goes unseen); the log says it once per
        playback, so a client that repeats the command does not flood it."""
        skipped = [h for h in src.hands if h not in src.playing_hands]
        if not skipped:
            return
        playing = " and ".join(src.playing_hands)
        reply["note"] = (
            f"{src.label} holds both hands but only the {playing} hand runs: the "
            f"{' and '.join(skipped)} side is not played (run both hands, [hands.{skipped[0]}], "
            "to see it)"
        )
        if src.label not in self._one_sided_logged:
            self._one_sided_logged.add(src.label)
            log.warning("%s: %s", cmd, reply["note"])

    def cmd_snapshot(
        self, group: str, name: str, overwrite: bool = False, hand: str | None = None
    ) -> dict[str, Any]:
        """Store the last published pose of the hand named as a gesture, or, without ``hand``
        while two hands run, both hands' as one two-hand gesture."""
        overwrite = check_bool(overwrite, "snapshot: overwrite", error=CONFIG_ERROR)
        both = hand is None and len(self.channels) == 2
        channels = list(self.channels.values()) if both else [self.channel(hand, "snapshot")]
        latest = {c.hand: c.pipeline.latest() for c in channels}
        published = {h: p for h, p in latest.items() if p is not None}
        if not published:
            raise DatabaseError("no pose has been published yet; nothing to snapshot")
        if len(published) < len(latest):
            (silent,) = set(latest) - set(published)
            (other,) = published
            raise DatabaseError(
                f"no pose of the {silent} hand has been published yet; nothing to snapshot "
                f"of both hands (hand = {other!r} stores the {other} hand alone)"
            )
        poses = {h: p.pose for h, p in published.items()}
        seqs = {h: p.seq for h, p in published.items()}
        # the size each hand's pose was made at: its [hands.X] size (not the store's default)
        sizes = {c.hand: c.cfg.model.size for c in channels}
        if not both:
            (only,) = poses
            gesture = self.db.save_gesture(
                group, name, poses[only], hand_size=hand_size(sizes[only]), overwrite=overwrite
            )
            return {
                "gesture": gesture.key,
                "hand": only,
                "seq": seqs[only],
                "angles_deg": gesture.pose.to_dict()["angles_deg"],
            }
        gesture = self.db.save_gesture(
            group, name, poses, hand_size=stored_sizes(sizes), overwrite=overwrite
        )
        return {
            "gesture": gesture.key,
            "hand": None,
            "hands": list(gesture.hands),
            "seq": seqs,
            "angles_deg": {h: p.to_dict()["angles_deg"] for h, p in gesture.poses.items()},
            **sizes_reply(gesture.hand_sizes),
        }

    def cmd_take_start(
        self, group: str, name: str, tolerance_deg: float = 1.0, hand: str | None = None
    ) -> dict[str, Any]:
        """Start capturing the hand named, or, without ``hand``, every hand that runs (two:
        a two-hand take)."""
        from vhand_live.db.names import check_name

        channels = (
            list(self.channels.values()) if hand is None else [self.channel(hand, "take_start")]
        )
        if self.take is not None:
            if not self.take.capturing:
                raise DatabaseError(
                    f"take {self.take.key} is stopped but not saved ({self.take.error}); "
                    "take_stop with another group/name saves it"
                )
            raise DatabaseError(f"a take is already running: {self.take.key}")
        if not channels:
            raise DatabaseError("take_start: no hand runs")
        check_name("group", group)
        check_name("take", name)
        # checked now: a tolerance the database refuses at take_stop would lose the take
        tolerance = check_number(
            tolerance_deg,
            "take_start: tolerance_deg",
            *TAKE_TOLERANCE_RANGE_DEG,
            error=CONFIG_ERROR,
        )
        if self.db.has_animation(f"{group}/{name}"):
            raise DatabaseError(f"animation {group}/{name} already exists")
        self.take = Take(group, name, tolerance, tuple(c.hand for c in channels))
        for channel in channels:
            channel.pipeline.add_sink("take", self.take.tracks[channel.hand].append)
        hands = list(self.take.hands)
        return {
            "take": self.take.key,
            "hand": hands[0] if len(hands) == 1 else None,
            "hands": hands,
        }

    def cmd_take_stop(self, group: str | None = None, name: str | None = None) -> dict[str, Any]:
        """Stop the take and save it (as ``group``/``name`` when given: a take whose save failed,
        e.g. because its name was taken meanwhile, stays in memory to be saved so)."""
        if self.take is None:
            raise DatabaseError("no take is running")
        return self._finish_take(group, name)

    def _finish_take(self, group: str | None = None, name: str | None = None) -> dict[str, Any]:
        from vhand_live.db.reduction import merge_hand_streams

        take = self.take
        assert take is not None
        for hand in take.hands:
            self.channels[hand].pipeline.remove_sink("take")
        take.stop()
        # a hand that published fewer than 2 frames (no source, say) is left out of the take
        tracks = {h: t for h, t in take.tracks.items() if len(t.stamps) >= 2}
        if not tracks:
            self.take = None
            counts = " and ".join(f"{len(t.stamps)}" for t in take.tracks.values())
            raise DatabaseError(f"take {take.key} captured {counts} frame(s); need 2")
        times: np.ndarray
        poses: HandPose | dict[Hand, HandPose]
        if len(tracks) == 1:
            hand, track = next(iter(tracks.items()))
            times, poses = np.asarray(track.stamps), track.poses(hand)
        else:
            times, poses = merge_hand_streams(
                {h: (np.asarray(t.stamps), t.poses(h)) for h, t in tracks.items()}
            )
        # the size each hand's poses were made at: its [hands.X] size (not the store's default)
        sizes = {h: self.channels[h].cfg.model.size for h in tracks}
        group, name = group or take.group, name or take.name
        try:
            anim = self.db.save_take(
                group,
                name,
                times,
                poses,
                tolerance_deg=take.tolerance_deg,
                source=take.source,
                hand_size=stored_sizes(sizes),
            )
        except VHandError as exc:
            take.error = str(exc)  # the frames stay: take_stop can save them under a new name
            raise
        self.take = None
        return {
            "animation": f"{group}/{name}",
            "hands": list(tracks),
            "frames": {h: len(t.stamps) for h, t in tracks.items()}
            if len(take.tracks) > 1
            else len(next(iter(tracks.values())).stamps),
            "keyframes": len(anim.keyframes),
            "duration_s": round(float(times[-1] - times[0]), 3),
            **sizes_reply(anim.hand_sizes),
        }

    def _save_take_on_close(self) -> None:
        """Save the take at shutdown; under a fresh name if its own is refused (e.g. taken
        meanwhile by another process), so that a captured take is not lost."""
        take = self.take
        assert take is not None
        try:
            self._finish_take()
            return
        except VHandError as exc:
            if self.take is None:  # nothing to save (fewer than 2 frames)
                log.error("the take could not be saved: %s", exc)
                return
            first_error = exc
        fallback = f"{take.name[:40]}-unsaved-{time.strftime('%Y%m%d-%H%M%S')}"
        try:
            saved = self._finish_take(take.group, fallback)
        except VHandError as exc:
            log.error("the take %s could not be saved: %s; then: %s", take.key, first_error, exc)
            return
        log.error(
            "take %s was refused (%s); saved as %s", take.key, first_error, saved["animation"]
        )

    def cmd_record_start(self, **fields: Any) -> dict[str, Any]:
        from vhand_live.daemon.twin import recording_params

        if self.recording is not None:
            raise ConfigError(f"a recording is already running in {self.recording}")
        checked = check_record_fields(
            fields,
            self.recording_root,
            self.recording_allowed,
            default_name=time.strftime("rec-%Y%m%d-%H%M%S"),
        )
        params = recording_params(self.cfg.recording, checked, twin_size=self.cfg.twin.size)
        started_here = self.twin is None
        if started_here:
            # recordings need the renderer even when the twin's display is off
            self._start_twin(display=False)
        assert self.twin is not None
        try:
            # the recorder starts its encoder processes before it answers
            reply = self._ready_twin().request(
                "record_start", timeout_s=RECORD_START_TIMEOUT_S, **params
            )
        except VHandError:
            if started_here:  # refused: do not leave a renderer running that nobody asked for
                self.twin.stop()
                self.twin = None
            raise
        self.recording = str(reply["path"])
        return reply

    def cmd_record_stop(self) -> dict[str, Any]:
        if self.recording is None or self.twin is None:
            raise ConfigError("no recording is running")
        self.recording = None
        return self.twin.record_stop()

    def cmd_set_pose(self, **fields: Any) -> dict[str, Any]:
        """Hold a pose set by hand (see :mod:`vhand_live.daemon.manual`); switches to the
        ``manual`` source unless it is active. Replies with the published (projected) pose."""
        from vhand_live.daemon.manual import ManualSource, manual_pose

        # one hand: a pose of the other hand is accepted and mirrored (see manual_pose)
        channel = self.channel(fields.get("hand") if len(self.channels) > 1 else None, "set_pose")
        source, pipeline = channel.source, channel.pipeline
        manual = source if isinstance(source, ManualSource) else None
        base = manual.pose if manual is not None else self._current_pose(channel)
        pose = manual_pose(fields, base)
        if manual is None:
            manual = ManualSource(pose, hold_fps=channel.cfg.source.playback_fps)
            self.set_source(SourceSpec("manual"), source=manual, hand=channel.hand)
        latest = pipeline.latest() if manual.set_pose(pose, pipeline) else None
        if latest is None:
            raise PoseError("set_pose: the pipeline dropped the pose (see the daemon's log)")
        return {
            "source": manual.label,
            "seq": latest.seq,
            "angles_deg": latest.pose.to_dict()["angles_deg"],
            "corrections_deg": dict(latest.corrections_deg),
        }

    def cmd_haptics(self, **fields: Any) -> dict[str, Any]:
        """Force feedback / a haptic pulse to the glove (see :func:`control.haptics`)."""
        from vhand_live.daemon.control import haptics

        channel = self.channel(fields.get("hand") if len(self.channels) > 1 else None, "haptics")
        return haptics(channel.source, fields, hand=channel.hand)

    def cmd_set_camera(self, id: int, **fields: Any) -> dict[str, Any]:
        # every field checked before the twin applies any: a refused command moves nothing
        camera_id, checked = check_camera_fields(id, fields)
        if self.twin is None:
            raise ConfigError("set_camera: the twin is off (started with --no-render)")
        reply = self._ready_twin().set_camera(camera_id, checked)
        if camera_id == 0:
            # observations without their own camera pose are placed relative to camera 0
            self.camera0.moved(reply["camera"])
        return reply


def stored_sizes(sizes: Mapping[Hand, str]) -> dict[Hand, HandSize]:
    """The ``{hand: HandSize}`` a database row of ``sizes``' hands keeps: each hand's own
    configured size (``[model]`` / ``[hands.X] size``)."""
    return {hand: hand_size(size) for hand, size in sizes.items()}


def sizes_reply(sizes: Mapping[Hand, HandSize]) -> dict[str, Any]:
    """The reply's ``hand_sizes`` of a two-hand row (``{right, left}``, each ``{length_mm,
    breadth_mm}`` as in the ``vhand.gestures/1`` document); nothing for one hand."""
    from vhand_live.db.interchange import sizes_entry

    entry = sizes_entry(sizes)
    return {"hand_sizes": entry["hand_sizes"]} if "hand_sizes" in entry else {}
