"""Benchmark of the daemon's real-time loop (issues 4 and 13), on the virtual bus.

Phases 1-3 each ``--seconds`` long (default 60), phase 4 ``--profile-seconds``, all with the
plant emulator advancing in its own thread (the same background load):

1. the floor: a bare loop on absolute 10 ms deadlines of the monotonic clock, doing nothing;
2. walkerd's :class:`~walkerd.daemon.loop.Loop` at the default 10 ms tick with a replan every tick
   (``replan_period_s`` = the tick), guiding along a long route so that it replans all along,
   with the garbage collector at its points (the default: :class:`~walkerd.daemon.loop.GcPoints`,
   ``gc.freeze()`` at start, a young collection between ticks every
   ``daemon.gc_young_every_ticks``, a full one every ``daemon.gc_full_period_s``);
   2b. the same with the emulator in a process of its own (:mod:`process_link`: the bus a
   Unix socket pair, one system call per frame as on SocketCAN; ``walkerd_emulator_process``
   in the JSON): what the emulator's thread in the daemon's process costs the tick;
3. the same with Python's automatic collector (``gc_young_every_ticks: 0``), which collects
   wherever an allocation trips its threshold, inside ticks too;
4. the profile (issue 13, ``--profile-seconds``, default 20): phase 2 again with each stage of
   the tick metered (:class:`StageProfile`: exclusive CPU time per stage and tick; the
   meter's own ``thread_time_ns`` calls, two per stage entered, land in the stages: the
   metered total is above the unmetered tick).

Then the same walk on the simulated clock (:func:`simulated_loop`, ``--profile-seconds``
each): the emulator advanced between ticks in this thread, every run the same ticks with the
same inputs (no overrun, no stale input on a busy machine): the tick's CPU time (metered
alone) and its profile, to compare code with code; ``simulated``, ``simulated_profiled``,
``tick_sim_median_ms``, ``tick_sim_p99_ms`` in the JSON; and once more asleep 9 ms before
each tick (``simulated_resting``): a tick after the thread slept costs more than one run
back to back (its caches cooled, and other processes ran on its core), which the real-time
phases include. Last, the warm start of a replan
from the last plan (docs/paper-notes.md item 15) on and off (:func:`warm_start_ab`: the
simulated walk ``--ab-runs`` times each, interleaved, each tick's least CPU time over its
runs: what the other jobs of a busy machine add falls out), ``warm_start_ab`` in the JSON.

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
side, ``walkerd_profiled`` phase 4). At the top level: ``tick_median_ms``, ``tick_p99_ms``
(phase 2, unmetered), ``target_p99_ms`` (issue 13: 0.5 ms with a replan every tick),
``meets_target`` and ``profile`` ``{stage: {median_ms, p99_ms, share}}``.

Run: ``.venv/bin/python bench/bench_daemon.py [--seconds 60] [--profile-seconds 20]
[--ab-runs 3]``.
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
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from process_link import link, start_process_world  # bench/process_link.py
from provenance import provenance  # bench/provenance.py, beside this script

from firmware_protocol import load
from walkerd.config import load_config
from walkerd.daemon.stats import LoopStats, Window
from walkerd.daemon.tick import Mode
from walkerd.io.clock import MonotonicClock, SimClock
from walkerd.io.logsetup import silence
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.pair import build_pair, guided_loop, start_world
from walkerd.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.01
TARGET_P99_S = 0.0005
"""Issue 13's target: tick CPU p99 at most 0.5 ms with a replan every tick."""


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


STAGES = {
    "decode": "drain the bus's frames (python-can), decode and E2E-check them (firmware_protocol)",
    "integrity": "classify each input (E2E, range, a second sender), its track and freshness, "
    "the brake node's checks, commands, modes",
    "estimate": "odometry and the pose EKF: encoder steps, gyro samples, pose fixes",
    "plan": "the guidance step: Algorithm 1 (t_f search, candidates) and its shaping",
    "monitors": "the speed monitors, the brake calibration, the tick's output",
    "encode": "encode the brake command (and status, heartbeat) frames, E2E-protect, send",
    "status": "publish ControllerStatus and the heartbeat (besides their encoding)",
    "other": "the rest of the loop's tick: recorder, sd_notify, events, the stats",
}
"""The stages of the profile and what each holds."""


