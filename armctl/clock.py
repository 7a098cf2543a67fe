"""One clock protocol for the HAL, the controller and the simulator (stdlib only: a leaf module).

Why: the controller must know whether time is real (a planner then thinks in a worker while the
loop keeps feeding the servos) or simulated (``sleep`` advances the servos instantly, so a plan
can simply be computed in line). That is a property of the clock, declared by it as
``simulated``, instead of guessed from the methods it happens to have.
"""

from __future__ import annotations

import sys
import time
from typing import ClassVar, Protocol, runtime_checkable

_PR_SET_TIMERSLACK = 29  # <linux/prctl.h>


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


def tight_timer_slack(ns: int = 1000) -> None:
    """Let the calling thread's sleeps end within ``ns`` of their deadline instead of up to
    50 µs late (prctl(2) PR_SET_TIMERSLACK; Linux only, a no-op elsewhere or if refused).

    Why: at 1 Mbaud a status packet lasts 150 µs and a 1 kHz cycle 1 ms; measured here, a
    0.3 ms sleep overshot by 67 µs (median) with the default slack and by 18 µs with 1 µs.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, int(ns), 0, 0, 0)
    except (OSError, AttributeError):
        pass


__all__ = ["Clock", "SteppedClock", "WallClock", "tight_timer_slack"]
