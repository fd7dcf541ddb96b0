"""The vision bridge loop behind ``vhand vision``: frames -> MediaPipe -> observations -> overlay.

Per frame: un-mirror a selfie frame, detect hands, pick the one to follow, publish its
``vhand.observation/1`` to the daemon (``hand="both"``: up to two hands, each published with
the side that identity tracking across frames gives it, :func:`tracked_hands`); then, when an
overlay is wanted, take the corrected pose (the daemon's answer on its pose stream, or an
in-process fit with ``local_fit``), place it in the vision camera by PnP, draw it over the frame
and write the result next to the input.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError, FitError, VHandError
from vhand_live.fitting.keypoints import KeypointFitter
from vhand_live.model.pose import HandPose
from vhand_live.vision.detector import HandDetection, MediaPipeHands, select_hand
from vhand_live.vision.fitting import Placement, place_on_pixels
from vhand_live.vision.hand_identity import HandCandidate, HandIdentityTracker
from vhand_live.vision.intrinsics import (
    DEFAULT_HFOV_DEG,
    CameraIntrinsics,
    intrinsics_from_fov,
    load_calibration,
)
from vhand_live.vision.observation import observation_frames
from vhand_live.vision.overlay import (
    OVERLAY_STYLES,
    VISION_COLOR_BGR,
    OverlayWriter,
    blend_twin,
    draw_skeleton,
    label,
    side_by_side,
)
from vhand_live.vision.placement import keypoints_in_root_frame, root_keypoints
from vhand_live.vision.sources import Frame, open_frames
from vhand_live.wire import DEFAULT_OBSERVE, DEFAULT_PUB, PoseMessage

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
UInt8Array = NDArray[np.uint8]


def tracked_hands(
    tracker: HandIdentityTracker,
    detections: list[HandDetection],
    image_size: tuple[int, int],
    stamp: float,
) -> list[HandDetection]:
    """Up to two detections of one frame, each relabelled with the side identity tracking gives
    it (:class:`~vhand_live.vision.hand_identity.HandIdentityTracker`, in pixels divided by
    the image's longer side); the best-scoring first. A third detection is dropped."""
    kept = sorted(detections, key=lambda d: -d.score)[:2]
    scale = float(max(image_size))
    sides = tracker.assign(
        [
            HandCandidate(d.hand, d.score, d.keypoints_px[0] / scale, d.keypoints_px / scale)
            for d in kept
        ],
        stamp,
    )
    return [replace(d, hand=side) for d, side in zip(kept, sides, strict=True)]


@dataclass
class BridgeConfig:
    """Everything ``vhand vision`` can be told (flags map one to one, see the command's help)."""

    source: str
    observe: str = DEFAULT_OBSERVE
    poses: str = DEFAULT_PUB
    hand: str = "any"
    mirrored: bool = False
    fov_deg: float = DEFAULT_HFOV_DEG
    fov_axis: str = "horizontal"
    calibration: Path | None = None
    world_from_camera: FloatArray | None = None
    static_images: bool | None = None  # default: True for image folders, False for video
    model_complexity: int = 1
    min_detection_confidence: float = 0.5
    overlay: str | None = None  # None, "wireframe" or "translucent"
    output: str = "images"
    out_dir: Path | None = None
    side_by_side: bool = False
    show: bool = False  # a window with the side-by-side view
    local_fit: bool = False
    wait_s: float = 1.0
    fps: float = 30.0
    limit: int | None = None
    hand_size: str | None = None
    connect_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        if self.overlay is not None and self.overlay not in OVERLAY_STYLES:
            raise ConfigError(
                f"overlay must be one of {', '.join(OVERLAY_STYLES)}, got {self.overlay!r}"
            )
        if self.hand not in ("right", "left", "any", "both"):
            raise ConfigError(f"hand must be right, left, any or both, got {self.hand!r}")
        if self.wait_s < 0:
            raise ConfigError(f"pose wait must be >= 0 seconds, got {self.wait_s!r}")


@dataclass(frozen=True)
class FrameResult:
    """What happened to one frame.

    Attributes
    ----------
    detection : the hand that was published (with ``hand="both"``: the first of them), or None.
    pose : the corrected pose used for the overlay (daemon's or local fit), or None.
    camera_from_root : (4, 4) PnP placement of ``pose`` in the vision camera, or None.
    reprojection_error_px : RMS of that placement, or NaN.
    overlay_bgr : the composed overlay image, or None.
    timings_s : seconds per stage: detect, publish, fit (waiting for or computing the pose),
        place, overlay (drawing or rendering the twin), write (the overlay file).
    """

    frame: Frame
    detection: HandDetection | None
    seq: int | None
    pose: HandPose | None
    camera_from_root: FloatArray | None
    reprojection_error_px: float
    overlay_bgr: UInt8Array | None
    timings_s: dict[str, float]
    detections: tuple[HandDetection, ...] = ()  # every hand published, sides after tracking
    # the placed corrected pose of each hand drawn in the overlay (``detections``' order)
    placements: tuple[Placement, ...] = ()


class VisionBridge:
    """Runs :class:`BridgeConfig` over its source: iterate :meth:`frames`."""

    def __init__(self, config: BridgeConfig) -> None:
        from vhand_live.client import ObservationSender, PoseStream

        self.config = config
        self.seq = 0
        self.detected = 0
        self.frames_seen = 0
        self._closed = False
        self.tracker = HandIdentityTracker()
        self._intrinsics: CameraIntrinsics | None = None
        # --local-fit: one warm-started fitter per side
        self._fitters: dict[str, KeypointFitter] = {}
        self._renderer: Any = None
        self._writer: OverlayWriter | None = None
        self.window: Any = None
        self.subscriber: PoseStream | None = None
        # Cheap checks first (files, display), then the parts that take time to start; if one
        # fails, those already open are closed again.
        self._calibration = load_calibration(config.calibration) if config.calibration else None
        with ExitStack() as opened:
            if config.show:
                from vhand_live.vision.window import PreviewWindow

                self.window = PreviewWindow(title=f"vhand vision: {config.source}")
                opened.callback(self.window.close)
            self.source = open_frames(config.source, fps=config.fps, limit=config.limit)
            static = config.static_images
            if static is None:
                static = self.source.kind in ("folder", "image")
            self.detector = MediaPipeHands(
                max_hands=2 if config.hand == "both" else 1,
                model_complexity=config.model_complexity,
                min_detection_confidence=config.min_detection_confidence,
                static_images=static,
            )
            opened.callback(self.detector.close)
            self.publisher = ObservationSender(config.observe)
            opened.callback(self.publisher.close)
            if (config.overlay is not None or config.show) and not config.local_fit:
                # both hands: each frame's pose is awaited for the hand it detected
                self.subscriber = PoseStream(config.poses)
                opened.callback(self.subscriber.close)
            self._opened = opened.pop_all()

    @property
    def overlay_files(self) -> list[Path]:
        """The overlay images or video written so far."""
        return [] if self._writer is None else list(self._writer.written)

    # ----------------------------------------------------------------------------- per frame
    def intrinsics_for(self, image_bgr: UInt8Array) -> CameraIntrinsics:
        """The camera for this frame size (from the calibration, else the field of view)."""
        h, w = image_bgr.shape[:2]
        if self._intrinsics is None or self._intrinsics.size != (w, h):
            if self._calibration is not None:
                self._intrinsics = self._calibration.scaled_to((w, h))
            else:
                self._intrinsics = intrinsics_from_fov(
                    (w, h), self.config.fov_deg, axis=self.config.fov_axis
                )
        return self._intrinsics

    def frames(self) -> Iterator[FrameResult]:
        """Process the source frame by frame; closes everything when exhausted or abandoned."""
        if not self.publisher.wait_for_subscriber(self.config.connect_timeout_s):
            log.warning(
                "no daemon subscribed at %s yet; observations are dropped until one does "
                "(start `vhand serve --source observation`)",
                self.config.observe,
            )
        t_wall0 = time.time()
        try:
            for frame in self.source.frames:
                yield self._process(frame, t_wall0)
                if self.window is not None and self.window.should_close:
                    break
        finally:
            self.close()

    def _process(self, frame: Frame, t_wall0: float) -> FrameResult:
        cfg = self.config
        timings: dict[str, float] = {}
        self.frames_seen += 1
        image = frame.image_bgr[:, ::-1].copy() if cfg.mirrored else frame.image_bgr
        t = time.perf_counter()
        found = self.detector.detect(image)
        stamp = t_wall0 + frame.time_s
        if cfg.hand == "both":
            h, w = image.shape[:2]
            published = tracked_hands(self.tracker, found, (w, h), stamp)
        else:
            one = select_hand(found, cfg.hand)
            published = [] if one is None else [one]
        det = published[0] if published else None
        timings["detect"] = time.perf_counter() - t
        intr = self.intrinsics_for(image)
        seq: int | None = None
        t = time.perf_counter()
        for hand in published:  # both hands of a frame share its stamp
            seq = self.seq
            self.publisher.send(
                observation_frames(
                    hand, intr, seq=seq, stamp=stamp, world_from_camera=cfg.world_from_camera
                )
            )
            self.seq += 1
        self.detected += bool(published)
        timings["publish"] = time.perf_counter() - t
        pose = None
        camera_from_root = None
        err = float("nan")
        overlay = None
        placements: list[Placement] = []
        if cfg.overlay is not None or cfg.show:
            timings["place"] = 0.0
            posed: list[HandDetection] = []  # the hands with a placed pose, in order
            t = time.perf_counter()
            answers = self._poses_for(published, stamp)
            timings["fit"] = time.perf_counter() - t
            for hand_det, answer in zip(published, answers, strict=True):  # every hand is drawn
                t = time.perf_counter()
                if answer is not None:
                    try:
                        placements.append(
                            place_on_pixels(
                                answer[0],
                                intr.undistort_px(hand_det.keypoints_px),
                                intr.K,
                                model_keypoints_m=answer[1],
                                confidence=hand_det.confidence,
                                world_from_camera=cfg.world_from_camera,
                            )
                        )
                        posed.append(hand_det)
                    except FitError as exc:
                        log.info("frame %d: no placement: %s", frame.index, exc)
                timings["place"] += time.perf_counter() - t
            # the first hand's answer and placement (``detection``'s)
            pose = answers[0][0] if answers and answers[0] is not None else None
            if placements and posed[0] is det:
                camera_from_root = placements[0].camera_from_root
                err = placements[0].reprojection_error_px
            t = time.perf_counter()
            seen, twin_view, status = self._compose(image, intr, published, placements)
            if cfg.mirrored:  # back to the view the user knows
                seen, twin_view = seen[:, ::-1], twin_view[:, ::-1]
            seen, twin_view = label(seen, "vision"), label(twin_view, status)
            overlay = side_by_side(seen, twin_view) if cfg.side_by_side else twin_view
            if self.window is not None:
                self.window.show(overlay if cfg.side_by_side else side_by_side(seen, twin_view))
            timings["overlay"] = time.perf_counter() - t
            if cfg.overlay is not None:
                t = time.perf_counter()
                self._write(overlay, frame.name)
                timings["write"] = time.perf_counter() - t
        return FrameResult(
            frame,
            det,
            seq,
            pose,
            camera_from_root,
            err,
            overlay,
            timings,
            tuple(published),
            tuple(placements),
        )

    def _poses_for(
        self, dets: Sequence[HandDetection], stamp: float
    ) -> list[tuple[HandPose, FloatArray] | None]:
        """:meth:`_pose_for` of each hand, all within one wait for this frame's answers: the
        pose stream holds the other hand's answer while one hand's is waited for."""
        deadline = time.monotonic() + self.config.wait_s
        return [self._pose_for(det, stamp, deadline) for det in dets]

    def _answer(self, msg: PoseMessage) -> tuple[HandPose, FloatArray]:
        if msg.keypoints_m is None:
            return msg.pose, root_keypoints(msg.pose, self.config.hand_size)
        return msg.pose, keypoints_in_root_frame(msg.pose, msg.keypoints_m)

    def _pose_for(
        self, det: HandDetection, stamp: float, deadline: float
    ) -> tuple[HandPose, FloatArray] | None:
        """The corrected pose and its model keypoints (21, 3) in its root frame, or None when
        the daemon's did not come by ``deadline`` (``time.monotonic()``)."""
        if self.config.local_fit:
            fitter = self._get_fitter(det.hand)
            try:
                fr = fitter.fit(det.keypoints_m, confidence=det.confidence, hand=det.hand)
            except VHandError as exc:
                log.info("local fit failed: %s", exc)
                return None
            return fr.pose, keypoints_in_root_frame(fr.pose, fr.keypoints_m)
        assert self.subscriber is not None
        timeout_s = max(0.0, deadline - time.monotonic())
        msg = self.subscriber.wait_for_stamp(stamp, timeout_s, hand=det.hand)
        if msg is None:
            # (the frame's hands share one deadline: a second hand waits what is left of it)
            log.info(
                "no corrected pose of the %s hand from %s within the frame's %.1f s wait",
                det.hand,
                self.config.poses,
                self.config.wait_s,
            )
            return None
        return self._answer(msg)

    def _get_fitter(self, side: str) -> KeypointFitter:
        """The local fitter of one side (two hands: each keeps its own warm start)."""
        if side not in self._fitters:
            self._fitters[side] = KeypointFitter(size=self.config.hand_size)
        return self._fitters[side]

    def _compose(
        self,
        image: UInt8Array,
        intr: CameraIntrinsics,
        dets: Sequence[HandDetection],
        placements: Sequence[Placement],
    ) -> tuple[UInt8Array, UInt8Array, str]:
        """The input with MediaPipe's landmarks, the input with the twin over it, a status
        (every hand: ``--hand both`` draws both)."""
        cfg = self.config
        seen = image
        for det in dets:
            seen = draw_skeleton(seen, det.keypoints_px, VISION_COLOR_BGR)
        twin_view = image.copy()
        for placement in placements:
            if cfg.overlay == "translucent":
                rgb, mask = self._render(placement, intr)
                twin_view = blend_twin(twin_view, rgb, mask)
            else:
                twin_view = draw_skeleton(twin_view, placement.keypoints_px)
        if placements:
            errors = ", ".join(f"{p.reprojection_error_px:.1f}" for p in placements)
            status = f"twin: reprojection {errors} px"
        else:
            status = "no hand" if not dets else "hand seen, no corrected pose"
        if cfg.overlay == "wireframe" and not cfg.side_by_side:
            for det in dets:
                twin_view = draw_skeleton(twin_view, det.keypoints_px, VISION_COLOR_BGR, 1)
        return seen, twin_view, status

    def _render(
        self, placement: Placement, intr: CameraIntrinsics
    ) -> tuple[UInt8Array, NDArray[np.bool_]]:
        from vhand_live.fitting.keypoints import estimate_hand_size
        from vhand_live.render import CameraRig, Renderer, RenderStyle
        from vhand_live.render.camera import Camera
        from vhand_live.vision.alignment import aligned_camera

        wfc = self.config.world_from_camera
        base = Camera((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), size=intr.size)
        cam = aligned_camera(intr.camera_model(wfc), base)
        if self._renderer is None:
            self._renderer = Renderer.offscreen(intr.size, hand_size=self.config.hand_size)
        # Draw the hand at the size the fit used (the daemon estimates it from the bones), each
        # hand at its own (two hands of two sizes must not re-skin every frame); a new skin is
        # adapted from the built one, and only for a change of more than 2 mm.
        model = placement.model_keypoints_m
        size = estimate_hand_size(model, np.ones(len(model)))
        hand = placement.pose.hand
        current = self._renderer.size_of(hand)
        if size is not None and (
            abs(size.length_mm - current.length_mm) > 2.0
            or abs(size.breadth_mm - current.breadth_mm) > 2.0
        ):
            self._renderer.set_hand_size(size, hand)
        # The coloured hand (one colour per finger) stands out from the skin in the frame.
        out = self._renderer.render(
            placement.pose,
            CameraRig([cam]),
            cameras=[cam.id],
            style=RenderStyle(colors="fingers"),
            outputs=("rgb", "mask"),
        )[cam.id]
        return np.asarray(out.rgb, dtype=np.uint8), np.asarray(out.mask) > 0

    def _write(self, overlay: UInt8Array, name: str) -> None:
        cfg = self.config
        if cfg.out_dir is None and self.source.output_dir is None:
            return
        if self._writer is None:
            out_dir = cfg.out_dir or (self.source.output_dir / "vision-overlay")  # type: ignore[operator]
            stem = Path(self.source.location).stem or "camera"
            self._writer = OverlayWriter(out_dir, cfg.output, stem, self.source.fps)
        self._writer.write(overlay, name)

    def close(self) -> None:
        """Release MediaPipe, the sockets, the writer and the renderer (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            self._writer.close()
        if self._renderer is not None:
            self._renderer.close()
        self._opened.close()  # window, detector, sockets (in reverse order of opening)
