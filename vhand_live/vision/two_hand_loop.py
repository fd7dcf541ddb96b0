"""The closed loop with two hands: a two-handed sign rendered, MediaPipe, tracking, the daemon.

For each two-handed sign of the database (its animation, both hands moving) and each camera:

1. the renderer draws both hands frame by frame from that camera of the two-hand rig
   (:func:`~vhand_live.render.placement.pair_rig`; each hand at the sign's own root);
2. MediaPipe Hands (``max_num_hands=2``, tracking mode: the frames are a video) finds the hands;
3. :func:`~vhand_live.vision.bridge.tracked_hands` gives each detection its side by identity
   tracking across frames, as ``vhand vision --hand both`` does;
4. each hand travels as its own ``vhand.observation/1`` (the frame's stamp, one view: pixels,
   camera, world landmarks) to a daemon running a right and a left channel
   (``vhand serve --source right=observation --source left=observation``), whose own identity
   tracking routes it;
5. we compare, per true hand: found or not (a detection whose landmarks lie within a quarter of
   the hand's size of its projected keypoints), the side after tracking (what the bridge sent
   it as; and the twin's hand of that side, for the angles), MediaPipe's 2D error (mean px, and
   % of the longer side of the hand's keypoint box) and the joint-angle RMS of the pose the
   daemon published for that side (wrist angles excluded, as in the one-hand loop).

Each camera's frames are their own video: the stamps of the next one start a minute later, so
that the trackers start afresh.

:func:`evaluate_two_hands_rig` runs the same signs with the cameras as one rig instead, as
``vhand vision --rig RIG --hand both`` does: each camera's frames an image folder, MediaPipe per
view in worker processes (tracking mode, two hands), each instant's views grouped into hands
and tracked (:func:`~vhand_live.vision.multiview.assign_hands`), and each hand one observation
with all the views that saw it, which the daemon triangulates and fits in the rig's world. Per
true hand it adds the number of views that saw it and the placement error (mean distance of
the published 21 keypoints from the true ones, mm).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.dofs import DIGITS
from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import HANDS, Hand, HandPose
from vhand_live.vision.evaluation import angle_errors

FloatArray = NDArray[np.float64]

DEFAULT_SIGNS = (
    "asl-two-handed/book",
    "asl-two-handed/help",
    "asl-two-handed/more",
    "asl-two-handed/name",
    "asl-two-handed/school",
    "asl-two-handed/sign",
)
# a detection further than this fraction of the hand's size from every true hand is not one
MATCH_FRACTION = 0.25
# seconds between the stamps of two cameras' videos (trackers forget a hand after 0.5 s)
VIDEO_GAP_S = 60.0


@dataclass
class HandFrames:
    """One true hand of one sign seen by one camera, over the sign's frames."""

    sign: str
    camera: int | None  # None: the rig's cameras fused (``cameras``)
    hand: Hand
    frames: int = 0
    detected: int = 0
    side_correct: int = 0
    error_px: list[float] = field(default_factory=list)
    error_pct: list[float] = field(default_factory=list)
    angle_rms_deg: list[float] = field(default_factory=list)
    digit_rms_deg: dict[str, list[float]] = field(default_factory=dict)
    cameras: tuple[int, ...] = ()
    views: list[int] = field(default_factory=list)  # fused: views that saw the found hand
    placement_mm: list[float] = field(default_factory=list)  # fused: published keypoints

    def to_dict(self) -> dict[str, Any]:
        def med(v: list[float]) -> float | None:
            return round(float(np.median(v)), 2) if v else None

        return {
            "sign": self.sign,
            "camera": self.camera,
            "hand": self.hand,
            "frames": self.frames,
            "detected": self.detected,
            "side_correct": self.side_correct,
            "error_px": med(self.error_px),
            "error_pct": med(self.error_pct),
            "angle_rms_deg": med(self.angle_rms_deg),
            **(
                {
                    "cameras": list(self.cameras),
                    "views": med([float(v) for v in self.views]),
                    "placement_mm": med(self.placement_mm),
                }
                if self.cameras
                else {}
            ),
        }


