"""Clearance: distances between link capsules and obstacles, and between the arm's own links.

A link is a capsule: the segment ``starts[i] -> tips[i]`` swept by a disc of ``arm.radii[i]``.
The clearance of a pair is the gap between the two shapes (negative when they overlap). Pairs are
every (link, obstacle) and every pair of links that share no joint (self-collision; a link never
touches its parent or its siblings anywhere but at the shared joint, so those pairs are skipped).

The avoidance filters need, for each pair, the distance and its gradient in joint space:
``∂d/∂q_j = n · (ẑ × (p − p_j))`` for each joint j moving the link, with n the unit normal pointing
from the obstacle to the link's closest point p (Maciejewski & Klein 1985, the obstacle Jacobian
J_o of their "critical point"; Faverjon & Tournassoud 1987 use the same rows for their dampers).
A half-plane gives two pairs per link (start and tip) so a link lying along a desk is constrained
at both ends. The hot loops are numba kernels: the control loop and the planner call them
thousands of times per solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from armctl.kinematics.jit import njit
from armctl.kinematics.model import BASE, Arm
from armctl.kinematics.numeric import (
    CIRCLE,
    HALF_PLANE,
    SEGMENT,
    closest_on_segment,
    forward,
    pair_gap,
    pair_gradient,
    pose,
    self_gap_bound,
)
from armctl.kinematics.obstacles import Circle, HalfPlane, Obstacle, Segment, moved

__all__ = ["CIRCLE", "HALF_PLANE", "SEGMENT", "Geometry", "PairDistances", "clearance_at",
           "closest_on_segment", "geometry", "min_clearance", "pair_distances",
           "pair_distances_and_gradients", "path_clearance", "point_clearance",
           "segment_clearance"]


@dataclass(frozen=True, eq=False)
class Geometry:
    """An arm and its obstacles packed into arrays for the kernels (built once per scene).

    ``pair_link[k]``/``pair_other[k]``: the link of pair k and the other link (self pairs) or -1;
    ``pair_obstacle[k]``: the obstacle index or -1; ``pair_end[k]``: for half-planes 0 = start,
    1 = tip of the link; -1 = the closest point."""

    arm: Arm
    obstacles: tuple[Obstacle, ...]
    kinds: np.ndarray
    shapes: np.ndarray  # (m, 5): circle c, r | half-plane p, n | segment a, b, r
    pair_link: np.ndarray
    pair_other: np.ndarray
    pair_obstacle: np.ndarray
    pair_end: np.ndarray
    reach_from: np.ndarray  # per joint: the farthest any point it moves can be from it (m)
    # per pair: for a self pair the deepest link on both links' chains (-1: none), whose joint
    # and ancestors move the two links together; -1 for an obstacle pair
    pair_lca: np.ndarray

    @property
    def pairs(self) -> int:
        return len(self.pair_link)

    @property
    def self_pairs(self) -> np.ndarray:
        return self.pair_other >= 0


class PairDistances(NamedTuple):
    """Per pair k: the clearance, the closest point on the link (or on the first link of a self
    pair), the unit normal pointing away from the other shape, and ∂d/∂q (pairs × n)."""

    distance: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    gradient: np.ndarray


def pack_obstacles(obstacles: tuple[Obstacle, ...]) -> tuple[np.ndarray, np.ndarray]:
    kinds = np.empty(len(obstacles), dtype=np.int64)
    shapes = np.zeros((len(obstacles), 5))
    for k, ob in enumerate(obstacles):
        if isinstance(ob, Circle):
            kinds[k] = CIRCLE
            shapes[k, :3] = (ob.center[0], ob.center[1], ob.radius)
        elif isinstance(ob, HalfPlane):
            kinds[k] = HALF_PLANE
            norm = math.hypot(*ob.normal) or 1.0
            shapes[k, :4] = (ob.point[0], ob.point[1], ob.normal[0] / norm, ob.normal[1] / norm)
        elif isinstance(ob, Segment):
            kinds[k] = SEGMENT
            shapes[k] = (ob.start[0], ob.start[1], ob.end[0], ob.end[1], ob.radius)
        else:  # pragma: no cover - the parser only makes the three shapes
            raise TypeError(f"unknown obstacle {ob!r}")
    return kinds, shapes


def self_collision_pairs(arm: Arm) -> list[tuple[int, int]]:
    """Pairs of links that share no joint: not parent and child, not siblings (nor two roots)."""
    i, j = _self_pairs(arm)
    return list(zip(i.tolist(), j.tolist(), strict=True))


def _self_pairs(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """`self_collision_pairs` as two index arrays (i < j), built without a Python loop."""
    i, j = np.triu_indices(arm.n, 1)
    p = arm.parents
    keep = (p[j] != i) & (p[i] != j) & (p[i] != p[j])
    return i[keep], j[keep]


def _reach_from(arm: Arm) -> np.ndarray:
    """For each joint j, the longest chain of lengths from joint j to a tip it moves."""
    longest = arm.lengths.copy()
    for i in range(arm.n - 1, -1, -1):
        parent = arm.links[i].parent
        if parent != BASE:
            longest[parent] = max(longest[parent], arm.lengths[parent] + longest[i])
    return longest


@lru_cache(maxsize=256)
def geometry(arm: Arm, obstacles: tuple[Obstacle, ...], self_collision: bool = True) -> Geometry:
    """The packed scene; cached, so building a step filter per control cycle costs nothing."""
    kinds, shapes = pack_obstacles(tuple(obstacles))
    # per link, one pair per obstacle (two for a half-plane: the link's start and tip)
    ends = [(k, e) for k in range(len(obstacles))
            for e in ((0, 1) if kinds[k] == HALF_PLANE else (-1,))]
    links = np.repeat(np.arange(arm.n, dtype=np.int64), len(ends))
    obst = np.tile(np.array([k for k, _ in ends], dtype=np.int64), arm.n)
    end = np.tile(np.array([e for _, e in ends], dtype=np.int64), arm.n)
    other = np.full(len(links), -1, dtype=np.int64)
    if self_collision:
        si, sj = _self_pairs(arm)
        links = np.concatenate([links, si])
        other = np.concatenate([other, sj])
        obst = np.concatenate([obst, np.full(len(si), -1, dtype=np.int64)])
        end = np.concatenate([end, np.full(len(si), -1, dtype=np.int64)])
    lca = _pair_lcas(arm.parents, links, other)
    return Geometry(arm, tuple(obstacles), kinds, shapes, links, other, obst, end,
                    _reach_from(arm), lca)


_closest_on_segment = closest_on_segment  # the name callers used before numeric.py


# ---------------------------------------------------------------------------------------------
# kernels (on the primitives of `numeric`: its FK, pair gaps and gradient rows)


@njit
def _distances(parents, lengths, base, radii, q, kinds, shapes, pair_link, pair_other,
               pair_obstacle, pair_end, out):
    starts, tips = pose(parents, lengths, base, q)
    for k in range(len(pair_link)):
        out[k] = pair_gap(k, starts, tips, radii, kinds, shapes, pair_link, pair_other,
                          pair_obstacle, pair_end)[0]


@njit
def _distances_and_gradients(parents, lengths, base, radii, q, kinds, shapes, pair_link,
                             pair_other, pair_obstacle, pair_end, dist, point, normal, grad):
    starts, tips = pose(parents, lengths, base, q)
    for k in range(len(pair_link)):
        gap, px, py, nx, ny = pair_gap(k, starts, tips, radii, kinds, shapes, pair_link,
                                       pair_other, pair_obstacle, pair_end)
        dist[k] = gap
        point[k, 0] = px
        point[k, 1] = py
        normal[k, 0] = nx
        normal[k, 1] = ny
        pair_gradient(k, gap, px, py, nx, ny, parents, starts, radii, pair_link, pair_other,
                      grad[k])


@njit
def _min_split(parents, lengths, base, radii, q, kinds, shapes, pair_link, pair_other,
               pair_obstacle, pair_end):
    """(min obstacle clearance, min self clearance) at q."""
    starts, tips = pose(parents, lengths, base, q)
    best_obs = np.inf
    best_self = np.inf
    for k in range(len(pair_link)):
        if pair_other[k] >= 0 and self_gap_bound(k, starts, tips, radii, pair_link,
                                                 pair_other) >= best_self:
            continue  # cannot be the closest self pair
        g = pair_gap(k, starts, tips, radii, kinds, shapes, pair_link, pair_other,
                     pair_obstacle, pair_end)[0]
        if pair_other[k] >= 0:
            best_self = min(best_self, g)
        else:
            best_obs = min(best_obs, g)
    return best_obs, best_self


@njit
def _pair_lcas(parents, pair_link, pair_other):
    """For each self pair the deepest common link of the two chains (-1 when they meet only
    at the base); -1 for obstacle pairs."""
    n = parents.shape[0]
    depth = np.empty(n, dtype=np.int64)
    for k in range(n):
        depth[k] = depth[parents[k]] + 1 if parents[k] >= 0 else 0
    out = np.full(pair_link.shape[0], -1, dtype=np.int64)
    for k in range(pair_link.shape[0]):
        i = pair_link[k]
        j = pair_other[k]
        if j < 0:
            continue
        while depth[i] > depth[j]:
            i = parents[i]
        while depth[j] > depth[i]:
            j = parents[j]
        while i != j and i >= 0:
            i = parents[i]
            j = parents[j]
        out[k] = i
    return out


@njit
def _segment_walk(parents, lengths, base, radii, reach, qa, qb, kinds, shapes, pair_link,
                  pair_other, pair_obstacle, pair_end, pair_lca, floor, resolution, stop_below):
    """Walk the straight joint-space segment qa -> qb by conservative advancement, per pair.

    Between two checked configurations a point of link k moves at most
    Σ_c |Δq_c|·(reach_k − reach_parent(c)) over the joints c of its chain (the path from joint c
    to k's tip is no longer than that), and the gap of a self pair changes only by the joints
    below the two links' deepest common link (the rest moves both together). So a step that lets
    no pair's bound exceed its gap above ``floor`` plus ``resolution`` cannot skip past a dip
    below ``floor − resolution``. Returns the smallest clearance seen; stops early once it falls
    below ``stop_below``. A self pair far from both needs is skipped by its midpoint bound."""
    n = qa.shape[0]
    dq = qb - qa
    s_sum = np.empty(n)  # Σ |Δq_c| over link k's chain
    t_sum = np.empty(n)  # Σ |Δq_c|·reach_parent(c) over it
    for k in range(n):
        p = parents[k]
        a = abs(dq[k])
        s_sum[k] = (s_sum[p] if p >= 0 else 0.0) + a
        t_sum[k] = (t_sum[p] if p >= 0 else 0.0) + a * (reach[p] if p >= 0 else 0.0)
    pairs = pair_link.shape[0]
    bound = np.empty(pairs)
    moving = False
    for k in range(pairs):
        i = pair_link[k]
        j = pair_other[k]
        if j < 0:
            b = reach[i] * s_sum[i] - t_sum[i]
        else:
            c = pair_lca[k]
            sc = s_sum[c] if c >= 0 else 0.0
            tc = t_sum[c] if c >= 0 else 0.0
            b = (reach[i] * (s_sum[i] - sc) - (t_sum[i] - tc)
                 + reach[j] * (s_sum[j] - sc) - (t_sum[j] - tc))
        bound[k] = max(b, 0.0)
        moving = moving or b > 0.0
    starts = np.empty((n, 2))
    tips = np.empty((n, 2))
    angles = np.empty(n)
    q = qa.copy()
    best = np.inf
    s = 0.0
    while True:
        for j in range(n):
            q[j] = qa[j] + s * dq[j]
        forward(parents, lengths, base[0], base[1], q, starts, tips, angles)
        ds = np.inf
        for k in range(pairs):
            if pair_other[k] >= 0:
                lb = self_gap_bound(k, starts, tips, radii, pair_link, pair_other)
                if lb >= best and (bound[k] == 0.0 or
                                   (max(lb - floor, 0.0) + resolution) / bound[k] >= ds):
                    continue  # can lower neither the minimum nor the step
            gap = pair_gap(k, starts, tips, radii, kinds, shapes, pair_link, pair_other,
                           pair_obstacle, pair_end)[0]
            best = min(best, gap)
            if bound[k] > 0.0:
                ds = min(ds, (max(gap - floor, 0.0) + resolution) / bound[k])
        if best < stop_below or s >= 1.0 or not moving:
            return best
        s = min(1.0, s + ds)


# ---------------------------------------------------------------------------------------------
# public API


def _args(geo: Geometry) -> tuple:
    arm = geo.arm
    return (arm.parents, arm.lengths, arm.base_xy, arm.radii)


def _pair_args(geo: Geometry) -> tuple:
    return (geo.kinds, geo.shapes, geo.pair_link, geo.pair_other, geo.pair_obstacle, geo.pair_end)


def pair_distances(geo: Geometry, q: np.ndarray) -> np.ndarray:
    """The clearance of every pair at q (pairs in `geo` order)."""
    out = np.empty(geo.pairs)
    _distances(*_args(geo), np.asarray(q, dtype=float), *_pair_args(geo), out)
    return out


def pair_distances_and_gradients(geo: Geometry, q: np.ndarray) -> PairDistances:
    """Clearance, closest points, normals and joint-space gradients of every pair at q."""
    m = geo.pairs
    dist, point, normal = np.empty(m), np.empty((m, 2)), np.empty((m, 2))
    grad = np.empty((m, geo.arm.n))
    _distances_and_gradients(*_args(geo), np.asarray(q, dtype=float),
                             *_pair_args(geo), dist, point, normal, grad)
    return PairDistances(dist, point, normal, grad)


def clearance_at(geo: Geometry, q: np.ndarray) -> float:
    """The smallest clearance of any pair at q (inf when there are no pairs)."""
    c_obs, c_self = _min_split(*_args(geo), np.asarray(q, dtype=float), *_pair_args(geo))
    return float(min(c_obs, c_self))


def segment_clearance(geo: Geometry, qa: np.ndarray, qb: np.ndarray, *, floor: float = 0.0,
                      resolution: float = 2e-4, stop_below: float = -np.inf) -> float:
    """The smallest clearance along the straight joint-space motion qa -> qb.

    Exact to within `resolution` (m) below `floor`: the walk never steps over a dip deeper than
    that (conservative advancement), so it is a safe collision check with floor = the margin."""
    reach = np.array(geo.arm.link_reach)
    return float(_segment_walk(*_args(geo), reach, np.asarray(qa, dtype=float),
                               np.asarray(qb, dtype=float), *_pair_args(geo), geo.pair_lca, floor,
                               resolution, stop_below))


def path_clearance(geo: Geometry, path: np.ndarray, *, resolution: float = 2e-4) -> float:
    """The smallest clearance along a joint-space path, straight segments between waypoints."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    if len(path) == 1:
        return clearance_at(geo, path[0])
    best = np.inf
    for a, b in zip(path[:-1], path[1:], strict=True):
        best = min(best, segment_clearance(geo, a, b, floor=best if np.isfinite(best) else 0.0,
                                           resolution=resolution))
    return float(best)


def min_clearance(arm: Arm, q: np.ndarray, obstacles: tuple[Obstacle, ...] | list[Obstacle],
                  *, self_collision: bool = True) -> float:
    """The smallest gap between any link capsule and any obstacle, or between two links that
    share no joint (m; negative when they overlap; inf with nothing to collide with)."""
    return clearance_at(geometry(arm, tuple(obstacles), self_collision), q)


def moved_all(obstacles: tuple[Obstacle, ...], dt: float) -> tuple[Obstacle, ...]:
    """Every obstacle after `dt` seconds at its velocity."""
    return tuple(moved(ob, dt) for ob in obstacles)


def any_moving(obstacles: tuple[Obstacle, ...]) -> bool:
    return any(ob.velocity != (0.0, 0.0) for ob in obstacles)


def point_clearance(point: np.ndarray, obstacles: tuple[Obstacle, ...]) -> float:
    """The gap between a point and the nearest obstacle (m, negative inside one)."""
    px, py = float(point[0]), float(point[1])
    best = math.inf
    for ob in obstacles:
        if isinstance(ob, Circle):
            d = math.hypot(px - ob.center[0], py - ob.center[1]) - ob.radius
        elif isinstance(ob, HalfPlane):
            d = (px - ob.point[0]) * ob.normal[0] + (py - ob.point[1]) * ob.normal[1]
        else:
            cx, cy = closest_on_segment(ob.start[0], ob.start[1], ob.end[0], ob.end[1], px, py)
            d = math.hypot(px - cx, py - cy) - ob.radius
        best = min(best, d)
    return best
