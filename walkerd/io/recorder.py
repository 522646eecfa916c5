"""Tick recordings: the tick inputs (time, raw frames, commands, measured replan costs) and
outputs, as JSON lines, so that a recorded run replays bit-identically (floats are written
with ``repr``, which round-trips exactly).

Line 1 is a header ``{"walkerd_recording": 1, "config": {...}, "route": [...], "goal": ...}``
(the route and goal the daemon starts with), with, for a daemon that resumed after a
restart, ``"resume": {"snapshot": {...}, "t": ...}`` or, for one that stood by,
``"pose_unknown": true`` (:mod:`walkerd.daemon.persistence`), and, in a file that a rotation
started, ``"continues": "NAME", "part": N`` (the file before it in the series); then one
object per tick: ``{"t": ..., "frames": [[id, "hex"], ...], "commands": [[kind, pose], ...],
"costs": [...], "out": {"K_r": ..., "K_l": ..., "mode": ..., "reason": ...}}``.

The records are plain data (a command is ``(kind, pose or None)``, an output a mapping): the
daemon's tick types are turned into them and back by :mod:`walkerd.daemon.recording`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import structlog

from walkerd.errors import WalkerdError
from walkerd.io.bus import RxFrame
from walkerd.io.files import FileError, bounded_lines, loads_json, open_regular

log = structlog.get_logger("walkerd")

FORMAT = 1

CommandRecord = tuple[str, tuple[float, ...] | None]
"""An operator command as recorded: its kind and its pose (``None`` for none)."""


class RecordingError(WalkerdError, ValueError):
    """A recording cannot be read, or cannot be created (one line, for the command line)."""


class Recorder:
    """Writes one JSON line per tick; flushes at every health interval. Never raises once
    open: a write error (a full disk) stops the recording, logged once, and the daemon goes
    on (:attr:`error` says why).

    ``Recorder(path)``: the one file ``path``, replaced (the demo's and the capture tools'
    outputs, in folders they own). :meth:`series` (``walkerd run``): never truncates, a
    series beside ``path``: ``path`` itself if absent, else ``STEM.N.SUFFIX`` with ``N`` one
    above the highest present, so a restart starts a new file next to the old ones; a file
    reaching ``max_bytes`` is closed and the next one started (header first: its line names
    the file it ``continues``); beyond ``keep`` files, the oldest are removed. Raises
    :class:`RecordingError` (one line) if the file cannot be created.
    """

    def __init__(self, path: str | Path, *, _series: tuple[int, int] | None = None) -> None:
        self.base = Path(path)
        self.path = str(path)
        self.max_bytes, self.keep = _series if _series is not None else (0, 0)
        self.started = False
        self.error: str | None = None
        self.bytes = 0  # in the current file
        self.files: list[str] = []  # written by this recorder, in order
        self._header: dict[str, Any] | None = None
        self.continuation: Callable[[], Mapping[str, Any]] | None = None
        """What a continuation file's header adds (the loop's pose snapshot: a replay
        without the files before it begins from there)."""
        self.fh: IO[str] | None = None
        if _series is None:
            self.fh = self._open(self.base, "w")
        else:
            self._next_file()

    @classmethod
    def series(cls, path: str | Path, max_bytes: int, keep: int) -> Recorder:
        """A never-truncating, rotating series beside ``path`` (``max_bytes`` B per file,
        ``keep`` files kept). ``path`` must be a regular file if it exists (never a device:
        ``/dev/full`` is refused, a full disk later only stops the recording)."""
        p = Path(path)
        if (p.exists() or p.is_symlink()) and not (p.is_file() and not p.is_symlink()):
            raise RecordingError(f"{p}: cannot write the recording: not a regular file")
        return cls(path, _series=(max_bytes, keep))

    # -- the files ------------------------------------------------------------------------

    def _open(self, path: Path, mode: str) -> IO[str]:
        try:
            fh = path.open(mode, encoding="utf-8")
        except OSError as exc:
            raise RecordingError(
                f"{path}: cannot write the recording: {exc.strerror or exc}"
            ) from exc
        self.path = str(path)
        self.files.append(self.path)
        self.bytes = 0
        return fh

    def _index(self, p: Path) -> int | None:
        """The series index of ``p`` (``base`` itself is 0), or None if not of the series."""
        b = self.base
        if p.name == b.name:
            return 0
        head, tail = f"{b.stem}.", b.suffix
        mid = p.name[len(head) : len(p.name) - len(tail)] if tail else p.name[len(head) :]
        ok = p.name.startswith(head) and p.name.endswith(tail) and mid.isdigit()
        return int(mid) if ok and mid[0] != "0" else None

    def existing(self) -> list[Path]:
        """The series' files present, oldest first."""
        folder = self.base.parent
        try:
            found = [(self._index(p), p) for p in folder.iterdir()]
        except OSError:
            return []
        return [p for i, p in sorted((i, p) for i, p in found if i is not None)]

    def _next_file(self) -> None:
        """Open the next file of the series (exclusively: nothing is ever truncated)."""
        for _ in range(100):  # another writer may take a name first
            have = self.existing()
            n = 1 + max((self._index(p) or 0 for p in have), default=-1)
            path = (
                self.base
                if n == 0
                else self.base.with_name(f"{self.base.stem}.{n}{self.base.suffix}")
            )
            try:
                self.fh = self._open(path, "x")
                break
            except RecordingError:
                if not path.exists():
                    raise
        else:
            raise RecordingError(f"{self.base}: cannot find a free recording file name")
        self._prune()

    def _prune(self) -> None:
        for old in self.existing()[: -self.keep or None] if self.keep else ():
            if str(old) != self.path:
                with contextlib.suppress(OSError):
                    old.unlink()

    def _rotate(self) -> None:
        assert self.fh is not None and self._header is not None
        prev = Path(self.path).name
        self.fh.close()
        self.fh = None
        self._next_file()
        try:
            extra = dict(self.continuation()) if self.continuation is not None else {}
        except Exception:  # what the daemon adds is a help for a replay: never a failure
            extra = {}
        self._line({**self._header, **extra, "continues": prev, "part": len(self.files) - 1})

    # -- writing --------------------------------------------------------------------------

    def _stop(self, exc: BaseException) -> None:
        self.error = f"{type(exc).__name__}: {exc}"
        fh, self.fh = self.fh, None
        if fh is not None:
            with contextlib.suppress(OSError, ValueError):
                fh.close()
        log.error("recording_stopped", path=self.path, error=self.error, files=self.files)

    def _line(self, record: Mapping[str, Any]) -> None:
        if self.fh is None:
            return
        try:
            text = json.dumps(record) + "\n"
            if self.max_bytes and self.started and self.bytes + len(text) > self.max_bytes:
                self._rotate()
                assert self.fh is not None
            self.fh.write(text)
            self.bytes += len(text)
        except (OSError, ValueError, TypeError) as exc:  # RecordingError is a ValueError
            self._stop(exc)

    @property
    def recording(self) -> bool:
        """Whether ticks are still being written (no error so far, not closed)."""
        return self.fh is not None

    def header(
        self,
        config: Mapping[str, Any],
        route: Sequence[Sequence[float]],
        goal: Sequence[float] | None,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        """Write the header: the configuration (as a mapping) and the starting route and
        goal, and ``extra`` (how the daemon's state began: :mod:`walkerd.daemon.persistence`)."""
        self._header = {
            "walkerd_recording": FORMAT,
            "config": dict(config),
            "route": [list(w) for w in route],
            "goal": list(goal) if goal else None,
        }
        self._line({**self._header, **(extra or {})})
        self.started = True

    def write(
        self,
        t: float,
        raw: Sequence[RxFrame],
        commands: Sequence[CommandRecord],
        costs: Sequence[float],
        out: Mapping[str, Any],
    ) -> None:
        """One tick: its time (s), raw frames, commands, replan costs (s) and output."""
        if self.fh is None:
            return
        self._line(
            {
                "t": t,
                "frames": [[f.frame_id, f.data.hex()] for f in raw],
                "commands": [[kind, list(pose) if pose else None] for kind, pose in commands],
                "costs": list(costs),
                "out": dict(out),
            }
        )

    def flush(self) -> None:
        if self.fh is None:
            return
        try:
            self.fh.flush()
        except (OSError, ValueError) as exc:
            self._stop(exc)

    def close(self) -> None:
        if self.fh is None:
            return
        try:
            self.fh.close()
        except (OSError, ValueError) as exc:
            self._stop(exc)
        self.fh = None


@dataclasses.dataclass(frozen=True)
class RecordedTick:
    t: float
    frames: tuple[RxFrame, ...]
    commands: tuple[CommandRecord, ...]
    costs: tuple[float, ...]
    out: dict[str, Any]


MAX_POSE_M = 1e5
"""Recorded coordinates are within this, m (the largest ``path.workspace_m``)."""


def _number(v: Any) -> bool:
    """A JSON number that is a plain finite float or a small int (not a bool)."""
    if isinstance(v, bool):
        return False
    if isinstance(v, int):
        return abs(v) <= 2**63
    return isinstance(v, float) and math.isfinite(v)


def _pose(v: Any, what: str) -> tuple[float, ...]:
    """A recorded pose ``[x m, y m, theta rad]``: three finite numbers within the workspace."""
    if not (isinstance(v, list) and len(v) == 3 and all(map(_number, v))):
        raise ValueError(f"{what}: must be [x, y, theta], three finite numbers, got {_short(v)}")
    if max(abs(v[0]), abs(v[1])) > MAX_POSE_M:
        raise ValueError(f"{what}: |x| and |y| must be at most {MAX_POSE_M:g} m, got {v}")
    return tuple(v)


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_header(header: Any) -> dict[str, Any]:
    """The header, checked: format, a config mapping, a route of poses, a goal pose or null
    (other keys are checked by their readers: :mod:`walkerd.daemon.persistence`)."""
    if not isinstance(header, dict) or header.get("walkerd_recording") != FORMAT:
        raise ValueError(f"not a walkerd recording (format {FORMAT})")
    if "config" not in header:
        raise ValueError("header has no 'config'")
    if not isinstance(header["config"], dict):
        raise ValueError(f"header: config: must be a mapping, got {_short(header['config'])}")
    route = header.get("route")
    if route is not None and not isinstance(route, list):
        raise ValueError(f"header: route: must be a list of poses, got {_short(route)}")
    for i, w in enumerate(route or ()):
        _pose(w, f"header: route[{i}]")
    if header.get("goal") is not None:
        _pose(header["goal"], "header: goal")
    return header


def _list(d: dict[str, Any], key: str) -> list[Any]:
    v = d.get(key)
    if not isinstance(v, list):
        raise ValueError(f"{key}: must be a list, got {_short(v)}")
    return v


def _tick(d: Any) -> RecordedTick:
    """One tick's record, checked (:class:`ValueError` naming the field)."""
    if not isinstance(d, dict):
        raise ValueError(f"a tick must be an object, got {_short(d)}")
    if not _number(d.get("t")):
        raise ValueError(f"t: must be a finite number, got {_short(d.get('t'))}")
    frames, commands, costs = (_list(d, k) for k in ("frames", "commands", "costs"))
    out = d.get("out")
    rx = []
    for f in frames:
        if not (isinstance(f, list) and len(f) == 2 and isinstance(f[0], int)):
            raise ValueError(f"frames: each must be [id, hex], got {_short(f)}")
        if isinstance(f[0], bool) or not 0 <= f[0] < 1 << 29:
            raise ValueError(f"frames: id out of range: {_short(f[0])}")
        if not isinstance(f[1], str) or len(f[1]) > 128:
            raise ValueError(f"frames: payload must be hex of at most 64 bytes, got {_short(f)}")
        rx.append(RxFrame(f[0], bytes.fromhex(f[1])))
    cmds: list[CommandRecord] = []
    for c in commands:
        if not (isinstance(c, list) and len(c) == 2 and isinstance(c[0], str)):
            raise ValueError(f"commands: each must be [kind, pose or null], got {_short(c)}")
        cmds.append((c[0], None if c[1] is None else _pose(c[1], "commands: pose")))
    if not all(_number(c) and c >= 0 for c in costs):
        raise ValueError("costs: must be finite numbers >= 0")
    if not (
        isinstance(out, dict)
        and all(isinstance(out.get(k), int | float) for k in ("K_r", "K_l"))
        and all(isinstance(out.get(k), str) for k in ("mode", "reason"))
    ):
        raise ValueError(f"out: must hold K_r, K_l, mode and reason, got {_short(out)}")
    return RecordedTick(float(d["t"]), tuple(rx), tuple(cmds), tuple(float(c) for c in costs), out)


def read(path: str | Path) -> tuple[dict[str, Any], Iterator[RecordedTick]]:
    """The header (config mapping, route, goal) and an iterator over the ticks.

    Only a regular file is read (:func:`walkerd.io.files.open_regular`), line by line, each
    line at most :data:`walkerd.io.files.MAX_JSON_LINE_BYTES` and nested at most
    :data:`walkerd.io.files.MAX_JSON_DEPTH` deep; every field is checked. Any failure is a
    :class:`RecordingError` naming the file and the line."""
    try:
        fh = open_regular(path, "recording")
    except FileError as exc:
        raise RecordingError(str(exc)) from exc
    lines = bounded_lines(fh, path, "recording")
    try:
        first = next(lines, None)
        if first is None:
            raise ValueError(f"empty file: not a walkerd recording (format {FORMAT})")
        header = _check_header(loads_json(first[1], path, 1))
    except FileError as exc:
        fh.close()
        raise RecordingError(str(exc)) from exc
    except ValueError as exc:
        fh.close()
        raise RecordingError(f"{path}: {exc}") from exc

    def ticks() -> Iterator[RecordedTick]:
        last = -math.inf  # (the daemon's ticks are at increasing times of its clock)
        with fh:
            try:
                for n, line in lines:
                    try:
                        tick = _tick(loads_json(line, path, n))
                    except FileError:
                        raise
                    except (ValueError, KeyError, TypeError, OverflowError) as exc:
                        raise RecordingError(f"{path}: line {n}: {exc}") from exc
                    if not tick.t > last:
                        raise RecordingError(
                            f"{path}: line {n}: a tick at t = {tick.t!r} s, not after the one "
                            f"before ({last!r} s): a tick written twice, or not one recording"
                        )
                    last = tick.t
                    yield tick
            except FileError as exc:
                raise RecordingError(str(exc)) from exc

    return header, ticks()
