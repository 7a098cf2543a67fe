"""Forward kinematics: local joint angles -> global link positions and absolute angles.

The arithmetic is `numeric.forward`, the package's one FK (compiled); this wraps it in a `Pose`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from armctl.kinematics.model import Arm
from armctl.kinematics.numeric import forward as _forward


class Pose(NamedTuple):
    """Where every link is: ``starts[i]`` is joint i, ``tips[i]`` the tip of link i (metres),
    ``angles[i]`` the absolute angle of link i (radians, counter-clockwise from +x)."""

    starts: np.ndarray
    tips: np.ndarray
    angles: np.ndarray


def forward(arm: Arm, q: np.ndarray) -> Pose:
    """θ_i = θ_parent + q_i, tip_i = start_i + L_i·(cos θ_i, sin θ_i), parents first."""
    q = np.ascontiguousarray(q, dtype=float)
    if q.shape != (arm.n,):
        raise ValueError(f"q must have {arm.n} angles, got shape {q.shape}")
    n = arm.n
    starts, tips, angles = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
    _forward(arm.parents, arm.lengths, arm.base[0], arm.base[1], q, starts, tips, angles)
    return Pose(starts, tips, angles)


def tip(arm: Arm, q: np.ndarray, link: int = -1) -> np.ndarray:
    """The tip of one link (default: the last link)."""
    return forward(arm, q).tips[link]
