"""The warm start of a replan from the last plan (docs/paper-notes.md item 15): the same
``t_f`` as the full search of (16) within its stated tolerance, and the same ``n`` of
Algorithm 1's scaling loop as the paper's loops, for random boundaries."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from walkerd.control.algorithm1 import (
    Direction,
    Planner,
    algorithm1,
    fit_to_target,
    unscaled_stats,
    warm_grid_stats,
    warm_scaled,
    warm_window,
)
from walkerd.control.model import State
from walkerd.control.reference import algorithm1_plain
from walkerd.control.trajectory import (
    Boundary,
    FlatTrajectory,
    TfRule,
    cost_tf,
    optimal_tf,
    solve_tf,
    speed_quartic,
    warm_fit,
    warm_ratios,
    warm_tolerance,
    warm_width,
)

RULE = TfRule.gauss_legendre(16)
GRID, PASSES = 24, 3


WALK_POSES = st.tuples(
    st.floats(-50.0, 50.0),
    st.floats(-50.0, 50.0),
    st.floats(-math.pi, math.pi),
    st.floats(0.03, 0.6),
    st.floats(-0.25, 0.25),
    st.floats(0.3, 8.0),
    st.floats(-1.3, 1.3),
    st.floats(-1.6, 1.6),
)
"""A pose, speeds and a target ahead as in a walk: ``(x, y, theta, v, w, distance, bearing,
heading change)`` (m, rad, m/s, rad/s)."""


def boundaries() -> st.SearchStrategy[tuple[Boundary, float]]:
    """A boundary (14) to a target ahead, and the speed: as in a walk (any pose)."""
    return WALK_POSES.map(_boundary)


def _boundary(a: tuple[float, ...]) -> tuple[Boundary, float]:
    x, y, th, v, w, d, brg, dth = a
    target = (x + d * math.cos(th + brg), y + d * math.sin(th + brg), th + dth)
    return Boundary.from_states(x, y, th, v, w, *target), v


@given(boundaries(), st.floats(-5.0, 5.0))
def test_warm_tf_equals_the_full_search_within_two_final_steps(
    bv: tuple[Boundary, float], steps: float
) -> None:
    """A hint within five final grid steps of the full search's ``t_f`` (a replan's is
    within one) gives ``t_f`` within :func:`warm_tolerance` of it (in ``log t_f``), and
    never a larger cost (16) than a dense scan's minimum allows."""
    bc, v = bv
    full = optimal_tf(bc, v, GRID, RULE, PASSES)
    assume(math.isfinite(full))
    step = warm_width(GRID, PASSES) / (GRID - 1)
    warm = optimal_tf(bc, v, GRID, RULE, PASSES, hint=full * math.exp(steps * step))
    assert abs(math.log(warm / full)) <= warm_tolerance(GRID, PASSES) * (1 + 1e-9)
    # Against an independent reference: the cost at the warm t_f is within the cost's
    # variation over one final step of the best of a fine scan around it.
    q = speed_quartic(bc, RULE)
    fine = np.exp(np.linspace(math.log(full) - 0.05, math.log(full) + 0.05, 4001))
    j = cost_tf(q, fine, RULE, v)
    jw = float(cost_tf(q, np.array([warm]), RULE, v)[0])
    near = np.abs(np.log(fine / warm)) <= step
    assert jw <= float(j[near].max()) + 1e-15


def test_warm_tf_tolerance_is_two_final_steps() -> None:
    """The tolerance by hand for the configured search: log 8 narrowed twice to two steps of
    23, the last pass's step, twice."""
    width = 2 * (2 * math.log(8.0) / 23) / 23
    assert warm_width(24, 3) == pytest.approx(width, rel=1e-12)
    assert warm_tolerance(24, 3) == pytest.approx(2 * width / 23, rel=1e-12)


@given(boundaries(), st.sampled_from([0.5, 0.9, 1.1, 2.0]))
def test_a_far_hint_falls_back_to_the_full_search(
    bv: tuple[Boundary, float], factor: float
) -> None:
    """A hint 10 % or more off: the optimum is at the warm bracket's edge (or the bracket
    leaves the search's range), so the full search runs and gives its ``t_f`` bit for bit."""
    bc, v = bv
    full = optimal_tf(bc, v, GRID, RULE, PASSES)
    assume(math.isfinite(full))
    q = speed_quartic(bc, RULE)
    # Only where J has one minimum near the optimum (the warm bracket is then one-sided).
    half = 0.5 * warm_width(GRID, PASSES)
    span = np.exp(math.log(full * factor) + np.array([-half, 0.0, half]))
    j = cost_tf(q, span, RULE, v)
    assume(bool(np.all(np.diff(j) > 0) or np.all(np.diff(j) < 0)))
    assert optimal_tf(bc, v, GRID, RULE, PASSES, hint=full * factor) == full


