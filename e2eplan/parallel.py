"""Run independent shards of a stage in order-preserving parallel (DESIGN §7b).

Shards run in a local ``spawn`` process pool (no PyBullet, Open3D or HDF5 state is ever
forked), or on a Dask cluster when ``scheduler`` names one. Results come back in shard order,
so the artifact does not depend on how the work was split. ``fn`` must be a module-level
function (picklable) and each shard's result must depend on the shard alone.

Workers die with their parent: each one asks the kernel for SIGKILL when its parent exits
(Linux ``PR_SET_PDEATHSIG``) and also watches its parent's pid, so a parent killed with SIGKILL
leaves no worker computing or blocked on a pipe. Workers ignore SIGINT (a Ctrl-C reaches the
whole process group; the parent alone handles it); when the parent stops on an exception,
SIGINT or SIGTERM, it drops what is queued and terminates the running workers rather than
waiting for them. A worker's exception is raised in the parent (its traceback as a note); a
worker that dies is one clear error.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from e2eplan.errors import E2eplanError

S = TypeVar("S")
R = TypeVar("R")


def progress_bar(unit: str, *, disable: bool = False) -> Progress:
    """A rich progress bar: shards done/total (so labelled), ``unit`` produced so far and their
    rate in ``unit``/s, the time spent and left."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} shards"),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=disable,
        transient=False,
    )


def episode_runs(episodes: int, groups: int, workers: int) -> list[range]:
    """Runs of consecutive episode indices 0..episodes−1 to shard each of ``groups`` worlds into:
    about 4 shards per worker in all, never empty. The split is a matter of speed only: every
    episode is seeded on its own, so results do not depend on it."""
    per_group = max(1, min(episodes, math.ceil(4 * workers / max(1, groups))))
    chunk = max(1, math.ceil(episodes / per_group))
    return [range(s, min(s + chunk, episodes)) for s in range(0, episodes, chunk)]


def run_shards(
    fn: Callable[[S], R],
    shards: Sequence[S],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    description: str = "working",
    unit: str = "items",
    count: Callable[[R], int] | None = None,
    quiet: bool = False,
) -> list[R]:
    """Apply ``fn`` to every shard; return the results in shard order.

    workers: local processes (1 runs in this process, no pool). scheduler: a Dask scheduler
    address (``tcp://host:port``) — then ``workers`` is ignored. count(result) gives the number
    of ``unit`` a shard produced, for the rate shown on the progress bar.
    """
    if workers < 1:
        raise E2eplanError(f"--workers must be >= 1, got {workers}")
    results: list[Any] = [None] * len(shards)
    t0 = time.perf_counter()
    produced = 0
    with progress_bar(unit, disable=quiet) as bar:
        task = bar.add_task(description, total=len(shards), rate="")

        def done(i: int, result: Any) -> None:
            nonlocal produced
            results[i] = result
            produced += count(result) if count is not None else 1
            rate = produced / max(time.perf_counter() - t0, 1e-9)
            bar.update(task, advance=1, rate=f"{produced:,} {unit}, {rate:,.1f} {unit}/s")

        if scheduler:
            _run_dask(fn, shards, scheduler, done)
        elif workers == 1 or len(shards) <= 1:
            for i, shard in enumerate(shards):
                done(i, fn(shard))
        else:
            _run_pool(fn, shards, min(workers, len(shards)), done)
    return results


def _worker_init(parent_pid: int) -> None:
    """Pool initializer: die with the parent, leave SIGINT to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)

    def watch() -> None:  # the portable fallback: poll the parent's pid
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="e2eplan-parent-watch", daemon=True).start()


def _pool_worker(conn, parent_pid: int, fn: Callable) -> None:
    """A worker's life: (index, shard) in, ("ok", result) or ("err", (exception, traceback)) out,
    until ``None`` or the end of the pipe."""
    import pickle
    import traceback

    _worker_init(parent_pid)
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        try:
            reply = ("ok", fn(msg[1]))
        except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
            tb = traceback.format_exc()
            try:
                pickle.dumps(exc)
            except Exception:  # noqa: BLE001 - an exception that does not pickle: its type and message
                exc = RuntimeError(f"{type(exc).__name__}: {exc}")
            reply = ("err", (exc, tb))
        conn.send(reply)


def _stop_workers(workers: list, *, now: bool) -> None:
    """End the workers: asked to leave (``now`` False) or terminated (``now`` True: SIGTERM, then
    SIGKILL after 2 s), reaped either way; the parent's pipe ends closed."""
    for proc, conn in workers:
        if not now and proc.is_alive():
            try:
                conn.send(None)
            except OSError:
                pass
        elif proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + (10.0 if not now else 2.0)
    for proc, _ in workers:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)
    for _, conn in workers:
        conn.close()


def _run_pool(fn: Callable, shards: Sequence, workers: int, done: Callable[[int, Any], None]) -> None:
    """Shards over ``workers`` spawn processes, each fed one shard at a time through its own pipe,
    each result handed to ``done`` as it arrives.

    Not ``concurrent.futures.ProcessPoolExecutor``: SIGINT and SIGTERM raise in this thread wherever
    it is and the running workers are then terminated, and that pool's manager thread, reading a
    result that a terminated worker was half-way through writing, blocks forever on a pipe the
    parent itself keeps open; the interpreter's exit joins that thread, so the process never ended
    (seen: 2 of 55 signals timed at random). Here the parent owns every pipe end and thread-free
    ``multiprocessing.connection.wait`` is all it blocks on: a worker that dies mid-message is an
    end of its pipe (EOFError), and a stop closes everything."""
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    todo = list(enumerate(shards))[::-1]
    pool: list = []
    running: dict = {}  # parent's pipe end -> (process, shard index)

    def feed(proc, conn) -> None:
        if todo:
            i, shard = todo.pop()
            conn.send((i, shard))
            running[conn] = (proc, i)

    try:
        for w in range(workers):
            here, there = ctx.Pipe(duplex=True)
            proc = ctx.Process(target=_pool_worker, args=(there, os.getpid(), fn), name=f"e2eplan-worker-{w}")
            proc.start()
            there.close()
            pool.append((proc, here))
        for proc, conn in pool:
            feed(proc, conn)
        while running:
            for conn in wait(list(running)):
                proc, i = running.pop(conn)
                try:
                    kind, payload = conn.recv()
                except EOFError:
                    proc.join(1.0)
                    raise E2eplanError(f"a worker process ended (exit code {proc.exitcode}) while it ran shard {i} of "
                                       f"{len(shards)}") from None
                if kind == "err":
                    exc, tb = payload
                    exc.add_note(f"raised in a worker process, shard {i}:\n{tb}")
                    raise exc
                done(i, payload)
                feed(proc, conn)
    except BaseException:
        _stop_workers(pool, now=True)
        raise
    _stop_workers(pool, now=False)


SCHEDULER_TIMEOUT = "4s"
"""How long ``--scheduler`` tries to reach the Dask scheduler before the one-line error."""


def _run_dask(fn: Callable, shards: Iterable, address: str, done: Callable[[int, Any], None]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - depends on the environment
        raise E2eplanError("--scheduler needs dask.distributed: pip install 'e2eplan[dask]'") from None
    try:
        client = Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise E2eplanError(f"cannot reach Dask scheduler {address}: {exc}") from None
    with client:
        futures = client.map(fn, list(shards), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            done(index[fut.key], fut.result())
