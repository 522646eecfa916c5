"""The pose estimate fusing odometry, gyro and pose fixes, against independent references:
dead reckoning (:class:`~walkerd.control.odometry.Odometry`), closed forms (the variance of a
straight path, of a gyro's integral, the inverse-variance weighted mean of a fix and of a
standing gyro's samples), simulated walks with wheel errors drawn analytically, the
normalised estimation error of many simulated walks (the covariance is honest), and
properties for any input (symmetric, positive semi-definite, finite; non-finite input
changes nothing)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import fields, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from walkerd.config import EstimatorConfig, RobotConfig
from walkerd.control.fusion import (
    SIGMA_FLOOR,
    FixOutcome,
    FusionParams,
    PoseEstimate,
    wrap,
)
from walkerd.control.model import WalkerParams
from walkerd.control.odometry import Odometry


def params_of(e: EstimatorConfig) -> FusionParams:
    return FusionParams(
        gyro_noise=e.gyro_noise_radps,
        bias_sigma=e.gyro_bias_sigma_radps,
        bias_walk=e.gyro_bias_walk_radps2,
        still_s=e.still_s,
        odo_scale_sigma=e.odometry_scale_sigma,
        odo_yaw_sigma=e.odometry_yaw_sigma_radpm,
        fix_gate=e.fix_gate,
    )


FP = params_of(EstimatorConfig())  # the defaults: 0.005 rad/s noise, 0.01 rad/s bias, ...
ROBOT = RobotConfig()
WP = WalkerParams(ROBOT.m, ROBOT.I, ROBOT.r, ROBOT.b)
DT = 0.01  # the sensors' period, s


def cov(est: PoseEstimate) -> np.ndarray:
    return np.array(est.cov)


def P3(est: PoseEstimate) -> np.ndarray:
    return np.array(est.P).reshape(3, 3)


def odo_step(dr: float, dl: float) -> tuple[float, float]:
    """``(ds, dtheta)`` of wheel turns (rad) as :class:`Odometry` computes them."""
    return 0.5 * WP.r * (dr + dl), 0.5 * WP.r * (dr - dl) / WP.b


# -- odometry ---------------------------------------------------------------------------------


@pytest.mark.parametrize("turn", [0.0, 0.7])  # rad/s of wheel-speed difference: line, arc
def test_odometry_alone_is_dead_reckoning_exactly(turn: float) -> None:
    start = (1.0, -2.0, 0.6)
    ref = Odometry.start(start, 0.0, 0.0)
    est = PoseEstimate.start(start, FP)
    wr = wl = 0.0
    for k in range(1, 301):
        dr, dl = 5.0 * DT + turn * DT * math.sin(0.05 * k), 5.0 * DT
        pr, pl, wr, wl = wr, wl, wr + dr, wl + dl
        ref = ref.update(wr, wl, DT, WP)
        est = est.odometry(*odo_step(wr - pr, wl - pl), k * DT, False, FP)  # as Odometry
        assert (est.x, est.y, est.theta) == (ref.x, ref.y, ref.theta)
    if turn == 0.0:  # and the straight line's closed form
        L = 300 * 5.0 * DT * WP.r
        assert est.x == pytest.approx(1.0 + L * math.cos(0.6), abs=1e-12)
        assert est.y == pytest.approx(-2.0 + L * math.sin(0.6), abs=1e-12)


@pytest.mark.parametrize("gyro_heading", [False, True])
@pytest.mark.parametrize("heading", [0.0, 2.2])
def test_straight_line_variance_along_the_path_grows_as_the_scale_error_times_distance(
    gyro_heading: bool, heading: float
) -> None:
    """A heading known exactly (no heading variance: yaw sigma 0 and no gyro noise): the
    variance along the path is the systematic scale error's ``(sigma L)^2`` plus the random
    steps' ``sigma^2 sum ds^2``; across it, nothing."""
    fp = replace(FP, odo_yaw_sigma=0.0, gyro_noise=0.0, bias_sigma=0.0, bias_walk=0.0)
    est = PoseEstimate.start((0.0, 0.0, heading), fp)
    u = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-u[1], u[0]])
    L = sq = 0.0
    for k in range(1, 501):
        ds = 0.004 + 0.002 * math.sin(0.1 * k)
        if gyro_heading:
            est = est.gyro(0.0, DT, k * DT, fp)
        est = est.odometry(ds, 0.0, k * DT, gyro_heading, fp)
        L, sq = L + ds, sq + ds * ds
        p = P3(est)
        assert u @ p[:2, :2] @ u == pytest.approx(fp.odo_scale_sigma**2 * (L * L + sq), rel=1e-9)
        assert abs(n @ p[:2, :2] @ n) <= 1e-12 * p[0, 0] + 1e-12 * p[1, 1]
        assert p[2, 2] == 0.0
    assert L > 2.0
    assert est.sigma_xy == pytest.approx(fp.odo_scale_sigma * math.sqrt(L * L + sq), rel=1e-9)


