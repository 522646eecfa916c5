"""Reading and writing bus logs: CAN logs (every format python-can reads and writes: candump
``.log``, Vector ``.asc`` and ``.blf``, ``.csv``, PEAK ``.trc``, ``.db`` (SQLite), ``.mf4`` with
python-can's optional asammdf; the text and binary ones also gzipped, ``.log.gz``; ``-``: a
candump ``-L`` log on stdin) and walkerd tick recordings (:mod:`walkerd.io.recorder`).

Everything that reads a log goes through :func:`read_log`, which gives a :class:`BusLog`:
the frames in time order with their timestamps **relative to the first frame** (s; the log's
own clock, an epoch time for a candump log, is kept as ``BusLog.origin``), the frames whose
id the protocol does not know (counted, kept out of ``frames``), and, for a tick recording,
its header and ticks. Frames logged out of order by at most ``reorder_window_s`` (two
processes' frames timestamped on receive: steps back of a few ms) are sorted
(:func:`reorder`) and reported; a log that cannot be read, is empty, holds no frame of the
protocol or steps back further raises :class:`LogError` (one line naming the file).
:func:`find_gaps` lists the stretches where a cyclic message was silent for longer than its
DBC timeout, :func:`gap_summary` summarises them per message.

Only this module and :mod:`.capture` touch python-can's message type.
"""

from __future__ import annotations

import gzip
import heapq
import importlib.util
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any, BinaryIO, TextIO, cast

import can

from firmware_protocol import Protocol, load
from walkerd.errors import WalkerdError
from walkerd.io.files import MAX_CAN_LOG_BYTES, FileError, bounded_lines, loads_json, open_regular
from walkerd.io.recorder import RecordedTick, RecordingError
from walkerd.io.recorder import read as read_recording

CAN_LOG_SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc", ".db", ".mf4")
"""CAN log formats read and written (by file name suffix): python-can's readers and writers."""
GZIP_SUFFIXES = tuple(s + ".gz" for s in (".log", ".asc", ".blf", ".csv", ".trc", ".mf4"))
"""The same gzipped (python-can decompresses them; not ``.db``)."""
STDIN = "-"
"""The log name that reads a candump ``-L`` log from stdin
(``candump -L can0 | walker-replay -``)."""
TIME_DIGITS = 6
"""CAN log timestamps are rounded to 1 us, candump's resolution, so that each format's own
representation (BLF: integer nanoseconds, truncated) gives the same times."""
REORDER_WINDOW_S = 0.05
"""Default of ``--reorder-window-s``: frames stepping back in time by at most this (s) are
sorted. A log of two processes each timestamping its own frames on receive (candump, or
python-can's ``can.logger``, of walkerd and walker-plant on one vcan) steps back by up to
some 20 ms; 50 ms, a BrakeCommand timeout, is far below any cyclic period a sort could
reorder across wrongly (the slowest cyclic message, the heartbeats, is 100 ms)."""


class LogError(WalkerdError, ValueError):
    """A log cannot be used (one line, for the command line)."""


@dataclass(frozen=True)
class LoggedFrame:
    """A frame of a log: time (s, from the log's first frame), id, payload."""

    t: float
    frame_id: int
    data: bytes
    is_extended_id: bool = False


@dataclass(frozen=True)
class Gap:
    """A cyclic message silent for longer than its DBC timeout: from ``t0`` to ``t1`` (s)."""

    message: str
    t0: float
    t1: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "message": self.message,
            "from_s": self.t0,
            "to_s": self.t1,
            "length_s": self.t1 - self.t0,
        }


@dataclass(frozen=True)
class Reordering:
    """What :func:`reorder` did: frames that came after a later-stamped one (``frames``),
    the largest step back (s), the window (s)."""

    frames: int = 0
    max_step_back_s: float = 0.0
    window_s: float = REORDER_WINDOW_S

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "max_step_back_s": self.max_step_back_s,
            "window_s": self.window_s,
        }


