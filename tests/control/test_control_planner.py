"""The planner on a wall clock: a plan runs in a worker while the loop keeps holding the arm,
for at most the controller's wall-clock cap, passed to `solve` as its explicit `time_limit`."""

from __future__ import annotations

import concurrent.futures
import time

import numpy as np

from armctl.config import default_config
from armctl.control.limits import MotionLimits
from armctl.control.log import CycleLog, read_log
from armctl.control.loop import Controller
from armctl.control.session import session
from armctl.kinematics.records import Problem, Result
from armctl.kinematics.targets import Target


class SlowPlanner:
    """A planner that never finds a path: it searches until the wall-clock cap it is given
    expires (as `solve`'s budget does) and answers ``cut_short``."""

    def __init__(self) -> None:
        self.limits: list[float | None] = []
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)

    def submit(self, problem: Problem,
               time_limit: float | None = None) -> concurrent.futures.Future[Result]:
        self.limits.append(time_limit)
        return self._pool.submit(self._search, problem, time_limit)

    @staticmethod
    def _search(problem: Problem, time_limit: float | None) -> Result:
        end = time.monotonic() + (10.0 if time_limit is None else time_limit)
        while time.monotonic() < end:
            time.sleep(0.005)
        return Result("stalled", np.asarray(problem.start), 0.1, 0, None, 0.0,
                      cut_short=time_limit is not None)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


def test_a_plan_longer_than_the_cap_ends_cut_short_and_the_move_says_so(tmp_path):
    config = default_config()
    c = config.control
    slow = SlowPlanner()
    log = tmp_path / "capped.jsonl"
    # On the paced simulated arm the controller's clock is a wall clock: the hardware path.
    with session(config, "sim", realtime=True) as first, CycleLog(log) as cycle_log:
        assert not first.clock.simulated
        ctl = Controller(first.joints, config.arm, config.obstacles, c.solver_settings(),
                         MotionLimits.of(3, c.max_speed, c.max_accel, c.max_jerk), c.rate_hz,
                         clock=first.clock, log=cycle_log, planner=slow,
                         plan_time_limit_s=0.25)
        ctl.enable_torque()
        ctl.set_targets([Target(2, (-0.1, 0.15))])  # behind a post from home
        before = ctl.cycles
        assert ctl.plan(c.tolerance) is None
        held = ctl.cycles - before
        assert ctl.last_plan is not None and ctl.last_plan.cut_short
        result = ctl.move_to([Target(2, (-0.1, 0.15))], c.tolerance, stall_s=0.2)
        ctl.close()
    assert not result.reached
    assert "the planner was cut short after 0.25 s (wall clock)" in result.reason
    # The cap went to the planner as its explicit argument (the warm-up's plan, then ours).
    assert slow.limits == [0.25, 0.25, 0.25]
    assert held > 5  # the loop kept cycling (holding, feeding the watchdog) meanwhile
    plans = [r for r in read_log(log) if r.get("event") == "plan"]
    assert [{k: v for k, v in r.items() if k != "t"} for r in plans] == 2 * [
        {"event": "plan", "status": "stalled", "waypoints": 0, "cut_short": True}]


def test_simulated_time_plans_uncapped_and_in_line():
    config = default_config()
    with session(config, "sim") as ctl:
        ctl.plan_to([Target(2, (-0.1, 0.15))], config.control.tolerance)
        assert ctl.last_plan is not None
        assert ctl.last_plan.status == "reached" and not ctl.last_plan.cut_short


def test_an_ik_creeping_along_a_post_asks_the_planner_before_it_comes_to_rest():
    """From home toward a point behind a post the IK slides along the post's margin, making
    millimetres a second: the planner is asked while the arm still moves. When it finds
    nothing, the IK goes on and the move ends at its stall, saying both."""
    from armctl.control.move import REST_SPEED

    config = default_config()
    with session(config, "sim") as ctl:
        asked: list[float] = []

        def no_path(tolerance: float, improve_on: float | None = None) -> None:
            asked.append(ctl.last.speed)

        ctl.plan = no_path  # type: ignore[method-assign]
        result = ctl.move_to([Target(2, (-0.1, 0.15))], config.control.tolerance)
    assert len(asked) == 1 and asked[0] > REST_SPEED
    assert not result.reached
    assert result.reason.endswith("the planner found no collision-free path either")
    assert result.elapsed_s < 10  # arm time: the creep, the stall, no timeout


def test_the_planner_is_ready_once_its_warm_up_plan_is_done():
    config = default_config()
    c = config.control
    slow = SlowPlanner()
    with session(config, "sim", realtime=True) as first:
        ctl = Controller(first.joints, config.arm, config.obstacles, c.solver_settings(),
                         MotionLimits.of(3, c.max_speed, c.max_accel, c.max_jerk), c.rate_hz,
                         clock=first.clock, planner=slow, plan_time_limit_s=0.2)
        ctl.enable_torque()  # warms up: the worker gets a plan behind a post (0.2 s here)
        assert not ctl.planner_ready
        deadline = time.monotonic() + 10
        while not ctl.planner_ready and time.monotonic() < deadline:
            ctl.cycle()  # what `armctl bench control` does before it measures the rate
        assert ctl.planner_ready
        ctl.close()
    with session(config, "sim") as ctl:  # simulated time plans in line: nothing to wait for
        assert ctl.planner_ready
