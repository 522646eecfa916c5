"""A hybrid bang-bang path follower: on/off brakes steering by the error from the path.

The other published family of passive-walker steering (Andreetto, Divan, Fontanelli and
Palopoli, for the FriWalk: *Passive robotic walker path following with bang-bang hybrid
control paradigm*, IROS 2016, and *Hybrid feedback path following for robotic walkers via
bang-bang control actions*, arXiv 1603.00295) steers by feedback on the error from a planned
path, with saturated on/off brakes instead of modulated gains. What the papers describe
(their abstracts: the stored text this module was written from has no more of them):

- the walker is a Dubins car (forward only, a least turning radius) following a planned path;
- no force sensor: the brakes are on or off, and a brake on turns the walker with a fixed
  radius; four actions (no brake, left, right, both) with saturated torques;
- a hybrid controller of three discrete states (no brake, left brake, right brake) whose
  switches have hysteresis, so that the bang-bang law does not chatter;
- an **approach phase** far from the path, in which the walker converges to it at a set
  angle, and a **follow phase** near it, in which it converges at an angle that is a function
  of the state; each phase has its own hysteresis threshold (two thresholds).

This module (pure, no clock, no I/O) implements that as follows; its own choices are marked
*departure* with the reason.

**Reference and error coordinates.** The reference is the route's Dubins path (the same
:class:`~walkerd.control.route.RouteLine` Algorithm 1's guidance is checked against: the
route from the start pose through the waypoints, sampled every 5 cm). At each step the
nearest sample ``i`` (searched from the last one, :data:`BACK` samples back to
:data:`AHEAD` ahead, so the progress along a path that comes back near itself does not jump)
gives the path's frame: the lateral error ``l`` (m, + when the walker is left of the path),
the heading error ``e = theta - theta_s(i)`` (rad, wrapped) and the path's curvature
``c = theta_s' `` (1/m). Beyond the path's end the last sample's tangent is the path.

**The wanted heading error** (the convergence angle). Approach phase:
``e_d = -sign(l) approach_angle_rad`` (the walker heads to the path at that angle). Follow
phase: ``e_d = -atan(k l)`` with ``k = follow_gain_per_m``, at most the approach angle in
size (a function of the state, zero on the path). The phase switch itself has hysteresis: the
follow phase starts within ``follow_distance_m`` of the path, the approach phase again beyond
``approach_distance_m``.

**The switching law** (three discrete states :class:`Brake`, band ``d``: ``approach_band_rad``
or ``follow_band_rad`` by phase), on the error ``s = wrap(e_p - e_d)``:

- ``NONE``: ``s > d`` -> ``RIGHT`` (the walker points too far left: brake the right wheel,
  it turns right); ``s < -d`` -> ``LEFT``; else stay;
- ``RIGHT``: ``s < -d`` -> ``LEFT``; ``s <= 0`` -> ``NONE``; else stay;
- ``LEFT``: ``s > d`` -> ``RIGHT``; ``s >= 0`` -> ``NONE``; else stay.

A brake comes on only when the error leaves the band and goes off when the error is back at
its centre: an error that stays inside the band never switches (:func:`switch`).

*Departure (yaw inertia):* the paper's Dubins car turns the instant a brake acts; this walker
has a yaw inertia and viscous brakes (``I w' = b (T_l - T_r)``, eq. (9)), whose turn rate
follows a brake with a time constant ``I r^2 / (b^2 (K_r + K_l))`` (at Section V's values
1.0 s with one brake on, 2.4 s with both off). The law uses the heading error predicted
``lead_s`` ahead, ``e_p = e + lead_s (w - c v)`` (``e' = w - c s'``, ``s' ~ v`` near the
path), so that a brake goes off before the heading overshoots.

**The brake actions (saturated, on/off).** With this walker's brake law ``tau = -K th'``
(eq. (7)) an on/off brake is an on/off gain: a wheel's gain is ``Kc`` (off) or ``K_brake``
(on). In steady state, one wheel at ``K_brake`` and the other at ``Kc`` turn the walker on a
circle of radius ``R = b (K_brake + Kc) / (K_brake - Kc)`` whatever the push (eq. (9) with
``T_l = T_r``), the paper's fixed turning radius: ``K_brake = Kc (R + b) / (R - b)`` from
``turn_radius_m`` (0.6 m by default, 0.3 of the Dubins radius: the walker turns tighter than
the path to come back to it, and the brakes have the authority to hold the path against a
yaw disturbance; 1.2 m is smoother on an undisturbed walk and loses the path to a 1 N m yaw
moment, docs/path-follower.md). *Departure (the fourth action):* the paper's
"both brakes" action is used as a speed brake: above ``v_bar`` both gains are multiplied by
``speed_gain_factor`` (which keeps the turning radius, a ratio of the gains) until the speed
is below ``v_bar - speed_band_mps`` (hysteresis). Every gain is within ``[0, K_max]``.

*Departure (the force sensor):* this walker has one (the paper's does not); it is used only
as Algorithm 1's guidance uses it to decide *whether* to guide: below ``F_min`` (or a pull,
or a non-finite reading) and below ``v_min`` the gains are ``Kc`` (mode ``DAMP``), never to
modulate a gain.

**Stop criterion** (the same as Algorithm 1's guidance, so goal errors compare fairly):
:func:`walkerd.control.guidance.advance` (waypoint switching, the goal line within
``path.goal_gate_m``, arrival with the pose known to ``path.arrival_sigma_m``); then ``Kc``
for good (mode ``REACHED``). When the walker, on the last leg, has crossed the goal line
without reaching the goal (outside the gate), the route is replanned from the pose
(:func:`walkerd.control.route.replanned`, with ``path.reroute``, at most once per
``path.reroute_interval_s``), as the guidance's recovery does; off the path elsewhere the
approach phase brings it back (no reroute).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np

from walkerd.control import dubins
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Command, GuidanceState, Mode, RouteLimits, advance
from walkerd.control.model import State
from walkerd.control.route import STEP_M, RouteLine, past_line, replanned

Pose = tuple[float, float, float]

BACK = 10
"""Samples (of :data:`~walkerd.control.route.STEP_M`) behind the last nearest sample that
the nearest-sample search looks at."""
AHEAD = 100
"""Samples ahead of the last nearest sample that the search looks at (5 m: 20 steps of the
walker at 1 m/s)."""

MAX_REROUTE_M = 1000.0
"""No route is replanned from a pose farther than this from the goal (m, in x or y): a
measurement, not a walk (the config's workspace is 1000 m)."""


class Phase(enum.Enum):
    """Far from the path (converge at a set angle) or near it (converge by the error)."""

    APPROACH = "approach"
    FOLLOW = "follow"


class Brake(enum.Enum):
    """The three discrete states of the switching law: which brake is on."""

    NONE = "none"
    LEFT = "left"
    RIGHT = "right"


@dataclass(frozen=True)
class FollowerParams:
    """The follower's configuration (from a config by
    :func:`walkerd.sim.controllers.follower_params`): gains (N m s/rad), distances (m),
    angles (rad), times (s), speeds (m/s); module docstring."""

    Kc: tuple[float, float]
    K_brake: tuple[float, float]  # (right, left): a wheel's gain with its brake on
    K_max: float
    F_min: float
    v_min: float
    v_bar: float
    approach_distance_m: float = 0.5
    follow_distance_m: float = 0.3
    approach_angle_rad: float = 0.6
    follow_gain_per_m: float = 2.0
    approach_band_rad: float = 0.15
    follow_band_rad: float = 0.08
    lead_s: float = 1.5
    speed_band_mps: float = 0.1
    speed_gain_factor: float = 2.0


def brake_gain(Kc: float, radius: float, b: float) -> float:
    """The gain (N m s/rad) of the braked wheel that, the other at ``Kc``, turns the walker
    on a circle of ``radius`` (m) in steady state: ``Kc (R + b) / (R - b)`` (``b``: half the
    track, m; ``radius > b``)."""
    return Kc * (radius + b) / (radius - b)


@dataclass(frozen=True)
class FollowerState:
    """The route and its stop criterion (``guide``: :class:`GuidanceState`'s route, line,
    waypoint index, reached, reroutes), the nearest path sample so far (``sample``), the
    phase, the brake state, the speed brake, and the count of brake switches."""

    guide: GuidanceState
    sample: int = 0
    phase: Phase = Phase.APPROACH
    brake: Brake = Brake.NONE
    speed_brake: bool = False
    switches: int = 0
    errors: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), compare=False)

    @classmethod
    def with_route(cls, route: tuple[Pose, ...], start: Pose, radius: float) -> FollowerState:
        """A walk along ``route`` from ``start`` (Dubins radius ``radius``, m)."""
        return cls(GuidanceState.with_route(route, start, radius))

    @property
    def reroutes(self) -> int:
        return self.guide.reroutes


