"""One Euro filtering of pose streams (Casiez, Roussel & Vogel, CHI 2012).

Jitter at rest and lag in fast motion pull in opposite directions; the One Euro filter is a
first-order low-pass whose cutoff rises with the signal's (low-passed) speed:
``cutoff = min_cutoff + beta * |speed|``. Slow -> low cutoff, little jitter; fast -> high
cutoff, little lag.

:class:`PoseSmoother` filters every joint angle on its own (angle-aware: differences are
wrapped to (-180, 180] so a signal crossing +-180 deg is not dragged the long way round), the
root position per axis, and the root orientation on the sphere of unit quaternions: the
filtered orientation moves toward the new one by slerp along the shortest arc, with the cutoff
driven by the angular speed (quaternion-safe: q and -q are the same orientation).

Defaults (tuning by the paper's procedure: ``min_cutoff`` for jitter at rest, then ``beta``
for lag in fast moves, checked on 30 Hz MediaPipe-fitted poses):

- ``min_cutoff = 1.0`` Hz, ``d_cutoff = 1.0`` Hz: the paper's suggested starting values.
- ``beta = 0.02`` per deg/s: a finger flexing at 250 deg/s gets a 6 Hz cutoff (lag ~25 ms).
- ``beta_position = 10.0`` per m/s: a hand moving at 0.5 m/s gets a 6 Hz cutoff.
- ``beta_rotation = 2.0`` per rad/s: a wrist turning at 2.5 rad/s gets a 6 Hz cutoff.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError
from vhand_live.model.pose import HandPose
from vhand_live.model.rotations import quat_slerp

FloatArray = NDArray[np.float64]


def smoothing_factor(cutoff_hz: FloatArray | float, dt_s: float) -> FloatArray:
    """Exponential smoothing factor of a first-order low-pass at ``cutoff_hz`` for step ``dt_s``."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return np.asarray(1.0 / (1.0 + tau / dt_s))


def wrap_deg(delta: FloatArray) -> FloatArray:
    """Angles wrapped to (-180, 180] degrees."""
    return np.asarray(180.0 - np.mod(180.0 - delta, 360.0))


class PoseSmoother:
    """One Euro filter over a stream of :class:`HandPose` batches (each row its own stream).

    Call it with each new pose and its timestamp (seconds, increasing). A change of batch size
    or hand restarts the filter. A timestamp that does not advance returns the last output.
    """

    def __init__(
        self,
        min_cutoff: float = 1.0,
        beta: float = 0.02,
        d_cutoff: float = 1.0,
        *,
        beta_position: float = 10.0,
        beta_rotation: float = 2.0,
    ) -> None:
        for name, value, positive in (
            ("min_cutoff", min_cutoff, True),
            ("d_cutoff", d_cutoff, True),
            ("beta", beta, False),
            ("beta_position", beta_position, False),
            ("beta_rotation", beta_rotation, False),
        ):
            ok = isinstance(value, (int, float)) and math.isfinite(value)
            if not ok or value < 0 or (positive and value == 0):
                raise ConfigError(
                    f"smoothing.{name} must be a {'positive' if positive else 'non-negative'} "
                    f"number, got {value!r}"
                )
        self.min_cutoff = float(min_cutoff)
        self.beta = float(beta)
        self.d_cutoff = float(d_cutoff)
        self.beta_position = float(beta_position)
        self.beta_rotation = float(beta_rotation)
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next pose passes through unfiltered."""
        self._t: float | None = None
        self._last: HandPose | None = None
        self._angle_speed = np.zeros(0)
        self._pos_speed = np.zeros(0)
        self._rot_speed = np.zeros(0)

    def __call__(self, pose: HandPose, t_s: float) -> HandPose:
        """The filtered pose at time ``t_s``."""
        t = float(t_s)
        if not math.isfinite(t):
            raise ConfigError(f"smoothing timestamp must be finite, got {t_s!r}")
        last = self._last
        if last is None or self._t is None or len(last) != len(pose) or last.hand != pose.hand:
            self._start(pose, t)
            return pose
        dt = t - self._t
        if dt <= 0:
            return last
        a_d = smoothing_factor(self.d_cutoff, dt)

        # joint angles
        step = wrap_deg(pose.angles_deg - last.angles_deg)
        self._angle_speed = self._angle_speed + a_d * (step / dt - self._angle_speed)
        a = smoothing_factor(self.min_cutoff + self.beta * np.abs(self._angle_speed), dt)
        angles = last.angles_deg + a * step

        # root position, per axis
        step_p = pose.root_position_m - last.root_position_m
        self._pos_speed = self._pos_speed + a_d * (step_p / dt - self._pos_speed)
        a_p = smoothing_factor(self.min_cutoff + self.beta_position * np.abs(self._pos_speed), dt)
        position = last.root_position_m + a_p * step_p

        # root orientation: angular speed from the shortest arc, then slerp toward the input
        q_prev, q_new = last.root_quaternion_wxyz, pose.root_quaternion_wxyz
        dot = np.abs(np.sum(q_prev * q_new, axis=1))
        arc = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
        self._rot_speed = self._rot_speed + a_d * (arc / dt - self._rot_speed)
        a_r = smoothing_factor(self.min_cutoff + self.beta_rotation * np.abs(self._rot_speed), dt)
        quat = quat_slerp(q_prev, q_new, a_r)

        out = HandPose(angles, position, quat, pose.hand)
        self._t = t
        self._last = out
        return out

    def _start(self, pose: HandPose, t: float) -> None:
        n = len(pose)
        self._t = t
        self._last = pose
        self._angle_speed = np.zeros((n, pose.angles_deg.shape[1]))
        self._pos_speed = np.zeros((n, 3))
        self._rot_speed = np.zeros(n)
