"""The gesture and animation database (paper sections 4.4 and 5): the :class:`GestureDB` facade.

One :class:`GestureDB` per process (or per thread that needs its own); it is safe to share
between threads, and several processes may use the same database at once. Every change is one
transaction: a crash or a kill leaves either the whole change or none of it, writers take
their turn, and a reader sees one consistent snapshot.

Where the database is (:mod:`vhand_live.db.location`): a SQLite file path or a
``postgresql://`` URL, given explicitly, else ``$VHAND_DB``, else ``vhand.sqlite`` in the user
data directory. A config file passes its ``[database] url`` or ``path``.

The layers below, each with one job: :mod:`~vhand_live.db.tables` holds every SQL statement
(portable, written once); a :class:`~vhand_live.db.backend.Backend` runs them on one engine
(:mod:`~vhand_live.db.sqlite_backend`, :mod:`~vhand_live.db.postgres_backend`);
:mod:`~vhand_live.db.posejson` writes poses as text; :mod:`~vhand_live.db.reduction` turns a
captured stream into keyframes. This module validates, opens transactions and returns records.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from vhand_live.db.backend import Backend
from vhand_live.db.engines import open_backend
from vhand_live.db.location import DB_ENV, default_db_path, default_target
from vhand_live.db.names import check_name, join_key, split_key
from vhand_live.db.posejson import (
    HandPoses,
    PoseText,
    dumps_pretty,
    hand_poses_to_json,
    held_hands,
    pose_from_json,
    pose_to_json,
    utc_now,
)
from vhand_live.db.records import (
    Animation,
    Gesture,
    GroupInfo,
    SizeSpec,
    default_hand_size,
    sizes_for,
)
from vhand_live.db.tables import KeyframeSpec, KeyframeWhat, Tables, migrate
from vhand_live.errors import DatabaseError, NotFoundError
from vhand_live.model.pose import HandPose

__all__ = [
    "DB_ENV",
    "GestureDB",
    "KeyframeSpec",
    "PoseText",
    "default_db_path",
    "dumps_pretty",
    "pose_from_json",
    "pose_to_json",
    "utc_now",
]


class GestureDB:
    """Gesture groups, gestures, animations and takes in one database.

    Open with :meth:`open`; close with :meth:`close` or use as a context manager. Built-in
    gestures (the ASL set and the basic gestures) are seeded on first use and refuse to be
    deleted, renamed or edited unless ``force=True``.
    """

    def __init__(self, backend: Backend) -> None:
        self._db = backend

    # ------------------------------------------------------------------ lifecycle
    @classmethod
    def open(cls, path: str | os.PathLike[str] | None = None, *, seed: bool = True) -> GestureDB:
        """Open (and create or migrate) the database; seed the built-ins unless ``seed=False``.

        ``path`` is a SQLite file or a ``postgresql://user@host/dbname`` URL; it defaults to
        ``$VHAND_DB`` (either form), else the user data dir's ``vhand.sqlite``.
        """
        db = cls(open_backend(path if path is not None else default_target()))
        try:
            migrate(db._db)
            if seed:
                from vhand_live.db.builtins import seed_builtins

                seed_builtins(db)
        except BaseException:
            db.close()
            raise
        return db

    @property
    def engine(self) -> str:
        """``"sqlite"`` or ``"postgresql"``."""
        return self._db.engine

    @property
    def location(self) -> str:
        """Where the database is: the SQLite file, or the URL without its password."""
        return self._db.location

    @property
    def path(self) -> Path:
        """The SQLite database file (a PostgreSQL database has none: see :attr:`location`)."""
        file = getattr(self._db, "path", None)
        if not isinstance(file, Path):
            raise DatabaseError(f"{self.location} is a {self.engine} database, not a file")
        return file

    def close(self) -> None:
        """Close the connection (committed data is already durable)."""
        self._db.close()

    def __enter__(self) -> GestureDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def schema_version(self) -> int:
        """The schema version of the open database."""
        with self._db.read() as s:
            return Tables(s).schema_version()

    def meta(self, key: str) -> str | None:
        """A value from the ``meta`` table."""
        with self._db.read() as s:
            return Tables(s).meta(key)

    def set_meta(self, key: str, value: str) -> None:
        """Store a value in the ``meta`` table."""
        with self._db.write() as s:
            Tables(s).set_meta(key, value)

    @contextmanager
    def transaction(self) -> Iterator[Tables]:
        """Several changes as one transaction (used by seeding, import and copy)."""
        with self._db.write() as s:
            yield Tables(s)

    @contextmanager
    def snapshot(self) -> Iterator[Tables]:
        """Several reads from one consistent snapshot (used by copy)."""
        with self._db.read() as s:
            yield Tables(s)

    def restart_ids(self, tables: Tables, table: str) -> None:
        """After a copy wrote explicit ids into ``table``, let new rows number after them."""
        self._db.restart_ids(tables.session, table)

    def integrity_check(self) -> str:
        """The engine's own check plus the store's references: ``"ok"`` when sound."""
        with self._db.read() as s:
            problems = self._db.engine_check(s) + Tables(s).orphans()
        return "ok" if not problems else "; ".join(problems)

    # ------------------------------------------------------------------ groups
    def list_groups(self) -> list[GroupInfo]:
        """All groups with their gesture and animation counts, by name."""
        with self._db.read() as s:
            return Tables(s).list_groups()

    def create_group(self, name: str, description: str = "") -> None:
        """A new, empty group."""
        check_name("group", name)
        with self._db.write() as s:
            Tables(s).create_group(name, description)

    def rename_group(self, old: str, new: str, *, force: bool = False) -> None:
        """Rename a group (its gestures and animations go with it)."""
        check_name("group", new)
        with self._db.write() as s:
            Tables(s).rename_group(old, new, force=force)

    def delete_group(self, name: str, *, force: bool = False) -> None:
        """Delete an empty group; with ``force`` also its gestures and animations."""
        with self._db.write() as s:
            Tables(s).delete_group(name, force=force)

    # ------------------------------------------------------------------ gestures
    def list_gestures(self, group: str | None = None) -> list[Gesture]:
        """Gestures of one group (or of all), ordered by group then name."""
        with self._db.read() as s:
            return Tables(s).list_gestures(group)

    def get_gesture(self, key: str) -> Gesture:
        """The gesture at ``GROUP/NAME``; :class:`NotFoundError` if there is none."""
        with self._db.read() as s:
            found = Tables(s).gesture(key)
        if found is None:
            raise NotFoundError(f"no gesture {key}")
        return found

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
        pose: HandPose | HandPoses,
        *,
        notes: str = "",
        hand_size: SizeSpec | None = None,
        overwrite: bool = False,
    ) -> Gesture:
        """Store a new gesture (creating its group if needed) and return it.

        ``pose`` is one hand's pose (right or left) or ``{"right": pose, "left": pose}`` for a
        two-hand gesture; ``hand_size`` one size for its hands (default: the default size) or
        ``{"right": size, "left": size}``, each hand's own. An existing ``GROUP/NAME`` is an
        error unless ``overwrite`` (built-ins stay protected).
        """
        check_name("group", group)
        check_name("gesture", name)
        pose_json = hand_poses_to_json(pose)
        hands = held_hands(pose)  # (checked by hand_poses_to_json)
        size = sizes_for(hands, hand_size, f"gesture {group}/{name}")
        with self._db.write() as s:
            Tables(s).save_gesture(group, name, pose_json, size, notes, overwrite=overwrite)
        return self.get_gesture(join_key(group, name))

    def update_gesture(
        self,
        key: str,
        *,
        pose: HandPose | HandPoses | None = None,
        notes: str | None = None,
        hand_size: SizeSpec | None = None,
        force: bool = False,
    ) -> Gesture:
        """Change a gesture's pose (one hand or a ``{"right", "left"}`` map), notes or hand
        size (one for its hands or one per hand; None keeps each hand's), animations that use
        it follow."""
        with self._db.write() as s:
            Tables(s).update_gesture(key, pose=pose, notes=notes, hand_size=hand_size, force=force)
        return self.get_gesture(key)

    def move_gesture(self, key: str, new_key: str, *, force: bool = False) -> Gesture:
        """Rename and/or move a gesture to another group (created if needed)."""
        split_key(new_key)  # a malformed key is refused before the write lock is taken
        with self._db.write() as s:
            Tables(s).move_named("gesture", key, new_key, force=force)
        return self.get_gesture(new_key)

    def delete_gesture(self, key: str, *, force: bool = False, detach: bool = False) -> None:
        """Delete a gesture.

        A gesture that animations use is kept unless ``detach``: then each keyframe that
        refers to it gets a copy of its pose first, so the animations play on unchanged.
        """
        with self._db.write() as s:
            Tables(s).delete_gesture(key, force=force, detach=detach)

    # ------------------------------------------------------------------ animations
    def list_animations(self, group: str | None = None) -> list[Animation]:
        """Animations (and takes) of one group or of all, by group then name."""
        with self._db.read() as s:
            return Tables(s).list_animations(group)

    def get_animation(self, key: str) -> Animation:
        """The animation at ``GROUP/NAME``, keyframes resolved; :class:`NotFoundError` if none."""
        with self._db.read() as s:
            found = Tables(s).animation(key)
        if found is None:
            raise NotFoundError(f"no animation {key}")
        return found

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
        hand_size: SizeSpec | None = None,
        overwrite: bool = False,
    ) -> Animation:
        """Store an animation from keyframes given as :class:`Keyframe` or
        ``(start_s, "GROUP/NAME" | pose | {"right": pose, "left": pose})``; a gesture key is
        stored as a reference. Every keyframe holds the same hand or hands; ``hand_size`` is
        one size for them or ``{"right": size, "left": size}``."""
        check_name("group", group)
        check_name("animation", name)
        with self._db.write() as s:
            t = Tables(s)
            if overwrite:
                t.drop_animation_if_exists(group, name)
            t.insert_animation(
                group,
                name,
                keyframes,
                notes=notes,
                hand_size=default_hand_size() if hand_size is None else hand_size,
            )
        return self.get_animation(join_key(group, name))

    def save_take(
        self,
        group: str,
        name: str,
        times_s: Sequence[float] | np.ndarray,
        poses: HandPose | HandPoses,
        *,
        tolerance_deg: float = 1.0,
        tolerance_m: float = 0.001,
        source: str = "",
        notes: str = "",
        hand_size: SizeSpec | None = None,
        overwrite: bool = False,
    ) -> Animation:
        """Store a captured stream as an animation of its reduced keyframes.

        ``poses`` is one hand's batch, or ``{"right": batch, "left": batch}`` on the same times
        for a two-hand take (two hands' own streams are put on one timeline by
        :func:`~vhand_live.db.reduction.merge_hand_streams`); its keyframes then hold both, and
        ``hand_size`` may give each hand's own (``{"right": size, "left": size}``).

        Times are shifted so the take starts at 0; a frame stamped at or before an earlier
        one (clock jitter) is dropped; frames that interpolation reproduces within
        ``tolerance_deg`` (angles and root rotation) and ``tolerance_m`` (root position) are
        dropped (see :mod:`vhand_live.db.reduction`).
        """
        from vhand_live.db.reduction import take_keyframes

        check_name("group", group)
        check_name("take", name)
        hands = held_hands(poses)
        size = sizes_for(hands, hand_size, f"take {group}/{name}")  # before the reduction
        frames = take_keyframes(
            times_s, poses, tolerance_deg, tolerance_m, label=f"take {group}/{name}"
        )
        with self._db.write() as s:
            t = Tables(s)
            if overwrite:
                t.drop_animation_if_exists(group, name)
            t.insert_animation(
                group,
                name,
                frames,
                notes=notes,
                hand_size=size,
                kind="take",
                source=source,
                tolerance_deg=tolerance_deg,
            )
        return self.get_animation(join_key(group, name))

    def insert_keyframe(
        self, key: str, after: int | None, start_s: float, what: KeyframeWhat
    ) -> Animation:
        """Insert a keyframe after keyframe index ``after`` (``None``: at the beginning).

        ``start_s`` must fall strictly between the neighbours' start times.
        """
        with self._db.write() as s:
            Tables(s).add_keyframe(key, after, start_s, what)
        return self.get_animation(key)

    def delete_keyframe(self, key: str, index: int) -> Animation:
        """Delete keyframe ``index`` (the last one cannot be deleted: delete the animation)."""
        with self._db.write() as s:
            Tables(s).delete_keyframe(key, index)
        return self.get_animation(key)

    def set_keyframe_time(self, key: str, index: int, start_s: float) -> Animation:
        """Change keyframe ``index``'s start time (it must stay between its neighbours)."""
        with self._db.write() as s:
            Tables(s).set_keyframe_time(key, index, start_s)
        return self.get_animation(key)

    def update_animation(self, key: str, *, notes: str | None = None, force: bool = False) -> None:
        """Change an animation's notes."""
        with self._db.write() as s:
            Tables(s).update_animation(key, notes=notes, force=force)

    def move_animation(self, key: str, new_key: str, *, force: bool = False) -> Animation:
        """Rename and/or move an animation to another group (created if needed)."""
        split_key(new_key)  # a malformed key is refused before the write lock is taken
        with self._db.write() as s:
            Tables(s).move_named("animation", key, new_key, force=force)
        return self.get_animation(new_key)

    def delete_animation(self, key: str, *, force: bool = False) -> None:
        """Delete an animation and its keyframes (the gestures it used stay)."""
        with self._db.write() as s:
            Tables(s).delete_animation(key, force=force)

    # ------------------------------------------------------------------ interchange
    def stored_pose_maps(self) -> tuple[dict[str, Any], dict[str, list[Any]]]:
        """The poses exactly as stored (``vhand.pose/1`` maps), for lossless export.

        Returns ``{gesture key: pose map}`` and ``{animation key: [inline pose map or None
        per keyframe, in time order]}``; a two-hand pose map is ``{"right": ..., "left":
        ...}``. (Loading a pose re-normalises its quaternion, which
        may move its last bit; exporting the stored text never does.)
        """
        with self._db.read() as s:
            return Tables(s).stored_pose_maps()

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
