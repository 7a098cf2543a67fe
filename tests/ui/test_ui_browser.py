"""End to end in a real headless chromium: the page drives the simulated arm with the mouse."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from armctl.bench.ui import open_page, page_point
from armctl.kinematics.fk import forward

from .conftest import torque_off_config

DOCS = Path(__file__).resolve().parents[2] / "docs"
# The README's picture is this test's screenshot; it is written into docs/ only when asked
# (ARMCTL_UPDATE_SCREENSHOT=1), so a plain test run leaves the work tree clean.
UPDATE_SCREENSHOT = os.environ.get("ARMCTL_UPDATE_SCREENSHOT") == "1"


def _open(browser: Any, r: Any, *, width: int = 1200, height: int = 720) -> Any:
    return open_page(browser, r.url, width, height)


def _screen(page: Any, x: float, y: float) -> tuple[float, float]:
    return page_point(page, x, y)


def _drag(page: Any, start: tuple[float, float], end: tuple[float, float], steps: int = 15,
          hold_s: float = 0.0) -> None:
    page.mouse.move(*_screen(page, *start))
    page.mouse.down()
    for k in range(1, steps + 1):
        f = k / steps
        page.mouse.move(*_screen(page, start[0] + f * (end[0] - start[0]),
                                 start[1] + f * (end[1] - start[1])))
        time.sleep(0.02)
    if hold_s:
        time.sleep(hold_s)
    page.mouse.up()


def _wait(cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def _tip(r: Any, link: int | None = None) -> np.ndarray:
    return r.live.command_tip(link)


def test_dragging_the_target_moves_the_commanded_tip_there(browser: Any, ui_factory) -> None:
    r = ui_factory()
    page = _open(browser, r)
    goal = (0.18, -0.06)  # from the stretched start, clear of the posts
    start = tuple(_tip(r))
    _drag(page, start, goal)
    # the mouse is quantised to pixels: the target is the world point under the last pixel
    assert _wait(lambda: math.dist(r.live.teleop.state.target, goal) < 0.002), (
        r.hub.stop_reason, r.hub.roles(), r.result)
    target = r.live.teleop.state.target
    assert _wait(lambda: math.dist(_tip(r), target) < 1e-3), (_tip(r), target)
    # teleop's keys work in the page: up moves the target one step (5 mm), + makes steps 10 mm
    page.keyboard.press("ArrowUp")
    assert _wait(lambda: r.live.teleop.state.target[1] == pytest.approx(target[1] + 0.005), 2)
    page.keyboard.press("+")
    page.keyboard.press("d")
    assert _wait(lambda: r.live.teleop.state.target[0] == pytest.approx(target[0] + 0.01), 2)
    moved = r.live.teleop.state.target
    assert _wait(lambda: math.dist(_tip(r), moved) < 1e-3)
    page.close()


def test_a_locked_joint_stays_while_another_is_dragged(browser: Any, ui_factory,
                                                       tmp_path: Path) -> None:
    r = ui_factory()
    page = _open(browser, r)
    _drag(page, tuple(_tip(r)), (0.17, -0.08))  # bend it first
    # (the drag has reached the controller only once the target is there: settled before that
    # would be settled on the old target)
    assert _wait(lambda: math.dist(r.live.teleop.state.target, (0.17, -0.08)) < 2e-3)
    assert _wait(lambda: r.live.c.settled(1e-3)), (r.live.c.last, r.live.teleop.state)
    elbow = _tip(r, 1).copy()
    page.mouse.click(*_screen(page, *elbow))  # a click on joint 2 (the elbow) locks it
    assert _wait(lambda: list(r.live.locks) == [1])
    tip = _tip(r).copy()
    a = 0.6  # the hand turns 0.6 rad about the locked elbow: the only way its tip can go
    d = tip - elbow
    goal = elbow + np.array([d[0] * math.cos(a) - d[1] * math.sin(a),
                             d[0] * math.sin(a) + d[1] * math.cos(a)])
    _drag(page, tuple(tip), tuple(goal))
    assert _wait(lambda: math.dist(r.live.teleop.state.target, goal) < 1.5e-3)
    # the last pixel's point may lie up to ~1 mm off the circle the hand's tip can reach
    assert _wait(lambda: r.live.c.settled(3e-3)), (r.live.c.last, r.live.teleop.state)
    assert np.linalg.norm(_tip(r, 1) - elbow) < 1e-3
    assert np.linalg.norm(_tip(r) - goal) < 2e-3  # the last pixel's point, not exactly goal
    time.sleep(0.2)
    shot = DOCS / "ui.png" if UPDATE_SCREENSHOT else tmp_path / "ui.png"
    page.screenshot(path=str(shot))  # the README's picture: a lock, a drag
    assert shot.stat().st_size > 10_000
    page.close()


def test_teach_mode_keeps_the_margin_from_an_added_obstacle(browser: Any, ui_factory) -> None:
    r = ui_factory()
    page = _open(browser, r)
    page.click("#mode-teach")
    page.fill("#t-radius", "0.02")
    page.click("#t-add")
    tip0 = forward(r.scene.arm, r.scene.q).tips[-1]  # the home pose's tip, (0.063, 0.174)
    # an obstacle right on the way from the tip to the goal
    page.mouse.click(*_screen(page, -0.02, 0.175))
    assert _wait(lambda: len(r.scene.obstacles) == len(r.live.config.obstacles) + 1)
    added = r.scene.obstacles[-1]
    assert math.dist(added.center, (-0.02, 0.175)) < 2e-3 and added.radius == 0.02  # ~1 mm/px
    seen: list[float] = []
    _drag(page, tuple(tip0), (-0.10, 0.16), steps=20, hold_s=0.3)
    for _ in range(60):
        c = r.scene.clearance()
        seen.append(c)
        time.sleep(0.01)
    assert _wait(lambda: r.scene.status != "iterating", 10)
    assert min(seen) >= r.scene.settings.margin - 1e-4
    assert math.dist(forward(r.scene.arm, r.scene.q).tips[-1], tip0) > 0.02  # it did move
    assert r.scene.clearance() >= r.scene.settings.margin - 1e-4
    page.close()


def test_closing_the_tab_holds_and_stop_applies_the_exit_policy(browser: Any,
                                                               ui_factory) -> None:
    r = ui_factory(torque_off_config())
    page = _open(browser, r)
    # the tab goes as a user closes it (its pagehide runs): the arm holds, armctl ui goes on
    page.close(run_before_unload=True)
    assert _wait(lambda: r.hub.roles()["controller"] is None, 3)
    assert _wait(lambda: r.live.c.holding, 1) and r.thread.is_alive(), r.hub.stop_reason
    page = _open(browser, r)
    assert _wait(lambda: r.hub.roles()["controller"] is not None, 3)
    assert all(r.chain.servo(i).torque_enabled for i in r.live.config.ids)
    page.click("#stop")
    r.thread.join(30)
    assert not r.thread.is_alive()
    assert r.result and "Stop pressed" in r.result[0]
    assert not any(r.chain.servo(i).torque_enabled for i in r.live.config.ids)  # on_exit
    page.close()


def test_a_page_without_the_token_is_refused_off_127_0_0_1(browser: Any, ui_factory) -> None:
    r = ui_factory(host="127.0.0.2")
    page = browser.new_page()
    bare = r.url.split("?")[0]
    response = page.goto(bare)
    assert response.status == 403
    assert "token" in page.content()
    page.goto(r.url)
    page.wait_for_function("window.armctl && window.armctl.state")
    page.close()


def test_the_page_draws_a_twelve_link_arm_and_counts_its_frames(
        browser: Any, ui_factory) -> None:
    from armctl.bench.ui import twelve_link_config

    r = ui_factory(twelve_link_config())
    page = _open(browser, r, width=1180, height=700)
    _drag(page, tuple(_tip(r)), (0.25, 0.35))
    time.sleep(1.5)
    fps = page.evaluate("""() => new Promise((done) => { const f0 = window.armctl.frames;
        const t0 = performance.now(); setTimeout(() => done((window.armctl.frames - f0) * 1000
        / (performance.now() - t0)), 1000); })""")
    # 30 frames/s is a goal of `armctl bench ui`; here: every link drawn, and it animates
    assert fps > 5
    assert page.evaluate("window.armctl.state.live.present_pose.length") == 12
    page.close()
