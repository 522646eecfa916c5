"""The localiser (walkerd.control.localiser) against eq. (8) and plane kinematics: the wheel
step inverts eq. (8) per wheel (each wheel its own radius), a straight walk's pose is the
start plus the distance along the heading, the speeds are the mean over the wheel window,
and ``w`` is the gyro's (bias-corrected) while the gyro is fresh."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from walkerd.config import WalkerConfig
from walkerd.control.estimator import (
    Advance,
    Encoders,
    Estimate,
    MotionLimits,
    StuckWatch,
    advance,
    implausible,
)
from walkerd.control.localiser import Localiser, Wheels
from walkerd.control.model import WalkerParams, body_speeds
from walkerd.control.odometry import Odometry
from walkerd.control.records import evolve
from walkerd.daemon.env import fusion_params

FP = fusion_params(WalkerConfig())
GEO = Wheels(r_r=0.0616, r_l=0.0631, b=0.347)  # a calibrated walker: radii 2.4 % apart
DT = 0.01  # the encoder and gyro period, s


def turns(ds: float, dth: float, geo: Wheels = GEO) -> tuple[float, float]:
    """Eq. (8) per wheel, integrated: the wheel turns (rad) of a step ``ds`` (m), ``dth``
    (rad): each wheel's ground distance ``ds +- b dth`` over its own radius."""
    return (ds + geo.b * dth) / geo.r_r, (ds - geo.b * dth) / geo.r_l


@given(
    st.floats(0.03, 0.1),
    st.floats(0.03, 0.1),
    st.floats(0.2, 0.5),
    st.floats(-0.05, 0.05),
    st.floats(-0.2, 0.2),
)
def test_wheel_step_inverts_eq_8_per_wheel(
    r_r: float, r_l: float, b: float, ds: float, dth: float
) -> None:
    geo = Wheels(r_r, r_l, b)
    got = geo.step(*turns(ds, dth, geo))
    assert got == pytest.approx((ds, dth), abs=1e-12)


def test_one_wheel_turning_pivots_about_the_other() -> None:
    """The right wheel turns 1 rad, the left stands: the axle centre moves half the right
    wheel's ground distance and the walker turns left by it over the track."""
    ds, dth = GEO.step(1.0, 0.0)
    assert ds == pytest.approx(GEO.r_r / 2, rel=1e-15)
    assert dth == pytest.approx(GEO.r_r / (2 * GEO.b), rel=1e-15)
    ds, dth = GEO.step(0.0, 1.0)
    assert (ds, dth) == pytest.approx((GEO.r_l / 2, -GEO.r_l / (2 * GEO.b)), rel=1e-15)


def feed_walk(
    loc: Localiser,
    s: Callable[[float], float],
    heading: Callable[[float], float],
    seconds: float,
    gyro: Callable[[float], float] | None = None,
    gyro_fresh: bool = False,
) -> Localiser:
    """Wheel samples every DT of a walk whose distance is ``s(t)`` and heading change
    ``heading(t)`` (the wheel angles accumulated, eq. (8) per wheel); with ``gyro(t)`` also a
    gyro sample (its rate over the DT before) ahead of each wheel sample."""
    for k in range(round(seconds / DT) + 1):
        t = k * DT
        if gyro is not None and k > 0:
            loc = loc.gyro(t, gyro(t), DT)
        loc = loc.wheels(t, *turns(s(t), heading(t)), gyro_fresh)
    return loc


def test_straight_walk_pose() -> None:
    """10 s at 0.25 m/s from (1, 2, 0.5) with unequal wheel radii (the wheels turn at
    different rates and the walker still goes straight): 2.5 m along the heading."""
    start = (1.0, 2.0, 0.5)
    loc = Localiser.start(start, GEO, FP)
    loc = feed_walk(loc, lambda t: 0.25 * t, lambda t: 0.0, 10.0)
    p = loc.pose
    assert (p.x, p.y, p.theta) == pytest.approx(
        (1.0 + 2.5 * math.cos(0.5), 2.0 + 2.5 * math.sin(0.5), 0.5), abs=1e-9
    )
    # With the gyro fresh and reading no turn: the same pose.
    loc = feed_walk(
        Localiser.start(start, GEO, FP),
        lambda t: 0.25 * t,
        lambda t: 0.0,
        10.0,
        gyro=lambda t: 0.0,
        gyro_fresh=True,
    )
    assert (loc.pose.x, loc.pose.y, loc.pose.theta) == pytest.approx((p.x, p.y, p.theta), abs=1e-9)


