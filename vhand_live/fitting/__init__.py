"""Keypoints to constrained joint angles: the hand model fitted to 21 keypoints.

- :mod:`~vhand_live.fitting.keypoints`: :class:`KeypointFitter` (an unconstrained fit, then one
  projected onto the constraints) and the hand-size estimate.
- :mod:`~vhand_live.fitting.levenberg_marquardt`: its numba kernels (closed-form start angles,
  Levenberg-Marquardt on the forward-kinematics chain).
- :mod:`~vhand_live.fitting.pose_prior`: :class:`PosePrior`, a learned prior over the digit
  angles (a Gaussian mixture) that the fits can add to their cost, and the shipped one.

An observation's way to a placed pose (cameras, pixels, several views) is in
:mod:`vhand_live.vision.fitting`, which uses this fitter. The names are imported on first use
(PEP 562), so importing the package compiles no kernels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vhand_live._lazy import lazy_exports

if TYPE_CHECKING:
    from vhand_live.fitting.keypoints import FitResult, KeypointFitter, estimate_hand_size
    from vhand_live.fitting.pose_prior import PosePrior

_HOMES = {
    "FitResult": "keypoints",
    "KeypointFitter": "keypoints",
    "estimate_hand_size": "keypoints",
    "PosePrior": "pose_prior",
}

__all__ = ["FitResult", "KeypointFitter", "PosePrior", "estimate_hand_size"]

__getattr__ = lazy_exports(__name__, _HOMES)
