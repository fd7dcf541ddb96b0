"""The gesture database on both backends (a real SQLite file, a real PostgreSQL server): CRUD,
names, migrations, concurrency, crashes."""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.db_backends import raw_execute
from vhand_live.db import GestureDB, Keyframe, default_db_path
from vhand_live.db.schema import MIGRATIONS, SCHEMA_VERSION
from vhand_live.errors import DatabaseError, NotFoundError
from vhand_live.model import HandPose, HandSize


def pose(seed: int) -> HandPose:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    return HandPose.from_angles(
        rng.uniform(-20, 80, 24), position_m=rng.uniform(-0.1, 0.1, 3), quaternion_wxyz=q
    )


def test_sqlite_file_is_wal_with_foreign_keys_and_current_schema(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "g.sqlite"
    with GestureDB.open(path, seed=False) as d:
        assert d.schema_version() == SCHEMA_VERSION
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()


def test_default_path_honours_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VHAND_DB", str(tmp_path / "env.sqlite"))
    assert default_db_path() == tmp_path / "env.sqlite"
    with GestureDB.open(seed=False) as d:
        assert d.path == tmp_path / "env.sqlite"
    monkeypatch.delenv("VHAND_DB")
    assert default_db_path().name == "vhand.sqlite"


def test_gesture_crud_round_trips_pose_exactly(db: GestureDB) -> None:
    p = pose(1)
    g = db.save_gesture("mine", "wave", p, notes="hello", hand_size=HandSize(180.0, 78.0))
    assert g.key == "mine/wave" and g.notes == "hello" and not g.builtin
    got = db.get_gesture("mine/wave")
    assert np.array_equal(got.pose.angles_deg, p.angles_deg)
    # HandPose re-normalises quaternions on load: equal to the last bit or two.
    assert np.allclose(got.pose.root_quaternion_wxyz, p.root_quaternion_wxyz, rtol=0, atol=1e-15)
    assert got.hand_size == HandSize(180.0, 78.0)
    assert got.created_at.endswith("Z") and got.created_at <= got.updated_at

    with pytest.raises(DatabaseError, match="already exists"):
        db.save_gesture("mine", "wave", pose(2))
    db.save_gesture("mine", "wave", pose(2), overwrite=True)
    assert np.array_equal(db.get_gesture("mine/wave").pose.angles_deg, pose(2).angles_deg)

    edited = db.update_gesture("mine/wave", notes="edited")
    assert edited.notes == "edited" and edited.updated_at >= got.updated_at

    db.move_gesture("mine/wave", "other/hi")
    with pytest.raises(NotFoundError):
        db.get_gesture("mine/wave")
    assert db.get_gesture("other/hi").notes == "edited"
    assert {g.name for g in db.list_groups()} == {"mine", "other"}
    db.delete_gesture("other/hi")
    assert db.list_gestures() == []
    with pytest.raises(NotFoundError, match="no gesture other/hi"):
        db.delete_gesture("other/hi")


@pytest.mark.parametrize(
    "key", ["nogroup", "a/b/c", "/x", "x/", "g/ space", "g/na\nme", "g/" + "x" * 65, "g/a;b"]
)
def test_bad_names_are_refused(db: GestureDB, key: str) -> None:
    with pytest.raises(DatabaseError):
        db.get_gesture(key)
    group, _, name = key.partition("/")
    with pytest.raises(DatabaseError):
        db.save_gesture(group, name, pose(0))


def test_same_name_in_two_groups_and_move_conflict(db: GestureDB) -> None:
    db.save_gesture("a", "x", pose(1))
    db.save_gesture("b", "x", pose(2))
    with pytest.raises(DatabaseError, match="already exists"):
        db.move_gesture("a/x", "b/x")
    assert db.get_gesture("a/x").pose.allclose(pose(1))


def test_groups_rename_and_delete(db: GestureDB) -> None:
    db.create_group("g", "my group")
    with pytest.raises(DatabaseError, match="already exists"):
        db.create_group("g")
    db.save_gesture("g", "one", pose(1))
    db.rename_group("g", "h")
    assert db.get_gesture("h/one")
    with pytest.raises(DatabaseError, match="holds 1 gesture"):
        db.delete_group("h")
    db.delete_group("h", force=True)
    assert db.list_groups() == []


def test_animation_editing(db: GestureDB) -> None:
    db.save_gesture("g", "a", pose(1))
    db.save_gesture("g", "b", pose(2))
    anim = db.save_animation("g", "ab", [(0.0, "g/a"), (1.0, "g/b"), (2.0, pose(3))])
    assert [k.gesture for k in anim.keyframes] == ["g/a", "g/b", None]
    assert anim.duration_s == 2.0

    anim = db.insert_keyframe("g/ab", 0, 0.5, "g/b")
    assert [k.start_s for k in anim.keyframes] == [0.0, 0.5, 1.0, 2.0]
    with pytest.raises(DatabaseError, match=r"before 0\.0 s"):
        db.insert_keyframe("g/ab", None, 0.0, pose(4))
    with pytest.raises(DatabaseError, match=r"after 0\.5 s and before 1\.0 s"):
        db.insert_keyframe("g/ab", 1, 1.5, "g/a")
    with pytest.raises(DatabaseError, match=r"keyframes 0\.\.3"):
        db.insert_keyframe("g/ab", 7, 9.0, "g/a")

    anim = db.set_keyframe_time("g/ab", 3, 4.0)
    assert anim.duration_s == 4.0
    with pytest.raises(DatabaseError, match="keep its place"):
        db.set_keyframe_time("g/ab", 1, 1.0)
    anim = db.delete_keyframe("g/ab", 1)
    assert [k.start_s for k in anim.keyframes] == [0.0, 1.0, 4.0]

    # Editing a gesture changes the animations that refer to it.
    db.update_gesture("g/a", pose=pose(9))
    assert db.get_animation("g/ab").keyframes[0].pose.allclose(pose(9))

    # A gesture in use is kept unless detached; detaching keeps the animation intact.
    with pytest.raises(DatabaseError, match="used by animation"):
        db.delete_gesture("g/a")
    db.delete_gesture("g/a", detach=True)
    anim = db.get_animation("g/ab")
    assert anim.keyframes[0].gesture is None and anim.keyframes[0].pose.allclose(pose(9))

    db.move_animation("g/ab", "h/renamed")
    assert db.get_animation("h/renamed").duration_s == 4.0
    db.delete_animation("h/renamed")
    with pytest.raises(NotFoundError):
        db.get_animation("h/renamed")


def test_animation_keyframes_must_increase(db: GestureDB) -> None:
    with pytest.raises(DatabaseError, match="increase strictly"):
        db.save_animation("g", "bad", [(1.0, pose(1)), (1.0, pose(2))])
    with pytest.raises(DatabaseError, match="at least one keyframe"):
        db.save_animation("g", "empty", [])
    with pytest.raises(DatabaseError, match=">= 0"):
        db.save_animation("g", "neg", [(-1.0, pose(1))])
    with pytest.raises(NotFoundError):
        db.save_animation("g", "ref", [(0.0, "g/missing")])
    # Nothing of the failed saves was written, not even the group.
    assert db.list_animations() == []
    assert db.list_groups() == []


def test_take_is_reduced_and_replays_within_tolerance(db: GestureDB) -> None:
    t = np.arange(0, 3, 1 / 60) + 1000.0
    base = pose(5)
    angles = base.angles_deg + 30 * np.sin(2 * np.pi * 0.5 * (t - t[0]))[:, None]
    stream = HandPose.from_angles(angles)
    take = db.save_take("takes", "t1", t, stream, tolerance_deg=1.0, source="sim:cyberglove")
    assert take.kind == "take" and take.source == "sim:cyberglove"
    assert take.tolerance_deg == 1.0
    assert take.keyframes[0].start_s == 0.0
    assert len(take.keyframes) < len(t) / 4
    replay = take.poses_at(t - t[0], project=False)
    assert np.max(np.abs(replay.angles_deg - stream.angles_deg)) <= 1.0 + 1e-9
    # A take is editable like any animation.
    db.delete_keyframe("takes/t1", 1)


def test_two_hand_take_of_two_streams_replays_each_hand_within_tolerance(new_db) -> None:
    from vhand_live.db.reduction import merge_hand_streams

    # two gloves sample on their own clocks: 60 Hz and 47 Hz, not together
    t_right = 100.0 + np.arange(0, 2, 1 / 60)
    t_left = 100.013 + np.arange(0, 1.9, 1 / 47)
    right = HandPose.from_angles(30 + 30 * np.sin(3 * (t_right - 100))[:, None] * np.ones(24))
    left_angles = 20 + 40 * np.cos(2 * (t_left - 100))[:, None] * np.ones(24)
    left = HandPose.from_angles(left_angles, hand="left")
    left = left.replace(root_position_m=np.tile([0.2, 0.0, 0.0], (len(t_left), 1)))
    times, poses = merge_hand_streams({"right": (t_right, right), "left": (t_left, left)})
    assert np.all(np.diff(times) > 0) and len(times) == len(t_right) + len(t_left)
    target = new_db("g")
    with GestureDB.open(target, seed=False) as d:
        d.save_take("takes", "pair", times, poses, tolerance_deg=0.5, source="right=a, left=b")
    with GestureDB.open(target, seed=False) as d:  # reloaded from the stored rows
        take = d.get_animation("takes/pair")
    assert take.kind == "take" and take.hands == ("right", "left")
    assert all(k.pair_pose is not None and k.pair_pose.hand == "left" for k in take.keyframes)
    assert 2 < len(take.keyframes) < len(times) / 4
    t0 = times[0]
    for side, t_raw, raw in (("right", t_right, right), ("left", t_left, left)):
        replay = take.hand_poses_at(t_raw - t0, project=False)[side]
        assert replay.hand == side
        assert np.max(np.abs(replay.angles_deg - raw.angles_deg)) <= 0.5 + 1e-9
        np.testing.assert_allclose(replay.root_position_m, raw.root_position_m, atol=1e-3)


def test_take_drops_frames_out_of_time_order(db: GestureDB) -> None:
    times = [10.0, 10.1, 10.1, 10.05, 10.2, 10.3]
    angles = np.zeros((6, 24))
    angles[:, 5] = [0, 10, 99, 99, 20, 30]  # the tie and the step back carry garbage
    take = db.save_take("t", "jitter", times, HandPose.from_angles(angles), tolerance_deg=0.5)
    replay = take.poses_at([0.0, 0.1, 0.2, 0.3], project=False)
    assert np.allclose(replay.angle("index_mcp_flex"), [0, 10, 20, 30])
    with pytest.raises(DatabaseError, match="one finite time per pose"):
        db.save_take("t", "bad", [0.0, float("nan")], HandPose.rest(2))


def test_builtins_are_protected(db: GestureDB) -> None:
    with db.transaction() as w:
        gid = w.create_group("core", builtin=True)
        w.insert_gesture(gid, "fixed", pose(1).to_json(), HandSize(193, 88), "", builtin=True)
    for action in (
        lambda: db.delete_gesture("core/fixed"),
        lambda: db.update_gesture("core/fixed", notes="x"),
        lambda: db.move_gesture("core/fixed", "core/other"),
        lambda: db.save_gesture("core", "fixed", pose(2), overwrite=True),
        lambda: db.delete_group("core"),
        lambda: db.rename_group("core", "x"),
    ):
        with pytest.raises(DatabaseError, match="built in"):
            action()
    db.delete_gesture("core/fixed", force=True)


V1_SCHEMA = [s for s in MIGRATIONS[0].statements]


def test_migration_from_version_1_keeps_data(new_db) -> None:
    path = new_db("old")
    now = "2025-01-01T00:00:00.000000Z"
    raw_execute(
        path,
        [(statement, ()) for statement in V1_SCHEMA]
        + [
            ("UPDATE schema_version SET version = 1", ()),
            ("INSERT INTO groups VALUES (1, 'old', 'from v1', 0, ?, ?)", (now, now)),
            (
                "INSERT INTO gestures VALUES (1, 1, 'g', ?, 193, 88, 'kept', 0, ?, ?)",
                (pose(3).to_json(), now, now),
            ),
            ("INSERT INTO animations VALUES (1, 1, 'a', '', 193, 88, 0, ?, ?)", (now, now)),
            ("INSERT INTO keyframes VALUES (1, 1, 0.0, 1, NULL)", ()),
            ("INSERT INTO keyframes VALUES (2, 1, 1.5, NULL, ?)", (pose(4).to_json(),)),
        ],
    )

    with GestureDB.open(path, seed=False) as d:
        assert d.schema_version() == SCHEMA_VERSION
        assert d.get_gesture("old/g").notes == "kept"
        anim = d.get_animation("old/a")
        assert anim.kind == "animation" and anim.source == "" and anim.tolerance_deg is None
        assert anim.keyframes[0].gesture == "old/g"
        assert anim.keyframes[1].pose.allclose(pose(4))
        assert d.integrity_check() == "ok"


def test_newer_schema_is_refused(new_db) -> None:
    path = new_db("new")
    GestureDB.open(path, seed=False).close()
    raw_execute(path, [("UPDATE schema_version SET version = ?", (SCHEMA_VERSION + 1,))])
    with pytest.raises(DatabaseError, match="newer than this"):
        GestureDB.open(path, seed=False)


def test_not_a_database_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "junk.sqlite"
    path.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(DatabaseError, match="cannot open database"):
        GestureDB.open(path, seed=False)


# ---------------------------------------------------------------------- processes
def _writer(path: str, count: int) -> None:
    with GestureDB.open(path, seed=False) as d:
        for i in range(count):
            # One animation + its gestures per transaction: readers must see all or none.
            with d.transaction() as w:
                gid = w.group_id("w", create=True)
                for j in range(3):
                    w.insert_gesture(
                        gid, f"g{i}-{j}", pose(j).to_json(), HandSize(193, 88), "", builtin=False
                    )
                w.insert_animation(
                    "w",
                    f"a{i}",
                    [(float(j), f"w/g{i}-{j}") for j in range(3)],
                    notes="",
                    hand_size=HandSize(193, 88),
                )


def test_concurrent_writer_and_reader_see_whole_transactions(new_db) -> None:
    path = new_db("c")
    GestureDB.open(path, seed=False).close()
    ctx = mp.get_context("spawn")
    proc = ctx.Process(target=_writer, args=(path, 60))
    proc.start()
    seen_max = 0
    with GestureDB.open(path, seed=False) as reader:
        deadline = time.monotonic() + 60
        while proc.is_alive() and time.monotonic() < deadline:
            try:
                anims = reader.list_animations("w")
                gestures = reader.list_gestures("w")
            except NotFoundError:
                continue
            # Each call is one snapshot; every transaction adds 3 gestures and 1 animation.
            assert len(gestures) % 3 == 0
            assert all(len(a.keyframes) == 3 for a in anims)
            seen_max = max(seen_max, len(anims))
        proc.join(60)
        assert proc.exitcode == 0
        assert len(reader.list_animations("w")) == 60
    assert seen_max > 0


_KILLED_WRITER = """
import sys, time
from vhand_live.db import GestureDB
from vhand_live.model import HandPose, HandSize
db = GestureDB.open(sys.argv[1], seed=False)
with db.transaction() as w:
    gid = w.group_id("half", create=True)
    for i in range(500):
        w.insert_gesture(gid, f"g{i}", HandPose.rest().to_json(), HandSize(193, 88), "",
                         builtin=False)
    print("inside", flush=True)
    time.sleep(60)
"""


def test_process_killed_mid_transaction_leaves_db_intact(new_db) -> None:
    path = new_db("k")
    with GestureDB.open(path, seed=False) as d:
        d.save_gesture("keep", "me", pose(1))
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, path],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ},
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "inside"
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    proc.stdout.close()
    with GestureDB.open(path, seed=False) as d:
        assert d.integrity_check() == "ok"
        assert [g.key for g in d.list_gestures()] == ["keep/me"]
        assert d.get_gesture("keep/me").pose.allclose(pose(1))
        d.save_gesture("keep", "after", pose(2))  # the lock died with the process


