"""armctl's one way to compile a kernel: numba's njit, cached on disk, and one line on stderr
the first time in a process that something really has to be compiled.

The cold-cache test is exact, not a guess from files: numba first tries its on-disk cache for
every call signature and broadcasts a "numba:compile" event only when that misses and it starts
compiling. The first such event for an armctl kernel prints "compiling armctl's kernels once,
about N s" before the work starts; a warm cache never prints. N is what a cold first
`armctl solve` of an obstacle problem spent compiling on a 2-core machine.
"""

from __future__ import annotations

import sys
import time

import numba  # after armctl.kinematics has set NUMBA_CACHE_DIR (_cache_dir)
from numba.core import event

COMPILE_SECONDS = 15  # measured: cold `armctl solve config/problems/avoid_around.yaml` spent
# 16.9 s of CPU in all, ~15 of them compiling, on the shared 2-core box


class _Announce(event.Listener):
    """Prints the compile notice once, at the first real compilation of an armctl kernel, and
    adds up the wall time spent compiling (outermost compiles only: a kernel compiles its
    callees inside its own event)."""

    said = False
    depth = 0
    started = 0.0
    total = 0.0

    def on_start(self, ev: event.Event) -> None:
        if _Announce.depth == 0:
            _Announce.started = time.perf_counter()
        _Announce.depth += 1
        if _Announce.said:
            return
        func = getattr(ev.data.get("dispatcher"), "py_func", None)
        if getattr(func, "__module__", "").startswith("armctl."):
            _Announce.said = True
            print(f"compiling armctl's kernels once, about {COMPILE_SECONDS} s", file=sys.stderr,
                  flush=True)

    def on_end(self, ev: event.Event) -> None:
        _Announce.depth = max(0, _Announce.depth - 1)
        if _Announce.depth == 0:
            _Announce.total += time.perf_counter() - _Announce.started


def search_clock() -> float:
    """Wall-clock seconds (`time.perf_counter`) less the time this process has spent compiling
    kernels: the clock of a caller's explicit `time_limit`. A cap is about the search; a cold
    JIT cache's one-off compile inside the first plan would otherwise cut it short, and the
    answer would depend on the cache's state."""
    return time.perf_counter() - _Announce.total


event.register("numba:compile", _Announce())


def njit(func=None, **options):
    """numba.njit with the on-disk cache on (and no fastmath: limits may be infinite and NaN
    is a value some kernels test for)."""
    options.setdefault("cache", True)
    if func is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(func)