def situations() -> st.SearchStrategy[tuple[float, ...]]:
    """Guidance situations (as tests/control/test_algorithm1.py's): state, target, force."""
    return st.tuples(
        st.floats(-math.pi, math.pi),
        st.floats(0.03, 0.6),
        st.floats(-0.25, 0.25),
        st.floats(0.3, 8.0),
        st.floats(-1.3, 1.3),
        st.floats(-1.6, 1.6),
        st.floats(0.1, 40.0),
        st.floats(0.002, 0.03),
    )


def _replan(sit: tuple[float, ...]) -> tuple[State, State, tuple[float, float, float], float]:
    """The state of a first plan and of the replan ``ds`` metres further along the heading."""
    th, v, w, d, brg, dth, F, ds = sit
    s0 = State(0.0, 0.0, th, v, w)
    s1 = State(ds * math.cos(th), ds * math.sin(th), th + w * ds / v, v, w)
    target = (d * math.cos(th + brg), d * math.sin(th + brg), th + dth)
    return s0, s1, target, F


@pytest.mark.slow  # the paper's plain loops, 60 times (a second or more)
@given(situations())
@settings(max_examples=60)
def test_warm_scaling_loop_takes_the_papers_n(planner: Planner, sit: tuple) -> None:
    """Warm-started from the last plan's ``n``, Algorithm 1's scaling loop (when it accepts
    the warm ``n``, in the branch the paper's loops run) ends where the paper's loops do on
    the same trajectory."""
    s0, s1, target, F = _replan(sit)
    first = algorithm1(s0, F, target, planner)
    plan = first.plan
    assume(plan is not None and plan.direction is not Direction.KEEP)
    assert plan is not None
    traj = fit_to_target(s1, target, planner)
    assert traj is not None
    warm = warm_scaled(traj, plan, target, plan.direction, F, planner)
    assume(warm is not None)
    assert warm is not None
    tf, n, _, _ = algorithm1_plain(s1, F, target, planner)
    assert traj.tf == pytest.approx(tf, rel=1e-12)
    # (Algorithm 1 consults the warm loop only in the branch its tests on the unscaled
    # trajectory take: the paper's loops must run the plan's branch here too.)
    assume(n != 0 and (n < 0) == (plan.direction is Direction.INCREASE))
    signed = -warm[2] if plan.direction is Direction.INCREASE else warm[2]
    assert signed == n


@given(situations())
@settings(max_examples=80)
def test_warm_replan_reaches_the_same_decision(planner: Planner, sit: tuple) -> None:
    """A replan warm-started from the last plan accepts or rejects as the full replan does
    (the same reason, branch and ``n``), its ``t_f`` within the search's tolerance and its
    gains close (they move with ``t_f`` only)."""
    s0, s1, target, F = _replan(sit)
    first = algorithm1(s0, F, target, planner)
    assume(first.plan is not None)
    full = algorithm1(s1, F, target, planner)
    warm = algorithm1(s1, F, target, planner, previous=first.plan)
    assert warm.reason is full.reason
    if full.plan is None:
        assert warm.plan is None
        return
    assert warm.plan is not None
    assert (warm.plan.direction, warm.plan.n) == (full.plan.direction, full.plan.n)
    tol = warm_tolerance(planner.tf_grid, 3)
    assert abs(math.log(warm.plan.trajectory.tf / full.plan.trajectory.tf)) <= tol * (1 + 1e-9)
    assert warm.K_r == pytest.approx(full.K_r, rel=0.02, abs=1e-3)
    assert warm.K_l == pytest.approx(full.K_l, rel=0.02, abs=1e-3)


def test_no_warm_start_for_another_target(planner: Planner) -> None:
    """A previous plan to another target is not used: the full search's plan bit for bit."""
    s0 = State(0.0, 0.0, 0.0, 0.3, 0.0)
    first = algorithm1(s0, 10.0, (3.0, 0.5, 0.2), planner)
    assert first.plan is not None
    s1 = State(0.01, 0.0, 0.0, 0.3, 0.0)
    other = (3.0, 0.6, 0.2)
    a = algorithm1(s1, 10.0, other, planner, previous=first.plan)
    b = algorithm1(s1, 10.0, other, planner)
    assert a.plan is not None and b.plan is not None
    np.testing.assert_array_equal(a.plan.trajectory.coeffs, b.plan.trajectory.coeffs)
    assert (a.K_r, a.K_l) == (b.K_r, b.K_l)


