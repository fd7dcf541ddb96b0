"""The live twin process (offscreen EGL) and recordings driven by control commands."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import zmq

from tests.test_daemon import ctx, daemon_config, running
from vhand_live.recorder import validate_recording

__all__ = ["ctx"]


def test_twin_renders_and_records_offscreen(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="playback:asl-words/green")
    cfg = replace(
        cfg,
        twin=replace(cfg.twin, enabled=True, headless=True, size=(160, 120), fps=20.0),
        recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(96, 72), fps=10.0),
    )
    with running(cfg, ctx) as r:
        c = r.control
        deadline = time.monotonic() + 60
        while r.stats()["twin"].get("frames", 0) < 3:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.1)
        twin = r.stats()["twin"]
        assert twin["state"] == "offscreen" and twin["window"] is False
        start = c.request("record_start", name="take1", cameras=[0, 3, 5], max_frames=4)
        assert start["ok"], start
        assert not c.request("record_start", name="again")["ok"]
        while (r.stats()["twin"]["recording"] or {}).get("submitted", 0) < 4:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        moved = c.request("set_camera", id=0, position_m=[0.0, 0.1, 0.5])
        assert moved["ok"], moved
        assert moved["camera"]["id"] == 0
        assert not c.request("set_camera", id=0, wobble=1)["ok"]
        stop = c.request("record_stop")
        assert stop["ok"], stop
        assert stop["written"] == 4 and stop["dropped"] == 0
        assert not c.request("record_stop")["ok"]
    folder = tmp_path / "rec" / "take1"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["schema"] == "vhand.recording/1"
    assert [cam["id"] for cam in manifest["cameras"]] == [0, 3, 5]
    assert len(manifest["frames"]) == 4
    assert len(list(folder.glob("*.png"))) == 12
    validate_recording(folder)


def test_recording_finalised_on_close(tmp_path: Path, ctx: zmq.Context) -> None:
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/A")
    cfg = replace(cfg, recording=replace(cfg.recording, dir=str(tmp_path / "rec"), size=(64, 48)))
    with running(cfg, ctx) as r:  # --no-render: the recording starts a display-less twin
        assert r.control.request("record_start", name="open", cameras=[1])["ok"]
        deadline = time.monotonic() + 60
        while (r.stats()["twin"].get("recording") or {}).get("written", 0) < 2:
            assert time.monotonic() < deadline, r.stats()["twin"]
            time.sleep(0.05)
    manifest = json.loads((tmp_path / "rec" / "open" / "manifest.json").read_text())
    assert manifest["frames"] and manifest.get("status", "complete") == "complete"
