"""Rate keeping: a deadline every period on the controller's clock, overruns counted not burst.

Why its own piece: the cycle does the work, this decides when the next one starts and how well
the rate was kept (`LoopStats`), on the wall clock or the simulated one alike.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from armctl.clock import Clock, realtime_scheduling, tight_timer_slack


class LoopStats(NamedTuple):
    """How well the loop kept its rate: achieved rate over the run, worst cycle and overruns."""

    cycles: int
    elapsed_s: float
    rate_hz: float
    worst_cycle_s: float
    median_cycle_s: float
    overruns: int
    realtime: bool = False  # the loop's thread ran under SCHED_FIFO (`control.realtime_priority`)


class Pacer:
    """Deadlines ``period`` apart from `start`; `wait` sleeps until the next one. A cycle that
    ran past its deadline is an overrun: the next cycle starts at once and the deadlines restart
    from it, so missed ticks are neither made up in a burst of back-to-back cycles nor waited
    out (waiting for the next tick of the old grid would idle the bus for most of a period after
    every slightly late cycle and halve the rate; ROS's ``Rate::sleep`` resets the same way)."""

    def __init__(self, clock: Clock, period: float, *, priority: int = 0) -> None:
        self.clock = clock
        self.period = period
        self.priority = priority
        self.overruns = 0
        self.realtime = False  # whether the loop's thread runs under SCHED_FIFO now
        self._restore: Callable[[], None] | None = None
        self._t0 = clock.now()
        self._deadline = self._t0
        self._work: list[float] = []

    def start(self) -> None:
        """Restart the deadlines from now. On the wall clock the calling thread's sleeps are
        also made to end within 1 µs of the deadline (`tight_timer_slack`), not up to 50 µs
        late: at 1 kHz the default slack alone is 5 % of a period; and with a ``priority``
        (``control.realtime_priority``) the thread runs under SCHED_FIFO where the system
        allows it (`realtime_scheduling`), until `stop`."""
        if not self.clock.simulated:
            tight_timer_slack()
            if self._restore is None:
                self._restore = realtime_scheduling(self.priority)
                self.realtime = self._restore is not None
        self._t0 = self.clock.now()
        self._deadline = self._t0

    def stop(self) -> None:
        """The thread's scheduling as it was before `start` (the loop is over)."""
        restore, self._restore = self._restore, None
        self.realtime = False
        if restore is not None:
            restore()

    def wait(self, work_s: float) -> None:
        """Count the cycle that took ``work_s`` of host time and sleep until the next tick."""
        self._work.append(work_s)
        self._deadline += self.period
        now = self.clock.now()
        if now > self._deadline:
            self.overruns += 1
            self._deadline = now
            return
        self.clock.sleep(self._deadline - now)

    def stats(self) -> LoopStats:
        cycles = len(self._work)
        elapsed = self.clock.now() - self._t0
        rate = cycles / elapsed if elapsed > 0 else 0.0
        work = np.asarray(self._work) if self._work else np.zeros(1)
        return LoopStats(cycles, elapsed, rate, float(work.max()), float(np.median(work)),
                         self.overruns, self.realtime)
