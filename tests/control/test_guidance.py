"""Waypoint switching, the stop criterion and plan holding (walkerd.control.guidance)."""

from __future__ import annotations

import dataclasses
import math

from walkerd.config import PathConfig
from walkerd.control.algorithm1 import Planner, Reason
from walkerd.control.guidance import GuidanceState, Mode, advance, step
from walkerd.control.model import State
from walkerd.control.shaping import low_pass

PATH = PathConfig()
ROUTE = ((0.0, 2.0, math.pi / 2), (2.0, 4.0, 0.0), (5.0, 4.0, 0.0))


def test_advances_past_waypoint_line_and_within_switch_distance() -> None:
    gs = GuidanceState.with_route(ROUTE)
    assert advance(gs, State(0.0, 1.0, math.pi / 2, 0.2, 0.0), PATH).index == 0
    # Within switch_distance_m of the first waypoint.
    assert advance(gs, State(0.1, 1.8, math.pi / 2, 0.2, 0.0), PATH).index == 1
    # Past the first waypoint's line (y >= 2) though far to the side of it.
    assert advance(gs, State(1.0, 2.01, math.pi / 2, 0.2, 0.0), PATH).index == 1


def test_goal_line_crossing_is_the_stop_criterion() -> None:
    gs = GuidanceState.with_route(ROUTE)
    gs = advance(gs, State(4.0, 4.0, 0.0, 0.2, 0.0), PATH)
    assert gs.index == 2 and not gs.reached
    # Across the line within the gate (path.goal_gate_m, 0.25 m) of the goal along it: reached.
    assert advance(gs, State(5.0001, 4.2, 0.0, 0.2, 0.0), PATH).reached
    assert advance(gs, State(5.0001, 3.76, 0.0, 0.2, 0.0), PATH).reached
    # Across it outside the gate: not an arrival (issue 10: reached 8.7 m from the goal).
    assert not advance(gs, State(5.0001, 4.3, 0.0, 0.2, 0.0), PATH).reached
    assert not advance(gs, State(5.5, -4.7, 0.0, 0.2, 0.0), PATH).reached
    # Within the tolerance, from either side of the line: reached.
    assert advance(gs, State(4.97, 4.02, 0.0, 0.2, 0.0), PATH).reached


def test_reached_is_kc_and_latched(planner: Planner) -> None:
    gs = GuidanceState.with_route(ROUTE)
    gs, cmd = step(gs, 0.0, State(5.2, 4.0, 0.0, 0.25, 0.0), 10.0, True, planner, PATH)
    assert cmd.mode is Mode.REACHED and cmd.reason is Reason.GOAL_REACHED
    assert (cmd.K_r, cmd.K_l) == planner.Kc
    # Even when pushed back before the line, it stays reached until a new route is given.
    gs, cmd = step(gs, 0.25, State(4.0, 4.0, 0.0, 0.25, 0.0), 10.0, True, planner, PATH)
    assert cmd.mode is Mode.REACHED


def test_no_route_is_kc(planner: Planner) -> None:
    _, cmd = step(GuidanceState(), 0.0, State(0, 0, 0, 0.2, 0), 10.0, True, planner, PATH)
    assert cmd.reason is Reason.NO_GOAL and (cmd.K_r, cmd.K_l) == planner.Kc


def test_held_plan_is_sampled_between_replans(planner: Planner) -> None:
    gs = GuidanceState.with_route(ROUTE)
    s0 = State(0.0, 0.0, math.pi / 2, 0.2, 0.0)
    gs, c0 = step(gs, 0.0, s0, 10.0, True, planner, PATH)
    assert c0.replanned and c0.mode is Mode.GUIDE and gs.plan is not None
    gs1, c1 = step(gs, 0.1, s0, 10.0, False, planner, PATH)
    assert not c1.replanned and c1.reason is Reason.HOLDING and gs1.plan is gs.plan
    ev = gs.plan.sample(0.1, planner.params)
    assert (c1.K_r, c1.K_l) == (
        min(float(ev.K_r), planner.K_max),
        min(float(ev.K_l), planner.K_max),
    )
    # A pull between replans, without the force filter: Kc at once, the held plan dropped.
    raw = dataclasses.replace(planner, force_tau=0.0)
    gs2, c2 = step(gs, 0.1, s0, -3.0, False, raw, PATH)
    assert c2.reason is Reason.LOW_FORCE and gs2.plan is None
    # With it (tau = force_filter_s), once the filtered push is below F_min: from 10 N to a
    # -3 N pull, 10 - 13 (1 - exp(-t / tau)) < F_min at t > tau ln(13 / (3 + F_min)).
    tau = planner.force_tau
    t_kc = tau * math.log(13.0 / (3.0 + planner.F_min))
    g, c = step(gs, 0.9 * t_kc, s0, -3.0, False, planner, PATH)
    assert c.reason is Reason.HOLDING
    g, c = step(gs, 1.01 * t_kc, s0, -3.0, False, planner, PATH)
    assert c.reason is Reason.LOW_FORCE and g.plan is None


def test_a_step_state_is_its_parts_composed(planner: Planner) -> None:
    """The state a step returns (one copy, made with the command) holds the force filter
    and the disturbance estimate of :func:`low_pass` and :meth:`Disturbance.update`, and
    the gains commanded, on the guiding path and on the goal-reached one alike."""
    assert planner.observer is not None and planner.force_tau > 0.0
    gs = dataclasses.replace(GuidanceState.with_route(ROUTE), last_K=planner.Kc, last_t=0.0)
    walk = [State(0.0, 0.1 * k, math.pi / 2, 0.3, 0.01 * k) for k in range(1, 8)]
    walk.append(State(5.1, 4.0, 0.0, 0.3, 0.0))  # past the goal line: reached
    for k, s in enumerate(walk, start=1):
        t, F = 0.25 * k, 10.0 + k
        flt, F_used = low_pass(gs.force, F, t, planner.force_tau)
        moving = planner.F_min <= F and s.v >= planner.start_speed(F_used, gs.disturbance.moment)
        assert gs.last_K is not None
        dist = gs.disturbance.update(
            t, s.v, s.w, F, moving, gs.last_K, planner.params, planner.observer
        )
        new, cmd = step(gs, t, s, F, True, planner, PATH)
        assert (new.force, new.disturbance) == (flt, dist)
        assert (new.last_K, new.last_t) == ((cmd.K_r, cmd.K_l), t)
        if cmd.mode is not Mode.REACHED:  # a plan kept only from a guiding replan
            assert new.plan is (cmd.plan if cmd.reason is Reason.GUIDING else None)
            assert new.replans == gs.replans + (cmd.reason is Reason.GUIDING)
        gs = new
    assert cmd.mode is Mode.REACHED and gs.disturbance.windows > 0
