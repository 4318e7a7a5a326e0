"""Run independent shards of a stage in order-preserving parallel (DESIGN §7b).

Shards run in a local ``spawn`` process pool (no PyBullet, Open3D or HDF5 state is ever
forked), or on a Dask cluster when ``scheduler`` names one. Results come back in shard order,
so the artifact does not depend on how the work was split. ``fn`` must be a module-level
function (picklable) and each shard's result must depend on the shard alone.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from e2eplan.errors import E2eplanError

S = TypeVar("S")
R = TypeVar("R")


def progress_bar(unit: str, *, disable: bool = False) -> Progress:
    """A rich progress bar showing done/total, the rate in ``unit``/s and the time left."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=disable,
        transient=False,
    )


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
    import time

    t0 = time.perf_counter()
    produced = 0
    with progress_bar(unit, disable=quiet) as bar:
        task = bar.add_task(description, total=len(shards), rate="")

        def done(i: int, result: Any) -> None:
            nonlocal produced
            results[i] = result
            produced += count(result) if count is not None else 1
            rate = produced / max(time.perf_counter() - t0, 1e-9)
            bar.update(task, advance=1, rate=f"{rate:,.1f} {unit}/s")

        if scheduler:
            _run_dask(fn, shards, scheduler, done)
        elif workers == 1 or len(shards) <= 1:
            for i, shard in enumerate(shards):
                done(i, fn(shard))
        else:
            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(workers, len(shards)), mp_context=ctx) as pool:
                futures = {pool.submit(fn, shard): i for i, shard in enumerate(shards)}
                from concurrent.futures import as_completed

                for fut in as_completed(futures):
                    done(futures[fut], fut.result())
    return results


def _run_dask(fn: Callable, shards: Iterable, address: str, done: Callable[[int, Any], None]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - depends on the environment
        raise E2eplanError("--scheduler needs dask.distributed: pip install 'e2eplan[dask]'") from None
    try:
        client = Client(address, timeout="4s")
    except (OSError, TimeoutError) as exc:
        raise E2eplanError(f"cannot reach Dask scheduler {address}: {exc}") from None
    with client:
        futures = client.map(fn, list(shards), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            done(index[fut.key], fut.result())
