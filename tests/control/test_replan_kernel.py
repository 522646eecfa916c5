"""The compiled hot path of a replan (walkerd/control/_replan.c, issue 13) against numpy
transcriptions of the equations it implements, written here independently of it: the fit
(15), the t_f cost (16), and Algorithm 1's candidate statistics by the composition of
:mod:`walkerd.control.flatness` and :mod:`walkerd.control.trajectory`'s array functions,
(11), (20), (9), (21) and (12)-(13), for any trajectory, push and yaw moment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import plan_situations

from walkerd.control import _replan
from walkerd.control.algorithm1 import (
    CandidateStats,
    Direction,
    Plan,
    Planner,
    candidate_stats,
    grid_stats,
)
from walkerd.control.flatness import contact_forces, gains, passive_index, speeds
from walkerd.control.trajectory import (
    HERMITE,
    Boundary,
    FlatTrajectory,
    TfRule,
    TimeTransform,
    cost_tf,
    optimal_tf,
    scale_speeds,
    speed_quartic,
    time_transform,
)

RTOL = 1e-9
"""The kernel and the references round differently (the order of sums, a power by products
or by ``**``): equal to this, relative to each number or, for a number that is rounding
noise about zero, to the largest of its kind."""


def boundary(sit: tuple[float, ...]) -> tuple[Boundary, float]:
    th, v, w, d, brg, dth, *_ = sit
    tx, ty = d * math.cos(th + brg), d * math.sin(th + brg)
    return Boundary.from_states(0.0, 0.0, th, v, w, tx, ty, th + dth), v


def close(got: np.ndarray, want: np.ndarray, scale: float = 1.0) -> None:
    """Equal to ``RTOL`` (relative, or absolute against ``scale`` for numbers near zero),
    non-finite where the reference is, with its sign."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape
    fin = np.isfinite(want)
    np.testing.assert_array_equal(np.isfinite(got), fin)
    np.testing.assert_array_equal(got[~fin], want[~fin])  # (nan where nan, inf with its sign)
    np.testing.assert_allclose(got[fin], want[fin], rtol=RTOL, atol=RTOL * scale)


# -- the references --------------------------------------------------------------------------


def reference_fit(bc: Boundary, tf: float) -> tuple[np.ndarray, np.ndarray]:
    """(15) by the Hermite basis in numpy, and the derivatives' coefficients by the power
    rule: ``coeffs`` (2, 6), ``deriv`` (6, 5)."""
    weights = np.array((bc.p0, bc.d0 * tf, bc.a0 * tf**2, bc.pf, bc.df * tf, bc.af * tf**2))
    coeffs = ((HERMITE.T @ weights) * (tf ** -np.arange(6.0))[:, None]).T
    deriv = np.zeros((6, 5))
    for j in range(2):
        c = np.polynomial.Polynomial(coeffs[j])
        for order in (1, 2, 3):
            dc = c.deriv(order).coef
            deriv[3 * j + order - 1, : dc.size] = dc
    return coeffs, deriv


def reference_quartic(bc: Boundary, rule: TfRule) -> np.ndarray:
    """``|dP/dtau|^2`` at the nodes as quartics in t_f, from its definition: ``dP/dtau =
    H3' (p_f - p_0) + t_f (H1' d_0 + H4' d_f) + t_f^2 (H2' a_0 + H5' a_f)``, squared."""
    g0 = np.outer(rule.hd[3], bc.pf - bc.p0)
    g1 = np.outer(rule.hd[1], bc.d0) + np.outer(rule.hd[4], bc.df)
    g2 = np.outer(rule.hd[2], bc.a0) + np.outer(rule.hd[5], bc.af)
    dot = lambda a, b: (a * b).sum(axis=1)  # noqa: E731
    return np.array(
        (dot(g0, g0), 2 * dot(g0, g1), dot(g1, g1) + 2 * dot(g0, g2), 2 * dot(g1, g2), dot(g2, g2))
    )


