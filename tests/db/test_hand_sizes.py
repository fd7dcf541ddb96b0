"""Each hand's own size in the database, on both backends (a real SQLite file, a real PostgreSQL
server): migration 4 of a version-3 database built here with the old DDL, round trips of
gestures, animations, takes and the JSON document, and exports that build each hand's skeleton
at its own size."""

from __future__ import annotations

import base64
import json
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bvh import Bvh

from tests.db.test_export import bvh_world_positions_m, khronos_validate
from tests.db_backends import raw_execute
from vhand_live.db import GestureDB
from vhand_live.db.bvh import write_bvh
from vhand_live.db.gltf import write_gltf
from vhand_live.db.posejson import hand_poses_to_json, split_pose_text
from vhand_live.db.schema import MIGRATIONS, SCHEMA_VERSION
from vhand_live.errors import DatabaseError
from vhand_live.model import KEYPOINT_NAMES, HandPose, HandSize, kinematics_for
from vhand_live.model.skeleton import HAND_SIZE_PRESETS

BIG = HAND_SIZE_PRESETS["male-p95"]
SMALL = HAND_SIZE_PRESETS["female-p5"]
OLD = HandSize(187.0, 84.0)  # the one size rows stored before migration 4
NOW = "2026-01-01T00:00:00.000000Z"


def pose(seed: int, hand: str = "right") -> HandPose:
    rng = np.random.default_rng(seed)
    return HandPose.from_angles(
        rng.uniform(0, 40, 24),
        position_m=rng.uniform(-0.1, 0.1, 3),
        hand=hand,  # type: ignore[arg-type]
    )


def pair(seed: int) -> dict[str, HandPose]:
    return {"right": pose(seed), "left": pose(seed + 100, "left")}


def raw_rows(target: str, sql: str) -> list[tuple[Any, ...]]:
    """Rows of ``sql`` read through the engine's own driver, bypassing vhand-live."""
    if "://" not in target:
        conn = sqlite3.connect(target)
        try:
            return conn.execute(sql).fetchall()
        finally:
            conn.close()
    import psycopg

    with psycopg.connect(target) as pg:
        return [tuple(r) for r in pg.execute(sql).fetchall()]


def _version_3_database(target: str) -> None:
    """A database as vhand-live wrote it before hands had their own sizes: the DDL of
    migrations 1-3, and rows of one hand and of two (inline and by reference)."""
    right, left = pose(1), pose(2, "left")
    both_pose, both_pair = split_pose_text(hand_poses_to_json({"right": right, "left": left}))
    key_pose, key_pair = split_pose_text(hand_poses_to_json(pair(3)))
    size = (OLD.length_mm, OLD.breadth_mm)
    raw_execute(
        target,
        [
            *((s, ()) for m in MIGRATIONS[:3] for s in m.statements),
            ("UPDATE schema_version SET version = 3", ()),
            ("INSERT INTO groups VALUES (1, 'old', '', 0, ?, ?)", (NOW, NOW)),
            (
                "INSERT INTO gestures (id, group_id, name, pose_json, pair_pose_json,"
                " hand_length_mm, hand_breadth_mm, created_at, updated_at)"
                " VALUES (1, 1, 'one', ?, NULL, ?, ?, ?, ?)",
                (right.to_json(), *size, NOW, NOW),
            ),
            (
                "INSERT INTO gestures (id, group_id, name, pose_json, pair_pose_json,"
                " hand_length_mm, hand_breadth_mm, created_at, updated_at)"
                " VALUES (2, 1, 'both', ?, ?, ?, ?, ?, ?)",
                (both_pose, both_pair, *size, NOW, NOW),
            ),
            *(
                (
                    "INSERT INTO animations (id, group_id, name, hand_length_mm,"
                    " hand_breadth_mm, created_at, updated_at) VALUES (?, 1, ?, ?, ?, ?, ?)",
                    (aid, name, *size, NOW, NOW),
                )
                for aid, name in ((1, "by-ref"), (2, "inline"), (3, "one-hand"))
            ),
            ("INSERT INTO keyframes VALUES (1, 1, 0.0, 2, NULL, NULL)", ()),
            ("INSERT INTO keyframes VALUES (2, 1, 1.0, NULL, ?, ?)", (key_pose, key_pair)),
            ("INSERT INTO keyframes VALUES (3, 2, 0.0, NULL, ?, ?)", (key_pose, key_pair)),
            ("INSERT INTO keyframes VALUES (4, 3, 0.0, 1, NULL, NULL)", ()),
        ],
    )