@dataclass
class BusLog:
    """A log read into memory. ``kind`` is ``"can"`` or ``"recording"``; frame times are
    relative to the first frame, at ``origin`` (s) of the log's own clock."""

    path: str
    kind: str
    frames: list[LoggedFrame]
    unknown_ids: Counter[int] = field(default_factory=Counter)
    error_frames: int = 0
    header: dict[str, Any] | None = None  # tick recordings only
    ticks: list[RecordedTick] | None = None  # tick recordings only
    origin: float = 0.0
    reordered: Reordering = field(default_factory=Reordering)
    cut_line: int | None = None
    """A text log's last line, cut short (no newline: a logger stopped mid-line), not read."""

    @property
    def span(self) -> tuple[float, float]:
        return self.frames[0].t, self.frames[-1].t

    def describe(self) -> dict[str, Any]:
        t0, t1 = self.span
        return {
            "path": self.path,
            "kind": self.kind,
            "frames": len(self.frames),
            "from_s": t0,
            "to_s": t1,
            "origin_s": self.origin,
            "reordered": self.reordered.as_dict(),
            "unknown_ids": {f"0x{i:03X}": n for i, n in sorted(self.unknown_ids.items())},
            "error_frames": self.error_frames,
            "cut_last_line": self.cut_line,
        }


class StepBackError(LogError):
    """A timestamp earlier than a previous one by more than the reorder window."""

    def __init__(self, index: int, t: float, step: float, window: float) -> None:
        super().__init__(f"item {index} (t = {t}) is {step * 1e3:.3f} ms older than one before")
        self.index, self.t, self.step, self.window = index, t, step, window


def reorder(
    items: Iterable[tuple[float, Any]], window_s: float, stats: list[Reordering] | None = None
) -> Iterator[tuple[float, Any]]:
    """``(t, item)`` pairs in time order, equal times in input order: a stable sort within a
    sliding window of ``window_s`` (s) behind the latest time seen (a heap: memory bounded by
    the frames of one window). Raises :class:`StepBackError` when an item is older than the
    latest by more than ``window_s``. At the end, appends a :class:`Reordering` to ``stats``."""
    heap: list[tuple[float, int, Any]] = []
    latest = -float("inf")
    late, worst = 0, 0.0
    for i, (t, item) in enumerate(items):
        if t < latest:
            step = latest - t
            if step > window_s:
                raise StepBackError(i, t, step, window_s)
            late, worst = late + 1, max(worst, step)
        else:
            latest = t
        heapq.heappush(heap, (t, i, item))
        while heap[0][0] < latest - window_s:
            t0, _, it = heapq.heappop(heap)
            yield t0, it
    while heap:
        t0, _, it = heapq.heappop(heap)
        yield t0, it
    if stats is not None:
        stats.append(Reordering(late, worst, window_s))


def is_recording(path: str | Path) -> bool:
    """The file is a regular file that starts with a walkerd tick recording header."""
    if str(path) == STDIN:
        return False
    try:
        with open_regular(path, "log") as fh:
            _, line = next(bounded_lines(fh, path, "log"), (1, ""))
        head = loads_json(line, path, 1)
    except FileError:
        return False
    return isinstance(head, dict) and "walkerd_recording" in head


def log_suffix(path: str | Path) -> str:
    """The format suffix of a CAN log's name (``.log``, ``.asc.gz``, ...; lower case)."""
    p = Path(path)
    s = p.suffix.lower()
    if s == ".gz" and len(p.suffixes) >= 2:
        return p.suffixes[-2].lower() + s
    return s


def supported() -> str:
    return ", ".join("*" + s for s in CAN_LOG_SUFFIXES + GZIP_SUFFIXES)


TEXT_READERS = {".log": can.CanutilsLogReader, ".asc": can.ASCReader}
"""The text formats read line by line here (:class:`_TextLines`), gzipped too."""


