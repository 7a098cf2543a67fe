"""IK targets and the stacked task they define (Buss 2004, sec. 2: several end effectors at once).

A target asks one link's tip to be at a position and/or its absolute angle to be an orientation.
Each position target adds two rows to the task, each orientation target one row; the task error
and Jacobian stack them in target order, so the solvers see one m×n problem. The rows of held
targets (`Target.hold`) are the primary task of the IK loop's task-priority step and the others
the secondary one (`hold_rows`; Siciliano & Slotine 1991).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from armctl.kinematics.fk import Pose, forward
from armctl.kinematics.model import Arm
from armctl.kinematics.numeric import wrap


@dataclass(frozen=True)
class Target:
    """``position`` None holds the tip where it is at the start (a locked joint of the course
    framework); ``orientation`` (rad, absolute, counter-clockwise from +x) is optional.

    ``hold`` marks a held tip once `resolve_holds` has filled in its position, so the solvers
    still know it is locked (a hard, primary task) and not just another target to approach."""

    link: int
    position: tuple[float, float] | None = None
    orientation: float | None = None
    hold: bool = False

    @property
    def held(self) -> bool:
        """A locked tip: given as a hold (position None) or resolved from one."""
        return self.hold or self.position is None

    @property
    def rows(self) -> int:
        return 2 + (self.orientation is not None)


def resolve_holds(arm: Arm, q: np.ndarray, targets: Sequence[Target]) -> tuple[Target, ...]:
    """Replace every `hold` (position None) by where that tip is at `q`, so it stays there while
    the rest of the arm moves; the result keeps ``hold=True`` so it stays a hard constraint."""
    if all(t.position is not None for t in targets):
        return tuple(targets)
    tips = forward(arm, q).tips
    return tuple(
        t if t.position is not None
        else replace(t, position=(float(tips[t.link, 0]), float(tips[t.link, 1])), hold=True)
        for t in targets
    )


def hold_rows(targets: Sequence[Target]) -> np.ndarray:
    """A mask over the task rows: True for the rows of held targets (the primary task)."""
    mask = np.zeros(task_size(targets), dtype=bool)
    r = 0
    for t in targets:
        mask[r:r + t.rows] = t.held
        r += t.rows
    return mask


def wrap_angle(a: float) -> float:
    """An angle difference brought into [-π, π), so an orientation error turns the short way
    (`numeric.wrap`, the compiled kernels' one definition)."""
    return wrap(a)


def task_size(targets: Sequence[Target]) -> int:
    return sum(t.rows for t in targets)


def task_error(pose: Pose, targets: Sequence[Target]) -> np.ndarray:
    """The stacked error e = goal − current (Buss 2004, sec. 2); a hold with no position yet
    contributes zero (it holds where it is)."""
    e = np.zeros(task_size(targets))
    r = 0
    for t in targets:
        if t.position is not None:
            e[r] = t.position[0] - pose.tips[t.link, 0]
            e[r + 1] = t.position[1] - pose.tips[t.link, 1]
        r += 2
        if t.orientation is not None:
            e[r] = wrap_angle(t.orientation - pose.angles[t.link])
            r += 1
    return e


def task_jacobian(arm: Arm, pose: Pose, targets: Sequence[Target]) -> np.ndarray:
    """The stacked m×n Jacobian: ∂tip/∂θ_j = ẑ × (tip − p_j) for the joints j
    on the link's chain (Buss 2004, eq. 2), and a row of ones over them for an absolute angle."""
    jac = np.zeros((task_size(targets), arm.n))
    r = 0
    for t in targets:
        moves = arm.chain(t.link)
        d = pose.tips[t.link] - pose.starts[moves]
        jac[r, moves] = -d[:, 1]
        jac[r + 1, moves] = d[:, 0]
        r += 2
        if t.orientation is not None:
            jac[r, moves] = 1.0
            r += 1
    return jac


def target_errors(pose: Pose, targets: Sequence[Target]) -> np.ndarray:
    """Each target's own error: the tip's distance (m), or the larger of that and the angle
    error (rad) for a target with both."""
    out = np.zeros(len(targets))
    for k, t in enumerate(targets):
        err = 0.0
        if t.position is not None:
            dx = t.position[0] - pose.tips[t.link, 0]
            dy = t.position[1] - pose.tips[t.link, 1]
            err = math.sqrt(dx * dx + dy * dy)  # not hypot: the kernel does the same sum
        if t.orientation is not None:
            err = max(err, abs(wrap_angle(t.orientation - pose.angles[t.link])))
        out[k] = err
    return out


def clamp_error(e: np.ndarray, targets: Sequence[Target], max_error: float,
                max_angle: float) -> tuple[np.ndarray, bool]:
    """Buss & Kim 2005, eq. (22) ClampMag per end effector: each target's position error is
    shortened to at most `max_error` (the trust radius), an orientation error to at most
    `max_angle`, so one iteration only trusts the linearisation nearby. Also returns whether a
    position error was shortened."""
    out = e.copy()
    cut = False
    r = 0
    for t in targets:
        norm = math.sqrt(out[r] * out[r] + out[r + 1] * out[r + 1])
        if norm > max_error:
            out[r:r + 2] *= max_error / norm
            cut = True
        r += 2
        if t.orientation is not None:
            out[r] = max(-max_angle, min(max_angle, out[r]))
            r += 1
    return out, cut
