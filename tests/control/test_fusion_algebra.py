"""The pose EKF's hand-written covariance algebra (:mod:`walkerd.control.fusion`) against the
straightforward numpy form, for random matrices and Jacobians (issue 13: the hot path's
sparse ``F C F'`` must stay the textbook product).

The steps write ``F C F' + Q`` out per entry; the generic sparse form they were written from
(:func:`_transform`, :func:`_add_outer`: row operations, then column ones) is kept here as the
reference: each step's covariance is that form's bit for bit (the same sums in the same
order), and the textbook product up to round-off. The Joseph-form updates (a standing gyro
sample, a pose fix) are checked against numpy's."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from walkerd.control.fusion import IB, IK, IS, ITH, IX, IY, FusionParams, N, PoseEstimate

entries = st.floats(-10.0, 10.0, allow_nan=False)

Sparse = Sequence[tuple[int, Sequence[tuple[int, float]]]]
"""The entries of ``F - I``: per row ``i``, its ``(column j, value)``."""


def _transform(c: Sequence[Sequence[float]], f: Sparse) -> list[list[float]]:
    """``F C F'`` for ``F = I + f`` (sparse): the row operations (``F C``), then the column
    ones (``(F C) F'``), each entry the sum in the order of ``f``'s terms; a new matrix
    (``c``, rows of lists or a :data:`Cov`, is not changed)."""
    m = [list(r) for r in c]
    for i, terms in f:  # (each row operation with ``c``'s rows as they were)
        row = m[i]
        for j, a in terms:
            row = [u + a * v for u, v in zip(row, c[j], strict=True)]
        m[i] = row
    cols = [i for i, _ in f]
    for row in m:
        new = []
        for i, terms in f:  # (from the row as it was: it is written after)
            v = row[i]
            for j, a in terms:
                v += a * row[j]
            new.append(v)
        for i, v in zip(cols, new, strict=True):
            row[i] = v
    return m


def _add_outer(m: list[list[float]], idx: Sequence[int], g: Sequence[float], q: float) -> None:
    """``m += q g g'`` on the rows and columns ``idx``, in place."""
    for a, ga in zip(idx, g, strict=True):
        row, qa = m[a], q * ga
        for b, gb in zip(idx, g, strict=True):
            row[b] += qa * gb


def _finished(m: list[list[float]]) -> tuple[tuple[float, ...], ...]:
    """``m`` as a step leaves it: its diagonal clipped at 0, symmetrised ``(m_ij + m_ji)/2``."""
    for i, row in enumerate(m):
        if row[i] < 0.0:
            row[i] = 0.0
    for i in range(N):
        for j in range(i + 1, N):
            m[i][j] = m[j][i] = 0.5 * (m[i][j] + m[j][i])
    return tuple(map(tuple, m))


@st.composite
def sparse_jacobians(draw):
    """``F - I`` as the fusion writes it: rows, each with (column, value) terms."""
    rows = draw(st.lists(st.integers(0, N - 1), min_size=1, max_size=3, unique=True))
    f = []
    for i in rows:
        cols = draw(st.lists(st.integers(0, N - 1), min_size=1, max_size=3, unique=True))
        f.append((i, tuple((j, draw(entries)) for j in cols if j != i)))
    return tuple(f)


@given(st.lists(entries, min_size=N * N, max_size=N * N), sparse_jacobians())
def test_transform_is_F_C_Ft(values: list[float], f) -> None:
    a = np.array(values).reshape(N, N)
    c = a @ a.T  # symmetric PSD, as a covariance
    F = np.eye(N)
    for i, terms in f:
        for j, v in terms:
            F[i, j] += v
    got = np.array(_transform([list(r) for r in c], f))
    want = F @ c @ F.T
    scale = max(1.0, float(np.abs(F).max()) ** 2 * float(np.abs(c).max()))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)


