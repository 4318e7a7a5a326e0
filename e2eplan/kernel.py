"""``@kernel()``: a numba kernel cached on disk, compiled by one process at a time.

``kernel(**options)`` is ``numba.njit(cache=True, nogil=True, **options)`` with one addition:
when a process meets a new argument type (numba then compiles, or loads its on-disk cache), it
first takes an exclusive ``flock`` on a file beside that kernel's cache. Workers started together
(a stage's ``--workers``, the test suite's) would otherwise each compile the same kernel at the
same time, tens of seconds of CPU each on a fresh checkout; with the lock the first compiles and
writes the cache, the others wait and load it. The lock is only on that path (numba's dispatcher
calls ``_compile_for_args`` on a type miss); calls of compiled code never see it. An ``flock`` is
released by the kernel when its process ends, however it ends, so no lock is ever left behind.
Where the cache folder cannot be written (a read-only install) the kernel compiles unlocked.
"""

from __future__ import annotations

import functools
import os

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock, numba compiles in each process
    fcntl = None


def _lock_file(dispatcher) -> str | None:
    """The lock beside ``dispatcher``'s cache files (None: it has no cache folder)."""
    cache_path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    if cache_path is None:
        return None
    name = dispatcher.py_func.__qualname__.replace("<", "").replace(">", "")
    return os.path.join(cache_path, f"{dispatcher.py_func.__module__.rsplit('.', 1)[-1]}.{name}.lock")


def one_compiler(dispatcher):
    """Make ``dispatcher`` (a numba CPU dispatcher with ``cache=True``) compile or load its cache
    under the process-exclusive lock of :func:`_lock_file`; → the same dispatcher."""
    lock_file = _lock_file(dispatcher)
    if fcntl is None or lock_file is None:
        return dispatcher
    compile_for_args = dispatcher._compile_for_args

    @functools.wraps(compile_for_args)
    def locked(*args, **kws):
        try:
            os.makedirs(os.path.dirname(lock_file), exist_ok=True)
            fd = os.open(lock_file, os.O_CREAT | os.O_RDWR, 0o644)
        except OSError:
            return compile_for_args(*args, **kws)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            return compile_for_args(*args, **kws)
        finally:
            os.close(fd)  # releases the lock

    dispatcher._compile_for_args = locked
    return dispatcher


def kernel(**options):
    """Decorator: ``numba.njit(cache=True, nogil=True, **options)`` under :func:`one_compiler`."""
    from numba import njit

    def decorate(fn):
        return one_compiler(njit(cache=True, nogil=True, **options)(fn))

    return decorate