class _TextLines:
    """A text log's lines, as python-can's text readers take them: at most ``limit``
    characters in all (a pipe has no size), counted (:attr:`at`: the line being read, for an
    error's message), a UTF-8 byte-order mark at the start dropped, and a last line without
    its newline (a logger cut off mid-line) held back: not read, its number in :attr:`cut`.
    An iterator (python-can's ASC reader reads its header, then goes on with the same one)."""

    def __init__(self, stream: TextIO | BinaryIO, limit: int) -> None:
        self.stream, self.limit, self.read = stream, limit, 0
        self.at = 0  # the number of the line last read from the stream
        self.cut: int | None = None
        self._held: str | None = None

    def __iter__(self) -> _TextLines:
        return self

    def _next_raw(self) -> str | None:
        raw = self.stream.readline(self.limit + 1)
        if not raw:
            return None
        self.read += len(raw)
        if self.read > self.limit:
            raise ValueError(f"more than {self.limit} bytes")
        self.at += 1
        # (a file's bytes, decoded line by line: a bad byte is named on its own line)
        line = raw if isinstance(raw, str) else raw.decode("utf-8")
        return line.removeprefix("\ufeff") if self.at == 1 else line

    def __next__(self) -> str:
        line = self._held if self._held is not None else self._next_raw()
        self._held = None
        if line is None:
            raise StopIteration
        if not line.endswith("\n"):
            self.cut = self.at  # (the last line: nothing follows one without its newline)
            raise StopIteration
        return line

    def close(self) -> None:  # python-can's reader closes its file at the end: ours, after
        pass


def _messages(
    path: str | Path, stdin: TextIO | None, lines: list[_TextLines]
) -> Iterator[can.Message]:
    """The messages of the log; a text log's lines (:class:`_TextLines`) put in ``lines``."""
    if str(path) == STDIN:
        if stdin is None:
            raise LogError("-: stdin is read once, by the command: give a file here")
        lines.append(_TextLines(stdin, MAX_CAN_LOG_BYTES))
        return iter(can.CanutilsLogReader(cast(TextIO, lines[-1])))
    suffix = log_suffix(path)
    if suffix not in CAN_LOG_SUFFIXES + GZIP_SUFFIXES:
        raise LogError(
            f"{path}: unknown log format {suffix or '(no suffix)'} (a walkerd tick recording, "
            f"a CAN log named {supported()}, or - for a candump -L log on stdin)"
        )
    if suffix.startswith(".mf4") and importlib.util.find_spec("asammdf") is None:
        raise LogError(f"{path}: reading .mf4 needs asammdf (pip install asammdf), not installed")
    text = TEXT_READERS.get(suffix.removesuffix(".gz"))
    if text is None:
        return iter(can.LogReader(Path(path)))
    return _text_messages(Path(path), text, suffix.endswith(".gz"), lines)


def _text_messages(
    path: Path, reader: Any, gzipped: bool, lines: list[_TextLines]
) -> Iterator[can.Message]:
    """A text log's messages, read by ``reader`` (python-can's) over :class:`_TextLines`."""
    with gzip.open(path, "rb") if gzipped else path.open("rb") as fh:
        lines.append(_TextLines(cast(BinaryIO, fh), MAX_CAN_LOG_BYTES))
        yield from reader(cast(TextIO, lines[-1]))