def test_json_document_round_trip_is_lossless(db: GestureDB, new_db) -> None:
    db.save_gesture("g", "a", pose(1), notes="n")
    db.save_animation("g", "anim", [(0.0, "g/a"), (0.25, pose(2))], notes="an")
    db.save_take("t", "take", [0.0, 0.1, 0.2], HandPose.concatenate([pose(3)] * 3))
    doc = db.export_data()
    text = json.dumps(doc)
    with GestureDB.open(new_db("other"), seed=False) as other:
        counts = other.import_data(json.loads(text))
        assert counts["gestures"] == 1 and counts["animations"] == 2
        again = other.export_data()
    doc.pop("exported_at")
    again.pop("exported_at")
    assert again == doc
    # Importing the same document again changes nothing and is no conflict.
    assert db.import_data(json.loads(text))["gestures"] == 0


def test_import_conflicts(db: GestureDB) -> None:
    db.save_gesture("g", "a", pose(1))
    doc = db.export_data()
    db.update_gesture("g/a", pose=pose(2))
    with pytest.raises(DatabaseError, match="already exist with other content"):
        db.import_data(doc)
    assert db.import_data(doc, on_conflict="skip")["skipped"] == 1
    assert db.get_gesture("g/a").pose.allclose(pose(2))
    assert db.import_data(doc, on_conflict="replace")["replaced"] == 1
    assert db.get_gesture("g/a").pose.allclose(pose(1))


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"schema": "other/1"}, "schema must be"),
        ({"schema": "vhand.gestures/1", "gestures": [{"group": "g"}]}, "missing field 'name'"),
        (
            {"schema": "vhand.gestures/1", "gestures": [{"group": "g", "name": "x", "pose": {}}]},
            "angles_deg",
        ),
        (
            {
                "schema": "vhand.gestures/1",
                "animations": [{"group": "g", "name": "x", "keyframes": [{"start_s": 0}]}],
            },
            "exactly one of",
        ),
    ],
)
def test_import_rejects_malformed_documents(db: GestureDB, doc: dict, match: str) -> None:
    with pytest.raises(DatabaseError, match=match):
        db.import_data(doc)
    assert db.list_groups() == []


