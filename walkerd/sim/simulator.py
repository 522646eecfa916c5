"""The closed-loop simulator: plant, user, sensors and a controller.

The controller is Algorithm 1's guidance (``controller.kind: flatness``, the default) or the
hybrid bang-bang path follower (``path_follower``): the scenario's ``controller.kind``, else
the config's; or any object passed as ``simulate(..., controller=obj)`` that satisfies
:class:`walkerd.sim.controllers.Controller` (it overrides ``kind``).

The controller is sampled every ``period`` seconds (the paper's ``dt = 0.25 s`` by default)
and its gains are held in between (zero-order hold, as a brake servo would); it replans at
the configured replan period. The plant is integrated at 1 kHz with RK4. The user stops
pushing once the stop criterion is met (:mod:`walkerd.control.guidance`); the run ends when
the walker then comes to rest, or at the time limit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from firmware_protocol import load
from walkerd.config import WalkerConfig
from walkerd.control import dubins
from walkerd.control.guidance import Command, GuidanceState, Mode, lateral
from walkerd.control.localiser import Localiser
from walkerd.control.model import WalkerParams
from walkerd.control.route import RouteLine
from walkerd.control.shaping import sent_gains
from walkerd.daemon.env import brake_gains, fusion_params, wheels_for
from walkerd.sim.controllers import Controller, ControllerReport, controller_for
from walkerd.sim.plant import Plant, PlantState
from walkerd.sim.scenario import SENSOR_PERIOD_S, Scenario

PLANT_COLUMNS = ("t", "x", "y", "theta", "v", "w", "F", "K_r", "K_l", "tau_r", "tau_l")
"""The physical trace columns: time (s), pose (m, rad), speeds (m/s, rad/s), push (N), applied
gains (N m s/rad) and brake torques (N m); walker-sim's and the emulator's traces start so."""
TRACE_COLUMNS = (*PLANT_COLUMNS, "p", "mode", "reason", "waypoint", "x_est", "y_est", "theta_est")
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
    """The simulated walker: the model's parameters with the scenario's ``plant`` keys (mass,
    inertia, wheel slip, the ground's slope, the walker's imperfections: Plant.from_spec)."""
    rb = cfg.robot
    params = WalkerParams(m=rb.m, I=rb.I, r=rb.r, b=rb.b)
    return Plant.from_spec(params, cfg.brake.torque_max_Nm, sc.plant)


class _User:
    """The user's push: the scenario's profile until the goal is reached, then nothing."""

    def __init__(self, profile: Callable[[float], float]) -> None:
        self.profile, self.stopped = profile, False

    def __call__(self, t: float) -> float:
        return 0.0 if self.stopped else self.profile(t)


GYRO_TIMEOUT_S = load().message("ImuData").timeout_s
"""A gyro sample older than this is not fresh (walker.dbc's ImuData timeout), s."""


class _Sensors:
    """The walker's sensors as the controller sees them: samples of the plant taken every
    :data:`SENSOR_PERIOD_S` (the gyro at its own period, pose fixes at theirs), with the
    scenario's noise, quantisation and bias, each delivered ``delay_s`` after it was taken.

    The force the controller reads at a tick is the mean of the force samples delivered since
    the last tick (the sensor's samples between two controller samples; the daemon filters
    every frame, at 100 Hz)."""

    def __init__(self, sc: Scenario, rng: np.random.Generator, ps: PlantState) -> None:
        self.sc, self.rng = sc, rng
        s = sc.sensors
        self.delay = s.delay_s
        self.q = 2.0 * math.pi / s.encoder_cpr if s.encoder_cpr else 0.0
        self.queue: deque[tuple[float, str, tuple[float, ...]]] = deque()
        self.next_gyro = s.gyro.period_s if s.gyro else math.inf
        self.next_fix = 0.0 if s.pose_fix else math.inf
        self.gyro_theta, self.gyro_t = ps.theta, 0.0
        self.forces: list[float] = []
        self.force = math.nan
        self.gyro_at = -math.inf  # arrival of the last gyro sample, s

    def stand(self, loc: Localiser, seconds: float) -> Localiser:
        """``seconds`` (s) of the walker standing before the run (the daemon is up before the
        user starts to walk): wheel and gyro samples of a standing walker, up to ``t = 0``;
        the pose estimate learns the gyro's bias from them."""
        g = self.sc.sensors.gyro
        n = round(seconds / SENSOR_PERIOD_S)
        for k in range(-n, 0):
            t = k * SENSOR_PERIOD_S
            loc = loc.wheels(t, 0.0, 0.0, g is not None)
            if g is not None:
                rate = g.bias_radps + (
                    float(self.rng.normal(0.0, g.noise_radps)) if g.noise_radps > 0 else 0.0
                )
                loc = loc.gyro(t, rate, SENSOR_PERIOD_S)
                self.gyro_at = t
        return loc

    def sample(self, t: float, ps: PlantState, F: float) -> None:
        """Take the samples due at ``t`` (s) of the plant ``ps`` pushed by ``F`` (N)."""
        s, at = self.sc.sensors, t + self.delay
        wr, wl = ps.wheel_r, ps.wheel_l
        if self.q:
            wr, wl = math.floor(wr / self.q) * self.q, math.floor(wl / self.q) * self.q
        self.queue.append((at, "wheels", (t, wr, wl)))
        f = F + s.force_bias_N
        if s.force_noise_N > 0:
            f += float(self.rng.normal(0.0, s.force_noise_N))
        self.queue.append((at, "force", (f,)))
        if s.gyro is not None and t >= self.next_gyro - 1e-9:
            g, dt = s.gyro, t - self.gyro_t
            rate = (ps.theta - self.gyro_theta) / dt + g.bias_radps  # mean rate over dt
            if g.noise_radps > 0:
                rate += float(self.rng.normal(0.0, g.noise_radps))
            self.queue.append((at, "gyro", (t, rate, dt)))
            self.gyro_theta, self.gyro_t = ps.theta, t
            self.next_gyro += g.period_s
        if s.pose_fix is not None and t >= self.next_fix - 1e-9:
            pf = s.pose_fix
            x, y, th = ps.x, ps.y, ps.theta
            if pf.noise_m > 0:
                x += float(self.rng.normal(0.0, pf.noise_m))
                y += float(self.rng.normal(0.0, pf.noise_m))
            if pf.noise_rad > 0:
                th += float(self.rng.normal(0.0, pf.noise_rad))
            self.queue.append((at, "fix", (x, y, th, pf.noise_m, pf.noise_rad)))
            self.next_fix += pf.period_s

    def deliver(self, t: float, loc: Localiser, fixes: list[bool]) -> Localiser:
        """Every sample arrived by ``t`` (s) into the localiser; each fix's acceptance into
        ``fixes``."""
        q = self.queue
        while q and q[0][0] <= t + 1e-9:
            at, kind, v = q.popleft()
            if kind == "wheels":
                loc = loc.wheels(v[0], v[1], v[2], self.fresh(at))
            elif kind == "force":
                self.forces.append(v[0])
            elif kind == "gyro":
                loc = loc.gyro(v[0], v[1], v[2])
                self.gyro_at = at
            else:
                loc, out = loc.fix(*v)
                fixes.append(out.accepted)
        if self.forces:
            self.force = sum(self.forces) / len(self.forces)
            self.forces.clear()
        return loc

    def fresh(self, t: float) -> bool:
        """Whether the gyro's last sample is fresh at ``t`` (s): younger than its period plus
        :data:`GYRO_TIMEOUT_S` (a gyro slower than the DBC's 100 Hz is fresh between its own
        samples: its next one covers the time since the last)."""
        g = self.sc.sensors.gyro
        period = g.period_s if g is not None else 0.0
        return t - self.gyro_at <= period + GYRO_TIMEOUT_S + 1e-9


def simulate(
    sc: Scenario, cfg: WalkerConfig, *, controller: Controller[Any] | None = None
) -> SimResult:
    """Run scenario ``sc`` with configuration ``cfg``; deterministic. The controller is
    ``controller`` if given, else the one of ``kind``: the scenario's ``controller.kind``,
    else the config's (:func:`walkerd.sim.controllers.controller_for`)."""
    route, dpath = make_route(sc, cfg)
    kind: str = sc.controller.kind or cfg.controller.kind
    if controller is None:
        controller = controller_for(cfg, kind)
    else:  # (one given: its kind, else its class's name)
        kind = getattr(controller, "kind", type(controller).__name__)
    K_max = cfg.brake.K_max
    plant = plant_for(sc, cfg)
    period = sc.controller.period_s or cfg.controller.replan_period_s
    replan_period = cfg.controller.replan_period_s
    steps_per_tick = max(1, round(period / plant.h))
    sensor_steps = max(1, min(steps_per_tick, round(SENSOR_PERIOD_S / plant.h)))
    rng = np.random.default_rng(sc.sensors.seed)
    user = _User(sc.force_profile())
    gain = brake_gains(cfg)

    ps = PlantState(*sc.start, 0.0, 0.0)
    sensors = _Sensors(sc, rng, ps)
    loc = Localiser.start(
        sc.start, wheels_for(cfg), fusion_params(cfg), cfg.daemon.speed_window_frames
    )
    loc = sensors.stand(loc, sc.stand_s)
    sensors.sample(0.0, ps, user(0.0))
    # The route as planned at the start (path_deviation_max_m), whatever the controller.
    line = GuidanceState.with_route(route, sc.start, cfg.path.turning_radius).line
    cs = controller.start(route, sc.start)
    rows: list[tuple] = []
    fixes: list[bool] = []
    t, last_replan = 0.0, -math.inf
    reached_at: tuple[float, PlantState] | None = None
    believed: tuple[float, float, float] | None = None
    ticks = fallback = 0
    cmd: Command | None = None
    while t < sc.duration_s - 1e-12:
        # Sensors: what has arrived by now.
        loc = sensors.deliver(t, loc, fixes)
        meas = loc.state(sensors.fresh(t))
        # Controller.
        replan = t - last_replan >= replan_period - 1e-9
        cs, cmd = controller.step(cs, t, meas, sensors.force, replan, loc.pose.sigma_xy)
        if cmd.replanned:
            last_replan = t
        ticks += 1
        if cmd.mode is Mode.DAMP:
            fallback += 1
        if cmd.mode is Mode.REACHED and reached_at is None:
            reached_at = (t, replace(ps))
            believed = (meas.x, meas.y, meas.theta)
            user.stopped = True
        # The brakes get the gains divided by their calibrated torque per gain.
        K = sent_gains((cmd.K_r, cmd.K_l), gain, K_max)
        # Plant, with the gains held over the period; sensor samples and a trace row every
        # SENSOR_PERIOD_S.
        done = 0
        while done < steps_per_tick:
            rows.append(_row(t, ps, user(t), K, cmd, plant, loc))
            n = min(sensor_steps, steps_per_tick - done)
            t = plant.advance(ps, K[0], K[1], user, t, n)
            done += n
            sensors.sample(t, ps, user(t))
        if reached_at is not None and abs(ps.v) < REST_SPEED and abs(ps.w) < 0.01:
            break
    if cmd is not None:
        rows.append(_row(t, ps, user(t), K, cmd, plant, loc))
    trace = {c: np.array([r[i] for r in rows]) for i, c in enumerate(TRACE_COLUMNS)}
    run = _Run(ps, t, ticks, fallback, reached_at, believed, fixes)
    summary = {
        "controller": kind,
        **_run_summary(trace, run, route, line, controller.report(cs), loc, cfg),
    }
    return SimResult(trace, summary, route, dpath)


@dataclass(frozen=True)
class _Run:
    """How a simulated run ended: the true state and time (s), the ticks and those in DAMP,
    when and where the controller first reported REACHED and the pose it believed then
    (``None``: never), each pose fix's acceptance."""

    ps: PlantState
    t: float
    ticks: int
    fallback: int
    reached_at: tuple[float, PlantState] | None
    believed: tuple[float, float, float] | None
    fixes: list[bool]


def _run_summary(
    trace: dict[str, np.ndarray],
    run: _Run,
    route: tuple[tuple[float, float, float], ...],
    line: RouteLine | None,
    rep: ControllerReport,
    loc: Localiser,
    cfg: WalkerConfig,
) -> dict[str, Any]:
    """:func:`summarize` of a run, with the controller's report and the localiser's pose
    (the believed pose at the end when the controller never reported REACHED)."""
    p = loc.pose
    summary = summarize(
        trace,
        run.ps,
        run.reached_at,
        route,
        rep.replans,
        run.fallback,
        run.ticks,
        run.t,
        F_min=cfg.controller.F_min,
        believed=run.believed if run.believed is not None else (p.x, p.y, p.theta),
        reroutes=rep.reroutes,
        line=line,
    )
    summary["arrived_uncertain"] = rep.arrived_uncertain
    if rep.arrived_uncertain:  # stopped at the goal line, the pose not known well enough
        summary["reached"] = False
    summary["pose_sigma_m"] = p.sigma_xy
    summary["pose_fixes_accepted"] = sum(run.fixes)
    summary["pose_fixes_rejected"] = len(run.fixes) - sum(run.fixes)
    summary["disturbance_force_N"] = rep.disturbance_force_N
    summary["disturbance_moment_Nm"] = rep.disturbance_moment_Nm
    return summary


def _row(
    t: float,
    ps: PlantState,
    F: float,
    K: tuple[float, float],
    cmd: Command,
    plant: Plant,
    loc: Localiser,
) -> tuple:
    tr, tl = plant.applied_torques(ps)
    est = loc.pose
    return (
        t,
        ps.x,
        ps.y,
        ps.theta,
        ps.v,
        ps.w,
        F,
        K[0],
        K[1],
        tr,
        tl,
        cmd.p,
        cmd.mode.value,
        cmd.reason.value,
        cmd.index,
        est.x,
        est.y,
        est.theta,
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
    believed: tuple[float, float, float] | None = None,
    reroutes: int = 0,
    line: RouteLine | None = None,
) -> dict[str, object]:
    """The run's summary (see ``walker-sim --help`` for every key); ``F_min`` (N) is the
    smallest force that is a push (``max_speed_after_release_mps``); ``believed`` the pose
    the controller believed it had at the stop (m, m, rad); ``line`` the route planned at the
    start (``path_deviation_max_m``). Goal errors are of the true (plant) pose."""
    goal = route[-1]
    t_stop, at = reached_at if reached_at else (t_end, end)
    upto = trace["t"] <= t_stop + 1e-9
    guided = upto & (trace["mode"] == Mode.GUIDE.value)
    p = trace["p"][guided]
    p = p[np.isfinite(p)]
    bel = believed if believed is not None else (at.x, at.y, at.theta)
    deviation = (
        float(line.deviation(trace["x"][upto], trace["y"][upto]).max())
        if line is not None and upto.any()
        else None
    )
    return {
        "reached": reached_at is not None,
        "final_pose": [at.x, at.y, at.theta],
        "goal_error_m": math.hypot(at.x - goal[0], at.y - goal[1]),
        "heading_error_rad": abs(_wrap(at.theta - goal[2])),
        "believed_final_pose": list(bel),
        "believed_goal_error_m": math.hypot(bel[0] - goal[0], bel[1] - goal[1]),
        "lateral_error_m": lateral(at.x, at.y, goal),
        "path_deviation_max_m": deviation,
        "reroutes": reroutes,
        "time_s": t_stop,
        "rest_pose": [end.x, end.y, end.theta],
        "rest_time_s": t_end,
        "mean_speed_mps": float(np.mean(trace["v"][guided])) if guided.any() else 0.0,
        "max_abs_w_radps": float(np.max(np.abs(trace["w"][upto]), initial=0.0)),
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