def test_odometry_alone_heading_variance_is_the_systematic_and_the_random_yaw_error() -> None:
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    L = 0.0
    for k in range(1, 401):
        est = est.odometry(0.01, 0.0, k * DT, False, FP)
        L += 0.01
    assert est.P[8] == pytest.approx(FP.odo_yaw_sigma**2 * (L * L + L), rel=1e-9)


def test_still_since_marks_the_first_standing_step() -> None:
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    assert est.still_since is None
    est = est.odometry(0.01, 0.0, 0.1, True, FP)
    assert est.still_since is None
    est = est.odometry(0.0, 0.0, 0.2, True, FP).odometry(1e-12, -1e-12, 0.3, True, FP)
    assert est.still_since == 0.2
    assert est.odometry(0.0, 1e-3, 0.4, True, FP).still_since is None  # a turn on the spot


# -- gyro -------------------------------------------------------------------------------------


@pytest.mark.parametrize("bias", [0.0, 0.013])
def test_gyro_integrates_a_constant_rate(bias: float) -> None:
    """Noise-free: ``theta = (rate - bias) T``; the heading's variance is the samples' noise
    plus the bias's, coherent over the run: ``n (sigma_g dt)^2 + (sigma_b T)^2``."""
    fp = replace(FP, bias_walk=0.0)
    est = replace(PoseEstimate.start((0.0, 0.0, 0.25), fp), bias=bias)
    for k in range(1, 101):
        est = est.gyro(0.3, DT, k * DT, fp)
    assert est.theta == pytest.approx(0.25 + (0.3 - bias) * 1.0, abs=1e-12)
    assert (est.x, est.y) == (0.0, 0.0)
    var = 100 * (fp.gyro_noise * DT) ** 2 + (fp.bias_sigma * 1.0) ** 2
    assert est.sigma_theta**2 == pytest.approx(var, rel=1e-9)
    assert cov(est)[2, 3] == pytest.approx(-1.0 * fp.bias_sigma**2, rel=1e-9)


def stand(
    est: PoseEstimate,
    rng: np.random.Generator,
    bias: float,
    seconds: float,
    fp: FusionParams,
    t0: float = 0.0,
    standing: bool | None = None,
    each: Callable[[PoseEstimate], None] = lambda e: None,
) -> tuple[PoseEstimate, float]:
    """Both wheels standing for ``seconds`` after ``t0``, the gyro reading ``bias`` + noise."""
    t = t0
    est = est.odometry(0.0, 0.0, t, True, fp)
    for _ in range(round(seconds / DT)):
        t += DT
        est = est.gyro(bias + rng.normal(0.0, fp.gyro_noise), DT, t, fp, standing)
        est = est.odometry(0.0, 0.0, t, True, fp)
        each(est)
    return est, t


