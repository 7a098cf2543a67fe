"""The records of one IK problem: what to solve (`Problem`) and what came of it (`Result`).

Plain data, no solving: `armctl.kinematics.solve` turns one into the other, `armctl.problem`
(the file loader) builds Problems from YAML/JSON, the CLI prints Results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from armctl.errors import InputError
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

STATUSES: tuple[str, ...] = ("reached", "unreachable", "blocked", "stalled", "infeasible")
DEFAULT_SOLVER = SolverSettings()
"""The settings of a Problem that gives none: one frozen instance that every such Problem
shares, so a solve can recognise the settings it has packed already by identity."""


@dataclass(frozen=True)
class Problem:
    """An arm, where it starts (radians, link order), what it should reach, and how to solve."""

    arm: Arm
    start: tuple[float, ...]
    targets: tuple[Target, ...]
    solver: SolverSettings = DEFAULT_SOLVER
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
    """The fields of `armctl solve --json`.

    error              the worst position target's distance (m; 0 without position targets)
    orientation_error  the worst orientation target's angle error (rad), None without one
    min_clearance      over the whole path (every iterate, and the straight segments between
                       planned waypoints), None without obstacles
    path               the joint-space waypoints from start to q (when asked for)
    cut_short          the caller's wall-clock `time_limit` stopped the search early: the answer
                       may differ from the one the full (work-counted) budget gives
    detail             one line saying why, when the status needs one (infeasible: which
                       obstacle the start overlaps)
    """

    status: str
    q: np.ndarray
    error: float
    iterations: int
    min_clearance: float | None
    time_ms: float
    path: np.ndarray | None = None
    name: str = ""
    orientation_error: float | None = None
    cut_short: bool = False
    detail: str = ""

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "status": self.status,
            "q": [float(v) for v in self.q],
            "error": float(self.error),
            "orientation_error": (None if self.orientation_error is None
                                  else float(self.orientation_error)),
            "iterations": int(self.iterations),
            "min_clearance": None if self.min_clearance is None else float(self.min_clearance),
            "time_ms": float(self.time_ms),
            "cut_short": bool(self.cut_short),
        }
        if self.detail:
            out["detail"] = self.detail
        if self.path is not None:
            out["path"] = [[float(v) for v in row] for row in self.path]
        return out
