"""The fixed-rate controller: read, IK step, limit, write; one sync read and one sync write a cycle.

Every cycle at ``control.rate_hz``:

1. read the present positions (one GroupSyncRead); a joint outside its calibrated range stops.
   The read's instruction goes out first and its statuses are collected (and checked) after
   steps 2 and 3, which need none of them: on a bus the host computes while they travel;
2. take one IK step toward the current targets with the configured avoidance. The step starts
   from the last *command*, not the reading: the command is the smooth reference the servos track
   a few ticks behind, and stepping from it keeps servo lag and encoder noise out of the IK;
3. shape the motion (`armctl.control.motion`: Ruckig within max_speed, max_accel, max_jerk)
   and guard it: where the command would come to rest if it braked from the new state is kept
   outside the margin (the command brakes early enough, within the limits), and a step whose
   command or stopping point would close in on an obstacle past 0.8 of the margin is refused
   before it is sent: the command brakes from the last accepted state instead, within the
   limits, and `stop_reason` says why;
4. write the goals (one GroupSyncWrite, clamped by the HAL to the calibrated range) — this also
   feeds the bus watchdog — and append the cycle to the log.

The clock comes from the HAL: the wall clock on hardware, the simulated clock on ``--port sim``
(sleeping advances the simulated servos, so a ten-second move runs in milliseconds). Targets may
change between any two cycles (teleop, scripts, a UI): `set_targets` takes effect on the next
cycle.

The controller has one job, the cycle. The rest is in pieces of their own: the command's
jerk-limited motion (`motion`), rate keeping (`rate`), the planner's worker process
(`planner`), the log's records (`log`), the `move_to` state machine (`move`) and the JIT
warm-up (`warmup`).

Joint limits are one range everywhere: the intersection of the config's link limits and the
calibrated range. The IK, the planner and the guard all see an arm whose links carry that
range, so a target only the config's wider limits would allow is blocked at once instead of
chased.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import replace
from typing import Any, NamedTuple, Protocol

import numpy as np

from armctl.clock import Clock
from armctl.control.limits import MotionLimits
from armctl.control.log import CycleLog, cycle_record
from armctl.control.motion import Shaper, Step
from armctl.control.move import REST_SPEED, MoveResult, move_to
from armctl.control.planner import PLAN_TIME_LIMIT_S, Planner, PlannerWorker
from armctl.control.rate import LoopStats, Pacer
from armctl.control.safety import check_in_range, target_breach
from armctl.control.warmup import Clearance, Solver, planner_warmup, warm_cycle
from armctl.errors import ArmctlError, InputError, SafetyStop
from armctl.kinematics.fk import forward
from armctl.kinematics.free import split_errors
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.records import Result
from armctl.kinematics.settings import METHODS, SolverSettings
from armctl.kinematics.targets import Target, resolve_holds

# A command this far (rad, max-norm) from the reading means the servos are still catching up.
TRACKING_TOLERANCE = 0.01
# Steps whose command or stopping point would take the clearance below this fraction of the
# margin (and closer than the arm already is) are refused: the command brakes, within the limits,
# from the last accepted state, whose stopping point was checked when it was accepted. The
# avoidance keeps the full margin and the loop brakes before the stopping point cuts inside it;
# this guards every other case (avoidance off in teleop, a path that turned out unsafe).
GUARD_FRACTION = 0.8
# The servos' own Profile Velocity/Acceleration when the host shapes the motion: this much looser
# than the loop's limits, never off. The host's Ruckig stream is already time-optimal within the
# limits; with the same limits twice the servos' trapezoid re-plans to every new goal and never
# reaches speed, so the arm lags ~5 cycles behind the command and cuts inside the path whose
# clearance was checked. At 20x they track within about a cycle, while a goal that jumps (a
# guard refusal, a host that stalls and resumes) is still moved to at a bounded speed instead of
# at the motor's full one (Profile Velocity 0 would mean "as fast as it can", e-manual 112).
SERVO_PROFILE_SLACK = 20.0
# A planned path's waypoint is passed without stopping (when the lookahead finds it safe) once
# the rest of the segment is within this factor of the command's stopping distance.
BLEND_AT = 1.05
# The lookahead's horizon (s of arm time, counted in cycles): a turn must come to rest at the
# next waypoint within it, or the command lands on the waypoint as planned. It bounds the
# lookahead's host cost: ~17 µs a cycle looked ahead, once per waypoint.
LOOKAHEAD_S = 2.0


class Joints(Protocol):
    """What the controller needs of the HAL's joint-level arm (`armctl.hal.arm.JointArm`)."""

    clock: Clock
    last_present_ticks: np.ndarray | None
    last_goal_ticks: np.ndarray | None

    @property
    def bus_wait_s(self) -> float: ...

    @property
    def lower(self) -> np.ndarray: ...
    @property
    def upper(self) -> np.ndarray: ...
    def read_positions(self) -> np.ndarray: ...
    def request_positions(self) -> None: ...
    def collect_positions(self) -> np.ndarray: ...
    def write_goals(self, q: np.ndarray) -> np.ndarray: ...
    def prepare_goals(self, q: np.ndarray) -> np.ndarray: ...
    def send_goals(self) -> None: ...
    def enable(self) -> np.ndarray: ...
    def disable(self) -> None: ...
    def set_profile(self, max_speed: float, max_accel: float) -> None: ...
    def arm_watchdog(self, timeout_s: float) -> None: ...