def read_log(
    path: str | Path,
    proto: Protocol | None = None,
    *,
    reorder_window_s: float = REORDER_WINDOW_S,
    stdin: TextIO | None = None,
) -> BusLog:
    """Read a CAN log or a tick recording (by content, then suffix; ``-``: a candump log on
    ``stdin``), frames sorted within ``reorder_window_s`` (s); raise :class:`LogError`."""
    proto = proto or load()
    p = Path(path)
    if str(path) != STDIN:
        try:  # a regular file of a bounded size (python-can's readers open it again by name)
            open_regular(p, "log", MAX_CAN_LOG_BYTES).close()
        except FileError as exc:
            raise LogError(str(exc)) from exc
    known = {m.frame_id for m in proto.messages}
    if is_recording(p):
        return _read_recording(p, known)
    log = BusLog(str(path), "can", [])
    name = "stdin (candump -L)" if str(path) == STDIN else log_suffix(p)

    lines: list[_TextLines] = []  # (a text log's: where a failure is, a cut last line)

    def frames() -> Iterator[tuple[float, LoggedFrame]]:
        for msg in _messages(path, stdin, lines):
            if msg.is_error_frame:
                log.error_frames += 1
                continue
            if msg.is_remote_frame:
                continue
            fid = int(msg.arbitration_id)
            if msg.is_extended_id or fid not in known:
                log.unknown_ids[fid] += 1
                continue
            t = float(msg.timestamp)
            if not first:
                first.append(t)
            yield t, LoggedFrame(t, fid, bytes(msg.data), bool(msg.is_extended_id))

    first: list[float] = []  # the first frame's time in the file
    stats: list[Reordering] = []
    raw: list[tuple[float, LoggedFrame]] = []
    try:
        raw.extend(reorder(frames(), reorder_window_s, stats))
    except StepBackError as exc:  # (a LogError without the file's name)
        raise LogError(
            f"{path}: timestamps go back {exc.step * 1e3:.3f} ms at t = "
            f"{exc.t - first[0]:.6f} s (from the first frame), beyond the reorder window "
            f"of {exc.window * 1e3:g} ms (--reorder-window-s): not one recording of one bus?"
        ) from exc
    except LogError:
        raise
    except Exception as exc:  # python-can's readers raise anything on a corrupt file
        where = f"line {lines[0].at}: " if lines and lines[0].at else ""
        why = " ".join(f"{type(exc).__name__}: {exc}".split())[:200]
        raise LogError(f"{path}: unreadable {name} log: {where}{why}") from exc
    if lines and lines[0].cut is not None:
        log.cut_line = lines[0].cut
    if raw:
        log.origin = raw[0][0]
        log.frames = [
            LoggedFrame(round(t - log.origin, TIME_DIGITS), f.frame_id, f.data, f.is_extended_id)
            for t, f in raw
        ]
    ro = stats[0] if stats else Reordering(window_s=reorder_window_s)
    log.reordered = Reordering(ro.frames, round(ro.max_step_back_s, TIME_DIGITS), ro.window_s)
    _check(log)
    return log


def _read_recording(p: Path, known: set[int]) -> BusLog:
    try:
        header, it = read_recording(p)
        ticks = list(it)
    except RecordingError as exc:
        raise LogError(str(exc)) from exc
    log = BusLog(str(p), "recording", [], header=header, ticks=ticks)
    if not ticks:
        raise LogError(f"{p}: the recording has no ticks")
    log.origin = ticks[0].t
    for rec in ticks:
        for f in rec.frames:
            if f.is_extended_id or f.frame_id not in known:
                log.unknown_ids[f.frame_id] += 1
            else:
                log.frames.append(
                    LoggedFrame(
                        round(rec.t - log.origin, TIME_DIGITS), f.frame_id, f.data, f.is_extended_id
                    )
                )
    _check(log)
    return log


def _check(log: BusLog) -> None:
    if not log.frames:
        extra = (
            f" ({sum(log.unknown_ids.values())} frames of unknown ids)" if log.unknown_ids else ""
        )
        raise LogError(f"{log.path}: no frame of the walker protocol in the log{extra}")
    if any(b.t < a.t for a, b in pairwise(log.frames)):  # (tick recordings: the daemon's clock)
        raise LogError(f"{log.path}: the ticks' times go backwards: not one recording")


def find_gaps(log: BusLog, proto: Protocol, messages: tuple[str, ...] | None = None) -> list[Gap]:
    """Stretches where a cyclic message (default: every cyclic message seen in the log) had
    no frame for longer than its DBC timeout, between its first and last frame."""
    by_id: dict[int, list[float]] = {}
    for f in log.frames:
        by_id.setdefault(f.frame_id, []).append(f.t)
    gaps: list[Gap] = []
    for m in proto.messages:
        if m.cycle_time is None or m.frame_id not in by_id:
            continue
        if messages is not None and m.name not in messages:
            continue
        ts = by_id[m.frame_id]
        gaps.extend(Gap(m.name, a, b) for a, b in pairwise(ts) if b - a > m.timeout_s + 1e-9)
    return sorted(gaps, key=lambda g: (g.t0, g.message))


