"""Shortest Dubins path between two poses, and its waypoints (Section IV, Fig. 3).

The six words LSL, RSR, LSR, RSL, RLR, LRL are solved in closed form in the frame
normalised by the turning radius (Shkel and Lumelsky, "Classification of the Dubins set",
2001); the shortest valid one is the path. Its junctions between segments (arc/straight, or
arc/arc for the CCC words) are the waypoints the walker is guided through, the goal last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from walkerd.control.model import State
from walkerd.errors import WalkerdError

Word = Literal["LSL", "RSR", "LSR", "RSL", "RLR", "LRL"]
WORDS: tuple[Word, ...] = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
TWO_PI = 2.0 * math.pi
MAX_LEGS = 10_000  # legs a segment may be split into (a bound on the route's size)
MAX_LEG_TURN = math.pi / 2  # rad: a leg turning more could put its end's line behind its start


class DubinsError(WalkerdError, ValueError):
    """No Dubins path: a non-finite pose or a non-positive radius."""


Pose = tuple[float, float, float]


@dataclass(frozen=True)
class DubinsPath:
    """A Dubins path: ``word``, segment lengths (m), the radius (m) and the start pose."""

    start: Pose
    word: Word
    lengths: tuple[float, float, float]
    radius: float

    @property
    def length(self) -> float:
        """Total length, m."""
        return sum(self.lengths)

    def junctions(self, min_segment: float = 1e-9, max_leg: float = math.inf) -> list[Pose]:
        """Poses at the end of every segment longer than ``min_segment`` (m), goal included;
        a segment longer than ``max_leg`` (m), or an arc turning more than a quarter turn,
        also gets poses that split it into equal legs within both bounds."""
        pose = self.start
        out: list[Pose] = []
        for kind, seg in zip(self.word, self.lengths, strict=True):
            if seg <= min_segment:
                pose = _advance(pose, kind, seg, self.radius)
                continue
            n = max(1, math.ceil(seg / max_leg - 1e-9))
            if kind != "S":  # and no arc leg turns more than a quarter turn
                n = max(n, math.ceil(seg / self.radius / MAX_LEG_TURN - 1e-9))
            if n > MAX_LEGS:
                raise DubinsError(
                    f"a {seg:.4g} m segment needs {n} legs of {max_leg} m (at most {MAX_LEGS})"
                )
            out.extend(_advance(pose, kind, seg * i / n, self.radius) for i in range(1, n + 1))
            pose = out[-1]
        return out

    def sample(self, step: float = 0.05) -> np.ndarray:
        """Points ``(N, 3)`` along the path every ``step`` metres (for plots and tests)."""
        pose = self.start
        pts = [pose]
        for kind, seg in zip(self.word, self.lengths, strict=True):
            n = max(1, math.ceil(seg / step))
            for i in range(1, n + 1):
                pts.append(_advance(pose, kind, seg * i / n, self.radius))
            pose = pts[-1]
        return np.array(pts)


def _mod2pi(a: float) -> float:
    return a - TWO_PI * math.floor(a / TWO_PI)


def _advance(pose: Pose, kind: str, length: float, radius: float) -> Pose:
    """Pose after ``length`` metres of an L (left arc), R (right arc) or S segment."""
    x, y, th = pose
    if kind == "S":
        return x + length * math.cos(th), y + length * math.sin(th), th
    phi = length / radius
    if kind == "L":
        return (
            x + radius * (math.sin(th + phi) - math.sin(th)),
            y - radius * (math.cos(th + phi) - math.cos(th)),
            th + phi,
        )
    return (
        x - radius * (math.sin(th - phi) - math.sin(th)),
        y + radius * (math.cos(th - phi) - math.cos(th)),
        th - phi,
    )


ROUND_OFF = 1e-9
"""A word's squared straight length (or cosine) this far beyond its domain is rounding, not
a missing word: a pure arc between two poses on one circle has a straight part of exactly 0,
which rounding makes -1e-15 (the arc is then kept, not replaced by a loop)."""

DOUBLE_EPS = 2.0**-52
"""The spacing of doubles at 1 (``sys.float_info.epsilon``)."""
TURN_EPS = 1e-9
"""An arc's turn (normalised, rad) this close below a full turn is a rounded 0 (:func:`_turn`):
a shortest path never turns a whole circle minus a nanoradian."""


def _turn(a: float) -> float:
    """The arc turn ``a`` in ``[0, 2 pi)``, a rounded full turn as 0: where a segment is 0
    (a pose already on the tangent, two legs of one path), rounding leaves it ``-1e-16``,
    which wraps to a whole extra circle."""
    m = _mod2pi(a)
    return 0.0 if m >= TWO_PI - TURN_EPS else m


def _noise_floor(d: float) -> float:
    """The rounding of a word's squared straight length at normalised distance ``d`` (its
    terms are of order ``(2 + d)^2``): below it the straight part is 0, and its direction (the
    centres' offset, of that length) is noise."""
    return 16.0 * DOUBLE_EPS * (2.0 + d) ** 2


def _word_params(word: Word, a: float, b: float, d: float) -> tuple[float, float, float] | None:
    """Normalised segment lengths ``(t, p, q)`` of ``word``, or ``None`` where it has none. A
    straight part (or CCC middle arc) within rounding of 0 is 0: for LSL and RSR the two
    circles are then one and the word is a single arc (its split between ``t`` and ``q``
    would follow the noise), and every turn is taken by :func:`_turn`."""
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    floor = _noise_floor(d)
    if word == "LSL":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
        if p2 < -ROUND_OFF:
            return None
        if p2 <= floor:  # one circle: a left arc
            return _turn(b - a), 0.0, 0.0
        t1 = math.atan2(cb - ca, d + sa - sb)
        return _turn(-a + t1), math.sqrt(p2), _turn(b - t1)
    if word == "RSR":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
        if p2 < -ROUND_OFF:
            return None
        if p2 <= floor:  # one circle: a right arc
            return _turn(a - b), 0.0, 0.0
        t1 = math.atan2(ca - cb, d - sa + sb)
        return _turn(a - t1), math.sqrt(p2), _turn(-b + t1)
    if word == "LSR":
        p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
        if p2 < -ROUND_OFF:
            return None
        p = math.sqrt(p2) if p2 > floor else 0.0
        t2 = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        return _turn(-a + t2), p, _turn(-b + t2)
    if word == "RSL":
        p2 = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb)
        if p2 < -ROUND_OFF:
            return None
        p = math.sqrt(p2) if p2 > floor else 0.0
        t2 = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        return _turn(a - t2), p, _turn(b - t2)
    if word == "RLR":
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
        if abs(c) > 1.0 + ROUND_OFF:
            return None
        c = 1.0 if c >= 1.0 - floor / 8.0 else max(c, -1.0)
        p = _turn(TWO_PI - math.acos(c))
        t = _turn(a - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        return t, p, _turn(a - b - t + p)
    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0  # LRL
    if abs(c) > 1.0 + ROUND_OFF:
        return None
    c = 1.0 if c >= 1.0 - floor / 8.0 else max(c, -1.0)
    p = _turn(TWO_PI - math.acos(c))
    t = _turn(-a - math.atan2(ca - cb, d + sa - sb) + p / 2.0)
    return t, p, _turn(b - a - t + p)


def all_paths(start: Pose, goal: Pose, radius: float) -> list[DubinsPath]:
    """Every valid Dubins word from ``start`` to ``goal`` with turning radius ``radius`` (m)."""
    if not (radius > 0 and math.isfinite(radius)):
        raise DubinsError(f"turning radius must be positive and finite, got {radius!r}")
    if not all(math.isfinite(c) for c in (*start, *goal)):
        raise DubinsError("start and goal poses must be finite")
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    d = math.hypot(dx, dy) / radius
    phi = math.atan2(dy, dx) if d > 0 else 0.0
    a, b = _mod2pi(start[2] - phi), _mod2pi(goal[2] - phi)
    out = []
    for word in WORDS:
        params = _word_params(word, a, b, d)
        if params is not None:
            out.append(
                DubinsPath(
                    start=cast(Pose, tuple(start)),
                    word=word,
                    lengths=(radius * params[0], radius * params[1], radius * params[2]),
                    radius=radius,
                )
            )
    return out


def shortest_path(start: Pose, goal: Pose, radius: float) -> DubinsPath:
    """The shortest Dubins path (ties go to the earlier word in :data:`WORDS`)."""
    paths = all_paths(start, goal, radius)
    if not paths:  # cannot happen for finite input: LSL or RSR always exists
        raise DubinsError("no Dubins word connects these poses")
    return min(paths, key=lambda q: q.length)


def waypoints(
    start: State | Pose, goal: Pose, radius: float, max_leg: float = math.inf
) -> tuple[Pose, ...]:
    """Waypoints of the shortest Dubins path: its junction poses, the goal pose last.

    Segments longer than ``max_leg`` (m) are split into equal legs: a flat-output plan over a
    long leg carries the walker's turn rate at its start for its whole, long, duration and
    drifts off the path. The goal's heading is kept exactly as given (the path's own end
    heading differs from it only by a multiple of 2 pi and rounding).
    """
    path = shortest_path((start[0], start[1], start[2]), goal, radius)
    pts = path.junctions(min_segment=1e-6 * max(1.0, radius), max_leg=max_leg)
    inner = [(x, y, _wrap(th)) for x, y, th in pts[:-1]]
    return (*inner, (float(goal[0]), float(goal[1]), float(goal[2])))


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))
