"""Realism: an off-the-shelf hand detector (MediaPipe Hands) takes the render for a hand.

The built-in ``basic/open``, ``basic/fist``, ``basic/point`` and ``asl-letters/V``, drawn with
the ``quality`` preset (what datasets use) and seen from the movable camera and the eight
corner cameras of the default rig at 640x480: MediaPipe must find the hand and put its 21
landmarks where our keypoints project, mean distance within 10 % of the longer side of the
keypoints' bounding box (real photographs score 3-10 % on this measure). Targets: camera 0 for
every gesture and at least seven of the eight corners. The curled hands are within 10 % at
only four (fist) or six (point) corners: from the two back-bottom corners MediaPipe places the
fingers hidden behind the back of the hand as if their knuckles bent 40-60 deg instead of 90
(13-20 %), and the error grows as a camera behind the hand goes lower
(``bench/realism_views.py``); those two cases are strict expected failures, so they report
the shortfall and turn into errors the day they pass. ``bench/realism.py`` prints the full
table. MediaPipe's legacy API assumes a mirrored selfie and reports handedness
flipped, so handedness is not checked.
"""

from __future__ import annotations

import numpy as np
import pytest

from vhand_live.db.builtins import builtin_gestures
from vhand_live.model import kinematics_for
from vhand_live.render import CameraRig, Renderer, RenderStyle

pytest.importorskip("mediapipe", reason="the vision extra (mediapipe) is not installed")

GESTURES = ("basic/open", "basic/fist", "basic/point", "asl-letters/V")
SHORT_OF_THE_CORNER_TARGET = ("basic/fist", "basic/point")
MAX_ERROR = 0.10
CORNERS_REQUIRED = 7


@pytest.fixture(scope="module")
def detector():
    from vhand_live.vision.detector import MediaPipeHands

    with MediaPipeHands(static_images=True, max_hands=1) as hands:
        yield hands


@pytest.fixture(scope="module")
def errors(detector) -> dict[str, dict[int, float | None]]:
    """Gesture -> camera id -> landmark error (None: no hand found)."""
    from vhand_live.vision.detector import select_hand

    poses = {f"{g}/{n}": pose for g, n, pose, _ in builtin_gestures()}
    rig = CameraRig.default(size=(640, 480))
    out: dict[str, dict[int, float | None]] = {}
    with Renderer.offscreen(size=(640, 480)) as renderer:
        for name in GESTURES:
            images = renderer.render(poses[name], rig, style=RenderStyle.preset("quality"))
            truth = kinematics_for(renderer.hand_size).keypoints(poses[name])[0]
            out[name] = {}
            for cam in rig:
                px, _ = cam.project(truth)
                bgr = np.ascontiguousarray(images[cam.id].rgb[..., ::-1])
                found = select_hand(detector.detect(bgr), "any")
                if found is None:
                    out[name][cam.id] = None
                    continue
                longer = float(np.max(px.max(axis=0) - px.min(axis=0)))
                distance = np.linalg.norm(found.keypoints_px - px, axis=1).mean()
                out[name][cam.id] = float(distance) / longer
    return out


def table(row: dict[int, float | None]) -> str:
    return " ".join(f"{c}:{'miss' if e is None else f'{100 * e:.1f}%'}" for c, e in row.items())


def within(error: float | None) -> bool:
    return error is not None and error <= MAX_ERROR


@pytest.mark.parametrize("gesture", GESTURES)
def test_mediapipe_finds_the_hand_from_camera_0(errors, gesture: str) -> None:
    row = errors[gesture]
    print(f"{gesture}: {table(row)}")
    assert within(row[0]), f"camera 0 failed for {gesture}: {table(row)}"


@pytest.mark.parametrize(
    "gesture",
    [
        pytest.param(
            g,
            marks=pytest.mark.xfail(
                strict=True,
                reason="curled hands from the back-bottom corners: 4 (fist) / 6 (point) of 8",
            ),
        )
        if g in SHORT_OF_THE_CORNER_TARGET
        else g
        for g in GESTURES
    ],
)
def test_mediapipe_finds_the_hand_from_seven_of_eight_corners(errors, gesture: str) -> None:
    row = errors[gesture]
    good = sum(within(row[c]) for c in range(1, 9))
    assert good >= CORNERS_REQUIRED, f"{good} of 8 corners for {gesture}: {table(row)}"
