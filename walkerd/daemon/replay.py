"""Replaying a tick recording: the same inputs through the same step give the same outputs.

The recording holds each tick's time, raw frames, operator commands and the replan costs
measured then; replay decodes the frames with a fresh :class:`firmware_protocol.Receiver`
(deterministic), feeds the recorded costs to the meter, and runs :func:`walkerd.daemon.tick.step`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from firmware_protocol import Node, Receiver, load
from walkerd.config import WalkerConfig, build, validate
from walkerd.control.guidance import GuidanceState
from walkerd.daemon.env import Env
from walkerd.daemon.recording import command_of, output_record, same_output
from walkerd.daemon.tick import DaemonState, TickInput, TickOutput, step
from walkerd.io.frames import decode_raw
from walkerd.io.recorder import RecordedTick, RecordingError, read


@dataclass(frozen=True)
class Divergence:
    """The first tick whose replayed output differs from the recorded one."""

    index: int
    t: float
    recorded: dict[str, Any]
    replayed: dict[str, Any]


def replay(path: str | Path) -> Iterator[tuple[RecordedTick, TickOutput]]:
    """Each recorded tick with its replayed output."""
    header, ticks = read(path)
    source = str(path)
    try:
        cfg = validate(build(WalkerConfig, header["config"], source), source)
    except KeyError as exc:
        raise RecordingError(f"{path}: header has no {exc}") from exc
    proto = load()
    env = Env.build(cfg, proto)
    rx = Receiver(proto, node=Node.PC)
    route = tuple(tuple(w) for w in header.get("route") or ())
    goal = tuple(header["goal"]) if header.get("goal") else None
    state = (
        replace(
            DaemonState.initial(cfg),
            guidance=GuidanceState.with_route(route),
            goal=goal,
            route_pending=False,
        )
        if route
        else DaemonState.initial(cfg)
    )
    for rec in ticks:
        costs = iter(rec.costs)

        def meter(fn: Callable[[], Any], costs: Iterator[float] = costs) -> tuple[Any, float]:
            return fn(), next(costs, 0.0)

        state, out = step(
            state,
            TickInput(
                rec.t, decode_raw(rx, list(rec.frames), rec.t), tuple(map(command_of, rec.commands))
            ),
            env,
            meter,
        )
        yield rec, out


def first_divergence(path: str | Path) -> tuple[int, Divergence | None]:
    """Ticks replayed, and the first divergence from the recording (``None``: identical)."""
    n = 0
    for n, (rec, out) in enumerate(replay(path), start=1):
        if not same_output(rec.out, out):
            return n, Divergence(n - 1, rec.t, rec.out, output_record(out))
    return n, None
