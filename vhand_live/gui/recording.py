"""The Recording panel's recordings, run in the background so that the window keeps drawing.

A recording renders every frame offline (the paper's stopped clock, :func:`~vhand_live.recorder.
record_offline`), which takes from a fraction of a second to minutes. It runs on a worker thread
with its own offscreen renderer: the window's OpenGL context belongs to the UI thread, so the
worker makes an EGL context of its own, as ``vhand render`` does. The window's skin of the hand
(plain arrays, never changed once built) is handed to the worker, so it builds none.

The UI thread reads the progress every frame (:attr:`BackgroundRecording.frames_done`, an int
only the worker writes). Cancel sets an event that the worker checks after every frame: the
recording then stops at that frame and is finalised as ``interrupted``, its manifest listing
exactly the frames on disk (what :func:`record_offline` does when its loop is stopped).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vhand_live.errors import RecordingError, VHandError
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize

if TYPE_CHECKING:
    from vhand_live.recorder import RecorderStats
    from vhand_live.recorder.offline import ProgressCallback
    from vhand_live.render import Renderer, RenderStyle
    from vhand_live.render.camera import CameraRig
    from vhand_live.render.mesh import HandMesh

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecordingPlan:
    """Everything one recording needs, validated and copied on the UI thread before it starts
    (the user may move a camera or edit the animation while it runs)."""

    poses: HandPose | dict[Hand, HandPose]  # one hand's batch, or both hands' (same length)
    times_s: np.ndarray
    rig: CameraRig  # a copy at the recording's image size
    cameras: tuple[int, ...]
    out_dir: Path
    prefix: str
    fps: float
    style: RenderStyle
    depth: bool
    masks: bool
    hand_size: HandSize | dict[Hand, HandSize]  # the hand's, or each hand's of a pair
    source: dict[str, Any]
    overwrite: bool

    @property
    def image_size(self) -> tuple[int, int]:
        width, height = self.rig.by_id(self.cameras[0]).size
        return int(width), int(height)

    @property
    def total(self) -> int:
        poses = self.poses
        return len(poses) if isinstance(poses, HandPose) else len(next(iter(poses.values())))

    def size_of(self, hand: Hand) -> HandSize:
        """The size ``hand`` is recorded at."""
        size = self.hand_size
        return size if isinstance(size, HandSize) else size[hand]

    @property
    def hands(self) -> tuple[Hand, ...]:
        """The hands recorded."""
        return (self.poses.hand,) if isinstance(self.poses, HandPose) else tuple(self.poses)

    def run(self, renderer: Renderer, progress: ProgressCallback | None = None) -> RecorderStats:
        """Render and write every frame with ``renderer`` (on the thread that owns it)."""
        from vhand_live.recorder import record_offline

        return record_offline(
            self.poses,
            self.times_s,
            renderer,
            self.rig,
            self.cameras,
            self.out_dir,
            prefix=self.prefix,
            fps=self.fps,
            style=self.style,
            depth=self.depth,
            masks=self.masks,
            hand_size=self.hand_size,
            source=self.source,
            force=self.overwrite,
            progress=progress,
        )


class RecordingCancelled(RecordingError):
    """Raised inside the worker's progress callback to stop :func:`record_offline`."""


class BackgroundRecording:
    """One recording on its own thread; poll :attr:`running`, :attr:`frames_done`, then the
    outcome (:attr:`cancelled`, :attr:`error`, :attr:`frames_written`).

    Parameters
    ----------
    plan : what to record.
    meshes : skins of the plan's hands at its size for the worker's renderer (none: it builds
        its own, in the worker).
    """

    def __init__(self, plan: RecordingPlan, meshes: Sequence[HandMesh] = ()) -> None:
        self.plan = plan
        self.manifest = plan.out_dir / "manifest.json"
        self.frames_done = 0
        self.frames_written = 0  # as the final manifest lists them
        self.cancelled = False
        self.error: VHandError | None = None
        self._meshes = tuple(meshes)
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gui-recording", daemon=True)
        self._thread.start()

    @property
    def total(self) -> int:
        return self.plan.total

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def cancel(self) -> None:
        """Stop after the frame being rendered; the frames written so far stay listed."""
        self._cancel.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the worker to finish; True if it has."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _progress(self, done: int, total: int) -> None:
        self.frames_done = done
        if self._cancel.is_set() and done < total:
            raise RecordingCancelled(f"cancelled after {done} of {total} frame(s)")

    def _run(self) -> None:
        from vhand_live.db.records import first_size
        from vhand_live.render import Renderer

        try:
            first = first_size(self.plan.hand_size)
            renderer = Renderer.offscreen(self.plan.image_size, hand_size=first)
        except VHandError as exc:
            self.error = exc
            return
        try:
            if self._meshes:
                renderer.use_meshes(self._meshes)
            stats = self.plan.run(renderer, self._progress)
            self.frames_written = stats.written
        except RecordingCancelled:
            self.cancelled = True
            self.frames_written = _listed_frames(self.plan.out_dir)
        except VHandError as exc:
            self.error = exc
        except Exception as exc:  # a bug must reach the status bar, not die with the thread
            log.exception("background recording to %s failed", self.plan.out_dir)
            self.error = RecordingError(f"recording failed: {type(exc).__name__}: {exc}")
        finally:
            renderer.close()


def _listed_frames(folder: Path) -> int:
    from vhand_live.recorder import load_recording

    try:
        return len(load_recording(folder).frames)
    except RecordingError:
        return 0


__all__ = ["BackgroundRecording", "RecordingCancelled", "RecordingPlan"]
