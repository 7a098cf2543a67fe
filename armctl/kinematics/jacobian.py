"""Analytic Jacobians of points on a planar arm.

For a revolute joint j about ẑ at p_j, a point s that joint j moves has
∂s/∂θ_j = ẑ × (s − p_j) = (−(s_y − p_y), s_x − p_x)  (Buss 2004, eq. 2, planar case);
the column is zero for joints that are not on the point's link's chain (`Arm.chain`).
"""

from __future__ import annotations

import numpy as np

from armctl.kinematics.fk import Pose
from armctl.kinematics.model import Arm


def point_jacobian(arm: Arm, pose: Pose, link: int, point: np.ndarray) -> np.ndarray:
    """The 2×n Jacobian of a point rigidly attached to `link` (global coordinates)."""
    moves = arm.chain(link)
    d = np.asarray(point, dtype=float) - pose.starts[moves]
    jac = np.zeros((2, arm.n))
    jac[0, moves] = -d[:, 1]
    jac[1, moves] = d[:, 0]
    return jac


def tip_jacobian(arm: Arm, pose: Pose, link: int) -> np.ndarray:
    """The 2×n Jacobian of the tip of `link`."""
    return point_jacobian(arm, pose, link, pose.tips[link])


def angle_jacobian(arm: Arm, link: int) -> np.ndarray:
    """The 1×n Jacobian of a link's absolute angle: 1 for each joint that turns it."""
    jac = np.zeros((1, arm.n))
    jac[0, arm.chain(link)] = 1.0
    return jac
