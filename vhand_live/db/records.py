"""What the database holds, as plain immutable values: groups, gestures, animations, keyframes.

These types know nothing of SQL (and sit above :mod:`vhand_live.db.playback`, which they use
to play); the store builds them, the CLI, the daemon and the exporters
read them. An :class:`Animation` carries its keyframes with their poses already resolved (a
keyframe that refers to a gesture holds that gesture's current pose and remembers the
reference), so it can be played without the database.

Two hands: a gesture or keyframe holds one pose (``pose``: the right or the left hand, as its
``hand`` says) or both; then ``pose`` is the right hand and ``pair_pose`` the left, each with its
own root, so a reader of one hand (``gesture.pose``) gets the right hand and a two-hand reader
takes ``gesture.poses`` = ``{"right": HandPose, "left": HandPose}``. All keyframes of an
animation hold the same hands; :meth:`Animation.hand_poses_at` and the player's
:meth:`~vhand_live.db.playback.AnimationPlayer.poses_at` give every hand at once.

Each hand keeps its own size: ``hand_size`` is the right hand's (or the only hand's) and
``pair_hand_size`` the left hand's of a two-hand gesture or animation (``None``: the same as
``hand_size``); ``hand_sizes`` gives ``{hand: HandSize}`` of every hand held.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vhand_live.db.names import join_key
from vhand_live.db.playback import (
    AnimationPlayer,
    FloatArray,
    interpolate_keyframes,
    playback_times,
    project_poses,
)
from vhand_live.db.posejson import HandPoses, check_hand_poses
from vhand_live.errors import DatabaseError
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize, hand_size

AnimationKind = Literal["animation", "take"]
DEFAULT_FPS = 20.0  # the paper's default animation speed, section 4.4
# The size a record is stored at: one size for every hand it holds, or each hand's own.
SizeSpec = HandSize | Mapping[Hand, HandSize]


def default_hand_size() -> HandSize:
    """The hand size stored with a gesture when the caller gives none (ANSUR II male p50)."""
    return hand_size(None)


def sizes_for(hands: Sequence[Hand], size: SizeSpec | None, what: str) -> dict[Hand, HandSize]:
    """``{hand: HandSize}`` of ``hands`` from one size (every hand's; None: the default) or a
    map that names exactly those hands; ``what`` names the record in the error."""
    if size is None or isinstance(size, HandSize):
        one = size or default_hand_size()
        return {hand: one for hand in hands}
    if (
        not isinstance(size, Mapping)
        or set(size) != set(hands)
        or not all(isinstance(v, HandSize) for v in size.values())
    ):
        got = sorted(size) if isinstance(size, Mapping) else type(size).__name__
        raise DatabaseError(
            f"{what} holds the {' and '.join(hands)} hand: its size is one HandSize or a "
            f"HandSize per hand of those, got {got}"
        )
    return {hand: size[hand] for hand in hands}


def first_size(size: SizeSpec | None) -> HandSize:
    """The first size of a size-or-map: the one size (None: the default), or the right hand's
    of a ``{hand: size}`` map (its only hand's when it holds one): a record's ``hand_size``,
    and the size a renderer opens at before it switches the other hand to its own."""
    if size is None or isinstance(size, HandSize):
        return size or default_hand_size()
    return size.get("right") or next(iter(size.values()))


def row_sizes(
    hands: Sequence[Hand], size: SizeSpec | None, what: str
) -> tuple[HandSize, HandSize | None]:
    """``(hand_size, pair_hand_size)`` as a record of ``hands`` stores them: the right (or
    only) hand's size, and the left hand's when there are two (else None)."""
    sizes = sizes_for(hands, size, what)
    return sizes[hands[0]], (sizes["left"] if len(hands) == 2 else None)


def sizes_of(
    hands: Sequence[Hand], size: HandSize, pair_size: HandSize | None
) -> dict[Hand, HandSize]:
    """``{hand: HandSize}`` of a record's ``hand_size`` and ``pair_hand_size``."""
    if len(hands) == 2:
        return {"right": size, "left": pair_size or size}
    return {hands[0]: size}


def size_text(sizes: Mapping[Hand, HandSize]) -> str:
    """A record's ``hand_sizes`` for a line of text: ``193 x 88 mm``, or each hand's when two
    hands differ (``right 193 x 88 mm, left 180 x 78 mm``)."""
    texts = {hand: f"{s.length_mm:.0f} x {s.breadth_mm:.0f} mm" for hand, s in sizes.items()}
    if len(set(texts.values())) == 1:
        return next(iter(texts.values()))
    return ", ".join(f"{hand} {text}" for hand, text in texts.items())


def check_pair_size(hands: Sequence[Hand], pair_size: HandSize | None, what: str) -> None:
    """Refuse a left hand's own size on a record that holds one hand."""
    if pair_size is not None and len(hands) != 2:
        raise DatabaseError(
            f"a one-hand {what} holds one size (hand_size), got a pair_hand_size too"
        )


def check_pair(pose: HandPose, pair_pose: HandPose | None, what: str) -> None:
    """Refuse a second hand that is not the left beside a right ``pose``."""
    if pair_pose is not None and (pose.hand, pair_pose.hand) != ("right", "left"):
        raise DatabaseError(
            f"a two-hand {what} holds the right hand in pose and the left in pair_pose, got "
            f"{pose.hand} and {pair_pose.hand}"
        )


def split_hands(poses: HandPose | HandPoses) -> tuple[HandPose, HandPose | None]:
    """``(pose, pair_pose)`` of a single pose or a ``{"right": ..., "left": ...}`` map."""
    checked = check_hand_poses(poses)
    if len(checked) == 1:
        return next(iter(checked.values())), None
    return checked["right"], checked["left"]


def hands_of(pose: HandPose, pair_pose: HandPose | None) -> dict[Hand, HandPose]:
    """``{hand: pose}`` of a record's one or two hands (right first)."""
    return {pose.hand: pose} if pair_pose is None else {"right": pose, "left": pair_pose}


@dataclass(frozen=True)
class GroupInfo:
    """A gesture group (category) and how much it holds."""

    name: str
    description: str = ""
    builtin: bool = False
    gesture_count: int = 0
    animation_count: int = 0
    created_at: str = ""
    updated_at: str = ""


@dataclass(frozen=True)
class Gesture:
    """One stored hand configuration.

    Attributes
    ----------
    group, name : its address ``GROUP/NAME``; the name is unique within the group.
    pose : a single pose (``len(pose) == 1``): 24 angles, root placement, hand; the right
        hand of a two-hand gesture.
    hand_size : the hand size the pose was made for.
    notes : free text (for built-ins: the handshape description it was built from).
    builtin : seeded by vhand-live; protected from accidental deletion and editing.
    created_at, updated_at : ISO 8601 UTC timestamps.
    pair_pose : the left hand of a two-hand gesture (``pose`` is then the right), else None.
    pair_hand_size : the left hand's size of a two-hand gesture (``hand_size`` is then the
        right hand's); None: the same as ``hand_size``.
    """

    group: str
    name: str
    pose: HandPose
    hand_size: HandSize = field(default_factory=default_hand_size)
    notes: str = ""
    builtin: bool = False
    created_at: str = ""
    updated_at: str = ""
    pair_pose: HandPose | None = None
    pair_hand_size: HandSize | None = None

    def __post_init__(self) -> None:
        check_pair(self.pose, self.pair_pose, "gesture")
        check_pair_size(self.hands, self.pair_hand_size, "gesture")

    @property
    def key(self) -> str:
        """``GROUP/NAME``."""
        return join_key(self.group, self.name)

    @property
    def poses(self) -> dict[Hand, HandPose]:
        """``{hand: pose}``: one entry, or ``"right"`` and ``"left"`` for a two-hand gesture."""
        return hands_of(self.pose, self.pair_pose)

    @property
    def hands(self) -> tuple[Hand, ...]:
        """The hands this gesture holds: ``("right",)``, ``("left",)`` or ``("right", "left")``."""
        return tuple(self.poses)

    @property
    def hand_sizes(self) -> dict[Hand, HandSize]:
        """``{hand: HandSize}``: the size each hand's pose was made for."""
        return sizes_of(self.hands, self.hand_size, self.pair_hand_size)


@dataclass(frozen=True)
class Keyframe:
    """A pose at a start time within an animation.

    Attributes
    ----------
    start_s : when the animation reaches this pose, seconds from the animation's start.
    pose : the pose (``len(pose) == 1``), resolved from the gesture when ``gesture`` is set.
    gesture : ``GROUP/NAME`` of the gesture this keyframe refers to, or ``None`` for an inline
        pose (a take's frames, or a pose that belongs to no gesture).
    pair_pose : the left hand of a two-hand keyframe (``pose`` is then the right), else None.
    """

    start_s: float
    pose: HandPose
    gesture: str | None = None
    pair_pose: HandPose | None = None

    def __post_init__(self) -> None:
        check_pair(self.pose, self.pair_pose, "keyframe")

    @classmethod
    def of_hands(
        cls, start_s: float, poses: HandPose | HandPoses, gesture: str | None = None
    ) -> Keyframe:
        """A keyframe from a pose or a ``{"right": pose, "left": pose}`` map."""
        pose, pair = split_hands(poses)
        return cls(start_s, pose, gesture, pair)

    @property
    def poses(self) -> dict[Hand, HandPose]:
        """``{hand: pose}`` of this keyframe's one or two hands."""
        return hands_of(self.pose, self.pair_pose)


@dataclass(frozen=True)
class Animation:
    """A named sequence of keyframes ordered by strictly increasing start time.

    Attributes
    ----------
    group, name : its address ``GROUP/NAME`` (animations and gestures have separate names).
    keyframes : at least one keyframe, start times strictly increasing.
    kind : ``"animation"`` (made by hand) or ``"take"`` (captured from a device, reduced).
    source : for takes, the device or stream it came from.
    tolerance_deg : for takes, the keyframe-reduction tolerance used.
    hand_size, pair_hand_size : the right (or only) hand's size and the left hand's of a
        two-hand animation (None: the same as ``hand_size``); see :attr:`hand_sizes`.
    """

    group: str
    name: str
    keyframes: tuple[Keyframe, ...]
    notes: str = ""
    hand_size: HandSize = field(default_factory=default_hand_size)
    kind: AnimationKind = "animation"
    source: str = ""
    tolerance_deg: float | None = None
    builtin: bool = False
    created_at: str = ""
    updated_at: str = ""
    pair_hand_size: HandSize | None = None

    def __post_init__(self) -> None:
        check_keyframes(self.keyframes)
        check_pair_size(self.hands, self.pair_hand_size, "animation")

    @property
    def key(self) -> str:
        """``GROUP/NAME``."""
        return join_key(self.group, self.name)

    @property
    def duration_s(self) -> float:
        """Start time of the last keyframe: the animation runs from 0 to here."""
        return float(self.keyframes[-1].start_s)

    @property
    def start_times_s(self) -> FloatArray:
        """(K,) keyframe start times."""
        return np.array([k.start_s for k in self.keyframes], dtype=np.float64)

    @property
    def keyframe_poses(self) -> HandPose:
        """The K keyframe poses as one batch (of the right hand, when there are two)."""
        return HandPose.concatenate(k.pose for k in self.keyframes)

    @property
    def hands(self) -> tuple[Hand, ...]:
        """The hands every keyframe holds: one, or ``("right", "left")``."""
        return tuple(self.keyframes[0].poses)

    @property
    def hand_sizes(self) -> dict[Hand, HandSize]:
        """``{hand: HandSize}``: the size each hand's poses were made for (playback and the
        exporters build each hand's skeleton at its own)."""
        return sizes_of(self.hands, self.hand_size, self.pair_hand_size)

    def keyframe_hand_poses(self, hand: str) -> HandPose:
        """The K keyframe poses of ``hand`` as one batch."""
        side = next((h for h in self.hands if h == hand), None)
        if side is None:
            raise DatabaseError(
                f"animation {self.key} holds the {' and '.join(self.hands)} hand, not {hand!r}"
            )
        return HandPose.concatenate(k.poses[side] for k in self.keyframes)

    def poses_at(self, times_s: Sequence[float] | FloatArray, *, project: bool = True) -> HandPose:
        """Interpolated poses at animation times ``times_s`` (M,) -> batch of M (the right hand
        of a two-hand animation: :meth:`hand_poses_at` gives both)."""
        poses = interpolate_keyframes(
            self.start_times_s, self.keyframe_poses, np.asarray(times_s, dtype=np.float64)
        )
        return project_poses(poses) if project else poses

    def hand_poses_at(
        self, times_s: Sequence[float] | FloatArray, *, project: bool = True
    ) -> dict[Hand, HandPose]:
        """``{hand: batch of M poses}`` at animation times ``times_s`` (M,), every hand held."""
        times = np.asarray(times_s, dtype=np.float64)
        out: dict[Hand, HandPose] = {}
        for hand in self.hands:
            poses = interpolate_keyframes(self.start_times_s, self.keyframe_hand_poses(hand), times)
            out[hand] = project_poses(poses) if project else poses
        return out

    def sample_hands(
        self, fps: float = DEFAULT_FPS, speed: float = 1.0, *, project: bool = True
    ) -> tuple[FloatArray, dict[Hand, HandPose]]:
        """:meth:`sample` of every hand: ``(times_s, {hand: batch of M poses})``."""
        times_s = playback_times(self.duration_s, fps, speed)
        return times_s, self.hand_poses_at(times_s * speed, project=project)

    def sample(
        self, fps: float = DEFAULT_FPS, speed: float = 1.0, *, project: bool = True
    ) -> tuple[FloatArray, HandPose]:
        """The animation played at ``speed`` and sampled at ``fps``.

        Returns
        -------
        times_s : (M,) playback times from 0 (wall-clock seconds at this speed), increasing;
            the last sample is the end of the animation.
        poses : batch of M poses, each projected onto the constraints when ``project``.
        """
        times_s = playback_times(self.duration_s, fps, speed)
        return times_s, self.poses_at(times_s * speed, project=project)

    def player(
        self, speed: float = 1.0, *, loop: bool = False, project: bool = True
    ) -> AnimationPlayer:
        """A pose source that gives this animation's pose at any playback time."""
        return AnimationPlayer(self, speed=speed, loop=loop, project=project)


def check_keyframes(keyframes: Sequence[Keyframe]) -> None:
    """Raise :class:`DatabaseError` unless keyframes are non-empty, single poses of the same
    hand or hands, with finite, non-negative, strictly increasing start times."""
    if not keyframes:
        raise DatabaseError("an animation needs at least one keyframe")
    hands = {tuple(k.poses) for k in keyframes}
    if len(hands) != 1:
        found = sorted(" and ".join(h) for h in hands)
        raise DatabaseError(f"all keyframes of an animation must hold the same hands, got {found}")
    previous = -np.inf
    for i, k in enumerate(keyframes):
        for pose in k.poses.values():
            if len(pose) != 1:
                raise DatabaseError(
                    f"keyframe {i} must hold one pose per hand, got a batch of {len(pose)}"
                )
        if not np.isfinite(k.start_s) or k.start_s < 0:
            raise DatabaseError(f"keyframe {i} start time must be >= 0 s, got {k.start_s!r}")
        if not k.start_s > previous:
            raise DatabaseError(
                f"keyframe start times must increase strictly: keyframe {i} starts at "
                f"{k.start_s} s, not after {previous} s"
            )
        previous = k.start_s
