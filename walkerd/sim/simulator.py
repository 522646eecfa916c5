"""The closed-loop simulator: plant, user, sensors and the guidance controller.

The controller is sampled every ``period`` seconds (the paper's ``dt = 0.25 s`` by default)
and its gains are held in between (zero-order hold, as a brake servo would); it replans at
the configured replan period. The plant is integrated at 1 kHz with RK4. The user stops
pushing once the stop criterion is met (:mod:`walkerd.control.guidance`); the run ends when
the walker then comes to rest, or at the time limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from walkerd.config import WalkerConfig
from walkerd.control import dubins
from walkerd.control.guidance import Command, GuidanceState, Mode, step
from walkerd.control.model import State, WalkerParams
from walkerd.control.odometry import Odometry
from walkerd.daemon.env import planner_for
from walkerd.sim.plant import Plant, PlantState
from walkerd.sim.scenario import Scenario

PLANT_COLUMNS = ("t", "x", "y", "theta", "v", "w", "F", "K_r", "K_l", "tau_r", "tau_l")
"""The physical trace columns: time (s), pose (m, rad), speeds (m/s, rad/s), push (N), applied
gains (N m s/rad) and brake torques (N m); walker-sim's and the emulator's traces start so."""
TRACE_COLUMNS = (*PLANT_COLUMNS, "p", "mode", "reason", "waypoint")
TRACE_PERIOD_S = 0.01
REST_SPEED = 0.005  # m/s: the walker is at rest


@dataclass(frozen=True)
class SimResult:
    """Trace columns (arrays), summary, route and the Dubins path (for plots)."""

    trace: dict[str, np.ndarray]
    summary: dict[str, object]
    route: tuple[tuple[float, float, float], ...]
    dubins_path: np.ndarray | None


def make_route(
    sc: Scenario, cfg: WalkerConfig
) -> tuple[tuple[tuple[float, float, float], ...], np.ndarray | None]:
    """The route (waypoints, goal last) and the sampled Dubins path, if one was planned."""
    if sc.waypoints is not None:
        return tuple(sc.waypoints), None
    assert sc.goal is not None
    r = cfg.path.turning_radius
    path = dubins.shortest_path(sc.start, sc.goal, r)
    return dubins.waypoints(sc.start, sc.goal, r, cfg.path.max_leg_m), path.sample(0.05)


def plant_for(sc: Scenario, cfg: WalkerConfig) -> Plant:
    """The simulated walker: the model's parameters with the scenario's overrides (mass,
    inertia, wheel slip, the ground's slope)."""
    rb, sp = cfg.robot, sc.plant
    params = WalkerParams(m=sp.m or rb.m, I=sp.I or rb.I, r=rb.r, b=rb.b)
    return Plant(
        params,
        cfg.brake.torque_max_Nm,
        slip_r=sp.slip_r,
        slip_l=sp.slip_l,
        slope_rad=sp.slope_rad,
        slope_heading_rad=sp.slope_heading_rad,
    )


class _User:
    """The user's push: the scenario's profile until the goal is reached, then nothing."""

    def __init__(self, profile: Callable[[float], float]) -> None:
        self.profile, self.stopped = profile, False

    def __call__(self, t: float) -> float:
        return 0.0 if self.stopped else self.profile(t)


def simulate(sc: Scenario, cfg: WalkerConfig) -> SimResult:
    """Run scenario ``sc`` with controller configuration ``cfg``; deterministic."""
    route, dpath = make_route(sc, cfg)
    pl = planner_for(cfg)
    plant = plant_for(sc, cfg)
    model = pl.params
    period = sc.controller.period_s or cfg.controller.replan_period_s
    replan_period = cfg.controller.replan_period_s
    steps_per_tick = max(1, round(period / plant.h))
    trace_steps = max(1, min(steps_per_tick, round(TRACE_PERIOD_S / plant.h)))
    rng = np.random.default_rng(sc.sensors.seed)
    user = _User(sc.force_profile())
    cpr = sc.sensors.encoder_cpr

    ps = PlantState(*sc.start, 0.0, 0.0)
    odo = Odometry.start(sc.start, 0.0, 0.0)
    gs = GuidanceState.with_route(route)
    rows: list[tuple] = []
    t, last_replan = 0.0, -math.inf
    reached_at: tuple[float, PlantState] | None = None
    ticks = fallback = 0
    cmd: Command | None = None
    while t < sc.duration_s - 1e-12:
        # Sensors.
        F_meas = user(t) + sc.sensors.force_bias_N
        if sc.sensors.force_noise_N > 0:
            F_meas += float(rng.normal(0.0, sc.sensors.force_noise_N))
        if cpr:
            q = 2.0 * math.pi / cpr
            odo = odo.update(
                math.floor(ps.wheel_r / q) * q,
                math.floor(ps.wheel_l / q) * q,
                period if ticks else 0.0,
                model,
            )
            meas = odo.state()
        else:
            meas = State(ps.x, ps.y, ps.theta, ps.v, ps.w)
        # Controller.
        replan = t - last_replan >= replan_period - 1e-9
        gs, cmd = step(gs, t, meas, F_meas, replan, pl, cfg.path)
        if cmd.replanned:
            last_replan = t
        ticks += 1
        if cmd.mode is Mode.DAMP:
            fallback += 1
        if cmd.mode is Mode.REACHED and reached_at is None:
            reached_at = (t, replace(ps))
            user.stopped = True
        # Plant, with the gains held over the period; a trace row every TRACE_PERIOD_S.
        done = 0
        while done < steps_per_tick:
            rows.append(_row(t, ps, user(t), cmd, plant))
            n = min(trace_steps, steps_per_tick - done)
            t = plant.advance(ps, cmd.K_r, cmd.K_l, user, t, n)
            done += n
        if reached_at is not None and abs(ps.v) < REST_SPEED and abs(ps.w) < 0.01:
            break
    if cmd is not None:
        rows.append(_row(t, ps, user(t), cmd, plant))
    trace = {c: np.array([r[i] for r in rows]) for i, c in enumerate(TRACE_COLUMNS)}
    summary = summarize(
        trace, ps, reached_at, route, gs.replans, fallback, ticks, t, F_min=cfg.controller.F_min
    )
    return SimResult(trace, summary, route, dpath)


def _row(t: float, ps: PlantState, F: float, cmd: Command, plant: Plant) -> tuple:
    tr, tl = plant.torques(cmd.K_r, cmd.K_l, ps.v, ps.w)
    return (
        t,
        ps.x,
        ps.y,
        ps.theta,
        ps.v,
        ps.w,
        F,
        cmd.K_r,
        cmd.K_l,
        tr,
        tl,
        cmd.p,
        cmd.mode.value,
        cmd.reason.value,
        cmd.index,
    )


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def summarize(
    trace: dict[str, np.ndarray],
    end: PlantState,
    reached_at: tuple[float, PlantState] | None,
    route: tuple,
    replans: int,
    fallback: int,
    ticks: int,
    t_end: float,
    *,
    F_min: float,
) -> dict[str, object]:
    """The run's summary (see ``walker-sim --help`` for every key); ``F_min`` (N) is the
    smallest force that is a push (``max_speed_after_release_mps``)."""
    goal = route[-1]
    t_stop, at = reached_at if reached_at else (t_end, end)
    upto = trace["t"] <= t_stop + 1e-9
    guided = upto & (trace["mode"] == Mode.GUIDE.value)
    p = trace["p"][guided]
    p = p[np.isfinite(p)]
    return {
        "reached": reached_at is not None,
        "final_pose": [at.x, at.y, at.theta],
        "goal_error_m": math.hypot(at.x - goal[0], at.y - goal[1]),
        "heading_error_rad": abs(_wrap(at.theta - goal[2])),
        "time_s": t_stop,
        "rest_pose": [end.x, end.y, end.theta],
        "rest_time_s": t_end,
        "mean_speed_mps": float(np.mean(trace["v"][guided])) if guided.any() else 0.0,
        "max_abs_w_radps": float(np.max(np.abs(trace["w"][upto]))),
        "max_speed_mps": float(np.max(trace["v"])),
        "min_gain": float(min(trace["K_r"].min(), trace["K_l"].min())),
        "max_forward_torque_Nm": end.max_forward_torque,
        "max_brake_power_W": end.max_brake_power,
        "min_passive_index": float(p.min()) if p.size else None,
        "waypoints": len(route) - 1,
        "replans": replans,
        "controller_ticks": ticks,
        "fallback_ticks": fallback,
        "max_speed_after_release_mps": max_speed_after_release(trace, F_min),
    }


def max_speed_after_release(trace: dict[str, np.ndarray], F_min: float) -> float:
    """The largest true ``|v|`` (m/s) after the user's push ended for good: after the last
    trace row with ``|F| >= F_min`` (the stop criterion, or letting go); over the whole run
    if it never pushed, 0 if it pushed to the end."""
    pushed = np.flatnonzero(np.abs(trace["F"]) >= F_min)
    after = np.abs(trace["v"][pushed[-1] + 1 :] if pushed.size else trace["v"])
    return float(after.max()) if after.size else 0.0
