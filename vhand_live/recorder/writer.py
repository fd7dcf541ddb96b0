"""The recording writer: background threads that encode, write and index frames.

A :class:`RecordingWriter` owns one recording folder. Frames are handed to it with their render
outputs; worker threads compute the frame's ground truth, encode the PNGs, write every file of the
frame through :class:`~vhand_live.recorder.storage.FileSink`, and only then add the frame to the
index. ``manifest.json`` is rewritten atomically (temp file + rename) at most every
``flush_interval_s`` and at :meth:`RecordingWriter.close`, so at every instant the manifest on
disk lists only frames whose files are all complete: a recording killed at any point (SIGKILL
included) is valid up to its last flush.

Two ways in, one per clock:

- ``add_frame(..., block=True)`` (offline, the paper's stopped clock): waits for room in the
  bounded queue, so no frame is ever skipped.
- ``add_frame(..., block=False)`` (live): never waits; a frame that finds the queue full is
  dropped, counted in :attr:`RecordingWriter.stats` and logged (rate-limited).

After a write error (a full disk, say) the writer stops taking frames: later calls raise the
same :class:`~vhand_live.errors.RecordingError`, and :meth:`close` leaves a manifest whose
``status`` is ``"failed"`` and that lists every frame completed before the error.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vhand_live import __version__
from vhand_live.errors import RecordingError
from vhand_live.model.dofs import KEYPOINT_NAMES
from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import HANDS, Hand, HandPose
from vhand_live.model.skeleton import HandSize, HandSkeleton, hand_sizes
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.recorder import png
from vhand_live.recorder.encoder import Image, InlineEncoder, ProcessEncoder
from vhand_live.recorder.groundtruth import (
    VISIBILITY_MARGIN_M,
    keypoint_tolerance_m,
    project_opencv,
    visibility,
)
from vhand_live.recorder.storage import (
    FRAME_SCHEMA,
    MANIFEST_NAME,
    RECORDING_SCHEMA,
    RESERVE_NAME,
    FileSink,
    FrameNames,
    prepare_folder,
    writer_identity,
)

log = logging.getLogger(__name__)

# a recording that falls behind drops frames at the camera rate: say so every few seconds
DROP_LOG_PERIOD_S = 5.0

# Decimal places kept in the text files: 0.1 um and 1e-4 px are far below any use, and the
# files stay about half the size of full float repr.
_M_DECIMALS = 7
_PX_DECIMALS = 4


class RenderOutputLike(Protocol):
    """What the recorder reads from one camera's render (``vhand_live.render.RenderOutput``)."""

    @property
    def rgb(self) -> NDArray[np.uint8] | None: ...

    @property
    def depth_m(self) -> NDArray[np.float32] | None: ...

    @property
    def mask(self) -> NDArray[np.uint8] | None: ...


class CameraLike(Protocol):
    """The parts of :class:`vhand_live.render.camera.Camera` the recorder uses."""

    id: int

    @property
    def size(self) -> tuple[int, int]: ...

    def to_dict(self) -> dict[str, Any]: ...


class FrameError(RecordingError):
    """One frame's own data is unusable (a missing or mis-sized image, fields that are not JSON).

    Live recordings drop such a frame and go on; offline recordings stop.
    """


_RESERVED = frozenset(
    {
        "index",
        "time_s",
        "pose",
        "poses",
        "text",
        "images",
        "keypoints_px",
        "depth",
        "masks",
        "fingers",
    }
)

FramePoses = HandPose | Mapping[Hand, HandPose | None]
"""A frame's hands: one pose (the one-hand layout), or a ``{"right": pose, "left": pose}`` map
(the two-hand layout; a side absent or None is not in that frame)."""


def _check_hands(hands: Sequence[str] | None) -> tuple[Hand, ...] | None:
    if hands is None:
        return None
    sides = tuple(dict.fromkeys(hands))
    if not sides or any(h not in HANDS for h in sides):
        raise RecordingError(f"hands must be 'right' and/or 'left', got {list(hands)}")
    return tuple(h for h in HANDS if h in sides)