def gap_summary(gaps: Iterable[Gap]) -> list[dict[str, Any]]:
    """Per message, in order of its first gap: how many gaps (``count``), their total and
    the longest's length (s), when the longest and the first began (s, from the first
    frame)."""
    by: dict[str, list[Gap]] = {}
    for g in gaps:
        by.setdefault(g.message, []).append(g)
    out = []
    for name, gs in sorted(by.items(), key=lambda kv: min(g.t0 for g in kv[1])):
        longest = max(gs, key=lambda g: (g.t1 - g.t0, -g.t0))
        out.append(
            {
                "message": name,
                "count": len(gs),
                "total_s": sum(g.t1 - g.t0 for g in gs),
                "longest_s": longest.t1 - longest.t0,
                "longest_from_s": longest.t0,
                "first_from_s": min(g.t0 for g in gs),
            }
        )
    return out


def format_gaps(
    summary: list[dict[str, Any]], details: list[dict[str, Any]] | None, note: str = ""
) -> list[str]:
    """The printed gap lines: one per message (``summary``: :func:`gap_summary`), and with
    ``details`` (:meth:`Gap.as_dict` s) one per gap."""
    lines = [
        f"  GAPS: {s['message']}: {s['count']} silences beyond its timeout, "
        f"{s['total_s']:.3f} s in all, longest {s['longest_s']:.3f} s from t = "
        f"{s['longest_from_s']:.3f} s, first from t = {s['first_from_s']:.3f} s{note}"
        for s in summary
    ]
    for g in details or ():
        lines.append(
            f"  GAP: {g['message']} silent {g['length_s']:.3f} s from t = {g['from_s']:.3f} s{note}"
        )
    return lines


def format_reordering(described: dict[str, Any]) -> list[str]:
    """A line on the frames sorted back into time order (none if none were)."""
    ro = described.get("reordered") or {}
    if not ro.get("frames"):
        return []
    return [
        f"  reordered: {ro['frames']} frames logged after a later one (steps back up to "
        f"{ro['max_step_back_s'] * 1e3:.3f} ms, within --reorder-window-s "
        f"{ro['window_s']:g} s), sorted"
    ]


class LogWriter:
    """Write frames to a CAN log through python-can's writer for the file's suffix
    (:data:`CAN_LOG_SUFFIXES`, gzipped or not). Each frame's timestamp is ``epoch + t``:
    ``epoch`` is when the log's clock read 0, in s since 1970 (the shell passes
    ``time.time()`` at the start; tests a fixed epoch), so that the log carries real times
    (can-utils' ``log2asc`` takes a log starting at 0 as not started). A ``.blf`` file is
    complete only after :meth:`close` (its header is written last); the text formats are
    valid line by line."""

    def __init__(self, path: str | Path, channel: str = "can0", *, epoch: float = 0.0) -> None:
        p = Path(path)
        suffix = log_suffix(p)
        if suffix not in CAN_LOG_SUFFIXES + GZIP_SUFFIXES or suffix == ".blf.gz":
            raise LogError(f"{path}: unknown CAN log suffix (use {supported()})")
        try:
            self.writer = can.Logger(p)
        except (OSError, ValueError, ImportError) as exc:
            raise LogError(f"{path}: cannot write: {exc}") from exc
        self.path, self.channel, self.count, self.epoch = str(p), channel, 0, epoch
        self._lock = threading.Lock()  # (walkerd demo --realtime: the emulator's thread too)

    def write(
        self,
        t: float,
        frame_id: int,
        data: bytes,
        is_extended_id: bool = False,
        is_error_frame: bool = False,
    ) -> None:
        msg = can.Message(
            timestamp=self.epoch + t,
            arbitration_id=frame_id,
            data=data,
            is_extended_id=is_extended_id,
            is_error_frame=is_error_frame,
            channel=self.channel,
            is_rx=True,
        )
        with self._lock:
            self.writer.on_message_received(msg)
            self.count += 1

    def close(self) -> None:
        with self._lock:
            drain_sqlite(self.writer, self.count)
            self.writer.stop()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def drain_sqlite(writer: Any, count: int, timeout_s: float = 30.0) -> None:
    """Wait (at most ``timeout_s``) until python-can's ``SqliteWriter`` has written ``count``
    messages: its thread writes in batches of 500 and, stopped with more queued, drops them
    (python-can 4.6). Any other writer: nothing to wait for."""
    if not isinstance(writer, can.SqliteWriter):
        return
    end = time.monotonic() + timeout_s
    while writer.num_frames < count and time.monotonic() < end:
        time.sleep(0.02)
