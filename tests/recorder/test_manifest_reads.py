"""What ``vhand serve`` reads of the recordings under its folder on start: each manifest once.

The reads are counted with a Python audit hook on the real files (``open`` events), while
:func:`finalise_interrupted_under` finalises a recording whose writer is gone (a real process
that has exited) and leaves a complete one untouched.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.recorder.test_recorder import small_rig, synthetic_outputs
from vhand_live.model import HandPose
from vhand_live.recorder import RecordingWriter, load_recording
from vhand_live.recorder.manifest import finalise_interrupted_under

_WATCHED: list[tuple[set[str], list[str]]] = []  # (paths, reads seen) while a count runs


def _audit(event: str, args: tuple[Any, ...]) -> None:
    if event != "open" or not _WATCHED or not isinstance(args[0], (str, Path)):
        return
    path, mode, flags = str(args[0]), args[1], args[2]
    reading = (
        ("r" in mode and "+" not in mode)
        if isinstance(mode, str)
        else (flags & os.O_ACCMODE) == os.O_RDONLY
    )
    paths, seen = _WATCHED[-1]
    if reading and path in paths:
        seen.append(path)


sys.addaudithook(_audit)


@contextmanager
def counted_reads(*paths: Path) -> Iterator[list[str]]:
    """The read opens of ``paths`` made inside the block, one entry per open."""
    seen: list[str] = []
    _WATCHED.append(({str(p) for p in paths}, seen))
    try:
        yield seen
    finally:
        _WATCHED.pop()


def _recording(folder: Path, frames: int) -> None:
    with RecordingWriter(folder, [small_rig()[0]], prefix="k", fps=10.0) as w:
        for i in range(frames):
            pose = HandPose.from_angles({"index_mcp_flex": 10.0 * i})
            w.add_frame(i, i / 10.0, pose, synthetic_outputs([0], i))


def test_the_start_reads_each_manifest_once(tmp_path: Path) -> None:
    """A recording left ``recording`` by a writer that is gone: its manifest is read once and
    rewritten as ``interrupted`` with its frames; a complete one is read once and untouched."""
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    _recording(killed, 3)
    _recording(whole, 2)
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], check=True,
                          capture_output=True, text=True)  # fmt: skip
    manifest = json.loads((killed / "manifest.json").read_text())
    manifest.update(
        status="recording",
        writer={"pid": int(gone.stdout), "host": socket.gethostname(), "started_ticks": 1},
    )
    (killed / "manifest.json").write_text(json.dumps(manifest, indent=1))
    before = (whole / "manifest.json").read_bytes()

    with counted_reads(killed / "manifest.json", whole / "manifest.json") as reads:
        done = finalise_interrupted_under(tmp_path)
    assert sorted(reads) == sorted([str(killed / "manifest.json"), str(whole / "manifest.json")])
    assert [r.folder for r in done] == [killed.resolve()]
    assert done[0].manifest["status"] == "interrupted" and len(done[0].frames) == 3
    on_disk = load_recording(killed).manifest
    assert on_disk["status"] == "interrupted" and on_disk["frames"] == manifest["frames"]
    assert (whole / "manifest.json").read_bytes() == before
    with counted_reads(killed / "manifest.json") as again:
        assert finalise_interrupted_under(tmp_path) == []  # final now: its head says so
    assert again == [str(killed / "manifest.json")]
