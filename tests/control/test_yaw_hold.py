"""The yaw hold (walkerd.control.yaw_hold) against eqs. (7) and (9): the brakes' moment
``b (T_l - T_r)`` of the returned gains (``T = K th' / r``) against the moment wanted,
``M_b = -M - I w / tau``; the gains within ``[Kc, K_max]`` (passive) for any state; and
``Planner.start_speed(F, M)`` against the speed at which Kc and the hold balance a push,
found by integrating eq. (9) forward."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.control.algorithm1 import Planner
from walkerd.control.model import State, WalkerParams
from walkerd.control.yaw_hold import MIN_WHEEL_SPEED, yaw_hold

WP = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.34)
KC = (0.08, 0.08)
K_MAX = 5.0


def wheel_speeds(s: State) -> tuple[float, float]:
    """Eq. (8), rad/s."""
    return (s.v + WP.b * s.w) / WP.r, (s.v - WP.b * s.w) / WP.r


def forces(K: tuple[float, float], s: State) -> tuple[float, float]:
    """Eq. (7) at the contacts, N: ``T = K th' / r``."""
    wr, wl = wheel_speeds(s)
    return K[0] * wr / WP.r, K[1] * wl / WP.r


def moment(K: tuple[float, float], s: State) -> float:
    """The brakes' yaw moment of eq. (9), N m."""
    T_r, T_l = forces(K, s)
    return WP.b * (T_l - T_r)


walking = st.builds(
    State,
    st.just(0.0),
    st.just(0.0),
    st.floats(-math.pi, math.pi),
    st.floats(0.05, 0.6),
    st.floats(-0.3, 0.3),
)


# -- what the hold brakes ---------------------------------------------------------------------


@given(walking, st.floats(-5.0, 5.0), st.floats(0.3, 3.0))
def test_extra_force_is_the_wanted_moment_over_b_at_one_wheel(
    s: State, M: float, tau: float
) -> None:
    """The module's recipe: the extra braking force ``|M_b - Kc's moment| / b`` at the left
    wheel for a left moment, at the right one for a right moment, the other wheel at Kc."""
    K = yaw_hold(KC, s, M, WP, K_MAX, tau)
    wr, wl = wheel_speeds(s)
    want = -M - WP.I * s.w / tau - WP.b * (KC[1] * wl - KC[0] * wr) / WP.r
    extra = (K[0] - KC[0]) * wr / WP.r, (K[1] - KC[1]) * wl / WP.r
    if want > 0.0 and wl > MIN_WHEEL_SPEED and K[1] < K_MAX:
        assert K[0] == KC[0]
        assert extra[1] == pytest.approx(want / WP.b, rel=1e-9)
    elif want < 0.0 and wr > MIN_WHEEL_SPEED and K[0] < K_MAX:
        assert K[1] == KC[1]
        assert extra[0] == pytest.approx(-want / WP.b, rel=1e-9)


@pytest.mark.parametrize("M", [-2.0, -0.3, 0.4, 3.0])
def test_not_turning_the_brakes_cancel_the_moment(M: float) -> None:
    """Straight (``w = 0``) with equal Kc: Kc brakes no moment, so the brakes' moment is
    ``-M`` exactly and eq. (9) gives ``w' = 0``: the heading is held."""
    s = State(0.0, 0.0, 0.3, 0.25, 0.0)
    K = yaw_hold(KC, s, M, WP, K_MAX)
    assert moment(K, s) == pytest.approx(-M, rel=1e-12)
    assert (WP.b * (forces(K, s)[1] - forces(K, s)[0]) + M) / WP.I == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(("w", "M"), [(0.1, 0.0), (-0.15, 0.5), (0.2, -1.0)])
def test_turning_the_brakes_moment_is_the_wanted_one(w: float, M: float) -> None:
    """While the needed wheel rolls forward, eq. (9)'s brake moment of the returned gains is
    ``M_b = -M - I w / tau``, so that ``I w' = M_b + M = -I w / tau``."""
    s = State(0.0, 0.0, 0.0, 0.25, w)
    K = yaw_hold(KC, s, M, WP, K_MAX, tau=1.0)
    assert max(K) < K_MAX
    assert moment(K, s) == pytest.approx(-M - WP.I * w / 1.0, rel=1e-6)


def test_a_standing_or_backward_wheel_gets_no_extra_gain() -> None:
    """A left moment is wanted (M < 0) but the left wheel stands (pivot on it) or rolls
    back: no gain could brake it forward; Kc."""
    pivot = State(0.0, 0.0, 0.0, 0.1, 0.1 / WP.b)  # th_l' = 0
    assert wheel_speeds(pivot)[1] == pytest.approx(0.0, abs=1e-12)
    assert yaw_hold(KC, pivot, -1.0 - WP.I * pivot.w, WP, K_MAX) == KC
    back = State(0.0, 0.0, 0.0, 0.05, 0.5)  # th_l' < 0
    assert yaw_hold(KC, back, -10.0, WP, K_MAX) == KC
    # And with nothing to hold: Kc.
    assert yaw_hold(KC, State(0.0, 0.0, 0.0, 0.3, 0.0), 0.0, WP, K_MAX) == KC


