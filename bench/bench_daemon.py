"""Benchmark of the daemon's real-time loop (issue 4), in real time on the virtual bus.

Three phases in one run, each ``--seconds`` long (default 60), all with the plant emulator
advancing in its own thread (the same background load):

1. the floor: a bare loop on absolute 10 ms deadlines of the monotonic clock, doing nothing;
2. walkerd's :class:`~walkerd.daemon.loop.Loop` at the default 10 ms tick with a replan every tick
   (``replan_period_s`` = the tick), guiding along a long route so that it replans all along,
   with the garbage collector at its points (the default: :class:`~walkerd.daemon.loop.GcPoints`,
   ``gc.freeze()`` at start, a young collection between ticks every
   ``daemon.gc_young_every_ticks``, a full one every ``daemon.gc_full_period_s``);
3. the same with Python's automatic collector (``gc_young_every_ticks: 0``), which collects
   wherever an allocation trips its threshold, inside ticks too.

The emulator thread shares the interpreter with the loop; the GIL switch interval is set
to 0.5 ms (``sys.setswitchinterval``) so that the loop waits less for it behind the
emulator's integration (a bench-only setting: the daemon runs alone in production).

Reported: per-tick CPU time (``time.thread_time_ns``) and wall execution time, tick lateness
(start of a tick after its deadline) p50/p99/max for both phases, overruns (deadlines
missed and skipped), frame-to-setpoint latency (an encoder frame sent by the emulator to the
brake command computed from it), replans, memory (RSS) at the start, every 10 s, and at
the end, and the garbage collections (from ``gc.callbacks``, any thread: how many, of which
generation, the CPU time of each and in all) with the tick CPU p99 with the collector at its
points and automatic. Prints a table and writes JSON (default ``bench/results/daemon.json``;
``walkerd`` is phase 2, ``walkerd_gc_automatic`` phase 3, ``gc_comparison`` the two side by
side).

Run: ``.venv/bin/python bench/bench_daemon.py [--seconds 60]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import logging
import math
import platform
import sys
import threading
import time
from collections import Counter, deque
from pathlib import Path

import numpy as np
from provenance import provenance  # bench/provenance.py, beside this script

from firmware_protocol import load
from walkerd.config import load_config
from walkerd.daemon.stats import LoopStats, Window
from walkerd.daemon.tick import Mode
from walkerd.io.clock import MonotonicClock
from walkerd.io.logsetup import silence
from walkerd.rig.demo import build_pair, start_world
from walkerd.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.01


def rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def pct(a: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}


def bare_loop(seconds: float) -> dict[str, object]:
    """The floor: absolute deadlines, no work, skip-ahead like walkerd's loop."""
    clock = MonotonicClock()
    late, n_over = [], 0
    t0 = clock.now()
    k = 0
    while t0 + k * PERIOD < t0 + seconds:
        now = clock.now()
        late.append(now - (t0 + k * PERIOD))
        k += 1
        now = clock.now()
        if now > t0 + k * PERIOD:
            missed = math.floor((now - (t0 + k * PERIOD)) / PERIOD) + 1
            k += missed
            n_over += missed
        clock.sleep_until(t0 + k * PERIOD)
    lat = np.array(late)
    return {
        "ticks": len(late),
        "lateness_s": pct(lat),
        "overruns": n_over,
        "late_over_period": float(np.mean(lat > PERIOD)),
    }


class GcMeter:
    """Every collection while installed (``gc.callbacks``, any thread): its generation and
    its CPU time (``time.thread_time`` of the thread that collects), s."""

    def __init__(self) -> None:
        self.started: dict[int, float] = {}
        self.costs: list[float] = []
        self.generations: Counter[int] = Counter()

    def __call__(self, phase: str, info: dict) -> None:
        tid = threading.get_ident()
        if phase == "start":
            self.started[tid] = time.thread_time()
        elif tid in self.started:
            self.costs.append(time.thread_time() - self.started.pop(tid))
            self.generations[info["generation"]] += 1

    def __enter__(self) -> GcMeter:
        gc.callbacks.append(self)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self)

    def summary(self, seconds: float) -> dict[str, object]:
        total = float(sum(self.costs))
        return {
            "collections": len(self.costs),
            "by_generation": {str(g): n for g, n in sorted(self.generations.items())},
            "cpu_s": pct(self.costs),
            "cpu_total_s": total,
            "cpu_fraction_of_run": total / seconds,
        }