def reference_cost(quartic: np.ndarray, tfs: np.ndarray, rule: TfRule, v0: float) -> np.ndarray:
    """(16) by quadrature: ``sum_i w_i (sqrt(P_i(t_f)) / t_f - v0)^2``."""
    tf = tfs[:, None]
    sq = sum(quartic[k] * tf**k for k in range(5))
    return ((np.sqrt(np.maximum(sq, 0.0)) / tf - v0) ** 2) @ rule.weights


def reference_stats(
    traj: FlatTrajectory, s: np.ndarray, F: float, pl: Planner, M: float
) -> CandidateStats:
    """Algorithm 1's test quantities by the flatness maps over the grid of ``s`` and the
    window: the speeds (11) of the trajectory at ``u``, scaled (20), the contact forces (9),
    the passive index (21); the minimum p and maximum v and |w| over the samples inside the
    plan (NaN skipped), the gains (12)-(13) and p at t = 0."""
    u, u1, u2, _ = time_transform(s[:, None], pl.alpha, pl.window, pl.window_e)
    v, w, v_dot, w_dot = scale_speeds(*speeds(*traj.derivatives(u)), u1, u2)
    T_r, T_l = contact_forces(v_dot, w_dot, F, pl.params, M)
    p = passive_index(T_r, T_l, F)
    inside = u <= traj.tf
    K_r, K_l = gains(v[:, 0], w[:, 0], T_r[:, 0], T_l[:, 0], pl.params)
    return CandidateStats(
        np.fmin.reduce(np.where(inside, p, np.inf), axis=1),
        np.fmax.reduce(np.where(inside, v, -np.inf), axis=1),
        np.fmax.reduce(np.where(inside, np.abs(w), -np.inf), axis=1),
        K_r,
        K_l,
        p[:, 0],
    )


# -- the kernel against them -----------------------------------------------------------------


@given(plan_situations(0.05), st.floats(0.2, 30.0))
@settings(max_examples=80, deadline=None)
def test_the_fit_is_the_hermite_quintic(sit: tuple[float, ...], tf: float) -> None:
    bc, _ = boundary(sit)
    traj = FlatTrajectory.fit(bc, tf)
    coeffs, deriv = reference_fit(bc, tf)
    scale = float(np.abs(bc.rows).max()) + 1.0
    close(traj.coeffs, coeffs, scale)
    close(traj.deriv, deriv, scale * 60.0)


@given(plan_situations(0.05))
@settings(max_examples=80, deadline=None)
def test_the_speed_quartic_is_the_square_of_the_hermite_derivative(
    planner: Planner, sit: tuple[float, ...]
) -> None:
    bc, _ = boundary(sit)
    want = reference_quartic(bc, planner.rule)
    close(speed_quartic(bc, planner.rule), want, float(np.abs(want).max()))


@given(plan_situations(0.05))
@settings(max_examples=80, deadline=None)
def test_the_tf_cost_is_the_quadrature_of_16(planner: Planner, sit: tuple[float, ...]) -> None:
    bc, v = boundary(sit)
    q = speed_quartic(bc, planner.rule)
    tfs = np.geomspace(0.5 * bc.chord / v, 4.0 * bc.chord / v, 37)
    want = reference_cost(q, tfs, planner.rule, v)
    close(cost_tf(q, tfs, planner.rule, v), want, float(np.abs(want).max()))


@given(plan_situations(0.05))
@settings(max_examples=60, deadline=None)
def test_candidate_statistics_are_the_flatness_maps_over_the_grid(
    planner: Planner, sit: tuple[float, ...]
) -> None:
    bc, v = boundary(sit)
    F, M = sit[6], sit[7]
    tf = optimal_tf(bc, v, planner.tf_grid, planner.rule)
    if not (math.isfinite(tf) and tf > 0):
        return
    traj = FlatTrajectory.fit(bc, tf)
    for s in (np.ones(1), planner.s_decrease, planner.s_increase):
        with np.errstate(all="ignore"):
            want = reference_stats(traj, s, F, planner, M)
        got = candidate_stats(traj, s, F, planner, M)
        for g, r in zip(got, want, strict=True):
            fin = r[np.isfinite(r)]
            close(g, r, max(float(np.abs(fin).max()) if fin.size else 0.0, 1.0))


