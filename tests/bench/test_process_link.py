"""The bench's process link (bench/process_link.py): CAN frames between two processes as
datagrams of a Unix socket pair, a :class:`walkerd.io.bus.Port` at each end; and the
emulator in a forked child walking the daemon's loop in real time."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from process_link import DatagramPort, link, start_process_world

from firmware_protocol import load
from walkerd.config import load_config
from walkerd.daemon.tick import Mode
from walkerd.io.bus import Port
from walkerd.io.clock import MonotonicClock
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.pair import guided_loop
from walkerd.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_frames_cross_in_order_and_a_drain_never_blocks() -> None:
    a, other = link()
    b = DatagramPort(other)
    ports: tuple[Port, Port] = (a, b)  # (both are Ports)
    assert ports[1].drain() == []  # nothing waiting: returns at once
    sent = [(0x101 + i, bytes(range(i % 9))) for i in range(50)]
    assert all(a.send(i, d) for i, d in sent)
    got = b.drain()
    assert [(f.frame_id, f.data) for f in got] == sent
    assert not any(f.is_error_frame or f.is_extended_id for f in got)
    assert b.drain(limit=1) == []
    b.close()
    assert not a.send(0x101, b"\x00") and a.send_errors == 1 and a.last_error  # other end gone
    a.close()


def test_the_emulator_in_its_own_process_is_guided_in_real_time() -> None:
    """2 s of the S-shape: the daemon on its end of the link, the emulator in a forked child;
    the loop leaves STARTING (every input heard) and guides."""
    base = load_config(ROOT / "config/walkerd.yaml")
    cfg = dataclasses.replace(base, daemon=dataclasses.replace(base.daemon, health_period_s=3600))
    sc = load_scenario(ROOT / "scenarios/s-shape.yaml")
    proto, clock = load(), MonotonicClock()
    modes: list[Mode] = []
    port, other = link()
    loop = guided_loop(sc, cfg, clock, proto, port, on_tick=lambda out: modes.append(out.mode))
    t0 = clock.now()

    def emulator(p: DatagramPort) -> PlantEmulator:
        return PlantEmulator(p, sc, cfg, start_time=t0)

    stop = start_process_world(emulator, other, port)
    try:
        time.sleep(0.1)
        loop.run(until=clock.now() + 2.0)
    finally:
        stop()
        port.close()
    assert Mode.GUIDING in modes, modes[-5:]
    assert loop.state.replans > 0