def test_arc_walk_pose_is_on_the_circle() -> None:
    """0.2 m/s turning at 0.1 rad/s for 15 s (1.5 rad): the pose on the circle of radius 2 m.
    Each step goes its arc length ``ds`` along the chord's direction (the mid-step heading),
    ``ds - 2 R sin(dth / 2) ~ ds dth^2 / 24`` too far: at most ``L dth^2 / 24`` over the walk
    (half as much again allowed); the heading is exact."""
    v, w, T = 0.2, 0.1, 15.0
    start = Localiser.start((0.0, 0.0, 0.0), GEO, FP)
    loc = feed_walk(start, lambda t: v * t, lambda t: w * t, T)
    Rc = v / w
    tol = 1.5 * v * T * (w * DT) ** 2 / 24
    assert loc.pose.x == pytest.approx(Rc * math.sin(w * T), abs=tol)
    assert loc.pose.y == pytest.approx(Rc * (1 - math.cos(w * T)), abs=tol)
    assert loc.pose.theta == pytest.approx(w * T, abs=1e-12)


# -- speeds -----------------------------------------------------------------------------------


def test_speeds_are_the_mean_over_the_wheel_window() -> None:
    """Accelerating (s = 0.1 t + 0.05 t^2) while turning at a rate growing linearly
    (heading 0.02 t^2): over the last ``window`` steps the mean speeds are those at the
    window's middle, ``window / 2`` steps back (exact for quadratics)."""
    s = lambda t: 0.1 * t + 0.05 * t * t  # noqa: E731
    h = lambda t: 0.02 * t * t  # noqa: E731
    for window in (1, 4, 8):
        loc = Localiser.start((0.0, 0.0, 0.0), GEO, FP, window=window)
        loc = feed_walk(loc, s, h, 2.0)
        v, w = loc.speeds(gyro_fresh=False)
        mid = 2.0 - window * DT / 2
        assert v == pytest.approx(0.1 + 0.1 * mid, rel=1e-9)
        assert w == pytest.approx(0.04 * mid, rel=1e-9)
        assert loc.state(gyro_fresh=False)[3:] == (v, w)


def test_speeds_before_a_full_window_and_without_samples() -> None:
    loc = Localiser.start((0.0, 0.0, 0.0), GEO, FP, window=4)
    assert loc.speeds(False) == (0.0, 0.0)
    loc = loc.wheels(0.0, *turns(0.0, 0.0), False)
    assert loc.speeds(False) == (0.0, 0.0)  # one sample: no speed yet
    loc = loc.wheels(0.02, *turns(0.006, 0.0), False)
    assert loc.speeds(False) == pytest.approx((0.3, 0.0), rel=1e-12)  # over what there is


def test_gyro_rate_is_used_when_fresh() -> None:
    """The wheels say 0.05 rad/s (slipping), the gyro 0.12: ``w`` is the gyro's while it is
    fresh, the wheels' when not; the heading integrates the gyro."""
    loc = feed_walk(
        Localiser.start((0.0, 0.0, 0.0), GEO, FP),
        lambda t: 0.25 * t,
        lambda t: 0.05 * t,
        5.0,
        gyro=lambda t: 0.12,
        gyro_fresh=True,
    )
    v, w = loc.speeds(gyro_fresh=True)
    assert v == pytest.approx(0.25, rel=1e-9)
    assert w == pytest.approx(0.12, rel=1e-12)
    assert loc.speeds(gyro_fresh=False)[1] == pytest.approx(0.05, rel=1e-9)
    assert loc.pose.theta == pytest.approx(0.12 * 5.0, rel=1e-9)


def test_gyro_rate_is_the_mean_of_the_window() -> None:
    loc = Localiser.start((0.0, 0.0, 0.0), GEO, FP, window=4)
    for k, rate in enumerate([0.3, 0.3, 0.0, 0.0, 0.1, 0.1]):
        loc = loc.gyro(0.01 * (k + 1), rate, DT)
    assert loc.speeds(gyro_fresh=True)[1] == pytest.approx(0.05, rel=1e-12)  # (0 0 .1 .1) / 4
    assert loc.gyro_rate() == loc.speeds(gyro_fresh=True)[1]


