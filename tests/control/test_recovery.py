"""Honest arrival and route recovery in the guidance (walkerd.control.guidance): the goal gate
along the goal line, the uncertain arrival, the recovery (a target behind, off the leg, off
its heading: rerouted at most once per ``reroute_interval_s``; without ``reroute`` Algorithm
1's DEGENERATE_PATH), the yaw-hold branch, the rate limit on the guiding gains, and closed
loops with eq. (9) integrated here (RK4) in which the walker starts off its route, or is
turned off it by a push, and recovers."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from testkit import assert_safe_gains

from walkerd.config import PathConfig
from walkerd.control import dubins
from walkerd.control.algorithm1 import Planner, Reason, algorithm1
from walkerd.control.guidance import (
    GuidanceState,
    Mode,
    advance,
    goal_reached,
    lateral,
    off_route,
    recover,
    step,
)
from walkerd.control.model import State, derivative
from walkerd.control.route import RouteLine, ahead
from walkerd.control.yaw_hold import yaw_hold

PATH = PathConfig()  # gate 0.25 m, tolerance 0.05 m, arrival sigma 0.12 m, reroute every 2 s
NO_REROUTE = dataclasses.replace(PATH, reroute=False)
GOAL = (6.0, 0.0, 0.0)
ORIGIN = (0.0, 0.0, 0.0)


def straight(goal: tuple[float, float, float] = GOAL) -> GuidanceState:
    """The route from the origin to ``goal`` with its line (as the daemon makes it)."""
    route = dubins.waypoints(ORIGIN, goal, PATH.turning_radius, PATH.max_leg_m)
    return GuidanceState.with_route(route, ORIGIN, PATH.turning_radius)


def at_goal_leg(gs: GuidanceState) -> GuidanceState:
    return dataclasses.replace(gs, index=len(gs.route) - 1)


# -- the goal gate ----------------------------------------------------------------------------


@given(
    st.floats(-math.pi, math.pi),
    st.floats(-1.0, 1.0),  # along the goal heading, m (>= 0: past the goal line)
    st.floats(-1.0, 1.0),  # along the goal line, m (+: left of the heading)
)
def test_goal_reached_is_past_the_line_within_the_gate(th: float, a: float, l: float) -> None:
    goal = (3.0, 4.0, th)
    x = goal[0] + a * math.cos(th) - l * math.sin(th)
    y = goal[1] + a * math.sin(th) + l * math.cos(th)
    assert lateral(x, y, goal) == pytest.approx(l, abs=1e-12)
    d = math.hypot(a, l)
    expect = (a >= 0.0 and d <= PATH.goal_gate_m) or d <= 0.05
    if min(abs(a), abs(d - PATH.goal_gate_m), abs(d - 0.05)) > 1e-9:
        assert goal_reached(x, y, goal, 0.05, PATH.goal_gate_m) is expect


def test_crossing_the_goal_line_outside_the_gate_reroutes_to_the_goal(planner: Planner) -> None:
    """0.3 m to the side of the goal, just past its line: not an arrival (the gate is
    0.25 m). The goal is now behind the walker: on the replan the route is replanned from the
    pose, ending at the goal itself."""
    gs = at_goal_leg(straight())
    s = State(6.01, 0.3, 0.0, 0.25, 0.0)
    assert abs(lateral(s.x, s.y, GOAL)) == pytest.approx(0.3)
    gs, cmd = step(gs, 10.0, s, 10.0, True, planner, PATH)
    assert cmd.mode is not Mode.REACHED and not gs.reached
    assert cmd.rerouted and gs.reroutes == 1 and gs.last_reroute == 10.0
    assert gs.route[-1] == GOAL and gs.index == 0
    assert ahead(s.x, s.y, s.theta, gs.route[0]) > 0.0  # the new target lies ahead
    # The new line starts at the pose: the walker is on it.
    assert gs.line is not None and gs.line.errors(0, s.x, s.y, s.theta)[0] < 1e-9
    # Its route turns the walker round (a goal behind: at least pi of turning).
    pts = [(s.x, s.y, s.theta), *gs.route]
    turned = sum(
        abs(math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2])))
        for a, b in itertools.pairwise(pts)
    )
    assert turned >= math.pi - 1e-9


@pytest.mark.parametrize("y", [0.2, -0.24, 0.0])
def test_crossing_within_the_gate_is_reached(planner: Planner, y: float) -> None:
    gs = at_goal_leg(straight())
    gs, cmd = step(gs, 10.0, State(6.01, y, 0.0, 0.25, 0.0), 10.0, True, planner, PATH)
    assert cmd.mode is Mode.REACHED and cmd.reason is Reason.GOAL_REACHED
    assert (cmd.K_r, cmd.K_l) == planner.Kc and not cmd.rerouted


@pytest.mark.parametrize(
    ("sigma", "uncertain"),
    [(0.0, False), (0.05, False), (0.12, False), (0.2, True), (math.nan, True)],
)
def test_arrival_with_an_uncertain_pose_is_marked(
    planner: Planner, sigma: float, uncertain: bool
) -> None:
    """The stop is made (Kc, REACHED) either way; with the pose's 1 sigma above
    ``arrival_sigma_m`` (or unknown) it is marked ``arrived_uncertain``, and stays so."""
    gs = at_goal_leg(straight())
    s = State(6.01, 0.1, 0.0, 0.25, 0.0)
    gs, cmd = step(gs, 10.0, s, 10.0, True, planner, PATH, sigma)
    assert cmd.mode is Mode.REACHED and gs.reached
    assert gs.arrived_uncertain is uncertain
    gs, cmd = step(gs, 10.25, s, 10.0, True, planner, PATH, 0.0)
    assert cmd.mode is Mode.REACHED and gs.arrived_uncertain is uncertain


def test_sigma_before_the_arrival_does_not_matter(planner: Planner) -> None:
    gs = straight()
    gs, _ = step(gs, 0.0, State(1.0, 0.0, 0.0, 0.25, 0.0), 10.0, True, planner, PATH, 5.0)
    assert not gs.arrived_uncertain


# -- recovery ---------------------------------------------------------------------------------


def test_off_route_reasons() -> None:
    gs = straight()
    on = State(2.0, 0.1, 0.05, 0.25, 0.0)
    assert off_route(gs, on, PATH) is None
    assert off_route(gs, State(2.0, 0.7, 0.0, 0.25, 0.0), PATH) == "cross_track"
    assert off_route(gs, State(2.0, -0.7, 0.0, 0.25, 0.0), PATH) == "cross_track"
    assert off_route(gs, State(2.0, 0.1, 1.3, 0.25, 0.0), PATH) == "heading"
    assert off_route(gs, State(2.0, 0.1, -1.3, 0.25, 0.0), PATH) == "heading"
    assert off_route(gs, State(2.0, 0.1, 2.5, 0.25, 0.0), PATH) == "behind"  # turned round
    # Without its line only a target behind is seen.
    bare = GuidanceState.with_route(gs.route)
    assert off_route(bare, State(2.0, 0.7, 0.0, 0.25, 0.0), PATH) is None
    assert off_route(bare, State(1.0, 0.1, 1.3, 0.25, 0.0), PATH) is None
    assert off_route(bare, State(2.0, 0.1, 2.5, 0.25, 0.0), PATH) == "behind"


@pytest.mark.parametrize(
    "s",
    [
        State(2.0, 0.7, 0.0, 0.25, 0.0),  # off the leg
        State(2.0, 0.1, 1.3, 0.25, 0.0),  # off its heading
    ],
)
def test_off_the_leg_or_its_heading_reroutes_from_the_pose(planner: Planner, s: State) -> None:
    gs, cmd = step(straight(), 3.0, s, 10.0, True, planner, PATH)
    assert cmd.rerouted and gs.reroutes == 1
    assert gs.route[-1] == GOAL
    assert gs.line is not None
    assert off_route(gs, s, PATH) is None  # on the new route


def test_a_target_behind_reroutes_at_most_once_per_interval(planner: Planner) -> None:
    """The walker faces away from its target: rerouted at t = 0. Turned round again within
    ``reroute_interval_s`` (2 s), the new target is behind: no reroute (Algorithm 1: the
    target behind, Kc); at the interval, rerouted again."""
    gs = GuidanceState.with_route(((-3.0, 0.0, math.pi),), ORIGIN, PATH.turning_radius)
    fwd = State(0.0, 0.0, 0.0, 0.25, 0.0)
    gs, cmd = step(gs, 0.0, fwd, 10.0, True, planner, PATH)
    assert cmd.rerouted and gs.reroutes == 1 and gs.route[-1] == (-3.0, 0.0, math.pi)
    back = State(0.0, 0.0, math.pi, 0.25, 0.0)
    assert off_route(gs, back, PATH) == "behind"
    for t in (0.25, 1.0, 1.99):
        gs, cmd = step(gs, t, back, 10.0, True, planner, PATH)
        assert not cmd.rerouted and gs.reroutes == 1
        assert cmd.reason is Reason.DEGENERATE_PATH and (cmd.K_r, cmd.K_l) == planner.Kc
    gs, cmd = step(gs, 2.0, back, 10.0, True, planner, PATH)
    assert cmd.rerouted and gs.reroutes == 2 and gs.last_reroute == 2.0


def test_without_reroute_a_target_behind_is_kc(planner: Planner) -> None:
    """``reroute: false``: the paper's walker. A target behind gives Algorithm 1's
    DEGENERATE_PATH (Kc); the route is kept, nothing is counted; past the goal line outside
    the gate, the walker is never stopped there either."""
    gs = straight()
    s = State(2.0, 0.0, math.pi, 0.25, 0.0)
    route = gs.route
    for k in range(12):
        gs, cmd = step(gs, 0.25 * k, s, 10.0, True, planner, NO_REROUTE)
        assert cmd.reason is Reason.DEGENERATE_PATH and (cmd.K_r, cmd.K_l) == planner.Kc
        assert not cmd.rerouted
    assert gs.reroutes == 0 and gs.route == route
    assert gs.target is not None
    assert algorithm1(s, 10.0, gs.target, planner).reason is Reason.DEGENERATE_PATH
    gs, cmd = step(at_goal_leg(straight()), 0.0, State(6.01, 0.3, 0.0, 0.25, 0.0), 10.0, True,
                   planner, NO_REROUTE)  # fmt: skip
    assert cmd.reason is Reason.DEGENERATE_PATH and not gs.reached and gs.reroutes == 0


def test_no_reroute_between_replans_or_near_the_goal(planner: Planner) -> None:
    off = State(2.0, 0.7, 0.0, 0.25, 0.0)
    gs, cmd = step(straight(), 3.0, off, 10.0, False, planner, PATH)
    assert not cmd.rerouted and gs.reroutes == 0
    # Within hold_distance_m of the goal (and before its line): the last plan is sampled.
    near = State(5.85, 0.15, 1.3, 0.25, 0.0)
    gs = at_goal_leg(straight())
    assert off_route(gs, near, PATH) is not None
    assert recover(gs, 3.0, near, PATH) is gs


# -- the yaw hold branch ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("s", "reason"),
    [
        (State(0.0, 0.0, 0.0, 0.1, -0.35), Reason.WHEEL_SPEED),  # the left wheel backwards
        (State(0.0, 0.0, 0.0, 0.02, 0.2), Reason.LOW_SPEED),  # below v_min, turning
    ],
)
def test_no_plan_under_a_push_while_turning_holds_the_yaw(
    planner: Planner, s: State, reason: Reason
) -> None:
    """Algorithm 1 has no plan but the user pushes and the walker turns: mode GUIDE with
    Algorithm 1's reason; the wheel on the outside of the turn's correction is braked more
    than Kc, the other at Kc, so that the brakes' moment opposes the turn."""
    pl = dataclasses.replace(planner, observer=None)  # no moment estimate: M = 0
    gs = GuidanceState.with_route(((6.0, 0.0, 0.0),), ORIGIN, PATH.turning_radius)
    assert algorithm1(s, 10.0, (6.0, 0.0, 0.0), pl).reason is reason
    gs, cmd = step(gs, 0.0, s, 10.0, True, pl, PATH)
    assert cmd.mode is Mode.GUIDE and cmd.reason is reason
    assert (cmd.K_r, cmd.K_l) == yaw_hold(pl.Kc, s, 0.0, pl.params, pl.K_max)
    assert min(cmd.K_r, cmd.K_l) == min(pl.Kc) and max(cmd.K_r, cmd.K_l) > max(pl.Kc)
    b, r = pl.params.b, pl.params.r
    T_r = cmd.K_r * (s.v + b * s.w) / r / r
    T_l = cmd.K_l * (s.v - b * s.w) / r / r
    assert b * (T_l - T_r) * s.w < 0.0  # against the turn
    assert_safe_gains(cmd.K_r, cmd.K_l, pl.K_max, pl.Kc, kc=False)
    # Off: Kc, damping.
    off = dataclasses.replace(pl, yaw_hold=False)
    _, cmd = step(GuidanceState.with_route(gs.route), 0.0, s, 10.0, True, off, PATH)
    assert cmd.mode is Mode.DAMP and (cmd.K_r, cmd.K_l) == pl.Kc
    # Not pushed: Kc, damping.
    _, cmd = step(GuidanceState.with_route(gs.route), 0.0, s, 0.0, True, pl, PATH)
    assert cmd.mode is Mode.DAMP and cmd.reason is Reason.LOW_FORCE


