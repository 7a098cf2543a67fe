"""Keyboard teleop without a terminal: key handling, the session and the screen model.

The curses front end (`teleop_curses`) only turns key codes into the names below and paints the
lines `render` returns; everything a user sees or does is here, so it is tested without a
terminal. A key takes effect on the controller at once: the next cycle steps toward the new target.

Keys: arrows / WASD move the target by the step; ``+``/``-`` change the step; ``[``/``]`` turn
the tip orientation (arms with a spare joint); space holds/resumes; ``h`` homes; ``m`` cycles the
IK method; ``o`` toggles avoidance; ``t`` toggles torque; ``q`` quits.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from armctl.control.ascii_art import LEGEND, draw
from armctl.control.loop import Controller, Cycle, with_method
from armctl.errors import SafetyStop
from armctl.hal.arm import ServoStatus
from armctl.kinematics.fk import forward
from armctl.kinematics.model import Arm
from armctl.kinematics.settings import METHODS
from armctl.kinematics.targets import Target

STEPS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05)  # metres per key press
TURN = math.radians(5)  # orientation change per [ or ]
MOVES = {"up": (0, 1), "w": (0, 1), "down": (0, -1), "s": (0, -1),
         "left": (-1, 0), "a": (-1, 0), "right": (1, 0), "d": (1, 0)}
KEYS = (*MOVES, "+", "-", "[", "]", " ", "h", "m", "o", "t", "q")
# Clamp targets this far inside the outer reach: a fully stretched arm is singular.
WORKSPACE_INSET = 0.98
# Servo temperature/voltage/errors are polled this often: a poll is ~7 reads per servo (about
# 25 ms for 3 servos at 1 Mbaud), so it costs the loop a few cycles each time it runs.
STATUS_EVERY_S = 1.0


def has_spare_joint(arm: Arm) -> bool:
    """A position target takes two joints; a third on the tip's chain can set its orientation."""
    return int(arm.ancestors[-1].sum()) >= 3


def clamp_to_workspace(arm: Arm, point: tuple[float, float]) -> tuple[tuple[float, float], bool]:
    """The nearest point of the tip's reachable annulus (ignoring limits), and whether it moved."""
    chain = arm.ancestors[-1]
    lengths = arm.lengths[chain]
    outer = float(lengths.sum()) * WORKSPACE_INSET
    inner = max(0.0, 2 * float(lengths.max()) - float(lengths.sum()))
    bx, by = arm.base
    dx, dy = point[0] - bx, point[1] - by
    r = math.hypot(dx, dy)
    if inner <= r <= outer:
        return (float(point[0]), float(point[1])), False
    if r == 0.0:
        dx, dy, r = 1.0, 0.0, 1.0
    scale = (outer if r > outer else inner * 1.02) / r
    return (bx + dx * scale, by + dy * scale), True


@dataclass(frozen=True)
class TeleopState:
    """What the operator has asked for."""

    target: tuple[float, float]
    orientation: float | None = None
    step_index: int = 2
    held: bool = False
    torque: bool = True
    quit: bool = False
    message: str = ""

    @property
    def step(self) -> float:
        return STEPS[self.step_index]


