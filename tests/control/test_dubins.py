"""Dubins paths: every word lands on the goal (by independent numeric integration), the
shortest is chosen, and the S-shape gives RSL with the paper's two waypoints."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from walkerd.control.dubins import DubinsError, all_paths, shortest_path, waypoints

poses = st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-math.pi, math.pi))


def integrate(path, n: int = 4000) -> tuple[float, float, float]:
    """RK4 of x' = cos th, y' = sin th, th' = k along each segment (k = +-1/R or 0)."""
    x, y, th = path.start
    for kind, seg in zip(path.word, path.lengths, strict=True):
        k = {"L": 1.0 / path.radius, "R": -1.0 / path.radius, "S": 0.0}[kind]
        h = seg / n
        for _ in range(n):

            def f(t: float) -> tuple[float, float]:
                return math.cos(t), math.sin(t)

            a, b, c = f(th), f(th + 0.5 * h * k), f(th + h * k)
            x += h / 6 * (a[0] + 4 * b[0] + c[0])
            y += h / 6 * (a[1] + 4 * b[1] + c[1])
            th += h * k
    return x, y, th


@given(poses, poses, st.floats(0.5, 3.0))
@settings(max_examples=25)
def test_every_word_reaches_the_goal(start: tuple, goal: tuple, radius: float) -> None:
    paths = all_paths(start, goal, radius)
    assert {"LSL", "RSR"} <= {p.word for p in paths}  # these two always exist
    for p in paths:
        x, y, th = integrate(p, n=400)
        assert math.hypot(x - goal[0], y - goal[1]) < 1e-6, p.word
        assert abs(math.remainder(th - goal[2], 2 * math.pi)) < 1e-9, p.word
        assert all(seg >= 0 for seg in p.lengths)
    best = shortest_path(start, goal, radius)
    assert best.length >= math.hypot(goal[0] - start[0], goal[1] - start[1]) - 1e-9


@given(poses, poses, st.floats(0.5, 3.0), st.sampled_from([math.inf, 5.0, 1.0]))
@settings(max_examples=200)
def test_the_legs_between_waypoints_are_the_path_itself(
    start: tuple, goal: tuple, radius: float, max_leg: float
) -> None:
    """A piece of a shortest path is the shortest path between its ends (else the whole
    could be shortened): the shortest paths from waypoint to waypoint add up to the one they
    were cut from. (Where a piece was a pure arc or straight, rounding had wrapped one of its
    zero segments into an extra full circle: legs 2 pi r too long.)"""
    whole = shortest_path(start, goal, radius)
    pts = (start, *waypoints(start, goal, radius, max_leg))
    legs = [shortest_path(a, b, radius).length for a, b in itertools.pairwise(pts)]
    assert sum(legs) == pytest.approx(whole.length, abs=1e-6 * (1.0 + whole.length))


def test_a_pure_arc_or_straight_leg_has_no_extra_circle() -> None:
    """The pieces of an LRL path (two arcs and a middle arc) and of a straight, each alone:
    one arc (or line) of their own length."""
    r, start = 2.0, (0.0, 0.0, math.pi / 2)
    arc_end = shortest_path(start, (1.0, 0.5, -math.pi / 2), r).junctions()[0]
    arc = shortest_path(start, arc_end, r)
    assert arc.length == pytest.approx(1.9826675721809, abs=1e-9)
    line = shortest_path(
        (0.3, 0.1, 0.7), (0.3 + 2 * math.cos(0.7), 0.1 + 2 * math.sin(0.7), 0.7), r
    )
    assert line.length == pytest.approx(2.0, abs=1e-9)


def test_straight_ahead_is_a_straight_line() -> None:
    p = shortest_path((0.0, 0.0, 0.3), (5 * math.cos(0.3), 5 * math.sin(0.3), 0.3), 2.0)
    assert p.length == pytest.approx(5.0)
    assert p.lengths[0] == pytest.approx(0.0, abs=1e-9)
    assert p.lengths[2] == pytest.approx(0.0, abs=1e-9)


