"""Every SQL statement of the store, written once for all backends.

:class:`Tables` runs inside one open transaction of a :class:`~vhand_live.db.backend.Backend`
(``GestureDB`` opens it; seeding and import batch many calls in one). The statements are the
portable subset SQLite and PostgreSQL share, with ``?`` placeholders; columns are read by
name. What differs between engines stays behind the :class:`~vhand_live.db.backend.Session`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any, Final, Literal

import numpy as np

from vhand_live.db.backend import Backend, IntegrityViolation, Row, Session
from vhand_live.db.names import check_name, join_key, split_key
from vhand_live.db.posejson import (
    HandPoses,
    PoseText,
    hand_poses_from_json,
    hand_poses_to_json,
    join_pose_text,
    split_pose_text,
    utc_now,
)
from vhand_live.db.records import (
    Animation,
    AnimationKind,
    Gesture,
    GroupInfo,
    Keyframe,
    SizeSpec,
    check_keyframes,
    row_sizes,
    sizes_of,
    split_hands,
)
from vhand_live.db.schema import MIGRATIONS, SCHEMA_VERSION
from vhand_live.errors import DatabaseError, NotFoundError
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize

# A keyframe's pose: a gesture key, one pose, a {"right": pose, "left": pose} map, or a
# validated pose text (one hand's vhand.pose/1 or the two-hand map, as import has it).
KeyframeWhat = str | HandPose | HandPoses | PoseText
KeyframeSpec = Keyframe | tuple[float, KeyframeWhat]

# The tables in the order their rows can be copied (each refers only to earlier ones).
COPY_ORDER: Final = ("meta", "groups", "gestures", "animations", "keyframes")
# Tables whose ``id`` column numbers new rows.
ID_TABLES: Final = ("groups", "gestures", "animations", "keyframes")

_GESTURE_SELECT: Final = (
    "SELECT g.*, gr.name AS group_name FROM gestures g JOIN groups gr ON gr.id = g.group_id"
)
_ANIMATION_SELECT: Final = (
    "SELECT a.*, gr.name AS group_name FROM animations a JOIN groups gr ON gr.id = a.group_id"
)
# The two kinds of named item in a group, and their tables.
Kind = Literal["gesture", "animation"]
_TABLES: Final[dict[str, str]] = {"gesture": "gestures", "animation": "animations"}


def _integrity(exc: IntegrityViolation, what: str) -> DatabaseError:
    if exc.kind == "unique":
        return DatabaseError(f"{what} already exists")
    if exc.kind == "foreign_key":
        return DatabaseError(f"{what} is still referenced by other records")
    return DatabaseError(f"{what}: {exc}")


def _protect(row: Row, what: str, force: bool, verb: str) -> None:
    if row["builtin"] and not force:
        raise DatabaseError(f"{what} is built in and cannot be {verb} (pass force to do it anyway)")


def _check_index(key: str, index: int, count: int) -> None:
    if not 0 <= index < count:
        raise DatabaseError(f"animation {key} has keyframes 0..{count - 1}, got index {index}")


def _size_from_row(row: Row) -> HandSize:
    return HandSize(float(row["hand_length_mm"]), float(row["hand_breadth_mm"]))


def _pair_size_from_row(row: Row, hands: Sequence[Hand]) -> HandSize | None:
    """The left hand's own size of a two-hand row (None for one hand, or where it was never
    given: then the row's one size is both hands')."""
    if len(hands) != 2 or row["pair_hand_length_mm"] is None:
        return None
    return HandSize(float(row["pair_hand_length_mm"]), float(row["pair_hand_breadth_mm"]))


def _text_hands(pose: str, pair: str | None) -> tuple[Hand, ...]:
    """The hands of a row's two pose columns."""
    if pair is not None:
        return ("right", "left")
    hand: Hand = json.loads(pose).get("hand", "right")
    return (hand,)