def path_errors(
    line: RouteLine, last: int, x: float, y: float, theta: float
) -> tuple[int, float, float, float]:
    """The nearest sample of ``line`` to ``(x, y)`` from ``last - BACK`` to ``last + AHEAD``,
    and the lateral error (m, + left of the path), heading error (rad, wrapped) and path
    curvature (1/m) there."""
    n = len(line.heading)
    lo, hi = max(0, last - BACK), min(n, last + AHEAD + 1)
    seg = line.xy[lo:hi]
    with np.errstate(over="ignore"):  # a pose near the float limit: inf, refused by the caller
        d2 = (seg[:, 0] - x) ** 2 + (seg[:, 1] - y) ** 2
    i = lo + int(np.argmin(d2))
    xs, ys = float(line.xy[i, 0]), float(line.xy[i, 1])
    th = float(line.heading[i])
    lat = -(x - xs) * math.sin(th) + (y - ys) * math.cos(th)
    e = _wrap(theta - th)
    j = min(i + 1, n - 1)
    k = max(j - 1, 0)
    c = _wrap(float(line.heading[j]) - float(line.heading[k])) / STEP_M if j > k else 0.0
    return i, lat, e, c


def wanted_heading_error(phase: Phase, lat: float, p: FollowerParams) -> float:
    """The heading error (rad) the walker should have at lateral error ``lat`` (m): the
    approach angle towards the path, or ``-atan(k lat)`` (at most the approach angle)."""
    a = p.approach_angle_rad
    if phase is Phase.APPROACH:
        return -math.copysign(a, lat) if lat != 0.0 else 0.0
    return max(-a, min(a, -math.atan(p.follow_gain_per_m * lat)))


