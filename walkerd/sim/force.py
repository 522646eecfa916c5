"""User force profiles F(t) (N, along the heading, push positive).

Each profile is a small frozen object with ``__call__(t) -> F``; the simulator and the
emulator wrap it so that the user stops pushing once the goal is reached.
"""

from __future__ import annotations

import bisect
import csv
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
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
    """A time series (s, N), linearly interpolated, held at its ends (from a CSV file).

    ``source``: the file it was read from (for reports; not compared, not hashed)."""

    t: tuple[float, ...]
    F: tuple[float, ...]
    source: str = field(default="", compare=False)

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        t_range: tuple[float, float] | None = None,
        F_range: tuple[float, float] | None = None,
    ) -> TableForce:
        """Read columns ``t`` (s) and ``F`` (N) (a header line naming them) from ``path``: a
        regular UTF-8 file of at most :data:`~walkerd.io.files.MAX_CSV_BYTES` (else
        :class:`~walkerd.io.files.FileError`); a bad table, or a time (s) or force (N)
        outside ``t_range`` or ``F_range`` (inclusive), is a one-line ``ValueError``
        (:func:`parse_table`)."""
        text = read_bounded(path, MAX_CSV_BYTES, "force table (CSV)")
        return cls(*parse_table(text, t_range, F_range), source=str(path))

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


DELIMITERS = (",", ";", "\t")
"""The cell separators a table may use, tried in this order on its header line: a comma, a
semicolon (Excel where the decimal separator is a comma), a tab."""

SHOW_CHARS = 40
"""A cell echoed in an error is cut to this many characters (an ellipsis after)."""

_LINE = re.compile(r"[^\r\n]*(?:\r\n|\r|\n)|[^\r\n]+\Z")
_NUMBER = re.compile(
    r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf(?:inity)?|nan)", re.IGNORECASE
)
"""A number as a CSV cell may write it: ASCII digits, an optional sign, point and exponent
(``inf`` and ``nan`` read, then refused as not finite). ``float`` alone would also take
``1_000``, non-ASCII digits (``\u0661``) and inner spaces."""
"""A line with its ending: only ``\\r\\n``, ``\\r`` and ``\\n`` end lines (not ``\\f``, ``\\x85``,
``\\u2028`` and the others of ``str.splitlines``)."""


def _show(cell: str) -> str:
    """``repr`` of ``cell`` stripped, cut to :data:`SHOW_CHARS` characters."""
    cell = cell.strip()
    return repr(cell) if len(cell) <= SHOW_CHARS else repr(cell[:SHOW_CHARS]) + "..."


def _show_cells(cells: list[str], most: int = 8) -> str:
    """The cells, each cut (:func:`_show`), at most ``most`` of them."""
    shown = [_show(c) for c in cells[:most]] + (["..."] if len(cells) > most else [])
    return "[" + ", ".join(shown) + "]"


def _records(lines: list[str], delimiter: str) -> Iterator[tuple[int, list[str]]]:
    """``(line number from 1, cells)`` of each record of ``lines`` (each line with its ending);
    a record spans lines where a quoted cell holds a line break. Between records, blank lines
    and comments (lines whose first non-blank character is ``#``) are skipped; inside a quoted
    cell every line is the cell's. A quoting error is a one-line ``ValueError``."""
    at_start, taken, first = True, 0, 0

    def feed() -> Iterator[str]:
        nonlocal at_start, taken, first
        while taken < len(lines):
            line = lines[taken]
            taken += 1
            if at_start:
                if _skipped(line):
                    continue
                at_start, first = False, taken
            yield line

    # The reader takes lines only as it needs them, so a record starts at the first line
    # taken after the previous record.
    reader = csv.reader(feed(), delimiter=delimiter, strict=True, skipinitialspace=True)
    while True:
        at_start = True
        try:
            cells = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            problem = str(exc)
            if "end of data" in problem:
                problem = f"line {first}: a quoted cell is not closed (a '\"' is missing)"
            elif "field limit" in problem:  # named by the line where the record starts
                limit = csv.field_size_limit()
                problem = f"line {first}: a cell of more than {limit:,} characters"
            else:
                problem = f"line {taken}: {problem}"
            raise ValueError(f"unreadable CSV: {problem}") from None
        yield first, cells


def _skipped(line: str) -> bool:
    """Whether ``line``, between records, is skipped: blank, or a comment (its first non-blank
    character ``#``)."""
    body = line.strip()
    return not body or body.startswith("#")


def _delimiters(lines: list[str]) -> list[str]:
    """:data:`DELIMITERS` by how often each occurs outside quotes on the header line (the
    first not skipped, to its end outside quotes), most first (a tie in their order), those
    that do not occur left out but for the first."""
    counts = dict.fromkeys(DELIMITERS, 0)
    quoted = False
    start = next((i for i, line in enumerate(lines) if not _skipped(line)), len(lines))
    for line in lines[start:]:  # in a quoted cell, a line like a comment is the cell's
        for c in line:
            if c == '"':
                quoted = not quoted  # "" in a quoted cell: out and in again
            elif not quoted and c in counts:
                counts[c] += 1
        if not quoted:
            break
    ranked = sorted(DELIMITERS, key=lambda d: -counts[d])
    return ranked[:1] + [d for d in ranked[1:] if counts[d]]