def _size_params(
    hands: Sequence[Hand], size: SizeSpec, what: str
) -> tuple[float, float, float | None, float | None]:
    """The four size columns (``hand_*`` then ``pair_hand_*``) of a row holding ``hands``."""
    own, pair = row_sizes(hands, size, what)
    return (
        own.length_mm,
        own.breadth_mm,
        None if pair is None else pair.length_mm,
        None if pair is None else pair.breadth_mm,
    )


def _pose_text(row: Row, pose: str = "pose_json", pair: str = "pair_pose_json") -> str:
    """The pose text (one hand or both) of a row's two pose columns."""
    return join_pose_text(row[pose], row[pair])


def _gesture_from_row(row: Row) -> Gesture:
    poses = hand_poses_from_json(_pose_text(row))
    pose, pair = split_hands(poses)
    return Gesture(
        group=row["group_name"],
        name=row["name"],
        pose=pose,
        hand_size=_size_from_row(row),
        notes=row["notes"],
        builtin=bool(row["builtin"]),
        created_at=row["created_at"],
        updated_at=row["updated_at"],
        pair_pose=pair,
        pair_hand_size=_pair_size_from_row(row, tuple(poses)),
    )


def migrate(backend: Backend) -> None:
    """Create or bring the schema up to :data:`SCHEMA_VERSION`, in one write transaction."""
    with backend.write() as session:
        tables = Tables(session)
        current = tables.schema_version()
        if current > SCHEMA_VERSION:
            raise DatabaseError(
                f"database {backend.location} has schema version {current}, newer than this "
                f"vhand-live understands ({SCHEMA_VERSION}); upgrade vhand-live"
            )
        for migration in MIGRATIONS:
            if migration.version <= current:
                continue
            for statement in migration.statements:
                session.run(backend.adapt_ddl(statement))
            session.run("UPDATE schema_version SET version = ?", (migration.version,))


