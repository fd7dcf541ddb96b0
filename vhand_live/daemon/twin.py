"""The live twin: renders the latest published pose, in a glfw window or offscreen; recordings.

The twin runs in a **separate process** so that OpenGL work (llvmpipe rasterises on the CPU and
holds the interpreter lock through each call) can never delay the publisher. The process
subscribes to the daemon's own PUB endpoint, drains whatever arrived and renders only the newest
pose (never a backlog of stale ones) at ``twin.fps``. It shows up to five display areas in a
window when a display exists and ``headless`` is off, and renders offscreen otherwise.

Recordings happen in the same process, through the recorder's live clock
(:class:`vhand_live.recorder.LiveRecorder`, a bounded queue with background writers): each
recorded frame is the newest pose rendered from the recording's cameras at ``recording.fps``.

Two hands: the twin keeps the newest pose of each hand it hears (one-hand daemons publish on
topic ``pose``, two hand channels on ``pose/right`` and ``pose/left``; the SUB's ``pose`` prefix
takes them all) and draws both once both have been heard, a hand without a root of its own in
the natural posture (:func:`vhand_live.render.placement.place_pair`); a recording started while
two hands are shown is a two-hand recording. Each hand is drawn, and its keypoints recorded, at
its own size (``hand_size`` a per-hand map: the daemon's ``[hands.X] size``).
:meth:`_TwinProcess.show` is the entry point: one pose (the one-hand call) or a ``{"right": pose,
"left": pose}`` map.

The daemon talks to the process through a pipe: ``status``, ``record_start``, ``record_stop``,
``set_camera``, ``align_camera`` and ``stop``; every request gets one reply ``{"ok": ..., ...}``.
The process first opens its renderer and (when it shows the twin) renders the rest pose once,
building the skin mesh and loading or compiling its kernels, then says it is ready; requests
wait for that (up to ``START_TIMEOUT_S``), ``status`` does not (it reports ``starting``).

A recording is finalised (its manifest's ``status`` final, the reserve file gone, the encoder's
shared memory released) on every way the process ends but SIGKILL: ``record_stop``, reaching
``max_frames`` (the process closes it on its own), the daemon's ``stop``, the daemon's pipe
closing, and SIGTERM to the process (systemd stops a service by sending SIGTERM to its whole
process group, so the twin may hear it before the daemon does).

``align_camera`` replaces the movable camera (camera 0) by the vision camera the daemon aligned
it with (paper section 5, output-platform step (1)): the twin then shows the estimate from the
vision camera's viewpoint, and recordings store that camera (scaled to their image size).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import gc
import logging
import multiprocessing as mp
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import asdict
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from vhand_live.checks import CONFIG_ERROR, check_bool, check_int, check_number
from vhand_live.daemon.config import RecordingConfig, TwinConfig
from vhand_live.errors import ConfigError, RecordingError, RenderError, VHandError
from vhand_live.model.pose import Hand

log = logging.getLogger(__name__)

REPLY_TIMEOUT_S = 5.0
# Opening the renderer and building the skin mesh take ~2 s warm; with an empty numba cache the
# first run also compiles kernels, on a busy two-core machine for tens of seconds.
START_TIMEOUT_S = 120.0
# Writing the queued frames and the final manifest of a recording.
FINALISE_TIMEOUT_S = 30.0
_READY_ID = 0  # the id of the process's one unsolicited message, "ready"
# how often the twin reads (without decoding) what arrived between frames (twin loop)
COLLECT_EVERY_S = 0.005
TWIN_NICENESS = 5  # ``[twin] priority = "low"``: the twin's threads at the daemon's nice + this


def set_priority(priority: str) -> str:
    """Put every thread of this process at ``priority`` (``[twin] priority``); returns what
    was applied, ``"idle"``, ``"low"`` or ``"normal"`` (a class the system refuses falls back
    to the next one, logged).

    Every thread of the process (:mod:`vhand_live.process_priority`): there is one before
    this call, numpy's import starts OpenBLAS's worker threads while the spawned process
    unpickles its arguments (an ``os.nice`` here lowered the calling thread only and left that
    one at nice 0); the renderer's and ZeroMQ's threads, started afterwards, inherit it.
    """
    from vhand_live.process_priority import idle_threads, renice_threads

    if priority == "normal":
        return "normal"
    if priority == "idle" and hasattr(os, "SCHED_IDLE"):
        try:
            idle_threads()
            return "idle"
        except OSError as exc:
            log.warning(
                "the twin cannot use the idle scheduling class (%s); nice +%d instead",
                exc,
                TWIN_NICENESS,
            )
    try:
        renice_threads(TWIN_NICENESS)
    except OSError as exc:
        log.warning("the twin cannot lower its priority (%s); it runs as the daemon", exc)
        return "normal"
    return "low"


def next_frame_due(due: float, now: float, period_s: float) -> float:
    """When the frame after the one due at ``due`` is due, drawn at ``now`` (>= ``due``).

    On the frame clock: a frame drawn late shortens the wait for the next, so the twin draws
    ``twin.fps`` frames a second (counting the next period from the late wake-up drew ~28 a
    second at 30 fps); a frame more than a period late skips the missed ones instead of drawing
    them back to back."""
    if now - due >= period_s:
        return now + period_s
    return due + period_s


def render_thread_environment(threads: int) -> dict[str, str]:
    """The environment for ``[twin] render_threads`` raster threads of Mesa's llvmpipe (the
    CPU rasteriser; a GPU driver ignores it): ``LP_NUM_THREADS``, which Mesa reads when the
    renderer opens its context."""
    from vhand_live.render import RASTER_THREADS_ENV

    return {RASTER_THREADS_ENV: str(int(threads))}


def has_display() -> bool:
    """True when a window could open (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class LiveTwin:
    """The daemon's handle on the twin process.

    Parameters
    ----------
    cfg : the ``[twin]`` section.
    pub_endpoint : the daemon's bound PUB endpoint (the process subscribes to it).
    hand_size : hand size preset of the rendered mesh, or a ``{"right": preset, "left":
        preset}`` map of each hand's own (a daemon's two hand channels).
    display : False renders offscreen only and draws no display areas (recording-only twin).
    hand : the hand whose skin mesh the process builds while it starts.
    """

    def __init__(
        self,
        cfg: TwinConfig,
        pub_endpoint: str,
        *,
        hand_size: str | Mapping[Hand, str],
        display: bool = True,
        curve: tuple[bytes, bytes, bytes] | None = None,
        hand: Hand = "right",
    ) -> None:
        self.cfg = cfg
        self.pub_endpoint = pub_endpoint
        self.hand_size = hand_size if isinstance(hand_size, str) else dict(hand_size)
        self.display = display
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._lock = threading.Lock()
        self._process = ctx.Process(
            target=twin_main,
            args=(asdict(cfg), pub_endpoint, self.hand_size, display, child, curve, hand),
            name="vhand-twin",
            daemon=True,
        )
        self._child = child
        self._next_id = 0
        self.ready = False

    def start(self) -> None:
        self._process.start()
        self._child.close()

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> bool:
        """Wait until the process has its renderer (True), or ``timeout_s`` passed (False);
        raises :class:`RenderError` if the process ended."""
        with self._lock:
            return self._wait_ready(timeout_s)

    def _wait_ready(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not self.ready:
            try:
                if not self._conn.poll(max(0.0, min(0.1, deadline - time.monotonic()))):
                    if not self._process.is_alive():
                        raise RenderError(
                            f"the twin process ended while starting "
                            f"(exit code {self._process.exitcode})"
                        )
                    if time.monotonic() >= deadline:
                        return False
                    continue
                reply_id, _ = self._conn.recv()
            except (OSError, EOFError) as exc:
                raise RenderError(f"lost the twin process while it started: {exc}") from None
            if reply_id == _READY_ID:
                self.ready = True
        return True

    def request(
        self,
        cmd: str,
        timeout_s: float = REPLY_TIMEOUT_S,
        start_timeout_s: float = START_TIMEOUT_S,
        **fields: Any,
    ) -> dict[str, Any]:
        """One request to the process; raises :class:`RenderError` if it is gone or silent.

        Before the process is ready the request first waits for it (``start_timeout_s``)."""
        with self._lock:
            if not self._process.is_alive():
                raise RenderError(
                    f"the twin process is not running (exit code {self._process.exitcode})"
                )
            if not self._wait_ready(start_timeout_s):
                raise RenderError(
                    "the twin process is still starting"
                    if start_timeout_s < START_TIMEOUT_S
                    else f"the twin process did not start in {start_timeout_s:g} s"
                )
            self._next_id += 1
            request_id = self._next_id
            deadline = time.monotonic() + timeout_s
            try:
                self._conn.send((request_id, cmd, fields))
                while True:
                    # a reply to an earlier request that timed out is skipped
                    if not self._conn.poll(max(0.0, deadline - time.monotonic())):
                        raise RenderError(
                            f"the twin process did not answer {cmd!r} in {timeout_s} s"
                        )
                    reply_id, reply = self._conn.recv()
                    if reply_id == request_id:
                        break
            except (OSError, EOFError) as exc:
                raise RenderError(f"lost the twin process: {exc}") from None
        if not reply.get("ok"):
            raise RenderError(str(reply.get("error", f"twin {cmd} failed")))
        reply.pop("ok")
        return reply

    def describe(self) -> dict[str, Any]:
        """The process's ``status`` reply; ``{"state": "starting"}`` while it starts."""
        starting = {"state": "starting", "frames": 0, "recording": None}
        try:
            if not self.ready:
                # a request waiting for the start holds the lock: do not queue behind it
                if not self._lock.acquire(blocking=False):
                    return starting
                try:
                    if not self._wait_ready(0.0):
                        return starting
                finally:
                    self._lock.release()
            return self.request("status", timeout_s=1.0)
        except RenderError as exc:
            return {"state": "failed", "error": str(exc)}

    def record_start(self, params: dict[str, Any]) -> dict[str, Any]:
        return self.request("record_start", **params)

    def record_stop(self) -> dict[str, Any]:
        return self.request("record_stop", timeout_s=FINALISE_TIMEOUT_S)

    def set_camera(self, camera_id: int, fields: dict[str, Any]) -> dict[str, Any]:
        return self.request("set_camera", id=camera_id, **fields)

    def align_camera(self, camera: dict[str, Any]) -> dict[str, Any]:
        """Make ``camera`` (a ``Camera.to_dict`` entry) the twin's movable camera.

        Does not wait for a starting process (the daemon's watchdog thread calls it, and
        retries): raises :class:`RenderError` until the process is ready."""
        return self.request("align_camera", start_timeout_s=0.0, camera=camera)

    def stop(self, timeout_s: float = FINALISE_TIMEOUT_S) -> dict[str, Any] | None:
        """Stop the process (finalising a running recording); returns its last recording summary.

        A process that is still starting, or already stopping on its own (it got SIGTERM too),
        is not asked: it is given ``timeout_s`` to finish (SIGTERM makes it finalise, as the
        ``stop`` request does), and only then killed.
        """
        summary = None
        if self._process.is_alive():
            ready = False
            with contextlib.suppress(RenderError), self._lock:
                ready = self._wait_ready(0.0)
            if ready and self._process.is_alive():
                with contextlib.suppress(RenderError):
                    summary = self.request("stop", timeout_s=timeout_s).get("recording")
            else:
                self._process.terminate()
            self._process.join(timeout=timeout_s)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(timeout=timeout_s)
            if self._process.is_alive():
                log.error("the twin process did not stop in %.0f s; killing it", 2 * timeout_s)
                self._process.kill()
                self._process.join(timeout=5.0)
        self._conn.close()
        return summary


def recording_params(
    cfg: RecordingConfig, fields: dict[str, Any], *, twin_size: tuple[int, int]
) -> dict[str, Any]:
    """The ``record_start`` fields checked and completed from the ``[recording]`` section; the
    image size defaults to ``recording.size``, else the twin's (``twin_size``)."""
    known = {
        "dir", "name", "cameras", "size", "fps", "max_frames", "prefix", "force", "depth", "masks",
    }  # fmt: skip
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"record_start: unknown field(s) {unknown}; expected {sorted(known)}")
    cameras = fields.get("cameras", list(cfg.cameras))
    if isinstance(cameras, str):
        try:
            cameras = [int(c) for c in cameras.split(",") if c.strip()]
        except ValueError:
            raise ConfigError(f"record_start: cameras must be ids 0..8, got {cameras!r}") from None
    if (
        not isinstance(cameras, list)
        or not cameras
        or not all(isinstance(c, int) and 0 <= c <= 8 for c in cameras)
    ):
        raise ConfigError(f"record_start: cameras must be ids 0..8, got {cameras!r}")
    size = fields.get("size", list(cfg.size or twin_size))
    if isinstance(size, str):
        try:
            size = [int(v) for v in size.lower().split("x")]
        except ValueError:
            raise ConfigError(
                f"record_start: size must be [width, height] or 'WxH', got {size!r}"
            ) from None
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and v > 0 for v in size)
    ):
        raise ConfigError(f"record_start: size must be [width, height] or 'WxH', got {size!r}")
    fps = check_number(
        fields.get("fps", cfg.fps), "record_start: fps", 0.0, above=True, error=CONFIG_ERROR
    )
    max_frames = check_int(
        fields.get("max_frames", cfg.max_frames), "record_start: max_frames", 0, error=CONFIG_ERROR
    )
    name = fields.get("name") or _dt.datetime.now().strftime("rec-%Y%m%d-%H%M%S")
    if not isinstance(name, str) or "/" in name or name in (".", ".."):
        raise ConfigError(f"record_start: name must be a folder name, got {name!r}")
    folder = Path(str(fields.get("dir", cfg.dir))) / name
    images = {}
    for key in ("depth", "masks"):
        images[key] = check_bool(
            fields.get(key, getattr(cfg, key)), f"record_start: {key}", error=CONFIG_ERROR
        )
    return {
        "folder": str(folder.resolve()),
        "cameras": cameras,
        "size": size,
        "fps": float(fps),
        "max_frames": max_frames,
        "prefix": str(fields.get("prefix", "live")),
        "force": bool(fields.get("force", False)),
        **images,
    }


