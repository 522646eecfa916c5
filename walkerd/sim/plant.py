"""The simulated walker: eq. (9) under the brake law (7), integrated with fixed-step RK4.

The plant may differ from the controller's model (its own ``m``, ``I``), its brakes saturate
at ``torque_max`` (N m, wheel side; without it a large gain makes the integration stiff and
unstable), and it models the imperfections of a real walker (below). All state is in a small
mutable object owned by the caller; every random effect takes a seeded generator, so a run is
reproducible. :meth:`Plant.from_spec` builds a plant from a scenario's ``plant`` keys
(:class:`~walkerd.sim.scenario.PlantSpec`).

**Conventions.** ``x``, ``y`` (m) world position of the rear-axle centre, ``theta`` (rad)
heading, counter-clockwise from +x; ``v`` (m/s) speed along the heading, ``w`` (rad/s) turning
speed, positive turning left. The body frame has its x axis along the heading and its y axis
to the left. Wheel speeds and angles are positive rolling forward. A brake torque ``tau``
(N m, wheel side) is negative when it opposes forward rolling (eq. (7)), so a brake's power
``tau * wheel speed`` is never positive. The user's push ``F`` (N) acts along the heading.

**Imperfections** (all default to the ideal walker, which is eq. (9) exactly):

- *Wheel radii and track.* The true radii are ``r_r = r * r_scale_r``, ``r_l = r *
  r_scale_l`` (ground distance per wheel turn) and the true half track ``b_t = b *
  b_scale``; the true wheel speeds are ``om_r = (v + b_t w) / r_r``, ``om_l = (v - b_t w) /
  r_l`` (eq. (8) with the true geometry).
- *Brake servos.* The commanded gains ``K_r``, ``K_l`` (N m s/rad) are followed by the actual
  gains ``Ka_r``, ``Ka_l`` (:class:`PlantState`) with a first-order lag ``Ka' = (K - Ka) /
  brake_lag_s``: exactly the command when the lag is 0. A state no :meth:`Plant.advance` has
  touched has no actual gains yet (``None``); its first ``advance`` starts them at the
  command. The gains are held over an ``advance``, so the lag has the closed form ``Ka(t) =
  K + (Ka0 - K) exp(-(t - t0) / brake_lag_s)``, which the RK4 stages evaluate at their times
  (``t``, ``t + h/2``, ``t + h``) as they do the push: the lag's own equation needs no
  integration, stays exact and stable for any lag (explicit RK4 on it would diverge for a lag
  below ``h / 2.79``), and ``Ka`` stays between its start and the command, so never negative.
  The applied torques are ``tau_i = -brake_gain_i * Ka_i * om_i`` (``brake_gain``: actual
  torque per commanded gain, relative to nominal), saturated at ``+-torque_max``.
- *Dynamics.* ``m v' = F + F_slope + tau_r / r_r + tau_l / r_l`` and ``I w' = b_t (tau_r /
  r_r - tau_l / r_l) + M`` (eq. (9) with the contact forces ``tau_i / r_i``), with the yaw
  moment ``M = -push_offset_m * F + yaw_moment_Nm`` (N m, positive turning left): the push
  ``(F, 0)`` applied at the body point ``(0, push_offset_m)`` has the moment ``x F_y - y F_x
  = -push_offset_m F``, so pushing at a handle left of the centre line (``push_offset_m >
  0``) turns the walker right; ``yaw_moment_Nm`` is a constant disturbance (a pulling
  leash, a crowned path). Gravity's ``F_slope`` (below) acts at the axle centre and makes no
  moment.
- *Encoders.* Each encoder sees ``(1 - slip)`` of its wheel's rotation: ``wheel_r' = (1 -
  slip_r) om_r``, ``wheel_l' = (1 - slip_l) om_l``, integrated with the same RK4 stages.

**Slope.** The ground may be a plane inclined by ``slope_rad`` whose steepest ascent points
along the world direction ``slope_heading_rad`` (0: uphill towards +x); ``x``, ``y`` are
measured in that plane. Gravity then adds ``F_slope = -m g sin(slope) cos(theta -
slope_heading)`` (N) to the push along the heading in eq. (9)'s translational equation.
Assumptions: the centre of mass is on the rear-axle centre, as eq. (9) already assumes (no
``m d w^2`` term), so the lateral component of gravity is taken by the wheels' side force and
makes no yaw moment (a symmetric walker); the normal load's ``cos(slope)`` and rolling
resistance are not modelled (the brake torque does not depend on them). Level ground
(``slope_rad = 0``) is today's plant, bit for bit.

**The ideal path.** With every imperfection at its default (slip and slope aside, which it
has always modelled) the plant integrates with :func:`walkerd.control.model.derivative`,
bit for bit as before the imperfections existed, and no slower.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from walkerd.control.model import WalkerParams, derivative

if TYPE_CHECKING:
    from walkerd.sim.scenario import PlantSpec

G = 9.80665  # standard gravity, m/s^2


@dataclass
class PlantState:
    """True state ``(x, y, theta, v, w)`` plus the accumulated wheel angles (rad) that the
    encoders measure, the brake statistics of the run so far, and the brakes' actual gains
    (N m s/rad; ``None`` until the first :meth:`Plant.advance`, which starts them at the
    command)."""

    x: float
    y: float
    theta: float
    v: float
    w: float
    wheel_r: float = 0.0
    wheel_l: float = 0.0
    max_forward_torque: float = -math.inf  # largest tau while that wheel turns forward, N m
    max_brake_power: float = -math.inf  # largest tau * wheel speed, W
    Ka_r: float | None = None  # actual (lagged) right brake gain, N m s/rad
    Ka_l: float | None = None  # actual (lagged) left brake gain, N m s/rad


@dataclass(frozen=True)
class Plant:
    """Walker dynamics with brake saturation, wheel slip and the imperfections of the module
    docstring; ``h`` is the RK4 step (s)."""

    params: WalkerParams
    torque_max: float
    h: float = 1e-3
    slip_r: float = 0.0  # encoder sees (1 - slip) of the wheel's rotation
    slip_l: float = 0.0
    slope_rad: float = 0.0  # ground slope, rad (module docstring)
    slope_heading_rad: float = 0.0  # world direction of steepest ascent, rad
    r_scale_r: float = 1.0  # true right wheel radius / model radius (ground per turn)
    r_scale_l: float = 1.0  # true left wheel radius / model radius
    b_scale: float = 1.0  # true half track / model half track
    brake_gain_r: float = 1.0  # actual right brake torque per commanded gain / nominal
    brake_gain_l: float = 1.0  # actual left brake torque per commanded gain / nominal
    brake_lag_s: float = 0.0  # first-order brake servo time constant, s
    push_offset_m: float = 0.0  # lateral offset of the push from the centre line, m (+ left)
    yaw_moment_Nm: float = 0.0  # constant yaw disturbance, N m (+ turns left)
    # Derived in __post_init__ (not arguments, not compared): the true geometry, the lag's
    # decay over half a step and a step, and whether this is the ideal plant.
    _rr: float = field(init=False, repr=False, compare=False)
    _rl: float = field(init=False, repr=False, compare=False)
    _bt: float = field(init=False, repr=False, compare=False)
    _decay_half: float = field(init=False, repr=False, compare=False)
    _decay_full: float = field(init=False, repr=False, compare=False)
    _ideal: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (self.r_scale_r > 0 and self.r_scale_l > 0 and self.b_scale > 0):
            raise ValueError("r_scale_r, r_scale_l and b_scale must be positive")
        if not (self.brake_gain_r >= 0 and self.brake_gain_l >= 0 and self.brake_lag_s >= 0):
            raise ValueError("brake_gain_r, brake_gain_l and brake_lag_s must be non-negative")
        p, lag = self.params, self.brake_lag_s
        set_ = object.__setattr__
        set_(self, "_rr", p.r * self.r_scale_r)
        set_(self, "_rl", p.r * self.r_scale_l)
        set_(self, "_bt", p.b * self.b_scale)
        set_(self, "_decay_half", math.exp(-0.5 * self.h / lag) if lag > 0 else 0.0)
        set_(self, "_decay_full", math.exp(-self.h / lag) if lag > 0 else 0.0)
        ideal = (
            self.r_scale_r == 1.0
            and self.r_scale_l == 1.0
            and self.b_scale == 1.0
            and self.brake_gain_r == 1.0
            and self.brake_gain_l == 1.0
            and lag == 0.0
            and self.push_offset_m == 0.0
            and self.yaw_moment_Nm == 0.0
        )
        set_(self, "_ideal", ideal)

    @classmethod
    def from_spec(
        cls, params: WalkerParams, torque_max: float, spec: PlantSpec, h: float = 1e-3
    ) -> Plant:
        """The plant of a scenario's ``plant`` keys: the model's ``params`` with the spec's
        ``m`` and ``I`` where given, and every imperfection of the spec."""
        if spec.m is not None or spec.I is not None:
            params = replace(
                params,
                m=params.m if spec.m is None else spec.m,
                I=params.I if spec.I is None else spec.I,
            )
        return cls(
            params,
            torque_max,
            h,
            slip_r=spec.slip_r,
            slip_l=spec.slip_l,
            slope_rad=spec.slope_rad,
            slope_heading_rad=spec.slope_heading_rad,
            r_scale_r=spec.r_scale_r,
            r_scale_l=spec.r_scale_l,
            b_scale=spec.b_scale,
            brake_gain_r=spec.brake_gain_r,
            brake_gain_l=spec.brake_gain_l,
            brake_lag_s=spec.brake_lag_s,
            push_offset_m=spec.push_offset_m,
            yaw_moment_Nm=spec.yaw_moment_Nm,
        )

    @property
    def radii(self) -> tuple[float, float]:
        """The true wheel radii ``(r_r, r_l)``, m."""
        return self._rr, self._rl

    @property
    def half_track(self) -> float:
        """The true half track ``b_t``, m."""
        return self._bt

    def wheel_speeds(self, v: float, w: float) -> tuple[float, float]:
        """The true wheel speeds ``(om_r, om_l)`` (rad/s) at ``v`` (m/s), ``w`` (rad/s)."""
        return (v + self._bt * w) / self._rr, (v - self._bt * w) / self._rl

    def slope_force(self, theta: float) -> float:
        """Gravity's component along the heading ``theta`` (rad), N: ``-m g sin(slope)
        cos(theta - slope_heading)`` (negative facing uphill)."""
        pull = self.params.m * G * math.sin(self.slope_rad)
        return -pull * math.cos(theta - self.slope_heading_rad)

    def torques(self, K_r: float, K_l: float, v: float, w: float) -> tuple[float, float]:
        """Applied wheel torques (N m) with the actual gains ``K_r``, ``K_l`` (N m s/rad):
        ``-brake_gain * K * om`` per wheel at the true wheel speeds, saturated at
        ``torque_max``. :meth:`applied_torques` takes the gains from a state."""
        lim = self.torque_max
        if self._ideal:  # eq. (7), exactly as it always was
            p = self.params
            tr = -K_r * (v + p.b * w) / p.r
            tl = -K_l * (v - p.b * w) / p.r
        else:
            tr = -(self.brake_gain_r * K_r) * ((v + self._bt * w) / self._rr)
            tl = -(self.brake_gain_l * K_l) * ((v - self._bt * w) / self._rl)
        return min(max(tr, -lim), lim), min(max(tl, -lim), lim)

    def applied_torques(self, s: PlantState) -> tuple[float, float]:
        """The wheel torques (N m) applied now in state ``s``: :meth:`torques` with its actual
        (lagged) gains; ``(0.0, 0.0)`` before its first :meth:`advance` (no gains yet)."""
        if s.Ka_r is None or s.Ka_l is None:
            return 0.0, 0.0
        return self.torques(s.Ka_r, s.Ka_l, s.v, s.w)

    def advance(
        self,
        s: PlantState,
        K_r: float,
        K_l: float,
        force: Callable[[float], float],
        t0: float,
        steps: int,
    ) -> float:
        """Integrate ``steps`` RK4 steps from time ``t0`` (s) with the commanded gains held;
        returns the end time. ``force(t)`` is the user's push (N) at time ``t``."""
        if not self._ideal:
            return self._advance_real(s, K_r, K_l, force, t0, steps)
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
        s.Ka_r, s.Ka_l = K_r, K_l  # no lag: the actual gains are the command
        return t0 + h * steps

    def _advance_real(
        self,
        s: PlantState,
        K_r: float,
        K_l: float,
        force: Callable[[float], float],
        t0: float,
        steps: int,
    ) -> float:
        """:meth:`advance` with the imperfections (module docstring)."""
        p, h, lim = self.params, self.h, self.torque_max
        m, I = p.m, p.I
        rr, rl, bt = self._rr, self._rl, self._bt
        gr, gl = self.brake_gain_r, self.brake_gain_l
        off, M0 = self.push_offset_m, self.yaw_moment_Nm
        eh, ef = self._decay_half, self._decay_full
        lagged = self.brake_lag_s > 0
        ar = s.Ka_r if lagged and s.Ka_r is not None else K_r
        al = s.Ka_l if lagged and s.Ka_l is not None else K_l
        x, y, th, v, w = s.x, s.y, s.theta, s.v, s.w
        c = h / 6.0
        pull = self.slope_force if self.slope_rad else None
        cos, sin = math.cos, math.sin

        def deriv(
            th: float, v: float, w: float, cr: float, cl: float, f: float
        ) -> tuple[float, float, float, float, float]:
            # cr, cl: brake torque per wheel speed (brake_gain * Ka); f: the user's push.
            tr = min(max(-cr * ((v + bt * w) / rr), -lim), lim)
            tl = min(max(-cl * ((v - bt * w) / rl), -lim), lim)
            Fr, Fl = tr / rr, tl / rl  # contact forces, N (negative: braking)
            Fx = f if pull is None else f + pull(th)
            v_dot = (Fx + Fr + Fl) / m
            w_dot = (bt * (Fr - Fl) + M0 - off * f) / I
            return v * cos(th), v * sin(th), w, v_dot, w_dot

        for i in range(steps):
            t = t0 + h * i
            f0, fm, f1 = force(t), force(t + 0.5 * h), force(t + h)
            # The actual gains at the stage times (closed form of the lag, module docstring).
            ar_m, al_m = K_r + (ar - K_r) * eh, K_l + (al - K_l) * eh
            ar_1, al_1 = K_r + (ar - K_r) * ef, K_l + (al - K_l) * ef
            cr_m, cl_m = gr * ar_m, gl * al_m
            k1 = deriv(th, v, w, gr * ar, gl * al, f0)
            th2, v2, w2 = th + 0.5 * h * k1[2], v + 0.5 * h * k1[3], w + 0.5 * h * k1[4]
            k2 = deriv(th2, v2, w2, cr_m, cl_m, fm)
            th3, v3, w3 = th + 0.5 * h * k2[2], v + 0.5 * h * k2[3], w + 0.5 * h * k2[4]
            k3 = deriv(th3, v3, w3, cr_m, cl_m, fm)
            th4, v4, w4 = th + h * k3[2], v + h * k3[3], w + h * k3[4]
            k4 = deriv(th4, v4, w4, gr * ar_1, gl * al_1, f1)
            x += c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            y += c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            # Encoders: (1 - slip) om per wheel, om linear in (v, w): the same stages.
            ds = c * (v + 2.0 * v2 + 2.0 * v3 + v4)
            dth = c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            s.wheel_r += (1.0 - self.slip_r) * (ds + bt * dth) / rr
            s.wheel_l += (1.0 - self.slip_l) * (ds - bt * dth) / rl
            th += dth
            v += c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            w += c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            ar, al = ar_1, al_1
            self._brake_stats(s, gr * ar, gl * al, v, w, lim)
        s.x, s.y, s.theta, s.v, s.w = x, y, th, v, w
        s.Ka_r, s.Ka_l = ar, al
        return t0 + h * steps

    def _brake_stats(
        self, s: PlantState, c_r: float, c_l: float, v: float, w: float, lim: float
    ) -> None:
        """Passivity statistics of the torques applied at ``(v, w)``; ``c_r``, ``c_l``: brake
        torque per wheel speed (``brake_gain * Ka``; the gains themselves when ideal)."""
        wr, wl = (v + self._bt * w) / self._rr, (v - self._bt * w) / self._rl
        tr = min(max(-c_r * wr, -lim), lim)
        tl = min(max(-c_l * wl, -lim), lim)
        if wr > 0 and tr > s.max_forward_torque:
            s.max_forward_torque = tr
        if wl > 0 and tl > s.max_forward_torque:
            s.max_forward_torque = tl
        pw = max(tr * wr, tl * wl)
        if pw > s.max_brake_power:
            s.max_brake_power = pw