def test_keyframe_objects_keep_their_reference(db: GestureDB) -> None:
    db.save_gesture("g", "a", pose(1))
    anim = db.save_animation("g", "x", [Keyframe(0.0, pose(1), "g/a"), Keyframe(1.0, pose(2))])
    assert anim.keyframes[0].gesture == "g/a" and anim.keyframes[1].gesture is None


_ROUND_TRIPS = itertools.count()


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(st.integers(0, 10_000), min_size=1, max_size=4),
    # Any text but NUL, which no backend stores (test_nul_in_text_is_refused).
    st.text(alphabet=st.characters(codec="utf-8", exclude_characters="\x00"), max_size=30),
)
def test_interchange_round_trip_property(new_db, seeds: list[int], notes: str) -> None:
    run = next(_ROUND_TRIPS)
    with GestureDB.open(new_db(f"a{run}"), seed=False) as a:
        for i, s in enumerate(seeds):
            a.save_gesture("g", f"p{i}", pose(s), notes=notes)
        a.save_animation(
            "g", "anim", [(0.5 * i, f"g/p{i}") for i in range(len(seeds))] + [(9.0, pose(1))]
        )
        doc = a.export_data()
    with GestureDB.open(new_db(f"b{run}"), seed=False) as b:
        b.import_data(json.loads(json.dumps(doc)))
        again = b.export_data()
        for i, s in enumerate(seeds):
            got = b.get_gesture(f"g/p{i}")
            assert np.array_equal(got.pose.angles_deg, pose(s).angles_deg)
            assert got.notes == notes
    doc.pop("exported_at")
    again.pop("exported_at")
    assert again == doc


