"""Nonlinear MPC of the brake gains: the benchmark peer of walkerd's Algorithm 1 (issue 13).

Not part of walkerd (never imported by the daemon; CasADi is the ``bench`` extra). The
formulation is the obvious alternative to differential flatness:

- **State** ``(x, y, theta, v, w)`` (m, m, rad, m/s, rad/s), **inputs** the gains
  ``K = (K_r, K_l)`` (N m s/rad) with ``0 <= K <= K_max``; the push ``F`` (N) is measured and
  held over the horizon.
- **Dynamics**: eq. (9) with the brake law (7), ``m v' = F - T_r - T_l``, ``I w' = b (T_l -
  T_r)``, ``T_i = K_i th_i' / r`` (the same right-hand side as
  :func:`walkerd.control.model.derivative` without the torque saturation; instead each
  predicted brake torque is constrained to ``K_i |th_i'| <= torque_max``, so that the
  prediction stays where the unsaturated model is the plant).
- **Multiple shooting** over ``horizon`` intervals of ``dt`` (40 x 0.1 s = 4 s), the gains
  piecewise constant, each interval integrated by ``substeps`` RK4 steps. One RK4 step of
  0.1 s would be unstable at large gains: the speed's time constant is ``m r^2 / (K_r +
  K_l)`` = 19 ms at ``K_max`` on both wheels; 4 steps of 25 ms keep ``h lambda < 2.8``.
- **Cost**: speed tracking ``q_v (v_k - v_ref)^2`` and the distance to the next waypoint
  ``q_d |p_k - p_wp|`` at every node, at the last node also ``q_dN |p_N - p_wp|`` and the
  heading ``q_th (1 - cos(theta_N - theta_wp))``, and the gains' change ``r_dK |K_k -
  K_{k-1}|^2`` (from the gains applied now); distances smoothed as ``sqrt(d^2 + eps^2)``.
- **Constraints**: ``|w_k| <= w_bar`` at every predicted node after the first (the first
  is the measured state), the torque bound above, and the gains of the first ``hold``
  intervals equal (the gains are applied for a replan period, 0.25 s, and held: the
  prediction holds them too).
- **Weights** (:class:`NmpcParams`): chosen on the S-shape in walker-sim so that the NMPC
  walks at ``v_ref`` (0.27 m/s, walkerd's speed) and reaches the goal; ``q_v = 100`` keeps
  the distance terms from pushing the speed above ``v_bar``, ``r_dK`` damps the gains'
  chatter between the wheels.
- **Solver**: IPOPT (through CasADi's ``nlpsol``, exact Hessian, MUMPS), built once;
  every solve is warm-started from the previous solution (primal and dual) shifted by the
  time since it, its tail repeated.

:class:`Nmpc` is the solver; :class:`NmpcControl` the closed-loop controller the simulator
runs (``simulate(sc, cfg, controller=NmpcControl.from_config(cfg))``: the waypoints and the
stop criterion of :mod:`walkerd.control.guidance`, ``Kc`` without a push, the gains held
between replans).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from walkerd.config import WalkerConfig
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Command, GuidanceState, Mode, RouteLimits, advance
from walkerd.control.model import State, WalkerParams
from walkerd.daemon.env import walker_params
from walkerd.sim.controllers import ControllerReport

Pose = tuple[float, float, float]
NX, NU = 5, 2


@dataclass(frozen=True)
class NmpcParams:
    """The NMPC's horizon (intervals of ``dt`` s, each ``substeps`` RK4 steps), its cost
    weights (module docstring), bounds (``K_max`` N m s/rad, ``w_bar`` rad/s,
    ``torque_max`` N m), the speed it tracks (``v_ref`` m/s), the intervals over which the
    first gains are held (``hold``: they are applied for a replan period, 0.25 s, so the
    first 3 intervals of 0.1 s share them) and IPOPT's iteration limit."""

    walker: WalkerParams
    K_max: float
    w_bar: float
    torque_max: float
    v_ref: float
    horizon: int = 40
    dt: float = 0.1
    substeps: int = 4
    q_v: float = 100.0
    q_d: float = 0.5
    q_dN: float = 5.0
    q_th: float = 10.0
    r_dK: float = 2.0
    eps_m: float = 0.05
    hold: int = 3
    max_iter: int = 200

    @classmethod
    def from_config(cls, cfg: WalkerConfig, **kw: Any) -> NmpcParams:
        """The walker, bounds and speed of ``cfg``: ``v_ref = beta v_bar`` (Algorithm 1's
        speed-up limit, the speed walkerd walks at), ``torque_max`` the brakes'."""
        c = cfg.controller
        base: dict[str, Any] = {
            "walker": walker_params(cfg.robot),
            "K_max": cfg.brake.K_max,
            "w_bar": c.w_bar,
            "torque_max": cfg.brake.torque_max_Nm,
            "v_ref": c.beta * c.v_bar,
        }
        base.update(kw)
        return cls(**base)


