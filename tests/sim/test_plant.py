"""The plant's RK4 against closed-form solutions of eq. (9)."""

from __future__ import annotations

import math

import pytest
from testkit import PAPER_WALKER

from walkerd.sim.force import PaperForce, PushPullPush, StepForce, TableForce
from walkerd.sim.plant import Plant, PlantState

P = PAPER_WALKER


def test_straight_line_with_constant_gain_is_exponential() -> None:
    """w = 0, K_r = K_l = K: m v' = F - 2 K v / r^2, so v(t) = v_inf + (v0 - v_inf) e^{-t/T}
    with T = m r^2 / (2 K), v_inf = F r^2 / (2 K); x(t) the integral of v."""
    K, F, v0 = 0.08, 10.0, 0.1
    plant = Plant(P, torque_max=math.inf)
    s = PlantState(0.0, 0.0, 0.0, v0, 0.0)
    t = plant.advance(s, K, K, lambda _t: F, 0.0, 5000)
    T, v_inf = P.m * P.r**2 / (2 * K), F * P.r**2 / (2 * K)
    assert t == pytest.approx(5.0)
    assert s.v == pytest.approx(v_inf + (v0 - v_inf) * math.exp(-5.0 / T), rel=1e-10)
    x = v_inf * 5.0 + (v0 - v_inf) * T * (1 - math.exp(-5.0 / T))
    assert s.x == pytest.approx(x, rel=1e-10)
    # Encoders: both wheels turned x / r.
    assert s.wheel_r == pytest.approx(x / P.r, rel=1e-10)
    assert s.wheel_l == pytest.approx(x / P.r, rel=1e-10)
    assert s.max_brake_power < 0.0 and s.max_forward_torque < 0.0


def test_unequal_gains_turn_towards_the_braked_wheel() -> None:
    plant = Plant(P, torque_max=math.inf)
    s = PlantState(0.0, 0.0, 0.0, 0.3, 0.0)
    plant.advance(s, 0.2, 0.05, lambda _t: 10.0, 0.0, 1000)
    assert s.w < 0.0 and s.theta < 0.0  # right wheel braked harder: turn right
    # Wheel angle difference is the heading change: (th_r - th_l) r / (2 b) = theta.
    assert (s.wheel_r - s.wheel_l) * P.r / (2 * P.b) == pytest.approx(s.theta, rel=1e-9)


def test_saturation_bounds_the_deceleration_and_stays_stable() -> None:
    """A huge gain with the torque limit: deceleration is at most (2 tau_max / r - F) / m and
    the integration does not blow up (without the limit RK4 at 1 ms would)."""
    lim = 5.0
    plant = Plant(P, torque_max=lim)
    s = PlantState(0.0, 0.0, 0.0, 0.5, 0.0)
    plant.advance(s, 50.0, 50.0, lambda _t: 0.0, 0.0, 10)
    assert s.v == pytest.approx(0.5 - 0.01 * 2 * lim / P.r / P.m, rel=1e-9)
    plant.advance(s, 50.0, 50.0, lambda _t: 0.0, 0.01, 2000)
    assert math.isfinite(s.v) and 0.0 <= s.v < 1e-6
    unlimited = Plant(P, torque_max=math.inf)
    s2 = PlantState(0.0, 0.0, 0.0, 0.5, 0.0)
    unlimited.advance(s2, 500.0, 500.0, lambda _t: 0.0, 0.0, 200)
    assert not (abs(s2.v) < 1.0)  # the unlimited stiff case diverges (or is NaN)


def test_slip_scales_what_the_encoders_see() -> None:
    plant = Plant(P, torque_max=math.inf, slip_r=0.1, slip_l=0.0)
    s = PlantState(0.0, 0.0, 0.0, 0.2, 0.0)
    plant.advance(s, 0.08, 0.08, lambda _t: 10.0, 0.0, 1000)
    assert s.wheel_r == pytest.approx(0.9 * s.x / P.r, rel=1e-9)
    assert s.wheel_l == pytest.approx(s.x / P.r, rel=1e-9)


def test_force_profiles(tmp_path) -> None:
    f = PaperForce(10.0)
    assert f(0.0) == 10.0 and f(1.0) == pytest.approx(11.0) and f(3.0) == pytest.approx(9.0)
    ppp = PushPullPush(10.0, pull_at=5.0, pull_N=-4.0, pull_s=2.0, pause_s=1.0)
    assert ppp(4.0) > 0 and ppp(5.5) == -4.0 and ppp(7.5) == 0.0 and ppp(8.5) > 0
    steps = StepForce((1.0, 3.0), (5.0, 2.0))
    assert (steps(0.5), steps(1.0), steps(2.9), steps(10.0)) == (0.0, 5.0, 5.0, 2.0)
    csv = tmp_path / "f.csv"
    csv.write_text("t,F\n0,0\n2,10\n")
    table = TableForce.from_csv(csv)
    assert table(1.0) == pytest.approx(5.0) and table(5.0) == 10.0
    csv.write_text("t,F\n0,0\n0,10\n")
    with pytest.raises(ValueError, match="increase"):
        TableForce.from_csv(csv)
