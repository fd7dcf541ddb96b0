"""The gesture and animation database (paper sections 4.4 and 5) on SQLite.

One :class:`GestureDB` per process (or per thread that needs its own); it is safe to share
between threads, and several processes may open the same file at once: the file is in WAL
mode, so readers never block the writer, and every write is one ``BEGIN IMMEDIATE``
transaction, so a crash or a kill leaves either the whole change or none of it.

Where the file lives: an explicit ``path``, else the ``VHAND_DB`` environment variable, else
``vhand.sqlite`` in the user's data directory (``platformdirs``). A config file passes its
``[database] path`` as the explicit path.

The SQL is kept behind :class:`_SQLiteBackend` (``read``/``write`` transactions and plain
portable statements), so a PostgreSQL backend for a shared lab server is one more class.
"""

from __future__ import annotations

import json
import logging
import os
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np

from vhand_live.db.names import check_name, join_key, split_key
from vhand_live.db.playback import select_poses
from vhand_live.db.records import (
    Animation,
    AnimationKind,
    Gesture,
    GroupInfo,
    Keyframe,
    check_keyframes,
    default_hand_size,
)
from vhand_live.db.schema import MIGRATIONS, SCHEMA_VERSION
from vhand_live.errors import DatabaseError, NotFoundError, PoseError
from vhand_live.model.pose import HandPose
from vhand_live.model.skeleton import HandSize

log = logging.getLogger(__name__)

DB_ENV: Final = "VHAND_DB"
DB_FILE_NAME: Final = "vhand.sqlite"
APP_NAME: Final = "vhand-live"
# How long a writer waits for another process's transaction before giving up.
BUSY_TIMEOUT_S: Final = 10.0


@dataclass(frozen=True)
class PoseText:
    """A validated ``vhand.pose/1`` JSON text to store as is (import keeps its numbers)."""

    text: str


KeyframeSpec = Keyframe | tuple[float, "str | HandPose | PoseText"]


def default_db_path() -> Path:
    """``$VHAND_DB`` if set, else ``vhand.sqlite`` in the user data directory."""
    env = os.environ.get(DB_ENV)
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_data_dir(APP_NAME, appauthor=False)) / DB_FILE_NAME


def utc_now() -> str:
    """The current time as ISO 8601 UTC with microseconds (sorts as text)."""
    return datetime.now(timezone.utc).isoformat(timespec="microseconds").replace("+00:00", "Z")


def pose_to_json(pose: HandPose) -> str:
    """A single pose as ``vhand.pose/1`` JSON (Python floats round-trip exactly)."""
    if len(pose) != 1:
        raise DatabaseError(f"a gesture holds one pose, got a batch of {len(pose)}")
    return pose.to_json(0)


def pose_from_json(text: str) -> HandPose:
    """Inverse of :func:`pose_to_json`; a damaged stored pose is a :class:`DatabaseError`."""
    try:
        return HandPose.from_json(text)
    except PoseError as exc:
        raise DatabaseError(f"a stored pose is damaged: {exc}") from None


