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

The step of one stream is one numba kernel, :func:`one_euro_row`, over its 24 angles, position
and quaternion and its state row; :class:`PoseSmoother` runs it per row of a batch, and the
daemon's per-sample kernel (:mod:`vhand_live.daemon.sample_kernel`) runs it between calibration
and the constraint projection, on the same state. The numpy helpers
:func:`smoothing_factor` and :func:`wrap_deg` state the same formulas for readers and tests.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError
from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import NUM_DOFS
from vhand_live.model.pose import Hand, HandPose

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi
# below this sine of the half-arc the slerp weights are linear (the arc is too short for sin)
SLERP_LINEAR_BELOW = 1e-6
# A stamp this far behind the last one is held (jitter, reordering); further back restarts the
# filter. A quarter second covers network reordering and is shorter than a visible freeze.
HOLD_BACKSTEP_S = 0.25


def smoothing_factor(cutoff_hz: FloatArray | float, dt_s: float) -> FloatArray:
    """Exponential smoothing factor of a first-order low-pass at ``cutoff_hz`` for step ``dt_s``."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return np.asarray(1.0 / (1.0 + tau / dt_s))


def wrap_deg(delta: FloatArray) -> FloatArray:
    """Angles wrapped to (-180, 180] degrees."""
    return np.asarray(180.0 - np.mod(180.0 - delta, 360.0))


@numba.njit(cache=True, inline="always")
def _alpha(cutoff_hz: float, dt_s: float) -> float:
    """Scalar :func:`smoothing_factor`."""
    return 1.0 / (1.0 + 1.0 / (TWO_PI * cutoff_hz) / dt_s)


# One stream's filter state, a row of :attr:`PoseSmoother.state`: the last output (angles,
# position, quaternion), then the low-passed speeds (per angle, per axis, of the rotation).
STATE_ANGLES = 0
STATE_POSITION = NUM_DOFS
STATE_QUATERNION = STATE_POSITION + 3
STATE_ANGLE_SPEED = STATE_QUATERNION + 4
STATE_POSITION_SPEED = STATE_ANGLE_SPEED + NUM_DOFS
STATE_ROTATION_SPEED = STATE_POSITION_SPEED + 3
STATE_WIDTH = STATE_ROTATION_SPEED + 1

# What the next call does with its input (:meth:`PoseSmoother.plan`).
START = 0  # (re)start the filter at the input, which passes through
STEP = 1  # one filter step
HOLD = 2  # the stamp repeats or steps back a little: the last output again
BAD_STAMP = 3  # the stamp is not finite: the call fails (:meth:`PoseSmoother.check_stamp`)


@numba.njit(cache=True)
def one_euro_row(
    state: FloatArray,
    angles: FloatArray,
    position: FloatArray,
    quat: FloatArray,
    dt_s: float,
    params: FloatArray,
    out_angles: FloatArray,
    out_position: FloatArray,
    out_quat: FloatArray,
) -> None:
    """One filter step of one stream; updates the speeds in ``state`` (not its last output).

    Parameters
    ----------
    state : (STATE_WIDTH,) the stream's state (see the ``STATE_*`` columns).
    angles (24,) degrees, position (3,) metres, quat (4,) wxyz: the new input.
    params : (5,) min_cutoff, beta, d_cutoff, beta_position, beta_rotation.
    out_angles, out_position, out_quat : the new output (may not alias ``state``).
    """
    min_cutoff, beta, d_cutoff, beta_position, beta_rotation = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
    )
    a_d = _alpha(d_cutoff, dt_s)
    for j in range(angles.shape[0]):
        last = state[STATE_ANGLES + j]
        # the shortest way round: wrapped to (-180, 180]
        step = 180.0 - (180.0 - (angles[j] - last)) % 360.0
        k = STATE_ANGLE_SPEED + j
        speed = state[k] + a_d * (step / dt_s - state[k])
        state[k] = speed
        out_angles[j] = last + _alpha(min_cutoff + beta * abs(speed), dt_s) * step
    for j in range(3):
        last = state[STATE_POSITION + j]
        step = position[j] - last
        k = STATE_POSITION_SPEED + j
        speed = state[k] + a_d * (step / dt_s - state[k])
        state[k] = speed
        a_p = _alpha(min_cutoff + beta_position * abs(speed), dt_s)
        out_position[j] = last + a_p * step
    # orientation: angular speed from the shortest arc, then slerp toward the input
    last_quat = state[STATE_QUATERNION : STATE_QUATERNION + 4]
    norm_a = 0.0
    norm_b = 0.0
    for j in range(4):
        norm_a += last_quat[j] * last_quat[j]
        norm_b += quat[j] * quat[j]
    norm_a = math.sqrt(norm_a)
    norm_b = math.sqrt(norm_b)
    dot = 0.0
    for j in range(4):
        dot += last_quat[j] * quat[j]
    arc = 2.0 * math.acos(min(abs(dot), 1.0))
    k = STATE_ROTATION_SPEED
    speed = state[k] + a_d * (arc / dt_s - state[k])
    state[k] = speed
    t = _alpha(min_cutoff + beta_rotation * abs(speed), dt_s)
    cos_half = dot / (norm_a * norm_b)
    sign = -1.0 if cos_half < 0.0 else 1.0
    half = math.acos(min(abs(cos_half), 1.0))
    sin_half = math.sin(half)
    if sin_half < SLERP_LINEAR_BELOW:
        w_a, w_b = 1.0 - t, t
    else:
        w_a, w_b = math.sin((1.0 - t) * half) / sin_half, math.sin(t * half) / sin_half
    norm = 0.0
    for j in range(4):
        q = w_a * last_quat[j] / norm_a + w_b * sign * quat[j] / norm_b
        out_quat[j] = q
        norm += q * q
    norm = math.sqrt(norm)
    for j in range(4):
        out_quat[j] /= norm


@numba.njit(cache=True, inline="always")
def keep_output(
    state: FloatArray, angles: FloatArray, position: FloatArray, quat: FloatArray
) -> None:
    """Make a stream's output its new last output."""
    for j in range(angles.shape[0]):
        state[STATE_ANGLES + j] = angles[j]
    for j in range(3):
        state[STATE_POSITION + j] = position[j]
    for j in range(4):
        state[STATE_QUATERNION + j] = quat[j]