def test_a_plan_ending_inside_the_window_leaves_its_tail_out(planner: Planner) -> None:
    """A target 0.3 m ahead at 0.5 m/s: t_f below the window's end; the grid's statistics
    (precomputed transforms) are the reference's, samples past t_f excluded."""
    bc, v = boundary((0.0, 0.5, 0.0, 0.3, 0.1, 0.0, 10.0, 0.0))
    traj = FlatTrajectory.fit(bc, optimal_tf(bc, v, planner.tf_grid, planner.rule))
    assert traj.tf < planner.window_end
    want = reference_stats(traj, planner.s_decrease, 10.0, planner, 0.0)
    for g, r in zip(grid_stats(traj, planner.decrease_grid, 10.0, planner), want, strict=True):
        close(g, r, max(float(np.abs(r[np.isfinite(r)]).max()), 1.0))


def test_the_same_inputs_give_the_same_bits(planner: Planner) -> None:
    bc, v = boundary((0.4, 0.3, 0.05, 2.0, 0.3, 0.5, 12.0, 0.4))
    traj = FlatTrajectory.fit(bc, optimal_tf(bc, v, planner.tf_grid, planner.rule))
    a = grid_stats(traj, planner.increase_grid, 12.0, planner, 0.4)
    b = grid_stats(traj, planner.increase_grid, 12.0, planner, 0.4)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))


def test_a_buffer_of_the_wrong_size_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="rows: 12 doubles expected"):
        _replan.fit(np.zeros(10), HERMITE, 1.0, np.empty(12), np.empty(30))
    with pytest.raises(ValueError, match="out: 6 doubles expected"):
        z = np.zeros(41)
        _replan.candidate_stats(
            np.zeros(30), z, z, z, np.empty(5), 1, 41, False, 1.0, 1.0, 0.0, 1, 1, 1, 1
        )
    with pytest.raises(ValueError, match="not C-contiguous"):  # a strided view is refused
        _replan.fit(np.zeros((6, 4))[:, ::2], HERMITE, 1.0, np.empty(12), np.empty(30))
    with pytest.raises(TypeError, match="float64"):  # 12 int64 are 12 doubles' bytes: refused
        _replan.fit(np.zeros(12, dtype=np.int64), HERMITE, 1.0, np.empty(12), np.empty(30))
    with pytest.raises(TypeError, match="float64"):
        _replan.fit(np.zeros(24, dtype=np.float32), HERMITE, 1.0, np.empty(12), np.empty(30))
    with pytest.raises(TypeError, match="float64"):  # bytes have no float64 format
        _replan.fit(bytes(96), HERMITE, 1.0, np.empty(12), np.empty(30))
    with pytest.raises(ValueError, match="read-only"):  # a read-only output
        out = np.empty(12)
        out.setflags(write=False)
        _replan.fit(np.zeros(12), HERMITE, 1.0, out, np.empty(30))


@given(
    plan_situations(0.05), st.floats(0.0, 12.0), st.sampled_from(("decrease", "increase", "keep"))
)
@settings(max_examples=60, deadline=None)
def test_a_held_plan_gives_the_gains_of_its_full_evaluation(
    planner: Planner, sit: tuple[float, ...], t: float, branch: str
) -> None:
    """:meth:`Plan.gains_at` (the hot path of holding a plan) against :meth:`Plan.sample`, the
    flatness maps (11)-(13), (21) on the scaled derivatives (20), at any time of the plan
    and past its end (the trajectory held at ``t_f``)."""
    bc, v = boundary(sit)
    F, M = sit[6], sit[7]
    tf = optimal_tf(bc, v, planner.tf_grid, planner.rule)
    if not (math.isfinite(tf) and tf > 0):
        return
    s = {"decrease": planner.s_decrease[3], "increase": planner.s_increase[3], "keep": 1.0}
    plan = Plan(
        FlatTrajectory.fit(bc, tf),
        TimeTransform(float(s[branch]), planner.alpha),
        F,
        4,
        Direction.KEEP,
        0.0,
        0.0,
        0.0,
        M,
    )
    with np.errstate(all="ignore"):
        ev = plan.sample(t, planner.params)
    got = plan.gains_at(t, planner)
    want = (float(ev.K_r), float(ev.K_l), float(ev.p))
    for g, r in zip(got, want, strict=True):
        close(np.array(g), np.array(r), max(abs(r) if math.isfinite(r) else 0.0, 1.0))


