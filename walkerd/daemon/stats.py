"""The loop's statistics: fixed-size windows of timings with percentiles, run counters, and a
rate limit for repeated warnings (the ``ros2_control`` way: period and execution time
published, overruns logged throttled)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class Window:
    """A fixed-size ring of floats (no growth over a run) with percentiles."""

    def __init__(self, n: int) -> None:
        self.buf = np.zeros(n)
        self.n = 0
        self.i = 0

    def add(self, x: float) -> None:
        self.buf[self.i] = x
        self.i = (self.i + 1) % self.buf.size
        self.n = min(self.n + 1, self.buf.size)

    def stats(self) -> dict[str, float]:
        if not self.n:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan}
        a = self.buf[: self.n]
        p50, p99 = np.percentile(a, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}

    def clear(self) -> None:
        self.n = self.i = 0


@dataclass
class LoopStats:
    """Counters of the whole run, and windows since the last health line."""

    ticks: int = 0
    tick_errors: int = 0
    overruns: int = 0
    late_ticks: int = 0
    error_frames: int = 0
    send_failures: int = 0
    lateness: Window = field(default_factory=lambda: Window(4096))
    exec_wall: Window = field(default_factory=lambda: Window(4096))
    exec_cpu: Window = field(default_factory=lambda: Window(4096))


class RateLimit:
    """At most one event per ``every`` seconds per key; counts the suppressed ones."""

    def __init__(self, every: float) -> None:
        self.every = every
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, key: str, now: float) -> int | None:
        """``None`` to stay quiet, else the number suppressed since the last one."""
        if now - self.last.get(key, -math.inf) < self.every:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
            return None
        self.last[key] = now
        return self.suppressed.pop(key, 0)