def test_a_standing_gyro_learns_the_bias_as_the_weighted_mean_of_its_samples() -> None:
    """Without a random walk the bias estimate is the inverse-variance weighted mean of the
    prior (0, sigma_b) and the samples taken after ``still_s``: the closed form (a gyro
    quieter than configured: the configured noise is the one used)."""
    fp = replace(FP, bias_walk=0.0)
    rng = np.random.default_rng(3)
    samples = []
    est = PoseEstimate.start((0.0, 0.0, 0.0), fp).odometry(0.0, 0.0, 0.0, True, fp)
    for k in range(1, 301):
        z = 0.002 + rng.normal(0.0, 0.5 * fp.gyro_noise)
        if k * DT >= fp.still_s - 1e-9:
            samples.append(z)
        est = est.gyro(z, DT, k * DT, fp).odometry(0.0, 0.0, k * DT, True, fp)
    r = fp.gyro_noise**2
    info = 1.0 / fp.bias_sigma**2 + len(samples) / r
    assert est.bias == pytest.approx(sum(samples) / r / info, rel=1e-9)
    assert est.bias_var == pytest.approx(1.0 / info, rel=1e-9)


def test_bias_learning_standing_then_a_straight_walk() -> None:
    rng = np.random.default_rng(20240611)
    b, T_stand = 0.002, 10.0
    seen: list[PoseEstimate] = []
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    est, t = stand(est, rng, b, T_stand, FP, each=seen.append)
    n = round((T_stand - FP.still_s) / DT) + 1  # the samples taken as zero-rate measurements
    sigma_mean = FP.gyro_noise / math.sqrt(n)
    assert abs(est.bias - b) < 3.0 * sigma_mean
    # The filter's own sigma: the mean's, widened by the random walk it allows for.
    assert sigma_mean < math.sqrt(est.bias_var) < 2.0 * sigma_mean
    # The heading does not drift while standing. It integrated the first still_s only, then
    # the learnt bias took back what the bias had turned (their correlation): what is left
    # is those samples' noise and the bias error over still_s. After that the heading moves
    # only as the bias estimate does, times still_s. An integrating filter turns b T.
    sig_b = [math.sqrt(e.bias_var) for e in seen]
    left = 3.0 * FP.gyro_noise * DT * math.sqrt(FP.still_s / DT) + 3 * sigma_mean * FP.still_s
    assert abs(est.theta) < left < 0.1 * b * T_stand
    half = len(seen) // 2
    moves = max(abs(e.theta - seen[half].theta) for e in seen[half:])
    assert moves < 3.0 * sig_b[half] * FP.still_s < 0.05 * b * T_stand / 2
    # Throughout, within 3 sigma of the heading's uncertainty when learning began.
    first = next(e for e in seen if e.bias != 0.0)
    assert max(abs(e.theta) for e in seen) < 3.0 * first.sigma_theta
    assert abs(est.theta) < 3.0 * est.sigma_theta
    # Standing known from the start (standing=True): the heading is not integrated at all.
    still, _ = stand(
        PoseEstimate.start((0.0, 0.0, 0.0), FP), np.random.default_rng(1), b, 2.0, FP, 0.0, True
    )
    assert still.theta == 0.0
    # Then a straight walk, T_walk s at 0.5 m/s, the heading the gyro's: the heading error is
    # (b - bias) T_walk plus the integrated noise dt sum(n_k) (sigma_g dt sqrt(N)).
    # (The walk's first gyro sample came before its first wheel step: still standing.)
    T_walk = 20.0
    for k in range(round(T_walk / DT) + 1):
        t += DT
        est = est.gyro(b + rng.normal(0.0, FP.gyro_noise), DT, t, FP)
        est = est.odometry(0.5 * DT, 0.0, t, True, FP)
        if k == 0:
            bias_learnt, theta0 = est.bias, est.theta
    assert est.bias == bias_learnt  # moving: no zero-rate measurements
    err = est.theta - theta0
    noise = FP.gyro_noise * DT * math.sqrt(T_walk / DT)
    bound = abs(b - bias_learnt) * T_walk + 4.0 * noise
    assert abs(err) < bound
    assert abs(err) < 3.0 * sigma_mean * T_walk + 4.0 * noise < 0.5 * b * T_walk
    assert abs(est.theta) < 3.0 * est.sigma_theta
    assert est.y == pytest.approx(0.0, abs=0.5 * T_walk * 3.0 * est.sigma_theta)


