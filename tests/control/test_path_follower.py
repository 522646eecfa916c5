"""The hybrid bang-bang path follower (walkerd.control.path_follower): passive bounded gains,
the switching law's hysteresis, the path's error coordinates, the brake's turning radius and
the shared stop criterion."""

from __future__ import annotations

import math
from dataclasses import replace

from hypothesis import given
from hypothesis import strategies as st

from walkerd.config import PathConfig
from walkerd.control import path_follower as pf
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Mode
from walkerd.control.model import State, WalkerParams, derivative
from walkerd.control.route import RouteLine, past_line

PATH = PathConfig()
B = 0.34  # Section V's half track, m
KC = 0.08
PARAMS = pf.FollowerParams(
    Kc=(KC, KC),
    K_brake=(pf.brake_gain(KC, 1.0, B), pf.brake_gain(KC, 1.0, B)),
    K_max=5.0,
    F_min=0.1,
    v_min=0.03,
    v_bar=0.3,
)
STRAIGHT = ((0.0, 5.0, math.pi / 2),)  # from (0, 0, pi/2): the line x = 0 up to y = 5
START = (0.0, 0.0, math.pi / 2)


def _state(route: tuple[tuple[float, float, float], ...] = STRAIGHT) -> pf.FollowerState:
    return pf.FollowerState.with_route(route, START, PATH.turning_radius)


# -- passivity and bounds ------------------------------------------------------------------

anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
plausible = st.floats(-1e3, 1e3)


@st.composite
def follower_params(draw: st.DrawFn) -> pf.FollowerParams:
    """Any valid parameters: Kc in (0, K_max], a turning radius above b, any speed factor."""
    K_max = draw(st.floats(0.05, 100.0))
    kc = draw(st.floats(1e-3, 1.0)) * K_max
    radius = B + draw(st.floats(1e-3, 50.0))
    kb = min(pf.brake_gain(kc, radius, B), K_max)
    return pf.FollowerParams(
        Kc=(kc, kc),
        K_brake=(kb, kb),
        K_max=K_max,
        F_min=draw(st.floats(0.0, 100.0)),
        v_min=draw(st.floats(1e-3, 1.0)),
        v_bar=draw(st.floats(0.01, 2.0)),
        lead_s=draw(st.floats(0.0, 10.0)),
        speed_gain_factor=draw(st.floats(1.0, 100.0)),
    )


@given(
    p=follower_params(),
    steps=st.lists(
        st.tuples(
            st.one_of(plausible, anything),  # x
            st.one_of(plausible, anything),  # y
            st.one_of(st.floats(-10, 10), anything),  # theta
            st.one_of(st.floats(-2, 2), anything),  # v
            st.one_of(st.floats(-3, 3), anything),  # w
            st.one_of(st.floats(-200, 200), anything),  # F
            st.one_of(st.floats(0, 1e4), anything),  # t
        ),
        min_size=1,
        max_size=12,
    ),
)
def test_gains_are_passive_finite_and_bounded(
    p: pf.FollowerParams, steps: list[tuple[float, ...]]
) -> None:
    """Whatever the state, force and time (NaN, infinities, far off the path, backwards),
    every gain is finite and in [0, K_max], and the mode and reason are the trace's."""
    fs = _state(((0.0, 2.0, math.pi / 2), (2.0, 4.0, 0.0), (5.0, 4.0, 0.0)))
    for x, y, th, v, w, F, t in steps:
        fs, cmd = pf.step(fs, t, State(x, y, th, v, w), F, p, PATH)
        for K in (cmd.K_r, cmd.K_l):
            assert math.isfinite(K) and 0.0 <= K <= p.K_max
        assert isinstance(cmd.mode, Mode) and isinstance(cmd.reason, Reason)
        assert (cmd.mode is Mode.GUIDE) == (cmd.reason is Reason.GUIDING)


@given(brake=st.sampled_from(list(pf.Brake)), fast=st.booleans(), p=follower_params())
def test_every_action_is_kc_or_the_brake_gain(
    brake: pf.Brake, fast: bool, p: pf.FollowerParams
) -> None:
    """Saturated on/off actions: each wheel's gain is Kc or K_brake (times the speed factor
    while the speed brake is on), capped at K_max."""
    K_r, K_l = pf.gains(brake, fast, p)
    f = p.speed_gain_factor if fast else 1.0
    on_r, on_l = brake is pf.Brake.RIGHT, brake is pf.Brake.LEFT
    assert K_r == min((p.K_brake[0] if on_r else p.Kc[0]) * f, p.K_max)
    assert K_l == min((p.K_brake[1] if on_l else p.Kc[1]) * f, p.K_max)


# -- the switching law's hysteresis --------------------------------------------------------


def _switches(errors: list[float], band: float, brake: pf.Brake = pf.Brake.NONE) -> int:
    n = 0
    for s in errors:
        nxt = pf.switch(brake, s, band)
        n += nxt is not brake
        brake = nxt
    return n


