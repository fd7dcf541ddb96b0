"""Where MediaPipe Hands loses a curled hand: the error against the camera's height behind it.

Prints one JSON object. Cameras at the default rig's distance from its centre (that of a
corner, the corners' field of view) at the back corners' two azimuths (+-135 deg from camera
0, ``--azimuths``) and at elevations from the back-top corners' +24 deg down to the
back-bottom corners' -24 deg (``--elevations``); the built-in ``basic/fist`` and
``basic/point`` (``--gestures``) drawn with the ``quality`` preset at 640x480, and
``basic/open`` from the same cameras as the floor (a hand whose fingers every view shows),
measured in the same run. Per view the detection and the mean 2D landmark error as a fraction
of the longer side of the true keypoints' bounding box (as ``bench/realism.py``), per gesture
and elevation the median over the azimuths and its ratio to the floor's, and per gesture the
median and p99 over all its views and the median's ratio to the floor's. Slow: MediaPipe runs
once per view (about 60 s for the defaults on this machine).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from realism import measure

from vhand_live.db.builtins import builtin_gestures
from vhand_live.render import CameraRig, Renderer, RenderStyle
from vhand_live.render.camera import Camera

FLOOR = "basic/open"
SIZE = (640, 480)


def sweep_rig(azimuths: list[float], elevations: list[float]) -> tuple[CameraRig, list[dict]]:
    """Cameras at the default corners' distance and field of view, one per (azimuth,
    elevation), all facing the rig's centre."""
    default = CameraRig.default(size=SIZE)
    centre = default[0].look_at_m
    corner = default[5]
    distance = float(np.linalg.norm(corner.position_m - centre))
    cams: list[Camera] = []
    where: list[dict] = []
    for az in azimuths:
        for el in elevations:
            a, e = math.radians(az), math.radians(el)
            offset = distance * np.array(
                [math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)]
            )
            cam_id = len(cams)
            cams.append(
                Camera(centre + offset, centre, fov_y_deg=corner.fov_y_deg, size=SIZE, id=cam_id)
            )
            where.append({"camera": cam_id, "azimuth_deg": az, "elevation_deg": el})
    return CameraRig(cams), where


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gestures", default="basic/fist,basic/point")
    parser.add_argument("--azimuths", default="-135,135")
    parser.add_argument("--elevations", default="24,12,0,-12,-24")
    args = parser.parse_args()
    from vhand_live.vision.detector import MediaPipeHands

    builtins = {f"{g}/{n}": pose for g, n, pose, _ in builtin_gestures()}
    names = [FLOOR, *(g for g in args.gestures.split(",") if g != FLOOR)]
    azimuths = [float(a) for a in args.azimuths.split(",")]
    elevations = [float(e) for e in args.elevations.split(",")]
    rig, where = sweep_rig(azimuths, elevations)
    t0 = time.perf_counter()
    with (
        Renderer.offscreen(size=SIZE) as renderer,
        MediaPipeHands(static_images=True, max_hands=1) as detector,
    ):
        rows = measure(
            renderer,
            detector,
            rig,
            {k: (builtins[k], "male-p50") for k in names},
            RenderStyle.preset("quality"),
        )
    elevation_of = {w["camera"]: w["elevation_deg"] for w in where}
    per: dict[str, dict[str, dict]] = {}
    for name in names:
        per[name] = {}
        for el in elevations:
            mine = [r for r in rows if r["gesture"] == name and elevation_of[r["camera"]] == el]
            errors = [r["error"] for r in mine if r["detected"]]
            per[name][f"{el:g}"] = {
                "errors": [r.get("error") for r in mine],
                "median_error": round(float(np.median(errors)), 4) if errors else None,
            }
    for name in names:
        for elevation, cell in per[name].items():
            floor_error = per[FLOOR][elevation]["median_error"]
            error = cell["median_error"]
            cell["ratio_to_floor"] = (
                round(error / floor_error, 2) if error and floor_error else None
            )
    overall = {}
    for name in names:
        errors = [r["error"] for r in rows if r["gesture"] == name and r["detected"]]
        overall[name] = {
            "detected": len(errors),
            "views": len(where),
            "median_error": round(float(np.median(errors)), 4) if errors else None,
            "p99_error": round(float(np.percentile(errors, 99)), 4) if errors else None,
        }
    for cell in overall.values():
        floor_error, error = overall[FLOOR]["median_error"], cell["median_error"]
        cell["ratio_to_floor"] = round(error / floor_error, 2) if error and floor_error else None
    report = {
        "bench": "realism_views",
        "overall": overall,
        "floor": FLOOR,
        "cameras": where,
        "per_gesture": per,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
