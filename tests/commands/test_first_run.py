"""What a new user meets first, and a recording's integrity however the daemon is stopped.

Real processes throughout: ``vhand demo`` with an empty numba cache (a fresh install), a second
demo next to the first, ``vhand serve`` stopped the way systemd stops a service (SIGTERM to every
process it started), ``vhand warmup``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.endpoints import free_endpoints
from tests.processes import spawn
from vhand_live.client import ControlClient
from vhand_live.db import GestureDB
from vhand_live.recorder import validate_recording
from vhand_live.recorder.storage import RESERVE_NAME

# a cold start compiles every kernel: minutes on a busy two-core machine
COLD_TIMEOUT_S = 900


def vhand_env(tmp_path: Path, numba_cache: Path) -> dict[str, str]:
    env = dict(
        os.environ,
        VHAND_DB=str(tmp_path / "vhand.sqlite"),
        NUMBA_CACHE_DIR=str(numba_cache),
        PYTHONUNBUFFERED="1",
    )
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def run_demo(tmp_path: Path, env: dict[str, str], seconds: float) -> subprocess.CompletedProcess:
    ports = free_endpoints()
    cmd = [sys.executable, "-m", "vhand_live.cli", "demo", "--seconds", str(seconds)]
    cmd += [a for name, ep in ports.items() for a in (f"--{name}", ep)]
    return subprocess.run(
        cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=COLD_TIMEOUT_S
    )


def files_on_disk(folder: Path, prefix: str) -> set[str]:
    """Every frame file of the recording's prefix in ``folder`` (what a reader can find)."""
    own = re.compile(re.escape(prefix) + r"_\d{6}(_cam\d+)?(_depth|_mask|_fingers)?\.(png|json)")
    return {p.name for p in folder.iterdir() if own.fullmatch(p.name)}


def listed_files(manifest: dict[str, Any]) -> set[str]:
    out = set()
    for frame in manifest["frames"]:
        out.add(frame["text"])
        for key in ("images", "depth", "masks", "fingers"):
            out.update(frame.get(key, {}).values())
    return out


def assert_finalised(folder: Path) -> dict[str, Any]:
    """The manifest is final and lists exactly the frame files on disk; nothing is left over."""
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["status"] in ("complete", "interrupted"), manifest["status"]
    assert manifest["frame_count"] == len(manifest["frames"]) >= 1
    assert listed_files(manifest) == files_on_disk(folder, manifest["prefix"])
    assert not (folder / RESERVE_NAME).exists()
    assert not list(folder.glob(".*.tmp"))
    validate_recording(folder)
    return manifest


def assert_clean_stderr(stderr: str) -> None:
    assert "resource_tracker" not in stderr and "leaked" not in stderr, stderr
    assert "Traceback" not in stderr, stderr


@pytest.mark.timeout(2 * COLD_TIMEOUT_S)
def test_cold_first_demo_records_what_it_reports_and_a_second_keeps_it(tmp_path: Path) -> None:
    """A fresh install (empty numba cache): the demo compiles before its clock starts, prints a
    line per sign, and its recording lines say what the manifest lists; a second run writes a
    new folder and leaves the first recording untouched."""
    env = vhand_env(tmp_path, tmp_path / "numba-cache")
    first = run_demo(tmp_path, env, seconds=6)
    assert first.returncode == 0, first.stderr
    assert_clean_stderr(first.stderr)
    assert "stopped cleanly" in first.stdout
    assert re.search(r"^  asl-letters/[A-Z]\s+[\d.]+ poses/s", first.stdout, re.M), first.stdout
    folder = tmp_path / "vhand-demo" / "recording"
    manifest = assert_finalised(folder)
    reported = re.findall(
        r"(\d+) frame\(s\) listed in (\S+)/manifest.json \(status (\w+)\)", first.stdout
    )
    assert reported, first.stdout
    for frames, path, status in reported:
        assert Path(path) == folder.resolve()
        assert (int(frames), status) == (len(manifest["frames"]), manifest["status"])
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    second = run_demo(tmp_path, env, seconds=3)
    assert second.returncode == 0, second.stderr
    assert_clean_stderr(second.stderr)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert_finalised(tmp_path / "vhand-demo" / "recording-2")
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        takes = [a for a in db.list_animations("demo") if a.kind == "take"]
    assert len(takes) == 2


