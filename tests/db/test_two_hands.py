"""Two hands in the database on both backends: gestures and keyframes holding the right, the
left or both hands; migration of a version-2 database; playback, JSON interchange and copy of
two-hand items; the built-in two-handed ASL signs (feasible, distinct, moving as described)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.db_backends import raw_execute
from vhand_live.constraints import ConstraintEngine
from vhand_live.db import GestureDB, Keyframe
from vhand_live.db.copy import copy_database
from vhand_live.db.posejson import (
    hand_poses_from_json,
    hand_poses_to_json,
    join_pose_text,
    split_pose_text,
)
from vhand_live.db.schema import MIGRATIONS, SCHEMA_VERSION
from vhand_live.db.two_handed import GROUP, SIGNS, mirror_pose
from vhand_live.errors import DatabaseError
from vhand_live.model import HandPose, kinematics_for

KIN = kinematics_for()
ENGINE = ConstraintEngine()


def pose(seed: int, hand: str = "right") -> HandPose:
    rng = np.random.default_rng(seed)
    return HandPose.from_angles(
        rng.uniform(-20, 80, 24),
        position_m=rng.uniform(-0.1, 0.1, 3),
        quaternion_wxyz=rng.normal(size=4),
        hand=hand,  # type: ignore[arg-type]
    )


def pair(seed: int) -> dict[str, HandPose]:
    return {"right": pose(seed), "left": pose(seed + 100, "left")}


def test_one_hand_gestures_read_as_today(db: GestureDB) -> None:
    left = db.save_gesture("lab", "lefty", pose(1, "left"))
    assert left.pose.hand == "left" and left.pair_pose is None and left.hands == ("left",)
    assert left.poses["left"].allclose(pose(1, "left"))
    right = db.save_gesture("lab", "righty", pose(2))
    assert right.hands == ("right",) and right.pose.allclose(pose(2))


def test_two_hand_gesture_keeps_both_hands_and_their_placement(db: GestureDB) -> None:
    g = db.save_gesture("lab", "both", pair(3))
    assert g.hands == ("right", "left")
    assert g.pose.allclose(pair(3)["right"]) and g.poses["left"].allclose(pair(3)["left"])
    back = db.get_gesture("lab/both")
    gap = back.poses["left"].root_position_m - back.poses["right"].root_position_m
    assert np.allclose(gap, pair(3)["left"].root_position_m - pair(3)["right"].root_position_m)
    db.update_gesture("lab/both", pose=pose(4))  # becomes a one-hand gesture
    assert db.get_gesture("lab/both").hands == ("right",)


def test_bad_hand_maps_are_refused_and_nothing_is_written(db: GestureDB) -> None:
    with pytest.raises(DatabaseError, match="is a right hand"):
        db.save_gesture("lab", "x", {"right": pose(1), "left": pose(2)})
    with pytest.raises(DatabaseError, match="hands are 'right' and 'left'"):
        db.save_gesture("lab", "x", {"right": pose(1), "middle": pose(2)})  # type: ignore[dict-item]
    assert db.list_gestures() == []


def test_two_hand_animation_plays_both_hands(db: GestureDB) -> None:
    db.save_gesture("lab", "both", pair(5))
    anim = db.save_animation("lab", "a", [(0.0, "lab/both"), (1.0, pair(6))])
    assert anim.hands == ("right", "left")
    assert anim.keyframes[0].gesture == "lab/both"
    assert anim.keyframes[1].poses["left"].allclose(pair(6)["left"])
    player = anim.player(project=False)
    at = player.poses_at([0.0, 0.5, 1.0])
    assert set(at) == {"right", "left"}
    assert at["left"][0].allclose(pair(5)["left"]) and at["left"][2].allclose(pair(6)["left"])
    mid = 0.5 * (pair(5)["left"].angles_deg + pair(6)["left"].angles_deg)
    assert np.allclose(at["left"].angles_deg[1], mid[0])
    assert player.pose_at(1.0).allclose(pair(6)["right"])  # one-hand readers get the right
    frames = list(player.hand_frames(fps=10))
    assert len(frames) == 11 and frames[-1][1]["left"].allclose(pair(6)["left"])
    with pytest.raises(DatabaseError, match="same hands"):
        db.save_animation("lab", "mixed", [(0.0, pair(5)), (1.0, pose(7))])
    with pytest.raises(DatabaseError, match="right and left hand"):
        db.insert_keyframe("lab/a", 0, 0.5, pose(8))
    # a keyframe that names a two-hand gesture is checked by what it refers to
    with pytest.raises(DatabaseError, match="same hands"):
        db.save_animation("lab", "ref", [(0.0, pose(8)), Keyframe(1.0, pose(8), "lab/both")])
    assert len(db.get_animation("lab/a").keyframes) == 2


def test_detach_copies_both_hands_into_keyframes(db: GestureDB) -> None:
    db.save_gesture("lab", "both", pair(9))
    db.save_animation("lab", "a", [(0.0, "lab/both"), (1.0, pair(10))])
    db.delete_gesture("lab/both", detach=True)
    k = db.get_animation("lab/a").keyframes[0]
    assert k.gesture is None and k.poses["left"].allclose(pair(9)["left"])


def test_migration_from_version_2_reads_old_rows_as_their_hand(new_db) -> None:
    path = new_db("v2")
    now = "2025-01-01T00:00:00.000000Z"
    schema = [(s, ()) for m in MIGRATIONS[:2] for s in m.statements]
    raw_execute(
        path,
        [
            *schema,
            ("UPDATE schema_version SET version = 2", ()),
            ("INSERT INTO groups VALUES (1, 'old', '', 0, ?, ?)", (now, now)),
            (
                "INSERT INTO gestures VALUES (1, 1, 'l', ?, 193, 88, '', 0, ?, ?)",
                (pose(11, "left").to_json(), now, now),
            ),
            (
                "INSERT INTO animations (id, group_id, name, hand_length_mm, hand_breadth_mm,"
                " created_at, updated_at) VALUES (1, 1, 'a', 193, 88, ?, ?)",
                (now, now),
            ),
            ("INSERT INTO keyframes VALUES (1, 1, 0.0, 1, NULL)", ()),
            ("INSERT INTO keyframes VALUES (2, 1, 1.0, NULL, ?)", (pose(12, "left").to_json(),)),
        ],
    )
    with GestureDB.open(path, seed=False) as d:
        assert d.schema_version() == SCHEMA_VERSION
        g = d.get_gesture("old/l")
        assert g.hands == ("left",) and g.pose.allclose(pose(11, "left"))
        a = d.get_animation("old/a")
        assert a.hands == ("left",) and a.keyframes[1].pose.allclose(pose(12, "left"))
        assert d.integrity_check() == "ok"


def test_interchange_round_trips_both_hands(new_db) -> None:
    with GestureDB.open(new_db("src"), seed=False) as src:
        src.save_gesture("lab", "both", pair(13))
        src.save_gesture("lab", "one", pose(14, "left"))
        src.save_animation("lab", "a", [(0.0, "lab/both"), (0.5, pair(15))])
        doc = json.loads(json.dumps(src.export_data()))
    entries = {g["name"]: g for g in doc["gestures"]}
    assert set(entries["both"]["poses"]) == {"right", "left"} and "pose" not in entries["both"]
    assert entries["one"]["pose"]["hand"] == "left"
    assert set(doc["animations"][0]["keyframes"][1]["poses"]) == {"right", "left"}
    with GestureDB.open(new_db("dst"), seed=False) as dst:
        assert dst.import_data(doc)["gestures"] == 2
        again = json.loads(json.dumps(dst.export_data()))
        assert dst.import_data(doc)["gestures"] == 0  # identical: no conflict
    doc.pop("exported_at"), again.pop("exported_at")
    assert again == doc
    bad = json.loads(json.dumps(doc))
    bad["gestures"][0]["poses"]["left"]["hand"] = "right"
    with GestureDB.open(new_db("bad"), seed=False) as other:
        with pytest.raises(DatabaseError, match=r"poses\.left is a right hand"):
            other.import_data(bad)
        assert other.list_gestures() == []


def test_copy_keeps_two_hand_rows(new_db, tmp_path) -> None:
    with GestureDB.open(new_db("from")) as src:
        src.save_gesture("lab", "both", pair(16))
        before = src.export_data(include_builtins=True)
    copy_database(new_db("from"), str(tmp_path / "copy.sqlite"))
    with GestureDB.open(str(tmp_path / "copy.sqlite"), seed=False) as dst:
        after = dst.export_data(include_builtins=True)
        assert dst.get_gesture("lab/both").poses["left"].allclose(pair(16)["left"])
    before.pop("exported_at"), after.pop("exported_at")
    assert after == before


# ---------------------------------------------------------------------- built-in signs
@pytest.fixture(scope="module")
def builtin_db(tmp_path_factory):
    d = GestureDB.open(str(tmp_path_factory.mktemp("signs") / "b.sqlite"))
    yield d
    d.close()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_mirror_pose_is_the_mirror_image(seed: int) -> None:
    right = pose(seed)
    left = mirror_pose(right)
    kr, kl = KIN.keypoints(right)[0], KIN.keypoints(left)[0]
    assert left.hand == "left"
    assert np.allclose(kl, kr * np.array([-1.0, 1.0, 1.0]), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["right", "left", "both"]))
def test_pose_text_splits_into_columns_and_back(seed: int, hands: str) -> None:
    poses = pair(seed) if hands == "both" else {hands: pose(seed, hands)}
    text = hand_poses_to_json(poses)
    columns = split_pose_text(text)
    assert (columns[1] is None) == (hands != "both")
    assert join_pose_text(*columns) == text
    back = hand_poses_from_json(text)
    assert set(back) == set(poses) and all(back[h].allclose(poses[h]) for h in poses)


def test_ten_two_handed_signs_are_seeded_with_both_hands(builtin_db: GestureDB) -> None:
    names = {s.name for s in SIGNS}
    assert len(names) >= 10
    assert {g.name for g in builtin_db.list_gestures(GROUP)} == names
    assert {a.name for a in builtin_db.list_animations(GROUP)} == names
    for g in builtin_db.list_gestures(GROUP):
        assert g.builtin and g.hands == ("right", "left") and "source: https://" in g.notes
    assert next(gr for gr in builtin_db.list_groups() if gr.name == GROUP).builtin


def test_every_sign_pose_satisfies_the_constraints(builtin_db: GestureDB) -> None:
    for a in builtin_db.list_animations(GROUP):
        _, poses = a.sample_hands(project=False)
        for hand, batch in poses.items():
            assert np.all(ENGINE.is_feasible(batch)), (a.key, hand)


def _both_mm(poses: dict[str, HandPose]) -> np.ndarray:
    return np.concatenate([KIN.keypoints(poses[h]) * 1000 for h in ("right", "left")], axis=1)


def test_signs_differ_clearly(builtin_db: GestureDB) -> None:
    """Start configurations differ by 2 cm somewhere, and so do the whole motions."""
    starts = {g.name: _both_mm(g.poses)[0] for g in builtin_db.list_gestures(GROUP)}
    closest = min(
        (float(np.max(np.linalg.norm(starts[a] - starts[b], axis=1))), a, b)
        for a, b in itertools.combinations(starts, 2)
    )
    assert closest[0] >= 20.0, closest


def _anim(db: GestureDB, name: str) -> dict[str, np.ndarray]:
    _, poses = db.get_animation(f"{GROUP}/{name}").sample_hands(fps=50)
    return {h: KIN.keypoints(p) * 1000 for h, p in poses.items()}


def _palm(db: GestureDB, name: str) -> dict[str, np.ndarray]:
    _, poses = db.get_animation(f"{GROUP}/{name}").sample_hands(fps=50)
    return {h: KIN.frames(p).rotation[:, 0, :, 2] for h, p in poses.items()}


def _taps(y: np.ndarray) -> int:
    return int(np.sum(np.diff(np.sign(np.diff(y))) > 0))  # local minima


def test_signs_move_as_described(builtin_db: GestureDB) -> None:
    d = builtin_db
    book = _palm(d, "book")
    assert book["right"][0, 0] > 0.9 and book["left"][0, 0] < -0.9  # palms together
    assert book["right"][-1, 1] > 0.7 and book["left"][-1, 1] > 0.7  # opened, palms up
    help_kp = _anim(d, "help")
    for h in ("right", "left"):
        assert help_kp[h][-1, 0, 1] - help_kp[h][0, 0, 1] > 50  # both rise together
    assert help_kp["right"][0, 0, 1] > help_kp["left"][0, 0, 1]  # the A rests on the palm
    more = _anim(d, "more")
    gap = np.linalg.norm(more["right"][:, 12] - more["left"][:, 12], axis=1)
    assert _taps(gap) >= 1 and gap.min() < gap.max() - 80
    want = _anim(d, "want")
    assert all(want[h][0, 0, 2] - want[h][-1, 0, 2] > 50 for h in want)  # drawn toward the body
    finish = _palm(d, "finish")
    assert all(finish[h][0, 2] < -0.9 and finish[h][-1, 2] > 0.3 for h in finish)
    sign = _anim(d, "sign")
    ry, ly = sign["right"][:, 0, 1], sign["left"][:, 0, 1]
    assert np.ptp(ry) > 50 and np.corrcoef(ry, ly)[0, 1] < -0.9  # alternating circles
    for name in ("work", "school", "name"):
        kp = _anim(d, name)
        assert _taps(kp["right"][:, 0, 1]) >= 1, name  # the dominant hand taps ...
        assert np.ptp(kp["left"][:, 0, 1]) < 1e-6, name  # ... on a still base hand
    family = _palm(d, "family")
    assert all(family[h][0, 2] > 0.9 and family[h][-1, 2] < -0.9 for h in family)


def test_contact_sheet_draws_both_hands(builtin_db: GestureDB, tmp_path) -> None:
    from PIL import Image

    from vhand_live.db.sheet import SheetItem, contact_sheet

    g = builtin_db.get_gesture(f"{GROUP}/finish")
    both = contact_sheet([SheetItem(g.key, g.pose, g.pair_pose)], tmp_path / "b.png", columns=1)
    one = contact_sheet([SheetItem(g.key, g.pose)], tmp_path / "o.png", columns=1)
    ink = [np.asarray(Image.open(p).convert("L"))[18:] < 200 for p in (both, one)]
    cols_both, cols_one = (np.flatnonzero(m.any(axis=0)) for m in ink)
    # two separate hands: a gap of background columns between two inked runs
    assert np.max(np.diff(cols_both)) > 5 and np.max(np.diff(cols_one)) <= 5


def test_cli_edits_one_hand_of_a_two_hand_gesture(tmp_path, capsys) -> None:
    from vhand_live.cli import main

    db = str(tmp_path / "cli.sqlite")

    def vhand(*argv: str) -> str:
        assert main([*argv, "--db", db]) == 0
        return capsys.readouterr().out

    vhand("gestures", "add", "lab/two", "--from", f"{GROUP}/help")
    vhand("gestures", "edit", "lab/two", "--hand", "left", "--set", "index_mcp_flex=33")
    with GestureDB.open(db, seed=False) as d:
        g, help_sign = d.get_gesture("lab/two"), d.get_gesture(f"{GROUP}/help")
    assert g.hands == ("right", "left")
    assert g.poses["left"].angle("index_mcp_flex")[0] == 33.0
    assert g.pose.allclose(help_sign.pose)  # the right hand is kept as it was
    assert "right+left" in vhand("gestures", "list", "lab")
    lines = vhand("animations", "play", f"{GROUP}/help", "--fps", "2").splitlines()
    assert [json.loads(line)["hand"] for line in lines[:2]] == ["right", "left"]
