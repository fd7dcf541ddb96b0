"""Recorder: names and paths, PNG codecs, projections, the writer, full disk, live drops.

These tests feed the writer synthetic render outputs (real arrays, real files); the tests that
render through real OpenGL are in ``test_rendered_truth.py``.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.fakes.sinks import FullDiskSink, GateSink
from vhand_live.errors import RecordingError
from vhand_live.model import HandPose, kinematics_for
from vhand_live.recorder import (
    FileSink,
    FrameNames,
    LiveRecorder,
    RecordingWriter,
    check_prefix,
    load_recording,
    validate_manifest,
    validate_recording,
)
from vhand_live.recorder.groundtruth import project_opencv, project_opengl, visibility
from vhand_live.recorder.manifest import finalise_interrupted, finalise_interrupted_under
from vhand_live.recorder.png import decode, depth_to_mm, encode_grey, encode_rgb
from vhand_live.recorder.storage import prepare_folder
from vhand_live.render.camera import Camera, CameraRig

SIZE = (64, 48)


def synthetic_outputs(cameras: list[int], value: int = 0) -> dict[int, Any]:
    """Render outputs with a hand-shaped blob: rgb, depth (0.5 m) and a label mask.

    Like the renderer's, the colour image is a view of RGBA rows.
    """
    rgba = np.zeros((SIZE[1], SIZE[0], 4), np.uint8)
    rgba[10:30, 20:40] = (200, 150, 120 + value % 100, 255)
    rgb = rgba[..., :3]
    depth = np.zeros((SIZE[1], SIZE[0]), np.float32)
    depth[10:30, 20:40] = 0.5
    mask = np.zeros((SIZE[1], SIZE[0]), np.uint8)
    mask[10:30, 20:40] = 4
    return {c: SimpleNamespace(rgb=rgb, depth_m=depth, mask=mask) for c in cameras}


def small_rig() -> CameraRig:
    return CameraRig.default(size=SIZE)


# ------------------------------------------------------------------ names and folders
@pytest.mark.parametrize(
    "prefix", ["", "../evil", "a/b", ".hidden", "a.b", "x" * 65, "-dash", "sp ace", "nul\0"]
)
def test_unsafe_prefixes_are_refused(prefix: str) -> None:
    with pytest.raises(RecordingError, match="prefix"):
        check_prefix(prefix)


@given(st.text(min_size=1, max_size=70))
def test_any_accepted_prefix_names_files_inside_the_folder(prefix: str) -> None:
    try:
        names = FrameNames(prefix, [0, 3])
    except RecordingError:
        return
    folder = Path("/rec")
    for name in (names.image(7, 3), names.image(7, 0, "depth"), names.text(7)):
        assert (folder / name).resolve().parent == folder
        assert "/" not in name and not name.startswith(".")


def test_camera_suffix_only_with_several_cameras() -> None:
    assert FrameNames("hand", [3]).image(12, 3) == "hand_000012.png"
    assert FrameNames("hand", [0, 5]).image(12, 5) == "hand_000012_cam5.png"
    assert FrameNames("hand", [0, 5]).image(12, 5, "mask") == "hand_000012_cam5_mask.png"
    assert FrameNames("hand", [0, 5]).text(12) == "hand_000012.json"


def test_sink_refuses_names_that_leave_the_folder(tmp_path: Path) -> None:
    sink = FileSink(tmp_path)
    for name in ("../x.png", "a/b.png", "..", "", "/etc/passwd"):
        with pytest.raises(RecordingError):
            sink.write(name, b"x")
    assert list(tmp_path.iterdir()) == []


def test_sink_does_not_follow_a_planted_symlink(tmp_path: Path) -> None:
    outside = tmp_path / "outside.txt"
    outside.write_text("keep")
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "frame_000000.png").symlink_to(outside)
    FileSink(rec).write("frame_000000.png", b"new")
    assert outside.read_text() == "keep"
    assert (rec / "frame_000000.png").read_bytes() == b"new"
    assert not (rec / "frame_000000.png").is_symlink()


def test_existing_recording_needs_force_and_other_folders_are_refused(tmp_path: Path) -> None:
    rig = small_rig()
    rec = tmp_path / "rec"
    with RecordingWriter(rec, [rig[0]], prefix="a") as w:
        w.add_frame(0, 0.0, HandPose.rest(), synthetic_outputs([0]))
    (rec / "a_000001.png").write_bytes(b"a frame completed after the last manifest flush")
    first = sorted(p.name for p in rec.iterdir())
    with pytest.raises(RecordingError, match="--force"):
        RecordingWriter(rec, [rig[0]], prefix="b")
    assert sorted(p.name for p in rec.iterdir()) == first  # untouched
    with RecordingWriter(rec, [rig[0]], prefix="b", force=True) as w:
        w.add_frame(0, 0.0, HandPose.rest(), synthetic_outputs([0]))
    assert sorted(p.name for p in rec.iterdir()) == [
        "b_000000.json",
        "b_000000.png",
        "manifest.json",
    ]

    other = tmp_path / "photos"
    other.mkdir()
    (other / "holiday.png").write_bytes(b"\x89PNG")
    for force in (False, True):
        with pytest.raises(RecordingError, match="not empty"):
            prepare_folder(other, force=force)
    assert (other / "holiday.png").read_bytes() == b"\x89PNG"


# ------------------------------------------------------------------ PNG codecs
@given(hnp.arrays(np.uint16, hnp.array_shapes(min_dims=2, max_dims=2, max_side=40)))
def test_grey16_png_round_trips(image: np.ndarray) -> None:
    assert np.array_equal(decode(encode_grey(image)), image)


@given(hnp.arrays(np.uint8, hnp.array_shapes(min_dims=2, max_dims=2, max_side=40)))
def test_grey8_png_round_trips(image: np.ndarray) -> None:
    assert np.array_equal(decode(encode_grey(image)), image)


@given(hnp.arrays(np.uint8, st.tuples(st.integers(1, 30), st.integers(1, 30), st.just(3))))
def test_rgb_png_round_trips(image: np.ndarray) -> None:
    assert np.array_equal(decode(encode_rgb(image)), image)


@given(
    hnp.arrays(np.uint8, st.tuples(st.integers(1, 30), st.integers(1, 30), st.just(4))),
    st.integers(0, 1),
    st.integers(1, 2),
)
def test_rgb_views_of_rgba_rows_encode_like_packed_copies(
    rgba: np.ndarray, first: int, step: int
) -> None:
    # The renderer hands out RGB as a view of RGBA rows; any such view must encode exactly.
    view = rgba[::step, :, first : first + 3]
    assert np.array_equal(decode(encode_rgb(view)), np.ascontiguousarray(view))


def test_depth_to_mm_rounds_and_marks_background() -> None:
    depth = np.array([[0.0, np.nan, np.inf, -1.0, 0.4234, 0.0015, 70.0]], np.float32)
    assert depth_to_mm(depth).tolist() == [[0, 0, 0, 0, 423, 2, 0]]


def test_encoders_reject_wrong_shapes() -> None:
    with pytest.raises(RecordingError, match="uint8"):
        encode_rgb(np.zeros((4, 4), np.uint8))
    with pytest.raises(RecordingError, match="uint16"):
        encode_grey(np.zeros((4, 4), np.float32))  # type: ignore[arg-type]


# ------------------------------------------------------------------ projections
cams = st.builds(
    lambda pos, fov, w, h: Camera(pos, (0.0, 0.07, 0.0), fov_y_deg=fov, size=(w, h)),
    hnp.arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)).filter(
        lambda p: np.linalg.norm(p - (0.0, 0.07, 0.0)) > 0.2 and abs(p[0]) + abs(p[2]) > 0.05
    ),
    st.floats(20.0, 90.0),
    st.integers(32, 1024),
    st.integers(32, 1024),
)


@given(cams, hnp.arrays(np.float64, (21, 3), elements=st.floats(-0.1, 0.2)))
def test_opengl_and_opencv_projections_agree(cam: Camera, points: np.ndarray) -> None:
    px_cv, kp_cam = project_opencv(points, cam.K, cam.world_from_camera)
    px_gl, depth_gl = project_opengl(points, cam.projection_gl, cam.modelview_gl, cam.size)
    front = kp_cam[:, 2] > 0.05
    px_ref, depth_ref = cam.project(points[front])
    assert np.allclose(px_cv[front], px_ref, atol=1e-6)
    assert np.allclose(px_gl[front], px_cv[front], atol=1e-6)
    assert np.allclose(depth_gl, kp_cam[:, 2], atol=1e-9)
    assert np.allclose(depth_ref, kp_cam[front, 2], atol=1e-9)


def test_visibility_bounds_front_and_occlusion() -> None:
    size = (10, 8)
    depth_buffer = np.zeros((8, 10), np.float32)
    depth_buffer[4, 5] = 0.50  # a surface at 0.5 m in front of pixel (5, 4)
    px = np.array([[5.2, 3.9], [5.0, 4.0], [5.0, 4.0], [-0.6, 2.0], [9.4, 7.4], [1.0, 1.0]])
    z = np.array([0.51, 0.60, 0.51, 0.5, 0.5, -0.2])
    vis = visibility(px, z, size, depth_buffer, tolerance_m=0.02)
    # near the surface, behind it by 10 cm (occluded), just behind, outside, last pixel, behind
    assert vis.tolist() == [True, False, True, False, True, False]
    assert visibility(px, z, size).tolist() == [True, True, True, False, True, False]


# ------------------------------------------------------------------ the writer
def test_manifest_lists_frames_with_pose_files_and_matching_keypoints(tmp_path: Path) -> None:
    rig = small_rig()
    ids = [0, 4, 7]
    pose = HandPose.from_angles({"index_mcp_flex": 40.0, "thumb_cmc_abd": 20.0})
    with RecordingWriter(
        tmp_path / "rec", [rig[i] for i in ids], prefix="g", fps=10.0, depth=True, masks=True
    ) as w:
        for i in range(5):
            w.add_frame(i, i / 10.0, pose, synthetic_outputs(ids, i))
    rec = validate_recording(tmp_path / "rec")
    m = rec.manifest
    assert m["schema"] == "vhand.recording/1" and m["status"] == "complete"
    assert validate_manifest(m) == []
    assert [f["index"] for f in rec.frames] == [0, 1, 2, 3, 4]
    assert m["stats"]["written"] == 5 and m["stats"]["dropped"] == 0
    assert {c["id"] for c in m["cameras"]} == set(ids)
    kp_world = kinematics_for().keypoints(pose)[0]
    for frame in rec.frames:
        assert HandPose.from_dict(frame["pose"]).allclose(pose)
        text = rec.frame_text(frame)
        assert text["schema"] == "vhand.frame/1"
        assert np.allclose(text["keypoints_m"], kp_world, atol=1e-6)
        for view in text["cameras"]:
            key = str(view["id"])
            assert view["image"] == frame["images"][key] == f"g_{frame['index']:06d}_cam{key}.png"
            depth = decode(rec.path(frame["depth"][key]).read_bytes())
            assert depth.dtype == np.uint16 and depth[20, 30] == 500
            px_cv, _ = project_opencv(
                np.array(text["keypoints_m"]),
                np.array(view["K"]),
                np.array(view["world_from_camera"]),
            )
            px_gl, _ = project_opengl(
                np.array(text["keypoints_m"]),
                np.array(view["projection"]),
                np.array(view["modelview"]),
                tuple(view["size"]),
            )
            saved = np.array(frame["keypoints_px"][key]["uv"])
            assert np.abs(px_cv - saved).max() < 0.5 and np.abs(px_gl - saved).max() < 0.5


def test_frames_may_arrive_out_of_order_and_are_listed_sorted(tmp_path: Path) -> None:
    rig = small_rig()
    with RecordingWriter(tmp_path / "r", [rig[0]], workers=3) as w:
        for i in (4, 0, 2, 1, 3):
            w.add_frame(i, float(i), HandPose.rest(), synthetic_outputs([0]))
    assert [f["index"] for f in load_recording(tmp_path / "r").frames] == [0, 1, 2, 3, 4]


def test_missing_camera_output_is_refused(tmp_path: Path) -> None:
    rig = small_rig()
    w = RecordingWriter(tmp_path / "r", [rig[0], rig[1]])
    with pytest.raises(RecordingError, match=r"camera\(s\) \[1\]"):
        w.add_frame(0, 0.0, HandPose.rest(), synthetic_outputs([0]))
    w.close()


def test_full_disk_stops_with_a_clear_error_and_keeps_earlier_frames(tmp_path: Path) -> None:
    rig = small_rig()
    folder = tmp_path / "rec"
    folder.mkdir()
    # Room for the manifest, its reserve and some frames, then the disk is full.
    sink = FullDiskSink(folder, free_bytes=420_000)
    w = RecordingWriter(
        folder, [rig[0], rig[2]], prefix="f", depth=True, flush_interval_s=0.2, sink=sink, workers=1
    )
    with pytest.raises(RecordingError, match="disk full"):
        for i in range(2000):
            w.add_frame(i, i / 20.0, HandPose.rest(), synthetic_outputs([0, 2], i))
    with pytest.raises(RecordingError, match=r"disk full.*earlier frame\(s\) are intact"):
        w.close()
    rec = validate_recording(folder)  # every listed file exists and decodes
    assert rec.manifest["status"] == "failed" and "disk full" in rec.manifest["error"]
    # Every frame completed before the disk filled is listed, thanks to the space the writer
    # held back for the final manifest; the failed frame's files are gone, no temp file stays.
    last = max(int(p.name.split("_")[1].split(".")[0]) for p in folder.glob("f_*.json"))
    assert [f["index"] for f in rec.frames] == list(range(last + 1))
    assert last >= 3
    names = {p.name for p in folder.iterdir()}
    assert not any(n.endswith(".tmp") for n in names) and ".manifest-reserve" not in names
    assert not list(folder.glob(f"f_{last + 1:06d}*"))


def test_live_recorder_never_blocks_and_counts_drops(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    rig = small_rig()
    folder = tmp_path / "live"
    folder.mkdir()
    sink = GateSink(folder)
    rec = LiveRecorder(folder, rig, [0, 1], SIZE, "live", queue_size=3, workers=1, sink=sink)
    assert rec.submit(0, HandPose.rest(), synthetic_outputs([0, 1]))
    assert sink.entered.wait(timeout=30)  # the writer holds frame 0
    taken = [True]
    taken += [rec.submit(i, HandPose.rest(), synthetic_outputs([0, 1], i)) for i in range(1, 20)]
    # One frame in the writer, three queued: the rest were dropped without waiting.
    assert taken.count(True) == 4 and rec.stats.dropped == 16
    # the drops are logged once per period with the project's rate-limited log, not 16 times
    behind = [r.getMessage() for r in caplog.records if "writers behind" in r.getMessage()]
    assert behind == [f"writers behind: recording {folder}: 1 frame(s) dropped"]
    sink.gate.set()
    stats = rec.close()
    assert stats.written == 4 and stats.dropped == 16
    manifest = validate_recording(folder).manifest
    assert manifest["clock"] == "live" and manifest["stats"]["dropped"] == 16
    assert len(manifest["frames"]) == 4


def test_live_recorder_stores_moved_camera_with_the_frame(tmp_path: Path) -> None:
    rig = small_rig()
    rec = LiveRecorder(tmp_path / "r", rig, [0], SIZE, "mv")
    rec.submit(0, HandPose.rest(), synthetic_outputs([0]))
    rig[0].orbit("y", 30.0)
    rec.submit(1, HandPose.rest(), synthetic_outputs([0]), moved_cameras=True)
    rec.close()
    r = load_recording(tmp_path / "r")
    first, second = (r.frame_text(f)["cameras"][0] for f in r.frames)
    assert np.allclose(first["world_from_camera"], r.cameras[0]["world_from_camera"])
    assert np.allclose(second["world_from_camera"], rig[0].world_from_camera)
    assert not np.allclose(first["world_from_camera"], second["world_from_camera"])


def test_manifest_validation_reports_problems() -> None:
    assert validate_manifest([]) != []
    assert any("schema" in p for p in validate_manifest({"schema": "x", "cameras": []}))
    assert any("status" in p for p in validate_manifest({"status": "done", "cameras": []}))
    rig = small_rig()
    good = {"schema": "vhand.recording/1", "cameras": [rig[0].to_dict()], "frames": []}
    assert validate_manifest(good) == []
    bad_frame = {"index": 0, "time_s": 0.0, "pose": {"angles_deg": {}}, "text": "a.json"}
    problems = validate_manifest({**good, "frames": [bad_frame]})
    assert any("pose" in p for p in problems) and any("images" in p for p in problems)
    assert json.loads(json.dumps(good)) == good


def test_encoder_process_failure_stops_the_recording_and_keeps_earlier_frames(
    tmp_path: Path,
) -> None:
    rig = small_rig()
    folder = tmp_path / "rec"
    w = RecordingWriter(folder, [rig[0], rig[1]], prefix="p", encoder_processes=1, workers=1)
    # A folder squatting on frame 3's image name: the encoder process cannot rename onto it.
    (folder / "p_000003_cam1.png").mkdir()
    # 50 frames through an 8-frame queue: the producer meets the error of frame 3.
    with pytest.raises(RecordingError, match=r"p_000003_cam1\.png"):
        for i in range(50):
            w.add_frame(i, i / 10.0, HandPose.rest(), synthetic_outputs([0, 1], i))
    with pytest.raises(RecordingError, match="3 earlier frame"):
        w.close()
    rec = validate_recording(folder)
    assert rec.manifest["status"] == "failed" and "p_000003_cam1.png" in rec.manifest["error"]
    assert [f["index"] for f in rec.frames] == [0, 1, 2]
    assert not (folder / "p_000003_cam0.png").exists()  # the failed frame's other image is gone


def test_live_recorder_with_encoder_process(tmp_path: Path) -> None:
    rig = small_rig()
    rec = LiveRecorder(tmp_path / "live", rig, [2, 6], SIZE, "cam", depth=True, masks=True)
    for i in range(6):
        rec.submit(float(i) / 30.0, HandPose.rest(), synthetic_outputs([2, 6], i), extra={"seq": i})
    stats = rec.close()
    assert stats.written + stats.dropped == 6 and stats.written >= 1
    loaded = validate_recording(tmp_path / "live")
    assert all(f["seq"] == f["index"] for f in loaded.frames)
    first = loaded.frames[0]
    sent = synthetic_outputs([2, 6], first["index"])[6]
    assert np.array_equal(decode(loaded.path(first["images"]["6"]).read_bytes()), sent.rgb)
    assert np.array_equal(decode(loaded.path(first["masks"]["6"]).read_bytes()), sent.mask)
    assert loaded.manifest["stats"]["written"] == stats.written
    assert (
        stats.bytes_written > sum(p.stat().st_size for p in (tmp_path / "live").glob("*.png")) // 2
    )


def test_live_corrections_are_kept_and_plotted(tmp_path: Path) -> None:
    from vhand_live.recorder.plot import corrections_matrix, plot_recording

    rig = small_rig()
    rec = LiveRecorder(tmp_path / "r", rig, [0], SIZE, "c", encoder_processes=0)
    for i in range(4):
        fix = {"index_pip_flex": -5.0 * i} if i % 2 else {}
        rec.submit(i, HandPose.rest(), synthetic_outputs([0], i), extra={"corrections_deg": fix})
    rec.close()
    loaded = load_recording(tmp_path / "r")
    matrix = corrections_matrix(loaded.frames)
    assert matrix is not None and matrix.shape == (4, 24)
    assert matrix[:, 7].tolist() == [0.0, -5.0, 0.0, -15.0] and np.count_nonzero(matrix) == 2
    picture = plot_recording(loaded, tmp_path / "plot.png")
    assert decode(picture.read_bytes()).shape[2] in (3, 4)


def test_live_recorder_drops_bad_frames_and_keeps_recording(tmp_path: Path) -> None:
    rig = small_rig()
    rec = LiveRecorder(tmp_path / "r", rig, [0], SIZE, "b", encoder_processes=0)
    good = synthetic_outputs([0])
    small = {0: SimpleNamespace(rgb=np.zeros((8, 8, 3), np.uint8), depth_m=None, mask=None)}
    assert rec.submit(0, HandPose.rest(), good, extra={"stamp": np.float32(1.5)})
    rec.submit(1, HandPose.rest(), small)  # wrong image size
    rec.submit(2, HandPose.rest(), good, extra={"note": object()})  # not JSON
    assert not rec.submit(3, HandPose.rest(), good, extra={"pose": "mine"})  # reserved name
    assert not rec.submit(4, HandPose.rest(), {})  # no output for camera 0
    assert rec.submit(5, HandPose.rest(), good, extra={"seq": np.int64(5)})
    stats = rec.close()
    assert stats.written == 2 and stats.failed == 4 and rec.error is None
    loaded = validate_recording(tmp_path / "r")
    assert loaded.manifest["status"] == "complete"
    assert [f["index"] for f in loaded.frames] == [0, 5]
    assert loaded.frames[0]["stamp"] == 1.5 and loaded.frames[1]["seq"] == 5
    assert not list((tmp_path / "r").glob("b_000001*")) and not list(
        (tmp_path / "r").glob("b_000002*")
    )


# ------------------------------------------------------------------ a writer killed
KILLED_WRITER = """
import sys, time
from pathlib import Path
from tests.recorder.test_recorder import small_rig, synthetic_outputs
from vhand_live.model import HandPose
from vhand_live.recorder import RecordingWriter

