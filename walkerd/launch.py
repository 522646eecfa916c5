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


def _script(module: str) -> Callable[[], int]:
    """The entry point of the script that runs ``walkerd.cli.<module>``."""

    def main() -> int:
        return launch(module)

    main.__name__ = main.__qualname__ = module
    return main


walker_sim = _script("walker_sim")
walker_plant = _script("walker_plant")
walkerd = _script("walkerd")
walker_tune = _script("walker_tune")
walker_replay = _script("walker_replay")
walker_monitor = _script("walker_monitor")
walker_identify = _script("walker_identify")
walker_config = _script("walker_config")