def test_a_count_that_overflows_or_is_no_size_is_refused_before_any_read() -> None:
    """The counts come from Python: a product that would wrap round to a short buffer's size,
    or a count below 1 where one is needed, is a ValueError (never a read past a buffer)."""
    e = np.empty(0)
    with pytest.raises(ValueError, match="not a size"):
        _replan.tf_costs(e, e, np.ones(1), 1.0, np.empty(1), 2**61, 1)
    with pytest.raises(ValueError, match="not a size"):
        _replan.speed_quartic(np.zeros(12), np.zeros(125), np.zeros(5), 2**62 + 1)
    with pytest.raises(ValueError, match="not a size"):
        _replan.candidate_stats(
            np.zeros(30), e, e, e, e, 2**61, 1, False, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0
        )
    with pytest.raises(ValueError, match="quadrature nodes"):
        _replan.tf_costs(e, e, e, 1.0, e, 0, 0)
    with pytest.raises(ValueError, match="not a size"):
        _replan.tf_costs(np.zeros(5), np.zeros(1), e, 1.0, e, 1, -1)


def test_the_passive_index_is_numpys_minimum_at_infinite_accelerations(planner: Planner) -> None:
    """``p = min(T_r, T_l) / F`` with numpy's minimum, NaN when either force is: with
    ``u'' = +-inf`` on a turning trajectory both accelerations are infinite, one force is
    ``-inf + inf`` (NaN) and the other infinite; ``p`` is NaN (the window's ``fmin`` then
    skips the sample, as the reference does), not the infinite force over ``F``."""
    one = np.ones((1, 1))
    deriv = np.zeros((6, 5))
    deriv[0, 0] = 1.0  # y1' = 1 m/s
    deriv[4, 0] = 0.5  # y2'' = 0.5 m/s^2: w = 0.5 rad/s
    out = np.empty((6, 1))
    prm = planner.params
    for u2 in (np.inf, -np.inf):
        args = (False, 5.0, 10.0, 0.0, prm.m, prm.I, prm.b, prm.r)
        _replan.candidate_stats(deriv, np.zeros((1, 1)), one, one * u2, out, 1, 1, *args)
        assert math.isnan(out[5, 0]) and math.isnan(out[0, 0]), (u2, out[:, 0])


def test_a_held_plan_sampled_long_before_its_start_gives_non_finite_gains_not_an_error(
    planner: Planner,
) -> None:
    """``t`` far before the plan (a clock that went back): ``exp(-t / alpha)`` overflows; the
    gains are not finite (the safety gate then gives Kc), as :meth:`Plan.sample`'s are."""
    bc, v = boundary((0.2, 0.3, 0.0, 2.0, 0.2, 0.3, 10.0, 0.0))
    plan = Plan(
        FlatTrajectory.fit(bc, optimal_tf(bc, v, planner.tf_grid, planner.rule)),
        TimeTransform(float(planner.s_increase[2]), planner.alpha),
        10.0,
        3,
        Direction.INCREASE,
        0.0,
        0.0,
        0.0,
    )
    K_r, K_l, _ = plan.gains_at(-800.0 * planner.alpha, planner)
    assert not (math.isfinite(K_r) and math.isfinite(K_l))


# -- nearest: the route line's nearest sample (walkerd.control.route.RouteLine.errors) -------


def reference_nearest(xs: np.ndarray, ys: np.ndarray, lo: int, hi: int, x: float, y: float):
    d2 = (xs[lo:hi] - x) ** 2 + (ys[lo:hi] - y) ** 2
    i = int(d2.argmin())
    return i, float(d2[i])


coordinate = st.one_of(
    st.floats(-20.0, 20.0),
    st.sampled_from([0.0, -0.0, 1.0, math.nan, math.inf, -math.inf]),
)


