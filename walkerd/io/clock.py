"""Clocks: the monotonic clock of production and a simulated clock for tests and the demo.

A clock tells the time (``now``, s), waits for an absolute deadline (``sleep_until``) and
measures CPU time (``cpu``, s). The simulated clock advances only when asked to; each
advance first runs the registered world hooks up to the new time (the plant emulator), so a
whole walk runs faster than real time and the same way every time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...
    def cpu(self) -> float: ...


class MonotonicClock:
    """``time.monotonic`` for deadlines, ``time.thread_time`` for CPU cost."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)

    def cpu(self) -> float:
        return time.thread_time()


class SimClock:
    """Simulated time. ``sleep_until(t)`` runs every hook ``h(t)`` and then sets the time.

    ``charge(dt)`` models computation: it moves both the time and the CPU clock on by
    ``dt`` seconds (a slow tick, a replan over budget), running the hooks as well.
    """

    def __init__(self, t0: float = 0.0) -> None:
        self.t = t0
        self._cpu = 0.0
        self.hooks: list[Callable[[float], Any]] = []

    def now(self) -> float:
        return self.t

    def cpu(self) -> float:
        return self._cpu

    def sleep_until(self, t: float) -> None:
        if t > self.t:
            for h in self.hooks:
                h(t)
            self.t = t

    def charge(self, dt: float) -> None:
        self._cpu += dt
        self.sleep_until(self.t + dt)
