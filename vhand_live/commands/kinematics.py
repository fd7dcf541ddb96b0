"""``vhand keypoints``: forward kinematics of a pose from the command line."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "keypoints",
        help="print the 21 keypoints (MediaPipe order) of a pose",
        description="Forward kinematics: read a vhand.pose/1 JSON map (file or '-' for stdin; "
        "missing angles are 0) and print its 21 world keypoints in metres.",
    )
    p.add_argument(
        "pose", nargs="?", default=None, help="pose JSON file, '-' for stdin; default rest"
    )
    p.add_argument(
        "--size", default=None, help="hand size preset, e.g. female-p50 (default male-p50)"
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vhand_live.errors import ConfigError
    from vhand_live.model import KEYPOINT_NAMES, HandPose, kinematics_for

    if args.pose is None:
        pose = HandPose.rest()
    else:
        if args.pose == "-":
            text = sys.stdin.read()
        else:
            try:
                with open(args.pose, encoding="utf-8") as fh:
                    text = fh.read()
            except OSError as exc:
                raise ConfigError(f"cannot read pose file {args.pose!r}: {exc.strerror}") from None
        pose = HandPose.from_json(text, partial=True)
    kp = kinematics_for(args.size).keypoints(pose)[0]
    if args.json:
        print(json.dumps({"keypoints_m": kp.round(6).tolist(), "names": list(KEYPOINT_NAMES)}))
        return 0
    for name, (x, y, z) in zip(KEYPOINT_NAMES, kp, strict=True):
        print(f"{name:<11} {x * 1000:8.1f} {y * 1000:8.1f} {z * 1000:8.1f}  mm")
    return 0
