"""The command's motion: a jerk-limited online trajectory (Ruckig) toward each cycle's goal.

Why: the IK says *where* the joints should go next; how they get there decides whether the arm
moves smoothly. Every cycle the goal (the IK's step, a planner waypoint, a stop) goes to Ruckig
(Berscheid & Kröger 2021, "Jerk-limited Real-time Trajectory Generation with Arbitrary Target
States", the online trajectory generator robot controllers use) with the command's current
position, velocity and acceleration, and the next sample of the time-optimal trajectory that
respects ``max_speed``, ``max_accel`` and ``max_jerk`` per joint is the command. A goal that
changes every cycle (teleop keys, the IK's moving step) is followed from the state the command
is in, so velocity and acceleration never jump and no limit is ever exceeded.

Three ways to follow a goal:

- `toward(goal)`: the IK's goal, per joint (time-synchronised: every joint arrives together);
- `along(goal)`: a planner waypoint: one Ruckig trajectory of the distance along the straight
  joint-space segment to it (with the limits of the joint that binds first along that
  direction), so the command stays exactly on the segment the planner checked for clearance;
  with ``blend``, the next waypoint from the motion the command has, without stopping;
- `brake()`: come to rest as fast as the limits allow (the velocity interface: no going back to
  the position where the stop was asked for).

The only way around the limits is `reset(q)`: torque coming back on, or an arm moved by hand.
Even the clearance guard's last-resort stop is a `brake` (see `armctl.control.loop`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from armctl.control.limits import MotionLimits
from armctl.errors import SafetyStop

# At rest, for starting a path segment: below a tick's worth of motion in an hour.
REST_V = 1e-6  # rad/s
REST_A = 1e-4  # rad/s^2


class Step(NamedTuple):
    """This cycle's command, the joint velocity and acceleration it implies, and whether the
    goal is reached (command at rest on it)."""

    q: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    arrived: bool


class Shaper:
    """The command's state (position, velocity, acceleration) and Ruckig stepping it one cycle
    of ``dt`` at a time, inside the joint range ``lower``..``upper``."""

    def __init__(self, limits: MotionLimits, dt: float, lower: np.ndarray,
                 upper: np.ndarray) -> None:
        n = len(limits.max_speed)
        self.limits = limits
        self.dt = dt
        self.lower, self.upper = lower.tolist(), upper.tolist()
        self._otg = Ruckig(n, dt)
        self._in = InputParameter(n)
        self._out = OutputParameter(n)
        self._in.max_velocity = limits.max_speed.tolist()
        self._in.max_acceleration = limits.max_accel.tolist()
        self._in.max_jerk = limits.max_jerk.tolist()
        self._zero = [0.0] * n
        # The segment `along` is on: its start, unit direction, length, goal, and the 1-D
        # trajectory of the distance travelled along it.
        self._seg: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None = None
        self._goal: np.ndarray | None = None  # a blended waypoint, followed per joint
        self._brake_otg = Ruckig(n)
        self._brake_in = InputParameter(n)
        self._brake_in.max_velocity = self._in.max_velocity
        self._brake_in.max_acceleration = self._in.max_acceleration
        self._brake_in.max_jerk = self._in.max_jerk
        self._brake_in.control_interface = ControlInterface.Velocity
        self._brake_in.synchronization = Synchronization.Phase
        self._brake_traj = Trajectory(n)
        self._otg1 = Ruckig(1, dt)
        self._in1 = InputParameter(1)
        self._out1 = OutputParameter(1)
        self.reset(np.zeros(n))

    def reset(self, q: np.ndarray) -> None:
        """The command at rest at `q` (start, torque back on, an arm moved by hand)."""
        self._q = np.clip(np.asarray(q, dtype=float), self.lower, self.upper).tolist()
        self._v = list(self._zero)
        self._a = list(self._zero)
        self._seg = self._goal = None

    def state(self) -> tuple[list[float], list[float], list[float]]:
        """The command's position, velocity and acceleration, to `restore` after a step that
        turned out unwanted (the loop's clearance check)."""
        return self._q, self._v, self._a

    def restore(self, state: tuple[list[float], list[float], list[float]]) -> None:
        self._q, self._v, self._a = state
        self._seg = self._goal = None

    def stopping_point(self) -> np.ndarray:
        """Where the command would come to rest if it braked from now on (`brake`): the loop
        keeps that point, not only the next command, outside the obstacles' margin, so it starts
        braking early enough to stop short of it within the limits."""
        inp = self._brake_in
        inp.current_position = self._q
        inp.current_velocity = self._v
        inp.current_acceleration = self._a
        inp.target_velocity = self._zero
        inp.target_acceleration = self._zero
        inp.synchronization = Synchronization.Phase
        try:
            result = self._brake_otg.calculate(inp, self._brake_traj)
        except RuckigError:  # as in `_update`: phase synchronisation failed, time does not
            inp.synchronization = Synchronization.Time
            try:
                result = self._brake_otg.calculate(inp, self._brake_traj)
            except RuckigError:
                result = Result.Error
        if result not in (Result.Working, Result.Finished):
            return np.array(self._q)
        end = self._brake_traj.at_time(self._brake_traj.duration)[0]
        return np.clip(end, self.lower, self.upper)

    @property
    def q(self) -> np.ndarray:
        return np.array(self._q)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self._v)

    def toward(self, goal: np.ndarray) -> Step:
        self._seg = self._goal = None
        return self._update(goal, Synchronization.Time, ControlInterface.Position)

    def along(self, goal: np.ndarray, *, blend: bool = False) -> Step:
        """A planner's segment to `goal`: from rest, one Ruckig trajectory of the distance along
        the straight joint-space segment (with the limits of the joint that binds first along
        that direction), so the command stays exactly on the segment the planner checked and
        lands on its end. A new goal asked for on the move first brakes to rest, within the
        limits, unless `blend`: then the command turns toward the goal from the motion it has
        (a waypoint passed without stopping; the caller has checked that curve ahead,
        `Controller`'s lookahead) and follows it per joint, time-synchronised."""
        goal = np.clip(goal, self.lower, self.upper)
        if blend and not np.array_equal(self._goal, goal) and (
                self._seg is None or not np.array_equal(self._seg[3], goal)):
            self._seg = None
            self._goal = goal
        if self._goal is not None and np.array_equal(self._goal, goal):
            step = self._update(goal, Synchronization.Time, ControlInterface.Position)
            if step.arrived:
                self._goal = None
                self._q = goal.tolist()
                return step._replace(q=goal.copy())
            return step
        seg = self._seg
        if seg is None or not np.array_equal(seg[3], goal):
            if max(map(abs, self._v)) > REST_V or max(map(abs, self._a)) > REST_A:
                # A segment starts from rest: a path asked for on the move (teleop's home, say)
                # first brakes, within the limits, instead of dropping the motion across it.
                step = self.brake()
                if not step.arrived:
                    return step._replace(arrived=False)
            self._v, self._a = list(self._zero), list(self._zero)
            start = np.array(self._q)
            d = goal - start
            length = float(np.linalg.norm(d))
            if length < 1e-12:
                self._v, self._a = list(self._zero), list(self._zero)
                return Step(goal, np.zeros(len(d)), np.zeros(len(d)), True)
            u = d / length
            seg = self._seg = (start, u, length, goal)
            moving = np.abs(u) > 1e-12
            lim = self.limits
            inp = self._in1
            inp.max_velocity = [float(np.min(lim.max_speed[moving] / np.abs(u[moving])))]
            inp.max_acceleration = [float(np.min(lim.max_accel[moving] / np.abs(u[moving])))]
            inp.max_jerk = [float(np.min(lim.max_jerk[moving] / np.abs(u[moving])))]
            inp.current_position = [0.0]
            inp.current_velocity = [0.0]
            inp.current_acceleration = [0.0]
            inp.target_position = [length]
            inp.target_velocity = [0.0]
            inp.target_acceleration = [0.0]
        start, u, length, goal = seg
        result = self._otg1.update(self._in1, self._out1)
        if result not in (Result.Working, Result.Finished):
            raise SafetyStop(f"the motion generator refused the next step ({result.name}); "
                             "check control.max_speed, max_accel and max_jerk")
        out = self._out1
        out.pass_to_input(self._in1)
        if result == Result.Finished:
            self._q, self._v, self._a = goal.tolist(), list(self._zero), list(self._zero)
            self._seg = None
            return Step(goal.copy(), np.zeros(len(u)), np.zeros(len(u)), True)
        q = start + out.new_position[0] * u
        v = out.new_velocity[0] * u
        a = out.new_acceleration[0] * u
        self._q, self._v, self._a = q.tolist(), v.tolist(), a.tolist()
        return Step(q, v, a, False)

    def brake(self) -> Step:
        """Phase-synchronised: a command moving along a straight line (a planner's segment)
        stops on that line, at the point `stopping_point` predicted, never further than the
        segment's end that its own trajectory was braking for. (Where the joints' limits make
        that impossible, Ruckig falls back to time synchronisation: the guard still checks the
        stopping point it predicts.)"""
        self._seg = self._goal = None
        return self._update(None, Synchronization.Phase, ControlInterface.Velocity)

    def _update(self, goal: np.ndarray | None, sync: Synchronization,
                interface: ControlInterface) -> Step:
        inp, out = self._in, self._out
        inp.current_position = self._q
        inp.current_velocity = self._v
        inp.current_acceleration = self._a
        inp.synchronization = sync
        inp.control_interface = interface
        if goal is None:
            inp.target_velocity = self._zero
        else:
            lo, hi = self.lower, self.upper
            inp.target_position = [min(max(g, lo[i]), hi[i]) for i, g in enumerate(goal.tolist())]
            inp.target_velocity = self._zero
        inp.target_acceleration = self._zero
        try:
            result = self._otg.update(inp, out)
        except RuckigError:
            # Ruckig's phase synchronisation can fail numerically on a state it could brake
            # from (seen: a brake at the joint limits); it then raises instead of falling back.
            # Time synchronisation keeps every limit too, it only leaves the straight line.
            inp.synchronization = Synchronization.Time
            try:
                result = self._otg.update(inp, out)
            except RuckigError:
                result = Result.Error
        if result not in (Result.Working, Result.Finished):
            raise SafetyStop(f"the motion generator refused the next step ({result.name}); "
                             "check control.max_speed, max_accel and max_jerk")
        q = out.new_position
        lo, hi = self.lower, self.upper
        self._q = [min(max(a, lo[i]), hi[i]) for i, a in enumerate(q)]
        self._v = list(out.new_velocity)
        self._a = list(out.new_acceleration)
        return Step(np.array(self._q), np.array(self._v), np.array(self._a),
                    result == Result.Finished)
