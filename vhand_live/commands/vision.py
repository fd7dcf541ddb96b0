"""``vhand vision``: MediaPipe Hands on a video, an image folder or a camera drives the twin."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

DESCRIPTION = """\
Run MediaPipe Hands on INPUT (a video file, an image folder, one image, or a camera index such
as 0) and publish each detected hand as a vhand.observation/1 message (world keypoints, image
keypoints, the camera K, confidence, handedness) to the daemon's observation endpoint. Start the
daemon with `vhand serve --source observation`. With --overlay, the corrected pose coming back
from the daemon (or a local fit with --local-fit) is placed in the camera by PnP and drawn over
each frame; overlays go next to the input (INPUT_FOLDER/vision-overlay/) or to --out.
"""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "vision",
        help="drive the twin from MediaPipe Hands on a video, image folder or camera",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "input",
        nargs="*",
        help="video file, image folder, image file, or camera index (0, 1...); with --rig one "
        "per rig camera, in the rig's order",
    )
    p.add_argument(
        "--observe", default=None, help="daemon observation endpoint (default tcp://127.0.0.1:5556)"
    )
    p.add_argument(
        "--poses",
        default=None,
        help="daemon pose endpoint for the overlay (default tcp://127.0.0.1:5557)",
    )
    p.add_argument(
        "--hand",
        choices=("any", "right", "left", "both"),
        default="any",
        help="which hand to follow (default: the most confident one); both: up to two hands, "
        "each published with its side from identity tracking across frames",
    )
    p.add_argument(
        "--mirrored",
        action="store_true",
        help="the input is a mirrored selfie view (flipped back before detection)",
    )
    cam = p.add_argument_group("camera")
    cam.add_argument(
        "--fov",
        type=float,
        default=None,
        help="field of view in degrees when there is no calibration (default 60)",
    )
    cam.add_argument(
        "--fov-axis",
        choices=("horizontal", "vertical", "diagonal"),
        default="horizontal",
        help="which extent --fov spans",
    )
    cam.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="camera calibration: JSON {K, size, dist} or OpenCV YAML/XML",
    )
    cam.add_argument(
        "--camera-pose",
        type=Path,
        default=None,
        help="JSON file with the camera's 4x4 world_from_camera (OpenCV axes)",
    )
    rig = p.add_argument_group(
        "several cameras",
        "a calibrated rig (vhand cameras calibrate/export): one observation per instant with "
        "every view's keypoints; the daemon triangulates and fits them all (see the README)",
    )
    rig.add_argument("--rig", type=Path, default=None, help="rig file (vhand.rig/1)")
    rig.add_argument(
        "--sync",
        choices=("index", "time"),
        default="index",
        help="match the inputs' frames by index (default) or by timestamp",
    )
    rig.add_argument(
        "--sync-tolerance-ms",
        type=float,
        default=1000.0 / 60.0,
        help="--sync time: frames within this many ms are one instant (default 16.7)",
    )
    rig.add_argument(
        "--workers",
        type=int,
        default=None,
        help="MediaPipe worker processes, the cameras shared among them (default: one per camera)",
    )
    det = p.add_argument_group("detection")
    det.add_argument(
        "--static",
        dest="static_images",
        action="store_true",
        default=None,
        help="detect in every frame on its own (default for image folders)",
    )
    det.add_argument(
        "--track",
        dest="static_images",
        action="store_false",
        help="track the hand between frames (default for video and cameras)",
    )
    det.add_argument(
        "--model-complexity",
        type=int,
        choices=(0, 1),
        default=1,
        help="MediaPipe landmark model: 0 lite, 1 full (default)",
    )
    det.add_argument(
        "--min-detection",
        type=float,
        default=0.5,
        help="palm detector confidence threshold in [0, 1] (default 0.5)",
    )
    out = p.add_argument_group("overlay")
    out.add_argument(
        "--overlay",
        choices=("wireframe", "translucent"),
        default=None,
        help="draw the twin over each frame",
    )
    out.add_argument(
        "--output",
        choices=("images", "video"),
        default="images",
        help="write overlays as PNG images or one AVI video (default images)",
    )
    out.add_argument("--out", type=Path, default=None, help="overlay folder")
    out.add_argument(
        "--side-by-side",
        action="store_true",
        help="input with MediaPipe landmarks on the left, the twin on the right",
    )
    out.add_argument(
        "--show",
        action="store_true",
        help="a window with the side-by-side view (needs a display; close it to stop)",
    )
    out.add_argument(
        "--local-fit",
        action="store_true",
        help="fit in this process instead of waiting for the daemon's pose",
    )
    out.add_argument(
        "--wait",
        type=float,
        default=1.0,
        help="seconds to wait for the daemon's corrected pose per frame",
    )
    p.add_argument("--fps", type=float, default=30.0, help="nominal rate of an image folder")
    p.add_argument("--frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--hand-size", default=None, help="hand size preset of the fitted model")
    p.add_argument("--json", action="store_true", help="one JSON line per frame, then a summary")
    loop = p.add_argument_group(
        "closed loop",
        "render known gestures from the rig, run MediaPipe on them, send the observations "
        "through the daemon (or --local-fit) and compare with the known poses",
    )
    loop.add_argument(
        "--closed-loop", action="store_true", help="run the closed loop instead of reading INPUT"
    )
    loop.add_argument(
        "--gestures",
        default="basic/open,basic/fist,basic/point,asl-letters/V",
        help="comma-separated GROUP/NAME of the gesture database",
    )
    loop.add_argument("--cameras", default="0,3,6", help="comma-separated rig camera ids")
    loop.add_argument(
        "--rig-subsets",
        default=None,
        help="fuse the views instead: semicolon-separated camera subsets, e.g. "
        "'0;0,3;0,3,6;0,3,6,8', each gesture and subset sent to the daemon (or fitted in "
        "process with --local-fit); prints the table of the README",
    )
    loop.add_argument(
        "--two-hand-signs",
        default=None,
        help="the two-hand loop instead: comma-separated two-handed animations (e.g. "
        "asl-two-handed/book,asl-two-handed/help; 'default' for six built-ins), each rendered "
        "from --cameras, both hands detected and tracked, sent to a daemon with a right and a "
        "left channel",
    )
    loop.add_argument(
        "--fused",
        action="store_true",
        help="with --two-hand-signs: the cameras as one rig, each instant's views grouped into "
        "hands and each hand one observation of all its views (as --rig --hand both)",
    )
    loop.add_argument("--database", default=None, help="SQLite gesture database file")
    loop.add_argument("--control", default=None, help="daemon control endpoint, to count drops")
    p.set_defaults(func=run)


def _camera_pose(path: Path) -> Any:
    import numpy as np

    from vhand_live.errors import ConfigError

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"camera pose file {str(path)!r} is not readable JSON: {exc}") from None
    raw = data.get("world_from_camera") if isinstance(data, dict) else data
    try:
        m = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError):
        m = np.zeros(0)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ConfigError(
            f"camera pose file {str(path)!r} must hold a 4x4 world_from_camera matrix "
            "(or a map with that key)"
        )
    return m


def _camera_ids(text: str) -> list[int]:
    """``--cameras 0,3,6`` as ids (a ConfigError naming the flag otherwise)."""
    from vhand_live.errors import ConfigError

    try:
        return [int(c) for c in text.split(",")]
    except ValueError:
        raise ConfigError(f"--cameras must be comma-separated ids, got {text!r}") from None


def _shared_options(args: argparse.Namespace) -> dict[str, Any]:
    """The settings one camera's :class:`BridgeConfig` and a rig's :class:`MultiViewConfig`
    share (the socket, the hand, the detector, pacing, the fit), taken from the flags once."""
    from vhand_live.wire import DEFAULT_OBSERVE

    return {
        "observe": args.observe or DEFAULT_OBSERVE,
        "hand": args.hand,
        "static_images": args.static_images,
        "model_complexity": args.model_complexity,
        "min_detection_confidence": args.min_detection,
        "fps": args.fps,
        "limit": args.frames,
        "local_fit": args.local_fit,
        "hand_size": args.hand_size,
    }


def run_closed_loop(args: argparse.Namespace) -> int:
    from vhand_live.db import GestureDB
    from vhand_live.vision.detector import MediaPipeHands
    from vhand_live.vision.evaluation import (
        DaemonFitLink,
        LocalFitLink,
        PoseLink,
        evaluate_views,
        gesture_poses,
        markdown_table,
        render_views,
        summarise,
    )

    if args.two_hand_signs is not None:
        return _run_two_hand_loop(args)
    if args.fused:
        from vhand_live.errors import ConfigError

        raise ConfigError("--fused goes with --two-hand-signs (one hand: --rig-subsets)")
    names = [n.strip() for n in args.gestures.split(",") if n.strip()]
    cameras = _camera_ids(args.cameras)
    with GestureDB.open(args.database) as db:
        poses = gesture_poses(names, db)
    if args.rig_subsets is not None:
        return _run_rig_loop(args, poses)
    views = render_views(poses, cameras)
    link: PoseLink
    if args.local_fit:
        from vhand_live.vision.fitting import ObservationFitter

        link = LocalFitLink(ObservationFitter(size=args.hand_size))
    else:
        daemon = _daemon_link(args)
        link = daemon
    try:
        with MediaPipeHands(
            static_images=True,
            model_complexity=args.model_complexity,
            min_detection_confidence=args.min_detection,
        ) as detector:
            results = evaluate_views(views, link, detector=detector)
    finally:
        if isinstance(link, DaemonFitLink):
            link.close()
    if args.json:
        print(json.dumps({"views": [r.to_dict() for r in results], "summary": summarise(results)}))
    else:
        print(markdown_table(results))
        print(json.dumps(summarise(results)))
    return 0


def _run_two_hand_loop(args: argparse.Namespace) -> int:
    """Two-handed signs through MediaPipe, identity tracking and a two-channel daemon."""
    from vhand_live.db import GestureDB
    from vhand_live.errors import ConfigError
    from vhand_live.vision.two_hand_loop import (
        DEFAULT_SIGNS,
        TwoHandLink,
        evaluate_two_hands,
        evaluate_two_hands_rig,
        summary,
        two_hand_table,
    )
    from vhand_live.wire import DEFAULT_OBSERVE, DEFAULT_PUB

    if args.two_hand_signs == "default":
        signs = list(DEFAULT_SIGNS)
    else:
        signs = [s.strip() for s in args.two_hand_signs.split(",") if s.strip()]
    cameras = _camera_ids(args.cameras)
    link = TwoHandLink(
        args.observe or DEFAULT_OBSERVE, args.poses or DEFAULT_PUB, timeout_s=max(args.wait, 0.1)
    )
    try:
        if not link.wait_ready(10.0):
            raise ConfigError(
                f"no daemon subscribed at {args.observe or DEFAULT_OBSERVE}; start "
                "`vhand serve --source right=observation --source left=observation`"
            )
        with GestureDB.open(args.database) as db:
            for sign in signs:
                if not db.has_animation(sign):
                    raise ConfigError(f"no animation {sign!r} in the database")
            if args.fused:
                results = evaluate_two_hands_rig(
                    db,
                    link,
                    signs=signs,
                    cameras=cameras,
                    model_complexity=args.model_complexity,
                    workers=args.workers,
                )
            else:
                results = evaluate_two_hands(
                    db, link, signs=signs, cameras=cameras, model_complexity=args.model_complexity
                )
    finally:
        link.close()
    if args.json:
        print(json.dumps({"hands": [r.to_dict() for r in results], "summary": summary(results)}))
    else:
        print(two_hand_table(results))
        print(json.dumps(summary(results)))
    return 0


def _daemon_link(args: argparse.Namespace) -> Any:
    """A :class:`DaemonFitLink` to the running daemon, or a ConfigError naming how to start one."""
    from vhand_live.errors import ConfigError
    from vhand_live.vision.evaluation import DaemonFitLink
    from vhand_live.wire import DEFAULT_OBSERVE, DEFAULT_PUB

    daemon = DaemonFitLink(
        args.observe or DEFAULT_OBSERVE,
        args.poses or DEFAULT_PUB,
        control=args.control,
        timeout_s=max(args.wait, 0.1),
    )
    if not daemon.wait_ready(10.0):
        daemon.close()
        raise ConfigError(
            f"no daemon subscribed at {args.observe or DEFAULT_OBSERVE}; start "
            "`vhand serve --source observation` (or use --local-fit)"
        )
    return daemon


def _run_rig_loop(args: argparse.Namespace, poses: Any) -> int:
    """The closed loop over camera subsets, fused (and the wrong-view robustness check)."""
    import numpy as np

    from vhand_live.errors import ConfigError
    from vhand_live.vision.detector import MediaPipeHands
    from vhand_live.vision.evaluation import (
        angle_errors,
        detect_views,
        evaluate_rig,
        render_views,
        rig_table,
    )

    try:
        subsets = [
            [int(c) for c in part.split(",")] for part in args.rig_subsets.split(";") if part
        ]
    except ValueError:
        raise ConfigError(
            f"--rig-subsets must be like '0;0,3;0,3,6', got {args.rig_subsets!r}"
        ) from None
    cameras = sorted({c for s in subsets for c in s})
    views = render_views(poses, cameras)
    with MediaPipeHands(
        static_images=True,
        model_complexity=args.model_complexity,
        min_detection_confidence=args.min_detection,
    ) as detector:
        found = detect_views(views, detector)
    size = args.hand_size or "male-p50"
    if args.local_fit:
        results = evaluate_rig(views, subsets, found, size=size)
    else:
        daemon = _daemon_link(args)
        try:
            results = evaluate_rig(views, subsets, found, link=daemon)
        finally:
            daemon.close()
    out: dict[str, Any] = {"rig": [r.to_dict() for r in results]}
    widest = max(subsets, key=len)
    if len(widest) >= 3:
        # robustness: the last camera of the widest subset reports another gesture's hand
        names = list(poses)
        last = widest[-1]
        wrong = {
            (g, last): found[(names[(k + 1) % len(names)], last)]
            for k, g in enumerate(names)
            if (names[(k + 1) % len(names)], last) in found
        }
        # in process: which views the fusion kept is not on the wire
        clean_rows = evaluate_rig(views, [widest], found, size=size)
        clean = {r.gesture: r for r in clean_rows}
        corrupt = evaluate_rig(views, [widest], found, size=size, replace_view=wrong)
        # RMS over the digit angles of (fit with the wrong view - clean fit)
        diffs = [
            angle_errors(r.pose, clean_pose)[1]
            for r in corrupt
            if r.pose is not None and (clean_pose := clean[r.gesture].pose) is not None
        ]
        out["wrong_view"] = {
            "camera": last,
            "dropped": sum(last not in r.views_used for r in corrupt),
            "gestures": len(corrupt),
            "angle_rms_from_clean_deg": {
                "median": round(float(np.median(diffs)), 2) if diffs else None,
                "max": round(float(np.max(diffs)), 2) if diffs else None,
            },
        }
    if args.json:
        print(json.dumps(out))
    else:
        print(rig_table(results))
        print(json.dumps(out.get("wrong_view")))
    return 0


def _check_endpoints(args: argparse.Namespace) -> None:
    """Reject malformed endpoints before MediaPipe and the renderer take seconds to load.

    The bridge connects rather than binds, so a remote daemon's address is fine.
    """
    from vhand_live.daemon.config import check_endpoint

    for key in ("observe", "poses", "control"):
        value = getattr(args, key, None)
        if value is not None:
            check_endpoint(value, f"--{key}", allow_remote=True)


def run_rig(args: argparse.Namespace) -> int:
    """Several synchronised cameras of a calibrated rig (:mod:`vhand_live.vision.multiview`)."""
    from vhand_live.vision.multiview import MultiViewBridge, MultiViewConfig
    from vhand_live.vision.rig import Rig

    config = MultiViewConfig(
        rig=Rig.load(args.rig),
        inputs=args.input,
        sync=args.sync,
        tolerance_s=args.sync_tolerance_ms / 1000.0,
        workers=args.workers,
        **_shared_options(args),
    )
    bridge = MultiViewBridge(config)
    errors: list[float] = []
    for r in bridge.instants():
        fitted = r.fitted
        fits = [h.fitted for h in r.hands.values()] if r.hands else [fitted]
        errors.extend(f.reprojection_error_px for f in fits if f is not None)
        if args.json:
            both = {  # --hand both: each hand's views and observation
                side: {"views_detected": [d is not None for d in h.detections], "seq": h.seq}
                for side, h in r.hands.items()
            }
            print(
                json.dumps(
                    {
                        **({"hands": both} if both else {}),
                        "instant": r.index,
                        "views_detected": [d is not None for d in r.detections],
                        "hand": r.hand,
                        "seq": r.seq,
                        "views_used": None if fitted is None else list(fitted.views_used),
                        "reprojection_px": None
                        if fitted is None
                        else round(fitted.reprojection_error_px, 2),
                        "ms": {k: round(v * 1000, 2) for k, v in r.timings_s.items()},
                    }
                ),
                flush=True,
            )
    summary = {
        "instants": bridge.instants_seen,
        "published": bridge.published,
        "fitted": len(errors),
        "mean_reprojection_px": round(sum(errors) / len(errors), 2) if errors else None,
    }
    if args.json:
        print(json.dumps({"summary": summary}))
    else:
        print(
            f"vhand vision: {summary['instants']} instants of {len(args.input)} cameras, "
            f"{summary['published']} observations published to {config.observe}"
        )
    return 0


def run(args: argparse.Namespace) -> int:
    from vhand_live.errors import ConfigError
    from vhand_live.vision.bridge import BridgeConfig, VisionBridge

    _check_endpoints(args)
    if args.closed_loop:
        return run_closed_loop(args)
    if args.rig is not None:
        return run_rig(args)
    if not args.input:
        raise ConfigError("expected INPUT (a video, an image folder, an image or a camera index)")
    if len(args.input) > 1:
        raise ConfigError(f"{len(args.input)} INPUTs given: several cameras need --rig RIG.json")
    from vhand_live.vision.intrinsics import DEFAULT_HFOV_DEG
    from vhand_live.wire import DEFAULT_PUB

    config = BridgeConfig(
        source=args.input[0],
        poses=args.poses or DEFAULT_PUB,
        mirrored=args.mirrored,
        fov_deg=DEFAULT_HFOV_DEG if args.fov is None else args.fov,
        fov_axis=args.fov_axis,
        calibration=args.calibration,
        world_from_camera=None if args.camera_pose is None else _camera_pose(args.camera_pose),
        overlay=args.overlay,
        output=args.output,
        out_dir=args.out,
        side_by_side=args.side_by_side,
        show=args.show,
        wait_s=args.wait,
        **_shared_options(args),
    )
    bridge = VisionBridge(config)
    errors = []
    for result in bridge.frames():
        det = result.detection
        if not math.isnan(result.reprojection_error_px):
            errors.append(result.reprojection_error_px)
        if args.json:
            print(
                json.dumps(
                    {
                        "frame": result.frame.index,
                        "name": result.frame.name,
                        "detected": det is not None,
                        "seq": result.seq,
                        "hand": None if det is None else det.hand,
                        "score": None if det is None else round(det.score, 4),
                        "posed": result.pose is not None,
                        "reprojection_px": None
                        if math.isnan(result.reprojection_error_px)
                        else round(result.reprojection_error_px, 2),
                        "ms": {k: round(v * 1000, 2) for k, v in result.timings_s.items()},
                    }
                ),
                flush=True,
            )
    summary: dict[str, Any] = {
        "frames": bridge.frames_seen,
        "published": bridge.detected,
        "placed": len(errors),
        "mean_reprojection_px": round(sum(errors) / len(errors), 2) if errors else None,
        "overlays": [str(p) for p in bridge.overlay_files],
    }
    if args.json:
        print(json.dumps({"summary": summary}))
    else:
        print(
            f"vhand vision: {summary['frames']} frames, {summary['published']} hands published "
            f"to {config.observe}, {summary['placed']} placed"
            + (f" (mean reprojection {summary['mean_reprojection_px']} px)" if errors else "")
        )
        if summary["overlays"]:
            print(f"overlays: {Path(summary['overlays'][0]).parent}")
    return 0
