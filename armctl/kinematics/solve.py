"""One IK problem in, one honest result out: the policy behind `armctl solve`.

This module alone decides which path a problem takes:
1. a start that overlaps an obstacle is `infeasible` (nothing is solved);
2. the local solve: the compiled kernel (or the numpy loop) without obstacles, the solve under
   the avoidance filter with them;
3. short of a target that geometry does not put out of reach: seeded restarts (no obstacles) or
   the planner (`planning.plan`: restarts, RRT-Connect on the holds' manifold, shortcuts);
4. when nothing reaches it: the best collision-free pose the arm can get to, found by a global
   search of the free space (`planning.nearest_free_poses`) and a planned path there, at rest.

Imports run one way: model ← ik ← free ← avoidance ← planning ← solve; nothing imports this
module back. Every budget counts work and every random choice comes from `solver.seed`, so the
same problem gives the same status, q and path on any machine; only `time_limit` (a caller's
wall-clock cap) can cut a search short, and the result then says so (`cut_short`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache
from time import perf_counter
from typing import Any, NamedTuple

import numpy as np

from armctl.kinematics import planning
from armctl.kinematics.avoidance import filter_for, local_solve
from armctl.kinematics.clearance import (
    Geometry,
    _closest_on_segment,
    any_moving,
    clearance_at,
    geometry,
    moved_all,
    path_clearance,
    point_clearance,
)
from armctl.kinematics.fk import forward
from armctl.kinematics.free import (
    distance_bound,
    free_joints,
    kernel,
    retry_swung,
    root_of,
    solve_free,
    split_errors,
    swung_start,
)
from armctl.kinematics.ik.loop import IKRun, ik_step, iterate
from armctl.kinematics.ik.step import STATUS_NAMES
from armctl.kinematics.jit import search_clock
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Circle, HalfPlane, Obstacle
from armctl.kinematics.planning import Budget, Space
from armctl.kinematics.records import STATUSES, Problem, Result
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target, resolve_holds

__all__ = ["STATUSES", "Problem", "Result", "distance_bound", "free_joints", "restart_floor",
           "restart_seeds", "root_of", "solve", "solve_free", "swung_start"]

RESTARTS = 12
"""Seeded restarts tried, at most, when a solve comes to rest short of a target that geometry
does not put out of reach: one solve costs microseconds in the kernel, and on the default arm
12 take random position+orientation targets from ~53 % to >= 99 % reached."""

FRAME_TIME = 0.01  # s per iteration when a problem's obstacles move (a 100 Hz control loop)
SETTLE_ROUNDS = 10  # restarts of the local run that let a blocked arm finish settling
SURROGATE_NODES = 2000  # at most, for the plan toward the nearest free point
CONNECT_NODES = 4000  # at most, of plan_nodes, to connect one resting pose to the start
EXPLORE_NODES = 2000  # at most, of plan_nodes, for the tree that samples the reachable space
CANDIDATES = 6  # resting poses of an impossible target tried for a path, nearest first
SURROGATE_INSET = 5e-3  # m inside the reach circle: a fully stretched arm is singular
FLOOR_SLACK = 2e-3  # m: a pose this close to `error_floor` ends the search for a better one
SURROGATE_GAP = 4e-3  # m beyond margin + link radius: clear of the planner's goal margin and the
# dampers' buffer (1 mm each), so the tip can reach the point, not only approach it


def solve(problem: Problem, path: bool = False, time_limit: float | None = None) -> Result:
    """Solve `problem`; `path=True` also returns the joint-space path. Geometry never raises.

    `time_limit` (s of wall clock) is for callers with a real-time duty (the control loop):
    without it the answer depends only on the problem; with it a search still running when it
    expires stops and the result has `cut_short` set.
    """
    t0 = perf_counter()
    if not path and not problem.obstacles and len(problem.targets) == 1:
        done = _lone_tip(problem, t0)
        if done is not None:
            return done
    budget = Budget(problem.solver.plan_nodes,
                    None if time_limit is None else search_clock() + time_limit)
    if problem.obstacles:
        result = _with_obstacles(problem, path, budget)
    else:
        result = _without_obstacles(problem, path)
    result = _judged(problem, result)
    return result._replace(time_ms=(perf_counter() - t0) * 1e3, cut_short=budget.cut_short,
                           name=problem.name)


_last_tip: tuple[Any, ...] = (None, None, None, None, None)  # arm, settings, kernel.TipPlan's
_new_result = tuple.__new__


def _lone_tip(problem: Problem, t0: float) -> Result | None:
    """The commonest problem, one position target for a tip and no obstacles, in one compiled
    call (`kernel._solve_tip`, the same `_solve_one` as every other obstacle-free solve, so the
    same answer bit for bit), with only its target and start packed per call: the arm's and
    settings' arrays come from the last (arm, settings) pair by identity, else `tip_plan`'s
    cache by value. None when the problem is not of that kind (the general path solves it).
    The Result is built by tuple.__new__: NamedTuple's own __new__ is a Python call, and a
    3-link solve takes ~3 µs, each Python call around it 2 % of that."""
    global _last_tip
    t = problem.targets[0]
    if t.position is None or t.orientation is not None or t.hold:
        return None
    arm, settings = problem.arm, problem.solver
    last_arm, last_settings, fn, parents, plan = _last_tip
    if last_arm is not arm or last_settings is not settings:
        tip = kernel().tip_plan(arm, settings)
        fn, parents, plan = (None, None, None) if tip is None else tip
        _last_tip = (arm, settings, fn, parents, plan)
    if fn is None:
        return None
    q = np.array(problem.start, dtype=float)  # the start in, the answer out
    x, y = t.position
    code, worst, k = fn(parents, plan, q, t.link, x, y)
    if code == 1 and worst > restart_floor(arm, problem.targets, settings.tolerance):
        return None  # at rest short of what geometry forces: the restarts (`_restarted`)
    return _new_result(Result, (STATUS_NAMES[code], q, worst, k, None,
                                (perf_counter() - t0) * 1e3, None, problem.name, None, False, ""))


def _judged(problem: Problem, r: Result) -> Result:
    """Position and orientation errors reported apart, each against its own tolerance: one
    number in m and rad at once reads 1.2 mrad as "1.2 mm short"."""
    if not any(t.orientation is not None for t in problem.targets):
        return r
    targets = resolve_holds(problem.arm, np.asarray(problem.start, dtype=float), problem.targets)
    pos, ang = split_errors(problem.arm, r.q, targets)
    s = problem.solver
    status = r.status
    met = pos <= s.tolerance and (ang is None or ang <= s.orientation_tolerance)
    if met and status in ("unreachable", "stalled"):
        status = "reached"
    elif not met and status == "reached":
        status = "unreachable"
    return r._replace(status=status, error=pos, orientation_error=ang)


class _Prepared(NamedTuple):
    """What every solve of one obstacle-free problem shares."""

    q0: np.ndarray
    targets: tuple[Target, ...]
    settings: SolverSettings  # the iteration's: one tolerance for every row (the tighter)
    fast: tuple | None  # the compiled kernel's packed arrays, when it supports the method
    floor: float  # `restart_floor`


@lru_cache(maxsize=256)
def _prepare(problem: Problem) -> _Prepared:
    """Computed once per problem (a problem is frozen and hashable), kept outside it."""
    # q0 stays writable (no kernel writes it): numba compiles a second specialisation of the
    # kernel for a read-only array, and its rounding differs from the writable one's in the
    # last bit, so solve() and solve_free() would disagree
    q0 = np.array(problem.start, dtype=float)
    targets = resolve_holds(problem.arm, q0, problem.targets)
    settings = problem.solver
    if any(t.orientation is not None for t in targets):
        settings = replace(settings, tolerance=settings.solve_tolerance)
    floor = restart_floor(problem.arm, targets, settings.tolerance)
    k = kernel()
    if not k.supports(settings):
        return _Prepared(q0, targets, settings, None, floor)
    n = problem.arm.n
    fast = (k.solve_one_compiled(settings), k.arm_geometry(problem.arm), k.pack_targets(targets),
            k.cached_params(problem.arm, settings), k.no_path(n),
            k.workspace_size(n, k.task_rows(targets)), k.STATUS_NAMES)
    return _Prepared(q0, targets, settings, fast, floor)


def _without_obstacles(problem: Problem, path: bool) -> Result:
    """The local solve, then seeded restarts when it rests short of what geometry forces.
    Without path the compiled kernel is one call (the numpy loop gives the same answers)."""
    try:
        prep = _prepare(problem)
    except TypeError:  # unhashable (a list where a tuple belongs): prepare it afresh
        prep = _prepare.__wrapped__(problem)
    q0, targets, settings, fast = prep.q0, prep.targets, prep.settings, prep.fast
    if fast is not None and not path:  # the hot path: one compiled call, nothing else
        solve_one, geo, packed, params, no_path, ws_size, names = fast
        q = np.empty(problem.arm.n)
        code, worst, k, _ = solve_one(*geo, packed, params, q0, no_path, q, np.empty(ws_size))
        run = IKRun(names[code], q, worst, k, None)
        if code == 1 and worst > prep.floor:  # at rest, not forced: restart
            run = _restarted(problem, prep, run, False)
        return Result(run.status, run.q, run.error, run.iterations, None, 0.0)
    run = _solve_from(problem.arm, q0, targets, settings, fast, path)
    if run.status == "unreachable" and run.error > prep.floor:
        run = _restarted(problem, prep, run, path)
    return Result(run.status, run.q, run.error, run.iterations, None, 0.0, run.path)


def _solve_from(arm: Arm, q0: np.ndarray, targets: tuple[Target, ...],
                settings: SolverSettings, fast: tuple | None, path: bool) -> IKRun:
    """One local solve from q0 (with the swung retry), in the kernel when `fast` is prepared."""
    if fast is not None:
        return kernel().kernel_solve(arm, q0, targets, settings, path, params=fast[3],
                                     packed=fast[2])
    run = iterate(arm, q0, targets, settings, record_path=path)
    if run.status in ("unreachable", "stalled"):
        run = retry_swung(arm, q0, targets, settings, path, run)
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


def _restarted(problem: Problem, prep: _Prepared, first: IKRun, path: bool) -> IKRun:
    """The best of `first` and up to RESTARTS solves from seeded starts (the first reached
    one ends the search): a local solve at rest against a joint limit, or with an orientation
    or several targets, is a local minimum, not proof that the target is out of reach.

    Without obstacles the straight joint-space segment from q0 to a seed stays inside the
    limits (a box, convex) and moves no held tip, so a restart's path is q0 then its iterates.
    `iterations` counts every solve tried.
    """
    best, total = first, first.iterations
    for seed in restart_seeds(problem.arm, prep.q0, prep.targets, problem.solver.seed):
        run = _solve_from(problem.arm, seed, prep.targets, prep.settings, prep.fast, path)
        total += run.iterations
        if run.error < best.error or (run.status == "reached" and best.status != "reached"):
            best = run._replace(path=None if run.path is None
                                else np.vstack([prep.q0[None, :], run.path]))
        if best.status == "reached":
            break
    return best._replace(iterations=total)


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


# --- with obstacles -------------------------------------------------------------------------


def describe(ob: Obstacle) -> str:
    """An obstacle in words, for a one-line message (metres)."""
    if isinstance(ob, Circle):
        return f"circle at ({ob.center[0]:g}, {ob.center[1]:g}) m, radius {ob.radius:g} m"
    if isinstance(ob, HalfPlane):
        return (f"half-plane through ({ob.point[0]:g}, {ob.point[1]:g}) m, free side "
                f"({ob.normal[0]:g}, {ob.normal[1]:g})")
    return (f"segment ({ob.start[0]:g}, {ob.start[1]:g})-({ob.end[0]:g}, {ob.end[1]:g}) m, "
            f"radius {ob.radius:g} m")


def _overlap(arm: Arm, start: np.ndarray, obstacles: tuple[Obstacle, ...]) -> str:
    """Why the start is infeasible (the first obstacle a link capsule overlaps), or ''."""
    for k, ob in enumerate(obstacles):
        c = clearance_at(geometry(arm, (ob,), False), start)
        if c < 0.0:
            where = ("covers the arm's base" if point_clearance(arm.base_xy, (ob,)) < 0.0
                     else f"overlaps the arm by {-c * 1e3:.1f} mm at the start")
            return (f"obstacle {k + 1} ({describe(ob)}) {where}; move the start or the "
                    "obstacle")
    return ""


def _holds(problem: Problem) -> tuple[int, ...]:
    return tuple(k for k, t in enumerate(problem.targets) if t.position is None)


def _with_obstacles(problem: Problem, path: bool, budget: Budget) -> Result:
    """Local avoidance, then the planner when it stalls short of a reachable target.

    Status: infeasible (the start overlaps an obstacle), reached (path from start), unreachable
    (no pose reaches it even without obstacles), blocked (reachable without obstacles, but no
    collision-free way found within plan_nodes; `q` is the best collision-free pose found, at
    rest). `min_clearance` covers every iterate and every straight segment between waypoints of
    the returned path."""
    arm, settings = problem.arm, problem.solver
    obstacles = tuple(problem.obstacles)
    start = np.asarray(problem.start, dtype=float)
    targets = resolve_holds(arm, start, problem.targets)
    holds = _holds(problem)
    why = _overlap(arm, start, obstacles)
    if why:
        err = planning.error_at(arm, start, targets)
        return Result("infeasible", start.copy(), err, 0,
                      clearance_at(geometry(arm, obstacles), start), 0.0,
                      start[None, :].copy() if path else None, detail=why)
    if any_moving(obstacles):
        return _solve_moving(problem, targets, holds, path)
    geo = geometry(arm, obstacles)
    run = local_solve(geo, start, targets, settings, holds, record_path=True)
    assert run.path is not None
    best_q, best_err, best_path = run.q, run.error, run.path
    iterations = run.iterations
    status = "reached" if run.status == "reached" else "blocked"
    if status != "reached":
        out_of_reach = any(t.position is not None and distance_bound(arm, t) > settings.tolerance
                           for t in targets)
        reachable = not out_of_reach and _reachable_without_obstacles(arm, start, targets,
                                                                      settings)
        inside = any(t.position is not None and not t.held and point_clearance(
            np.array(t.position), obstacles) < settings.margin + arm.radii[t.link]
            for t in targets)
        if settings.avoidance == "constraint":
            found = _global(geo, start, targets, settings, not (out_of_reach or inside),
                            best_err, holds, budget)
            iterations += found.iterations
            reachable = reachable or found.free_reached > 0
            if found.path is not None and found.error < best_err - 1e-9:
                best_q, best_err, best_path = found.q, found.error, found.path
            if found.status == "reached" and found.path is not None:
                status = "reached"
        if status != "reached":
            status = "blocked" if reachable and not out_of_reach else "unreachable"
            if filter_for(geo, settings, holds) is not None:
                best_q, best_err, best_path, spent = _settle(geo, targets, settings, holds,
                                                             best_q, best_err, best_path)
                iterations += spent
    clear = path_clearance(geo, best_path)
    return Result(status, best_q, best_err, iterations, clear, 0.0, best_path if path else None)


def _reachable_without_obstacles(arm: Arm, start: np.ndarray, targets: tuple[Target, ...],
                                 settings: SolverSettings) -> bool:
    """Some pose reaches the targets when the obstacles are ignored: the plain solve from the
    start, else from the seeded restarts (a start curled against its limits is a local
    minimum, not proof): what tells `blocked` (obstacles in the way) from `unreachable`."""
    if solve_free(arm, start, targets, settings).status == "reached":
        return True
    return any(solve_free(arm, seed, targets, settings).status == "reached"
               for seed in restart_seeds(arm, start, targets, settings.seed))


def _settle(geo: Geometry, targets: tuple[Target, ...], settings: SolverSettings,
            holds: Sequence[int], q: np.ndarray, err: float, path: np.ndarray,
            rounds: int = SETTLE_ROUNDS) -> tuple[np.ndarray, float, np.ndarray, int]:
    """Come to rest against the obstacle: a run ends at its first zero step (a step the true
    distances refused, say) or its last iteration while the tip may still glide along the
    obstacle toward the best touch; run again until a run moves the tip by less than 10 µm."""
    arm = geo.arm
    spent = 0
    for _ in range(rounds):
        run = local_solve(geo, q, targets, settings, holds, record_path=True)
        assert run.path is not None
        spent += run.iterations
        if not run.iterations or run.error > err + 1e-6:
            break
        moved = float(np.max(np.linalg.norm(forward(arm, run.q).tips - forward(arm, q).tips,
                                            axis=1)))
        q, err, path = run.q, run.error, np.vstack([path, run.path[1:]])
        if moved < 1e-5:
            break
    return q, err, path, spent


class _Found(NamedTuple):
    status: str
    q: np.ndarray
    error: float
    path: np.ndarray | None
    iterations: int
    free_reached: int


def _global(geo: Geometry, start: np.ndarray, targets: tuple[Target, ...],
            settings: SolverSettings, plan_it: bool, local_error: float,
            holds: Sequence[int], budget: Budget) -> _Found:
    """The planner with the full budget for a target that may be reachable; for one that is
    not (out of reach, inside an obstacle), or one the planner finds no way to, the best
    collision-free pose the arm can get to: a plan toward the nearest free point (not after a
    failed plan: that was one), a tree exploring the free space the arm can get to, and a
    global search of the free space whose resting poses are connected to the start, nearest
    first."""
    arm = geo.arm

    def make(seed: np.ndarray, s: SolverSettings) -> IKRun:
        return local_solve(geo, seed, targets, s, holds)

    space = Space(geo, settings.margin, start, planning.holds_of(targets))
    rng = np.random.default_rng(settings.seed + 1)
    if plan_it:
        found = planning.plan(arm, start, targets, geo.obstacles, settings, make, budget)
        if found.status == "reached" and found.path is not None:
            return _Found("reached", found.q, found.error, found.path, found.iterations,
                          found.free_reached)
        # a collision-free solution was found, just no way to it: reachable, so blocked
        best = _Found("blocked", found.q, found.error, None, found.iterations,
                      found.free_reached + found.goals)
        if found.q.size and found.error < local_error - 1e-3:
            way = planning.rrt_connect(space, start, [found.q], rng, budget,
                                       CONNECT_NODES)
            if way is not None:
                return best._replace(path=planning.shortcut(space, way, rng))
        # no way to a solution (a target walled in): the best pose the arm can get to, by the
        # search below, with a budget of its own when the planner spent plan_nodes
        if budget.exhausted:
            budget = Budget(EXPLORE_NODES + CONNECT_NODES, budget.deadline)
        best = best._replace(q=np.empty(0), error=math.inf)
    else:
        best = _Found("blocked", np.empty(0), math.inf, None, 0, 0)
    # no pose can beat the floor that geometry puts under the error: one near it ends the search
    # (after a failed plan the target may be reachable: only reaching it ends the search)
    floor = error_floor(arm, targets, geo.obstacles, settings.margin) + (
        settings.tolerance if plan_it else FLOOR_SLACK)

    def done(best: _Found, iters: int) -> _Found:
        if best.path is not None and best.error <= settings.tolerance:  # the search got there
            best = best._replace(status="reached")
        return best._replace(iterations=iters)

    if local_error <= floor:  # the local solve's pose is as good as any
        return best
    iters = best.iterations
    nearest = None if plan_it else _nearest_free_target(arm, targets, geo.obstacles, settings)
    if nearest is not None:  # plan to the nearest free point, then press on to the target
        quick = Budget(min(settings.plan_nodes, SURROGATE_NODES), budget.deadline)
        found = planning.plan(arm, start, nearest, geo.obstacles, settings,
                              lambda seed, s: local_solve(geo, seed, nearest, s), quick)
        budget.cut_short = budget.cut_short or quick.cut_short
        iters += found.iterations
        if found.status == "reached" and found.path is not None:
            polish = local_solve(geo, found.q, targets, settings, holds, record_path=True)
            assert polish.path is not None
            iters += polish.iterations
            best = _Found("blocked", polish.q, polish.error,
                          np.vstack([found.path, polish.path[1:]]), 0, found.free_reached)
    if best.error <= floor:
        return done(best, iters)
    # the part of the free space the arm can get to, sampled by a tree from the start: its
    # nodes nearest the target, refined at rest, are reachable by construction
    tree = planning.explore(space, start, rng, budget, EXPLORE_NODES)
    for i in planning.nearest_nodes(space, tree, targets):
        if best.error <= floor:
            return done(best, iters)
        run = local_solve(geo, tree.nodes[i], targets, settings, holds, record_path=True)
        assert run.path is not None
        iters += run.iterations
        if run.error < best.error - 1e-9 and clearance_at(geo, run.q) >= settings.margin - 1e-9 \
                and space.drift(run.q) <= settings.tolerance:
            way = planning.shortcut(space, np.array(tree.branch(i)[::-1]), rng)
            best = best._replace(q=run.q, error=run.error, path=np.vstack([way, run.path[1:]]))
    if best.error <= floor:
        return done(best, iters)
    # poses anywhere in the free space, connected to the start (growing the same tree) when
    # they beat that
    poses, spent = planning.nearest_free_poses(space, targets, settings, rng, make)
    iters += spent
    better = [(err, q) for err, q in poses[:CANDIDATES]
              if err < min(local_error, best.error) - 1e-3]
    # one search toward all of them at once (RRT-Connect from every candidate: the poses of
    # one basin are connected by the same hard passage, and one by one, each with a share of
    # the budget, none got through), then again toward those nearer than the one it reached
    while better and not budget.exhausted:
        way = planning.rrt_connect(space, start, [q for _, q in better], rng, budget,
                                   CONNECT_NODES * len(better), tree)
        if way is None:
            break
        k = next(i for i, (_, q) in enumerate(better) if np.array_equal(q, way[-1]))
        err, candidate = better[k]
        best = _Found("blocked", candidate, err, planning.shortcut(space, way, rng), 0,
                      best.free_reached)
        better = better[:k]
    return done(best, iters)


def error_floor(arm: Arm, targets: tuple[Target, ...], obstacles: tuple[Obstacle, ...],
                margin: float) -> float:
    """A lower bound on the worst target error of any pose whose clearance is at least the
    margin: a tip lies on its link's capsule axis, so it stays margin + the link's radius from
    every obstacle, and the gap to an obstacle is 1-Lipschitz in the point (a circle's, a
    segment's and a half-plane's alike), so the tip is at least margin + radius − gap(target)
    from the target; and it is no farther from the base than its chain's stretched length."""
    floor = 0.0
    for t in targets:
        if t.position is None or t.held:
            continue
        p = np.array(t.position, dtype=float)
        inside = arm.radii[t.link] + margin - point_clearance(p, obstacles)
        floor = max(floor, inside, distance_bound(arm, t))
    return float(floor)