class _SQLiteBackend:
    """The connection, its pragmas, and transactions; nothing about gestures."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if str(path) != ":memory:":
            path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._conn = sqlite3.connect(
                str(path), timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
            )
            self._conn.row_factory = sqlite3.Row
            mode = self._conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            self._conn.execute("PRAGMA foreign_keys=ON")
            # FULL: a committed capture survives a power cut, not only a crash.
            self._conn.execute("PRAGMA synchronous=FULL")
        except sqlite3.DatabaseError as exc:
            raise DatabaseError(f"cannot open database {path}: {exc}") from None
        if str(path) != ":memory:" and str(mode).lower() != "wal":
            raise DatabaseError(f"database {path} could not be put in WAL mode (got {mode!r})")
        self._lock = threading.RLock()

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    @contextmanager
    def write(self) -> Iterator[sqlite3.Cursor]:
        """A write transaction: committed on success, rolled back on any exception."""
        with self._lock:
            cur = self._conn.cursor()
            try:
                cur.execute("BEGIN IMMEDIATE")
            except sqlite3.OperationalError as exc:
                raise DatabaseError(f"database {self.path} is busy: {exc}") from None
            try:
                yield cur
            except BaseException:
                self._conn.rollback()
                raise
            else:
                try:
                    cur.execute("COMMIT")
                except sqlite3.DatabaseError as exc:
                    self._conn.rollback()
                    raise DatabaseError(f"commit failed: {exc}") from None
            finally:
                cur.close()

    @contextmanager
    def read(self) -> Iterator[sqlite3.Cursor]:
        """A read transaction: one consistent snapshot for several statements."""
        with self._lock:
            cur = self._conn.cursor()
            cur.execute("BEGIN")
            try:
                yield cur
            finally:
                self._conn.rollback()
                cur.close()


def _integrity(exc: sqlite3.IntegrityError, what: str) -> DatabaseError:
    text = str(exc)
    if "UNIQUE" in text:
        return DatabaseError(f"{what} already exists")
    if "FOREIGN KEY" in text:
        return DatabaseError(f"{what} is still referenced by other records")
    return DatabaseError(f"{what}: {text}")


class GestureDB:
    """Gesture groups, gestures, animations and takes in one database file.

    Open with :meth:`open`; close with :meth:`close` or use as a context manager. Built-in
    gestures (the ASL set and the basic gestures) are seeded on first use and refuse to be
    deleted, renamed or edited unless ``force=True``.
    """

    def __init__(self, backend: _SQLiteBackend) -> None:
        self._db = backend

    # ------------------------------------------------------------------ lifecycle
    @classmethod
    def open(cls, path: str | os.PathLike[str] | None = None, *, seed: bool = True) -> GestureDB:
        """Open (and create or migrate) the database; seed the built-ins unless ``seed=False``.

        ``path`` defaults to :func:`default_db_path` (``$VHAND_DB`` or the user data dir).
        """
        db = cls(_SQLiteBackend(Path(path) if path is not None else default_db_path()))
        try:
            db._migrate()
            if seed:
                from vhand_live.db.builtins import seed_builtins

                seed_builtins(db)
        except BaseException:
            db.close()
            raise
        return db

    @property
    def path(self) -> Path:
        """The database file."""
        return self._db.path

    def close(self) -> None:
        """Close the connection (committed data is already on disk)."""
        self._db.close()

    def __enter__(self) -> GestureDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def schema_version(self) -> int:
        """The schema version of the open file."""
        with self._db.read() as cur:
            return _schema_version(cur)

    def _migrate(self) -> None:
        with self._db.write() as cur:
            current = _schema_version(cur)
            if current > SCHEMA_VERSION:
                raise DatabaseError(
                    f"database {self.path} has schema version {current}, newer than this "
                    f"vhand-live understands ({SCHEMA_VERSION}); upgrade vhand-live"
                )
            for migration in MIGRATIONS:
                if migration.version <= current:
                    continue
                for statement in migration.statements:
                    cur.execute(statement)
                cur.execute("UPDATE schema_version SET version = ?", (migration.version,))

    def meta(self, key: str) -> str | None:
        """A value from the ``meta`` table."""
        with self._db.read() as cur:
            row = cur.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
            return None if row is None else str(row["value"])

    def set_meta(self, key: str, value: str) -> None:
        """Store a value in the ``meta`` table."""
        with self._db.write() as cur:
            _set_meta(cur, key, value)

    @contextmanager
    def transaction(self) -> Iterator[_Writer]:
        """Several changes as one transaction (used by seeding and import)."""
        with self._db.write() as cur:
            yield _Writer(cur)

    def integrity_check(self) -> str:
        """SQLite's own check of the file and foreign keys: ``"ok"`` when sound."""
        with self._db.read() as cur:
            result = str(cur.execute("PRAGMA integrity_check").fetchone()[0])
            fk = cur.execute("PRAGMA foreign_key_check").fetchall()
        return result if not fk else f"foreign key violations: {len(fk)}"

    # ------------------------------------------------------------------ groups
    def list_groups(self) -> list[GroupInfo]:
        """All groups with their gesture and animation counts, by name."""
        with self._db.read() as cur:
            rows = cur.execute(
                """SELECT g.*, (SELECT COUNT(*) FROM gestures WHERE group_id = g.id) AS ng,
                          (SELECT COUNT(*) FROM animations WHERE group_id = g.id) AS na
                   FROM groups g ORDER BY g.name"""
            ).fetchall()
        return [
            GroupInfo(
                r["name"],
                r["description"],
                bool(r["builtin"]),
                int(r["ng"]),
                int(r["na"]),
                r["created_at"],
                r["updated_at"],
            )
            for r in rows
        ]

    def create_group(self, name: str, description: str = "") -> None:
        """A new, empty group."""
        check_name("group", name)
        with self._db.write() as cur:
            _Writer(cur).create_group(name, description)

    def rename_group(self, old: str, new: str, *, force: bool = False) -> None:
        """Rename a group (its gestures and animations go with it)."""
        check_name("group", new)
        with self._db.write() as cur:
            row = _group_row(cur, old)
            _protect(row, f"group {old}", force, "renamed")
            try:
                cur.execute(
                    "UPDATE groups SET name = ?, updated_at = ? WHERE id = ?",
                    (new, utc_now(), row["id"]),
                )
            except sqlite3.IntegrityError as exc:
                raise _integrity(exc, f"group {new}") from None

    def delete_group(self, name: str, *, force: bool = False) -> None:
        """Delete an empty group; with ``force`` also its gestures and animations."""
        with self._db.write() as cur:
            row = _group_row(cur, name)
            _protect(row, f"group {name}", force, "deleted")
            counts = cur.execute(
                """SELECT (SELECT COUNT(*) FROM gestures WHERE group_id = ?),
                          (SELECT COUNT(*) FROM animations WHERE group_id = ?)""",
                (row["id"], row["id"]),
            ).fetchone()
            if (counts[0] or counts[1]) and not force:
                raise DatabaseError(
                    f"group {name} holds {counts[0]} gesture(s) and {counts[1]} animation(s); "
                    "delete them first or pass force"
                )
            cur.execute("DELETE FROM animations WHERE group_id = ?", (row["id"],))
            try:
                cur.execute("DELETE FROM gestures WHERE group_id = ?", (row["id"],))
            except sqlite3.IntegrityError:
                raise DatabaseError(
                    f"gestures of group {name} are used by animations in other groups"
                ) from None
            cur.execute("DELETE FROM groups WHERE id = ?", (row["id"],))

    # ------------------------------------------------------------------ gestures
    def list_gestures(self, group: str | None = None) -> list[Gesture]:
        """Gestures of one group (or of all), ordered by group then name."""
        with self._db.read() as cur:
            sql = f"{_GESTURE_SELECT} {{where}} ORDER BY gr.name, g.name"
            if group is None:
                rows = cur.execute(sql.format(where="")).fetchall()
            else:
                gid = _group_row(cur, group)["id"]
                rows = cur.execute(sql.format(where="WHERE g.group_id = ?"), (gid,)).fetchall()
        return [_gesture_from_row(r) for r in rows]

    def get_gesture(self, key: str) -> Gesture:
        """The gesture at ``GROUP/NAME``; :class:`NotFoundError` if there is none."""
        group, name = split_key(key)
        with self._db.read() as cur:
            row = cur.execute(
                f"{_GESTURE_SELECT} WHERE gr.name = ? AND g.name = ?", (group, name)
            ).fetchone()
        if row is None:
            raise NotFoundError(f"no gesture {key}")
        return _gesture_from_row(row)

    def has_gesture(self, key: str) -> bool:
        """True when ``GROUP/NAME`` names a gesture."""
        try:
            self.get_gesture(key)
        except NotFoundError:
            return False
        return True

    def save_gesture(
        self,
        group: str,
        name: str,
        pose: HandPose,
        *,
        notes: str = "",
        hand_size: HandSize | None = None,
        overwrite: bool = False,
    ) -> Gesture:
        """Store a new gesture (creating its group if needed) and return it.

        An existing ``GROUP/NAME`` is an error unless ``overwrite`` (built-ins stay protected).
        """
        check_name("group", group)
        check_name("gesture", name)
        pose_json = pose_to_json(pose)
        size = hand_size or default_hand_size()
        with self._db.write() as cur:
            w = _Writer(cur)
            gid = w.group_id(group, create=True)
            existing = cur.execute(
                "SELECT * FROM gestures WHERE group_id = ? AND name = ?", (gid, name)
            ).fetchone()
            if existing is not None:
                if not overwrite:
                    raise DatabaseError(f"gesture {group}/{name} already exists")
                _protect(existing, f"gesture {group}/{name}", False, "overwritten")
                cur.execute(
                    """UPDATE gestures SET pose_json = ?, hand_length_mm = ?, hand_breadth_mm = ?,
                       notes = ?, updated_at = ? WHERE id = ?""",
                    (pose_json, size.length_mm, size.breadth_mm, notes, utc_now(), existing["id"]),
                )
            else:
                w.insert_gesture(gid, name, pose_json, size, notes, builtin=False)
        return self.get_gesture(join_key(group, name))

    def update_gesture(
        self,
        key: str,
        *,
        pose: HandPose | None = None,
        notes: str | None = None,
        hand_size: HandSize | None = None,
        force: bool = False,
    ) -> Gesture:
        """Change a gesture's pose, notes or hand size (animations that use it follow)."""
        with self._db.write() as cur:
            row = _changeable_row(cur, "gesture", key, "edited", force=force)
            cur.execute(
                """UPDATE gestures SET pose_json = ?, notes = ?, hand_length_mm = ?,
                   hand_breadth_mm = ?, updated_at = ? WHERE id = ?""",
                (
                    row["pose_json"] if pose is None else pose_to_json(pose),
                    row["notes"] if notes is None else notes,
                    row["hand_length_mm"] if hand_size is None else hand_size.length_mm,
                    row["hand_breadth_mm"] if hand_size is None else hand_size.breadth_mm,
                    utc_now(),
                    row["id"],
                ),
            )
        return self.get_gesture(key)

    def move_gesture(self, key: str, new_key: str, *, force: bool = False) -> Gesture:
        """Rename and/or move a gesture to another group (created if needed)."""
        split_key(new_key)  # a malformed key is refused before the write lock is taken
        with self._db.write() as cur:
            _move_named(cur, "gesture", key, new_key, force=force)
        return self.get_gesture(new_key)

    def delete_gesture(self, key: str, *, force: bool = False, detach: bool = False) -> None:
        """Delete a gesture.

        A gesture that animations use is kept unless ``detach``: then each keyframe that
        refers to it gets a copy of its pose first, so the animations play on unchanged.
        """
        with self._db.write() as cur:
            row = _changeable_row(cur, "gesture", key, "deleted", force=force)
            users = cur.execute(
                """SELECT DISTINCT gr.name AS grp, a.name AS name FROM keyframes k
                   JOIN animations a ON a.id = k.animation_id JOIN groups gr ON gr.id = a.group_id
                   WHERE k.gesture_id = ? ORDER BY grp, name""",
                (row["id"],),
            ).fetchall()
            if users and not detach:
                names = ", ".join(join_key(u["grp"], u["name"]) for u in users)
                raise DatabaseError(
                    f"gesture {key} is used by animation(s) {names}; pass detach to copy its "
                    "pose into them and delete it"
                )
            cur.execute(
                "UPDATE keyframes SET pose_json = ?, gesture_id = NULL WHERE gesture_id = ?",
                (row["pose_json"], row["id"]),
            )
            cur.execute("DELETE FROM gestures WHERE id = ?", (row["id"],))

    # ------------------------------------------------------------------ animations
    def list_animations(self, group: str | None = None) -> list[Animation]:
        """Animations (and takes) of one group or of all, by group then name."""
        with self._db.read() as cur:
            if group is None:
                rows = cur.execute(f"{_ANIMATION_SELECT} ORDER BY gr.name, a.name").fetchall()
            else:
                gid = _group_row(cur, group)["id"]
                rows = cur.execute(
                    f"{_ANIMATION_SELECT} WHERE a.group_id = ? ORDER BY a.name", (gid,)
                ).fetchall()
            return [_animation_from_row(cur, r) for r in rows]

    def get_animation(self, key: str) -> Animation:
        """The animation at ``GROUP/NAME``, keyframes resolved; :class:`NotFoundError` if none."""
        group, name = split_key(key)
        with self._db.read() as cur:
            row = cur.execute(
                f"{_ANIMATION_SELECT} WHERE gr.name = ? AND a.name = ?", (group, name)
            ).fetchone()
            if row is None:
                raise NotFoundError(f"no animation {key}")
            return _animation_from_row(cur, row)

    def has_animation(self, key: str) -> bool:
        """True when ``GROUP/NAME`` names an animation."""
        try:
            self.get_animation(key)
        except NotFoundError:
            return False
        return True

    def save_animation(
        self,
        group: str,
        name: str,
        keyframes: Sequence[KeyframeSpec],
        *,
        notes: str = "",
        hand_size: HandSize | None = None,
        overwrite: bool = False,
    ) -> Animation:
        """Store an animation from keyframes given as :class:`Keyframe` or
        ``(start_s, "GROUP/NAME" | pose)``; a gesture key is stored as a reference."""
        check_name("group", group)
        check_name("animation", name)
        with self._db.write() as cur:
            w = _Writer(cur)
            if overwrite:
                w.drop_animation_if_exists(group, name)
            w.insert_animation(
                group, name, keyframes, notes=notes, hand_size=hand_size or default_hand_size()
            )
        return self.get_animation(join_key(group, name))

    def save_take(
        self,
        group: str,
        name: str,
        times_s: Sequence[float] | np.ndarray,
        poses: HandPose,
        *,
        tolerance_deg: float = 1.0,
        tolerance_m: float = 0.001,
        source: str = "",
        notes: str = "",
        hand_size: HandSize | None = None,
        overwrite: bool = False,
    ) -> Animation:
        """Store a captured stream as an animation of its reduced keyframes.

        Times are shifted so the take starts at 0; a frame stamped at or before an earlier
        one (clock jitter) is dropped; frames that interpolation reproduces within
        ``tolerance_deg`` (angles and root rotation) and ``tolerance_m`` (root position) are
        dropped (see :mod:`vhand_live.db.reduction`).
        """
        from vhand_live.db.reduction import reduce_keyframes

        check_name("group", group)
        check_name("take", name)
        t = np.asarray(times_s, dtype=np.float64)
        if t.shape != (len(poses),) or not np.all(np.isfinite(t)):
            raise DatabaseError(
                f"a take needs one finite time per pose: {t.shape} times for {len(poses)} poses"
            )
        # Device clocks jitter: a frame stamped at or before an earlier one cannot be placed on
        # the timeline, so it is dropped (the frames around it carry the motion).
        in_order = np.concatenate([[True], t[1:] > np.maximum.accumulate(t)[:-1]])
        if not np.all(in_order):
            log.info(
                "take %s/%s: dropped %d out-of-order frame(s)", group, name, int(np.sum(~in_order))
            )
        t, stream = t[in_order], select_poses(poses, np.flatnonzero(in_order))
        keep = reduce_keyframes(t, stream, tolerance_deg, tolerance_m)
        t0 = t[0]
        frames = [Keyframe(float(t[i] - t0), stream[int(i)]) for i in keep]
        with self._db.write() as cur:
            w = _Writer(cur)
            if overwrite:
                w.drop_animation_if_exists(group, name)
            w.insert_animation(
                group,
                name,
                frames,
                notes=notes,
                hand_size=hand_size or default_hand_size(),
                kind="take",
                source=source,
                tolerance_deg=tolerance_deg,
            )
        return self.get_animation(join_key(group, name))

    def insert_keyframe(
        self, key: str, after: int | None, start_s: float, what: str | HandPose
    ) -> Animation:
        """Insert a keyframe after keyframe index ``after`` (``None``: at the beginning).

        ``start_s`` must fall strictly between the neighbours' start times.
        """
        with self._db.write() as cur:
            arow = _changeable_row(cur, "animation", key, "edited")
            times = [
                float(r[0])
                for r in cur.execute(
                    "SELECT start_s FROM keyframes WHERE animation_id = ? ORDER BY start_s",
                    (arow["id"],),
                )
            ]
            if after is not None and not 0 <= after < len(times):
                raise DatabaseError(
                    f"animation {key} has keyframes 0..{len(times) - 1}; cannot insert after "
                    f"{after}"
                )
            lo = -np.inf if after is None else times[after]
            nxt = 0 if after is None else after + 1
            hi = times[nxt] if nxt < len(times) else np.inf
            if not lo < start_s < hi:
                raise DatabaseError(
                    f"a keyframe inserted there must start after {lo} s and before {hi} s, "
                    f"got {start_s} s"
                )
            _Writer(cur).insert_keyframe(arow["id"], start_s, what)
            _touch_animation(cur, arow["id"])
        return self.get_animation(key)

    def delete_keyframe(self, key: str, index: int) -> Animation:
        """Delete keyframe ``index`` (the last one cannot be deleted: delete the animation)."""
        with self._db.write() as cur:
            arow = _changeable_row(cur, "animation", key, "edited")
            ids = _keyframe_ids(cur, arow["id"])
            _check_index(key, index, len(ids))
            if len(ids) == 1:
                raise DatabaseError(f"cannot delete the only keyframe of {key}")
            cur.execute("DELETE FROM keyframes WHERE id = ?", (ids[index],))
            _touch_animation(cur, arow["id"])
        return self.get_animation(key)

    def set_keyframe_time(self, key: str, index: int, start_s: float) -> Animation:
        """Change keyframe ``index``'s start time (it must stay between its neighbours)."""
        with self._db.write() as cur:
            arow = _changeable_row(cur, "animation", key, "edited")
            rows = cur.execute(
                "SELECT id, start_s FROM keyframes WHERE animation_id = ? ORDER BY start_s",
                (arow["id"],),
            ).fetchall()
            _check_index(key, index, len(rows))
            lo = float(rows[index - 1]["start_s"]) if index > 0 else -np.inf
            hi = float(rows[index + 1]["start_s"]) if index + 1 < len(rows) else np.inf
            if not (np.isfinite(start_s) and start_s >= 0 and lo < start_s < hi):
                raise DatabaseError(
                    f"keyframe {index} of {key} must start after {max(lo, 0.0)} s and before "
                    f"{hi} s to keep its place; got {start_s} s"
                )
            cur.execute(
                "UPDATE keyframes SET start_s = ? WHERE id = ?", (start_s, rows[index]["id"])
            )
            _touch_animation(cur, arow["id"])
        return self.get_animation(key)

    def update_animation(self, key: str, *, notes: str | None = None, force: bool = False) -> None:
        """Change an animation's notes."""
        with self._db.write() as cur:
            arow = _changeable_row(cur, "animation", key, "edited", force=force)
            if notes is not None:
                cur.execute("UPDATE animations SET notes = ? WHERE id = ?", (notes, arow["id"]))
            _touch_animation(cur, arow["id"])

    def move_animation(self, key: str, new_key: str, *, force: bool = False) -> Animation:
        """Rename and/or move an animation to another group (created if needed)."""
        split_key(new_key)  # a malformed key is refused before the write lock is taken
        with self._db.write() as cur:
            _move_named(cur, "animation", key, new_key, force=force)
        return self.get_animation(new_key)

    def delete_animation(self, key: str, *, force: bool = False) -> None:
        """Delete an animation and its keyframes (the gestures it used stay)."""
        with self._db.write() as cur:
            arow = _changeable_row(cur, "animation", key, "deleted", force=force)
            cur.execute("DELETE FROM animations WHERE id = ?", (arow["id"],))

    # ------------------------------------------------------------------ interchange
    def stored_pose_maps(self) -> tuple[dict[str, Any], dict[str, list[Any]]]:
        """The poses exactly as stored (``vhand.pose/1`` maps), for lossless export.

        Returns ``{gesture key: pose map}`` and ``{animation key: [inline pose map or None
        per keyframe, in time order]}``. (Loading a pose re-normalises its quaternion, which
        may move its last bit; exporting the stored text never does.)
        """
        with self._db.read() as cur:
            gestures = {
                join_key(r["grp"], r["name"]): json.loads(r["pose_json"])
                for r in cur.execute(
                    "SELECT gr.name AS grp, g.name, g.pose_json FROM gestures g "
                    "JOIN groups gr ON gr.id = g.group_id"
                )
            }
            frames: dict[str, list[Any]] = {}
            for r in cur.execute(
                "SELECT gr.name AS grp, a.name, k.pose_json FROM keyframes k "
                "JOIN animations a ON a.id = k.animation_id JOIN groups gr ON gr.id = a.group_id "
                "ORDER BY a.id, k.start_s"
            ):
                frames.setdefault(join_key(r["grp"], r["name"]), []).append(
                    None if r["pose_json"] is None else json.loads(r["pose_json"])
                )
        return gestures, frames

    def export_data(
        self, selection: Sequence[str] = (), *, include_builtins: bool = False
    ) -> dict[str, Any]:
        """The ``vhand.gestures/1`` JSON document of groups, gestures and animations.

        ``selection`` holds group names and ``GROUP/NAME`` keys; empty = everything (without
        the built-ins unless ``include_builtins``). Gestures that exported animations refer to
        are always included, so the document imports on its own.
        """
        from vhand_live.db.interchange import export_document

        return export_document(self, selection, include_builtins=include_builtins)

    def import_data(
        self, document: dict[str, Any], *, on_conflict: str = "error"
    ) -> dict[str, int]:
        """Import a ``vhand.gestures/1`` document in one transaction; returns counts.

        ``on_conflict``: ``"error"`` (nothing is written if any name exists with different
        content), ``"skip"`` or ``"replace"``. Identical existing items are never conflicts.
        """
        from vhand_live.db.interchange import import_document

        return import_document(self, document, on_conflict=on_conflict)


