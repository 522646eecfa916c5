"""Guidance through a route of waypoints: which target, when to replan, when to stop.

A pure step ``(GuidanceState, time, state, force) -> (GuidanceState, Command)`` around
:func:`~walkerd.control.algorithm1.algorithm1`. Its decisions, all documented here:

- **Waypoint switching.** The walker advances to the next waypoint once it is within
  ``switch_distance_m`` of the current one or has crossed the line through it perpendicular
  to its heading.
- **Stop criterion (honest arrival).** The goal (last waypoint) is reached when the walker
  is past the goal line (through the goal, perpendicular to its heading; Table I reports the
  pose when ``y = 6`` for the S-shape, which is that line) within ``goal_gate_m`` of the goal
  (a half disc: where a walk crosses the line, its distance from the goal along it), or comes
  within ``goal_tolerance_m``. Then the gains are ``Kc`` for good (mode ``REACHED``) until a
  new route is given. A crossing outside the gate is not an arrival, nor is a pose farther
  past the line (a goal behind the start, an out-and-back route): the goal is then behind
  the walker and the route is replanned to it.
- **Recovery.** On a replan, the walker is off its route when the target waypoint is behind
  it, or it is farther than ``max_cross_track_m`` from the leg it steers along, or its
  heading is more than ``max_heading_error_rad`` off the leg's tangent
  (:class:`~walkerd.control.route.RouteLine`). Then (with ``reroute``, at most once per
  ``reroute_interval_s``) the route is replanned from the pose
  (:func:`~walkerd.control.route.replanned`) and counted; without, Algorithm 1 gives Kc
  (``DEGENERATE_PATH``) while the target is behind, as the paper's walker does.
- **Replanning.** A plan is made on every call with ``replan=True`` (the caller's replan
  period), and sampled in between. Within ``hold_distance_m`` of the goal the last plan is
  sampled instead of replanned: the quintic to a target a few centimetres ahead is too stiff.
  A replan is warm-started from the last plan to the same target (its ``t_f``:
  :func:`~walkerd.control.algorithm1.fit_to_target`, docs/paper-notes.md item 15).
- **Shaping** (:mod:`walkerd.control.shaping`): Algorithm 1 sees the measured force through a
  low-pass (``Planner.force_tau``), and a guiding gain moves at most ``Planner.K_rate`` per
  second from the last gain commanded.
- **Disturbances** (:mod:`walkerd.control.observer`): the force offset and yaw moment the
  observer estimates from the speeds, the push and the gains enter eq. (13).
- **Yaw hold** (:mod:`walkerd.control.yaw_hold`): when Algorithm 1 has no plan under a push
  (infeasible, an inner wheel standing, too slow) and the walker turns, one wheel is braked
  more than ``Kc`` to hold its yaw (mode GUIDE, Algorithm 1's reason kept).
- **Kc** whenever Algorithm 1 says so otherwise (low force, a pull, no route).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

from walkerd.control import dubins
from walkerd.control.algorithm1 import (
    Decision,
    Plan,
    Planner,
    Reason,
    algorithm1,
    checked,
    constant,
)
from walkerd.control.model import State
from walkerd.control.observer import Disturbance
from walkerd.control.records import evolve
from walkerd.control.route import RouteLine, ahead, past_line, replanned
from walkerd.control.shaping import Filtered, elapsed, low_pass, rate_limited
from walkerd.control.yaw_hold import yaw_hold

Pose = tuple[float, float, float]


class RouteLimits(Protocol):
    """The distances of waypoint switching, the stop criterion and the recovery (m, rad, s),
    and the Dubins radius and leg length of a replanned route (the config's ``path`` section
    is one)."""

    @property
    def switch_distance_m(self) -> float: ...
    @property
    def hold_distance_m(self) -> float: ...
    @property
    def goal_tolerance_m(self) -> float: ...
    @property
    def goal_gate_m(self) -> float: ...
    @property
    def arrival_sigma_m(self) -> float: ...
    @property
    def reroute(self) -> bool: ...
    @property
    def max_cross_track_m(self) -> float: ...
    @property
    def max_heading_error_rad(self) -> float: ...
    @property
    def reroute_interval_s(self) -> float: ...
    @property
    def turning_radius(self) -> float: ...
    @property
    def max_leg_m(self) -> float: ...


class Mode(enum.Enum):
    """What the gains do: guide (Algorithm 1), damp (Kc), or reached (Kc, stopped)."""

    GUIDE = "guide"
    DAMP = "damp"
    REACHED = "reached"


@dataclass(frozen=True)
class GuidanceState:
    """The route (and its line, when known), the waypoint being steered to, the plan held
    between replans, the force filter, the disturbance estimate, the last gains commanded and
    when (for the rate limit), and the count of replans and reroutes."""

    route: tuple[Pose, ...] = ()
    index: int = 0
    plan: Plan | None = None
    plan_time: float = 0.0
    reached: bool = False
    replans: int = 0
    line: RouteLine | None = field(default=None, compare=False)
    force: Filtered = field(default_factory=Filtered)
    disturbance: Disturbance = field(default_factory=Disturbance)
    last_K: tuple[float, float] | None = None
    last_t: float | None = None
    reroutes: int = 0
    last_reroute: float = -math.inf
    arrived_uncertain: bool = False  # stopped at the goal with the pose not known well enough

    @classmethod
    def with_route(
        cls, route: tuple[Pose, ...], start: Pose | None = None, radius: float | None = None
    ) -> GuidanceState:
        """A new route; with the ``start`` pose and the turning ``radius`` (m) also its line
        (the recovery's cross-track and heading tests need it)."""
        # Waypoints are poses (three numbers); the cast tells mypy so and checks nothing.
        poses = cast(tuple[Pose, ...], tuple(tuple(map(float, p)) for p in route))
        line = None
        if start is not None and radius is not None and poses:
            line = RouteLine.through(cast(Pose, tuple(map(float, start[:3]))), poses, radius)
        return cls(route=poses, line=line)

    def rerouted(
        self, route: tuple[Pose, ...], start: Pose, radius: float, t: float
    ) -> GuidanceState:
        """Steering along a replanned ``route`` from ``start`` since ``t`` (s); what the
        guidance learnt (filter, disturbance, last gains) is kept."""
        new = GuidanceState.with_route(route, start, radius)
        return evolve(
            self,
            route=new.route,
            line=new.line,
            index=0,
            plan=None,
            reached=False,
            reroutes=self.reroutes + 1,
            last_reroute=t,
        )

    @property
    def target(self) -> Pose | None:
        return self.route[self.index] if self.index < len(self.route) else None


@dataclass(frozen=True)
class Command:
    """One step's output: gains (N m s/rad), mode, reason, waypoint index, passive index."""

    K_r: float
    K_l: float
    mode: Mode
    reason: Reason
    index: int
    p: float
    plan: Plan | None
    replanned: bool
    rerouted: bool = False


def lateral(x: float, y: float, goal: Pose) -> float:
    """Signed distance (m) of ``(x, y)`` from the goal along the goal line (+ to the left of
    the goal heading)."""
    return -(x - goal[0]) * math.sin(goal[2]) + (y - goal[1]) * math.cos(goal[2])


def goal_reached(x: float, y: float, goal: Pose, tolerance: float, gate: float = math.inf) -> bool:
    """The stop criterion: past the goal line and within ``gate`` (m) of the goal, or within
    ``tolerance`` (m) of it (module docstring)."""
    d = math.dist((x, y), goal[:2])
    return d <= tolerance or (d <= gate and past_line((x, y), goal) >= 0.0)


def advance(
    gs: GuidanceState, state: State, path: RouteLimits, sigma: float = 0.0
) -> GuidanceState:
    """Move past every waypoint already reached; mark the goal reached (stop criterion),
    and whether the pose was known to ``arrival_sigma_m`` then (its 1 sigma ``sigma``, m)."""
    route, idx = gs.route, gs.index
    last = len(route) - 1
    pos = (state.x, state.y)
    while idx < last:
        wp = route[idx]
        if math.dist(pos, wp[:2]) <= path.switch_distance_m or past_line(pos, wp) >= 0.0:
            idx += 1
        else:
            break
    reached = gs.reached
    if not reached and idx == last:
        reached = goal_reached(
            state.x, state.y, route[last], path.goal_tolerance_m, path.goal_gate_m
        )
    if idx != gs.index or reached != gs.reached:
        unsure = reached and not gs.reached and not sigma <= path.arrival_sigma_m
        return evolve(
            gs,
            index=idx,
            reached=reached,
            plan=None if idx != gs.index else gs.plan,
            arrived_uncertain=gs.arrived_uncertain or unsure,
        )
    return gs


def off_route(gs: GuidanceState, state: State, path: RouteLimits) -> str | None:
    """Why the walker is off its route (``"behind"``, ``"cross_track"``, ``"heading"``), or
    ``None`` (module docstring: recovery)."""
    target = gs.target
    assert target is not None
    x, y, th = state.x, state.y, state.theta
    if ahead(x, y, th, target) <= 0.0:
        return "behind"
    if gs.line is None:
        return None
    dist, dh = gs.line.errors(gs.index, x, y, th)
    if dist > path.max_cross_track_m:
        return "cross_track"
    if dh > path.max_heading_error_rad:
        return "heading"
    return None


def near_goal(gs: GuidanceState, state: State, path: RouteLimits) -> bool:
    """Whether the walker steers to the goal and is within ``hold_distance_m`` of it (the
    last plan is held there: module docstring, replanning; and no reroute)."""
    target = gs.target
    assert target is not None
    return (
        gs.index == len(gs.route) - 1
        and math.dist((state.x, state.y), target[:2]) <= path.hold_distance_m
    )


def recover(
    gs: GuidanceState, t: float, state: State, path: RouteLimits, sigma: float = 0.0
) -> GuidanceState:
    """The route replanned from the pose when the walker is off it (module docstring), at
    most once per ``reroute_interval_s``; else ``gs``."""
    if not may_reroute(gs, t, path) or near_goal(gs, state, path):
        return gs
    return _rerouted_if_off(gs, t, state, path, sigma)


def may_reroute(gs: GuidanceState, t: float, path: RouteLimits) -> bool:
    """Whether a reroute is allowed at ``t`` (s): ``reroute`` on, and ``reroute_interval_s``
    since the last one."""
    # (``not <`` rather than ``>=``: a NaN time is not "too soon", as it never was)
    return path.reroute and not t - gs.last_reroute < path.reroute_interval_s


def _rerouted_if_off(
    gs: GuidanceState, t: float, state: State, path: RouteLimits, sigma: float
) -> GuidanceState:
    """:func:`recover` once it may reroute, not near the goal: the replanned route when the
    walker is off its route (and a route is found), else ``gs``."""
    if off_route(gs, state, path) is None:
        return gs
    pose = (state.x, state.y, state.theta)
    try:
        route = replanned(pose, gs.route[gs.index :], path.turning_radius, path.max_leg_m)
    except dubins.DubinsError:
        return gs
    return advance(gs.rerouted(route, pose, path.turning_radius, t), state, path, sigma)


def step(
    gs: GuidanceState,
    t: float,
    state: State,
    F: float,
    replan: bool,
    pl: Planner,
    path: RouteLimits,
    sigma: float = 0.0,
) -> tuple[GuidanceState, Command]:
    """One controller step at time ``t`` (s) with the measured ``state`` and force ``F`` (N);
    ``sigma`` is the pose estimate's 1 sigma (m: the stop criterion's ``arrival_sigma_m``)."""
    if not gs.route:
        return _out(gs, t, constant(pl, Reason.NO_GOAL), Mode.DAMP, False, pl)
    if not all(map(math.isfinite, state)):  # (State.is_finite, without numpy)
        return _out(gs, t, constant(pl, Reason.NON_FINITE_INPUT), Mode.DAMP, False, pl)
    flt, F_used = low_pass(gs.force, F, t, pl.force_tau)
    dist = gs.disturbance
    if pl.observer is not None and gs.last_K is not None:
        moving = (
            math.isfinite(F) and pl.F_min <= F and state.v >= pl.start_speed(F_used, dist.moment)
        )
        dist = dist.update(t, state.v, state.w, F, moving, gs.last_K, pl.params, pl.observer)
    # The filter and the estimate enter the state with the gains, in one copy (_out): nothing
    # below reads gs.force or gs.disturbance.
    gs = advance(gs, state, path, sigma)
    if gs.reached:
        d = constant(pl, Reason.GOAL_REACHED)
        return _out(gs, t, d, Mode.REACHED, False, pl, force=flt, disturbance=dist)
    rerouted = False
    holding = near_goal(gs, state, path)
    if replan and not holding and may_reroute(gs, t, path):  # (recover, checked once)
        before = gs.reroutes
        gs = _rerouted_if_off(gs, t, state, path, sigma)
        if gs.reroutes != before:  # (else gs is unchanged)
            rerouted = True
            if gs.reached:
                d = constant(pl, Reason.GOAL_REACHED)
                return _out(gs, t, d, Mode.REACHED, False, pl, force=flt, disturbance=dist)
            holding = near_goal(gs, state, path)
    target = gs.target
    assert target is not None
    if gs.plan is not None and (not replan or holding):
        held = _sample(gs, t, state, F_used, pl)
        if held is not None:
            mode = _mode(held)
            return _out(gs, t, held, mode, False, pl, rerouted, force=flt, disturbance=dist)
    offset, M = (dist.force, dist.moment) if pl.observer is not None else (0.0, 0.0)
    d = algorithm1(state, F_used, target, pl, offset, M, gs.plan)  # warm-started by the last plan
    mode = _mode(d)
    if pl.yaw_hold and d.reason in YAW_HOLD_REASONS and pl.F_min <= F_used:
        K = yaw_hold(pl.Kc, state, M, pl.params, pl.K_max)
        if pl.Kc != K:  # the user pushes and the walker turns (or is turned): hold its yaw
            d, mode = Decision(K[0], K[1], d.reason, d.plan), Mode.GUIDE
    planned = d.plan is not None
    if planned and d.reason is Reason.GUIDING:
        return _out(
            gs,
            t,
            d,
            mode,
            planned,
            pl,
            rerouted,
            force=flt,
            disturbance=dist,
            plan=d.plan,
            plan_time=t,
            replans=gs.replans + 1,
        )
    # Kc now (a stop, a pull, an infeasible plan, a yaw hold): no plan to hold
    return _out(gs, t, d, mode, planned, pl, rerouted, force=flt, disturbance=dist, plan=None)


YAW_HOLD_REASONS = frozenset({Reason.INFEASIBLE, Reason.WHEEL_SPEED, Reason.LOW_SPEED})
"""Algorithm 1's fallbacks under a push in which the yaw hold
(:mod:`walkerd.control.yaw_hold`) brakes instead of ``Kc``: mode GUIDE, the reason kept."""


def _sample(gs: GuidanceState, t: float, state: State, F: float, pl: Planner) -> Decision | None:
    """Gains of the held plan at ``t``, or ``None`` when Algorithm 1 must run instead."""
    plan = gs.plan
    assert plan is not None
    if not math.isfinite(F) or pl.F_min > F or state.v < pl.start_speed(plan.F, plan.M):
        return None  # Algorithm 1's own tests decide (Kc)
    K_r, K_l, p = plan.gains_at(t - gs.plan_time, pl)
    return checked(K_r, K_l, p, plan, pl, Reason.HOLDING)


def _mode(d: Decision) -> Mode:
    return Mode.GUIDE if d.reason in (Reason.GUIDING, Reason.HOLDING) else Mode.DAMP


def _out(
    gs: GuidanceState,
    t: float,
    d: Decision,
    mode: Mode,
    replanned_: bool,
    pl: Planner,
    rerouted: bool = False,
    **changes: Any,
) -> tuple[GuidanceState, Command]:
    """The command of decision ``d``: a guiding gain rate-limited from the last gains
    (:func:`~walkerd.control.shaping.rate_limited`); remembered for the next step, with the
    step's other ``changes`` to ``gs`` (one copy)."""
    K = (d.K_r, d.K_l)
    last_K, last_t = gs.last_K, gs.last_t
    if mode is Mode.GUIDE and last_K is not None and last_t is not None:
        K = rate_limited(K, last_K, elapsed(t, last_t), pl.K_rate)
    gs = evolve(gs, last_K=K, last_t=t, **changes)
    cmd = Command(K[0], K[1], mode, d.reason, gs.index, d.p, d.plan, replanned_, rerouted)
    return gs, cmd
