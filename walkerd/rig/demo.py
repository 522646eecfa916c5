"""``walkerd demo``: the daemon and the plant emulator together on a built-in virtual bus.

The daemon's loop runs exactly as in production (:class:`walkerd.daemon.loop.Loop`), over
python-can's in-process ``virtual`` interface, against the emulator's three firmware nodes
(the pair of :mod:`walkerd.rig.pair`).
In simulated time (default) the emulator is a hook of the :class:`~walkerd.io.clock.SimClock`,
so the walk runs much faster than real time and the same way every time; with
``realtime=True`` the emulator runs in its own thread on the monotonic clock.

The summary has the keys of ``walker-sim --json`` (:func:`walkerd.sim.simulator.summarize`),
and ``faults`` (:func:`fault_summary`: walker-sim has no daemon).

``can_log``: the bus as a passive logger would have logged it (every frame the daemon and the
emulator send, :class:`~walkerd.rig.capture.TapPort`), in any format of
:class:`~walkerd.tuning.logs.LogWriter` by suffix (candump ``.log``, ``.asc``, ``.blf``, ...),
timestamped from ``log_epoch``, the wall time (s since 1970) of the run's start: the log
walker-replay and walker-identify take.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_protocol import load
from walkerd.config import WalkerConfig
from walkerd.control.guidance import GuidanceState
from walkerd.control.route import RouteLine
from walkerd.daemon.env import GuideFn
from walkerd.daemon.loop import Loop
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.io.clock import Clock, MonotonicClock, SimClock
from walkerd.rig.capture import TapPort
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.pair import build_pair, start_world
from walkerd.sim.plant import PlantState
from walkerd.sim.scenario import Scenario
from walkerd.sim.simulator import REST_SPEED, SimResult, make_route, summarize
from walkerd.tuning.logs import LogWriter


@dataclass(frozen=True)
class DemoResult(SimResult):
    """A walker-sim result (the merged trace: emulator's physics, daemon's decisions; the
    summary, route and Dubins path), with the daemon's tick outputs and its loop."""

    outputs: list[TickOutput]
    loop: Loop


def tap_can_log(
    loop: Loop, emu: PlantEmulator, clock: Clock, path: str | Path, epoch: float
) -> LogWriter:
    """Log every frame the daemon and the emulator send to ``path`` (format by suffix), the
    clock's present time at ``epoch`` (s since 1970): a logger on the bus."""
    writer = LogWriter(path, channel="vcan0", epoch=epoch - clock.now())
    loop.port = TapPort(loop.port, clock.now, [writer])
    emu.port = TapPort(emu.port, lambda: emu.time, [writer])
    return writer


class _Watch:
    """What the demo watches of the daemon's loop as it runs: each tick's output and the
    daemon's estimated pose, the time (from the walk's start ``t0``) it first reports REACHED
    and the pose it believed then; the run's stop test, with a status line every 0.5 s."""

    def __init__(self, status: Callable[[str], Any] | None) -> None:
        self.status = status
        self.outputs: list[TickOutput] = []
        self.poses: list[tuple[float, float, float]] = []  # the daemon's estimate each tick
        self.reached: float | None = None
        self.believed: tuple[float, float, float] | None = None  # the daemon's pose then
        self.loop: Loop | None = None
        self._next_line = 0.0

    def watch(self, loop: Loop, emu: PlantEmulator, clock: Clock, t0: float) -> None:
        self.loop, self.emu, self.clock, self.t0 = loop, emu, clock, t0

    def on_tick(self, out: TickOutput) -> None:
        self.outputs.append(out)
        est = self.loop.state.estimate if self.loop is not None else None
        x = est.state() if est is not None else None
        self.poses.append((x.x, x.y, x.theta) if x is not None else (math.nan,) * 3)

    def believe(self) -> None:
        """The daemon's present estimate as the pose it believes it stopped at."""
        assert self.loop is not None
        est = self.loop.state.estimate
        if est is not None:
            x = est.state()
            self.believed = (x.x, x.y, x.theta)

    def stop(self) -> bool:
        """The run ends once the daemon has reported REACHED and the true walker met the
        stop criterion and rests."""
        loop, emu, now = self.loop, self.emu, self.clock.now()
        assert loop is not None
        o = loop.last
        if self.status is not None and now >= self._next_line:
            self._next_line = now + 0.5
            st = emu.state
            if o is not None:
                self.status(
                    f"t={now - self.t0:6.2f} s  mode={o.mode.value:<8} "
                    f"x={st.x:5.2f} y={st.y:5.2f} v={st.v:4.2f} K=({o.K_r:.3f}, {o.K_l:.3f})"
                )
        if o is not None and o.mode is Mode.REACHED and self.reached is None:
            self.reached = o.t - self.t0
            self.believe()
        arrived = emu.reached_at is not None and abs(emu.state.v) < REST_SPEED
        return self.reached is not None and arrived


