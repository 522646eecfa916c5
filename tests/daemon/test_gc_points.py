"""The garbage collector kept out of the tick (issue 11, item 14): the loop freezes what
start-up made, turns the automatic collector off, and collects between ticks at its points
(the young generation every ``gc_young_every_ticks``, all of it every ``gc_full_period_s``),
on the simulated clock; afterwards the collector is as it was. No timing is asserted: the
cost is measured by bench/bench_daemon.py."""

from __future__ import annotations

import dataclasses
import gc
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
from structlog.testing import capture_logs
from testkit import PROTO, scenario

from walkerd.config import WalkerConfig
from walkerd.daemon.loop import GcPoints, Loop
from walkerd.daemon.tick import TickOutput
from walkerd.io.bus import CanPort, open_bus
from walkerd.io.clock import SimClock
from walkerd.rig.pair import build_pair


@dataclass
class Seen:
    """Every collection during a run: (generation, simulated time, ticks so far, in a tick)."""

    loop: Loop | None = None
    inside: bool = False
    collections: list[tuple[int, float, int, bool]] = field(default_factory=list)
    in_tick: list[tuple[bool, bool | None]] = field(default_factory=list)
    """Per tick: gc.isenabled(), whether anything is frozen (None: not asked)."""

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start" and self.loop is not None:
            t = self.loop.clock.now()
            self.collections.append((info["generation"], t, self.loop.stats.ticks, self.inside))


@pytest.fixture
def seen() -> Iterator[Seen]:
    s = Seen()
    gc.callbacks.append(s)
    yield s
    gc.callbacks.remove(s)


def run(cfg: WalkerConfig, seen: Seen, until: float, walk: bool = True, **daemon: object) -> Loop:
    """The loop on the simulated clock until ``until`` (s): against the emulator (a walk), or
    with nobody else on the bus (``walk=False``: it stays STARTING, ticks all the same)."""
    cfg = dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, **daemon))
    clock = SimClock()

    def on_tick(out: TickOutput) -> None:
        # gc.get_freeze_count() walks the frozen objects: asked every 100th tick only.
        frozen = gc.get_freeze_count() > 0 if len(seen.in_tick) % 100 == 0 else None
        seen.in_tick.append((gc.isenabled(), frozen))

    if walk:
        loop, emu = build_pair(scenario(), cfg, clock, PROTO, on_tick=on_tick)
        clock.hooks.append(emu.advance_to)
        ports = [loop.port, emu.port]
    else:
        a = CanPort(open_bus("virtual", f"gc-{uuid.uuid4().hex}"))
        loop = Loop(cfg, a, clock, PROTO, on_tick=on_tick)
        ports = [a]
    tick = loop.tick

    def marked(deadline: float) -> TickOutput:
        seen.inside = True
        try:
            return tick(deadline)
        finally:
            seen.inside = False

    loop.tick = marked  # type: ignore[method-assign]
    seen.loop = loop
    try:
        loop.run(until=until)
    finally:
        seen.loop = None
        for port in ports:
            port.close()
    return loop


@pytest.mark.parametrize("walk", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_collections_only_between_ticks_at_their_points(
    cfg: WalkerConfig, seen: Seen, walk: bool
) -> None:
    enabled_before = gc.isenabled()
    loop = run(
        cfg, seen, 12.0, walk, gc_young_every_ticks=50, gc_full_period_s=5.0, health_period_s=3600.0
    )
    assert loop.stats.ticks == 1200
    ours = [c for c in seen.collections if c[2] > 0]  # after the first tick
    assert ours and not [c for c in ours if c[3]], "a collection inside a tick"
    full = [(t, n) for g, t, n, _ in ours if g == 2]
    young = [n for g, _, n, _ in ours if g == 0]
    assert [round(t, 6) for t, _ in full] == [5.0, 10.0]  # every 5 s of simulated time
    # Every 50th tick a young collection, but where a full one was due instead.
    assert young == [n for n in range(50, 1201, 50) if n not in {n for _, n in full}]
    assert not [c for c in ours if c[0] == 1]
    # Before the first tick: one full collection, then gc.freeze().
    assert [c[0] for c in seen.collections if c[2] == 0] == [2]
    # During the ticks the automatic collector is off and start-up is frozen; after the run
    # the collector is back as it was.
    assert not any(enabled for enabled, _ in seen.in_tick)
    assert all(frozen for _, frozen in seen.in_tick[::100]) and len(seen.in_tick) == 1200
    assert gc.isenabled() == enabled_before and gc.get_freeze_count() == 0
    assert loop.gc.counts["young"] == len(young) and loop.gc.counts["full"] == 2


def test_zero_leaves_the_automatic_collector_alone(cfg: WalkerConfig, seen: Seen) -> None:
    loop = run(cfg, seen, 2.0, False, gc_young_every_ticks=0)
    assert loop.stats.ticks == 200
    assert all(enabled for enabled, _ in seen.in_tick)
    assert not any(frozen for _, frozen in seen.in_tick[::100])
    assert loop.gc.counts == {"young": 0, "full": 0, "collected": 0}
    assert loop.gc.report()["mode"] == "automatic"


def test_the_health_line_reports_the_collections(cfg: WalkerConfig, seen: Seen) -> None:
    with capture_logs() as logs:
        run(
            cfg,
            seen,
            4.5,
            False,
            gc_young_every_ticks=100,
            gc_full_period_s=3.0,
            health_period_s=2.0,
        )
    health = [e["gc"] for e in logs if e["event"] == "health"]
    assert [h["mode"] for h in health] == ["points", "points"]
    # Tick n runs at (n - 1) * 10 ms. 0-2 s: young after ticks 100 and 200 (1.99 s); 2-4 s:
    # young after 300, full after tick 301 (3.00 s), young after 400.
    assert [(h["young"], h["full"]) for h in health] == [(2, 0), (2, 1)]
    assert set(health[0]["cpu_s"]) == {"p50", "p99", "max"}


@pytest.mark.slow  # two walks
def test_outputs_do_not_depend_on_the_collector(cfg: WalkerConfig, seen: Seen) -> None:
    outs: dict[int, list[TickOutput]] = {}
    for every in (0, 7):
        c = dataclasses.replace(
            cfg, daemon=dataclasses.replace(cfg.daemon, gc_young_every_ticks=every)
        )
        clock = SimClock()
        got: list[TickOutput] = []
        loop, emu = build_pair(scenario(), c, clock, PROTO, on_tick=got.append)
        clock.hooks.append(emu.advance_to)
        try:
            loop.run(until=3.0)
        finally:
            loop.port.close()
            emu.port.close()
        outs[every] = got
    assert outs[0] == outs[7]


def test_nested_loops_restore_the_collector_once() -> None:
    was = gc.isenabled()
    a, b = GcPoints(10, 1.0, lambda: 0.0), GcPoints(10, 1.0, lambda: 0.0)
    a.start(0.0)
    b.start(0.0)
    a.stop()
    assert not gc.isenabled()  # b still runs
    b.stop()
    assert gc.isenabled() == was and gc.get_freeze_count() == 0