def test_migration_4_gives_both_hands_of_old_two_hand_rows_the_old_size(new_db) -> None:
    target = new_db("v3")
    _version_3_database(target)
    with GestureDB.open(target, seed=False) as d:
        assert d.schema_version() == SCHEMA_VERSION == 4
        both = d.get_gesture("old/both")
        assert both.hands == ("right", "left") and both.hand_sizes == {"right": OLD, "left": OLD}
        assert both.poses["left"].allclose(pose(2, "left"))
        assert d.get_gesture("old/one").hand_sizes == {"right": OLD}
        for name in ("by-ref", "inline"):
            a = d.get_animation(f"old/{name}")
            assert a.hands == ("right", "left") and a.hand_sizes == {"right": OLD, "left": OLD}
        assert d.get_animation("old/one-hand").hand_sizes == {"right": OLD}
        assert d.integrity_check() == "ok"
    # in the columns: filled for every two-hand row, NULL for the one-hand ones
    sizes = "pair_hand_length_mm, pair_hand_breadth_mm"
    assert raw_rows(target, f"SELECT name, {sizes} FROM gestures ORDER BY id") == [
        ("one", None, None),
        ("both", OLD.length_mm, OLD.breadth_mm),
    ]
    animations = raw_rows(target, f"SELECT name, {sizes} FROM animations ORDER BY id")
    assert animations == [
        ("by-ref", OLD.length_mm, OLD.breadth_mm),
        ("inline", OLD.length_mm, OLD.breadth_mm),
        ("one-hand", None, None),
    ]
    # opening again runs no migration twice: same version, same rows
    with GestureDB.open(target, seed=False) as d:
        assert d.schema_version() == 4
        assert d.get_gesture("old/both").hand_sizes == {"right": OLD, "left": OLD}
    assert raw_rows(target, f"SELECT name, {sizes} FROM animations ORDER BY id") == animations
    assert raw_rows(target, "SELECT version FROM schema_version") == [(4,)]


def test_two_hand_gesture_keeps_each_hands_size_through_edits(db: GestureDB) -> None:
    g = db.save_gesture("lab", "both", pair(4), hand_size={"right": BIG, "left": SMALL})
    assert g.hand_sizes == {"right": BIG, "left": SMALL}
    assert g.hand_size == BIG and g.pair_hand_size == SMALL  # a one-hand reader: the right
    # a pose edit keeps each hand's size; a hand new to the gesture takes the row's size
    assert db.update_gesture("lab/both", pose=pair(5)).hand_sizes == {"right": BIG, "left": SMALL}
    assert db.update_gesture("lab/both", pose=pose(6, "left")).hand_sizes == {"left": SMALL}
    assert db.update_gesture("lab/both", pose=pair(7)).hand_sizes == {"right": SMALL, "left": SMALL}
    # one size for both hands still works, and so does a size map for a one-hand gesture
    assert db.update_gesture("lab/both", hand_size=OLD).hand_sizes == {"right": OLD, "left": OLD}
    one = db.save_gesture("lab", "one", pose(8, "left"), hand_size={"left": SMALL})
    assert one.hand_sizes == {"left": SMALL} and one.pair_hand_size is None


def test_size_maps_that_do_not_match_the_hands_are_refused_and_nothing_is_written(
    db: GestureDB,
) -> None:
    with pytest.raises(DatabaseError, match="holds the right hand"):
        db.save_gesture("lab", "x", pose(9), hand_size={"right": BIG, "left": SMALL})
    with pytest.raises(DatabaseError, match="holds the right and left hand"):
        db.save_gesture("lab", "x", pair(9), hand_size={"right": BIG})
    with pytest.raises(DatabaseError, match="holds the right and left hand"):
        db.save_animation("lab", "a", [(0.0, pair(9))], hand_size={"left": SMALL})
    assert db.list_gestures() == [] and db.list_animations() == []
    db.save_gesture("lab", "both", pair(9))
    with pytest.raises(DatabaseError, match="holds the right and left hand"):
        db.update_gesture("lab/both", hand_size={"left": SMALL})
    assert db.get_gesture("lab/both").hand_sizes == {
        "right": HAND_SIZE_PRESETS["male-p50"],
        "left": HAND_SIZE_PRESETS["male-p50"],
    }


