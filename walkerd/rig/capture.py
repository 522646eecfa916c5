"""Recording a bus to a log, and making logs from the daemon and the plant emulator.

:class:`TapPort` wraps a :class:`~walkerd.io.bus.CanPort` and writes every frame it sends to
one or more :class:`~walkerd.tuning.logs.LogWriter` s, stamped by a time function. Wrapping the
daemon's port (stamped with the simulated clock) and the emulator's port (stamped with the
emulator's 1 ms tick) gives the log a passive logger on the bus would have taken, in the order
the frames were sent and with their simulated timestamps (plus an epoch: the logs carry real
times, :class:`~walkerd.tuning.logs.LogWriter`). :func:`capture_walk` runs a scenario that way
(daemon loop and emulator on a fresh virtual channel, simulated time), writing CAN logs and,
optionally, the daemon's own tick recording of the same run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from firmware_protocol import load
from walkerd.config import WalkerConfig
from walkerd.daemon.loop import Loop
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.io.bus import Port, RxFrame
from walkerd.io.clock import SimClock
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.pair import build_pair
from walkerd.sim.scenario import Scenario
from walkerd.sim.simulator import REST_SPEED
from walkerd.tuning.logs import LogWriter


class TapPort:
    """A port that writes each frame it sends successfully to ``sinks``, at ``now()``
    (``first``: the time of its first frame, s, None before)."""

    def __init__(self, port: Port, now: Callable[[], float], sinks: Sequence[LogWriter]) -> None:
        self.port, self.now, self.sinks = port, now, list(sinks)
        self.first: float | None = None

    def send(self, frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        ok = self.port.send(frame_id, data, timeout)
        if ok:
            t = self.now()
            if self.first is None:
                self.first = t
            for s in self.sinks:
                s.write(t, frame_id, data)
        return ok

    def drain(self, limit: int = 10_000) -> list[RxFrame]:
        return self.port.drain(limit)

    def close(self) -> None:
        self.port.close()

    @property
    def send_errors(self) -> int:
        return self.port.send_errors

    @property
    def last_error(self) -> str | None:
        return self.port.last_error


STAND_S = 10.0
"""A captured walk's standing time before the scenario starts, s (the gyro's bias learnt)."""
LOG_EPOCH = 1_767_225_600.0
"""The epoch of a captured walk's logs by default (2026-01-01T00:00:00Z, s since 1970: the
simulated clock's 0): fixed, so that a capture is the same file every time."""


@dataclass
class CapturedWalk:
    """The run behind a captured log: the daemon's tick outputs, the loop and the emulator
    (true state, gain log, trace), the files written, and ``origin``, the simulated time of
    the first frame logged (s: a log's times are from it, :func:`walkerd.tuning.logs.read_log`)."""

    loop: Loop
    emu: PlantEmulator
    outputs: list[TickOutput] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    origin: float = 0.0


def capture_walk(
    sc: Scenario,
    cfg: WalkerConfig,
    logs: Sequence[str | Path],
    *,
    record: str | Path | None = None,
    until: float | None = None,
    stop_at_rest: bool = True,
    stand_s: float = STAND_S,
    epoch: float = LOG_EPOCH,
) -> CapturedWalk:
    """Walk ``sc`` through the daemon and the emulator in simulated time, logging the bus to
    every path in ``logs`` (format by suffix) and the daemon's ticks to ``record``.

    The walker stands ``stand_s`` (s) first (the daemon learns the gyro's bias; logged too),
    then the scenario runs. Stops when the walker is at rest after the goal
    (``stop_at_rest``), or at ``until`` (s of the scenario), or at its time limit. The logs'
    timestamps are ``epoch`` (s since 1970) plus the simulated time."""
    proto = load()
    clock = SimClock()
    outputs: list[TickOutput] = []
    loop, emu = build_pair(
        sc,
        cfg,
        clock,
        proto,
        record=str(record) if record else None,
        on_tick=outputs.append,
        stand_s=stand_s,
    )
    writers = [LogWriter(p, channel="vcan0", epoch=epoch) for p in logs]
    taps = (TapPort(loop.port, clock.now, writers), TapPort(emu.port, lambda: emu.time, writers))
    loop.port, emu.port = taps
    clock.hooks.append(emu.advance_to)
    end = stand_s + min(until if until is not None else sc.duration_s, sc.duration_s)

    def stop() -> bool:
        return (
            stop_at_rest
            and emu.reached_at is not None
            and abs(emu.state.v) < REST_SPEED
            and bool(outputs)
            and outputs[-1].mode is Mode.REACHED
        )

    try:
        loop.run(stop=stop, until=end)
    finally:
        loop.port.close()
        emu.port.close()
        for w in writers:
            w.close()
    files = [str(p) for p in logs] + ([str(record)] if record else [])
    firsts = [t.first for t in taps if t.first is not None]
    return CapturedWalk(loop, emu, outputs, files, min(firsts) if firsts else 0.0)
