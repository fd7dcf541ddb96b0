"""Reading and validating a recording's ``manifest.json`` (schema ``vhand.recording/1``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vhand_live.errors import RecordingError
from vhand_live.model.dofs import NUM_KEYPOINTS
from vhand_live.model.pose import HandPose
from vhand_live.recorder.storage import MANIFEST_NAME, RECORDING_SCHEMA, listed_files

# "recording": being written, or its writer was killed; the other three are final.
STATUSES = ("recording", "complete", "interrupted", "failed")
_CAMERA_MATRICES = {
    "K": (3, 3),
    "world_from_camera": (4, 4),
    "projection": (4, 4),
    "modelview": (4, 4),
}


@dataclass(frozen=True)
class Recording:
    """A loaded recording: its folder and manifest map (plain JSON values)."""

    folder: Path
    manifest: dict[str, Any]

    @property
    def frames(self) -> list[dict[str, Any]]:
        frames: list[dict[str, Any]] = self.manifest["frames"]
        return frames

    @property
    def cameras(self) -> list[dict[str, Any]]:
        cams: list[dict[str, Any]] = self.manifest["cameras"]
        return cams

    def camera(self, camera_id: int) -> dict[str, Any]:
        """The manifest's entry of camera ``camera_id``."""
        for cam in self.cameras:
            if cam["id"] == camera_id:
                return cam
        raise RecordingError(f"recording has no camera {camera_id}; it has {self.camera_ids}")

    @property
    def camera_ids(self) -> list[int]:
        return [int(c["id"]) for c in self.cameras]

    def path(self, name: str) -> Path:
        """Absolute path of a file the manifest names."""
        return self.folder / name

    def frame_text(self, frame: dict[str, Any]) -> dict[str, Any]:
        """The per-frame text file (``vhand.frame/1`` JSON) of a manifest frame entry."""
        try:
            data: dict[str, Any] = json.loads(self.path(frame["text"]).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise RecordingError(f"cannot read frame file {frame.get('text')!r}: {exc}") from None
        return data

    def poses(self) -> HandPose:
        """All frames' poses as one batch."""
        if not self.frames:
            raise RecordingError(f"recording {self.folder} has no frames")
        return HandPose.concatenate(HandPose.from_dict(f["pose"]) for f in self.frames)

    def times_s(self) -> np.ndarray:
        """(N,) frame times."""
        return np.array([float(f["time_s"]) for f in self.frames])


def load_recording(folder: str | Path) -> Recording:
    """Load a recording folder's manifest (structure checked by :func:`validate_manifest`)."""
    path = Path(folder)
    if path.is_file() and path.name == MANIFEST_NAME:
        path = path.parent
    manifest_path = path / MANIFEST_NAME
    try:
        data = json.loads(manifest_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{str(path)!r} is not a recording: no {MANIFEST_NAME}") from None
    except (OSError, ValueError) as exc:
        raise RecordingError(f"cannot read {manifest_path}: {exc}") from None
    problems = validate_manifest(data)
    if problems:
        raise RecordingError(
            f"{manifest_path} is not a valid {RECORDING_SCHEMA} manifest: "
            + "; ".join(problems[:5])
        )
    return Recording(path.resolve(), data)


def _matrix_ok(value: Any, shape: tuple[int, int]) -> bool:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return arr.shape == shape and bool(np.all(np.isfinite(arr)))


def validate_manifest(data: Any) -> list[str]:
    """Structural problems of a manifest map (empty list = valid)."""
    if not isinstance(data, dict):
        return [f"a manifest must be a JSON object, got {type(data).__name__}"]
    problems: list[str] = []
    if data.get("schema") != RECORDING_SCHEMA:
        problems.append(f"schema must be {RECORDING_SCHEMA!r}, got {data.get('schema')!r}")
    if data.get("status", "complete") not in STATUSES:
        problems.append(f"status must be one of {', '.join(STATUSES)}, got {data.get('status')!r}")
    cams = data.get("cameras")
    if not isinstance(cams, list) or not cams:
        return [*problems, "cameras must be a non-empty list"]
    ids: set[str] = set()
    for cam in cams:
        if not isinstance(cam, dict) or not isinstance(cam.get("id"), int):
            problems.append(f"camera entry without an integer id: {cam!r:.80}")
            continue
        ids.add(str(cam["id"]))
        size = cam.get("size")
        if not (
            isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) for v in size)
        ):
            problems.append(f"camera {cam['id']}: size must be [width, height], got {size!r}")
        for key, shape in _CAMERA_MATRICES.items():
            if not _matrix_ok(cam.get(key), shape):
                problems.append(f"camera {cam['id']}: {key} must be a finite {shape} matrix")
    frames = data.get("frames")
    if not isinstance(frames, list):
        return [*problems, "frames must be a list"]
    seen: set[int] = set()
    for frame in frames:
        problems.extend(_frame_problems(frame, ids, seen))
    return problems


