"""Motions for simulated gloves: a pose at any time, played from the database's built-in signs.

:func:`asl_motion` is what ``vhand demo`` and ``--source sim:DRIVER`` make the simulated hand do:
the ASL alphabet (``asl-letters/A`` ... ``Z``, each held, with smooth transitions), then the
GOOD-BYE and GREEN signs (``asl-words``), looping.
"""

from __future__ import annotations

import string
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.pose import Hand, HandPose

FloatArray = NDArray[np.float64]

ASL_WORDS = ("asl-words/good-bye", "asl-words/green")


class KeyframeMotion:
    """Piecewise-linear joint angles through keyframes, looping; the root stays at rest.

    Parameters
    ----------
    times_s : (K,) strictly increasing keyframe times, from 0.
    angles_deg : (K, 24) keyframe angles.
    labels : (K,) the name of what each keyframe shows (for status and tests).
    """

    def __init__(
        self, times_s: FloatArray, angles_deg: FloatArray, labels: list[str], hand: Hand = "right"
    ) -> None:
        if times_s.ndim != 1 or times_s.shape[0] != angles_deg.shape[0] or times_s.shape[0] < 2:
            raise ValueError(
                f"need K >= 2 keyframe times and (K, 24) angles, got {times_s.shape}, "
                f"{angles_deg.shape}"
            )
        self.times_s = times_s
        self.angles_deg = angles_deg
        self.labels = labels
        self.hand: Hand = hand
        self.period_s = float(times_s[-1])

    def angles_at(self, t_s: float) -> FloatArray:
        """(24,) angles at time ``t_s`` (seconds, wrapped to the period)."""
        t = t_s % self.period_s
        i = int(np.searchsorted(self.times_s, t, side="right")) - 1
        i = min(max(i, 0), len(self.times_s) - 2)
        t0, t1 = self.times_s[i], self.times_s[i + 1]
        w = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        out: FloatArray = (1.0 - w) * self.angles_deg[i] + w * self.angles_deg[i + 1]
        return out

    def label_at(self, t_s: float) -> str:
        t = t_s % self.period_s
        i = int(np.searchsorted(self.times_s, t, side="right")) - 1
        return self.labels[max(i, 0)]

    def __call__(self, t_s: float) -> HandPose:
        return HandPose.from_angles(self.angles_at(t_s), hand=self.hand)


def asl_motion(
    db: Any,
    *,
    hand: Hand = "right",
    hold_s: float = 0.5,
    transition_s: float = 0.25,
    words: tuple[str, ...] = ASL_WORDS,
    word_fps: float = 20.0,
) -> KeyframeMotion:
    """The ASL alphabet then the signs in ``words``, from the gesture database ``db``.

    Letters that the database stores only as animations (J, Z) are played as animations.
    """
    times: list[float] = []
    angles: list[FloatArray] = []
    labels: list[str] = []
    t = 0.0

    def add(a: FloatArray, label: str, dt: float) -> None:
        nonlocal t
        times.append(t)
        angles.append(a)
        labels.append(label)
        t += dt

    def add_animation(key: str) -> None:
        anim_t, poses = db.get_animation(key).sample(fps=word_fps)
        steps = np.diff(anim_t, append=anim_t[-1] + 1.0 / word_fps)
        for k in range(len(poses)):
            add(poses.angles_deg[k], key, max(float(steps[k]), 1e-3))
        add(poses.angles_deg[-1], key, transition_s)

    for letter in string.ascii_uppercase:
        key = f"asl-letters/{letter}"
        if db.has_gesture(key):
            a = db.get_gesture(key).pose.angles_deg[0]
            add(a, key, hold_s)
            add(a, key, transition_s)
        elif db.has_animation(key):
            add_animation(key)
    for key in words:
        if db.has_animation(key):
            add_animation(key)
    if not times:
        raise ValueError("the database has none of the built-in ASL signs")
    # back to the first letter at the end of the loop
    add(angles[0], labels[0], 0.0)
    return KeyframeMotion(np.array(times), np.stack(angles), labels, hand)


def open_close_motion(period_s: float = 2.0, hand: Hand = "right") -> KeyframeMotion:
    """A hand that opens and closes into a fist (a database-free motion for tests and benches)."""
    from vhand_live.model.dofs import DIP_FLEX, MCP_FLEX, PIP_FLEX

    fist = np.zeros(24)
    fist[list(MCP_FLEX)] = 80.0
    fist[list(PIP_FLEX)] = 95.0
    fist[list(DIP_FLEX)] = 60.0
    return KeyframeMotion(
        np.array([0.0, period_s / 2, period_s]),
        np.stack([np.zeros(24), fist, np.zeros(24)]),
        ["open", "fist", "open"],
        hand,
    )


PoseAt = Callable[[float], HandPose]