def narrowed(arm: Arm, lower: np.ndarray, upper: np.ndarray) -> Arm:
    """`arm` with every link's limits replaced by `lower`..`upper`."""
    links = tuple(replace(link, lower=float(lo), upper=float(hi))
                  for link, lo, hi in zip(arm.links, lower.tolist(), upper.tolist(), strict=True))
    return replace(arm, links=links)


def make_solver(arm: Arm, obstacles: Sequence[Obstacle], settings: SolverSettings) -> Solver:
    """One IK iteration with the configured avoidance, as a function of (q, targets).

    `dls` under `constraint` avoidance with position targets (the common case) takes one
    iteration of the avoidance package's compiled loop (`constrained_iterate`, the one `solve`
    uses): the same step as `ik_step` with the constraint filter in ~55 µs instead of ~145.
    Everything else is `ik_step` with the step filter."""
    from armctl.kinematics.ik import ik_step

    step_filter = None
    if obstacles and settings.avoidance != "none":
        from armctl.kinematics.avoidance import make_step_filter

        step_filter = make_step_filter(arm, tuple(obstacles), settings)

    def solve(q: np.ndarray, targets: Sequence[Target]) -> np.ndarray:
        return ik_step(arm, q, targets, settings, step_filter)

    if step_filter is None or settings.avoidance != "constraint":
        return solve
    from armctl.kinematics.avoidance.fast import ConstrainedStep, supports
    from armctl.kinematics.clearance import geometry

    geo = geometry(arm, tuple(obstacles))
    # constrained_iterate(geo, q, targets, one).q, with its filter and workspaces kept
    step = ConstrainedStep(geo, replace(settings, max_iterations=1))
    supported: list[object] = [None, False]  # the last targets seen and whether `supports` them

    def solve_compiled(q: np.ndarray, targets: Sequence[Target]) -> np.ndarray:
        if targets is not supported[0]:  # the loop passes the same tuple every cycle
            supported[:] = [targets if isinstance(targets, tuple) else None,
                            supports(settings, targets)]
        if supported[1]:
            return step(q, targets)
        return solve(q, targets)

    return solve_compiled


def make_clearance(arm: Arm, obstacles: Sequence[Obstacle]) -> Clearance | None:
    """The arm's clearance from the obstacles as a function of q, or None without obstacles."""
    if not obstacles:
        return None
    from armctl.kinematics.clearance import clearance_at, geometry

    geo = geometry(arm, tuple(obstacles))
    return lambda q: clearance_at(geo, q)


