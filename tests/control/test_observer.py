"""The disturbance observer (walkerd.control.observer) against eq. (9) integrated forward here,
with a known extra force ``d_F`` along the heading and yaw moment ``d_M``:

    m v' = F - T_r - T_l + d_F,    I w' = b (T_l - T_r) + d_M,    T = K th' / r   (eq. 7)

(RK4, 1 ms steps; the gains and the push held over each 10 ms sample step, as the observer
assumes). Then: convergence within a tolerance derived from the trapezoid rule the observer
integrates the brakes' impulse with, the first-order time constant, no learning while not
moving, a gap starting a new window, the bounds, finite for any finite plausible input,
``elapsed``'s rounding; and the estimate entering eq. (13) (``contact_forces``' ``M``,
``algorithm1``'s ``offset`` and ``M``) against the same forward model."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from walkerd.control.algorithm1 import Planner, Reason, algorithm1
from walkerd.control.flatness import contact_forces
from walkerd.control.model import State, WalkerParams
from walkerd.control.observer import Disturbance, ObserverParams
from walkerd.control.records import evolve
from walkerd.control.shaping import clamp, elapsed

WP = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.34)  # Section V
OP = ObserverParams(tau=1.5, max_force=60.0, max_moment=15.0)  # the config's defaults
DT = 0.01  # sample period, s
SUB = 10  # RK4 steps per sample


@dataclass(frozen=True)
class Sample:
    t: float
    v: float
    w: float
    F: float
    K: tuple[float, float]  # the gains held over the step ending at t
    slope: tuple[float, float] = (0.0, 0.0)  # max |d(T_r + T_l)/dt|, |b d(T_l - T_r)/dt| over it


def accel(
    v: float, w: float, F: float, K: tuple[float, float], d_F: float, d_M: float
) -> tuple[float, float]:
    """Eq. (9) with the brake law (7) and the disturbances: ``(v', w')``."""
    T_r = K[0] * (v + WP.b * w) / WP.r / WP.r
    T_l = K[1] * (v - WP.b * w) / WP.r / WP.r
    return (F - T_r - T_l + d_F) / WP.m, (WP.b * (T_l - T_r) + d_M) / WP.I


def slopes(v_dot: float, w_dot: float, K: tuple[float, float]) -> tuple[float, float]:
    """How fast the brakes' force and moment change, N/s and N m/s: with K held,
    ``dT/dt = K (v' +- b w') / r^2``."""
    dr = K[0] * (v_dot + WP.b * w_dot) / WP.r**2
    dl = K[1] * (v_dot - WP.b * w_dot) / WP.r**2
    return abs(dr + dl), WP.b * abs(dl - dr)


def walk(
    d_F: float,
    d_M: float,
    seconds: float,
    push: Callable[[float], float],
    gains: Callable[[float], tuple[float, float]],
    v0: float = 0.3,
    w0: float = 0.0,
    t0: float = 0.0,
) -> Iterator[Sample]:
    """Samples every DT of the walker pushed by ``push(t)`` and braked with ``gains(t)``,
    both held over each sample step (evaluated at its start), with the largest rates of
    change of the brakes' force and moment within each step."""
    v, w = v0, w0
    yield Sample(t0, v, w, push(t0), gains(t0))
    h = DT / SUB
    for k in range(1, round(seconds / DT) + 1):
        ts = t0 + (k - 1) * DT
        F, K = push(ts), gains(ts)
        sl = slopes(*accel(v, w, F, K, d_F, d_M), K)
        for _ in range(SUB):
            a1 = accel(v, w, F, K, d_F, d_M)
            a2 = accel(v + 0.5 * h * a1[0], w + 0.5 * h * a1[1], F, K, d_F, d_M)
            a3 = accel(v + 0.5 * h * a2[0], w + 0.5 * h * a2[1], F, K, d_F, d_M)
            a4 = accel(v + h * a3[0], w + h * a3[1], F, K, d_F, d_M)
            v += h / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
            w += h / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
            s2 = slopes(*accel(v, w, F, K, d_F, d_M), K)
            sl = (max(sl[0], s2[0]), max(sl[1], s2[1]))
        yield Sample(t0 + k * DT, v, w, F, K, sl)


def observe(
    samples: Iterator[Sample] | list[Sample],
    d: Disturbance | None = None,
    op: ObserverParams = OP,
    moving: bool = True,
) -> Disturbance:
    d = Disturbance() if d is None else d
    for s in samples:
        d = d.update(s.t, s.v, s.w, s.F, moving, s.K, WP, op)
    return d