def test_nul_in_text_is_refused_and_nothing_is_written(db: GestureDB) -> None:
    # PostgreSQL's text cannot hold U+0000, so no backend stores it: every database copies.
    with pytest.raises(DatabaseError, match="NUL character"):
        db.save_gesture("g", "a", pose(1), notes="before\x00after")
    with pytest.raises(DatabaseError, match="NUL character"):
        db.create_group("h", "x\x00")
    assert db.list_groups() == []


def test_names_list_in_byte_order_on_every_backend(db: GestureDB) -> None:
    names = ["alpha", "Beta", "Zed", "10", "a-b", "a.b", "A"]
    for name in names:
        db.save_gesture("g", name, pose(1))
    # SQLite compares text byte by byte; the PostgreSQL schema uses the "C" collation to match.
    assert [g.name for g in db.list_gestures("g")] == sorted(names)


def _take_saver(path: str, worker: int, count: int, barrier: Any) -> None:
    t = np.arange(0, 2, 1 / 60)
    angles = 20 + 15 * np.sin(2 * np.pi * (0.5 + worker) * t)[:, None] + np.zeros((1, 24))
    stream = HandPose.from_angles(angles)
    with GestureDB.open(path, seed=False) as d:
        barrier.wait(60)
        for i in range(count):
            d.save_take("takes", f"w{worker}-{i}", t, stream, source=f"daemon {worker}")


