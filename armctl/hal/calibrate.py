"""The calibration procedure behind `armctl calibrate`: zero pose, safe range, direction.

Why: only the person at the arm knows where "straight" is and how far each joint may go. The
procedure asks through two plain callables (``ask(prompt) -> answer`` and ``say(text)``), so it
runs from a terminal, from a script piping answers on stdin, or from a test:

1. torque off; the servos' EEPROM position limits opened to the model's whole range (a stale
   range from an earlier calibration would otherwise refuse the direction check's moves);
2. "put the arm in its zero pose, press Enter": the zero ticks;
3. "move every joint through its whole safe range, press Enter": present positions are sampled
   while the user moves (every ``period_s``), their min/max per joint is the safe range;
4. per joint a small move away from the nearer limit, "did it turn counter-clockwise?": "n"
   flips the direction (the bus watchdog armed and fed meanwhile: a servo whose host dies
   mid-check stops);
5. torque off again; the caller writes the file atomically (`save_calibration`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from armctl.errors import ArmctlError, InputError
from armctl.hal.arm import JointArm
from armctl.hal.calibration import Calibration, JointCalibration

CHECK_MOVE_RAD = 0.15  # the direction check's move: clearly visible, far from any limit
MIN_RANGE_RAD = 0.2  # a joint that moved less than this was not moved through its range
CHECK_SPEED_RAD_S = 0.5  # profile of the check move: slow enough to watch, and to stop by hand
CHECK_ACCEL_RAD_S2 = 2.0
WATCHDOG_S = 0.5  # the bus watchdog while torque is on for the direction checks


def _answer(ask: Callable[[str], str], prompt: str) -> str:
    try:
        return ask(prompt)
    except EOFError:
        raise InputError(f"no answer to {prompt.strip()!r}: input ended; give one line per "
                         "prompt") from None


def _while_asking(arm: JointArm, ask: Callable[[str], str], prompt: str,
                  tick: Callable[[], None], period_s: float) -> str:
    """Ask (in a thread: the user answers while the arm is watched, and the main thread stays
    free for signals) and call ``tick`` every ``period_s`` until the answer comes."""
    done = threading.Event()
    outcome: dict[str, object] = {}

    def wait_for_answer() -> None:
        try:
            outcome["answer"] = _answer(ask, prompt)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread below
            outcome["error"] = exc
        finally:
            done.set()

    waiter = threading.Thread(target=wait_for_answer, name="calibrate-answer", daemon=True)
    waiter.start()
    while not done.is_set():
        tick()
        arm.clock.sleep(period_s)
        done.wait(0.0005)  # on simulated time, do not spin the CPU away from the user's thread
    waiter.join()
    error = outcome.get("error")
    if isinstance(error, BaseException):
        raise error
    return str(outcome["answer"])


def record_range(arm: JointArm, ask: Callable[[str], str], prompt: str,
                 period_s: float = 0.02, show: Callable[[str], None] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Min and max present ticks per joint, sampled until ``ask`` returns. ``show`` gets a
    one-line summary of the ranges so far, four times a second, for a live display."""
    lo = hi = arm.read_ticks()
    next_show = arm.clock.now()

    def sample() -> None:
        nonlocal lo, hi, next_show
        ticks = arm.read_ticks()
        lo, hi = np.minimum(lo, ticks), np.maximum(hi, ticks)
        if show is not None and arm.clock.now() >= next_show:
            next_show = arm.clock.now() + 0.25
            show("  ".join(f"{n} {a}..{b}" for n, a, b in zip(arm.links, lo, hi, strict=True)))

    _while_asking(arm, ask, prompt, sample, period_s)
    ticks = arm.read_ticks()
    return np.minimum(lo, ticks), np.maximum(hi, ticks)


def _fed_wait(arm: JointArm, seconds: float, period_s: float = 0.05) -> None:
    """Wait while feeding the bus watchdog (any instruction does: a read of the presents)."""
    end = arm.clock.now() + seconds
    while arm.clock.now() < end:
        arm.read_ticks()
        arm.clock.sleep(min(period_s, end - arm.clock.now()))


def _open_limits(arm: JointArm) -> None:
    """Position control mode and the model's whole range, for the direction check's moves."""
    for j in arm.calibration.joints:
        m = j.model
        for name, value in (("Operating Mode", 3), ("Min Position Limit", m.min_tick),
                            ("Max Position Limit", m.max_tick), ("CW Angle Limit", m.min_tick),
                            ("CCW Angle Limit", m.max_tick)):  # the last two: Protocol 1.0
            if m.has_item(name) and arm.bus.read(j.id, m.item(name)) != value:
                arm.bus.write(j.id, m.item(name), value, f"a write of {name}")


