"""What ``vhand status`` prints for people: two hands read per hand, and a daemon that has not
published yet shows no empty figures."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.endpoints import free_endpoints
from tests.processes import spawn
from vhand_live.client import ControlClient
from vhand_live.commands.status import format_status
from vhand_live.errors import VHandError


# ----------------------------------------------------------------------------- vhand status
def _stats(latency: float | None, received: int) -> dict[str, Any]:
    n = 0 if latency is None else 100
    return {
        "rates_hz": {"input": 0.0 if latency is None else 97.0, "publish": 97.0 * (n > 0)},
        "latency_ms": {"p50": latency, "p90": latency, "p99": latency, "n": n, "max": latency},
        "received": received,
        "published": received,
        "dropped": {"wrong_hand": 3} if latency is None else {},
        "dropped_total": 3 if latency is None else 0,
    }


def _hand(side: str, latency: float) -> dict[str, Any]:
    return {
        "hand": side,
        "source": {"name": "sim:lucidgloves", "state": "connected"},
        "constraints": True,
        "smoothing": True,
        "size": "male-p50",
        "seq": 10,
        "stats": _stats(latency, 100),
    }


def test_two_hand_status_reads_per_hand_without_empty_figures() -> None:
    shared = {
        "twin": {"state": "offscreen", "frames": 5},
        "endpoints": {"pub": "tcp://127.0.0.1:5557", "control": "tcp://127.0.0.1:5558"},
    }
    status = {
        **_hand("right", 0.78512),
        "hands": {"right": _hand("right", 0.78512), "left": _hand("left", 1.13812)},
        "stats": _stats(None, 0),  # both hands and the shared stream: none yet
        **shared,
    }
    text = format_status(status)
    assert "None" not in text, text
    assert "latency p50 0.79 ms" in text and "latency p50 1.14 ms" in text, text
    totals = [line for line in text.splitlines() if line.startswith("totals")]
    assert len(totals) == 1 and "both  received 0" in totals[0], text
    assert "wrong_hand 3" in text
    # each hand's rates, then the pair's, all labelled: no hand-less "rates input" line
    rates = [line for line in text.splitlines() if line.startswith("rates")]
    assert [line.split()[1] for line in rates] == ["right", "left", "both"], text
    assert "latency p50 - ms" in rates[2], text

    one = {**_hand("right", 0.5), "stats": _stats(None, 0), **shared}
    text = format_status(one)  # one hand before its first pose: no figures yet, not "None"
    assert "None" not in text and "latency     p50 - ms" in text, text


# ------------------------------------------------------------------ a real two-handed daemon
@pytest.mark.timeout(900)  # a cold numba cache compiles every kernel first
def test_a_bare_two_handed_playback_reports_its_whole_traffic_at_the_top(tmp_path: Path) -> None:
    """``vhand serve --source playback:asl-two-handed/book`` runs two hand channels; its
    top-level ``stats`` (and ``vhand status``'s ``both`` lines) count both hands' poses, not
    only the shared observation stream the daemon's own counters hold."""
    ports = free_endpoints()
    env = dict(os.environ, VHAND_DB=str(tmp_path / "vhand.sqlite"), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "vhand_live.cli", "serve", "--no-render"]
    cmd += ["--source", "playback:asl-two-handed/book"]
    cmd += [a for name, ep in ports.items() for a in (f"--{name}", ep)]
    proc = spawn(cmd, logs=tmp_path, name="serve", cwd=tmp_path, env=env)
    try:
        with ControlClient(ports["control"], timeout_s=2.0) as control:
            deadline = time.monotonic() + 300
            while True:
                assert proc.poll() is None, proc.tail()
                assert time.monotonic() < deadline
                with contextlib.suppress(VHandError):
                    status = control.request("status")
                    hands = status["hands"]
                    if all(hands[h]["stats"]["rates_hz"]["publish"] > 0 for h in hands):
                        break
                time.sleep(0.2)
            printed = subprocess.run(
                [sys.executable, "-m", "vhand_live.cli", "status", "--control", ports["control"]],
                env=env,
                capture_output=True,
                text=True,
                timeout=120,
            )
            after = control.request("status")
            control.request("shutdown")
        proc.finish(timeout=60)
    finally:
        proc.kill_all()
    assert printed.returncode == 0, printed.stderr
    assert list(status["hands"]) == ["right", "left"] == status["stats"]["hands"]
    per_hand = [status["hands"][h]["stats"] for h in ("right", "left")]
    top = status["stats"]
    # one snapshot: the published count is read hand by hand, so allow the poses in between
    assert top["published"] >= sum(s["published"] for s in per_hand) > 0
    assert top["published"] <= after["stats"]["published"]
    assert top["rates_hz"]["publish"] > max(s["rates_hz"]["publish"] for s in per_hand)
    assert top["latency_ms"]["n"] == sum(s["latency_ms"]["n"] for s in per_hand)
    rates = {
        line.split()[1]: line for line in printed.stdout.splitlines() if line.startswith("rates")
    }
    assert list(rates) == ["right", "left", "both"], printed.stdout
    both_rate = float(rates["both"].split("published ")[1].split("/s")[0])
    assert both_rate > 0, printed.stdout
    totals = [line for line in printed.stdout.splitlines() if line.startswith("totals")]
    assert len(totals) == 1 and int(totals[0].split("received ")[1].split()[0]) > 0, totals
