"""Rate keeping: a late cycle is followed at once, then the period is kept from it."""

from __future__ import annotations

import ctypes
import sys
import threading
from typing import ClassVar

import pytest

from armctl.clock import WallClock, realtime_scheduling
from armctl.control.rate import Pacer

PR_GET_TIMERSLACK = 30  # <linux/prctl.h>


class StepClock:
    """Time moves only when told: work by `work`, waiting by `sleep` (recorded)."""

    simulated: ClassVar[bool] = True

    def __init__(self) -> None:
        self.t = 0.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += max(dt, 0.0)

    def work(self, dt: float) -> None:
        self.t += dt


def test_cycles_on_time_sleep_to_the_next_tick() -> None:
    clock = StepClock()
    pacer = Pacer(clock, 1.0)
    for _ in range(3):
        clock.work(0.25)
        pacer.wait(0.25)
    assert clock.sleeps == [0.75, 0.75, 0.75]
    assert clock.t == 3.0
    assert pacer.overruns == 0


def test_a_late_cycle_is_followed_at_once_and_then_gets_a_full_period() -> None:
    clock = StepClock()
    pacer = Pacer(clock, 1.0)
    clock.work(1.5)  # half a period late
    pacer.wait(1.5)
    assert clock.sleeps == []  # no idling to the old grid's next tick (2.0)
    assert pacer.overruns == 1
    clock.work(0.25)
    pacer.wait(0.25)
    assert clock.sleeps == [0.75]  # not a catch-up burst: a whole period after the late one
    assert clock.t == 2.5
    stats = pacer.stats()
    assert (stats.cycles, stats.overruns, stats.worst_cycle_s) == (2, 1, 1.5)
    assert stats.rate_hz == 2 / 2.5


def test_back_to_back_late_cycles_run_as_fast_as_they_can() -> None:
    clock = StepClock()
    pacer = Pacer(clock, 1.0)
    for _ in range(4):
        clock.work(1.1)  # a bus slower than the requested rate
        pacer.wait(1.1)
    assert clock.sleeps == []
    assert pacer.overruns == 4
    assert abs(pacer.stats().rate_hz - 1 / 1.1) < 1e-9


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_TIMERSLACK is Linux's")
def test_a_wall_clock_pacer_makes_its_thread_sleep_to_the_microsecond() -> None:
    libc = ctypes.CDLL(None)
    slack: list[int] = []

    def loop_thread() -> None:
        slack.append(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
        Pacer(WallClock(), 0.001).start()
        slack.append(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))

    thread = threading.Thread(target=loop_thread)
    thread.start()
    thread.join()
    assert slack[1] == 1000


def _fifo_allowed() -> bool:
    """Whether this process may run a thread under SCHED_FIFO (root, or RLIMIT_RTPRIO)."""
    allowed: list[bool] = []

    def probe() -> None:
        restore = realtime_scheduling(1)
        allowed.append(restore is not None)
        if restore is not None:
            restore()

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    return allowed[0]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO is Linux's here")
def test_a_priority_runs_the_loop_thread_real_time_while_allowed_and_only_until_stop() -> None:
    import os
    import subprocess

    seen: dict[str, object] = {}

    def loop_thread() -> None:
        pacer = Pacer(WallClock(), 0.001, priority=10)
        pacer.start()
        seen["running"] = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        seen["realtime"] = pacer.stats().realtime
        # A child started from the loop's thread (a planner worker) runs under the normal policy.
        child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                               capture_output=True, text=True, check=True)
        seen["child"] = int(child.stdout)
        pacer.stop()
        seen["after"] = os.sched_getscheduler(0)

    thread = threading.Thread(target=loop_thread)
    thread.start()
    thread.join()
    allowed = _fifo_allowed()
    assert seen["realtime"] is allowed
    assert seen["running"] == (os.SCHED_FIFO if allowed else os.SCHED_OTHER)
    assert seen["child"] == os.SCHED_OTHER and seen["after"] == os.SCHED_OTHER


def test_no_priority_and_simulated_time_keep_the_normal_scheduling() -> None:
    assert realtime_scheduling(0) is None
    pacer = Pacer(StepClock(), 1.0, priority=10)  # simulated time: nothing to be late for
    pacer.start()
    assert not pacer.stats().realtime


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO is Linux's here")
def test_stop_from_another_thread_gives_the_loop_thread_its_policy_back() -> None:
    import os

    pacer = Pacer(WallClock(), 0.001, priority=10)
    started, stopped = threading.Event(), threading.Event()
    seen: list[int] = []

    def loop_thread() -> None:
        pacer.start()
        started.set()
        stopped.wait(10)
        seen.append(os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK)

    thread = threading.Thread(target=loop_thread)
    thread.start()
    started.wait(10)
    mine = os.sched_getscheduler(0)
    pacer.stop()  # say, a session closed by the thread that opened it
    stopped.set()
    thread.join()
    assert seen == [os.SCHED_OTHER]
    assert os.sched_getscheduler(0) == mine  # the stopping thread's own policy is untouched


