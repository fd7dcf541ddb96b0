"""Fit the shipped pose prior (vhand_live/fitting/data/hand_pose_prior.json).

The prior's poses (``prior_samples``), none of them a gesture of the closed loop's test set
(README, Vision) nor its handshape:

- every built-in gesture's digit angles, of its ``pose`` alone: a two-hand gesture's right
  hand (its left, ``pair_pose``, is not a sample; the animations below hold both hands);
- every built-in animation's poses (each hand it holds) at ``ANIMATION_FPS`` of its own time;
- optionally ``--feasible N`` poses of the constraint set (``dataset.poses.FeasibleSampler``,
  seed ``FEASIBLE_SEED``, not the landmark model's seed), as ``fit_landmark_model.py`` draws
  them: a broad component for the poses no gesture holds;

leaving out each one within ``MIN_TEST_DISTANCE_DEG`` (RMS over the digits) of a test gesture
(``--exclude`` adds gestures to leave out with their handshapes: ``held_out_fusion.py`` leaves
out the half of the training gestures it measures on). A Gaussian mixture of ``--components``
components is then fitted (``fitting.pose_prior.fit_pose_prior``: EM, k-means++ start of seed
``SEED``, a ``--floor-deg`` standard deviation added to every DOF) and written with how it was
made. Deterministic: the same arguments write the same file.

Run: ``PYTHONPATH=. python scripts/fit_pose_prior.py [--out PATH]`` (a few seconds).
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from fit_landmark_model import MIN_TEST_DISTANCE_DEG, TEST_GESTURES

from vhand_live.fitting.pose_prior import DEFAULT_PATH, PosePrior, fit_pose_prior
from vhand_live.model.kinematics import NUM_DIGIT_ANGLES

ANIMATION_FPS = 10.0
FEASIBLE_SEED = 29
SEED = 5
COMPONENTS = 1
FLOOR_DEG = 4.0
FEASIBLE = 0


def builtin_shapes() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``{gesture key: (21,) angles}`` of each gesture's ``pose`` (a two-hand gesture's right
    hand only) and ``{animation key: (M, 21) angles}`` of its frames' every hand."""
    from vhand_live.db import GestureDB

    with tempfile.TemporaryDirectory() as tmp, GestureDB.open(Path(tmp) / "g.sqlite") as db:
        gestures = {g.key: g.pose.angles_deg[0, :NUM_DIGIT_ANGLES] for g in db.list_gestures()}
        animations = {}
        for entry in db.list_animations():
            animation = db.get_animation(entry.key)
            times = np.arange(0.0, animation.duration_s + 1e-9, 1.0 / ANIMATION_FPS)
            hands = animation.hand_poses_at(times)
            animations[entry.key] = np.concatenate(
                [p.angles_deg[:, :NUM_DIGIT_ANGLES] for p in hands.values()]
            )
    return gestures, animations


def prior_samples(
    exclude: Sequence[str] = (), feasible: int = FEASIBLE
) -> tuple[np.ndarray, dict[str, Any]]:
    """(N, 21) the prior's poses and a description of them (see the module docstring)."""
    gestures, animations = builtin_shapes()
    left_out = [*TEST_GESTURES, *exclude]
    unknown = [g for g in left_out if g not in gestures]
    if unknown:
        raise SystemExit(f"fit_pose_prior: no built-in gesture {', '.join(unknown)}")
    held = np.array([gestures[g] for g in left_out])

    def far(angles: np.ndarray) -> np.ndarray:
        rms = np.sqrt(np.mean((angles[:, None, :] - held[None]) ** 2, axis=2))
        return np.asarray(rms.min(axis=1) >= MIN_TEST_DISTANCE_DEG)

    names = sorted(gestures)
    shapes = np.array([gestures[n] for n in names])
    keep = far(shapes)
    frames = np.concatenate([animations[k] for k in sorted(animations)])
    frames_kept = frames[far(frames)]
    parts = [shapes[keep], frames_kept]
    if feasible:
        from vhand_live.dataset.poses import FeasibleSampler

        drawn = FeasibleSampler().sample(np.random.default_rng(FEASIBLE_SEED), feasible)
        parts.append(drawn[:, :NUM_DIGIT_ANGLES])
    described = {
        "gestures": int(keep.sum()),
        "gestures_left_out": [n for n, k in zip(names, keep, strict=True) if not k],
        "animation_frames": f"{len(frames_kept)} of {len(frames)} ({ANIMATION_FPS:g} per "
        "second of each built-in animation, each hand)",
        "feasible_poses": f"{feasible} (FeasibleSampler, seed {FEASIBLE_SEED})",
        "left_out_within_deg": MIN_TEST_DISTANCE_DEG,
        "left_out_gestures": left_out,
    }
    return np.concatenate(parts), described


def make_prior(
    exclude: Sequence[str] = (),
    components: int = COMPONENTS,
    floor_deg: float = FLOOR_DEG,
    feasible: int = FEASIBLE,
) -> PosePrior:
    samples, described = prior_samples(exclude, feasible)
    source = {
        "made_by": "scripts/fit_pose_prior.py",
        "samples": len(samples),
        **described,
        "components": components,
        "floor_deg": floor_deg,
        "seed": SEED,
    }
    return fit_pose_prior(samples, components, floor_deg=floor_deg, seed=SEED, source=source)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_PATH)
    parser.add_argument("--components", type=int, default=COMPONENTS)
    parser.add_argument("--floor-deg", type=float, default=FLOOR_DEG)
    parser.add_argument("--feasible", type=int, default=FEASIBLE)
    parser.add_argument("--exclude", default="", help="gestures to leave out, comma-separated")
    args = parser.parse_args()
    exclude = [g for g in args.exclude.split(",") if g]
    prior = make_prior(exclude, args.components, args.floor_deg, args.feasible)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    prior.save(args.out)
    print(f"wrote {args.out}: {prior.source['samples']} poses, {prior.components} components")
    print("mixture weights", np.round(prior.mixture_weights, 3).tolist())


if __name__ == "__main__":
    main()
