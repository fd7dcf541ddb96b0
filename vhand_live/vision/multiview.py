"""``vhand vision --rig RIG.json INPUT...``: several synchronised cameras -> one fused observation.

Per instant: one frame from each input (matched by frame index, or by timestamp within a
tolerance), MediaPipe Hands on each view in a worker process, handedness voted across the
views (:func:`~vhand_live.vision.fusion.vote_hand`), and one ``vhand.observation/1`` with
``views`` (each view's undistorted keypoints and its rig camera) sent to the daemon, which
triangulates, drops disagreeing views and fits all views' pixels at once
(:mod:`vhand_live.vision.fitting`); a hand that one view alone saw goes as that camera's
one-view observation with MediaPipe's world landmarks. With ``local_fit`` the same fit runs in
this process.

Each worker reads and decodes its own views' frames (no image crosses a process boundary, only
the detections) and runs ahead by :data:`PREFETCH_FRAMES`, so the next instant's detection
overlaps this one's fusion. One graph per view (tracking state is per camera), by default one
worker per view. Scaling: an instant costs about the CPU time of its views' decoding and
MediaPipe plus the fusion; with a free core per worker it takes the slowest view's time; on C
free cores N views run at about C / N of one view's rate. Where other jobs take the cores,
what this process group gets is their share, whatever the number of workers (Linux shares the
CPU per session when ``sched_autogroup`` is on), so there the CPU per instant decides.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing as mp
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any, Final, Protocol, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError, DeviceError, VHandError
from vhand_live.model.pose import Hand
from vhand_live.vision.detector import HandDetection, select_hand
from vhand_live.vision.fusion import GroupPrior, dlt_points, group_hands, vote_hand
from vhand_live.vision.hand_identity import HandCandidate, HandIdentityTracker, TrackerConfig
from vhand_live.vision.observation import observation_frames
from vhand_live.vision.rig import Rig
from vhand_live.vision.sources import Frame, open_frames, source_kind
from vhand_live.wire import DEFAULT_OBSERVE, ObservationView, encode_observation

if TYPE_CHECKING:
    from vhand_live.vision.fitting import CameraView

log = logging.getLogger(__name__)
UInt8Array = NDArray[np.uint8]
FloatArray = NDArray[np.float64]

SYNC_MODES: Final = ("index", "time")
# Frames of different inputs are the same instant within this many seconds (``--sync time``):
# half a frame at 30 frames/s, so that each frame pairs with at most one of another input.
DEFAULT_TOLERANCE_S: Final = 1.0 / 60.0
# a worker that does not answer within this time is considered dead
WORKER_TIMEOUT_S: Final = 60.0


@dataclass
class MultiViewConfig:
    """Everything ``vhand vision --rig`` can be told."""

    rig: Rig
    inputs: Sequence[str]
    observe: str = DEFAULT_OBSERVE
    hand: str = "any"
    sync: str = "index"
    tolerance_s: float = DEFAULT_TOLERANCE_S
    static_images: bool | None = None
    model_complexity: int = 1
    min_detection_confidence: float = 0.5
    fps: float = 30.0
    limit: int | None = None
    local_fit: bool = False
    publish: bool = True
    hand_size: str | None = None
    connect_timeout_s: float = 2.0
    workers: int | None = None  # MediaPipe worker processes; None: one per view

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers!r}")
        if len(self.inputs) != len(self.rig):
            raise ConfigError(
                f"the rig has {len(self.rig)} cameras; give one INPUT per camera, in the rig's "
                f"order (got {len(self.inputs)})"
            )
        if self.sync not in SYNC_MODES:
            raise ConfigError(f"sync must be one of {', '.join(SYNC_MODES)}, got {self.sync!r}")
        if not self.tolerance_s > 0:
            raise ConfigError(f"the sync tolerance must be > 0 s, got {self.tolerance_s!r}")
        if self.hand not in ("right", "left", "any", "both"):
            raise ConfigError(f"hand must be right, left, any or both, got {self.hand!r}")


@dataclass
class InstantResult:
    """What happened at one instant.

    Attributes
    ----------
    index : the instant's number (0, 1, ...).
    detections : per view, the hand MediaPipe found there (None: none, or the frame missing);
        with ``hand="both"`` the first hand's detections.
    hand : the voted handedness, or None when no view saw a hand (``both``: the first hand).
    seq : the observation's ``seq`` when one was sent (or fitted locally).
    fitted : the local fit (``local_fit``), else None.
    hands : with ``hand="both"``, each published hand's :class:`HandInstant`, by side.
    stamp : the instant's observations' ``stamp`` (Unix seconds), None when nothing was seen.
    timings_s : seconds: wait (this process waiting for the instant's detections: what the
        workers did not get done while the previous instant was fused), read and detect (the
        slowest view's frame decoding and MediaPipe, wall clock in its worker), detect_cpu
        (MediaPipe's CPU time summed over the views), assign (``both``: grouping the views'
        hands), fuse_fit (local fit), publish.
    """

    index: int
    detections: list[HandDetection | None]
    hand: str | None = None
    seq: int | None = None
    fitted: Any = None
    timings_s: dict[str, float] = field(default_factory=dict)
    hands: dict[Hand, HandInstant] = field(default_factory=dict)
    stamp: float | None = None


@dataclass
class HandInstant:
    """One hand of a two-handed instant: its detection per view (None where that view did not
    see it), its observation's ``seq`` and its local fit (or None)."""

    detections: list[HandDetection | None]
    seq: int | None = None
    fitted: Any = None


# Identity tracking of a rig's hands runs on the triangulated wrist, in metres: a hand moving
# less than 5 cm between frames is cheap to keep on its track (at 30 frames/s, 1.5 m/s).
RIG_TRACKER: Final = TrackerConfig(gate=0.05)
# a hand seen by one view has no depth; its wrist is put on that view's ray at this distance
# from the camera when no hand was fused before (the virtual rig's cameras are ~0.5 m away)
DEFAULT_DEPTH_M: Final = 0.5


@dataclass
class HandHistory:
    """One side's hand at the last instant, as :func:`assign_hands` left it: its detection's
    undistorted pixels per view (None where that view did not see it; a keypoint the detection
    did not give stays non-finite, so that the next instant expects nothing there), which are
    also what the hand's observation carries, and its triangulated keypoints (None for a
    one-view hand)."""

    observed_px: list[FloatArray | None]
    points_m: FloatArray | None = None


def _project_px(K: FloatArray, camera_from_world: FloatArray, points_m: FloatArray) -> FloatArray:
    """(N, 2) pixels of world points (NaN behind the camera)."""
    pc = points_m @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = (pc @ K.T)[:, :2] / pc[:, 2:3]
    return np.where(pc[:, 2:3] > 0, px, np.nan)


def group_priors(
    per_view: Sequence[Sequence[CameraView]],
    history: dict[Hand, HandHistory],
    tracker: HandIdentityTracker,
    stamp: float,
) -> list[GroupPrior]:
    """Where each hand tracked at the last instant is expected in each view now: its last
    detection there moved by the tracker's predicted wrist motion (projected into the view),
    or, in a view that did not see it, its last triangulated keypoints moved by that motion.
    Sides whose track is stale give none."""
    priors = []
    for side, past in history.items():
        motion = tracker.prediction(side, stamp)
        if motion is None:
            continue
        last, predicted = np.asarray(motion[0], float), np.asarray(motion[1], float)
        expected: list[FloatArray | None] = []
        for i, views in enumerate(per_view):
            px = past.observed_px[i] if i < len(past.observed_px) else None
            if not views or (px is None and past.points_m is None):
                expected.append(None)
                continue
            K, cfw = views[0].K, views[0].camera_from_world
            if px is not None:
                shift = np.diff(_project_px(K, cfw, np.stack([last, predicted])), axis=0)[0]
                expected.append(px + (shift if np.all(np.isfinite(shift)) else 0.0))
            else:
                assert past.points_m is not None
                expected.append(_project_px(K, cfw, past.points_m + (predicted - last)))
        priors.append(GroupPrior(side, expected))
    return priors


def assign_hands(
    rig: Rig,
    found: Sequence[Sequence[HandDetection]],
    tracker: HandIdentityTracker,
    stamp: float,
    last_depth_m: dict[int, float] | None = None,
    history: dict[Hand, HandHistory] | None = None,
) -> dict[Hand, list[HandDetection | None]]:
    """Up to two hands of one instant from every view's detections (up to two per view).

    The views' detections are grouped by geometric agreement
    (:func:`~vhand_live.vision.fusion.group_hands`), each group's handedness is voted
    across its views (:func:`vote_hand`), and :class:`HandIdentityTracker` gives each group its
    side from the triangulated wrist (metres, :data:`RIG_TRACKER`) and shape across instants,
    with the vote as the claim. Returns, per side, the detection of each view (None where that
    view did not see that hand), relabelled with the side. ``last_depth_m`` (camera index ->
    distance of the last fused wrist) is read and updated to place one-view hands.
    ``history`` (side -> :class:`HandHistory`) is read and replaced: the last instant's hands,
    expected where the tracker predicts them (:func:`group_priors`), open the groups, so that a
    detection that tracked a hand in its view stays with it where the hands overlap and their
    detections of different hands agree geometrically; MediaPipe's labels then are a weak vote.
    """
    from vhand_live.vision.fitting import camera_view

    depths = {} if last_depth_m is None else last_depth_m
    cams = rig.cameras
    ranked = [sorted(dets, key=lambda d: -d.score)[:2] for dets in found]
    undistorted = [
        [cams[i].intrinsics.undistort_px(d.keypoints_px) for d in dets]
        for i, dets in enumerate(ranked)
    ]
    per_view = [
        [
            camera_view(
                px,
                cams[i].camera_model(),
                np.clip(d.confidence, 0.0, 1.0),
                np.asarray(cams[i].world_from_camera),
            )
            for d, px in zip(dets, undistorted[i], strict=True)
        ]
        for i, dets in enumerate(ranked)
    ]
    past = {} if history is None else history
    priors = group_priors(per_view, past, tracker, stamp)
    labels = [[(d.hand, d.score) for d in dets] for dets in ranked]
    grouped = group_hands(per_view, priors, labels)
    groups = [group for group, _ in grouped]
    candidates = []
    points: list[FloatArray | None] = []
    for group, kept_side in grouped:
        dets = [ranked[i][k] for i, k in group]
        voted = vote_hand((d.hand, d.score) for d in dets)
        total = sum(d.score for d in dets)
        claimed: Hand = voted or max(dets, key=lambda d: d.score).hand
        agreeing = sum(d.score for d in dets if d.hand == claimed)
        if kept_side is not None:
            # the group continues a tracked hand in its views: that, not the labels (which
            # flip where the hands cross), is the claim the tracker weighs
            claimed, agreeing = kept_side, total
        views = [per_view[i][k] for i, k in group]
        if len(views) >= 2:
            pts = dlt_points(
                np.stack([v.camera_from_world[:3] for v in views]),
                np.stack([v.normalised_px_m[:, :2] for v in views]),
                np.stack([v.confidence for v in views]),
            )
        else:
            pts = np.full((21, 3), np.nan)
        if np.all(np.isfinite(pts[0])):
            wrist = pts[0]
            for i, _ in group:
                depths[i] = float(
                    np.linalg.norm(wrist - np.asarray(cams[i].world_from_camera)[:3, 3])
                )
        else:  # one view: on its wrist ray, at the depth its last fused hand had
            v = views[0]
            wrist = v.centre_m + v.rays()[0] * depths.get(group[0][0], DEFAULT_DEPTH_M)
        shape = pts if np.all(np.isfinite(pts)) else None
        points.append(shape)
        score = agreeing / total if total > 0 else 0.0
        candidates.append(HandCandidate(claimed, score, wrist, shape))
    sides = tracker.assign(candidates, stamp)
    out: dict[Hand, list[HandDetection | None]] = {}
    past.clear()
    for group, side, shape in zip(groups, sides, points, strict=True):
        per_side: list[HandDetection | None] = [None] * len(found)
        observed_px: list[FloatArray | None] = [None] * len(found)
        for i, k in group:
            per_side[i] = replace(ranked[i][k], hand=side)
            observed_px[i] = undistorted[i][k]
        out[side] = per_side
        past[side] = HandHistory(observed_px, shape)
    return out


@dataclass(frozen=True)
class ViewFrame:
    """One view's frame after its worker read it and ran MediaPipe on it (no pixels: the
    frame stays in the worker).

    Attributes
    ----------
    index, time_s, name : the frame's (:class:`~vhand_live.vision.sources.Frame`).
    detections : MediaPipe's hands in it, best score first.
    read_s : reading and decoding the frame, wall clock.
    detect_s : MediaPipe, wall clock.
    detect_cpu_s : the worker's CPU time during MediaPipe (all of its graph's threads).
    """

    index: int
    time_s: float
    name: str
    detections: list[HandDetection]
    read_s: float = 0.0
    detect_s: float = 0.0
    detect_cpu_s: float = 0.0


# How many frames of each view a worker may have asked of it ahead of the one being fused:
# two keep a worker busy with frame n+1 while the fusion of frame n runs here, and bound the
# latency a live camera's frames pick up in the queue.
PREFETCH_FRAMES: Final = 2


def _error_reply(view: int, exc: BaseException) -> tuple[str, int, bool, str]:
    """A worker's error as sent: the view, whether it is the user's input (a ConfigError: a
    missing folder, an image that does not decode) and the one-line text."""
    text = str(exc) if isinstance(exc, VHandError) else f"{type(exc).__name__}: {exc}"
    return ("error", view, isinstance(exc, ConfigError), text)


def _worker(
    conn: Connection,
    views: list[tuple[int, str]],
    options: dict[str, Any],
    fps: float,
    limit: int | None,
) -> None:
    """Some views' sources and MediaPipe graphs (one per view: tracking state is per camera).
    Each request names a view; the answer is that view's next frame, detected (or its end)."""
    detectors: dict[int, Any] = {}
    try:
        sources: dict[int, Iterator[Frame]] = {}
        view = views[0][0]
        try:
            for view, spec in views:
                sources[view] = open_frames(spec, fps=fps, limit=limit).frames
            from vhand_live.vision.detector import MediaPipeHands

            for view, _ in views:
                detectors[view] = MediaPipeHands(**options)
        except Exception as exc:  # reported to the parent, which raises it
            conn.send(_error_reply(view, exc))
            return
        conn.send(("ready", None))
        while True:
            asked = conn.recv()
            if asked is None:
                break
            view = int(asked)
            try:
                t = time.perf_counter()
                frame = next(sources[view], None)
                if frame is None:
                    conn.send(("end", view, None))
                    continue
                t_read, c = time.perf_counter(), time.process_time()
                found = detectors[view].detect(frame.image_bgr)
                conn.send(
                    (
                        "frame",
                        view,
                        ViewFrame(
                            frame.index,
                            frame.time_s,
                            frame.name,
                            found,
                            read_s=t_read - t,
                            detect_s=time.perf_counter() - t_read,
                            detect_cpu_s=time.process_time() - c,
                        ),
                    )
                )
            except Exception as exc:
                conn.send(_error_reply(view, exc))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        pass
    finally:
        for detector in detectors.values():
            detector.close()
        conn.close()


class DetectorPool:
    """The views' sources and MediaPipe graphs in worker processes (spawned: MediaPipe's graph
    is not fork-safe), view ``v`` in worker ``v % workers``.

    A worker reads and decodes its views' frames itself, so no image crosses a process boundary
    (only the detections come back), and each view is asked for :data:`PREFETCH_FRAMES` frames
    ahead, so detection of the next instant overlaps the fusion of this one. ``workers``
    defaults to one per view: on C cores fewer workers than views leave a worker with several
    views to detect one after the other while another idles (measured in ``bench/vision.py
    --rig``).
    """

    def __init__(
        self,
        inputs: Sequence[str],
        options: dict[str, Any],
        *,
        workers: int | None = None,
        fps: float = 30.0,
        limit: int | None = None,
    ) -> None:
        views = len(inputs)
        count = views if workers is None else min(workers, views)
        if count < 1:
            raise ConfigError(f"workers must be >= 1, got {workers!r}")
        ctx = mp.get_context("spawn")
        self.views = views
        self.workers = count
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self._answers: list[deque[tuple[str, Any]]] = [deque() for _ in range(views)]
        self._asked = [0] * views
        self._ended = [False] * views
        try:
            for w in range(count):
                mine = [(v, str(inputs[v])) for v in range(w, views, count)]
                parent, child = ctx.Pipe()
                proc = ctx.Process(
                    target=_worker, args=(child, mine, options, fps, limit), daemon=True
                )
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            for conn in self._conns:
                reply = self._receive(conn)
                if reply[0] == "error":
                    self._raise(reply, "a MediaPipe worker did not start")
        except BaseException:
            self.close()
            raise

    def _receive(self, conn: Connection) -> tuple[Any, ...]:
        if not conn.poll(WORKER_TIMEOUT_S):
            raise DeviceError(f"a MediaPipe worker gave no answer within {WORKER_TIMEOUT_S} s")
        try:
            return tuple(conn.recv())
        except EOFError:
            raise DeviceError("a MediaPipe worker ended unexpectedly") from None

    @staticmethod
    def _raise(reply: tuple[Any, ...], what: str) -> None:
        _, view, is_config, text = reply
        if is_config:
            raise ConfigError(f"view {view}: {text}")
        raise DeviceError(f"{what} (view {view}): {text}")

    def _ask(self, view: int) -> None:
        self._conns[view % self.workers].send(view)
        self._asked[view] += 1

    def _next(self, view: int) -> ViewFrame | None:
        """The view's next detected frame (None at its end), keeping the prefetch full."""
        conn = self._conns[view % self.workers]
        while not self._answers[view]:
            reply = self._receive(conn)
            if reply[0] == "error":
                self._raise(reply, "MediaPipe failed on a view")
            self._answers[reply[1]].append((reply[0], reply[2]))
        status, frame = self._answers[view].popleft()
        self._asked[view] -= 1
        if status == "end":
            self._ended[view] = True
            return None
        if not self._ended[view]:
            self._ask(view)
        return cast(ViewFrame, frame)

    def streams(self) -> list[Iterator[ViewFrame]]:
        """One iterator per view over its detected frames, in reading order (call once)."""
        for _ in range(PREFETCH_FRAMES):
            for view in range(self.views):
                self._ask(view)

        def stream(view: int) -> Iterator[ViewFrame]:
            while (frame := self._next(view)) is not None:
                yield frame

        return [stream(v) for v in range(self.views)]

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids (for measuring what they cost)."""
        return [int(proc.pid) for proc in self._procs]

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(OSError):  # a worker that is gone already
                conn.send(None)
        for proc in self._procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []


class _Timed(Protocol):
    @property
    def time_s(self) -> float: ...


TimedT = TypeVar("TimedT", bound=_Timed)


def synchronised(
    sources: Sequence[Iterator[TimedT]], sync: str, tolerance_s: float
) -> Iterator[list[TimedT | None]]:
    """Instants of several frame streams: one frame per stream (None where it has none).

    ``index``: frame k of every stream; stops when any stream ends. ``time``: the first
    stream is the clock; another stream's frame joins an instant when its ``time_s`` is within
    ``tolerance_s`` of the first stream's, is skipped when older, and waits when newer.
    """
    if sync == "index":
        for frames in zip(*sources, strict=False):
            yield list(frames)
        return
    pending: list[TimedT | None] = [None] * len(sources)
    ended = [False] * len(sources)
    for ref in sources[0]:
        instant: list[TimedT | None] = [ref]
        for i, src in enumerate(sources[1:], start=1):
            chosen = None
            while not ended[i]:
                frame = pending[i]
                if frame is None:
                    frame = next(src, None)
                    if frame is None:
                        ended[i] = True
                        break
                pending[i] = None
                if frame.time_s < ref.time_s - tolerance_s:
                    continue  # older than this instant: it had no partner
                if frame.time_s <= ref.time_s + tolerance_s:
                    chosen = frame
                else:
                    pending[i] = frame  # belongs to a later instant
                break
            instant.append(chosen)
        yield instant


class MultiViewBridge:
    """Runs :class:`MultiViewConfig` over its inputs: iterate :meth:`instants`."""

    def __init__(self, config: MultiViewConfig) -> None:
        self.config = config
        self.seq = 0
        self.instants_seen = 0
        self.published = 0
        self._closed = False
        self._publisher: Any = None
        self._fitter: Any = None
        # --hand both: identity tracking across instants, one warm-started fitter per side
        self.tracker = HandIdentityTracker(RIG_TRACKER)
        self._fitters: dict[Hand, Any] = {}
        self._depths: dict[int, float] = {}
        self._history: dict[Hand, HandHistory] = {}
        static = config.static_images
        if static is None:
            static = all(source_kind(s) in ("folder", "image") for s in config.inputs)
        self.pool = DetectorPool(
            config.inputs,
            {
                "static_images": static,
                "model_complexity": config.model_complexity,
                "min_detection_confidence": config.min_detection_confidence,
                "max_hands": 1 if config.hand == "any" else 2,
            },
            workers=config.workers,
            fps=config.fps,
            limit=config.limit,
        )
        try:
            if config.publish:
                from vhand_live.client import ObservationSender

                self._publisher = ObservationSender(config.observe)
            if config.local_fit and config.hand != "both":
                from vhand_live.vision.fitting import ObservationFitter

                self._fitter = ObservationFitter(size=config.hand_size)
        except BaseException:
            self.close()
            raise

    def instants(self) -> Iterator[InstantResult]:
        """Process the inputs instant by instant; closes everything when done or abandoned."""
        cfg = self.config
        if self._publisher is not None and not self._publisher.wait_for_subscriber(
            cfg.connect_timeout_s
        ):
            log.warning(
                "no daemon subscribed at %s yet; observations are dropped until one does",
                cfg.observe,
            )
        t_wall0 = time.time()
        try:
            frames = synchronised(self.pool.streams(), cfg.sync, cfg.tolerance_s)
            for index in itertools.count():
                t = time.perf_counter()
                instant = next(frames, None)
                if instant is None:
                    return
                yield self._process(index, instant, t_wall0, time.perf_counter() - t)
        finally:
            self.close()

    def _process(
        self, index: int, instant: list[ViewFrame | None], t_wall0: float, wait_s: float
    ) -> InstantResult:
        cfg = self.config
        self.instants_seen += 1
        seen_frames = [f for f in instant if f is not None]
        timings = {
            "wait": wait_s,
            "read": max((f.read_s for f in seen_frames), default=0.0),
            "detect": max((f.detect_s for f in seen_frames), default=0.0),
            "detect_cpu": sum(f.detect_cpu_s for f in seen_frames),
        }
        found = [[] if f is None else f.detections for f in instant]
        if cfg.hand == "both":
            return self._process_both(index, instant, t_wall0, found, timings)
        result = InstantResult(index, [select_hand(d, cfg.hand) for d in found], timings_s=timings)
        seen = [(i, d) for i, d in enumerate(result.detections) if d is not None]
        if not seen:
            return result
        voted = vote_hand((d.hand, d.score) for _, d in seen)
        hand = voted if cfg.hand == "any" else cast(Hand, cfg.hand)
        result.hand = side = hand or seen[0][1].hand
        ref = next(f for f in instant if f is not None)
        result.stamp = t_wall0 + ref.time_s
        cams = self.config.rig.cameras
        views_px = [cams[i].intrinsics.undistort_px(d.keypoints_px) for i, d in seen]
        result.seq, result.fitted = self._emit(
            index, side, seen, views_px, result.stamp, self._fitter, result.timings_s
        )
        return result

    def _process_both(
        self,
        index: int,
        instant: list[ViewFrame | None],
        t_wall0: float,
        found: list[list[HandDetection]],
        timings: dict[str, float],
    ) -> InstantResult:
        """Up to two hands (:func:`assign_hands`), each fused and published on its own."""
        ref = next((f for f in instant if f is not None), None)
        stamp = t_wall0 + (0.0 if ref is None else ref.time_s)
        t = time.perf_counter()
        hands = assign_hands(
            self.config.rig, found, self.tracker, stamp, self._depths, self._history
        )
        result = InstantResult(index, [None] * len(found), timings_s=timings)
        result.stamp = stamp if hands else None
        result.timings_s["assign"] = time.perf_counter() - t
        for side in sorted(hands, key=lambda h: h != "right"):  # right first, as the daemon lists
            dets = hands[side]
            seen = [(i, d) for i, d in enumerate(dets) if d is not None]
            if self.config.local_fit and side not in self._fitters:
                from vhand_live.vision.fitting import ObservationFitter

                self._fitters[side] = ObservationFitter(size=self.config.hand_size)
            # the pixels assign_hands undistorted for this hand's views (each one saw it)
            observed = self._history[side].observed_px
            views_px = [cast(FloatArray, observed[i]) for i, _ in seen]
            seq, fitted = self._emit(
                index, side, seen, views_px, stamp, self._fitters.get(side), result.timings_s
            )
            result.hands[side] = HandInstant(dets, seq, fitted)
            if result.hand is None:
                result.hand, result.seq, result.fitted, result.detections = side, seq, fitted, dets
        return result

    def _emit(
        self,
        index: int,
        hand: Hand,
        seen: list[tuple[int, HandDetection]],
        views_px: Sequence[FloatArray],
        stamp: float,
        fitter: Any,
        timings: dict[str, float],
    ) -> tuple[int, Any]:
        """One hand's observation of the views that saw it (``views_px``: each one's
        detection undistorted): fitted locally by ``fitter`` (when given), published; returns
        its ``seq`` and the fit (or None). A hand only one view saw goes as a one-camera
        observation with MediaPipe's world landmarks (the depth prior of a one-view fit, as
        ``vhand vision`` with one camera sends it), not as one of ``views``, which carry pixels
        only."""
        alone = seen[0] if len(seen) == 1 else None
        views = []
        for (i, det), px in zip(seen, views_px, strict=True):
            cam = self.config.rig.cameras[i]
            views.append(ObservationView(px, cam.camera_model(), np.clip(det.confidence, 0.0, 1.0)))
        seq = self.seq
        fitted = None
        if fitter is not None:
            from vhand_live.vision.fitting import camera_view

            t = time.perf_counter()
            cams = [
                camera_view(
                    v.keypoints_px, v.camera, v.confidence, np.asarray(v.camera.world_from_camera)
                )
                for v in views
            ]
            try:
                if alone is not None:
                    fitted = fitter.fit_one_view(cams[0], hand, landmarks_m=alone[1].keypoints_m)
                else:
                    fitted = fitter.fit_views(cams, hand)
            except VHandError as exc:
                log.info("instant %d: %s hand not fitted: %s", index, hand, exc)
            timings["fuse_fit"] = timings.get("fuse_fit", 0.0) + time.perf_counter() - t
        if self._publisher is not None:
            t = time.perf_counter()
            if alone is not None:
                cam = self.config.rig.cameras[alone[0]]
                frames = observation_frames(
                    replace(alone[1], hand=hand),
                    cam.intrinsics,
                    seq=seq,
                    stamp=stamp,
                    world_from_camera=np.asarray(cam.world_from_camera),
                    undistorted_px=views[0].keypoints_px,  # undistorted once, by the caller
                )
            else:
                frames = encode_observation(seq=seq, stamp=stamp, hand=hand, views=views)
            self._publisher.send(frames)
            self.published += 1
            timings["publish"] = timings.get("publish", 0.0) + time.perf_counter() - t
        self.seq += 1
        return seq, fitted

    def close(self) -> None:
        """Stop the workers and close the socket (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        self.pool.close()
        if self._publisher is not None:
            self._publisher.close()