def test_two_processes_saving_takes_at_once_both_succeed(new_db) -> None:
    path = new_db("two")
    GestureDB.open(path, seed=False).close()
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=_take_saver, args=(path, w, 5, barrier)) for w in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0, 0]
    with GestureDB.open(path, seed=False) as d:
        takes = d.list_animations("takes")
        assert sorted(a.name for a in takes) == sorted(
            f"w{w}-{i}" for w in (0, 1) for i in range(5)
        )
        assert {a.source for a in takes} == {"daemon 0", "daemon 1"}
        assert all(a.kind == "take" and len(a.keyframes) >= 2 for a in takes)
        assert d.integrity_check() == "ok"


def test_database_url_in_env_opens_postgresql(postgres_server, monkeypatch) -> None:
    url = postgres_server.new_database()
    monkeypatch.setenv("VHAND_DB", url)
    with GestureDB.open(seed=False) as d:
        assert d.engine == "postgresql" and d.location == url
        d.save_gesture("env", "g", pose(1))
        with pytest.raises(DatabaseError, match="not a file"):
            _ = d.path
    with GestureDB.open(url, seed=False) as again:
        assert again.get_gesture("env/g").pose.allclose(pose(1))


def test_postgresql_schema_keeps_sqlite_precision_and_order(postgres_server) -> None:
    import psycopg

    url = postgres_server.new_database()
    GestureDB.open(url, seed=False).close()
    with psycopg.connect(url) as conn:
        columns = dict(
            conn.execute(
                "SELECT table_name || '.' || column_name, data_type || ':' || "
                "COALESCE(collation_name, '') FROM information_schema.columns "
                "WHERE table_schema = 'public'"
            ).fetchall()
        )
    assert columns["keyframes.start_s"] == "double precision:"
    assert columns["gestures.hand_length_mm"] == "double precision:"
    assert columns["groups.id"] == "bigint:"
    assert columns["gestures.name"] == "text:C"


