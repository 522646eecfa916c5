"""Stop signals in the commands: SIGTERM raised as SIGINT is, and blocks that a stop waits for.

Python turns SIGINT (Ctrl-C) into ``KeyboardInterrupt``, which the commands already turn into
a clean stop: workers stopped, the runs kept, one line, exit 130. SIGTERM (``timeout``, a CI
job cancelled, ``kill``) killed the process at once instead, leaving its worker processes
behind; :func:`sigterm_raises` makes it :class:`Terminated`, a ``KeyboardInterrupt``, so the
same paths stop cleanly for it (exit 143). :func:`stop_deferred` holds either signal for a
block that must run whole (a journal line written and counted).

Python runs a signal's handler in the main thread, whichever thread the kernel delivered the
signal to: blocking a signal in one thread alone does not hold it (another thread takes it),
so both swap the handler, in the main thread only (no other thread is ever interrupted).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a command."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where a Ctrl-C raises ``KeyboardInterrupt`` (:func:`sigterm_raises`)."""


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _raise_terminated(_signum: int, _frame: FrameType | None) -> None:
    raise Terminated


def _restore(signum: int, handler: object) -> None:
    """``handler`` back for ``signum`` (``None``, one not set from Python: the default)."""
    signal.signal(signum, signal.SIG_DFL if handler is None else handler)  # type: ignore[arg-type]


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """SIGTERM in the block raises :class:`Terminated` (in the main thread; elsewhere the block
    simply runs). A command that handles SIGTERM itself sets its own handler inside."""
    if not _in_main_thread():
        yield
        return
    before = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        _restore(signal.SIGTERM, before)


@contextlib.contextmanager
def stop_deferred() -> Iterator[None]:
    """Run the block whole: a SIGINT or SIGTERM meanwhile whose handler is Python's (a
    ``KeyboardInterrupt``, :class:`Terminated`) is held and handed to that handler once the
    block ends, the first one only (a second is the same stop). A signal with the system's
    default action is left to it: nothing could follow it anyway."""
    if not _in_main_thread():
        yield
        return
    held: list[signal.Signals] = []

    def hold(signum: int, _frame: FrameType | None) -> None:
        held.append(signal.Signals(signum))

    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    swapped = [s for s, h in before.items() if callable(h)]
    for s in swapped:
        signal.signal(s, hold)
    try:
        yield
    finally:
        for s in swapped:
            _restore(s, before[s])
        if held:
            handler = before[held[0]]
            assert callable(handler)
            handler(held[0], None)