def _nearest_free_target(arm: Arm, targets: tuple[Target, ...],
                         obstacles: tuple[Obstacle, ...],
                         settings: SolverSettings) -> tuple[Target, ...] | None:
    """For one position target out of reach or inside an obstacle, the nearest point the tip
    could touch: on the reach circle toward it, or just outside the obstacle (the margin, the
    link's radius and SURROGATE_GAP out); None when that point is itself blocked or there are
    several targets. The best collision-free pose is near there, not where the local solve
    stopped."""
    if len(targets) != 1 or targets[0].position is None or targets[0].orientation is not None:
        return None
    t = targets[0]
    p = np.array(t.position, dtype=float)
    base = arm.base_xy
    reach = arm.link_reach[t.link]
    if distance_bound(arm, t) > settings.tolerance:
        p = base + (p - base) * ((reach - SURROGATE_INSET) / np.linalg.norm(p - base))
    offset = settings.margin + arm.radii[t.link] + SURROGATE_GAP
    for ob in obstacles:
        if point_clearance(p, (ob,)) >= offset:
            continue
        if isinstance(ob, Circle):
            c, r = np.array(ob.center), ob.radius
        elif isinstance(ob, HalfPlane):
            n = np.array(ob.normal)
            p = p + n * (offset - float((p - np.array(ob.point)) @ n))
            continue
        else:
            c, r = np.array(_closest_on_segment(*ob.start, *ob.end, *p)), ob.radius
        away = p - c
        norm = float(np.linalg.norm(away))
        away = away / norm if norm > 1e-9 else (base - c) / max(np.linalg.norm(base - c), 1e-9)
        p = c + away * (r + offset)
    if point_clearance(p, obstacles) < offset - 1e-6 or np.linalg.norm(p - base) > reach:
        return None
    return (Target(t.link, (float(p[0]), float(p[1]))),)


