"""The hand pose: 24 joint angles plus the root placement, batched.

A :class:`HandPose` holds ``N`` poses of one hand (right or left) as arrays, so that kinematics,
constraints and codecs all work on batches; a single pose is simply ``N = 1``.
The wire form is the ``vhand.pose/1`` map of the public interface (``angles_deg`` keyed by DOF
name, ``root`` with ``position_m`` and ``quaternion_wxyz``, ``hand``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, cast

import msgpack
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vhand_live.checks import (
    POSE_ERROR,
    ErrorFactory,
    check_array,
    check_choice,
    check_map,
    check_number,
)
from vhand_live.errors import KIND_FIELD, KIND_SCHEMA, KIND_UNKNOWN_DOF, PoseError
from vhand_live.model.dofs import DOF_INDEX, DOF_NAMES, NUM_DOFS

Hand = Literal["right", "left"]
HANDS: tuple[Hand, ...] = ("right", "left")
POSE_SCHEMA = "vhand.pose/1"
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def check_hand(hand: object, name: str = "hand", *, error: ErrorFactory = POSE_ERROR) -> Hand:
    """Return ``hand`` if it is ``"right"`` or ``"left"``; raise ``error`` (default
    :class:`PoseError`) otherwise."""
    return check_choice(hand, name, HANDS, error=error)


def _batch(name: str, value: ArrayLike, width: int) -> FloatArray:
    """A finite ``(N, width)`` float64 array of ``value`` (a ``(width,)`` one is N = 1)."""
    arr = check_array(value, name, error=POSE_ERROR)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise PoseError(f"{name} must have shape (N, {width}) or ({width},), got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class HandPose:
    """``N`` poses of one hand.

    Attributes
    ----------
    angles_deg : (N, 24) float64, columns in :data:`~vhand_live.model.dofs.DOF_NAMES` order.
    root_position_m : (N, 3) float64, the wrist joint centre in the world, metres.
    root_quaternion_wxyz : (N, 4) float64, unit quaternions, ``world_from_root`` rotation.
    hand : ``"right"`` or ``"left"`` (the left hand is the mirror image of the right).
    """

    angles_deg: FloatArray
    root_position_m: FloatArray
    root_quaternion_wxyz: FloatArray
    hand: Hand = "right"

    def __post_init__(self) -> None:
        angles = _batch("angles_deg", self.angles_deg, NUM_DOFS)
        pos = _batch("root.position_m", self.root_position_m, 3)
        quat = _batch("root.quaternion_wxyz", self.root_quaternion_wxyz, 4)
        n = angles.shape[0]
        if pos.shape[0] == 1 and n > 1:
            pos = np.repeat(pos, n, axis=0)
        if quat.shape[0] == 1 and n > 1:
            quat = np.repeat(quat, n, axis=0)
        if pos.shape[0] != n or quat.shape[0] != n:
            raise PoseError(
                f"batch sizes differ: angles {n}, position {pos.shape[0]}, "
                f"quaternion {quat.shape[0]}"
            )
        norms = np.linalg.norm(quat, axis=1, keepdims=True)
        if np.any(norms < 1e-9):
            raise PoseError("root.quaternion_wxyz must not be zero")
        object.__setattr__(self, "angles_deg", angles)
        object.__setattr__(self, "root_position_m", pos)
        object.__setattr__(self, "root_quaternion_wxyz", quat / norms)
        object.__setattr__(self, "hand", check_hand(self.hand))

    # ------------------------------------------------------------------ construction
    @classmethod
    def trusted(
        cls,
        angles_deg: FloatArray,
        root_position_m: FloatArray,
        root_quaternion_wxyz: FloatArray,
        hand: Hand,
    ) -> HandPose:
        """A pose of arrays that are already valid, without the constructor's checks.

        For the hot path, where the arrays come out of a stage that was given a checked pose
        (the projection of its angles, the smoothed root): ``(N, 24)``, ``(N, 3)`` and
        ``(N, 4)`` finite float64 with unit quaternions, ``hand`` ``"right"`` or ``"left"``.
        The arrays are held, not copied. The checks would cost more than the stage itself.
        """
        pose = object.__new__(cls)
        object.__setattr__(pose, "angles_deg", angles_deg)
        object.__setattr__(pose, "root_position_m", root_position_m)
        object.__setattr__(pose, "root_quaternion_wxyz", root_quaternion_wxyz)
        object.__setattr__(pose, "hand", hand)
        return pose

    @classmethod
    def rest(cls, n: int = 1, hand: Hand = "right") -> HandPose:
        """The rest pose (flat open hand, identity root at the origin), repeated ``n`` times."""
        return cls(
            np.zeros((n, NUM_DOFS)),
            np.zeros((n, 3)),
            np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            hand,
        )

    @classmethod
    def from_angles(
        cls,
        angles: Mapping[str, float] | ArrayLike,
        *,
        position_m: ArrayLike = (0.0, 0.0, 0.0),
        quaternion_wxyz: ArrayLike = (1.0, 0.0, 0.0, 0.0),
        hand: Hand = "right",
    ) -> HandPose:
        """A pose from a DOF-name mapping (missing names are 0) or an ``(N, 24)`` array."""
        if isinstance(angles, Mapping):
            angles = angles_from_mapping(angles)
        return cls(
            np.asarray(angles, dtype=np.float64),
            np.asarray(position_m, dtype=np.float64),
            np.asarray(quaternion_wxyz, dtype=np.float64),
            hand,
        )

    @classmethod
    def concatenate(cls, poses: Iterable[HandPose]) -> HandPose:
        """Stack poses of the same hand into one batch."""
        items = list(poses)
        if not items:
            raise PoseError("cannot concatenate an empty list of poses")
        hands = {p.hand for p in items}
        if len(hands) != 1:
            raise PoseError(f"cannot concatenate poses of different hands: {sorted(hands)}")
        return cls(
            np.concatenate([p.angles_deg for p in items]),
            np.concatenate([p.root_position_m for p in items]),
            np.concatenate([p.root_quaternion_wxyz for p in items]),
            items[0].hand,
        )

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return int(self.angles_deg.shape[0])

    def __getitem__(self, index: int | slice) -> HandPose:
        sel = slice(index, index + 1 if index != -1 else None) if isinstance(index, int) else index
        if isinstance(index, int) and not -len(self) <= index < len(self):
            raise IndexError(f"pose index {index} out of range for batch of {len(self)}")
        return HandPose(
            self.angles_deg[sel],
            self.root_position_m[sel],
            self.root_quaternion_wxyz[sel],
            self.hand,
        )

    def angle(self, name: str) -> FloatArray:
        """The ``(N,)`` column of one DOF, by name."""
        from vhand_live.model.dofs import dof_index

        return self.angles_deg[:, dof_index(name)]

    def replace(
        self,
        *,
        angles_deg: ArrayLike | None = None,
        root_position_m: ArrayLike | None = None,
        root_quaternion_wxyz: ArrayLike | None = None,
        hand: Hand | None = None,
    ) -> HandPose:
        """A copy with some fields replaced."""
        return HandPose(
            self.angles_deg if angles_deg is None else np.asarray(angles_deg, dtype=np.float64),
            self.root_position_m
            if root_position_m is None
            else np.asarray(root_position_m, dtype=np.float64),
            self.root_quaternion_wxyz
            if root_quaternion_wxyz is None
            else np.asarray(root_quaternion_wxyz, dtype=np.float64),
            self.hand if hand is None else hand,
        )

    def allclose(self, other: HandPose, atol: float = 1e-9) -> bool:
        """True when both batches describe the same poses (quaternion sign ignored)."""
        if self.hand != other.hand or len(self) != len(other):
            return False
        dots = np.abs(np.sum(self.root_quaternion_wxyz * other.root_quaternion_wxyz, axis=1))
        return bool(
            np.allclose(self.angles_deg, other.angles_deg, atol=atol)
            and np.allclose(self.root_position_m, other.root_position_m, atol=atol)
            and np.allclose(dots, 1.0, atol=max(atol, 1e-12))
        )

    # ------------------------------------------------------------------ codecs
    def to_dict(self, index: int = 0) -> dict[str, Any]:
        """The ``vhand.pose/1`` fields of pose ``index``: plain Python values only."""
        return {
            "schema": POSE_SCHEMA,
            **pose_fields(
                self.angles_deg[index],
                self.root_position_m[index],
                self.root_quaternion_wxyz[index],
                self.hand,
            ),
        }

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        partial: bool = False,
        require_schema: bool = False,
        error: ErrorFactory = POSE_ERROR,
    ) -> HandPose:
        """A single pose from a ``vhand.pose/1`` map: the one decoder of its pose fields
        (``schema``, ``hand``, ``angles_deg``, ``root``), also under the wire's messages.

        With ``partial=False`` all 24 angles must be present; with ``partial=True`` missing
        angles are 0 (the rest value). Unknown angle names, NaN/inf and malformed roots raise
        ``error`` (default :class:`PoseError`; the wire passes its ``WireError``). A missing
        ``schema`` is taken as ``vhand.pose/1`` unless ``require_schema``. Extra top-level keys
        (``seq``, ``stamp``, ...) are ignored.
        """
        check_map(data, "a pose", error=error)
        schema = data.get("schema", None if require_schema else POSE_SCHEMA)
        if schema != POSE_SCHEMA:
            raise error(KIND_SCHEMA, f"schema must be {POSE_SCHEMA!r}, got {schema!r:.60}")
        values, given = angles_with_mask(data.get("angles_deg"), error=error)
        if not partial and not given.all():
            missing = [n for n, m in zip(DOF_NAMES, given, strict=True) if not m]
            raise error(
                KIND_FIELD, f"angles_deg is missing {len(missing)} DOF(s): {', '.join(missing)}"
            )
        root = check_map(
            data.get("root", {}), "root", "a map with position_m and quaternion_wxyz", error=error
        )
        position = check_array(
            root.get("position_m", [0.0, 0.0, 0.0]),
            "root.position_m",
            (3,),
            lists_only=True,
            error=error,
        )
        quaternion = check_array(
            root.get("quaternion_wxyz", [1.0, 0.0, 0.0, 0.0]),
            "root.quaternion_wxyz",
            (4,),
            lists_only=True,
            error=error,
        )
        hand = check_hand(data.get("hand", "right"), error=error)
        norm = float(np.linalg.norm(quaternion))
        if norm < 1e-9:
            raise error(KIND_FIELD, "root.quaternion_wxyz must not be zero")
        return cls.trusted(values[None, :], position[None, :], (quaternion / norm)[None, :], hand)

    def to_json(self, index: int = 0) -> str:
        """``vhand.pose/1`` map of pose ``index`` as JSON text."""
        return json.dumps(self.to_dict(index))

    @classmethod
    def from_json(cls, text: str | bytes, *, partial: bool = False) -> HandPose:
        """Inverse of :meth:`to_json`."""
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PoseError(f"pose JSON is malformed: {exc}") from None
        return cls.from_dict(data, partial=partial)

    def to_msgpack(self, index: int = 0) -> bytes:
        """``vhand.pose/1`` map of pose ``index`` as msgpack bytes."""
        return cast(bytes, msgpack.packb(self.to_dict(index), use_bin_type=True))

    @classmethod
    def from_msgpack(cls, payload: bytes, *, partial: bool = False) -> HandPose:
        """Inverse of :meth:`to_msgpack`."""
        try:
            data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except (ValueError, msgpack.UnpackException, TypeError) as exc:
            raise PoseError(f"pose msgpack is malformed: {exc}") from None
        return cls.from_dict(data, partial=partial)


def pose_fields(
    angles_deg: FloatArray,
    root_position_m: FloatArray,
    root_quaternion_wxyz: FloatArray,
    hand: Hand,
) -> dict[str, Any]:
    """The pose fields of a ``vhand.pose/1`` map, in its order: ``hand``, ``angles_deg`` (by DOF
    name), ``root``; of one pose's (24,), (3,) and (4,) arrays. The one encoder of them: the
    pose map (:meth:`HandPose.to_dict`) and the wire's messages both use it."""
    return {
        "hand": hand,
        "angles_deg": dict(zip(DOF_NAMES, angles_deg.tolist(), strict=True)),
        "root": {
            "position_m": root_position_m.tolist(),
            "quaternion_wxyz": root_quaternion_wxyz.tolist(),
        },
    }