class TwoHandLink:
    """Both hands of an instant to a running daemon and their published poses back."""

    def __init__(self, observe: str, poses: str, *, timeout_s: float = 3.0) -> None:
        from vhand_live.client import ObservationSender, PoseStream

        self.timeout_s = timeout_s
        self.observe = observe
        self.publisher = ObservationSender(observe)
        self.stream = PoseStream(poses)

    def wait_ready(self, timeout_s: float) -> bool:
        return self.publisher.wait_for_subscriber(timeout_s)

    def exchange(self, messages: Sequence[list[bytes]], stamp: float) -> dict[str, Any]:
        """Send the instant's observations; the poses published for them by side."""
        for frames in messages:
            self.publisher.send(frames)
        return self.receive(len(messages), stamp)

    def receive(self, count: int, stamp: float) -> dict[str, Any]:
        """The poses the daemon published for ``count`` observations of ``stamp``, by side
        (fewer when it published fewer within the timeout)."""
        out: dict[str, Any] = {}
        deadline = time.monotonic() + self.timeout_s
        while len(out) < count:
            msg = self.stream.receive_hand(max(0.0, deadline - time.monotonic()), None)
            if msg is None:
                break
            if msg.stamp == stamp:
                out[msg.pose.hand] = msg
        return out

    def close(self) -> None:
        self.publisher.close()
        self.stream.close()


def evaluate_two_hands(
    db: Any,
    link: TwoHandLink,
    *,
    signs: Sequence[str] = DEFAULT_SIGNS,
    cameras: Sequence[int] = (0, 3, 6),
    fps: float = 20.0,
    size: tuple[int, int] = (640, 480),
    model_complexity: int = 1,
) -> list[HandFrames]:
    """Run the loop of the module docstring; one :class:`HandFrames` per sign, camera, hand."""
    import cv2

    from vhand_live.render import Renderer
    from vhand_live.render.placement import pair_rig, place_pair
    from vhand_live.vision.bridge import tracked_hands
    from vhand_live.vision.detector import MediaPipeHands
    from vhand_live.vision.hand_identity import HandIdentityTracker
    from vhand_live.vision.intrinsics import CameraIntrinsics
    from vhand_live.vision.observation import observation_frames

    rig = pair_rig(size)
    kin = kinematics_for(None)  # the renderer's hand
    results: list[HandFrames] = []
    stamp0 = time.time()
    seq = 0
    with Renderer.offscreen(size) as renderer:
        for sign in signs:
            animation = db.get_animation(sign)
            _, batches = animation.sample_hands(fps=fps)
            pair = place_pair(batches)
            n = len(pair["right"])
            for cid in cameras:
                cam = rig.by_id(cid)
                intr = CameraIntrinsics(cam.K, cam.size)
                rows = {side: HandFrames(sign, cid, side) for side in HANDS}
                results.extend(rows.values())
                tracker = HandIdentityTracker()
                with MediaPipeHands(
                    max_hands=2, static_images=False, model_complexity=model_complexity
                ) as detector:
                    for i in range(n):
                        poses = {side: pair[side][i] for side in HANDS}
                        rgb = renderer.render(poses, rig, cameras=[cid])[cid].rgb
                        bgr = np.asarray(
                            cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), np.uint8
                        )
                        stamp = stamp0 + len(results) * VIDEO_GAP_S + i / fps
                        found = tracked_hands(tracker, detector.detect(bgr), size, stamp)
                        truth = {
                            side: cam.project(kin.keypoints(p)[0])[0] for side, p in poses.items()
                        }
                        messages = []
                        for det in found:
                            seq += 1
                            messages.append(
                                observation_frames(
                                    det,
                                    intr,
                                    seq=seq,
                                    stamp=stamp,
                                    world_from_camera=cam.world_from_camera,
                                )
                            )
                        published = link.exchange(messages, stamp) if messages else {}
                        _score_frame(rows, poses, truth, found, published)
    return results


