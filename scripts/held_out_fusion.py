"""Choose the vision fit's settings on training renders, never on the closed loop's gestures.

The training poses are those of ``scripts/fit_landmark_model.py`` (random feasible poses and
jittered built-in gestures, none of them a closed-loop gesture or its handshape), rendered from
the nine cameras at 640x480, MediaPipe Hands (static mode, full model) on each view once: the
detections are kept in ``--cache`` (a pickle of this project's own dataclasses, read back only
by this script). The training gestures are split in two (``SPLIT_SEED``; a gesture's jittered
copies stay together): the landmark model is fitted on half A, the fits are measured on half B.

- ``one``: every detected view of half B fitted alone (one-view angle RMS median and mean,
  placement median);
- ``wrong``: cameras 0, 3, 6, 8 fused, camera 8's detection replaced by another half-B pose's
  camera-8 detection moved onto this one's palm (2-D similarity on the wrist, thumb CMC and
  finger MCPs: another hand in the same place, agreeing about the palm by construction); how
  many wrong views are dropped, how many good views go with them, and the angle RMS from the
  clean four- and three-view fits.

The fits' pose prior (``one_view_pose_prior_mm``, ``multi_view_pose_prior_mm``; 0 is off) is
fitted as ``fit_pose_prior.py`` fits the shipped one but leaving out half B's gestures too
(with their handshapes), so it knows none of the measured poses;
``"pose_prior": {"components": 1, "floor_deg": 4, "feasible": 0}`` sets how.

Run: ``PYTHONPATH=. python scripts/held_out_fusion.py one|wrong ['{"prior_weight": 0.4}']``
(the first run renders and detects: a few minutes on two cores).
"""

from __future__ import annotations

import json
import pickle
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

SPLIT_SEED = 3
WRONG_SUBSET = (0, 3, 6, 8)
PALM = [0, 1, 5, 9, 13, 17]


def detections(cache: Path) -> dict[str, Any]:
    """The training poses, their views (without images) and MediaPipe's detections."""
    if cache.exists():
        with cache.open("rb") as f:
            data: dict[str, Any] = pickle.load(f)
        return data
    from fit_landmark_model import training_poses

    from vhand_live.vision.detector import MediaPipeHands
    from vhand_live.vision.evaluation import detect_views, render_views

    poses = training_poses()
    views = render_views(poses, list(range(9)))
    with MediaPipeHands(static_images=True, model_complexity=1) as detector:
        found = detect_views(views, detector)
    slim = [replace(v, image_bgr=np.zeros((1, 1, 3), np.uint8)) for v in views]
    data = {"poses": poses, "views": slim, "found": found}
    with cache.open("wb") as f:
        pickle.dump(data, f)
    return data