def camera_at_size(camera: Any, size: tuple[int, int] | list[int]) -> Any:
    """``camera`` (a render ``Camera``) for another image size: the same view scaled, i.e. the
    focal length scaled with the height and the principal point with the image (pixel centres:
    ``c' = (c + 0.5) * s - 0.5``), unlike ``Camera.resized``, which re-centres it."""
    from vhand_live.render.camera import Camera

    w, h = camera.size
    sx, sy = size[0] / w, size[1] / h
    cx, cy = camera.principal_px
    f = camera.focal_px * sy
    entry = camera.to_dict()
    entry.update(
        size=[int(size[0]), int(size[1])],
        K=[[f, 0.0, (cx + 0.5) * sx - 0.5], [0.0, f, (cy + 0.5) * sy - 0.5], [0.0, 0.0, 1.0]],
    )
    entry.pop("projection", None)
    entry.pop("fov_y_deg", None)
    return Camera.from_dict(entry)


def _replace_camera(rig: Any, camera: Any) -> None:
    """Put ``camera`` in ``rig`` in place of the camera with its id."""
    for i, cam in enumerate(rig.cameras):
        if cam.id == camera.id:
            rig.cameras[i] = camera
            return
    raise ConfigError(f"no camera with id {camera.id} in the twin's rig")


