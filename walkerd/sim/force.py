"""User force profiles F(t) (N, along the heading, push positive).

Each profile is a small frozen object with ``__call__(t) -> F``; the simulator and the
emulator wrap it so that the user stops pushing once the goal is reached.
"""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass
from pathlib import Path

from walkerd.io.files import MAX_CSV_BYTES, read_bounded


@dataclass(frozen=True)
class PaperForce:
    """Section V: ``F(t) = f_p (1 + 0.1 sin(pi t / 2))``."""

    f_p: float
    ripple: float = 0.1

    def __call__(self, t: float) -> float:
        return self.f_p * (1.0 + self.ripple * math.sin(0.5 * math.pi * t))


@dataclass(frozen=True)
class StepForce:
    """Piecewise-constant force: ``levels[i]`` (N) from ``times[i]`` (s) on; 0 before."""

    times: tuple[float, ...]
    levels: tuple[float, ...]

    def __call__(self, t: float) -> float:
        i = bisect.bisect_right(self.times, t) - 1  # np.searchsorted(side="right"), no copy
        return self.levels[i] if i >= 0 else 0.0


@dataclass(frozen=True)
class PushPullPush:
    """Section VI's push-pull-push: the paper's push, then a pull, a pause, and a push again.

    ``f_p`` (N) push with the paper's ripple until ``pull_at`` (s), then ``pull_N`` (N,
    negative) for ``pull_s`` seconds, then no force for ``pause_s``, then the push again.
    """

    f_p: float
    pull_at: float = 12.0
    pull_N: float = -5.0
    pull_s: float = 3.0
    pause_s: float = 2.0

    def __call__(self, t: float) -> float:
        if self.pull_at <= t < self.pull_at + self.pull_s:
            return self.pull_N
        if self.pull_at + self.pull_s <= t < self.pull_at + self.pull_s + self.pause_s:
            return 0.0
        return self.f_p * (1.0 + 0.1 * math.sin(0.5 * math.pi * t))


@dataclass(frozen=True)
class TableForce:
    """A time series (s, N), linearly interpolated, held at its ends (from a CSV file)."""

    t: tuple[float, ...]
    F: tuple[float, ...]

    @classmethod
    def from_csv(cls, path: str | Path) -> TableForce:
        """Read columns ``t`` (s) and ``F`` (N) (a header line naming them) from ``path``: a
        regular UTF-8 file of at most :data:`~walkerd.io.files.MAX_CSV_BYTES` (else
        :class:`~walkerd.io.files.FileError`); a bad table is a one-line ``ValueError``
        (:func:`parse_table`)."""
        return cls(*parse_table(read_bounded(path, MAX_CSV_BYTES, "force table (CSV)")))

    def __call__(self, t: float) -> float:
        """``np.interp(t, self.t, self.F)`` to the bit, in O(log n): a binary search of the
        sorted times (``bisect``) and numpy's own formula. ``np.interp`` on the tuples copied
        the whole table into arrays at every call: 3 ms on 20,000 rows, against 1.5 us now
        (``bench/bench_sweep.py``), at three calls per 1 ms RK4 step."""
        ts, fs = self.t, self.F
        if len(ts) == 1:  # numpy's one-point case: F[0] everywhere, NaN included
            return float(fs[0])
        if math.isnan(t):
            return t
        j = bisect.bisect_right(ts, t) - 1  # ts[j] <= t < ts[j + 1]
        if j < 0:
            return float(fs[0])
        if j >= len(ts) - 1 or ts[j] == t:
            return float(fs[j])
        slope = (fs[j + 1] - fs[j]) / (ts[j + 1] - ts[j])
        f = slope * (t - ts[j]) + fs[j]
        if math.isnan(f):  # as numpy: an infinite slope, tried from the other end
            f = slope * (t - ts[j + 1]) + fs[j + 1]
            if math.isnan(f) and fs[j] == fs[j + 1]:
                f = fs[j]
        return float(f)


def parse_table(text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The times (s) and forces (N) of a comma-separated table: a header naming columns ``t``
    and ``F`` (in any order, among others, quoted or not), then one row per sample, times
    increasing strictly, every value a finite number. A leading byte-order mark, any line
    ending, blank lines and ``#`` comments (whole lines or a line's end) are allowed.
    Anything else is a ``ValueError`` naming the line."""
    rows = []
    for no, line in enumerate(text.removeprefix("\ufeff").splitlines(), 1):
        body = line.split("#", 1)[0]
        if body.strip():
            rows.append((no, next(csv.reader([body]))))
    if not rows:
        raise ValueError("unreadable CSV: no header line (comma-separated, naming t and F)")
    names = [c.strip() for c in rows[0][1]]
    if "t" not in names or "F" not in names:
        raise ValueError("CSV needs a header with columns t and F (comma-separated)")
    it, iF = names.index("t"), names.index("F")
    if len(rows) == 1:
        raise ValueError("CSV force table is empty: a header and no rows")
    t: list[float] = []
    F: list[float] = []
    for no, cells in rows[1:]:
        if len(cells) != len(names):
            raise ValueError(
                f"unreadable CSV: line {no} has {len(cells)} cells, the header {len(names)}"
            )
        try:
            tv, fv = float(cells[it]), float(cells[iF])
        except ValueError:
            raise ValueError(
                f"unreadable CSV: line {no}: t {cells[it].strip()!r}, F {cells[iF].strip()!r}"
                " (numbers wanted)"
            ) from None
        if not (math.isfinite(tv) and math.isfinite(fv)):
            raise ValueError(f"CSV force table has non-finite values (line {no})")
        if t and tv <= t[-1]:
            raise ValueError(f"CSV times must increase strictly (line {no}: {tv} after {t[-1]})")
        t.append(tv)
        F.append(fv)
    return tuple(t), tuple(F)