def next_phase(phase: Phase, lat: float, p: FollowerParams) -> Phase:
    """The phase after one with lateral error ``lat`` (m): hysteresis between
    ``follow_distance_m`` and ``approach_distance_m``."""
    if phase is Phase.APPROACH and abs(lat) <= p.follow_distance_m:
        return Phase.FOLLOW
    if phase is Phase.FOLLOW and abs(lat) > p.approach_distance_m:
        return Phase.APPROACH
    return phase


def switch(brake: Brake, s: float, band: float) -> Brake:
    """The switching law (module docstring) on the error ``s`` (rad) with ``band`` (rad)."""
    if s > band:
        return Brake.RIGHT
    if s < -band:
        return Brake.LEFT
    if brake is Brake.RIGHT and s <= 0.0:
        return Brake.NONE
    if brake is Brake.LEFT and s >= 0.0:
        return Brake.NONE
    return brake


def gains(brake: Brake, speed_brake: bool, p: FollowerParams) -> tuple[float, float]:
    """``(K_r, K_l)`` (N m s/rad) of a brake state, within ``[0, K_max]``."""
    K_r, K_l = p.Kc
    if brake is Brake.RIGHT:
        K_r = p.K_brake[0]
    elif brake is Brake.LEFT:
        K_l = p.K_brake[1]
    if speed_brake:
        K_r, K_l = K_r * p.speed_gain_factor, K_l * p.speed_gain_factor
    return min(max(K_r, 0.0), p.K_max), min(max(K_l, 0.0), p.K_max)