def halves(poses: dict[str, Any]) -> tuple[set[str], list[str]]:
    """Half A's gesture names (the landmark model's) and half B's poses (the measured ones)."""
    bases = sorted({n.split("#")[0] for n in poses})
    order = np.random.default_rng(SPLIT_SEED).permutation(len(bases))
    half_a = {bases[i] for i in order[: len(bases) // 2]}
    return half_a, [n for n in poses if n.split("#")[0] not in half_a]


def landmark_model(data: dict[str, Any], half_a: set[str]) -> Any:
    """The landmark model fitted on half A, as ``fit_landmark_model.py`` fits the shipped one."""
    from fit_landmark_model import landmark_samples

    from vhand_live.vision.landmarks import fit_landmark_model

    views = [v for v in data["views"] if v.gesture.split("#")[0] in half_a]
    samples = landmark_samples(views, data["found"])
    return fit_landmark_model(samples, source={})[0]


def one_view(data: dict[str, Any], half_b: list[str], options: dict[str, Any]) -> dict[str, Any]:
    from vhand_live.vision.evaluation import evaluate_rig

    views = [v for v in data["views"] if v.gesture in half_b]
    rows = evaluate_rig(
        views, [[c] for c in range(9)], data["found"], size="male-p50", fitter_options=options
    )
    angles = [r.angle_rms_all_deg for r in rows if not np.isnan(r.angle_rms_all_deg)]
    shaped = [
        r.angle_rms_all_deg
        for r in rows
        if not np.isnan(r.angle_rms_all_deg) and not r.gesture.startswith("random/")
    ]
    placed = [r.placement_error_mm for r in rows if not np.isnan(r.placement_error_mm)]
    return {
        "fits": len(angles),
        "angle_rms_median_deg": round(float(np.median(angles)), 2),
        "angle_rms_mean_deg": round(float(np.mean(angles)), 2),
        "gesture_poses_angle_rms_median_deg": round(float(np.median(shaped)), 2),
        "placement_median_mm": round(float(np.median(placed)), 1),
    }


def palm_aligned(source_px: np.ndarray, onto_px: np.ndarray) -> np.ndarray:
    """``source_px`` (21, 2) moved by the 2-D similarity that best puts its palm on
    ``onto_px``'s."""
    a, b = source_px[PALM], onto_px[PALM]
    za = (a - a.mean(0)) @ np.array([1.0, 1j])
    zb = (b - b.mean(0)) @ np.array([1.0, 1j])
    s = (np.conj(za) @ zb) / (np.conj(za) @ za)
    moved = s * ((source_px - a.mean(0)) @ np.array([1.0, 1j]))
    return np.stack([moved.real, moved.imag], axis=1) + b.mean(0)


def wrong_view(data: dict[str, Any], half_b: list[str], options: dict[str, Any]) -> dict[str, Any]:
    from vhand_live.vision.evaluation import angle_errors, evaluate_rig

    found, last = data["found"], WRONG_SUBSET[-1]
    names = [n for n in half_b if all((n, c) in found for c in WRONG_SUBSET)]
    wrong = {}
    for k, name in enumerate(names):
        other = found[(names[(k + 1) % len(names)], last)]
        onto = found[(name, last)].keypoints_px
        wrong[(name, last)] = replace(other, keypoints_px=palm_aligned(other.keypoints_px, onto))
    views = [v for v in data["views"] if v.gesture in names and v.camera_id in WRONG_SUBSET]

    def fits(subset: tuple[int, ...], replace_view: Any = None) -> dict[str, Any]:
        rows = evaluate_rig(
            views,
            [list(subset)],
            found,
            size="male-p50",
            replace_view=replace_view,
            fitter_options=options,
        )
        return {r.gesture: r for r in rows}

    clean4, clean3 = fits(WRONG_SUBSET), fits(WRONG_SUBSET[:-1])
    corrupt = fits(WRONG_SUBSET, wrong)
    both = [
        g
        for g, r in corrupt.items()
        if r.pose is not None and clean4[g].pose is not None and clean3[g].pose is not None
    ]

    def med_max(values: list[float]) -> list[float]:
        return [round(float(np.median(values)), 2), round(float(np.max(values)), 1)]

    return {
        "gestures": len(both),
        "wrong_dropped": sum(last not in corrupt[g].views_used for g in both),
        "good_views_dropped_too": sum(
            len(corrupt[g].views_used) < len(WRONG_SUBSET) - 1 for g in both
        ),
        "from_clean_4_deg": med_max(
            [angle_errors(corrupt[g].pose, clean4[g].pose)[1] for g in both]
        ),
        "from_clean_3_deg": med_max(
            [angle_errors(corrupt[g].pose, clean3[g].pose)[1] for g in both]
        ),
        "clean_3_vs_4_deg": med_max(
            [angle_errors(clean4[g].pose, clean3[g].pose)[1] for g in both]
        ),
        "clean_4_angle_rms_median_deg": round(
            float(np.median([clean4[g].angle_rms_all_deg for g in both])), 2
        ),
    }


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("figure", choices=("one", "wrong"))
    parser.add_argument("options", nargs="?", default="{}", help="ObservationFitter options")
    parser.add_argument("--cache", type=Path, default=Path("training-detections.pkl"))
    args = parser.parse_args()
    data = detections(args.cache)
    half_a, half_b = halves(data["poses"])
    options = json.loads(args.options) | {"landmarks": landmark_model(data, half_a)}
    # the fits' pose prior (on by default in one view) must not know half B's poses either
    from fit_pose_prior import make_prior

    measured = sorted({n.split("#")[0] for n in half_b if not n.startswith("random/")})
    options["pose_prior"] = make_prior(measured, **options.pop("pose_prior", {}))
    run = one_view if args.figure == "one" else wrong_view
    print(
        json.dumps({"figure": args.figure, "options": args.options, **run(data, half_b, options)})
    )


if __name__ == "__main__":
    main()
