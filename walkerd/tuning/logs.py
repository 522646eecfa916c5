"""Reading and writing bus logs: CAN logs (candump ``.log``, Vector ``.asc``, ``.blf``, through
python-can's readers and writers) and walkerd tick recordings (:mod:`walkerd.io.recorder`).

Everything that reads a log goes through :func:`read_log`, which gives a :class:`BusLog`:
the frames in file order with their timestamps, the frames whose id the protocol does not
know (counted, kept out of ``frames``), and, for a tick recording, its header and ticks. A log
that cannot be read, is empty, or holds no frame of the protocol raises :class:`LogError`
(one line naming the file). :func:`find_gaps` lists the stretches where a cyclic message was
silent for longer than its DBC timeout.

Only this module and :mod:`.capture` touch python-can's message type.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

import can

from firmware_protocol import Protocol, load
from walkerd.errors import WalkerdError
from walkerd.io.files import MAX_CAN_LOG_BYTES, FileError, bounded_lines, loads_json, open_regular
from walkerd.io.recorder import RecordedTick, RecordingError
from walkerd.io.recorder import read as read_recording

CAN_LOG_SUFFIXES = (".log", ".asc", ".blf")
"""CAN log formats read and written (by file name suffix)."""
TIME_DIGITS = 6
"""CAN log timestamps are rounded to 1 us, candump's resolution, so that each format's own
representation (BLF: integer nanoseconds, truncated) gives the same times."""


class LogError(WalkerdError, ValueError):
    """A log cannot be used (one line, for the command line)."""


@dataclass(frozen=True)
class LoggedFrame:
    """A frame of a log: time (s, the log's clock), id, payload."""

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


@dataclass
class BusLog:
    """A log read into memory. ``kind`` is ``"can"`` or ``"recording"``."""

    path: str
    kind: str
    frames: list[LoggedFrame]
    unknown_ids: Counter[int] = field(default_factory=Counter)
    error_frames: int = 0
    header: dict[str, Any] | None = None  # tick recordings only
    ticks: list[RecordedTick] | None = None  # tick recordings only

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
            "unknown_ids": {f"0x{i:03X}": n for i, n in sorted(self.unknown_ids.items())},
            "error_frames": self.error_frames,
        }


def is_recording(path: str | Path) -> bool:
    """The file is a regular file that starts with a walkerd tick recording header."""
    try:
        with open_regular(path, "log") as fh:
            _, line = next(bounded_lines(fh, path, "log"), (1, ""))
        head = loads_json(line, path, 1)
    except FileError:
        return False
    return isinstance(head, dict) and "walkerd_recording" in head


def read_log(path: str | Path, proto: Protocol | None = None) -> BusLog:
    """Read a CAN log or a tick recording (by content, then suffix); raise :class:`LogError`."""
    proto = proto or load()
    p = Path(path)
    try:  # a regular file of a bounded size (python-can's readers open it again by name)
        open_regular(p, "log", MAX_CAN_LOG_BYTES).close()
    except FileError as exc:
        raise LogError(str(exc)) from exc
    known = {m.frame_id for m in proto.messages}
    if is_recording(p):
        return _read_recording(p, known)
    if p.suffix.lower() not in CAN_LOG_SUFFIXES:
        raise LogError(
            f"{path}: unknown log format (a walkerd tick recording, or a CAN log "
            f"named {', '.join('*' + s for s in CAN_LOG_SUFFIXES)})"
        )
    log = BusLog(str(path), "can", [])
    try:
        for msg in can.LogReader(p):
            if msg.is_error_frame:
                log.error_frames += 1
                continue
            if msg.is_remote_frame:
                continue
            fid = int(msg.arbitration_id)
            if msg.is_extended_id or fid not in known:
                log.unknown_ids[fid] += 1
                continue
            log.frames.append(
                LoggedFrame(
                    round(float(msg.timestamp), TIME_DIGITS),
                    fid,
                    bytes(msg.data),
                    bool(msg.is_extended_id),
                )
            )
    except Exception as exc:  # python-can's readers raise anything on a corrupt file
        raise LogError(f"{path}: unreadable {p.suffix} log: {type(exc).__name__}: {exc}") from exc
    _check(log)
    return log


def _read_recording(p: Path, known: set[int]) -> BusLog:
    try:
        header, it = read_recording(p)
        ticks = list(it)
    except RecordingError as exc:
        raise LogError(str(exc)) from exc
    log = BusLog(str(p), "recording", [], header=header, ticks=ticks)
    for rec in ticks:
        for f in rec.frames:
            if f.is_extended_id or f.frame_id not in known:
                log.unknown_ids[f.frame_id] += 1
            else:
                log.frames.append(LoggedFrame(rec.t, f.frame_id, f.data, f.is_extended_id))
    if not ticks:
        raise LogError(f"{p}: the recording has no ticks")
    _check(log)
    return log


def _check(log: BusLog) -> None:
    if not log.frames:
        extra = (
            f" ({sum(log.unknown_ids.values())} frames of unknown ids)" if log.unknown_ids else ""
        )
        raise LogError(f"{log.path}: no frame of the walker protocol in the log{extra}")
    ts = [f.t for f in log.frames]
    back = sum(1 for a, b in pairwise(ts) if b < a - 1e-6)
    if back:
        raise LogError(
            f"{log.path}: timestamps go backwards {back} times: not one recording of one bus"
        )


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


class LogWriter:
    """Write frames to a CAN log through python-can's writer for the file's suffix
    (``.log`` candump, ``.asc``, ``.blf``). A ``.blf`` file is complete only after
    :meth:`close` (its header is written last); the text formats are valid line by line."""

    def __init__(self, path: str | Path, channel: str = "can0") -> None:
        p = Path(path)
        if p.suffix.lower() not in CAN_LOG_SUFFIXES:
            raise LogError(f"{path}: unknown CAN log suffix (use {', '.join(CAN_LOG_SUFFIXES)})")
        try:
            self.writer = can.Logger(p)
        except (OSError, ValueError) as exc:
            raise LogError(f"{path}: cannot write: {exc}") from exc
        self.path, self.channel, self.count = str(p), channel, 0

    def write(
        self,
        t: float,
        frame_id: int,
        data: bytes,
        is_extended_id: bool = False,
        is_error_frame: bool = False,
    ) -> None:
        self.writer.on_message_received(
            can.Message(
                timestamp=t,
                arbitration_id=frame_id,
                data=data,
                is_extended_id=is_extended_id,
                is_error_frame=is_error_frame,
                channel=self.channel,
                is_rx=True,
            )
        )
        self.count += 1

    def close(self) -> None:
        self.writer.stop()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
