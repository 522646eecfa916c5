"""The plant's RK4 against closed-form solutions of eq. (9), and the ideal plant (every
imperfection at its default) against a reference copy of its integration, bit for bit."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from testkit import PAPER_WALKER

from walkerd.control.model import WalkerParams, derivative
from walkerd.sim.force import PaperForce, PushPullPush, StepForce, TableForce
from walkerd.sim.plant import G, Plant, PlantState
from walkerd.sim.scenario import PlantSpec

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


def reference_rk4(
    p: WalkerParams,
    lim: float,
    s: PlantState,
    K_r: float,
    K_l: float,
    force: Callable[[float], float],
    t0: float,
    steps: int,
    slip: tuple[float, float] = (0.0, 0.0),
    slope: tuple[float, float] = (0.0, 0.0),
) -> None:
    """The ideal plant's integration as it was before the imperfections (a reference copy):
    RK4 of eq. (9) with :func:`derivative`, the wheel angles from the same stages, the brake
    statistics of eq. (7) at each step's end."""
    h, c = 1e-3, 1e-3 / 6.0
    x, y, th, v, w = s.x, s.y, s.theta, s.v, s.w

    def push(f: float, th: float) -> float:
        if not slope[0]:
            return f
        return f + -(p.m * G * math.sin(slope[0])) * math.cos(th - slope[1])

    for i in range(steps):
        t = t0 + h * i
        f0, fm, f1 = force(t), force(t + 0.5 * h), force(t + h)
        k1 = derivative(th, v, w, K_r, K_l, push(f0, th), p, lim)
        th2, v2, w2 = th + 0.5 * h * k1[2], v + 0.5 * h * k1[3], w + 0.5 * h * k1[4]
        k2 = derivative(th2, v2, w2, K_r, K_l, push(fm, th2), p, lim)
        th3, v3, w3 = th + 0.5 * h * k2[2], v + 0.5 * h * k2[3], w + 0.5 * h * k2[4]
        k3 = derivative(th3, v3, w3, K_r, K_l, push(fm, th3), p, lim)
        th4, v4, w4 = th + h * k3[2], v + h * k3[3], w + h * k3[4]
        k4 = derivative(th4, v4, w4, K_r, K_l, push(f1, th4), p, lim)
        x += c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        y += c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        ds = c * (v + 2.0 * v2 + 2.0 * v3 + v4)
        dth = c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        s.wheel_r += (1.0 - slip[0]) * (ds + p.b * dth) / p.r
        s.wheel_l += (1.0 - slip[1]) * (ds - p.b * dth) / p.r
        th += dth
        v += c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        w += c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
        wr, wl = (v + p.b * w) / p.r, (v - p.b * w) / p.r
        tr, tl = min(max(-K_r * wr, -lim), lim), min(max(-K_l * wl, -lim), lim)
        for om, tau in ((wr, tr), (wl, tl)):
            if om > 0:
                s.max_forward_torque = max(s.max_forward_torque, tau)
        s.max_brake_power = max(s.max_brake_power, tr * wr, tl * wl)
    s.x, s.y, s.theta, s.v, s.w = x, y, th, v, w


STATE_FIELDS = ("x", "y", "theta", "v", "w", "wheel_r", "wheel_l")
STATS = ("max_forward_torque", "max_brake_power")


@pytest.mark.parametrize(
    ("slip", "slope"),
    [((0.0, 0.0), (0.0, 0.0)), ((0.1, -0.05), (0.0, 0.0)), ((0.02, 0.0), (0.08, 2.0))],
)
def test_default_imperfections_are_todays_plant_bit_for_bit(
    slip: tuple[float, float], slope: tuple[float, float]
) -> None:
    """Every new ``PlantSpec`` key at its default (directly and through ``from_spec``):
    the trace, the encoder angles and the brake statistics equal the reference copy of
    today's integration exactly, with a saturating torque limit, a varying push, gains
    changed between calls (the simulator's zero-order hold) and an advance of one step (the
    emulator's); the torques are eq. (7)'s exactly; the actual gains are the command."""
    lim = 3.0
    spec = PlantSpec(
        m=P.m,
        I=P.I,
        slip_r=slip[0],
        slip_l=slip[1],
        slope_rad=slope[0],
        slope_heading_rad=slope[1],
    )
    plants = (
        Plant(
            P, lim, slip_r=slip[0], slip_l=slip[1], slope_rad=slope[0], slope_heading_rad=slope[1]
        ),
        Plant.from_spec(P, lim, spec),
    )
    force = PaperForce(12.0, 0.3)
    schedule = [(0.05, 0.4, 250), (2.0, 1.5, 250), (0.3, 0.0, 1), (0.12, 0.12, 1500)]
    ref = PlantState(0.0, 0.0, 0.4, 0.3, -0.05)
    t, saturated = 0.0, False
    states = [PlantState(0.0, 0.0, 0.4, 0.3, -0.05) for _ in plants]
    for K_r, K_l, n in schedule:
        saturated |= K_r * (ref.v + P.b * ref.w) / P.r > lim
        reference_rk4(P, lim, ref, K_r, K_l, force, t, n, slip, slope)
        for plant, s in zip(plants, states, strict=True):
            assert plant.advance(s, K_r, K_l, force, t, n) == t + 1e-3 * n
            assert (s.Ka_r, s.Ka_l) == (K_r, K_l)
            for f in (*STATE_FIELDS, *STATS):
                assert getattr(s, f) == getattr(ref, f), f
            tr = min(max(-K_r * (s.v + P.b * s.w) / P.r, -lim), lim)
            tl = min(max(-K_l * (s.v - P.b * s.w) / P.r, -lim), lim)
            assert plant.torques(K_r, K_l, s.v, s.w) == (tr, tl)
            assert plant.applied_torques(s) == (tr, tl)
        t += 1e-3 * n
    assert saturated  # the torque limit was reached
    assert plants[0] == plants[1]


def test_from_spec_maps_every_key() -> None:
    """``from_spec`` takes the spec's mass, inertia and every imperfection, and keeps the
    model's radius and half track; without ``m``, ``I`` the model's."""
    spec = PlantSpec(
        m=60.0,
        I=9.0,
        slip_r=0.1,
        slip_l=-0.1,
        slope_rad=0.1,
        slope_heading_rad=1.0,
        r_scale_r=1.1,
        r_scale_l=0.9,
        b_scale=1.2,
        brake_gain_r=1.5,
        brake_gain_l=0.5,
        brake_lag_s=0.05,
        push_offset_m=0.2,
        yaw_moment_Nm=-3.0,
    )
    plant = Plant.from_spec(P, 7.0, spec, h=2e-3)
    assert plant.params == WalkerParams(m=60.0, I=9.0, r=P.r, b=P.b)
    assert (plant.torque_max, plant.h) == (7.0, 2e-3)
    for key in (
        "slip_r",
        "slip_l",
        "slope_rad",
        "slope_heading_rad",
        "r_scale_r",
        "r_scale_l",
        "b_scale",
        "brake_gain_r",
        "brake_gain_l",
        "brake_lag_s",
        "push_offset_m",
        "yaw_moment_Nm",
    ):
        assert getattr(plant, key) == getattr(spec, key), key
    assert plant.radii == (P.r * 1.1, P.r * 0.9) and plant.half_track == P.b * 1.2
    assert Plant.from_spec(P, 7.0, PlantSpec()) == Plant(P, 7.0)
