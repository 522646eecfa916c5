"""The simulated walker: eq. (9) under the brake law (7), integrated with fixed-step RK4.

The plant may differ from the controller's model (its own ``m``, ``I``), its brakes saturate
at ``torque_max`` (N m, wheel side; without it a large gain makes the integration stiff and
unstable), and its wheels may slip against the ground so that the encoders see a different
motion (a per-wheel slip ratio). All state is in a small mutable object owned by the caller;
every random effect takes a seeded generator, so a run is reproducible.

**Slope.** The ground may be a plane inclined by ``slope_rad`` whose steepest ascent points
along the world direction ``slope_heading_rad`` (0: uphill towards +x); ``x``, ``y`` are
measured in that plane. Gravity then adds ``-m g sin(slope) cos(theta - slope_heading)`` (N)
to the push along the heading in eq. (9)'s translational equation. Assumptions: the centre
of mass is on the rear-axle centre, as eq. (9) already assumes (no ``m d w^2`` term), so the
lateral component of gravity is taken by the wheels' side force and makes no yaw moment (a
symmetric walker); the normal load's ``cos(slope)`` and rolling resistance are not modelled
(the brake torque does not depend on them). Level ground (``slope_rad = 0``) is today's
plant, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from walkerd.control.model import WalkerParams, derivative

G = 9.80665  # standard gravity, m/s^2


@dataclass
class PlantState:
    """True state ``(x, y, theta, v, w)`` plus the accumulated wheel angles (rad) that the
    encoders measure, and the brake statistics of the run so far."""

    x: float
    y: float
    theta: float
    v: float
    w: float
    wheel_r: float = 0.0
    wheel_l: float = 0.0
    max_forward_torque: float = -math.inf  # largest tau while that wheel turns forward, N m
    max_brake_power: float = -math.inf  # largest tau * wheel speed, W


@dataclass(frozen=True)
class Plant:
    """Walker dynamics with brake saturation and wheel slip; ``h`` is the RK4 step (s)."""

    params: WalkerParams
    torque_max: float
    h: float = 1e-3
    slip_r: float = 0.0  # encoder sees (1 - slip) of the wheel's ground motion
    slip_l: float = 0.0
    slope_rad: float = 0.0  # ground slope, rad (module docstring)
    slope_heading_rad: float = 0.0  # world direction of steepest ascent, rad

    def slope_force(self, theta: float) -> float:
        """Gravity's component along the heading ``theta`` (rad), N: ``-m g sin(slope)
        cos(theta - slope_heading)`` (negative facing uphill)."""
        pull = self.params.m * G * math.sin(self.slope_rad)
        return -pull * math.cos(theta - self.slope_heading_rad)

    def torques(self, K_r: float, K_l: float, v: float, w: float) -> tuple[float, float]:
        """Applied wheel torques (N m): eq. (7) saturated at ``torque_max``."""
        p, lim = self.params, self.torque_max
        tr = -K_r * (v + p.b * w) / p.r
        tl = -K_l * (v - p.b * w) / p.r
        return min(max(tr, -lim), lim), min(max(tl, -lim), lim)

    def advance(
        self,
        s: PlantState,
        K_r: float,
        K_l: float,
        force: Callable[[float], float],
        t0: float,
        steps: int,
    ) -> float:
        """Integrate ``steps`` RK4 steps from time ``t0`` (s) with gains held; returns the
        end time. ``force(t)`` is the user's push (N) at time ``t``."""
        p, h, lim = self.params, self.h, self.torque_max
        x, y, th, v, w = s.x, s.y, s.theta, s.v, s.w
        c = h / 6.0
        pull = self.slope_force if self.slope_rad else None

        def push(f: float, th: float) -> float:  # the push plus gravity along the heading, N
            return f if pull is None else f + pull(th)

        for i in range(steps):
            t = t0 + h * i
            f0, fm, f1 = force(t), force(t + 0.5 * h), force(t + h)
            k1 = derivative(th, v, w, K_r, K_l, push(f0, th), p, lim)
            th2, v2, w2 = th + 0.5 * h * k1[2], v + 0.5 * h * k1[3], w + 0.5 * h * k1[4]
            k2 = derivative(th2, v2, w2, K_r, K_l, push(fm, th2), p, lim)
            th3, v3, w3 = th + 0.5 * h * k2[2], v + 0.5 * h * k2[3], w + 0.5 * h * k2[4]
            k3 = derivative(th3, v3, w3, K_r, K_l, push(fm, th3), p, lim)
            th4, v4, w4 = th + h * k3[2], v + h * k3[3], w + h * k3[4]
            k4 = derivative(th4, v4, w4, K_r, K_l, push(f1, th4), p, lim)
            x += c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            y += c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            # Wheel angles: th_r' = (v + b w) / r, th_l' = (v - b w) / r (eq. 8), same stages.
            ds = c * (v + 2.0 * v2 + 2.0 * v3 + v4)
            dth = c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            s.wheel_r += (1.0 - self.slip_r) * (ds + p.b * dth) / p.r
            s.wheel_l += (1.0 - self.slip_l) * (ds - p.b * dth) / p.r
            th += dth
            v += c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            w += c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            self._brake_stats(s, K_r, K_l, v, w, lim)
        s.x, s.y, s.theta, s.v, s.w = x, y, th, v, w
        return t0 + h * steps

    def _brake_stats(
        self, s: PlantState, K_r: float, K_l: float, v: float, w: float, lim: float
    ) -> None:
        p = self.params
        wr, wl = (v + p.b * w) / p.r, (v - p.b * w) / p.r
        tr = min(max(-K_r * wr, -lim), lim)
        tl = min(max(-K_l * wl, -lim), lim)
        if wr > 0 and tr > s.max_forward_torque:
            s.max_forward_torque = tr
        if wl > 0 and tl > s.max_forward_torque:
            s.max_forward_torque = tl
        pw = max(tr * wr, tl * wl)
        if pw > s.max_brake_power:
            s.max_brake_power = pw
