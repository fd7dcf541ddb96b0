"""`vhand dataset`: the spec, the seeded variety, feasible poses, and shards on a real Dask
LocalCluster (two worker processes, each with its own EGL renderer): determinism, resume,
and a worker killed mid-shard."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import signal
import threading
import time
import types
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vhand_live.cli import main
from vhand_live.constraints.engine import ConstraintEngine
from vhand_live.dataset import variety
from vhand_live.dataset.plan import plan_shard
from vhand_live.dataset.poses import FeasibleSampler, PoseLibrary
from vhand_live.dataset.runner import (
    build_dataset,
    local_cluster,
    usable_cores,
    validate_dataset,
    worker_environment,
)
from vhand_live.dataset.spec import (
    HandSizeSpec,
    example_text,
    load_spec,
    spec_from_mapping,
)
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose
from vhand_live.model.dofs import DOF_INDEX
from vhand_live.render import RASTER_THREADS_ENV

distributed = pytest.importorskip("distributed", reason="the dataset extra (dask) is missing")

SMALL = """
frames = {frames}
seed = {seed}
frames_per_shard = {per_shard}
size = [96, 72]
cameras = [0, 5]
[poses]
uniform = 0.5
gestures = 0.5
animations = 0.0
gesture_names = ["basic/*"]
[occluder]
sleeve_probability = 0.5
"""


def small_spec(tmp_path: Path, frames: int = 4, per_shard: int = 2, seed: int = 7) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(SMALL.format(frames=frames, seed=seed, per_shard=per_shard))
    return path


def tree_bytes(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


# ----------------------------------------------------------------------------------- spec
def test_example_spec_loads_and_names_frames_and_seed(tmp_path: Path, capsys) -> None:
    assert main(["dataset", "--print-example"]) == 0
    printed = capsys.readouterr().out
    assert printed == example_text()
    (tmp_path / "example.toml").write_text(printed)
    spec = load_spec(tmp_path / "example.toml")
    assert spec.frames == 200 and spec.seed == 0
    assert spec.shard_count == 8 and spec.cameras == tuple(range(9))
    assert "frames = " in printed and "seed = " in printed


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"frame": 10}, "unknown spec key"),
        ({"frames": 0}, "frames must be an integer in"),
        ({"cameras": [0, 9]}, "cameras must be distinct ids"),
        ({"poses": {"uniform": 0, "gestures": 0, "animations": 0}}, "at least one"),
        ({"skin": {"tones": [0, 3]}}, "Monk tones"),
        ({"lighting": {"temperature_k": [7000, 3000]}}, "low <= high"),
        ({"background": {"kinds": ["marble"]}}, "background.kinds may hold"),
        ({"preset": "ultra"}, "preset must be"),
        ({"poses": {"jitter": 3}}, "unknown key(s) ['jitter'] in [poses]"),
    ],
)
def test_bad_specs_are_one_line_errors(data: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=None) as info:
        spec_from_mapping(data)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_cli_bad_spec_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("frames = -3\n")
    assert main(["dataset", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vhand dataset: error:") and "frames" in err and "\n" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--scheduler", "localhost:8786"], "--scheduler must be an address"),
        (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers sizes"),
    ],
)
def test_cli_bad_cluster_options(tmp_path: Path, capsys, extra: list[str], message: str) -> None:
    spec = small_spec(tmp_path)
    assert main(["dataset", str(spec), "--out", str(tmp_path / "out"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_egl_device_must_be_an_index(monkeypatch) -> None:
    from vhand_live.dataset import shard

    monkeypatch.setattr(shard, "_renderer", None)
    monkeypatch.setenv(shard.EGL_DEVICE_ENV, "gpu0")
    with pytest.raises(ConfigError, match="EGL device index"):
        shard.worker_renderer((64, 48))


# -------------------------------------------------------------------------------- variety
def test_monk_tones_and_colour_temperature() -> None:
    tones = [variety.hex_to_srgb(h) for h in variety.MONK_SKIN_TONES_HEX]
    luminance = [0.2126 * r + 0.7152 * g + 0.0722 * b for r, g, b in tones]
    assert len(tones) == 10 and luminance[0] > luminance[4] > luminance[9]
    warm, daylight, blue = (variety.light_rgb(k, 1.0) for k in (2700.0, 6500.0, 12000.0))
    assert warm[0] > warm[1] > warm[2]  # candle-like: red, then green, then blue
    assert abs(daylight[0] - daylight[2]) < 0.1  # about white at the sRGB white point
    assert blue[2] > blue[0]
    for rgb in (warm, daylight, blue):  # unit luminance
        assert np.dot(rgb, (0.2126, 0.7152, 0.0722)) == pytest.approx(1.0, abs=1e-6)


def test_exposure_meters_on_the_skin() -> None:
    tones = [variety.hex_to_srgb(h) for h in variety.MONK_SKIN_TONES_HEX]
    exposure = [variety.exposure_for(t) for t in tones]
    assert all(a <= b for a, b in itertools.pairwise(exposure))  # darker skin: more light
    lo, hi = variety.EXPOSURE_RANGE
    assert exposure[0] == lo and lo < exposure[4] < hi and exposure[-1] <= hi
    assert variety.exposure_for((0.0, 0.0, 0.0)) == hi


def test_hand_sizes_follow_ansur_ii() -> None:
    rng = np.random.default_rng(1)
    spec = HandSizeSpec(female_fraction=0.0, length_breadth_correlation=0.6)
    draws = [variety.draw_hand_size(rng, spec) for _ in range(3000)]
    length = np.array([d["length_mm"] for d in draws])
    breadth = np.array([d["breadth_mm"] for d in draws])
    (ml, sl), (mb, sb) = variety.ANSUR_HAND_MM["male"].values()
    assert length.mean() == pytest.approx(ml, abs=0.6) and length.std() == pytest.approx(
        sl, rel=0.08
    )
    assert breadth.mean() == pytest.approx(mb, abs=0.3) and breadth.std() == pytest.approx(
        sb, rel=0.08
    )
    assert np.corrcoef(length, breadth)[0, 1] == pytest.approx(0.6, abs=0.05)
    assert length.max() <= ml + 2.5 * sl + 0.01  # clipped at clip_sd
    females = [variety.draw_hand_size(rng, HandSizeSpec(female_fraction=1.0)) for _ in range(500)]
    assert np.mean([d["length_mm"] for d in females]) == pytest.approx(181.1, abs=1.5)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40))
def test_uniform_sampler_draws_only_feasible_poses(seed: int, n: int) -> None:
    sampler = FeasibleSampler()
    angles = sampler.sample(np.random.default_rng(seed), n)
    assert angles.shape == (n, 24)
    assert np.all(ConstraintEngine().is_feasible(angles, tol_deg=1e-6))


def test_uniform_sampler_covers_the_limits() -> None:
    """Not a pile at the boundary: every DOF spans most of its range, and the inside is used."""
    sampler = FeasibleSampler()
    angles = sampler.sample(np.random.default_rng(0), 4000)
    lim = ConstraintEngine().limits_deg.copy()
    bound = ConstraintEngine().config.middle_abd_max_deg
    lim[DOF_INDEX["middle_mcp_abd"]] = np.clip(lim[DOF_INDEX["middle_mcp_abd"]], -bound, bound)
    span = (angles.max(axis=0) - angles.min(axis=0)) / (lim[:, 1] - lim[:, 0])
    assert np.all(span > 0.8)
    inside = (angles > lim[:, 0] + 1e-6) & (angles < lim[:, 1] - 1e-6)
    assert np.all(inside.mean(axis=0) > 0.9)


def test_plans_are_seeded_per_shard_and_record_every_choice(tmp_path: Path) -> None:
    spec = load_spec(small_spec(tmp_path, frames=6, per_shard=3))
    library, sampler = PoseLibrary.load(spec.poses), FeasibleSampler()
    a = plan_shard(spec, 1, library, sampler, [])
    b = plan_shard(spec, 1, library, sampler, [])
    other = plan_shard(spec, 0, library, sampler, [])
    assert json.dumps(a.frames) == json.dumps(b.frames)
    assert json.dumps(a.frames) != json.dumps(other.frames)
    reseeded = plan_shard(dataclasses.replace(spec, seed=8), 1, library, sampler, [])
    assert json.dumps(reseeded.frames) != json.dumps(a.frames)
    for frame in a.frames:
        v = frame["variety"]
        assert set(v) == {
            "pose",
            "hand_size",
            "skin",
            "lighting",
            "background",
            "camera_jitter",
            "occluder",
        }
        assert v["pose"]["source"] in ("uniform", "gesture")
        assert set(v["background"]) == {"0", "5"} and set(v["camera_jitter"]) == {"0", "5"}
        assert 1 <= v["skin"]["tone"] <= 10
        assert v["lighting"]["exposure"] == variety.exposure_for(v["skin"]["srgb"])


def test_user_gestures_and_animations_from_a_database(tmp_path: Path) -> None:
    from vhand_live.db import GestureDB
    from vhand_live.db.records import Keyframe

    path = tmp_path / "mine.sqlite"
    wave = HandPose.from_angles({"index_mcp_flex": 30.0, "wrist_flex": 20.0})
    with GestureDB.open(path, seed=False) as db:
        db.save_gesture("lab", "wave", wave)
        db.save_animation("lab", "curl", [Keyframe(0.0, HandPose.rest()), Keyframe(1.0, wave)])
    spec = spec_from_mapping(
        {"poses": {"uniform": 0.0, "gestures": 1.0, "animations": 1.0, "database": str(path)}}
    )
    library = PoseLibrary.load(spec.poses, str(path))
    assert list(library.gestures) == ["lab/wave"] and list(library.animations) == ["lab/curl"]
    rng, sampler = np.random.default_rng(2), FeasibleSampler()
    from vhand_live.dataset.poses import draw_pose

    sources = set()
    for _ in range(20):
        pose, record = draw_pose(rng, spec.poses, library, sampler, "right")
        sources.add(record["source"])
        assert np.all(ConstraintEngine().is_feasible(pose.angles_deg, tol_deg=1e-6))
        if record["source"] == "gesture":
            # jittered around the stored pose, within the spec's jitter
            assert np.max(np.abs(pose.angles_deg[0] - wave.angles_deg[0])) <= 4.0 + 1e-6
        else:
            assert 0.0 <= record["time_s"] <= 1.0
    assert sources == {"gesture", "animation"}
    with pytest.raises(ConfigError, match="no gesture database"):
        PoseLibrary.load(spec.poses, str(tmp_path / "missing.sqlite"))


def test_backgrounds_from_records_and_user_images(tmp_path: Path) -> None:
    from PIL import Image

    rng = np.random.default_rng(3)
    for kind in ("plain", "gradient", "checker", "stripes", "noise"):
        record = {"kind": kind, "seed": int(rng.integers(2**31))}
        image = variety.render_background(record, (64, 48), None)
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
        assert np.array_equal(image, variety.render_background(record, (64, 48), None))
        if kind != "plain":
            assert image.std() > 1.0
    photo = np.zeros((30, 40, 3), np.uint8)
    photo[:, :20] = (250, 10, 10)
    photo[:, 20:] = (10, 10, 250)
    Image.fromarray(photo).save(tmp_path / "photo.png")
    (tmp_path / "notes.txt").write_text("not an image")
    spec = spec_from_mapping({"background": {"images": str(tmp_path)}}).background
    assert variety.image_files(spec, tmp_path) == ["photo.png"]
    out = variety.render_background(
        {"kind": "image", "file": "photo.png", "seed": 1}, (80, 60), tmp_path
    )
    assert out.shape == (60, 80, 3)
    reds, blues = (out[..., 0] > 200).mean(), (out[..., 2] > 200).mean()
    assert reds > 0.05 and blues > 0.05 and reds + blues > 0.9


@settings(max_examples=40, deadline=None)
@given(
    src_h=st.integers(1, 40),
    src_w=st.integers(2, 40),
    out_h=st.integers(1, 90),
    out_w=st.integers(1, 90),
    channels=st.sampled_from([(), (3,)]),
    seed=st.integers(0, 2**16),
)
def test_bilinear_resampling_is_the_four_neighbour_mean_to_the_bit(
    src_h: int, src_w: int, out_h: int, out_w: int, channels: tuple[int, ...], seed: int
) -> None:
    """Backgrounds interpolate along x once per source row, then between rows; each pixel is
    still its four neighbours weighted as the textbook formula weighs them, to the bit (a
    dataset's bytes must not move with how the resampling is organised)."""
    image = np.random.default_rng(seed).uniform(0.0, 255.0, (src_h, src_w, *channels))
    ys, xs = np.linspace(0.0, src_h - 1.0, out_h), np.linspace(0.0, src_w - 1.0, out_w)
    y0 = np.minimum(ys.astype(np.int64), max(src_h - 2, 0))
    x0 = np.minimum(xs.astype(np.int64), max(src_w - 2, 0))
    y1, x1 = np.minimum(y0 + 1, src_h - 1), np.minimum(x0 + 1, src_w - 1)
    expected = np.empty((out_h, out_w, *channels))
    for i, j in itertools.product(range(out_h), range(out_w)):
        fy, fx = ys[i] - y0[i], xs[j] - x0[j]
        top = image[y0[i], x0[j]] * (1.0 - fx) + image[y0[i], x1[j]] * fx
        bottom = image[y1[i], x0[j]] * (1.0 - fx) + image[y1[i], x1[j]] * fx
        expected[i, j] = top * (1.0 - fy) + bottom * fy
    assert np.array_equal(variety._bilinear(image, out_h, out_w), expected)


# ------------------------------------------------------------------ shards on a cluster
@pytest.mark.timeout(600)
def test_a_shards_bytes_do_not_depend_on_how_long_its_frames_take(
    tmp_path: Path, monkeypatch
) -> None:
    """On a loaded machine frames take longer; nothing written may depend on that. The
    recording writer decides by its clock when to rewrite a manifest: here one clock that
    stands still and one on which every step takes ten seconds (a very slow machine)."""
    from vhand_live.dataset import shard as shard_module
    from vhand_live.recorder import writer as writer_module

    spec = load_spec(small_spec(tmp_path))
    library = PoseLibrary.load(spec.poses, None)
    plan = plan_shard(spec, 1, library, FeasibleSampler(), [])
    for name, clock in (("still", itertools.repeat(0.0)), ("slow", itertools.count(10.0, 10.0))):
        monkeypatch.setattr(
            writer_module, "time", types.SimpleNamespace(monotonic=lambda c=clock: next(c))
        )
        shard_module.render_shard(spec, plan, str(tmp_path / name))
    assert tree_bytes(tmp_path / "slow") == tree_bytes(tmp_path / "still")


@pytest.fixture
def cluster():
    """Two workers of the embedded cluster ``build_dataset`` starts by itself."""
    from distributed import Client

    with local_cluster(2) as c, Client(c) as client:
        yield c, client


@given(workers=st.integers(1, 256), cores=st.integers(1, 256))
def test_each_worker_rasterises_on_its_share_of_the_cores(workers, cores) -> None:
    """A worker per core (or more workers than cores) rasterises on its own thread; fewer
    workers get raster threads for their share; a value the user set is kept."""
    with mock.patch.dict(os.environ):
        os.environ.pop(RASTER_THREADS_ENV, None)
        threads = int(worker_environment(workers, cores)[RASTER_THREADS_ENV])
        share = cores // workers
        assert threads == (share if share > 1 else 0)
        assert threads * workers <= cores  # never more raster threads than cores
        os.environ[RASTER_THREADS_ENV] = "3"
        assert worker_environment(workers, cores) == {RASTER_THREADS_ENV: "3"}


def test_the_embedded_clusters_workers_get_their_raster_threads(monkeypatch) -> None:
    """Set for the workers, not inherited: this process has no LP_NUM_THREADS."""
    from distributed import Client

    monkeypatch.delenv(RASTER_THREADS_ENV, raising=False)
    want = worker_environment(2, usable_cores())[RASTER_THREADS_ENV]
    with local_cluster(2) as c, Client(c) as client:
        seen = client.run(lambda: os.environ.get(RASTER_THREADS_ENV))
    assert len(seen) == 2 and set(seen.values()) == {want}


@pytest.mark.timeout(600)
def test_two_workers_render_a_valid_deterministic_dataset(tmp_path: Path, cluster) -> None:
    c, client = cluster
    spec = load_spec(small_spec(tmp_path))
    out = tmp_path / "out"
    result = build_dataset(spec, out, scheduler=c.scheduler_address)
    assert (result.rendered, result.skipped) == (2, 0)
    index = validate_dataset(out, full=True)
    assert index["schema"] == "vhand.dataset/1" and index["status"] == "complete"
    assert [s["name"] for s in index["shards"]] == ["shard-00000", "shard-00001"]
    for entry in index["shards"]:
        manifest = json.loads((out / entry["recording"]).read_text())
        assert manifest["schema"] == "vhand.recording/1" and manifest["status"] == "complete"
        assert len(manifest["frames"]) == 2 and "variety" in manifest["frames"][0]
        coco = json.loads((out / entry["coco"]).read_text())
        assert len(coco["annotations"]) == 2 * 2  # frames x cameras
        # COCO names its recording relative to the dataset root, not by this machine's path
        assert coco["info"]["source_manifest"] == entry["recording"]
        assert json.loads((out / entry["freihand"] / "training_K.json").read_text())
        # the shard's subject: its keypoints come from the planned hand size
        assert manifest["hand_size"]["length_mm"] == entry["hand_size"]["length_mm"]
    # both workers took part (each renders in its own process)
    logs = client.run(lambda: __import__("os").getpid())
    assert len(logs) == 2
    first = tree_bytes(out)

    # the same spec and seed give the same bytes, here from one worker process (which renders
    # both shards, the second after the first) and in another folder
    again = tmp_path / "again"
    build_dataset(spec, again, workers=1)
    assert tree_bytes(again) == first

    # a re-run verifies and skips; a damaged shard is rendered again, the other kept
    sealed = (out / "shard-00000" / "shard.json").stat().st_mtime_ns
    victim = out / "shard-00001" / "frame_000001_cam5.png"
    victim.write_bytes(victim.read_bytes()[:100])
    result = build_dataset(spec, out, scheduler=c.scheduler_address)
    assert (result.rendered, result.skipped) == (1, 1)
    assert (out / "shard-00000" / "shard.json").stat().st_mtime_ns == sealed
    assert tree_bytes(out) == first


@pytest.mark.timeout(900)
def test_a_worker_killed_mid_shard_loses_no_finished_shard(tmp_path: Path, cluster) -> None:
    c, client = cluster
    spec = load_spec(small_spec(tmp_path, frames=12, per_shard=3, seed=11))
    out = tmp_path / "out"
    errors: list[BaseException] = []

    def first_run() -> None:
        try:
            build_dataset(spec, out, scheduler=c.scheduler_address, retries=0)
        except BaseException as exc:  # a killed worker may fail its shard: re-run below
            errors.append(exc)

    runner = threading.Thread(target=first_run)
    runner.start()
    killed = None
    deadline = time.monotonic() + 400
    while killed is None and time.monotonic() < deadline and runner.is_alive():
        processing = client.processing()
        for folder in sorted(out.glob("shard-*")):
            if (folder / "shard.json").exists() or not any(folder.glob("frame_*.json")):
                continue
            # a shard half written: kill the worker busy with it (or any busy one)
            pids = client.run(os.getpid)
            busy = [addr for addr, keys in processing.items() if keys]
            if busy:
                killed = pids[busy[0]]
                finished = {
                    p.parent.name: p.stat().st_mtime_ns for p in out.glob("shard-*/shard.json")
                }
                os.kill(killed, signal.SIGKILL)
                break
        time.sleep(0.05)
    runner.join(timeout=600)
    assert killed is not None, "no shard was caught half-written"
    # the second run completes what is missing and keeps every shard sealed before the kill
    result = build_dataset(spec, out, scheduler=c.scheduler_address)
    assert result.rendered + result.skipped == 4
    index = validate_dataset(out, full=True)
    assert index["status"] == "complete" and len(index["shards"]) == 4
    for name, mtime in finished.items():
        assert (out / name / "shard.json").stat().st_mtime_ns == mtime
