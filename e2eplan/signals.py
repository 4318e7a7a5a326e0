"""SIGINT and SIGTERM stop a stage the same way: :class:`Stopped` unwinds the stage, its writers
(no artifact under the final name) and its worker pool; the CLI prints :func:`stop_message` and
exits 128 + the signal (130, 143)."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator


class Stopped(BaseException):
    """Raised in the main thread by SIGINT or SIGTERM (not a KeyboardInterrupt, which click
    would turn into an anonymous abort): unwinds the stage, its writers and its pool."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum: int, frame) -> None:
    raise Stopped(signum)


def stop_message(signum: int) -> str:
    """The one line of a stage stopped by ``signum``."""
    name = {int(signal.SIGINT): "interrupted", int(signal.SIGTERM): "terminated"}.get(int(signum), f"stopped by signal {signum}")
    return f"e2eplan: {name}; no artifact was written under the final name"


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Stopped` inside the block (main thread only; elsewhere the
    handlers are left alone); the previous handlers come back after it."""
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _raise_stopped)
    except ValueError:  # not the main thread
        previous = {}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
