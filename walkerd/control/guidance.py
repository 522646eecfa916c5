"""Guidance through a route of waypoints: which target, when to replan, when to stop.

A pure step ``(GuidanceState, time, state, force) -> (GuidanceState, Command)`` around
:func:`~walkerd.control.algorithm1.algorithm1`. Its decisions, all documented here:

- **Waypoint switching.** The walker advances to the next waypoint once it is within
  ``switch_distance_m`` of the current one or has crossed the line through it perpendicular
  to its heading.
- **Stop criterion.** The goal (last waypoint) is reached when the walker crosses the goal
  line (through the goal, perpendicular to its heading; Table I reports the pose when
  ``y = 6`` for the S-shape, which is that line) or comes within ``goal_tolerance_m``. Then
  the gains are ``Kc`` for good (mode ``REACHED``) until a new route is given.
- **Replanning.** A plan is made on every call with ``replan=True`` (the caller's replan
  period), and sampled in between. Within ``hold_distance_m`` of the goal the last plan is
  sampled instead of replanned: the quintic to a target a few centimetres ahead is too stiff.
- **Kc** whenever Algorithm 1 says so (low force or speed, singular or infeasible cases).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import Protocol, cast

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

Pose = tuple[float, float, float]


class RouteLimits(Protocol):
    """The distances of waypoint switching and the stop criterion, m (the config's ``path``
    section is one)."""

    @property
    def switch_distance_m(self) -> float: ...
    @property
    def hold_distance_m(self) -> float: ...
    @property
    def goal_tolerance_m(self) -> float: ...


class Mode(enum.Enum):
    """What the gains do: guide (Algorithm 1), damp (Kc), or reached (Kc, stopped)."""

    GUIDE = "guide"
    DAMP = "damp"
    REACHED = "reached"


@dataclass(frozen=True)
class GuidanceState:
    """The route, the waypoint being steered to, and the plan held between replans."""

    route: tuple[Pose, ...] = ()
    index: int = 0
    plan: Plan | None = None
    plan_time: float = 0.0
    reached: bool = False
    replans: int = 0

    @classmethod
    def with_route(cls, route: tuple[Pose, ...]) -> GuidanceState:
        # Waypoints are poses (three numbers); the cast tells mypy so and checks nothing.
        return cls(route=cast(tuple[Pose, ...], tuple(tuple(map(float, p)) for p in route)))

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


def _ahead(pos: tuple[float, float], wp: Pose) -> float:
    """Signed distance (m) of ``pos`` past the line through ``wp`` normal to its heading."""
    return (pos[0] - wp[0]) * math.cos(wp[2]) + (pos[1] - wp[1]) * math.sin(wp[2])


def goal_reached(x: float, y: float, goal: Pose, tolerance: float) -> bool:
    """The stop criterion: past the goal line, or within ``tolerance`` (m) of the goal."""
    return _ahead((x, y), goal) >= 0.0 or math.dist((x, y), goal[:2]) <= tolerance


def advance(gs: GuidanceState, state: State, path: RouteLimits) -> GuidanceState:
    """Move past every waypoint already reached; mark the goal reached (stop criterion)."""
    idx, last = gs.index, len(gs.route) - 1
    pos = (state.x, state.y)
    while idx < last:
        wp = gs.route[idx]
        if math.dist(pos, wp[:2]) <= path.switch_distance_m or _ahead(pos, wp) >= 0.0:
            idx += 1
        else:
            break
    reached = gs.reached
    if not reached and idx == last:
        reached = goal_reached(state.x, state.y, gs.route[last], path.goal_tolerance_m)
    if idx != gs.index or reached != gs.reached:
        return replace(gs, index=idx, reached=reached, plan=None if idx != gs.index else gs.plan)
    return gs


def step(
    gs: GuidanceState,
    t: float,
    state: State,
    F: float,
    replan: bool,
    pl: Planner,
    path: RouteLimits,
) -> tuple[GuidanceState, Command]:
    """One controller step at time ``t`` (s) with the measured ``state`` and force ``F`` (N)."""
    if not gs.route:
        return gs, _command(constant(pl, Reason.NO_GOAL), Mode.DAMP, gs, False)
    if not state.is_finite():
        return gs, _command(constant(pl, Reason.NON_FINITE_INPUT), Mode.DAMP, gs, False)
    gs = advance(gs, state, path)
    if gs.reached:
        return gs, _command(constant(pl, Reason.GOAL_REACHED), Mode.REACHED, gs, False)
    target = gs.target
    assert target is not None
    near_goal = (
        gs.index == len(gs.route) - 1
        and math.dist((state.x, state.y), target[:2]) <= path.hold_distance_m
    )
    if gs.plan is not None and (not replan or near_goal):
        held = _sample(gs, t, state, F, pl)
        if held is not None:
            return gs, _command(held, _mode(held), gs, False)
    d = algorithm1(state, F, target, pl)
    if d.plan is not None and d.reason is Reason.GUIDING:
        gs = replace(gs, plan=d.plan, plan_time=t, replans=gs.replans + 1)
    else:  # Kc now (a stop, a pull, an infeasible plan): no plan to hold
        gs = replace(gs, plan=None)
    return gs, _command(d, _mode(d), gs, d.plan is not None)


def _sample(gs: GuidanceState, t: float, state: State, F: float, pl: Planner) -> Decision | None:
    """Gains of the held plan at ``t``, or ``None`` when Algorithm 1 must run instead."""
    plan = gs.plan
    assert plan is not None
    if not math.isfinite(F) or pl.F_min > F or state.v < pl.v_min:
        return None  # Algorithm 1's own tests decide (Kc)
    ev = plan.sample(t - gs.plan_time, pl.params)
    return checked(float(ev.K_r), float(ev.K_l), float(ev.p), plan, pl, Reason.HOLDING)


def _mode(d: Decision) -> Mode:
    return Mode.GUIDE if d.reason in (Reason.GUIDING, Reason.HOLDING) else Mode.DAMP


def _command(d: Decision, mode: Mode, gs: GuidanceState, replanned: bool) -> Command:
    return Command(d.K_r, d.K_l, mode, d.reason, gs.index, d.p, d.plan, replanned)
