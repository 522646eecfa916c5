"""The two-port virtual rig: a daemon loop and the plant emulator on one fresh channel of
python-can's in-process ``virtual`` bus, the daemon's config made for the scenario.

Used by ``walkerd demo`` (:mod:`walkerd.rig.demo`), the capture of emulator-made logs
(:mod:`walkerd.rig.capture`), the tests and the benchmarks.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

from firmware_protocol import Protocol
from walkerd.config import WalkerConfig
from walkerd.control.guidance import GuidanceState
from walkerd.daemon.env import Env, GuideFn
from walkerd.daemon.loop import Loop
from walkerd.daemon.tick import TickOutput
from walkerd.io.bus import CanPort, Port, open_bus, open_port
from walkerd.io.clock import Clock
from walkerd.io.recorder import Recorder
from walkerd.rig.emulator import PlantEmulator
from walkerd.sim.scenario import Scenario
from walkerd.sim.simulator import make_route

_channels = itertools.count()


def daemon_config(sc: Scenario, cfg: WalkerConfig) -> WalkerConfig:
    """The daemon's config for a scenario: odometry starts at the scenario's start pose."""
    return dataclasses.replace(
        cfg,
        daemon=dataclasses.replace(cfg.daemon, start_pose=sc.start, goal=None, control_socket=None),
    )


def guided_loop(
    sc: Scenario,
    cfg: WalkerConfig,
    clock: Clock,
    proto: Protocol,
    port: Port,
    *,
    guide: GuideFn | None = None,
    recorder: Recorder | None = None,
    on_tick: Callable[[TickOutput], Any] | None = None,
) -> Loop:
    """A daemon loop on ``port`` with the config made for the scenario (:func:`daemon_config`)
    and its route already set, from the scenario's start (``guide`` replaces the guidance
    step: fault injection)."""
    dcfg = daemon_config(sc, cfg)
    route, _ = make_route(sc, cfg)
    env = Env.build(dcfg, proto, guide) if guide is not None else None
    loop = Loop(dcfg, port, clock, proto, env=env, on_tick=on_tick, recorder=recorder)
    loop.state = dataclasses.replace(
        loop.state,
        guidance=GuidanceState.with_route(route, sc.start, cfg.path.turning_radius),
        goal=route[-1],
        route_pending=False,
    )
    return loop


def build_pair(
    sc: Scenario,
    cfg: WalkerConfig,
    clock: Clock,
    proto: Protocol,
    *,
    channel: str | None = None,
    guide: GuideFn | None = None,
    record: str | None = None,
    on_tick: Callable[[TickOutput], Any] | None = None,
    history: int | None = None,
    stand_s: float = 0.0,
) -> tuple[Loop, PlantEmulator]:
    """A daemon loop (:func:`guided_loop`) and an emulator on one fresh virtual channel.

    ``guide`` replaces the guidance step (fault injection); the walker stands ``stand_s``
    seconds before the scenario starts (``PlantEmulator.walk_start``)."""
    channel = channel or f"walkerd-demo-{next(_channels)}"
    ids = [m.frame_id for m in proto.messages]
    recorder = Recorder(record) if record else None  # a bad path fails before a bus is open
    dport = open_port("virtual", channel, receive_ids=ids)
    pport = CanPort(open_bus("virtual", channel))
    try:
        loop = guided_loop(
            sc, cfg, clock, proto, dport, guide=guide, recorder=recorder, on_tick=on_tick
        )
        emu = PlantEmulator(
            pport, sc, cfg, start_time=clock.now(), history=history, stand_s=stand_s
        )
    except BaseException:  # (no route, a bad scenario: the buses are not left open)
        dport.close()
        pport.close()
        raise
    return loop, emu


def start_world(emu: PlantEmulator, clock: Clock) -> Callable[[], None]:
    """Advance the emulator to ``clock.now()`` every millisecond in a thread (real time);
    returns the function that stops it."""
    stop = threading.Event()

    def world() -> None:
        while not stop.is_set():
            emu.advance_to(clock.now())
            time.sleep(0.001)

    th = threading.Thread(target=world, name="walker-plant", daemon=True)
    th.start()

    def halt() -> None:
        stop.set()
        th.join(timeout=2.0)

    return halt