def evaluate_two_hands_rig(
    db: Any,
    link: TwoHandLink,
    *,
    signs: Sequence[str] = DEFAULT_SIGNS,
    cameras: Sequence[int] = (0, 3, 6),
    fps: float = 20.0,
    size: tuple[int, int] = (640, 480),
    model_complexity: int = 1,
    workers: int | None = None,
) -> list[HandFrames]:
    """The signs seen by ``cameras`` as one rig (the module docstring): one :class:`HandFrames`
    per sign and hand, ``camera`` None and ``cameras`` set."""
    import cv2

    from vhand_live.render import Renderer
    from vhand_live.render.placement import pair_rig, place_pair
    from vhand_live.vision.multiview import MultiViewBridge, MultiViewConfig
    from vhand_live.vision.rig import Rig

    render_rig = pair_rig(size)
    cams = [render_rig.by_id(c) for c in cameras]
    entries = {e["id"]: e for e in render_rig.rig_cameras()}
    rig = Rig.from_entries([entries[c] for c in cameras])
    kin = kinematics_for(None)  # the renderer's hand
    results: list[HandFrames] = []
    with Renderer.offscreen(size) as renderer, tempfile.TemporaryDirectory() as tmp:
        for k, sign in enumerate(signs):
            _, batches = db.get_animation(sign).sample_hands(fps=fps)
            pair = place_pair(batches)
            folders = [Path(tmp) / f"sign{k}" / f"cam{c}" for c in cameras]
            for folder in folders:
                folder.mkdir(parents=True)
            truth_m: list[dict[Hand, FloatArray]] = []
            for i in range(len(pair["right"])):
                poses = {side: pair[side][i] for side in HANDS}
                images = renderer.render(poses, render_rig, cameras=list(cameras))
                for c, folder in zip(cameras, folders, strict=True):
                    bgr = cv2.cvtColor(np.ascontiguousarray(images[c].rgb), cv2.COLOR_RGB2BGR)
                    cv2.imwrite(str(folder / f"{i:05d}.png"), bgr)
                truth_m.append({side: kin.keypoints(p)[0] for side, p in poses.items()})
            rows = {side: HandFrames(sign, None, side, cameras=tuple(cameras)) for side in HANDS}
            results.extend(rows.values())
            bridge = MultiViewBridge(
                MultiViewConfig(
                    rig=rig,
                    inputs=[str(f) for f in folders],
                    observe=link.observe,
                    hand="both",
                    static_images=False,  # the frames are a video: MediaPipe tracks
                    model_complexity=model_complexity,
                    fps=fps,
                    workers=workers,
                    connect_timeout_s=10.0,
                )
            )
            for r in bridge.instants():
                i = r.index
                published = (
                    link.receive(len(r.hands), r.stamp) if r.hands and r.stamp is not None else {}
                )
                poses = {side: pair[side][i] for side in HANDS}
                _score_rig_instant(rows, poses, truth_m[i], cams, r.hands, published)
    return results


def _score_rig_instant(
    rows: dict[Hand, HandFrames],
    poses: dict[Hand, HandPose],
    truth_m: dict[Hand, FloatArray],
    cams: Sequence[Any],
    hands: dict[Hand, Any],
    published: dict[str, Any],
) -> None:
    """One instant of the fused loop: each published hand is the true hand its views'
    detections lie nearest (median over its views, within :data:`MATCH_FRACTION` of the hand's
    size in the image); each true hand takes the nearest such published hand."""
    truth_px = {side: [cam.project(kp)[0] for cam in cams] for side, kp in truth_m.items()}
    matches: dict[Hand, tuple[float, float, Hand, int]] = {}
    for published_side, hand in hands.items():
        per_true: dict[Hand, tuple[float, float]] = {}
        for side, per_view in truth_px.items():
            err, pct = [], []
            for det, px in zip(hand.detections, per_view, strict=True):
                if det is None:
                    continue
                longer = float(np.max(px.max(axis=0) - px.min(axis=0)))
                e = float(np.linalg.norm(det.keypoints_px - px, axis=1).mean())
                err.append(e)
                pct.append(e / longer)
            if err:
                per_true[side] = (float(np.median(err)), float(np.median(pct)))
        if not per_true:
            continue
        side = min(per_true, key=lambda s: per_true[s][0])
        err_px, frac = per_true[side]
        if frac > MATCH_FRACTION:
            continue
        views = sum(d is not None for d in hand.detections)
        if side not in matches or err_px < matches[side][0]:
            matches[side] = (err_px, frac, published_side, views)
    for side, row in rows.items():
        row.frames += 1
        if side not in matches:
            continue
        err_px, frac, published_side, views = matches[side]
        row.detected += 1
        row.error_px.append(err_px)
        row.error_pct.append(100.0 * frac)
        row.side_correct += published_side == side
        row.views.append(views)
        msg = published.get(side)
        if msg is not None:
            per, every = angle_errors(msg.pose, poses[side])
            row.angle_rms_deg.append(every)
            for d, v in per.items():
                row.digit_rms_deg.setdefault(d, []).append(v)
            row.placement_mm.append(
                1000.0
                * float(np.linalg.norm(np.asarray(msg.keypoints_m) - truth_m[side], axis=1).mean())
            )


