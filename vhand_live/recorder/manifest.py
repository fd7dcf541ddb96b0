"""Reading and validating a recording's ``manifest.json`` (schema ``vhand.recording/1``).

Two frame layouts are read: today's one-hand layout (``pose``; per camera ``keypoints_px``
``{uv, visible}``), and the two-hand layout of a manifest that lists ``hands`` (``poses``
``{right, left}``, each a ``vhand.pose/1`` or absent; per camera ``keypoints_px`` ``{right:
{uv, visible}, left: {...}}``). :meth:`Recording.hand_frames` gives either as per-side maps.

A manifest that still says ``recording`` although its writer is gone (killed with SIGKILL: see
:func:`~vhand_live.recorder.storage.writer_gone`) reads as ``interrupted``, listing the frames of
its last flush and the complete frames the writer finished after it (rebuilt from their
per-frame files); :func:`finalise_interrupted` writes that manifest to disk.
"""

from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vhand_live.errors import RecordingError
from vhand_live.model.dofs import NUM_KEYPOINTS
from vhand_live.model.pose import HANDS, Hand, HandPose
from vhand_live.recorder.storage import (
    FRAME_SCHEMA,
    MANIFEST_NAME,
    RECORDING_SCHEMA,
    RESERVE_NAME,
    FileSink,
    listed_files,
    writer_gone,
)

log = logging.getLogger(__name__)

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

    @property
    def hands(self) -> list[Hand]:
        """The recorded sides: the manifest's ``hands`` (two-hand layout), or the one hand of
        the first frame's pose (``["right"]`` for an empty one-hand recording)."""
        listed = self.manifest.get("hands")
        if listed:
            return [h for h in HANDS if h in listed]
        if self.frames:
            hand = self.frames[0]["pose"].get("hand", "right")
            return ["left" if hand == "left" else "right"]
        return ["right"]

    @property
    def two_hands(self) -> bool:
        """True for the two-hand layout (``poses`` and per-side keypoints)."""
        return bool(self.manifest.get("hands"))

    def poses(self, hand: Hand | None = None) -> HandPose:
        """All frames' poses of one hand as one batch (``hand`` defaults to the only hand; a
        two-hand recording needs it, and every frame must hold that hand)."""
        if not self.frames:
            raise RecordingError(f"recording {self.folder} has no frames")
        if not self.two_hands:
            if hand is not None and hand not in self.hands:
                raise RecordingError(f"recording {self.folder} holds the {self.hands[0]} hand")
            return HandPose.concatenate(HandPose.from_dict(f["pose"]) for f in self.frames)
        if hand is None:
            raise RecordingError(
                f"recording {self.folder} holds two hands: say which ({', '.join(self.hands)})"
            )
        missing = [f["index"] for f in self.frames if hand not in f["poses"]]
        if missing:
            raise RecordingError(f"frames {missing[:5]} have no {hand} pose")
        return HandPose.concatenate(HandPose.from_dict(f["poses"][hand]) for f in self.frames)

    def hand_frames(self, frame: dict[str, Any]) -> dict[Hand, dict[str, Any]]:
        """One manifest frame per side, either layout: ``{side: {"pose": map,
        "keypoints_px": {camera: {uv, visible}}}}`` (the sides present in that frame)."""
        if not self.two_hands:
            side = self.hands[0]
            return {side: {"pose": frame["pose"], "keypoints_px": frame["keypoints_px"]}}
        return {
            side: {
                "pose": frame["poses"][side],
                "keypoints_px": {cam: kp[side] for cam, kp in frame["keypoints_px"].items()},
            }
            for side in HANDS
            if side in frame["poses"]
        }

    def times_s(self) -> np.ndarray:
        """(N,) frame times."""
        return np.array([float(f["time_s"]) for f in self.frames])


def _recording_folder(folder: str | Path) -> Path:
    """The recording folder of ``folder`` or of its ``manifest.json``."""
    path = Path(folder)
    return path.parent if path.is_file() and path.name == MANIFEST_NAME else path


def _parsed(path: Path, text: bytes | str) -> Any:
    """The manifest text of recording folder ``path`` as JSON values."""
    try:
        return json.loads(text)
    except ValueError as exc:
        raise RecordingError(f"cannot read {path / MANIFEST_NAME}: {exc}") from None