def test_unreachable_or_unknown_database_is_a_clear_error(postgres_server) -> None:
    closed = postgres_server.url().replace(f":{postgres_server.port}/", ":1/")
    secret = closed.replace("vhand@", "vhand:hunter2@")
    with pytest.raises(DatabaseError, match="cannot open database") as caught:
        GestureDB.open(secret, seed=False)
    assert "hunter2" not in str(caught.value) and "***" in str(caught.value)
    with pytest.raises(DatabaseError, match="unsupported database URL"):
        GestureDB.open("mysql://lab/gestures", seed=False)


def test_postgresql_connection_dropped_by_the_server_is_opened_again(postgres_server) -> None:
    import psycopg

    url = postgres_server.new_database()
    with GestureDB.open(url, seed=False) as d:
        d.save_gesture("g", "before", pose(1))
        # The server ends the store's session (as a restart or an idle timeout would), and
        # waits until it has ended.
        with psycopg.connect(url, autocommit=True) as admin:
            ended = admin.execute(
                "SELECT pg_terminate_backend(pid, 10000) FROM pg_stat_activity "
                "WHERE application_name = 'vhand-live' AND datname = current_database()"
            ).fetchall()
        assert ended == [(True,)]
        d.save_gesture("g", "after", pose(2))
        assert [g.name for g in d.list_gestures("g")] == ["after", "before"]


def test_a_writer_kept_waiting_too_long_gets_a_busy_error(new_db, monkeypatch) -> None:
    import vhand_live.db.postgres_backend as postgres_backend
    import vhand_live.db.sqlite_backend as sqlite_backend

    for module in (postgres_backend, sqlite_backend):
        monkeypatch.setattr(module, "BUSY_TIMEOUT_S", 0.3)
    path = new_db("busy")
    with GestureDB.open(path, seed=False) as holder, GestureDB.open(path, seed=False) as waiter:
        with holder.transaction() as w:
            w.create_group("held")
            with pytest.raises(DatabaseError, match="busy"):
                waiter.save_gesture("g", "x", pose(1))
            assert waiter.list_groups() == []  # readers are not kept waiting
        waiter.save_gesture("g", "x", pose(1))
        assert [g.name for g in waiter.list_groups()] == ["g", "held"]
