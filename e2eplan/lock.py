"""One writer per output: ``<output>.lock`` beside it while a stage writes it (issue 22).

:func:`output_lock` creates the lock with O_EXCL and writes this process's pid into it; a second
run asking for the same output meanwhile is refused (BusyError, exit 2) naming the holder. The lock
goes when the block ends, however it ends; one left by a process killed outright (SIGKILL: its pid
no longer runs) is taken over by the next run. Advisory: it guards e2eplan runs against each other
on one machine (pids are not compared across hosts).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from pathlib import Path

from e2eplan.artifacts import _pid_alive
from e2eplan.errors import BusyError, OutputPathError


def _lock_owner(lock: Path) -> int | None:
    """The pid written in a lock file; None when it holds none (being written, or garbage)."""
    try:
        text = lock.read_text().split()
    except OSError:
        return None
    return int(text[0]) if text and text[0].isdigit() else None


def _take_over(lock: Path, pid: int | None) -> None:
    """Remove a stale lock (its pid is gone) unless another process replaced it meanwhile."""
    aside = lock.with_name(f"{lock.name}.stale-{os.getpid()}")
    try:
        os.rename(lock, aside)
    except FileNotFoundError:
        return
    if _lock_owner(aside) != pid:  # not the one we judged: a fresh lock, put it back
        with contextlib.suppress(OSError):
            os.link(aside, lock)
    with contextlib.suppress(OSError):
        aside.unlink()


@contextlib.contextmanager
def output_lock(path: str | os.PathLike, *, option: str = "--out") -> Iterator[Path]:
    """Hold ``<path>.lock`` (created with O_EXCL, holding this process's pid) while the block
    writes ``path``; another process asking meanwhile gets BusyError (exit 2) naming the holder.
    The lock is removed when the block ends, however it ends; a lock whose process no longer runs
    (killed outright) is taken over. The lock is advisory: it guards e2eplan runs against each other."""
    path = Path(path)
    lock = path.with_name(path.name + ".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(5):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = _lock_owner(lock)
            young = _mtime_age(lock) < 10.0
            if (pid is not None and _pid_alive(pid)) or (pid is None and young):
                holder = f"pid {pid}" if pid is not None else "a process starting up"
                raise BusyError(f"{option} {path}: another run ({holder}) is writing it (lock {lock}); "
                                "wait for it to finish, or give another output") from None
            _take_over(lock, pid)
            continue
        except OSError as exc:
            raise OutputPathError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        break
    else:
        raise BusyError(f"{option} {path}: could not take the lock {lock} (other runs keep replacing it)")
    try:
        yield lock
    finally:
        if _lock_owner(lock) == os.getpid():
            with contextlib.suppress(OSError):
                lock.unlink()


def _mtime_age(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return float("inf")