class StageProfile:
    """Exclusive CPU time (``time.thread_time_ns``) of the stages of each tick.

    :meth:`wrap` makes a callable that charges the time spent in it, less that of the
    stages it calls, to its stage; :meth:`tick` wraps ``Loop.tick``: what no stage holds is
    ``other``, and each tick's stage times are kept (preallocated arrays, ns)."""

    def __init__(self, n_ticks: int) -> None:
        self.names = list(STAGES)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.per_tick = np.zeros((n_ticks, len(self.names)), dtype=np.int64)
        self.total = np.zeros(n_ticks, dtype=np.int64)
        self.acc = [0] * len(self.names)
        self.stack: list[int] = []
        self.mark = 0
        self.n = 0

    def _switch(self) -> None:
        """Charge the time since the last switch to the stage running (the stack's top)."""
        now = time.thread_time_ns()
        if self.stack:
            self.acc[self.stack[-1]] += now - self.mark
        self.mark = now

    def wrap(self, stage: str, fn):
        i = self.index[stage]

        def metered(*args, **kw):
            self._switch()
            self.stack.append(i)
            try:
                return fn(*args, **kw)
            finally:
                self._switch()
                self.stack.pop()

        metered.__name__ = getattr(fn, "__name__", "metered")
        return metered

    def tick(self, fn):
        other = self.index["other"]

        def metered(deadline: float):
            self.acc = [0] * len(self.names)
            t0 = time.thread_time_ns()
            self.stack.append(other)
            self.mark = t0
            try:
                return fn(deadline)
            finally:
                self._switch()
                self.stack.pop()
                if self.n < len(self.total):
                    self.per_tick[self.n] = self.acc
                    self.total[self.n] = self.mark - t0
                self.n += 1

        return metered

    def summary(self) -> dict[str, object]:
        """Per stage: median and p99 of its CPU time per tick (ms) and its share of the
        metered total; the metered total per tick (ms)."""
        per, total = self.per_tick[: self.n] / 1e6, self.total[: self.n] / 1e6
        out: dict[str, object] = {}
        whole = float(per.sum())
        for i, name in enumerate(self.names):
            col = per[:, i]
            out[name] = {
                "median_ms": float(np.median(col)),
                "p99_ms": float(np.percentile(col, 99)),
                "share": float(col.sum() / whole) if whole > 0 else math.nan,
                "what": STAGES[name],
            }
        return {
            "stages": out,
            "ticks": int(min(self.n, len(self.total))),
            "total_median_ms": float(np.median(total)),
            "total_p99_ms": float(np.percentile(total, 99)),
        }


def instrument(loop, prof: StageProfile) -> None:
    """Meter ``loop``'s tick by stages (:data:`STAGES`); bench only: the tick's modules are
    patched (its stages are looked up by name at each step) and restored by the caller's
    :func:`restore`."""
    import walkerd.daemon.loop as loop_mod
    import walkerd.daemon.tick as tick_mod

    saved = {"loop": {}, "tick": {}}
    patches_tick = {
        "STAGES": tuple(prof.wrap("integrity", f) for f in tick_mod.STAGES),
        "estimate": prof.wrap("estimate", tick_mod.estimate),
        "take_gyro": prof.wrap("estimate", tick_mod.take_gyro),
        "take_fix": prof.wrap("estimate", tick_mod.take_fix),
        "keep_within_budget": prof.wrap("integrity", tick_mod.keep_within_budget),
        "check_gains": prof.wrap("integrity", tick_mod.check_gains),
        "limit_speed": prof.wrap("monitors", tick_mod.limit_speed),
        "calibrate_brakes": prof.wrap("monitors", tick_mod.calibrate_brakes),
        "finish": prof.wrap("monitors", tick_mod.finish),
    }
    for k, v in patches_tick.items():
        saved["tick"][k] = getattr(tick_mod, k)
        setattr(tick_mod, k, v)
    saved["loop"]["decode_raw"] = loop_mod.decode_raw
    loop_mod.decode_raw = prof.wrap("decode", loop_mod.decode_raw)
    loop.env = dataclasses.replace(loop.env, guide=prof.wrap("plan", loop.env.guide))
    loop.port.drain = prof.wrap("decode", loop.port.drain)
    loop.port.send = prof.wrap("encode", loop.port.send)
    loop.tx.encode = prof.wrap("encode", loop.tx.encode)
    loop._send_brake = prof.wrap("encode", loop._send_brake)
    loop._publish = prof.wrap("status", loop._publish)
    loop.tick = prof.tick(loop.tick)
    instrument.saved = saved  # type: ignore[attr-defined]


def restore() -> None:
    """Undo :func:`instrument`'s patches of the modules."""
    import walkerd.daemon.loop as loop_mod
    import walkerd.daemon.tick as tick_mod

    saved = instrument.saved  # type: ignore[attr-defined]
    for k, v in saved["tick"].items():
        setattr(tick_mod, k, v)
    for k, v in saved["loop"].items():
        setattr(loop_mod, k, v)