def _frame_problems(frame: Any, camera_ids: set[str], seen: set[int]) -> list[str]:
    if not isinstance(frame, dict) or not isinstance(frame.get("index"), int):
        return [f"frame entry without an integer index: {frame!r:.80}"]
    i = frame["index"]
    out: list[str] = []
    if i in seen:
        out.append(f"frame {i} is listed twice")
    seen.add(i)
    if not isinstance(frame.get("time_s"), (int, float)):
        out.append(f"frame {i}: time_s must be a number")
    try:
        HandPose.from_dict(frame["pose"])
    except Exception as exc:
        out.append(f"frame {i}: pose: {exc}")
    if not isinstance(frame.get("text"), str):
        out.append(f"frame {i}: text must name the per-frame file")
    images = frame.get("images")
    if not isinstance(images, dict) or set(images) != camera_ids:
        out.append(f"frame {i}: images must name one file per camera {sorted(camera_ids)}")
    kps = frame.get("keypoints_px")
    if not isinstance(kps, dict) or set(kps) != camera_ids:
        out.append(f"frame {i}: keypoints_px must have one entry per camera")
        return out
    for cam, kp in kps.items():
        uv = kp.get("uv") if isinstance(kp, dict) else None
        vis = kp.get("visible") if isinstance(kp, dict) else None
        if not _matrix_ok(uv, (NUM_KEYPOINTS, 2)):
            out.append(f"frame {i} camera {cam}: keypoints_px.uv must be {NUM_KEYPOINTS} x 2")
        if not (isinstance(vis, list) and len(vis) == NUM_KEYPOINTS):
            out.append(f"frame {i} camera {cam}: keypoints_px.visible must list {NUM_KEYPOINTS}")
    return out


def validate_recording(folder: str | Path, *, decode: bool = True) -> Recording:
    """Check a recording end to end: manifest structure, every listed file present and (with
    ``decode``) decodable with the size its camera says. Raises :class:`RecordingError` listing
    the problems; returns the loaded :class:`Recording`.
    """
    from vhand_live.recorder.png import decode as decode_png

    rec = load_recording(folder)
    problems: list[str] = []
    sizes = {str(c["id"]): tuple(c["size"]) for c in rec.cameras}
    for name in listed_files(rec.manifest):
        if not rec.path(name).is_file():
            problems.append(f"missing file {name}")
    if decode and not problems:
        for frame in rec.frames:
            for key in ("images", "depth", "masks", "fingers"):
                for cam, name in frame.get(key, {}).items():
                    try:
                        arr = decode_png(rec.path(name).read_bytes())
                    except Exception as exc:
                        problems.append(f"{name} does not decode: {exc}")
                        continue
                    w, h = sizes[cam]
                    if arr.shape[:2] != (h, w):
                        problems.append(
                            f"{name} is {arr.shape[1]}x{arr.shape[0]}, camera says {w}x{h}"
                        )
            try:
                text = rec.frame_text(frame)
            except RecordingError as exc:
                problems.append(str(exc))
                continue
            if text.get("index") != frame["index"]:
                problems.append(f"{frame['text']} has index {text.get('index')}")
    if problems:
        raise RecordingError(f"recording {rec.folder} is damaged: " + "; ".join(problems[:5]))
    return rec