@given(
    st.lists(entries, min_size=N * N, max_size=N * N),
    st.lists(entries, min_size=3, max_size=3),
    st.floats(0.0, 5.0),
)
def test_add_outer_is_q_g_gt(values: list[float], g: list[float], q: float) -> None:
    c = np.array(values).reshape(N, N)
    idx = (0, 1, 2)
    m = [list(r) for r in c]
    _add_outer(m, idx, g, q)
    want = c.copy()
    want[np.ix_(idx, idx)] += q * np.outer(g, g)
    np.testing.assert_allclose(np.array(m), want, rtol=1e-14, atol=1e-13)


# -- the steps against the reference ----------------------------------------------------------

FP = FusionParams(
    gyro_noise=0.005,
    bias_sigma=0.01,
    bias_walk=0.001,
    still_s=0.5,
    odo_scale_sigma=0.02,
    odo_yaw_sigma=0.05,
    fix_gate=1e9,
)
small = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def estimates(draw) -> PoseEstimate:
    """An estimate with a random covariance: symmetric (bit for bit) PSD."""
    a = np.array(draw(st.lists(small, min_size=N * N, max_size=N * N))).reshape(N, N)
    c = a @ a.T
    c = 0.5 * (c + c.T)
    state = draw(st.tuples(*[st.floats(-5.0, 5.0)] * 6))
    est = PoseEstimate.start(state[:3], FP)
    return replace(
        est,
        bias=state[3],
        scale=0.1 * state[4],
        yaw=0.1 * state[5],
        cov=tuple(tuple(float(v) for v in r) for r in c),
    )


def odometry_reference(
    est: PoseEstimate, ds: float, dtheta: float, gyro: bool, turned: float
) -> tuple[tuple[float, ...], ...]:
    """The odometry step's covariance (module docstring of :mod:`walkerd.control.fusion`):
    the Jacobian, the distance's and (without the gyro) the heading's random errors."""
    dsc = ds * (1.0 + est.scale)
    dth = 0.0 if gyro else dtheta + est.yaw * ds
    mid = est.theta - 0.5 * turned if gyro else est.theta + 0.5 * dth
    c, s = math.cos(mid), math.sin(mid)
    mx, my = dsc * c, dsc * s
    if gyro:
        f: Sparse = ((IX, ((ITH, -my), (IS, ds * c))), (IY, ((ITH, mx), (IS, ds * s))))
    else:
        h = 0.5 * ds
        f = (
            (IX, ((ITH, -my), (IS, ds * c), (IK, -h * my))),
            (IY, ((ITH, mx), (IS, ds * s), (IK, h * mx))),
            (ITH, ((IK, ds),)),
        )
    m = _transform(est.cov, f)
    q = FP.odo_scale_sigma * ds
    _add_outer(m, (IX, IY), (c, s), q * q)
    if not gyro:
        w = FP.odo_yaw_sigma * FP.odo_yaw_sigma * abs(ds)
        _add_outer(m, (IX, IY, ITH), (-0.5 * my, 0.5 * mx, 1.0), w)
    return _finished(m)


@given(estimates(), st.floats(-0.05, 0.05), st.floats(-0.1, 0.1), st.floats(-0.2, 0.2))
def test_odometry_covariance_is_the_reference_bit_for_bit(
    est: PoseEstimate, ds: float, dtheta: float, turned: float
) -> None:
    for gyro in (True, False):
        new = est.odometry(ds, dtheta, 1.0, gyro, FP, turned)
        assert new.cov == odometry_reference(est, ds, dtheta, gyro, turned)


