"""Helpers shared by the database commands (``vhand gestures``, ``animations``, ``spell``) and
the commands that read a pose (``render``, ``keypoints``, ``constraints project``): opening the
database from ``--db``, resolving the names a person typed, reading poses from files and
``--set`` flags, checking them against the joint limits, tables."""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from typing import TYPE_CHECKING, Any, Final

from vhand_live.errors import ConfigError, DatabaseError, VHandError

if TYPE_CHECKING:
    from vhand_live.model.pose import HandPose


DB_HELP: Final = (
    "database: a SQLite file or a postgresql:// URL (default: $VHAND_DB, else vhand.sqlite in "
    "the user data directory)"
)


def add_db_argument(p: argparse.ArgumentParser) -> None:
    """``--db PATH|URL`` (default ``$VHAND_DB`` or the user data directory's vhand.sqlite)."""
    p.add_argument("--db", default=None, metavar="PATH|URL", help=DB_HELP)


def check_output_file(out: str, *, force: bool) -> None:
    """Refuse an output file whose folder is missing (a typo must not create folders) or that
    exists without ``--force`` (as ``render`` and ``plot`` do), before anything is computed."""
    from pathlib import Path

    if out == "-":
        return
    path = Path(out)
    if path.exists() and not force:
        raise ConfigError(f"{out!r} exists; pass --force to overwrite it")
    if not path.parent.is_dir():
        raise ConfigError(f"folder {str(path.parent)!r} does not exist")


# The store speaks of its keyword arguments (``force=True``); a person at the shell needs the
# flag that sets it. (pattern in a store or interchange message, the flag's wording)
_KEYWORD_FLAGS: Final = (
    (re.compile(r"\bpass (force|detach)\b"), r"pass --\1"),
    (re.compile(r"\bon_conflict=(\w+)"), r"--on-conflict \1"),
)


def flag_wording(message: str) -> str:
    """``message`` with the store's keyword arguments named as the command line's flags."""
    for pattern, flag in _KEYWORD_FLAGS:
        message = pattern.sub(flag, message)
    return message


@contextmanager
def open_db(args: argparse.Namespace) -> Iterator[Any]:
    """The database named by ``args.db``, closed afterwards; its errors name the CLI's flags."""
    from vhand_live.db.store import GestureDB

    db = GestureDB.open(args.db)
    try:
        yield db
    except VHandError as exc:
        worded = flag_wording(str(exc))
        if worded == str(exc):
            raise
        raise type(exc)(worded) from None
    finally:
        db.close()


def gesture_key(db: Any, key: str) -> str:
    """The stored gesture ``key`` means (case-insensitive; a typo gets a suggestion)."""
    from vhand_live.db.names import resolve_name

    if db.has_gesture(key):
        return key
    return resolve_name("gesture", key, (g.key for g in db.list_gestures()))


def animation_key(db: Any, key: str) -> str:
    """The stored animation ``key`` means (case-insensitive; a typo gets a suggestion)."""
    from vhand_live.db.names import resolve_name

    if db.has_animation(key):
        return key
    return resolve_name("animation", key, (a.key for a in db.list_animations()))


def group_name(db: Any, name: str) -> str:
    """The stored group ``name`` means (case-insensitive; a typo gets a suggestion)."""
    from vhand_live.db.names import resolve_name

    return resolve_name("group", name, (g.name for g in db.list_groups()))


def new_key(db: Any, key: str) -> str:
    """``GROUP/NAME`` for a new item, with GROUP spelled as an existing group is (a new group
    keeps the spelling given)."""
    from vhand_live.db.names import join_key, split_key
    from vhand_live.errors import NotFoundError

    group, name = split_key(key)
    with suppress(NotFoundError):
        group = group_name(db, group)
    return join_key(group, name)


def _read_text(path: str, what: str) -> str:
    """The text of a file, or of stdin for ``-``."""
    try:
        if path == "-":
            return sys.stdin.read()
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except OSError as exc:
        raise ConfigError(f"cannot read {what}{path!r}: {exc.strerror}") from None


def read_json_file(path: str) -> Any:
    """JSON from a file, or from stdin for ``-``."""
    text = _read_text(path, "")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path!r} is not valid JSON: {exc}") from None


