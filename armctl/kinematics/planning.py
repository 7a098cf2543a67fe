"""Global search for when local avoidance gets stuck, and drags past moving obstacles.

A target behind an obstacle is a local minimum for any gradient method: the arm presses against
the obstacle and comes to rest. The planner (1) finds collision-free IK solutions by seeded
restarts: random collision-free seeds, each solved by plain IK and, when that lands in
collision, by the constraint solver; (2) connects the start to any of them with RRT-Connect
(Kuffner & LaValle 2000) in joint space; (3) shortcuts the path.

With held tips (a tree whose other branch is locked) the search runs on the hold's constraint
manifold, as CBiRRT does (Berenson et al. 2009): every new node is a short step projected back
onto the manifold (Newton steps on the held tips), so the straight segment between two nodes
moves a held tip by micrometres, and every edge is checked for that drift, not only its ends.

Every edge is checked by conservative advancement (`clearance.segment_clearance`): the step
between two checked poses never moves any point farther than the clearance left above the margin
plus 0.2 mm, so an accepted edge keeps at least margin − 0.2 mm everywhere, not only at samples.

Budgets count work (`Budget`: tree nodes added), and every random choice comes from one
generator seeded by `solver.seed`, so a plan is the same on any machine, under any load, cold or
warm; a wall-clock deadline exists only when the caller passes one, and a search it stops says
so (`Budget.cut_short`).

A drag (the mouse moving a tip while obstacles move) is re-solved every frame from the last
pose, each frame against the obstacles where they will be at its end (`drag`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from armctl.kinematics.avoidance import filter_for
from armctl.kinematics.clearance import (
    Geometry,
    clearance_at,
    geometry,
    moved_all,
    segment_clearance,
)
from armctl.kinematics.fk import forward
from armctl.kinematics.free import solve_free
from armctl.kinematics.ik.loop import IKRun, StepFilter, ik_step
from armctl.kinematics.jit import njit, search_clock
from armctl.kinematics.model import BASE, Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target, resolve_holds, target_errors

EDGE_RESOLUTION = 2e-4  # m: how far below the margin an accepted edge may dip, at most
RRT_STEP = 0.35  # rad (joint-space Euclidean): the longest new edge of a tree
HELD_STEP = 0.05  # rad: the longest new edge on a hold's manifold (its chord drifts ~0.1 mm)
HOLD_DRIFT = 9e-4  # m: the farthest a held tip may get from home anywhere along a path
PROJECT_TOL = 1e-7  # m: a projected pose's held tips are this close to home
PROJECT_ITERATIONS = 30  # Gauss–Newton steps of a projection, at most
GOAL_MARGIN = 1e-3  # m: goals keep this much more than the margin, so edges leave them freely
SHORTCUT_TRIES = 60
PLAN_ROUNDS = 4  # restarts-then-RRT rounds; each round's RRT gets plan_nodes / PLAN_ROUNDS
ROUND_SEEDS = 12  # seeded restarts of one round
GOAL_ROUNDS = 16  # rounds at most: past PLAN_ROUNDS only while no goal is found, the RRT idle
NEAR_SPREAD = 0.6  # rad: how far a restart seed near the start turns each joint (std. dev.)
SEED_COST = 25  # nodes of the budget one seed of such a round costs (its solves are the work)
SEARCH_SAMPLES = 2000  # the nearest-pose search's uniform samples of the free space
SEARCH_KEEP = 16  # of which the nearest, mutually distinct ones are refined at rest
SEARCH_APART = 0.3  # rad: refined samples differ by at least this (joint-space Euclidean)

# the local constraint solve from a seed: (seed, settings) -> IKRun (reached, or at rest)
LocalSolve = Callable[[np.ndarray, SolverSettings], IKRun]
Box = tuple[np.ndarray, np.ndarray]


class Budget:
    """Work left to spend: tree nodes, counted, and an optional wall-clock deadline
    (`jit.search_clock()` seconds: compile time not counted) that only a caller with a
    real-time duty passes (the control loop). `cut_short` records that the deadline, not the
    count, ended the search."""

    def __init__(self, nodes: int, deadline: float | None = None) -> None:
        self.left = nodes
        self.deadline = deadline
        self.cut_short = False

    def spend(self, nodes: int = 1) -> bool:
        """Take `nodes` if there are any left (and time, with a deadline); False when not."""
        if self.left <= 0:
            return False
        if self.deadline is not None and search_clock() > self.deadline:
            self.cut_short = True
            self.left = 0
            return False
        self.left -= nodes
        return True

    @property
    def exhausted(self) -> bool:
        return self.left <= 0


class Plan(NamedTuple):
    """status: reached (path from start to a collision-free solution) or blocked (no path within
    the budget; `q` is the best collision-free pose found, `path` None); `goals` how many
    collision-free IK solutions were found, `free_reached` how many restarts reached the target
    with the obstacles ignored."""

    status: str
    q: np.ndarray
    error: float
    path: np.ndarray | None
    goals: int
    iterations: int
    free_reached: int


def joint_box(arm: Arm, pinned: np.ndarray | None = None,
              at: np.ndarray | None = None) -> Box:
    """The sampling box: the joint limits, with ±π where a joint has none; `pinned` joints
    (a mask) are held at their values in `at`."""
    lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    if pinned is not None and at is not None and pinned.any():
        lo, hi = lo.copy(), hi.copy()
        lo[pinned] = hi[pinned] = at[pinned]
    return lo, hi


def edge_free(geo: Geometry, qa: np.ndarray, qb: np.ndarray, margin: float) -> bool:
    """The straight motion qa -> qb keeps clearance >= margin − EDGE_RESOLUTION throughout."""
    return segment_clearance(geo, qa, qb, floor=margin, resolution=EDGE_RESOLUTION,
                             stop_below=margin - 1e-12) >= margin - 1e-12


class Space:
    """The configuration space the planner searches: inside the joint box, at least `margin`
    from every obstacle, and with held tips at home (`holds`: link index and position).

    A start inside the margin (but clear) may leave it only without losing clearance: an edge
    from a pose inside the margin keeps at least that pose's clearance."""

    def __init__(self, geo: Geometry, margin: float, start: np.ndarray,
                 holds: Sequence[tuple[int, tuple[float, float]]] = (),
                 box: Box | None = None) -> None:
        arm = geo.arm
        self.geo, self.arm, self.margin = geo, arm, margin
        self.box = joint_box(arm) if box is None else box
        self.links = np.array([link for link, _ in holds], dtype=np.int64)
        self.home = np.array([xy for _, xy in holds], dtype=float).reshape(-1, 2)
        self.step = HELD_STEP if len(self.links) else RRT_STEP
        self.relaxed = clearance_at(geo, start) < margin
        # per held tip: the joints that move it, and how far from any of them it can be
        self._lever = [float(arm.link_reach[link]) for link in self.links]
        self._moves = [arm.chain(int(link)) for link in self.links]  # O(depth) each
        self.start = np.asarray(start, dtype=float)
        self._follow = self._followers(arm)

    def _followers(self, arm: Arm) -> np.ndarray:
        """The joints that only carry held branches (on a held tip's chain, on no other
        link's): a sample keeps their start angles before it is projected. A held branch's
        solutions come in families (a two-link branch's elbow up or down) that meet only where
        the branch is stretched, so a sample projected from random angles lands in another
        family half the time, a part of the manifold no motion from the start reaches."""
        follow = np.zeros(arm.n, dtype=bool)
        for moves in self._moves:
            follow[moves] = True
        shared = np.zeros(arm.n, dtype=bool)
        for i in np.flatnonzero(~follow):  # walk up from every other link: O(n) in all
            j = int(i)
            while j != BASE and not shared[j]:
                shared[j] = True
                j = int(arm.parents[j])
        return follow & ~shared

    @property
    def held(self) -> bool:
        return len(self.links) > 0

    def drift(self, q: np.ndarray) -> float:
        """The farthest any held tip is from home at q (m)."""
        if not self.held:
            return 0.0
        tips = forward(self.arm, q).tips[self.links]
        return float(np.max(np.linalg.norm(tips - self.home, axis=1)))

    def project(self, q: np.ndarray) -> np.ndarray | None:
        """q moved onto the hold manifold by Gauss–Newton steps on the held tips (min-norm
        joint change); a joint at a limit that a step would
        push past it is dropped from that step's Jacobian, as the IK drops clamped columns, so
        the other joints make up for it instead of the step stalling against the limit.
        None when it does not get there in PROJECT_ITERATIONS steps."""
        lo, hi = self.box
        q = np.clip(q, lo, hi)
        if not self.held:
            return q
        arm = self.arm
        rows = 2 * len(self.links)
        for _ in range(PROJECT_ITERATIONS):
            pose = forward(arm, q)
            e = (self.home - pose.tips[self.links]).reshape(-1)
            if float(np.max(np.abs(e))) < PROJECT_TOL:
                return q
            jac = np.zeros((rows, arm.n))
            for k, (link, moves) in enumerate(zip(self.links, self._moves, strict=True)):
                d = pose.tips[link] - pose.starts[moves]
                jac[2 * k, moves] = -d[:, 1]
                jac[2 * k + 1, moves] = d[:, 0]
            for _ in range(arm.n):  # drop the joints that the step would push past a limit
                dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-10 * np.eye(rows), e)
                out = ((q <= lo) & (dq < 0.0)) | ((q >= hi) & (dq > 0.0))
                if not out.any():
                    break
                jac[:, out] = 0.0
            q = np.clip(q + dq, lo, hi)
        return None

    def edge_ok(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The straight motion a -> b stays free (see the class) and keeps every held tip
        within HOLD_DRIFT of home at every point of it, not only at its ends (`_hold_ok`)."""
        floor = self.margin
        if self.relaxed:
            floor = min(floor, clearance_at(self.geo, a) - 1e-12)
        if segment_clearance(self.geo, a, b, floor=floor, resolution=EDGE_RESOLUTION,
                             stop_below=floor - 1e-12) < floor - 1e-12:
            return False
        return not self.held or self._hold_ok(a, b, self.drift(a), self.drift(b), 0)

    def _hold_ok(self, a: np.ndarray, b: np.ndarray, da: float, db: float, depth: int) -> bool:
        """Every held tip stays within HOLD_DRIFT along a -> b. Along a straight joint motion
        a tip's second derivative is at most lever·(Σ|Δq_j|)² over the joints that move it
        (each ∂²p/∂q_j∂q_k is a lever arm, at most the chain's length to the tip), so it is at
        most that over 8 from the chord of its ends; bisect until the bound proves it."""
        d = np.abs(b - a)
        bend = max(float(lever * (d[moves].sum()) ** 2 / 8.0)
                   for lever, moves in zip(self._lever, self._moves, strict=True))
        if max(da, db) + bend <= HOLD_DRIFT:
            return True
        if depth >= 16:
            return False
        m = 0.5 * (a + b)
        dm = self.drift(m)
        return dm <= HOLD_DRIFT and self._hold_ok(a, m, da, dm, depth + 1) \
            and self._hold_ok(m, b, dm, db, depth + 1)

    def steer(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """One step from a toward b, at most `step` long, on the manifold."""
        d = b - a
        dist = float(np.linalg.norm(d))
        new = b if dist <= self.step else a + d * (self.step / dist)
        return self.project(new) if self.held else np.clip(new, *self.box)

    def sample(self, rng: np.random.Generator) -> np.ndarray | None:
        """A uniform sample of the box; with holds, projected onto the manifold from the
        start's angles of the joints that only carry held branches (`_followers`)."""
        q = rng.uniform(*self.box)
        if not self.held:
            return q
        q[self._follow] = self.start[self._follow]
        return self.project(q)

    def near(self, q: np.ndarray, rng: np.random.Generator, spread: float) -> np.ndarray | None:
        """q turned by a normal sample of `spread` rad per joint, back in the box (and on the
        manifold with holds)."""
        moved = np.clip(q + rng.normal(0.0, spread, self.arm.n), *self.box)
        return self.project(moved) if self.held else moved

    def connect(self, a: np.ndarray, b: np.ndarray, budget: Budget) -> list[np.ndarray] | None:
        """The waypoints after a of a free motion to b along the manifold (straight without
        holds), or None: steered steps, each edge checked, until b is one checked edge away."""
        if not self.held:
            return [b] if budget.spend() and self.edge_ok(a, b) else None
        out, q = [], a
        dist = float(np.linalg.norm(b - q))
        while dist > self.step:
            if not budget.spend():
                return None
            new = self.steer(q, b)
            if new is None or not self.edge_ok(q, new):
                return None
            left = float(np.linalg.norm(b - new))
            if left > dist - 1e-3 * self.step:  # the manifold turns away from b: no progress
                return None
            out.append(new)
            q, dist = new, left
        if not self.edge_ok(q, b):
            return None
        out.append(b)
        return out


class Restarts(NamedTuple):
    """Collision-free solutions found, the best collision-free pose seen (least error; empty when
    none) and its error, iterations spent, and how many seeds reached the target when obstacles
    are ignored (0 over many seeds suggests the target is out of the arm's reach)."""

    goals: list[np.ndarray]
    best_q: np.ndarray
    best_error: float
    iterations: int
    free_reached: int
    resting: list[tuple[float, np.ndarray]]  # every collision-free end pose with its error


def collision_free_ik(space: Space, targets: Sequence[Target], settings: SolverSettings,
                      rng: np.random.Generator, local: LocalSolve, want: int = 3,
                      max_seeds: int = 40, goal_margin: float = GOAL_MARGIN,
                      known: Sequence[np.ndarray] = ()) -> Restarts:
    """Seeded restarts: each random seed (on the manifold) is solved by plain IK (the compiled
    loop, cheap; holds are its primary task); a solution in collision, or whose held tips
    moved, is solved again from its seed by the constraint solver, which ends collision-free
    (reached, or at rest against an obstacle). Goals keep `goal_margin` more than the margin,
    so planned edges can leave them. On a hold's manifold a solution within SEARCH_APART of a
    goal already found (or `known`) is not a new goal: restarts often fall into one family of
    solutions, and when the manifold RRT cannot reach that family, another goal near it does
    not help."""
    geo, arm = space.geo, space.arm
    goal_settings = replace(settings, margin=settings.margin + goal_margin)
    goals: list[np.ndarray] = []
    best_q, best_err, iters, free_reached = np.empty(0), math.inf, 0, 0
    resting: list[tuple[float, np.ndarray]] = []
    for k in range(max_seeds):
        if want and len(goals) >= want:
            break
        # on a hold's manifold every other seed is a random turn of the start's pose: its
        # solutions lie near the start, in the family of solutions a motion from it reaches
        near = space.held and k % 2 == 1
        seed = space.near(space.start, rng, NEAR_SPREAD) if near else space.sample(rng)
        if seed is None:
            continue
        run = solve_free(arm, seed, targets, settings)
        iters += run.iterations
        free_reached += run.status == "reached"
        if run.status != "reached" or clearance_at(geo, run.q) < goal_settings.margin \
                or space.drift(run.q) > settings.tolerance:
            if clearance_at(geo, seed) < goal_settings.margin:
                continue
            run = local(seed, goal_settings)
            iters += run.iterations
            if clearance_at(geo, run.q) < goal_settings.margin \
                    or space.drift(run.q) > settings.tolerance:
                continue
        resting.append((run.error, run.q))
        if run.error < best_err:
            best_q, best_err = run.q, run.error
        if run.status == "reached" and (not space.held or all(
                float(np.linalg.norm(run.q - g)) >= SEARCH_APART for g in (*known, *goals))):
            goals.append(run.q)
    return Restarts(goals, best_q, best_err, iters, free_reached, resting)


@njit
def _nearest(nodes, count, q):
    """Index of the node (among the first `count`) nearest q, Euclidean in joint space."""
    best, best_d = 0, np.inf
    for i in range(count):
        d = 0.0
        for j in range(len(q)):
            t = nodes[i, j] - q[j]
            d += t * t
        if d < best_d:
            best, best_d = i, d
    return best


class _Tree:
    """A joint-space tree: nodes in a growing array, parents by index."""

    def __init__(self, n: int, roots: Sequence[np.ndarray]) -> None:
        self.nodes = np.empty((256, n))
        self.parent: list[int] = []
        self.count = 0
        for r in roots:
            self.add(r, -1)

    def add(self, q: np.ndarray, parent: int) -> int:
        if self.count == len(self.nodes):
            self.nodes = np.vstack([self.nodes, np.empty_like(self.nodes)])
        self.nodes[self.count] = q
        self.parent.append(parent)
        self.count += 1
        return self.count - 1

    def nearest(self, q: np.ndarray) -> int:
        return int(_nearest(self.nodes, self.count, q))

    def branch(self, i: int) -> list[np.ndarray]:
        """Node i back to its root."""
        out = []
        while i >= 0:
            out.append(self.nodes[i].copy())
            i = self.parent[i]
        return out


_TRAPPED, _ADVANCED, _REACHED = 0, 1, 2


def _extend(tree: _Tree, q: np.ndarray, space: Space, budget: Budget) -> tuple[int, int]:
    if not budget.spend():
        return _TRAPPED, -1
    i = tree.nearest(q)
    near = tree.nodes[i]
    new = space.steer(near, q)
    if new is None or float(np.linalg.norm(new - near)) < 1e-9 or not space.edge_ok(near, new):
        return _TRAPPED, -1
    status = _REACHED if float(np.linalg.norm(q - new)) <= 1e-9 else _ADVANCED
    return status, tree.add(np.array(new, copy=True), i)


def _connect(tree: _Tree, q: np.ndarray, space: Space, budget: Budget) -> tuple[int, int]:
    status, i, last = _ADVANCED, -1, math.inf
    while status == _ADVANCED:
        status, j = _extend(tree, q, space, budget)
        if status != _TRAPPED:
            i = j
            gap = float(np.linalg.norm(tree.nodes[j] - q))
            if status == _ADVANCED and gap > last - 1e-3 * space.step:
                return _TRAPPED, i  # no progress: the manifold turns away
            last = gap
    return status, i


class BiRRT:
    """RRT-Connect (Kuffner & LaValle 2000): a tree from the start and one rooted at every
    goal; each extension of one tree is followed by a greedy CONNECT of the other toward the
    new node. Kept across rounds: goals found later become new roots, no work is thrown away."""

    def __init__(self, space: Space, start: np.ndarray, rng: np.random.Generator,
                 start_tree: _Tree | None = None) -> None:
        """`start_tree` (rooted at start, from `explore`, say) is grown further, not copied."""
        self.space, self.start, self.rng = space, start, rng
        self.a: _Tree = _Tree(space.arm.n, [start]) if start_tree is None else start_tree
        self.b: _Tree | None = None
        self.a_is_start = True

    def add_goals(self, goals: Sequence[np.ndarray], budget: Budget) -> np.ndarray | None:
        """Root the goal tree at `goals`; a goal that a direct (manifold-following) motion
        reaches from the start gives the path at once: nothing beats it."""
        for g in goals:
            direct = self.space.connect(self.start, g, budget)
            if direct is not None:
                return np.array([self.start, *direct])
        for g in goals:
            if self.b is None:
                self.b = _Tree(self.space.arm.n, [g])
            else:
                goal_tree = self.b if self.a_is_start else self.a
                goal_tree.add(np.array(g, copy=True), -1)
        return None

    def grow(self, budget: Budget, max_nodes: int | None = None) -> np.ndarray | None:
        """Grow until the trees meet (the path from start to a goal) or `max_nodes` of the
        budget (all that is left by default) are spent."""
        if self.b is None:
            return None
        allowed = budget.left if max_nodes is None else min(max_nodes, budget.left)
        mine = Budget(allowed, budget.deadline)
        try:
            while not mine.exhausted:
                sample = self.space.sample(self.rng)
                if sample is None:
                    mine.spend()
                    continue
                status, i = _extend(self.a, sample, self.space, mine)
                if status != _TRAPPED:
                    status, j = _connect(self.b, self.a.nodes[i], self.space, mine)
                    if status == _REACHED:
                        left, right = self.a.branch(i), self.b.branch(j)
                        if not self.a_is_start:
                            left, right = right, left
                        return np.array(left[::-1] + right[1:])
                self.a, self.b = self.b, self.a
                self.a_is_start = not self.a_is_start
            return None
        finally:
            budget.left -= allowed - max(0, mine.left)
            budget.cut_short = budget.cut_short or mine.cut_short


def rrt_connect(space: Space, start: np.ndarray, goals: Sequence[np.ndarray],
                rng: np.random.Generator, budget: Budget, max_nodes: int | None = None,
                start_tree: _Tree | None = None) -> np.ndarray | None:
    """A path from start to any of `goals` by RRT-Connect (`BiRRT`), or None within
    `max_nodes` of the budget; `start_tree` is a tree from the start to grow on."""
    search = BiRRT(space, start, rng, start_tree)
    direct = search.add_goals(goals, budget)
    return direct if direct is not None else search.grow(budget, max_nodes)


def _length(path: Sequence[np.ndarray]) -> float:
    return float(sum(np.linalg.norm(b - a) for a, b in zip(path[:-1], path[1:], strict=True)))


def shortcut(space: Space, path: np.ndarray, rng: np.random.Generator,
             tries: int = SHORTCUT_TRIES) -> np.ndarray:
    """Random shortcutting: replace the stretch between two waypoints by a straight edge when
    that edge is free; the ends never move. On a hold's manifold, whose paths are many short
    steps, drop the waypoints that a checked straight edge can skip instead (`thin`)."""
    if space.held:
        return thin(space, path)
    pts = list(path)
    for _ in range(tries):
        if len(pts) <= 2:
            break
        i, j = sorted(rng.choice(len(pts), size=2, replace=False))
        if j - i < 2:
            continue
        if space.edge_ok(pts[i], pts[j]):
            pts = pts[:i + 1] + pts[j:]
    return np.array(pts)


def thin(space: Space, path: np.ndarray) -> np.ndarray:
    """From each kept waypoint, jump to the farthest later one that a checked straight edge
    reaches (galloping, then bisection: O(n log n) edge checks); the ends never move."""
    pts = list(path)
    out, i = [pts[0]], 0
    while i < len(pts) - 1:
        good, step = i + 1, 1
        while good + step < len(pts) and space.edge_ok(pts[i], pts[good + step]):
            good += step
            step *= 2
        bad = min(good + step, len(pts))
        while bad - good > 1:
            mid = (good + bad) // 2
            if space.edge_ok(pts[i], pts[mid]):
                good = mid
            else:
                bad = mid
        out.append(pts[good])
        i = good
    return np.array(out)


def holds_of(targets: Sequence[Target]) -> tuple[tuple[int, tuple[float, float]], ...]:
    """The held tips of resolved targets: (link, where it is held)."""
    return tuple((t.link, t.position) for t in targets
                 if t.held and t.position is not None)


def plan(arm: Arm, start: np.ndarray, targets: Sequence[Target],
         obstacles: tuple[Obstacle, ...], settings: SolverSettings,
         local: LocalSolve, budget: Budget | None = None) -> Plan:
    """Collision-free IK by restarts, then RRT-Connect and shortcutting, within `budget`
    (default: `settings.plan_nodes` nodes, no deadline); held tips stay home all along."""
    budget = Budget(settings.plan_nodes) if budget is None else budget
    geo = geometry(arm, obstacles)
    rng = np.random.default_rng(settings.seed)
    start = np.asarray(start, dtype=float)
    targets = resolve_holds(arm, start, targets)
    space = Space(geo, settings.margin, start, holds_of(targets))
    iters, free_reached = 0, 0
    goals: list[np.ndarray] = []
    best_q, best_err = np.empty(0), math.inf
    share = max(1, settings.plan_nodes // PLAN_ROUNDS)
    # the plain solve from the start is the solution nearest it: the first goal to try
    near = solve_free(arm, start, targets, settings)
    iters += near.iterations
    free_reached += near.status == "reached"
    if near.status == "reached" and clearance_at(geo, near.q) >= settings.margin + GOAL_MARGIN \
            and space.drift(near.q) <= settings.tolerance:
        goals.append(near.q)
        best_q, best_err = near.q, near.error
    search = BiRRT(space, start, rng)
    fresh = list(goals)
    for round_ in range(GOAL_ROUNDS):
        if budget.exhausted or (round_ >= PLAN_ROUNDS and goals):
            break
        if round_ >= PLAN_ROUNDS:  # still no goal: the seeds are the work, charge them
            budget.spend(SEED_COST * ROUND_SEEDS)
        found = collision_free_ik(space, targets, settings, rng, local,
                                  want=3 if space.held or not goals else 1,
                                  max_seeds=ROUND_SEEDS,
                                  known=goals)
        iters += found.iterations
        free_reached += found.free_reached
        if found.best_error < best_err:
            best_q, best_err = found.best_q, found.best_error
        goals.extend(found.goals)
        fresh.extend(found.goals)
        path = search.add_goals(fresh, budget)
        fresh = []
        if path is None:
            path = search.grow(budget, share)
        if path is not None:
            path = shortcut(space, path, rng)
            err = error_at(arm, path[-1], targets)
            return Plan("reached", path[-1], err, path, len(goals), iters, free_reached)
    if best_q.size == 0:
        best_q, best_err = start, error_at(arm, start, targets)
    return Plan("blocked", best_q, best_err, None, len(goals), iters, free_reached)


def explore(space: Space, start: np.ndarray, rng: np.random.Generator, budget: Budget,
            nodes: int) -> _Tree:
    """An RRT grown from the start toward seeded uniform samples, `nodes` of the budget at
    most: a sample of the part of the free space the arm can get to, every node joined to the
    start by checked edges (LaValle 1998)."""
    tree = _Tree(space.arm.n, [start])
    mine = Budget(min(nodes, budget.left), budget.deadline)
    allowed = mine.left
    while not mine.exhausted:
        sample = space.sample(rng)
        if sample is None:
            mine.spend()
            continue
        _extend(tree, sample, space, mine)
    budget.left -= allowed - max(0, mine.left)
    budget.cut_short = budget.cut_short or mine.cut_short
    return tree


def nearest_nodes(space: Space, tree: _Tree, targets: Sequence[Target],
                  keep: int = SEARCH_KEEP) -> list[int]:
    """The `keep` tree nodes nearest the targets (worst target error), SEARCH_APART apart."""
    scored = sorted(range(tree.count),
                    key=lambda i: (error_at(space.arm, tree.nodes[i], targets), i))
    chosen: list[int] = []
    for i in scored:
        if len(chosen) >= keep:
            break
        if all(float(np.linalg.norm(tree.nodes[i] - tree.nodes[j])) >= SEARCH_APART
               for j in chosen):
            chosen.append(i)
    return chosen


def nearest_free_poses(space: Space, targets: Sequence[Target], settings: SolverSettings,
                       rng: np.random.Generator, local: LocalSolve,
                       samples: int = SEARCH_SAMPLES,
                       keep: int = SEARCH_KEEP) -> tuple[list[tuple[float, np.ndarray]], int]:
    """A global search of the free space for the pose nearest a target no collision-free pose
    reaches: `samples` seeded uniform samples (on the manifold with holds) kept when at least
    the margin clear, the `keep` nearest to the target that lie SEARCH_APART apart refined at
    rest by the constraint solver; (error, pose) nearest first, and the iterations spent."""
    scored: list[tuple[float, np.ndarray]] = []
    for _ in range(samples):
        q = space.sample(rng)
        if q is None or clearance_at(space.geo, q) < space.margin:
            continue
        scored.append((error_at(space.arm, q, targets), q))
    scored.sort(key=lambda item: item[0])
    chosen: list[np.ndarray] = []
    for _, q in scored:
        if len(chosen) >= keep:
            break
        if all(float(np.linalg.norm(q - c)) >= SEARCH_APART for c in chosen):
            chosen.append(q)
    out, iters = [], 0
    for q in chosen:
        run = local(q, settings)
        iters += run.iterations
        if clearance_at(space.geo, run.q) >= space.margin - 1e-9 \
                and space.drift(run.q) <= settings.tolerance:
            out.append((run.error, run.q))
    out.sort(key=lambda item: item[0])
    return out, iters


def error_at(arm: Arm, q: np.ndarray, targets: Sequence[Target]) -> float:
    return float(np.max(target_errors(forward(arm, q), targets)))


class Drag(NamedTuple):
    """One pose per frame (frame 0 is the start), the clearance of each frame's motion against
    the obstacles where they are then, and each frame's worst target error."""

    q: np.ndarray
    clearance: np.ndarray
    error: np.ndarray


def drag(arm: Arm, q0: np.ndarray, frames: Sequence[Sequence[Target]],
         obstacles: tuple[Obstacle, ...], settings: SolverSettings, dt: float,
         make_filter: Callable[[Geometry, SolverSettings], StepFilter | None] | None = None,
         iterations_per_frame: int = 5) -> Drag:
    """Follow a sequence of targets, one set per frame of `dt` seconds, re-solving each frame
    from the last pose while the obstacles move at their velocities.

    Frame f runs from t_f to t_{f+1}; it is solved against the obstacles at t_{f+1}, so a pose
    that is safe now stays safe when the obstacle arrives (the dampers open a pair that the
    obstacle's motion pushed inside the margin). Holds stay where they were at q0.
    `make_filter(geometry, settings)` builds each frame's step filter (default: the mode of
    `settings.avoidance`)."""
    if make_filter is None:
        make_filter = filter_for
    q = np.asarray(q0, dtype=float)
    qs, clear, errs = [q], [], []
    pinned = None
    for f, targets in enumerate(frames):
        if pinned is None:
            pinned = resolve_holds(arm, q, targets)
        targets = tuple(t if t.position is not None else pinned[k]
                        for k, t in enumerate(targets))
        now = moved_all(obstacles, f * dt)
        nxt = moved_all(obstacles, (f + 1) * dt)
        geo_next = geometry(arm, nxt)
        seen = [clearance_at(geometry(arm, now), q), clearance_at(geo_next, q)]
        filt = make_filter(geo_next, settings)
        for _ in range(iterations_per_frame):  # ik_step, not iterate: dodge even at the target
            q_next = ik_step(arm, q, targets, settings, step_filter=filt)
            seen.append(clearance_at(geo_next, q_next))
            moved_by = float(np.max(np.abs(q_next - q)))
            q = q_next
            if moved_by < settings.rest_step:
                break
        qs.append(q)
        clear.append(min(seen))
        errs.append(error_at(arm, q, targets))
    return Drag(np.array(qs), np.array(clear), np.array(errs))
