"""One clock protocol for the HAL, the controller and the simulator (stdlib only: a leaf module).

Why: the controller must know whether time is real (a planner then thinks in a worker while the
loop keeps feeding the servos) or simulated (``sleep`` advances the servos instantly, so a plan
can simply be computed in line). That is a property of the clock, declared by it as
``simulated``, instead of guessed from the methods it happens to have.
"""

from __future__ import annotations

import time
from typing import ClassVar, Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Seconds from ``now()``; ``sleep(dt)`` waits (or, simulated, advances) ``dt`` seconds."""

    simulated: ClassVar[bool]

    def now(self) -> float: ...

    def sleep(self, dt: float) -> None: ...


class SteppedClock(Clock, Protocol):
    """A simulated clock that can also jump to a time (the simulator's `SimClock`)."""

    def advance_to(self, t: float) -> None: ...


class WallClock:
    """Real monotonic time: hardware, and the simulator behind a pty."""

    simulated: ClassVar[bool] = False

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt)


__all__ = ["Clock", "SteppedClock", "WallClock"]
