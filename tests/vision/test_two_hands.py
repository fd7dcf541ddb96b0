"""The two-hand vision loop end to end: a two-handed sign rendered, MediaPipe with two hands,
identity tracking, one observation per hand to a real daemon with two channels, per hand
compared with the truth (vision/two_hand_loop.py; the README's table is its full run)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq

pytest.importorskip("mediapipe", reason="the vision extra (mediapipe) is not installed")


def run_sign(tmp_path: Path, evaluate: Callable[..., list[Any]], cameras: list[int]) -> list[Any]:
    """SIGN through ``evaluate`` (one of two_hand_loop's loops) to a real daemon with a right
    and a left observation channel; its per-hand results."""
    from tests.daemon.test_daemon import running
    from tests.daemon.test_hands import two_hands
    from vhand_live.db import GestureDB
    from vhand_live.vision.two_hand_loop import TwoHandLink

    cfg = two_hands(tmp_path, "observation", "observation")
    ctx = zmq.Context()
    try:
        with running(cfg, ctx) as r, GestureDB.open(tmp_path / "g.sqlite") as db:
            ends = r.daemon.endpoints
            link = TwoHandLink(ends["observe"], ends["pub"], timeout_s=5.0)
            try:
                assert link.wait_ready(10.0)
                return evaluate(db, link, signs=["asl-two-handed/sign"], cameras=cameras, fps=10.0)
            finally:
                link.close()
    finally:
        ctx.term()


def test_both_hands_of_a_sign_reach_the_daemon_on_their_own_sides(tmp_path: Path) -> None:
    from vhand_live.vision.two_hand_loop import evaluate_two_hands, summary, two_hand_table

    results = run_sign(tmp_path, evaluate_two_hands, cameras=[0])
    table = two_hand_table(results)
    stats = summary(results)
    assert {r.hand for r in results} == {"right", "left"}, table
    for hand in ("right", "left"):
        s = stats[hand]
        # SIGN: both index fingers up, hands apart: MediaPipe finds both in most frames
        assert s["detection_rate"] >= 0.5, table
        assert s["side_correct_rate"] >= 0.9, table
        assert s["error_pct_median"] < 12.0, table
        # every found hand got a pose from the daemon's channel of its side
        assert s["angle_rms_frames"] >= 0.5 * s["frames"], table
        assert s["angle_rms_median_deg"] < 40.0, table


def test_the_rig_fuses_each_hand_of_a_sign_and_places_it_in_the_world(tmp_path: Path) -> None:
    """The same sign seen by cameras 0, 3 and 6 as one rig (``vhand vision --rig --hand
    both``): each hand's views fused by the daemon on its own channel, placed in the rig's
    world."""
    from vhand_live.vision.two_hand_loop import evaluate_two_hands_rig, summary, two_hand_table

    results = run_sign(tmp_path, evaluate_two_hands_rig, cameras=[0, 3, 6])
    table = two_hand_table(results)
    stats = summary(results)
    assert {r.hand for r in results} == {"right", "left"}, table
    assert all(r.camera is None and r.cameras == (0, 3, 6) for r in results)
    for hand, row in ((r.hand, r) for r in results):
        s = stats[hand]
        assert s["detection_rate"] >= 0.5, table
        assert s["side_correct_rate"] >= 0.9, table
        assert s["angle_rms_frames"] >= 0.5 * s["frames"], table
        assert float(np.median(row.views)) >= 2, table  # the hand was fused, not one view
        # triangulated from several views: placed within centimetres in the rig's world
        # (one view's PnP misses by tens of millimetres, the README's one-hand table)
        assert s["placement_median_mm"] < 25.0, table
        assert s["angle_rms_median_deg"] < 30.0, table


def test_fused_needs_the_two_hand_signs(capsys: pytest.CaptureFixture[str]) -> None:
    from vhand_live.cli import main

    assert main(["vision", "--closed-loop", "--fused"]) == 2
    assert "--fused goes with --two-hand-signs" in capsys.readouterr().err
