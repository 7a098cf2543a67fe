"""Long arms: the iteration and clearance stay near-linear in links, and an arm past the link
limit is refused with one line before anything is allocated."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from armctl.cli import main
from armctl.errors import InputError
from armctl.kinematics.clearance import clearance_at, geometry, pair_distances
from armctl.kinematics.model import MAX_LINKS, Arm
from armctl.kinematics.obstacles import Circle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import Problem, solve
from armctl.kinematics.targets import Target


def long_arm(n: int, length: float) -> Arm:
    return Arm.serial([length] * n, [(-math.inf, math.inf)] + [(-2.6, 2.6)] * (n - 1))


def test_an_arm_past_the_link_limit_is_refused_by_the_cli_in_one_line(tmp_path, capsys):
    n = 10_000
    assert n > MAX_LINKS
    problem = {"arm": {"links": [0.001] * n}, "start": [0.0] * n,
               "targets": [{"position": [0.5, 0.5]}],
               "obstacles": [{"center": [0.3, 0.3], "radius": 0.01}]}
    path = tmp_path / "long.json"
    path.write_text(json.dumps(problem))
    code = main(["solve", str(path)])
    out, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "10000 links" in lines[0] and "at most" in lines[0]
    assert "Traceback" not in err + out


def test_the_link_limit_is_checked_by_the_arm_itself():
    with pytest.raises(InputError, match="at most"):
        long_arm(MAX_LINKS + 1, 0.001)


def test_clearance_of_a_long_arm_skips_far_link_pairs_by_a_bound_but_not_its_answer():
    arm = long_arm(300, 0.002)
    obstacles = (Circle((0.3, 0.2), 0.02),)
    rng = np.random.default_rng(1)
    geo = geometry(arm, obstacles)
    for _ in range(3):
        q = rng.uniform(-0.05, 0.05, arm.n)
        assert clearance_at(geo, q) == pytest.approx(float(np.min(pair_distances(geo, q))))


@pytest.mark.slow
def test_a_thousand_link_arm_with_two_circles_solves_in_seconds():
    # ~4 s warm on the shared 2-core box: 76 constrained iterations and the path's clearance,
    # each dominated by the arm's 500,500 link pairs (most skipped by their midpoint bound)
    n = 1000
    arm = long_arm(n, 0.005)
    reach = 0.005 * n
    obstacles = (Circle((0.8 * reach, -0.3 * reach), 0.08 * reach),
                 Circle((-0.5 * reach, 0.5 * reach), 0.08 * reach))
    start = tuple([0.0] + [0.5 / n] * (n - 1))
    settings = SolverSettings(margin=0.001)
    problem = Problem(arm, start, (Target(n - 1, (0.3 * reach, 0.6 * reach)),), settings,
                      obstacles)
    result = solve(problem, path=True)
    assert result.status == "reached"
    assert result.min_clearance >= settings.margin - 2e-4  # the walk's resolution
    geo = geometry(arm, obstacles)
    assert min(clearance_at(geo, q) for q in result.path[::10]) >= settings.margin - 1e-9
