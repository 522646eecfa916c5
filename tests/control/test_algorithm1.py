"""Algorithm 1: the vectorised planner against the paper's loops, an analytic straight-line
case, and the safety invariants for any input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from testkit import assert_safe_gains

from walkerd.control.algorithm1 import Decision, Direction, Planner, Reason, algorithm1
from walkerd.control.model import State
from walkerd.control.reference import algorithm1_plain

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


def situations():
    """Plausible guidance situations: state, force, a target ahead."""
    return st.tuples(
        st.floats(-math.pi, math.pi),
        st.floats(0.03, 0.6),
        st.floats(-0.25, 0.25),
        st.floats(0.3, 8.0),
        st.floats(-1.3, 1.3),
        st.floats(-1.6, 1.6),
        st.floats(0.1, 40.0),
    )


def decide(
    planner: Planner, th: float, v: float, w: float, d: float, brg: float, dth: float, F: float
) -> tuple[State, tuple[float, float, float], Decision]:
    state = State(0.0, 0.0, th, v, w)
    target = (d * math.cos(th + brg), d * math.sin(th + brg), th + dth)
    return state, target, algorithm1(state, F, target, planner)


@pytest.mark.slow  # the paper's plain loops, 60 times (a second or more)
@given(situations())
@settings(max_examples=60)
def test_vectorised_equals_the_papers_loops(planner: Planner, sit: tuple) -> None:
    state, target, d = decide(planner, *sit)
    assume(d.plan is not None)
    tf, n, K_r, K_l = algorithm1_plain(state, sit[-1], target, planner)
    assert d.plan.trajectory.tf == pytest.approx(tf, rel=1e-12)
    signed = -d.plan.n if d.plan.direction is Direction.INCREASE else d.plan.n
    assert signed == n
    if d.reason is Reason.GUIDING:
        assert d.K_r == pytest.approx(min(K_r, planner.K_max), rel=1e-9, abs=1e-12)
        assert d.K_l == pytest.approx(min(K_l, planner.K_max), rel=1e-9, abs=1e-12)
    else:
        assert d.reason is Reason.INFEASIBLE and min(K_r, K_l) < 0


@given(st.floats(0.05, 0.25), st.floats(2.0, 30.0))
def test_straight_line_speed_up_matches_closed_form(planner: Planner, v0: float, F: float) -> None:
    """Straight ahead at v0: the constant-speed plan is v = v0, p = 1/2. With the scaling
    s = rho_i^n, v'(t) = (s - 1) v0 e^{-t/alpha} / alpha and w = 0, so over the window
    p = 1/2 - m (s - 1) v0 / (2 F alpha) (its minimum, at t = 0) and
    v_max = v0 (s - (s - 1) e^{-T/alpha}) at the window's end T."""
    pl = planner
    state = State(0.0, 0.0, 0.0, v0, 0.0)
    target = (50.0, 0.0, 0.0)
    d = algorithm1(state, F, target, pl)
    m, a, T = pl.params.m, pl.alpha, float(pl.window[-1])
    n = 0
    while True:
        n += 1
        s = float(pl.s_increase[0]) ** n
        p = 0.5 - m * (s - 1) * v0 / (2 * F * a)
        v = v0 * (s - (s - 1) * math.exp(-T / a))
        if not (p > pl.p_max and v < pl.beta * pl.v_bar and n < pl.n_max):
            break
    assert d.plan is not None and d.plan.direction is Direction.INCREASE
    assert d.plan.n == n
    # K = T r^2 / (v0) with T = (F - m v'(0)) / 2 per wheel.
    K = 0.5 * (F - m * (s - 1) * v0 / a) * pl.params.r**2 / v0
    assert d.K_r == pytest.approx(K, rel=2e-3)
    assert d.K_l == pytest.approx(K, rel=2e-3)
    assert d.p == pytest.approx(p, abs=2e-3)


@given(
    st.tuples(any_float, any_float, any_float, any_float, any_float),
    any_float,
    st.tuples(any_float, any_float, any_float),
)
@settings(max_examples=300)
def test_any_input_gives_safe_gains(planner: Planner, s: tuple, F: float, target: tuple) -> None:
    d = algorithm1(State(*s), F, target, planner)
    # Finite, 0 <= K <= K_max; Kc unless guiding.
    assert_safe_gains(d.K_r, d.K_l, planner.K_max, planner.Kc, kc=d.reason is not Reason.GUIDING)


@given(situations())
@settings(max_examples=100)
def test_plausible_input_gives_safe_gains(planner: Planner, sit: tuple) -> None:
    *_, d = decide(planner, *sit)
    assert_safe_gains(d.K_r, d.K_l, planner.K_max, planner.Kc, kc=d.reason is not Reason.GUIDING)
    if d.reason is Reason.GUIDING:
        assert d.plan is not None and d.p >= 0.0


@pytest.mark.parametrize(
    ("state", "F", "target", "reason"),
    [
        (State(0, 0, 0, 0.2, 0), 0.05, (3, 0, 0), Reason.LOW_FORCE),
        (State(0, 0, 0, 0.2, 0), -4.0, (3, 0, 0), Reason.LOW_FORCE),
        (State(0, 0, 0, 0.0, 0), 10.0, (3, 0, 0), Reason.LOW_SPEED),
        (State(0, 0, 0, -0.2, 0), 10.0, (3, 0, 0), Reason.LOW_SPEED),
        (State(0, 0, 0, 0.1, 0.5), 10.0, (3, 0, 0), Reason.WHEEL_SPEED),
        (State(0, 0, float("nan"), 0.2, 0), 10.0, (3, 0, 0), Reason.NON_FINITE_INPUT),
        (State(0, 0, 0, 0.2, 0), float("inf"), (3, 0, 0), Reason.NON_FINITE_INPUT),
        (State(0, 0, 0, 0.2, 0), 10.0, (0, 0, 0), Reason.DEGENERATE_PATH),
        (State(0, 0, 0, 0.2, 0), 10.0, (-3, 0, 0), Reason.DEGENERATE_PATH),
    ],
)
def test_singular_cases_give_kc_with_reason(
    planner: Planner, state: State, F: float, target: tuple, reason: Reason
) -> None:
    d = algorithm1(state, F, target, planner)
    assert d.reason is reason
    assert (d.K_r, d.K_l) == planner.Kc and d.plan is None


def test_too_fast_slows_down(planner: Planner) -> None:
    """Above v_bar the slow-down branch runs and the chosen plan decelerates now."""
    d = algorithm1(State(0, 0, 0, 0.4, 0), 10.0, (5.0, 0.5, 0.0), planner)
    assert d.plan is not None and d.plan.direction is Direction.DECREASE
    ev = d.plan.sample(0.0, planner.params)
    assert float(ev.v_dot) < 0.0


def test_same_inputs_same_outputs_bit_for_bit(planner: Planner) -> None:
    args = (State(0.1, 0.2, 1.2, 0.21, 0.05), 9.5, (1.5, 2.0, 0.7), planner)
    a, b = algorithm1(*args), algorithm1(*args)
    assert (a.K_r, a.K_l, a.p, a.reason) == (b.K_r, b.K_l, b.p, b.reason)
    np.testing.assert_array_equal(a.plan.trajectory.coeffs, b.plan.trajectory.coeffs)
