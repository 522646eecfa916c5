"""A tiny progress bar on stderr: ``[#####.....] 12/40 label  3.1 s, 3.9/s, ETA 7 s``.

Drawn only on a terminal (or when ``enabled=True``); otherwise silent, so pipes and JSON
output stay clean. Redrawn at most every ``min_interval`` seconds and once at the end. The
ETA is the remaining count at the mean rate so far (:func:`eta_s`); it counts the workers'
start-up in the rate, so it starts pessimistic and settles. No dependency: walkerd's runtime
needs stay few.
"""

from __future__ import annotations

import math
import sys
import time
from typing import IO


def eta_s(done: int, total: int, elapsed_s: float) -> float | None:
    """Seconds left at the mean rate so far: ``elapsed * (total - done) / done``; ``None``
    before the first item is done, 0 when all are."""
    if done >= total:
        return 0.0
    if done <= 0 or not elapsed_s > 0:
        return None
    return elapsed_s * (total - done) / done


def duration(s: float) -> str:
    """``7 s``, ``2:05`` (min:s), ``1:02:05`` (h:min:s): seconds, rounded up."""
    n = math.ceil(s)
    if n < 60:
        return f"{n} s"
    h, rest = divmod(n, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class Progress:
    """``with Progress(total, "label") as bar: ... bar.advance()``."""

    def __init__(
        self,
        total: int,
        label: str = "",
        *,
        stream: IO[str] | None = None,
        enabled: bool | None = None,
        width: int = 30,
        min_interval: float = 0.1,
    ) -> None:
        self.total, self.label, self.width = max(int(total), 0), label, width
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.enabled = isatty() if enabled is None else enabled
        self.min_interval = min_interval
        self.done = 0
        self.t0 = time.monotonic()
        self._last_draw = -float("inf")
        self._width_drawn = 0

    def __enter__(self) -> Progress:
        self.draw(force=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def advance(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total) if self.total else self.done + n
        self.draw()

    def line(self, now: float | None = None) -> str:
        """The bar as text (without the carriage return) at monotonic time ``now``."""
        elapsed = (time.monotonic() if now is None else now) - self.t0
        frac = self.done / self.total if self.total else 1.0
        fill = round(frac * self.width)
        text = (
            f"[{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} "
            f"{self.label}  {elapsed:.1f} s"
        )
        if self.done and elapsed > 0:
            text += f", {self.done / elapsed:.3g}/s"
        left = eta_s(self.done, self.total, elapsed)
        if left is not None and self.done < self.total:
            text += f", ETA {duration(left)}"
        return text

    def draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < self.min_interval and self.done < self.total:
            return
        self._last_draw = now
        text = self.line(now)
        pad = max(0, self._width_drawn - len(text))  # a shorter line over a longer one
        self._width_drawn = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False