@given(situations(), st.sampled_from([Direction.DECREASE, Direction.INCREASE]), st.integers(1, 100))
def test_warm_grid_row_zero_is_the_unscaled_trajectory(
    planner: Planner, sit: tuple, direction: Direction, n: int
) -> None:
    """The warm start's one pass (:func:`warm_grid_stats`) holds the unscaled trajectory's
    statistics in its row 0 (``s = 1`` gives ``u = t``, ``u' = 1``, ``u'' = -0`` exactly):
    :func:`unscaled_stats`'s numbers (to the matrix product's rounding)."""
    s0, _, target, F = _replan(sit)
    first = algorithm1(s0, F, target, planner)
    assume(first.plan is not None)
    assert first.plan is not None
    plan = dataclasses.replace(first.plan, direction=direction, n=n)
    stw = warm_grid_stats(plan.trajectory, plan, target, F, planner)
    first, last = warm_window(n, planner.n_max)
    assert stw is not None and stw.p.size == 1 + last - first + 1
    st0 = unscaled_stats(plan.trajectory, F, planner)
    for a, b in zip(st0, stw, strict=True):
        np.testing.assert_allclose(b[:1], a, rtol=1e-12, atol=1e-15)


# -- the compiled warm path: the same trajectory as the boundary, the search and the fit -----


def _pose_target(a: tuple[float, ...]) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    x, y, th, v, w, d, brg, dth = a
    return (x, y, th, v, w), (x + d * math.cos(th + brg), y + d * math.sin(th + brg), th + dth)


@settings(max_examples=300)
@given(
    WALK_POSES,
    st.one_of(st.none(), st.floats(-8.0, 8.0), st.sampled_from([math.inf, -1.0, 0.0])),
)
def test_warm_fit_is_the_boundary_the_search_and_the_fit_bit_for_bit(
    a: tuple[float, ...], steps: float | None
) -> None:
    """:func:`~walkerd.control.trajectory.warm_fit` gives the very trajectory of
    ``FlatTrajectory.fit(bc, solve_tf(bc, ...))`` when it gives one; ``None`` only when the
    warm start of :func:`solve_tf` does not settle (its candidates leave the full search's
    range, or their least cost is at an end or not finite)."""
    (x, y, th, v, w), target = _pose_target(a)
    chord = math.hypot(target[0] - x, target[1] - y)
    bc = Boundary.from_states(x, y, th, v, w, *target)
    full = solve_tf(bc, chord, v, GRID, RULE, PASSES)
    assume(math.isfinite(full))
    if steps is None:
        hint = None
    elif steps in (math.inf, -1.0, 0.0):
        hint = steps
    else:
        hint = full * math.exp(steps * warm_width(GRID, PASSES) / (GRID - 1))
    got = warm_fit(x, y, th, v, w, target, chord, hint, GRID, RULE, PASSES)
    tf = solve_tf(bc, chord, v, GRID, RULE, PASSES, hint)
    if got is None:
        if hint is None or not (hint > 0.0 and math.isfinite(hint)):
            return
        tfs = hint * warm_ratios(GRID, PASSES)
        lo, hi = math.log(0.5 * chord / v), math.log(4.0 * chord / v)
        if math.exp(lo) <= tfs[0] and tfs[-1] <= math.exp(hi):
            j = cost_tf(speed_quartic(bc, RULE), tfs, RULE, v)
            assert not np.isfinite(j).all() or int(np.argmin(j)) in (0, GRID - 1)
        return
    want = FlatTrajectory.fit(bc, tf)
    assert np.float64(got.tf).tobytes() == np.float64(want.tf).tobytes()
    assert got.coeffs.tobytes() == want.coeffs.tobytes()
    assert got.deriv.tobytes() == want.deriv.tobytes()
    assert got.coeffs.shape == (2, 6) and got.deriv.shape == (6, 5)


def test_warm_fit_leaves_a_non_finite_heading_to_the_full_procedure() -> None:
    target = (2.0, 1.0, math.nan)
    chord = math.hypot(2.0, 1.0)
    assert warm_fit(0.0, 0.0, 0.2, 0.4, 0.0, target, chord, 5.0, GRID, RULE) is None