def run_demo(
    sc: Scenario,
    cfg: WalkerConfig,
    *,
    realtime: bool = False,
    record: str | None = None,
    guide: GuideFn | None = None,
    status: Callable[[str], Any] | None = None,
    can_log: str | Path | None = None,
    log_epoch: float = 0.0,
) -> DemoResult:
    """Walk scenario ``sc`` through the bus; deterministic unless ``realtime``. With
    ``can_log``, log the bus there, the run's start (the standing included) at
    ``log_epoch`` (s since 1970; the shell passes ``time.time()``). Raises
    :class:`~walkerd.tuning.logs.LogError` for a log that cannot be written."""
    # The walker stands sc.stand_s before the scenario starts at t = 0 of the simulated clock.
    clock: Clock = MonotonicClock() if realtime else SimClock(-sc.stand_s)
    w = _Watch(status)
    loop, emu = build_pair(
        sc, cfg, clock, load(), guide=guide, record=record, on_tick=w.on_tick, stand_s=sc.stand_s
    )
    writer = None if can_log is None else tap_can_log(loop, emu, clock, can_log, log_epoch)
    t0 = emu.walk_start  # (the walker stood sc.stand_s before: the daemon learnt its gyro)
    w.watch(loop, emu, clock, t0)
    stop_world = start_world(emu, clock) if realtime else None
    if not realtime:
        assert isinstance(clock, SimClock)
        clock.hooks.append(emu.advance_to)
    try:
        loop.run(stop=w.stop, until=t0 + sc.duration_s, origin=None if realtime else t0)
    finally:
        if stop_world is not None:
            stop_world()
        loop.port.close()
        emu.port.close()
        if writer is not None:
            writer.close()
    if w.believed is None:
        w.believe()
    route = tuple(loop.state.guidance.route)
    phys = emu.trace()
    walked = phys["t"] >= t0 - 1e-9  # (the rows of the walk, not of the standing before)
    if not walked.any():  # (reached standing, a goal at the start: the pose it stood at)
        walked[-1:] = True
    trace = merge_trace({k: v[walked] for k, v in phys.items()}, w.outputs, t0, w.poses)
    summary = summarize_demo(
        trace,
        emu.state,
        w.reached,
        route,
        loop,
        w.outputs,
        t0,
        w.believed,
        GuidanceState.with_route(route, sc.start, cfg.path.turning_radius).line,
    )
    _, dpath = make_route(sc, cfg)
    return DemoResult(trace, summary, route, dpath, w.outputs, loop)


MODE_NAMES = {Mode.GUIDING: "guide", Mode.REACHED: "reached"}