def steady(
    d_F: float, K: tuple[float, float] = (0.07, 0.07), v: float = 0.25
) -> Callable[[float], float]:
    """A push that holds the walker at ``v`` (m/s), straight, against K and d_F (constant
    speeds: the observer's integral is then exact): ``F = T_r + T_l - d_F``."""
    T = (K[0] + K[1]) * v / WP.r**2
    return lambda t: T - d_F


def varying_gains(t: float) -> tuple[float, float]:
    """Replans every 0.25 s, the gains switching between three pairs."""
    return [(0.06, 0.09), (0.09, 0.06), (0.07, 0.075)][int(t / 0.25 + 1e-9) % 3]


def varying_push(t: float) -> float:
    return 10.0 + 2.0 * math.sin(2.0 * math.pi * t / 1.3)


# -- convergence ------------------------------------------------------------------------------


@pytest.mark.parametrize(("d_F", "d_M"), [(-4.0, 0.8), (3.0, -1.5), (0.0, 0.0)])
def test_estimate_converges_to_the_true_disturbance(d_F: float, d_M: float) -> None:
    """30 s of walking with a varying push and gains switching every 0.25 s.

    The observer integrates ``T = K th' / r`` over each sample step by the trapezoid rule on
    the speeds (exact for the push, held over the step). For a function whose slope is at
    most ``L`` the trapezoid rule over a step ``h`` errs by at most ``L h^2 / 4``, so each
    window's value (its impulse over its span) is within ``L h / 4`` of the truth (``L``:
    the largest slope over the walk, 10 % added for sampling it every 1 ms), and the
    low-pass, a convex combination of the windows and of its start 0, leaves at most
    ``|d| exp(-30 s / tau)`` of that start besides."""
    samples = list(walk(d_F, d_M, 30.0, varying_push, varying_gains))
    L_F = 1.1 * max(s.slope[0] for s in samples)
    L_M = 1.1 * max(s.slope[1] for s in samples)
    residual = math.exp(-30.0 / OP.tau)
    tol_F = DT * L_F / 4.0 + abs(d_F) * residual + 1e-9
    tol_M = DT * L_M / 4.0 + abs(d_M) * residual + 1e-9
    assert all(s.v > 0.1 for s in samples)  # walking throughout
    d = observe(samples)
    assert d.windows >= 30.0 / OP.window_s - 1
    assert d.force == pytest.approx(d_F, abs=tol_F)
    assert d.moment == pytest.approx(d_M, abs=tol_M)
    assert tol_F < 0.05 and tol_M < 0.02  # the bound is a useful one


def test_estimate_is_wrong_without_the_disturbance_in_the_data() -> None:
    """The convergence test can fail: data made with d_F = 0 do not give d_F = -4."""
    d = observe(walk(0.0, 0.0, 30.0, varying_push, varying_gains))
    assert abs(d.force - -4.0) > 3.9 and abs(d.moment - 0.8) > 0.79


# -- the time constant ------------------------------------------------------------------------


@pytest.mark.parametrize("tau", [0.5, 1.5, 6.0])
def test_each_window_moves_the_estimate_by_1_minus_exp_span_over_tau(tau: float) -> None:
    """Constant speeds (exact integral): after n windows of span s the estimate is
    ``d (1 - exp(-n s / tau))``; the windows close at the first sample ``window_s`` after
    their start."""
    op = ObserverParams(tau=tau, max_force=60.0, max_moment=15.0)
    d_F, K = 5.0, (0.07, 0.07)
    span = math.ceil(op.window_s / DT - 1e-9) * DT
    d = Disturbance()
    samples = list(walk(d_F, 0.0, 2.0, steady(d_F, K), lambda t: K, v0=0.25))
    for k, s in enumerate(samples):
        d = d.update(s.t, s.v, s.w, s.F, True, s.K, WP, op)
        n = int(k * DT / span + 1e-9)
        assert d.windows == n
        assert d.force == pytest.approx(d_F * (1.0 - math.exp(-n * span / tau)), rel=1e-9)
        assert d.moment == pytest.approx(0.0, abs=1e-9)


# -- when it learns ---------------------------------------------------------------------------


