"""``vhand render``: record a gesture or an animation from the nine-camera rig.

Writes a recording folder (``manifest.json`` of schema ``vhand.recording/1``, one PNG per camera
and frame, a ``vhand.frame/1`` JSON text file per frame); see :mod:`vhand_live.recorder`. With
``--out FILE.png``, one camera and one frame, it writes just that image for a quick look.

``--pose FILE`` may hold two hands: a map ``{"right": POSE, "left": POSE}`` (the shape of a
``vhand.hands/1`` message; each POSE a ``vhand.pose/1`` map or a list of them, a side may be
missing or null), recorded as a two-hand recording, framed by the two-hand rig; a hand without a
root of its own stands in the natural posture (:mod:`vhand_live.render.placement`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

_STYLES = ("solid", "lines", "points")
_LIGHTING = ("phong", "diffuse")
_COLORS = ("skin", "fingers")
_EXPORTS = ("freihand", "coco", "interhand")
_MAX_FRAMES = 1_000_000


def register(sub: Any) -> None:
    from vhand_live.commands._arguments import DB_HELP

    p = sub.add_parser(
        "render",
        help="record images, hand configurations and camera matrices",
        description="Render a gesture or an animation from the camera rig and write a recording "
        "folder: one PNG per camera and frame, a JSON text file per frame (pose, keypoints in "
        "world, camera and pixels with visibility, OpenGL and OpenCV matrices) and manifest.json. "
        "Offline clock: frame i shows t = i / fps, nothing is skipped.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--gesture", metavar="GROUP/NAME", help="a gesture from the database")
    src.add_argument("--animation", metavar="GROUP/NAME", help="an animation from the database")
    src.add_argument(
        "--pose",
        metavar="FILE",
        help="a pose file: a vhand.pose/1 map, a gesture (gestures show --json), a one-gesture "
        "export, a list of those, or JSON lines (animations play); or two hands: "
        '{"right": POSE(S), "left": POSE(S)}',
    )
    p.add_argument("--cameras", default="0", help="camera ids, e.g. 0,3,5 (default 0); 'all'")
    p.add_argument("--size", default="640x480", help="image size WIDTHxHEIGHT (default 640x480)")
    p.add_argument("--frames", type=int, default=None, help="number of frames (default: all)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second (default 20)")
    p.add_argument("--speed", type=float, default=1.0, help="animation speed factor (default 1)")
    p.add_argument("--style", choices=_STYLES, default="solid", help="drawing (default solid)")
    p.add_argument(
        "--lighting",
        choices=_LIGHTING,
        default="phong",
        help="phong or diffuse only (default phong)",
    )
    p.add_argument(
        "--colors", choices=_COLORS, default="skin", help="lifelike skin or one colour per finger"
    )
    p.add_argument(
        "--hand-size",
        default=None,
        metavar="PRESET|LxB",
        help="hand size: a preset (e.g. female-p50) or length x breadth in mm (e.g. 180x80); "
        "default: the gesture's or animation's own",
    )
    p.add_argument("--depth", action="store_true", help="also write 16-bit depth PNGs (mm)")
    p.add_argument("--masks", action="store_true", help="also write part-label mask PNGs")
    p.add_argument(
        "--finger-colors",
        action="store_true",
        help="also write a finger-coloured image per camera",
    )
    p.add_argument("--prefix", default=None, help="file-name prefix (default: from the source)")
    p.add_argument(
        "--export",
        default="",
        metavar="FORMATS",
        help="after recording, export to freihand, coco and/or interhand (comma list) under "
        "OUT/export-*",
    )
    p.add_argument(
        "--export-images",
        choices=("jpeg", "png"),
        default="jpeg",
        help="image files of the freihand export (default jpeg: what the FreiHAND toolbox reads)",
    )
    p.add_argument(
        "--encoder-processes",
        type=int,
        default=0,
        metavar="N",
        help="encode PNGs in N worker processes (default 0: in writer threads, the cheapest "
        "on 2 cores; more cores may gain from 2-4)",
    )
    p.add_argument("--db", default=None, metavar="PATH|URL", help=DB_HELP)
    p.add_argument("--force", action="store_true", help="replace an existing recording")
    p.add_argument(
        "--progress",
        choices=("auto", "always", "never"),
        default="auto",
        help="progress bar on stderr (auto: when it is a terminal)",
    )
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--out", required=True, help="recording folder, or FILE.png for one image")
    p.set_defaults(func=run)


def parse_size(
    text: str, minimum: tuple[int, int] = (16, 16), example: str = "640x480"
) -> tuple[int, int]:
    """``(width, height)`` of a ``--size WIDTHxHEIGHT`` option, each in ``minimum``..8192.

    Also ``vhand gui``'s window size; ``example`` is the form shown when the text is not one.
    """
    from vhand_live.errors import ConfigError

    try:
        w_text, h_text = text.lower().split("x")
        w, h = int(w_text), int(h_text)
    except ValueError:
        raise ConfigError(f"--size must be WIDTHxHEIGHT, e.g. {example}, got {text!r}") from None
    min_w, min_h = minimum
    if not (min_w <= w <= 8192 and min_h <= h <= 8192):
        raise ConfigError(f"--size must be between {min_w}x{min_h} and 8192x8192, got {text!r}")
    return w, h


def parse_cameras(text: str, available: list[int]) -> list[int]:
    from vhand_live.errors import ConfigError

    if text.strip().lower() == "all":
        return list(available)
    try:
        ids = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(f"--cameras must be ids like 0,3,5 or 'all', got {text!r}") from None
    if not ids:
        raise ConfigError("--cameras must name at least one camera")
    bad = [i for i in ids if i not in available]
    if bad:
        raise ConfigError(f"--cameras: no camera {bad}; the rig has {available}")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"--cameras lists a camera twice: {text!r}")
    return ids


def _two_hand_pose_file(path: str) -> dict[str, Any] | None:
    """The ``{side: HandPose batch}`` of a two-hand pose file (a ``{"right": ..., "left": ...}``
    map, or a two-hand gesture as ``vhand gestures show --json`` prints it), or None for any
    other pose file (read by ``read_pose_file``)."""
    from vhand_live.errors import ConfigError

    if path == "-":
        return None
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read pose file {path!r}: {exc.strerror}") from None
    except ValueError:
        return None  # JSON lines, or not JSON: the one-hand reader says which
    if isinstance(data, dict) and "angles_deg" not in data and ({"right", "left"} & set(data)):
        return _load_pair(path, data)
    if isinstance(data, dict) and "pose" not in data and isinstance(data.get("poses"), dict):
        return _load_pair(path, data["poses"])  # a two-hand gesture (vhand gestures show --json)
    return None


def _load_pair(path: str, data: dict[str, Any]) -> dict[str, Any]:
    """``{side: HandPose batch}`` of a two-hand pose file; the shorter batch holds its last
    pose so both have one pose per frame."""
    from vhand_live.errors import ConfigError
    from vhand_live.model import HandPose

    extra = sorted(set(data) - {"schema", "seq", "stamp", "right", "left"})
    if extra:
        raise ConfigError(f"two-hand pose file {path!r}: unknown keys {extra}")
    batches: dict[str, Any] = {}
    for side in ("right", "left"):
        value = data.get(side)
        if value is None:
            continue
        items = value if isinstance(value, list) else [value]
        if not items or not all(isinstance(d, dict) for d in items):
            raise ConfigError(f"pose file {path!r}: {side} must be a pose map or a list of them")
        if any(d.get("hand", side) != side for d in items):
            raise ConfigError(f"pose file {path!r}: the {side} entry holds another hand's pose")
        batches[side] = HandPose.concatenate(
            HandPose.from_dict({**d, "hand": side}, partial=True) for d in items
        )
    if not batches:
        raise ConfigError(f"pose file {path!r} holds neither a right nor a left pose")
    return batches


def _hold_last(poses: Any, total: int) -> Any:
    import numpy as np

    index = np.minimum(np.arange(total), len(poses) - 1)
    return poses.concatenate(poses[int(i)] for i in index)


def _source(args: argparse.Namespace, fps: float) -> tuple[Any, Any, str, dict[str, Any], Any]:
    """(poses, times_s, default prefix, source map, hand size) for the chosen source; a
    two-hand gesture or animation gives each hand's own size (``{hand: HandSize}``)."""
    from vhand_live.recorder import frame_times

    n = args.frames
    if args.pose is not None:
        from vhand_live.commands._arguments import read_pose_file

        source = {"pose_file": args.pose}
        pair = _two_hand_pose_file(args.pose)
        if pair is not None:
            total = n if n is not None else max(len(p) for p in pair.values())
            held = {side: _hold_last(p, total) for side, p in pair.items()}
            return _placed(held), frame_times(total, fps), Path(args.pose).stem, source, None
        poses = read_pose_file(args.pose, many=True)
        total = n if n is not None else len(poses)
        return _hold_last(poses, total), frame_times(total, fps), Path(args.pose).stem, source, None
    from vhand_live.commands._arguments import animation_key, gesture_key
    from vhand_live.db.store import GestureDB

    with GestureDB.open(args.db) as db:
        if args.gesture is not None:
            gesture = db.get_gesture(gesture_key(db, args.gesture))
            total = n if n is not None else 1
            source = {"gesture": gesture.key}
            if len(gesture.hands) == 2:  # a two-hand gesture records both hands
                held = {side: _hold_last(p, total) for side, p in gesture.poses.items()}
                times = frame_times(total, fps)
                return _placed(held), times, gesture.name, source, gesture.hand_sizes
            poses = gesture.pose.concatenate([gesture.pose] * total)
            return poses, frame_times(total, fps), gesture.name, source, gesture.hand_size
        animation = db.get_animation(animation_key(db, args.animation))
    source = {"animation": animation.key, "speed": args.speed}
    if len(animation.hands) == 2:  # a two-hand animation records both hands
        if n is None:
            times, batches = animation.sample_hands(fps=fps, speed=args.speed)
        else:
            times = frame_times(n, fps)
            batches = animation.hand_poses_at(times * args.speed)
        return _placed(batches), times, animation.name, source, animation.hand_sizes
    if n is None:
        times, poses = animation.sample(fps=fps, speed=args.speed)
    else:
        # The stopped clock: frame i at t = i / fps of playback; past the end the last pose holds.
        times = frame_times(n, fps)
        poses = animation.poses_at(times * args.speed)
    return poses, times, animation.name, source, animation.hand_size