def test_yaw_hold_starts_from_the_kc_in_force(planner: Planner) -> None:
    pl = dataclasses.replace(planner, observer=None)
    gs = GuidanceState.with_route(((6.0, 0.0, 0.0),), ORIGIN, PATH.turning_radius)
    gs, cmd = step(gs, 0.0, State(0.0, 0.0, 0.0, 0.0, 0.0), 10.0, True, pl, PATH)
    assert (cmd.K_r, cmd.K_l) == pl.Kc and cmd.mode is Mode.DAMP
    gs, cmd = step(gs, 0.01, State(0.0, 0.0, 0.0, 0.1, -0.35), 10.0, True, pl, PATH)
    assert pl.K_rate is not None
    assert cmd.K_l == pytest.approx(pl.Kc[1] + pl.K_rate * 0.01, abs=1e-12)
    assert cmd.K_r == pl.Kc[0]


def test_yaw_hold_branch_gains_are_safe_for_any_finite_state(planner: Planner) -> None:
    s = State(0.0, 0.0, 0.0, 5e307, 1.5e308)  # v - b |w| < 0: WHEEL_SPEED, then the hold
    gs = GuidanceState.with_route(((6.0, 0.0, 0.0),), ORIGIN, PATH.turning_radius)
    _, cmd = step(gs, 0.0, s, 10.0, True, planner, PATH)
    assert_safe_gains(cmd.K_r, cmd.K_l, planner.K_max, planner.Kc, kc=cmd.mode is not Mode.GUIDE)


