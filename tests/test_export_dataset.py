"""Export of a real rendered recording to FreiHAND-style and COCO-keypoints layouts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vhand_live.errors import RecordingError
from vhand_live.model import KEYPOINT_NAMES, HandPose
from vhand_live.recorder import frame_times, load_recording, record_offline
from vhand_live.recorder.export import export_coco, export_freihand, export_recording
from vhand_live.recorder.png import decode
from vhand_live.render import Renderer
from vhand_live.render.camera import CameraRig

SIZE = (128, 96)
CAMERAS = [0, 2, 7]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rig = CameraRig.default(size=SIZE)
    angles = np.zeros((2, 24))
    angles[1, 5:9] = (70.0, 0.0, 90.0, 50.0)  # index curled in the second frame
    out = tmp_path_factory.mktemp("export") / "rec"
    with Renderer.offscreen(size=SIZE) as renderer:
        record_offline(
            HandPose.from_angles(angles),
            frame_times(2, 5.0),
            renderer,
            rig,
            CAMERAS,
            out,
            prefix="ex",
            masks=True,
            encoder_processes=0,
        )
    return out


def test_freihand_layout_projects_back_to_the_recorded_pixels(
    recording: Path, tmp_path: Path
) -> None:
    n = export_freihand(recording, tmp_path / "fh")
    assert n == 2 * len(CAMERAS)
    K = np.array(json.loads((tmp_path / "fh" / "training_K.json").read_text()))
    xyz = np.array(json.loads((tmp_path / "fh" / "training_xyz.json").read_text()))
    index = json.loads((tmp_path / "fh" / "training_index.json").read_text())
    assert K.shape == (n, 3, 3) and xyz.shape == (n, 21, 3)
    rec = load_recording(recording)
    frames = {f["index"]: f for f in rec.frames}
    for i, item in enumerate(index):
        uvw = xyz[i] @ K[i].T
        uv = uvw[:, :2] / uvw[:, 2:]
        saved = np.array(frames[item["frame"]]["keypoints_px"][str(item["camera"])]["uv"])
        assert np.abs(uv - saved).max() < 0.5
        image = decode((tmp_path / "fh" / "training" / "rgb" / f"{i:08d}.png").read_bytes())
        assert image.shape == (SIZE[1], SIZE[0], 3)
        assert np.array_equal(image, decode(rec.path(item["image"]).read_bytes()))


def test_coco_keypoints_match_the_recording(recording: Path, tmp_path: Path) -> None:
    n = export_recording(recording, "coco", tmp_path / "coco")
    coco = json.loads((tmp_path / "coco" / "annotations.json").read_text())
    assert n == len(coco["images"]) == len(coco["annotations"]) == 2 * len(CAMERAS)
    category = coco["categories"][0]
    assert category["keypoints"] == list(KEYPOINT_NAMES)
    assert len(category["skeleton"]) == 20
    assert all(1 <= a <= 21 and 1 <= b <= 21 for a, b in category["skeleton"])
    rec = load_recording(recording)
    frames = {f["index"]: f for f in rec.frames}
    images = {im["id"]: im for im in coco["images"]}
    for ann in coco["annotations"]:
        image = images[ann["image_id"]]
        assert (tmp_path / "coco" / "images" / image["file_name"]).is_file()
        frame = frames[image["frame_index"]]
        kp = frame["keypoints_px"][str(image["camera_id"])]
        triplets = np.array(ann["keypoints"], dtype=np.float64).reshape(21, 3)
        for (x, y, v), uv, visible in zip(triplets, kp["uv"], kp["visible"], strict=True):
            if visible:
                assert v == 2 and abs(x - uv[0]) < 1e-6 and abs(y - uv[1]) < 1e-6
            else:
                assert v in (0, 1)
        # The box comes from the part mask and holds every visible keypoint.
        bx, by, bw, bh = ann["bbox"]
        vis = triplets[triplets[:, 2] == 2]
        assert bw > 0 and bh > 0 and ann["area"] <= bw * bh
        assert np.all(vis[:, 0] >= bx - 1) and np.all(vis[:, 0] <= bx + bw + 1)
        assert np.all(vis[:, 1] >= by - 1) and np.all(vis[:, 1] <= by + bh + 1)
        assert ann["num_keypoints"] >= int((triplets[:, 2] == 2).sum())


def test_export_refuses_a_folder_with_other_files(recording: Path, tmp_path: Path) -> None:
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(RecordingError, match="not empty"):
        export_coco(recording, busy)
    with pytest.raises(RecordingError, match="other files"):
        export_coco(recording, busy, force=True)
    assert (busy / "notes.txt").read_text() == "mine"
    export_coco(recording, tmp_path / "again")
    with pytest.raises(RecordingError, match="--force"):
        export_coco(recording, tmp_path / "again")
    assert export_coco(recording, tmp_path / "again", force=True) == 2 * len(CAMERAS)
    with pytest.raises(RecordingError, match="format"):
        export_recording(recording, "voc", tmp_path / "voc")