def _json_value(value: Any) -> Any:
    """JSON form of the numpy values callers put in ``extra`` (``json.dumps`` ``default``)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


@dataclass
class RecorderStats:
    """Counters of one recording (read them any time; they only grow)."""

    submitted: int = 0
    written: int = 0
    dropped: int = 0
    failed: int = 0
    bytes_written: int = 0

    def as_dict(self) -> dict[str, int]:
        return {
            "submitted": self.submitted,
            "written": self.written,
            "dropped": self.dropped,
            "failed": self.failed,
            "bytes_written": self.bytes_written,
        }


@dataclass
class _Job:
    index: int
    time_s: float
    pose: FramePoses
    outputs: Mapping[int, RenderOutputLike]
    cameras: list[dict[str, Any]]
    fingers: Mapping[int, NDArray[np.uint8]] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    keypoint_surface_m: Mapping[int, NDArray[np.floating]] | None = None


_STOP = object()
_RESERVE_FACTOR = 1.5
_RESERVE_MARGIN_BYTES = 256 * 1024
# Manifest field -> key of the same file in the per-frame text file's camera view.
_VIEW_FIELD = {"depth": "depth", "masks": "mask", "fingers": "fingers"}


def _round(arr: NDArray[np.floating], decimals: int) -> list[Any]:
    out: list[Any] = np.round(np.asarray(arr, np.float64), decimals).tolist()
    return out


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds").replace("+00:00", "Z")


def _hand_size_json(size: str | HandSize | None) -> Any:
    if isinstance(size, HandSize):
        return {"length_mm": size.length_mm, "breadth_mm": size.breadth_mm}
    return size if size is not None else "default"


class RecordingWriter:
    """Writes one recording folder (see the module docstring).

    Parameters
    ----------
    out_dir : the recording folder; see :func:`~vhand_live.recorder.storage.prepare_folder`.
    cameras : the cameras recorded, in order (``Camera`` objects; their state now is what the
        manifest header stores).
    prefix : file-name stem of every image and text file.
    clock : ``"offline"`` or ``"live"``, stored in the manifest.
    fps : nominal frame rate (offline: ``time_s = index / fps``), or ``None``.
    depth, masks, fingers : also write 16-bit depth (mm), part-label masks, finger-colour images.
    hand_size : the hand size the poses' keypoints are computed for (default preset), or a
        ``{"right": size, "left": size}`` map of each hand's own (the header then stores the
        map, and the visibility tolerances per hand).
    source : free map describing where the poses came from (gesture, animation, stream).
    mask_labels : label value -> part name, stored in the manifest when masks are written.
    hands : ``None`` for today's one-hand layout, or the sides of a two-hand recording
        (``("right", "left")``): frames then take ``{side: pose}`` maps and hold ``poses`` and
        per-side keypoints (the README's two-hand layout); the header lists ``hands``.
    workers : writer threads.
    encoder_processes : PNG encoding and image writes in this many worker processes (see
        :mod:`vhand_live.recorder.encoder`); 0 encodes in the writer threads.
    queue_size : frames waiting for a writer before ``add_frame`` blocks or drops.
    flush_interval_s : longest time between manifest rewrites while recording.
    force : replace an earlier recording in ``out_dir``.
    sink : the file sink (tests inject one whose write boundary fails).
    """

    def __init__(
        self,
        out_dir: str | Path,
        cameras: Sequence[CameraLike],
        *,
        prefix: str = "frame",
        clock: str = "offline",
        fps: float | None = None,
        depth: bool = False,
        masks: bool = False,
        fingers: bool = False,
        hand_size: str | HandSize | Mapping[Hand, str | HandSize | None] | None = None,
        source: Mapping[str, Any] | None = None,
        mask_labels: Mapping[int, str] | None = None,
        hands: Sequence[str] | None = None,
        workers: int = 2,
        encoder_processes: int = 0,
        queue_size: int = 8,
        flush_interval_s: float = 0.5,
        force: bool = False,
        sink: FileSink | None = None,
    ) -> None:
        if not cameras:
            raise RecordingError("a recording needs at least one camera")
        ids = [int(c.id) for c in cameras]
        if len(set(ids)) != len(ids):
            raise RecordingError(f"camera ids must be unique, got {ids}")
        if clock not in ("offline", "live"):
            raise RecordingError(f"clock must be 'offline' or 'live', got {clock!r}")
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise RecordingError(f"fps must be a positive number, got {fps!r}")
        if workers < 1 or queue_size < 1:
            raise RecordingError(
                f"workers and queue_size must be >= 1, got {workers} and {queue_size}"
            )
        self.hands = _check_hands(hands)
        self.names = FrameNames(prefix, ids)
        self.folder = prepare_folder(out_dir, force=force)
        if encoder_processes > 0 and sink is not None:
            raise RecordingError("a custom file sink needs encoder_processes=0")
        self.sink = sink if sink is not None else FileSink(self.folder)
        self.camera_ids = ids
        self.depth, self.masks, self.fingers = depth, masks, fingers
        self._live = clock == "live"
        sizes = hand_sizes(hand_size)
        self._kin = {side: kinematics_for(size) for side, size in sizes.items()}
        self._tolerance_by_hand = {
            side: keypoint_tolerance_m(HandSkeleton.from_size(size)) for side, size in sizes.items()
        }
        per_hand = isinstance(hand_size, Mapping) and sizes["right"] != sizes["left"]
        size_json = (
            {side: _hand_size_json(size) for side, size in sizes.items()}
            if per_hand
            else _hand_size_json(
                hand_size if not isinstance(hand_size, Mapping) else sizes["right"]
            )
        )
        tolerance_json: Any = (
            {side: _round(t, 4) for side, t in self._tolerance_by_hand.items()}
            if per_hand
            else _round(self._tolerance_by_hand["right"], 4)
        )
        self._header: dict[str, Any] = {
            "schema": RECORDING_SCHEMA,
            "generator": f"vhand-live {__version__}",
            "created": _utc_now(),
            "status": "recording",
            # who writes: a reader finding "recording" with this process gone reads
            # "interrupted" (manifest.load_recording)
            "writer": writer_identity(),
            "clock": clock,
            "fps": fps,
            "prefix": prefix,
            "camera_suffix": self.names.with_suffix,
            "hand_size": size_json,
            "source": dict(source or {}),
            "outputs": {"rgb": True, "depth": depth, "masks": masks, "fingers": fingers},
            "depth_encoding": {
                "format": "png-16bit-grey",
                "unit": "mm",
                "scale_per_m": png.DEPTH_SCALE_MM_PER_M,
                "background": 0,
                "meaning": "camera-frame z (distance along the optical axis)",
            },
            "mask_labels": {str(k): v for k, v in (mask_labels or {}).items()},
            "keypoint_names": list(KEYPOINT_NAMES),
            "visibility": {
                "rule": "inside the image, in front of the camera, and the rendered depth at the "
                "nearest pixel is background or at most tolerance_m in front of the keypoint",
                "tolerance_m": tolerance_json,
                "tolerance_from": "thickness of the keypoint's bone (HandSkeleton.thickness_m) "
                f"plus {VISIBILITY_MARGIN_M * 1000:g} mm",
            },
            "cameras": [c.to_dict() for c in cameras],
        }
        if self.hands is not None:
            self._header["hands"] = list(self.hands)
        self._camera_dicts = self._header["cameras"]
        self.stats = RecorderStats()
        self._entries: dict[int, str] = {}
        self._lock = threading.Lock()
        self._flush_lock = threading.Lock()
        self._last_flush = 0.0
        self._error: RecordingError | None = None
        self._closed = False
        self._rlog = RateLimitedLog(log, DROP_LOG_PERIOD_S)
        self._queue: queue.Queue[_Job | object] = queue.Queue(maxsize=queue_size)
        self._flush_interval_s = flush_interval_s
        self._next_flush_after_s = flush_interval_s
        self._image_bytes = 0
        self._reserved_bytes = 0
        self._reserve_released = False
        self._write_manifest(self._header_with_frames([]))
        self._encoder: InlineEncoder | ProcessEncoder
        if encoder_processes > 0:
            per_pixel = 3 + 2 * depth + masks + 3 * fingers
            slot = sum(c.size[0] * c.size[1] * per_pixel + 64 * 4 for c in cameras)
            self._encoder = ProcessEncoder(self.folder, slot, processes=encoder_processes)
        else:
            self._encoder = InlineEncoder(self.sink)
        self._threads = [
            threading.Thread(target=self._work, name=f"vhand-recorder-{i}", daemon=True)
            for i in range(workers)
        ]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ feeding
    @property
    def error(self) -> RecordingError | None:
        """The write error that stopped the recording, if any."""
        return self._error

    def add_frame(
        self,
        index: int,
        time_s: float,
        pose: FramePoses,
        outputs: Mapping[int, RenderOutputLike],
        *,
        cameras: Sequence[CameraLike] | None = None,
        fingers: Mapping[int, NDArray[np.uint8]] | None = None,
        extra: Mapping[str, Any] | None = None,
        keypoint_surface_m: Mapping[int, NDArray[np.floating]] | None = None,
        block: bool = True,
    ) -> bool:
        """Queue one frame; returns False if it was dropped (``block=False`` and queue full).

        Parameters
        ----------
        index : frame number (unique within the recording; names the files).
        time_s : the frame's time on the recording's clock.
        pose : a single pose (batch of 1; only the first is used), or in a two-hand
            recording a ``{side: pose}`` map of them.
        outputs : camera id -> render output of that camera (every recorded camera).
        cameras : the cameras as they were for this frame, when they moved since the start.
        fingers : camera id -> finger-colour RGB image, when ``fingers`` is on.
        extra : more JSON fields for the frame (``corrections_deg``, ``seq``, ``stamp``).
        keypoint_surface_m : camera id -> (21,) rendered depth at each keypoint's nearest pixel
            (:func:`~vhand_live.recorder.groundtruth.nearest_pixels`), for the visibility rule
            when the outputs carry no depth image (a recording without depth files); with two
            hands (21 * hands,), the frame's hands in right, left order.
        """
        if self._error is not None:
            raise self._error
        self._frame_hands(pose)  # a malformed pose is refused here, before anything is queued
        if self._closed:
            raise RecordingError("the recording is closed")
        clash = sorted(_RESERVED & set(extra or {}))
        if clash:
            raise RecordingError(f"extra fields may not replace the frame's own {clash}")
        missing = [c for c in self.camera_ids if c not in outputs]
        if missing:
            raise RecordingError(f"frame {index} has no render output for camera(s) {missing}")
        cams = self._camera_dicts if cameras is None else [c.to_dict() for c in cameras]
        job = _Job(
            int(index),
            float(time_s),
            pose,
            outputs,
            cams,
            fingers,
            dict(extra or {}),
            keypoint_surface_m,
        )
        with self._lock:
            self.stats.submitted += 1
        if block:
            while True:
                try:
                    self._queue.put(job, timeout=0.5)
                    return True
                except queue.Full:
                    if self._error is not None:
                        raise self._error from None
        try:
            self._queue.put_nowait(job)
            return True
        except queue.Full:
            with self._lock:
                self.stats.dropped += 1
                dropped = self.stats.dropped
            self._rlog.warning(
                "writers behind", "recording %s: %d frame(s) dropped", self.folder, dropped
            )
            return False

    def reject(self, index: int, reason: str) -> None:
        """Count a frame the caller could not hand over (live mode), logging rate-limited."""
        with self._lock:
            self.stats.failed += 1
            failed = self.stats.failed
        self._rlog.warning(
            "frame not recorded",
            "recording %s: frame %d (%s); %d so far",
            self.folder,
            index,
            reason,
            failed,
        )

    # ------------------------------------------------------------------ workers
    def _work(self) -> None:
        while True:
            job = self._queue.get()
            if job is _STOP:
                return
            assert isinstance(job, _Job)
            if self._error is not None:
                with self._lock:
                    self.stats.failed += 1
                continue
            try:
                entry = self._write_frame_or_clean(job)
            except FrameError as exc:
                if self._live:
                    # A live stream drops the bad frame and keeps recording (counted, logged).
                    self.reject(job.index, str(exc))
                    continue
                self._stop(exc)
                continue
            except RecordingError as exc:  # the disk or the folder failed: stop
                self._stop(exc)
                continue
            except Exception as exc:  # a bug must not kill the writer thread silently
                log.exception("recording %s: frame %d failed", self.folder, job.index)
                self._stop(RecordingError(f"frame {job.index} could not be written: {exc}"))
                continue
            with self._lock:
                self._entries[job.index] = entry
                self.stats.written += 1
                self.stats.bytes_written = self.sink.bytes_written + self._image_bytes
            if time.monotonic() - self._last_flush >= self._next_flush_after_s:
                self._flush(final=False)

    def _stop(self, exc: RecordingError) -> None:
        with self._lock:
            self.stats.failed += 1
            if self._error is None:
                self._error = exc
        log.error("recording %s stopped: %s", self.folder, exc)

    def _write_frame_or_clean(self, job: _Job) -> str:
        """Write a frame; if any of its files fails, remove the ones already written."""
        written: list[str] = []
        try:
            return self._write_frame(job, written)
        except BaseException:
            for name in written:
                self.sink.remove(name)
            raise

    def _write_frame(self, job: _Job, written: list[str]) -> str:
        """Write every file of one frame; return its manifest entry as JSON text.

        ``written`` collects the names of the files (possibly) on disk, for cleaning up.
        """
        hands = self._frame_hands(job.pose)
        per_hand_m = [self._kin[side].keypoints(p)[0] for side, p in hands]
        keypoints_m = np.concatenate(per_hand_m)
        tolerance_m = np.concatenate([self._tolerance_by_hand[side] for side, _ in hands])
        names = self.names
        files: dict[str, dict[str, str]] = {"images": {}, "depth": {}, "masks": {}, "fingers": {}}
        to_encode: list[Image] = []
        keypoints_px: dict[str, Any] = {}
        views: list[dict[str, Any]] = []
        by_id = {int(c["id"]): c for c in job.cameras}
        for cam_id in self.camera_ids:
            out = job.outputs[cam_id]
            cam = by_id[cam_id]
            size = (int(cam["size"][0]), int(cam["size"][1]))
            key = str(cam_id)
            view_files: dict[str, str] = {}

            depth_buffer = out.depth_m
            wanted: list[tuple[str, str, str, NDArray[Any] | None]] = [
                ("images", "rgb", "", out.rgb)
            ]
            if self.depth:
                mm = None if depth_buffer is None else png.depth_to_mm(depth_buffer)
                wanted.append(("depth", "grey", "depth", mm))
            if self.masks:
                labels = None if out.mask is None else np.asarray(out.mask, np.uint8)
                wanted.append(("masks", "grey", "mask", labels))
            if self.fingers:
                wanted.append(("fingers", "rgb", "fingers", (job.fingers or {}).get(cam_id)))
            for field_name, kind, suffix, array in wanted:
                if array is None:
                    raise FrameError(
                        f"frame {job.index}: camera {cam_id} has no {field_name} image"
                    )
                if tuple(array.shape[:2]) != (size[1], size[0]):
                    raise FrameError(
                        f"frame {job.index}: camera {cam_id} {field_name} image is "
                        f"{array.shape[1]}x{array.shape[0]}, the camera is {size[0]}x{size[1]}"
                    )
                name = names.image(job.index, cam_id, suffix)
                files[field_name][key] = name
                view_files[field_name] = name
                to_encode.append((name, kind, array))
            K = np.asarray(cam["K"], np.float64)
            world_from_camera = np.asarray(cam["world_from_camera"], np.float64)
            px, kp_cam = project_opencv(keypoints_m, K, world_from_camera)
            surface = None
            if depth_buffer is None and job.keypoint_surface_m is not None:
                surface = job.keypoint_surface_m.get(cam_id)
            visible = visibility(
                px, kp_cam[:, 2], size, depth_buffer, tolerance_m, surface_m=surface
            )
            uv_all = np.nan_to_num(px, nan=-1.0, posinf=-1.0, neginf=-1.0)
            per_side = {
                side: (
                    _round(uv_all[21 * n : 21 * n + 21], _PX_DECIMALS),
                    [bool(v) for v in visible[21 * n : 21 * n + 21]],
                    _round(kp_cam[21 * n : 21 * n + 21], _M_DECIMALS),
                )
                for n, (side, _) in enumerate(hands)
            }
            if self.hands is None:
                uv, vis, kp_cam_list = next(iter(per_side.values()))
                keypoints_px[key] = {"uv": uv, "visible": vis}
                hand_fields: dict[str, Any] = {
                    "keypoints_camera_m": kp_cam_list,
                    "keypoints_px": uv,
                    "visible": vis,
                }
            else:
                keypoints_px[key] = {s: {"uv": v[0], "visible": v[1]} for s, v in per_side.items()}
                hand_fields = {
                    "keypoints_camera_m": {s: v[2] for s, v in per_side.items()},
                    "keypoints_px": {s: v[0] for s, v in per_side.items()},
                    "visible": {s: v[1] for s, v in per_side.items()},
                }
            views.append(
                {
                    **cam,
                    "image": view_files["images"],
                    **{_VIEW_FIELD[f]: n for f, n in view_files.items() if f != "images"},
                    **hand_fields,
                    "visibility_rule": "bounds"
                    if depth_buffer is None and surface is None
                    else "depth",
                }
            )
        written.extend(name for name, _, _ in to_encode)
        image_bytes = self._encoder.write(to_encode)
        pose_field: dict[str, Any]
        if self.hands is None:
            pose_field = {"pose": hands[0][1].to_dict(0)}
            keypoints_field: Any = _round(keypoints_m, _M_DECIMALS)
        else:
            pose_field = {"poses": {side: p.to_dict(0) for side, p in hands}}
            keypoints_field = {
                side: _round(kp, _M_DECIMALS)
                for (side, _), kp in zip(hands, per_hand_m, strict=True)
            }
        text_name = names.text(job.index)
        frame_text = {
            "schema": FRAME_SCHEMA,
            "index": job.index,
            "time_s": job.time_s,
            **pose_field,
            "keypoint_names": list(KEYPOINT_NAMES),
            "keypoints_m": keypoints_field,
            **job.extra,
            "cameras": views,
        }
        try:
            text = json.dumps(frame_text, separators=(",", ":"), default=_json_value).encode()
        except (TypeError, ValueError) as exc:
            raise FrameError(f"frame {job.index}: extra fields are not JSON: {exc}") from None
        written.append(text_name)
        self.sink.write(text_name, text)
        if isinstance(self._encoder, ProcessEncoder):
            with self._lock:
                self._image_bytes += image_bytes
        entry: dict[str, Any] = {
            "index": job.index,
            "time_s": job.time_s,
            **pose_field,
            "text": text_name,
            "images": files["images"],
            "keypoints_px": keypoints_px,
        }
        entry.update(
            {field: names_ for field, names_ in files.items() if names_ and field != "images"}
        )
        entry.update(job.extra)
        return json.dumps(entry, separators=(",", ":"), default=_json_value)

    def _frame_hands(self, pose: FramePoses) -> list[tuple[Hand, HandPose]]:
        """The frame's (side, single pose) pairs in right, left order, checked against the
        recording's layout."""
        if self.hands is None:
            if not isinstance(pose, HandPose):
                raise RecordingError(
                    f"a one-hand recording takes a HandPose per frame, got {type(pose).__name__}"
                    " (pass hands=('right', 'left') to record two)"
                )
            return [(pose.hand, pose[0])]
        if isinstance(pose, HandPose):
            pose = {pose.hand: pose}
        if not isinstance(pose, Mapping):
            raise RecordingError(
                f"a two-hand recording takes a {{side: HandPose}} map, got {type(pose).__name__}"
            )
        unknown = sorted(str(k) for k in pose if k not in self.hands)
        if unknown:
            raise RecordingError(f"this recording's hands are {list(self.hands)}, got {unknown}")
        out: list[tuple[Hand, HandPose]] = []
        for side in self.hands:
            p = pose.get(side)
            if p is None:
                continue
            if not isinstance(p, HandPose) or p.hand != side:
                raise RecordingError(f"the {side} entry must be a {side} hand's HandPose")
            out.append((side, p[0]))
        if not out:
            raise RecordingError("a frame needs at least one hand's pose")
        return out

    # ------------------------------------------------------------------ manifest
    def _header_with_frames(self, entries: list[str]) -> str:
        header = dict(self._header)
        header["stats"] = self.stats.as_dict()
        header["frame_count"] = len(entries)
        if self._error is not None:
            header["error"] = str(self._error)
        head = json.dumps(header, indent=1)
        # The frames list is built from each frame's cached JSON text: rewriting the manifest
        # costs a string join, not a re-encoding of every frame.
        return head[:-2] + ',\n "frames": [\n' + ",\n".join(entries) + "\n ]\n}\n"

    def _write_manifest(self, text: str) -> None:
        data = text.encode()
        self.sink.write(MANIFEST_NAME, data)
        # Hold back room for a final manifest larger than this one (frames written since), so
        # that a full disk still ends in a manifest that lists them.
        want = int(len(data) * _RESERVE_FACTOR) + _RESERVE_MARGIN_BYTES
        if want > self._reserved_bytes and not self._reserve_released:
            self.sink.reserve(RESERVE_NAME, want)
            self._reserved_bytes = want

    def _release_reserve(self) -> None:
        self._reserve_released = True
        self.sink.remove(RESERVE_NAME)

    def _listed_indices(self) -> list[int]:
        """The frames the manifest lists: every written one (live, where drops leave gaps), or
        on the offline clock the unbroken run from the first, so that a recording stopped or
        killed while later frames were still being written reads as frames 0..k."""
        done = sorted(self._entries)
        if self._live or not done:
            return done
        run = 0
        while run < len(done) and done[run] == done[0] + run:
            run += 1
        return done[:run]

    def _flush(self, *, final: bool) -> None:
        # A periodic flush skips when another writer is flushing; the final one waits for it.
        if not self._flush_lock.acquire(blocking=final):
            return
        try:
            started = time.monotonic()
            with self._lock:
                entries = [self._entries[i] for i in self._listed_indices()]
                self._last_flush = started
                text = self._header_with_frames(entries)
            try:
                self._write_manifest(text)
            except RecordingError as exc:
                with self._lock:
                    if self._error is None:
                        self._error = exc
                if final:
                    raise
            # Long recordings have large manifests: keep rewriting them under ~5 % of the time.
            self._next_flush_after_s = max(
                self._flush_interval_s, 20.0 * (time.monotonic() - started)
            )
        finally:
            self._flush_lock.release()

    def close(self, *, interrupted: bool = False) -> RecorderStats:
        """Finish the queued frames, write the final manifest, stop the threads.

        ``interrupted`` marks a recording its caller stopped early (``status`` becomes
        ``"interrupted"``: the frames listed are complete, but not all that were planned).
        Returns the final :attr:`stats`; raises the :class:`RecordingError` that stopped the
        recording, if one did (after writing what it can).
        """
        if self._closed:
            if self._error is not None:
                raise self._error
            return self.stats
        self._closed = True
        for _ in self._threads:
            self._queue.put(_STOP)
        for t in self._threads:
            t.join()
        self._encoder.close()
        if self._error is not None:
            self._header["status"] = "failed"
        else:
            self._header["status"] = "interrupted" if interrupted else "complete"
        self._header["finished"] = _utc_now()
        # Who writes only matters while the status says "recording" (a reader tells a killed
        # writer by it); a final manifest drops it, so the same recording has the same bytes
        # whichever process wrote it (datasets are byte-deterministic).
        self._header.pop("writer", None)
        if self._error is not None:
            self._release_reserve()  # the disk may be full: the final manifest takes its room
        try:
            self._flush(final=True)
        except RecordingError:
            log.error("recording %s: the final manifest could not be written", self.folder)
        self._release_reserve()
        with self._lock:
            self.stats.bytes_written = self.sink.bytes_written + self._image_bytes
        if self._error is not None:
            written = len(self._listed_indices())
            raise RecordingError(
                f"{self._error}; {written} earlier frame(s) are intact in {self.folder}"
            ) from self._error
        return self.stats

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is not None and not self._closed:
            with contextlib.suppress(RecordingError):
                self.close(interrupted=True)
            return
        self.close()