def test_standing_after_a_walk_takes_back_the_heading_the_bias_turned() -> None:
    """The bias and the heading are correlated: learning the bias while standing corrects
    the heading error the unknown bias made during the walk (noise-free gyro, bias b: the
    estimate turned b (T_walk + still_s) while the walker went straight)."""
    b, T_walk = 0.004, 10.0
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    t = 0.0
    for _ in range(round(T_walk / DT)):
        t += DT
        est = est.gyro(b, DT, t, FP).odometry(0.5 * DT, 0.0, t, True, FP)
    assert est.theta == pytest.approx(b * T_walk, rel=1e-9)
    rng = np.random.default_rng(0)
    est, _ = stand(est, rng, b, 5.0, replace(FP, gyro_noise=1e-6), t)
    assert est.bias == pytest.approx(b, rel=0.01)
    assert abs(est.theta) < 0.05 * b * T_walk


def test_a_standing_gyro_sample_far_off_the_bias_is_a_turn() -> None:
    """Lifted and turned with the wheels standing: not a zero-rate measurement."""
    est, t = stand(PoseEstimate.start((0.0, 0.0, 0.0), FP), np.random.default_rng(2), 0.0, 2, FP)
    turned = est.gyro(0.5, DT, t + DT, FP)
    assert turned.bias == est.bias
    assert turned.theta == pytest.approx(est.theta + (0.5 - est.bias) * DT, abs=1e-15)


# -- a walk with wheel errors: the gyro against odometry alone ----------------------------------


def s_curve_walk(
    seconds: float, rng: np.random.Generator, bias: float, diff: float
) -> tuple[PoseEstimate, PoseEstimate, tuple[float, float, float]]:
    """Stand 5 s, then walk an S-curve at 0.3 m/s (turn rate 0.2 sin(2 pi t / 12) rad/s)
    with the right wheel's radius ``1 + diff/2`` and the left's ``1 - diff/2`` times the
    nominal one. The wheel angles are the true path's, analytically; the gyro reads the mean
    true rate over each sample plus ``bias`` and noise. Returns the gyro-fused estimate, the
    odometry-alone one, and the true final pose."""
    v, W, Tp = 0.3, 0.2, 12.0

    def heading(t: float) -> float:  # the integral of W sin(2 pi t / Tp)
        return W * Tp / (2 * math.pi) * (1.0 - math.cos(2 * math.pi * t / Tp))

    def pose(t: float) -> tuple[float, float]:  # position by Simpson's rule on a fine grid
        g = np.linspace(0.0, t, 2 * max(1, round(t / 0.005)) + 1)
        th = W * Tp / (2 * math.pi) * (1.0 - np.cos(2 * math.pi * g / Tp))
        w = np.ones_like(g)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        h = (g[1] - g[0]) / 3.0 if t > 0 else 0.0
        return float(v * h * w @ np.cos(th)), float(v * h * w @ np.sin(th))

    rr, rl = WP.r * (1 + 0.5 * diff), WP.r * (1 - 0.5 * diff)

    def wheels(t: float) -> tuple[float, float]:
        s, th = v * t, heading(t)
        return (s + WP.b * th) / rr, (s - WP.b * th) / rl

    fused = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    fused, t0 = stand(fused, rng, bias, 5.0, FP)
    alone = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    last = wheels(0.0)
    for k in range(1, round(seconds / DT) + 1):
        a, b = (k - 1) * DT, k * DT
        rate = (heading(b) - heading(a)) / DT + bias + rng.normal(0.0, FP.gyro_noise)
        now = wheels(b)
        ds, dth = odo_step(now[0] - last[0], now[1] - last[1])
        last = now
        fused = fused.gyro(rate, DT, t0 + b, FP).odometry(ds, dth, t0 + b, True, FP)
        alone = alone.odometry(ds, dth, t0 + b, False, FP)
    return fused, alone, (*pose(seconds), heading(seconds))