def ode(p: WalkerParams) -> ca.Function:
    """Eq. (9) with the brake law (7): ``f(x, K, F) -> x'`` (CasADi, no saturation)."""
    x = ca.SX.sym("x", NX)
    K = ca.SX.sym("K", NU)
    F = ca.SX.sym("F")
    th, v, w = x[2], x[3], x[4]
    wr, wl = (v + p.b * w) / p.r, (v - p.b * w) / p.r
    T_r, T_l = K[0] * wr / p.r, K[1] * wl / p.r  # contact braking forces, N
    rhs = ca.vertcat(
        v * ca.cos(th), v * ca.sin(th), w, (F - T_r - T_l) / p.m, p.b * (T_l - T_r) / p.I
    )
    return ca.Function("walker_ode", [x, K, F], [rhs])


def rk4_interval(p: WalkerParams, dt: float, substeps: int) -> ca.Function:
    """``phi(x, K, F)``: the state after ``dt`` s with the gains and push held, by
    ``substeps`` classical RK4 steps of eq. (9)."""
    f = ode(p)
    x0 = ca.SX.sym("x0", NX)
    K = ca.SX.sym("K", NU)
    F = ca.SX.sym("F")
    h = dt / substeps
    x = x0
    for _ in range(substeps):
        k1 = f(x, K, F)
        k2 = f(x + 0.5 * h * k1, K, F)
        k3 = f(x + 0.5 * h * k2, K, F)
        k4 = f(x + h * k3, K, F)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_interval", [x0, K, F], [x])


@dataclass(frozen=True)
class NmpcSolution:
    """One solve: the gains to apply now (N m s/rad), the predicted states ``X`` (horizon+1,
    5) and gains ``U`` (horizon, 2), IPOPT's verdict, iterations and CPU time (s, this
    thread)."""

    K_r: float
    K_l: float
    X: np.ndarray
    U: np.ndarray
    success: bool
    status: str
    iterations: int
    cpu_s: float


@dataclass
class _WarmStart:
    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray


