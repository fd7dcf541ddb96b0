"""Hypothesis strategies shared by the test modules."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vhand_live.model import NUM_DOFS, HandPose

angles = hnp.arrays(np.float64, NUM_DOFS, elements=st.floats(-120, 120, allow_nan=False))
positions = hnp.arrays(np.float64, 3, elements=st.floats(-1, 1, allow_nan=False))
quaternions = hnp.arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(
    lambda q: np.linalg.norm(q) > 0.1
)
hands = st.sampled_from(["right", "left"])


@st.composite
def poses(draw: st.DrawFn, max_n: int = 8) -> HandPose:
    n = draw(st.integers(1, max_n))
    return HandPose(
        np.stack([draw(angles) for _ in range(n)]),
        np.stack([draw(positions) for _ in range(n)]),
        np.stack([draw(quaternions) for _ in range(n)]),
        draw(hands),
    )