def _read_manifest(path: Path) -> Any:
    """The manifest of recording folder ``path``, read and parsed (not yet checked)."""
    manifest_path = path / MANIFEST_NAME
    try:
        text = manifest_path.read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"{str(path)!r} is not a recording: no {MANIFEST_NAME}") from None
    except OSError as exc:
        raise RecordingError(f"cannot read {manifest_path}: {exc}") from None
    return _parsed(path, text)


def _recording(path: Path, data: Any) -> Recording:
    """The recording of folder ``path`` whose manifest reads as ``data`` (checked by
    :func:`validate_manifest`; one whose writer is gone reads as ``interrupted``)."""
    problems = validate_manifest(data)
    if problems:
        raise RecordingError(
            f"{path / MANIFEST_NAME} is not a valid {RECORDING_SCHEMA} manifest: "
            + "; ".join(problems[:5])
        )
    if writer_gone(data):
        data = _as_interrupted(path, data)  # a new map: ``data`` stays what the disk holds
    return Recording(path.resolve(), data)


def load_recording(folder: str | Path) -> Recording:
    """Load a recording folder's manifest (structure checked by :func:`validate_manifest`)."""
    path = _recording_folder(folder)
    return _recording(path, _read_manifest(path))


def finalise_interrupted(folder: str | Path) -> Recording | None:
    """Write the ``interrupted`` manifest of a recording whose writer is gone (see the module
    docstring) and drop its disk reserve; None (nothing written) for any other recording."""
    path = _recording_folder(folder)
    return _finalised(path, _read_manifest(path))


def _finalised(path: Path, on_disk: Any) -> Recording | None:
    """:func:`finalise_interrupted` of folder ``path`` whose manifest, as read, is ``on_disk``."""
    rec = _recording(path, on_disk)
    if rec.manifest["status"] != "interrupted" or on_disk.get("status") != "recording":
        return None
    sink = FileSink(rec.folder)
    sink.write(MANIFEST_NAME, json.dumps(rec.manifest, indent=1).encode())
    sink.remove(RESERVE_NAME)
    return rec


def finalise_interrupted_under(root: str | Path) -> list[Recording]:
    """:func:`finalise_interrupted` for each recording folder directly under ``root`` whose
    manifest still says ``recording`` (what ``vhand serve`` does for its recordings folder on
    start); a folder that cannot be read is logged and left alone. Each manifest is read once:
    its head alone when that says it is final, else the whole, checked and finalised from that
    one read."""
    done: list[Recording] = []
    try:
        manifests = sorted(Path(root).glob(f"*/{MANIFEST_NAME}"))
    except OSError:
        return done
    for manifest in manifests:
        try:
            with manifest.open("rb") as f:
                head = f.read(4096)  # the header comes first: skip final ones unread
                if b'"status": "recording"' not in head:
                    continue
                text = head + f.read()
            rec = _finalised(manifest.parent, _parsed(manifest.parent, text))
        except (OSError, RecordingError) as exc:
            log.warning("recording %s: not checked: %s", manifest.parent, exc)
            continue
        if rec is not None:
            log.warning(
                "recording %s: %s; marked interrupted with the %d complete frame(s) on disk",
                rec.folder,
                rec.manifest["interrupted"]["reason"],
                len(rec.frames),
            )
            done.append(rec)
    return done


_FRAME_SCALARS = ("schema", "index", "time_s", "pose", "poses", "keypoint_names", "keypoints_m")
_VIEW_FILES = {"depth": "depth", "masks": "mask", "fingers": "fingers"}  # entry key: view key


