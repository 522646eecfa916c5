"""The route as a line (walkerd.control.route) against plane geometry: on a straight route the
cross-track error is the perpendicular distance (to the sample spacing) and the heading error
the angle to the route's direction; on an arc the distance from the circle and the angle to
its tangent; ``deviation`` the distance from the whole line; ``replanned`` drops the
waypoints behind, keeps the goal, and loops back to a goal behind the walker."""

from __future__ import annotations

import itertools
import math
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.control import dubins
from walkerd.control.route import STEP_M, RouteLine, ahead, replanned

R = 2.0  # the config's turning radius, m
HALF = STEP_M / 2  # the nearest sample is within half a spacing of the foot of the normal


def wrapped(a: float) -> float:
    """|a| wrapped to [0, pi]."""
    return abs(math.atan2(math.sin(a), math.cos(a)))


def within_spacing(measured: float, true: float) -> bool:
    """A distance to the nearest sample against the true distance ``true`` from the line:
    at least it, at most the hypotenuse with half a sample spacing."""
    return true - 1e-9 <= measured <= math.hypot(true, HALF) + 1e-9


# -- straight routes --------------------------------------------------------------------------

START = (1.0, 2.0, 0.7)
LENGTH = 4.0
END = (START[0] + LENGTH * math.cos(0.7), START[1] + LENGTH * math.sin(0.7), 0.7)


@given(st.floats(0.0, LENGTH), st.floats(-3.0, 3.0), st.floats(-math.pi, math.pi))
def test_straight_cross_track_is_the_perpendicular_distance(
    along: float, off: float, heading: float
) -> None:
    line = RouteLine.through(START, (END,), R)
    c, s = math.cos(0.7), math.sin(0.7)
    x, y = START[0] + along * c - off * s, START[1] + along * s + off * c
    dist, dh = line.errors(0, x, y, heading)
    assert within_spacing(dist, abs(off))
    assert dh == pytest.approx(wrapped(heading - 0.7), abs=1e-12)
    assert 0.0 <= dh <= math.pi


def test_straight_line_samples_are_evenly_spaced_at_most_step_m() -> None:
    line = RouteLine.through(START, (END,), R)
    gaps = np.hypot(*np.diff(line.xy, axis=0).T)
    assert gaps.max() <= STEP_M + 1e-12
    assert gaps.sum() == pytest.approx(LENGTH, abs=1e-9)
    assert line.ends == (len(line.xy) - 1,)
    np.testing.assert_allclose(line.heading, 0.7, atol=1e-12)


def test_errors_are_against_the_leg_being_steered() -> None:
    """Two legs along the x axis: (0, 0) -> (3, 0) -> (6, 0). A point above the second leg
    is on it for leg 1, and as far as the first leg's end for leg 0."""
    line = RouteLine.through((0.0, 0.0, 0.0), ((3.0, 0.0, 0.0), (6.0, 0.0, 0.0)), R)
    d1, _ = line.errors(1, 5.0, 0.3, 0.0)
    d0, _ = line.errors(0, 5.0, 0.3, 0.0)
    assert within_spacing(d1, 0.3)
    assert d0 == pytest.approx(math.hypot(2.0, 0.3), abs=1e-9)
    # The waypoints' samples.
    assert tuple(line.xy[i, 0] for i in line.ends) == pytest.approx((3.0, 6.0), abs=1e-12)


def test_behind_the_start_is_the_distance_to_the_start() -> None:
    line = RouteLine.through(START, (END,), R)
    x, y = START[0] - 1.0, START[1] - 0.5
    dist, _ = line.errors(0, x, y, 0.7)
    assert dist == pytest.approx(math.hypot(1.0, 0.5), abs=1e-12)


# -- an arc -----------------------------------------------------------------------------------

# The S-shape's first leg (docs/paper-notes.md, "RSL"): a right arc from (0, 0, pi/2) round the
# centre (R, 0), from the polar angle pi (the start) clockwise to the first junction.
S_START = (0.0, 0.0, math.pi / 2)
S_GOAL = (6.0, 6.0, math.pi / 2)
CENTRE = (R, 0.0)


def s_route() -> tuple[tuple[float, float, float], ...]:
    return dubins.waypoints(S_START, S_GOAL, R, 5.0)


def arc_end_angle() -> float:
    j = s_route()[0]
    return math.atan2(j[1] - CENTRE[1], j[0] - CENTRE[0])


def distance_to_arc(x: float, y: float, lo: float, hi: float) -> float:
    """Distance from ``(x, y)`` to the arc of radius R round CENTRE over polar angles
    ``[lo, hi]``: from the circle when the point's angle lies within, else from the nearer
    end."""
    rho = math.hypot(x - CENTRE[0], y - CENTRE[1])
    phi = math.atan2(y - CENTRE[1], x - CENTRE[0]) % (2 * math.pi)
    if lo <= phi <= hi:
        return abs(rho - R)
    ends = [(CENTRE[0] + R * math.cos(a), CENTRE[1] + R * math.sin(a)) for a in (lo, hi)]
    return min(math.dist((x, y), e) for e in ends)