def test_two_hand_take_and_animation_keep_each_hands_size(db: GestureDB) -> None:
    times = np.linspace(0.0, 1.0, 11)
    batches = {
        hand: HandPose.concatenate(pair(10 + i)[hand] for i in range(11)) for hand in pair(0)
    }
    take = db.save_take("lab", "t", times, batches, hand_size={"right": BIG, "left": SMALL})
    assert take.kind == "take" and take.hand_sizes == {"right": BIG, "left": SMALL}
    anim = db.save_animation(
        "lab", "a", [(0.0, pair(20)), (1.0, pair(21))], hand_size={"right": SMALL, "left": BIG}
    )
    assert db.get_animation(anim.key).hand_sizes == {"right": SMALL, "left": BIG}
    assert db.get_animation("lab/t").hand_sizes == {"right": BIG, "left": SMALL}


def test_the_json_document_carries_each_hands_size_and_old_documents_import(new_db) -> None:
    with GestureDB.open(new_db("src"), seed=False) as src:
        src.save_gesture("lab", "both", pair(30), hand_size={"right": BIG, "left": SMALL})
        src.save_gesture("lab", "one", pose(31), hand_size=SMALL)
        src.save_animation("lab", "a", [(0.0, "lab/both")], hand_size={"right": BIG, "left": SMALL})
        doc = json.loads(json.dumps(src.export_data()))
    entries = {g["name"]: g for g in doc["gestures"]}
    # the right hand's size stays hand_size (what a one-hand reader takes), both in hand_sizes
    assert entries["both"]["hand_size"] == {"length_mm": BIG.length_mm, "breadth_mm": 96.0}
    assert entries["both"]["hand_sizes"]["left"] == {"length_mm": 165.0, "breadth_mm": 72.0}
    assert "hand_sizes" not in entries["one"]  # one hand: today's layout
    assert doc["animations"][0]["hand_sizes"]["left"]["length_mm"] == SMALL.length_mm
    with GestureDB.open(new_db("dst"), seed=False) as dst:
        assert dst.import_data(doc)["gestures"] == 2
        assert dst.get_gesture("lab/both").hand_sizes == {"right": BIG, "left": SMALL}
        assert dst.get_animation("lab/a").hand_sizes == {"right": BIG, "left": SMALL}
        assert dst.import_data(doc)["unchanged"] == 3  # identical sizes: no conflict
        # another left size is other content
        changed = json.loads(json.dumps(doc))
        changed["gestures"][0]["hand_sizes"]["left"] = {"length_mm": 170.0, "breadth_mm": 75.0}
        with pytest.raises(DatabaseError, match="already exist with other content"):
            dst.import_data(changed)
    # a document from before hands had their own sizes: both hands get its hand_size
    for entry in (*doc["gestures"], *doc["animations"]):
        entry.pop("hand_sizes", None)
    with GestureDB.open(new_db("older"), seed=False) as older:
        older.import_data(doc)
        assert older.get_gesture("lab/both").hand_sizes == {"right": BIG, "left": BIG}
        assert older.get_animation("lab/a").hand_sizes == {"right": BIG, "left": BIG}


def test_a_document_giving_one_hand_each_hands_size_is_refused_in_its_own_terms(
    new_db,
) -> None:
    """``hand_sizes`` on a one-hand gesture, a one-hand animation of inline poses, or an
    animation starting on a one-hand gesture (stored or in the document) is refused with a
    message naming the document's item and field, and the import stores nothing."""
    with GestureDB.open(new_db("src"), seed=False) as src:
        src.save_gesture("lab", "one", pose(70), hand_size=SMALL)
        src.save_gesture("lab", "both", pair(71), hand_size={"right": BIG, "left": SMALL})
        src.save_animation("lab", "inline", [(0.0, pose(72)), (0.5, pose(73))])
        src.save_animation("lab", "of-one", [(0.0, "lab/one")])
        doc = json.loads(json.dumps(src.export_data()))
    per_hand = next(g for g in doc["gestures"] if g["name"] == "both")["hand_sizes"]
    gestures = {g["name"]: i for i, g in enumerate(doc["gestures"])}
    animations = {a["name"]: i for i, a in enumerate(doc["animations"])}
    cases = [
        ("gestures", gestures["one"]),
        ("animations", animations["inline"]),
        ("animations", animations["of-one"]),
    ]
    with GestureDB.open(new_db("dst"), seed=False) as dst:
        for part, index in cases:
            bad = json.loads(json.dumps(doc))
            bad[part][index]["hand_sizes"] = per_hand
            with pytest.raises(DatabaseError) as refused:
                dst.import_data(bad)
            assert str(refused.value) == (
                f"{part}[{index}].hand_sizes: only a two-hand item has hand_sizes"
            )
            assert dst.list_gestures() == [] and dst.list_animations() == []
        # an animation starting on a one-hand gesture already stored is refused alike
        dst.import_data({**doc, "animations": []})
        bad = json.loads(json.dumps(doc))
        bad["animations"][animations["of-one"]]["hand_sizes"] = per_hand
        with pytest.raises(DatabaseError, match=r"only a two-hand item has hand_sizes"):
            dst.import_data({**bad, "gestures": []})
        assert dst.list_animations() == []


