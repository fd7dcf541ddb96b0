"""``vhand demo``: the main job on its embedded default.

Until the live pipeline lands this shows what is real today: the constrained model's keypoints
for a few gestures at several hand sizes.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="run the main job on its embedded default")
    p.add_argument("--seconds", type=float, default=None, help="stop after N seconds")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vhand_live.model import HAND_SIZE_PRESETS, HandPose, kinematics_for

    gestures = {
        "open": {},
        "fist": {
            f"{f}_{j}_flex": v
            for f in ("index", "middle", "ring", "pinky")
            for j, v in (("mcp", 85.0), ("pip", 100.0), ("dip", 66.7))
        }
        | {"thumb_cmc_flex": 30.0, "thumb_mcp_flex": 45.0, "thumb_ip_flex": 40.0},
        "point": {
            f"{f}_{j}_flex": v
            for f in ("middle", "ring", "pinky")
            for j, v in (("mcp", 85.0), ("pip", 100.0), ("dip", 66.7))
        },
    }
    print("vhand-live demo: forward kinematics of the constrained hand model")
    for size in ("female-p50", "male-p50", "male-p95"):
        kin = kinematics_for(size)
        s = HAND_SIZE_PRESETS[size]
        print(f"\nhand {size} (length {s.length_mm:.0f} mm, breadth {s.breadth_mm:.0f} mm)")
        for name, angles in gestures.items():
            kp = kin.keypoints(HandPose.from_angles(angles))[0] * 1000
            span = np.linalg.norm(kp[4] - kp[20])
            print(
                f"  {name:<6} index tip {np.round(kp[8], 1)} mm, middle tip {np.round(kp[12], 1)}"
                f" mm, thumb-pinky span {span:.1f} mm"
            )
    return 0