def descendants(pid: int) -> list[int]:
    """Every process started under ``pid`` (read from /proc), in any session."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


@pytest.mark.timeout(COLD_TIMEOUT_S)
def test_sigterm_to_every_process_of_serve_finalises_recording_and_take(tmp_path: Path) -> None:
    """systemd stops a service with SIGTERM to every process in it, the twin and the recorder's
    encoder processes included; whoever hears it first, the take is saved and the recording's
    manifest is final and lists every frame on disk."""
    ports = free_endpoints()
    env = vhand_env(tmp_path, Path(os.environ.get("NUMBA_CACHE_DIR", tmp_path / "numba-cache")))
    if "NUMBA_CACHE_DIR" not in os.environ:
        env.pop("NUMBA_CACHE_DIR")  # the package's own (warm) cache
    cmd = [sys.executable, "-m", "vhand_live.cli", "serve", "--headless"]
    cmd += ["--source", "playback:asl-words/green"]
    cmd += [a for name, ep in ports.items() for a in (f"--{name}", ep)]
    proc = spawn(cmd, logs=tmp_path, name="serve", cwd=tmp_path, env=env, start_new_session=True)
    try:
        with ControlClient(ports["control"], timeout_s=2.0) as control:
            deadline = time.monotonic() + 300
            while True:
                assert proc.poll() is None, proc.tail()
                assert time.monotonic() < deadline
                with contextlib.suppress(Exception):
                    # record_start waits for the twin's renderer; a client waits for it here
                    if control.request("status")["twin"]["state"] == "offscreen":
                        break
                time.sleep(0.2)
            assert control.request("take_start", group="lab", name="stopped")["ok"]
            start = control.request("record_start", name="rec", cameras=[0, 3], size=[64, 48])
            assert start["ok"], start
            folder = Path(start["path"])
            while True:
                twin = control.request("status")["twin"]
                if (twin.get("recording") or {}).get("written", 0) >= 3:
                    break
                assert proc.poll() is None and time.monotonic() < deadline, twin
                time.sleep(0.1)
        everyone = [proc.pid, *descendants(proc.pid)]
        assert len(everyone) >= 3  # the daemon, the twin, an encoder process (and helpers)
        for pid in everyone:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
        _, err = proc.finish(timeout=120)
    finally:
        proc.kill_all()  # the whole session: the twin and the encoders too
    assert proc.returncode == 0, err
    assert_clean_stderr(err)
    manifest = assert_finalised(folder)
    assert manifest["status"] == "complete"  # an unbounded recording: all it was asked for
    assert manifest["stats"]["written"] == len(manifest["frames"])
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        assert db.has_animation("lab/stopped")


@pytest.mark.timeout(COLD_TIMEOUT_S)
def test_warmup_runs_every_step(tmp_path: Path) -> None:
    """``vhand warmup`` (``make setup`` runs it) goes through each compile step and says so."""
    env = vhand_env(tmp_path, Path(os.environ.get("NUMBA_CACHE_DIR", tmp_path / "cache")))
    if "NUMBA_CACHE_DIR" not in os.environ:
        env.pop("NUMBA_CACHE_DIR")
    done = subprocess.run(
        [sys.executable, "-m", "vhand_live.cli", "warmup"],
        env=env,
        capture_output=True,
        text=True,
        timeout=COLD_TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr
    for step in ("daemon pipeline", "vision keypoint fitter", "batched forward", "renderer"):
        line = next(ln for ln in done.stdout.splitlines() if step in ln)
        assert re.search(r"\d+\.\d s$", line), line  # ran, not skipped


def test_shutdown_before_max_frames_marks_the_recording_interrupted(tmp_path: Path) -> None:
    """A recording planned for more frames than it got when it was stopped (here by the
    daemon's shutdown) says so in its manifest (the frames it lists are complete); one that
    reached max_frames is complete, finalised by the twin itself before record_stop."""
    from dataclasses import replace

    import zmq

    from tests.daemon.test_daemon import daemon_config, running

    cfg = daemon_config(tmp_path, spec="playback:asl-letters/A")
    cfg = replace(
        cfg,
        twin=replace(cfg.twin, enabled=True, headless=True, size=(64, 48)),
        recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(64, 48)),
    )
    ctx = zmq.Context()
    try:
        with running(cfg, ctx) as r:
            deadline = time.monotonic() + 120
            while r.stats()["twin"]["state"] != "offscreen":  # record_start waits for it
                assert time.monotonic() < deadline, r.stats()["twin"]
                time.sleep(0.1)
            assert r.control.request("record_start", name="done", cameras=[1], max_frames=2)["ok"]
            while not (r.stats()["twin"].get("recording") or {}).get("finished"):
                assert time.monotonic() < deadline, r.stats()["twin"]
                time.sleep(0.05)
            done = assert_finalised(tmp_path / "rec" / "done")  # before record_stop
            assert done["status"] == "complete" and len(done["frames"]) == 2
            stop = r.control.request("record_stop")
            assert stop["ok"] and stop["written"] == 2 and stop["status"] == "complete", stop
            start = r.control.request("record_start", name="short", cameras=[1], max_frames=10**6)
            assert start["ok"], start
            while (r.stats()["twin"].get("recording") or {}).get("written", 0) < 2:
                assert time.monotonic() < deadline, r.stats()["twin"]
                time.sleep(0.05)
    finally:
        ctx.term()
    short = assert_finalised(tmp_path / "rec" / "short")
    assert short["status"] == "interrupted"


def test_the_demo_banner_commands_run_as_printed(tmp_path: Path) -> None:
    """The banner's subscribe line runs as pasted into a shell whose PATH has no venv (the
    interpreter it names has pyzmq and msgpack), and it names the topic the poses go out on."""
    import shlex

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # the warm cache
    env.update(VHAND_DB=str(tmp_path / "vhand.sqlite"), PYTHONUNBUFFERED="1")
    env.pop("DISPLAY", None)
    done = run_demo(tmp_path, env, seconds=1)
    assert done.returncode == 0, done.stderr
    banner = {
        m.group(1): m.group(2) for m in re.finditer(r"^  (\w[\w ]*?):\s+(.*)$", done.stdout, re.M)
    }
    assert "topic 'pose/right'" in banner["corrected poses"], done.stdout
    interpreter = shlex.split(banner["subscribe"])[0]
    bare_shell = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    check = subprocess.run(
        f"{shlex.quote(interpreter)} -c 'import zmq, msgpack'",
        shell=True,
        env=bare_shell,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert check.returncode == 0, (interpreter, check.stderr)
