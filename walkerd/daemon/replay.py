"""Replaying a tick recording: the same inputs through the same step give the same outputs.

The recording holds each tick's time, raw frames, operator commands and the replan costs
measured then; replay decodes the frames with a fresh :class:`firmware_protocol.Receiver`
(deterministic), feeds the recorded costs to the meter, and runs :func:`walkerd.daemon.tick.step`.

A recording begins as its daemon did: a first start from the header's route and goal, a
resume or a standby after a restart, or mid-run (a file that a rotation started) from the
whole state, as its header says (:mod:`walkerd.daemon.persistence`): each file replays on
its own.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from firmware_protocol import Node, Receiver, load
from walkerd.config import WalkerConfig, build, validate
from walkerd.control.guidance import GuidanceState
from walkerd.daemon import persistence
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


def _begin(
    path: str | Path, header: dict[str, Any], cfg: WalkerConfig, state: DaemonState, rx: Receiver
) -> DaemonState:
    """The state a recording's first tick begins with (``state`` for a first start), and
    ``rx`` primed: as its daemon resumed or stood by after a restart, or, for a file that a
    rotation started, the whole state its header holds, with the receiver's alive counters
    set by the frames it lists (:func:`persistence.recorded_start`)."""
    try:
        started = persistence.recorded_start(header, cfg)
        for frame_id, data in header.get("receiver") or ():
            rx.decode(int(frame_id), bytes.fromhex(data))
    except (ValueError, TypeError, KeyError) as exc:
        raise RecordingError(f"{path}: header: {exc}") from None
    return started if started is not None else state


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
    state = _begin(path, header, cfg, state, rx)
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
    """Ticks replayed, and the first divergence from the recording (``None``: identical);
    :class:`RecordingError` ``no ticks`` for a recording without a tick (nothing compared is
    not "identical")."""
    n = 0
    for n, (rec, out) in enumerate(replay(path), start=1):
        if not same_output(rec.out, out):
            return n, Divergence(n - 1, rec.t, rec.out, output_record(out))
    if n == 0:
        raise RecordingError(f"{path}: no ticks")
    return n, None
