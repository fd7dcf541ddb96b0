"""Multi-view fusion: DLT triangulation, outlier views dropped, the constrained fit of all views'
pixels placed in the rig's world, and the ``views`` / ``triangulated`` wire fields."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vhand_live import wire
from vhand_live.errors import FitError
from vhand_live.model import HandPose, kinematics_for
from vhand_live.render.camera import CameraRig
from vhand_live.vision import fitting as vfit
from vhand_live.vision.fitting import CameraView, ObservationFitter
from vhand_live.vision.fusion import (
    dlt_points,
    occluded,
    occluded_reference,
    triangulate,
    vote_hand,
)
from vhand_live.vision.landmarks import LandmarkModel
from vhand_live.vision.placement import project
from vhand_live.vision.rig import Rig

RIG = Rig.from_entries(CameraRig.default().rig_cameras())
# the synthetic views below are the model's own keypoints projected: the landmarks are the joints
JOINTS = LandmarkModel.zero()
TRUTH = HandPose.from_angles(
    {"index_mcp_flex": 30.0, "middle_pip_flex": 45.0, "ring_mcp_flex": 60.0, "thumb_ip_flex": 20.0},
    position_m=(0.0, 0.02, 0.0),
)
OTHER = HandPose.from_angles(
    {"index_mcp_flex": 80.0, "middle_mcp_flex": 80.0, "ring_mcp_flex": 80.0},
    position_m=(0.08, 0.12, 0.05),
)


def views_of(
    pose: HandPose, ids: list[int], noise_px: float = 0.0, seed: int = 0
) -> list[CameraView]:
    kp = kinematics_for().keypoints(pose)[0]
    rng = np.random.default_rng(seed)
    out = []
    for cid in ids:
        cam = RIG.cameras[cid]
        pc = (
            kp @ np.linalg.inv(cam.world_from_camera)[:3, :3].T
            + np.linalg.inv(cam.world_from_camera)[:3, 3]
        )
        px = (pc @ cam.K.T)[:, :2] / pc[:, 2:3] + rng.normal(0, noise_px, (21, 2))
        out.append(CameraView(px, cam.K, cam.world_from_camera, np.ones(21)))
    return out


def digit_rms(a: HandPose, b: HandPose) -> float:
    d = a.angles_deg[0, :21] - b.angles_deg[0, :21]
    return float(np.sqrt(np.mean(d**2)))


def test_dlt_recovers_exact_points_and_needs_two_views() -> None:
    kp = kinematics_for().keypoints(TRUTH)[0]
    views = views_of(TRUTH, [0, 3, 6])
    tri = triangulate(views)
    np.testing.assert_allclose(tri.keypoints_m, kp, atol=1e-6)
    assert tri.views_used == (0, 1, 2)
    P = np.stack([np.linalg.inv(v.world_from_camera)[:3] for v in views])
    norm = np.stack(
        [(np.c_[v.keypoints_px, np.ones(21)] @ np.linalg.inv(v.K).T)[:, :2] for v in views]
    )
    w = np.ones((3, 21))
    w[1:, 5] = 0.0  # keypoint 5 seen by one view only
    pts = dlt_points(P, norm, w)
    assert np.isnan(pts[5]).all() and np.isfinite(np.delete(pts, 5, axis=0)).all()
    with pytest.raises(FitError, match="two views"):
        triangulate(views[:1])


def test_a_wrong_view_is_dropped_not_averaged() -> None:
    ids = [0, 3, 6, 8]
    clean = views_of(TRUTH, ids, noise_px=1.0)
    bad = list(clean)
    bad[2] = views_of(OTHER, [ids[2]])[0]  # camera 6 saw another hand
    tri = triangulate(bad)
    assert 2 not in tri.views_used and len(tri.views_used) == 3
    fit_clean = ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(clean, "right")
    fit_bad = ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(bad, "right")
    assert digit_rms(fit_clean.pose, fit_bad.pose) < 2.0
    assert fit_bad.views_used == tri.views_used


@pytest.mark.parametrize("ids", [[0], [0, 3], [0, 3, 6], [0, 3, 6, 8]])
def test_views_fit_places_the_hand_in_the_rig_world(ids: list[int]) -> None:
    fitter = ObservationFitter(size="male-p50", landmarks=JOINTS)
    for seed in range(3):  # a few frames: the warm start settles
        fitted = fitter.fit_views(views_of(TRUTH, ids, noise_px=0.5, seed=seed), "right")
    kp = kinematics_for("male-p50").keypoints(fitted.pose)[0]
    truth_kp = kinematics_for().keypoints(TRUTH)[0]
    err_mm = 1000 * np.linalg.norm(kp - truth_kp, axis=1).mean()
    assert fitted.placed and fitted.reprojection_error_px < (6.0 if len(ids) == 1 else 3.0)
    # one view cannot see depth; several views pin the hand down
    assert err_mm < (40.0 if len(ids) == 1 else 6.0), err_mm
    if len(ids) >= 3:
        assert digit_rms(fitted.pose, TRUTH) < 6.0


def test_handedness_vote() -> None:
    assert vote_hand([("right", 0.9), ("left", 0.6), ("right", 0.4)]) == "right"
    assert vote_hand([("left", 0.9), ("right", 0.3)]) == "left"
    assert vote_hand([]) is None


def test_views_and_triangulated_travel_on_the_wire() -> None:
    views = views_of(TRUTH, [0, 3])
    wire_views = [
        wire.ObservationView(v.keypoints_px, RIG.cameras[i].camera_model(), np.full(21, 0.9))
        for i, v in zip([0, 3], views, strict=True)
    ]
    obs = wire.decode_observation(wire.encode_observation(seq=1, stamp=2.0, views=wire_views))
    assert obs.views is not None and len(obs.views) == 2
    np.testing.assert_allclose(obs.views[1].keypoints_px, views[1].keypoints_px)
    np.testing.assert_allclose(obs.views[1].camera.world_from_camera, views[1].world_from_camera)
    kp = kinematics_for().keypoints(TRUTH)[0]
    tri = wire.decode_observation(
        wire.encode_observation(seq=2, stamp=3.0, keypoints_m=kp, triangulated=True)
    )
    assert tri.triangulated
    fitted = ObservationFitter(size="male-p50", landmarks=JOINTS).fit(tri, "right")
    assert fitted.placed
    np.testing.assert_allclose(fitted.pose.root_position_m[0], TRUTH.root_position_m[0], atol=0.005)
    no_pose = {"K": np.eye(3).tolist(), "size": [640, 480]}
    payload = wire.pack(
        {
            "schema": wire.OBSERVATION_SCHEMA,
            "seq": 1,
            "stamp": 1.0,
            "hand": "right",
            "views": [{"keypoints_px": views[0].keypoints_px.tolist(), "camera": no_pose}],
        }
    )
    with pytest.raises(wire.WireError, match="world_from_camera"):
        wire.decode_observation(payload)
    with pytest.raises(wire.WireError, match="triangulated needs keypoints_m"):
        wire.decode_observation(
            wire.pack(
                {
                    "schema": wire.OBSERVATION_SCHEMA,
                    "seq": 1,
                    "stamp": 1.0,
                    "hand": "right",
                    "angles_deg": {},
                    "triangulated": True,
                }
            )
        )


def test_one_view_fits_the_pixels_with_the_landmarks_as_a_weak_prior() -> None:
    """MediaPipe's world landmarks see fingers bent toward the lens; the pixels do not. Fitted
    to the pixels, with those landmarks only as a depth prior, the hand is at least as right
    as fitted to the landmarks alone, and it is placed in the world where the camera saw it."""
    from vhand_live.fitting.keypoints import KeypointFitter

    kp = kinematics_for().keypoints(TRUTH)[0]
    (view,) = views_of(TRUTH, [0])
    toward_lens = RIG.cameras[0].world_from_camera[:3, 2]
    landmarks = kp - toward_lens * (0.6 * np.linalg.norm(kp - kp[0], axis=1))[:, None]
    alone = KeypointFitter(size="male-p50").fit(landmarks)
    fitter = ObservationFitter(size="male-p50", landmarks=JOINTS)
    for _ in range(3):
        fitted = fitter.fit_one_view(view, "right", landmarks_m=landmarks)
    assert digit_rms(fitted.pose, TRUTH) <= digit_rms(alone.pose, TRUTH)
    placed_kp = kinematics_for("male-p50").keypoints(fitted.pose)[0]
    # the wrist in the rig's world: sideways from the pixels; one view's depth stays weak
    # (measured 54 mm off along the axis, as the distorted landmarks look larger)
    offset = placed_kp[0] - kp[0]
    along = float(offset @ toward_lens)
    assert np.linalg.norm(offset - along * toward_lens) < 0.015 and abs(along) < 0.08


def test_the_daemon_places_a_multi_view_observation_in_the_rig_world(tmp_path: Path) -> None:
    """Through a real daemon (ZeroMQ in and out): three views in, a pose published where the
    hand is in the rig's world, its keypoints within a few millimetres of the truth."""
    import time
    from dataclasses import replace

    import zmq

    from tests.daemon.test_daemon import daemon_config, running

    ids = [0, 3, 6]
    # the views are the model's own keypoints: the landmarks are the joints
    cfg = daemon_config(tmp_path, spec="observation", landmarks="joints")
    cfg = replace(cfg, model=replace(cfg.model, size="male-p50"))
    views = views_of(TRUTH, ids, noise_px=0.5)
    wire_views = [
        wire.ObservationView(v.keypoints_px, RIG.cameras[i].camera_model(), np.ones(21))
        for i, v in zip(ids, views, strict=True)
    ]
    truth_kp = kinematics_for().keypoints(TRUTH)[0]
    ctx = zmq.Context()
    try:
        with running(cfg, ctx) as r:
            seq = iter(range(1, 1_000_000))

            def send() -> None:
                r.observer().send_multipart(
                    wire.encode_observation(seq=next(seq), stamp=time.time(), views=wire_views)
                )

            msg = r.wait_pose(
                lambda m: (
                    m.keypoints_m is not None
                    and np.linalg.norm(m.keypoints_m - truth_kp, axis=1).mean() < 0.006
                ),
                send=send,
                timeout_s=60,
            )
            assert msg.keypoints_m is not None
            assert r.stats()["stats"]["dropped_total"] == 0
    finally:
        ctx.term()