def test_does_not_learn_while_not_moving() -> None:
    """Samples flagged not moving (standing, or no push) change nothing, whatever they say."""
    learnt = observe(walk(-4.0, 0.8, 10.0, varying_push, varying_gains))
    junk = [
        Sample(10.0 + 0.01 * k, 0.3 * (k % 3), 0.2 * (-1) ** k, 50.0, (5.0, 0.0))
        for k in range(1, 300)
    ]
    d = observe(junk, learnt, moving=False)
    assert (d.force, d.moment, d.windows) == (learnt.force, learnt.moment, learnt.windows)
    # Standing from the start: nothing learnt at all.
    d = observe(junk, moving=False)
    assert (d.force, d.moment, d.windows) == (0.0, 0.0, 0)


def test_a_gap_starts_a_new_window_keeping_the_estimate() -> None:
    """Learn d_F = 5 for 1 s at 0.25 m/s, then nothing for 0.6 s (> max_gap_s), then walk
    at 0.4 m/s with d_F = -2: the window does not span the gap (the speed change across it
    would be an impulse of m 0.15 m/s = 7.5 N s), the estimate is kept and moves on from
    there window by window."""
    K = (0.07, 0.07)
    d = observe(walk(5.0, 0.0, 1.0, steady(5.0, K), lambda t: K, v0=0.25))
    kept = d.force
    assert d.windows == 5
    assert kept == pytest.approx(5.0 * (1 - math.exp(-1.0 / OP.tau)), rel=1e-9)
    assert OP.max_gap_s < 0.6
    after = walk(-2.0, 0.0, 1.0, steady(-2.0, K, 0.4), lambda t: K, v0=0.4, t0=1.6)
    first = next(after)
    d = d.update(first.t, first.v, first.w, first.F, True, first.K, WP, OP)
    assert (d.force, d.moment, d.windows, d.t0) == (kept, 0.0, 5, 1.6)
    d = observe(after, d)
    a = 1.0 - math.exp(-0.2 / OP.tau)
    expect = kept
    for _ in range(5):
        expect += a * (-2.0 - expect)
    assert d.windows == 10
    assert d.force == pytest.approx(expect, rel=1e-9)


def test_the_sample_after_a_gap_opens_the_window() -> None:
    """Across a gap the speed jumps (a fault, the guidance not called): that jump is not
    integrated. Two runs that differ only before the gap give the same estimate after it."""
    K = (0.07, 0.07)
    after = list(walk(-2.0, 0.0, 1.0, steady(-2.0, K), lambda t: K, v0=0.25, t0=5.0))
    base = Disturbance(1.0, 0.5, windows=3)
    a = observe(after, base)
    # The same estimate with an open window that ended 0.6 s before the first sample after.
    b0 = base.update(4.3, 0.9, 0.3, 10.0, True, K, WP, OP)
    b0 = b0.update(4.4, 0.1, -0.3, 10.0, True, K, WP, OP)  # within a window, not closed
    assert b0.windows == 3
    b = observe(after, b0)
    assert (b.force, b.moment, b.windows) == (a.force, a.moment, a.windows)


def test_non_finite_input_starts_a_new_window_keeping_the_estimate() -> None:
    K = (0.07, 0.07)
    d = observe(walk(5.0, 0.0, 1.0, steady(5.0, K), lambda t: K, v0=0.25))
    for bad in (
        (1.01, math.nan, 0.0, 10.0),
        (1.01, 0.25, math.inf, 10.0),
        (1.01, 0.25, 0.0, -math.inf),
        (math.nan, 0.25, 0.0, 10.0),
    ):
        e = d.update(*bad, True, K, WP, OP)
        assert (e.force, e.moment, e.windows, e.t0) == (d.force, d.moment, d.windows, None)


# -- bounds and robustness --------------------------------------------------------------------


@pytest.mark.parametrize(("d_F", "d_M"), [(150.0, 40.0), (-150.0, -40.0)])
def test_estimate_is_bounded(d_F: float, d_M: float) -> None:
    """A disturbance beyond the bounds (a wall, a lifted wheel): the estimate stops at
    ``max_force`` and ``max_moment``, and reaches them. Data at constant speeds, straight:
    the push balances the brakes and ``d_F``; unequal gains make the brakes' moment
    ``b (T_l - T_r) = -d_M``."""
    v = 0.25
    dK = abs(d_M) / WP.b * WP.r**2 / v  # the gain difference of that moment
    K = (0.07 + dK, 0.07) if d_M > 0 else (0.07, 0.07 + dK)
    F = (K[0] + K[1]) * v / WP.r**2 - d_F
    d = Disturbance()
    for k in range(500):
        d = d.update(k * DT, v, 0.0, F, True, K, WP, OP)
        assert abs(d.force) <= OP.max_force and abs(d.moment) <= OP.max_moment
    assert d.force == math.copysign(OP.max_force, d_F)
    assert d.moment == math.copysign(OP.max_moment, d_M)