out, hands = Path(sys.argv[1]), sys.argv[2] == "two"
rig = small_rig()
# no flush after the first manifest: the frames on disk are listed nowhere
w = RecordingWriter(
    out, [rig[0], rig[4]], prefix="k", fps=10.0, depth=True, masks=True, flush_interval_s=3600,
    hands=("right", "left") if hands else None,
)
for i in range(5):
    pose = HandPose.from_angles({"index_mcp_flex": 10.0 * i})
    frame = {"right": pose, "left": HandPose.rest(hand="left")} if hands else pose
    w.add_frame(i, i / 10.0, frame, synthetic_outputs([0, 4], i), extra={"take": i})
while len(list(out.glob("k_*.json"))) < 5:
    time.sleep(0.01)
print("written", flush=True)
time.sleep(600)
"""


@pytest.mark.parametrize("hands", ["one", "two"])
def test_a_killed_writer_reads_as_interrupted_with_the_frames_on_disk(
    tmp_path: Path, hands: str
) -> None:
    """SIGKILL to the writing process leaves ``status: recording`` and a manifest that lists
    the frames of its last flush only; once the writer is gone the recording reads as
    ``interrupted`` and lists the frames on disk exactly as the writer would have."""
    import os
    import signal
    import subprocess
    import sys

    out = tmp_path / "killed"
    root = Path(__file__).resolve().parents[2]
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(out), hands],
        cwd=root,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "written\n"
        alive = load_recording(out)  # its writer runs: still recording
        assert alive.manifest["status"] == "recording" and "interrupted" not in alive.manifest
        listed = len(alive.frames)  # the first frames may have been flushed, no later ones
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert json.loads((out / "manifest.json").read_text())["status"] == "recording"
    rec = validate_recording(out)
    assert rec.manifest["status"] == "interrupted"
    assert rec.manifest["interrupted"]["frames_listed"] == listed
    assert rec.manifest["interrupted"]["frames_found_on_disk"] == 5 - listed
    assert str(proc.pid) in rec.manifest["interrupted"]["reason"]

    # the same frames written to the end by a writer that finishes: listed the same way
    rig = small_rig()
    with RecordingWriter(
        tmp_path / "whole", [rig[0], rig[4]], prefix="k", fps=10.0, depth=True, masks=True,
        hands=("right", "left") if hands == "two" else None,
    ) as w:  # fmt: skip
        for i in range(5):
            pose = HandPose.from_angles({"index_mcp_flex": 10.0 * i})
            frame: Any = (
                {"right": pose, "left": HandPose.rest(hand="left")} if hands == "two" else pose
            )
            w.add_frame(i, i / 10.0, frame, synthetic_outputs([0, 4], i), extra={"take": i})
    whole = load_recording(tmp_path / "whole")
    assert rec.frames == whole.frames

    # on disk: the daemon does it on start for the recordings under its folder
    before = (tmp_path / "whole" / "manifest.json").read_bytes()
    if hands == "one":
        assert finalise_interrupted(out) is not None
    else:
        _start_a_daemon_recording_under(tmp_path)
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    assert (tmp_path / "whole" / "manifest.json").read_bytes() == before  # complete: untouched
    assert finalise_interrupted(out) is None  # final now: left alone
    assert finalise_interrupted_under(tmp_path) == []
    assert validate_recording(out).frames == whole.frames


def _start_a_daemon_recording_under(root: Path) -> None:
    """Start and stop a daemon (no source, no twin) whose recordings folder is ``root``."""
    from dataclasses import replace

    from vhand_live.daemon import Daemon, DaemonConfig

    cfg = DaemonConfig()
    any_port = "tcp://127.0.0.1:*"
    cfg = replace(
        cfg,
        source=replace(cfg.source, spec="none"),
        endpoints=replace(cfg.endpoints, pub=any_port, observe=any_port, control=any_port),
        twin=replace(cfg.twin, enabled=False),
        database=replace(cfg.database, path=str(root / "vhand.sqlite")),
        recording=replace(cfg.recording, dir=str(root)),
    )
    Daemon(cfg).start().close()
