"""Rate keeping: a deadline every period on the controller's clock, overruns counted not burst.

Why its own piece: the cycle does the work, this decides when the next one starts and how well
the rate was kept (`LoopStats`), on the wall clock or the simulated one alike.
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from armctl.clock import Clock, awake_cores, realtime_scheduling, tight_timer_slack


class LoopStats(NamedTuple):
    """How well the loop kept its rate: achieved rate over the run, worst cycle, the cycles
    the host made late (``overruns``) and those the bus did (``bus_bound``; see `Pacer`)."""

    cycles: int
    elapsed_s: float
    rate_hz: float
    worst_cycle_s: float
    median_cycle_s: float
    overruns: int
    realtime: bool = False  # the loop's thread ran under SCHED_FIFO (`control.realtime_priority`)
    bus_bound: int = 0
    awake: bool = False  # the cores were kept out of their sleep states (`awake_cores`)
    stalled: int = 0  # late cycles the loop's thread spent off the processor (see `Pacer`)


class Pacer:
    """Deadlines ``period`` apart from `start`; `wait` sleeps until the next one. A cycle that
    ran past its deadline is followed at once and the deadlines restart from it, so missed ticks
    are neither made up in a burst of back-to-back cycles nor waited out (waiting for the next
    tick of the old grid would idle the bus for most of a period after every slightly late cycle
    and halve the rate; ROS's ``Rate::sleep`` resets the same way).

    A late cycle is one of three things to a user. *Bus-bound*: it was late by no more than its
    time on the bus (``bus_wait_s``: the waits for the statuses and for a paced write, and the
    sync read's round trip when work hid behind it; `armctl.control.loop.CycleTiming`), so the
    host's own work fitted in the period and a faster host would not have made it: the rate
    asked for is more than the bus carries (at 1 Mbaud three servos' sync write and sync read
    take 910 µs of wire, more with the adapter's turn-arounds, so `rate_hz: 1000` cannot be
    kept). *Stalled*: late by more than that, but no more than the time the loop's thread was
    kept off the processor while it should have been running (``off_cpu_s``: the cycle's wall
    time outside the bus less the thread's own processor time, and how late the sleep before
    it woke): another thread or the kernel ran instead, or, on a virtual machine, its host
    took the processor away (stolen time, which Linux leaves out of a thread's own time).
    Faster code would not have helped; a quieter or dedicated processor would. An *overrun*:
    the host's own work made it late; the host did not keep up."""

    def __init__(self, clock: Clock, period: float, *, priority: int = 0) -> None:
        self.clock = clock
        self.period = period
        self.priority = priority
        self.overruns = 0
        self.bus_bound = 0
        self.stalled = 0
        self._overslept = 0.0  # how late the last sleep woke past its deadline
        self.realtime = False  # whether the loop's thread runs under SCHED_FIFO now
        self._restore: Callable[[], None] | None = None
        self._wake: Callable[[], None] | None = None  # releases `awake_cores`' request
        self._froze = False  # `start` froze the objects that existed (gc.freeze)
        self._t0 = clock.now()
        self._deadline = self._t0
        self._work: list[float] = []

    def start(self) -> None:
        """Restart the deadlines from now. On the wall clock the calling thread's sleeps are
        also made to end within 1 µs of the deadline (`tight_timer_slack`), not up to 50 µs
        late: at 1 kHz the default slack alone is 5 % of a period; and with a ``priority``
        (``control.realtime_priority``) the thread runs under SCHED_FIFO where the system
        allows it (`realtime_scheduling`) and the cores are kept out of their sleep states
        (`awake_cores`), until `stop`."""
        if not self.clock.simulated:
            tight_timer_slack()
            if self._restore is None:
                self._restore = realtime_scheduling(self.priority)
                self.realtime = self._restore is not None
            if self.priority and self._wake is None:
                self._wake = awake_cores()
            # What exists now (the modules, the compiled kernels' objects, the warmed-up
            # caches) is not the loop's garbage: frozen, the collector's full passes skip it.
            # Without this, a full pass in the loop traversed all of it: 37 ms, 37 cycles
            # missed at 1 kHz.
            gc.freeze()
            self._froze = True
        self._t0 = self.clock.now()
        self._deadline = self._t0

    def stop(self) -> None:
        """The thread's scheduling as it was before `start` (the loop is over)."""
        restore, self._restore = self._restore, None
        self.realtime = False
        if restore is not None:
            restore()
        wake, self._wake = self._wake, None
        if wake is not None:
            wake()
        if self._froze:
            self._froze = False
            gc.unfreeze()  # the caller's objects are collectable again

    def wait(self, work_s: float, bus_wait_s: float = 0.0, off_cpu_s: float = 0.0) -> None:
        """Count the cycle that took ``work_s``, ``bus_wait_s`` of it on the bus and
        ``off_cpu_s`` of the rest with its thread off the processor (on this clock), and sleep
        until the next tick."""
        self._work.append(work_s)
        self._deadline += self.period
        now = self.clock.now()
        overslept, self._overslept = self._overslept, 0.0
        if now > self._deadline:
            late = now - self._deadline
            if late <= bus_wait_s:
                self.bus_bound += 1
            elif late <= bus_wait_s + off_cpu_s + overslept:
                self.stalled += 1
            else:
                self.overruns += 1
            self._deadline = now
            return
        self.clock.sleep(self._deadline - now)
        if not self.clock.simulated:
            self._overslept = max(0.0, self.clock.now() - self._deadline)

    def stats(self) -> LoopStats:
        cycles = len(self._work)
        elapsed = self.clock.now() - self._t0
        rate = cycles / elapsed if elapsed > 0 else 0.0
        work = np.asarray(self._work) if self._work else np.zeros(1)
        return LoopStats(cycles, elapsed, rate, float(work.max()), float(np.median(work)),
                         self.overruns, self.realtime, self.bus_bound, self._wake is not None,
                         self.stalled)
