"""Does an off-the-shelf detector take the render for a hand? MediaPipe Hands on the rig.

Prints one JSON object. For the built-in ``basic/open``, ``basic/fist``, ``basic/point`` and
``asl-letters/V`` seen from camera 0 and the eight corners at 640x480, with the ``fast``
preset (the floor, measured in the same run) and the ``quality`` preset: detection and the
mean 2D landmark error as a fraction of the longer side of the true keypoints' bounding box,
per view, and how many views meet 10 % (targets: camera 0 for every gesture, >= 7 of 8
corners). With ``--table``, instead, the detection rate over every built-in gesture x 9 cameras x
6 Monk skin tones (``--tones`` to choose), lit as a dataset frame is: the quality preset with
the default lights scaled by the dataset's metering rule for that skin
(:func:`vhand_live.dataset.variety.exposure_for`); target >= 95 %. Needs the vision extra
(MediaPipe). Slow on a CPU: MediaPipe runs once per view.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from vhand_live.dataset.variety import MONK_SKIN_TONES_HEX, exposure_for, hex_to_srgb
from vhand_live.db.builtins import builtin_gestures
from vhand_live.model import kinematics_for
from vhand_live.render import CameraRig, Light, Renderer, RenderStyle
from vhand_live.render.renderer import DEFAULT_LIGHTS

MAIN_GESTURES = ("basic/open", "basic/fist", "basic/point", "asl-letters/V")
TABLE_TONES = (1, 3, 5, 7, 9, 10)
TARGET = 0.10


def measure(renderer: Any, detector: Any, rig: Any, poses: Any, style: Any) -> list[dict]:
    from vhand_live.vision.detector import select_hand

    out = []
    for key, (pose, size) in poses.items():
        renderer.set_hand_size(size)
        images = renderer.render(pose, rig, style=style, outputs=("rgb",))
        truth = kinematics_for(size).keypoints(pose)[0]
        for cam in rig:
            px, _ = cam.project(truth)
            det = select_hand(
                detector.detect(np.ascontiguousarray(images[cam.id].rgb[..., ::-1])), "any"
            )
            row = {"gesture": key, "camera": cam.id, "detected": det is not None}
            if det is not None:
                longer = float(np.max(px.max(axis=0) - px.min(axis=0)))
                err = float(np.linalg.norm(det.keypoints_px - px, axis=1).mean()) / longer
                row["error"] = round(err, 4)
            out.append(row)
    return out


def summary(rows: list[dict]) -> dict:
    def ok(r: dict) -> bool:
        return r["detected"] and r["error"] <= TARGET

    per: dict[str, dict[str, Any]] = {}
    for g in dict.fromkeys(r["gesture"] for r in rows):
        mine = [r for r in rows if r["gesture"] == g]
        cam0 = next(r for r in mine if r["camera"] == 0)
        corners = [r for r in mine if r["camera"] != 0]
        per[g] = {
            "camera0_error": cam0.get("error"),
            "camera0_ok": ok(cam0),
            "corners_ok": sum(ok(r) for r in corners),
            "corner_errors": [r.get("error") for r in corners],
        }
    errors = [r["error"] for r in rows if r["detected"]]
    return {
        "per_gesture": per,
        "detected": sum(r["detected"] for r in rows),
        "views": len(rows),
        "median_error": round(float(np.median(errors)), 4) if errors else None,
        "p99_error": round(float(np.percentile(errors, 99)), 4) if errors else None,
        "targets_met": all(p["camera0_ok"] and p["corners_ok"] >= 7 for p in per.values()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--tones", default=",".join(map(str, TABLE_TONES)), help="Monk tones of the table"
    )
    parser.add_argument(
        "--table", action="store_true", help="the gesture x camera x tone table instead"
    )
    args = parser.parse_args()
    from vhand_live.vision.detector import MediaPipeHands

    builtins = {f"{g}/{n}": pose for g, n, pose, _ in builtin_gestures()}
    size = renderer_size = (640, 480)
    rig = CameraRig.default(size=size)
    main_poses = {k: (builtins[k], "male-p50") for k in MAIN_GESTURES}
    t0 = time.perf_counter()
    report: dict = {"bench": "realism", "size": list(size), "target_error": TARGET}
    with (
        Renderer.offscreen(size=renderer_size) as renderer,
        MediaPipeHands(static_images=True, max_hands=1) as detector,
    ):
        if not args.table:
            report["fast_floor"] = summary(
                measure(renderer, detector, rig, main_poses, RenderStyle.preset("fast"))
            )
            report["quality"] = summary(
                measure(renderer, detector, rig, main_poses, RenderStyle.preset("quality"))
            )
        else:
            table = {}
            all_poses = {k: (p, "male-p50") for k, p in builtins.items()}
            for tone in (int(t) for t in args.tones.split(",")):
                skin = hex_to_srgb(MONK_SKIN_TONES_HEX[tone - 1])
                exposure = exposure_for(skin)
                lights = tuple(
                    Light(x.direction, tuple(c * exposure for c in x.rgb), x.specular)
                    for x in DEFAULT_LIGHTS
                )
                style = RenderStyle.preset(
                    "quality",
                    skin_rgb=skin,
                    lights=lights,
                    ambient_rgb=tuple(c * exposure for c in RenderStyle().ambient_rgb),
                )
                rows = measure(renderer, detector, rig, all_poses, style)
                table[f"monk-{tone}"] = {
                    "exposure": exposure,
                    "detected": sum(r["detected"] for r in rows),
                    "views": len(rows),
                    "rate": round(sum(r["detected"] for r in rows) / len(rows), 4),
                    "missed": [f"{r['gesture']}@{r['camera']}" for r in rows if not r["detected"]],
                }
            total = sum(t["detected"] for t in table.values())
            views = sum(t["views"] for t in table.values())
            report["detection_table"] = {
                "by_tone": table,
                "rate": round(total / views, 4),
                "target": 0.95,
            }
    report["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