@numba.njit(cache=True, inline="always")
def start_state(
    state: FloatArray, angles: FloatArray, position: FloatArray, quat: FloatArray
) -> None:
    """(Re)start a stream at ``angles, position, quat``: its last output, speeds zero."""
    keep_output(state, angles, position, quat)
    for j in range(STATE_ANGLE_SPEED, STATE_WIDTH):
        state[j] = 0.0


@numba.njit(cache=True)
def _one_euro_step(
    state: FloatArray,
    angles: FloatArray,
    position: FloatArray,
    quat: FloatArray,
    dt_s: float,
    params: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One filter step for N streams (:func:`one_euro_row` per row); updates ``state`` (N,
    STATE_WIDTH) and returns the (N, D) angles, (N, 3) positions and (N, 4) quaternions of the
    new output."""
    n, d = angles.shape
    out_angles = np.empty((n, d))
    out_position = np.empty((n, 3))
    out_quat = np.empty((n, 4))
    for i in range(n):
        one_euro_row(
            state[i], angles[i], position[i], quat[i], dt_s, params,
            out_angles[i], out_position[i], out_quat[i],
        )  # fmt: skip
        keep_output(state[i], out_angles[i], out_position[i], out_quat[i])
    return out_angles, out_position, out_quat


class PoseSmoother:
    """One Euro filter over a stream of :class:`HandPose` batches (each row its own stream).

    Call it with each new pose and its timestamp (seconds, increasing). A change of batch size
    or hand restarts the filter. A timestamp that repeats, or steps back by at most
    :data:`HOLD_BACKSTEP_S` (stamps jitter, messages overtake each other), returns the last
    output. A timestamp further back restarts the filter at the new pose: the source's clock
    was reset, or the last stamp was wrong (one stamp years ahead must not freeze the output
    until the clock catches up). ``restarts`` counts those.

    The filter's state is one array, :attr:`state` ``(N, STATE_WIDTH)``, so that a kernel that
    does more than smoothing (the daemon's per-sample kernel) can run the same step on it:
    :meth:`plan` says what a call at a stamp does, :meth:`state_rows` gives the state it works
    on and :meth:`commit` records that it was done.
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
        self.params = np.array(
            [self.min_cutoff, self.beta, self.d_cutoff, self.beta_position, self.beta_rotation]
        )
        self.restarts = 0
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next pose passes through unfiltered."""
        self._t: float | None = None
        self._hand: Hand | None = None
        self.state = np.zeros((0, STATE_WIDTH))

    def plan(self, t_s: float, n: int, hand: Hand) -> tuple[int, float]:
        """What a call with ``n`` poses of ``hand`` at ``t_s`` does: ``(START | STEP | HOLD |
        BAD_STAMP, dt_s)``. Changes nothing."""
        t = float(t_s)
        if not math.isfinite(t):
            return BAD_STAMP, 0.0
        if self._t is None or self.state.shape[0] != n or self._hand != hand:
            return START, 0.0
        dt = t - self._t
        if dt <= 0:
            return (HOLD, 0.0) if dt >= -HOLD_BACKSTEP_S else (START, 0.0)
        return STEP, dt

    def state_rows(self, n: int) -> FloatArray:
        """The state array a call with ``n`` poses works on: :attr:`state`, or a new one (for a
        START with another batch size) that :meth:`commit` installs."""
        return self.state if self.state.shape[0] == n else np.zeros((n, STATE_WIDTH))

    def check_stamp(self, t_s: float) -> None:
        """Raise the error of a :data:`BAD_STAMP` call."""
        raise ConfigError(f"smoothing timestamp must be finite, got {t_s!r}")

    def commit(self, mode: int, t_s: float, hand: Hand, state: FloatArray) -> None:
        """Record a planned call as done on ``state`` (from :meth:`state_rows`): the stamp, a
        restart, a START's new state."""
        if mode == HOLD:
            return
        if mode == START:
            if self._t is not None and state is self.state and self._hand == hand:
                self.restarts += 1  # a step back too far, not a first pose or a new stream
            self.state = state
            self._hand = hand
        self._t = float(t_s)

    def __call__(self, pose: HandPose, t_s: float) -> HandPose:
        """The filtered pose at time ``t_s``."""
        n = len(pose)
        mode, dt = self.plan(t_s, n, pose.hand)
        if mode == BAD_STAMP:
            self.check_stamp(t_s)
        if mode == HOLD:
            return self._last_output(pose.hand)
        state = self.state_rows(n)
        if mode == START:
            state[:, STATE_ANGLES:STATE_POSITION] = pose.angles_deg
            state[:, STATE_POSITION:STATE_QUATERNION] = pose.root_position_m
            state[:, STATE_QUATERNION:STATE_ANGLE_SPEED] = pose.root_quaternion_wxyz
            state[:, STATE_ANGLE_SPEED:] = 0.0
            self.commit(mode, t_s, pose.hand, state)
            return pose
        angles, position, quat = _one_euro_step(
            state,
            pose.angles_deg,
            pose.root_position_m,
            pose.root_quaternion_wxyz,
            dt,
            self.params,
        )
        self.commit(mode, t_s, pose.hand, state)
        return HandPose.trusted(angles, position, quat, pose.hand)

    def _last_output(self, hand: Hand) -> HandPose:
        state = self.state
        return HandPose.trusted(
            state[:, STATE_ANGLES:STATE_POSITION].copy(),
            state[:, STATE_POSITION:STATE_QUATERNION].copy(),
            state[:, STATE_QUATERNION:STATE_ANGLE_SPEED].copy(),
            hand,
        )
