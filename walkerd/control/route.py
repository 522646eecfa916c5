"""The route as a line on the floor: where the walker should be, and how far off it is.

A route is its waypoints (poses, goal last) from a start pose; between two waypoints the walker
is meant to follow the shortest Dubins path of the planner's turning radius (for a route made
by :func:`walkerd.control.dubins.waypoints` that is the route's own segment). :class:`RouteLine`
samples those paths, and answers, for the leg being steered, the walker's cross-track error
(its distance from the leg, m) and heading error (against the leg's tangent at the nearest
point, rad): the recovery tests of :mod:`walkerd.control.guidance`.

:func:`replanned` is the recovery itself: the Dubins route from the walker's pose to the
first remaining waypoint not behind it, then the rest of the route (to the goal itself when
every waypoint is behind, the goal included: the walker loops back to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from walkerd.control import _replan, dubins

Pose = tuple[float, float, float]

STEP_M = 0.05  # spacing of the samples along the line, m


@dataclass(frozen=True, eq=False)
class RouteLine:
    """Samples ``xy`` (N, 2) and tangent headings ``heading`` (N,) along the route, and for
    each waypoint the index of its sample (``ends``, increasing).

    :meth:`errors` runs on every replan: it reads the samples' ``x`` and ``y`` as contiguous
    arrays (compiled: :func:`walkerd.control._replan.nearest`) and the headings as floats,
    made on first use (the same numbers as ``xy`` and ``heading``; ``cached_property``
    writes the instance's ``__dict__``, which a frozen dataclass allows)."""

    xy: np.ndarray
    heading: np.ndarray
    ends: tuple[int, ...]

    @cached_property
    def _x(self) -> np.ndarray:
        return np.ascontiguousarray(self.xy[:, 0])

    @cached_property
    def _y(self) -> np.ndarray:
        return np.ascontiguousarray(self.xy[:, 1])

    @cached_property
    def _headings(self) -> tuple[float, ...]:
        return tuple(self.heading.tolist())

    @classmethod
    def through(cls, start: Pose, route: tuple[Pose, ...], radius: float) -> RouteLine:
        """The line from ``start`` through every waypoint of ``route`` (turning radius ``radius``,
        m); raises :class:`~walkerd.control.dubins.DubinsError` for a non-finite pose."""
        pts = [np.asarray([start], dtype=float)]
        ends = []
        n = 1
        prev = start
        for wp in route:
            seg = dubins.shortest_path(prev, wp, radius).sample(STEP_M)[1:]
            if len(seg) == 0:
                seg = np.asarray([wp], dtype=float)
            pts.append(seg)
            n += len(seg)
            ends.append(n - 1)
            prev = wp
        allp = np.concatenate(pts)
        return cls(allp[:, :2].copy(), allp[:, 2].copy(), tuple(ends))

    def errors(self, leg: int, x: float, y: float, theta: float) -> tuple[float, float]:
        """Cross-track error (m, unsigned) and heading error (rad, wrapped to [0, pi]) of the
        pose ``(x, y, theta)`` against leg ``leg`` (the path to waypoint ``leg``)."""
        ends = self.ends
        lo = ends[leg - 1] if leg > 0 else 0
        hi = ends[min(leg, len(ends) - 1)] + 1
        # the nearest sample of the leg, as numpy's argmin of ``(x_k - x)**2 + (y_k - y)**2``
        # over it has it (compiled: :mod:`walkerd.control._replan`)
        i, d2 = _replan.nearest(self._x, self._y, lo, hi, x, y)
        dh = theta - self._headings[lo + i]
        return math.sqrt(d2), abs(math.atan2(math.sin(dh), math.cos(dh)))

    def deviation(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance (m) of each point ``(x[k], y[k])`` from the whole line (its nearest
        sample: within half the sample spacing of the true distance)."""
        out = np.empty(len(x))
        for k0 in range(0, len(x), 512):  # bounded memory: 512 points x N samples at a time
            px, py = x[k0 : k0 + 512, None], y[k0 : k0 + 512, None]
            d2 = (self.xy[None, :, 0] - px) ** 2 + (self.xy[None, :, 1] - py) ** 2
            out[k0 : k0 + 512] = np.sqrt(d2.min(axis=1))
        return out


def past_line(pos: tuple[float, float], wp: Pose) -> float:
    """Signed distance (m) of ``pos`` past the line through ``wp`` normal to its heading."""
    return (pos[0] - wp[0]) * math.cos(wp[2]) + (pos[1] - wp[1]) * math.sin(wp[2])


def ahead(x: float, y: float, theta: float, wp: Pose) -> float:
    """How far (m) the waypoint ``wp`` lies ahead of the pose ``(x, y, theta)`` along its heading
    (negative: behind)."""
    return (wp[0] - x) * math.cos(theta) + (wp[1] - y) * math.sin(theta)


def replanned(
    pose: Pose, remaining: tuple[Pose, ...], radius: float, max_leg: float
) -> tuple[Pose, ...]:
    """The route from ``pose`` along ``remaining`` (the waypoints still to reach, goal last):
    the Dubins waypoints (:func:`~walkerd.control.dubins.waypoints`, radius ``radius`` and
    legs of at most ``max_leg``, m) to the first waypoint not behind ``pose`` (nor past its own
    line, normal to its heading), then the rest; the goal when all are behind."""
    x, y, th = pose
    keep = len(remaining) - 1
    for i, wp in enumerate(remaining[:-1]):
        if ahead(x, y, th, wp) > 0.0 and past_line((x, y), wp) < 0.0:
            keep = i
            break
    head = dubins.waypoints(pose, remaining[keep], radius, max_leg)
    return (*head, *remaining[keep + 1 :])
