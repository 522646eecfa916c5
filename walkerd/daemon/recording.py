"""The daemon's tick types as the plain records of :mod:`walkerd.io.recorder`, and back: what
the loop writes, and what the replay of a recording compares against."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from walkerd.daemon.tick import Command, TickOutput
from walkerd.io.recorder import CommandRecord


def command_record(c: Command) -> CommandRecord:
    """A command as recorded: ``(kind, pose or None)``."""
    return c.kind, c.pose


def command_of(rec: CommandRecord) -> Command:
    """The command a record holds."""
    kind, pose = rec
    return Command(kind, pose)  # type: ignore[arg-type]  # a recorded pose has three items


def output_record(out: TickOutput) -> dict[str, Any]:
    """What a recording keeps of a tick's output: the gains (N m s/rad), mode and reason."""
    return {"K_r": out.K_r, "K_l": out.K_l, "mode": out.mode.value, "reason": out.reason}


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def same_output(recorded: Mapping[str, Any], out: TickOutput) -> bool:
    """Whether ``out`` is the recorded output, bit for bit (NaN equal to NaN)."""
    return (
        _same(out.K_r, recorded["K_r"])
        and _same(out.K_l, recorded["K_l"])
        and out.mode.value == recorded["mode"]
        and out.reason == recorded["reason"]
    )