@given(st.floats(0.02, 0.98), st.floats(0.8, 3.2), st.floats(-0.6, 0.6))
def test_arc_leg_cross_track_and_heading_against_the_circle(
    frac: float, rho: float, dtheta: float
) -> None:
    """Points within the arc's sector: the cross-track error is ``|rho - R|`` and the heading
    error the angle to the clockwise tangent (polar angle - pi/2), each to the sample
    spacing (the nearest sample's polar angle is within ``STEP_M / (2 R)`` of the point's)."""
    route = s_route()
    line = RouteLine.through(S_START, route, R)
    lo, hi = arc_end_angle(), math.pi
    phi = hi - frac * (hi - lo)
    x, y = CENTRE[0] + rho * math.cos(phi), CENTRE[1] + rho * math.sin(phi)
    tangent = phi - math.pi / 2
    dist, dh = line.errors(0, x, y, tangent + dtheta)
    dphi = HALF / R
    worst = math.sqrt(rho * rho + R * R - 2 * rho * R * math.cos(dphi))
    assert abs(rho - R) - 1e-9 <= dist <= worst + 1e-9
    assert abs(dh - abs(dtheta)) <= dphi + 1e-9


def test_arc_samples_lie_on_the_circle() -> None:
    route = s_route()
    line = RouteLine.through(S_START, route, R)
    seg = line.xy[: line.ends[0] + 1]
    np.testing.assert_allclose(np.hypot(seg[:, 0] - CENTRE[0], seg[:, 1] - CENTRE[1]), R)


def test_line_length_is_the_route_length() -> None:
    """The S-shape's line (8.93 m: two arcs of 2.01 m and a 4.90 m straight)."""
    route = s_route()
    line = RouteLine.through(S_START, route, R)
    polyline = float(np.hypot(*np.diff(line.xy, axis=0).T).sum())
    true = dubins.shortest_path(S_START, S_GOAL, R).length
    assert true == pytest.approx(2 * 2.0129 + 2 * math.sqrt(6), abs=1e-3)
    assert true - 0.01 <= polyline <= true + 1e-9  # chords of 5 cm on a 2 m radius


@pytest.mark.parametrize("phi", [0.0, -0.8, -math.pi / 2, 0.8])
def test_arc_leg_cross_track_off_the_arc_is_the_distance_to_it(phi: float) -> None:
    """Points on the same circle but outside the leg's sector (a walker spun round the
    start's turn): their distance from the leg is from its nearer end."""
    line = RouteLine.through(S_START, s_route(), R)
    lo = arc_end_angle()
    x, y = CENTRE[0] + R * math.cos(phi), CENTRE[1] + R * math.sin(phi)
    true = distance_to_arc(x, y, lo, math.pi)
    assert true > 1.0
    dist, _ = line.errors(0, x, y, phi - math.pi / 2)
    assert within_spacing(dist, true)


# -- deviation --------------------------------------------------------------------------------


def test_deviation_is_the_distance_from_the_line() -> None:
    """1500 points (more than one block of 512) around a straight route: their distance from
    the segment, to the sample spacing."""
    rng = np.random.default_rng(7)
    line = RouteLine.through(START, (END,), R)
    along = rng.uniform(-1.0, LENGTH + 1.0, 1500)
    off = rng.uniform(-2.0, 2.0, 1500)
    c, s = math.cos(0.7), math.sin(0.7)
    x, y = START[0] + along * c - off * s, START[1] + along * s + off * c
    true = np.hypot(np.clip(along, 0.0, LENGTH) - along, off)
    dev = line.deviation(x, y)
    assert dev.shape == (1500,)
    assert np.all(dev >= true - 1e-9)
    assert np.all(dev <= np.hypot(true, HALF) + 1e-9)


def test_deviation_on_an_arc_is_the_distance_from_the_circle() -> None:
    """Points in the S-shape's first arc's sector, whose nearest part of the route is that arc
    (inside the circle, away from the straight)."""
    line = RouteLine.through(S_START, s_route(), R)
    lo = arc_end_angle()
    phi = np.linspace(lo + 0.05, math.pi - 0.05, 40)
    rho = np.linspace(1.6, 2.3, 40)
    x, y = CENTRE[0] + rho * np.cos(phi), CENTRE[1] + rho * np.sin(phi)
    dev = line.deviation(x, y)
    true = np.abs(rho - R)
    worst = np.sqrt(rho**2 + R**2 - 2 * rho * R * math.cos(HALF / R))
    assert np.all(dev >= true - 1e-9) and np.all(dev <= worst + 1e-9)


# -- replanned --------------------------------------------------------------------------------

STRAIGHT = ((4.0, 0.0, 0.0), (8.0, 0.0, 0.0), (12.0, 0.0, 0.0))