# -- the rate limit ---------------------------------------------------------------------------


def rate_limit_setup(planner: Planner) -> tuple[Planner, State, tuple[float, float]]:
    """A strong push at a slow walk (large guiding gains, far from Kc); no observer (the
    same state every step would be a disturbance to it), the force filter off."""
    pl = dataclasses.replace(planner, observer=None, force_tau=0.0)
    s = State(0.0, 0.0, 0.0, 0.1, 0.0)
    free = algorithm1(s, 40.0, (6.0, 0.0, 0.0), pl)
    assert free.reason is Reason.GUIDING and free.K_r - pl.Kc[0] > 0.3
    return pl, s, (free.K_r, free.K_l)


def test_guiding_gains_ramp_from_kc_at_the_rate(planner: Planner) -> None:
    """From Kc (the walker standing) the guiding gain climbs by ``K_rate`` per second to
    Algorithm 1's gain (a ramp: ``Kc + K_rate t``); a pull then gives Kc at once."""
    pl, s, free = rate_limit_setup(planner)
    assert pl.K_rate is not None
    gs = GuidanceState.with_route(((6.0, 0.0, 0.0),), ORIGIN, PATH.turning_radius)
    gs, cmd = step(gs, 0.0, State(0.0, 0.0, 0.0, 0.0, 0.0), 40.0, True, pl, PATH)
    assert (cmd.K_r, cmd.K_l) == pl.Kc
    for k in range(1, 40):
        gs, cmd = step(gs, 0.01 * k, s, 40.0, True, pl, PATH)
        assert cmd.mode is Mode.GUIDE
        expect = min(pl.Kc[0] + pl.K_rate * 0.01 * k, free[0])
        assert cmd.K_r == pytest.approx(expect, abs=1e-9)
        assert cmd.K_l == pytest.approx(min(pl.Kc[1] + pl.K_rate * 0.01 * k, free[1]), abs=1e-9)
    assert (cmd.K_r, cmd.K_l) == pytest.approx(free, abs=1e-12)
    gs, cmd = step(gs, 0.40, s, -5.0, True, pl, PATH)
    assert cmd.reason is Reason.LOW_FORCE and (cmd.K_r, cmd.K_l) == pl.Kc  # not delayed
    # Without a rate: Algorithm 1's gains at once.
    free_pl = dataclasses.replace(pl, K_rate=None)
    g = GuidanceState.with_route(((6.0, 0.0, 0.0),), ORIGIN, PATH.turning_radius)
    g, cmd = step(g, 0.0, State(0.0, 0.0, 0.0, 0.0, 0.0), 40.0, True, free_pl, PATH)
    g, cmd = step(g, 0.01, s, 40.0, True, free_pl, PATH)
    assert (cmd.K_r, cmd.K_l) == free


