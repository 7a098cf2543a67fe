"""A seeded generator of obstacle scenes for `armctl bench avoid`.

Classes (3–8 links, 1–4 circles, every scene collision-free at its start):
- open:       circles that the plain DLS path passes at >= 2 cm; only the margin matters.
- squeeze:    the plain DLS path cuts through a circle, yet the straight joint-space motion to a
              collision-free solution is free: the arm must bend around.
- trap:       a circle right in front of the target on the line from the start tip, or a notch of
              three circles around it opening away from the arm (`notch` in the name); a
              collision-free path to a collision-free solution exists (certified at generation:
              straight, or through one via pose).
- impossible: the target inside a circle, or beyond the arm's reach.
- tree:       a trunk with two branches; one branch tip is locked (hold), the other must reach
              a target that its own branch reaches by a certified collision-free motion.
- held:       7–8 links, two branches off link 1: one branch tip held, the other dragged among 3
              circles to a target that a certified collision-free motion reaches while the held
              tip stays home (the trunk turns too, the held branch compensating: a motion on
              the hold's manifold, checked densely between its waypoints).
- moving:     an open scene whose circles move toward the arm at 5–10 cm/s while the target is
              dragged there over 100 frames of 10 ms.
Each certificate is checked with the same conservative edge walk the planner uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armctl.kinematics.clearance import clearance_at, geometry, segment_clearance
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import iterate
from armctl.kinematics.model import BASE, Arm, Link
from armctl.kinematics.obstacles import Circle, Obstacle
from armctl.kinematics.planning import Budget, Space
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

CLASSES: tuple[str, ...] = ("open", "squeeze", "trap", "impossible", "tree", "held", "moving")
LIMIT = 2.6  # rad, every joint
RADIUS = 0.005  # m, every link's capsule radius
REACH = 0.40  # m, every arm's stretched length
MARGIN = 0.01  # m, the solver margin of every scene
FRAMES, FRAME_DT = 100, 0.01


@dataclass(frozen=True)
class Scene:
    name: str
    cls: str
    arm: Arm
    start: tuple[float, ...]
    targets: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...]


def serial_arm(rng: np.random.Generator, n: int) -> Arm:
    w = rng.uniform(0.6, 1.4, n)
    lengths = REACH * w / w.sum()
    return Arm.serial(lengths, [(-LIMIT, LIMIT)] * n, [RADIUS] * n)


def tree_arm(rng: np.random.Generator, n: int) -> Arm:
    """A trunk of 1–2 links and two branches sharing the rest (n >= 3 links)."""
    trunk = 1 if n < 5 else 2
    left = (n - trunk) // 2
    right = n - trunk - left
    w = rng.uniform(0.6, 1.4, n)
    lengths = w / (w[:trunk].sum() + max(w[trunk:trunk + left].sum(),
                                         w[trunk + left:].sum())) * REACH
    links = []
    for i in range(trunk):
        links.append(Link(f"trunk{i + 1}", float(lengths[i]), i - 1 if i else BASE,
                          -LIMIT, LIMIT, RADIUS))
    k = trunk
    for side, count in (("left", left), ("right", right)):
        for j in range(count):
            parent = trunk - 1 if j == 0 else len(links) - 1
            links.append(Link(f"{side}{j + 1}", float(lengths[k]), parent, -LIMIT, LIMIT,
                              RADIUS))
            k += 1
    return Arm(tuple(links))


def _free_pose(rng: np.random.Generator, arm: Arm, obstacles: tuple[Obstacle, ...],
               clearance: float, tries: int = 200) -> np.ndarray | None:
    geo = geometry(arm, obstacles)
    for _ in range(tries):
        q = rng.uniform(-LIMIT * 0.8, LIMIT * 0.8, arm.n)
        if clearance_at(geo, q) >= clearance:
            return q
    return None


def _line_free(arm: Arm, obstacles: tuple[Obstacle, ...], path: list[np.ndarray],
               clearance: float) -> bool:
    geo = geometry(arm, obstacles)
    return all(segment_clearance(geo, a, b, floor=clearance, resolution=2e-4,
                                 stop_below=clearance) >= clearance
               for a, b in zip(path[:-1], path[1:], strict=True))


def _plain_path(arm: Arm, start: np.ndarray, targets: tuple[Target, ...]) -> np.ndarray:
    run = iterate(arm, start, targets, SolverSettings(avoidance="none"), record_path=True)
    assert run.path is not None
    return run.path


def _clear_of_path(arm: Arm, path: np.ndarray, ob: Obstacle, gap: float) -> bool:
    geo = geometry(arm, (ob,), False)
    return all(clearance_at(geo, q) >= gap for q in path)


def _random_circle(rng: np.random.Generator) -> Circle:
    r = float(rng.uniform(0.015, 0.04))
    ang = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(0.08, REACH * 0.95)
    return Circle((float(dist * math.cos(ang)), float(dist * math.sin(ang))), r)


def _target_scene(rng: np.random.Generator, n: int):
    """A serial arm, a self-collision-free start and goal pose, the goal's tip as target."""
    arm = serial_arm(rng, n)
    start = _free_pose(rng, arm, (), 3 * MARGIN)
    goal = _free_pose(rng, arm, (), 3 * MARGIN)
    if start is None or goal is None:
        return None
    tip = forward(arm, goal).tips[-1]
    if math.hypot(*tip) < 0.08:
        return None
    return arm, start, goal, (Target(n - 1, (float(tip[0]), float(tip[1]))),)


