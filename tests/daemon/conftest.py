"""A harness for whole walks through the daemon's loop and the emulator, on the virtual bus
and the simulated clock (exact time: deadlines and timeouts are asserted to the tick)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from firmware_protocol import load
from walkerd.config import WalkerConfig
from walkerd.daemon.loop import Loop
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.io.clock import SimClock
from walkerd.rig.demo import build_pair
from walkerd.rig.emulator import PlantEmulator
from walkerd.sim.scenario import Scenario, load_scenario
from walkerd.sim.simulator import REST_SPEED

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Run:
    loop: Loop
    emu: PlantEmulator
    clock: SimClock
    outs: list[TickOutput] = field(default_factory=list)

    def between(self, t0: float, t1: float) -> list[TickOutput]:
        return [o for o in self.outs if t0 <= o.t < t1]

    def first(self, pred: Callable[[TickOutput], bool], after: float = 0.0) -> TickOutput | None:
        return next((o for o in self.outs if o.t >= after and pred(o)), None)


def walk(
    sc: Scenario,
    cfg: WalkerConfig,
    until: float,
    *,
    env_guide=None,
    actions: dict[float, Callable[[Run], None]] | None = None,
    stop_at_rest: bool = False,
) -> Run:
    """Run the daemon loop against the emulator until ``until`` (s) of simulated time."""
    proto = load()
    clock = SimClock()
    outs: list[TickOutput] = []
    loop, emu = build_pair(sc, cfg, clock, proto, guide=env_guide, on_tick=outs.append)
    clock.hooks.append(emu.advance_to)
    run = Run(loop, emu, clock, outs)
    pending = sorted((actions or {}).items())

    def stop() -> bool:
        while pending and clock.now() >= pending[0][0]:
            pending.pop(0)[1](run)
        return (
            stop_at_rest
            and emu.reached_at is not None
            and abs(emu.state.v) < REST_SPEED
            and bool(outs)
            and outs[-1].mode is Mode.REACHED
        )

    try:
        loop.run(stop=stop, until=until)
    finally:
        loop.port.close()
        emu.port.close()
    return run


def scenario(name: str = "s-shape", **changes: object) -> Scenario:
    sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    return dataclasses.replace(sc, **changes) if changes else sc


@pytest.fixture(scope="session")
def s_shape_run(cfg: WalkerConfig) -> Run:
    """The whole S-shape through the daemon (shared by several tests: it takes seconds)."""
    return walk(scenario(), cfg, until=80.0, stop_at_rest=True)