class Teleop:
    """A teleop session on a controller: keys in, cycles run, a view out."""

    def __init__(self, controller: Controller, home: Sequence[float],
                 status: Callable[[], Sequence[ServoStatus]] | None = None,
                 tolerance: float = 1e-3) -> None:
        self.c = controller
        self.tolerance = tolerance
        self.arm = controller.arm
        self.home_q = np.asarray(home, dtype=float)
        self._base_settings = controller.settings
        self._status_fn = status
        self.servos: tuple[ServoStatus, ...] = ()
        self._status_at = -math.inf
        q = controller.start() if controller.q_cmd is None else controller.q_cmd
        pose = forward(self.arm, q)
        tip = (float(pose.tips[-1, 0]), float(pose.tips[-1, 1]))
        orient = float(pose.angles[-1]) if has_spare_joint(self.arm) else None
        self.state = TeleopState(tip, orient, message="ready: arrows/WASD move, q quits")
        self.keys_handled = 0
        self._apply()

    # --- keys ----------------------------------------------------------------------------------

    def press(self, key: str) -> None:
        """Handle one key; the controller sees the result before its next cycle."""
        self.keys_handled += 1
        s = self.state
        if key in MOVES:
            dx, dy = MOVES[key]
            wanted = (s.target[0] + dx * s.step, s.target[1] + dy * s.step)
            point, clamped = clamp_to_workspace(self.arm, wanted)
            msg = (f"target clamped to the workspace at ({point[0]:+.3f}, {point[1]:+.3f})"
                   if clamped else "")
            self._retarget(replace(s, target=point, held=False, message=msg))
        elif key in ("+", "=", "-", "_"):
            up = key in ("+", "=")
            i = min(s.step_index + 1, len(STEPS) - 1) if up else max(s.step_index - 1, 0)
            self.state = replace(s, step_index=i, message=f"step {STEPS[i] * 1000:g} mm")
        elif key in ("[", "]"):
            if s.orientation is None:
                self.state = replace(s, message="no spare joint: the tip orientation is not free")
            else:
                turn = TURN if key == "[" else -TURN
                self._retarget(replace(s, orientation=s.orientation + turn, held=False,
                                       message=f"tip orientation "
                                       f"{math.degrees(s.orientation + turn):.0f}°"))
        elif key == " ":
            self.state = replace(s, held=not s.held, message="holding" if not s.held
                                 else "moving")
            self._apply()
        elif key == "h":
            self._home()
        elif key == "m":
            i = (METHODS.index(self.c.settings.method) + 1) % len(METHODS)
            self.c.set_settings(with_method(self.c.settings, method=METHODS[i]))
            self.state = replace(s, message=f"IK method {METHODS[i]}")
        elif key == "o":
            configured = self._base_settings.avoidance
            on = self.c.settings.avoidance != "none"
            mode = "none" if on else (configured if configured != "none" else "constraint")
            self.c.set_settings(with_method(self.c.settings, avoidance=mode))
            self.state = replace(s, message=f"avoidance {mode}")
        elif key == "t":
            self._torque(not s.torque)
        elif key == "q":
            self.state = replace(s, quit=True, message="quitting")

    def _retarget(self, new: TeleopState) -> None:
        """Take a new target, or keep the old one (and say why) when it is refused."""
        old = self.state
        self.state = new
        if not self._apply():
            self.state = replace(old, message=self.state.message)
            self._apply()

    def _apply(self) -> bool:
        """Hand the state to the controller; a target too close to an obstacle is refused: the
        arm then holds where it is and the message says why (False)."""
        s = self.state
        try:
            self.c.set_targets([Target(self.arm.n - 1, s.target, s.orientation)])
        except SafetyStop as exc:
            self.c.set_targets([])  # no target: the loop holds the arm where it is
            self.state = replace(s, message=str(exc))
            return False
        if s.held or not s.torque:
            self.c.hold()
        else:
            self.c.resume()
        return True

    def _home(self) -> None:
        pose = forward(self.arm, self.home_q)
        try:
            planned = self.c.plan_to(self.c.home_targets(self.home_q), self.tolerance)
        except SafetyStop as exc:
            self.state = replace(self.state, message=str(exc))
            return
        tip = (float(pose.tips[-1, 0]), float(pose.tips[-1, 1]))
        orient = float(pose.angles[-1]) if self.state.orientation is not None else None
        self.state = replace(self.state, target=tip, orientation=orient, held=False,
                             message="homing along a planned path" if planned else "homing")
        if self.state.torque:
            self.c.resume()

    def _torque(self, on: bool) -> None:
        if on:
            # The command restarts from where the arm was left by hand, and so does the target:
            # torque on holds the arm there instead of swinging back to the old target.
            q = self.c.enable_torque()
            pose = forward(self.arm, q)
            tip = (float(pose.tips[-1, 0]), float(pose.tips[-1, 1]))
            orient = float(pose.angles[-1]) if self.state.orientation is not None else None
            self.state = replace(self.state, torque=True, held=False, target=tip,
                                 orientation=orient, message="torque on: holding here")
        else:
            self.c.disable_torque()
            self.state = replace(self.state, torque=False, held=True,
                                 message="torque off: the arm can be moved by hand")
        self._apply()

    # --- cycles --------------------------------------------------------------------------------

    def tick(self) -> Cycle:
        refused = self.c.refusals
        cyc = self.c.cycle()
        if self.c.refusals > refused:
            self.state = replace(self.state, message=self.c.stop_reason)
        if not self.state.torque:
            # Follow the arm as it is moved by hand, so torque on does not jump.
            self.c.follow(cyc.present)
        if self._status_fn is not None and cyc.t - self._status_at >= STATUS_EVERY_S:
            self._status_at = cyc.t
            self.servos = tuple(self._status_fn())
        return cyc


