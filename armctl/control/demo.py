"""`armctl demo`: the default arm on simulated servos, a scripted tour around its obstacles.

Everything runs through the real path: the controller, the HAL, dynamixel-sdk's packets and the
simulated servos answering them on a simulated clock (so the tour takes seconds, not minutes).
The tour is derived from the arm and its obstacles rather than typed in, so it works on any
config: points on two rings inside the reach, swept counter-clockwise and back, skipping any
point too close to an obstacle; reaching consecutive points means bending around what lies
between them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from armctl.config import ArmConfig
from armctl.control.loop import Controller, MoveResult
from armctl.control.safety import point_clearance
from armctl.control.safety import warn as warn_line
from armctl.control.session import session
from armctl.kinematics.fk import forward
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.targets import Target

# Free space kept around every tour point beyond the margin (m): room for the tip link itself.
TOUR_ROOM = 0.02
TOUR_ANGLES_DEG = (-120, -90, -60, -30, 0, 30, 60, 90, 120)  # inside the base joint range


def say_line(line: str) -> None:
    """A line of the tour's progress on stdout, as it happens."""
    print(line, flush=True)


class Waypoint(NamedTuple):
    target: tuple[float, float]
    result: MoveResult
    ticks: tuple[int, ...]


def tour(arm: Arm, obstacles: Sequence[Obstacle], margin: float) -> list[tuple[float, float]]:
    """Tour points: an outer ring counter-clockwise, an inner ring back, in free space."""
    bx, by = arm.base
    points = []
    for ring, angles in ((0.8, TOUR_ANGLES_DEG), (0.55, TOUR_ANGLES_DEG[::-1])):
        r = arm.reach * ring
        for a in angles:
            p = (bx + r * math.cos(math.radians(a)), by + r * math.sin(math.radians(a)))
            room = min((point_clearance(p, ob) for ob in obstacles), default=math.inf)
            if room >= margin + TOUR_ROOM + float(arm.radii[-1]):
                points.append((round(p[0], 4), round(p[1], 4)))
    return points


def drive_tour(ctl: Controller, points: Sequence[tuple[float, float]], tolerance: float,
               *, timeout_s: float = 15.0, echo: bool = True,
               say: Callable[[str], None] = say_line) -> tuple[list[Waypoint], list[np.ndarray]]:
    """Visit every point; returns a line's worth per waypoint and the joint path (every cycle).
    With ``echo`` each waypoint's line goes to ``say`` as it is reached."""
    path: list[np.ndarray] = []
    ticks_of = getattr(ctl.joints, "ticks", None)
    out = []
    for k, p in enumerate(points, start=1):
        result = ctl.move_to([Target(ctl.arm.n - 1, p)], tolerance, timeout_s=timeout_s,
                             on_cycle=lambda c: path.append(c.present))
        ticks = tuple(int(t) for t in ticks_of(result.q)) if ticks_of is not None else ()
        out.append(Waypoint(p, result, ticks))
        if echo:
            say(format_waypoint(k, len(points), out[-1]))
    return out, path


def format_waypoint(k: int, total: int, w: Waypoint) -> str:
    r = w.result
    clear = f"{r.min_clearance * 1000:5.1f} mm" if math.isfinite(r.min_clearance) else "    -"
    status = "reached" if r.reached else "NOT reached"
    line = (f"{k:2d}/{total} target ({w.target[0]:+.3f}, {w.target[1]:+.3f})  {status:<11}  "
            f"error {r.error * 1000:5.2f} mm  clearance {clear}  {r.cycles:4d} cycles  "
            f"ticks {list(w.ticks)}")
    return line if r.reached else f"{line}  ({r.reason})"