def test_a_large_moment_is_clipped_at_K_max() -> None:
    s = State(0.0, 0.0, 0.0, 0.2, 0.0)
    assert yaw_hold(KC, s, 200.0, WP, K_MAX) == (K_MAX, KC[1])
    assert yaw_hold(KC, s, -200.0, WP, K_MAX) == (KC[0], K_MAX)


# -- passive ----------------------------------------------------------------------------------

finite = st.floats(-1e6, 1e6)


@given(
    st.builds(State, finite, finite, finite, finite, finite),
    finite,
    st.floats(0.01, 10.0),
    st.tuples(st.floats(0.01, 1.0), st.floats(0.01, 1.0)),
)
def test_passive_for_any_state(s: State, M: float, tau: float, Kc: tuple[float, float]) -> None:
    """Both gains finite, at least Kc (>= 0: the brakes never push) and at most K_max."""
    K = yaw_hold(Kc, s, M, WP, K_MAX, tau)
    for k, kc in zip(K, Kc, strict=True):
        assert math.isfinite(k) and kc <= k <= K_MAX


@given(st.builds(State, *[st.floats(allow_nan=True, allow_infinity=True)] * 5), st.floats())
def test_non_finite_state_is_not_a_negative_gain(s: State, M: float) -> None:
    """Whatever the input, never below Kc (a NaN compares false and is caught here too)."""
    K = yaw_hold(KC, s, M, WP, K_MAX)
    assert not any(k < kc for k, kc in zip(K, KC, strict=True))


@pytest.mark.parametrize(
    "s", [State(0.0, 0.0, 0.0, 5e307, 1.5e308), State(0.0, 0.0, 0.0, math.inf, math.inf)]
)
def test_extreme_state_gives_finite_gains(s: State) -> None:
    K = yaw_hold(KC, s, 0.0, WP, K_MAX)
    assert all(math.isfinite(k) and kc <= k <= K_MAX for k, kc in zip(K, KC, strict=True))


# -- Planner.start_speed ----------------------------------------------------------------------


def balance_speed(F: float, M: float, seconds: float = 40.0) -> float:
    """Walk straight from 0.1 m/s pushed by ``F`` with the yaw moment ``M`` besides the
    brakes', braked by Kc and the yaw hold (tau 1 s): eq. (9) by RK4 at 1 ms until the speed
    settles; the speed it settles at."""
    h = 1e-3
    v, w = 0.1, 0.0

    def acc(v: float, w: float) -> tuple[float, float]:
        s = State(0.0, 0.0, 0.0, v, w)
        T_r, T_l = forces(yaw_hold(KC, s, M, WP, K_MAX), s)
        return (F - T_r - T_l) / WP.m, (WP.b * (T_l - T_r) + M) / WP.I

    for _ in range(round(seconds / h)):
        a1 = acc(v, w)
        a2 = acc(v + 0.5 * h * a1[0], w + 0.5 * h * a1[1])
        a3 = acc(v + 0.5 * h * a2[0], w + 0.5 * h * a2[1])
        a4 = acc(v + h * a3[0], w + h * a3[1])
        v += h / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
        w += h / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
    assert abs(w) < 1e-6  # held straight
    return v


@pytest.mark.parametrize(("F", "M"), [(0.5, 0.0), (0.5, 0.05), (0.8, -0.1), (10.0, 0.0)])
def test_start_speed_is_a_fraction_of_the_speed_kc_and_the_hold_balance(
    planner: Planner, F: float, M: float
) -> None:
    """``start_speed(F, M) = min(v_min, v_min_kc_ratio x v_balance)`` with ``v_balance`` the
    speed at which Kc and the yaw hold's braking (``|M| / b`` more at one wheel) take the
    whole push."""
    assert planner.Kc == KC and planner.params == WP
    v_bal = balance_speed(F, M, seconds=20.0 if F > 1 else 40.0)
    expect = min(planner.v_min, planner.v_min_kc_ratio * v_bal)
    assert planner.start_speed(F, M) == pytest.approx(expect, rel=1e-6)
    if F < 1.0:
        assert expect < planner.v_min  # the case the ratio is for: a weak push


def test_start_speed_with_a_moment_taking_the_whole_push_is_zero(planner: Planner) -> None:
    """``|M| / b >= F``: nothing of the push is left to walk with; the bound is 0."""
    assert planner.start_speed(0.5, 0.5 * WP.b * 1.01) == 0.0
    assert planner.start_speed(0.5, -0.5 * WP.b * 1.01) == 0.0
