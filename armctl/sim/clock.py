"""Clocks for the simulated servos: a simulated one for tests, the wall clock for the pty.

Why: a ten-second move must take milliseconds in a test, and SDK timeouts must happen
deterministically without real waiting. Everything in `armctl.sim` asks a clock for ``now()``
(seconds) and integrates motion up to it; the controller advances a `SimClock` with ``sleep``.
"""

from __future__ import annotations

import time

# The one Clock protocol, shared with the HAL and the controller (re-exported here).
from armctl.clock import Clock as Clock


class SimClock:
    """Simulated time in seconds; ``sleep(dt)`` advances it instantly. Never goes backwards."""

    simulated = True

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)

    def now(self) -> float:
        return self._now

    def sleep(self, dt: float) -> None:
        if dt > 0:
            self._now += float(dt)

    def advance_to(self, t: float) -> None:
        """Jump forward to time ``t`` (no-op if ``t`` is in the past)."""
        if t > self._now:
            self._now = float(t)

    def __repr__(self) -> str:
        return f"SimClock(now={self._now:.6f})"


class WallClock:
    """Real monotonic time, for the pseudo-terminal transport where real tools talk to us."""

    simulated = False

    def __init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt)