def test_gyro_fused_walk_with_differential_wheel_error_keeps_the_heading() -> None:
    fused, alone, (x, y, th) = s_curve_walk(40.0, np.random.default_rng(11), 0.002, 0.02)
    err_fused, err_alone = abs(fused.theta - th), abs(alone.theta - th)
    # Odometry alone turns 2 % of the distance over the track: diff * L / (2 b).
    L = 0.3 * 40.0
    assert err_alone == pytest.approx(0.02 * L / (2 * WP.b), rel=0.05)
    assert err_fused * 10.0 < err_alone
    # Each covariance covers its own error: the odometry's systematic heading error is in it.
    assert err_fused < 3.0 * fused.sigma_theta
    assert err_alone < 3.0 * alone.sigma_theta
    pos_fused, pos_alone = (
        math.hypot(fused.x - x, fused.y - y),
        math.hypot(alone.x - x, alone.y - y),
    )
    assert pos_fused * 5.0 < pos_alone
    assert pos_fused < 3.0 * fused.sigma_xy


@pytest.mark.parametrize("gyro_heading", [False, True])
def test_covariance_is_honest_over_many_walks(gyro_heading: bool) -> None:
    """The mean normalised estimation error squared (NEES) of the pose over 60 simulated
    walks, each with its systematic errors (scale, heading per metre, gyro bias) drawn from
    their priors and the random ones from the per-step model, is the 3 of a chi-square with
    3 dof (3 sigma of the mean: sqrt(6 / 60) * 3 = 0.95; the walks' non-linearity and the
    bias walk the truth does not have make it a little smaller)."""
    rng = np.random.default_rng(5)
    fp = FP
    nees = []
    for _ in range(60):
        k, kap, b = rng.normal(0, [fp.odo_scale_sigma, fp.odo_yaw_sigma, fp.bias_sigma])
        est = PoseEstimate.start((0.0, 0.0, 0.0), fp, 0.01, 0.01)
        x, y, th = rng.normal(0.0, 0.01, 3)
        for i in range(1, 201):  # 8 s at 0.5 m/s, dt 0.04 s
            t, ds, dth = i * 0.04, 0.02, 0.02 * 0.3 * math.sin(0.05 * i)
            ds_true = ds * (1 + k) + rng.normal(0, fp.odo_scale_sigma * ds)
            if gyro_heading:
                dth_true = dth
                rate = dth / 0.04 + b + rng.normal(0.0, fp.gyro_noise)
                est = est.gyro(rate, 0.04, t, fp)
            else:
                dth_true = dth + kap * ds + rng.normal(0, fp.odo_yaw_sigma * math.sqrt(ds))
            mid = th + (0.0 if gyro_heading else 0.5 * dth_true)  # as the filter's model
            x, y, th = x + ds_true * math.cos(mid), y + ds_true * math.sin(mid), th + dth_true
            est = est.odometry(ds, dth, t, gyro_heading, fp)
        e = np.array([est.x - x, est.y - y, est.theta - th])
        nees.append(float(e @ np.linalg.solve(P3(est), e)))
    assert 3.0 - 1.2 < float(np.mean(nees)) < 3.0 + 0.95


# -- fixes ------------------------------------------------------------------------------------


