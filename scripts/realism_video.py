"""MediaPipe Hands in video (tracking) mode on the realism bench's views: does tracking help?

``bench/realism.py`` runs MediaPipe on every view on its own (static mode), so the palm detector
chooses the landmark model's crop each time. Here each view of a held gesture is fed to a fresh
video-mode MediaPipe (``static_images=False``, one hand) as a clip of N identical frames and the
last frame is scored: after the first frame the crop comes from MediaPipe's own previous
landmarks, as when a lab runs MediaPipe on a video of a held pose. Same gestures, cameras, size,
``quality`` preset and error definition as the bench (its ``measure`` and ``summary``); the
static figures are measured in the same run as the baseline. Prints one JSON object.

Run: ``PYTHONPATH=. python scripts/realism_video.py [--frames 2,5,10]`` (about 40 s on two
cores). A clip of 1 frame gives the static figures exactly (the first frame is palm-detected).
Measured: from 5 frames on the errors settle (within about 1 point); fist corners within 10 %
4 -> 5 (camera 6 11.4 -> 8.9 %, camera 5 12.3 -> 10.0-10.2 %, so 6 at 30 frames by a hair),
point stays at 6 (camera 7 13.6 -> 10.0-11.2 %, camera 8 12.9 -> 14.0-14.3 %), cameras 7 and 8
of the fist 15-21 %; every view found.
Not enough for the issue's >= 7 corners, so the bench keeps the static mode alone.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from realism import MAIN_GESTURES, TARGET, measure, summary

from vhand_live.db.builtins import builtin_gestures
from vhand_live.render import CameraRig, Renderer, RenderStyle
from vhand_live.vision.detector import HandDetection, MediaPipeHands

SIZE = (640, 480)


class HeldPoseClip:
    """A detector for ``measure``: each image becomes a clip of ``frames`` identical frames fed to
    a new video-mode MediaPipe (no tracking carried from one view to the next); the last frame's
    hands are returned. ``lost`` counts clips whose hand was found on some frame but not the
    last."""

    def __init__(self, frames: int) -> None:
        self.frames = frames
        self.lost = 0

    def detect(self, image_bgr: Any) -> list[HandDetection]:
        seen = False
        with MediaPipeHands(static_images=False, max_hands=1) as tracker:
            for _ in range(self.frames):
                hands = tracker.detect(image_bgr)
                seen = seen or bool(hands)
        if seen and not hands:
            self.lost += 1
        return hands


def table(rows: list[dict]) -> dict[str, list[float | None]]:
    """Per gesture, the error (% of the longer side) from cameras 0-8; None where not found."""
    out: dict[str, list[float | None]] = {}
    for r in rows:
        err = r.get("error")
        out.setdefault(r["gesture"], []).append(None if err is None else round(100 * err, 1))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", default="2,5,10", help="clip lengths to measure")
    args = parser.parse_args()
    builtins = {f"{g}/{n}": pose for g, n, pose, _ in builtin_gestures()}
    rig = CameraRig.default(size=SIZE)
    poses = {k: (builtins[k], "male-p50") for k in MAIN_GESTURES}
    style = RenderStyle.preset("quality")
    t0 = time.perf_counter()
    report: dict = {"script": "realism_video", "size": list(SIZE), "target_error": TARGET}
    with Renderer.offscreen(size=SIZE) as renderer:
        with MediaPipeHands(static_images=True, max_hands=1) as detector:
            rows = measure(renderer, detector, rig, poses, style)
        report["static"] = {"summary": summary(rows), "error_pct": table(rows)}
        for n in (int(f) for f in args.frames.split(",")):
            clip = HeldPoseClip(n)
            rows = measure(renderer, clip, rig, poses, style)
            report[f"video_{n}"] = {
                "summary": summary(rows),
                "error_pct": table(rows),
                "lost_on_last_frame": clip.lost,
            }
    static = report["static"]["error_pct"]
    report["change_pct_points"] = {
        key: {
            g: [
                None if a is None or b is None else round(b - a, 1)
                for a, b in zip(static[g], errs, strict=True)
            ]
            for g, errs in value["error_pct"].items()
        }
        for key, value in report.items()
        if key.startswith("video_")
    }
    report["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