class Tables:
    """The store's reads and writes inside one open transaction."""

    def __init__(self, session: Session) -> None:
        self.session = session

    # ------------------------------------------------------------------ schema and meta
    def schema_version(self) -> int:
        if not self.session.table_exists("schema_version"):
            return 0
        row = self.session.one("SELECT version FROM schema_version")
        return 0 if row is None else int(row["version"])

    def meta(self, key: str) -> str | None:
        row = self.session.one("SELECT value FROM meta WHERE key = ?", (key,))
        return None if row is None else str(row["value"])

    def set_meta(self, key: str, value: str) -> None:
        self.session.run(
            "INSERT INTO meta (key, value) VALUES (?, ?) "
            "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
            (key, value),
        )

    def orphans(self) -> list[str]:
        """Rows whose references lead nowhere (the engine's foreign keys should prevent it)."""
        checks = {
            "gestures without a group": "SELECT COUNT(*) AS n FROM gestures t "
            "LEFT JOIN groups g ON g.id = t.group_id WHERE g.id IS NULL",
            "animations without a group": "SELECT COUNT(*) AS n FROM animations t "
            "LEFT JOIN groups g ON g.id = t.group_id WHERE g.id IS NULL",
            "keyframes without an animation": "SELECT COUNT(*) AS n FROM keyframes k "
            "LEFT JOIN animations a ON a.id = k.animation_id WHERE a.id IS NULL",
            "keyframes with a missing gesture": "SELECT COUNT(*) AS n FROM keyframes k "
            "LEFT JOIN gestures g ON g.id = k.gesture_id "
            "WHERE k.gesture_id IS NOT NULL AND g.id IS NULL",
        }
        problems = []
        for what, sql in checks.items():
            row = self.session.one(sql)
            if row is not None and int(row["n"]):
                problems.append(f"{int(row['n'])} {what}")
        return problems

    # ------------------------------------------------------------------ whole tables (copy)
    def table_rows(self, table: str) -> tuple[list[str], list[tuple[Any, ...]]]:
        """Column names and every row of one of :data:`COPY_ORDER`, in ``id`` (or key) order."""
        if table not in COPY_ORDER:
            raise DatabaseError(f"no table {table!r} to copy")
        order = "key" if table == "meta" else "id"
        rows = self.session.rows(f"SELECT * FROM {table} ORDER BY {order}")
        if not rows:
            return [], []
        columns = list(rows[0].keys())
        return columns, [tuple(r[c] for c in columns) for r in rows]

    def insert_rows(
        self, table: str, columns: Sequence[str], rows: Sequence[tuple[Any, ...]]
    ) -> None:
        """Insert whole rows (ids included) into one of :data:`COPY_ORDER`."""
        if table not in COPY_ORDER:
            raise DatabaseError(f"no table {table!r} to copy")
        if not all(c.isidentifier() for c in columns):
            raise DatabaseError(f"bad column names for {table}: {list(columns)}")
        marks = ", ".join("?" for _ in columns)
        try:
            self.session.run_many(
                f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({marks})", rows
            )
        except IntegrityViolation as exc:
            raise _integrity(exc, f"a row of {table}") from None

    def is_empty(self) -> bool:
        """True when no table holds a row (meta included)."""
        return all(
            self.session.one(f"SELECT 1 AS found FROM {t} LIMIT 1") is None for t in COPY_ORDER
        )

    # ------------------------------------------------------------------ groups
    def list_groups(self) -> list[GroupInfo]:
        rows = self.session.rows(
            """SELECT g.*, (SELECT COUNT(*) FROM gestures WHERE group_id = g.id) AS ng,
                      (SELECT COUNT(*) FROM animations WHERE group_id = g.id) AS na
               FROM groups g ORDER BY g.name"""
        )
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

    def group_row(self, name: str) -> Row:
        row = self.session.one("SELECT * FROM groups WHERE name = ?", (name,))
        if row is None:
            raise NotFoundError(f"no group {name!r}")
        return row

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
            return self.session.insert(
                "INSERT INTO groups (name, description, builtin, created_at, updated_at) "
                "VALUES (?, ?, ?, ?, ?)",
                (name, description, int(builtin), created_at or now, updated_at or now),
            )
        except IntegrityViolation as exc:
            raise _integrity(exc, f"group {name}") from None

    def group_id(self, name: str, *, create: bool = False) -> int:
        row = self.session.one("SELECT id FROM groups WHERE name = ?", (name,))
        if row is not None:
            return int(row["id"])
        if not create:
            raise NotFoundError(f"no group {name!r}")
        return self.create_group(check_name("group", name))

    def rename_group(self, old: str, new: str, *, force: bool) -> None:
        row = self.group_row(old)
        _protect(row, f"group {old}", force, "renamed")
        try:
            self.session.run(
                "UPDATE groups SET name = ?, updated_at = ? WHERE id = ?",
                (new, utc_now(), row["id"]),
            )
        except IntegrityViolation as exc:
            raise _integrity(exc, f"group {new}") from None

    def delete_group(self, name: str, *, force: bool) -> None:
        row = self.group_row(name)
        _protect(row, f"group {name}", force, "deleted")
        counts = self.session.one(
            """SELECT (SELECT COUNT(*) FROM gestures WHERE group_id = ?) AS ng,
                      (SELECT COUNT(*) FROM animations WHERE group_id = ?) AS na""",
            (row["id"], row["id"]),
        )
        assert counts is not None
        ng, na = int(counts["ng"]), int(counts["na"])
        if (ng or na) and not force:
            raise DatabaseError(
                f"group {name} holds {ng} gesture(s) and {na} animation(s); "
                "delete them first or pass force"
            )
        self.session.run("DELETE FROM animations WHERE group_id = ?", (row["id"],))
        try:
            self.session.run("DELETE FROM gestures WHERE group_id = ?", (row["id"],))
        except IntegrityViolation:
            raise DatabaseError(
                f"gestures of group {name} are used by animations in other groups"
            ) from None
        self.session.run("DELETE FROM groups WHERE id = ?", (row["id"],))

    # ------------------------------------------------------------------ named items
    def named_row(self, kind: Kind, key: str) -> Row:
        """The table row of the gesture or animation at ``GROUP/NAME``; NotFoundError if none."""
        group, name = split_key(key)
        row = self.session.one(
            f"SELECT t.* FROM {_TABLES[kind]} t JOIN groups gr ON gr.id = t.group_id "
            "WHERE gr.name = ? AND t.name = ?",
            (group, name),
        )
        if row is None:
            raise NotFoundError(f"no {kind} {key}")
        return row

    def changeable_row(self, kind: Kind, key: str, verb: str, *, force: bool = False) -> Row:
        """:meth:`named_row` of an item about to be ``verb`` (edited, moved, ...):
        DatabaseError for a built-in one unless ``force``."""
        row = self.named_row(kind, key)
        _protect(row, f"{kind} {key}", force, verb)
        return row

    def move_named(self, kind: Kind, key: str, new_key: str, *, force: bool) -> None:
        """Rename and/or move a gesture or animation to another group (created if needed)."""
        new_group, new_name = split_key(new_key)
        row = self.changeable_row(kind, key, "moved", force=force)
        gid = self.group_id(new_group, create=True)
        try:
            self.session.run(
                f"UPDATE {_TABLES[kind]} SET group_id = ?, name = ?, updated_at = ? WHERE id = ?",
                (gid, new_name, utc_now(), row["id"]),
            )
        except IntegrityViolation as exc:
            raise _integrity(exc, f"{kind} {new_key}") from None

    # ------------------------------------------------------------------ gestures
    def list_gestures(self, group: str | None) -> list[Gesture]:
        sql = f"{_GESTURE_SELECT} {{where}} ORDER BY gr.name, g.name"
        if group is None:
            rows = self.session.rows(sql.format(where=""))
        else:
            gid = self.group_row(group)["id"]
            rows = self.session.rows(sql.format(where="WHERE g.group_id = ?"), (gid,))
        return [_gesture_from_row(r) for r in rows]

    def gesture(self, key: str) -> Gesture | None:
        group, name = split_key(key)
        row = self.session.one(f"{_GESTURE_SELECT} WHERE gr.name = ? AND g.name = ?", (group, name))
        return None if row is None else _gesture_from_row(row)

    def save_gesture(
        self, group: str, name: str, pose_json: str, size: SizeSpec, notes: str, *, overwrite: bool
    ) -> None:
        gid = self.group_id(group, create=True)
        existing = self.session.one(
            "SELECT * FROM gestures WHERE group_id = ? AND name = ?", (gid, name)
        )
        if existing is None:
            self.insert_gesture(gid, name, pose_json, size, notes, builtin=False)
            return
        if not overwrite:
            raise DatabaseError(f"gesture {group}/{name} already exists")
        _protect(existing, f"gesture {group}/{name}", False, "overwritten")
        self._set_gesture(existing["id"], pose_json, size, notes, utc_now())

    def _set_gesture(
        self, gesture_id: int, pose_json: str, size: SizeSpec, notes: str, updated_at: str
    ) -> None:
        pose, pair = split_pose_text(pose_json)
        sizes = _size_params(_text_hands(pose, pair), size, "the gesture")
        self.session.run(
            """UPDATE gestures SET pose_json = ?, pair_pose_json = ?, hand_length_mm = ?,
               hand_breadth_mm = ?, pair_hand_length_mm = ?, pair_hand_breadth_mm = ?,
               notes = ?, updated_at = ? WHERE id = ?""",
            (pose, pair, *sizes, notes, updated_at, gesture_id),
        )

    def update_gesture(
        self,
        key: str,
        *,
        pose: HandPose | HandPoses | None,
        notes: str | None,
        hand_size: SizeSpec | None,
        force: bool,
    ) -> None:
        row = self.changeable_row("gesture", key, "edited", force=force)
        text = _pose_text(row) if pose is None else hand_poses_to_json(pose)
        size = hand_size
        if size is None:
            # each hand keeps its stored size (a hand new to the gesture: the row's size)
            held = _text_hands(row["pose_json"], row["pair_pose_json"])
            stored = sizes_of(held, _size_from_row(row), _pair_size_from_row(row, held))
            hands = _text_hands(*split_pose_text(text))
            size = {h: stored.get(h, _size_from_row(row)) for h in hands}
        self._set_gesture(
            row["id"],
            text,
            size,
            row["notes"] if notes is None else notes,
            utc_now(),
        )

    def delete_gesture(self, key: str, *, force: bool, detach: bool) -> None:
        row = self.changeable_row("gesture", key, "deleted", force=force)
        users = self.session.rows(
            """SELECT DISTINCT gr.name AS grp, a.name AS name FROM keyframes k
               JOIN animations a ON a.id = k.animation_id JOIN groups gr ON gr.id = a.group_id
               WHERE k.gesture_id = ? ORDER BY grp, name""",
            (row["id"],),
        )
        if users and not detach:
            names = ", ".join(join_key(u["grp"], u["name"]) for u in users)
            raise DatabaseError(
                f"gesture {key} is used by animation(s) {names}; pass detach to copy its "
                "pose into them and delete it"
            )
        self.session.run(
            "UPDATE keyframes SET pose_json = ?, pair_pose_json = ?, gesture_id = NULL "
            "WHERE gesture_id = ?",
            (row["pose_json"], row["pair_pose_json"], row["id"]),
        )
        self.session.run("DELETE FROM gestures WHERE id = ?", (row["id"],))

    def insert_gesture(
        self,
        group_id: int,
        name: str,
        pose_json: str,
        size: SizeSpec,
        notes: str,
        *,
        builtin: bool,
        created_at: str | None = None,
        updated_at: str | None = None,
    ) -> int:
        now = utc_now()
        pose, pair = split_pose_text(pose_json)
        sizes = _size_params(_text_hands(pose, pair), size, f"gesture {name}")
        try:
            return self.session.insert(
                """INSERT INTO gestures (group_id, name, pose_json, pair_pose_json,
                   hand_length_mm, hand_breadth_mm, pair_hand_length_mm, pair_hand_breadth_mm,
                   notes, builtin, created_at, updated_at)
                   VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                (
                    group_id,
                    name,
                    pose,
                    pair,
                    *sizes,
                    notes,
                    int(builtin),
                    created_at or now,
                    updated_at or now,
                ),
            )
        except IntegrityViolation as exc:
            raise _integrity(exc, f"gesture {name}") from None

    def replace_gesture(
        self, key: str, pose_json: str, size: SizeSpec, notes: str, updated_at: str | None
    ) -> None:
        row = self.changeable_row("gesture", key, "replaced")
        self._set_gesture(row["id"], pose_json, size, notes, updated_at or utc_now())

    # ------------------------------------------------------------------ animations
    def _animation_from_row(self, row: Row) -> Animation:
        frames = self.session.rows(
            """SELECT k.start_s, k.pose_json AS inline_pose, k.pair_pose_json AS inline_pair,
                      g.pose_json AS gesture_pose, g.pair_pose_json AS gesture_pair,
                      g.name AS gesture_name, gr.name AS gesture_group
               FROM keyframes k LEFT JOIN gestures g ON g.id = k.gesture_id
               LEFT JOIN groups gr ON gr.id = g.group_id
               WHERE k.animation_id = ? ORDER BY k.start_s""",
            (row["id"],),
        )
        keyframes = tuple(
            Keyframe.of_hands(
                float(f["start_s"]),
                hand_poses_from_json(
                    _pose_text(f, "inline_pose", "inline_pair")
                    if f["gesture_name"] is None
                    else _pose_text(f, "gesture_pose", "gesture_pair")
                ),
                None
                if f["gesture_name"] is None
                else join_key(f["gesture_group"], f["gesture_name"]),
            )
            for f in frames
        )
        hands = tuple(keyframes[0].poses) if keyframes else ()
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
            pair_hand_size=_pair_size_from_row(row, hands),
        )

    def list_animations(self, group: str | None) -> list[Animation]:
        if group is None:
            rows = self.session.rows(f"{_ANIMATION_SELECT} ORDER BY gr.name, a.name")
        else:
            gid = self.group_row(group)["id"]
            rows = self.session.rows(
                f"{_ANIMATION_SELECT} WHERE a.group_id = ? ORDER BY a.name", (gid,)
            )
        return [self._animation_from_row(r) for r in rows]

    def animation(self, key: str) -> Animation | None:
        group, name = split_key(key)
        row = self.session.one(
            f"{_ANIMATION_SELECT} WHERE gr.name = ? AND a.name = ?", (group, name)
        )
        return None if row is None else self._animation_from_row(row)

    def _keyframe_rows(self, animation_id: int) -> list[Row]:
        return self.session.rows(
            "SELECT id, start_s FROM keyframes WHERE animation_id = ? ORDER BY start_s",
            (animation_id,),
        )

    def _touch_animation(self, animation_id: int) -> None:
        self.session.run(
            "UPDATE animations SET updated_at = ? WHERE id = ?", (utc_now(), animation_id)
        )

    def insert_keyframe(self, animation_id: int, start_s: float, what: KeyframeWhat) -> None:
        self.insert_keyframes(animation_id, [(start_s, what)])

    def insert_keyframes(
        self, animation_id: int, frames: Sequence[tuple[float, KeyframeWhat]]
    ) -> None:
        """Keyframes of one animation, in one batch (a take has many)."""
        params: list[tuple[int, float, int | None, str | None, str | None]] = []
        for start_s, what in frames:
            gesture_id, pose_json, pair_json = None, None, None
            if isinstance(what, str):
                gesture_id = int(self.named_row("gesture", what)["id"])
            else:
                text = what.text if isinstance(what, PoseText) else hand_poses_to_json(what)
                pose_json, pair_json = split_pose_text(text)
            params.append((animation_id, float(start_s), gesture_id, pose_json, pair_json))
        try:
            self.session.run_many(
                "INSERT INTO keyframes (animation_id, start_s, gesture_id, pose_json, "
                "pair_pose_json) VALUES (?, ?, ?, ?, ?)",
                params,
            )
        except IntegrityViolation as exc:
            at = ", ".join(f"{p[1]}" for p in params[:3])
            raise _integrity(exc, f"a keyframe at {at} s") from None

    def insert_animation(
        self,
        group: str,
        name: str,
        keyframes: Sequence[KeyframeSpec],
        *,
        notes: str,
        hand_size: SizeSpec,
        kind: AnimationKind = "animation",
        source: str = "",
        tolerance_deg: float | None = None,
        builtin: bool = False,
        created_at: str | None = None,
        updated_at: str | None = None,
    ) -> int:
        resolved = [self._resolve(k) for k in keyframes]
        check_keyframes([k for _, k, _ in resolved])
        hands = tuple(resolved[0][1].poses)
        sizes = _size_params(hands, hand_size, f"animation {group}/{name}")
        gid = self.group_id(group, create=True)
        now = utc_now()
        try:
            aid = self.session.insert(
                """INSERT INTO animations (group_id, name, notes, hand_length_mm, hand_breadth_mm,
                   pair_hand_length_mm, pair_hand_breadth_mm, builtin, created_at, updated_at,
                   kind, source, tolerance_deg)
                   VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                (
                    gid,
                    name,
                    notes,
                    *sizes,
                    int(builtin),
                    created_at or now,
                    updated_at or now,
                    kind,
                    source,
                    tolerance_deg,
                ),
            )
        except IntegrityViolation as exc:
            raise _integrity(exc, f"animation {group}/{name}") from None
        self.insert_keyframes(aid, [(start_s, stored) for start_s, _, stored in resolved])
        return aid

    def drop_animation_if_exists(self, group: str, name: str) -> None:
        row = self.session.one(
            "SELECT a.* FROM animations a JOIN groups gr ON gr.id = a.group_id "
            "WHERE gr.name = ? AND a.name = ?",
            (group, name),
        )
        if row is not None:
            _protect(row, f"animation {group}/{name}", False, "overwritten")
            self.session.run("DELETE FROM animations WHERE id = ?", (row["id"],))

    def _resolve(self, spec: KeyframeSpec) -> tuple[float, Keyframe, KeyframeWhat]:
        """``(start_s, keyframe, what to store)`` of a keyframe given in any accepted form."""
        if isinstance(spec, Keyframe):
            if spec.gesture is not None:  # what is stored is the reference: check its hands
                return self._resolve((spec.start_s, spec.gesture))
            return spec.start_s, spec, spec.poses
        start_s, what = spec
        if isinstance(what, str):
            poses = hand_poses_from_json(_pose_text(self.named_row("gesture", what)))
            return float(start_s), Keyframe.of_hands(float(start_s), poses, what), what
        if isinstance(what, (HandPose, Mapping)):
            return float(start_s), Keyframe.of_hands(float(start_s), what), what
        if isinstance(what, PoseText):
            poses = hand_poses_from_json(what.text)
            return float(start_s), Keyframe.of_hands(float(start_s), poses), what
        raise DatabaseError(
            "a keyframe is (start_s, 'GROUP/NAME', a HandPose or a {hand: HandPose} map), "
            f"got {type(what).__name__}"
        )

    def add_keyframe(self, key: str, after: int | None, start_s: float, what: KeyframeWhat) -> None:
        """Insert a keyframe after index ``after`` (``None``: first), between its neighbours;
        it must hold the hands the animation's other keyframes hold."""
        arow = self.changeable_row("animation", key, "edited")
        _, new, _ = self._resolve((start_s, what))
        held = self.animation(key)
        assert held is not None
        if tuple(new.poses) != held.hands:
            raise DatabaseError(
                f"animation {key} holds the {' and '.join(held.hands)} hand; the new keyframe "
                f"holds the {' and '.join(new.poses)} hand"
            )
        times = [float(r["start_s"]) for r in self._keyframe_rows(arow["id"])]
        if after is not None and not 0 <= after < len(times):
            raise DatabaseError(
                f"animation {key} has keyframes 0..{len(times) - 1}; cannot insert after {after}"
            )
        lo = -np.inf if after is None else times[after]
        nxt = 0 if after is None else after + 1
        hi = times[nxt] if nxt < len(times) else np.inf
        if not lo < start_s < hi:
            raise DatabaseError(
                f"a keyframe inserted there must start after {lo} s and before {hi} s, "
                f"got {start_s} s"
            )
        self.insert_keyframe(arow["id"], start_s, what)
        self._touch_animation(arow["id"])

    def delete_keyframe(self, key: str, index: int) -> None:
        arow = self.changeable_row("animation", key, "edited")
        rows = self._keyframe_rows(arow["id"])
        _check_index(key, index, len(rows))
        if len(rows) == 1:
            raise DatabaseError(f"cannot delete the only keyframe of {key}")
        self.session.run("DELETE FROM keyframes WHERE id = ?", (rows[index]["id"],))
        self._touch_animation(arow["id"])

    def set_keyframe_time(self, key: str, index: int, start_s: float) -> None:
        arow = self.changeable_row("animation", key, "edited")
        rows = self._keyframe_rows(arow["id"])
        _check_index(key, index, len(rows))
        lo = float(rows[index - 1]["start_s"]) if index > 0 else -np.inf
        hi = float(rows[index + 1]["start_s"]) if index + 1 < len(rows) else np.inf
        if not (np.isfinite(start_s) and start_s >= 0 and lo < start_s < hi):
            raise DatabaseError(
                f"keyframe {index} of {key} must start after {max(lo, 0.0)} s and before "
                f"{hi} s to keep its place; got {start_s} s"
            )
        self.session.run(
            "UPDATE keyframes SET start_s = ? WHERE id = ?", (start_s, rows[index]["id"])
        )
        self._touch_animation(arow["id"])

    def update_animation(self, key: str, *, notes: str | None, force: bool) -> None:
        arow = self.changeable_row("animation", key, "edited", force=force)
        if notes is not None:
            self.session.run("UPDATE animations SET notes = ? WHERE id = ?", (notes, arow["id"]))
        self._touch_animation(arow["id"])

    def delete_animation(self, key: str, *, force: bool) -> None:
        arow = self.changeable_row("animation", key, "deleted", force=force)
        self.session.run("DELETE FROM animations WHERE id = ?", (arow["id"],))

    # ------------------------------------------------------------------ interchange
    def stored_pose_maps(self) -> tuple[dict[str, Any], dict[str, list[Any]]]:
        gestures = {
            join_key(r["grp"], r["name"]): json.loads(_pose_text(r))
            for r in self.session.rows(
                "SELECT gr.name AS grp, g.name, g.pose_json, g.pair_pose_json FROM gestures g "
                "JOIN groups gr ON gr.id = g.group_id"
            )
        }
        frames: dict[str, list[Any]] = {}
        for r in self.session.rows(
            "SELECT gr.name AS grp, a.name, k.pose_json, k.pair_pose_json FROM keyframes k "
            "JOIN animations a ON a.id = k.animation_id JOIN groups gr ON gr.id = a.group_id "
            "ORDER BY a.id, k.start_s"
        ):
            frames.setdefault(join_key(r["grp"], r["name"]), []).append(
                None if r["pose_json"] is None else json.loads(_pose_text(r))
            )
        return gestures, frames

    # ------------------------------------------------------------------ built-in seeding
    # A user's own item of the same name is never overwritten.
    def ensure_builtin_group(self, name: str, description: str) -> None:
        row = self.session.one("SELECT id FROM groups WHERE name = ?", (name,))
        if row is None:
            self.create_group(name, description, builtin=True)
        else:
            self.session.run(
                "UPDATE groups SET builtin = 1, description = ? WHERE id = ?",
                (description, row["id"]),
            )

    def upsert_builtin_gesture(
        self, group: str, name: str, pose_json: str, size: SizeSpec, notes: str
    ) -> None:
        gid = self.group_id(group)
        row = self.session.one(
            "SELECT * FROM gestures WHERE group_id = ? AND name = ?", (gid, name)
        )
        if row is None:
            self.insert_gesture(gid, name, pose_json, size, notes, builtin=True)
        elif row["builtin"] and (_pose_text(row), row["notes"]) != (pose_json, notes):
            self._set_gesture(row["id"], pose_json, size, notes, utc_now())

    def replace_builtin_animation(
        self, group: str, name: str, keyframes: Sequence[KeyframeSpec], notes: str, size: SizeSpec
    ) -> None:
        row = self.session.one(
            "SELECT a.builtin FROM animations a JOIN groups gr ON gr.id = a.group_id "
            "WHERE gr.name = ? AND a.name = ?",
            (group, name),
        )
        if row is not None and not row["builtin"]:
            return
        self.session.run(
            "DELETE FROM animations WHERE builtin = 1 AND name = ? AND group_id = "
            "(SELECT id FROM groups WHERE name = ?)",
            (name, group),
        )
        self.insert_animation(group, name, keyframes, notes=notes, hand_size=size, builtin=True)
