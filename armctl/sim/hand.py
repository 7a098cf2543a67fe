"""A scripted hand for the simulated servos: it turns the joints that have no torque.

Why: calibration asks a person to move each limp joint through its range by hand; on simulated
servos nobody can, so `armctl calibrate --port sim` would stop at "moved only 0 ticks". A `Hand`
stands in: once a servo has been limp (torque off, or Protocol 1.0 Torque Limit 0) for
``delay_s``, its shaft swings ``amplitude_rad`` either side of where it went limp, one swing every
``period_s``, until torque comes back (then the servo holds wherever the hand left it). Time is
the servo's clock, so on simulated time the result does not depend on the machine's speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Hand:
    """How the hand moves limp joints; ``ids`` None: every servo, else only those IDs."""

    amplitude_rad: float = 1.0
    period_s: float = 4.0
    delay_s: float = 1.0
    ids: frozenset[int] | None = None

    def __post_init__(self) -> None:
        for name in ("amplitude_rad", "period_s", "delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Hand.{name} must be a finite number >= 0, got {value}")
        if self.period_s <= 0:
            raise ValueError(f"Hand.period_s must be > 0, got {self.period_s}")
        if self.ids is not None:
            object.__setattr__(self, "ids", frozenset(self.ids))

    def moves(self, servo_id: int) -> bool:
        return self.ids is None or servo_id in self.ids

    def displacement(self, limp_s: float) -> float:
        """Radians from where the joint went limp, ``limp_s`` seconds ago (a sine, so it starts
        smoothly at 0 after the delay)."""
        if limp_s <= self.delay_s:
            return 0.0
        return self.amplitude_rad * math.sin(2 * math.pi * (limp_s - self.delay_s) / self.period_s)