def test_the_estimates_state_takes_the_gyro_rate_when_fresh() -> None:
    """:meth:`Estimate.state`: the fused pose, the odometry's ``v``, and ``w`` the gyro's
    (:meth:`Localiser.gyro_rate`, as :meth:`Localiser.speeds` has it) while it is fresh."""
    loc = Localiser.start((0.0, 0.0, 0.0), GEO, FP, window=4)
    est = Estimate.start((0.0, 0.0, 0.0), (0, 0), loc)
    assert est.state(True) == est.odometry.state()  # (no gyro sample yet: the odometry's w)
    for k, rate in enumerate([0.3, 0.0, 0.1, 0.1, 0.2]):
        est = est.with_fused(est.fused.gyro(0.01 * (k + 1), rate, DT))
    f = est.fused
    assert f is not None
    s = est.state(gyro_fresh=True)
    assert s == (f.pose.x, f.pose.y, f.pose.theta, est.odometry.v, f.speeds(True)[1])
    assert est.state(gyro_fresh=False)[4] == est.odometry.w


def test_gyro_rate_is_bias_corrected() -> None:
    """Standing 3 s with the gyro reading its bias 0.01 rad/s (the bias is learnt, to its
    sigma), then turning at 0.1 rad/s: ``w`` is the rate read minus the bias estimate."""
    bias, loc = 0.01, Localiser.start((0.0, 0.0, 0.0), GEO, FP)
    for k in range(301):
        t = k * DT
        if k:
            loc = loc.gyro(t, bias, DT)
        loc = loc.wheels(t, 0.0, 0.0, True)
    sigma = math.sqrt(loc.pose.bias_var)
    assert loc.pose.bias == pytest.approx(bias, abs=3 * sigma + 1e-12)
    for k in range(1, 5):
        loc = loc.gyro(3.0 + k * DT, 0.1 + bias, DT)
    w = loc.speeds(gyro_fresh=True)[1]
    assert w == pytest.approx(0.1 + bias - loc.pose.bias, rel=1e-12)
    assert w == pytest.approx(0.1, abs=3 * sigma + 1e-12)


def test_restart_wheels_takes_the_next_sample_as_a_baseline() -> None:
    """A new encoder baseline (a node restart: the angles restart at 0): no jump in pose."""
    loc = feed_walk(Localiser.start((0.0, 0.0, 0.0), GEO, FP), lambda t: 0.25 * t, lambda t: 0.0, 1)
    x = loc.pose.x
    loc = loc.restart_wheels().wheels(1.01, 0.0, 0.0, False)
    assert loc.pose.x == x
    loc = loc.wheels(1.02, *turns(0.0025, 0.0), False)
    assert loc.pose.x == pytest.approx(x + 0.0025, abs=1e-12)


def test_a_fix_moves_the_pose() -> None:
    loc = Localiser.start((0.0, 0.0, 0.0), GEO, FP, sigma_xy=0.5, sigma_theta=0.1)
    loc2, out = loc.fix(0.3, -0.2, 0.05, 0.01, 0.01)
    assert out.accepted
    assert (loc2.pose.x, loc2.pose.y) == pytest.approx((0.3, -0.2), abs=1e-3)
    assert loc2.wheels_seen == loc.wheels_seen and loc2.geometry == loc.geometry


def test_a_known_bias_corrects_the_gyro_rate_at_once() -> None:
    """A resume keeps the bias learnt standing: ``w`` is the rate read minus it, the
    heading integrates the corrected rate, the pose is unchanged by it."""
    loc = Localiser.start((1.0, 2.0, 0.3), GEO, FP).with_bias(0.02, 0.001)
    assert loc.pose.bias == 0.02 and loc.pose.bias_var == pytest.approx(1e-6)
    assert loc.pose.pose() == (1.0, 2.0, 0.3)
    for k in range(1, 101):
        loc = loc.gyro(k * DT, 0.12, DT)
    assert loc.speeds(gyro_fresh=True)[1] == pytest.approx(0.10, rel=1e-12)
    assert loc.pose.theta == pytest.approx(0.3 + 0.10 * 1.0, rel=1e-12)
    assert loc.with_bias(math.nan, 0.001).pose == loc.pose


# -- the hot path's written-out steps against the plain ones they replace ---------------------

_COUNTS = st.integers(0, (1 << 24) - 1)


def _delta(new: int, old: int) -> int:
    """A 24-bit wrapping counter's signed difference (the DBC's ``Signal.delta``)."""
    d = (new - old) % (1 << 24)
    return d - (1 << 24) if d >= 1 << 23 else d


ENC = Encoders(4096, 0.01, 4, _delta, scale=(GEO.r_r / 0.0616, GEO.r_l / 0.0616))
WP = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.347)
LIM = MotionLimits.at_ground(3.0, 5.0, 0.6, 0.0616, 0.347)