def step(
    fs: FollowerState,
    t: float,
    state: State,
    F: float,
    p: FollowerParams,
    path: RouteLimits,
    sigma: float = 0.0,
) -> tuple[FollowerState, Command]:
    """One controller step at ``t`` (s) with the measured ``state`` and force ``F`` (N);
    ``sigma`` is the pose estimate's 1 sigma (m: the stop criterion's ``arrival_sigma_m``)."""
    gs = fs.guide
    if not gs.route:
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.NO_GOAL)
    if not (state.is_finite() and math.isfinite(t)):
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.NON_FINITE_INPUT)
    gs = advance(gs, state, path, sigma)
    fs = replace(fs, guide=gs)
    if gs.reached:
        return fs, _command(fs, p.Kc, Mode.REACHED, Reason.GOAL_REACHED)
    before = fs.guide.reroutes
    fs = _recover(fs, t, state, path, sigma)
    gs = fs.guide
    rerouted = gs.reroutes != before
    if gs.reached:
        return fs, _command(fs, p.Kc, Mode.REACHED, Reason.GOAL_REACHED)
    line = gs.line
    assert line is not None  # with_route and rerouted give the line
    i, lat, e, c = path_errors(line, fs.sample, state.x, state.y, state.theta)
    e_p = e + p.lead_s * (state.w - c * state.v)
    if not (math.isfinite(lat) and math.isfinite(e_p)):  # a state near the float limit
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.NUMERIC)
    phase = next_phase(fs.phase, lat, p)
    s = _wrap(e_p - wanted_heading_error(phase, lat, p))
    fs = replace(fs, sample=i, phase=phase, errors=(lat, e, s))
    if not math.isfinite(F):
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.NON_FINITE_INPUT)
    if p.F_min > F:  # (the ruff's order: a NaN was refused above)
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.LOW_FORCE)
    if state.v < p.v_min:
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.LOW_SPEED)
    band = p.approach_band_rad if phase is Phase.APPROACH else p.follow_band_rad
    brake = switch(fs.brake, s, band)
    fast = fs.speed_brake
    if state.v > p.v_bar:
        fast = True
    elif state.v < p.v_bar - p.speed_band_mps:
        fast = False
    n = fs.switches + (brake is not fs.brake)
    fs = replace(fs, brake=brake, speed_brake=fast, switches=n)
    K = gains(brake, fast, p)
    if not (math.isfinite(K[0]) and math.isfinite(K[1])):
        return fs, _command(fs, p.Kc, Mode.DAMP, Reason.NUMERIC)
    return fs, _command(fs, K, Mode.GUIDE, Reason.GUIDING, rerouted)


def _recover(
    fs: FollowerState, t: float, state: State, path: RouteLimits, sigma: float
) -> FollowerState:
    """The route replanned from the pose when the walker is on the last leg and past the goal
    line without having reached the goal (module docstring); else ``fs``."""
    gs = fs.guide
    line = gs.line
    if line is None or not path.reroute or t - gs.last_reroute < path.reroute_interval_s:
        return fs
    goal = gs.route[-1]
    if gs.index < len(gs.route) - 1 or past_line((state.x, state.y), goal) < 0.0:
        return fs
    if max(abs(state.x - goal[0]), abs(state.y - goal[1])) > MAX_REROUTE_M:
        return fs
    pose = (state.x, state.y, state.theta)
    try:
        route = replanned(pose, gs.route[gs.index :], path.turning_radius, path.max_leg_m)
    except (dubins.DubinsError, ArithmeticError, ValueError):  # (no route: no new one)
        return fs
    gs = advance(gs.rerouted(route, pose, path.turning_radius, t), state, path, sigma)
    return replace(fs, guide=gs, sample=0, phase=Phase.APPROACH)


def _command(
    fs: FollowerState, K: tuple[float, float], mode: Mode, reason: Reason, rerouted: bool = False
) -> Command:
    """The command of gains ``K``: no passive index (NaN) and no plan (none is made)."""
    return Command(K[0], K[1], mode, reason, fs.guide.index, math.nan, None, False, rerouted)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))