def _fixed_work(n: int) -> float:
    """A fixed piece of plain Python (no walkerd code): float arithmetic, calls, a dict."""
    acc, d = 0.0, {"a": 1.0}
    for i in range(n):
        acc += math.sin(i * 1e-3) * d["a"] + abs(-acc) * 1e-9
    return acc


def wake_penalty(rest_s: float, rounds: int = 6, per_round: int = 50) -> dict[str, Any]:
    """The machine's own cost of waking: a fixed piece of plain Python (:func:`_fixed_work`,
    no walkerd code, about as long as a hot tick) run back to back and right after the thread
    slept ``rest_s`` (s), interleaved in ``rounds`` blocks: the CPU time of each (s), and the
    ratios asleep / hot. What it shows, any code pays after a sleep on this machine (its
    caches cooled, other processes ran on its core): the real-time tick's CPU is the hot
    tick's times about this factor."""
    n = 1200  # (about 0.3 ms here, back to back)
    times: dict[str, list[float]] = {"hot": [], "asleep": []}
    for _ in range(rounds):
        for name in ("hot", "asleep"):
            for _ in range(per_round):
                if name == "asleep":
                    time.sleep(rest_s)
                c0 = time.thread_time_ns()
                _fixed_work(n)
                times[name].append((time.thread_time_ns() - c0) / 1e9)
    out: dict[str, Any] = {k: pct(v) for k, v in times.items()}
    out["ratio"] = {q: out["asleep"][q] / out["hot"][q] for q in ("p50", "p99")}
    out["rest_s"] = rest_s
    return out


def simulated_loop(
    seconds: float, cfg, sc, profile: bool, keep_cpu: bool = False, rest_s: float = 0.0
) -> dict[str, object]:
    """The same walk on the simulated clock (the emulator advanced between ticks, in this
    thread): every run ticks the same inputs, so its CPU time per tick compares code with
    code whatever else the machine runs (no overruns, no stale inputs). Metered per tick
    (``time.thread_time_ns``, the tick alone; ``keep_cpu``: each tick's, s, as ``cpu``) or,
    with ``profile``, per stage. ``rest_s``: the thread sleeps that long (real time) before
    each tick, as the daemon does between its ticks (its caches then cool)."""
    proto = load()
    clock = SimClock(0.0)
    n_ticks = int(seconds / PERIOD) + 100
    modes: Counter[str] = Counter()
    loop, emu = build_pair(sc, cfg, clock, proto, history=1000)
    loop.on_tick = lambda out: modes.update((out.mode.value,))
    clock.hooks.append(emu.advance_to)
    cpu = np.zeros(n_ticks, dtype=np.int64)
    prof = StageProfile(n_ticks) if profile else None
    if prof is not None:
        instrument(loop, prof)
    else:
        bare, count = loop.tick, [0]

        def metered(deadline: float):
            if rest_s:
                time.sleep(rest_s)
            c0 = time.thread_time_ns()
            out = bare(deadline)
            if count[0] < n_ticks:
                cpu[count[0]] = time.thread_time_ns() - c0
            count[0] += 1
            return out

        loop.tick = metered
    t0 = emu.walk_start
    try:
        loop.run(until=t0 + seconds, origin=t0)
    finally:
        if prof is not None:
            restore()
        loop.port.close()
        emu.port.close()
    out: dict[str, object] = {"ticks": loop.stats.ticks, "modes": dict(modes)}
    out["replans"] = loop.state.replans
    if prof is not None:
        out["profile"] = prof.summary()
    else:
        c = cpu[: min(count[0], n_ticks)] / 1e9
        out["cpu_s"] = pct(c)
        out["cpu_median_s"] = float(np.median(c))
        if keep_cpu:
            out["cpu"] = c
    return out


