"""The daemon's per-sample work in one numba call: calibration -> smoothing -> projection ->
keypoints.

Each stage is its own kernel in its own module (the calibration's affine fold,
:func:`~vhand_live.smoothing.one_euro.one_euro_row`,
:func:`~vhand_live.constraints.nearest_feasible.project_one_ws`,
:func:`~vhand_live.model.kinematics.keypoints_into`); :func:`process_sample` only runs them in
the pipeline's order on one sample. Called one by one from Python, the stages cost a few
microseconds of arithmetic each and several times that in calls, array checks and temporary
arrays; here one call does them all in preallocated scratch (:class:`SampleScratch`) and writes
the published pose and its keypoints into one output block (:data:`OUT_SIZE` floats) that the
caller allocates per sample, because what is published must not change afterwards.

The stages' results are those of the separate calls, bit for bit, except for sums taken in
another order: the calibration's (numpy's matrix product runs through BLAS; ``to_angles``
normalises a sample with a missing channel before its product; ~1e-13 deg apart) and the
root quaternion's norm (``HandPose`` uses ``np.linalg.norm``; ~1e-16).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.constraints.engine import CHANGE_EPS_DEG
from vhand_live.constraints.nearest_feasible import _WS_FLOATS, _WS_INTS, project_one_ws
from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import NUM_DOFS, NUM_KEYPOINTS
from vhand_live.model.kinematics import (
    KEYPOINTS_WORKSPACE,
    NUM_NODES,
    SkeletonArrays,
    keypoints_into,
)
from vhand_live.smoothing.one_euro import (
    HOLD,
    START,
    STATE_ANGLES,
    STATE_POSITION,
    STATE_QUATERNION,
    STEP,
    keep_output,
    one_euro_row,
    start_state,
)

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

# The output block: the published pose (angles, root position, root quaternion), then its
# (21, 3) world keypoints.
OUT_ANGLES = 0
OUT_POSITION = NUM_DOFS
OUT_QUATERNION = OUT_POSITION + 3
OUT_KEYPOINTS = OUT_QUATERNION + 4
OUT_SIZE = OUT_KEYPOINTS + 3 * NUM_KEYPOINTS

# What :func:`process_sample` returns when it did not produce a pose (nothing was changed);
# otherwise it returns the number of DOFs the projection changed.
ANGLES_NOT_FINITE = -2  # the sample is dropped
STAMP_NOT_FINITE = -3  # the smoother refuses the stamp

# No smoother configured (the smoothing modes are ``one_euro.START`` .. ``BAD_STAMP``).
NO_SMOOTHING = -1

# The float scratch: the projection's workspace, then the stage results, then keypoint scratch.
_PROJECTION = 0
_INPUT_ANGLES = _PROJECTION + _WS_FLOATS
_INPUT_QUATERNION = _INPUT_ANGLES + NUM_DOFS
_SMOOTH_ANGLES = _INPUT_QUATERNION + 4
_SMOOTH_POSITION = _SMOOTH_ANGLES + NUM_DOFS
_SMOOTH_QUATERNION = _SMOOTH_POSITION + 3
CHANGE = _SMOOTH_QUATERNION + 4  # the projection's change per DOF (read by the caller)
_NODES = CHANGE + NUM_DOFS
_KEYPOINT_WS = _NODES + 3 * NUM_NODES
SCRATCH_SIZE = _KEYPOINT_WS + 9 * KEYPOINTS_WORKSPACE
# The int scratch: the projection's workspace, then the columns the projection moved.
MOVED = _WS_INTS
INT_SCRATCH_SIZE = MOVED + NUM_DOFS


def takes(values: object, width: int, dtype: type = np.float64) -> bool:
    """True when ``values`` is what :func:`process_sample`'s one compiled signature takes: a
    contiguous, writable (width,) array of ``dtype`` (numba compiles another signature for
    anything else, read-only arrays included, so those are converted first)."""
    return (
        type(values) is np.ndarray
        and values.shape == (width,)
        and values.dtype == dtype
        and values.flags.c_contiguous
        and values.flags.writeable
    )


def as_kernel_array(values: object, width: int) -> FloatArray | None:
    """``values`` as :func:`process_sample` takes it (itself when it already is; a float64
    copy of an integer or read-only (width,) array, as a glove's integer counts), or None for
    anything else."""
    if takes(values, width):
        return values  # type: ignore[return-value]
    if isinstance(values, np.ndarray) and values.shape == (width,) and values.dtype.kind in "iuf":
        return np.array(values, dtype=np.float64)
    return None


class SampleScratch:
    """Preallocated scratch of :func:`process_sample` (one per pipeline; used under its lock).

    ``change`` and ``moved`` are views of the last call's change per DOF and of the columns
    it moved (the first ``n`` of them for a call that returned ``n``).
    """

    def __init__(self) -> None:
        self.floats = np.zeros(SCRATCH_SIZE)
        self.ints = np.zeros(INT_SCRATCH_SIZE, dtype=np.int64)
        self.change = self.floats[CHANGE : CHANGE + NUM_DOFS]
        self.moved = self.ints[MOVED:INT_SCRATCH_SIZE]


def held_block(
    angles_deg: FloatArray, position_m: FloatArray, quaternion_wxyz: FloatArray
) -> FloatArray:
    """An output block holding a pose (its keypoints unset): the ``held`` of a pose that did
    not come out of :func:`process_sample` (the rest pose a pipeline starts from)."""
    block = np.zeros(OUT_SIZE)
    block[OUT_ANGLES:OUT_POSITION] = angles_deg
    block[OUT_POSITION:OUT_QUATERNION] = position_m
    block[OUT_QUATERNION:OUT_KEYPOINTS] = quaternion_wxyz
    return block


@numba.njit(cache=True)
def process_sample(
    values: FloatArray,
    gain: FloatArray,
    offset: FloatArray,
    uses: FloatArray,
    calibrate: bool,
    mask: BoolArray,
    use_mask: bool,
    held: FloatArray,
    root: FloatArray,
    own_root: bool,
    smoothing: int,
    dt_s: float,
    state: FloatArray,
    params: FloatArray,
    project: bool,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
    weights: FloatArray,
    base_offset: FloatArray,
    base_pre: FloatArray,
    base_post: FloatArray,
    segment_length: FloatArray,
    forearm_length: float,
    mirror: bool,
    floats: FloatArray,
    ints: IntArray,
    out: FloatArray,
) -> int:
    """One sample through every stage; the published pose and keypoints into ``out``.

    Parameters
    ----------
    values : (C,) raw channels when ``calibrate`` (angles = ``values @ gain + offset``, the
        calibration's affine fold; a DOF that a non-finite channel feeds, ``uses[c, j] != 0``,
        keeps its held value, as ``Calibration.to_angles`` leaves it unset), else (24,) angles.
    mask, use_mask : (24,) where False, the DOF keeps its value in ``held``.
    held : (OUT_SIZE,) the output block of the last published pose (:func:`held_block`).
    root, own_root : (7,) the input's root position and quaternion (normalised here, as a
        HandPose is) when ``own_root``, else the held pose's is used.
    smoothing, dt_s : the smoother's plan for this stamp (``one_euro.START`` .. ``BAD_STAMP``),
        or :data:`NO_SMOOTHING`; ``state`` (1, STATE_WIDTH) its state, ``params`` (5,).
    project, lim .. weights : the constraint set (``ConstraintEngine.kernel_args``).
    base_offset .. forearm_length, mirror : the skeleton (``SkeletonArrays``), a left hand.
    floats, ints : :class:`SampleScratch`.
    out : (OUT_SIZE,) the published pose and its keypoints.

    Returns
    -------
    The number of DOFs the projection moved by more than :data:`CHANGE_EPS_DEG` (their
    columns in ``ints[MOVED:]``, their changes in ``floats[CHANGE:]``), or a negative
    code (:data:`ANGLES_NOT_FINITE`, :data:`STAMP_NOT_FINITE`)
    and then nothing, the smoother's state included, has changed.
    """
    angles = floats[_INPUT_ANGLES : _INPUT_ANGLES + NUM_DOFS]
    if calibrate:
        for j in range(NUM_DOFS):
            acc = 0.0
            usable = mask[j]
            for c in range(values.shape[0]):
                if uses[c, j] != 0.0:
                    if not math.isfinite(values[c]):
                        usable = False
                    acc += values[c] * gain[c, j]
            angles[j] = acc + offset[j] if usable else held[OUT_ANGLES + j]
    else:
        for j in range(NUM_DOFS):
            angles[j] = values[j]
    if use_mask and not calibrate:
        for j in range(NUM_DOFS):
            if not mask[j]:
                angles[j] = held[OUT_ANGLES + j]
    for j in range(NUM_DOFS):
        if not math.isfinite(angles[j]):
            return ANGLES_NOT_FINITE
    if smoothing > HOLD:
        return STAMP_NOT_FINITE
    if own_root:
        root_position, root_quaternion = root[0:3], root[3:7]
    else:
        root_position = held[OUT_POSITION:OUT_QUATERNION]
        root_quaternion = held[OUT_QUATERNION:OUT_KEYPOINTS]
    quat = floats[_INPUT_QUATERNION : _INPUT_QUATERNION + 4]
    norm = math.sqrt(
        root_quaternion[0] * root_quaternion[0]
        + root_quaternion[1] * root_quaternion[1]
        + root_quaternion[2] * root_quaternion[2]
        + root_quaternion[3] * root_quaternion[3]
    )
    for j in range(4):
        quat[j] = root_quaternion[j] / norm
    # smoothing: the filter's output, in scratch
    s_angles = floats[_SMOOTH_ANGLES : _SMOOTH_ANGLES + NUM_DOFS]
    s_position = floats[_SMOOTH_POSITION : _SMOOTH_POSITION + 3]
    s_quat = floats[_SMOOTH_QUATERNION : _SMOOTH_QUATERNION + 4]
    row = state[0] if smoothing >= 0 else floats[0:0]
    if smoothing == STEP:
        one_euro_row(row, angles, root_position, quat, dt_s, params, s_angles, s_position, s_quat)
        keep_output(row, s_angles, s_position, s_quat)
    elif smoothing == HOLD:
        for j in range(NUM_DOFS):
            s_angles[j] = row[STATE_ANGLES + j]
        for j in range(3):
            s_position[j] = row[STATE_POSITION + j]
        for j in range(4):
            s_quat[j] = row[STATE_QUATERNION + j]
    else:
        for j in range(NUM_DOFS):
            s_angles[j] = angles[j]
        for j in range(3):
            s_position[j] = root_position[j]
        for j in range(4):
            s_quat[j] = quat[j]
        if smoothing == START:
            start_state(row, s_angles, s_position, s_quat)
    # the constraint projection, straight into the output
    out_angles = out[OUT_ANGLES : OUT_ANGLES + NUM_DOFS]
    change = floats[CHANGE : CHANGE + NUM_DOFS]
    moved = 0
    if project:
        project_one_ws(
            s_angles, -1, lim, ratio, tol, inter, bounds, infl, mid_max, gap, weights,
            out_angles, floats[_PROJECTION:_INPUT_ANGLES], ints[0:MOVED],
        )  # fmt: skip
        for j in range(NUM_DOFS):
            change[j] = out_angles[j] - s_angles[j]
            if abs(change[j]) > CHANGE_EPS_DEG:
                ints[MOVED + moved] = j
                moved += 1
    else:
        for j in range(NUM_DOFS):
            out_angles[j] = s_angles[j]
            change[j] = 0.0
    out_position = out[OUT_POSITION : OUT_POSITION + 3]
    out_quat = out[OUT_QUATERNION : OUT_QUATERNION + 4]
    for j in range(3):
        out_position[j] = s_position[j]
    for j in range(4):
        out_quat[j] = s_quat[j]
    # keypoints of the published pose
    skeleton = SkeletonArrays(base_offset, base_pre, base_post, segment_length, forearm_length)
    keypoints = out[OUT_KEYPOINTS:OUT_SIZE].reshape((NUM_KEYPOINTS, 3))
    nodes = floats[_NODES:_KEYPOINT_WS].reshape((NUM_NODES, 3))
    fk_ws = floats[_KEYPOINT_WS:SCRATCH_SIZE].reshape((KEYPOINTS_WORKSPACE, 3, 3))
    keypoints_into(out_angles, out_position, out_quat, mirror, skeleton, nodes, fk_ws, keypoints)
    return moved


# The pipeline calls the kernel with its constant arguments spread from tuples (the constraint
# set, the skeleton), which the kernel's typed signature cannot check: this is the same
# function, typed loosely.
run_sample: Callable[..., int] = process_sample
