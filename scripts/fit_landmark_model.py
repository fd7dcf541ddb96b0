"""Fit the shipped MediaPipe landmark model (vhand_live/vision/data/mediapipe_landmarks.json).

Training poses, none of them a gesture of the closed loop's test set (README, Vision):

- ``RANDOM_POSES`` poses drawn from the constraint set (``dataset.poses.FeasibleSampler``, the
  angles scaled by a uniform factor in [0.3, 1] towards the open hand and projected back, wrist
  straight), turned and moved as the dataset builder does (``dataset.poses.place_hand``);
- every built-in gesture whose joint angles are more than ``MIN_TEST_DISTANCE_DEG`` (RMS over
  the digits) from each test gesture, twice, each with its angles jittered by up to
  ``JITTER_DEG`` and placed likewise.

Each pose is rendered from the nine cameras of the default rig at 640x480 and MediaPipe Hands
(static mode, full model) runs on each view; detections of the wrong hand or with a mean error
beyond a quarter of the hand's size (a failed detection) are left out. The offsets are then fitted
on the rays (``vision.landmarks.fit_landmark_model``) and written with how they were made.

Run: ``PYTHONPATH=. python scripts/fit_landmark_model.py [--out PATH]`` (about 2 minutes on
two cores).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

TEST_GESTURES = (
    "basic/open",
    "basic/fist",
    "basic/point",
    "asl-letters/V",
    "asl-letters/A",
    "asl-letters/B",
    "asl-letters/C",
    "asl-letters/L",
    "asl-letters/W",
    "asl-letters/Y",
)
RANDOM_POSES = 80
MIN_TEST_DISTANCE_DEG = 6.0
JITTER_DEG = 6.0
SEED = 17
MAX_ERROR_FRACTION = 0.25


def training_poses() -> dict[str, object]:
    from vhand_live.dataset.poses import FeasibleSampler, place_hand
    from vhand_live.dataset.spec import PoseSpec
    from vhand_live.db import GestureDB
    from vhand_live.model.pose import HandPose

    rng = np.random.default_rng(SEED)
    sampler = FeasibleSampler()
    spec = PoseSpec()
    poses: dict[str, object] = {}
    for i in range(RANDOM_POSES):
        angles = sampler.project(sampler.sample(rng, 1) * rng.uniform(0.3, 1.0))[0]
        angles[21:] = 0.0
        pose = HandPose(angles[None], np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), hand="right")
        poses[f"random/{i}"] = place_hand(rng, spec, pose)[0]
    with tempfile.TemporaryDirectory() as tmp, GestureDB.open(Path(tmp) / "g.sqlite") as db:
        gestures = {f"{g.group}/{g.name}": g.pose for g in db.list_gestures()}
    test = np.array([gestures[t].angles_deg[0, :21] for t in TEST_GESTURES])
    kept: list[np.ndarray] = []
    for name, pose in gestures.items():
        a = pose.angles_deg[0, :21]
        if name in TEST_GESTURES:
            continue
        if np.sqrt(np.mean((test - a) ** 2, axis=1)).min() < MIN_TEST_DISTANCE_DEG:
            continue  # the same handshape as a test gesture (e.g. S is the fist)
        if any(np.sqrt(np.mean((k - a) ** 2)) < 3.0 for k in kept):
            continue  # a duplicate handshape (e.g. a two-handed sign's hand)
        kept.append(a)
        for j in range(2):
            angles = pose.angles_deg[0].copy()
            angles[:21] += rng.uniform(-JITTER_DEG, JITTER_DEG, 21)
            angles[21:] = 0.0
            angles = sampler.project(angles[None])[0]
            p = HandPose(angles[None], np.zeros((1, 3)), pose.root_quaternion_wxyz, hand="right")
            poses[f"{name}#{j}"] = place_hand(rng, spec, p)[0]
    return poses


def landmark_samples(views: Any, found: Any) -> list[Any]:
    """The fit's samples: each view whose detection is of the rendered hand and lies within
    MAX_ERROR_FRACTION of its extent from the true keypoints (a detection of the wrong hand or
    a wild miss would teach the model nothing), at the renderer's hand size."""
    from vhand_live.model.skeleton import hand_size
    from vhand_live.vision.landmarks import LandmarkSample

    size = hand_size("male-p50")
    samples = []
    for v in views:
        det = found.get((v.gesture, v.camera_id))
        if det is None or det.hand != v.pose.hand:
            continue
        extent = float(np.max(v.keypoints_px.max(axis=0) - v.keypoints_px.min(axis=0)))
        if np.linalg.norm(det.keypoints_px - v.keypoints_px, axis=1).mean() > (
            MAX_ERROR_FRACTION * extent
        ):
            continue
        samples.append(
            LandmarkSample(
                v.pose,
                size,
                det.keypoints_px,
                np.clip(det.confidence, 0.0, 1.0),
                v.intrinsics.K,
                v.world_from_camera,
            )
        )
    return samples


def main() -> None:
    import mediapipe

    from vhand_live.vision.evaluation import detect_views, render_views
    from vhand_live.vision.landmarks import DEFAULT_PATH, fit_landmark_model

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_PATH)
    args = parser.parse_args()
    poses = training_poses()
    cameras = list(range(9))
    views = render_views(poses, cameras)  # the renderer's default hand, male-p50
    found = detect_views(views)
    samples = landmark_samples(views, found)
    source = {
        "detector": f"MediaPipe Hands {mediapipe.__version__} (legacy solution, static mode, "
        "model_complexity 1)",
        "made_by": "scripts/fit_landmark_model.py",
        "training": f"{RANDOM_POSES} random feasible poses (seed {SEED}) and "
        f"{len(poses) - RANDOM_POSES} jittered built-in gestures at least "
        f"{MIN_TEST_DISTANCE_DEG} deg from every test gesture; 9 cameras, 640x480",
        "test_gestures_excluded": list(TEST_GESTURES),
        "views": len(views),
        "detections_used": len(samples),
        "hand_size": "male-p50",
    }
    model, report = fit_landmark_model(samples, source=source)
    model = type(model)(
        model.parent_m,
        model.own_m,
        model.hand_length_mm,
        source | {"fit": {k: v for k, v in report.items() if k != "samples"}},
    )
    model.save(args.out)
    print(f"wrote {args.out}: {len(samples)} detections of {len(poses)} poses")
    print("median px before", report["median_px_before"])
    print("median px after ", report["median_px_after"])


if __name__ == "__main__":
    main()
