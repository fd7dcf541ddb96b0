"""The built-in groups, gestures and animations, and their idempotent seeding.

Groups (public names, see the README): ``asl-letters`` (``A``..``Z`` gestures, plus ``J``
and ``Z`` animations with their motion), ``asl-numbers`` (``0``..``9``), ``asl-words``
(``good-bye`` and ``green`` animations, the paper's two examples in section 5) and ``basic``
(``open``, ``fist``, ``point``, ``ok``, ``thumbs-up``, ``pinch``, ``grasp``).

Seeding runs when a database is opened and its ``builtins_version`` differs from
:data:`BUILTINS_VERSION`: missing built-ins are inserted, built-ins of an older version are
brought up to date, and nothing a user made is touched. It runs in one transaction, so two
processes opening a new file at once seed it once.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    from vhand_live.db.handshapes import Handshape
    from vhand_live.db.records import Keyframe
    from vhand_live.db.store import GestureDB
    from vhand_live.db.tables import Tables as _Writer
    from vhand_live.model.pose import HandPose

# Opening a database reads BUILTINS_VERSION on every command; the handshapes and poses are
# imported only when the built-ins are (re)seeded or asked for.

BUILTINS_VERSION: Final = "6"
META_KEY: Final = "builtins_version"

GROUPS: Final[dict[str, str]] = {
    "asl-letters": "ASL manual alphabet A-Z (J and Z also as animations with their motion)",
    "asl-numbers": "ASL numbers 0-9",
    "asl-words": "ASL words: GOOD-BYE and GREEN (paper section 5)",
    "basic": "basic gestures: open hand, fist, point, OK, thumbs up, pinch, grasp",
}


def gesture_groups() -> dict[str, tuple[str, dict[str, Handshape]]]:
    """The built-in gesture groups: ``{group: (kind of gesture, {name: handshape})}``."""
    from vhand_live.db.handshapes import BASIC, LETTERS, NUMBERS

    return {
        "asl-letters": ("ASL letter", LETTERS),
        "asl-numbers": ("ASL number", NUMBERS),
        "basic": ("basic gesture", BASIC),
    }


@dataclass(frozen=True)
class BuiltinAnimation:
    """A built-in animation: where it lives, what it shows, and its keyframes."""

    group: str
    name: str
    notes: str
    keyframes: tuple[Keyframe, ...]


def _with(
    shape: Handshape,
    *,
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    quaternion_wxyz: Iterable[float] | None = None,
    angles: Mapping[str, float] | None = None,
) -> HandPose:
    from vhand_live.db.handshapes import ORIENTATIONS
    from vhand_live.model.pose import HandPose

    base = shape.angles() | dict(angles or {})
    q = ORIENTATIONS[shape.orientation] if quaternion_wxyz is None else tuple(quaternion_wxyz)
    return HandPose.from_angles(base, position_m=position_m, quaternion_wxyz=q)


def _ry_quat(deg: float) -> FloatQuat:
    from vhand_live.model.rotations import matrix_to_quat, rot_y

    q = matrix_to_quat(rot_y(math.radians(deg)))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


FloatQuat = tuple[float, float, float, float]


def j_animation() -> tuple[Keyframe, ...]:
    """J: the I handshape; the hand drops, hooks toward the signer's left (+x) and twists
    (supination) so the little fingertip draws a J, ending with the palm toward the signer
    (yaml ``asl.letters.J``)."""
    from vhand_live.db.handshapes import LETTERS
    from vhand_live.db.records import Keyframe

    i = LETTERS["I"]
    # The twist is the forearm's (the root turns about its own, vertical, axis). Carrying it as
    # wrist_rot instead wrings the skin at the wrist, which the skinned mesh shows as a
    # contorted, pinched wrist half-way through.
    path = (  # (time s, wrist position m, forearm turn about +y deg)
        (0.0, (0.0, 0.0, 0.0), 0.0),
        (0.3, (0.0, -0.04, 0.0), 35.0),
        (0.55, (0.02, -0.06, 0.0), 90.0),
        (0.8, (0.045, -0.05, 0.0), 150.0),
    )
    return tuple(
        Keyframe(t, _with(i, position_m=p, quaternion_wxyz=_ry_quat(turn), angles={"wrist_rot": 0}))
        for t, p, turn in path
    )


def z_animation() -> tuple[Keyframe, ...]:
    """Z: the index traces a Z as the signer sees it: across to the signer's right (-x),
    diagonally down and back to the left (+x), across to the right again
    (yaml ``asl.letters.Z``). The hand moves and the wrist steers the index toward each corner
    (radial / ulnar deviation across, more flexion for the lower stroke), as a signer's does."""
    from vhand_live.db.handshapes import LETTERS
    from vhand_live.db.records import Keyframe

    z = LETTERS["Z"]
    # (time s, x m, y m, wrist_flex deg, wrist_dev deg: + = ulnar = toward -x). The index sits
    # radial of the wrist's axis, so it stands upright at about 7 deg ulnar: -10 and +25 lean it
    # equally far to either side, and the strokes across stay level. Flexion stays <= 35 deg
    # so that the drawn forearm's cut end stays out of view below the hand.
    corners = (
        (0.0, 0.04, 0.03, 15.0, -10.0),
        (0.3, -0.04, 0.03, 15.0, 25.0),
        (0.65, 0.04, -0.03, 35.0, -10.0),
        (0.95, -0.04, -0.03, 35.0, 25.0),
    )
    return tuple(
        Keyframe(t, _with(z, position_m=(x, y, 0.0), angles={"wrist_flex": flex, "wrist_dev": dev}))
        for t, x, y, flex, dev in corners
    )


