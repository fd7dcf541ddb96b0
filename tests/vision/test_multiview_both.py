"""``vhand vision --rig --hand both``: two hands in every view, grouped across views by geometry,
given their sides by the vote and identity tracking, each fused on its own (projected
detections: a perfect detector plus pixel noise, no MediaPipe)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vhand_live.model import HandPose, kinematics_for
from vhand_live.render.camera import CameraRig
from vhand_live.vision.detector import HandDetection
from vhand_live.vision.fitting import CameraView, camera_view
from vhand_live.vision.fusion import (
    WHOLE_HAND_WEIGHT,
    GroupPrior,
    group_hands,
    pair_disagreement,
    prior_disagreement,
    triangulate,
)
from vhand_live.vision.hand_identity import HandIdentityTracker
from vhand_live.vision.intrinsics import CameraIntrinsics
from vhand_live.vision.multiview import (
    RIG_TRACKER,
    HandHistory,
    MultiViewConfig,
    assign_hands,
    group_priors,
)
from vhand_live.vision.rig import Rig

RIG = Rig.from_entries(CameraRig.default().rig_cameras())
CAMS = [0, 3, 6]
SUB = Rig(tuple(RIG.cameras[i] for i in CAMS))


def hands_at(shift_m: float = 0.0) -> dict[str, HandPose]:
    return {
        "right": HandPose.from_angles(
            {"index_mcp_flex": 30.0, "middle_pip_flex": 45.0},
            position_m=(0.06 + shift_m, 0.02, 0.0),
        ),
        "left": HandPose.from_angles(
            {"ring_mcp_flex": 70.0, "thumb_ip_flex": 20.0},
            position_m=(-0.06 + shift_m, 0.03, 0.02),
            hand="left",
        ),
    }


def truth_keypoints(pose: HandPose) -> np.ndarray:
    return np.asarray(kinematics_for().keypoints(pose)[0])


def detections(
    poses: dict[str, HandPose], labels: list[dict[str, str]], noise_px: float, seed: int
) -> list[list[HandDetection]]:
    """Per rig camera, both hands projected with noise, labelled as ``labels[view]`` claims and
    listed in a view-dependent order (detectors give no order)."""
    rng = np.random.default_rng(seed)
    out = []
    for v, cam in enumerate(SUB.cameras):
        cfw = np.linalg.inv(np.asarray(cam.world_from_camera))
        dets = []
        for true_side, pose in poses.items():
            pc = truth_keypoints(pose) @ cfw[:3, :3].T + cfw[:3, 3]
            px = (pc @ cam.K.T)[:, :2] / pc[:, 2:3] + rng.normal(0.0, noise_px, (21, 2))
            claim = labels[v][true_side]
            dets.append(HandDetection(claim, 0.9, px, np.zeros((21, 3)), np.full(21, 0.9)))  # type: ignore[arg-type]
        out.append(dets[::-1] if v % 2 else dets)
    return out


HONEST = [{"right": "right", "left": "left"}] * 3
ONE_VIEW_SWAPPED = [{"right": "left", "left": "right"}, *HONEST[1:]]
ALL_SWAPPED = [{"right": "left", "left": "right"}] * 3


def fused(dets: list[HandDetection | None]) -> np.ndarray:
    views = [
        camera_view(
            d.keypoints_px,
            SUB.cameras[i].camera_model(),
            d.confidence,
            np.asarray(SUB.cameras[i].world_from_camera),
        )
        for i, d in enumerate(dets)
        if d is not None
    ]
    return triangulate(views).keypoints_m


def test_groups_follow_geometry_not_labels() -> None:
    poses = hands_at()
    found = detections(poses, ALL_SWAPPED, noise_px=1.0, seed=1)
    per_view = views_of(found)
    grouped = group_hands(per_view)
    assert [side for _, side in grouped] == [None, None]  # no prior: no side yet
    groups = [group for group, _ in grouped]
    assert len(groups) == 2 and all(len(g) == 3 for g in groups)
    for group in groups:  # one hand per group: every member is the same true hand
        members = dict(group)
        assert sorted(members) == [0, 1, 2]
        tri = fused([found[i][members[i]] for i in range(3)])
        errs = [np.abs(tri - truth_keypoints(p)).max() for p in poses.values()]
        assert min(errs) < 0.005 < max(errs)


def test_both_hands_get_their_sides_fused_and_keep_them_when_labels_swap() -> None:
    tracker = HandIdentityTracker(RIG_TRACKER)
    depths: dict[int, float] = {}
    # frame 0: one view mislabels both hands; the vote across views wins
    # frame 1+: every view swaps the labels (hands crossing): tracking keeps the sides
    for frame, labels in enumerate([ONE_VIEW_SWAPPED, ALL_SWAPPED, ALL_SWAPPED]):
        poses = hands_at(0.005 * frame)
        found = detections(poses, labels, noise_px=1.5, seed=frame)
        hands = assign_hands(SUB, found, tracker, stamp=frame / 30.0, last_depth_m=depths)
        assert set(hands) == {"right", "left"}
        for side, dets in hands.items():
            assert all(d is not None and d.hand == side for d in dets)
            err = np.linalg.norm(fused(dets) - truth_keypoints(poses[side]), axis=1)
            assert np.median(err) < 0.005, (frame, side, err)
    assert tracker.swaps == 4  # frames 1 and 2: both swapped votes overruled, not followed
    assert set(depths) == {0, 1, 2}


def test_a_view_that_sees_one_hand_and_a_hand_one_view_sees() -> None:
    poses = hands_at()
    tracker = HandIdentityTracker(RIG_TRACKER)
    assign_hands(SUB, detections(poses, HONEST, 1.0, 0), tracker, 0.0)
    found = detections(poses, HONEST, 1.0, 1)
    # view 0 loses the left hand; views 1 and 2 lose the right: right is seen by view 0 alone
    found[0] = [d for d in found[0] if d.hand == "right"]
    found[1] = [d for d in found[1] if d.hand == "left"]
    found[2] = [d for d in found[2] if d.hand == "left"]
    hands = assign_hands(SUB, found, tracker, 1 / 30.0)
    assert [d is not None for d in hands["right"]] == [True, False, False]
    assert [d is not None for d in hands["left"]] == [False, True, True]
    err = np.linalg.norm(fused(hands["left"]) - truth_keypoints(poses["left"]), axis=1)
    assert np.median(err) < 0.005


def test_a_hands_observation_carries_its_detections_undistorted_as_they_are() -> None:
    """``HandHistory.observed_px`` (the pixels the bridge publishes for each hand's views) is
    each view's detection undistorted by that camera's lens, a missing pixel kept missing."""
    lens = np.array([-0.08, 0.01, 0.0005, -0.0005, 0.0])
    lensed = Rig(
        tuple(replace(c, intrinsics=CameraIntrinsics(c.K, c.size, lens)) for c in SUB.cameras)
    )
    found = detections(hands_at(), HONEST, 1.0, 0)
    missing = found[0][0].keypoints_px.copy()
    missing[20] = np.nan
    found[0][0] = replace(found[0][0], keypoints_px=missing)
    history: dict[str, HandHistory] = {}
    hands = assign_hands(lensed, found, HandIdentityTracker(RIG_TRACKER), 0.0, history=history)
    checked = 0
    for side, dets in hands.items():
        for v, d in enumerate(dets):
            observed = history[side].observed_px[v]
            if d is None:
                assert observed is None
                continue
            undistorted = lensed.cameras[v].intrinsics.undistort_px(d.keypoints_px)
            assert not np.allclose(undistorted[:20], d.keypoints_px[:20])  # the lens counts
            np.testing.assert_array_equal(observed, undistorted)
            checked += 1
    assert checked >= 4 and any(
        np.isnan(p).any() for h in history.values() for p in h.observed_px if p is not None
    )


def test_a_keypoint_the_last_detection_missed_is_expected_nowhere() -> None:
    """The next instant's prior expects nothing where the hand's last detection had no pixel
    (not the image's corner): the same hand found whole again lies where it was expected."""
    tracker, history = HandIdentityTracker(RIG_TRACKER), {}
    found = detections(hands_at(), HONEST, 0.5, 0)
    missing = found[0][0].keypoints_px.copy()
    missing[20] = np.nan
    side = found[0][0].hand
    found[0][0] = replace(found[0][0], keypoints_px=missing)
    assign_hands(SUB, found, tracker, 0.0, history=history)
    again = detections(hands_at(), HONEST, 0.5, 1)
    views = views_of(again)
    priors = {p.side: p for p in group_priors(views, history, tracker, 1 / 30.0)}
    expected = priors[side].keypoints_px[0]
    assert expected is not None and np.isnan(expected[20]).all()
    assert np.isfinite(np.delete(expected, 20, axis=0)).all()
    whole = next(v for v, d in zip(views[0], again[0], strict=True) if d.hand == side)
    assert prior_disagreement(whole, expected) < 0.5


def touching(gap_m: float) -> dict[str, HandPose]:
    """The left hand ``gap_m`` beside the right one at the same height: at 2 cm they overlap."""
    return {
        "right": HandPose.from_angles(
            {"index_mcp_flex": 30.0, "middle_pip_flex": 45.0}, position_m=(0.0, 0.02, 0.0)
        ),
        "left": HandPose.from_angles(
            {"ring_mcp_flex": 70.0, "thumb_ip_flex": 20.0},
            position_m=(gap_m, 0.02, 0.0),
            hand="left",
        ),
    }


# MediaPipe where the hands overlap: in camera 3 (view 1) each hand's detection takes its wrist,
# thumb and index (11 keypoints) from the other hand, and keeps its own middle, ring and pinky
MIXED = 11


def mix_view(found: list[list[HandDetection]], view: int = 1) -> None:
    a, b = found[view]
    pa, pb = a.keypoints_px.copy(), b.keypoints_px.copy()
    pa[:MIXED], pb[:MIXED] = b.keypoints_px[:MIXED], a.keypoints_px[:MIXED]
    found[view] = [replace(a, keypoints_px=pa), replace(b, keypoints_px=pb)]


def true_index(view: int, side: str) -> int:
    """Where :func:`detections` lists a true hand in a view (odd views reversed)."""
    return (side == "left") if view % 2 == 0 else (side == "right")


def views_of(found: list[list[HandDetection]]) -> list[list[CameraView]]:
    return [
        [
            camera_view(
                d.keypoints_px,
                SUB.cameras[i].camera_model(),
                d.confidence,
                np.asarray(SUB.cameras[i].world_from_camera),
            )
            for d in dets
        ]
        for i, dets in enumerate(found)
    ]


def sides_of(groups: list[list[tuple[int, int]]]) -> list[str | None]:
    """Each group's true hand (by the fingers its detections follow), None for a mixed group."""
    out: list[str | None] = []
    for group in groups:
        sides = {next(s for s in ("right", "left") if true_index(v, s) == k) for v, k in group}
        out.append(sides.pop() if len(sides) == 1 else None)
    return out


def test_the_whole_hand_counts_not_only_the_keypoints_that_agree() -> None:
    found = detections(touching(0.06), HONEST, noise_px=2.0, seed=3)
    per_view = views_of(found)
    right0 = per_view[0][true_index(0, "right")]
    right1 = per_view[1][true_index(1, "right")]
    clean = pair_disagreement(right0, right1)
    # camera 3's detection keeps 11 of the right hand's keypoints; its fingers are elsewhere
    # (off by three outlier thresholds): the median still agrees, the other 10 rays count
    moved = right1.keypoints_px.copy()
    moved[MIXED:] += 3.0 * right1.outlier_threshold_px
    partial = camera_view(
        moved,
        SUB.cameras[1].camera_model(),
        right1.confidence,
        np.asarray(SUB.cameras[1].world_from_camera),
    )
    assert clean < 0.2
    assert pair_disagreement(right0, partial) >= clean + WHOLE_HAND_WEIGHT * 9 / 21


@pytest.mark.parametrize("seed", range(4))
def test_the_last_instants_hands_keep_overlapping_detections_in_their_groups(seed: int) -> None:
    found = detections(touching(0.02), ALL_SWAPPED, noise_px=2.0, seed=seed)
    mix_view(found)
    per_view = views_of(found)
    last = detections(touching(0.025), HONEST, noise_px=2.0, seed=100 + seed)
    priors = [
        GroupPrior(side, [last[v][true_index(v, side)].keypoints_px for v in range(3)])  # type: ignore[arg-type]
        for side in ("right", "left")
    ]
    labels = [[(d.hand, d.score) for d in dets] for dets in found]
    grouped = group_hands(per_view, priors, labels)
    assert [side for _, side in grouped] == ["right", "left"]  # each prior's group keeps its side
    groups = [group for group, _ in grouped]
    assert sides_of(groups) == ["right", "left"]
    assert all(len(g) == 3 for g in groups)


def test_tracking_keeps_touching_hands_apart_where_one_instant_cannot() -> None:
    """The left hand closes in on the right one (labels swapped in every view once they
    touch, camera 3 mixing the hands): with the last instant's groups each side keeps its own
    detections; by geometry at one instant alone some instant mixes them."""
    gaps = [0.10, 0.075, 0.05, 0.03, 0.02, 0.02]

    def run(keep_history: bool) -> list[bool]:
        tracker = HandIdentityTracker(RIG_TRACKER)
        history: dict[str, HandHistory] = {}
        kept: list[bool] = []
        for frame, gap in enumerate(gaps):
            labels = HONEST if gap > 0.04 else ALL_SWAPPED
            found = detections(touching(gap), labels, noise_px=2.0, seed=frame)
            if gap < 0.04:
                mix_view(found)
            originals = [[d.keypoints_px for d in dets] for dets in found]
            hands = assign_hands(
                SUB, found, tracker, frame / 30.0, history=history if keep_history else None
            )
            kept.append(
                set(hands) == {"right", "left"}
                and all(
                    d is not None
                    and np.array_equal(d.keypoints_px, originals[v][true_index(v, side)])
                    for side, dets in hands.items()
                    for v, d in enumerate(dets)
                )
            )
        return kept

    assert all(run(keep_history=True))
    assert not all(run(keep_history=False))


def test_rig_config_accepts_both_and_still_refuses_nonsense(tmp_path: Path) -> None:
    inputs = [str(tmp_path)] * len(SUB)
    assert MultiViewConfig(rig=SUB, inputs=inputs, hand="both").hand == "both"
    with pytest.raises(Exception, match="right, left, any or both"):
        MultiViewConfig(rig=SUB, inputs=inputs, hand="three")


def test_mediapipe_on_a_rendered_pair_from_three_rig_cameras(tmp_path: Path) -> None:
    """Real MediaPipe per view on the two-hand rig (cameras 0, 3, 6), three frames of a pair
    moving sideways: every instant publishes both hands, each side made of that hand's own
    detections (nearest to its projected keypoints) from at least two views."""
    pytest.importorskip("mediapipe")
    cv2 = pytest.importorskip("cv2")
    from vhand_live.render import Renderer
    from vhand_live.render.placement import pair_rig, place_pair
    from vhand_live.vision.multiview import MultiViewBridge

    relaxed = {"index_mcp_flex": 20.0, "middle_mcp_flex": 25.0, "thumb_cmc_abd": 20.0}
    size = (640, 480)
    rig = pair_rig(size)
    base = place_pair({s: HandPose.from_angles(relaxed, hand=s) for s in ("right", "left")})
    frames = []
    for k in range(3):
        frames.append(
            {
                s: HandPose.from_angles(
                    p.angles_deg[:1],
                    position_m=p.root_position_m[0] + (0.01 * k, 0.0, 0.0),
                    quaternion_wxyz=p.root_quaternion_wxyz[0],
                    hand=s,
                )
                for s, p in base.items()
            }
        )
    folders = [tmp_path / f"cam{c}" for c in CAMS]
    for f in folders:
        f.mkdir()
    with Renderer.offscreen(size) as renderer:
        for k, pair in enumerate(frames):
            images = renderer.render(pair, rig, cameras=CAMS)
            for c, f in zip(CAMS, folders, strict=True):
                bgr = cv2.cvtColor(np.ascontiguousarray(images[c].rgb), cv2.COLOR_RGB2BGR)
                cv2.imwrite(str(f / f"{k:03d}.png"), bgr)
    entries = [e for e in rig.rig_cameras() if e["id"] in CAMS]
    bridge = MultiViewBridge(
        MultiViewConfig(
            rig=Rig.from_entries(entries),
            inputs=[str(f) for f in folders],
            hand="both",
            publish=False,
        )
    )
    kin = kinematics_for(None)
    results = list(bridge.instants())
    assert len(results) == 3
    for r, pair in zip(results, frames, strict=True):
        assert set(r.hands) == {"right", "left"}, r.index
        for side, h in r.hands.items():
            assert sum(d is not None for d in h.detections) >= 2, (r.index, side)
            for v, d in enumerate(h.detections):
                if d is None:
                    continue
                cam = rig.by_id(CAMS[v])
                err = {
                    s: float(
                        np.linalg.norm(
                            d.keypoints_px - cam.project(kin.keypoints(p)[0])[0], axis=1
                        ).mean()
                    )
                    for s, p in pair.items()
                }
                assert min(err, key=err.__getitem__) == side, (r.index, side, v, err)