# ---------------------------------------------------------------------- SQL helpers
_GESTURE_SELECT: Final = (
    "SELECT g.*, gr.name AS group_name FROM gestures g JOIN groups gr ON gr.id = g.group_id"
)
_ANIMATION_SELECT: Final = (
    "SELECT a.*, gr.name AS group_name FROM animations a JOIN groups gr ON gr.id = a.group_id"
)


def _schema_version(cur: sqlite3.Cursor) -> int:
    has_table = cur.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_version'"
    ).fetchone()
    if not has_table:
        return 0
    row = cur.execute("SELECT version FROM schema_version").fetchone()
    return 0 if row is None else int(row[0])


def _set_meta(cur: sqlite3.Cursor, key: str, value: str) -> None:
    cur.execute(
        "INSERT INTO meta (key, value) VALUES (?, ?) "
        "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
        (key, value),
    )


def _protect(row: sqlite3.Row, what: str, force: bool, verb: str) -> None:
    if row["builtin"] and not force:
        raise DatabaseError(f"{what} is built in and cannot be {verb} (pass force to do it anyway)")


def _group_row(cur: sqlite3.Cursor, name: str) -> sqlite3.Row:
    row = cur.execute("SELECT * FROM groups WHERE name = ?", (name,)).fetchone()
    if row is None:
        raise NotFoundError(f"no group {name!r}")
    return row