def test_a_cycle_late_only_by_its_wait_for_the_bus_is_bus_bound_not_an_overrun() -> None:
    clock = StepClock()
    pacer = Pacer(clock, 1.0)
    clock.work(1.1)  # 0.6 of it waiting for the statuses: the host's own 0.5 fitted
    pacer.wait(1.1, bus_wait_s=0.6)
    clock.work(1.3)  # late by 0.3 but waited only 0.2: the host made it late
    pacer.wait(1.3, bus_wait_s=0.2)
    clock.work(0.5)
    pacer.wait(0.5, bus_wait_s=0.4)  # on time: neither
    stats = pacer.stats()
    assert (stats.bus_bound, stats.overruns) == (1, 1)
    assert clock.sleeps == [0.5]  # both late cycles were followed at once


def test_a_wall_clock_loop_freezes_what_exists_for_the_collector_and_thaws_it_after() -> None:
    # a full collection inside the loop traversed every object of the warmed-up process
    # (numba's, the modules'): 37 ms, 37 cycles lost at 1 kHz; frozen, it skips them
    import gc

    before = gc.get_freeze_count()
    pacer = Pacer(WallClock(), 0.01)
    pacer.start()
    try:
        assert gc.get_freeze_count() > before + 1000
        garbage = [[]]
        garbage[0].append(garbage)  # a cycle made in the loop is still collected
        del garbage
        assert gc.collect() >= 1
    finally:
        pacer.stop()
    assert gc.get_freeze_count() == 0


def test_a_simulated_loop_leaves_the_collector_alone() -> None:
    import gc

    before = gc.get_freeze_count()
    pacer = Pacer(StepClock(), 1.0)
    pacer.start()
    assert gc.get_freeze_count() == before
    pacer.stop()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PM QoS is Linux's")
def test_awake_cores_writes_a_zero_latency_request_and_holds_it_until_released(tmp_path) -> None:
    # the PM QoS interface: a 32-bit 0 written to /dev/cpu_dma_latency lasts while it is open
    import os

    from armctl.clock import awake_cores, cores_awake

    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    assert not cores_awake()
    release = awake_cores(str(device))
    assert release is not None and cores_awake()
    assert device.read_bytes() == b"\0\0\0\0"
    held = [fd for fd in os.listdir("/proc/self/fd")
            if os.path.realpath(f"/proc/self/fd/{fd}") == str(device)]
    assert len(held) == 1
    release()
    release()  # twice is once
    assert not cores_awake()
    assert not os.path.exists(f"/proc/self/fd/{held[0]}") or \
        os.path.realpath(f"/proc/self/fd/{held[0]}") != str(device)
    assert awake_cores(str(tmp_path / "missing")) is None  # not allowed: skipped, no error


@pytest.mark.parametrize(("clock", "priority", "asked"), [
    (WallClock(), 10, True), (WallClock(), 0, False), (StepClock(), 10, False)])
def test_a_realtime_loop_keeps_the_cores_awake_while_it_runs(monkeypatch, clock, priority,
                                                             asked) -> None:
    import armctl.control.rate as rate

    requests: list[str] = []

    def awake() -> object:
        requests.append("held")
        return lambda: requests.append("released")

    monkeypatch.setattr(rate, "awake_cores", awake)
    monkeypatch.setattr(rate, "realtime_scheduling", lambda priority: None)
    pacer = Pacer(clock, 0.01, priority=priority)
    pacer.start()
    assert pacer.stats().awake is asked
    pacer.stop()
    assert requests == (["held", "released"] if asked else [])
    assert not pacer.stats().awake


class OversleepingClock(StepClock):
    """A wall clock (as far as the pacer knows) whose sleeps end ``late`` past their end."""

    simulated: ClassVar[bool] = False

    def __init__(self, late: float) -> None:
        super().__init__()
        self.late = late

    def sleep(self, dt: float) -> None:
        super().sleep(dt)
        self.t += self.late


def test_a_cycle_late_while_its_thread_was_off_the_processor_is_stalled() -> None:
    clock = StepClock()
    pacer = Pacer(clock, 1.0)
    clock.work(1.5)  # 0.3 on the bus, 0.4 with the thread off the processor: stalled
    pacer.wait(1.5, bus_wait_s=0.3, off_cpu_s=0.4)
    clock.work(1.5)  # the same lateness with only 0.1 off it: the host's work made it late
    pacer.wait(1.5, bus_wait_s=0.3, off_cpu_s=0.1)
    stats = pacer.stats()
    assert (stats.bus_bound, stats.stalled, stats.overruns) == (0, 1, 1)


def test_a_sleep_that_woke_late_stalls_the_cycle_after_it_not_overruns_it() -> None:
    clock = OversleepingClock(late=0.4)
    pacer = Pacer(clock, 1.0)
    clock.work(0.5)
    pacer.wait(0.5, bus_wait_s=0.2)  # on time; its sleep wakes 0.4 late
    clock.work(0.9)  # ends 0.3 past its deadline: 0.2 on the bus, the rest the late wake-up
    pacer.wait(0.9, bus_wait_s=0.2)
    clock.work(1.4)  # late by 0.4 with 0.2 on the bus and no late wake-up before it
    pacer.wait(1.4, bus_wait_s=0.2)
    stats = pacer.stats()
    assert (stats.bus_bound, stats.stalled, stats.overruns) == (0, 1, 1)