class Nmpc:
    """The NLP built once from :class:`NmpcParams`; :meth:`solve` warm-starts from the last
    solution."""

    def __init__(self, prm: NmpcParams) -> None:
        self.prm = prm
        N, p = prm.horizon, prm.walker
        phi = rk4_interval(p, prm.dt, prm.substeps)
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        P = ca.SX.sym("P", NX + 1 + 3 + NU)  # x0, F, waypoint (x, y, theta), gains now
        x0, F, wp, u_now = P[:NX], P[NX], P[NX + 1 : NX + 4], P[NX + 4 :]

        def dist(k: int) -> ca.SX:
            dx, dy = X[0, k] - wp[0], X[1, k] - wp[1]
            return ca.sqrt(dx * dx + dy * dy + prm.eps_m**2)

        J = ca.SX(0.0)
        g = [X[:, 0] - x0]
        lbg, ubg = [0.0] * NX, [0.0] * NX
        u_prev = u_now
        for k in range(N):
            g.append(X[:, k + 1] - phi(X[:, k], U[:, k], F))
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            v, w = X[3, k + 1], X[4, k + 1]
            g.append(w)  # |w| <= w_bar after the first node
            lbg.append(-prm.w_bar)
            ubg.append(prm.w_bar)
            # The torque each gain makes at the start of its interval stays below torque_max.
            vk, wk = X[3, k], X[4, k]
            g.append(ca.vertcat(U[0, k] * (vk + p.b * wk), U[1, k] * (vk - p.b * wk)) / p.r)
            lbg += [-prm.torque_max] * 2
            ubg += [prm.torque_max] * 2
            du = U[:, k] - u_prev
            J += prm.q_v * (v - prm.v_ref) ** 2 + prm.q_d * dist(k + 1) + prm.r_dK * ca.dot(du, du)
            u_prev = U[:, k]
        dth = X[2, N] - wp[2]
        J += prm.q_dN * dist(N) + prm.q_th * (1 - ca.cos(dth))
        for k in range(1, min(prm.hold, N)):  # the gains applied now are held a replan period
            g.append(U[:, k] - U[:, 0])
            lbg += [0.0] * NU
            ubg += [0.0] * NU
        w_all = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
        nlp: dict[str, Any] = {"x": w_all, "p": P, "f": J, "g": ca.vertcat(*g)}
        opts: dict[str, Any] = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": prm.max_iter,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_init": 1e-3,
            "print_time": False,
        }
        self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        nX = NX * (N + 1)
        lbx = np.full(nX + NU * N, -np.inf)
        ubx = np.full(nX + NU * N, np.inf)
        lbx[nX:], ubx[nX:] = 0.0, prm.K_max
        self._lbx, self._ubx, self._nX = lbx, ubx, nX
        self._warm: _WarmStart | None = None
        self._warm_t = 0.0

    def reset(self) -> None:
        """Forget the warm start (the next solve starts cold)."""
        self._warm = None

    def _initial(self, state: State, u_now: tuple[float, float]) -> _WarmStart:
        """A cold start: the state held, the gains now."""
        N = self.prm.horizon
        X = np.tile(np.asarray(state, dtype=float), (N + 1, 1))
        U = np.tile(np.clip(np.asarray(u_now, dtype=float), 0.0, self.prm.K_max), (N, 1))
        w = np.concatenate([X.ravel(), U.ravel()])
        return _WarmStart(w, np.zeros_like(w), np.zeros(self._lbg.size))

    def _shifted(self, ws: _WarmStart, shift: int, state: State) -> _WarmStart:
        """``ws`` moved ``shift`` intervals on (tail repeated), its first node the state now."""
        N, nX = self.prm.horizon, self._nX
        if shift <= 0:
            w = ws.w.copy()
            w[:NX] = state
            return _WarmStart(w, ws.lam_x, ws.lam_g)
        shift = min(shift, N)
        X = ws.w[:nX].reshape(N + 1, NX)
        U = ws.w[nX:].reshape(N, NU)
        Xs = np.vstack([X[shift:], np.repeat(X[-1:], shift, axis=0)])
        Us = np.vstack([U[shift:], np.repeat(U[-1:], shift, axis=0)])
        Xs[0] = state
        lx = ws.lam_x
        LX = lx[:nX].reshape(N + 1, NX)
        LU = lx[nX:].reshape(N, NU)
        LXs = np.vstack([LX[shift:], np.repeat(LX[-1:], shift, axis=0)])
        LUs = np.vstack([LU[shift:], np.repeat(LU[-1:], shift, axis=0)])
        per = NX + 1 + 2  # constraints per interval: shooting gap, w, two torques
        lg = ws.lam_g
        G0, GK, GH = lg[:NX], lg[NX : NX + N * per].reshape(N, per), lg[NX + N * per :]
        GKs = np.vstack([GK[shift:], np.repeat(GK[-1:], shift, axis=0)])
        return _WarmStart(
            np.concatenate([Xs.ravel(), Us.ravel()]),
            np.concatenate([LXs.ravel(), LUs.ravel()]),
            np.concatenate([G0, GKs.ravel(), GH]),
        )

    def solve(
        self,
        state: State,
        F: float,
        target: Pose,
        u_now: tuple[float, float],
        t: float,
    ) -> NmpcSolution:
        """One warm-started solve at time ``t`` (s) from ``state`` under the push ``F`` (N)
        towards the waypoint ``target``; ``u_now`` the gains applied now (N m s/rad)."""
        prm = self.prm
        elapsed = t - self._warm_t if self._warm is not None else math.nan
        if not math.isfinite(elapsed):  # (no warm start yet, or a non-finite time)
            ws = self._initial(state, u_now)
        else:
            ws = self._shifted(self._warm, round(elapsed / prm.dt), state)
        P = np.concatenate([np.asarray(state, dtype=float), [F], target, u_now])
        t0 = time.thread_time_ns()
        r = self._solver(
            x0=ws.w,
            p=P,
            lbx=self._lbx,
            ubx=self._ubx,
            lbg=self._lbg,
            ubg=self._ubg,
            lam_x0=ws.lam_x,
            lam_g0=ws.lam_g,
        )
        cpu = (time.thread_time_ns() - t0) * 1e-9
        st = self._solver.stats()
        w = np.asarray(r["x"]).ravel()
        N, nX = prm.horizon, self._nX
        X, U = w[:nX].reshape(N + 1, NX), w[nX:].reshape(N, NU)
        ok = bool(st["success"]) and bool(np.all(np.isfinite(w)))
        if ok:
            self._warm = _WarmStart(
                w, np.asarray(r["lam_x"]).ravel(), np.asarray(r["lam_g"]).ravel()
            )
            self._warm_t = t
        else:
            self._warm = None
        K = np.clip(U[0], 0.0, prm.K_max)
        return NmpcSolution(
            float(K[0]),
            float(K[1]),
            X,
            U,
            ok,
            str(st["return_status"]),
            int(st.get("iter_count", -1)),
            cpu,
        )


