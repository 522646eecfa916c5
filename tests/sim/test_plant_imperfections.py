"""The simulated walker's imperfections (``PlantSpec``: wheel radii, half track, brake gains
and lag, the push's offset, a yaw moment, slip) against closed forms and independent
references: steady states of the linear 2x2 system, the lag's exponential, the first
derivative of a free walker, and passivity for any spec (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import PAPER_WALKER

from walkerd.sim.plant import Plant, PlantState

P = PAPER_WALKER
H = 1e-3


def steady_state(
    F: float,
    M: float,
    c_r: float,
    c_l: float,
    r_r: float,
    r_l: float,
    b_t: float,
) -> tuple[float, float]:
    """The steady ``(v, w)`` on level ground with constant push ``F`` (N), yaw moment ``M``
    (N m) and brake torque per wheel speed ``c_r``, ``c_l`` (N m s/rad; unsaturated):
    ``tau_i / r_i = -(c_i / r_i^2) (v +- b_t w)``, so ``v' = 0``, ``w' = 0`` is the linear
    2x2 system ``(a + c) v + b_t (a - c) w = F``, ``b_t (a - c) v + b_t^2 (a + c) w = M``
    with ``a = c_r / r_r^2``, ``c = c_l / r_l^2``."""
    a, c = c_r / r_r**2, c_l / r_l**2
    A = np.array([[a + c, b_t * (a - c)], [b_t * (a - c), b_t**2 * (a + c)]])
    v, w = np.linalg.solve(A, np.array([F, M]))
    return float(v), float(w)


def settle(plant: Plant, K_r: float, K_l: float, F: float, seconds: float = 30.0) -> PlantState:
    """Walk from rest at the origin, heading +x, with the push ``F`` and the gains held."""
    s = PlantState(0.0, 0.0, 0.0, 0.0, 0.0)
    plant.advance(s, K_r, K_l, lambda _t: F, 0.0, round(seconds / H))
    return s


def test_equal_radius_scale_gives_the_closed_form_speed_and_encoder_angle() -> None:
    """Both wheels ``r_t = 1.2 r``, equal gains: straight, ``v = F / (2 K / r_t^2)``; the
    encoders turn ``1 / r_t`` rad per metre (the controller's model would say ``1 / r``)."""
    K, F, r_t = 0.2, 10.0, 1.2 * P.r
    plant = Plant(P, math.inf, r_scale_r=1.2, r_scale_l=1.2)
    s = settle(plant, K, K, F)
    assert s.v == pytest.approx(F / (2.0 * K / r_t**2), rel=1e-9)
    assert s.w == 0.0 and s.y == 0.0
    assert s.wheel_r / s.x == pytest.approx(1.0 / r_t, rel=1e-12)
    assert s.wheel_l / s.x == pytest.approx(1.0 / r_t, rel=1e-12)


def test_unequal_radii_with_matched_gains_go_straight_at_the_closed_form_speed() -> None:
    """``r_r = 1.1 r``, ``r_l = 0.9 r``; gains in the ratio ``K_r / K_l = (r_r / r_l)^2``
    balance the contact forces: straight, ``v = F / (K_r / r_r^2 + K_l / r_l^2)``, and each
    encoder turns ``1 / r_i`` rad per metre."""
    F = 8.0
    r_r, r_l = 1.1 * P.r, 0.9 * P.r
    K_l = 0.15
    K_r = K_l * (r_r / r_l) ** 2
    plant = Plant(P, math.inf, r_scale_r=1.1, r_scale_l=0.9)
    s = settle(plant, K_r, K_l, F)
    assert s.v == pytest.approx(F / (K_r / r_r**2 + K_l / r_l**2), rel=1e-9)
    assert abs(s.w) < 1e-12 and abs(s.theta) < 1e-9
    dist = math.hypot(s.x, s.y)
    assert s.wheel_r / dist == pytest.approx(1.0 / r_r, rel=1e-9)
    assert s.wheel_l / dist == pytest.approx(1.0 / r_l, rel=1e-9)


# (r_scale_r, r_scale_l, b_scale, brake_gain_r, brake_gain_l, push_offset_m, yaw_moment_Nm,
#  K_r, K_l)
STEADY_CASES = {
    "unequal radii, equal gains": (1.1, 0.9, 1.0, 1.0, 1.0, 0.0, 0.0, 0.5, 0.5),
    "b_scale, differential gains": (1.0, 1.0, 1.3, 1.0, 1.0, 0.0, 0.0, 0.6, 0.3),
    "b_scale small, differential gains": (1.0, 1.0, 0.7, 1.0, 1.0, 0.0, 0.0, 0.3, 0.6),
    "brake gains": (1.0, 1.0, 1.0, 1.6, 0.7, 0.0, 0.0, 0.5, 0.5),
    "push offset": (1.0, 1.0, 1.0, 1.0, 1.0, 0.15, 0.0, 0.5, 0.5),
    "yaw moment": (1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.5, 0.5, 0.5),
    "everything": (1.05, 0.97, 1.1, 1.2, 0.9, -0.1, 0.8, 0.5, 0.36),
}


@pytest.mark.parametrize("case", STEADY_CASES.values(), ids=STEADY_CASES.keys())
def test_steady_turn_matches_the_analytic_2x2_steady_state(case: tuple[float, ...]) -> None:
    """Constant push on level ground: ``(v, w)`` settle to the solution of the linear 2x2
    system (:func:`steady_state`) with the true radii ``r r_scale``, half track ``b
    b_scale``, the gains scaled by the brake gains and ``M = -push_offset F + yaw_moment``;
    the encoders' difference gives the heading through the true geometry."""
    rs_r, rs_l, bs, g_r, g_l, off, M0, K_r, K_l = case
    F = 10.0
    plant = Plant(
        P,
        math.inf,
        r_scale_r=rs_r,
        r_scale_l=rs_l,
        b_scale=bs,
        brake_gain_r=g_r,
        brake_gain_l=g_l,
        push_offset_m=off,
        yaw_moment_Nm=M0,
    )
    r_r, r_l, b_t = P.r * rs_r, P.r * rs_l, P.b * bs
    v, w = steady_state(F, -off * F + M0, g_r * K_r, g_l * K_l, r_r, r_l, b_t)
    s = settle(plant, K_r, K_l, F)
    assert s.v == pytest.approx(v, rel=1e-8)
    assert s.w == pytest.approx(w, rel=1e-7, abs=1e-12)
    assert (s.wheel_r * r_r - s.wheel_l * r_l) / (2.0 * b_t) == pytest.approx(s.theta, rel=1e-9)


def test_brake_gain_scales_the_gain_for_the_steady_speed_and_the_torque() -> None:
    """``brake_gain`` 2 on both wheels at ``K``: the walker of gain ``2 K``, ``v = F r^2 /
    (4 K)``; the torque (and the passivity statistics) are those of ``2 K``."""
    K, F, g = 0.1, 10.0, 2.0
    s = settle(Plant(P, math.inf, brake_gain_r=g, brake_gain_l=g), K, K, F)
    assert s.v == pytest.approx(F * P.r**2 / (2.0 * g * K), rel=1e-9)
    ideal = settle(Plant(P, math.inf), g * K, g * K, F)
    assert s.v == pytest.approx(ideal.v, rel=1e-12)
    plant = Plant(P, math.inf, brake_gain_r=g, brake_gain_l=0.5)
    s = PlantState(0.0, 0.0, 0.0, 0.4, 0.0)
    plant.advance(s, K, K, lambda _t: 0.0, 0.0, 1)
    om_r, om_l = (s.v + P.b * s.w) / P.r, (s.v - P.b * s.w) / P.r
    tr, tl = plant.applied_torques(s)
    assert tr == pytest.approx(-g * K * om_r, rel=1e-12)
    assert tl == pytest.approx(-0.5 * K * om_l, rel=1e-12)
    assert plant.torques(K, K, s.v, s.w) == (tr, tl)
    assert s.max_brake_power == pytest.approx(max(tr * om_r, tl * om_l), rel=1e-12)


def test_brake_gain_zero_is_a_free_wheel() -> None:
    """``brake_gain`` 0: no torque whatever the command; the walker accelerates as ``F / m``."""
    plant = Plant(P, 12.0, brake_gain_r=0.0, brake_gain_l=0.0)
    s = PlantState(0.0, 0.0, 0.0, 0.0, 0.0)
    plant.advance(s, 5.0, 5.0, lambda _t: 10.0, 0.0, 1000)
    assert s.v == pytest.approx(10.0 / P.m, rel=1e-12)
    assert plant.applied_torques(s) == (0.0, 0.0)


LAG = 0.05


def test_brake_lag_follows_the_first_order_step_response() -> None:
    """A command step from 0 to 1 at ``t = 0``: the actual gain is ``1 - exp(-t / lag)`` at
    every step (within 1e-4 at ``t = lag``, and much closer in fact), on both wheels."""
    plant = Plant(P, math.inf, brake_lag_s=LAG)
    s = PlantState(0.0, 0.0, 0.0, 0.3, 0.0)
    plant.advance(s, 0.0, 0.0, lambda _t: 0.0, -1e-3, 1)  # the gains start at 0
    assert (s.Ka_r, s.Ka_l) == (0.0, 0.0)
    t = 0.0
    for k in range(1, 201):
        t = plant.advance(s, 1.0, 0.5, lambda _t: 5.0, t, 1)
        expected = 1.0 - math.exp(-k * H / LAG)
        assert s.Ka_r == pytest.approx(expected, abs=1e-12)
        assert s.Ka_l == pytest.approx(0.5 * expected, abs=1e-12)
        if k == round(LAG / H):
            assert abs(s.Ka_r - (1.0 - math.exp(-1.0))) < 1e-4
    # And down again: 1 - exp(-4) -> 0 from there.
    Ka0 = s.Ka_r
    plant.advance(s, 0.0, 0.0, lambda _t: 5.0, t, 50)
    assert s.Ka_r == pytest.approx(Ka0 * math.exp(-1.0), abs=1e-12)


def test_brake_lag_drives_the_dynamics() -> None:
    """Straight line, the gain stepping from 0 to ``K`` with the lag: ``m v' = F - 2 K (1 -
    exp(-t / lag)) v / r^2``, integrated independently here (scalar RK4 at 10 kHz) ..."""
    K, F, v0, steps = 0.2, 10.0, 0.5, 500
    plant = Plant(P, math.inf, brake_lag_s=LAG)
    s = PlantState(0.0, 0.0, 0.0, v0, 0.0)
    plant.advance(s, 0.0, 0.0, lambda _t: F, -1e-3, 0)  # zero steps: the gains start at 0
    assert (s.Ka_r, s.Ka_l, s.v) == (0.0, 0.0, v0)
    plant.advance(s, K, K, lambda _t: F, 0.0, steps)

    def vdot(t: float, v: float) -> float:
        return (F - 2.0 * K * (1.0 - math.exp(-t / LAG)) * v / P.r**2) / P.m

    v, dt = v0, 1e-4
    for i in range(round(steps * H / dt)):
        t = i * dt
        k1 = vdot(t, v)
        k2 = vdot(t + dt / 2, v + dt / 2 * k1)
        k3 = vdot(t + dt / 2, v + dt / 2 * k2)
        k4 = vdot(t + dt, v + dt * k3)
        v += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert s.v == pytest.approx(v, rel=1e-9)
    # ... while without the lag the walker brakes at once, to a lower speed.
    s0 = PlantState(0.0, 0.0, 0.0, v0, 0.0)
    Plant(P, math.inf).advance(s0, K, K, lambda _t: F, 0.0, steps)
    assert s0.v < v - 0.01


def test_brake_lag_statistics_use_the_lagged_gain() -> None:
    """One step after a command step from 0 to ``K``: the brake power of the passivity
    statistics is the lagged gain's, ``-(1 - exp(-h / lag)) K om^2``, not ``-K om^2``."""
    K = 1.0
    plant = Plant(P, math.inf, brake_lag_s=LAG)
    s = PlantState(0.0, 0.0, 0.0, 0.4, 0.0)
    plant.advance(s, 0.0, 0.0, lambda _t: 0.0, 0.0, 0)
    plant.advance(s, K, K, lambda _t: 0.0, 0.0, 1)
    om = s.v / P.r
    Ka = 1.0 - math.exp(-H / LAG)
    assert s.max_brake_power == pytest.approx(-Ka * K * om**2, rel=1e-9)
    assert plant.applied_torques(s) == pytest.approx((-Ka * K * om, -Ka * K * om), rel=1e-9)


@pytest.mark.parametrize("plant", [Plant(P, 12.0), Plant(P, 12.0, brake_gain_r=1.5)])
def test_zero_lag_is_exactly_the_command(plant: Plant) -> None:
    """No lag (the ideal plant and an imperfect one): the actual gains are the command,
    exactly, after every advance, from a fresh state on."""
    s = PlantState(0.0, 0.0, 0.0, 0.2, 0.0)
    assert plant.applied_torques(s) == (0.0, 0.0)  # no gains yet
    for K_r, K_l in ((0.3, 0.1), (0.7, 0.0), (0.123456789, 2.5)):
        plant.advance(s, K_r, K_l, lambda _t: 10.0, 0.0, 3)
        assert (s.Ka_r, s.Ka_l) == (K_r, K_l)


def test_a_lagged_brakes_fresh_state_starts_at_the_command() -> None:
    plant = Plant(P, 12.0, brake_lag_s=1.0)
    s = PlantState(0.0, 0.0, 0.0, 0.2, 0.0)
    plant.advance(s, 0.3, 0.1, lambda _t: 10.0, 0.0, 10)
    assert (s.Ka_r, s.Ka_l) == (0.3, 0.1)


def test_a_vanishing_lag_is_the_ideal_plant() -> None:
    """The imperfect integration with a lag far below the step (``exp(-h / lag) = 0``)
    agrees with the ideal plant's to rounding."""
    ideal, real = Plant(P, 4.0), Plant(P, 4.0, brake_lag_s=1e-9)
    states = []
    for plant in (ideal, real):
        s = PlantState(0.0, 0.0, 0.3, 0.2, 0.05)
        plant.advance(s, 0.2, 0.9, lambda t: 10.0 + math.sin(t), 0.0, 3000)
        states.append(s)
    a, b = states
    for f in ("x", "y", "theta", "v", "w", "wheel_r", "wheel_l", "max_brake_power"):
        assert getattr(b, f) == pytest.approx(getattr(a, f), rel=1e-10, abs=1e-14), f


@pytest.mark.parametrize(
    ("offset", "M0", "expected_M"),
    [(0.2, 0.0, -0.2 * 10.0), (-0.2, 0.0, 0.2 * 10.0), (0.0, 3.0, 3.0), (0.1, 2.5, 1.5)],
)
def test_push_offset_and_yaw_moment_start_the_turn_at_M_over_I(
    offset: float, M0: float, expected_M: float
) -> None:
    """No brakes, at rest, a constant push of 10 N: ``w' = M / I`` with ``M = -offset F +
    yaw_moment`` and ``v' = F / m``, both constant, so RK4 is exact: ``w = M t / I``, ``theta
    = M t^2 / (2 I)``. A push at a handle left of the centre line turns right."""
    F = 10.0
    plant = Plant(P, 12.0, push_offset_m=offset, yaw_moment_Nm=M0)
    s = PlantState(0.0, 0.0, 0.0, 0.0, 0.0)
    plant.advance(s, 0.0, 0.0, lambda _t: F, 0.0, 1)
    assert s.w / H == pytest.approx(expected_M / P.I, rel=1e-12)
    assert s.v / H == pytest.approx(F / P.m, rel=1e-12)
    plant.advance(s, 0.0, 0.0, lambda _t: F, H, 99)
    assert s.w == pytest.approx(expected_M * 0.1 / P.I, rel=1e-12)
    assert s.theta == pytest.approx(expected_M * 0.1**2 / (2.0 * P.I), rel=1e-12)
    if M0 == 0.0:
        assert (s.w < 0.0) == (offset > 0.0)  # pushed on the left: turning right


def test_slip_scales_the_encoder_angle_with_any_geometry() -> None:
    """The encoder sees ``(1 - slip)`` of the wheel's rotation; the motion is the slipless
    walker's exactly. With unequal radii, a turn, brake gains and a lag."""
    geometry = {
        "r_scale_r": 1.1,
        "r_scale_l": 0.95,
        "b_scale": 1.2,
        "brake_gain_r": 1.3,
        "brake_lag_s": 0.1,
    }
    runs = []
    for slip_r, slip_l in ((0.0, 0.0), (0.2, -0.1)):
        plant = Plant(P, 12.0, slip_r=slip_r, slip_l=slip_l, **geometry)
        s = PlantState(0.0, 0.0, 0.0, 0.3, 0.0)
        plant.advance(s, 0.3, 0.1, lambda _t: 10.0, 0.0, 2000)
        runs.append(s)
    free, slipping = runs
    assert (free.x, free.y, free.theta, free.v, free.w) == (
        slipping.x,
        slipping.y,
        slipping.theta,
        slipping.v,
        slipping.w,
    )
    assert slipping.wheel_r == pytest.approx(0.8 * free.wheel_r, rel=1e-12)
    assert slipping.wheel_l == pytest.approx(1.1 * free.wheel_l, rel=1e-12)
    # The slipless angles are the true rotations: the heading through the true geometry.
    r_r, r_l, b_t = 1.1 * P.r, 0.95 * P.r, 1.2 * P.b
    assert (free.wheel_r * r_r - free.wheel_l * r_l) / (2 * b_t) == pytest.approx(
        free.theta, rel=1e-9
    )


SPECS = st.fixed_dictionaries(
    {
        "r_scale_r": st.floats(0.5, 1.5),
        "r_scale_l": st.floats(0.5, 1.5),
        "b_scale": st.floats(0.5, 1.5),
        "brake_gain_r": st.floats(0.0, 10.0),
        "brake_gain_l": st.floats(0.0, 10.0),
        "brake_lag_s": st.one_of(st.just(0.0), st.floats(0.0, 5.0)),
        "slip_r": st.floats(-0.5, 0.5),
        "slip_l": st.floats(-0.5, 0.5),
    }
)
GAINS = st.floats(0.0, 2.0)


def energy(s: PlantState) -> float:
    return 0.5 * P.m * s.v**2 + 0.5 * P.I * s.w**2


@settings(max_examples=60, deadline=None)
@given(
    spec=SPECS,
    disturbance=st.fixed_dictionaries(
        {
            "push_offset_m": st.floats(-0.5, 0.5),
            "yaw_moment_Nm": st.floats(-50.0, 50.0),
            "slope_rad": st.floats(-0.35, 0.35),
            "slope_heading_rad": st.floats(-math.tau, math.tau),
        }
    ),
    gains=st.lists(st.tuples(GAINS, GAINS), min_size=1, max_size=4),
    lim=st.sampled_from([math.inf, 12.0, 0.5]),
    start=st.tuples(st.floats(-1.5, 1.5), st.floats(-2.0, 2.0), st.floats(-3.2, 3.2)),
    F=st.floats(-50.0, 50.0),
)
def test_brakes_never_add_energy_and_everything_stays_finite(
    spec: dict[str, float],
    disturbance: dict[str, float],
    gains: list[tuple[float, float]],
    lim: float,
    start: tuple[float, float, float],
    F: float,
) -> None:
    """Any in-range spec, any gains ``K >= 0`` changed along the way, with pushes, slopes
    and yaw moments: each wheel's brake power ``tau om`` (at the true wheel speed, from the
    state's actual gains, computed here) is never positive, the actual gains stay within
    ``[0, max K]``, the run's statistics agree, and the state stays finite."""
    plant = Plant(P, lim, **spec, **disturbance)
    v0, w0, th0 = start
    s = PlantState(0.0, 0.0, th0, v0, w0)
    r_r, r_l, b_t = P.r * spec["r_scale_r"], P.r * spec["r_scale_l"], P.b * spec["b_scale"]
    t, worst = 0.0, -math.inf
    for K_r, K_l in gains:
        for _ in range(25):
            t = plant.advance(s, K_r, K_l, lambda _t: F, t, 2)
            assert s.Ka_r is not None and s.Ka_l is not None
            assert 0.0 <= s.Ka_r <= max(K for K, _ in gains)
            assert 0.0 <= s.Ka_l <= max(K for _, K in gains)
            om_r, om_l = (s.v + b_t * s.w) / r_r, (s.v - b_t * s.w) / r_l
            tr = min(max(-spec["brake_gain_r"] * s.Ka_r * om_r, -lim), lim)
            tl = min(max(-spec["brake_gain_l"] * s.Ka_l * om_l, -lim), lim)
            assert tr * om_r <= 1e-12 and tl * om_l <= 1e-12
            worst = max(worst, tr * om_r, tl * om_l)
            fields = (s.x, s.y, s.theta, s.v, s.w, s.wheel_r, s.wheel_l)
            assert all(math.isfinite(f) for f in fields)
    assert s.max_brake_power <= 1e-12 and s.max_forward_torque <= 1e-12
    assert s.max_brake_power >= worst - 1e-12 * (1.0 + abs(worst))


@settings(max_examples=40, deadline=None)
@given(
    spec=SPECS,
    gains=st.lists(st.tuples(GAINS, GAINS), min_size=1, max_size=3),
    lim=st.sampled_from([math.inf, 12.0, 0.5]),
    start=st.tuples(st.floats(-1.5, 1.5), st.floats(-2.0, 2.0)),
)
def test_without_push_slope_or_moment_the_energy_never_grows(
    spec: dict[str, float],
    gains: list[tuple[float, float]],
    lim: float,
    start: tuple[float, float],
) -> None:
    """Nothing but the brakes acting: the kinetic energy ``m v^2 / 2 + I w^2 / 2`` (an
    independent measure of what the brakes do) never grows, whatever the imperfections."""
    plant = Plant(P, lim, **spec)
    s = PlantState(0.0, 0.0, 0.0, *start)
    t, e = 0.0, energy(s)
    for K_r, K_l in gains:
        for _ in range(10):
            t = plant.advance(s, K_r, K_l, lambda _t: 0.0, t, 5)
            e1 = energy(s)
            assert e1 <= e + 1e-12 * (1.0 + e)
            e = e1
