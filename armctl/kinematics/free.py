"""Obstacle-free local solves, and the bounds geometry puts on how close a tip can get.

The layer between the IK engine (`armctl.kinematics.ik`) and everything that needs a plain solve:
avoidance (is a target within reach?), planning (IK goals from seeds) and the policy in
`armctl.kinematics.solve`. It imports the engine and nothing above it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache
from types import ModuleType

import numpy as np

from armctl.kinematics.fk import Pose, forward
from armctl.kinematics.ik.loop import IKRun, iterate
from armctl.kinematics.model import BASE, Arm
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target, resolve_holds, wrap_angle


@cache
def kernel() -> ModuleType:
    """The compiled kernel module, imported on first use: importing numba costs ~0.5 s, which
    a command that never solves (`armctl --help`, `scan`) should not pay. Not a cycle: the
    kernel imports nothing of this module."""
    from armctl.kinematics.ik import kernel as module

    return module


def solve_free(arm: Arm, q0: np.ndarray, targets: Sequence[Target], settings: SolverSettings,
               path: bool = False, compiled: bool | None = None) -> IKRun:
    """Obstacle-free IK from q0 (holds pinned at q0), in the compiled kernel when `compiled`
    (default: whenever it supports the method) or the numpy reference loop."""
    q0 = np.asarray(q0, dtype=float)
    targets = resolve_holds(arm, q0, targets)
    if compiled is None:
        compiled = kernel().supports(settings)
    if compiled:
        return kernel().kernel_solve(arm, q0, targets, settings, path)
    run = iterate(arm, q0, targets, settings, record_path=path, compiled=False)
    if run.status in ("unreachable", "stalled"):
        run = retry_swung(arm, q0, targets, settings, path, run, compiled=False)
    return run


def retry_swung(arm: Arm, q0: np.ndarray, targets: tuple[Target, ...],
                settings: SolverSettings, path: bool, run: IKRun,
                compiled: bool | None = None) -> IKRun:
    """Retry once from a swung start when the run came to rest (or stalled) farther from a lone
    target than the arm's geometry forces.

    The retry turns the target's root joint so the arm points at the target (`swung_start`):
    from the given start the tip heads straight for the target and may have to curl through
    the base, where joint limits can trap it (a local minimum, not a fact about the target).
    The kernel's `_solve_one` does the same.
    """
    if len(targets) != 1:
        return run
    (target,) = targets
    if target.position is None or target.orientation is not None:
        return run
    if run.error <= distance_bound(arm, target) + settings.tolerance:
        return run
    seed = swung_start(arm, q0, target)
    if seed is None:
        return run
    retry = iterate(arm, seed, targets, settings, record_path=path, compiled=compiled)
    if retry.error >= run.error:
        return run
    retry_path = None if retry.path is None else np.vstack([q0[None, :], retry.path])
    return IKRun(retry.status, retry.q, retry.error, run.iterations + retry.iterations,
                 retry_path)


def distance_bound(arm: Arm, target: Target) -> float:
    """A lower bound on how close link `target.link`'s tip can get: the target's distance from
    the base beyond the chain's stretched length (0 for a hold, which is where the tip is)."""
    if target.position is None:
        return 0.0
    d = math.hypot(target.position[0] - arm.base[0], target.position[1] - arm.base[1])
    return max(0.0, d - arm.link_reach[target.link])


def root_of(arm: Arm, link: int) -> int:
    while arm.links[link].parent != BASE:
        link = arm.links[link].parent
    return link


def swung_start(arm: Arm, q0: np.ndarray, target: Target) -> np.ndarray | None:
    """q0 with the target link's root joint turned so its tip lies on the ray from the base
    through the target (clipped to that joint's limits); None when nothing would change."""
    assert target.position is not None
    tip = forward(arm, q0).tips[target.link]
    bx, by = arm.base
    if math.hypot(tip[0] - bx, tip[1] - by) < 1e-12:
        return None
    turn = wrap_angle(math.atan2(target.position[1] - by, target.position[0] - bx)
                      - math.atan2(tip[1] - by, tip[0] - bx))
    root = root_of(arm, target.link)
    seed = q0.copy()
    seed[root] = min(max(q0[root] + turn, arm.lower[root]), arm.upper[root])
    if abs(seed[root] - q0[root]) < 1e-9:
        return None
    return seed


def free_joints(arm: Arm, targets: Sequence[Target]) -> np.ndarray:
    """The joints that move no held tip (a bool mask): a restart may turn only these."""
    free = np.ones(arm.n, dtype=bool)
    for t in targets:
        if t.held:
            free[arm.chain(t.link)] = False  # O(depth): no n×n ancestor matrix
    return free


def split_errors(arm: Arm, q: np.ndarray, targets: Sequence[Target],
                 pose: Pose | None = None) -> tuple[float, float | None]:
    """(the worst position error in m, the worst orientation error in rad or None without an
    orientation target): two quantities in two units, never one max over both. `pose` is
    `forward(arm, q)` when the caller has it already."""
    if pose is None:
        pose = forward(arm, q)
    pos, ang = 0.0, None
    for t in targets:
        if t.position is not None:
            dx = t.position[0] - pose.tips[t.link, 0]
            dy = t.position[1] - pose.tips[t.link, 1]
            pos = max(pos, math.sqrt(dx * dx + dy * dy))
        if t.orientation is not None:
            a = abs(wrap_angle(t.orientation - pose.angles[t.link]))
            ang = a if ang is None else max(ang, a)
    return pos, ang