def test_fix_is_the_inverse_variance_weighted_mean() -> None:
    sp, st_ = 0.2, 0.1  # the estimate's sigmas, m and rad
    sf, sft = 0.1, 0.05  # the fix's
    est = PoseEstimate.start((1.0, 2.0, 0.3), FP, sp, st_)
    new, out = est.fix(1.3, 1.8, 0.35, sf, sft, FP)

    def mean(a: float, va: float, b: float, vb: float) -> tuple[float, float]:
        return (a / va + b / vb) / (1 / va + 1 / vb), 1.0 / (1 / va + 1 / vb)

    (mx, vx), (my, vy) = mean(1.0, sp**2, 1.3, sf**2), mean(2.0, sp**2, 1.8, sf**2)
    mt, vt = mean(0.3, st_**2, 0.35, sft**2)
    assert out.accepted
    assert (new.x, new.y, new.theta) == pytest.approx((mx, my, mt), abs=1e-12)
    assert np.diag(P3(new)) == pytest.approx([vx, vy, vt], rel=1e-12)
    assert np.abs(P3(new) - np.diag(np.diag(P3(new)))).max() == 0.0
    d2 = (0.3**2 + 0.2**2) / (sp**2 + sf**2) + 0.05**2 / (st_**2 + sft**2)
    assert out.d2 == pytest.approx(d2, rel=1e-12)
    assert (out.dx, out.dy, out.dtheta) == pytest.approx((mx - 1.0, my - 2.0, mt - 0.3), abs=1e-12)
    # Nothing correlated with the pose: the bias and the odometry's errors stay as they were.
    assert (new.bias, new.scale, new.yaw) == (0.0, 0.0, 0.0)
    assert cov(new)[3:, 3:] == pytest.approx(cov(est)[3:, 3:], abs=0.0)


@pytest.mark.parametrize("factor, accepted", [(0.99, True), (1.01, False)])
def test_fix_gate(factor: float, accepted: bool) -> None:
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP, 0.3, 0.1)
    jump = factor * math.sqrt(FP.fix_gate * (0.3**2 + 0.2**2))
    new, out = est.fix(jump, 0.0, 0.0, 0.2, 0.1, FP)
    assert out.accepted is accepted
    assert out.d2 == pytest.approx(factor**2 * FP.fix_gate, rel=1e-12)
    if accepted:
        assert new.x == pytest.approx(jump * 0.3**2 / (0.3**2 + 0.2**2), rel=1e-12)
    else:
        assert new is est
        assert (out.dx, out.dy, out.dtheta) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "at, fix_at", [(math.pi - 0.01, -math.pi + 0.01), (-math.pi + 0.01, math.pi - 0.01)]
)
def test_fix_across_the_heading_wrap_is_a_small_correction(at: float, fix_at: float) -> None:
    est = PoseEstimate.start((0.0, 0.0, at + 4 * math.pi), FP, 0.1, 0.05)  # unwrapped: 2 turns on
    new, out = est.fix(0.0, 0.0, fix_at, 0.1, 0.05, FP)
    assert out.accepted
    step = math.copysign(0.02, at)  # 0.02 rad the short way round, weighted half: 0.01
    assert out.dtheta == pytest.approx(0.5 * step, abs=1e-12)
    assert new.theta == pytest.approx(est.theta + 0.5 * step, abs=1e-12)  # continuous
    assert out.d2 == pytest.approx(0.02**2 / (2 * 0.05**2), rel=1e-9)


def test_wrap() -> None:
    assert wrap(math.pi) == math.pi
    assert wrap(-math.pi) == math.pi
    assert wrap(3 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1, abs=1e-12)
    assert wrap(-0.3) == -0.3


def test_fix_with_sigma_zero_is_floored() -> None:
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP, 0.5, 0.2)
    new, out = est.fix(1e-3, 0.0, 0.0, 0.0, 0.0, FP)
    assert out.accepted
    assert np.diag(P3(new)) == pytest.approx([SIGMA_FLOOR**2] * 3, rel=1e-5)
    assert np.all(np.linalg.eigvalsh(cov(new)) >= -1e-15)


