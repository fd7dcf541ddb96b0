"""The database schema and its migrations.

The schema version lives in the ``schema_version`` table (one row), not in an engine-specific
pragma, and every statement here is written in SQLite's dialect of plain SQL; each backend's
``adapt_ddl`` runs it in its own (for PostgreSQL: an identity column for ``INTEGER PRIMARY
KEY``, 64-bit numbers, the "C" collation; see :mod:`vhand_live.db.postgres_backend`), so a lab
server holds the same layout.

Each migration moves the schema from ``version - 1`` to ``version`` and runs inside the same
transaction as the version bump: a database is always at one whole version.

Tables
------
``groups``      gesture groups (categories); a name is unique.
``gestures``    a pose (``vhand.pose/1`` JSON), hand size, notes; name unique within its group.
``animations``  a name unique within its group; ``kind`` = ``animation`` or ``take``.
``keyframes``   (animation, start time) unique; refers to a gesture or holds an inline pose,
                exactly one of the two. A gesture in use by a keyframe cannot be deleted.
                Migration 3 adds ``pair_pose_json`` to both: NULL for one hand (``pose_json``
                holds it, right or left as its ``hand`` says, so every older row reads as
                that hand); for both hands ``pose_json`` holds the right hand and
                ``pair_pose_json`` the left (a keyframe that refers to a gesture has neither).
                Migration 4 gives each hand of a two-hand gesture or animation its own size:
                ``pair_hand_length_mm`` / ``pair_hand_breadth_mm`` hold the left hand's (NULL
                for one hand; ``hand_length_mm`` / ``hand_breadth_mm`` stay the right hand's,
                or the only hand's). It fills them for the two-hand rows it finds with the
                row's one size, so nothing changes for them until a hand is given its own.
``meta``        key/value facts about the database (e.g. which built-in set was seeded).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final


@dataclass(frozen=True)
class Migration:
    """SQL statements that take the schema from ``version - 1`` to ``version``."""

    version: int
    description: str
    statements: tuple[str, ...]


MIGRATIONS: Final[tuple[Migration, ...]] = (
    Migration(
        1,
        "groups, gestures, animations with keyframes",
        (
            "CREATE TABLE schema_version (version INTEGER NOT NULL)",
            "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
            """CREATE TABLE groups (
                id INTEGER PRIMARY KEY,
                name TEXT NOT NULL UNIQUE,
                description TEXT NOT NULL DEFAULT '',
                builtin INTEGER NOT NULL DEFAULT 0 CHECK (builtin IN (0, 1)),
                created_at TEXT NOT NULL,
                updated_at TEXT NOT NULL
            )""",
            """CREATE TABLE gestures (
                id INTEGER PRIMARY KEY,
                group_id INTEGER NOT NULL REFERENCES groups(id) ON DELETE RESTRICT,
                name TEXT NOT NULL,
                pose_json TEXT NOT NULL,
                hand_length_mm REAL NOT NULL,
                hand_breadth_mm REAL NOT NULL,
                notes TEXT NOT NULL DEFAULT '',
                builtin INTEGER NOT NULL DEFAULT 0 CHECK (builtin IN (0, 1)),
                created_at TEXT NOT NULL,
                updated_at TEXT NOT NULL,
                UNIQUE (group_id, name)
            )""",
            """CREATE TABLE animations (
                id INTEGER PRIMARY KEY,
                group_id INTEGER NOT NULL REFERENCES groups(id) ON DELETE RESTRICT,
                name TEXT NOT NULL,
                notes TEXT NOT NULL DEFAULT '',
                hand_length_mm REAL NOT NULL,
                hand_breadth_mm REAL NOT NULL,
                builtin INTEGER NOT NULL DEFAULT 0 CHECK (builtin IN (0, 1)),
                created_at TEXT NOT NULL,
                updated_at TEXT NOT NULL,
                UNIQUE (group_id, name)
            )""",
            """CREATE TABLE keyframes (
                id INTEGER PRIMARY KEY,
                animation_id INTEGER NOT NULL REFERENCES animations(id) ON DELETE CASCADE,
                start_s REAL NOT NULL CHECK (start_s >= 0),
                gesture_id INTEGER REFERENCES gestures(id) ON DELETE RESTRICT,
                pose_json TEXT,
                CHECK ((gesture_id IS NULL) <> (pose_json IS NULL)),
                UNIQUE (animation_id, start_s)
            )""",
            "CREATE INDEX keyframes_by_gesture ON keyframes (gesture_id)",
            "INSERT INTO schema_version (version) VALUES (0)",
        ),
    ),
    Migration(
        2,
        "takes: captured streams stored as animations",
        (
            "ALTER TABLE animations ADD COLUMN kind TEXT NOT NULL DEFAULT 'animation'"
            " CHECK (kind IN ('animation', 'take'))",
            "ALTER TABLE animations ADD COLUMN source TEXT NOT NULL DEFAULT ''",
            "ALTER TABLE animations ADD COLUMN tolerance_deg REAL",
        ),
    ),
    Migration(
        3,
        "two hands: gestures and inline keyframes may hold a left hand beside the right",
        (
            "ALTER TABLE gestures ADD COLUMN pair_pose_json TEXT",
            "ALTER TABLE keyframes ADD COLUMN pair_pose_json TEXT",
        ),
    ),
    Migration(
        4,
        "two hands: the left hand of a two-hand gesture or animation keeps its own size",
        (
            "ALTER TABLE gestures ADD COLUMN pair_hand_length_mm REAL",
            "ALTER TABLE gestures ADD COLUMN pair_hand_breadth_mm REAL",
            "ALTER TABLE animations ADD COLUMN pair_hand_length_mm REAL",
            "ALTER TABLE animations ADD COLUMN pair_hand_breadth_mm REAL",
            # a two-hand row stored before this held one size for both hands: the left keeps it
            "UPDATE gestures SET pair_hand_length_mm = hand_length_mm,"
            " pair_hand_breadth_mm = hand_breadth_mm WHERE pair_pose_json IS NOT NULL",
            # an animation's hands are its keyframes' (inline, or the gesture they refer to)
            """UPDATE animations SET pair_hand_length_mm = hand_length_mm,
               pair_hand_breadth_mm = hand_breadth_mm
               WHERE EXISTS (SELECT 1 FROM keyframes k
                             LEFT JOIN gestures g ON g.id = k.gesture_id
                             WHERE k.animation_id = animations.id
                             AND (k.pair_pose_json IS NOT NULL OR g.pair_pose_json IS NOT NULL))""",
        ),
    ),
)
SCHEMA_VERSION: Final = MIGRATIONS[-1].version