FIST = HandPose.from_angles(
    {
        **{f"{f}_mcp_flex": 80.0 for f in ("index", "middle", "ring", "pinky")},
        **{f"{f}_pip_flex": 95.0 for f in ("index", "middle", "ring", "pinky")},
        **{f"{f}_dip_flex": 60.0 for f in ("index", "middle", "ring", "pinky")},
        "thumb_cmc_flex": 30.0,
        "thumb_mcp_flex": 40.0,
        "thumb_ip_flex": 35.0,
    },
    position_m=(0.0, 0.02, 0.0),
)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 100.0), min_size=21, max_size=21),
    st.lists(st.floats(-0.6, 0.6), min_size=9, max_size=9),
)
def test_the_compiled_occlusion_test_is_the_numpy_one(
    angles: list[float], centres: list[float]
) -> None:
    """The numba kernel of :func:`occluded` answers as the NumPy reference, camera by camera."""
    a = np.zeros(24)
    a[:21] = angles
    kp = kinematics_for().keypoints(
        HandPose(a[None], np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
    )[0]
    cams = np.array(centres).reshape(3, 3) + np.array([0.0, 0.0, 0.05])
    np.testing.assert_array_equal(occluded(kp, cams, 0.088), occluded_reference(kp, cams, 0.088))
    np.testing.assert_array_equal(
        occluded(kp, cams[0], 0.088), occluded_reference(kp, cams[0], 0.088)
    )


def test_the_hand_hides_its_own_keypoints() -> None:
    """A line of sight through a bone or the palm hides the keypoint behind it."""
    kp = kinematics_for().keypoints(HandPose.rest())[0]
    along = (kp[5] - kp[8]) / np.linalg.norm(kp[5] - kp[8])
    # looking down the index finger from beyond its knuckle: the tip is behind the finger
    behind = occluded(kp, kp[5] + 0.3 * along, 0.088)
    assert behind[8] and behind[7]
    # from far in front of the palm or the back of the hand, an open hand shows every keypoint
    normal = np.cross(kp[5] - kp[0], kp[17] - kp[0])
    normal /= np.linalg.norm(normal)
    for side in (1.0, -1.0):
        assert not occluded(kp, kp[9] + side * 0.4 * normal, 0.088).any()
    # a fist hides its fingertips from one side of the palm and not from the other
    fist = kinematics_for().keypoints(FIST)[0]
    tips = [8, 12, 16, 20]
    back, front = sorted(
        (occluded(fist, fist[9] + s * 0.4 * normal, 0.088)[tips] for s in (1.0, -1.0)),
        key=np.count_nonzero,
        reverse=True,
    )
    assert back.all() and np.count_nonzero(front) <= 1


def guessed_views(
    pose: HandPose, ids: list[int], seed: int = 0, guess_mm: float = 20.0
) -> list[CameraView]:
    """Views as MediaPipe makes them: 1.5 px noise on what a camera sees; a keypoint the hand
    hides from a camera is a guess, off by ``guess_mm`` in one direction that every view shares
    (so triangulation keeps it), plus 6 px of this view's own."""
    kp = kinematics_for().keypoints(pose)[0]
    rng = np.random.default_rng(seed)
    shared = rng.normal(0.0, 1.0, (21, 3))
    shared *= guess_mm / 1000.0 / np.linalg.norm(shared, axis=1, keepdims=True)
    out = []
    for view in views_of(pose, ids):
        hidden = occluded(kp, view.centre_m, 0.088)
        seen = np.where(hidden[:, None], kp + shared, kp)
        px = project(view.K, view.camera_from_world, seen)
        px += rng.normal(0.0, 1.5, (21, 2)) + np.where(
            hidden[:, None], rng.normal(0.0, 6.0, (21, 2)), 0.0
        )
        out.append(CameraView(px, view.K, view.world_from_camera, np.ones(21)))
    return out


@pytest.mark.parametrize(("pose", "bound_deg"), [(TRUTH, 6.0), (FIST, 9.0)], ids=["bent", "fist"])
def test_hidden_guesses_weigh_less_than_what_the_cameras_see(
    pose: HandPose, bound_deg: float
) -> None:
    """A synthetic closed loop: hidden keypoints guessed alike in every view. The robust rounds
    (Cauchy weights, self-occlusion) fit closer to the truth than the votes alone (measured
    median 4.6 vs 5.6 deg bent, 8.2 vs 10.3 deg fist)."""
    ids = [0, 3, 6]
    robust, votes = [], []
    for seed in range(3):
        views = guessed_views(pose, ids, seed=seed)
        robust.append(
            digit_rms(
                ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(views, "right").pose,
                pose,
            )
        )
        plain = ObservationFitter(size="male-p50", landmarks=JOINTS, multi_view_rounds=1)
        votes.append(digit_rms(plain.fit_views(views, "right").pose, pose))
    assert np.median(robust) < 0.9 * np.median(votes)
    assert np.median(robust) < bound_deg


def test_a_wrong_hand_in_the_same_place_is_dropped() -> None:
    """Another hand's keypoints where this one is (the palm agrees, the fingers do not): the
    view is dropped after the first fit and the result stays within 2 deg of the clean one."""
    ids = [0, 3, 6, 8]
    here = OTHER.replace(
        root_position_m=TRUTH.root_position_m, root_quaternion_wxyz=TRUTH.root_quaternion_wxyz
    )
    clean = views_of(TRUTH, ids, noise_px=1.0)
    bad = [*clean[:3], views_of(here, [8], noise_px=1.0, seed=1)[0]]
    fit_clean = ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(clean, "right")
    fit_bad = ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(bad, "right")
    assert fit_bad.views_used == (0, 1, 2)
    assert digit_rms(fit_clean.pose, fit_bad.pose) < 2.0


def test_a_stream_starts_from_the_last_fit_and_still_drops_a_wrong_view() -> None:
    """Frame after frame of the same cameras: a frame the last fit explains starts from it
    (no triangulation) and lands where a cold fit does; a frame with another hand in one view
    is not explained, goes through the votes again and drops that view."""
    ids = [0, 3, 6, 8]
    here = OTHER.replace(
        root_position_m=TRUTH.root_position_m, root_quaternion_wxyz=TRUTH.root_quaternion_wxyz
    )
    stream = ObservationFitter(size="male-p50", landmarks=JOINTS)
    for seed in range(3):
        warm = stream.fit_views(views_of(TRUTH, ids, noise_px=1.0, seed=seed), "right")
    cold = ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(
        views_of(TRUTH, ids, noise_px=1.0, seed=2), "right"
    )
    assert warm.views_used == (0, 1, 2, 3)
    assert digit_rms(warm.pose, cold.pose) < 1.0
    three = views_of(TRUTH, ids[:3], noise_px=1.0, seed=3)
    fit_bad = stream.fit_views([*three, views_of(here, [8], 1.0, seed=4)[0]], "right")
    clean = ObservationFitter(size="male-p50", landmarks=JOINTS).fit_views(
        [*three, views_of(TRUTH, [8], 1.0, seed=4)[0]], "right"
    )  # the same frame with the right hand in view 8
    assert fit_bad.views_used == (0, 1, 2)
    assert digit_rms(fit_bad.pose, clean.pose) < 2.0


def test_the_rig_loop_with_a_perfect_detector_meets_the_targets() -> None:
    """The closed loop's own comparison (evaluate_rig) fed the true projected keypoints with
    2 px of noise instead of MediaPipe's: the floor of fusion and fit. Three views meet the
    issue's targets there (README: 3.0 deg and 1.7 mm median over ten gestures), and two views
    place the hand within 5 mm."""
    from vhand_live.vision.evaluation import (
        View,
        evaluate_rig,
        projected_detections,
    )
    from vhand_live.vision.intrinsics import CameraIntrinsics

    rig = CameraRig.default(size=(640, 480))
    poses = {"bent": TRUTH, "fist": FIST}
    views = []
    for name, pose in poses.items():
        kp = kinematics_for().keypoints(pose)[0]
        for cid in (0, 3, 6):
            cam = rig.by_id(cid)
            px, _ = cam.project(kp)
            views.append(
                View(
                    name,
                    cid,
                    cam.name,
                    np.zeros((1, 1, 3), np.uint8),
                    CameraIntrinsics(cam.K, cam.size),
                    cam.world_from_camera,
                    pose,
                    px,
                    kp,
                )
            )
    # a detector whose landmarks are the joints, and a fitter that knows it
    results = evaluate_rig(
        views,
        [[0, 3], [0, 3, 6]],
        projected_detections(views, landmarks=JOINTS),
        fitter_options={"landmarks": JOINTS},
    )
    three = [r for r in results if len(r.cameras) == 3]
    assert all(r.hand_correct and r.views_used == (0, 3, 6) for r in three)
    assert np.median([r.angle_rms_all_deg for r in three]) < 6.0
    assert np.median([r.placement_error_mm for r in three]) < 5.0
    two = [r for r in results if len(r.cameras) == 2]
    assert np.median([r.placement_error_mm for r in two]) < 5.0


def test_the_rig_loop_through_a_real_daemon(tmp_path: Path) -> None:
    """evaluate_rig with a DaemonFitLink: one view and three views of projected joints travel as
    observations to a running daemon (ZeroMQ in and out) and the published pose is compared:
    three views place the hand within 10 mm and 6 deg, one view is at least placed."""
    from tests.daemon.test_daemon import daemon_config, running
    from vhand_live.vision.evaluation import (
        DaemonFitLink,
        View,
        evaluate_rig,
        projected_detections,
    )
    from vhand_live.vision.intrinsics import CameraIntrinsics

    rig = CameraRig.default(size=(640, 480))
    kp = kinematics_for().keypoints(TRUTH)[0]
    views = []
    for cid in (0, 3, 6):
        cam = rig.by_id(cid)
        px, _ = cam.project(kp)
        views.append(
            View(
                "bent",
                cid,
                cam.name,
                np.zeros((1, 1, 3), np.uint8),
                CameraIntrinsics(cam.K, cam.size),
                cam.world_from_camera,
                TRUTH,
                px,
                kp,
            )
        )
    cfg = daemon_config(tmp_path, spec="observation", landmarks="joints")
    cfg = replace(cfg, model=replace(cfg.model, size="male-p50"))
    import zmq

    ctx = zmq.Context()
    try:
        with running(cfg, ctx) as r:
            ends = r.daemon.endpoints
            link = DaemonFitLink(ends["observe"], ends["pub"], control=ends["control"])
            try:
                assert link.wait_ready(10.0)
                results = evaluate_rig(
                    views,
                    [[0], [0, 3, 6]],
                    projected_detections(views, noise_px=1.0, landmarks=JOINTS),
                    link=link,
                )
            finally:
                link.close()
    finally:
        ctx.term()
    one, three = results
    assert one.pose is not None and one.placement_error_mm < 100.0
    assert three.pose is not None
    assert three.placement_error_mm < 10.0 and three.angle_rms_all_deg < 6.0


# ---------------------------------------------------------------- the vectorised helpers
# (the per-view loops they replaced, kept here as references)


def ray_targets_reference(
    views: list[CameraView], points_m: np.ndarray, inliers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    total = np.zeros((len(points_m), 3))
    weight = np.zeros(len(points_m))
    for v, view in enumerate(views):
        rays = view.rays()
        s = np.maximum(np.einsum("kj,kj->k", points_m - view.centre_m, rays), 1e-3)
        w = view.confidence * (view.focal_px / s) ** 2 * inliers[v]
        total += w[:, None] * (view.centre_m + rays * s[:, None])
        weight += w
    seen = weight > 0
    targets = np.where(seen[:, None], total / np.where(seen, weight, 1.0)[:, None], 0.0)
    return targets, weight / (weight.max() if seen.any() else 1.0)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.lists(st.integers(0, 8), min_size=2, max_size=4, unique=True),
)
def test_the_vectorised_view_helpers_are_the_per_view_loops(seed: int, ids: list[int]) -> None:
    """Ray targets, residuals, the 75th percentile and the RMS over stacked views answer as
    the per-view loops and ``np.percentile`` did (what the speed-up restructured)."""
    rng = np.random.default_rng(seed)
    views = views_of(TRUTH, ids, noise_px=3.0, seed=seed)
    views = [v.reweighted(v.confidence * rng.uniform(0.0, 1.0, 21)) for v in views]
    points = kinematics_for().keypoints(TRUTH)[0] + rng.normal(0.0, 0.01, (21, 3))
    inliers = rng.uniform(0.0, 1.0, (len(views), 21)) * (rng.uniform(size=(len(views), 21)) > 0.2)
    targets, w = vfit.ray_targets(views, points, inliers)
    ref_targets, ref_w = ray_targets_reference(views, points, inliers)
    np.testing.assert_allclose(targets, ref_targets, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w, ref_w, rtol=1e-12, atol=1e-15)
    residual = vfit._residuals_px(views, points)
    for row, view in zip(residual, views, strict=True):
        ref = np.linalg.norm(
            project(view.K, view.camera_from_world, points) - view.keypoints_px, axis=1
        )
        np.testing.assert_allclose(row, ref, rtol=1e-12)
        assert vfit._percentile(row, 75.0) == pytest.approx(np.percentile(row, 75.0), rel=1e-12)
    mask = inliers > 0.5
    squared = [
        np.sum((project(v.K, v.camera_from_world, points) - v.keypoints_px) ** 2, axis=1)[
            (v.confidence > 0) & mask[i]
        ]
        for i, v in enumerate(views)
    ]
    rms = float(np.sqrt(np.mean(np.concatenate(squared))))
    assert vfit.reprojection_rms_px(views, points, mask) == pytest.approx(rms, rel=1e-12)


@given(st.lists(st.floats(0.0, 1e3), min_size=1, max_size=30), st.floats(0.0, 100.0))
def test_the_percentile_is_numpys(values: list[float], q: float) -> None:
    arr = np.array(values)
    assert vfit._percentile(arr, q) == pytest.approx(np.percentile(arr, q), rel=1e-12, abs=1e-12)


def test_a_reweighted_view_keeps_its_geometry_and_is_a_fresh_one() -> None:
    view = views_of(TRUTH, [0], noise_px=1.0)[0]
    view.rays()
    threshold = view.outlier_threshold_px
    conf = np.linspace(0.5, 1.0, 21)
    reweighted = view.reweighted(conf)
    fresh = CameraView(view.keypoints_px, view.K, view.world_from_camera, conf)
    np.testing.assert_array_equal(reweighted.confidence, conf)
    np.testing.assert_allclose(reweighted.rays(), fresh.rays())
    np.testing.assert_allclose(reweighted.camera_from_world, fresh.camera_from_world)
    assert reweighted.outlier_threshold_px == threshold == fresh.outlier_threshold_px
    # another set of seen keypoints: the threshold is its own again
    conf[:10] = 0.0
    fewer = view.reweighted(conf)
    assert (
        fewer.outlier_threshold_px
        == CameraView(view.keypoints_px, view.K, view.world_from_camera, conf).outlier_threshold_px
    )


def test_a_fits_landmark_offsets_are_kept_and_another_fits_are_its_own() -> None:
    fitter = ObservationFitter(size="male-p50")
    kin = kinematics_for("male-p50")
    a = fitter.world.fit(kin.keypoints(TRUTH)[0])
    first = fitter.offsets_m(a)
    assert fitter.offsets_m(a) is first and not first.flags.writeable
    b = fitter.world.fit(kin.keypoints(OTHER)[0])
    fresh = ObservationFitter(size="male-p50").offsets_m(b)
    np.testing.assert_array_equal(fitter.offsets_m(b), fresh)
    assert not np.allclose(fresh, first)
    np.testing.assert_array_equal(fitter.offsets_m(a), first)


def test_the_stacked_views_follow_a_reweighting() -> None:
    """The helpers keep the last stacks of views: a reweighted view is a new one to them."""
    views = views_of(TRUTH, [0, 3, 6], noise_px=1.0)
    points = kinematics_for().keypoints(TRUTH)[0]
    _, before = vfit.ray_targets(views, points)
    halved = [views[0].reweighted(views[0].confidence * 0.5), *views[1:]]
    _, after = vfit.ray_targets(halved, points)
    np.testing.assert_allclose(after, ray_targets_reference(halved, points, np.ones((3, 21)))[1])
    assert not np.allclose(before, after)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_a_cameras_inverse_is_remembered_by_its_values(seed: int) -> None:
    """A stream's frames bring new arrays of the same cameras: the inverse is numpy's, kept
    for equal matrices, and another matrix gets its own."""
    rng = np.random.default_rng(seed)
    m = np.eye(4) + rng.normal(0.0, 0.3, (4, 4))
    first = vfit._inverse(m)
    np.testing.assert_allclose(first, np.linalg.inv(m), rtol=1e-12, atol=1e-12)
    assert vfit._inverse(m.copy()) is first and not first.flags.writeable
    other = m.copy()
    other[0, 3] += 0.1
    np.testing.assert_allclose(vfit._inverse(other), np.linalg.inv(other), rtol=1e-12, atol=1e-12)
