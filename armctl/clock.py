"""One clock protocol for the HAL, the controller and the simulator (stdlib only: a leaf module).

Why: the controller must know whether time is real (a planner then thinks in a worker while the
loop keeps feeding the servos) or simulated (``sleep`` advances the servos instantly, so a plan
can simply be computed in line). That is a property of the clock, declared by it as
``simulated``, instead of guessed from the methods it happens to have.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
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


def realtime_scheduling(priority: int) -> Callable[[], None] | None:
    """Run the calling thread under SCHED_FIFO at ``priority`` (1..99); returns the function
    that puts its old policy back, or None where that is not allowed (no root or RLIMIT_RTPRIO,
    not Linux) or ``priority`` is 0.

    Why: a loop or a simulated servo that sleeps most of each millisecond is woken by the
    scheduler only when a core is free; on a busy machine that wait (measured: a median of
    100-300 µs on two cores with three CPU-bound jobs) is longer than a status packet, and the
    loop falls to half its rate. A real-time thread is woken at once. Its children start under
    the normal policy (SCHED_RESET_ON_FORK): a planner worker never inherits it. ros2_control's
    node asks for the same (SCHED_FIFO) for its loop thread.
    """
    fifo = getattr(os, "SCHED_FIFO", None)
    if not priority or fifo is None or not sys.platform.startswith("linux"):
        return None
    import threading

    tid = threading.get_native_id()  # the calling thread: restored as it, from any thread
    try:
        old_policy = os.sched_getscheduler(tid)
        old_param = os.sched_getparam(tid)
        os.sched_setscheduler(tid, fifo | os.SCHED_RESET_ON_FORK, os.sched_param(int(priority)))
    except (OSError, AttributeError):
        return None

    def restore() -> None:
        try:
            os.sched_setscheduler(tid, old_policy, old_param)
        except OSError:  # the thread has ended
            pass

    return restore


CPU_DMA_LATENCY = "/dev/cpu_dma_latency"  # the PM QoS device (Documentation/power/pm_qos_interface)
_awake_requests = 0  # `awake_cores` requests this process holds now


def awake_cores(device: str = CPU_DMA_LATENCY) -> Callable[[], None] | None:
    """Ask that no processor enter a sleep state it takes time to wake from, until the returned
    function is called (or the process ends); None where that is not allowed (no access to
    the PM QoS device, not Linux).

    Why: an idle core is put in a sleep state (C-states on hardware; on a virtual machine such
    as this one, halted, so the host must reschedule it), and waking from it delays whatever
    woke it: measured here, the loop heard a status ~95 µs after it was written and each cycle
    lost ~100 µs to such wake-ups, ~10 % of a 1 kHz cycle, more after longer idles. Writing 0
    to ``/dev/cpu_dma_latency`` and holding it open is the kernel's interface for a real-time
    task to keep the cores in their poll state (cyclictest does the same); the kernel drops
    the request when the descriptor is closed, also when the process is killed."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        os.write(fd, (0).to_bytes(4, sys.byteorder))
    except OSError:
        os.close(fd)
        return None
    global _awake_requests
    _awake_requests += 1
    released = False

    def release() -> None:
        global _awake_requests
        nonlocal released
        if released:
            return
        released = True
        _awake_requests -= 1
        try:
            os.close(fd)
        except OSError:
            pass

    return release


def cores_awake() -> bool:
    """Whether this process holds an `awake_cores` request now (an idle core polls instead of
    sleeping, so a kernel worker woken for it starts at once)."""
    return _awake_requests > 0


def realtime_thread() -> bool:
    """Whether the calling thread runs under SCHED_FIFO now (`realtime_scheduling`): one
    system call, so that what depends on it follows the policy as it changes."""
    fifo = getattr(os, "SCHED_FIFO", None)
    if fifo is None:
        return False
    try:
        policy = os.sched_getscheduler(0)
    except OSError:
        return False
    return policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0) == fifo


__all__ = ["Clock", "SteppedClock", "WallClock", "awake_cores", "cores_awake",
           "realtime_scheduling", "realtime_thread", "tight_timer_slack"]
