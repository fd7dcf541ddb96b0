"""Playback runs each hand at its channel's configured size (README, The daemon: "Which size
playback uses"): a two-hand gesture stored for other hands is published with the keypoints of
the channels' own skeletons, and a snapshot taken while it plays keeps the configured sizes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zmq

from tests.daemon.test_hands import BOOK, _sized, serving
from vhand_live.db import GestureDB
from vhand_live.model import kinematics_for
from vhand_live.model.skeleton import HAND_SIZE_PRESETS as SIZES

CONFIGURED = {"right": "male-p95", "left": "female-p50"}
STORED = "female-p5"  # the signer's hands, smaller than either channel's


@pytest.fixture
def ctx() -> Iterator[zmq.Context[zmq.Socket[bytes]]]:
    c: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    yield c
    c.destroy(linger=0)


def test_a_played_pair_is_published_at_the_channels_sizes_not_the_stored_ones(
    tmp_path: Path, ctx: zmq.Context[zmq.Socket[bytes]]
) -> None:
    hands = {hand: {"spec": "none", "size": size} for hand, size in CONFIGURED.items()}
    cfg = _sized(tmp_path, {"hands": hands})
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        book = db.get_gesture(BOOK)
        db.save_gesture("signers", "small-book", book.poses, hand_size=SIZES[STORED])
        assert set(db.get_gesture("signers/small-book").hand_sizes.values()) == {SIZES[STORED]}
    with serving(cfg, ctx) as (_, listener, control):
        reply = control.request("play", name="signers/small-book")
        assert reply["ok"] and reply["hands"] == ["right", "left"], reply
        for hand, size in CONFIGURED.items():
            msg = listener.wait(hand, lambda m: m.source.startswith("playback:"))
            assert msg.keypoints_m is not None
            own = kinematics_for(SIZES[size]).keypoints(msg.pose)[0]
            stored = kinematics_for(SIZES[STORED]).keypoints(msg.pose)[0]
            np.testing.assert_allclose(msg.keypoints_m, own, atol=1e-6)
            assert np.max(np.abs(msg.keypoints_m - stored)) > 0.005  # centimetres apart
        snap = control.request("snapshot", group="live", name="played")
        assert snap["ok"], snap
    with GestureDB.open(tmp_path / "vhand.sqlite") as db:
        assert db.get_gesture("live/played").hand_sizes == {
            hand: SIZES[size] for hand, size in CONFIGURED.items()
        }
