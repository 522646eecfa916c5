"""Algorithm 1's precomputed candidate grids (issue 13): the unscaled trajectory's statistics
and those of the slow-down and speed-up candidates, with their time transforms computed once
per planner, are the general :func:`candidate_stats`'s, bit for bit, for any trajectory."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from testkit import plan_situations

from walkerd.control.algorithm1 import (
    CandidateStats,
    Planner,
    candidate_stats,
    grid_stats,
    unscaled_stats,
)
from walkerd.control.trajectory import Boundary, FlatTrajectory, optimal_tf


def same(a: CandidateStats, b: CandidateStats) -> None:
    for x, y in zip(a, b, strict=True):
        assert x.shape == y.shape
        np.testing.assert_array_equal(x, y)  # (nan where nan, the same numbers elsewhere)
        assert x.tobytes() == y.tobytes()  # bit for bit (the sign of a zero too)


def fitted(pl: Planner, sit: tuple) -> tuple[FlatTrajectory, float, float] | None:
    th, v, w, d, brg, dth, F, M = sit
    bc = Boundary.from_states(
        0.0, 0.0, th, v, w, d * math.cos(th + brg), d * math.sin(th + brg), th + dth
    )
    tf = optimal_tf(bc, v, pl.tf_grid, pl.rule)
    if not (math.isfinite(tf) and tf > 0):
        return None
    return FlatTrajectory.fit(bc, tf), F, M


@given(plan_situations())
@settings(max_examples=60, deadline=None)
def test_the_precomputed_grids_give_the_general_statistics_bit_for_bit(
    planner: Planner, sit: tuple
) -> None:
    got = fitted(planner, sit)
    if got is None:
        return
    traj, F, M = got
    with np.errstate(all="ignore"):
        same(unscaled_stats(traj, F, planner, M), candidate_stats(traj, np.ones(1), F, planner, M))
        dec = candidate_stats(traj, planner.s_decrease, F, planner, M)
        same(grid_stats(traj, planner.decrease_grid, F, planner, M), dec)
        inc = candidate_stats(traj, planner.s_increase, F, planner, M)
        same(grid_stats(traj, planner.increase_grid, F, planner, M), inc)


def test_a_plan_shorter_than_the_window_leaves_its_tail_out_the_same_way(
    planner: Planner,
) -> None:
    """A target close ahead: ``t_f`` below the window's end, samples past it excluded."""
    got = fitted(planner, (0.0, 0.5, 0.0, 0.3, 0.1, 0.0, 10.0, 0.0))
    assert got is not None
    traj, F, M = got
    assert traj.tf < planner.window_end
    same(unscaled_stats(traj, F, planner, M), candidate_stats(traj, np.ones(1), F, planner, M))
    same(
        grid_stats(traj, planner.increase_grid, F, planner, M),
        candidate_stats(traj, planner.s_increase, F, planner, M),
    )


def test_the_grids_are_read_only_and_built_once(planner: Planner) -> None:
    g = planner.decrease_grid
    assert planner.decrease_grid is g
    assert not g.u.flags.writeable and not planner.unscaled_grid.u1.flags.writeable
    assert g.shape == (planner.n_max, planner.window.size)
