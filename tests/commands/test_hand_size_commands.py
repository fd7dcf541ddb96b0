"""Hand sizes through ``vhand gestures`` and ``vhand animations``, end to end on a real SQLite
file: ``add --from`` and ``animations add`` keep the gestures' own sizes (they stored the
default size), ``--size`` with ``--hand`` sizes one hand of a two-hand gesture, and ``show``
prints each hand's."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vhand_live.db import GestureDB
from vhand_live.model.skeleton import HAND_SIZE_PRESETS


def _size(preset: str) -> dict[str, float]:
    s = HAND_SIZE_PRESETS[preset]
    return {"length_mm": s.length_mm, "breadth_mm": s.breadth_mm}


def _shown(vhand: Any, kind: str, key: str) -> dict[str, Any]:
    code, out, err = vhand(kind, "show", key, "--json")
    assert code == 0, err
    return dict(json.loads(out))


def test_two_hand_sizes_through_the_commands(vhand: Any) -> None:
    # one size for a new gesture; add --from keeps the source's size
    assert vhand("gestures", "add", "lab/small", "--size", "female-p5")[0] == 0
    assert vhand("gestures", "add", "lab/copy", "--from", "lab/small")[0] == 0
    assert _shown(vhand, "gestures", "lab/copy")["hand_size"] == _size("female-p5")
    # a two-hand gesture: --size with --hand sizes that hand, the other keeps its own
    assert vhand("gestures", "add", "lab/pair", "--from", "asl-two-handed/book")[0] == 0
    code, _, err = vhand("gestures", "edit", "lab/pair", "--hand", "left", "--size", "female-p50")
    assert code == 0, err
    pair = _shown(vhand, "gestures", "lab/pair")
    assert pair["hand_sizes"] == {"right": _size("male-p50"), "left": _size("female-p50")}
    assert pair["hand_size"] == _size("male-p50")  # the right hand's, as one-hand readers expect
    code, out, _ = vhand("gestures", "show", "lab/pair")
    assert "hand size: right 193 x 88 mm, left 180 x 78 mm" in out
    # an animation of gestures keeps their sizes (it stored the default size)
    code, out, err = vhand("animations", "add", "lab/wave", "0=lab/small", "0.5=lab/copy")
    assert code == 0 and err == "", err
    assert _shown(vhand, "animations", "lab/wave")["hand_size"] == _size("female-p5")
    code, _, err = vhand("animations", "add", "lab/two", "0=lab/pair", "1=asl-two-handed/book")
    assert code == 0, err
    assert "note: asl-two-handed/book was made for 193 x 88 mm" in err  # one size for both
    two = _shown(vhand, "animations", "lab/two")
    assert two["hand_sizes"] == pair["hand_sizes"]
    code, out, _ = vhand("animations", "show", "lab/two")
    assert "hand size: right 193 x 88 mm, left 180 x 78 mm" in out
    with GestureDB.open(seed=False) as db:
        assert db.get_animation("lab/two").hand_sizes == {
            "right": HAND_SIZE_PRESETS["male-p50"],
            "left": HAND_SIZE_PRESETS["female-p50"],
        }


def test_render_records_each_hand_of_a_gesture_at_its_stored_size(
    vhand: Any, tmp_path: Path
) -> None:
    """``vhand render --gesture`` of a two-hand gesture whose hands differ: the manifest gives
    each hand's size and each hand's keypoints are its own skeleton's."""
    from vhand_live.model import kinematics_for
    from vhand_live.recorder import validate_recording

    assert vhand("gestures", "add", "lab/pair", "--from", "asl-two-handed/book")[0] == 0
    assert vhand("gestures", "edit", "lab/pair", "--hand", "left", "--size", "female-p5")[0] == 0
    out = tmp_path / "rec"
    code, _, err = vhand(
        "render", "--gesture", "lab/pair", "--cameras", "0", "--size", "64x48", "--out", str(out)
    )
    assert code == 0, err
    rec = validate_recording(out)
    assert rec.manifest["hand_size"] == {"right": _size("male-p50"), "left": _size("female-p5")}
    text = rec.frame_text(rec.frames[0])
    for hand, own, other in (("right", "male-p50", "female-p5"), ("left", "female-p5", "male-p50")):
        pose = rec.poses(hand)
        got = np.asarray(text["keypoints_m"][hand])
        want = kinematics_for(HAND_SIZE_PRESETS[own]).keypoints(pose)[0]
        wrong = kinematics_for(HAND_SIZE_PRESETS[other]).keypoints(pose)[0]
        assert np.allclose(got, want, atol=1e-6)
        assert not np.allclose(got, wrong, atol=1e-3)


def test_the_contact_sheet_draws_each_hand_at_its_stored_size(vhand: Any, tmp_path: Path) -> None:
    """``vhand gestures sheet``: a gesture stored for a small hand shows a smaller hand than the
    same pose at the default size, and each hand of a two-hand gesture is drawn at its own
    size (both small < the left alone small < both at the default)."""
    from PIL import Image

    small = "120x55"
    assert vhand("gestures", "add", "lab/a-default")[0] == 0
    assert vhand("gestures", "add", "lab/b-small", "--size", small)[0] == 0
    assert vhand("gestures", "add", "lab/c-pair", "--from", "asl-two-handed/book")[0] == 0
    assert vhand("gestures", "add", "lab/d-left-small", "--from", "asl-two-handed/book")[0] == 0
    assert vhand("gestures", "edit", "lab/d-left-small", "--hand", "left", "--size", small)[0] == 0
    assert vhand("gestures", "add", "lab/e-both-small", "--from", "asl-two-handed/book")[0] == 0
    for hand in ("right", "left"):
        code, _, err = vhand(
            "gestures", "edit", "lab/e-both-small", "--hand", hand, "--size", small
        )
        assert code == 0, err
    out = tmp_path / "sheet.png"
    code, text, err = vhand("gestures", "sheet", "lab", "--out", str(out), "--tile", "96")
    assert code == 0, err
    assert "wrote 5 tiles" in text
    img = np.asarray(Image.open(out).convert("RGB"))
    tiles = [img[18:, c * 96 : (c + 1) * 96] for c in range(5)]  # one row, labels above
    background = tiles[0][0, 0]

    def hand_mask(tile: np.ndarray) -> np.ndarray:
        return np.any(np.abs(tile.astype(int) - background.astype(int)) > 24, axis=-1)

    def extent(tile: np.ndarray) -> tuple[int, int]:
        """The fingertips' row (the forearm reaches the tile's foot) and the hand's width."""
        ys, xs = np.nonzero(hand_mask(tile))
        return int(ys.min()), int(np.ptp(xs)) + 1

    default, small_tile = tiles[0], tiles[1]
    # the rest pose, seen from the same distance: 120 x 55 mm against 193 x 88 mm
    assert extent(small_tile)[0] > extent(default)[0] + 5
    assert extent(small_tile)[1] < 0.8 * extent(default)[1]
    assert hand_mask(small_tile).sum() < 0.6 * hand_mask(default).sum()
    pair, left_small, both_small = (int(hand_mask(t).sum()) for t in tiles[2:])
    assert both_small < left_small < pair
