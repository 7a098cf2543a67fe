"""The lone-tip path of `solve` (one position target, no obstacles: `kernel._solve_tip`) gives
the answer of the general path bit for bit, whichever arm and settings came before it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from armctl.kinematics.fk import forward
from armctl.kinematics.free import solve_free
from armctl.kinematics.model import Arm, Link
from armctl.kinematics.records import Problem, Result
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import solve
from armctl.kinematics.targets import Target


def lone_tip_problems(seed: int, count: int) -> list[Problem]:
    """Serial chains and trees, with and without limits, a base off the origin, targets
    within reach and beyond it, for the last link or another one."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        n = int(rng.integers(1, 9))
        parents = [int(rng.integers(-1, i)) if i and rng.random() < 0.3 else i - 1
                   for i in range(n)]
        limits = [(-2.0, 2.0) if rng.random() < 0.6 else (-math.inf, math.inf) for _ in parents]
        arm = Arm(tuple(Link(f"l{i}", float(rng.uniform(0.03, 0.15)), p, *limits[i])
                        for i, p in enumerate(parents)), (float(rng.uniform(-0.1, 0.1)), 0.02))
        link = int(rng.integers(0, n))
        goal = forward(arm, rng.uniform(-2.0, 2.0, n)).tips[link] * (1.6 if k % 3 == 0 else 1.0)
        start = tuple(float(a) for a in np.clip(rng.uniform(-1.5, 1.5, n), arm.lower, arm.upper))
        method = ("transpose", "dls", "pinv", "dls", "sdls", "dls", "dls")[k % 7]
        settings = SolverSettings(method=method)
        out.append(Problem(arm, start, (Target(link, (float(goal[0]), float(goal[1]))),),
                           settings))
    return out


def same(a: Result, b: Result) -> None:
    assert (a.status, a.iterations) == (b.status, b.iterations)
    assert a.error == b.error
    assert np.array_equal(a.q, b.q)


def test_the_lone_tip_path_gives_the_general_paths_answer_bit_for_bit() -> None:
    statuses = set()
    for p in lone_tip_problems(seed=5, count=60):
        fast = solve(p)
        same(fast, solve(p, path=True))  # the general path (with a path, so not the tip one)
        free = solve_free(p.arm, np.array(p.start), p.targets, p.solver)
        if free.status == "reached":  # no restart: solve_free's own answer
            assert np.array_equal(fast.q, free.q) and fast.iterations == free.iterations
        statuses.add(fast.status)
    assert {"reached", "unreachable"} <= statuses


def test_the_answer_does_not_depend_on_which_problem_was_solved_before() -> None:
    # the packed arm and settings are recognised by identity, else looked up by value: equal
    # settings as a fresh object, another arm in between, must change nothing
    problems = lone_tip_problems(seed=9, count=12)
    first = [solve(p) for p in problems]
    for p, r in zip(reversed(problems), reversed(first), strict=True):
        same(solve(replace(p, solver=replace(p.solver))), r)
        same(solve(p), r)


def test_a_problem_without_settings_shares_the_one_default() -> None:
    arm = Arm.serial([0.1, 0.1])
    a = Problem(arm, (0.0, 0.0), (Target(1, (0.1, 0.1)),))
    b = Problem(arm, (0.0, 0.0), (Target(1, (0.1, 0.1)),))
    assert a.solver is b.solver and a.solver == SolverSettings()


def test_a_lone_tip_result_is_the_result_its_constructor_builds() -> None:
    # solve() builds it by tuple.__new__ (NamedTuple's own __new__ is a Python call, a tenth of
    # a 3-link solve): every field must be what the constructor would give
    arm = Arm.serial([0.1, 0.1])
    built = solve(Problem(arm, (0.0, 0.3), (Target(1, (0.1, 0.1)),), name="p"))
    assert type(built) is Result
    made = Result(built.status, built.q, built.error, built.iterations, None, built.time_ms,
                  name="p")
    assert built == made and built.to_json() == made.to_json()
    assert built.status == "reached" and built.time_ms > 0.0