def _plain_angles(angles: object) -> tuple[list[int], FloatArray] | None:
    """The DOF indices and values of a ``dict`` whose keys are all DOF names and whose values
    are all finite ``float``/``int`` (not ``bool``), checked as a whole (a decoded message's
    angles, in half the time of one by one); None for anything else."""
    if type(angles) is not dict:
        return None
    try:
        index = [DOF_INDEX[key] for key in angles]
    except (KeyError, TypeError):
        return None
    raw = list(angles.values())
    if not all(type(v) is float or type(v) is int for v in raw):
        return None
    try:
        numbers = np.array(raw, dtype=np.float64)
    except OverflowError:  # an int beyond float range
        return None
    return (index, numbers) if bool(np.isfinite(numbers).all()) else None


def angles_with_mask(
    angles: object, name: str = "angles_deg", *, error: ErrorFactory = POSE_ERROR
) -> tuple[FloatArray, BoolArray]:
    """``(values, given)``: a ``(24,)`` array of a DOF-name -> degrees map (missing names 0)
    and which DOFs it named. Raises ``error`` naming the offending key for a non-map, an
    unknown name or a value that is not a finite number."""
    check_map(angles, name, "a map of DOF name -> degrees", error=error)
    values = np.zeros(NUM_DOFS)
    given = np.zeros(NUM_DOFS, dtype=bool)
    fast = _plain_angles(angles)
    if fast is not None:  # every received pose: known names, plain finite numbers
        index, numbers = fast
        values[index] = numbers
        given[index] = True
        return values, given
    # otherwise one by one, so that the error names the offending key
    for key, value in cast(Mapping[object, object], angles).items():
        idx = DOF_INDEX.get(key) if isinstance(key, str) else None
        if idx is None:
            raise error(
                KIND_UNKNOWN_DOF,
                f"{name} has an unknown DOF name {key!r:.60}; expected one of: "
                f"{', '.join(DOF_NAMES)}",
            )
        values[idx] = check_number(value, f"{name}[{key!r}]", error=error)
        given[idx] = True
    return values, given


def angles_from_mapping(angles: Mapping[str, Any]) -> FloatArray:
    """A ``(24,)`` array from a DOF-name mapping; missing names are 0.

    Raises :class:`PoseError` naming the offending key for unknown names or non-finite values.
    """
    return angles_with_mask(angles)[0]
