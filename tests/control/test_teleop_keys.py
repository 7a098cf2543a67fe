"""Teleop without a terminal: keys in, the controller and the screen model out, on the simulated
servos through the real protocol path."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from armctl.bench.control import goal_tick_range, press_random_keys
from armctl.config import default_config
from armctl.control.session import session
from armctl.control.teleop import STEPS, Teleop, clamp_to_workspace, render, run_session
from armctl.kinematics.fk import forward
from armctl.kinematics.targets import Target


@pytest.fixture
def config():
    return default_config()


@pytest.fixture
def teleop(config):
    with session(config, "sim") as ctl:
        # Start in the middle of the workspace, not stretched out at its edge.
        ctl.move_to([Target(2, (0.05, 0.15))], config.control.tolerance)
        yield Teleop(ctl, config.home(), status=ctl.joints.status)


def test_key_changes_the_commanded_target_within_one_cycle(teleop):
    before = teleop.c.targets[0].position
    teleop.press("up")
    # Before any cycle runs, the controller already has the new target...
    after = teleop.c.targets[0].position
    assert after == pytest.approx((before[0], before[1] + teleop.state.step))
    # ...and the very next cycle commands motion toward it.
    q0 = teleop.c.q_cmd.copy()
    teleop.tick()
    assert not np.array_equal(teleop.c.q_cmd, q0)
    tip0, tip1 = forward(teleop.arm, q0).tips[-1], forward(teleop.arm, teleop.c.q_cmd).tips[-1]
    assert tip1[1] > tip0[1]


def test_arrows_and_wasd_move_by_the_step_and_plus_minus_change_it(teleop):
    x, y = teleop.state.target
    step = teleop.state.step
    for key in ("left", "a"):
        teleop.press(key)
    assert teleop.state.target == pytest.approx((x - 2 * step, y))
    teleop.press("+")
    assert teleop.state.step == STEPS[STEPS.index(step) + 1]
    teleop.press("d")
    assert teleop.state.target == pytest.approx((x - 2 * step + teleop.state.step, y))
    for _ in range(10):
        teleop.press("-")
    assert teleop.state.step == STEPS[0]


def test_target_outside_the_workspace_is_clamped_and_the_screen_says_so(teleop):
    teleop.press("+")
    teleop.press("+")
    teleop.press("+")  # 5 cm steps
    for _ in range(12):
        teleop.press("right")
    assert math.dist(teleop.state.target, teleop.arm.base) <= teleop.arm.reach
    assert "clamped" in teleop.state.message
    assert any("clamped" in line for line in render(teleop))


def test_clamp_to_workspace():
    arm = default_config().arm
    p, clamped = clamp_to_workspace(arm, (1.0, 0.0))
    assert clamped and p[0] == pytest.approx(arm.reach * 0.98) and p[1] == 0.0
    assert clamp_to_workspace(arm, (0.1, 0.1)) == ((0.1, 0.1), False)


def test_brackets_turn_the_tip(teleop):
    start = teleop.state.orientation
    teleop.press("[")
    teleop.press("[")
    assert teleop.state.orientation == pytest.approx(start + math.radians(10))
    teleop.press("]")
    assert teleop.c.targets[0].orientation == pytest.approx(start + math.radians(5))


def test_space_holds_and_resumes(teleop):
    for _ in range(5):
        teleop.press("w")
    teleop.press(" ")
    assert teleop.state.held and teleop.c.holding
    for _ in range(100):
        teleop.tick()
    q = teleop.c.q_cmd.copy()
    teleop.tick()
    np.testing.assert_array_equal(teleop.c.q_cmd, q)  # at rest while held
    teleop.press(" ")
    assert not teleop.c.holding


def test_h_homes(teleop, config):
    teleop.press("h")
    for _ in range(600):
        teleop.tick()
    np.testing.assert_allclose(teleop.c.last.present, config.home(), atol=0.02)


def test_m_cycles_the_method_and_o_toggles_avoidance(teleop):
    methods = []
    for _ in range(4):
        teleop.press("m")
        methods.append(teleop.c.settings.method)
    assert sorted(methods) == ["dls", "pinv", "sdls", "transpose"]
    teleop.press("o")
    assert teleop.c.settings.avoidance == "none"
    teleop.press("o")
    assert teleop.c.settings.avoidance == "constraint"


def test_t_toggles_torque_and_torque_on_holds_where_the_hand_left_it(teleop):
    chain = teleop.c.joints.port.chain
    teleop.press("t")
    teleop.tick()
    assert not any(s.torque_enabled for s in chain.servos)
    chain.servo(1).set_present_ticks(chain.servo(1).present_ticks + 200)  # moved by hand
    teleop.tick()
    moved = teleop.c.last.present.copy()
    teleop.press("t")
    for _ in range(30):
        teleop.tick()
    assert all(s.torque_enabled for s in chain.servos)
    np.testing.assert_allclose(teleop.c.last.present, moved, atol=0.01)
    assert not teleop.state.held


def test_q_quits_the_session(teleop):
    keys = iter([["w"], ["q"], ["w"]])
    cycles = run_session(teleop, lambda: next(keys, []))
    assert teleop.state.quit and cycles == 1


def test_screen_shows_what_the_operator_needs(teleop):
    for _ in range(20):
        teleop.tick()
    screen = "\n".join(render(teleop, 100, 30))
    for text in ("target (", "tip    (", "joint", "ticks", "clearance", "loop", "Hz",
                 "°C", "V", "ok", "B", "@", "#", "X"):
        assert text in screen, text
    assert all(len(line) == 100 for line in render(teleop, 100, 30))


def test_screen_ticks_are_the_ones_read_even_just_past_a_limit(teleop):
    teleop.press("t")  # torque off: the hand holds the joint where it put it
    teleop.tick()
    joint = teleop.c.joints.calibration.joints[0]
    teleop.c.joints.port.chain.servo(joint.id).set_present_ticks(joint.max_tick + 12)
    teleop.tick()
    row = next(line for line in render(teleop, 100, 30) if " upper " in line)
    assert str(joint.max_tick + 12) in row  # not clamped to max_tick


def random_session(teleop, presses: int, seed: int) -> tuple[float, int]:
    """The benchmark's scripted random keys, checking every cycle; returns the worst clearance
    and the cycles run."""
    lower, upper = teleop.c.lower, teleop.c.upper
    lo, hi = goal_tick_range(teleop.c)

    def check(cyc) -> None:
        # The clearance guard never sends a command closing in past 0.8 of the margin.
        assert cyc.clearance >= 0.8 * teleop.c.settings.margin - 1e-9 or cyc.speed == 0
        goal = teleop.c.joints.last_goal_ticks
        assert np.all(goal >= lo) and np.all(goal <= hi)
        assert np.all(cyc.command >= lower - 1e-3) and np.all(cyc.command <= upper + 1e-3)

    cycles, worst = press_random_keys(teleop, presses, seed, check)
    teleop.press("q")
    assert teleop.state.quit
    return worst, cycles


@pytest.mark.parametrize("seed", [5, 10])
def test_500_random_keys_never_breach_limits_or_clearance(teleop, config, seed):
    worst, cycles = random_session(teleop, 500, seed=seed)
    assert worst > 0 and worst >= config.control.margin * 0.5


def test_500_random_keys_with_a_desk_too():
    from armctl.bench.control import bench_config

    config = bench_config()  # the packaged arm plus a desk: 4 obstacles
    with session(config, "sim") as ctl:
        teleop = Teleop(ctl, config.home(), status=ctl.joints.status)
        worst, _ = random_session(teleop, 500, seed=3)
    assert worst >= config.control.margin * 0.5


@pytest.mark.slow
def test_10000_random_keys_never_breach_limits_or_clearance(teleop, config):
    worst, cycles = random_session(teleop, 10_000, seed=10)
    assert worst > 0 and worst >= config.control.margin * 0.5


def test_narrow_terminal_puts_the_numbers_under_the_art(teleop):
    teleop.tick()
    screen = render(teleop, 60, 40)
    assert all(len(line) == 60 for line in screen) and len(screen) == 40
    text = "\n".join(screen)
    assert "target (" in text and "clearance" in text and "@" in text


def test_torque_on_next_to_an_obstacle_holds_instead_of_crashing(teleop):
    from armctl.control.safety import point_clearance

    post = teleop.c.obstacles[0]  # centre (0.16, 0.06), radius 25 mm
    teleop.c.move_to([Target(2, (0.10, 0.06))], 1e-3)
    teleop.press("o")  # avoidance off: only the clearance guard stands between tip and post
    teleop.c.set_tip_target(0.21, 0.06)  # straight through the post
    for _ in range(200):
        teleop.tick()
    tip = forward(teleop.arm, teleop.c.last.present).tips[-1]
    gap = point_clearance(tip, post) - teleop.arm.radii[-1]
    assert 0.0 < gap < 2 * teleop.c.settings.margin  # the guard stopped it next to the post
    # where it stops (a hair inside the margin or outside) depends on the pose the planner chose
    # for the approach; a margin the tip is surely inside makes the case: the user widened it
    teleop.c.set_settings(replace(teleop.c.settings, margin=gap + 2e-3))
    teleop.press("t")
    teleop.tick()
    teleop.press("t")  # the tip is closer than the margin: it cannot be a target, so hold
    for _ in range(20):
        teleop.tick()
    assert teleop.state.torque and "refused" in teleop.state.message
    assert teleop.c.holding
    for key in ("left", "left", "left", "up", "up"):
        teleop.press(key)  # away from the post: accepted again
    teleop.tick()
    assert teleop.c.targets and not teleop.c.holding