def warm_start_ab(seconds: float, cfg: Any, sc: Any, runs: int) -> dict[str, Any]:
    """The simulated walk (:func:`simulated_loop`) with the replan's warm start (``warm``)
    and without (``cold``: the guidance's last plan not passed to Algorithm 1, a bench-only
    patch of :mod:`walkerd.control.guidance`, undone after), ``runs`` times each,
    interleaved; per variant the percentiles of each tick's least CPU time over its runs
    (the same ticks every run of a variant), and the ratios warm / cold."""
    import walkerd.control.guidance as guidance_mod
    from walkerd.control.algorithm1 import algorithm1 as warm_fn

    def cold_fn(
        state: Any, F: float, target: Any, pl: Any, offset: float = 0.0, M: float = 0.0, *_: Any
    ) -> Any:
        return warm_fn(state, F, target, pl, offset, M)

    cpu: dict[str, list[np.ndarray]] = {"cold": [], "warm": []}
    res: dict[str, Any] = {"runs": runs}
    try:
        for _ in range(runs):
            for name, fn in (("cold", cold_fn), ("warm", warm_fn)):
                guidance_mod.__dict__["algorithm1"] = fn
                out = simulated_loop(seconds, cfg, sc, profile=False, keep_cpu=True)
                cpu[name].append(np.asarray(out.pop("cpu")))
    finally:
        guidance_mod.__dict__["algorithm1"] = warm_fn
    for name, arrs in cpu.items():
        n = min(a.size for a in arrs)
        res[name] = pct(np.min(np.stack([a[:n] for a in arrs]), axis=0))
    res["ratio"] = {k: res["warm"][k] / res["cold"][k] for k in ("p50", "p99", "max")}
    return res


