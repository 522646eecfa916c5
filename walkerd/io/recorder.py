"""Tick recordings: the tick inputs (time, raw frames, commands, measured replan costs) and
outputs, as JSON lines, so that a recorded run replays bit-identically (floats are written
with ``repr``, which round-trips exactly).

Line 1 is a header ``{"walkerd_recording": 1, "config": {...}, "route": [...], "goal": ...}``
(the route and goal the daemon starts with); then one object per tick:
``{"t": ..., "frames": [[id, "hex"], ...], "commands": [[kind, pose], ...], "costs": [...],
"out": {"K_r": ..., "K_l": ..., "mode": ..., "reason": ...}}``.

The records are plain data (a command is ``(kind, pose or None)``, an output a mapping): the
daemon's tick types are turned into them and back by :mod:`walkerd.daemon.recording`.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from walkerd.errors import WalkerdError
from walkerd.io.bus import RxFrame

FORMAT = 1

CommandRecord = tuple[str, tuple[float, ...] | None]
"""An operator command as recorded: its kind and its pose (``None`` for none)."""


class RecordingError(WalkerdError, ValueError):
    """A recording cannot be read (one line, for the command line)."""


class Recorder:
    """Appends one JSON line per tick to ``path``; flushes at every health interval."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        self.fh: IO[str] = Path(path).open("w", encoding="utf-8")  # noqa: SIM115 - held open
        self.started = False

    def header(
        self,
        config: Mapping[str, Any],
        route: Sequence[Sequence[float]],
        goal: Sequence[float] | None,
    ) -> None:
        """Write the header: the configuration (as a mapping) and the starting route and goal."""
        self.fh.write(
            json.dumps(
                {
                    "walkerd_recording": FORMAT,
                    "config": config,
                    "route": [list(w) for w in route],
                    "goal": list(goal) if goal else None,
                }
            )
            + "\n"
        )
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
        self.fh.write(
            json.dumps(
                {
                    "t": t,
                    "frames": [[f.frame_id, f.data.hex()] for f in raw],
                    "commands": [[kind, list(pose) if pose else None] for kind, pose in commands],
                    "costs": list(costs),
                    "out": dict(out),
                }
            )
            + "\n"
        )

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


@dataclasses.dataclass(frozen=True)
class RecordedTick:
    t: float
    frames: tuple[RxFrame, ...]
    commands: tuple[CommandRecord, ...]
    costs: tuple[float, ...]
    out: dict[str, Any]


def read(path: str | Path) -> tuple[dict[str, Any], Iterator[RecordedTick]]:
    """The header (config mapping, route, goal) and an iterator over the ticks."""
    try:
        fh = Path(path).open(encoding="utf-8")  # noqa: SIM115 - closed by the iterator
        header = json.loads(fh.readline())
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{path}: not a walkerd recording: {exc}") from exc
    if not isinstance(header, dict) or header.get("walkerd_recording") != FORMAT:
        raise RecordingError(f"{path}: not a walkerd recording (format {FORMAT})")

    def ticks() -> Iterator[RecordedTick]:
        with fh:
            for n, line in enumerate(fh, start=2):
                try:
                    d = json.loads(line)
                    yield RecordedTick(
                        float(d["t"]),
                        tuple(RxFrame(int(i), bytes.fromhex(h)) for i, h in d["frames"]),
                        tuple((str(k), tuple(p) if p else None) for k, p in d["commands"]),
                        tuple(float(c) for c in d["costs"]),
                        d["out"],
                    )
                except (ValueError, KeyError, TypeError) as exc:
                    raise RecordingError(f"{path}: line {n}: {exc}") from exc

    return header, ticks()
