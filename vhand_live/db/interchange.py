"""Import and export of groups, gestures and animations as ``vhand.gestures/1`` JSON.

The document (all values plain JSON)::

    {"schema": "vhand.gestures/1", "exported_at": ISO-8601,
     "groups":     [{"name", "description", "builtin", "created_at", "updated_at"}],
     "gestures":   [{"group", "name", "pose": vhand.pose/1, "hand_size": {"length_mm",
                     "breadth_mm"}, "notes", "builtin", "created_at", "updated_at"}],
     "animations": [{"group", "name", "kind": "animation"|"take", "source", "tolerance_deg",
                     "notes", "hand_size", "builtin", "created_at", "updated_at",
                     "keyframes": [{"start_s", "gesture": "GROUP/NAME"} | {"start_s", "pose"}]}]}

A two-hand gesture or inline keyframe carries ``"poses": {"right": vhand.pose/1, "left":
vhand.pose/1}`` in place of ``"pose"`` (each with its own root); a one-hand item keeps
``"pose"``, so documents written before two hands import unchanged and a one-hand reader of a
new document still finds its ``pose``. Import takes either field (``poses`` with one hand is a
one-hand item). A two-hand gesture or animation also carries ``"hand_sizes": {"right":
{"length_mm", "breadth_mm"}, "left": {...}}``, each hand's own size, beside ``hand_size`` (the
right hand's, as a one-hand reader expects); a document without it (written before hands had
their own sizes) gives both hands its ``hand_size``.

Export then import reproduces every field, timestamps included: poses are exported as the
stored text (floats in Python's shortest round-trip repr) and imported without re-normalising,
so they come back bit for bit.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

from vhand_live.checks import (
    check_bool,
    check_choice,
    check_list,
    check_map,
    check_number,
    check_str,
    raising,
)
from vhand_live.db.names import check_name, join_key, split_key
from vhand_live.db.posejson import (
    HANDS,
    HandPoses,
    PoseText,
    hand_poses_from_json,
    is_two_hand_map,
)
from vhand_live.db.records import Animation, Gesture, Keyframe, SizeSpec, first_size
from vhand_live.errors import DatabaseError, NotFoundError, VHandError
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize

if TYPE_CHECKING:
    from vhand_live.db.store import GestureDB

DOCUMENT_SCHEMA: Final = "vhand.gestures/1"
CONFLICT_POLICIES: Final = ("error", "skip", "replace")


def _size_dict(size: HandSize) -> dict[str, float]:
    return {"length_mm": size.length_mm, "breadth_mm": size.breadth_mm}


def sizes_entry(sizes: Mapping[Hand, HandSize]) -> dict[str, Any]:
    """``{"hand_size": ...}`` of one hand, and ``"hand_sizes"`` per hand too for two (the
    right hand's size stays ``hand_size``, so a one-hand reader finds what it always did)."""
    entry: dict[str, Any] = {"hand_size": _size_dict(first_size(sizes))}
    if len(sizes) == 2:
        entry["hand_sizes"] = {hand: _size_dict(sizes[hand]) for hand in HANDS}
    return entry


def poses_entry(poses: HandPoses) -> dict[str, Any]:
    """``{"pose": ...}`` of one hand or ``{"poses": {"right": ..., "left": ...}}`` of both."""
    if len(poses) == 1:
        return {"pose": next(iter(poses.values())).to_dict(0)}
    return {"poses": {hand: poses[hand].to_dict(0) for hand in HANDS}}


def _stored_entry(stored: Any) -> dict[str, Any]:
    """:func:`poses_entry` of a pose map as the store holds it (one hand, or a two-hand map)."""
    return {"poses": stored} if is_two_hand_map(stored) else {"pose": stored}


def gesture_to_dict(g: Gesture) -> dict[str, Any]:
    """One gesture as its document entry."""
    return {
        "group": g.group,
        "name": g.name,
        **poses_entry(g.poses),
        **sizes_entry(g.hand_sizes),
        "notes": g.notes,
        "builtin": g.builtin,
        "created_at": g.created_at,
        "updated_at": g.updated_at,
    }


def animation_to_dict(a: Animation) -> dict[str, Any]:
    """One animation as its document entry (keyframes by reference where they have one)."""
    return {
        "group": a.group,
        "name": a.name,
        "kind": a.kind,
        "source": a.source,
        "tolerance_deg": a.tolerance_deg,
        "notes": a.notes,
        **sizes_entry(a.hand_sizes),
        "builtin": a.builtin,
        "created_at": a.created_at,
        "updated_at": a.updated_at,
        "keyframes": [
            {"start_s": k.start_s, "gesture": k.gesture}
            if k.gesture is not None
            else {"start_s": k.start_s, **poses_entry(k.poses)}
            for k in a.keyframes
        ],
    }


def export_document(
    db: GestureDB, selection: Sequence[str], *, include_builtins: bool
) -> dict[str, Any]:
    """See :meth:`GestureDB.export_data`."""
    from vhand_live.db.posejson import utc_now

    groups = {g.name: g for g in db.list_groups()}
    gestures = {g.key: g for g in db.list_gestures()}
    animations = {a.key: a for a in db.list_animations()}
    chosen_groups: set[str] = set()
    if selection:
        chosen_g: dict[str, Gesture] = {}
        chosen_a: dict[str, Animation] = {}
        for item in selection:
            if "/" not in item:
                if item not in groups:
                    raise NotFoundError(f"no group {item!r}")
                chosen_groups.add(item)
                chosen_g |= {k: g for k, g in gestures.items() if g.group == item}
                chosen_a |= {k: a for k, a in animations.items() if a.group == item}
                continue
            split_key(item)
            if item not in gestures and item not in animations:
                raise NotFoundError(f"no gesture or animation {item}")
            if item in gestures:
                chosen_g[item] = gestures[item]
            if item in animations:
                chosen_a[item] = animations[item]
    else:
        chosen_g = {k: g for k, g in gestures.items() if include_builtins or not g.builtin}
        chosen_a = {k: a for k, a in animations.items() if include_builtins or not a.builtin}
        chosen_groups = {n for n, g in groups.items() if include_builtins or not g.builtin}
    for a in chosen_a.values():
        for k in a.keyframes:
            if k.gesture is not None:
                chosen_g.setdefault(k.gesture, gestures[k.gesture])
    chosen_groups |= {g.group for g in chosen_g.values()} | {a.group for a in chosen_a.values()}
    stored_gestures, stored_frames = db.stored_pose_maps()
    return {
        "schema": DOCUMENT_SCHEMA,
        "exported_at": utc_now(),
        "groups": [
            {
                "name": g.name,
                "description": g.description,
                "builtin": g.builtin,
                "created_at": g.created_at,
                "updated_at": g.updated_at,
            }
            for name, g in sorted(groups.items())
            if name in chosen_groups
        ],
        "gestures": [
            _with_stored_poses(gesture_to_dict(g), stored_gestures[k])
            for k, g in sorted(chosen_g.items())
        ],
        "animations": [
            _with_stored_frames(animation_to_dict(a), stored_frames[k])
            for k, a in sorted(chosen_a.items())
        ],
    }


def _with_stored_poses(entry: dict[str, Any], stored: Any) -> dict[str, Any]:
    entry.pop("pose", None)
    entry.pop("poses", None)
    return entry | _stored_entry(stored)


def _with_stored_frames(entry: dict[str, Any], stored: list[Any]) -> dict[str, Any]:
    for i, pose in enumerate(stored):
        if pose is not None:
            entry["keyframes"][i] = _with_stored_poses(entry["keyframes"][i], pose)
    return entry


# ---------------------------------------------------------------------- import
@dataclass(frozen=True)
class _GroupEntry:
    name: str
    description: str
    builtin: bool
    created_at: str | None
    updated_at: str | None


@dataclass(frozen=True)
class _GestureEntry:
    group: str
    name: str
    pose_json: str
    size: SizeSpec
    notes: str
    builtin: bool
    created_at: str | None
    updated_at: str | None


@dataclass(frozen=True)
class _AnimationEntry:
    group: str
    name: str
    kind: str
    source: str
    tolerance_deg: float | None
    notes: str
    size: SizeSpec
    builtin: bool
    created_at: str | None
    updated_at: str | None
    keyframes: tuple[tuple[float, str | PoseText], ...]


_DB_ERROR = raising(DatabaseError)


def _field(entry: Mapping[str, Any], name: str, kind: type, where: str) -> Any:
    """Field ``name`` of a document entry, checked to be of ``kind`` (str, bool, dict, list or
    float: a finite number)."""
    if name not in entry:
        raise DatabaseError(f"{where}: missing field {name!r}")
    value, field = entry[name], f"{where}.{name}"
    if kind is str:
        return check_str(value, field, error=_DB_ERROR)
    if kind is bool:
        return check_bool(value, field, error=_DB_ERROR)
    if kind is dict:
        return check_map(value, field, "an object", error=_DB_ERROR)
    if kind is list:
        return check_list(value, field, error=_DB_ERROR)
    return check_number(value, field, error=_DB_ERROR)


def _opt(entry: Mapping[str, Any], name: str, kind: type, default: Any, where: str) -> Any:
    return _field(entry, name, kind, where) if name in entry else default


def _one_size(raw: Mapping[str, Any], where: str) -> HandSize:
    try:
        return HandSize(
            _field(raw, "length_mm", float, where),
            _field(raw, "breadth_mm", float, where),
        )
    except VHandError as exc:
        raise DatabaseError(f"{where}: {exc}") from None


def _size(entry: Mapping[str, Any], where: str) -> SizeSpec:
    """An entry's ``hand_sizes`` (each hand's own), else its ``hand_size``, else the default."""
    per_hand = _opt(entry, "hand_sizes", dict, None, where)
    if per_hand is not None:
        if sorted(per_hand) != sorted(HANDS):
            raise DatabaseError(
                f"{where}.hand_sizes maps 'right' and 'left' to a size, got keys {sorted(per_hand)}"
            )
        return {
            hand: _one_size(
                check_map(
                    per_hand[hand], f"{where}.hand_sizes.{hand}", "an object", error=_DB_ERROR
                ),
                f"{where}.hand_sizes.{hand}",
            )
            for hand in HANDS
        }
    raw = _opt(entry, "hand_size", dict, None, where)
    if raw is None:
        from vhand_live.db.records import default_hand_size

        return default_hand_size()
    return _one_size(raw, where)


def _hand_count(pose_json: str) -> int:
    """How many hands a pose text holds: two for a ``{"right", "left"}`` map, else one."""
    return 2 if is_two_hand_map(json.loads(pose_json)) else 1


def _check_sizes_fit(size: SizeSpec, hands: int, where: str) -> None:
    """Refuse ``hand_sizes`` (each hand's own size) on an item of one hand, in the document's
    terms (the store would refuse it too, naming its own types)."""
    if hands == 1 and not isinstance(size, HandSize):
        raise DatabaseError(f"{where}.hand_sizes: only a two-hand item has hand_sizes")


def _pose(raw: Any, where: str) -> HandPose:
    return HandPose.from_dict(raw, error=raising(DatabaseError, f"{where}: "))


def _pose_json(raw: Any, where: str) -> str:
    """Validated pose JSON with the document's own numbers (no re-normalised quaternion), so
    a database exported and imported again holds the same text."""
    p = _pose(raw, where)
    return json.dumps(_pose_map(p, raw))


def _pose_map(p: HandPose, raw: Any) -> dict[str, Any]:
    out = p.to_dict(0)
    out["angles_deg"] = {name: float(raw["angles_deg"][name]) for name in out["angles_deg"]}
    root = raw.get("root", {})
    for field in ("position_m", "quaternion_wxyz"):
        if field in root:
            out["root"][field] = [float(v) for v in root[field]]
    return out


def _entry_pose_json(entry: Mapping[str, Any], where: str) -> str:
    """The pose text of an entry's ``pose`` (one hand) or ``poses`` (``{hand: pose}``)."""
    if ("pose" in entry and entry["pose"] is not None) == (
        "poses" in entry and entry["poses"] is not None
    ):
        raise DatabaseError(f"{where} needs exactly one of 'pose' and 'poses'")
    if "pose" in entry and entry["pose"] is not None:
        return _pose_json(_field(entry, "pose", dict, where), where)
    raw = _field(entry, "poses", dict, where)
    unknown = sorted(set(raw) - set(HANDS))
    if not raw or unknown:
        raise DatabaseError(
            f"{where}: 'poses' maps 'right' and/or 'left' to a pose, got keys {sorted(raw)}"
        )
    maps: dict[str, Any] = {}
    for hand in HANDS:
        if hand in raw:
            p = _pose(raw[hand], f"{where}.poses.{hand}")
            if p.hand != hand:
                raise DatabaseError(f"{where}: the pose under poses.{hand} is a {p.hand} hand")
            maps[hand] = _pose_map(p, raw[hand])
    return json.dumps(next(iter(maps.values())) if len(maps) == 1 else maps)


def _parse(document: Any) -> tuple[list[_GroupEntry], list[_GestureEntry], list[_AnimationEntry]]:
    if not isinstance(document, Mapping):
        raise DatabaseError(f"a gesture document must be a JSON object, got {type(document)}")
    if document.get("schema") != DOCUMENT_SCHEMA:
        raise DatabaseError(
            f"document schema must be {DOCUMENT_SCHEMA!r}, got {document.get('schema')!r}"
        )
    groups: list[_GroupEntry] = []
    for i, e in enumerate(_opt(document, "groups", list, [], "document")):
        w = f"groups[{i}]"
        if not isinstance(e, Mapping):
            raise DatabaseError(f"{w} must be an object")
        groups.append(
            _GroupEntry(
                check_name("group", _field(e, "name", str, w)),
                _opt(e, "description", str, "", w),
                _opt(e, "builtin", bool, False, w),
                _opt(e, "created_at", str, None, w),
                _opt(e, "updated_at", str, None, w),
            )
        )
    gestures: list[_GestureEntry] = []
    for i, e in enumerate(_opt(document, "gestures", list, [], "document")):
        w = f"gestures[{i}]"
        if not isinstance(e, Mapping):
            raise DatabaseError(f"{w} must be an object")
        gestures.append(
            _GestureEntry(
                check_name("group", _field(e, "group", str, w)),
                check_name("gesture", _field(e, "name", str, w)),
                _entry_pose_json(e, w),
                _size(e, w),
                _opt(e, "notes", str, "", w),
                _opt(e, "builtin", bool, False, w),
                _opt(e, "created_at", str, None, w),
                _opt(e, "updated_at", str, None, w),
            )
        )
        _check_sizes_fit(gestures[-1].size, _hand_count(gestures[-1].pose_json), w)
    animations: list[_AnimationEntry] = []
    for i, e in enumerate(_opt(document, "animations", list, [], "document")):
        w = f"animations[{i}]"
        if not isinstance(e, Mapping):
            raise DatabaseError(f"{w} must be an object")
        frames: list[tuple[float, str | PoseText]] = []
        for j, k in enumerate(_field(e, "keyframes", list, w)):
            wk = f"{w}.keyframes[{j}]"
            if not isinstance(k, Mapping):
                raise DatabaseError(f"{wk} must be an object")
            start = _field(k, "start_s", float, wk)
            has_gesture = k.get("gesture") is not None
            has_pose = k.get("pose") is not None or k.get("poses") is not None
            if has_gesture == has_pose:
                raise DatabaseError(f"{wk} needs exactly one of 'gesture' and 'pose' (or 'poses')")
            if has_gesture:
                frames.append((start, join_key(*split_key(_field(k, "gesture", str, wk)))))
            else:
                frames.append((start, PoseText(_entry_pose_json(k, wk))))
        kind = check_choice(
            e.get("kind", "animation"), f"{w}.kind", ("animation", "take"), error=_DB_ERROR
        )
        tol = e.get("tolerance_deg")
        if tol is not None:
            tol = check_number(tol, f"{w}.tolerance_deg", error=_DB_ERROR)
        animations.append(
            _AnimationEntry(
                check_name("group", _field(e, "group", str, w)),
                check_name("animation", _field(e, "name", str, w)),
                kind,
                _opt(e, "source", str, "", w),
                None if tol is None else float(tol),
                _opt(e, "notes", str, "", w),
                _size(e, w),
                _opt(e, "builtin", bool, False, w),
                _opt(e, "created_at", str, None, w),
                _opt(e, "updated_at", str, None, w),
                tuple(frames),
            )
        )
        first = animations[-1].keyframes[0][1] if animations[-1].keyframes else None
        if isinstance(first, PoseText):  # (a gesture's hands are known in import_data)
            _check_sizes_fit(animations[-1].size, _hand_count(first.text), w)
    return groups, gestures, animations


def _same_pose(a: HandPoses, pose_json: str) -> bool:
    # Stored quaternions are re-normalised on load, so "same" allows the last bits to differ.
    b = hand_poses_from_json(pose_json)
    return set(a) == set(b) and all(a[h].allclose(b[h], atol=1e-12) for h in b)


def _same_sizes(existing: Mapping[Hand, HandSize], size: SizeSpec) -> bool:
    if isinstance(size, HandSize):
        return all(s == size for s in existing.values())
    return dict(existing) == dict(size)


def _same_gesture(existing: Gesture, entry: _GestureEntry) -> bool:
    return (
        _same_pose(existing.poses, entry.pose_json)
        and _same_sizes(existing.hand_sizes, entry.size)
        and existing.notes == entry.notes
    )


def _same_frames(a: Sequence[Keyframe], b: Sequence[tuple[float, str | PoseText]]) -> bool:
    if len(a) != len(b):
        return False
    for k, (t, what) in zip(a, b, strict=True):
        if k.start_s != t:
            return False
        if isinstance(what, str):
            if k.gesture != what:
                return False
        elif k.gesture is not None or not _same_pose(k.poses, what.text):
            return False
    return True


def _same_animation(existing: Animation, entry: _AnimationEntry) -> bool:
    return (
        _same_frames(existing.keyframes, entry.keyframes)
        and existing.kind == entry.kind
        and existing.source == entry.source
        and existing.tolerance_deg == entry.tolerance_deg
        and existing.notes == entry.notes
        and _same_sizes(existing.hand_sizes, entry.size)
    )


def import_document(db: GestureDB, document: Any, *, on_conflict: str) -> dict[str, int]:
    """See :meth:`GestureDB.import_data`."""
    if on_conflict not in CONFLICT_POLICIES:
        raise DatabaseError(
            f"on_conflict must be one of {', '.join(CONFLICT_POLICIES)}, got {on_conflict!r}"
        )
    groups, gestures, animations = _parse(document)
    # "unchanged": already stored with the same content (a re-import of the same file);
    # "skipped": stored with other content and kept, as on_conflict="skip" asks.
    counts = {
        "groups": 0,
        "gestures": 0,
        "animations": 0,
        "unchanged": 0,
        "skipped": 0,
        "replaced": 0,
    }
    existing_groups = {g.name for g in db.list_groups()}
    existing_g = {g.key: g for g in db.list_gestures()}
    existing_a = {a.key: a for a in db.list_animations()}
    conflicts = [
        join_key(e.group, e.name)
        for e in gestures
        if join_key(e.group, e.name) in existing_g
        and not _same_gesture(existing_g[join_key(e.group, e.name)], e)
    ] + [
        join_key(e.group, e.name)
        for e in animations
        if join_key(e.group, e.name) in existing_a
        and not _same_animation(existing_a[join_key(e.group, e.name)], e)
    ]
    if conflicts and on_conflict == "error":
        raise DatabaseError(
            f"{len(conflicts)} item(s) already exist with other content: "
            f"{', '.join(conflicts[:8])}{' ...' if len(conflicts) > 8 else ''}; "
            "pass on_conflict=skip to keep what is stored or on_conflict=replace to overwrite it"
        )
    conflict_set = set(conflicts)
    # an animation holds its first keyframe's hands: of that gesture as it will be stored
    gesture_hands = {key: len(g.hands) for key, g in existing_g.items()}
    for e in gestures:
        key = join_key(e.group, e.name)
        if not (key in conflict_set and on_conflict == "skip"):
            gesture_hands[key] = _hand_count(e.pose_json)
    for i, a in enumerate(animations):
        first = a.keyframes[0][1] if a.keyframes else None
        if isinstance(first, str) and first in gesture_hands:
            _check_sizes_fit(a.size, gesture_hands[first], f"animations[{i}]")
    with db.transaction() as w:
        for ge in groups:
            if ge.name not in existing_groups:
                w.create_group(
                    ge.name,
                    ge.description,
                    builtin=ge.builtin,
                    created_at=ge.created_at,
                    updated_at=ge.updated_at,
                )
                existing_groups.add(ge.name)
                counts["groups"] += 1
        for e in gestures:
            key = join_key(e.group, e.name)
            if key in existing_g and key not in conflict_set:
                counts["unchanged"] += 1
                continue
            if key in conflict_set and on_conflict == "skip":
                counts["skipped"] += 1
                continue
            gid = w.group_id(e.group, create=True)
            if key in conflict_set:
                w.replace_gesture(key, e.pose_json, e.size, e.notes, e.updated_at)
                counts["replaced"] += 1
                continue
            w.insert_gesture(
                gid,
                e.name,
                e.pose_json,
                e.size,
                e.notes,
                builtin=e.builtin,
                created_at=e.created_at,
                updated_at=e.updated_at,
            )
            counts["gestures"] += 1
        for a in animations:
            key = join_key(a.group, a.name)
            if key in existing_a and key not in conflict_set:
                counts["unchanged"] += 1
                continue
            if key in conflict_set and on_conflict == "skip":
                counts["skipped"] += 1
                continue
            if key in conflict_set:
                w.drop_animation_if_exists(a.group, a.name)
                counts["replaced"] += 1
            else:
                counts["animations"] += 1
            w.insert_animation(
                a.group,
                a.name,
                [(t, what) for t, what in a.keyframes],
                notes=a.notes,
                hand_size=a.size,
                kind="take" if a.kind == "take" else "animation",
                source=a.source,
                tolerance_deg=a.tolerance_deg,
                builtin=a.builtin,
                created_at=a.created_at,
                updated_at=a.updated_at,
            )
    return counts


def keyframe_summary(k: Keyframe) -> str:
    """A short text for a keyframe in tables: its gesture or ``(inline pose)``."""
    return k.gesture if k.gesture is not None else "(inline pose)"