def _solve_moving(problem: Problem, targets: tuple[Target, ...], holds: tuple[int, ...],
                  path: bool) -> Result:
    """Obstacles with a velocity: iteration k happens at t = k·FRAME_TIME, each solved against
    the obstacles where they will be one frame later; no planner (its paths assume a still
    world). min_clearance is measured against the obstacles at each iterate's own time."""
    arm, settings = problem.arm, problem.solver
    obstacles = tuple(problem.obstacles)
    q = np.asarray(problem.start, dtype=float)
    qs = [q]
    clear = clearance_at(geometry(arm, obstacles), q)
    err = planning.error_at(arm, q, targets)
    k = 0
    while k < settings.max_iterations and err > settings.tolerance:
        nxt = geometry(arm, moved_all(obstacles, (k + 1) * FRAME_TIME))
        clear = min(clear, clearance_at(nxt, q))
        q = ik_step(arm, q, targets, settings, step_filter=filter_for(nxt, settings, holds))
        err = planning.error_at(arm, q, targets)
        k += 1
        qs.append(q)
        clear = min(clear, clearance_at(nxt, q))
    if err <= settings.tolerance:
        status = "reached"
    else:
        free = solve_free(arm, np.asarray(problem.start, dtype=float), targets, settings)
        status = "blocked" if free.status == "reached" else "unreachable"
    return Result(status, q, err, k, float(clear) if math.isfinite(clear) else None, 0.0,
                  np.array(qs) if path else None)