def _check_direction(arm: JointArm, joint: JointCalibration, ask: Callable[[str], str],
                     say: Callable[[str], None]) -> int:
    """Turn one joint a little (torque on that servo only, goal := present first), ask which
    way it went, put it back, torque off. Returns the confirmed direction."""
    m, sid = joint.model, joint.id
    torque, goal = m.item("Torque Enable"), m.item("Goal Position")
    present = arm.bus.read(sid, m.item("Present Position"), signed=True)
    step = max(1, round(CHECK_MOVE_RAD / m.rad_per_tick))
    up = present + step <= joint.max_tick  # ticks up: counter-clockwise if direction is +1
    target = present + step if up else present - step
    if not (joint.min_tick <= target <= joint.max_tick):
        raise InputError(f"joint {joint.link!r}: the safe range is too small to check the "
                         "direction; recalibrate and move it through its whole range")
    arm.bus.write(sid, goal, present)
    arm.bus.write(sid, torque, 1)
    arm.bus.write(sid, goal, target)
    _fed_wait(arm, 1.0)
    ccw_if_plus = "counter-clockwise" if up else "clockwise"
    try:
        reply = _while_asking(
            arm, ask, f"Joint {joint.link!r} (ID {sid}) just turned a little. Did it turn "
                      f"{ccw_if_plus} (seen from above, angles grow counter-clockwise)? [y/n] ",
            arm.read_ticks, 0.05).strip().lower()
    finally:
        arm.bus.write(sid, goal, present)
        _fed_wait(arm, 1.0)
        arm.bus.write(sid, torque, 0)
    if reply in ("y", "yes", ""):
        return 1
    if reply in ("n", "no"):
        say(f"  direction of {joint.link!r} flipped to -1")
        return -1
    raise InputError(f"answer {reply!r} for joint {joint.link!r}: expected y or n")


def calibrate(arm: JointArm, ask: Callable[[str], str], say: Callable[[str], None],
              period_s: float = 0.02, show: Callable[[str], None] | None = None) -> Calibration:
    """Walk the user through the procedure (module docstring); returns the new calibration.
    ``show``: live display of the ranges while the user moves the joints (see `record_range`)."""
    arm.disable()
    _open_limits(arm)
    say(f"Calibrating {arm.config.name}: {arm.n} joints ({', '.join(arm.links)}). Torque is off.")
    _answer(ask, "Put the arm in its zero pose (the first link along +x, every other link "
                 "straight along its parent), then press Enter. ")
    zero = arm.read_ticks()
    say("  zero: " + ", ".join(f"{n}={t}" for n, t in zip(arm.links, zero, strict=True)))
    lo, hi = record_range(arm, ask, "Move each joint by hand through its whole safe range "
                                    "(stay clear of obstacles and cables), then press Enter. ",
                          period_s, show)
    joints = []
    for j, z, a, b in zip(arm.calibration.joints, zero, lo, hi, strict=True):
        if (b - a) * j.model.rad_per_tick < MIN_RANGE_RAD:
            raise ArmctlError(f"joint {j.link!r} (ID {j.id}) moved only {int(b - a)} ticks; "
                             "move every joint through its whole safe range and run again")
        if not a <= z <= b:
            raise InputError(f"joint {j.link!r}: the zero pose (tick {int(z)}) is outside the "
                             f"range it moved through ({int(a)}..{int(b)}); run again")
        joints.append(JointCalibration(j.link, j.id, j.model, int(z), 1, int(a), int(b)))
        say(f"  {j.link}: range {int(a)}..{int(b)} ticks")
    control = arm.config.control
    arm.set_profile(min(CHECK_SPEED_RAD_S, control.max_speed),
                    min(CHECK_ACCEL_RAD_S2, control.max_accel))  # a gentle check move
    # Torque comes on for the checks: the bus watchdog stops a servo whose host died mid-check
    # (fed by the reads while the check waits for the user).
    arm.arm_watchdog(WATCHDOG_S)
    confirmed = []
    for j in joints:
        direction = _check_direction(arm, j, ask, say)
        confirmed.append(JointCalibration(j.link, j.id, j.model, j.zero_tick, direction,
                                          j.min_tick, j.max_tick))
    arm.disable()
    arm.disarm_watchdog()
    return Calibration(arm.config.name, tuple(confirmed))