def _as_interrupted(folder: Path, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` of a recording whose writer is gone, read as ``interrupted``: its listed frames
    and the complete ones on disk that the last flush did not list (a frame's text file is
    written after its images, so a frame with its text file is complete)."""
    listed = [f for f in data["frames"] if isinstance(f, dict)]
    indices = {f.get("index") for f in listed}
    own = re.compile(re.escape(str(data.get("prefix", ""))) + r"_(\d{6})\.json")
    found = []
    for p in sorted(folder.iterdir()):
        m = own.fullmatch(p.name)
        if m and int(m[1]) not in indices:
            entry = _entry_from_frame_file(folder, p)
            if entry is not None:
                found.append(entry)
    frames = sorted(listed + found, key=lambda f: int(f["index"]))
    if data.get("clock") != "live" and frames:
        # the offline clock lists frames 0..k, as the writer does
        run = 1
        while run < len(frames) and frames[run]["index"] == frames[0]["index"] + run:
            run += 1
        frames = frames[:run]
    writer = data["writer"]
    recovered = {
        **data,
        "status": "interrupted",
        "frame_count": len(frames),
        "frames": frames,
        "interrupted": {
            "reason": f"its writer (pid {writer['pid']} on {writer['host']}) is gone",
            "frames_listed": len(listed),
            "frames_found_on_disk": len(frames) - len(listed),
        },
    }
    if validate_manifest(recovered):  # a frame file that reads wrong: only the listed ones
        recovered.update(frames=listed, frame_count=len(listed))
        recovered["interrupted"].update(frames_found_on_disk=0)
    return recovered


def _entry_from_frame_file(folder: Path, path: Path) -> dict[str, Any] | None:
    """The manifest entry of a per-frame text file whose files are all on disk, else None."""
    try:
        text = json.loads(path.read_text(encoding="utf-8"))
        if text.get("schema") != FRAME_SCHEMA:
            return None
        entry: dict[str, Any] = {"index": int(text["index"]), "time_s": text["time_s"]}
        entry.update({k: text[k] for k in ("pose", "poses") if k in text})
        entry.update(text=path.name, images={}, keypoints_px={})
        for view in text["cameras"]:
            cam = str(view["id"])
            entry["images"][cam] = view["image"]
            for key, view_key in _VIEW_FILES.items():
                if view_key in view:
                    entry.setdefault(key, {})[cam] = view[view_key]
            uv, visible = view["keypoints_px"], view["visible"]
            entry["keypoints_px"][cam] = (
                {side: {"uv": uv[side], "visible": visible[side]} for side in uv}
                if isinstance(uv, dict)
                else {"uv": uv, "visible": visible}
            )
        entry.update({k: v for k, v in text.items() if k not in (*_FRAME_SCALARS, "cameras")})
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if not all((folder / name).is_file() for name in listed_files({"frames": [entry]})):
        return None
    return entry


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
    hands = data.get("hands")
    sides: list[str] | None = None
    if hands is not None:
        if not (isinstance(hands, list) and hands and all(h in HANDS for h in hands)) or len(
            set(hands)
        ) != len(hands):
            return [*problems, f"hands must list 'right' and/or 'left', got {hands!r}"]
        sides = list(hands)
    seen: set[int] = set()
    for frame in frames:
        problems.extend(_frame_problems(frame, ids, seen, sides))
    return problems


def _keypoint_problems(where: str, kp: Any) -> list[str]:
    out: list[str] = []
    uv = kp.get("uv") if isinstance(kp, dict) else None
    vis = kp.get("visible") if isinstance(kp, dict) else None
    if not _matrix_ok(uv, (NUM_KEYPOINTS, 2)):
        out.append(f"{where}: keypoints_px.uv must be {NUM_KEYPOINTS} x 2")
    if not (isinstance(vis, list) and len(vis) == NUM_KEYPOINTS):
        out.append(f"{where}: keypoints_px.visible must list {NUM_KEYPOINTS}")
    return out


def _frame_problems(
    frame: Any, camera_ids: set[str], seen: set[int], sides: list[str] | None = None
) -> list[str]:
    if not isinstance(frame, dict) or not isinstance(frame.get("index"), int):
        return [f"frame entry without an integer index: {frame!r:.80}"]
    i = frame["index"]
    out: list[str] = []
    if i in seen:
        out.append(f"frame {i} is listed twice")
    seen.add(i)
    if not isinstance(frame.get("time_s"), (int, float)):
        out.append(f"frame {i}: time_s must be a number")
    present: list[str] = []
    if sides is None:
        try:
            HandPose.from_dict(frame["pose"])
        except Exception as exc:
            out.append(f"frame {i}: pose: {exc}")
    else:
        poses = frame.get("poses")
        if not isinstance(poses, dict) or not poses or not set(poses) <= set(sides):
            out.append(f"frame {i}: poses must map some of {sides} to poses")
            poses = {}
        for side, pose in poses.items():
            try:
                if HandPose.from_dict(pose).hand != side:
                    out.append(f"frame {i}: poses.{side} is not a {side} hand's pose")
            except Exception as exc:
                out.append(f"frame {i}: poses.{side}: {exc}")
        present = list(poses)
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
        if sides is None:
            out.extend(_keypoint_problems(f"frame {i} camera {cam}", kp))
            continue
        if not isinstance(kp, dict) or set(kp) != set(present):
            out.append(f"frame {i} camera {cam}: keypoints_px must hold the hands {present}")
            continue
        for side in present:
            out.extend(_keypoint_problems(f"frame {i} camera {cam} {side}", kp[side]))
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