@given(
    band=st.floats(1e-3, 1.0),
    u=st.lists(st.floats(-0.999, 0.999), min_size=1, max_size=200),
)
def test_an_error_inside_the_band_never_switches_a_released_brake(
    band: float, u: list[float]
) -> None:
    """From ``NONE``, an error that stays strictly inside (-band, band) never brakes."""
    assert _switches([band * x for x in u], band) == 0


@given(band=st.floats(1e-3, 1.0), u=st.lists(st.floats(1e-6, 0.999), min_size=1, max_size=200))
def test_a_brake_on_stays_on_until_the_error_is_back_at_the_centre(
    band: float, u: list[float]
) -> None:
    """``RIGHT`` (the error was above the band) holds while the error is in (0, band): a
    chattering error near the band's edge does not toggle the brake; ``LEFT`` likewise."""
    assert _switches([band * x for x in u], band, pf.Brake.RIGHT) == 0
    assert _switches([-band * x for x in u], band, pf.Brake.LEFT) == 0


def test_an_oscillation_beyond_the_band_switches_four_times_a_period() -> None:
    """The definition on a sine of amplitude 2 band: on above +band (RIGHT), off at 0, on
    below -band (LEFT), off at 0: four switches per period, whatever the sampling."""
    band = 0.05
    for n in (40, 97, 400):
        errors = [2 * band * math.sin(2 * math.pi * k / n + 0.1) for k in range(3 * n + 1)]
        assert _switches(errors, band) == 12
    # The same sine at 0.9 band: never.
    assert _switches([0.9 * band * math.sin(0.1 * k) for k in range(1000)], band) == 0


def test_phase_switch_has_hysteresis() -> None:
    p = PARAMS
    between = 0.5 * (p.follow_distance_m + p.approach_distance_m)
    assert pf.next_phase(pf.Phase.APPROACH, between, p) is pf.Phase.APPROACH
    assert pf.next_phase(pf.Phase.FOLLOW, between, p) is pf.Phase.FOLLOW
    assert pf.next_phase(pf.Phase.APPROACH, 0.9 * p.follow_distance_m, p) is pf.Phase.FOLLOW
    assert pf.next_phase(pf.Phase.FOLLOW, -1.1 * p.approach_distance_m, p) is pf.Phase.APPROACH


# -- error coordinates and actions ---------------------------------------------------------


def test_errors_on_a_straight_line() -> None:
    line = _state().guide.line
    assert line is not None
    # 0.2 m right of the line x = 0 (heading +y: left is -x), heading 0.1 rad left of it.
    i, lat, e, c = pf.path_errors(line, 0, 0.2, 1.0, math.pi / 2 + 0.1)
    assert math.isclose(lat, -0.2, abs_tol=1e-9) and math.isclose(e, 0.1, abs_tol=1e-9)
    assert abs(c) < 1e-9 and math.isclose(float(line.xy[i, 1]), 1.0, abs_tol=0.026)


def test_curvature_on_an_arc_is_one_over_the_radius() -> None:
    # A left quarter turn of radius 2 from (0, 0, 0) to (2, 2, pi/2).
    line = RouteLine.through((0.0, 0.0, 0.0), ((2.0, 2.0, math.pi / 2),), 2.0)
    x, y = 2.0 * math.sin(0.7), 2.0 - 2.0 * math.cos(0.7)
    _, lat, e, c = pf.path_errors(line, 0, x, y, 0.7)
    assert math.isclose(c, 0.5, rel_tol=0.02)
    assert abs(lat) < 2e-3 and abs(e) < 0.03


def test_heading_too_far_left_brakes_the_right_wheel() -> None:
    """On the path heading 0.3 rad left of it: the right brake (the walker turns right)."""
    fs = pf.FollowerState.with_route(STRAIGHT, START, 2.0)
    fs, cmd = pf.step(fs, 0.0, State(0.0, 1.0, math.pi / 2 + 0.3, 0.25, 0.0), 10.0, PARAMS, PATH)
    assert cmd.mode is Mode.GUIDE and fs.brake is pf.Brake.RIGHT
    assert (cmd.K_r, cmd.K_l) == (PARAMS.K_brake[0], KC)
    # Far right of the path heading along it: approach, turning left towards it.
    fs = pf.FollowerState.with_route(STRAIGHT, START, 2.0)
    fs, cmd = pf.step(fs, 0.0, State(1.5, 1.0, math.pi / 2, 0.25, 0.0), 10.0, PARAMS, PATH)
    assert fs.phase is pf.Phase.APPROACH and fs.brake is pf.Brake.LEFT
    assert (cmd.K_r, cmd.K_l) == (KC, PARAMS.K_brake[1])