# ------------------------------------------------------------------------------------ the process
class _TwinProcess:
    """What runs inside the twin process (see the module docstring)."""

    def __init__(
        self,
        cfg: dict[str, Any],
        pub: str,
        hand_size: str | Mapping[Hand, str],
        display: bool,
        conn: Connection,
        curve: tuple[bytes, bytes, bytes] | None = None,
    ) -> None:
        import zmq

        from vhand_live.client import PoseStream
        from vhand_live.model.skeleton import hand_sizes
        from vhand_live.render.camera import CameraRig

        self.cfg = cfg
        self.conn = conn
        # each hand drawn, and its keypoints recorded, at its own size
        self.hand_sizes = hand_sizes(hand_size)
        self.hand_size = self.hand_sizes["right"]
        self.display = display
        self.size = tuple(cfg["size"])
        self.cameras = list(cfg["cameras"])
        self.period_s = 1.0 / float(cfg["fps"])
        self.rig = CameraRig.default(size=self.size)
        self.ctx = zmq.Context()
        # every hand's poses (topic pose, pose/right, pose/left): the twin draws both hands
        self.stream = PoseStream(
            pub,
            context=self.ctx,
            receive_hwm=100,
            curve_server_key=None if curve is None else curve[0],
            curve_client_keys=None if curve is None else (curve[1], curve[2]),
        )
        self.renderer: Any = None
        self.window = False
        self.state = "starting"
        self.frames = 0
        self.latest: Any = None  # the newest pose message of any hand
        self.shown: dict[Hand, Any] = {}  # side -> (single pose, its message or None)
        self.latest_seq = -1  # counts changes to what is shown
        self.drawn_seq = -1
        self.camera_moved = False
        self.camera_aligned = False
        self.camera_set = False  # a set_camera request changed the rig
        self.recording: dict[str, Any] | None = None
        self.finished: dict[str, Any] | None = None  # a recording closed at its max_frames
        self.last_summary: dict[str, Any] | None = None
        self.running = True
        self.priority = "normal"  # what set_priority applied (twin_main sets it)

    # -- rendering
    def open_renderer(self) -> None:
        from vhand_live.render import Renderer

        if self.display and not self.cfg["headless"] and has_display():
            try:
                self.renderer = Renderer.windowed(
                    (2 * self.size[0], self.size[1]),
                    title="vhand-live twin",
                    hand_size=self.hand_size,
                )
                self._configure_renderer(self.renderer)
                self.window = True
                self.state = "window"
                return
            except RenderError as exc:
                log.warning("no twin window (%s); rendering offscreen", exc)
        self.renderer = Renderer.offscreen(self.size, hand_size=self.hand_size)
        self._configure_renderer(self.renderer)
        self.state = "offscreen"

    def _configure_renderer(self, renderer: Any) -> None:
        """What every renderer of the twin draws with: each hand's size, and on a CPU
        rasteriser the frame in ``[twin] frame_pieces`` pieces (``Renderer.set_frame_pieces``:
        the twin shares those cores with the hot path; a GPU needs no pieces)."""
        renderer.set_hand_sizes(self.hand_sizes)
        if renderer.cpu_rasteriser:
            renderer.set_frame_pieces(int(self.cfg["frame_pieces"]))

    def warm_up(self, hand: Hand) -> None:
        """Render the rest pose once, unshown: the skin mesh is built and the render and
        recorder kernels are loaded (or compiled) before the first live pose needs them."""
        from vhand_live.model.pose import HandPose
        from vhand_live.recorder import png

        rest = HandPose.rest(hand=hand)
        outputs = self.renderer.render(rest, self.rig, cameras=[0], outputs=("rgb", "depth"))
        depth = outputs[0].depth_m
        if depth is not None:
            png.depth_to_mm(depth)

    def drain(self) -> None:
        """Show the newest pose message of each hand that arrived (only those are decoded)."""
        for msg in self.stream.newest().values():
            self.show(msg.pose, msg)

    def show(self, poses: Any, message: Any = None) -> None:
        """Set what the twin draws next: one pose (a ``HandPose``, as a one-hand daemon gives)
        or a ``{"right": pose, "left": pose}`` map. A side given replaces that hand's pose; the
        other hand keeps its last one. ``message`` is the wire message the pose came in (its
        ``seq`` and ``stamp`` go into recordings)."""
        from vhand_live.render.renderer import hand_instances

        before = len(self.shown)
        for side, pose in hand_instances(poses):
            self.shown[side] = (pose[0], message)
        if before < 2 <= len(self.shown) and not (self.camera_set or self.camera_aligned):
            # a pair stands a shoulder width apart: the two-hand rig frames both (a rig the
            # user moved or aligned is kept as it is)
            from vhand_live.render.placement import pair_rig

            self.rig = pair_rig(self.size)
            self.camera_moved = True
        if message is not None:
            self.latest = message
        elif self.latest is None:
            self.latest = True  # something to draw, without a message
        self.latest_seq += 1

    def drawable(self) -> Any:
        """What :meth:`draw` renders: the one pose, or both hands placed as a pair."""
        from vhand_live.render.placement import place_pair

        if len(self.shown) == 1:
            return next(iter(self.shown.values()))[0]
        return place_pair({side: pose for side, (pose, _) in self.shown.items()})

    def draw(self) -> None:
        from vhand_live.render.renderer import default_layout

        if self.latest is None or (self.drawn_seq == self.latest_seq and not self.camera_moved):
            return
        pose = self.drawable()
        if self.window:
            r = self.renderer
            views = default_layout(r.framebuffer_size(), self.cameras)
            r.draw_views(pose, self.rig, views)
            r.swap_buffers()
        elif self.display:
            self.renderer.render(pose, self.rig, cameras=self.cameras)
        self.drawn_seq = self.latest_seq
        self.camera_moved = False
        self.frames += 1

    # -- recording
    def record_start(
        self,
        folder: str,
        cameras: list[int],
        size: list[int],
        fps: float,
        max_frames: int,
        prefix: str,
        force: bool,
        depth: bool = False,
        masks: bool = False,
    ) -> dict[str, Any]:
        """Start a recording; ``depth`` and ``masks`` also write those images (depth is always
        rendered: the keypoints' visibility is decided against it, as offline)."""
        from vhand_live.recorder import LiveRecorder

        if self.recording is not None:
            raise ConfigError(f"a recording is already running in {self.recording['folder']}")
        self.finished = None
        rig = self.rig.with_size(size)
        if self.camera_aligned:
            _replace_camera(rig, camera_at_size(self.rig.by_id(0), size))
        recorder = LiveRecorder(
            folder,
            rig,
            cameras,
            (int(size[0]), int(size[1])),
            prefix,
            hand_size=self.hand_size
            if self.hand_sizes["right"] == self.hand_sizes["left"]
            else self.hand_sizes,
            source={"daemon": "vhand serve"},
            depth=depth,
            masks=masks,
            force=force,
            hands=sorted(self.shown, reverse=True) if len(self.shown) > 1 else None,
        )
        self.recording = {
            "folder": str(recorder.folder),
            "recorder": recorder,
            "rig": rig,
            "cameras": cameras,
            "period_s": 1.0 / fps,
            "next_s": 0.0,
            "max_frames": max_frames,
            "last_seq": -1,
            "moved": False,
            "outputs": ("rgb", "depth", "mask") if masks else ("rgb", "depth"),
        }
        return {"path": str(recorder.folder)}

    def record_tick(self, now: float) -> None:
        rec = self.recording
        if rec is None or self.latest is None or now < rec["next_s"]:
            return
        if rec["max_frames"] and rec["recorder"].stats.submitted >= rec["max_frames"]:
            # every planned frame is handed over: finalise now, so that the manifest is
            # complete however the daemon ends later; record_stop then reports this summary
            self.finished = self._finalise()
            return
        rec["next_s"] = now + rec["period_s"]
        pose = self.drawable()
        outputs = self.renderer.render(
            pose, rec["rig"], cameras=rec["cameras"], outputs=rec["outputs"]
        )
        rec["recorder"].submit(
            None,  # the recorder's live clock stamps the frame
            pose,
            outputs,
            moved_cameras=rec["moved"],
            extra=self._message_fields(isinstance(pose, dict)),
        )
        rec["last_seq"] = self.latest_seq

    def _message_fields(self, per_hand: bool) -> dict[str, Any]:
        """A recorded frame's message fields: the message's own for one hand; for two, each
        field a ``{side: value}`` map of the hands' newest messages."""

        def fields(msg: Any) -> dict[str, Any]:
            if msg is None or msg is True:
                return {}
            return {
                "seq": msg.seq,
                "stamp": msg.stamp,
                "source": msg.source,
                "corrections_deg": msg.corrections_deg,
                "stale": msg.stale,
            }

        if not per_hand:
            return fields(next(iter(self.shown.values()))[1])
        by_side = {side: fields(msg) for side, (_, msg) in self.shown.items()}
        names = {name for f in by_side.values() for name in f}
        return {n: {side: f[n] for side, f in by_side.items() if n in f} for n in sorted(names)}

    def record_stop(self) -> dict[str, Any]:
        """Finalise the running recording (or report the one finalised at its ``max_frames``);
        raises the :class:`RecordingError` that stopped it (a full disk, say)."""
        if self.recording is not None:
            summary = self._finalise()
        elif self.finished is not None:
            summary, self.finished = self.finished, None
        else:
            raise ConfigError("no recording is running")
        if "error" in summary:
            raise RecordingError(str(summary["error"]))
        return summary

    def _finalise(self) -> dict[str, Any]:
        """Close the running recording: its queued frames and final manifest are written.

        A recording stopped (by ``record_stop``, ``stop`` or a signal) before it took its
        ``max_frames`` says ``interrupted`` in its manifest, else ``complete``. Never raises: a
        write error is in the summary's ``error``, as in the manifest's status (``failed``)."""
        rec = self.recording
        assert rec is not None
        self.recording = None
        recorder = rec["recorder"]
        short = bool(rec["max_frames"]) and recorder.stats.submitted < rec["max_frames"]
        summary: dict[str, Any] = {"path": rec["folder"]}
        try:
            summary.update(recorder.close(interrupted=short).as_dict())
        except VHandError as exc:
            log.error("recording %s: %s", rec["folder"], exc)
            summary.update(recorder.stats.as_dict(), error=str(exc))
        summary["status"] = _manifest_status(rec["folder"])
        self.last_summary = summary
        return summary

    def set_camera(self, id: int, **fields: Any) -> dict[str, Any]:
        """Move or re-aim a camera: ``position_m``, ``look_at_m``, ``fov_y_deg``, ``zoom``,
        ``orbit`` ``{axis, angle_deg}``, ``rotate`` ``{axis, angle_deg}``."""
        known = {"position_m", "look_at_m", "fov_y_deg", "zoom", "orbit", "rotate"}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ConfigError(f"set_camera: unknown field(s) {unknown}; expected {sorted(known)}")
        rigs = [self.rig] + ([self.recording["rig"]] if self.recording is not None else [])
        for rig in rigs:
            cam = rig.by_id(int(id))
            if "position_m" in fields:
                cam.move_to(fields["position_m"])
            if "look_at_m" in fields:
                cam.look_at(fields["look_at_m"])
            if "fov_y_deg" in fields:
                cam.fov_y_deg = float(fields["fov_y_deg"])
            if "zoom" in fields:
                cam.zoom(float(fields["zoom"]))
            for op in ("orbit", "rotate"):
                if op in fields:
                    spec = fields[op]
                    if not isinstance(spec, dict) or set(spec) != {"axis", "angle_deg"}:
                        raise ConfigError(
                            f"set_camera: {op} must be {{axis, angle_deg}}, got {spec!r}"
                        )
                    getattr(cam, op)(str(spec["axis"]), float(spec["angle_deg"]))
        self.camera_moved = True
        self.camera_set = True
        if self.recording is not None:
            self.recording["moved"] = True
        cam_dict: dict[str, Any] = self.rig.by_id(int(id)).to_dict()
        return {"camera": cam_dict}

    def align_camera(self, camera: dict[str, Any]) -> dict[str, Any]:
        """Camera 0 becomes ``camera`` (the aligned vision camera) in the display rig and in
        the running recording's rig (at the recording's size)."""
        from vhand_live.render.camera import Camera

        cam = Camera.from_dict(camera)
        if cam.id != 0:
            raise ConfigError(f"align_camera: only the movable camera 0 is aligned, got {cam.id}")
        _replace_camera(self.rig, cam)
        if self.recording is not None:
            rec_rig = self.recording["rig"]
            _replace_camera(rec_rig, camera_at_size(cam, rec_rig.by_id(0).size))
            self.recording["moved"] = True
        self.camera_aligned = True
        self.camera_moved = True
        return {"camera": cam.to_dict()}

    def status(self) -> dict[str, Any]:
        movable = self.rig.by_id(0)
        return {
            "state": self.state,
            "frames": self.frames,
            "fps": 1.0 / self.period_s,
            "priority": self.priority,
            "render_threads": int(self.cfg.get("render_threads", 0)),
            # what the renderer does (1 on a GPU), not only what was asked
            "frame_pieces": self.renderer.frame_pieces if self.renderer is not None else None,
            "cameras": self.cameras,
            "size": list(self.size),
            "window": self.window,
            "camera_aligned": self.camera_aligned,
            "hands": [side for side in ("right", "left") if side in self.shown],
            "movable_camera": {
                "K": movable.K.tolist(),
                "size": list(movable.size),
                "world_from_camera": movable.world_from_camera.tolist(),
            },
            "recording": self._recording_status(),
            "last_recording": self.last_summary,
        }

    def _recording_status(self) -> dict[str, Any] | None:
        """The running recording's counters; one that reached its ``max_frames`` and was
        finalised shows (``finished``, its manifest's ``status``) until ``record_stop``."""
        rec = self.recording
        if rec is not None:
            return {"path": rec["folder"], **rec["recorder"].stats.as_dict(), "finished": False}
        if self.finished is not None:
            return {**self.finished, "finished": True}
        return None

    # -- the loop
    def handle(self, cmd: str, fields: dict[str, Any]) -> dict[str, Any]:
        if cmd == "status":
            return self.status()
        if cmd == "record_start":
            return self.record_start(**fields)
        if cmd == "record_stop":
            return self.record_stop()
        if cmd == "set_camera":
            return self.set_camera(**fields)
        if cmd == "align_camera":
            return self.align_camera(**fields)
        if cmd == "stop":
            self.running = False
            if self.recording is None:
                return {"recording": self.finished}
            return {"recording": self._finalise()}
        raise ConfigError(f"twin: unknown request {cmd!r}")

    def serve_requests(self) -> None:
        if self.conn.poll(0):
            # a request sees the hands that run now (status, record_start's hands), not those
            # of the last frame
            self.drain()
        while self.conn.poll(0):
            try:
                request_id, cmd, fields = self.conn.recv()
            except (EOFError, OSError):
                self.running = False  # the daemon is gone
                return
            try:
                reply = {"ok": True, **self.handle(cmd, fields)}
            except (VHandError, ValueError, KeyError, TypeError) as exc:
                reply = {"ok": False, "error": str(exc)}
            except Exception as exc:  # a bug in one request must not end the twin
                log.exception("twin request %r failed", cmd)
                reply = {"ok": False, "error": f"internal error in {cmd}: {exc!r}"}
            self.conn.send((request_id, reply))

    def run(self, hand: Hand = "right") -> None:
        try:
            self.open_renderer()
            if self.display:
                # a recording-only twin starts on demand inside record_start: that command
                # answers first, and the first recorded frame builds the mesh
                self.warm_up(hand)
            # what start-up allocated lives as long as the twin: out of the collector's scans,
            # so that a collection (one pass over every object) stays as short as a frame's piece
            gc.collect()
            gc.freeze()
        except VHandError as exc:
            self.state = f"failed: {exc}"
            log.error("the twin cannot render: %s", exc)
        with contextlib.suppress(OSError):  # a daemon gone meanwhile: the loop sees EOF
            self.conn.send((_READY_ID, {"ok": True, "state": self.state}))
        next_frame = time.monotonic()
        while self.running:
            self.serve_requests()
            if self.renderer is None:
                time.sleep(0.05)
                continue
            # read what arrived (short, every COLLECT_EVERY_S); decode only for what is drawn
            self.stream.collect()
            now = time.monotonic()
            frame_due = now >= next_frame
            if frame_due or (self.recording is not None and now >= self.recording["next_s"]):
                self.drain()
                self.renderer.between_pieces()  # decoding is a piece of the frame too
            if frame_due:
                next_frame = next_frame_due(next_frame, now, self.period_s)
                if self.window:
                    self.renderer.poll_events()
                    if self.renderer.should_close():
                        self.renderer.close()
                        self.open_window_closed()
                        continue
                self.draw()
            self.record_tick(now)
            # wait for the next frame (or recorded frame) or a request, not for each pose: a
            # frame shows the newest pose (drain() decodes only that one), and waking for every
            # message of a 1 kHz glove took a core's share from the daemon's hot path
            due = next_frame
            if self.recording is not None:
                due = min(due, self.recording["next_s"])
            # and read the stream every COLLECT_EVERY_S meanwhile: a frame's backlog of a 1 kHz
            # stream read in one go held the core ~1 ms (set_frame_pieces says why that
            # matters); a few messages at a time never do
            with contextlib.suppress(OSError):
                self.conn.poll(max(0.001, min(due - time.monotonic(), COLLECT_EVERY_S)))

    def open_window_closed(self) -> None:
        """The user closed the window: keep serving (recordings) offscreen."""
        from vhand_live.render import Renderer

        self.window = False
        self.display = False
        self.renderer = Renderer.offscreen(self.size, hand_size=self.hand_size)
        self._configure_renderer(self.renderer)
        self.state = "offscreen (window closed)"

    def close(self) -> None:
        if self.recording is not None:
            self._finalise()
        if self.renderer is not None:
            self.renderer.close()
        self.stream.close()
        self.ctx.term()