def test_after_a_kc_tick_for_a_bad_input_guidance_ramps_from_kc(planner: Planner) -> None:
    pl, s, free = rate_limit_setup(planner)
    assert pl.K_rate is not None
    gs = GuidanceState.with_route(((6.0, 0.0, 0.0),), ORIGIN, PATH.turning_radius)
    gs, _ = step(gs, 0.0, State(0.0, 0.0, 0.0, 0.0, 0.0), 40.0, True, pl, PATH)
    for k in range(1, 40):
        gs, cmd = step(gs, 0.01 * k, s, 40.0, True, pl, PATH)
    assert (cmd.K_r, cmd.K_l) == pytest.approx(free)
    gs, cmd = step(gs, 0.40, State(0.0, 0.0, math.nan, 0.1, 0.0), 40.0, True, pl, PATH)
    assert cmd.reason is Reason.NON_FINITE_INPUT and (cmd.K_r, cmd.K_l) == pl.Kc
    gs, cmd = step(gs, 0.41, s, 40.0, True, pl, PATH)
    assert cmd.K_r <= pl.Kc[0] + pl.K_rate * 0.01 + 1e-9


# -- closed loops -----------------------------------------------------------------------------

Push = Callable[[float], tuple[float, float]]  # t -> (extra force N, extra yaw moment N m)