def test_a_heading_fix_teaches_the_bias() -> None:
    """After a straight walk with an unknown bias (noise-free gyro reading b: the estimate
    turned b T), a heading fix puts most of the error on the bias, through their correlation
    ``-T sigma_b^2``."""
    b, T = 0.005, 20.0
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    for k in range(1, round(T / DT) + 1):
        est = est.gyro(b, DT, k * DT, FP).odometry(0.5 * DT, 0.0, k * DT, True, FP)
    new, out = est.fix(est.x, 0.0, 0.0, 0.05, 0.01, FP)
    assert out.accepted
    assert abs(new.bias - b) < 0.2 * b
    assert abs(new.theta) < 0.05 * b * T


def test_sigma_xy_is_the_larger_axis() -> None:
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP)
    c = [list(r) for r in est.cov]
    a, d, r = 0.04, 0.01, 0.5  # axes 0.2 and 0.1 m, rotated by 0.5 rad
    R = np.array([[math.cos(r), -math.sin(r)], [math.sin(r), math.cos(r)]])
    block = R @ np.diag([a, d]) @ R.T
    c[0][:2], c[1][:2] = block[0].tolist(), block[1].tolist()
    est = replace(est, cov=tuple(map(tuple, c)))
    assert est.sigma_xy == pytest.approx(0.2, rel=1e-12)


# -- any input --------------------------------------------------------------------------------

fusion_params = st.builds(
    FusionParams,
    gyro_noise=st.floats(1e-4, 0.1),
    bias_sigma=st.floats(1e-4, 0.1),
    bias_walk=st.floats(0.0, 1e-2),
    still_s=st.floats(0.05, 1.0),
    odo_scale_sigma=st.floats(1e-3, 0.3),
    odo_yaw_sigma=st.floats(1e-3, 0.5),
    fix_gate=st.floats(0.1, 1000.0),
)
odo_op = st.tuples(st.just("odo"), st.floats(-0.05, 0.05), st.floats(-0.1, 0.1), st.booleans())
still_op = st.tuples(st.just("odo"), st.just(0.0), st.just(0.0), st.booleans())
gyro_op = st.tuples(
    st.just("gyro"), st.floats(-3.0, 3.0), st.floats(0.0, 0.05), st.sampled_from([None, True])
)
fix_op = st.tuples(
    st.just("fix"),
    st.floats(-20.0, 20.0),
    st.floats(-20.0, 20.0),
    st.floats(-10.0, 10.0),
    st.floats(0.0, 2.0),
    st.floats(0.0, 1.0),
)
ops = st.lists(st.one_of(odo_op, still_op, gyro_op, fix_op), min_size=1, max_size=80)
start_poses = st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10))


def apply(est: PoseEstimate, op: tuple, t: float, fp: FusionParams) -> PoseEstimate:
    kind, *args = op
    if kind == "odo":
        return est.odometry(args[0], args[1], t, args[2], fp)
    if kind == "gyro":
        return est.gyro(args[0], args[1], t, fp, args[2])
    new, out = est.fix(*args, fp)
    assert isinstance(out, FixOutcome)
    assert (new is not est) == out.accepted
    assert not out.accepted or out.d2 <= fp.fix_gate
    return new


def assert_sane(est: PoseEstimate) -> None:
    assert est == PoseEstimate(**vars(est))  # every field there (the steps bypass __init__)
    assert vars(est).keys() == {f.name for f in fields(PoseEstimate)}
    c = cov(est)
    assert np.all(np.isfinite(c))
    assert all(map(math.isfinite, (est.x, est.y, est.theta, est.bias, est.scale, est.yaw)))
    assert np.array_equal(c, c.T)
    assert np.linalg.eigvalsh(c).min() >= -1e-12
    assert np.linalg.eigvalsh(P3(est)).min() >= -1e-12
    assert (*c[0, :3], *c[1, :3], *c[2, :3]) == est.P
    assert est.bias_var == c[3, 3]
    assert est.sigma_xy >= 0.0 and est.sigma_theta >= 0.0