def read_pose_file(path: str, *, many: bool = False, hand: str | None = None) -> HandPose:
    """The pose(s) in a file (``-`` = stdin), in any of the shapes vhand writes.

    Accepted: a ``vhand.pose/1`` map (missing angles are 0); a gesture as ``vhand gestures show
    --json`` prints it (its ``pose``); a ``vhand.gestures/1`` export document holding one
    gesture. With ``many``, also a JSON list of those, or JSON lines (``vhand animations play``),
    one pose per item. A two-hand item (a two-hand gesture's ``poses``, or a ``{"right": POSE,
    "left": POSE}`` map) gives its ``hand`` side; without ``hand`` it is refused, naming
    ``--hand``.
    """
    from vhand_live.model.pose import HandPose

    text = _read_text(path, "pose file ")
    try:
        items = [json.loads(text)]
    except json.JSONDecodeError as exc:
        lines = [line for line in text.splitlines() if line.strip()]
        if not (many and len(lines) > 1):
            raise ConfigError(f"pose file {path!r} is not JSON: {exc}") from None
        try:
            items = [json.loads(line) for line in lines]
        except json.JSONDecodeError as line_exc:
            raise ConfigError(
                f"pose file {path!r} is neither JSON nor JSON lines: {line_exc}"
            ) from None
    if many and len(items) == 1 and isinstance(items[0], list):
        items = items[0]
    if not items:
        raise ConfigError(f"pose file {path!r} holds an empty list")
    if not many and len(items) != 1:
        raise ConfigError(f"pose file {path!r} holds {len(items)} poses; one is expected here")
    return HandPose.concatenate(
        pose_from_document(item, f"pose file {path!r}", hand=hand) for item in items
    )


def _one_side(data: Mapping[str, Any], where: str, hand: str | None) -> Mapping[str, Any]:
    """The ``hand`` side of a two-hand map (a gesture's ``poses``, or ``{"right": POSE, "left":
    POSE}`` as ``vhand render --pose`` and the ``hands`` message hold them); ``data`` itself
    when it is not one."""
    pair = data.get("poses") if "angles_deg" not in data and "pose" not in data else None
    if not isinstance(pair, Mapping) and "angles_deg" not in data and "pose" not in data:
        pair = data
    if not isinstance(pair, Mapping):
        return data
    sides = {s: pair[s] for s in ("right", "left") if isinstance(pair.get(s), Mapping)}
    if not sides:
        return data
    if hand is None:
        if len(sides) == 1:
            return next(iter(sides.values()))
        raise ConfigError(
            f"{where}: holds two hands (right, left); choose one with --hand right or --hand left"
        )
    if hand not in sides:
        raise ConfigError(f"{where}: holds no {hand} hand, only the {', '.join(sides)} one")
    return sides[hand]


