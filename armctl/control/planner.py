"""The planner's worker: a process of its own that dies with the controller and holds nothing.

Why a process: the planner is seconds of numerics (a thread would share the GIL with the loop
and starve it of cycles, and the bus watchdog would fire). Why *spawned*, not forked: a forked
child inherits every descriptor of its parent, the port lock, the serial port and the log among
them, and a child that outlived a kill -9 of its parent kept the port locked for every later
armctl. A spawned child starts from a fresh interpreter that inherits nothing but its pipes
(Python opens descriptors non-inheritable, PEP 446). On Linux it also asks the kernel for
SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``), so it never outlives the
controller, however that ends.

On simulated time there is nothing to keep alive while the planner thinks: `PlannerWorker` is
only used on a wall clock. There the plan gets a wall-clock cap (`PLAN_TIME_LIMIT_S`, passed as
`solve`'s explicit ``time_limit``, the only way a result may depend on time): a plan is seconds
of work on a loaded host, and a loop that holds the arm still for longer than that serves no
one; the result then says ``cut_short`` and the loop says so. Simulated time never caps: the
same move gives the same path on any machine.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from armctl.kinematics.solve import Problem, Result

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
# Wall-clock seconds a plan may run while the loop holds the arm (the default planner budget
# takes well under a second on an idle 2-core host; four times that loaded).
PLAN_TIME_LIMIT_S = 2.0


def _die_with(parent: int) -> None:
    """In the worker: SIGKILL when the parent dies (Linux); Ctrl-C at the terminal reaches the
    whole process group and SIGTERM is how `close` stops it: neither may print a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(0)


def _solve(problem: Problem, time_limit: float | None) -> Result:
    from armctl.kinematics.solve import solve

    return solve(problem, path=True, time_limit=time_limit)


class Planner(Protocol):
    """What the controller needs of its planner on a wall clock: `PlannerWorker`, or a stand-in
    (a test's slow fake)."""

    def submit(self, problem: Problem,
               time_limit: float | None = None) -> concurrent.futures.Future[Result]: ...
    def close(self) -> None: ...


class PlannerWorker:
    """One spawned worker process, started on first use and kept for the controller's life (it
    compiles, or loads from numba's cache, its kernels once)."""

    def __init__(self) -> None:
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    def submit(self, problem: Problem,
               time_limit: float | None = None) -> concurrent.futures.Future[Result]:
        """Plan `problem` (``solve(problem, path=True, time_limit=time_limit)``) in the
        worker."""
        if self._pool is not None:
            return self._pool.submit(_solve, problem, time_limit)
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=1, mp_context=multiprocessing.get_context("spawn"),
            initializer=_die_with, initargs=(os.getpid(),))
        # The worker starts on this first submit. It is in the terminal's process group, so a
        # Ctrl-C reaches it too, and a fresh interpreter takes a second to get to `_die_with`:
        # it is born with SIGINT blocked (the mask survives exec), never with a traceback.
        # Here a Ctrl-C in that instant waits, blocked, and is delivered right after.
        masked = hasattr(signal, "pthread_sigmask")
        if masked:
            previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            return self._pool.submit(_solve, problem, time_limit)
        finally:
            if masked:
                signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    def close(self) -> None:
        """Stop the worker; a plan still running is abandoned, not waited for."""
        if self._pool is None:
            return
        # ProcessPoolExecutor has no public terminate before Python 3.14; the interpreter would
        # otherwise join a process still planning at exit.
        for process in list(getattr(self._pool, "_processes", {}).values()):
            process.terminate()
        manager = getattr(self._pool, "_executor_manager_thread", None)
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None
        if manager is not None:
            # Its last act closes a pipe that the interpreter's exit hook for process pools
            # (concurrent.futures.process._python_exit) writes to unless it is closed: a
            # manager still winding down as the process exits made that write fail with EBADF,
            # and Python printed the traceback after `armctl move`'s "stopped by SIGHUP".
            manager.join(timeout=0.5)