plausible = st.floats(-1e3, 1e3)


@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 2.0),  # time step, s (gaps included)
            plausible,  # v
            plausible,  # w
            st.floats(-1e4, 1e4),  # F
            st.booleans(),  # moving
            st.floats(0.0, 100.0),  # K_r
            st.floats(0.0, 100.0),  # K_l
        ),
        max_size=60,
    ),
    st.sampled_from([math.inf, 12.0]),
)
@settings(max_examples=300)
def test_finite_and_bounded_for_any_finite_plausible_input(steps: list, lim: float) -> None:
    op = ObserverParams(tau=1.5, max_force=60.0, max_moment=15.0, torque_max=lim)
    d, t = Disturbance(), 1000.0
    for dt, v, w, F, moving, K_r, K_l in steps:
        t += dt
        d = d.update(t, v, w, F, moving, (K_r, K_l), WP, op)
        assert math.isfinite(d.force) and abs(d.force) <= op.max_force
        assert math.isfinite(d.moment) and abs(d.moment) <= op.max_moment


@pytest.mark.parametrize(
    ("v", "w", "K", "lim"),
    [(1.7e308, 0.0, (0.0, 0.0), 12.0), (0.2, 1e308, (0.1, 0.1), math.inf)],
)
def test_extreme_finite_speed_does_not_poison_the_estimate(
    v: float, w: float, K: tuple[float, float], lim: float
) -> None:
    op = ObserverParams(tau=1.5, max_force=60.0, max_moment=15.0, torque_max=lim)
    d = Disturbance().update(0.0, 0.2, 0.0, 10.0, True, K, WP, op)
    d = d.update(0.25, v, w, 10.0, True, K, WP, op)
    # And a normal walk afterwards.
    for k in range(1, 100):
        d = d.update(0.25 + k * DT, 0.25, 0.0, 10.0, True, (0.07, 0.07), WP, op)
    assert math.isfinite(d.force) and math.isfinite(d.moment)


def test_extreme_finite_time_does_not_raise() -> None:
    d = Disturbance().update(-1e304, 0.2, 0.0, 10.0, True, (0.07, 0.07), WP, OP)
    d = d.update(1e304, 0.2, 0.0, 10.0, True, (0.07, 0.07), WP, OP)
    assert d.windows == 0


# -- timestamps rounded to 1 us ---------------------------------------------------------------


def test_timestamps_rounded_to_1us_give_the_same_estimate_bit_for_bit() -> None:
    """The sample times of a real loop (whole 0.1 ms steps from a clock origin, plus
    sub-microsecond noise) and the same times rounded to 1 us (a CAN log): the observer only
    uses time differences through ``elapsed``, so the two runs are identical."""
    origin = 12345.678901
    samples = list(walk(-4.0, 0.8, 5.0, varying_push, varying_gains))
    jitter = [((k * 37) % 11 - 5) * 1e-4 + ((k * 13) % 7 - 3) * 1e-7 for k in range(len(samples))]
    raw = [origin + s.t + j for s, j in zip(samples, jitter, strict=True)]
    a, b = Disturbance(), Disturbance()
    for s, t in zip(samples, raw, strict=True):
        a = a.update(t, s.v, s.w, s.F, True, s.K, WP, OP)
        b = b.update(round(t, 6), s.v, s.w, s.F, True, s.K, WP, OP)
        assert (a.force, a.moment, a.windows) == (b.force, b.moment, b.windows)
    assert a.windows > 10 and a.force != 0.0


# -- the estimate in eq. (13) -----------------------------------------------------------------


@given(
    st.floats(-5.0, 5.0),
    st.floats(-5.0, 5.0),
    st.floats(-50.0, 50.0),
    st.floats(-20.0, 20.0),
)
def test_contact_forces_solve_eq_9_with_the_moment(
    v_dot: float, w_dot: float, F: float, M: float
) -> None:
    T_r, T_l = map(float, contact_forces(np.asarray(v_dot), np.asarray(w_dot), F, WP, M))
    assert WP.m * v_dot == pytest.approx(F - T_r - T_l, abs=1e-9)
    assert WP.I * w_dot == pytest.approx(WP.b * (T_l - T_r) + M, abs=1e-9)