@given(fusion_params, start_poses, st.floats(0.0, 1.0), st.floats(0.0, 0.5), ops)
@settings(max_examples=300)
def test_any_sequence_keeps_the_covariance_symmetric_psd_finite(
    fp: FusionParams, pose: tuple, sxy: float, sth: float, seq: list
) -> None:
    est = PoseEstimate.start(pose, fp, sxy, sth)
    assert_sane(est)
    for i, op in enumerate(seq):
        est = apply(est, op, 0.01 * (i + 1), fp)
        assert_sane(est)


bad = st.sampled_from([math.nan, math.inf, -math.inf])


@given(fusion_params, ops, st.integers(0, 4), bad)
@settings(max_examples=200)
def test_non_finite_input_leaves_the_estimate_unchanged(
    fp: FusionParams, seq: list, which: int, value: float
) -> None:
    est = PoseEstimate.start((1.0, 2.0, 3.0), fp, 0.1, 0.1)
    for i, op in enumerate(seq):
        est = apply(est, op, 0.01 * (i + 1), fp)
    t = 0.01 * (len(seq) + 1)
    odo = [0.01, 0.001, t]
    odo[which % 3] = value
    assert est.odometry(*odo, True, fp) is est
    assert est.odometry(*odo, False, fp) is est
    gy = [0.1, 0.01, t]
    gy[which % 3] = value
    for standing in (None, True, False):
        assert est.gyro(*gy, fp, standing) is est
    assert est.gyro(0.1, -0.01, t, fp) is est  # and a negative dt
    fx = [1.0, 2.0, 3.0, 0.1, 0.1]
    fx[which] = value
    new, out = est.fix(*fx, fp)
    assert new is est
    assert not out.accepted and math.isnan(out.d2)


huge = st.floats(allow_nan=False, allow_infinity=False)


@given(st.tuples(huge, huge, huge), st.tuples(huge, huge, huge, huge, huge), huge, huge)
@settings(max_examples=300)
def test_any_finite_input_never_raises_and_stays_finite(
    odo: tuple, fix: tuple, rate: float, dt: float
) -> None:
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP, 0.1, 0.1)
    for e in (
        est.odometry(*odo, True, FP),
        est.odometry(*odo, False, FP),
        est.gyro(rate, dt, 1.0, FP),
        est.gyro(rate, dt, 1.0, FP, True),
        est.fix(*fix, FP)[0],
        est.odometry(0.0, 0.0, 0.0, True, FP).gyro(rate, abs(dt), 1e300, FP),
    ):
        c = cov(e)
        assert np.all(np.isfinite(c)) and np.array_equal(c, c.T)
        assert all(map(math.isfinite, (e.x, e.y, e.theta, e.bias, e.scale, e.yaw)))


def test_a_gyro_noisier_than_configured_is_measured_standing_and_not_trusted_more() -> None:
    """A gyro 4x noisier than ``gyro_noise`` says: the noise measured standing (``rate_var``)
    is its own (within 10 %), the bias's sigma after N still samples is at least 0.7 of the
    true sigma / sqrt(N) (the configured noise would claim 4x less: only the first samples,
    before the noise is measured, weigh as the configured noise), and the bias error is
    within 3 of the filter's own sigmas."""
    rng = np.random.default_rng(11)
    noise, bias, n = 4.0 * FP.gyro_noise, 0.002, 3000
    est = PoseEstimate.start((0.0, 0.0, 0.0), FP).odometry(0.0, 0.0, 0.0, True, FP)
    still = 0
    for k in range(1, n + 1):
        t = k * DT
        est = est.gyro(bias + rng.normal(0.0, noise), DT, t, FP).odometry(0.0, 0.0, t, True, FP)
        still += t >= FP.still_s
    assert math.sqrt(est.rate_var) == pytest.approx(noise, rel=0.1)
    sigma_b = math.sqrt(est.bias_var)
    assert sigma_b >= 0.7 * noise / math.sqrt(still)
    assert abs(est.bias - bias) <= 3.0 * sigma_b
