"""``vhand vision`` end to end on rendered frames, against a daemon stand-in on real sockets.

The stand-in binds the daemon's two endpoints (SUB for observations, PUB for poses) on random
loopback ports and answers every observation with the *known* pose of that frame, so what is
tested here is the bridge: detection, the observation it sends, matching the answer by stamp,
the PnP placement and the overlay files. The real daemon and fitter are in test_loop.py.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from tests.fakes.daemon import DaemonStandIn
from tests.xserver import private_xvfb
from vhand_live.cli import main
from vhand_live.db import GestureDB
from vhand_live.model.pose import HandPose
from vhand_live.render import CameraRig, Renderer
from vhand_live.vision.bridge import BridgeConfig, VisionBridge
from vhand_live.vision.evaluation import gesture_poses
from vhand_live.vision.placement import camera_from_root, project, root_keypoints

GESTURES = ("basic/open", "basic/fist")
# The frames folder, its camera's calibration file, the poses, that camera's world_from_camera.
Clip = tuple[Path, Path, list[HandPose], np.ndarray]


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Clip:
    """Two rendered frames from camera 0, its calibration file, the poses, world_from_camera."""
    root = tmp_path_factory.mktemp("clip")
    folder = root / "frames"
    folder.mkdir()
    with GestureDB.open(root / "g.sqlite") as db:
        poses = list(gesture_poses(GESTURES, db).values())
    rig = CameraRig.default(size=(640, 480))
    with Renderer.offscreen((640, 480)) as renderer:
        for i, pose in enumerate(poses):
            rgb = renderer.render(pose, rig, cameras=[0])[0].rgb
            cv2.imwrite(str(folder / f"f{i}.png"), np.ascontiguousarray(rgb[..., ::-1]))
    calibration = root / "camera0.json"
    calibration.write_text(json.dumps({"K": rig[0].K.tolist(), "size": [640, 480]}))
    return folder, calibration, poses, rig[0].world_from_camera


@pytest.fixture
def daemon(clip: Clip) -> Iterator[DaemonStandIn]:
    d = DaemonStandIn(clip[2])
    yield d
    d.close()


def answered_bridge(clip: Clip, daemon: DaemonStandIn, **options: Any) -> VisionBridge:
    """A bridge on the clip's frames and calibration, answered by ``daemon``; ``options`` are
    the rest of its :class:`BridgeConfig`."""
    folder, calibration, _, world_from_camera = clip
    return VisionBridge(
        BridgeConfig(
            source=str(folder),
            observe=daemon.observe,
            poses=daemon.poses_endpoint,
            calibration=calibration,
            world_from_camera=world_from_camera,
            wait_s=30.0,
            **options,
        )
    )


def test_bridge_publishes_places_and_draws(
    clip: Clip, daemon: DaemonStandIn, tmp_path: Path
) -> None:
    _, calibration, poses, world_from_camera = clip
    bridge = answered_bridge(clip, daemon, overlay="wireframe", out_dir=tmp_path / "overlay")
    results = list(bridge.frames())
    assert [r.detection is not None for r in results] == [True, True]
    assert [o.seq for o in daemon.observations] == [0, 1]
    obs = daemon.observations[0]
    assert obs.camera is not None and obs.camera.world_from_camera is not None
    np.testing.assert_allclose(obs.camera.world_from_camera, world_from_camera)
    # The PnP placement of the known pose on MediaPipe's landmarks draws the twin onto the true
    # hand in the image; its distance is a single view's weak axis: a nearly flat hand trades
    # depth against tilt within MediaPipe's ~10 px landmark noise. Measured at 40 cm: the drawn
    # keypoints 8 px from the true ones, depth 17 % long (open hand) and 8 % (fist).
    K = np.array(json.loads(calibration.read_text())["K"])
    for result, pose in zip(results, poses, strict=True):
        assert result.pose is not None and result.pose.allclose(pose, atol=1e-9)
        assert result.camera_from_root is not None
        truth = camera_from_root(pose, world_from_camera)
        model = root_keypoints(pose)
        drawn = project(K, result.camera_from_root, model)
        true_px = project(K, truth, model)
        assert np.linalg.norm(drawn - true_px, axis=1).mean() < 15.0
        assert 0.8 < result.camera_from_root[2, 3] / truth[2, 3] < 1.3
        assert result.reprojection_error_px < 15.0
    files = sorted((tmp_path / "overlay").iterdir())
    assert [f.name for f in files] == ["f0_overlay.png", "f1_overlay.png"]
    image = cv2.imread(str(files[0]))
    assert image.shape == (480, 640, 3)
    # The overlay drew something (the twin's colour appears).
    assert np.any(np.all(image == (60, 200, 255), axis=2))


def test_the_overlay_shows_the_pose_of_the_hand_it_sent(clip: Clip, tmp_path: Path) -> None:
    """A daemon that also runs the other hand (its poses newer): the bridge waits for the pose
    of the hand it detected, not for the first pose with a stamp at least its own."""
    _, _, poses, _ = clip
    daemon = DaemonStandIn(poses, other_hand=True)
    try:
        bridge = answered_bridge(clip, daemon, overlay="wireframe", out_dir=tmp_path / "overlay")
        results = list(bridge.frames())
    finally:
        daemon.close()
    assert [r.detection is not None for r in results] == [True, True]
    for result, pose in zip(results, poses, strict=True):
        assert result.detection is not None and result.detection.hand == pose.hand
        assert result.pose is not None and result.pose.allclose(pose, atol=1e-9)


def test_translucent_side_by_side_video(clip: Clip, daemon: DaemonStandIn, tmp_path: Path) -> None:
    bridge = answered_bridge(
        clip, daemon, overlay="translucent", output="video", side_by_side=True, out_dir=tmp_path
    )
    results = list(bridge.frames())
    assert all(r.overlay_bgr is not None and r.overlay_bgr.shape == (480, 1280, 3) for r in results)
    (video,) = bridge.overlay_files
    assert video.name == "frames_overlay.avi"
    cap = cv2.VideoCapture(str(video))
    count = 0
    while cap.read()[0]:
        count += 1
    cap.release()
    assert count == 2


def test_mirrored_input_is_flipped_back(clip: Clip, daemon: DaemonStandIn, tmp_path: Path) -> None:
    folder = clip[0]
    mirrored = tmp_path / "selfie"
    mirrored.mkdir()
    for f in sorted(folder.glob("*.png")):
        cv2.imwrite(str(mirrored / f.name), cv2.imread(str(f))[:, ::-1])
    plain = VisionBridge(BridgeConfig(source=str(folder), observe=daemon.observe, limit=1))
    (direct,) = list(plain.frames())
    selfie = VisionBridge(
        BridgeConfig(source=str(mirrored), observe=daemon.observe, mirrored=True, limit=1)
    )
    (flipped,) = list(selfie.frames())
    assert direct.detection is not None and flipped.detection is not None
    assert flipped.detection.hand == direct.detection.hand
    np.testing.assert_allclose(
        flipped.detection.keypoints_px, direct.detection.keypoints_px, atol=1.0
    )


def test_cli_prints_a_line_per_frame_and_a_summary(
    clip: Clip,
    daemon: DaemonStandIn,
    capsys: pytest.CaptureFixture[str],
) -> None:
    folder, calibration, _, _ = clip
    code = main(
        [
            "vision",
            str(folder),
            "--observe",
            daemon.observe,
            "--calibration",
            str(calibration),
            "--json",
            "--frames",
            "1",
        ]
    )
    assert code == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines[0]["detected"] is True and lines[0]["hand"] == "right"
    assert lines[-1]["summary"]["published"] == 1


def test_cli_rejects_a_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["vision", "/no/such/input"]) == 2
    assert "neither a camera index, a folder" in capsys.readouterr().err


@pytest.fixture
def xvfb() -> Iterator[str]:
    """A private X server for the preview window; DISPLAY points at it meanwhile."""
    with private_xvfb("1600x900x24", range(190, 290)) as display:
        yield display


def test_window_shows_the_side_by_side_view(clip: Clip, daemon: DaemonStandIn, xvfb: str) -> None:
    bridge = answered_bridge(
        clip, daemon, overlay="wireframe", side_by_side=True, show=True, out_dir=None
    )
    shown = []
    for result in bridge.frames():
        assert bridge.window is not None
        shown.append((result.overlay_bgr, bridge.window.read()))
    assert len(shown) == 2
    for composed, on_screen in shown:
        assert on_screen.shape == (480, 1280, 3)
        np.testing.assert_array_equal(on_screen, composed)


def test_cli_sends_the_camera_pose_from_a_file(
    clip: Clip,
    daemon: DaemonStandIn,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    folder, _, _, world_from_camera = clip
    pose_file = tmp_path / "camera.json"
    pose_file.write_text(json.dumps({"world_from_camera": world_from_camera.tolist()}))
    args = ["vision", str(folder), "--observe", daemon.observe, "--frames", "1", "--fov", "42"]
    assert main([*args, "--camera-pose", str(pose_file), "--fov-axis", "vertical"]) == 0
    deadline = time.monotonic() + 5.0
    while not daemon.observations and time.monotonic() < deadline:
        time.sleep(0.01)
    (obs,) = daemon.observations
    assert obs.camera is not None and obs.camera.world_from_camera is not None
    np.testing.assert_allclose(obs.camera.world_from_camera, world_from_camera)
    np.testing.assert_allclose(obs.camera.K[1, 1], 240.0 / np.tan(np.radians(21.0)))
    pose_file.write_text("[[1, 0], [0, 1]]")
    assert main([*args, "--camera-pose", str(pose_file)]) == 2
    assert "4x4 world_from_camera" in capsys.readouterr().err


def test_tracked_hands_keep_their_sides_when_the_labels_swap() -> None:
    """Two hands whose labels MediaPipe swaps on one frame: tracking keeps each on its side."""
    from vhand_live.vision.bridge import tracked_hands
    from vhand_live.vision.detector import HandDetection
    from vhand_live.vision.hand_identity import HandIdentityTracker

    shape = np.random.default_rng(0).uniform(0, 80, (21, 2))

    def det(hand: str, x: float, score: float) -> HandDetection:
        px = shape + np.array([x, 200.0])
        return HandDetection(hand, score, px, np.zeros((21, 3)), np.full(21, score))  # type: ignore[arg-type]

    tracker = HandIdentityTracker()
    sides = []
    for i in range(6):
        swapped = i == 3  # MediaPipe flips both labels on this frame
        right = det("left" if swapped else "right", 100.0 + 2 * i, 0.9)
        left = det("right" if swapped else "left", 450.0 - 2 * i, 0.8)
        out = tracked_hands(tracker, [left, right], (640, 480), 0.033 * i)
        sides.append({d.hand: float(d.keypoints_px[0, 0]) for d in out})
        assert len(out) == 2 and out[0].score >= out[1].score  # best first
    # the right hand (at small x) is "right" on every frame, the swap included
    assert all(s["right"] < 300.0 < s["left"] for s in sides)
    assert tracker.swaps == 2
    # a third detection is dropped
    extra = tracked_hands(
        tracker,
        [det("right", 100, 0.9), det("left", 450, 0.8), det("left", 300, 0.1)],
        (640, 480),
        0.3,
    )
    assert len(extra) == 2


def pair_frames(tmp_path: Path, frames: int) -> tuple[dict[str, HandPose], Any, Path, Path]:
    """Both hands, relaxed and placed side by side, rendered by the pair rig's camera 0 into
    ``frames`` identical images in a folder; returns the poses, the rig, the folder and the
    camera's calibration file."""
    from vhand_live.render.placement import pair_rig, place_pair

    relaxed = {"index_mcp_flex": 20.0, "middle_mcp_flex": 25.0, "thumb_cmc_abd": 20.0}
    pair = place_pair({s: HandPose.from_angles(relaxed, hand=s) for s in ("right", "left")})  # type: ignore[arg-type]
    rig = pair_rig((640, 480))
    folder = tmp_path / "frames"
    folder.mkdir()
    with Renderer.offscreen((640, 480)) as renderer:
        rgb = renderer.render(pair, rig, cameras=[0])[0].rgb
    for i in range(frames):
        cv2.imwrite(str(folder / f"f{i}.png"), np.ascontiguousarray(rgb[..., ::-1]))
    calibration = tmp_path / "camera0.json"
    calibration.write_text(json.dumps({"K": rig[0].K.tolist(), "size": [640, 480]}))
    return pair, rig, folder, calibration


