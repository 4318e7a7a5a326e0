"""The ``e2eplan`` console command (and ``python -m e2eplan``): SIGINT and SIGTERM end it with one
line from its first instant, while the command line is still importing, not with an import
traceback; from then on :func:`e2eplan.signals.stop_on_signals` unwinds a running stage."""

from __future__ import annotations

import os
import signal
import sys


def _stop_while_starting(signum: int, frame) -> None:
    from e2eplan.signals import stop_message  # a light module: contextlib and signal only

    os.write(2, (stop_message(signum) + "\n").encode())
    os._exit(128 + signum)  # nothing was opened or written yet


def main() -> None:
    """Run the command line and exit with its status."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop_while_starting)
    from e2eplan.cli import main as cli_main

    code = cli_main()
    for sig in (signal.SIGINT, signal.SIGTERM):  # the command is done: the default reactions while Python exits
        signal.signal(sig, signal.SIG_DFL)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