def save_picture(arm: Arm, obstacles: Sequence[Obstacle], q: np.ndarray,
                 points: Sequence[tuple[float, float]], path: Sequence[np.ndarray],
                 out: str, margin: float | None = None,
                 end_label: str = "final pose",
                 reached: Sequence[bool] | None = None) -> str | None:
    """The scene with the tip's path (its start marked), the numbered waypoints and the arm
    bold where it ended, with a legend saying which is which; returns why not when matplotlib
    is missing."""
    from armctl.errors import InputError
    from armctl.render import draw_scene, require_matplotlib, save_figure

    try:
        plt = require_matplotlib()
    except InputError as exc:
        return f"no picture: {exc}"

    fig, ax = plt.subplots(figsize=(6, 6))
    targets = [Target(arm.n - 1, p) for p in points]
    step = max(1, len(path) // 400)
    joint_path = np.asarray(path[::step] + [q]) if path else None
    draw_scene(ax, arm, q, obstacles, targets, path=joint_path, margin=margin,
               title="armctl demo: the tour on simulated servos", reached=reached)
    for k, p in enumerate(points, start=1):
        ax.annotate(str(k), p, textcoords="offset points", xytext=(4, 4), fontsize=7)
    from matplotlib.lines import Line2D

    from armctl.render import ARM_COLOR, PATH_COLOR, TARGET_COLOR

    handles = [Line2D([], [], color=PATH_COLOR, lw=1.5, label="tip path"),
               Line2D([], [], color=TARGET_COLOR, marker="x", ls="none", mew=2.5,
                      label="waypoints, in order" if reached is None or all(reached)
                      else "waypoints reached, in order"),
               Line2D([], [], color=ARM_COLOR, lw=2, marker="o", ms=4, label=end_label)]
    if reached is not None and not all(reached):
        from armctl.render import MISSED_COLOR

        handles.append(Line2D([], [], color=MISSED_COLOR, marker="x", ls="none", mew=2.5,
                              label="waypoint NOT reached"))
    if path:
        start = forward(arm, np.asarray(path[0], dtype=float)).tips[-1]
        ax.plot(*start, "o", mfc="white", mec=PATH_COLOR, mew=2, ms=8, zorder=6)
        handles.append(Line2D([], [], color=PATH_COLOR, marker="o", mfc="white", mew=2,
                              ls="none", label="start of the path"))
    ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.85)
    save_figure(fig, out, dpi=120, bbox_inches="tight")
    return None


def run_demo(config: ArmConfig, port: str | None = None, *, out: str | None = "demo.png",
             log_path: str | None = None, realtime: bool = False,
             say: Callable[[str], None] = say_line,
             warn: Callable[[str], None] = warn_line) -> int:
    """The scripted tour; exit 0 when every waypoint was reached, 1 otherwise. Its lines go to
    ``say`` (the CLI: stdout), a missing picture's reason to ``warn`` (stderr)."""
    config = config.with_port(port)
    c = config.control
    points = tour(config.arm, config.obstacles, c.margin)
    where = "simulated servos" if config.bus.is_sim else config.bus.port
    say(f"armctl demo: {config.name}, {config.arm.n} links, {len(config.obstacles)} obstacles, "
          f"{where}, {c.rate_hz:g} Hz, IK {c.method} + {c.avoidance} avoidance; "
          f"{len(points)} waypoints")
    started = time.perf_counter()
    with session(config, log_path=log_path, realtime=realtime) as ctl:
        waypoints, path = drive_tour(ctl, points, c.tolerance, say=say)
        home_q = np.asarray(config.home(), dtype=float)
        back = ctl.move_to(ctl.home_targets(home_q), c.tolerance, timeout_s=8.0,
                           on_cycle=lambda cy: path.append(cy.present))
        # The picture ends there, so the text says so too.
        degrees = ", ".join(f"{math.degrees(a):.0f}" for a in home_q)
        say(f"back home [{degrees}]°: {'reached' if back.reached else 'NOT reached'}, error "
              f"{back.error * 1000:.2f} mm, {back.cycles} cycles"
              + ("" if back.reached else f" ({back.reason})"))
        stats = ctl.stats()
        q_end = ctl.last.present if ctl.last is not None else np.zeros(config.arm.n)
    reached = sum(w.result.reached for w in waypoints)
    worst = min((w.result.min_clearance for w in waypoints), default=math.inf)
    sim_s = stats.elapsed_s
    say(f"{reached}/{len(waypoints)} waypoints reached; min clearance "
          f"{worst * 1000:.1f} mm; {stats.cycles} cycles = {sim_s:.1f} s of arm time at "
          f"{stats.rate_hz:.0f} Hz in {time.perf_counter() - started:.1f} s wall; "
          f"host time per cycle (simulated servos included) median "
          f"{stats.median_cycle_s * 1e6:.0f} µs "
          f"(worst {stats.worst_cycle_s * 1e3:.1f} ms)")
    if out:
        why = save_picture(config.arm, config.obstacles, q_end, points, path, out, c.margin,
                           reached=[w.result.reached for w in waypoints],
                           end_label="final pose: back home")
        if why:
            warn(why)
        else:
            say(f"picture of the path: {out}")
    return 0 if reached == len(waypoints) else 1