def servo_line(s: ServoStatus) -> str:
    """One servo's health line (the HAL's `ServoStatus`), as teleop's screen and the browser UI
    show it."""
    err = ",".join(s.hardware_errors) if s.hardware_errors else "ok"
    if s.load_percent is not None:
        effort = f"load {s.load_percent:+4.0f}%"
    elif s.current_ma is not None:
        effort = f"{s.current_ma:+5.0f} mA"
    else:
        effort = ""
    return f"id {s.id} {s.temperature_c:3.0f}°C {s.voltage_v:4.1f}V {effort} {err}"


def render(t: Teleop, width: int = 80, height: int = 24) -> list[str]:
    """The whole screen as lines (the screen model): art on the left, numbers on the right
    (below the art on a terminal narrower than 78 columns)."""
    c = t.c
    cyc = c.last
    q = cyc.present if cyc is not None else (c.q_cmd if c.q_cmd is not None
                                              else np.zeros(t.arm.n))
    s = t.state
    side = 38 if width >= 78 else 0
    tip = forward(t.arm, q).tips[-1]
    # The ticks the last cycle read (the HAL keeps them): converting the angle back would clamp
    # a joint just past its limit into the range on the very screen meant to show it.
    read = getattr(c.joints, "last_present_ticks", None) if cyc is not None else None
    ticks = getattr(c.joints, "ticks", None)
    tick_vals = (list(read) if read is not None
                 else list(ticks(q)) if ticks is not None else [None] * t.arm.n)
    stats = c.stats()
    info = [
        "armctl teleop",
        f"target ({s.target[0]:+.3f}, {s.target[1]:+.3f}) m",
        f"tip    ({tip[0]:+.3f}, {tip[1]:+.3f}) m",
        f"error  {cyc.error * 1000:6.1f} mm" if cyc is not None else "error  -",
    ]
    if s.orientation is not None:
        info.append(f"orient {math.degrees(s.orientation):+6.1f}°  ([ ] turn)")
    info.append("joint      deg    ticks")
    for name, a, tk in zip(t.arm.names, q, tick_vals, strict=True):
        info.append(f" {name[:8]:<8}{math.degrees(a):+7.1f}  {tk if tk is not None else '-':>6}")
    clearance = cyc.present_clearance if cyc is not None else math.inf
    info += [
        f"clearance {clearance * 1000:6.1f} mm" if math.isfinite(clearance)
        else "clearance  (no obstacles)",
        f"loop {stats.rate_hz:6.1f} Hz  worst {stats.worst_cycle_s * 1000:.2f} ms",
        f"step {s.step * 1000:g} mm  ik {c.settings.method}  avoid {c.settings.avoidance}",
        f"torque {'on' if s.torque else 'OFF'}  {'HOLD' if s.held else 'moving'}",
    ]
    info += [servo_line(sv) for sv in t.servos]
    art_w = max(10, width - side - 1)
    art_h = max(6, height - 3) if side else max(4, height - 3 - len(info))
    art = draw(t.arm, q, c.obstacles, s.target, art_w, art_h)
    if side:
        lines = [art[i] + " " + (info[i] if i < len(info) else "")[:side] for i in range(art_h)]
    else:
        lines = art + info
    lines.append(LEGEND[:width])
    lines.append("keys: arrows/wasd move  +/- step  [ ] turn  space hold  h home  m method  "
                 "o avoid  t torque  q quit"[:width])
    lines.append(s.message[:width])
    return [line[:width].ljust(width) for line in lines[:height]]


def run_session(t: Teleop, keys: Callable[[], Sequence[str]],
                draw_screen: Callable[[Teleop], None] | None = None,
                redraw_every: int = 4, max_cycles: int | None = None) -> int:
    """The teleop loop: each cycle take the pending keys, run a cycle, redraw every few cycles
    (every 4 at 100 Hz = 25 Hz). Returns the number of cycles run."""
    cycles = 0
    while not t.state.quit and (max_cycles is None or cycles < max_cycles):
        for key in keys():
            t.press(key)
            if t.state.quit:
                break
        if t.state.quit:
            break
        t.tick()
        cycles += 1
        if draw_screen is not None and cycles % redraw_every == 0:
            draw_screen(t)
    return cycles