def plant_step(
    s: tuple[float, ...],
    K: tuple[float, float],
    F: float,
    d: tuple[float, float],
    h: float,
    pl: Planner,
) -> tuple[float, ...]:
    """One RK4 step of eq. (9) (brake law (7), saturated at the config's torque limit) with
    a force and a yaw moment besides."""

    def f(z: tuple[float, ...]) -> tuple[float, ...]:
        dx, dy, dth, dv, dw = derivative(z[2], z[3], z[4], K[0], K[1], F, pl.params, 12.0)
        return dx, dy, dth, dv + d[0] / pl.params.m, dw + d[1] / pl.params.I

    k1 = f(s)
    k2 = f(tuple(a + 0.5 * h * b for a, b in zip(s, k1, strict=True)))
    k3 = f(tuple(a + 0.5 * h * b for a, b in zip(s, k2, strict=True)))
    k4 = f(tuple(a + h * b for a, b in zip(s, k3, strict=True)))
    return tuple(
        a + h / 6 * (b + 2 * c + 2 * e + g) for a, b, c, e, g in zip(s, k1, k2, k3, k4, strict=True)
    )


def closed_loop(
    pl: Planner,
    route_start: tuple[float, float, float],
    goal: tuple[float, float, float],
    walker: tuple[float, float, float],
    seconds: float,
    push: Push = lambda t: (0.0, 0.0),
    F: float = 10.0,
) -> tuple[GuidanceState, list[tuple[float, str | None]], float, tuple[float, ...]]:
    """Walk (controller every 50 ms, replans every 0.25 s, the plant by RK4 at 10 ms) until
    REACHED or ``seconds``: the guidance state, each reroute's time and why (off_route just
    before it), the time of arrival (nan: none), the plant's final state."""
    route = dubins.waypoints(route_start, goal, PATH.turning_radius, PATH.max_leg_m)
    gs = GuidanceState.with_route(route, route_start, PATH.turning_radius)
    s: tuple[float, ...] = (*walker, 0.25, 0.0)
    reroutes: list[tuple[float, str | None]] = []
    for k in range(round(seconds / 0.05)):
        t = k * 0.05
        why = off_route(gs, State(*s), PATH) if not gs.reached else None
        gs, cmd = step(gs, t, State(*s), F, k % 5 == 0, pl, PATH)
        assert_safe_gains(cmd.K_r, cmd.K_l, pl.K_max, pl.Kc, kc=cmd.mode is not Mode.GUIDE)
        if cmd.rerouted:
            reroutes.append((t, why))
        if cmd.mode is Mode.REACHED:
            return gs, reroutes, t, s
        for _ in range(5):
            s = plant_step(s, (cmd.K_r, cmd.K_l), F, push(t), 0.01, pl)
    return gs, reroutes, math.nan, s


