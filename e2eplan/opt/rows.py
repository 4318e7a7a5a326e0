"""Batches of independent problems over threads: a compiled row kernel on contiguous row ranges.

The batched kernels of :mod:`e2eplan.opt.kernels` take a row range ``lo, hi`` and release the
GIL (``nogil=True``). :func:`run_rows` runs a small batch on the calling thread and splits a
larger one into one contiguous range per thread (sizes differ by at most one, as numba's
static ``prange`` schedule does). Rows are independent and each is written by one thread only,
so the result does not depend on the thread count.

Why threads and not ``parallel=True``: numba compiles a parallel kernel, and every helper it
calls, a second time under the parallel flags; the solver's helpers are most of its code, and
the second compilation took 40–50 s per kernel on a fresh checkout (tests, first runs). The
thread count is numba's: ``numba.set_num_threads(n)`` (the benchmarks' one-core figures) or
``NUMBA_NUM_THREADS`` (default: the usable cores).
"""

from __future__ import annotations

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor

SERIAL_BATCH_MAX = 7
"""Batches up to this size run on the calling thread: waking the threads costs more than it
saves there, a lot more on a loaded machine (B = 3, two threads on a busy two-core machine:
370 solves/s parallel against 2,000 serial)."""

_pools: dict[int, ThreadPoolExecutor] = {}
"""This process's pools by thread count (numba's count is per thread; a pool is never shut down
under a thread that still submits to it)."""
_pools_pid = -1
_pools_lock = threading.Lock()


@functools.cache
def _numba():
    """numba, its threading layer ordered OpenMP first (once a process). ``get_num_threads``
    starts that layer, by numba's default order TBB first; where another library has loaded an
    older libtbb (open3d does) numba then warns "The TBB threading layer requires TBB version
    2021 update 6". Only the count is read here. A user's own order is left alone."""
    import numba

    if numba.config.THREADING_LAYER_PRIORITY == ["tbb", "omp", "workqueue"]:  # numba's default
        numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
    return numba


def thread_count() -> int:
    """How many threads a large batch uses: numba's (``numba.get_num_threads()``: what
    ``numba.set_num_threads`` set in this thread, else ``NUMBA_NUM_THREADS``), ≥ 1."""
    return max(1, int(_numba().get_num_threads()))


def row_ranges(rows: int, parts: int) -> list[tuple[int, int]]:
    """``rows`` rows as at most ``parts`` contiguous, non-empty ranges [lo, hi) in order, their
    sizes differing by at most one (the first ones larger)."""
    parts = max(1, min(parts, rows))
    size, extra = divmod(rows, parts)
    out, lo = [], 0
    for i in range(parts):
        hi = lo + size + (1 if i < extra else 0)
        if hi > lo:
            out.append((lo, hi))
        lo = hi
    return out


def _executor(threads: int) -> ThreadPoolExecutor:
    """The process's pool of ``threads`` threads (after a fork, new pools: the parent's threads
    are not in the child)."""
    global _pools_pid
    with _pools_lock:
        if _pools_pid != os.getpid():
            _pools.clear()
            _pools_pid = os.getpid()
        if threads not in _pools:
            _pools[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="e2eplan-rows")
        return _pools[threads]


def run_rows(kernel, rows: int, *args) -> None:
    """``kernel(lo, hi, *args)`` over the rows [0, rows): on this thread when the batch is small
    (≤ :data:`SERIAL_BATCH_MAX`) or one thread is allowed, else one range per thread, waiting
    for all of them; an exception in a range is raised here (the other ranges finish first)."""
    threads = thread_count()
    if rows <= SERIAL_BATCH_MAX or threads == 1:
        kernel(0, rows, *args)
        return
    ranges = row_ranges(rows, threads)
    futures = [_executor(threads).submit(kernel, lo, hi, *args) for lo, hi in ranges[1:]]
    error = None
    try:
        kernel(ranges[0][0], ranges[0][1], *args)  # the calling thread takes the first range
    except BaseException as exc:  # noqa: BLE001 - re-raised below, after the others finished
        error = exc
    for f in futures:
        try:
            f.result()
        except BaseException as exc:  # noqa: BLE001
            error = error or exc
    if error is not None:
        raise error