def good_bye_animation() -> tuple[Keyframe, ...]:
    """GOOD-BYE: an open B hand, palm forward, the fingers bend and straighten together at
    the knuckles three times ("a wave of the fingers", paper section 5; yaml
    ``asl.signs.GOOD-BYE``, which notes no source was found for the exact form)."""
    from vhand_live.db.handshapes import LETTERS
    from vhand_live.db.records import Keyframe

    open_b = LETTERS["B"]
    thumb_out = {
        "thumb_cmc_flex": 0.0,
        "thumb_cmc_abd": 10.0,
        "thumb_mcp_flex": 10.0,
        "thumb_mcp_abd": 0.0,
        "thumb_ip_flex": 10.0,
    }
    bent = {f"{f}_mcp_flex": 60.0 for f in ("index", "middle", "ring", "pinky")} | {
        f"{f}_{j}_flex": v
        for f in ("index", "middle", "ring", "pinky")
        for j, v in (("pip", 10.0),)
    }
    frames = []
    for i in range(7):
        angles = thumb_out | (bent if i % 2 else {})
        frames.append(Keyframe(0.25 * i, _with(open_b, angles=angles)))
    return tuple(frames)


def green_animation() -> tuple[Keyframe, ...]:
    """GREEN: the G handshape, palm facing back, twisted to and fro by the forearm
    (pronation/supination) several times ("a rotation of the wrist of the ASL letter G",
    paper section 5; yaml ``asl.signs.GREEN``: G@Side-Twist)."""
    from vhand_live.db.handshapes import LETTERS
    from vhand_live.db.records import Keyframe

    g = LETTERS["G"]
    twist = ((0.0, 0.0), (0.2, 35.0), (0.45, -35.0), (0.7, 35.0), (0.95, -35.0), (1.15, 0.0))
    return tuple(Keyframe(t, _with(g, angles={"wrist_rot": rot})) for t, rot in twist)


def builtin_animations() -> tuple[BuiltinAnimation, ...]:
    """All built-in animations."""
    return (
        BuiltinAnimation("asl-letters", "J", "ASL letter J with its motion", j_animation()),
        BuiltinAnimation("asl-letters", "Z", "ASL letter Z with its motion", z_animation()),
        BuiltinAnimation(
            "asl-words", "good-bye", "ASL GOOD-BYE: a wave of the fingers", good_bye_animation()
        ),
        BuiltinAnimation(
            "asl-words", "green", "ASL GREEN: the letter G with a wrist twist", green_animation()
        ),
    )


def builtin_gestures() -> Iterable[tuple[str, str, HandPose, str]]:
    """``(group, name, pose, notes)`` of every built-in gesture."""
    for group, (kind, shapes) in gesture_groups().items():
        for name, shape in shapes.items():
            yield group, name, shape.pose(), shape.notes(f"{kind} {name}")


def seed_builtins(db: GestureDB, *, force: bool = False) -> bool:
    """Seed or update the built-ins unless this version already is; True if it wrote.

    ``force`` re-seeds even at the current version (restores deleted or edited built-ins).
    """
    if not force and db.meta(META_KEY) == BUILTINS_VERSION:
        return False
    with db.transaction() as w:
        if not force and w.meta(META_KEY) == BUILTINS_VERSION:
            return False  # another process seeded it meanwhile
        _seed(w)
        w.set_meta(META_KEY, BUILTINS_VERSION)
    return True


def _seed(w: _Writer) -> None:
    from vhand_live.db.posejson import pose_to_json
    from vhand_live.db.records import default_hand_size

    size = default_hand_size()
    for name, description in GROUPS.items():
        w.ensure_builtin_group(name, description)
    for group, name, pose, notes in builtin_gestures():
        w.upsert_builtin_gesture(group, name, pose_to_json(pose), size, notes)
    for anim in builtin_animations():
        w.replace_builtin_animation(anim.group, anim.name, anim.keyframes, anim.notes, size)
    from vhand_live.db.two_handed import seed_two_handed

    seed_two_handed(w)