def test_replanned_drops_the_waypoints_behind_and_keeps_the_rest() -> None:
    pose = (5.0, 0.6, 0.2)
    new = replanned(pose, STRAIGHT, R, 5.0)
    assert STRAIGHT[0] not in new
    assert new[-2:] == STRAIGHT[1:]  # the first waypoint ahead, then the rest, exactly
    head = new[:-2]
    # The head is the Dubins route from the pose to that waypoint: its junctions lie on the
    # shortest path (the walker's pose the start, every junction within a leg of it).
    path = dubins.shortest_path(pose, STRAIGHT[1], R)
    pts = path.sample(0.01)
    for wp in head:
        assert np.min(np.hypot(pts[:, 0] - wp[0], pts[:, 1] - wp[1])) < 0.01
    assert ahead(*pose, STRAIGHT[1]) > 0.0


def test_replanned_drops_a_waypoint_whose_line_is_passed() -> None:
    """Ahead of the walker but with the walker past its line (its heading faces the walker):
    passed, dropped."""
    pose = (0.0, 0.0, 0.0)
    passed = (2.0, 0.0, math.pi)
    remaining = (passed, (6.0, 1.0, 0.0), (9.0, 1.0, 0.0))
    assert ahead(*pose, passed) > 0.0
    new = replanned(pose, remaining, R, 5.0)
    assert passed not in new and new[-2:] == remaining[1:]


def test_replanned_with_every_waypoint_behind_goes_to_the_goal() -> None:
    pose = (10.0, 0.5, 0.1)
    new = replanned(pose, (*STRAIGHT[:2], (14.0, 0.0, 0.0)), R, 5.0)
    assert new[-1] == (14.0, 0.0, 0.0)
    assert not set(STRAIGHT[:2]) & set(new)


@pytest.mark.parametrize(
    ("pose", "goal"),
    [
        ((6.3, 0.3, 0.0), (6.0, 0.0, 0.0)),  # 0.3 m past the goal line, 0.3 m aside
        ((7.0, -0.2, 0.1), (6.0, 0.0, 0.0)),  # a metre past
        ((2.0, 6.4, math.pi / 2), (2.0, 6.0, math.pi / 2)),  # the S-shape's kind of goal
    ],
)
def test_a_goal_behind_is_looped_back_to(pose: tuple, goal: tuple) -> None:
    """The goal behind the walker (the same heading): the new route ends at the goal itself
    and turns the walker round. Lower bounds of any route of curvature at most 1/R from the
    pose to a goal behind it with the same heading: the heading must turn past a right
    angle (to go back) and return, so it turns at least pi in all, over at least pi R of
    path; and the path is at least the chord."""
    assert ahead(pose[0], pose[1], pose[2], goal) < 0.0
    new = replanned(pose, (goal,), R, 5.0)
    assert new[-1] == goal
    pts = [pose, *new]
    chords = sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(pts))
    turn = sum(wrapped(b[2] - a[2]) for a, b in itertools.pairwise(pts))
    # The waypoints' chords are shorter than the path through them, each leg turning at most
    # a quarter turn (so the wrapped heading changes add up to the turning).
    assert turn >= math.pi - 1e-9
    length = dubins.shortest_path(pose, goal, R).length
    assert length >= chords - 1e-9
    assert length >= max(math.dist(pose[:2], goal[:2]), math.pi * R)
    assert chords >= math.dist(pose[:2], goal[:2])


# -- errors: the nearest sample, bit for bit ----------------------------------------------------

S_ROUTE = ((2.0, 3.0, 1.2), (0.5, 6.0, 2.0), (3.0, 9.0, 0.3))


def reference_errors(line: RouteLine, leg: int, x: float, y: float, th: float) -> tuple:
    """The errors from ``xy`` and ``heading`` as stored (the whole computation in numpy)."""
    lo = line.ends[leg - 1] if leg > 0 else 0
    hi = line.ends[min(leg, len(line.ends) - 1)]
    seg = line.xy[lo : hi + 1]
    d2 = (seg[:, 0] - x) ** 2 + (seg[:, 1] - y) ** 2
    i = int(np.argmin(d2))
    dh = th - float(line.heading[lo + i])
    return math.sqrt(float(d2[i])), abs(math.atan2(math.sin(dh), math.cos(dh)))


@given(
    st.integers(0, len(S_ROUTE)),
    st.floats(-5.0, 10.0),
    st.floats(-5.0, 15.0),
    st.floats(-10.0, 10.0),
)
def test_errors_are_those_of_the_stored_samples_bit_for_bit(
    leg: int, x: float, y: float, th: float
) -> None:
    """The errors (read from the contiguous columns and float headings made on first use)
    are those computed from ``xy`` and ``heading`` themselves, to the bit; also for a line
    unpickled from before those columns existed (its ``__dict__`` without them)."""
    line = RouteLine.through((0.0, 0.0, 0.5), S_ROUTE, R)
    assert line.errors(leg, x, y, th) == reference_errors(line, leg, x, y, th)
    old = RouteLine.__new__(RouteLine)
    old.__dict__.update(xy=line.xy, heading=line.heading, ends=line.ends)
    assert old.errors(leg, x, y, th) == reference_errors(line, leg, x, y, th)
    restored = pickle.loads(pickle.dumps(line))
    assert restored.errors(leg, x, y, th) == reference_errors(line, leg, x, y, th)
