"""``vhand db copy`` between SQLite and a real PostgreSQL server, ``vhand db check``, and the
daemon's ``[database] url``."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

from tests.endpoints import free_endpoints
from tests.processes import spawn
from vhand_live.cli import main
from vhand_live.daemon.config import DaemonConfig, load_config, with_overrides
from vhand_live.db import GestureDB
from vhand_live.db.two_handed import SIGNS
from vhand_live.errors import ConfigError, DatabaseError
from vhand_live.model import HandPose, HandSize


def pose(seed: int) -> HandPose:
    rng = np.random.default_rng(seed)
    return HandPose.from_angles(
        rng.uniform(-20, 80, 24),
        position_m=rng.uniform(-0.1, 0.1, 3),
        quaternion_wxyz=rng.normal(size=4),
    )


def fill(db: GestureDB) -> None:
    """Built-ins plus user data of every kind: references, inline poses, a take, odd text."""
    db.save_gesture(
        "lab", "grip", pose(1), notes='née 🖐 "quoted"\n2nd line', hand_size=HandSize(171.5, 77.25)
    )
    db.save_gesture("lab", "Zed", pose(2))
    db.save_animation("lab", "wave", [(0.0, "lab/grip"), (0.1, pose(3)), (1 / 3, "basic/fist")])
    t = np.arange(0, 1.5, 1 / 60) + 12345.678
    stream = HandPose.from_angles(30 + 20 * np.sin(3 * t)[:, None] + np.zeros((1, 24)))
    db.save_take("takes", "t1", t, stream, tolerance_deg=0.5, source="sim:cyberglove")
    db.delete_gesture("lab/Zed")  # leaves a gap in the ids


def exported(target: str) -> dict:
    with GestureDB.open(target, seed=False) as db:
        doc = db.export_data(include_builtins=True)
    doc.pop("exported_at")
    return doc


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_copy_sqlite_to_postgresql_and_back_is_lossless(
    postgres_server, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first, back = str(tmp_path / "first.sqlite"), str(tmp_path / "back.sqlite")
    with GestureDB.open(first) as db:
        fill(db)
    url = postgres_server.new_database()

    code, out, err = run_cli(capsys, "db", "copy", first, url)
    assert code == 0, err
    assert "gestures" in out and url in out
    code, out, err = run_cli(capsys, "db", "copy", url, back, "--json")
    assert code == 0, err
    counts = json.loads(out)
    # the one-hand built-ins, the two-handed signs (a gesture and an animation each), the user's
    two_handed = len(SIGNS)
    assert counts["gestures"] == 43 + two_handed + 1
    assert counts["animations"] == 4 + two_handed + 2 and counts["meta"] >= 1

    original = exported(first)
    assert exported(url) == original
    assert exported(back) == original
    assert len(original["gestures"]) == 43 + two_handed + 1

    with GestureDB.open(url) as pg:  # seeding sees the copied builtins_version: writes nothing
        assert {g.key: g.updated_at for g in pg.list_gestures()} == {
            g["group"] + "/" + g["name"]: g["updated_at"] for g in original["gestures"]
        }
        # New rows are numbered after the copied ids.
        pg.save_gesture("lab", "after-copy", pose(4))
        pg.save_take("takes", "t2", [0.0, 0.5, 1.0], HandPose.concatenate([pose(5)] * 3))
        assert pg.integrity_check() == "ok"


def test_copy_into_a_database_with_data_is_refused_and_changes_nothing(
    postgres_server, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = str(tmp_path / "src.sqlite")
    with GestureDB.open(src, seed=False) as db:
        db.save_gesture("a", "b", pose(1))
    url = postgres_server.new_database()
    with GestureDB.open(url, seed=False) as db:
        db.save_gesture("mine", "keep", pose(2))
    before = exported(url)
    code, _, err = run_cli(capsys, "db", "copy", src, url)
    assert code == 2 and "already holds data" in err and len(err.strip().splitlines()) == 1
    assert exported(url) == before
    from vhand_live.db.copy import copy_database

    with pytest.raises(DatabaseError, match="same database"):
        copy_database(src, str(tmp_path / "." / "src.sqlite"))
    missing = tmp_path / "typo.sqlite"
    with pytest.raises(DatabaseError, match="no database file"):
        copy_database(missing, str(tmp_path / "dst.sqlite"))
    assert not missing.exists() and not (tmp_path / "dst.sqlite").exists()


def test_db_check_reports_engine_and_integrity(
    new_db, db_backend: str, capsys: pytest.CaptureFixture[str]
) -> None:
    target = new_db("check")
    GestureDB.open(target, seed=False).close()  # a check opens what exists; it creates nothing
    code, out, err = run_cli(capsys, "db", "check", "--db", target, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["engine"] == db_backend and report["integrity"] == "ok"
    assert report["schema_version"] >= 2


# ---------------------------------------------------------------------------------- config
def test_database_url_in_config_and_flags(tmp_path: Path) -> None:
    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text('[database]\nurl = "postgresql://lab@db.example/gestures"\n')
    cfg = load_config(cfg_file)
    assert cfg.database.target == "postgresql://lab@db.example/gestures"
    # --db replaces the file's choice, whichever kind either is.
    assert with_overrides(cfg, database="/tmp/x.sqlite").database.target == "/tmp/x.sqlite"
    flagged = with_overrides(DaemonConfig(), database="postgres://u@h/d").database
    assert flagged.url == "postgres://u@h/d" and flagged.path == ""
    for text, match in (
        ('[database]\nurl = "postgresql://h/d"\npath = "x.sqlite"\n', "not both"),
        ('[database]\nurl = "mysql://h/d"\n', "database.url"),
    ):
        cfg_file.write_text(text)
        with pytest.raises(ConfigError, match=match):
            load_config(cfg_file)


def test_daemon_saves_take_into_postgresql_from_config_url(postgres_server, tmp_path: Path) -> None:
    from vhand_live.client import ControlClient

    url = postgres_server.new_database()
    ep = free_endpoints()
    cfg_file = tmp_path / "vhand.toml"
    cfg_file.write_text(
        f'[endpoints]\npub = "{ep["pub"]}"\nobserve = "{ep["observe"]}"\n'
        f'control = "{ep["control"]}"\n[database]\nurl = "{url}"\n'
    )
    proc = spawn(
        [
            sys.executable,
            "-m",
            "vhand_live.cli",
            "serve",
            "--no-render",
            "--config",
            str(cfg_file),
            "--source",
            "playback:asl-words/good-bye",
        ],
        logs=tmp_path,
        name="serve",
        env=dict(os.environ, PYTHONUNBUFFERED="1", VHAND_DB=str(tmp_path / "not-this.sqlite")),
    )
    ctx = zmq.Context()
    try:
        client = ControlClient(ep["control"], context=ctx, timeout_s=1.0)
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, proc.tail()
            assert time.monotonic() < deadline, "daemon did not come up"
            with contextlib.suppress(TimeoutError):
                if client.request("status")["ok"]:
                    break
        assert client.request("take_start", group="takes", name="lab")["ok"]
        time.sleep(0.5)
        client.close()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.finish(timeout=30)
        assert proc.returncode == 0, err
    finally:
        proc.kill_all()
        ctx.term()
    with GestureDB.open(url, seed=False) as db:
        take = db.get_animation("takes/lab")
        assert take.kind == "take" and len(take.keyframes) >= 2
        assert db.has_gesture("asl-letters/A")  # the daemon seeded the server's database
    assert not (tmp_path / "not-this.sqlite").exists()
