"""Obstacle shapes in the plane (docs/reference.md): circles, half-planes, thick segments.

Every obstacle may move at a constant velocity (m/s); `moved` gives it after `dt` seconds.
Distances to links live in `clearance`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class Circle:
    center: Vec2
    radius: float
    velocity: Vec2 = (0.0, 0.0)


@dataclass(frozen=True)
class HalfPlane:
    """Everything behind a line: a desk or a wall. `normal` (unit) points to the free side."""

    point: Vec2
    normal: Vec2
    velocity: Vec2 = (0.0, 0.0)


@dataclass(frozen=True)
class Segment:
    """A line segment with a thickness `radius`: a wall, a rod, an edge."""

    start: Vec2
    end: Vec2
    radius: float = 0.0
    velocity: Vec2 = (0.0, 0.0)


Obstacle = Circle | HalfPlane | Segment


def _shift(p: Vec2, v: Vec2, dt: float) -> Vec2:
    return (p[0] + v[0] * dt, p[1] + v[1] * dt)


def moved(obstacle: Obstacle, dt: float) -> Obstacle:
    """The obstacle after `dt` seconds at its velocity."""
    v = obstacle.velocity
    if v == (0.0, 0.0) or dt == 0.0:
        return obstacle
    if isinstance(obstacle, Circle):
        return replace(obstacle, center=_shift(obstacle.center, v, dt))
    if isinstance(obstacle, HalfPlane):
        return replace(obstacle, point=_shift(obstacle.point, v, dt))
    return replace(obstacle, start=_shift(obstacle.start, v, dt), end=_shift(obstacle.end, v, dt))
