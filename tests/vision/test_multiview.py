"""``vhand vision --rig``: synchronised inputs, MediaPipe per view in worker processes, one
fused observation per instant over a real ZeroMQ socket, and the local multi-view fit."""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zmq

from vhand_live import wire
from vhand_live.cli import main
from vhand_live.errors import ConfigError
from vhand_live.vision.multiview import MultiViewBridge, MultiViewConfig, synchronised
from vhand_live.vision.rig import Rig
from vhand_live.vision.sources import Frame

pytest.importorskip("mediapipe")
cv2 = pytest.importorskip("cv2")

CAMERAS = [0, 3, 6]


def frames(times: list[float]) -> Iterator[Frame]:
    for i, t in enumerate(times):
        yield Frame(i, t, np.zeros((2, 2, 3), np.uint8), f"f{i}")


def test_synchronised_by_index_and_by_time() -> None:
    by_index = list(synchronised([frames([0, 1, 2]), frames([5, 6])], "index", 0.01))
    assert [[f.index for f in inst if f] for inst in by_index] == [[0, 0], [1, 1]]
    # the second stream starts late and drops a frame; the third runs 5 ms behind
    streams = [frames([0.0, 0.1, 0.2, 0.3]), frames([0.1, 0.3]), frames([0.005, 0.105, 0.205])]
    got = list(synchronised(streams, "time", 0.02))
    assert [[None if f is None else f.time_s for f in inst] for inst in got] == [
        [0.0, None, 0.005],
        [0.1, 0.1, 0.105],
        [0.2, None, 0.205],
        [0.3, 0.3, None],
    ]


@pytest.fixture(scope="module")
def rig_folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path], list]:
    """Two built-in gestures rendered from cameras 0, 3 and 6, one folder per camera."""
    from vhand_live.render.camera import CameraRig
    from vhand_live.vision.evaluation import gesture_poses, render_views

    root = tmp_path_factory.mktemp("rig")
    poses = gesture_poses(["basic/open", "asl-letters/V"])
    views = render_views(poses, CAMERAS)
    folders = [root / f"cam{c}" for c in CAMERAS]
    for folder in folders:
        folder.mkdir()
    for v in views:
        k = list(poses).index(v.gesture)
        cv2.imwrite(str(root / f"cam{v.camera_id}" / f"{k:03d}.png"), v.image_bgr)
    rig = CameraRig.default()
    entries = [e for e in rig.rig_cameras() if e["id"] in CAMERAS]
    rig_path = Rig.from_entries(entries).save(root / "rig.json")
    return rig_path, folders, list(poses.values())


@contextlib.contextmanager
def observation_subscriber(expected: int) -> Iterator[tuple[str, list[wire.Observation]]]:
    """A bound SUB on ``observation`` polled on its own thread, as the daemon does, until
    ``expected`` observations arrived; yields its endpoint and the decoded observations."""
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    port = sub.bind_to_random_port("tcp://127.0.0.1")
    sub.setsockopt(zmq.SUBSCRIBE, b"observation")
    received: list[wire.Observation] = []
    stop = threading.Event()

    def daemon_loop() -> None:
        while len(received) < expected and not stop.is_set():
            if sub.poll(100):
                received.append(wire.decode_observation(sub.recv_multipart()))

    thread = threading.Thread(target=daemon_loop)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{port}", received
    finally:
        stop.set()
        thread.join()
        sub.close(0)
        ctx.term()