def _header(lines: list[str]) -> tuple[str, int, list[str]]:
    """The delimiter, the header's line number and its names (stripped): the delimiters of
    :func:`_delimiters` are tried in turn, the first whose header names ``t`` and ``F`` is
    taken; else a one-line ``ValueError``: the first delimiter's quoting error, or the
    header's cells with it."""
    first: ValueError | tuple[int, list[str]] | None = None
    for delimiter in _delimiters(lines):
        try:
            head = next(_records(lines, delimiter), None)
        except ValueError as exc:
            first = first or exc
            continue
        if head is None:
            raise ValueError("unreadable CSV: no header line (naming columns t and F)")
        names = [c.strip() for c in head[1]]
        if "t" in names and "F" in names:
            return delimiter, head[0], names
        first = first or head
    if isinstance(first, ValueError):
        raise first
    assert first is not None  # a delimiter was tried
    no, cells = first
    raise ValueError(
        f"CSV needs a header naming columns t and F (comma-, semicolon- or tab-separated): "
        f"line {no} was taken as the header, its cells {_show_cells(cells)}"
    )


def _number(cell: str, decimal_comma: bool) -> float | None:
    """The number in ``cell`` (:data:`_NUMBER`; with ``decimal_comma``, ``0,5`` is 0.5),
    else ``None``."""
    s = cell.strip()
    if decimal_comma and s.count(",") == 1 and "." not in s:
        s = s.replace(",", ".")
    return float(s) if _NUMBER.fullmatch(s) else None


def parse_table(
    text: str,
    t_range: tuple[float, float] | None = None,
    F_range: tuple[float, float] | None = None,
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The times (s) and forces (N) of a CSV table: a header naming columns ``t`` and ``F``
    (in any order, among others, quoted or not, each once), then one row per sample, times
    increasing strictly, every value a finite number, within ``t_range`` (s) and ``F_range``
    (N) (inclusive; ``None``: any).

    Cells are separated by commas, semicolons or tabs: the one most frequent outside quotes
    on the header line (a comma on a tie), or if its header does not name ``t`` and ``F``,
    the next that does (:func:`_delimiters`). With semicolons or tabs a value may have a
    decimal comma (``0,5``; unambiguous there). Quoting is CSV's (``"`` around a cell, ``""``
    in it; a quoted cell may hold a separator, a ``#`` or a line break). A leading byte-order
    mark, the line endings ``\\r\\n``, ``\\r`` and ``\\n``, blank lines and comment lines (whose
    first non-blank character is ``#``) are allowed. Anything else is a one-line
    ``ValueError`` naming the line (cells echoed in it cut to :data:`SHOW_CHARS`)."""
    lines = _LINE.findall(text.removeprefix("\ufeff"))
    delimiter, head_no, names = _header(lines)
    for name in ("t", "F"):
        if names.count(name) > 1:
            raise ValueError(
                f"unreadable CSV: line {head_no}: the header names column {name} "
                f"{names.count(name)} times"
            )
    it, iF = names.index("t"), names.index("F")
    decimal_comma = delimiter != ","
    records = _records(lines, delimiter)
    next(records)  # the header
    t: list[float] = []
    F: list[float] = []
    for no, cells in records:
        if len(cells) != len(names):
            raise ValueError(
                f"unreadable CSV: line {no} has {len(cells)} cells, the header {len(names)}"
            )
        tv, fv = _number(cells[it], decimal_comma), _number(cells[iF], decimal_comma)
        if tv is None or fv is None:
            raise ValueError(
                f"unreadable CSV: line {no}: t {_show(cells[it])}, F {_show(cells[iF])}"
                " (numbers wanted)"
            )
        for name, v, cell in (("t", tv, cells[it]), ("F", fv, cells[iF])):
            if not math.isfinite(v):
                what = "beyond any float" if "n" not in cell.lower() else "not finite"
                raise ValueError(
                    f"CSV force table has non-finite values (line {no}): {name} "
                    f"{_show(cell)} is {what}"
                )
        for name, v, bounds, unit in (("t", tv, t_range, "s"), ("F", fv, F_range, "N")):
            if bounds is not None and not bounds[0] <= v <= bounds[1]:
                raise ValueError(
                    f"CSV force table out of range (line {no}): {name} {v!r} {unit}, must be "
                    f"within [{bounds[0]:g}, {bounds[1]:g}] {unit}"
                )
        if t and tv <= t[-1]:
            raise ValueError(f"CSV times must increase strictly (line {no}: {tv} after {t[-1]})")
        t.append(tv)
        F.append(fv)
    if not t:
        raise ValueError("CSV force table is empty: a header and no rows")
    return tuple(t), tuple(F)