def test_bridge_publishes_both_hands_of_a_pair(tmp_path: Path) -> None:
    """``hand="both"``: two rendered hands in one frame -> two observations with that frame's
    stamp and opposite sides, each near its own hand's projected keypoints."""
    from vhand_live.model import kinematics_for

    pair, rig, folder, calibration = pair_frames(tmp_path, frames=2)
    stand_in = DaemonStandIn([pair["right"]])
    try:
        bridge = VisionBridge(
            BridgeConfig(
                source=str(folder),
                observe=stand_in.observe,
                poses=stand_in.poses_endpoint,
                calibration=calibration,
                hand="both",
            )
        )
        results = list(bridge.frames())
        deadline = time.monotonic() + 10.0
        while len(stand_in.observations) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stand_in.close()
    assert all(len(r.detections) == 2 for r in results)
    obs = stand_in.observations
    assert len(obs) == 4
    for frame in (obs[:2], obs[2:]):
        assert frame[0].stamp == frame[1].stamp
        assert {o.hand for o in frame} == {"right", "left"}
        for o in frame:
            truth, _ = rig[0].project(kinematics_for().keypoints(pair[o.hand])[0])
            assert np.linalg.norm(o.keypoints_px - truth, axis=1).mean() < 30.0


@pytest.mark.parametrize("reverse_pairs", [False, True])
def test_the_overlay_draws_both_hands(tmp_path: Path, reverse_pairs: bool) -> None:
    """``hand="both"`` with an overlay: each hand's corrected pose (the daemon answers both
    hands of a frame, in the order they were sent or the other way round) is placed on its own
    hand and drawn."""
    from vhand_live.model import kinematics_for

    pair, rig, folder, calibration = pair_frames(tmp_path, frames=1)
    stand_in = DaemonStandIn(
        [pair["right"], pair["left"]], match_hand=True, reverse_pairs=reverse_pairs
    )
    try:
        bridge = VisionBridge(
            BridgeConfig(
                source=str(folder),
                observe=stand_in.observe,
                poses=stand_in.poses_endpoint,
                calibration=calibration,
                world_from_camera=rig[0].world_from_camera,
                hand="both",
                overlay="wireframe",
                out_dir=tmp_path / "overlay",
                wait_s=30.0,
            )
        )
        (result,) = list(bridge.frames())
    finally:
        stand_in.close()
    assert len(result.detections) == 2 and len(result.placements) == 2
    assert result.pose is not None and result.pose.hand == result.detections[0].hand
    assert result.overlay_bgr is not None
    drawn = np.all(result.overlay_bgr == (60, 200, 255), axis=2)  # the twin's colour
    for det, placement in zip(result.detections, result.placements, strict=True):
        assert placement.pose.hand == det.hand
        truth, _ = rig[0].project(kinematics_for().keypoints(pair[det.hand])[0])
        # each hand's twin is drawn on that hand, not on the other
        assert np.linalg.norm(placement.keypoints_px - truth, axis=1).mean() < 30.0
        (x0, y0), (x1, y1) = truth.min(axis=0).astype(int), truth.max(axis=0).astype(int)
        assert drawn[max(y0, 0) : y1 + 1, max(x0, 0) : x1 + 1].any()