def test_overspeed_is_both_brakes_with_hysteresis() -> None:
    fs = pf.FollowerState.with_route(STRAIGHT, START, 2.0)
    on = State(0.0, 1.0, math.pi / 2, PARAMS.v_bar + 0.01, 0.0)
    fs, cmd = pf.step(fs, 0.0, on, 10.0, PARAMS, PATH)
    assert (cmd.K_r, cmd.K_l) == (2 * KC, 2 * KC)
    mid = on._replace(y=1.1, v=PARAMS.v_bar - 0.5 * PARAMS.speed_band_mps)
    fs, cmd = pf.step(fs, 0.25, mid, 10.0, PARAMS, PATH)
    assert (cmd.K_r, cmd.K_l) == (2 * KC, 2 * KC)  # still on inside the band
    low = on._replace(y=1.2, v=PARAMS.v_bar - 2 * PARAMS.speed_band_mps)
    fs, cmd = pf.step(fs, 0.5, low, 10.0, PARAMS, PATH)
    assert (cmd.K_r, cmd.K_l) == (KC, KC)


def test_the_brake_gain_turns_the_walker_at_the_radius() -> None:
    """Integrating eq. (9) (the model's right-hand side) at a constant push with the left
    brake on: the steady turn's radius v / w is ``turn_radius``, whatever the push."""
    p = WalkerParams(m=50.0, I=11.56, r=0.0616, b=B)
    for radius, F in ((1.0, 10.0), (1.0, 3.0), (2.5, 10.0)):
        kb = pf.brake_gain(KC, radius, B)
        th, v, w, h = 0.0, 0.2, 0.0, 0.002
        for _ in range(int(60.0 / h)):
            _, _, dth, dv, dw = derivative(th, v, w, KC, kb, F, p)
            th, v, w = th + h * dth, v + h * dv, w + h * dw
        assert math.isclose(v / w, radius, rel_tol=1e-3)


# -- the stop criterion and the fallbacks --------------------------------------------------


def test_goal_line_is_the_stop_criterion_and_latches() -> None:
    fs = _state()
    fs, cmd = pf.step(fs, 0.0, State(0.1, 5.01, math.pi / 2, 0.25, 0.0), 10.0, PARAMS, PATH)
    assert cmd.mode is Mode.REACHED and cmd.reason is Reason.GOAL_REACHED
    assert (cmd.K_r, cmd.K_l) == PARAMS.Kc
    fs, cmd = pf.step(fs, 0.25, State(0.0, 4.0, math.pi / 2, 0.25, 0.0), 10.0, PARAMS, PATH)
    assert cmd.mode is Mode.REACHED
    # Across the goal line outside the gate (0.25 m): not reached.
    fs = _state()
    _, cmd = pf.step(fs, 0.0, State(0.6, 5.01, math.pi / 2, 0.25, 0.0), 10.0, PARAMS, PATH)
    assert cmd.mode is Mode.GUIDE


def test_no_push_or_no_speed_is_kc() -> None:
    s = State(0.0, 1.0, math.pi / 2 + 0.3, 0.25, 0.0)
    for F, v, reason in (
        (0.0, 0.25, Reason.LOW_FORCE),
        (-5.0, 0.25, Reason.LOW_FORCE),
        (math.nan, 0.25, Reason.NON_FINITE_INPUT),
        (10.0, 0.01, Reason.LOW_SPEED),
    ):
        _, cmd = pf.step(_state(), 0.0, s._replace(v=v), F, PARAMS, PATH)
        assert cmd.mode is Mode.DAMP and cmd.reason is reason
        assert (cmd.K_r, cmd.K_l) == PARAMS.Kc


def test_past_the_end_off_the_gate_reroutes() -> None:
    """Across the goal line outside the gate (1 m off): not reached, a new route back to the
    goal (the guidance's recovery), at most once per ``reroute_interval_s``."""
    fs = _state()
    s = State(1.0, 5.5, math.pi / 2, 0.25, 0.0)
    fs, cmd = pf.step(fs, 0.0, s, 10.0, PARAMS, PATH)
    assert fs.reroutes == 1 and cmd.rerouted and fs.guide.route[-1] == STRAIGHT[-1]
    assert len(fs.guide.route) > 1 and not fs.guide.reached
    fs, cmd = pf.step(fs, 0.25, s._replace(y=5.55), 10.0, PARAMS, PATH)
    assert fs.reroutes == 1 and not cmd.rerouted


def test_past_the_goal_line_beside_an_earlier_leg_reroutes() -> None:
    """Out and back: the goal lies beside the first leg. A walker on the last leg past the
    goal line, outside the gate, nearer the first leg than the last leg's end, is rerouted."""
    route = ((4.0, 4.0, -math.pi / 2), (0.0, 1.0, math.pi / 2))
    fs = pf.FollowerState.with_route(route, START, PATH.turning_radius)
    fs = replace(fs, guide=replace(fs.guide, index=1))  # on the last leg
    s = State(0.6, 1.6, math.pi / 2, 0.25, 0.0)  # 0.6 m past the goal line, 0.6 m beside it
    assert past_line((s.x, s.y), route[-1]) > 0.0
    line = fs.guide.line
    assert line is not None
    d2 = (line.xy[:, 0] - s.x) ** 2 + (line.xy[:, 1] - s.y) ** 2
    assert int(d2.argmin()) <= line.ends[0]  # (nearest the first leg)
    fs, cmd = pf.step(fs, 0.0, s, 10.0, PARAMS, PATH)
    assert fs.reroutes == 1 and cmd.rerouted and fs.guide.route[-1] == route[-1]