def plain_update(
    est: Estimate, counts: tuple[int, int], periods: int, t: float, gyro_fresh: bool
) -> Estimate:
    """:meth:`Estimate.update` as it was: through the records' ``__init__`` and the model's
    :func:`body_speeds`."""
    k = 2.0 * math.pi / ENC.counts_per_rev
    wr = est.odometry.wheel_r + ENC.delta(counts[0], est.counts[0]) * k * ENC.scale[0]
    wl = est.odometry.wheel_l + ENC.delta(counts[1], est.counts[1]) * k * ENC.scale[1]
    seq = est.seq + periods
    history = (*est.history, (seq, wr, wl))[-(ENC.window + 1) :]
    s0, r0, l0 = history[0]
    dt = (seq - s0) * ENC.period
    v, w = body_speeds((wr - r0) / dt, (wl - l0) / dt, WP) if dt > 0 else (0.0, 0.0)
    o = est.odometry
    dr, dl = wr - o.wheel_r, wl - o.wheel_l
    ds = 0.5 * WP.r * (dr + dl)
    dth = 0.5 * WP.r * (dr - dl) / WP.b
    mid = o.theta + 0.5 * dth
    odo = Odometry(o.x + ds * math.cos(mid), o.y + ds * math.sin(mid), o.theta + dth, v, w, wr, wl)
    fused = est.fused
    if fused is not None:
        fused = plain_wheels(fused, t, wr, wl, gyro_fresh)
    return Estimate(odo, counts, seq, history, fused)


def plain_wheels(
    loc: Localiser, t: float, angle_r: float, angle_l: float, fresh: bool
) -> Localiser:
    """:meth:`Localiser.wheels` as it was (:meth:`Wheels.step`, :func:`evolve`)."""
    seen = (*loc.wheels_seen, (t, angle_r, angle_l))[-(loc.window + 1) :]
    if not loc.wheels_seen:
        return evolve(loc, wheels_seen=seen, theta_wheels=loc.pose.theta)
    _, r0, l0 = loc.wheels_seen[-1]
    ds, dth = loc.geometry.step(angle_r - r0, angle_l - l0)
    turned = loc.pose.theta - loc.theta_wheels
    est = loc.pose.odometry(ds, dth, t, fresh, loc.params, turned)
    return evolve(loc, pose=est, wheels_seen=seen, theta_wheels=est.theta)


def plain_implausible(est: Estimate, counts: tuple[int, int], periods: int) -> str | None:
    """:func:`implausible` as it was (through :meth:`Estimate.last_step`)."""
    n = max(periods, 1)
    dt = n * ENC.period
    dr, dl = est.step_angles(counts, ENC)
    rates = (dr / dt, dl / dt)
    q = ENC.quantum
    if max(map(abs, rates)) > LIM.max_rate + q / dt:
        return "speed"
    last = est.last_step(ENC)
    if last is None:
        return None
    (pr, pl), pn = last
    allow = LIM.max_accel * 0.5 * (n + pn) * ENC.period + q / dt + q / (pn * ENC.period)
    if max(abs(rates[0] - pr), abs(rates[1] - pl)) > allow:
        return "acceleration"
    return None


