"""One IK problem in, one honest result out: the Python API behind `armctl solve`.

Problems without obstacles are solved here (the compiled kernel where it applies, else the numpy
loop); problems with obstacles go to `armctl.kinematics.avoidance.solve_with_obstacles`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from armctl.errors import InputError
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import IKRun, iterate
from armctl.kinematics.model import BASE, Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target, resolve_holds, wrap_angle

STATUSES: tuple[str, ...] = ("reached", "unreachable", "blocked", "stalled", "infeasible")


@dataclass(frozen=True)
class Problem:
    """An arm, where it starts (radians, link order), what it should reach, and how to solve."""

    arm: Arm
    start: tuple[float, ...]
    targets: tuple[Target, ...]
    solver: SolverSettings = field(default_factory=SolverSettings)
    obstacles: tuple[Obstacle, ...] = ()
    name: str = ""

    def __post_init__(self) -> None:
        if len(self.start) != self.arm.n:
            raise InputError(
                f"start has {len(self.start)} angles but the arm has {self.arm.n} links"
            )
        for a, link in zip(self.start, self.arm.links, strict=True):
            if not math.isfinite(a):
                raise InputError("start: every angle must be a finite number of radians")
            if not (link.lower - 1e-12 <= a <= link.upper + 1e-12):
                raise InputError(f"start: {a} rad is outside the limits of link {link.name!r}; "
                                 "move it inside")
        if not self.targets:
            raise InputError("give at least one target")
        for t in self.targets:
            if not (0 <= t.link < self.arm.n):
                raise InputError(f"target link index {t.link} is not a link of this arm")
            values = (*(t.position or ()), *(() if t.orientation is None else (t.orientation,)))
            if not all(math.isfinite(v) for v in values):
                raise InputError(f"target for link {self.arm.names[t.link]!r}: position and "
                                 "orientation must be finite numbers")


class Result(NamedTuple):
    """The fields of `armctl solve --json` (DESIGN.md): error is the worst target's (m),
    min_clearance None without obstacles, path the joint-space waypoints from start to q."""

    status: str
    q: np.ndarray
    error: float
    iterations: int
    min_clearance: float | None
    time_ms: float
    path: np.ndarray | None = None
    name: str = ""

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "status": self.status,
            "q": [float(v) for v in self.q],
            "error": float(self.error),
            "iterations": int(self.iterations),
            "min_clearance": None if self.min_clearance is None else float(self.min_clearance),
            "time_ms": float(self.time_ms),
        }
        if self.path is not None:
            out["path"] = [[float(v) for v in row] for row in self.path]
        return out


def solve(problem: Problem, path: bool = False) -> Result:
    """Solve `problem`; `path=True` also returns the joint-space path. Geometry never raises.

    Without obstacles, dls and transpose run in the compiled kernel (the numpy loop gives the
    same answers, see `solve_free(compiled=False)`); what the problem needs packed for it is
    prepared once and kept on the problem.
    """
    if problem.obstacles:
        return _with_obstacles(problem, path)
    prepared = problem.__dict__.get("_ik_prepared")
    if prepared is None:
        prepared = problem.__dict__["_ik_prepared"] = _prepare(problem)
    q0, targets, fast = prepared
    if fast is not None and not path:  # the hot path: one compiled call, nothing else
        solve_one, geo, packed, params, no_path, ws_size, names = fast
        t0 = time.perf_counter()
        q = np.empty(problem.arm.n)
        code, worst, k, _ = solve_one(geo, packed, params, q0, no_path, q, np.empty(ws_size))
        if code == 1 and worst > _floor(problem, targets):  # at rest, not forced: restart
            run = _restarted(problem, q0, targets, fast, IKRun(names[code], q, worst, k, None),
                             False)
            ms = (time.perf_counter() - t0) * 1e3
            return Result(run.status, run.q, run.error, run.iterations, None, ms, None,
                          problem.name)
        ms = (time.perf_counter() - t0) * 1e3
        return Result(names[code], q, worst, k, None, ms, None, problem.name)
    t0 = time.perf_counter()
    run = _solve_from(problem, q0, targets, fast, path)
    if run.status == "unreachable" and run.error > _floor(problem, targets):
        run = _restarted(problem, q0, targets, fast, run, path)
    ms = (time.perf_counter() - t0) * 1e3
    return Result(run.status, run.q, run.error, run.iterations, None, ms, run.path, problem.name)


RESTARTS = 12
"""Seeded restarts tried, at most, when a solve comes to rest short of a target that geometry
does not put out of reach: one solve costs microseconds in the kernel, and on the default arm
12 take random position+orientation targets from ~53 % to >= 99 % reached."""


def _solve_from(problem: Problem, q0: np.ndarray, targets: tuple[Target, ...],
                fast: tuple | None, path: bool) -> IKRun:
    """One local solve from q0 (with the swung retry), in the kernel when `fast` is prepared."""
    if fast is not None:
        _, _, packed, params, _, _, _ = fast
        return _kernel().kernel_solve(problem.arm, q0, targets, problem.solver, path,
                                      params=params, packed=packed)
    run = iterate(problem.arm, q0, targets, problem.solver, record_path=path)
    if run.status in ("unreachable", "stalled"):
        run = _retry_swung(problem.arm, q0, targets, problem.solver, path, run)
    return run


def restart_seeds(arm: Arm, q0: np.ndarray, targets: Sequence[Target], seed: int,
                  count: int = RESTARTS) -> np.ndarray:
    """(count, n) starts spread uniformly over the joint limits (±π where a joint has none),
    deterministic in `seed`; joints that move a held tip keep their q0 angle, so the holds
    hold at every seed and on the straight segment from q0 to it. Empty when every joint
    moves a held tip."""
    free = free_joints(arm, targets)
    if not free.any():
        return np.empty((0, arm.n))
    lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    u = np.random.default_rng(seed).random((count, arm.n))
    seeds = np.tile(q0, (count, 1))
    seeds[:, free] = (lo + u * (hi - lo))[:, free]
    return seeds


def free_joints(arm: Arm, targets: Sequence[Target]) -> np.ndarray:
    """The joints that move no held tip (a bool mask): a restart may turn only these."""
    held = [t.link for t in targets if t.held]
    if not held:
        return np.ones(arm.n, dtype=bool)
    return ~arm.ancestors[held].any(axis=0)


def _restarted(problem: Problem, q0: np.ndarray, targets: tuple[Target, ...],
               fast: tuple | None, first: IKRun, path: bool) -> IKRun:
    """The best of `first` and up to RESTARTS solves from seeded starts (the first reached
    one ends the search): a local solve at rest against a joint limit, or with an orientation
    or several targets, is a local minimum, not proof that the target is out of reach.

    Without obstacles the straight joint-space segment from q0 to a seed stays inside the
    limits (a box, convex) and moves no held tip, so a restart's path is q0 then its iterates.
    `iterations` counts every solve tried.
    """
    best, total = first, first.iterations
    for seed in restart_seeds(problem.arm, q0, targets, problem.solver.seed):
        run = _solve_from(problem, seed, targets, fast, path)
        total += run.iterations
        if run.error < best.error or (run.status == "reached" and best.status != "reached"):
            best = run._replace(path=None if run.path is None
                                else np.vstack([q0[None, :], run.path]))
        if best.status == "reached":
            break
    return best._replace(iterations=total)


_KERNEL: ModuleType | None = None


def _kernel() -> ModuleType:
    """The compiled kernel module, imported on first use (numba loads slowly)."""
    global _KERNEL
    if _KERNEL is None:
        from armctl.kinematics.ik import kernel

        _KERNEL = kernel
    return _KERNEL


def _prepare(problem: Problem) -> tuple:
    """What every solve of this problem shares: the start, the holds pinned, and for the kernel
    the packed arrays (computed once, kept on the frozen problem)."""
    q0 = np.array(problem.start, dtype=float)
    targets = resolve_holds(problem.arm, q0, problem.targets)
    kernel = _kernel()
    if not kernel.supports(problem.solver):
        return q0, targets, None
    n = problem.arm.n
    fast = (kernel.solve_one_compiled(), kernel.arm_geometry(problem.arm),
            kernel.pack_targets(targets), kernel.cached_params(problem.arm, problem.solver),
            kernel.no_path(n), kernel.workspace_size(n, kernel.task_rows(targets)),
            kernel.STATUS_NAMES)
    return q0, targets, fast


def _floor(problem: Problem, targets: tuple[Target, ...]) -> float:
    """`restart_floor` of the problem, computed on the first miss and kept, so a solve that
    reaches its target never pays for it."""
    floor = problem.__dict__.get("_ik_floor")
    if floor is None:
        floor = problem.__dict__["_ik_floor"] = restart_floor(problem.arm, targets,
                                                              problem.solver.tolerance)
    return floor


def restart_floor(arm: Arm, targets: tuple[Target, ...], tolerance: float) -> float:
    """The error at rest above which seeded restarts are worth trying: for a lone position
    target, what its distance bound forces (the arm stretched toward it); with an orientation
    or several targets there is no such bound, so any shortfall; inf when no restart could
    help (every joint moves a held tip, or the lone target is a hold)."""
    if len(targets) == 1:
        (t,) = targets
        if t.held:
            return math.inf
        if t.orientation is None:
            return distance_bound(arm, t) + tolerance
        return -math.inf
    if not free_joints(arm, targets).any():
        return math.inf
    return -math.inf


def _with_obstacles(problem: Problem, path: bool) -> Result:
    try:
        from armctl.kinematics import avoidance
    except ModuleNotFoundError as exc:
        if exc.name not in ("armctl.kinematics.avoidance",):
            raise
        raise InputError(
            f"problem {problem.name or '?'}: has obstacles, but obstacle avoidance is not "
            "available in this build; remove the obstacles to solve without them"
        ) from None
    return avoidance.solve_with_obstacles(problem, path)


def solve_free(arm: Arm, q0: np.ndarray, targets: Sequence[Target], settings: SolverSettings,
               path: bool = False, compiled: bool | None = None) -> IKRun:
    """Obstacle-free IK from q0 (holds pinned at q0), in the compiled kernel when `compiled`
    (default: whenever it supports the method) or the numpy reference loop."""
    q0 = np.asarray(q0, dtype=float)
    targets = resolve_holds(arm, q0, targets)
    if compiled is None:
        compiled = _kernel().supports(settings)
    if compiled:
        return _kernel().kernel_solve(arm, q0, targets, settings, path)
    run = iterate(arm, q0, targets, settings, record_path=path)
    if run.status in ("unreachable", "stalled"):
        run = _retry_swung(arm, q0, targets, settings, path, run)
    return run


def _retry_swung(arm: Arm, q0: np.ndarray, targets: tuple[Target, ...],
                 settings: SolverSettings, path: bool, run: IKRun) -> IKRun:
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
    retry = iterate(arm, seed, targets, settings, record_path=path)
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