def _score_frame(
    rows: dict[Hand, HandFrames],
    poses: dict[Hand, HandPose],
    truth_px: dict[Hand, FloatArray],
    found: Sequence[Any],
    published: dict[str, Any],
) -> None:
    """One frame's comparison for both true hands."""
    for side, row in rows.items():
        row.frames += 1
        px = truth_px[side]
        longer = float(np.max(px.max(axis=0) - px.min(axis=0)))
        errors = [float(np.linalg.norm(d.keypoints_px - px, axis=1).mean()) for d in found]
        if not errors or min(errors) > MATCH_FRACTION * longer:
            continue
        k = int(np.argmin(errors))
        # the other true hand must not lie nearer this detection
        other = truth_px["left" if side == "right" else "right"]
        if float(np.linalg.norm(found[k].keypoints_px - other, axis=1).mean()) < errors[k]:
            continue
        row.detected += 1
        row.error_px.append(errors[k])
        row.error_pct.append(100.0 * errors[k] / longer)
        row.side_correct += found[k].hand == side
        msg = published.get(side)
        if msg is not None:
            per, every = angle_errors(msg.pose, poses[side])
            row.angle_rms_deg.append(every)
            for d, v in per.items():
                row.digit_rms_deg.setdefault(d, []).append(v)


def two_hand_table(results: Sequence[HandFrames]) -> str:
    """Per sign and hand over the cameras: detection, side after tracking, 2D error, angles;
    for the fused rig also the views that saw the hand and the placement error."""
    fused = any(r.cameras for r in results)
    lines = [
        "| sign | hand | detected | side after tracking | 2D error median px (% box) "
        "| angle RMS median deg | per digit thumb/index/middle/ring/pinky |"
        + (" views median | placement median mm |" if fused else ""),
        "|---|---|---|---|---|---|---|" + ("---|---|" if fused else ""),
    ]
    keys = list(dict.fromkeys((r.sign, r.hand) for r in results))
    for sign, hand in [*keys, ("all", "right"), ("all", "left")]:
        rows = [r for r in results if r.hand == hand and sign in ("all", r.sign)]
        frames = sum(r.frames for r in rows)
        det = sum(r.detected for r in rows)
        side = sum(r.side_correct for r in rows)
        px = [v for r in rows for v in r.error_px]
        pct = [v for r in rows for v in r.error_pct]
        ang = [v for r in rows for v in r.angle_rms_deg]
        digits = "/".join(
            f"{np.median(v):.0f}"
            if (v := [x for r in rows for x in r.digit_rms_deg.get(d, [])])
            else "-"
            for d in DIGITS
        )
        line = (
            f"| {sign.split('/')[-1]} | {hand} | {det}/{frames} | {side}/{det} | "
            f"{_med(px)} ({_med(pct)}) | {_med(ang)} | {digits} |"
        )
        if fused:
            views = [float(v) for r in rows for v in r.views]
            line += f" {_med(views)} | {_med([v for r in rows for v in r.placement_mm])} |"
        lines.append(line)
    return "\n".join(lines)


def _med(values: list[float]) -> str:
    return "-" if not values else f"{float(np.median(values)):.1f}"


def summary(results: Sequence[HandFrames]) -> dict[str, Any]:
    """Per hand over everything: detection and side rates, median 2D and angle errors."""
    out: dict[str, Any] = {}
    for hand in HANDS:
        rows = [r for r in results if r.hand == hand]
        frames = sum(r.frames for r in rows)
        det = sum(r.detected for r in rows)
        ang = [v for r in rows for v in r.angle_rms_deg]
        pct = [v for r in rows for v in r.error_pct]
        out[hand] = {
            "frames": frames,
            "detection_rate": round(det / frames, 3) if frames else None,
            "side_correct_rate": round(sum(r.side_correct for r in rows) / det, 3) if det else None,
            "error_pct_median": round(float(np.median(pct)), 2) if pct else None,
            "angle_rms_median_deg": round(float(np.median(ang)), 2) if ang else None,
            "angle_rms_frames": len(ang),
        }
        placement = [v for r in rows for v in r.placement_mm]
        if placement:
            out[hand]["placement_median_mm"] = round(float(np.median(placement)), 2)
    return out