def walkerd_loop(
    seconds: float, cfg, sc, profile: bool = False, process: bool = False
) -> dict[str, object]:
    """The daemon's loop in real time against the emulator, as a thread of this process
    (:func:`start_world`, on the virtual bus) or, with ``process``, in a process of its own
    (:mod:`process_link`: the link is a Unix socket pair; frame-to-setpoint latency is not
    instrumented there)."""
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

    if process:
        port, other = link()
        loop = guided_loop(sc, cfg, clock, proto, port, on_tick=on_tick)
        t0 = clock.now()
        world = partial(start_process_world, partial(_emulator, sc, cfg, t0), other, port)
    else:
        loop, emu = build_pair(sc, cfg, clock, proto, on_tick=on_tick, history=1000)
        world = partial(start_world, emu, clock)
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
    d_drain, d_send = loop.port.drain, loop.port.send
    emu_send = None if process else emu.port.send

    def emu_send_t(frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        if frame_id == enc_id:
            if len(order) == order.maxlen:
                sent_at.pop(order[0], None)
            order.append(data)
            sent_at[data] = time.monotonic()
        assert emu_send is not None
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

    if not process:
        emu.port.send, loop.port.drain, loop.port.send = emu_send_t, drain_t, send_t
    prof = StageProfile(n_ticks) if profile else None
    if prof is not None:
        instrument(loop, prof)
    rss: list[tuple[float, int]] = []
    stop_world = world()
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
            if prof is not None:
                restore()
    rss.append((clock.now() - t_start, rss_kib()))
    # The loop's own collections between ticks (not the one before gc.freeze() at start).
    points = {**loop.gc.report(), "cpu_total_s": loop.gc.cpu_total_s}
    st = loop.stats
    cpu = st.exec_cpu.buf[: st.exec_cpu.n]
    wall = st.exec_wall.buf[: st.exec_wall.n]
    lat = st.lateness.buf[: st.lateness.n]
    rp = replanned[: cpu.size]
    loop.port.close()
    if not process:
        emu.port.close()
    return {
        "emulator": "own process" if process else "thread of this process",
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
        "rss_growth_after_10s_kib": rss[-1][1] - next((r for t, r in rss if t >= 9.9), rss[-1][1]),
        "gc_mode": "points" if cfg.daemon.gc_young_every_ticks else "automatic",
        "gc": meter.summary(seconds),
        "gc_points": points,
        **({"profile": prof.summary()} if prof is not None else {}),
    }


def _emulator(sc, cfg, start_time: float, port) -> PlantEmulator:
    """The emulator of :func:`walkerd_loop` with ``process`` (made in the child)."""
    return PlantEmulator(port, sc, cfg, start_time=start_time, history=1000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each phase, s")
    ap.add_argument(
        "--profile-seconds", type=float, default=20.0, help="length of the profile phase, s"
    )
    ap.add_argument(
        "--ab-runs", type=int, default=3, help="runs of each variant of the warm-start A/B"
    )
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
    wd_proc = walkerd_loop(args.seconds, cfg, sc, process=True)
    auto_cfg = dataclasses.replace(
        cfg, daemon=dataclasses.replace(cfg.daemon, gc_young_every_ticks=0)
    )
    wd_auto = walkerd_loop(args.seconds, auto_cfg, sc)
    wd_prof = walkerd_loop(args.profile_seconds, cfg, sc, profile=True)
    prof = wd_prof["profile"]
    sim = simulated_loop(args.profile_seconds, cfg, sc, profile=False)
    sim_prof = simulated_loop(args.profile_seconds, cfg, sc, profile=True)
    rest = PERIOD - 0.001  # (about what a tick leaves of its period)
    sim_rest = simulated_loop(args.profile_seconds, cfg, sc, profile=False, rest_s=rest)
    wake = wake_penalty(rest)
    ab = warm_start_ab(args.profile_seconds, cfg, sc, args.ab_runs)
    tick_p99, tick_median = wd["cpu_s"]["p99"], wd["cpu_s"]["p50"]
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
        "walkerd_emulator_process": wd_proc,
        "walkerd_gc_automatic": wd_auto,
        "gc_comparison": gc_cmp,
        "walkerd_profiled": wd_prof,
        "simulated": sim,
        "simulated_profiled": sim_prof,
        "simulated_resting": {**sim_rest, "rest_s": rest},
        "wake_penalty": wake,
        "warm_start_ab": ab,
        "tick_sim_median_ms": sim["cpu_s"]["p50"] * 1e3,
        "tick_sim_p99_ms": sim["cpu_s"]["p99"] * 1e3,
        "tick_median_ms": tick_median * 1e3,
        "tick_p99_ms": tick_p99 * 1e3,
        "tick_max_ms": wd["cpu_s"]["max"] * 1e3,
        "target_p99_ms": TARGET_P99_S * 1e3,
        "meets_target": bool(tick_p99 <= TARGET_P99_S),
        "profile": {
            k: {m: v[m] for m in ("median_ms", "p99_ms", "share")}
            for k, v in prof["stages"].items()
        },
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
    print(
        f"{'  the emulator in its own process':<34} {ms(wd_proc['cpu_s'])}   "
        f"(a Unix socket pair for the bus; overruns {wd_proc['overruns']})"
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
    print(
        f"tick CPU with a replan every tick: median {tick_median * 1e3:.3f} ms, p99 "
        f"{tick_p99 * 1e3:.3f} ms, max {wd['cpu_s']['max'] * 1e3:.3f} ms; target p99 <= "
        f"{TARGET_P99_S * 1e3:g} ms: {'met' if result['meets_target'] else 'NOT met'}"
    )
    sc_ = sim["cpu_s"]
    print(
        f"tick CPU on the simulated clock (the same {sim['ticks']} ticks every run, "
        f"{sim['replans']} replans, modes {sim['modes']}): median {sc_['p50'] * 1e3:.3f} ms, "
        f"p99 {sc_['p99'] * 1e3:.3f} ms, max {sc_['max'] * 1e3:.3f} ms"
    )
    sr = sim_rest["cpu_s"]
    print(
        f"the same, asleep {rest * 1e3:g} ms before each tick (as between real ticks): median "
        f"{sr['p50'] * 1e3:.3f} ms, p99 {sr['p99'] * 1e3:.3f} ms, max {sr['max'] * 1e3:.3f} ms "
        f"({sr['p50'] / sc_['p50']:.2f}x, {sr['p99'] / sc_['p99']:.2f}x the hot ticks)"
    )
    wh, wa = wake["hot"], wake["asleep"]
    print(
        f"plain Python, no walkerd code (the machine's own cost of waking): back to back "
        f"median {wh['p50'] * 1e3:.3f} ms, p99 {wh['p99'] * 1e3:.3f} ms; asleep "
        f"{rest * 1e3:g} ms before each: median {wa['p50'] * 1e3:.3f} ms, p99 "
        f"{wa['p99'] * 1e3:.3f} ms ({wake['ratio']['p50']:.2f}x, {wake['ratio']['p99']:.2f}x)"
    )
    for title, p in (
        (f"profile, real time ({args.profile_seconds:g} s, {prof['ticks']} ticks", prof),
        (
            "profile, simulated clock (" + f"{sim_prof['profile']['ticks']} ticks",
            sim_prof["profile"],
        ),
    ):
        print(
            f"{title}, metered total median {p['total_median_ms']:.3f} ms, p99 "
            f"{p['total_p99_ms']:.3f} ms):"
        )
        print(f"  {'stage':<10} {'median ms':>10} {'p99 ms':>10} {'share':>7}  what")
        for name, st in p["stages"].items():
            print(
                f"  {name:<10} {st['median_ms']:10.3f} {st['p99_ms']:10.3f} "
                f"{st['share']:7.1%}  {st['what']}"
            )
    print(
        f"warm start of the replan, simulated clock, least CPU per tick over {ab['runs']} runs "
        "each (p50 p99 max, ms):"
    )
    for name in ("cold", "warm"):
        print(f"  {name:<6} {ms(ab[name])}")
    r = ab["ratio"]
    print(f"  warm / cold: p50 {r['p50']:.2f}, p99 {r['p99']:.2f}, max {r['max']:.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