def twin_main(
    cfg: dict[str, Any],
    pub: str,
    hand_size: str | Mapping[Hand, str],
    display: bool,
    conn: Connection,
    curve: tuple[bytes, bytes, bytes] | None = None,
    hand: Hand = "right",
) -> None:
    """Entry point of the twin process."""
    import signal

    # the daemon handles Ctrl-C and tells the twin to stop; the twin must not die first
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s twin: %(message)s")
    # The pose stream is the product and the twin only shows it: on a machine with few cores
    # the twin must not hold the cores the hot path wakes up on (README, daemon performance).
    # Both before the renderer and the sockets exist, so that their threads inherit them.
    priority = set_priority(str(cfg.get("priority", "idle")))
    os.environ.update(render_thread_environment(int(cfg.get("render_threads", 0))))
    proc = _TwinProcess(cfg, pub, hand_size, display, conn, curve)
    proc.priority = priority

    def on_sigterm(signum: int, frame: object) -> None:
        # SIGTERM (alone, or to the whole process group as systemd sends it): leave the loop
        # and finalise the recording in close(), instead of dying with it half written
        proc.running = False

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        proc.run(hand)
    finally:
        proc.close()
        conn.close()


def _manifest_status(folder: str) -> str | None:
    """The ``status`` the recording's manifest on disk says (what a reader will see)."""
    import json

    from vhand_live.recorder.storage import MANIFEST_NAME

    try:
        status = json.loads((Path(folder) / MANIFEST_NAME).read_text(encoding="utf-8"))["status"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return str(status)