def pose_from_document(data: Any, where: str, *, hand: str | None = None) -> HandPose:
    """One pose from a ``vhand.pose/1`` map, a gesture map or a one-gesture export document
    (of a two-hand one, its ``hand`` side)."""
    from vhand_live.db.interchange import DOCUMENT_SCHEMA
    from vhand_live.model.pose import HandPose

    shape = (
        "expected a vhand.pose/1 map (with angles_deg), a gesture as `vhand gestures show "
        f"--json` prints it, or a {DOCUMENT_SCHEMA} document holding one gesture"
    )
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: {shape}; got a JSON {type(data).__name__}")
    if data.get("schema") == DOCUMENT_SCHEMA:
        gestures = data.get("gestures")
        if not isinstance(gestures, list) or len(gestures) != 1:
            count = len(gestures) if isinstance(gestures, list) else 0
            keys = [
                f"{g.get('group')}/{g.get('name')}"
                for g in (gestures if isinstance(gestures, list) else [])[:4]
                if isinstance(g, Mapping)
            ]
            listed = f" ({', '.join(keys)}{', ...' if count > 4 else ''})" if keys else ""
            raise ConfigError(
                f"{where}: the {DOCUMENT_SCHEMA} document holds {count} gestures{listed}; "
                "export just one (vhand gestures export GROUP/NAME --out FILE)"
            )
        data = gestures[0]
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where}: the document's gesture is not a map")
    data = _one_side(data, where, hand)
    if "angles_deg" not in data and isinstance(data.get("pose"), Mapping):
        data = data["pose"]
    if "angles_deg" not in data:
        found = ", ".join(sorted(str(k) for k in data)[:8]) or "none"
        raise ConfigError(f"{where}: {shape}; got a map with keys: {found}")
    try:
        return HandPose.from_dict(data, partial=True)
    except VHandError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def check_joint_limits(pose: HandPose, base: HandPose | None, *, force: bool) -> None:
    """Refuse angles outside the static joint limits (the constraint engine's defaults, sourced
    in hand_reference.yaml) unless ``force``; only angles that differ from ``base`` are judged,
    so a gesture stored earlier with ``--force`` can still be edited elsewhere."""
    import numpy as np

    from vhand_live.constraints.config import DEFAULT_LIMITS_DEG
    from vhand_live.model.dofs import DOF_NAMES

    if force:
        return
    angles = pose.angles_deg[0]
    changed = (
        np.ones(len(DOF_NAMES), dtype=bool)
        if base is None
        else ~np.isclose(angles, base.angles_deg[0], rtol=0.0, atol=1e-9)
    )
    outside = [
        f"{name}={angles[i]:g} (limits {lo:g}..{hi:g})"
        for i, name in enumerate(DOF_NAMES)
        for lo, hi in [DEFAULT_LIMITS_DEG[name]]
        if changed[i] and not lo <= angles[i] <= hi
    ]
    if outside:
        raise ConfigError(
            f"outside the joint limits, degrees: {', '.join(outside)}; "
            "pass --force to store it anyway"
        )


def parse_settings(items: Sequence[str]) -> dict[str, float]:
    """``["index_mcp_flex=40", ...]`` -> ``{"index_mcp_flex": 40.0}`` (names checked later)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(
                f"--set expects DOF=DEGREES (e.g. index_mcp_flex=40), got {item!r}"
            ) from None
    return out


def table(rows: Sequence[Sequence[object]], headers: Sequence[str]) -> str:
    """A plain text table with columns padded to their widest cell."""
    cells = [[str(h) for h in headers], *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def first_line(text: str, width: int = 60) -> str:
    """The first line of ``text``, shortened to ``width``."""
    line = text.splitlines()[0] if text else ""
    return line if len(line) <= width else line[: width - 3] + "..."


def print_json(value: Any) -> None:
    """Machine-readable output for ``--json``."""
    print(json.dumps(value, indent=2))


def do_export(db: Any, items: Sequence[str], out: str, builtins: bool) -> dict[str, int]:
    """Write a ``vhand.gestures/1`` document of ``items`` to ``out`` (``-`` = stdout)."""
    from vhand_live.db.store import dumps_pretty

    doc = db.export_data(items, include_builtins=builtins)
    text = dumps_pretty(doc)
    if out == "-":
        sys.stdout.write(text)
    else:
        try:
            with open(out, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise DatabaseError(f"cannot write {out!r}: {exc.strerror}") from None
    return {
        "groups": len(doc["groups"]),
        "gestures": len(doc["gestures"]),
        "animations": len(doc["animations"]),
    }


_SIZE_RE: Final = re.compile(r"\s*(\d+(?:\.\d*)?)\s*[x×]\s*(\d+(?:\.\d*)?)\s*(?:mm)?\s*", re.I)


def parse_hand_size(text: str | None, flag: str = "--hand-size") -> Any:
    """The :class:`HandSize` of a ``--hand-size`` / ``--size`` value: a preset (``female-p50``)
    or ``LENGTHxBREADTH`` in mm (``180x80``); ``None`` stays ``None`` (the default size)."""
    from vhand_live.model.skeleton import HAND_SIZE_PRESETS, HandSize, hand_size

    if text is None:
        return None
    match = _SIZE_RE.fullmatch(text)
    try:
        if match:
            return HandSize(float(match[1]), float(match[2]))
        return hand_size(text.strip())
    except ConfigError as exc:
        if match:
            raise ConfigError(f"{flag}: {exc}") from None
        raise ConfigError(
            f"{flag} expects a preset ({', '.join(HAND_SIZE_PRESETS)}) or LENGTHxBREADTH in mm "
            f"(e.g. 180x80), got {text!r}"
        ) from None
