"""Held-out scenes for issue 8's hard cases, generated and scored apart from `bench.scenes`.

Written from the issue's words, not from the bench's own generator, with its own seeds, so that
`armctl bench avoid` also reports the solver on inputs its tuning never saw:

- ``heldout-tree``: 7–8-link trees with two branches off link 1 (2–4 links held, the rest
  dragged; lengths 3.5–14 cm, limits ±1.4–3.0 rad, some asymmetric, link radii 3–9 mm, the base
  off the origin), one branch tip held where it starts, the other branch's tip dragged to a
  target among 3 circles. Each scene has a witness: a joint-space path that keeps the hold
  within 0.5 mm and every link at least the margin + 1 mm from everything, checked densely
  (`dense_check`), so a collision-free path that keeps the hold exists. Kinds, in turn:
  ``clear`` (plain DLS without avoidance reaches along a collision-free path, the circles a few
  millimetres off it: the witness is that path), ``onpath`` (a circle on a link of the plain DLS
  path: plain DLS collides, the witness detours), ``gap`` (two circles a few millimetres wider
  than a link apart, straddling the witness) and ``behind`` (a circle between the dragged tip
  and its target). The witness turns the trunk and the dragged branch linearly while the held
  branch compensates (Gauss–Newton on its own joints, continued step by step).
- ``heldout-impossible``: serial arms of 3–8 links and targets no collision-free pose reaches:
  ``inside`` a circle, ``beyond`` the arm's reach with circles around the way there, and
  ``wall`` (behind a row of overlapping circles across the way from the base).

Scoring (`score`) runs the public `solve(problem, path=True)` and checks its path as a robot
would follow it: straight joint-space lines between waypoints, sampled so that no point of the
arm moves more than 0.25 mm between samples; collisions and the held tip's drift are measured
there. An impossible scene's answer is compared with the best collision-free pose an
independent search finds (`reference_best`): uniform samples over the limits, a graph of the
collision-free ones (k nearest, straight edges checked) explored from the start, and the
nearest explored nodes refined by a derivative-free pattern search whose every move is a checked
edge, so its pose is reachable from the start by construction.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from armctl.kinematics.clearance import clearance_at, geometry, segment_clearance
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import ik_step, iterate
from armctl.kinematics.jacobian import tip_jacobian
from armctl.kinematics.jit import njit
from armctl.kinematics.model import BASE, Arm, Link
from armctl.kinematics.numeric import pair_gap, pose
from armctl.kinematics.obstacles import Circle, Obstacle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import Problem, solve
from armctl.kinematics.targets import Target

CLASSES: tuple[str, ...] = ("heldout-tree", "heldout-impossible")
TREE_KINDS: tuple[str, ...] = ("clear", "onpath", "gap", "behind")
IMPOSSIBLE_KINDS: tuple[str, ...] = ("inside", "beyond", "wall")
MARGIN = 2e-3  # m: the issue measured with margin 2 mm
SAMPLE_MOVE = 2.5e-4  # m: the most any point of the arm moves between two checked samples
WITNESS_DRIFT = 5e-4  # m: a witness keeps the held tip this close (half the 1 mm allowed)
WITNESS_GAP = 1e-3  # m: a witness keeps this much more than the margin
WITNESS_STEP = 0.02  # rad: the witness's joint step (max-norm) between waypoints
REACH_TOL = 1e-3  # m: reached = status reached, tip within 1 mm, no collision, hold kept
HOLD_TOL = 1e-3  # m: the held tip's allowed drift along the path
BEST_TOL = 5e-3  # m: an impossible answer within this of the reference's best pose
MAX_MISSES = 20_000  # draws for one scene ("gap" took 3,681 for seed 6's third tree scene)
REF_SAMPLES = 3000  # the reference's uniform samples
REF_NEIGHBOURS = 10  # graph edges per sample (k nearest)
REF_REFINE = 12  # explored nodes nearest the target refined by pattern search
_STREAM = 80477  # this module's seed stream, apart from bench.scenes'


@dataclass(frozen=True)
class Scene:
    """One held-out scene; `kind` says which hard case it is."""

    name: str
    cls: str
    kind: str
    arm: Arm
    start: tuple[float, ...]
    targets: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...]


def settings() -> SolverSettings:
    return SolverSettings(avoidance="constraint", margin=MARGIN)


# --- generation -----------------------------------------------------------------------------


def _limits(rng: np.random.Generator, wide: tuple[float, float]) -> tuple[float, float]:
    """Symmetric limits mostly; one joint in four asymmetric (a bracket on one side)."""
    hi = float(rng.uniform(*wide))
    lo = -hi if rng.random() < 0.75 else -float(rng.uniform(wide[0] * 0.6, hi))
    return (lo, hi) if rng.random() < 0.5 else (-hi, -lo)


def tree_arm(rng: np.random.Generator) -> tuple[Arm, int, int]:
    """A 7–8-link tree: link 1 a trunk, two branches off its tip, one (2–4 links) to hold and
    one (3–5 links) to drag, listed in either order. (arm, held tip, dragged tip)."""
    n = int(rng.integers(7, 9))
    held_n = int(rng.integers(2, min(4, n - 4) + 1))
    drag_n = n - 1 - held_n
    radius = float(rng.uniform(0.003, 0.009))
    base = tuple(float(v) for v in rng.uniform(-0.05, 0.05, 2))
    links = [Link("trunk", float(rng.uniform(0.06, 0.14)), BASE, *_limits(rng, (2.0, 3.0)),
                  radius)]
    order = [("hold", held_n), ("drag", drag_n)]
    if rng.random() < 0.5:
        order.reverse()
    tips = {}
    for side, count in order:
        for j in range(count):
            parent = 0 if j == 0 else len(links) - 1
            links.append(Link(f"{side}{j + 1}", float(rng.uniform(0.035, 0.09)), parent,
                              *_limits(rng, (1.4, 2.8)), radius))
        tips[side] = len(links) - 1
    return Arm(tuple(links), base), tips["hold"], tips["drag"]


def serial_arm(rng: np.random.Generator) -> Arm:
    n = int(rng.integers(3, 9))
    lengths = rng.uniform(0.04, 0.12, n)
    limits = [_limits(rng, (1.6, 2.9)) for _ in range(n)]
    radius = float(rng.uniform(0.003, 0.009))
    base = tuple(float(v) for v in rng.uniform(-0.05, 0.05, 2))
    return Arm.serial(lengths, limits, [radius] * n, base)


def _random_pose(rng: np.random.Generator, arm: Arm, obstacles: tuple[Obstacle, ...],
                 clear: float, tries: int = 100) -> np.ndarray | None:
    geo = geometry(arm, obstacles)
    for _ in range(tries):
        q = rng.uniform(arm.lower * 0.85, arm.upper * 0.85)
        if clearance_at(geo, q) >= clear:
            return q
    return None


def _hold_branch(arm: Arm, q: np.ndarray, held: int, home: np.ndarray) -> np.ndarray | None:
    """q with only the held branch's joints changed (Gauss–Newton, min-norm, limits clipped)
    so the held tip is back home; None when it does not get within 1 µm in 20 steps."""
    cols = np.array([j for j in arm.chain(held) if j != 0])
    q = q.copy()
    for _ in range(20):
        pose = forward(arm, q)
        e = home - pose.tips[held]
        if float(np.hypot(*e)) < 1e-6:
            return q
        jac = tip_jacobian(arm, pose, held)[:, cols]
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-12 * np.eye(2), e)
        q[cols] = np.clip(q[cols] + step, arm.lower[cols], arm.upper[cols])
    return None


def _witness(arm: Arm, start: np.ndarray, goal: np.ndarray, held: int) -> np.ndarray | None:
    """start -> goal: every joint but the held branch's moves linearly, the held branch keeps
    its tip home, in WITNESS_STEP steps; None when the held branch cannot follow."""
    home = forward(arm, start).tips[held]
    steps = max(1, math.ceil(float(np.max(np.abs(goal - start))) / WITNESS_STEP))
    hold_cols = np.array([j for j in arm.chain(held) if j != 0])
    path, q = [start], start.copy()
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        nxt = start + s * (goal - start)
        nxt[hold_cols] = q[hold_cols]  # continue from where the held branch is
        q = _hold_branch(arm, nxt, held, home)
        if q is None or float(np.max(np.abs(q - path[-1]))) > 3 * WITNESS_STEP:
            return None
        path.append(q)
    return np.array(path)


def dense_check(arm: Arm, obstacles: tuple[Obstacle, ...], path: np.ndarray,
                held: int | None = None, home: np.ndarray | None = None) -> tuple[float, float]:
    """(least clearance, largest held-tip drift) along the path as a robot follows it: every
    straight segment sampled so that no point of the arm moves more than SAMPLE_MOVE between
    samples (a point moves at most reach × Σ|Δq| along a straight joint motion), each sample
    checked against every pair (obstacles and the arm's own links)."""
    geo = geometry(arm, tuple(obstacles))
    path = np.ascontiguousarray(np.atleast_2d(np.asarray(path, dtype=float)))
    h = -1 if held is None or home is None else int(held)
    hx, hy = (0.0, 0.0) if h < 0 else (float(home[0]), float(home[1]))
    clear, drift = _dense(arm.parents, arm.lengths, arm.base_xy, arm.radii, path, arm.reach,
                          SAMPLE_MOVE, geo.kinds, geo.shapes, geo.pair_link, geo.pair_other,
                          geo.pair_obstacle, geo.pair_end, h, hx, hy)
    return float(clear), float(drift)


@njit
def _dense(parents, lengths, base, radii, path, reach, move, kinds, shapes, pair_link,
           pair_other, pair_obstacle, pair_end, held, hx, hy):
    """`dense_check`'s sampling, on the package's FK and pair gaps (numeric)."""
    n = path.shape[1]
    q = np.empty(n)
    worst = np.inf
    drift = 0.0
    for w in range(path.shape[0]):
        m = 1
        if w > 0:
            total = 0.0
            for j in range(n):
                total += abs(path[w, j] - path[w - 1, j])
            m = max(1, int(math.ceil(reach * total / move)))
        for k in range(1 if w > 0 else 0, m + 1):
            s = k / m
            for j in range(n):
                q[j] = path[w, j] if w == 0 else path[w - 1, j] + s * (path[w, j] - path[w - 1, j])
            starts, tips = pose(parents, lengths, base, q)
            for p in range(pair_link.shape[0]):
                g = pair_gap(p, starts, tips, radii, kinds, shapes, pair_link, pair_other,
                             pair_obstacle, pair_end)[0]
                worst = min(worst, g)
            if held >= 0:
                drift = max(drift, math.hypot(tips[held, 0] - hx, tips[held, 1] - hy))
            if w == 0:
                break
    return worst, drift


def _walk_clear(arm: Arm, obstacles: tuple[Obstacle, ...], path: np.ndarray,
                floor: float, self_collision: bool = True) -> bool:
    """Every straight segment of the path keeps clearance >= floor (the conservative walk of
    `segment_clearance`, 0.2 mm resolution below the floor): the generator's quick check."""
    geo = geometry(arm, tuple(obstacles), self_collision)
    if clearance_at(geo, path[0]) < floor:
        return False
    return all(segment_clearance(geo, a, b, floor=floor, stop_below=floor) >= floor
               for a, b in zip(path[:-1], path[1:], strict=True))


def _plain(arm: Arm, start: np.ndarray, targets: tuple[Target, ...]):
    return iterate(arm, start, targets, SolverSettings(avoidance="none", margin=MARGIN),
                   record_path=True)


def _circle_on_link(rng: np.random.Generator, arm: Arm, q: np.ndarray, links: list[int],
                    radius: tuple[float, float]) -> Circle:
    pose = forward(arm, q)
    i = int(rng.choice(links))
    p = pose.starts[i] + rng.uniform(0.3, 1.0) * (pose.tips[i] - pose.starts[i])
    return Circle((float(p[0]), float(p[1])), float(rng.uniform(*radius)))


def _near_circle(rng: np.random.Generator, arm: Arm, path: np.ndarray, links: list[int]) -> Circle:
    """A circle 0.5–4 cm beside a link somewhere along the path."""
    pose = forward(arm, path[int(rng.integers(len(path)))])
    i = int(rng.choice(links))
    p = pose.starts[i] + rng.uniform(0.0, 1.0) * (pose.tips[i] - pose.starts[i])
    r = float(rng.uniform(0.01, 0.03))
    ang = rng.uniform(-math.pi, math.pi)
    d = arm.radii[i] + r + rng.uniform(0.005, 0.04)
    return Circle((float(p[0] + d * math.cos(ang)), float(p[1] + d * math.sin(ang))), r)


def make_tree(rng: np.random.Generator, kind: str) -> tuple | None:
    arm, held, drag = tree_arm(rng)
    start = _random_pose(rng, arm, (), MARGIN + 0.01)
    if start is None:
        return None
    home = forward(arm, start).tips[held]
    drag_links = [int(j) for j in arm.chain(drag) if j != 0]
    goal = start.copy()
    goal[0] = np.clip(start[0] + rng.uniform(-1.6, 1.6), arm.lower[0], arm.upper[0])
    goal[drag_links] = rng.uniform(arm.lower[drag_links] * 0.85, arm.upper[drag_links] * 0.85)
    tip = forward(arm, goal).tips[drag]  # the held branch's joints do not move the dragged tip
    if float(np.hypot(*(tip - forward(arm, start).tips[drag]))) < 0.06:
        return None
    if _hold_branch(arm, goal, held, home) is None:  # the held branch cannot hold it there
        return None
    witness = _witness(arm, start, goal, held)
    if witness is None:
        return None
    targets = (Target(drag, (float(tip[0]), float(tip[1]))), Target(held, None))
    plain = _plain(arm, start, targets)
    if kind == "clear":  # the plain path is the witness: DLS alone reaches without a collision
        if plain.status != "reached":
            return None
        witness = plain.path
    if not _walk_clear(arm, (), witness, MARGIN + WITNESS_GAP + 0.005) \
            or dense_check(arm, (), witness, held, home)[1] > WITNESS_DRIFT:
        return None
    obs: list[Obstacle] = []
    tries = 0
    while len(obs) < 3 and tries < 60:
        tries += 1
        first = not obs
        if first and kind == "onpath":
            k = int(rng.integers(len(plain.path) // 4, max(len(plain.path) // 4 + 1,
                                                              3 * len(plain.path) // 4)))
            c = _circle_on_link(rng, arm, plain.path[k], drag_links, (0.012, 0.03))
        elif first and kind == "behind":
            tip0 = forward(arm, start).tips[drag]
            p = tip0 + rng.uniform(0.55, 0.85) * (tip - tip0)
            r = float(rng.uniform(0.015, 0.045))
            c = Circle((float(p[0]), float(p[1])), r)
        elif len(obs) < 2 and kind == "gap":
            pair = _gap_pair(rng, arm, witness, drag_links)
            if pair is None:
                continue
            if _fits(arm, start, tip, drag, witness, (*obs, *pair)):
                obs.extend(pair)
            continue
        else:
            c = _near_circle(rng, arm, witness if rng.random() < 0.6 else plain.path, drag_links)
        if _fits(arm, start, tip, drag, witness, (*obs, c)):
            obs.append(c)
    if len(obs) < 3:
        return None
    obs_t = tuple(obs[:3])
    if kind == "onpath" and _walk_clear(arm, obs_t, plain.path, 0.0, False):
        return None  # the plain path must really collide
    return arm, start, targets, obs_t


def _gap_pair(rng: np.random.Generator, arm: Arm, witness: np.ndarray,
              links: list[int]) -> tuple[Circle, Circle] | None:
    """Two circles either side of a dragged link mid-way along the witness, the gap between
    them 3–8 mm wider than the link with its margins."""
    q = witness[int(rng.integers(len(witness) // 4, max(len(witness) // 4 + 1,
                                                         3 * len(witness) // 4)))]
    pose = forward(arm, q)
    i = int(rng.choice(links))
    a, b = pose.starts[i], pose.tips[i]
    p = a + rng.uniform(0.3, 0.9) * (b - a)
    u = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-u[1], u[0]])
    out = []
    for sign in (1.0, -1.0):
        r = float(rng.uniform(0.012, 0.025))
        s = arm.radii[i] + MARGIN + WITNESS_GAP + rng.uniform(0.0005, 0.003)
        c = p + sign * normal * (r + s)
        out.append(Circle((float(c[0]), float(c[1])), r))
    return out[0], out[1]


def _fits(arm: Arm, start: np.ndarray, tip: np.ndarray, drag: int, witness: np.ndarray,
          obs: tuple[Obstacle, ...]) -> bool:
    """The circles leave the target, the start and the whole witness clear."""
    geo = geometry(arm, obs, False)
    for c in obs:
        assert isinstance(c, Circle)
        if math.hypot(c.center[0] - tip[0], c.center[1] - tip[1]) < \
                c.radius + arm.radii[drag] + MARGIN + 0.004:
            return False
        if math.hypot(c.center[0] - arm.base[0], c.center[1] - arm.base[1]) < c.radius + 0.02:
            return False
    if clearance_at(geo, start) < MARGIN + 0.003:
        return False
    return _walk_clear(arm, obs, witness, MARGIN + WITNESS_GAP, False)


def make_impossible(rng: np.random.Generator, kind: str) -> tuple | None:
    arm = serial_arm(rng)
    base = np.array(arm.base)
    reach = arm.reach
    ang = rng.uniform(-math.pi, math.pi)
    toward = np.array([math.cos(ang), math.sin(ang)])
    side = np.array([-toward[1], toward[0]])
    obs: list[Obstacle] = []
    if kind == "inside":
        r = float(rng.uniform(0.02, 0.045))
        c = base + toward * rng.uniform(0.35, 0.9) * reach
        target = c + rng.uniform(0.0, 0.7 * r) * np.array(
            [math.cos(rng.uniform(-math.pi, math.pi)), math.sin(rng.uniform(-math.pi, math.pi))])
        obs.append(Circle((float(c[0]), float(c[1])), r))
        for _ in range(2):  # two more around the target
            p = target + rng.uniform(0.05, 0.12) * _unit(rng)
            obs.append(Circle((float(p[0]), float(p[1])), float(rng.uniform(0.01, 0.03))))
    elif kind == "beyond":
        target = base + toward * (reach + rng.uniform(0.01, 0.12))
        for _ in range(3):  # around the way there, near the reach circle
            a = ang + rng.uniform(-0.6, 0.6)
            p = base + np.array([math.cos(a), math.sin(a)]) * rng.uniform(0.55, 1.0) * reach
            obs.append(Circle((float(p[0]), float(p[1])), float(rng.uniform(0.012, 0.03))))
    else:  # wall: a row of overlapping circles across the way, the target behind it
        dist = rng.uniform(0.55, 0.9) * reach
        target = base + toward * dist
        r = float(rng.uniform(0.012, 0.02))
        count = int(rng.integers(5, 8))
        mid = base + toward * (dist - rng.uniform(0.03, 0.05) - r)
        for k in range(count):
            p = mid + side * (k - (count - 1) / 2) * 1.6 * r
            obs.append(Circle((float(p[0]), float(p[1])), r))
    obs_t = tuple(obs)
    if any(math.hypot(c.center[0] - base[0], c.center[1] - base[1]) < c.radius + 0.03
           for c in obs_t if isinstance(c, Circle)):
        return None
    start = _random_pose(rng, arm, obs_t, MARGIN + 0.005)
    if start is None:
        return None
    return arm, start, (Target(arm.n - 1, (float(target[0]), float(target[1]))),), obs_t


def _unit(rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(-math.pi, math.pi)
    return np.array([math.cos(a), math.sin(a)])


def generate(cls: str, count: int, seed: int = 0) -> list[Scene]:
    """`count` scenes of `cls`, the kinds in turn; the same ones for the same seed. A kind is
    drawn for until it is made (at most `MAX_MISSES` draws in a row): a budget for all the
    scenes together ran out on the rarest kind and returned fewer than asked."""
    rng = np.random.default_rng([_STREAM, seed, CLASSES.index(cls)])
    kinds = TREE_KINDS if cls == "heldout-tree" else IMPOSSIBLE_KINDS
    make = make_tree if cls == "heldout-tree" else make_impossible
    out: list[Scene] = []
    misses = 0
    while len(out) < count and misses < MAX_MISSES:
        kind = kinds[len(out) % len(kinds)]
        made = make(rng, kind)
        if made is None:
            misses += 1
            continue
        misses = 0
        arm, start, targets, obs = made
        out.append(Scene(f"{cls}-{kind}-{len(out):03d}", cls, kind, arm,
                         tuple(float(v) for v in start), targets, obs))
    return out


# --- the reference search for impossible scenes ---------------------------------------------


def _error(arm: Arm, q: np.ndarray, link: int, goal: np.ndarray) -> float:
    return float(np.hypot(*(forward(arm, q).tips[link] - goal)))


def reference_best(scene: Scene, seed: int = 0, samples: int = REF_SAMPLES) -> tuple[float,
                                                                                     np.ndarray]:
    """The least target error of a collision-free pose the arm can get to from its start, by a
    search that shares nothing with the solver's but FK and the clearance functions:
    `samples` uniform poses over the limits, the collision-free ones (clearance >= margin) joined
    to their REF_NEIGHBOURS nearest by straight edges, explored from the start (an edge counts
    when its whole straight motion keeps the margin, `segment_clearance`); the REF_REFINE
    explored nodes nearest the target (0.3 rad apart) refined by pattern search (the joint axes
    and random directions, steps halved from 0.2 to 1e-4 rad), each move a checked edge.
    (error, pose)."""
    arm = scene.arm
    geo = geometry(arm, scene.obstacles)
    rng = np.random.default_rng([_STREAM, seed, 99])
    link = scene.targets[0].link
    goal = np.asarray(scene.targets[0].position, dtype=float)
    start = np.asarray(scene.start, dtype=float)

    def edge(a: np.ndarray, b: np.ndarray) -> bool:
        return segment_clearance(geo, a, b, floor=MARGIN, stop_below=MARGIN - 1e-12) \
            >= MARGIN - 1e-12

    qs = rng.uniform(arm.lower, arm.upper, (samples, arm.n))
    qs = np.vstack([start, [q for q in qs if clearance_at(geo, q) >= MARGIN]])
    errs = np.array([_error(arm, q, link, goal) for q in qs])
    # explore the start's component, nearest-to-target first (best-first over the k-NN graph)
    seen = np.zeros(len(qs), dtype=bool)
    seen[0] = True
    heap = [(errs[0], 0)]
    reached = []
    while heap:
        _, i = heapq.heappop(heap)
        reached.append(i)
        d = np.sum((qs - qs[i]) ** 2, axis=1)
        for j in np.argsort(d)[1:REF_NEIGHBOURS + 1]:
            if not seen[j] and edge(qs[i], qs[j]):
                seen[j] = True
                heapq.heappush(heap, (errs[j], int(j)))
    order = sorted(reached, key=lambda i: errs[i])
    chosen: list[int] = []
    for i in order:
        if len(chosen) >= REF_REFINE:
            break
        if all(np.linalg.norm(qs[i] - qs[j]) >= 0.3 for j in chosen):
            chosen.append(i)
    best = (float(errs[0]), start)
    for i in chosen:
        q, e, step = qs[i].copy(), float(errs[i]), 0.2
        while step > 1e-4:
            dirs = np.vstack([np.eye(arm.n), rng.normal(size=(arm.n, arm.n))])
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            moved = False
            for d in np.vstack([dirs, -dirs]):
                trial = np.clip(q + step * d, arm.lower, arm.upper)
                te = _error(arm, trial, link, goal)
                if te < e - 1e-9 and clearance_at(geo, trial) >= MARGIN and edge(q, trial):
                    q, e, moved = trial, te, True
            if not moved:
                step /= 2
        if e < best[0]:
            best = (e, q)
    return best


def _at_rest(scene: Scene, q: np.ndarray) -> bool:
    """50 more control steps (`ik_step` under the constraint filter) move the tip < 1 mm."""
    from armctl.kinematics.avoidance import make_step_filter

    s = settings()
    filt = make_step_filter(scene.arm, scene.obstacles, s)
    q1 = q
    for _ in range(50):
        q1 = ik_step(scene.arm, q1, scene.targets, s, step_filter=filt)
    moved = forward(scene.arm, q1).tips[-1] - forward(scene.arm, q).tips[-1]
    return bool(np.hypot(*moved) < 1e-3)


# --- scoring --------------------------------------------------------------------------------


def score(scene: Scene, mode: str = "constraint") -> dict:
    """One scene through the public `solve(problem, path=True)`, checked as a robot follows the
    path (`dense_check`)."""
    s = SolverSettings(avoidance=mode, margin=MARGIN)
    problem = Problem(scene.arm, scene.start, scene.targets, s, scene.obstacles, scene.name)
    t0 = time.perf_counter()
    result = solve(problem, path=True)
    ms = (time.perf_counter() - t0) * 1e3
    path = result.path if result.path is not None else np.array([result.q])
    held = next((t.link for t in scene.targets if t.position is None), None)
    home = None if held is None else forward(scene.arm, np.asarray(scene.start)).tips[held]
    clear, drift = dense_check(scene.arm, scene.obstacles, path, held, home)
    row = {"name": scene.name, "kind": scene.kind, "status": result.status,
           "error": float(result.error), "collided": bool(clear < 0.0),
           "min_clearance": clear, "margin_kept": bool(clear >= MARGIN - SAMPLE_MOVE),
           "iterations": int(result.iterations), "time_ms": ms,
           "planned": len(path) != result.iterations + 1}
    if scene.cls == "heldout-tree":
        row["drift"] = drift
        row["reached"] = bool(result.status == "reached" and result.error <= REACH_TOL
                              and not row["collided"] and drift <= HOLD_TOL)
        return row
    reached = result.status == "reached" and result.error <= REACH_TOL and not row["collided"]
    best, _ = reference_best(scene)
    best = min(best, result.error) if reached else best  # a wall the arm got round
    row["reached"] = reached
    row["best_error"] = best
    row["status_ok"] = result.status in ("blocked", "unreachable") or reached
    row["error_ok"] = bool(result.error <= best + BEST_TOL)
    row["at_rest"] = _at_rest(scene, result.q)
    return row
