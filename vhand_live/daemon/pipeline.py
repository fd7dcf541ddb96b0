"""The hot path: measurement -> pose -> smoothing -> constraint projection -> publish.

One :class:`Pipeline` per daemon. A source calls ``submit_*`` on its own thread; the whole
path runs there, under one lock, with no queue: the sample is published before the call
returns. What the slower consumers need is left in cheap slots: the live twin reads
:meth:`Pipeline.latest` at its own rate (always the newest pose, never a backlog), and
capture sinks (takes, recordings) get an append per pose.

Keypoint observations are fitted and placed first (:mod:`vhand_live.vision.fitting`: one
camera, several, or keypoints already in the world). A glove sample arrives as raw channels
with its calibration's affine form (:meth:`Pipeline.submit_channels`; see
:mod:`vhand_live.daemon.sources`), other sources as angles or whole poses.

Every sample then takes one numba call, :func:`vhand_live.daemon.sample_kernel.process_sample`:
calibration (glove samples), the mask merge with the held pose, smoothing, the projection and
the keypoints, in preallocated scratch; what is left in Python is the bookkeeping (counters,
the corrections map, the published record) and the publish call. The kernel's results are the
stages' own (``tests/daemon/test_sample_kernel.py`` checks every pose against the stages
called one by one); ``stage_cpu_us`` reports ``pose`` (the kernel call and the bookkeeping)
and ``publish``, timed on the first sample and one in :data:`STAGE_SAMPLE_EVERY`.

Smoothing comes before the projection, so that every published pose is feasible: the One Euro
filter moves each DOF at its own rate (its cutoff follows that DOF's speed) and the
inter-finger constraint set is not convex, so a blend of feasible poses can leave it. The
projection is stateless and exact; run last, it guarantees the constraints whatever the filter
did. The filter keeps its own (unprojected) output as its state: it smooths the measurement,
and the projection is a pure function of the filter's output. ``corrections_deg`` is the change
the projection made to the smoothed pose (plus, for a keypoint fit, the fit's own changes).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.constraints.engine import ConstraintEngine
from vhand_live.daemon import sample_kernel as sk
from vhand_live.daemon.config import DaemonConfig
from vhand_live.daemon.sockets import PosePublisher
from vhand_live.daemon.status import DaemonStats, stage_clock
from vhand_live.errors import VHandError
from vhand_live.model.dofs import DOF_NAMES, NUM_DOFS
from vhand_live.model.kinematics import HandKinematics, kinematics_for
from vhand_live.model.pose import Hand, HandPose
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.smoothing.one_euro import BAD_STAMP, PoseSmoother
from vhand_live.vision.alignment import MovableCamera
from vhand_live.vision.fitting import ObservationFitter
from vhand_live.vision.landmarks import landmark_model
from vhand_live.wire import KIND_WRONG_HAND, Observation
from vhand_live.wire.pose_encoder import PosePayloadEncoder

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class PublishedPose:
    """What was last published (the twin's and the snapshot's input).

    Attributes
    ----------
    pose : the corrected pose, N = 1.
    keypoints_m : (21, 3) its world keypoints.
    """

    seq: int
    stamp: float
    source: str
    pose: HandPose
    keypoints_m: FloatArray
    corrections_deg: dict[str, float]
    stale: bool = False


CaptureSink = Callable[[PublishedPose], None]


def _angles_of(pose: HandPose) -> FloatArray:
    """The (24,) angles of a one-pose HandPose as the kernel takes them (a writable float64
    row: a read-only one is copied, else numba would compile another signature)."""
    angles = sk.as_kernel_array(pose.angles_deg[0], NUM_DOFS)
    assert angles is not None  # a HandPose's angles are (N, 24) float64
    return angles


def _root_of(pose: HandPose) -> FloatArray:
    """The (7,) root position and quaternion of a one-pose HandPose (the kernel's ``root``)."""
    return np.concatenate((pose.root_position_m[0], pose.root_quaternion_wxyz[0]))


# Stand-ins for the kernel's arguments a call does not use (right types, never read).
_NO_GAIN = np.zeros((0, NUM_DOFS))
_NO_OFFSET = np.zeros(NUM_DOFS)
_NO_MASK = np.ones(NUM_DOFS, dtype=bool)
_NO_STATE = np.zeros((0, 1))
_NO_PARAMS = np.zeros(5)
_NO_ROOT = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
# The stage figures (stats.stage_cpu_us) time one sample in this many: reading the thread's CPU
# clock is a system call (~1.5 us in a VM), three of them a tenth of a sample's own work
STAGE_SAMPLE_EVERY = 16


class Pipeline:
    """Turns measurements into published, corrected poses (see the module docstring)."""

    def __init__(
        self,
        cfg: DaemonConfig,
        publisher: PosePublisher | None,
        stats: DaemonStats,
        rlog: RateLimitedLog,
        camera0: MovableCamera | None = None,
    ) -> None:
        self.cfg = cfg
        self.hand: Hand = cfg.source.hand
        self.publisher = publisher
        self.stats = stats
        self.rlog = rlog
        self.kinematics = kinematics_for(cfg.model.size)
        self._lock = threading.Lock()
        self._seq = 0
        self._untimed = 0  # samples until the stage figures time one (_stage_clock)
        self._latest: PublishedPose | None = None
        self._last_input = time.monotonic()
        self._held = HandPose.rest(hand=self.hand)
        self._ran = False  # whether the last _run published
        self._sinks: dict[str, CaptureSink] = {}
        self._encoder = PosePayloadEncoder()  # used under the lock only
        self.engine: ConstraintEngine | None = None
        self.smoother: PoseSmoother | None = None
        self._fitter: ObservationFitter | None = None
        # camera 0 (paper section 5): the pipeline aligns it, set_camera moves it, the twin
        # receives it; all through this one owner, which the daemon shares between its hands
        self.camera0 = camera0 if camera0 is not None else MovableCamera(cfg.twin.size)
        if cfg.constraints.enabled:
            self.engine = ConstraintEngine(cfg.constraints.rules)
        if cfg.smoothing.enabled:
            self.smoother = self._make_smoother()
        # the sample kernel's constraint arguments (unused, but typed, when constraints are off)
        self._constraint_args = (self.engine or ConstraintEngine()).kernel_args
        self._constants = self._constants_for(self.kinematics)
        self._scratch = sk.SampleScratch()
        held = self._held
        self._held_block = sk.held_block(
            held.angles_deg[0], held.root_position_m[0], held.root_quaternion_wxyz[0]
        )

    # ------------------------------------------------------------------ parts
    def warm_up(self) -> None:
        """Run a rest pose through the sample kernel once (a smoothing start and a step), on
        scratch copies, unpublished: JIT compilation or loading the compiled kernel from
        numba's cache happens at start-up, not on the first live sample."""
        rest = np.zeros(NUM_DOFS)
        held = sk.held_block(rest, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        smoother = self._make_smoother()
        state, scratch = smoother.state_rows(1), sk.SampleScratch()
        for mode, dt in ((sk.START, 0.0), (sk.STEP, 0.01)):
            sk.run_sample(
                rest, _NO_GAIN, _NO_OFFSET, _NO_GAIN, False, _NO_MASK, False, held, _NO_ROOT, False,
                mode, dt, state, smoother.params, *self._constants,
                scratch.floats, scratch.ints, np.empty(sk.OUT_SIZE),
            )  # fmt: skip

    def _make_smoother(self) -> PoseSmoother:
        sm = self.cfg.smoothing
        return PoseSmoother(min_cutoff=sm.min_cutoff_hz, beta=sm.beta, d_cutoff=sm.d_cutoff_hz)

    def warm_up_fitter(self) -> None:
        """Fit the rest pose's keypoints once (JIT compilation), then forget that warm start."""
        self._get_fitter().warm_up(self.hand)

    def _get_fitter(self) -> ObservationFitter:
        if self._fitter is None:
            # fits obey the configured constraints too (the default engine when they are off)
            self._fitter = ObservationFitter(
                self.engine,
                self.cfg.source.fit_size or None,
                landmarks=landmark_model(self.cfg.source.landmarks),
                one_view_pose_prior_mm=self.cfg.source.one_view_pose_prior_mm,
            )
        return self._fitter

    def reset_smoothing(self) -> None:
        """Forget the filter state (a new source must not be blended with the old one)."""
        with self._lock:
            if self.cfg.smoothing.enabled:
                self.smoother = self._make_smoother()

    # ------------------------------------------------------------------ capture
    def add_sink(self, name: str, sink: CaptureSink) -> None:
        """Call ``sink`` with every published pose (on the hot path: it must only append)."""
        with self._lock:
            self._sinks[name] = sink

    def remove_sink(self, name: str) -> None:
        with self._lock:
            self._sinks.pop(name, None)

    def latest(self) -> PublishedPose | None:
        """The newest published pose (a plain attribute read; no lock needed)."""
        return self._latest

    @property
    def seconds_since_input(self) -> float:
        return time.monotonic() - self._last_input

    # ------------------------------------------------------------------ inputs
    def submit_channels(
        self,
        stamp: float,
        channels: FloatArray,
        source: str,
        affine: tuple[FloatArray, FloatArray, BoolArray, FloatArray],
        exact: Callable[[FloatArray], tuple[FloatArray, BoolArray]],
        received: float | None = None,
    ) -> bool:
        """Calibrate and publish one glove sample; False when dropped.

        Parameters
        ----------
        channels : (C,) raw channels (float64, or integer counts).
        affine : the calibration's ``Calibration.affine`` (gain, offset, mask, uses), computed
            in the sample kernel (a DOF that a NaN channel feeds keeps its last value).
        exact : the calibration's ``to_angles``, for channels of another shape or kind (its
            checks say what is wrong).
        """
        t_in = stamp if received is None else received
        gain, offset, mask, uses = affine
        # the kernel trusts its arrays' shapes (numba does not check bounds)
        values = sk.as_kernel_array(channels, gain.shape[0])
        if values is None:
            angles, mask = exact(channels)
            return self.submit_angles(stamp, angles, source, mask=mask, received=received)
        with self._lock:
            cpu0 = self._stage_clock()
            self._run(values, gain, offset, uses, True, mask, True, None, stamp, t_in, source, cpu0)
            return self._ran

    def submit_angles(
        self,
        stamp: float,
        angles_deg: FloatArray,
        source: str,
        *,
        mask: BoolArray | None = None,
        root_position_m: FloatArray | None = None,
        root_quaternion_wxyz: FloatArray | None = None,
        received: float | None = None,
    ) -> bool:
        """Publish the pose of a (possibly partial) set of angles; False when dropped.

        Parameters
        ----------
        stamp : source time of the measurement, seconds since the epoch.
        angles_deg : (24,) angles in DOF order, degrees.
        mask : (24,) True where ``angles_deg`` is measured; other DOFs keep their last value.
        received : ``time.time()`` when the measurement reached us (latency origin); default
            ``stamp``.
        """
        t_in = stamp if received is None else received
        root: FloatArray | None = None
        if root_position_m is not None or root_quaternion_wxyz is not None:
            with self._lock:
                held = self._held
            pos = held.root_position_m[0] if root_position_m is None else root_position_m
            quat = (
                held.root_quaternion_wxyz[0]
                if root_quaternion_wxyz is None
                else root_quaternion_wxyz
            )
            try:
                checked = HandPose(np.zeros((1, NUM_DOFS)), pos[None, :], quat[None, :])
            except VHandError as exc:
                self._drop("field", f"pose from {source} rejected: {exc}")
                return False
            root = _root_of(checked)
        if not sk.takes(angles_deg, NUM_DOFS):
            try:
                angles_deg = np.array(angles_deg, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                self._drop("field", f"pose from {source} rejected: angles_deg: {exc}")
                return False
            if angles_deg.shape != (NUM_DOFS,):
                self._drop(
                    "field",
                    f"pose from {source} rejected: angles_deg must have shape ({NUM_DOFS},), "
                    f"got {angles_deg.shape}",
                )
                return False
        use_mask = mask is not None
        if mask is None:
            mask = _NO_MASK
        elif not sk.takes(mask, NUM_DOFS, np.bool_):
            mask = np.array(np.broadcast_to(mask, (NUM_DOFS,)), dtype=np.bool_)
        with self._lock:
            cpu0 = self._stage_clock()
            self._run(
                angles_deg, _NO_GAIN, _NO_OFFSET, _NO_GAIN, False, mask, use_mask, root, stamp,
                t_in, source, cpu0,
            )  # fmt: skip
            return self._ran

    def submit_pose(
        self, stamp: float, pose: HandPose, source: str, received: float | None = None
    ) -> bool:
        """Publish a full pose (playback); its hand is mirrored to the daemon's if needed."""
        root = _root_of(pose)
        angles = _angles_of(pose)
        with self._lock:
            cpu0 = self._stage_clock()
            self._run(
                angles, _NO_GAIN, _NO_OFFSET, _NO_GAIN, False, _NO_MASK, False, root, stamp,
                stamp if received is None else received, source, cpu0,
            )  # fmt: skip
            return self._ran

    def submit_observation(
        self, obs: Observation, received: float, source: str = "observation"
    ) -> bool:
        """Publish the pose of one decoded observation (angles, world or image keypoints)."""
        if obs.hand != self.hand:
            self._drop(
                KIND_WRONG_HAND,
                f"observation for the {obs.hand} hand; this daemon tracks the {self.hand}",
            )
            return False
        if obs.keypoints_m is not None or obs.keypoints_px is not None or obs.views:
            return self._submit_keypoints(obs, received, source)
        assert obs.angles_deg is not None
        return self.submit_angles(
            obs.stamp, obs.angles_deg, source, mask=obs.angles_mask, received=received
        )

    def _submit_keypoints(self, obs: Observation, received: float, source: str) -> bool:
        """Fit and place keypoints (:class:`~vhand_live.vision.fitting.ObservationFitter`);
        a single view's camera is aligned with camera 0 first (:attr:`camera0`)."""
        t0 = stage_clock()
        world_from_camera = None
        if obs.keypoints_px is not None and obs.camera is not None and not obs.views:
            world_from_camera = self.camera0.align(obs.camera)
        try:
            fitted = self._get_fitter().fit(
                obs, self.hand, world_from_camera=world_from_camera, guess=self._held
            )
        except VHandError as exc:
            self._drop("fit", f"keypoints could not be fitted: {exc}")
            return False
        if fitted.note:
            self.rlog.warning("placement", fitted.note)
        pose = fitted.pose
        if obs.angles_deg is not None and obs.angles_mask is not None:
            angles = np.where(obs.angles_mask, obs.angles_deg, pose.angles_deg[0])
            pose = pose.replace(angles_deg=angles[None, :])
        kinematics = kinematics_for(fitted.hand_size)
        self.stats.stage("fit", stage_clock() - t0)
        root = _root_of(pose)
        angles = _angles_of(pose)
        with self._lock:
            cpu0 = self._stage_clock()
            self._run(
                angles, _NO_GAIN, _NO_OFFSET, _NO_GAIN, False, _NO_MASK, False, root, obs.stamp,
                received, source, cpu0, kinematics=kinematics, corrections=fitted.changed(),
            )  # fmt: skip
            return self._ran

    # ------------------------------------------------------------------ the path
    def _stage_clock(self) -> float:
        """The thread's CPU clock on one sample in :data:`STAGE_SAMPLE_EVERY` (the first one
        included), for the ``pose`` and ``publish`` stage figures, whose means stay unbiased;
        NaN on the others, which are not timed."""
        self._untimed -= 1
        if self._untimed >= 0:
            return math.nan
        self._untimed = STAGE_SAMPLE_EVERY - 1
        return stage_clock()

    def _drop(self, kind: str, message: str) -> None:
        self.stats.drop(kind)
        self.rlog.warning(kind, message)

    def _run(
        self,
        values: FloatArray,
        gain: FloatArray,
        offset: FloatArray,
        uses: FloatArray,
        calibrate: bool,
        mask: BoolArray,
        use_mask: bool,
        root: FloatArray | None,
        stamp: float,
        t_in: float,
        source: str,
        cpu0: float,
        *,
        kinematics: HandKinematics | None = None,
        corrections: dict[str, float] | None = None,
    ) -> int:
        """Calibrate (or take angles), smooth, project, publish; the caller holds the lock.

        ``root`` (7,) is the input's root position and quaternion (default: the held pose's);
        ``kinematics`` gives the keypoints of a fitted pose at the fit's hand size (default the
        configured one); ``corrections`` are changes already made (by a fit). Returns the
        kernel's status (:mod:`~vhand_live.daemon.sample_kernel`); :attr:`_ran` is True when a
        pose was published (False when the sample was dropped).
        """
        self._ran = False
        smoother = self.smoother
        if smoother is None:
            mode, dt, state, params = sk.NO_SMOOTHING, 0.0, _NO_STATE, _NO_PARAMS
        else:
            mode, dt = smoother.plan(stamp, 1, self.hand)
            state, params = smoother.state_rows(1), smoother.params
        constants = self._constants if kinematics is None else self._constants_for(kinematics)
        block = np.empty(sk.OUT_SIZE)
        scratch = self._scratch
        status = sk.run_sample(
            values, gain, offset, uses, calibrate, mask, use_mask,
            self._held_block, _NO_ROOT if root is None else root, root is not None,
            mode, dt, state, params, *constants, scratch.floats, scratch.ints, block,
        )  # fmt: skip
        stats = self.stats
        if status < 0:
            if status == sk.ANGLES_NOT_FINITE:
                self._drop("non_finite", f"angles from {source} contain NaN/inf")
            elif status == sk.STAMP_NOT_FINITE:
                stats.received += 1
                stats.input_rate.tick()
                self._last_input = time.monotonic()
                assert smoother is not None and mode == BAD_STAMP
                smoother.check_stamp(stamp)
            return status
        if smoother is not None:
            smoother.commit(mode, stamp, self.hand, state)
        now = time.monotonic()
        stats.received += 1
        stats.input_rate.tick(now)
        self._last_input = now
        corrections = dict(corrections) if corrections else {}
        if status > 0:
            change = scratch.change.tolist()
            for j in scratch.moved[:status].tolist():
                name = DOF_NAMES[j]
                corrections[name] = corrections.get(name, 0.0) + change[j]
        if corrections:
            stats.corrected_poses += 1
            stats.corrected_dofs += len(corrections)
            stats.correction_rate.tick(now)
        pose = HandPose.trusted(
            block[None, sk.OUT_ANGLES : sk.OUT_POSITION],
            block[None, sk.OUT_POSITION : sk.OUT_QUATERNION],
            block[None, sk.OUT_QUATERNION : sk.OUT_KEYPOINTS],
            self.hand,
        )
        keypoints = block[sk.OUT_KEYPOINTS :].reshape(-1, 3)
        self._seq += 1
        self._held = pose
        self._held_block = block
        published = PublishedPose(self._seq, stamp, source, pose, keypoints, corrections)
        self._latest = published
        if math.isnan(cpu0):  # a sample the stage figures do not time
            self._publish(published)
        else:
            t1 = stage_clock()
            self._publish(published)
            t2 = stage_clock()
            stats.stage("pose", t1 - cpu0)
            stats.stage("publish", t2 - t1)
        stats.latency.add(time.time() - t_in)
        for sink in self._sinks.values():
            sink(published)
        self._ran = True
        return status

    def _constants_for(self, kinematics: HandKinematics) -> tuple[Any, ...]:
        """The sample kernel's constant arguments: the constraint set, the skeleton, the hand."""
        return (
            self.engine is not None,
            *self._constraint_args,
            *kinematics.arrays,
            self.hand == "left",
        )

    def _publish(self, p: PublishedPose) -> None:
        if self.publisher is None:
            return
        payload = self._encoder.encode(
            p.pose.angles_deg[0],
            p.pose.root_position_m[0],
            p.pose.root_quaternion_wxyz[0],
            p.keypoints_m,
            hand=p.pose.hand,
            seq=p.seq,
            stamp=p.stamp,
            source=p.source,
            corrections_deg=p.corrections_deg,
            stale=p.stale,
        )
        if self.publisher.send(payload, self.hand, p.stamp):
            self.stats.published += 1
            self.stats.publish_rate.tick()
        else:
            self.stats.publish_dropped += 1

    def mark_stale(self) -> bool:
        """Republish the held pose once, marked ``stale``; False if none or already stale."""
        with self._lock:
            last = self._latest
            if last is None or last.stale:
                return False
            self._seq += 1
            held = PublishedPose(
                self._seq, last.stamp, last.source, last.pose, last.keypoints_m, {}, stale=True
            )
            self._latest = held
            self.stats.stale_events += 1
            self._publish(held)
            return True
