"""`move_to` as a state machine of its own: drive, stall, plan once, follow, settle or give up.

Why its own piece: the controller runs cycles; deciding when a move is over (settled, stalled,
out of time) and what to say about it is a policy on top of them, read off the cycles alone.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from armctl.kinematics.targets import Target

if TYPE_CHECKING:
    from armctl.control.loop import Controller, Cycle

# A command moving slower than this (rad/s, every joint) is at rest.
REST_SPEED = 1e-3
# Creeping: near an obstacle (clearance under CREEP_CLEARANCE x margin) and still far from the
# target (over CREEP_FAR x tolerance), the error fell by less than CREEP_PROGRESS of itself over
# the last `stall_s` worth of cycles. At that pace the target is more than ten such windows
# away: the local IK is sliding along the margin of an obstacle it cannot get past, and the
# planner is asked at once instead of after the arm has crept to rest.
CREEP_CLEARANCE = 1.5
CREEP_FAR = 10.0
CREEP_PROGRESS = 0.05


class MoveResult(NamedTuple):
    reached: bool
    reason: str  # "" when reached
    q: np.ndarray
    tip: np.ndarray
    error: float
    min_clearance: float
    cycles: int
    elapsed_s: float
    orientation_error: float = 0.0  # rad, at the end (0 without an orientation target)


def progress_error(ctl: Controller, cyc: Cycle) -> float:
    """One number (m) for "is the move still getting closer": the position error plus the arc
    the orientation error sweeps at the arm's reach. For stall decisions only; the two errors
    are reported and judged apart, each against its own tolerance."""
    return cyc.error + cyc.orientation_error * ctl.arm.reach


def move_to(ctl: Controller, targets: Sequence[Target], tolerance: float, *,
            timeout_s: float = 30.0, stall_s: float = 0.5, plan: bool = True,
            on_cycle: Callable[[Cycle], None] | None = None) -> MoveResult:
    """Drive to `targets` until settled within `tolerance`, stalled for `stall_s` or out of
    time; an outcome, not an exception, for a target the arm cannot reach.

    When the local IK stalls short of the target (pressed against an obstacle: a local
    minimum) or creeps along an obstacle's margin (`CREEP_PROGRESS`; counted in cycles, never
    in seconds, so the decision is the same on any machine), the planner is asked once for a
    collision-free joint-space path; the loop follows it (`Controller.cycle`) and then settles
    on the target with the IK again. A plan asked for while the arm still crept and found
    nothing leaves the IK to go on; the move then ends at its stall."""
    ctl.set_targets(targets)
    if ctl.q_cmd is None:
        ctl.start()
    t_start = ctl.clock.now()
    first = ctl.cycles
    best = math.inf
    best_at = t_start
    min_clear = math.inf
    planned = not (plan and ctl.obstacles and ctl.settings.avoidance != "none")
    no_path = False  # a plan was asked for and found nothing
    window = max(1, round(stall_s / ctl.period))
    errors: deque[float] = deque(maxlen=window + 1)  # the last cycles' errors, IK driving

    def result(reached: bool, reason: str, cyc: Cycle) -> MoveResult:
        return MoveResult(reached, reason, cyc.present.copy(), cyc.tip, cyc.error, min_clear,
                          ctl.cycles - first, ctl.clock.now() - t_start, cyc.orientation_error)

    while True:
        cyc = ctl.cycle()
        min_clear = min(min_clear, cyc.clearance)
        if on_cycle is not None:
            on_cycle(cyc)
        if ctl.settled(tolerance):
            return result(True, "", cyc)
        progress = progress_error(ctl, cyc)
        if progress < best - max(tolerance * 0.1, 1e-6) or ctl.joint_path:
            best, best_at = min(best, progress), cyc.t
        if ctl.joint_path:
            errors.clear()
        else:
            errors.append(progress)
        at_rest = cyc.speed <= REST_SPEED
        creeping = (not planned and len(errors) > window
                    and cyc.clearance < ctl.settings.margin * CREEP_CLEARANCE
                    and progress > tolerance * CREEP_FAR
                    and errors[0] - progress < CREEP_PROGRESS * progress)
        if creeping:
            planned = True
            path = ctl.plan(tolerance, improve_on=cyc.error)
            errors.clear()
            if path is not None:
                ctl.joint_path = path
            else:
                no_path = True
            best_at = cyc.t
            continue
        if at_rest and cyc.t - best_at >= stall_s:
            why = why_not(ctl, cyc)
            if not planned:
                # Out of reach too: the local IK can come to rest folded behind an obstacle
                # far from the closest reachable pose; the planner finds the way there.
                planned = True
                path = ctl.plan(tolerance, improve_on=cyc.error)
                if path is not None:
                    ctl.joint_path = path
                    best_at = cyc.t
                    continue
                no_path = True
            if no_path and ctl.last_plan is not None and ctl.last_plan.cut_short:
                why = (f"{why}; the planner was cut short after {ctl.plan_time_limit_s:g} s "
                       "(wall clock) without a collision-free path")
            elif no_path and not why.startswith(("out of reach", "blocked by joint limits")):
                why = f"{why}; the planner found no collision-free path either"
            return result(False, why, cyc)
        if cyc.t - t_start >= timeout_s:
            return result(False, f"timed out after {timeout_s:g} s, {cyc.error * 1000:.1f} mm "
                          "from the target", cyc)


def why_not(ctl: Controller, cyc: Cycle) -> str:
    """Why the arm stopped short: out of reach, joint limits, an obstacle, or the IK stalled."""
    target = next((t for t in ctl.targets if t.position is not None), None)
    gap = f"{cyc.error * 1000:.1f} mm"
    if cyc.orientation_error > ctl.settings.orientation_tolerance:
        gap += f" and {cyc.orientation_error * 1000:.1f} mrad"
    arm = ctl.arm
    if target is not None:
        d = math.dist(target.position, arm.base)  # type: ignore[arg-type]
        beyond = d - arm.link_reach[target.link]
        if beyond > 0:
            where = ("stretched toward it" if cyc.error - beyond < 1e-3
                     else "at the closest collision-free pose found")
            return (f"out of reach: the target is {beyond * 1000:.1f} mm beyond the arm's "
                    f"reach; stopped {gap} from it, {where}")
    at_limit = np.isclose(cyc.command, ctl.lower, atol=1e-3) | np.isclose(
        cyc.command, ctl.upper, atol=1e-3)
    if np.any(at_limit):
        names = ", ".join(n for n, hit in zip(arm.names, at_limit, strict=True) if hit)
        return f"blocked by joint limits ({names}); stopped {gap} from the target"
    if ctl.obstacles and cyc.clearance < ctl.settings.margin * 1.5:
        return (f"blocked by an obstacle (clearance {cyc.clearance * 1000:.1f} mm); "
                f"stopped {gap} from the target")
    return f"stalled {gap} from the target (the IK made no more progress)"
