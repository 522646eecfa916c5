"""A tiny progress bar on stderr: ``[#####.....] 12/40 label  3.1 s``.

Drawn only on a terminal (or when ``enabled=True``); otherwise silent, so pipes and JSON
output stay clean. Redrawn at most every ``min_interval`` seconds and once at the end.
"""

from __future__ import annotations

import sys
import time
from typing import IO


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

    def __enter__(self) -> Progress:
        self.draw(force=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def advance(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total) if self.total else self.done + n
        self.draw()

    def line(self) -> str:
        """The bar as text (without the carriage return)."""
        frac = self.done / self.total if self.total else 1.0
        fill = round(frac * self.width)
        return (
            f"[{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} "
            f"{self.label}  {time.monotonic() - self.t0:.1f} s"
        )

    def draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < self.min_interval and self.done < self.total:
            return
        self._last_draw = now
        self.stream.write("\r" + self.line())
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False