def test_half_turn_is_a_half_circle() -> None:
    p = shortest_path((0.0, 0.0, 0.0), (0.0, 4.0, math.pi), 2.0)
    assert p.length == pytest.approx(2.0 * math.pi)


def test_s_shape_is_rsl_with_two_waypoints() -> None:
    """docs/paper-notes.md, the RSL word for the S-shape: from (0, 0, pi/2) to (6, 6, pi/2)
    with a radius under 3 m the word is RSL, whose two arc/straight junctions are the paper's
    two waypoints."""
    start, goal = (0.0, 0.0, math.pi / 2), (6.0, 6.0, math.pi / 2)
    for radius in (1.5, 2.0, 2.5):
        p = shortest_path(start, goal, radius)
        assert p.word == "RSL"
        wps = waypoints(start, goal, radius)
        assert len(wps) == 3 and wps[-1] == goal
        # Independent construction for R = 2: centres at (R, 0) and (6 - R, 6); the straight
        # is tangent to both circles (inner tangent, by symmetry through (3, 3)).
    wps = waypoints(start, goal, 2.0)
    c1, c2 = np.array([2.0, 0.0]), np.array([4.0, 6.0])
    for wp, c in zip(wps[:2], (c1, c2), strict=True):
        assert math.dist(wp[:2], c) == pytest.approx(2.0)
    mid = (np.array(wps[0][:2]) + np.array(wps[1][:2])) / 2
    np.testing.assert_allclose(mid, [3.0, 3.0], atol=1e-12)
    assert wps[0][2] == pytest.approx(wps[1][2])  # the straight keeps its heading


def test_bad_input_is_a_clear_error() -> None:
    with pytest.raises(DubinsError, match="radius"):
        shortest_path((0, 0, 0), (1, 1, 0), 0.0)
    with pytest.raises(DubinsError, match="finite"):
        shortest_path((0, 0, float("nan")), (1, 1, 0), 1.0)


def test_long_segments_are_split_into_equal_legs() -> None:
    start, goal = (0.0, 0.0, math.pi / 2), (10.0, 25.0, math.pi / 2)
    plain = waypoints(start, goal, 2.0)
    split = waypoints(start, goal, 2.0, max_leg=5.0)
    assert len(plain) == 3 and len(split) > len(plain)
    assert split[-1] == goal
    for w in plain:  # the junctions are still waypoints
        assert any(math.dist(w[:2], s[:2]) < 1e-9 for s in split)
    legs = [math.dist(a[:2], b[:2]) for a, b in zip((start, *split), split, strict=False)]
    assert max(legs) <= 5.0 + 1e-9
    p = shortest_path(start, goal, 2.0)
    assert p.word == "RSL" and p.lengths[1] > 25.0  # the straight needs 6 legs
    straight = [s for s in split if abs(s[2] - plain[0][2]) < 1e-12]
    assert len(straight) == 7  # the arc's end and the ends of the 6 legs of the straight


def test_long_arcs_are_split_into_quarter_turns() -> None:
    """A half turn as one leg would put its end's line behind the walker's start (the
    waypoint would count as passed at once): legs never turn more than pi / 2."""
    start, end = (0.0, 0.0, 0.0), (0.0, 4.0, math.pi)  # a half circle, R = 2
    assert shortest_path(start, end, 2.0).length == pytest.approx(2.0 * math.pi)
    wps = waypoints(start, end, 2.0, max_leg=10.0)
    heads = [start[2]] + [w[2] for w in wps]
    turns = [abs(math.remainder(b - a, 2 * math.pi)) for a, b in itertools.pairwise(heads)]
    assert len(wps) == 2 and max(turns) <= math.pi / 2 + 1e-9
    assert wps[0][:2] == pytest.approx((2.0, 2.0))  # the quarter-turn point
