"""Eqs. (14)-(20): boundary conditions, the (15) form, the t_f search and the time transform."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from walkerd.control.flatness import flat_to_state, state_to_flat
from walkerd.control.trajectory import (
    Boundary,
    FlatTrajectory,
    TfRule,
    TimeTransform,
    optimal_tf,
    scale_derivatives,
    solve_tf,
)

boundaries = st.tuples(
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-math.pi, math.pi),
    st.floats(0.05, 0.6),
    st.floats(-0.3, 0.3),
    st.floats(0.5, 6),
    st.floats(-1.0, 1.0),
    st.floats(-1.5, 1.5),
)


def make_bc(
    x0: float, y0: float, th0: float, v0: float, w0: float, d: float, brg: float, dth: float
) -> Boundary:
    return Boundary.from_states(
        x0, y0, th0, v0, w0, x0 + d * math.cos(th0 + brg), y0 + d * math.sin(th0 + brg), th0 + dth
    )


@given(boundaries, st.floats(1.0, 100.0))
@settings(max_examples=60)
def test_boundary_conditions_hold_exactly(b: tuple, tf: float) -> None:
    bc = make_bc(*b)
    traj = FlatTrajectory.fit(bc, tf)
    for t, pos, vel, acc in ((0.0, bc.p0, bc.d0, bc.a0), (tf, bc.pf, bc.df, bc.af)):
        tt = np.array([t])
        d = traj.derivatives(tt)
        np.testing.assert_allclose([c[0] for c in traj.position(tt)], pos, atol=1e-9)
        np.testing.assert_allclose([d[0][0], d[3][0]], vel, atol=1e-9)
        np.testing.assert_allclose([d[1][0], d[4][0]], acc, atol=1e-9)
    # Eq. (14): end speed v(0), end turn rate 0, both end accelerations along the path zero.
    _, v, w, vd, _ = flat_to_state(*traj.derivatives(np.array([0.0, tf])))
    v0 = b[3]
    np.testing.assert_allclose(v, [v0, v0], rtol=1e-9)
    np.testing.assert_allclose(vd, [0.0, 0.0], atol=1e-9)
    assert abs(w[1]) < 1e-9 and abs(w[0] - b[4]) < 1e-9


@given(boundaries, st.floats(1.0, 50.0))
@settings(max_examples=40)
def test_hermite_closed_form_is_the_papers_polynomial_15(b: tuple, tf: float) -> None:
    """Solve (15)'s own basis, ``t^3 (t - tf)`` and ``t^3 (t - tf)^2`` included, as a 6x6
    linear system and compare the polynomials."""
    bc = make_bc(*b)
    traj = FlatTrajectory.fit(bc, tf)

    def basis(t: float) -> np.ndarray:  # rows: value, d/dt, d2/dt2 of the six (15) terms
        return np.array(
            [
                [1, t, t**2, t**3, t**3 * (t - tf), t**3 * (t - tf) ** 2],
                [
                    0,
                    1,
                    2 * t,
                    3 * t**2,
                    4 * t**3 - 3 * tf * t**2,
                    3 * t**2 * (t - tf) ** 2 + 2 * t**3 * (t - tf),
                ],
                [
                    0,
                    0,
                    2,
                    6 * t,
                    12 * t**2 - 6 * tf * t,
                    6 * t * (t - tf) ** 2 + 12 * t**2 * (t - tf) + 2 * t**3,
                ],
            ]
        )

    M = np.vstack([basis(0.0), basis(tf)])
    ts = np.linspace(0.0, tf, 11)
    for j in range(2):
        rhs = np.array([bc.p0[j], bc.d0[j], bc.a0[j], bc.pf[j], bc.df[j], bc.af[j]])
        c = np.linalg.solve(M, rhs)
        ref = np.array([basis(t)[0] @ c for t in ts])
        np.testing.assert_allclose(traj.position(ts)[j], ref, rtol=1e-7, atol=1e-7)


@given(boundaries)
@settings(max_examples=15)
def test_tf_minimises_eq16_against_a_dense_scan(b: tuple) -> None:
    """The grid search's t_f against a dense trapezoid-rule scan of J(t_f)."""
    bc = make_bc(*b)
    v0 = b[3]
    rule = TfRule.gauss_legendre(16)
    tf = optimal_tf(bc, v0, 24, rule)
    chord = float(np.hypot(*(bc.pf - bc.p0)))

    def J(T: float) -> float:
        t = np.linspace(0.0, T, 2001)
        d = FlatTrajectory.fit(bc, T).derivatives(t)
        v = np.hypot(d[0], d[3])
        return float(np.trapezoid((v - v0) ** 2, t) / T)

    scan = np.geomspace(0.5 * chord / v0, 4.0 * chord / v0, 300)
    best = min(J(T) for T in scan)
    # The search resolves log(t_f) to about 7e-4: J within 1e-6 v0^2 of the scan's best.
    assert J(tf) <= best * (1 + 1e-3) + 1e-6 * v0**2


def test_straight_line_tf_is_distance_over_speed() -> None:
    bc = Boundary.from_states(0.0, 0.0, 0.3, 0.25, 0.0, 3 * math.cos(0.3), 3 * math.sin(0.3), 0.3)
    tf = optimal_tf(bc, 0.25, 24, TfRule.gauss_legendre(16))
    assert tf == pytest.approx(3.0 / 0.25, rel=1e-3)


