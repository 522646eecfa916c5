"""The console scripts' entry points: each imports its command with Ctrl-C held, then runs it.

A command's module imports numpy, the protocol and the rest before its ``main`` can catch
anything: a Ctrl-C in that first half second gave a traceback from an import, or was lost in
one (Python reports a ``KeyboardInterrupt`` raised in an import lock's callback as ignored,
and the command then ran to its end). Here SIGINT and SIGTERM are blocked while the module
is imported (threads started meanwhile, a BLAS pool's, keep them blocked), then unblocked: a
Ctrl-C pressed meanwhile is the one line ``PROG: interrupted`` and exit 130, as anywhere in
the command (:func:`walkerd.cli.execute`); a SIGTERM ends the process as it would have.

Only the standard library is imported here, and ``walkerd/__init__.py`` imports nothing.
"""

from __future__ import annotations

import importlib
import signal
import sys
from collections.abc import Callable

HELD = {signal.SIGINT, signal.SIGTERM}
EXIT_INTERRUPTED = 130  # (:data:`walkerd.cli.EXIT_INTERRUPTED`, not imported: it is heavy)


def launch(module: str) -> int:
    """Import ``walkerd.cli.<module>`` with :data:`HELD` blocked and return its ``main()``
    (the script's name is the module's, with dashes)."""
    try:
        before = signal.pthread_sigmask(signal.SIG_BLOCK, HELD)
        try:
            main: Callable[[], int] = importlib.import_module(f"walkerd.cli.{module}").main
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, before)  # (a held Ctrl-C lands here)
    except KeyboardInterrupt:
        sys.stderr.write(f"{module.replace('_', '-')}: interrupted\n")
        return EXIT_INTERRUPTED
    return main()


def walker_sim() -> int:
    return launch("walker_sim")


def walker_plant() -> int:
    return launch("walker_plant")


def walkerd() -> int:
    return launch("walkerd")


def walker_tune() -> int:
    return launch("walker_tune")


def walker_replay() -> int:
    return launch("walker_replay")


def walker_monitor() -> int:
    return launch("walker_monitor")


def walker_identify() -> int:
    return launch("walker_identify")


def walker_config() -> int:
    return launch("walker_config")