def walkerd_loop(seconds: float, cfg, sc) -> dict[str, object]:
    proto = load()
    clock = MonotonicClock()
    n_ticks = int(seconds / PERIOD) + 100
    replanned = np.zeros(n_ticks, dtype=bool)  # preallocated: the bench must not grow
    fault_reasons: set[str] = set()
    counts = {"ticks": 0, "faults": 0}

    def on_tick(out) -> None:
        i = counts["ticks"]
        if i < n_ticks:
            replanned[i] = out.replanned
        counts["ticks"] += 1
        if out.mode is Mode.FAULT:
            counts["faults"] += 1
            fault_reasons.add(out.reason)

    loop, emu = build_pair(sc, cfg, clock, proto, on_tick=on_tick, history=1000)
    loop.stats = LoopStats(
        lateness=Window(n_ticks), exec_wall=Window(n_ticks), exec_cpu=Window(n_ticks)
    )
    enc_id, cmd_id = proto.message("EncoderData").frame_id, proto.message("BrakeCommand").frame_id

    # Instrumentation (bench only): when each encoder frame left the emulator, which ones
    # the daemon drained this tick, and when the brake command computed from them left.
    sent_at: dict[bytes, float] = {}
    order: deque[bytes] = deque(maxlen=256)  # bounded: fills within 3 s
    latency = Window(n_ticks)
    newest: list[bytes | None] = [None]
    emu_send, d_drain, d_send = emu.port.send, loop.port.drain, loop.port.send

    def emu_send_t(frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        if frame_id == enc_id:
            if len(order) == order.maxlen:
                sent_at.pop(order[0], None)
            order.append(data)
            sent_at[data] = time.monotonic()
        return emu_send(frame_id, data, timeout)

    def drain_t(limit: int = 10_000):
        frames = d_drain(limit)
        encs = [f.data for f in frames if f.frame_id == enc_id]
        newest[0] = encs[-1] if encs else None
        return frames

    def send_t(frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        ok = d_send(frame_id, data, timeout)
        if frame_id == cmd_id and newest[0] is not None and newest[0] in sent_at:
            latency.add(time.monotonic() - sent_at[newest[0]])
            newest[0] = None
        return ok

    emu.port.send, loop.port.drain, loop.port.send = emu_send_t, drain_t, send_t
    rss: list[tuple[float, int]] = []
    stop_world = start_world(emu, clock)
    time.sleep(0.2)
    t_start = clock.now()
    next_rss = [t_start]

    def stop() -> bool:
        now = clock.now()
        if now >= next_rss[0]:
            rss.append((now - t_start, rss_kib()))
            next_rss[0] = now + 10.0
        return False

    with GcMeter() as meter:
        try:
            loop.run(stop=stop, until=t_start + seconds)
        finally:
            stop_world()
    rss.append((clock.now() - t_start, rss_kib()))
    # The loop's own collections between ticks (not the one before gc.freeze() at start).
    points = {**loop.gc.report(), "cpu_total_s": loop.gc.cpu_total_s}
    st = loop.stats
    cpu = st.exec_cpu.buf[: st.exec_cpu.n]
    wall = st.exec_wall.buf[: st.exec_wall.n]
    lat = st.lateness.buf[: st.lateness.n]
    rp = replanned[: cpu.size]
    loop.port.close()
    emu.port.close()
    return {
        "ticks": st.ticks,
        "cpu_s": pct(cpu),
        "exec_wall_s": pct(wall),
        "lateness_s": pct(lat),
        "overruns": st.overruns,
        "late_over_period": float(np.mean(lat > PERIOD)),
        "cpu_p99_fraction_of_period": float(np.percentile(cpu, 99) / PERIOD),
        "frame_to_setpoint_s": pct(latency.buf[: latency.n]),
        "replans": loop.state.replans,
        "replans_over_budget": loop.state.over_budget,
        "guiding_at_end": loop.last is not None and loop.last.mode is Mode.GUIDING,
        "cpu_replan_ticks_s": pct(cpu[rp]),
        "ticks_replanned": int(rp.sum()),
        "cpu_p99_replan_fraction_of_period": float(np.percentile(cpu[rp], 99) / PERIOD)
        if rp.any()
        else math.nan,
        "fault_ticks": counts["faults"],
        "fault_reasons": sorted(fault_reasons),
        "rss_kib": rss,
        "rss_growth_after_10s_kib": rss[-1][1] - next(r for t, r in rss if t >= 9.9),
        "gc_mode": "points" if cfg.daemon.gc_young_every_ticks else "automatic",
        "gc": meter.summary(seconds),
        "gc_points": points,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each phase, s")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/daemon.json")
    args = ap.parse_args()
    prov = provenance()  # before the timed phases
    silence(logging.CRITICAL)
    sys.setswitchinterval(0.0005)
    base = load_config(ROOT / "config/walkerd.yaml")
    # Replan every tick; no health line (it would clear the windows the bench reads).
    cfg = dataclasses.replace(
        base,
        controller=dataclasses.replace(base.controller, replan_period_s=PERIOD),
        daemon=dataclasses.replace(base.daemon, health_period_s=3600.0),
    )
    # A long route (about 27 m, 100 s at 0.27 m/s): guiding, and so replanning, throughout.
    sc = dataclasses.replace(
        load_scenario(ROOT / "scenarios/s-shape.yaml"),
        goal=(10.0, 25.0, 1.5707963267948966),
        duration_s=1e4,
    )
    floor = bare_loop(args.seconds)
    wd = walkerd_loop(args.seconds, cfg, sc)
    auto_cfg = dataclasses.replace(
        cfg, daemon=dataclasses.replace(cfg.daemon, gc_young_every_ticks=0)
    )
    wd_auto = walkerd_loop(args.seconds, auto_cfg, sc)
    gc_cmp = {
        "cpu_p99_points_s": wd["cpu_s"]["p99"],
        "cpu_p99_automatic_s": wd_auto["cpu_s"]["p99"],
        "cpu_max_points_s": wd["cpu_s"]["max"],
        "cpu_max_automatic_s": wd_auto["cpu_s"]["max"],
        "gc_cpu_total_points_s": wd["gc"]["cpu_total_s"],
        "gc_cpu_total_automatic_s": wd_auto["gc"]["cpu_total_s"],
    }
    result = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "provenance": prov,
        "period_s": PERIOD,
        "seconds": args.seconds,
        "bare_loop": floor,
        "walkerd": wd,
        "walkerd_gc_automatic": wd_auto,
        "gc_comparison": gc_cmp,
    }

    def ms(d: dict[str, float]) -> str:
        return " ".join(f"{d[k] * 1e3:8.3f}" for k in ("p50", "p99", "max"))

    print(
        f"real-time loop at {PERIOD * 1e3:g} ms, {args.seconds:g} s per phase, replan every "
        "tick; times in ms (p50 p99 max)"
    )
    print(
        f"{'bare loop lateness':<34} {ms(floor['lateness_s'])}   overruns {floor['overruns']}"
        f", late > period {floor['late_over_period']:.1%}"
    )
    print(
        f"{'walkerd lateness':<34} {ms(wd['lateness_s'])}   overruns {wd['overruns']}"
        f", late > period {wd['late_over_period']:.1%}"
    )
    print(
        f"{'walkerd CPU per tick':<34} {ms(wd['cpu_s'])}   p99 = "
        f"{wd['cpu_p99_fraction_of_period']:.1%} of the period"
    )
    print(
        f"{'walkerd CPU, ticks that replanned':<34} {ms(wd['cpu_replan_ticks_s'])}   p99 = "
        f"{wd['cpu_p99_replan_fraction_of_period']:.1%} of the period "
        f"({wd['ticks_replanned']} ticks)"
    )
    print(f"{'walkerd wall execution per tick':<34} {ms(wd['exec_wall_s'])}")
    print(f"{'frame-to-setpoint latency':<34} {ms(wd['frame_to_setpoint_s'])}")
    print(
        f"ticks {wd['ticks']}, replans {wd['replans']} (over budget "
        f"{wd['replans_over_budget']}), guiding at the end: {wd['guiding_at_end']}, "
        f"ticks in FAULT {wd['fault_ticks']} {wd['fault_reasons']}"
    )
    print(
        "RSS KiB over the run: "
        + ", ".join(f"{t:.0f}s {r}" for t, r in wd["rss_kib"])
        + f"; growth after 10 s: {wd['rss_growth_after_10s_kib']} KiB"
    )
    for name, run in (("gc at its points", wd), ("gc automatic", wd_auto)):
        print(
            f"{'walkerd CPU per tick, ' + name:<34} {ms(run['cpu_s'])}   lateness p99 "
            f"{run['lateness_s']['p99'] * 1e3:.3f}, overruns {run['overruns']}"
        )
    pts, g, ga = wd["gc_points"], wd["gc"], wd_auto["gc"]
    print(
        f"{'  collections between ticks':<34} {ms(pts['cpu_s'])}   {pts['young']} young, "
        f"{pts['full']} full, {pts['cpu_total_s'] * 1e3:.1f} ms in all "
        f"(+ {(g['cpu_total_s'] - pts['cpu_total_s']) * 1e3:.1f} ms once, before gc.freeze())"
    )
    print(
        f"{'  automatic collections':<34} {ms(ga['cpu_s'])}   {ga['collections']} "
        f"(by generation {ga['by_generation']}), {ga['cpu_total_s'] * 1e3:.1f} ms in all, "
        "inside ticks and the emulator's thread"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