def merge_trace(
    phys: dict[str, np.ndarray],
    outputs: list[TickOutput],
    t0: float,
    poses: list[tuple[float, float, float]] | None = None,
) -> dict[str, np.ndarray]:
    """The emulator's rows with the daemon's latest decision (and, given ``poses``, one per
    output, its pose estimate) at each row's time."""
    tt = np.array([o.t - t0 for o in outputs])
    idx = np.searchsorted(tt, phys["t"] - t0 if outputs else phys["t"], side="right") - 1
    valid = idx >= 0
    idx = np.maximum(idx, 0)
    pick = [outputs[i] for i in idx] if outputs else []
    trace = dict(phys)
    trace["t"] = phys["t"] - t0
    trace["p"] = np.array([o.p for o in pick]) if pick else np.array([])
    trace["mode"] = np.array(
        [MODE_NAMES.get(o.mode, "damp") if v else "damp" for o, v in zip(pick, valid, strict=True)]
    )
    trace["reason"] = np.array([o.reason.lower() for o in pick])
    trace["waypoint"] = np.array([o.waypoint for o in pick])
    est = np.array([poses[i] for i in idx]) if poses and outputs else np.full((len(idx), 3), np.nan)
    for j, c in enumerate(("x_est", "y_est", "theta_est")):
        trace[c] = est[:, j] if est.size else np.array([])
    return trace


def summarize_demo(
    trace: dict[str, np.ndarray],
    end: PlantState,
    reached_t: float | None,
    route: tuple,
    loop: Loop,
    outputs: list[TickOutput],
    t0: float,
    believed: tuple[float, float, float] | None = None,
    line: RouteLine | None = None,
) -> dict[str, object]:
    """walker-sim's summary of a demo run: the pose is the emulator's (true) pose at the
    tick the daemon met the stop criterion, ``believed`` the daemon's estimate then;
    ``fallback_ticks`` counts the daemon's ticks on ``Kc`` before it; ``line`` is the route
    planned at the start (``path_deviation_max_m``)."""
    reached_at = None
    if reached_t is not None:
        i = min(int(np.searchsorted(trace["t"], reached_t)), trace["t"].size - 1)
        reached_at = (
            reached_t,
            PlantState(
                float(trace["x"][i]),
                float(trace["y"][i]),
                float(trace["theta"][i]),
                float(trace["v"][i]),
                float(trace["w"][i]),
            ),
        )
    t_stop = reached_t if reached_t is not None else math.inf
    fallback = sum(
        1
        for o in outputs
        if 0.0 <= o.t - t0 < t_stop and o.mode not in (Mode.GUIDING, Mode.REACHED)
    )
    summary = summarize(
        trace,
        end,
        reached_at,
        route,
        loop.state.replans,
        fallback,
        loop.stats.ticks,
        float(trace["t"][-1]),
        F_min=loop.cfg.controller.F_min,
        believed=believed,
        reroutes=loop.state.guidance.reroutes,
        line=line,
    )
    gs = loop.state.guidance
    if gs.arrived_uncertain:  # stopped at the goal line, the pose not known well enough
        summary["reached"] = False
    a = loop.state.aiding
    est = loop.state.estimate
    extra = {
        "arrived_uncertain": gs.arrived_uncertain,
        "pose_sigma_m": est.fused.pose.sigma_xy if est is not None and est.fused else None,
        "pose_fixes_accepted": a.fixes_accepted,
        "pose_fixes_rejected": a.fixes_rejected,
        "disturbance_force_N": gs.disturbance.force,
        "disturbance_moment_Nm": gs.disturbance.moment,
    }
    return {"controller": "flatness", **summary, **extra, "faults": fault_summary(outputs, t0)}


def fault_summary(outputs: list[TickOutput], t0: float) -> list[dict[str, object]]:
    """The faults the daemon raised, in order of first occurrence: each reason of
    :attr:`TickOutput.faults`, its first tick's time (s after ``t0``) and the ticks it was
    active in (a latched FAULT's quiet ticks carry none)."""
    first: dict[str, float] = {}  # (in order of insertion: of first occurrence)
    count: dict[str, int] = {}
    for o in outputs:
        for r in dict.fromkeys(o.faults):  # (ranked, as the tick gives them)
            first.setdefault(r.value, o.t - t0)
            count[r.value] = count.get(r.value, 0) + 1
    return [{"reason": r, "first_s": t, "count": count[r]} for r, t in first.items()]