@given(st.floats(0.01, 3.0), st.floats(0.1, 5.0))
def test_time_transform_19_integrates_18(s: float, alpha: float) -> None:
    tt = TimeTransform(s, alpha)
    t = np.linspace(0.0, 10.0, 20001)
    u, u1, u2, u3 = tt.evaluate(t)
    np.testing.assert_allclose(u1, (1 - s) * np.exp(-t / alpha) + s, rtol=1e-12)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (u1[1:] + u1[:-1]) * np.diff(t))])
    np.testing.assert_allclose(u, cum, atol=1e-5)
    np.testing.assert_allclose(np.gradient(u1, t)[1:-1], u2[1:-1], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(np.gradient(u2, t)[1:-1], u3[1:-1], rtol=1e-4, atol=1e-6)


@given(boundaries, st.floats(0.2, 2.0))
@settings(max_examples=30)
def test_eq20_chain_rule_against_finite_differences(b: tuple, s: float) -> None:
    traj = FlatTrajectory.fit(make_bc(*b), 10.0)
    tt = TimeTransform(s, 1.0)
    t = np.linspace(0.2, 4.0, 7)
    h = 1e-4

    def pos(tq: np.ndarray) -> np.ndarray:
        return np.array(traj.position(tt.evaluate(tq)[0]))

    u, u1, u2, u3 = tt.evaluate(t)
    d = scale_derivatives(traj.derivatives(u), u1, u2, u3)
    fd1 = (pos(t + h) - pos(t - h)) / (2 * h)
    fd2 = (pos(t + h) - 2 * pos(t) + pos(t - h)) / h**2
    np.testing.assert_allclose(fd1, [d[0], d[3]], atol=1e-6)
    np.testing.assert_allclose(fd2, [d[1], d[4]], atol=2e-4)
    # Third derivative: central difference of the analytic second derivative.
    up, u1p, u2p, u3p = tt.evaluate(t + h)
    um, u1m, u2m, u3m = tt.evaluate(t - h)
    dp = scale_derivatives(traj.derivatives(up), u1p, u2p, u3p)
    dm = scale_derivatives(traj.derivatives(um), u1m, u2m, u3m)
    np.testing.assert_allclose((dp[1] - dm[1]) / (2 * h), d[2], atol=1e-6)
    np.testing.assert_allclose((dp[4] - dm[4]) / (2 * h), d[5], atol=1e-6)


# -- the replan's fast paths: the same numbers as the general ones, to the bit ---------------

any_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10.0, 10.0),
    st.sampled_from([0.0, -0.0]),
)


@settings(max_examples=500)
@given(st.floats(-1e6, 1e6), any_float, any_float)
def test_boundary_is_eq14_of_both_headings(th: float, v: float, w: float) -> None:
    """The boundary's rows are eq. (14)'s numbers (:func:`state_to_flat`) at both ends, to
    the bit, for any speeds (nan and infinities too)."""
    bc = Boundary.from_states(0.5, -1.0, th, v, w, 2.0, 3.0, th + 0.5)
    assert bc.rows.shape == (6, 2) and bc.rows.flags.c_contiguous and bc.rows.dtype == float
    d1, dd1, d2, dd2 = state_to_flat(th, v, w)
    e1, ee1, e2, ee2 = state_to_flat(th + 0.5, v, 0.0)
    ref = np.array(((0.5, -1.0), (d1, d2), (dd1, dd2), (2.0, 3.0), (e1, e2), (ee1, ee2)))
    assert bc.rows.tobytes() == ref.tobytes()


def test_boundary_with_a_non_finite_heading_is_numpys_nan() -> None:
    with np.errstate(all="ignore"):
        bc = Boundary.from_states(0.0, 0.0, math.inf, 0.3, 0.1, 1.0, 1.0, 0.0)
    assert np.isnan(bc.rows[1]).all() and np.isfinite(bc.rows[4]).all()


@settings(max_examples=100)
@given(
    st.floats(-3.0, 3.0),
    st.floats(0.05, 1.5),
    st.floats(0.2, 5.0),
    st.floats(-1.0, 1.0),
    st.one_of(st.none(), st.floats(0.1, 20.0)),
)
def test_solve_tf_given_the_chord_is_optimal_tf(
    th: float, v: float, d: float, brg: float, hint: float | None
) -> None:
    """Given the chord as :func:`~walkerd.control.algorithm1.fit_to_target` has it (from the
    pose and the target), the same ``t_f`` as :func:`optimal_tf` (from the boundary)."""
    x, y = 1.3, -0.7
    tx, ty = x + d * math.cos(th + brg), y + d * math.sin(th + brg)
    bc = Boundary.from_states(x, y, th, v, 0.0, tx, ty, th)
    rule = TfRule.gauss_legendre(8)
    want = optimal_tf(bc, v, 25, rule, hint=hint)
    got = solve_tf(bc, math.hypot(tx - x, ty - y), v, 25, rule, hint=hint)
    assert np.float64(got).tobytes() == np.float64(want).tobytes()
