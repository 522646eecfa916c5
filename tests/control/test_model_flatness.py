"""Eqs. (8)-(13) and (21): the flatness maps against the model and against finite differences,
and the forward-integration identity (docs/paper-notes.md: integrating eq. (9) with the planned K(t)
lands on the planned end pose)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import PAPER_WALKER

from walkerd.control.flatness import evaluate, flat_to_state
from walkerd.control.model import a_matrix, b_vector, body_speeds, derivative
from walkerd.control.trajectory import Boundary, FlatTrajectory, TimeTransform, scale_derivatives

P = PAPER_WALKER


def plan_strategy():
    """Random plans: start heading, speed, turn rate, a target ahead and its heading."""
    return st.tuples(
        st.floats(-math.pi, math.pi),
        st.floats(0.1, 0.5),
        st.floats(-0.15, 0.15),
        st.floats(1.0, 5.0),
        st.floats(-0.6, 0.6),
        st.floats(-0.6, 0.6),
        st.floats(0.7, 1.3),
    )


def make_traj(
    th0: float, v0: float, w0: float, dist: float, bearing: float, dth: float, tf_scale: float
) -> FlatTrajectory:
    tx, ty = dist * math.cos(th0 + bearing), dist * math.sin(th0 + bearing)
    bc = Boundary.from_states(0.0, 0.0, th0, v0, w0, tx, ty, th0 + bearing + dth)
    return FlatTrajectory.fit(bc, tf_scale * dist / v0)


def test_wheel_speeds_round_trip() -> None:
    v, w = 0.27, -0.13
    wr, wl = (v + P.b * w) / P.r, (v - P.b * w) / P.r
    assert body_speeds(wr, wl, P) == (pytest.approx(v), pytest.approx(w))


@given(plan_strategy(), st.floats(1.0, 30.0))
@settings(max_examples=60)
def test_gains_equal_eq13_inverse_of_A(plan: tuple, F: float) -> None:
    """Eq. (13) as the paper writes it, ``K = A^-1 (V' - B F)``, with A from eq. (10)."""
    traj = make_traj(*plan)
    t = np.linspace(0.0, traj.tf, 7)
    ev = evaluate(*traj.derivatives(t), F, P)
    for i in range(t.size):
        A = a_matrix(ev.v[i], ev.w[i], P)
        K = np.linalg.solve(A, np.array([ev.v_dot[i], ev.w_dot[i]]) - b_vector(P) * F)
        np.testing.assert_allclose([ev.K_r[i], ev.K_l[i]], K, rtol=1e-9, atol=1e-12)
        # Eq. (21): p = min(K_r th_r', K_l th_l') / (F r).
        wr, wl = (ev.v[i] + P.b * ev.w[i]) / P.r, (ev.v[i] - P.b * ev.w[i]) / P.r
        assert math.isclose(
            ev.p[i], min(K[0] * wr, K[1] * wl) / (F * P.r), rel_tol=1e-9, abs_tol=1e-12
        )


@given(plan_strategy())
@settings(max_examples=40)
def test_flatness_maps_agree_with_finite_differences(plan: tuple) -> None:
    """theta' = w, v' and w' of eq. (11) against central differences of v, w and theta."""
    traj = make_traj(*plan)
    t = np.linspace(0.1 * traj.tf, 0.9 * traj.tf, 9)
    h = 1e-4
    _, v, w, vd, wd = flat_to_state(*traj.derivatives(t))
    thp, vp, wp, _, _ = flat_to_state(*traj.derivatives(t + h))
    thm, vm, wm, _, _ = flat_to_state(*traj.derivatives(t - h))
    np.testing.assert_allclose(
        np.unwrap(np.stack([thm, thp]), axis=0)[1] - np.unwrap(np.stack([thm, thp]), axis=0)[0],
        2 * h * w,
        atol=1e-8,
    )
    np.testing.assert_allclose((vp - vm) / (2 * h), vd, atol=1e-6)
    np.testing.assert_allclose((wp - wm) / (2 * h), wd, atol=1e-6)
    # And the heading and speed of (11) against the positions of (15).
    x1, y1 = traj.position(t + h)
    x0, y0 = traj.position(t - h)
    np.testing.assert_allclose(np.hypot(x1 - x0, y1 - y0) / (2 * h), v, rtol=1e-6)


def integrate_with_planned_gains(
    traj: FlatTrajectory, tt: TimeTransform, F: float, t_end: float, h: float
) -> np.ndarray:
    """RK4 of eq. (9), starting on the plan, with K(t) taken from the plan at every stage."""
    n = round(t_end / h)
    times = np.concatenate([np.arange(n) * h, np.arange(n) * h + h / 2, np.arange(n) * h + h])

    def gains_at(tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, u1, u2, u3 = tt.evaluate(tq)
        ev = evaluate(*scale_derivatives(traj.derivatives(u), u1, u2, u3), F, P)
        return ev.K_r, ev.K_l

    kr, kl = gains_at(times)
    kr0, krm, kr1 = kr[:n], kr[n : 2 * n], kr[2 * n :]
    kl0, klm, kl1 = kl[:n], kl[n : 2 * n], kl[2 * n :]
    u, u1, u2, u3 = tt.evaluate(np.array([0.0]))
    ev0 = evaluate(*scale_derivatives(traj.derivatives(u), u1, u2, u3), F, P)
    x, y = (float(c[0]) for c in traj.position(np.array([0.0])))
    s = np.array([x, y, float(ev0.theta[0]), float(ev0.v[0]), float(ev0.w[0])])
    for i in range(n):

        def f(z: np.ndarray, a: float, b: float) -> np.ndarray:
            return np.array(derivative(z[2], z[3], z[4], a, b, F, P))

        k1 = f(s, kr0[i], kl0[i])
        k2 = f(s + h / 2 * k1, krm[i], klm[i])
        k3 = f(s + h / 2 * k2, krm[i], klm[i])
        k4 = f(s + h * k3, kr1[i], kl1[i])
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


@given(plan_strategy(), st.sampled_from([1.0, 0.6, 1.4]))
@settings(max_examples=8)
def test_forward_integration_lands_on_planned_pose(plan: tuple, s: float) -> None:
    """Integrating eq. (9) with the planned (possibly time-scaled) K(t) follows the plan."""
    traj = make_traj(*plan)
    tt = TimeTransform(s=s, alpha=1.0)
    # A force large enough that both contact forces stay positive (K >= 0) along the plan.
    tq = np.linspace(0.0, traj.tf, 200)
    ev = evaluate(*traj.derivatives(tq), 1.0, P)
    F = 2.0 * float(np.max(P.m * np.abs(ev.v_dot) + P.I * np.abs(ev.w_dot) / P.b)) + 10.0
    # Stay inside the plan: u(t) <= alpha + s t, and u(t) <= s t for s > 1.
    h = 5e-3
    t_end = h * math.floor(min(6.0, traj.tf - tt.alpha, traj.tf / s) / h)
    end = integrate_with_planned_gains(traj, tt, F, t_end, h)
    u_end = tt.evaluate(np.array([t_end]))[0]
    xe, ye = (float(c[0]) for c in traj.position(u_end))
    th_e = float(
        flat_to_state(
            *scale_derivatives(traj.derivatives(u_end), *tt.evaluate(np.array([t_end]))[1:])
        )[0][0]
    )
    assert math.hypot(end[0] - xe, end[1] - ye) < 1e-6
    assert abs(math.remainder(end[2] - th_e, 2 * math.pi)) < 1e-6