@given(estimates(), st.floats(-0.05, 0.05), st.floats(-0.1, 0.1))
def test_odometry_covariance_is_F_C_Ft_plus_Q(est: PoseEstimate, ds: float, dtheta: float) -> None:
    """Without the gyro: ``F`` the step's Jacobian in (theta, scale, yaw), ``Q`` the
    distance's random error along the heading and the heading's random walk."""
    new = est.odometry(ds, dtheta, 1.0, False, FP)
    dth = dtheta + est.yaw * ds
    mid = est.theta + 0.5 * dth
    u = np.array([math.cos(mid), math.sin(mid)])
    dsc = ds * (1.0 + est.scale)
    F = np.eye(N)
    F[:2, ITH] = dsc * np.array([-u[1], u[0]])
    F[:2, IS] = ds * u
    F[:2, IK] = 0.5 * ds * dsc * np.array([-u[1], u[0]])
    F[ITH, IK] = ds
    g = np.array([-0.5 * dsc * u[1], 0.5 * dsc * u[0], 1.0])
    Q = np.zeros((N, N))
    Q[:2, :2] = (FP.odo_scale_sigma * ds) ** 2 * np.outer(u, u)
    Q[:3, :3] += FP.odo_yaw_sigma**2 * abs(ds) * np.outer(g, g)
    C = np.array(est.cov)
    want = F @ C @ F.T + Q
    np.testing.assert_allclose(
        np.array(new.cov), want, rtol=0, atol=1e-13 * max(1.0, np.abs(C).max())
    )


@given(estimates(), st.floats(-3.0, 3.0), st.floats(0.0, 0.05))
def test_moving_gyro_covariance_is_the_reference_bit_for_bit(
    est: PoseEstimate, rate: float, dt: float
) -> None:
    new = est.gyro(rate, dt, 1.0, FP, False)
    m = [list(r) for r in est.cov]
    m[IB][IB] += FP.bias_walk * FP.bias_walk * dt
    m = _transform(m, ((ITH, ((IB, -dt),)),))
    q = FP.gyro_noise * dt  # (rate_var 0: the configured noise)
    m[ITH][ITH] += q * q
    assert new.cov == _finished(m)
    assert new.theta == est.theta + (rate - est.bias) * dt


def joseph(C: np.ndarray, H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman gain and the Joseph-form posterior covariance, textbook."""
    K = C @ H.T @ np.linalg.inv(H @ C @ H.T + R)
    A = np.eye(N) - K @ H
    return K, A @ C @ A.T + K @ R @ K.T


@given(estimates(), st.floats(-0.01, 0.01), st.floats(0.0, 0.05))
def test_standing_gyro_is_the_joseph_form_update(est: PoseEstimate, nu: float, dt: float) -> None:
    new = est.gyro(est.bias + nu, dt, 1.0, FP, True)
    C = np.array(est.cov)
    C[IB, IB] += FP.bias_walk**2 * dt
    H = np.eye(N)[[IB]]
    K, want = joseph(C, H, np.array([[FP.gyro_noise**2]]))
    assert new is not est
    scale = max(1.0, float(np.abs(C).max()) * max(1.0, float(np.abs(K).max())) ** 2)
    np.testing.assert_allclose(np.array(new.cov), want, rtol=0, atol=1e-11 * scale)
    state = np.array([est.x, est.y, est.theta, est.bias, est.scale, est.yaw]) + K[:, 0] * nu
    got = [new.x, new.y, new.theta, new.bias, new.scale, new.yaw]
    np.testing.assert_allclose(got, state, rtol=1e-12, atol=1e-12)


@given(estimates(), st.tuples(small, small, small), st.floats(0.01, 1.0), st.floats(0.01, 1.0))
def test_fix_is_the_joseph_form_update(
    est: PoseEstimate, nu: tuple[float, float, float], sxy: float, sth: float
) -> None:
    new, out = est.fix(est.x + nu[0], est.y + nu[1], est.theta + nu[2], sxy, sth, FP)
    C = np.array(est.cov)
    H = np.eye(N)[:3]
    R = np.diag([sxy**2, sxy**2, sth**2])
    K, want = joseph(C, H, R)
    S = H @ C @ H.T + R
    assert out.accepted
    d2 = float(np.array(nu) @ np.linalg.solve(S, nu))
    assert math.isclose(out.d2, d2, rel_tol=1e-9, abs_tol=1e-12)
    scale = max(1.0, float(np.abs(C).max()) * max(1.0, float(np.abs(K).max())) ** 2)
    np.testing.assert_allclose(np.array(new.cov), want, rtol=0, atol=1e-10 * scale)
    corr = K @ np.array(nu)
    np.testing.assert_allclose((out.dx, out.dy, out.dtheta), corr[:3], rtol=1e-9, atol=1e-12)