def tip_errors(arm: Arm, q: np.ndarray,
               targets: Sequence[Target]) -> tuple[float, float, np.ndarray]:
    """The worst position error (m) and the worst orientation error (rad; 0 without an
    orientation target) at `q` — two quantities in two units, judged against their own
    tolerances — and the tip of the first target's link (of the last link without targets).
    One compiled FK (`fk.forward`), ~2 µs a cycle."""
    pose = forward(arm, q)
    position, orientation = split_errors(arm, q, targets, pose)
    tip = pose.tips[targets[0].link if targets else -1]
    return position, orientation or 0.0, tip.copy()


class Cycle(NamedTuple):
    """What one cycle saw and did."""

    index: int
    t: float  # clock time at the start of the cycle (s)
    present: np.ndarray  # rad
    command: np.ndarray  # rad, as sent (after the HAL's clamp)
    tip: np.ndarray  # present tip of the first target's link (m)
    error: float  # worst position error of the targets at the present pose (m)
    clearance: float  # of the command (m; inf without obstacles)
    present_clearance: float  # of the arm where it is (m; inf without obstacles)
    speed: float  # fastest commanded joint speed (rad/s)
    work_s: float  # host time spent in this cycle, bus included (s)
    timing: CycleTiming  # where that host time went
    orientation_error: float = 0.0  # worst orientation error at the present pose (rad)


class CycleTiming(NamedTuple):
    """Host time (s) of a cycle's parts, the public timing hook `armctl bench control` reads:
    the read and the write (HAL and bus), the IK step, the motion shaping (Ruckig), the
    clearance guard (the command and its stopping point). The rest of ``work_s`` is the loop's
    own (the present pose's error and clearance, the log). ``bus_wait_s``: the cycle's time on
    the bus, on the controller's clock (simulated on ``sim``): the time blocked waiting for it,
    and, when the statuses were still arriving after the command was ready, the read's whole
    round trip (the work done meanwhile hid behind the wire). It tells a bus-bound cycle from
    a host overrun (`armctl.control.rate`)."""

    read_s: float
    ik_s: float
    shape_s: float
    clearance_s: float
    write_s: float
    bus_wait_s: float = 0.0
    off_cpu_s: float = 0.0  # of the rest, the wall time the thread did not run (wall clock)