@pytest.mark.parametrize(("offset", "M"), [(-3.0, 0.0), (0.0, 1.2), (4.0, -0.9)])
def test_algorithm1_gains_give_the_plan_under_the_disturbance(
    planner: Planner, offset: float, M: float
) -> None:
    """The gains Algorithm 1 computes with ``offset`` and ``M``, applied to eq. (9) with
    that force and moment besides, give the plan's accelerations now; the gains of the
    undisturbed plan do not."""
    state = State(0.0, 0.0, 0.3, 0.25, 0.05)
    F, target = 10.0, (3.0 * math.cos(0.5), 3.0 * math.sin(0.5), 0.6)
    d = algorithm1(state, F, target, planner, offset, M)
    assert d.reason is Reason.GUIDING and d.plan is not None
    assert F + offset == d.plan.F and d.plan.M == M
    ev = d.plan.sample(0.0, planner.params)
    assert max(d.K_r, d.K_l) < planner.K_max  # not clipped
    v_dot, w_dot = accel(state.v, state.w, F, (d.K_r, d.K_l), offset, M)
    assert v_dot == pytest.approx(float(ev.v_dot), abs=1e-9)
    assert w_dot == pytest.approx(float(ev.w_dot), abs=1e-9)


def test_a_sample_within_the_window_integrates_and_keeps_the_rest() -> None:
    """A sample before the window is ``window_s`` long changes the impulses and the last
    sample only (mean speeds over the step, eq. 7 at the ground, the trapezoid of the push):
    the estimate, the window's start and the count are kept; it compares equal to the
    record made field by field."""
    K = (0.4, 0.2)
    d = Disturbance(1.5, -0.25, windows=2).update(3.0, 0.5, 0.1, 20.0, True, K, WP, OP)
    nxt = d.update(3.01, 0.52, 0.12, 21.0, True, K, WP, OP)
    vm, wm = 0.5 * (0.52 + 0.5), 0.5 * (0.12 + 0.1)
    wr, wl = (vm + WP.b * wm) / WP.r, (vm - WP.b * wm) / WP.r  # wheel speeds, rad/s
    T_r, T_l = K[0] * wr / WP.r, K[1] * wl / WP.r  # at the ground, N
    dt = 0.01
    impulse = (21.0 - T_r - T_l) * dt
    angular = WP.b * (T_l - T_r) * dt
    assert nxt == Disturbance(1.5, -0.25, 3.0, 0.5, 0.1, impulse, angular, 3.01, 0.52, 0.12, 2)
    assert nxt.update(3.01, 9.0, 9.0, 99.0, True, K, WP, OP) is nxt  # the same instant again


@given(
    st.floats(-3.0, 3.0),
    st.floats(-2.0, 2.0),
    st.floats(-200.0, 200.0),
    st.tuples(st.floats(0.0, 80.0), st.floats(0.0, 80.0)),
    st.sampled_from((math.inf, 5.0, 0.5)),
)
def test_an_open_window_step_is_the_plain_one(
    v: float, w: float, F: float, K: tuple[float, float], torque_max: float
) -> None:
    """A sample that keeps the window open (the torques clamped and the record copied,
    written out) is what :func:`clamp` and :func:`evolve` made, bit for bit."""
    op = ObserverParams(1.5, 60.0, 15.0, torque_max=torque_max)
    d = Disturbance(1.0, -0.5, 0.0, 0.4, 0.1, 2.0, -1.0, 0.05, 0.5, 0.2, 3)
    got = d.update(0.06, v, w, F, True, K, WP, op)
    r, b = WP.r, WP.b
    vm, wm = 0.5 * (v + d.v), 0.5 * (w + d.w)
    wr, wl = (vm + b * wm) / r, (vm - b * wm) / r
    T_r = clamp(K[0] * wr, -torque_max, torque_max) / r
    T_l = clamp(K[1] * wl, -torque_max, torque_max) / r
    dt = elapsed(0.06, 0.05)
    want = evolve(
        d,
        impulse=d.impulse + (F - T_r - T_l) * dt,
        angular=d.angular + b * (T_l - T_r) * dt,
        t=0.06,
        v=v,
        w=w,
    )
    assert type(got) is Disturbance and got.__dict__ == want.__dict__
    assert list(got.__dict__) == list(want.__dict__)