def assert_reroutes_counted(gs: GuidanceState, reroutes: list) -> None:
    assert gs.reroutes == len(reroutes)
    times = [t for t, _ in reroutes]
    assert all(b - a >= PATH.reroute_interval_s for a, b in itertools.pairwise(times))


@pytest.mark.slow
@pytest.mark.parametrize("moment", [0.0, 1.5])
def test_closed_loop_walker_started_aside_reroutes_and_arrives(
    planner: Planner, moment: float
) -> None:
    """The route is planned from the origin but the walker stands 1 m to its left (a pose
    fix moved it): off the leg (cross-track 1 m > 0.6 m), it is rerouted on the first replan,
    follows the new route (no second reroute) and arrives within the gate. With a steady yaw
    moment besides (an off-centre push, 1.5 N m) too, the observer having learnt it."""
    goal = (8.0, 0.0, 0.0)
    push: Push = lambda t: (0.0, moment)  # noqa: E731
    gs, reroutes, t, s = closed_loop(planner, ORIGIN, goal, (0.0, 1.0, 0.0), 90.0, push)
    assert reroutes == [(0.0, "cross_track")]
    assert_reroutes_counted(gs, reroutes)
    assert math.isfinite(t), s
    assert gs.reached and not gs.arrived_uncertain and gs.route[-1] == goal
    assert abs(lateral(s[0], s[1], goal)) <= PATH.goal_gate_m
    assert -0.05 <= s[0] - goal[0] <= 0.1  # at the goal line (one 50 ms step past, at most)
    assert gs.disturbance.moment == pytest.approx(moment, abs=0.05)


@pytest.mark.slow
def test_closed_loop_walker_turned_off_its_route_recovers(planner: Planner) -> None:
    """A hard yaw push (10 N m for 3 s: a user leaning on one handle) turns the walker round
    and rolls it back; it leaves its route (more than ``max_cross_track_m`` or
    ``max_heading_error_rad`` off), is rerouted (at most once per interval, each counted),
    and arrives at the goal within the gate."""
    goal = (12.0, 0.0, 0.0)
    shove: Push = lambda t: (0.0, 10.0 if 3.0 <= t < 6.0 else 0.0)  # noqa: E731
    original = RouteLine.through(
        ORIGIN, dubins.waypoints(ORIGIN, goal, PATH.turning_radius, 5.0), PATH.turning_radius
    )
    gs, reroutes, t, s = closed_loop(planner, ORIGIN, goal, ORIGIN, 150.0, shove)
    assert reroutes, "never rerouted"
    assert all(why is not None for _, why in reroutes)  # each one while off the route
    assert reroutes[0][0] > 3.0
    assert_reroutes_counted(gs, reroutes)
    assert math.isfinite(t), s
    assert gs.reached and gs.route[-1] == goal
    assert abs(lateral(s[0], s[1], goal)) <= PATH.goal_gate_m
    assert original.deviation(np.array([s[0]]), np.array([s[1]]))[0] < PATH.goal_gate_m + 0.05


@given(
    st.floats(0.0, 7.0),  # x, m
    st.floats(-1.5, 1.5),  # y, m
    st.floats(-math.pi, math.pi),  # heading, rad
    st.sampled_from([-math.inf, 0.0, 1.5, 2.5]),  # the last reroute, s
    st.integers(0, 1),  # 1: steering to the goal (the hold near it)
)
def test_a_replan_reroutes_exactly_when_recover_does(
    planner: Planner, x: float, y: float, th: float, last: float, goal_leg: int
) -> None:
    """The step checks the interval and the goal's hold distance once, itself: it reroutes
    (and to the same route) exactly when :func:`recover` of the advanced state does."""
    gs = straight()
    if goal_leg:
        gs = at_goal_leg(gs)
    gs = dataclasses.replace(gs, last_reroute=last)
    s = State(x, y, th, 0.25, 0.0)
    t = 3.0
    advanced = advance(gs, s, PATH)
    new, cmd = step(gs, t, s, 10.0, True, planner, PATH)
    if advanced.reached:
        assert cmd.mode is Mode.REACHED and not cmd.rerouted
        return
    want = recover(advanced, t, s, PATH)
    # (a reroute that arrives is reported as the arrival, as it always was)
    assert cmd.rerouted == (want.reroutes != advanced.reroutes and not want.reached)
    assert (new.route, new.index, new.reroutes, new.last_reroute, new.reached) == (
        want.route,
        want.index,
        want.reroutes,
        want.last_reroute,
        want.reached,
    )