@dataclass(frozen=True)
class NmpcState:
    """The controller's state over a walk: the route guidance (waypoint, stop criterion), the
    gains applied (N m s/rad; ``None`` before the first), the CPU time of every solve (s) and
    the solves IPOPT failed."""

    guide: GuidanceState
    K: tuple[float, float] | None = None
    solves: tuple[float, ...] = ()
    failures: int = 0


class NmpcControl:
    """The NMPC in closed loop, a :class:`walkerd.sim.controllers.Controller`.

    Waypoint switching and the stop criterion are walkerd's own
    (:func:`walkerd.control.guidance.advance`); a solve on every replan (the simulator's
    ``replan``: the config's replan period, 0.25 s), the gains held in between; ``Kc``
    without a push (``F < F_min``, reason ``low_force``), after the goal, and when IPOPT
    fails (reason ``numeric``, counted). The warm start lives in the solver (:class:`Nmpc`):
    :meth:`start` clears it, so that every walk starts cold."""

    def __init__(self, nmpc: Nmpc, path: RouteLimits, Kc: tuple[float, float], F_min: float):
        self.nmpc, self.path, self.Kc, self.F_min = nmpc, path, Kc, F_min

    @classmethod
    def from_config(cls, cfg: WalkerConfig, **kw: Any) -> NmpcControl:
        """The controller of ``cfg`` (``kw``: :class:`NmpcParams` fields)."""
        nmpc = Nmpc(NmpcParams.from_config(cfg, **kw))
        return cls(nmpc, cfg.path, cfg.controller.Kc, cfg.controller.F_min)

    def start(self, route: tuple[Pose, ...], start: Pose) -> NmpcState:
        self.nmpc.reset()
        return NmpcState(GuidanceState.with_route(route, start, self.path.turning_radius))

    def step(
        self, state: NmpcState, t: float, meas: State, force: float, replan: bool, sigma: float
    ) -> tuple[NmpcState, Command]:
        gs = advance(state.guide, meas, self.path, sigma)
        state = replace(state, guide=gs)
        if gs.reached:
            return self._out(state, self.Kc, Mode.REACHED, Reason.GOAL_REACHED)
        if not (math.isfinite(force) and force >= self.F_min and meas.is_finite()):
            self.nmpc.reset()
            reason = Reason.LOW_FORCE if meas.is_finite() else Reason.NON_FINITE_INPUT
            return self._out(state, self.Kc, Mode.DAMP, reason)
        if state.K is not None and not replan:
            return self._out(state, state.K, Mode.GUIDE, Reason.HOLDING)
        target = gs.target
        assert target is not None
        sol = self.nmpc.solve(meas, force, target, state.K or self.Kc, t)
        state = replace(state, solves=(*state.solves, sol.cpu_s))
        if not sol.success:
            state = replace(state, failures=state.failures + 1)
            return self._out(state, self.Kc, Mode.DAMP, Reason.NUMERIC, replanned=True)
        return self._out(state, (sol.K_r, sol.K_l), Mode.GUIDE, Reason.GUIDING, replanned=True)

    def _out(
        self,
        state: NmpcState,
        K: tuple[float, float],
        mode: Mode,
        reason: Reason,
        replanned: bool = False,
    ) -> tuple[NmpcState, Command]:
        state = replace(state, K=K if mode is Mode.GUIDE else None)
        cmd = Command(K[0], K[1], mode, reason, state.guide.index, math.nan, None, replanned)
        return state, cmd

    def report(self, state: NmpcState) -> ControllerReport:
        return ControllerReport(
            replans=len(state.solves), arrived_uncertain=state.guide.arrived_uncertain
        )
