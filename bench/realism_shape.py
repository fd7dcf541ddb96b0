"""Does the skin's shape move MediaPipe Hands? The same views with and without shape detail.

Prints one JSON object. The hand mesh is built once per variant in the same run: without the
joint heads and finger pulp (the floor: :data:`vhand_live.render.mesh.MCP_HEADS`,
``PHALANX_HEADS`` and ``FINGER_PULP`` off) and with them (``--variants`` for one feature at a
time), each drawn with the ``quality`` preset at 640x480 from camera 0 and the eight corners for
the built-in ``basic/open``, ``basic/fist``, ``basic/point`` and ``asl-letters/V``
(``--gestures`` to choose others): per view the detection and the mean 2D landmark error as a
fraction of the longer side of the true keypoints' bounding box (see ``bench/realism.py``), per
gesture how many corners meet 10 %, and each variant's median error over the floor's. Slow:
MediaPipe runs once per view (15-30 s per variant for four gestures on this machine).
"""

from __future__ import annotations

import argparse
import json
import time

from realism import MAIN_GESTURES, measure, summary

from vhand_live.db.builtins import builtin_gestures
from vhand_live.render import CameraRig, Renderer, RenderStyle
from vhand_live.render import mesh as mesh_module

SWITCHES = ("MCP_HEADS", "PHALANX_HEADS", "FINGER_PULP")
FLOOR = "none"
VARIANTS: dict[str, tuple[str, ...]] = {
    FLOOR: (),
    "all": SWITCHES,
    "mcp_heads": ("MCP_HEADS",),
    "phalanx_heads": ("PHALANX_HEADS",),
    "heads": ("MCP_HEADS", "PHALANX_HEADS"),
    "pulp": ("FINGER_PULP",),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gestures", default=",".join(MAIN_GESTURES))
    parser.add_argument("--variants", default=f"{FLOOR},all", help=", ".join(VARIANTS))
    args = parser.parse_args()
    from vhand_live.vision.detector import MediaPipeHands

    builtins = {f"{g}/{n}": pose for g, n, pose, _ in builtin_gestures()}
    poses = {k: (builtins[k], "male-p50") for k in args.gestures.split(",")}
    rig = CameraRig.default(size=(640, 480))
    style = RenderStyle.preset("quality")
    t0 = time.perf_counter()
    report: dict = {"bench": "realism_shape", "gestures": list(poses)}
    defaults = {flag: getattr(mesh_module, flag) for flag in SWITCHES}
    with (
        Renderer.offscreen(size=(640, 480)) as renderer,
        MediaPipeHands(static_images=True, max_hands=1) as detector,
    ):
        for name in args.variants.split(","):
            for flag in SWITCHES:
                setattr(mesh_module, flag, flag in VARIANTS[name])
            mesh_module._build_right.cache_clear()
            renderer.use_meshes([mesh_module.build_hand_mesh("male-p50")])
            report[name] = summary(measure(renderer, detector, rig, poses, style))
    for flag, value in defaults.items():  # the mesh as the package builds it
        setattr(mesh_module, flag, value)
    mesh_module._build_right.cache_clear()
    floor = report[FLOOR]
    for name in args.variants.split(","):
        if name != FLOOR and floor["median_error"] and report[name]["median_error"]:
            report[name]["median_error_ratio"] = round(
                report[name]["median_error"] / floor["median_error"], 3
            )
    report["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