class Controller:
    """Drives a HAL joint arm toward targets at a fixed rate; see the module docstring.

    The public surface (CLI, teleop, a UI): `set_targets` / `set_tip_target` / `targets`,
    `hold` / `resume` / `holding`, `set_settings`, `enable_torque` / `disable_torque`, `cycle`
    / `run`, `move_to` / `plan_to` / `home`, `settled`, `stats` / `last`, `log_event`,
    `planner_ready`, `close`.
    """

    def __init__(
        self,
        joints: Joints,
        arm: Arm,
        obstacles: Sequence[Obstacle] = (),
        settings: SolverSettings | None = None,
        limits: MotionLimits | None = None,
        rate_hz: float = 100.0,
        *,
        clock: Clock | None = None,
        log: CycleLog | None = None,
        solver: Solver | None = None,
        clearance: Clearance | None = None,
        watchdog_s: float | None = 0.5,
        planner: Planner | None = None,
        plan_time_limit_s: float | None = PLAN_TIME_LIMIT_S,
        priority: int = 0,
        switchable: bool = False,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"control.rate_hz: must be > 0, got {rate_hz}")
        self.joints = joints
        self.lower = np.maximum(np.asarray(joints.lower, dtype=float), arm.lower)
        self.upper = np.minimum(np.asarray(joints.upper, dtype=float), arm.upper)
        self.config_arm = arm
        self.arm = narrowed(arm, self.lower, self.upper)
        self.obstacles = tuple(obstacles)
        self.settings = settings if settings is not None else SolverSettings()
        self.limits = limits if limits is not None else MotionLimits.of(arm.n, 1.5, 8.0)
        self.period = 1.0 / rate_hz
        self.clock: Clock = clock if clock is not None else joints.clock
        self.log = log
        self._solver = solver if solver is not None else make_solver(self.arm, self.obstacles,
                                                                      self.settings)
        self._clearance = clearance if clearance is not None else make_clearance(self.arm,
                                                                                 self.obstacles)
        self._custom_solver = solver is not None
        # a session whose user can switch the IK method (teleop `m`, the UI) warms every method
        # up: pinv's and sdls's kernels are their own specialisation, seconds of compiling that
        # must not happen inside a running loop
        self.switchable = switchable
        self.watchdog_s = watchdog_s
        self.refusals = 0  # commands refused by the clearance guard
        self.stop_reason = ""  # the last refusal, for the screen and the log
        self._planner: Planner = planner if planner is not None else PlannerWorker()
        # On a wall clock only: see `armctl.control.planner`.
        self.plan_time_limit_s = plan_time_limit_s
        self.last_plan: Result | None = None  # the planner's last answer (`cut_short` and all)
        self._shaper = Shaper(self.limits, self.period, self.lower, self.upper)
        # The path follower's lookahead copy, and the waypoints it tried and turned onto.
        self._lookahead = Shaper(self.limits, self.period, self.lower, self.upper)
        self._tried: np.ndarray | None = None
        self._blended: np.ndarray | None = None
        self._pacer = Pacer(self.clock, self.period, priority=priority)
        self.targets: tuple[Target, ...] = ()
        self.joint_path: list[np.ndarray] = []  # planner waypoints being followed, next first
        self.holding = True
        self.q_cmd: np.ndarray | None = None
        self.velocity = np.zeros(arm.n)
        self.last: Cycle | None = None
        self.cycles = 0
        self._started = False
        self._warmed = False
        self._warm_plan: Future[Result] | None = None  # the planner's warm-up, on a wall clock

    # --- targets and settings, changeable between any two cycles -------------------------------

    def set_targets(self, targets: Sequence[Target]) -> None:
        """New targets for the next cycle; a target point inside an obstacle is refused."""
        for t in targets:
            if t.position is not None and self.obstacles:
                why = target_breach(t.position, self.obstacles, self.settings.margin,
                                    float(self.arm.radii[t.link]))
                if why:
                    raise SafetyStop(f"refused: {why}; pick a point in free space")
        if self.q_cmd is not None:
            targets = resolve_holds(self.arm, self.q_cmd, targets)
        self.targets = tuple(targets)
        self.joint_path = []
        self.holding = not self.targets

    def set_tip_target(self, x: float, y: float, orientation: float | None = None) -> None:
        self.set_targets([Target(self.arm.n - 1, (float(x), float(y)), orientation)])

    def hold(self) -> None:
        """Stop where the command comes to rest (braking within the limits)."""
        self.holding = True

    def resume(self) -> None:
        self.holding = not self.targets

    def set_settings(self, settings: SolverSettings) -> None:
        """Switch IK method or avoidance on the fly (teleop `m`, `o`)."""
        self.settings = settings
        if not self._custom_solver:
            self._solver = make_solver(self.arm, self.obstacles, settings)

    # --- torque and start ----------------------------------------------------------------------

    def enable_torque(self) -> np.ndarray:
        """Torque on (no jump: the HAL sets goal := present), the servos' own profile set loose
        (`SERVO_PROFILE_SLACK`), then restart the command from where the arm is."""
        self.joints.enable()
        self.joints.set_profile(float(np.max(self.limits.max_speed)) * SERVO_PROFILE_SLACK,
                                float(np.max(self.limits.max_accel)) * SERVO_PROFILE_SLACK)
        return self.start()

    def disable_torque(self) -> None:
        """Torque off: the arm goes limp; the command then follows the arm (`follow`)."""
        self.hold()
        self.joints.disable()

    def start(self) -> np.ndarray:
        """Read where the arm is, make that the command (at rest), arm the bus watchdog; the
        first start also warms the kernels up and writes the log's start record."""
        q = np.asarray(self.joints.read_positions(), dtype=float)
        check_in_range(q, self.lower, self.upper, self.arm.names)
        self.follow(q)
        if not self._started:
            self._started = True
            self.warm_up()
            self.log_event("start", rate_hz=1.0 / self.period, joints=list(self.arm.names),
                           lower=self.lower, upper=self.upper, margin=self.settings.margin,
                           **self.limits.as_record())
        if self.watchdog_s:
            self.joints.arm_watchdog(self.watchdog_s)
        self._pacer.start()
        return q

    def follow(self, q: np.ndarray) -> None:
        """The command restarts at rest at `q` (the arm where a hand left it, torque off)."""
        self._shaper.reset(q)
        self.q_cmd = self._shaper.q
        self.velocity = np.zeros(self.arm.n)

    # --- the cycle ----------------------------------------------------------------------------

    def cycle(self) -> Cycle:
        """One read-step-shape-guard-write cycle, then wait for the next tick of the rate.

        The sync read goes out first and the command is computed while its statuses travel:
        the IK, the motion and the guard work on the command's own state, never on the reading,
        so on a bus the host's work hides behind the wire instead of following it (at 1 Mbaud
        the statuses of three servos take 450 µs; the command ~150). The statuses are then
        collected and checked (alerts, range) before the command is written: a fault still
        stops the writes in the cycle it is seen, and the log pairs each command with the
        reading taken just before it, as when the read came first. On simulated servos time
        stands still while the host computes, so the cycles are the same as in that order."""
        if self.q_cmd is None:
            self.start()
        assert self.q_cmd is not None
        joints = self.joints
        started = time.perf_counter()
        cpu_started = time.thread_time()
        t = self.clock.now()
        waited = joints.bus_wait_s
        joints.request_positions()
        t_sent = time.perf_counter()
        sent_at = self.clock.now()
        cpu_sent = time.thread_time()
        try:
            step, clearance, refused, t_ik, t_shape = self._command(t_sent)
            t_guard = time.perf_counter()
            sent = np.asarray(joints.prepare_goals(step.q), dtype=float)  # clamped, encoded
        except BaseException:
            # The statuses are read, not left on the port for the exit path's exchanges.
            with contextlib.suppress(ArmctlError):
                joints.collect_positions()
            raise
        t_prepared = time.perf_counter()
        before_collect = joints.bus_wait_s
        q = np.asarray(joints.collect_positions(), dtype=float)
        collected_at = self.clock.now()
        cpu_collected = time.thread_time()
        collect_wait = joints.bus_wait_s - before_collect
        check_in_range(q, self.lower, self.upper, self.arm.names)
        t_read = time.perf_counter()
        joints.send_goals()
        t_write = time.perf_counter()
        # The reference stays continuous: the servos get it rounded to ticks, but a slow start
        # (less than a tick per cycle) must still accelerate instead of rounding to nothing.
        self.q_cmd = step.q
        self.velocity = step.velocity
        error, orientation_error, tip = tip_errors(self.arm, q, self.targets)
        present_clearance = self._clearance(q) if self._clearance is not None else math.inf
        done = time.perf_counter()
        cpu = time.thread_time() - cpu_started
        bus_wait = joints.bus_wait_s - waited
        if collect_wait > 0:
            # The statuses were still on the wire when the command was ready: the request's
            # whole round trip was the bus's, and the host's work inside it was hidden behind
            # the wire (however long it took), so it did not make the cycle late.
            bus_wait += (collected_at - sent_at) - collect_wait
            cpu -= cpu_collected - cpu_sent
        # Of the host's part of the cycle, the time its thread did not run (another thread, the
        # kernel, or a virtual machine's host had the processor): thread_time leaves it out.
        off_cpu = 0.0 if self.clock.simulated else max(0.0, (done - started) - bus_wait - cpu)
        timing = CycleTiming((t_sent - started) + (t_read - t_prepared), t_ik - t_sent,
                             t_shape - t_ik, t_guard - t_shape,
                             (t_prepared - t_guard) + (t_write - t_read), bus_wait, off_cpu)
        cyc = Cycle(self.cycles, t, q, sent, tip, error, clearance, present_clearance,
                    max(abs(v) for v in self.velocity.tolist()), done - started, timing,
                    orientation_error)
        self.last = cyc
        if self.log is not None:
            self.log.write(cycle_record(cyc, self.targets, self.holding,
                                        self.stop_reason if refused else "",
                                        joints.last_present_ticks, joints.last_goal_ticks))
        self.cycles += 1
        self._pacer.wait(cyc.work_s, timing.bus_wait_s, timing.off_cpu_s)
        return cyc

    def _command(self, t0: float) -> tuple[Step, float, bool, float, float]:
        """This cycle's command from the command's own state (no reading needed): the IK step,
        the motion, the guard. Returns the step, its clearance, whether the guard refused the
        IK's step, and when the IK and the shaping ended (perf_counter; `t0` when it began)."""
        assert self.q_cmd is not None
        shaper = self._shaper
        before = shaper.state()
        braking = self.holding or not (self.targets or self.joint_path)
        if braking:
            t_ik = t0
            step = shaper.brake()
        elif self.joint_path:
            t_ik = t0
            step = self._follow(shaper)
        else:
            goal = np.asarray(self._solver(self.q_cmd, self.targets), dtype=float)
            t_ik = time.perf_counter()
            step = shaper.toward(goal)
        t_shape = time.perf_counter()
        clearance = math.inf
        refused = False
        if self._clearance is not None:
            clear = self._clearance
            clearance = clear(step.q)
            now = clear(self.q_cmd)
            # Where braking from this step would come to rest: the step is only as safe as the
            # stop it still allows. On a planned path that stop is on the segment, short of
            # its end (the brake is phase-synchronised), where the planner checked clearance.
            ahead = min(clearance, clear(shaper.stopping_point()))
            if not braking and ahead < self.settings.margin * GUARD_FRACTION and ahead < now:
                # The last resort, whatever the avoidance mode or the operator does: a step
                # whose command or stopping point closes in past the guard is refused before
                # it is sent, and the command brakes from the last accepted state instead,
                # within the limits, toward the stopping point that state was accepted with.
                shaper.restore(before)
                step = shaper.brake()
                clearance = clear(step.q)
                self._blended = None  # a path goes on from rest, on its straight segment
                self.refusals += 1
                refused = True
                self.stop_reason = (f"stopping {now * 1000:.1f} mm from an obstacle: the next "
                                    "command would have closed in further")
            elif not (braking or self.joint_path) and ahead < self.settings.margin \
                    and ahead < now:
                # The IK vetted the straight step to its goal; the jerk-limited command cannot
                # turn onto it at once and could carry the arm inside the margin. Keeping the
                # stopping point outside it makes the command brake (within the limits) early
                # enough, and the IK steers again from there.
                shaper.restore(before)
                step = shaper.brake()
                clearance = clear(step.q)
        return step, clearance, refused, t_ik, t_shape

    def _follow(self, shaper: Shaper) -> Step:
        """One cycle along the planned path, passing a waypoint without stopping where that is
        safe.

        Coming to rest at every waypoint costs about a third of a second each. So once the
        command starts braking for a waypoint (the rest of its segment no longer than where
        braking now would stop it), the loop looks ahead once: it runs a copy of the shaper
        from the command's state, turning toward the next waypoint (`Shaper.along` with
        ``blend``), cycle by cycle to rest there, and checks every sample the loop would send
        (clearance at least the margin) and its stopping point (outside the guard). Only when
        all are safe does the command turn at once; otherwise it lands on the waypoint as
        planned. The copy runs the same Ruckig calls on the same state as the loop will, so what
        was checked is what is sent, and the guard checks each cycle again regardless."""
        path = self.joint_path
        goal = path[0]
        step = shaper.along(goal, blend=goal is self._blended)
        if step.arrived:
            path.pop(0)
            return step
        if len(path) < 2 or goal is self._tried or self._clearance is None:
            return step
        if np.max(np.abs(step.velocity)) <= REST_SPEED:
            return step
        stop = shaper.stopping_point()
        if np.linalg.norm(goal - step.q) > BLEND_AT * np.linalg.norm(stop - step.q):
            return step
        self._tried = goal
        if self._safe_ahead(shaper.state(), path[1]):
            path.pop(0)
            self._blended = path[0]
        return step

    def _safe_ahead(self, state: tuple[list[float], list[float], list[float]],
                    goal: np.ndarray) -> bool:
        """Whether turning toward `goal` from `state` now keeps every command until rest there
        at least the margin from the obstacles and every stopping point outside the guard."""
        assert self._clearance is not None
        clear = self._clearance
        sim = self._lookahead
        sim.restore(state)
        margin = self.settings.margin
        for _ in range(max(1, round(LOOKAHEAD_S / self.period))):
            step = sim.along(goal, blend=True)
            if clear(step.q) < margin:
                return False
            if step.arrived:
                return True
            if clear(sim.stopping_point()) < margin * GUARD_FRACTION:
                return False
        return False

    def run(self, cycles: int) -> Cycle | None:
        """Run `cycles` cycles toward the current targets; the last one (None for 0)."""
        cyc = None
        for _ in range(cycles):
            cyc = self.cycle()
        return cyc

    def log_event(self, event: str, **fields: Any) -> None:
        """A non-cycle line in the log (start, stop, a plan, a mode change), flushed like the
        rest."""
        if self.log is not None:
            self.log.write({"t": round(self.clock.now(), 6), "event": event, **fields})

    # --- statistics and settling ---------------------------------------------------------------

    def stats(self) -> LoopStats:
        return self._pacer.stats()

    def settled(self, tolerance: float) -> bool:
        """At the target within `tolerance` (m; an orientation target within the solver's
        `orientation_tolerance`, rad), the command at rest and the servos caught up."""
        c = self.last
        if c is None or self.q_cmd is None:
            return False
        return (c.error <= tolerance
                and c.orientation_error <= self.settings.orientation_tolerance
                and c.speed <= REST_SPEED
                and float(np.max(np.abs(c.present - c.command))) <= TRACKING_TOLERANCE)

    def move_to(self, targets: Sequence[Target], tolerance: float, *, timeout_s: float = 30.0,
                stall_s: float = 0.5, plan: bool = True,
                on_cycle: Callable[[Cycle], None] | None = None) -> MoveResult:
        """Drive to `targets` until settled, stalled or out of time (`armctl.control.move`)."""
        return move_to(self, targets, tolerance, timeout_s=timeout_s, stall_s=stall_s,
                       plan=plan, on_cycle=on_cycle)

    def home_targets(self, q_home: Sequence[float]) -> list[Target]:
        """Every link tip at its place in pose `q_home`: pins every joint, and the IK (with
        avoidance) bends around obstacles on the way instead of swinging through them."""
        tips = forward(self.arm, np.asarray(q_home, dtype=float)).tips
        return [Target(i, (float(p[0]), float(p[1]))) for i, p in enumerate(tips)]

    def home(self, q_home: Sequence[float], tolerance: float, *,
             timeout_s: float = 30.0) -> MoveResult:
        """`move_to` the pose `q_home` (rad, link order)."""
        return self.move_to(self.home_targets(q_home), tolerance, timeout_s=timeout_s)

    # --- the planner ---------------------------------------------------------------------------

    def warm_up(self) -> None:
        """Compile (or load) the cycle's kernels at the arm's pose and, on a wall clock, start
        the planner's worker on a target behind an obstacle, so neither the first cycle nor the
        first plan pays for it (with `switchable`, nor the first switch to another IK method).
        Once; `start` calls it. A session on a simulated arm paced to the
        wall clock calls it before pinning that clock: a compile after would reach the servos as
        that much time without a goal, and their watchdog would trip."""
        if self._warmed:
            return
        self._warmed = True
        q = np.asarray(self.joints.read_positions(), dtype=float)
        warm_cycle(self.arm, q, self._solver, self._clearance)
        if self.switchable and not self._custom_solver:
            for method in METHODS:
                if method != self.settings.method:
                    warm_cycle(self.arm, q, make_solver(self.arm, self.obstacles, with_method(
                        self.settings, method=method)), None)
        if self.clock.simulated:
            return
        problem = planner_warmup(self.arm, self.obstacles, self.settings, q)
        if problem is not None:
            self._warm_plan = self._planner.submit(problem, self.plan_time_limit_s)

    @property
    def planner_ready(self) -> bool:
        """Whether the planner's worker has finished the warm-up plan `warm_up` gave it (True
        on simulated time and without one). Until then a process of its own keeps a core busy
        for a second or so (starting, loading its kernels, planning), which a measurement of
        the loop's rate should wait out (`armctl bench control`'s paced runs do)."""
        return self._warm_plan is None or self._warm_plan.done()

    def close(self) -> None:
        """Stop the planner's worker (a plan still running is abandoned) and give the thread
        its normal scheduling back."""
        self._pacer.stop()
        self._planner.close()

    def plan_to(self, targets: Sequence[Target], tolerance: float) -> bool:
        """Set `targets` and follow a planned collision-free joint path to them (then the IK
        settles); False (the IK alone then) when the planner finds none or nothing is in the way.
        """
        self.set_targets(targets)
        if not self.obstacles or self.settings.avoidance == "none":
            return False
        path = self.plan(tolerance)
        self.joint_path = path or []
        return path is not None

    def plan(self, tolerance: float, improve_on: float | None = None) -> list[np.ndarray] | None:
        """A collision-free joint path from the command to the targets, or None. With
        `improve_on` (the error where the arm stopped), a path to the closest reachable pose of
        an unreachable target counts too when it ends nearer than that. On a wall clock the loop
        keeps cycling (braking, holding, feeding the watchdog) while the planner thinks in its
        worker process, for at most `plan_time_limit_s` of wall time (then the result is
        `cut_short`: `last_plan` and the log's plan record say so); on simulated time it is
        computed in line, uncapped."""
        from armctl.kinematics.solve import Problem, solve

        assert self.q_cmd is not None
        start = np.clip(self.q_cmd, self.arm.lower, self.arm.upper)
        problem = Problem(self.arm, tuple(float(a) for a in start), self.targets,
                          replace(self.settings, tolerance=min(self.settings.tolerance,
                                                               tolerance * 0.5)),
                          self.obstacles, "move")
        if self.clock.simulated:
            result = solve(problem, path=True)
        else:
            future = self._planner.submit(problem, self.plan_time_limit_s)
            holding, self.holding = self.holding, True
            try:
                while not future.done():
                    self.cycle()
            finally:
                self.holding = holding
            result = future.result()
        self.last_plan = result
        self.log_event("plan", status=result.status, waypoints=0 if result.path is None
                       else len(result.path), cut_short=result.cut_short)
        nearer = (improve_on is not None and result.status == "unreachable"
                  and result.error < improve_on - max(tolerance, 1e-3))
        if (result.status != "reached" and not nearer) or result.path is None \
                or len(result.path) < 2:
            return None
        # The path starts where the command was when it was asked for: a command that has
        # moved on since (braking while the planner thought, or still moving) first comes to
        # rest and back to that start, along the motion the guard checked cycle by cycle.
        path = [np.asarray(q, dtype=float) for q in result.path[1:]]
        if not np.allclose(self.q_cmd, start) or np.any(self._shaper.velocity != 0):
            path.insert(0, start)
        return path


def with_method(settings: SolverSettings, method: str | None = None,
                avoidance: str | None = None) -> SolverSettings:
    """The same settings with another IK method and/or avoidance mode."""
    changes: dict[str, Any] = {}
    if method is not None:
        changes["method"] = method
    if avoidance is not None:
        changes["avoidance"] = avoidance
    return replace(settings, **changes)