def same(a: object, b: object) -> bool:
    """The same record, field by field and type by type (floats bit for bit)."""
    if type(a) is not type(b):
        return False
    if hasattr(a, "__dataclass_fields__"):
        return a.__dict__.keys() == b.__dict__.keys() and all(
            same(a.__dict__[k], b.__dict__[k]) for k in a.__dict__
        )
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))  # type: ignore[arg-type]
    if isinstance(a, float):
        return math.copysign(1.0, a) == math.copysign(1.0, b) and (  # type: ignore[arg-type]
            a == b or (math.isnan(a) and math.isnan(b))  # type: ignore[arg-type]
        )
    return a == b


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(-40, 40), st.integers(-40, 40), st.integers(1, 20), st.booleans()),
        min_size=1,
        max_size=12,
    ),
    st.tuples(_COUNTS, _COUNTS),
    st.booleans(),
    st.booleans(),
)
def test_the_written_out_steps_are_the_plain_ones(
    steps: list[tuple[int, int, int, bool]],
    start: tuple[int, int],
    fused: bool,
    pushed: bool,
) -> None:
    """Estimate.update, implausible, StuckWatch.update (with and without what the caller
    has already computed) give what the plain code gave, bit for bit, step after step."""
    loc = Localiser.start((1.0, -2.0, 0.4), GEO, FP, 4).wheels(0.0, 0.0, 0.0, False)
    est = Estimate.start((1.0, -2.0, 0.4), start, loc if fused else None)
    ref = est
    watch = StuckWatch.start(start)
    counts = start
    t = 0.0
    for dr, dl, periods, fresh in steps:
        counts = ((counts[0] + dr * periods) % (1 << 24), (counts[1] + dl * periods) % (1 << 24))
        t += periods * ENC.period
        angles = est.step_angles(counts, ENC)
        assert implausible(est, counts, periods, ENC, LIM) == plain_implausible(
            est, counts, periods
        )
        assert implausible(est, counts, periods, ENC, LIM, angles) == plain_implausible(
            est, counts, periods
        )
        moved = watch.moved(counts, ENC)
        after = watch.update(counts, angles, pushed, ENC)
        assert same(watch.update(counts, angles, pushed, ENC, moved), after)
        mr, ml = moved
        plain = StuckWatch(
            (counts[0] if mr else watch.anchor[0], counts[1] if ml else watch.anchor[1]),
            (
                0.0 if mr else watch.travel[0] + (abs(angles[1]) if pushed else 0.0),
                0.0 if ml else watch.travel[1] + (abs(angles[0]) if pushed else 0.0),
            ),
        )
        assert same(after, plain)
        watch = after
        new = est.update(counts, periods, ENC, WP, t, fresh)
        assert same(new, plain_update(ref, counts, periods, t, fresh))
        assert same(est.update(counts, periods, ENC, WP, t, fresh, angles), new)
        if new.fused is not None:
            g = new.fused.gyro(t, 0.01 * dr, periods * ENC.period)
            seen = (*new.fused.gyro_seen, (t, 0.01 * dr))[-new.fused.window :]
            pose = new.fused.pose.gyro(0.01 * dr, periods * ENC.period, t, FP)
            assert same(g, evolve(new.fused, pose=pose, gyro_seen=seen))
            new = new.with_fused(g)
            assert same(new, Estimate(new.odometry, new.counts, new.seq, new.history, g))
        est = ref = new


def tick_sequence(
    est: Estimate,
    watch: StuckWatch,
    counts: tuple[int, int],
    periods: int,
    lim: MotionLimits,
    pushed: bool,
    t: float,
    fresh: bool,
) -> Advance:
    """The calls :func:`walkerd.daemon.tick.estimate` made one by one, as :class:`Advance`."""
    moved = watch.moved(counts, ENC)
    if any(s and not m for s, m in zip(watch.stuck(lim), moved, strict=True)):
        return Advance(moved, True, None, None, (False, False), None)
    why = implausible(est, counts, periods, ENC, lim)
    if why is not None:
        return Advance(moved, False, why, None, (False, False), None)
    after = watch.update(counts, est.step_angles(counts, ENC), pushed, ENC)
    if any(stuck := after.stuck(lim)):
        return Advance(moved, False, None, after, stuck, None)
    return Advance(moved, False, None, after, stuck, est.update(counts, periods, ENC, WP, t, fresh))


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(-8, 8),
            st.sampled_from((0, 0, 1, -1, 3, 30, 400)),
            st.integers(1, 4),
            st.booleans(),
            st.booleans(),
        ),
        min_size=1,
        max_size=24,
    ),
    st.tuples(_COUNTS, _COUNTS),
    st.booleans(),
    st.floats(0.01, 0.5),
    st.sampled_from((LIM.max_accel, 1e5)),
)
def test_advance_is_the_tick_s_sequence_of_calls(
    steps: list[tuple[int, int, int, bool, bool]],
    start: tuple[int, int],
    fused: bool,
    travel: float,
    accel: float,
) -> None:
    """:func:`advance` gives what the tick's calls gave one by one, bit for bit, through
    standing stuck wheels, implausible steps and wheels found stuck (the right wheel's rate
    changes by a few counts per period, the left one's stands, twitches or jumps)."""
    lim = MotionLimits(LIM.max_rate, accel, travel)
    loc = Localiser.start((0.5, 0.2, -1.0), GEO, FP, 4).wheels(0.0, 0.0, 0.0, False)
    est = Estimate.start((0.5, 0.2, -1.0), start, loc if fused else None)
    watch = StuckWatch.start(start)
    counts = start
    t = 0.0
    rate = 0  # the right wheel's counts per period
    for dd, other, periods, pushed, fresh in steps:
        rate += dd
        counts = (
            (counts[0] + rate * periods) % (1 << 24),
            (counts[1] + other * periods) % (1 << 24),
        )
        t += periods * ENC.period
        got = advance(est, watch, counts, periods, ENC, lim, pushed, WP, t, fresh)
        assert same(got, tick_sequence(est, watch, counts, periods, lim, pushed, t, fresh))
        if got.after is not None:
            watch = got.after
        if got.est is not None:
            est = got.est
