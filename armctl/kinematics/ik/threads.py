"""Rows of a batch shared out to threads, without waiting on a thread the OS has not started.

The rows are cut into chunks that the calling thread and helper threads claim one at a time
(the compiled row functions release the GIL); a helper that has not started by the time every
chunk is claimed is cancelled. A prange's closing barrier waited for every thread, a whole time
slice (4–8 ms) on a shared machine for ~1.5 ms of work.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba

_pool: ThreadPoolExecutor | None = None
_pool_workers = 0
_pool_lock = threading.Lock()


def _workers(count: int) -> ThreadPoolExecutor:
    global _pool, _pool_workers
    with _pool_lock:
        if _pool is None or _pool_workers != count:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(count, thread_name_prefix="armctl-batch")
            _pool_workers = count
        return _pool


def run_rows(rows: Callable[[int, int], None], count: int, threads: int | None = None,
             min_chunk: int = 256) -> None:
    """Call rows(lo, hi) over [0, count) in chunks, on `threads` threads (default
    `numba.get_num_threads()`, so NUMBA_NUM_THREADS and `numba.set_num_threads` apply)."""
    threads = numba.get_num_threads() if threads is None else max(1, threads)
    size = max(min_chunk, -(-count // (8 * threads)))
    chunks = -(-count // size) if count else 0
    if threads == 1 or chunks <= 1:
        rows(0, count)
        return
    claims = itertools.count()  # next() on it is atomic under the GIL

    def work() -> None:
        for c in claims:
            if c >= chunks:
                return
            rows(c * size, min(count, (c + 1) * size))

    pool = _workers(threads - 1)
    helpers = [pool.submit(work) for _ in range(min(threads, chunks) - 1)]
    work()
    for h in helpers:
        if not h.cancel():
            h.result()