def _placed(pair: Any) -> Any:
    """Both hands of a pair, rootless ones in the natural posture."""
    from vhand_live.render.placement import place_pair

    return place_pair(pair)


def _safe_prefix(text: str) -> str:
    import re

    cleaned = re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-_") or "frame"
    return cleaned[:64]


class _ProgressBar:
    """A one-line progress bar on stderr."""

    def __init__(self, enabled: bool, width: int = 30) -> None:
        self.enabled = enabled
        self.width = width
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        filled = int(self.width * done / max(total, 1))
        rate = done / max(time.perf_counter() - self.t0, 1e-9)
        bar = "#" * filled + "." * (self.width - filled)
        sys.stderr.write(f"\r[{bar}] {done}/{total} frames  {rate:5.1f} frames/s")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _style(args: argparse.Namespace, colors: str | None = None) -> Any:
    from vhand_live.render import RenderStyle

    return RenderStyle(drawing=args.style, lighting=args.lighting, colors=colors or args.colors)


def run(args: argparse.Namespace) -> int:
    from vhand_live.errors import ConfigError, RecordingError
    from vhand_live.render.camera import CameraRig

    size = parse_size(args.size)
    if args.frames is not None and not 1 <= args.frames <= _MAX_FRAMES:
        raise ConfigError(f"--frames must be in 1..{_MAX_FRAMES}, got {args.frames}")
    if not (args.fps > 0 and args.fps < 10_000):
        raise ConfigError(f"--fps must be a positive number below 10000, got {args.fps}")
    if not args.speed > 0:
        raise ConfigError(f"--speed must be positive, got {args.speed}")
    if not 0 <= args.encoder_processes <= 16:
        raise ConfigError(f"--encoder-processes must be in 0..16, got {args.encoder_processes}")
    exports = [e.strip() for e in args.export.split(",") if e.strip()]
    bad = [e for e in exports if e not in _EXPORTS]
    if bad:
        raise ConfigError(f"--export must list {' and/or '.join(_EXPORTS)}, got {bad}")
    cameras = parse_cameras(args.cameras, list(range(9)))  # both rigs: cameras 0-8
    from vhand_live.commands._arguments import parse_hand_size

    size_override = parse_hand_size(args.hand_size)  # checked before anything is read
    poses, times, default_prefix, source, hand_size = _source(args, args.fps)
    hand_size = size_override or hand_size
    if isinstance(poses, dict):
        from vhand_live.render.placement import pair_rig

        rig = pair_rig(size)  # both hands of the natural posture in every view
    else:
        rig = CameraRig.default(size=size)
    prefix = args.prefix if args.prefix is not None else _safe_prefix(default_prefix)
    out = Path(args.out)
    if out.suffix.lower() == ".png":
        frames = len(times)
        if len(cameras) != 1 or frames != 1:
            raise ConfigError(
                "--out FILE.png writes one image: give one camera and one frame, "
                f"got {len(cameras)} camera(s) and {frames} frame(s); use --out DIR"
            )
        return _quick_image(args, out, poses, rig, cameras[0], size, hand_size)

    from vhand_live.db.records import first_size
    from vhand_live.recorder import record_offline
    from vhand_live.render import Renderer

    show = args.progress == "always" or (args.progress == "auto" and sys.stderr.isatty())
    progress = _ProgressBar(show)
    t0 = time.perf_counter()
    with Renderer.offscreen(size=size, hand_size=first_size(hand_size)) as renderer:
        stats = record_offline(
            poses,
            times,
            renderer,
            rig,
            cameras,
            out,
            prefix=prefix,
            fps=args.fps,
            style=_style(args),
            depth=args.depth,
            masks=args.masks,
            fingers=args.finger_colors,
            finger_style=_style(args, "fingers") if args.finger_colors else None,
            hand_size=hand_size,
            source=source,
            force=args.force,
            progress=progress,
            encoder_processes=args.encoder_processes,
        )
    elapsed = time.perf_counter() - t0
    from vhand_live.recorder.export import export_recording

    exported = {}
    for fmt in exports:
        try:
            exported[fmt] = export_recording(
                out, fmt, out / f"export-{fmt}", force=args.force, image_format=args.export_images
            )
        except RecordingError as exc:
            raise RecordingError(f"recording written, but the {fmt} export failed: {exc}") from exc
    summary = {
        "out": str(out.resolve()),
        "frames": stats.written,
        "cameras": cameras,
        "seconds": round(elapsed, 3),
        "frames_per_s": round(stats.written / max(elapsed, 1e-9), 2),
        "bytes": stats.bytes_written,
        "exports": exported,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {stats.written} frame(s) x {len(cameras)} camera(s) to {summary['out']} "
            f"({summary['frames_per_s']} frames/s)"
        )
        for fmt, samples in exported.items():
            where = (out / f"export-{fmt}").resolve()
            print(f"  {fmt} export: {samples} sample(s) in {where}")
    return 0


def _quick_image(
    args: argparse.Namespace,
    out: Path,
    poses: Any,
    rig: Any,
    camera: int,
    size: tuple[int, int],
    hand_size: Any,
) -> int:
    from vhand_live.db.records import first_size
    from vhand_live.errors import RecordingError
    from vhand_live.recorder.png import encode_rgb
    from vhand_live.recorder.storage import FileSink
    from vhand_live.render import Renderer

    if out.exists() and not args.force:
        raise RecordingError(f"{str(out)!r} exists; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise RecordingError(f"folder {str(out.parent)!r} does not exist")
    with Renderer.offscreen(size=size, hand_size=first_size(hand_size)) as renderer:
        if isinstance(hand_size, dict):
            renderer.set_hand_sizes(hand_size)  # each hand at its own
        first = {side: p[0] for side, p in poses.items()} if isinstance(poses, dict) else poses[0]
        result = renderer.render(first, rig, cameras=[camera], style=_style(args), outputs=("rgb",))
    FileSink(out.parent).write(out.name, encode_rgb(result[camera].rgb))
    print(f"wrote {out}")
    return 0