def test_bvh_export_builds_each_hand_at_its_own_size(tmp_path: Path, db: GestureDB) -> None:
    """Each root of the two-root file, read as a file of its own by the ``bvh`` package, puts
    the joints where the model of that hand's size does (and not where the other size would)."""
    anim = db.save_animation(
        "lab", "a", [(0.0, pair(40)), (0.5, pair(41))], hand_size={"right": BIG, "left": SMALL}
    )
    text = write_bvh(anim, tmp_path / "a.bvh", fps=10).read_text()
    head, motion = text.split("MOTION\n")
    left_at = head.index("ROOT left_forearm")
    blocks = {"right": head[len("HIERARCHY\n") : left_at], "left": head[left_at:]}
    header, rows = motion.splitlines()[:2], motion.splitlines()[2:]
    width = len(rows[0].split()) // 2
    _, poses = anim.sample_hands(10)
    for side, (hand, own, other) in enumerate((("right", BIG, SMALL), ("left", SMALL, BIG))):
        cols = [" ".join(r.split()[side * width : (side + 1) * width]) for r in rows]
        mocap = Bvh("HIERARCHY\n" + blocks[hand] + "MOTION\n" + "\n".join(header + cols) + "\n")
        at = bvh_world_positions_m(mocap, 0)
        tip = KEYPOINT_NAMES.index("middle_dip")
        want = kinematics_for(own).keypoints(poses[hand][0])[0][tip]
        wrong = kinematics_for(other).keypoints(poses[hand][0])[0][tip]
        assert np.allclose(at[f"{hand}_middle_dip"], want, atol=1e-6)
        assert not np.allclose(at[f"{hand}_middle_dip"], wrong, atol=1e-3)


def _position_extents(path: Path) -> list[float]:
    """Each mesh's length along y (the fingers' direction) in a ``.gltf`` with an embedded
    buffer, from its POSITION accessor's bounds."""
    doc = json.loads(path.read_text())
    assert base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])  # the data is there
    out = []
    for mesh in doc["meshes"]:
        acc = doc["accessors"][mesh["primitives"][0]["attributes"]["POSITION"]]
        out.append(acc["max"][1] - acc["min"][1])
    return out


def test_gltf_export_skins_each_hand_at_its_own_size(tmp_path: Path, db: GestureDB) -> None:
    frames = [(0.0, pair(50)), (0.5, pair(51))]
    sized = db.save_animation("lab", "sized", frames, hand_size={"right": BIG, "left": SMALL})
    same = db.save_animation("lab", "same", frames, hand_size=BIG)
    right, left = _position_extents(write_gltf(sized, tmp_path / "sized.gltf", fps=10))
    right_same, left_same = _position_extents(write_gltf(same, tmp_path / "same.gltf", fps=10))
    assert right == pytest.approx(right_same, rel=1e-6)
    assert left == pytest.approx(left_same * SMALL.length_mm / BIG.length_mm, rel=0.02)
    report = khronos_validate(write_gltf(sized, tmp_path / "sized.glb", fps=10))
    assert report["info"]["hasSkins"]


def test_copy_carries_each_hands_size_to_the_other_engine(tmp_path: Path, new_db) -> None:
    """``vhand db copy`` of a SQLite file into this backend's database keeps both sizes."""
    from vhand_live.db.copy import copy_database

    source = str(tmp_path / "source.sqlite")
    with GestureDB.open(source, seed=False) as src:
        src.save_gesture("lab", "both", pair(60), hand_size={"right": BIG, "left": SMALL})
        src.save_animation("lab", "a", [(0.0, "lab/both")], hand_size={"right": SMALL, "left": BIG})
    copy_database(source, new_db("copy"))
    with GestureDB.open(new_db("copy"), seed=False) as dst:
        assert dst.get_gesture("lab/both").hand_sizes == {"right": BIG, "left": SMALL}
        assert dst.get_animation("lab/a").hand_sizes == {"right": SMALL, "left": BIG}
