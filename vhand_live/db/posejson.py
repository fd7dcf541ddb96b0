"""How the store writes values as text: poses as ``vhand.pose/1`` JSON, times as ISO 8601 UTC.

A gesture or keyframe holds one hand or both. Its *pose text* is a ``vhand.pose/1`` JSON text for
one hand (the right or the left, as its ``hand`` says) and, for both hands, a JSON object
``{"right": vhand.pose/1, "left": vhand.pose/1}`` (each a full pose with its root, so the two
hands' placement relative to each other is kept). The tables store the two hands of such a text
in two columns (:mod:`vhand_live.db.schema`, migration 3).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Final

from vhand_live.errors import DatabaseError, PoseError
from vhand_live.model.pose import Hand, HandPose

# The hands of a two-hand pose text, in the order they are written.
HANDS: Final[tuple[Hand, Hand]] = ("right", "left")
# One pose per hand, keyed "right" / "left" (a record's ``poses`` or a caller's plain dict).
HandPoses = Mapping[Hand, HandPose] | Mapping[str, HandPose]


@dataclass(frozen=True)
class PoseText:
    """A validated ``vhand.pose/1`` JSON text to store as is (import keeps its numbers)."""

    text: str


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


def held_hands(poses: HandPose | HandPoses) -> tuple[Hand, ...]:
    """The hands a pose (or batch) or a ``{hand: pose}`` map holds, right first; a map's other
    keys are not hands (:func:`check_hand_poses` refuses them)."""
    if isinstance(poses, HandPose):
        return (poses.hand,)
    return tuple(h for h in HANDS if h in poses)


def check_hand_poses(poses: HandPose | HandPoses) -> dict[Hand, HandPose]:
    """``{hand: single pose}`` of a pose or a ``{"right": pose, "left": pose}`` map, validated:
    one or both hands, each a single pose whose own ``hand`` is the key it is filed under."""
    if isinstance(poses, HandPose):
        poses = {poses.hand: poses}
    if not isinstance(poses, Mapping) or not poses:
        raise DatabaseError(f"poses must be a HandPose or a map of hand -> HandPose, got {poses!r}")
    out: dict[Hand, HandPose] = {}
    for hand in HANDS:
        if hand not in poses:
            continue
        pose = poses[hand]
        if not isinstance(pose, HandPose):
            raise DatabaseError(f"the {hand} pose must be a HandPose, got {type(pose).__name__}")
        if len(pose) != 1:
            raise DatabaseError(f"the {hand} pose must be one pose, got a batch of {len(pose)}")
        if pose.hand != hand:
            raise DatabaseError(f"the pose given as the {hand} hand is a {pose.hand} hand")
        out[hand] = pose
    unknown = sorted(set(poses) - set(HANDS))
    if unknown:
        raise DatabaseError(f"hands are 'right' and 'left', got {', '.join(map(str, unknown))}")
    return out


def hand_poses_to_json(poses: HandPose | HandPoses) -> str:
    """The pose text of one hand (``vhand.pose/1``) or of both (``{"right", "left"}``)."""
    checked = check_hand_poses(poses)
    if len(checked) == 1:
        return pose_to_json(next(iter(checked.values())))
    return json.dumps({hand: checked[hand].to_dict(0) for hand in HANDS})


def is_two_hand_map(data: object) -> bool:
    """True for a two-hand map ``{"right": ..., "left": ...}`` (a ``vhand.pose/1`` map has
    ``angles_deg`` instead)."""
    return isinstance(data, Mapping) and "angles_deg" not in data and set(data) == set(HANDS)


def hand_poses_from_json(text: str) -> dict[Hand, HandPose]:
    """Inverse of :func:`hand_poses_to_json`; a damaged text is a :class:`DatabaseError`."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatabaseError(f"a stored pose is damaged: {exc}") from None
    maps = data if is_two_hand_map(data) else {"": data}
    out: dict[Hand, HandPose] = {}
    for key, raw in maps.items():
        try:
            pose = HandPose.from_dict(raw)
        except PoseError as exc:
            raise DatabaseError(f"a stored pose is damaged: {exc}") from None
        if key and pose.hand != key:
            raise DatabaseError(f"a stored pose is damaged: its {key} hand is a {pose.hand} hand")
        out[pose.hand] = pose
    return out


def split_pose_text(text: str) -> tuple[str, str | None]:
    """The two stored columns of a pose text: ``(pose_json, pair_pose_json)``.

    One hand: its ``vhand.pose/1`` text as given and ``None``; both hands: the right hand's
    text and the left hand's (each written as ``json.dumps`` writes it).
    """
    data = json.loads(text)
    if not is_two_hand_map(data):
        return text, None
    return json.dumps(data["right"]), json.dumps(data["left"])


def join_pose_text(pose_json: str, pair_pose_json: str | None) -> str:
    """Inverse of :func:`split_pose_text`: the pose text of a stored row."""
    if pair_pose_json is None:
        return pose_json
    return f'{{"right": {pose_json}, "left": {pair_pose_json}}}'


def dumps_pretty(document: dict[str, Any]) -> str:
    """JSON text of a document, stable key order, for export files."""
    return json.dumps(document, indent=2, sort_keys=False) + "\n"