# The two kinds of named item in a group, and their tables.
_Kind = Literal["gesture", "animation"]
_TABLES: Final[dict[str, str]] = {"gesture": "gestures", "animation": "animations"}


def _named_row(cur: sqlite3.Cursor, kind: _Kind, key: str) -> sqlite3.Row:
    """The table row of the gesture or animation at ``GROUP/NAME``; NotFoundError if none."""
    group, name = split_key(key)
    row = cur.execute(
        f"SELECT t.* FROM {_TABLES[kind]} t JOIN groups gr ON gr.id = t.group_id "
        "WHERE gr.name = ? AND t.name = ?",
        (group, name),
    ).fetchone()
    if row is None:
        raise NotFoundError(f"no {kind} {key}")
    return row


def _changeable_row(
    cur: sqlite3.Cursor, kind: _Kind, key: str, verb: str, *, force: bool = False
) -> sqlite3.Row:
    """:func:`_named_row` of an item about to be ``verb`` (edited, moved, ...): DatabaseError
    for a built-in one unless ``force``."""
    row = _named_row(cur, kind, key)
    _protect(row, f"{kind} {key}", force, verb)
    return row


def _move_named(cur: sqlite3.Cursor, kind: _Kind, key: str, new_key: str, *, force: bool) -> None:
    """Rename and/or move a gesture or animation to another group (created if needed)."""
    new_group, new_name = split_key(new_key)
    row = _changeable_row(cur, kind, key, "moved", force=force)
    gid = _Writer(cur).group_id(new_group, create=True)
    try:
        cur.execute(
            f"UPDATE {_TABLES[kind]} SET group_id = ?, name = ?, updated_at = ? WHERE id = ?",
            (gid, new_name, utc_now(), row["id"]),
        )
    except sqlite3.IntegrityError as exc:
        raise _integrity(exc, f"{kind} {new_key}") from None