@settings(max_examples=300)
@given(
    st.lists(st.tuples(coordinate, coordinate), min_size=1, max_size=40),
    st.integers(0, 45),
    st.integers(1, 50),
    coordinate,
    coordinate,
)
def test_nearest_is_numpys_argmin_bit_for_bit(
    pts: list[tuple[float, float]], lo: int, span: int, x: float, y: float
) -> None:
    """The index and squared distance of numpy's argmin of the slice's squared distances:
    the first of equals, the first NaN if any, ``hi`` past the end the end; an empty slice a
    ValueError, as numpy's argmin of an empty array."""
    xs = np.array([p[0] for p in pts])
    ys = np.array([p[1] for p in pts])
    hi = lo + span
    with np.errstate(all="ignore"):
        if lo >= len(pts):
            with pytest.raises(ValueError):
                reference_nearest(xs, ys, lo, hi, x, y)
            with pytest.raises(ValueError):
                _replan.nearest(xs, ys, lo, hi, x, y)
            return
        i, d2 = reference_nearest(xs, ys, lo, hi, x, y)
    got_i, got_d2 = _replan.nearest(xs, ys, lo, hi, x, y)
    assert got_i == i
    assert np.array_equal(np.float64(got_d2), np.float64(d2), equal_nan=True)
    assert math.copysign(1.0, got_d2) == math.copysign(1.0, d2)


def test_nearest_refuses_what_is_not_two_equal_float64_buffers() -> None:
    xs = np.zeros(4)
    with pytest.raises(ValueError):
        _replan.nearest(xs, np.zeros(3), 0, 4, 0.0, 0.0)
    with pytest.raises(TypeError):
        _replan.nearest(np.zeros(4, dtype=np.float32), np.zeros(4, dtype=np.float32), 0, 4, 0, 0)
    with pytest.raises((TypeError, ValueError)):  # (a strided view: numpy's buffer refuses)
        _replan.nearest(np.zeros((4, 2))[:, 0], xs, 0, 4, 0.0, 0.0)
    with pytest.raises(ValueError):
        _replan.nearest(xs, xs, -1, 4, 0.0, 0.0)


# -- warm_tf: the warm start of (16)'s search in one call ------------------------------------


@settings(max_examples=200)
@given(
    plan_situations(0.05),
    st.one_of(st.floats(0.01, 50.0), st.sampled_from([1e300, 1e-300])),
    st.integers(3, 40),
)
def test_warm_tf_is_speed_quartic_then_tf_costs_of_the_products_bit_for_bit(
    planner: Planner, sit: tuple[float, ...], hint: float, grid: int
) -> None:
    """The quartic of :func:`speed_quartic` and the least cost's index of ``tf_costs`` on
    numpy's ``hint * ratios``, to the bit (also where a cost is not finite: -1)."""
    bc, v = boundary(sit)
    rule = planner.rule
    q = rule.nodes.size
    ratios = np.exp(np.linspace(-0.2, 0.2, grid))
    with np.errstate(all="ignore"):
        tfs = hint * ratios
        want_quartic = speed_quartic(bc, rule)
        want = _replan.tf_costs(want_quartic, rule.weights, tfs, v, np.empty(grid), q, grid)
    quartic = np.empty((5, q))
    got = _replan.warm_tf(bc.rows, rule.gram, rule.weights, ratios, hint, v, quartic, q, grid)
    assert got == want
    assert quartic.tobytes() == want_quartic.tobytes()


def test_warm_tf_refuses_buffers_of_the_wrong_size(planner: Planner) -> None:
    rule = planner.rule
    q = rule.nodes.size
    bc, v = boundary((0.1, 0.5, 0.1, 2.0, 0.2, 0.1))
    ratios = np.ones(5)
    with pytest.raises(ValueError):
        _replan.warm_tf(bc.rows, rule.gram, rule.weights, ratios, 1.0, v, np.empty(3), q, 5)
    with pytest.raises(ValueError):
        _replan.warm_tf(bc.rows, rule.gram, rule.weights, ratios, 1.0, v, np.empty((5, q)), q, 6)
    with pytest.raises(ValueError):
        _replan.warm_tf(bc.rows, rule.gram, rule.weights, ratios, 1.0, v, np.empty((5, q)), 0, 5)