def make_open(rng: np.random.Generator, n: int, k: int) -> tuple | None:
    base = _target_scene(rng, n)
    if base is None:
        return None
    arm, start, goal, targets = base
    plain = _plain_path(arm, start, targets)
    obs: list[Obstacle] = []
    for _ in range(50 * k):
        if len(obs) == k:
            break
        c = _random_circle(rng)
        if _clear_of_path(arm, plain, c, 0.02 + MARGIN):
            obs.append(c)
    if len(obs) < k:
        return None
    return arm, start, targets, tuple(obs)


def make_squeeze(rng: np.random.Generator, n: int, k: int) -> tuple | None:
    base = _target_scene(rng, n)
    if base is None:
        return None
    arm, start, goal, targets = base
    plain = _plain_path(arm, start, targets)
    tip = np.array(targets[0].position)
    obs: list[Obstacle] = []
    for _ in range(60 * k):
        if len(obs) == k:
            break
        if not obs:  # the first circle sits on a link of the plain path, mid-way
            q = plain[rng.integers(len(plain) // 4, max(len(plain) // 4 + 1, 3 * len(plain) // 4))]
            pose = forward(arm, q)
            i = int(rng.integers(0, n))
            p = pose.starts[i] + rng.uniform(0.3, 1.0) * (pose.tips[i] - pose.starts[i])
            c = Circle((float(p[0]), float(p[1])), float(rng.uniform(0.012, 0.03)))
        else:
            c = _random_circle(rng)
        if math.hypot(c.center[0] - tip[0], c.center[1] - tip[1]) < c.radius + 0.03:
            continue
        trial = (*obs, c)
        if _line_free(arm, trial, [start, goal], MARGIN + 1e-3):
            obs.append(c)
    if len(obs) < k:
        return None
    if _clear_of_path(arm, plain, obs[0], 0.0):  # the plain path must really collide
        return None
    return arm, start, targets, tuple(obs)


def make_trap(rng: np.random.Generator, n: int, k: int, notch: bool) -> tuple | None:
    base = _target_scene(rng, n)
    if base is None:
        return None
    arm, start, goal, targets = base
    tip0 = forward(arm, start).tips[-1]
    tip = np.array(targets[0].position)
    towards = tip0 - tip
    if np.linalg.norm(towards) < 0.08:
        return None
    towards /= np.linalg.norm(towards)
    r = float(rng.uniform(0.015, 0.03))
    gap = float(rng.uniform(0.025, 0.04))
    obs: list[Obstacle] = []
    if notch:  # three circles: in front of the target and at both sides, open away from start
        side = np.array([-towards[1], towards[0]])
        for c in (tip + towards * (r + gap), tip + side * (r + gap) + towards * 0.3 * r,
                  tip - side * (r + gap) + towards * 0.3 * r):
            obs.append(Circle((float(c[0]), float(c[1])), r))
    else:
        c = tip + towards * (r + gap)
        obs.append(Circle((float(c[0]), float(c[1])), r))
    for _ in range(30):
        if len(obs) >= k:
            break
        c = _random_circle(rng)
        if math.hypot(c.center[0] - tip[0], c.center[1] - tip[1]) > c.radius + 0.05:
            obs.append(c)
    obs_t = tuple(obs)
    geo = geometry(arm, obs_t)
    if clearance_at(geo, start) < MARGIN + 0.01 or clearance_at(geo, goal) < MARGIN + 2e-3:
        return None
    if _line_free(arm, obs_t, [start, goal], MARGIN + 1e-3):
        return arm, start, targets, obs_t
    for _ in range(30):  # a collision-free path through one via pose
        via = _free_pose(rng, arm, obs_t, MARGIN + 0.01, tries=20)
        if via is not None and _line_free(arm, obs_t, [start, via, goal], MARGIN + 1e-3):
            return arm, start, targets, obs_t
    return None


def make_impossible(rng: np.random.Generator, n: int, k: int) -> tuple | None:
    arm = serial_arm(rng, n)
    start = _free_pose(rng, arm, (), 3 * MARGIN)
    if start is None:
        return None
    obs: list[Obstacle] = []
    if rng.random() < 0.5:  # the target inside a circle
        c = _random_circle(rng)
        c = Circle(c.center, float(rng.uniform(0.03, 0.05)))
        inner = rng.uniform(0, c.radius * 0.6)
        ang = rng.uniform(-math.pi, math.pi)
        target = (c.center[0] + inner * math.cos(ang), c.center[1] + inner * math.sin(ang))
        obs.append(c)
    else:  # out of reach
        ang = rng.uniform(-math.pi, math.pi)
        dist = REACH + rng.uniform(0.02, 0.15)
        target = (dist * math.cos(ang), dist * math.sin(ang))
    for _ in range(40):
        if len(obs) >= k:
            break
        obs.append(_random_circle(rng))
    obs_t = tuple(obs)
    if clearance_at(geometry(arm, obs_t), start) < MARGIN + 0.01:
        return None
    return arm, start, (Target(n - 1, (float(target[0]), float(target[1]))),), obs_t


def make_tree(rng: np.random.Generator, n: int, k: int) -> tuple | None:
    n = max(n, 4)
    arm = tree_arm(rng, n)
    start = _free_pose(rng, arm, (), 3 * MARGIN)
    goal = _free_pose(rng, arm, (), 3 * MARGIN)
    if start is None or goal is None:
        return None
    left_tip = max(i for i, name in enumerate(arm.names) if name.startswith("left"))
    right_tip = arm.n - 1
    # the goal turns only the free branch, so its tip target is reachable with the other locked
    free = np.array([name.startswith("right") for name in arm.names])
    goal = np.where(free, goal, start)
    if clearance_at(geometry(arm, ()), goal) < 3 * MARGIN:  # the free hand crosses the other
        return None
    tip = forward(arm, goal).tips[right_tip]
    if np.linalg.norm(tip - forward(arm, start).tips[right_tip]) < 0.03:
        return None
    targets = (Target(right_tip, (float(tip[0]), float(tip[1]))), Target(left_tip, None))
    plain = _plain_path(arm, start, targets)
    obs: list[Obstacle] = []
    for _ in range(50 * k):
        if len(obs) == k:
            break
        c = _random_circle(rng)
        if _clear_of_path(arm, plain, c, MARGIN + 0.005 if obs else -1.0):
            clear = geometry(arm, (c,), False)
            if clearance_at(clear, start) > MARGIN + 0.01 and \
                    clearance_at(clear, goal) > MARGIN + 0.005:  # the goal pose stays free
                obs.append(c)
    if len(obs) < k or not _line_free(arm, tuple(obs), [start, goal], MARGIN + 1e-3):
        return None  # certified: the straight motion of the free branch to the goal is free
    return arm, start, targets, tuple(obs)


def held_arm(rng: np.random.Generator, n: int) -> Arm:
    """Link 1 a trunk; two branches off its tip: `held` (3 links) and `drag` (the rest)."""
    w = rng.uniform(0.7, 1.3, n)
    held_n = 3
    drag_n = n - 1 - held_n
    lengths = w / (w[0] + max(w[1:1 + held_n].sum(), w[1 + held_n:].sum())) * REACH
    links = [Link("trunk", float(lengths[0]), BASE, -LIMIT, LIMIT, RADIUS)]
    for side, count, first in (("held", held_n, 1), ("drag", drag_n, 1 + held_n)):
        for j in range(count):
            parent = 0 if j == 0 else len(links) - 1
            links.append(Link(f"{side}{j + 1}", float(lengths[first + j]), parent, -LIMIT,
                              LIMIT, RADIUS))
    return Arm(tuple(links))


def make_held(rng: np.random.Generator, n: int, k: int) -> tuple | None:
    """A held-tip tree among 3 circles, certified: the motion on the hold's manifold from the
    start to a goal pose (projected steps, every edge checked for clearance and drift) is
    collision-free with 1 mm to spare; the first circle sits on a link of the plain DLS path
    (so the plain motion would hit it), the second beside the target, the third anywhere."""
    n, k = int(rng.integers(7, 9)), 3
    arm = held_arm(rng, n)
    start = _free_pose(rng, arm, (), 3 * MARGIN)
    if start is None:
        return None
    held_tip = 3
    drag_tip = arm.n - 1
    home = forward(arm, start).tips[held_tip]
    holds = ((held_tip, (float(home[0]), float(home[1]))),)
    bare = Space(geometry(arm, ()), 3 * MARGIN, start, holds)
    goal = bare.project(np.clip(start + rng.uniform(-2.0, 2.0, arm.n), -LIMIT, LIMIT))
    if goal is None or clearance_at(bare.geo, goal) < 3 * MARGIN:
        return None
    tip = forward(arm, goal).tips[drag_tip]
    if np.linalg.norm(tip - forward(arm, start).tips[drag_tip]) < 0.05:
        return None
    targets = (Target(drag_tip, (float(tip[0]), float(tip[1]))), Target(held_tip, None))
    way = bare.connect(start, goal, Budget(2000))
    if way is None:
        return None
    way = [start, *way]
    plain = _plain_path(arm, start, targets)
    obs: list[Obstacle] = []
    for _ in range(60 * k):
        if len(obs) == k:
            break
        if not obs:
            q = plain[rng.integers(len(plain) // 4, max(len(plain) // 4 + 1, 3 * len(plain) // 4))]
            pose = forward(arm, q)
            i = int(rng.integers(4, arm.n))  # a link of the dragged branch
            p = pose.starts[i] + rng.uniform(0.3, 1.0) * (pose.tips[i] - pose.starts[i])
            c = Circle((float(p[0]), float(p[1])), float(rng.uniform(0.012, 0.03)))
        elif len(obs) == 1:  # one beside the target
            ang = rng.uniform(-math.pi, math.pi)
            r = float(rng.uniform(0.015, 0.03))
            d = r + rng.uniform(0.03, 0.06)
            c = Circle((float(tip[0] + d * math.cos(ang)), float(tip[1] + d * math.sin(ang))), r)
        else:
            c = _random_circle(rng)
        if math.hypot(c.center[0] - tip[0], c.center[1] - tip[1]) < c.radius + 0.03:
            continue
        if _line_free(arm, (*obs, c), way, MARGIN + 1e-3):
            obs.append(c)
    if len(obs) < k:
        return None
    return arm, start, targets, tuple(obs)


def make_moving(rng: np.random.Generator, n: int, k: int) -> tuple | None:
    scene = make_open(rng, n, k)
    if scene is None:
        return None
    arm, start, targets, obs = scene
    mid = forward(arm, start).tips.mean(axis=0)
    moving = []
    for c in obs:
        d = mid - np.array(c.center)
        d /= max(np.linalg.norm(d), 1e-9)
        v = d * rng.uniform(0.05, 0.10)
        # nothing can dodge a circle that runs over the base: keep its sweep 5 cm clear of it
        t = np.linspace(0.0, FRAMES * FRAME_DT, 50)
        sweep = np.array(c.center)[None, :] + t[:, None] * v[None, :]
        if np.min(np.linalg.norm(sweep - np.array(arm.base), axis=1)) < c.radius + 0.05:
            return None
        moving.append(Circle(c.center, c.radius, (float(v[0]), float(v[1]))))
    return arm, start, targets, tuple(moving)


def _make(cls: str, rng: np.random.Generator, n: int, k: int, notch: bool) -> tuple | None:
    if cls == "trap":
        return make_trap(rng, n, k, notch)
    makers = {"open": make_open, "squeeze": make_squeeze, "impossible": make_impossible,
              "tree": make_tree, "held": make_held, "moving": make_moving}
    return makers[cls](rng, n, k)


def generate(cls: str, count: int, seed: int = 0) -> list[Scene]:
    """`count` scenes of class `cls`, the same ones for the same seed."""
    rng = np.random.default_rng([seed, CLASSES.index(cls)])
    out: list[Scene] = []
    attempts = 0
    while len(out) < count and attempts < 200 * count:
        attempts += 1
        n = int(rng.integers(3, 9))
        k = int(rng.integers(1, 5))
        notch = cls == "trap" and len(out) % 2 == 1
        made = _make(cls, rng, n, k, notch)
        if made is None:
            continue
        arm, start, targets, obs = made
        tag = "-notch" if notch else ""
        out.append(Scene(f"{cls}{tag}-{len(out):03d}", cls, arm,
                         tuple(float(v) for v in start), targets, obs))
    return out