def _keyframe_ids(cur: sqlite3.Cursor, animation_id: int) -> list[int]:
    return [
        int(r[0])
        for r in cur.execute(
            "SELECT id FROM keyframes WHERE animation_id = ? ORDER BY start_s", (animation_id,)
        )
    ]


def _check_index(key: str, index: int, count: int) -> None:
    if not 0 <= index < count:
        raise DatabaseError(f"animation {key} has keyframes 0..{count - 1}, got index {index}")


def _touch_animation(cur: sqlite3.Cursor, animation_id: int) -> None:
    cur.execute("UPDATE animations SET updated_at = ? WHERE id = ?", (utc_now(), animation_id))


def _size_from_row(row: sqlite3.Row) -> HandSize:
    return HandSize(float(row["hand_length_mm"]), float(row["hand_breadth_mm"]))


def _gesture_from_row(row: sqlite3.Row) -> Gesture:
    return Gesture(
        group=row["group_name"],
        name=row["name"],
        pose=pose_from_json(row["pose_json"]),
        hand_size=_size_from_row(row),
        notes=row["notes"],
        builtin=bool(row["builtin"]),
        created_at=row["created_at"],
        updated_at=row["updated_at"],
    )


def _animation_from_row(cur: sqlite3.Cursor, row: sqlite3.Row) -> Animation:
    frames = cur.execute(
        """SELECT k.start_s, k.pose_json AS inline_pose, g.pose_json AS gesture_pose,
                  g.name AS gesture_name, gr.name AS gesture_group
           FROM keyframes k LEFT JOIN gestures g ON g.id = k.gesture_id
           LEFT JOIN groups gr ON gr.id = g.group_id
           WHERE k.animation_id = ? ORDER BY k.start_s""",
        (row["id"],),
    ).fetchall()
    keyframes = tuple(
        Keyframe(
            float(f["start_s"]),
            pose_from_json(f["inline_pose"] or f["gesture_pose"]),
            None if f["gesture_name"] is None else join_key(f["gesture_group"], f["gesture_name"]),
        )
        for f in frames
    )
    return Animation(
        group=row["group_name"],
        name=row["name"],
        keyframes=keyframes,
        notes=row["notes"],
        hand_size=_size_from_row(row),
        kind=row["kind"],
        source=row["source"],
        tolerance_deg=None if row["tolerance_deg"] is None else float(row["tolerance_deg"]),
        builtin=bool(row["builtin"]),
        created_at=row["created_at"],
        updated_at=row["updated_at"],
    )


