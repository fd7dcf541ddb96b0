"""The natural hand: static limits and dynamic constraints, keypoint fitting, smoothing.

- :class:`ConstraintEngine` projects any pose onto the constrained hand (``project``) or applies
  the paper's interactive rule (``apply``); :class:`ConstraintConfig` says what is enforced.
- :mod:`vhand_live.constraints.fit` fits constrained angles to 21 keypoints.
- :mod:`vhand_live.constraints.smoothing` is a One Euro filter for pose streams.
"""

from vhand_live.constraints.config import ConstraintConfig, influence_table
from vhand_live.constraints.engine import ConstraintEngine, Correction

__all__ = ["ConstraintConfig", "ConstraintEngine", "Correction", "influence_table"]