def wait_for(received: list[wire.Observation], count: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(received) < count and time.monotonic() < deadline:
        time.sleep(0.05)


def test_fused_observations_reach_a_subscriber_and_fit(
    rig_folders: tuple[Path, list[Path], list],
) -> None:
    rig_path, folders, truths = rig_folders
    with observation_subscriber(expected=2) as (endpoint, received):
        bridge = MultiViewBridge(
            MultiViewConfig(
                rig=Rig.load(rig_path),
                inputs=[str(f) for f in folders],
                observe=endpoint,
                local_fit=True,
                hand_size="male-p50",
                connect_timeout_s=5.0,
            )
        )
        results = list(bridge.instants())
        wait_for(received, len(results))
    assert len(results) == 2
    assert len(received) == 2
    for obs, res, truth in zip(received, results, truths, strict=True):
        assert obs.views is not None and len(obs.views) == sum(
            d is not None for d in res.detections
        )
        assert len(obs.views) >= 2  # the hand is seen by several cameras
        assert res.hand == "right" == obs.hand
        fitted = res.fitted
        assert fitted is not None and fitted.placed
        d = fitted.pose.angles_deg[0, :21] - truth.angles_deg[0, :21]
        # three views of MediaPipe's keypoints (measured: 6-18 deg digit-angle RMS, the curled
        # fingers of V hidden from every camera): well below an unrelated pose's ~40 deg
        assert np.sqrt(np.mean(d**2)) < 25.0


def test_rig_needs_one_input_per_camera(rig_folders: tuple[Path, list[Path], list]) -> None:
    rig_path, folders, _ = rig_folders
    with pytest.raises(ConfigError, match="one INPUT per camera"):
        MultiViewConfig(rig=Rig.load(rig_path), inputs=[str(folders[0])])
    assert main(["vision", "--rig", str(rig_path), str(folders[0])]) == 2


def test_cli_runs_the_rig_with_a_local_fit(
    rig_folders: tuple[Path, list[Path], list], capsys: pytest.CaptureFixture[str]
) -> None:
    rig_path, folders, _ = rig_folders
    argv = ["vision", "--rig", str(rig_path), *map(str, folders), "--local-fit", "--json"]
    argv += ["--workers", "2"]  # three views on two workers
    assert main([*argv, "--frames", "1", "--observe", "tcp://127.0.0.1:1"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines[-1]["summary"]["instants"] == 1
    assert lines[0]["views_detected"].count(True) >= 2
    assert main([*argv[:-1], "0", "--observe", "tcp://127.0.0.1:1"]) == 2  # --workers 0


def test_views_shared_by_fewer_workers_are_detected_alike(
    rig_folders: tuple[Path, list[Path], list],
) -> None:
    """Each view keeps its own MediaPipe graph in whichever worker holds it, so one worker for
    three views finds what three workers find, view by view."""
    rig_path, folders, _ = rig_folders

    def detections(workers: int | None) -> list[list[np.ndarray | None]]:
        bridge = MultiViewBridge(
            MultiViewConfig(
                rig=Rig.load(rig_path),
                inputs=[str(f) for f in folders],
                publish=False,
                workers=workers,
            )
        )
        assert bridge.pool.workers == (workers or len(folders))
        return [
            [None if d is None else d.keypoints_px for d in r.detections] for r in bridge.instants()
        ]

    shared, own = detections(1), detections(None)
    assert len(shared) == len(own) == 2
    for a, b in zip(shared, own, strict=True):
        assert [x is None for x in a] == [x is None for x in b]
        assert sum(x is not None for x in a) >= 2
        for x, y in zip(a, b, strict=True):
            if x is not None:
                np.testing.assert_allclose(x, y, atol=1e-9)


def test_a_missing_input_or_a_frame_that_does_not_decode_is_a_one_line_error(
    rig_folders: tuple[Path, list[Path], list], tmp_path: Path
) -> None:
    rig_path, folders, _ = rig_folders
    rig = Rig.load(rig_path)
    missing = [str(folders[0]), str(tmp_path / "nowhere"), str(folders[2])]
    with pytest.raises(ConfigError, match=r"view 1: input .*nowhere.* is neither"):
        MultiViewBridge(MultiViewConfig(rig=rig, inputs=missing, publish=False, workers=2))
    with pytest.raises(ConfigError, match="workers must be >= 1"):
        MultiViewConfig(rig=rig, inputs=[str(f) for f in folders], workers=0)
    broken = tmp_path / "broken"
    broken.mkdir()
    first = sorted(folders[2].iterdir())[0]
    (broken / first.name).write_bytes(first.read_bytes())
    (broken / "999.png").write_bytes(b"not a png")
    bridge = MultiViewBridge(
        MultiViewConfig(
            rig=rig, inputs=[str(folders[0]), str(folders[1]), str(broken)], publish=False
        )
    )
    pids = bridge.pool.pids
    got = []
    with pytest.raises(ConfigError, match=r"view 2: cannot decode image .*999\.png"):
        for r in bridge.instants():
            got.append(r)
    assert len(got) == 1  # the frame before the broken one was fused
    for pid in pids:  # the workers are gone (joined), not left running
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_a_hand_only_one_view_sees_goes_with_its_world_landmarks(
    rig_folders: tuple[Path, list[Path], list], tmp_path: Path
) -> None:
    """Views carry pixels only; a hand seen by one camera alone is sent as that camera's
    one-view observation (pixels, the camera's pose, MediaPipe's world landmarks as the depth
    prior), as a single camera's bridge sends it."""
    rig_path, folders, _ = rig_folders
    blank = []
    for name in ("blank1", "blank2"):
        folder = tmp_path / name
        folder.mkdir()
        for image in sorted(folders[0].iterdir()):
            cv2.imwrite(str(folder / image.name), np.zeros((480, 640, 3), np.uint8))
        blank.append(folder)
    with observation_subscriber(expected=2) as (endpoint, received):
        rig = Rig.load(rig_path)
        bridge = MultiViewBridge(
            MultiViewConfig(
                rig=rig,
                inputs=[str(folders[0]), *map(str, blank)],
                observe=endpoint,
                local_fit=True,
                hand_size="male-p50",
                connect_timeout_s=5.0,
            )
        )
        results = list(bridge.instants())
        wait_for(received, len(results))
    assert len(results) == len(received) == 2
    for obs, res in zip(received, results, strict=True):
        assert [d is not None for d in res.detections] == [True, False, False]
        assert obs.views is None and obs.keypoints_m is not None and obs.camera is not None
        det = res.detections[0]
        assert det is not None
        np.testing.assert_allclose(obs.keypoints_m, det.keypoints_m)
        wfc = obs.camera.world_from_camera
        assert wfc is not None
        np.testing.assert_allclose(wfc, rig.cameras[0].world_from_camera)
        assert res.fitted is not None and res.fitted.placed


def test_source_kind_names_what_open_frames_would_open_without_opening_it(
    tmp_path: Path,
) -> None:
    from vhand_live.vision.sources import source_kind

    (tmp_path / "shot.PNG").write_bytes(b"")
    assert source_kind("0") == source_kind(" 2 ") == "camera"
    assert source_kind(str(tmp_path)) == "folder"
    assert source_kind(str(tmp_path / "shot.PNG")) == "image"
    assert source_kind(str(tmp_path / "clip.mp4")) == "video"  # no such file: not opened


@pytest.mark.parametrize("hand", ["any", "both"])
def test_a_one_view_hand_is_published_undistorted_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, hand: str
) -> None:
    """Through a distorting lens, a hand only one view saw goes out with its detection's pixels
    undistorted once: the bridge's own undistortion is what the observation carries, not
    undistorted again on the way out (one-hand path and ``--hand both``)."""
    from dataclasses import replace

    from vhand_live.model import HandPose, kinematics_for
    from vhand_live.render.camera import CameraRig
    from vhand_live.vision.detector import HandDetection
    from vhand_live.vision.intrinsics import CameraIntrinsics
    from vhand_live.vision.multiview import ViewFrame

    lens = np.array([-0.08, 0.01, 0.0005, -0.0005, 0.0])
    full = Rig.from_entries(CameraRig.default().rig_cameras())
    rig = Rig(
        tuple(
            replace(
                full.cameras[c], intrinsics=CameraIntrinsics(full.cameras[c].K, (640, 480), lens)
            )
            for c in CAMERAS
        )
    )
    folders = []
    for v in range(len(CAMERAS)):  # one blank frame per view: the workers start, find nothing
        folder = tmp_path / f"view{v}"
        folder.mkdir()
        cv2.imwrite(str(folder / "000.png"), np.zeros((48, 64, 3), np.uint8))
        folders.append(str(folder))
    cam = rig.cameras[0]
    cfw = np.linalg.inv(np.asarray(cam.world_from_camera))
    truth = np.asarray(kinematics_for().keypoints(HandPose.rest())[0])
    pc = truth @ cfw[:3, :3].T + cfw[:3, 3]
    raw_px = (pc @ cam.K.T)[:, :2] / pc[:, 2:3]  # as the lensed camera's detector reports them
    det = HandDetection("right", 0.9, raw_px, truth - truth[0], np.full(21, 0.9))
    once = cam.intrinsics.undistort_px(raw_px)
    assert not np.allclose(once, raw_px)  # the lens counts
    calls: list[int] = []
    undistort = CameraIntrinsics.undistort_px

    def counted(self: CameraIntrinsics, points_px: np.ndarray) -> np.ndarray:
        calls.append(1)
        return undistort(self, points_px)

    with observation_subscriber(expected=1) as (endpoint, received):
        bridge = MultiViewBridge(
            MultiViewConfig(rig=rig, inputs=folders, observe=endpoint, hand=hand, workers=1)
        )
        try:
            assert bridge._publisher.wait_for_subscriber(5.0)
            monkeypatch.setattr(CameraIntrinsics, "undistort_px", counted)
            instant = [ViewFrame(0, 0.0, "000.png", [det]), None, None]
            result = bridge._process(0, instant, time.time(), 0.0)
            monkeypatch.undo()
            wait_for(received, 1)
        finally:
            bridge.close()
    assert result.hand == "right" and len(received) == 1
    obs = received[0]
    assert obs.views is None and obs.keypoints_px is not None  # a one-camera observation
    np.testing.assert_array_equal(obs.keypoints_px, once)
    assert len(calls) == 1  # the one detection, undistorted once