class _Writer:
    """Write helpers that run inside one open transaction (seeding and import batch them)."""

    def __init__(self, cur: sqlite3.Cursor) -> None:
        self.cur = cur

    def create_group(
        self,
        name: str,
        description: str = "",
        *,
        builtin: bool = False,
        created_at: str | None = None,
        updated_at: str | None = None,
    ) -> int:
        now = utc_now()
        try:
            self.cur.execute(
                "INSERT INTO groups (name, description, builtin, created_at, updated_at) "
                "VALUES (?, ?, ?, ?, ?)",
                (name, description, int(builtin), created_at or now, updated_at or now),
            )
        except sqlite3.IntegrityError as exc:
            raise _integrity(exc, f"group {name}") from None
        return int(self.cur.lastrowid or 0)

    def group_id(self, name: str, *, create: bool = False) -> int:
        row = self.cur.execute("SELECT id FROM groups WHERE name = ?", (name,)).fetchone()
        if row is not None:
            return int(row[0])
        if not create:
            raise NotFoundError(f"no group {name!r}")
        return self.create_group(check_name("group", name))

    def insert_gesture(
        self,
        group_id: int,
        name: str,
        pose_json: str,
        size: HandSize,
        notes: str,
        *,
        builtin: bool,
        created_at: str | None = None,
        updated_at: str | None = None,
    ) -> int:
        now = utc_now()
        try:
            self.cur.execute(
                """INSERT INTO gestures (group_id, name, pose_json, hand_length_mm,
                   hand_breadth_mm, notes, builtin, created_at, updated_at)
                   VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                (
                    group_id,
                    name,
                    pose_json,
                    size.length_mm,
                    size.breadth_mm,
                    notes,
                    int(builtin),
                    created_at or now,
                    updated_at or now,
                ),
            )
        except sqlite3.IntegrityError as exc:
            raise _integrity(exc, f"gesture {name}") from None
        return int(self.cur.lastrowid or 0)

    def insert_keyframe(
        self, animation_id: int, start_s: float, what: str | HandPose | PoseText
    ) -> None:
        if isinstance(what, str):
            gesture_id, pose_json = int(_named_row(self.cur, "gesture", what)["id"]), None
        elif isinstance(what, PoseText):
            gesture_id, pose_json = None, what.text
        else:
            gesture_id, pose_json = None, pose_to_json(what)
        try:
            self.cur.execute(
                "INSERT INTO keyframes (animation_id, start_s, gesture_id, pose_json) "
                "VALUES (?, ?, ?, ?)",
                (animation_id, float(start_s), gesture_id, pose_json),
            )
        except sqlite3.IntegrityError as exc:
            raise _integrity(exc, f"a keyframe at {start_s} s") from None

    def insert_animation(
        self,
        group: str,
        name: str,
        keyframes: Sequence[KeyframeSpec],
        *,
        notes: str,
        hand_size: HandSize,
        kind: AnimationKind = "animation",
        source: str = "",
        tolerance_deg: float | None = None,
        builtin: bool = False,
        created_at: str | None = None,
        updated_at: str | None = None,
    ) -> int:
        resolved = [self._resolve(k) for k in keyframes]
        check_keyframes([Keyframe(t, p) for t, p, _ in resolved])
        gid = self.group_id(group, create=True)
        now = utc_now()
        try:
            self.cur.execute(
                """INSERT INTO animations (group_id, name, notes, hand_length_mm, hand_breadth_mm,
                   builtin, created_at, updated_at, kind, source, tolerance_deg)
                   VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                (
                    gid,
                    name,
                    notes,
                    hand_size.length_mm,
                    hand_size.breadth_mm,
                    int(builtin),
                    created_at or now,
                    updated_at or now,
                    kind,
                    source,
                    tolerance_deg,
                ),
            )
        except sqlite3.IntegrityError as exc:
            raise _integrity(exc, f"animation {group}/{name}") from None
        aid = int(self.cur.lastrowid or 0)
        for start_s, _, stored in resolved:
            self.insert_keyframe(aid, start_s, stored)
        return aid

    def drop_animation_if_exists(self, group: str, name: str) -> None:
        row = self.cur.execute(
            "SELECT a.* FROM animations a JOIN groups gr ON gr.id = a.group_id "
            "WHERE gr.name = ? AND a.name = ?",
            (group, name),
        ).fetchone()
        if row is not None:
            _protect(row, f"animation {group}/{name}", False, "overwritten")
            self.cur.execute("DELETE FROM animations WHERE id = ?", (row["id"],))

    def _resolve(self, spec: KeyframeSpec) -> tuple[float, HandPose, str | HandPose | PoseText]:
        """``(start_s, pose, what to store)`` of a keyframe given in any accepted form."""
        if isinstance(spec, Keyframe):
            return spec.start_s, spec.pose, spec.gesture or spec.pose
        start_s, what = spec
        if isinstance(what, str):
            return (
                float(start_s),
                pose_from_json(_named_row(self.cur, "gesture", what)["pose_json"]),
                what,
            )
        if isinstance(what, HandPose):
            return float(start_s), what, what
        if isinstance(what, PoseText):
            return float(start_s), pose_from_json(what.text), what
        raise DatabaseError(
            f"a keyframe is (start_s, 'GROUP/NAME' or HandPose), got {type(what).__name__}"
        )

    def replace_gesture(
        self, key: str, pose_json: str, size: HandSize, notes: str, updated_at: str | None
    ) -> None:
        row = _changeable_row(self.cur, "gesture", key, "replaced")
        self.cur.execute(
            """UPDATE gestures SET pose_json = ?, hand_length_mm = ?, hand_breadth_mm = ?,
               notes = ?, updated_at = ? WHERE id = ?""",
            (pose_json, size.length_mm, size.breadth_mm, notes, updated_at or utc_now(), row["id"]),
        )

    def set_meta(self, key: str, value: str) -> None:
        _set_meta(self.cur, key, value)

    def meta(self, key: str) -> str | None:
        row = self.cur.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    # Built-in seeding: a user's own item of the same name is never overwritten.
    def ensure_builtin_group(self, name: str, description: str) -> None:
        row = self.cur.execute("SELECT id FROM groups WHERE name = ?", (name,)).fetchone()
        if row is None:
            self.create_group(name, description, builtin=True)
        else:
            self.cur.execute(
                "UPDATE groups SET builtin = 1, description = ? WHERE id = ?", (description, row[0])
            )

    def upsert_builtin_gesture(
        self, group: str, name: str, pose_json: str, size: HandSize, notes: str
    ) -> None:
        gid = self.group_id(group)
        row = self.cur.execute(
            "SELECT * FROM gestures WHERE group_id = ? AND name = ?", (gid, name)
        ).fetchone()
        if row is None:
            self.insert_gesture(gid, name, pose_json, size, notes, builtin=True)
        elif row["builtin"] and (row["pose_json"], row["notes"]) != (pose_json, notes):
            self.cur.execute(
                "UPDATE gestures SET pose_json = ?, notes = ?, hand_length_mm = ?, "
                "hand_breadth_mm = ?, updated_at = ? WHERE id = ?",
                (pose_json, notes, size.length_mm, size.breadth_mm, utc_now(), row["id"]),
            )

    def replace_builtin_animation(
        self, group: str, name: str, keyframes: Sequence[KeyframeSpec], notes: str, size: HandSize
    ) -> None:
        row = self.cur.execute(
            "SELECT a.builtin FROM animations a JOIN groups gr ON gr.id = a.group_id "
            "WHERE gr.name = ? AND a.name = ?",
            (group, name),
        ).fetchone()
        if row is not None and not row[0]:
            return
        self.cur.execute(
            "DELETE FROM animations WHERE builtin = 1 AND name = ? AND group_id = "
            "(SELECT id FROM groups WHERE name = ?)",
            (name, group),
        )
        self.insert_animation(group, name, keyframes, notes=notes, hand_size=size, builtin=True)


def dumps_pretty(document: dict[str, Any]) -> str:
    """JSON text of a document, stable key order, for export files."""
    return json.dumps(document, indent=2, sort_keys=False) + "\n"
