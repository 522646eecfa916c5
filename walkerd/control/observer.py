"""The disturbance observer: a slowly varying force and yaw moment the model does not know.

Eq. (9) with the brake law (7) predicts the walker's accelerations from the push ``F`` and the
applied gains ``K``. Whatever else acts (a slope's pull, a push off the centre line, a brake
stronger or weaker than calibrated, rolling resistance) shows as the difference between the
estimated speed change and the predicted one. Over each window of at least ``window_s``
seconds, with the momentum balance integrated rather than the speeds differentiated (the
encoder speeds are quantised and noisy)::

    d_F = (m (v_1 - v_0) - int (F - T_r - T_l) dt) / dt_window           (N)
    d_M = (I (w_1 - w_0) - int b (T_l - T_r) dt) / dt_window             (N m)

with ``T = K th' / r`` (eq. 7, the gains the brakes applied over each step, speeds at its
end). A first-order low-pass of time constant ``tau`` (s) over these window values is the
estimate, bounded by ``max_force`` and ``max_moment``; the guidance takes it into eq. (13)
(:func:`walkerd.control.algorithm1.algorithm1`'s ``offset`` and ``M``).

The observer only learns while the walker moves under a push (``F >= F_min``, ``v >= v_min``
at both ends of the window): standing, the brakes apply no force and nothing is observable.
A gap between samples longer than ``max_gap_s`` (the guidance was not called: a fault)
starts a new window and keeps the estimate. Pure: each update returns a new value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from walkerd.control.model import WalkerParams
from walkerd.control.records import evolve
from walkerd.control.shaping import clamp, elapsed


@dataclass(frozen=True)
class ObserverParams:
    """Time constant ``tau`` (s), shortest window (s), bounds of the estimates (N, N m), the
    longest gap between samples that continues a window (s), the brakes' torque limit (N m,
    wheel side: a gain saturates there, as the brake does)."""

    tau: float
    max_force: float
    max_moment: float
    window_s: float = 0.2
    max_gap_s: float = 0.5
    torque_max: float = math.inf


@dataclass(frozen=True)
class Disturbance:
    """The estimate (``force`` N along the heading, ``moment`` N m) and the open window: its
    start time (s) and speeds (m/s, rad/s), the impulses integrated since (N s, N m s), and
    the last sample's time (s) and speeds."""

    force: float = 0.0
    moment: float = 0.0
    t0: float | None = None
    v0: float = 0.0
    w0: float = 0.0
    impulse: float = 0.0
    angular: float = 0.0
    t: float | None = None
    v: float = 0.0
    w: float = 0.0
    windows: int = 0  # windows learnt from

    def update(
        self,
        t: float,
        v: float,
        w: float,
        F: float,
        moving: bool,
        K: tuple[float, float],
        p: WalkerParams,
        op: ObserverParams,
    ) -> Disturbance:
        """One sample at time ``t`` (s): speeds ``v``, ``w``, the push ``F`` (N) and the gains
        ``K`` (N m s/rad) in force since the last sample, and whether the walker is ``moving``
        under a push. A non-finite input starts a new window."""
        if not (math.isfinite(t) and math.isfinite(v) and math.isfinite(w) and math.isfinite(F)):
            return Disturbance(self.force, self.moment, windows=self.windows)
        last, t0 = self.t, self.t0
        if last is None:
            return self._opened(t, v, w)
        dt = elapsed(t, last)
        if dt == 0.0:
            return self  # the same instant again (a replay from a rotated recording's header)
        if not moving or t0 is None or not 0.0 < dt <= op.max_gap_s:
            return self._opened(t, v, w)
        r, b = p.r, p.b
        vm, wm = 0.5 * (v + self.v), 0.5 * (w + self.w)  # the step's mean speeds
        wr, wl = (vm + b * wm) / r, (vm - b * wm) / r
        lim = op.torque_max  # eq. (7), saturated as the brake does, at the ground: N
        T_r = clamp(K[0] * wr, -lim, lim) / r
        T_l = clamp(K[1] * wl, -lim, lim) / r
        impulse = self.impulse + (F - T_r - T_l) * dt
        angular = self.angular + b * (T_l - T_r) * dt
        span = elapsed(t, t0)
        if span < op.window_s:  # the window stays open
            return evolve(self, impulse=impulse, angular=angular, t=t, v=v, w=w)
        d_F = (p.m * (v - self.v0) - impulse) / span
        d_M = (p.I * (w - self.w0) - angular) / span
        a = 1.0 - math.exp(-span / op.tau)
        force = clamp(self.force + a * (d_F - self.force), -op.max_force, op.max_force)
        moment = clamp(self.moment + a * (d_M - self.moment), -op.max_moment, op.max_moment)
        if not (math.isfinite(force) and math.isfinite(moment)):  # (overflowing speeds)
            return self._opened(t, v, w)
        return Disturbance(force, moment, t, v, w, 0.0, 0.0, t, v, w, self.windows + 1)

    def _opened(self, t: float, v: float, w: float) -> Disturbance:
        """A new window from the sample at ``t`` (s; speeds ``v``, ``w``), the estimate kept."""
        return Disturbance(self.force, self.moment, t, v, w, 0.0, 0.0, t, v, w, self.windows)
