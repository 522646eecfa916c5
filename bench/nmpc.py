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
- **Multiple shooting** over ``horizon`` intervals (about 40 x 0.1 s = 4 s), the gains
  piecewise constant, each interval integrated by RK4 substeps. The first intervals span
  exactly the time the first gains are applied (``hold_s``: the controller's step period
  rounded up to a multiple of it at the replan period, 0.25 s by default; 1.0 s for a
  scenario stepped at 1 Hz), split into ``ceil(hold_s / dt)`` equal intervals whose gains are
  constrained equal; the rest are ``dt`` (0.1 s) long (:func:`intervals`). The substeps
  follow the model's stiffest rate (:func:`stiffest_rate`, :func:`rk4_substeps`): one RK4
  step of 0.1 s would be unstable at large gains.
- **Cost**: speed tracking ``q_v (v_k - v_ref)^2`` and the distance to the next waypoint
  ``q_d |p_k - p_wp|`` at every node (each weighted by its interval over ``dt``: a time
  integral), at the last node also ``q_dN |p_N - p_wp|`` and the heading ``q_th (1 -
  cos(theta_N - theta_wp))``, the gains' change ``r_dK |K_k - K_{k-1}|^2`` (from the gains
  applied now), and the turning rate's excess ``q_w e_k^2`` below; distances smoothed as
  ``sqrt(d^2 + eps^2)``.
- **Constraints**: ``|w_k - e_k| <= w_bar`` at every predicted node after the first (the
  first is the measured state), with a free excess ``e_k`` (rad/s) of quadratic weight
  ``q_w``: a soft bound, so that a walk that starts (or is pushed) above ``w_bar``, where the
  hard bound made the problem infeasible, gets a best effort that brings ``|w|`` down. Where
  the bound can be kept, ``e_k = lambda_k / (2 q_w)`` (``lambda_k`` its multiplier): below
  4e-5 rad/s over the S-shape's solves at ``q_w = 1e5``. (An exact L1 slack, ``s_k >= 0``
  in ``|w_k| <= w_bar + s_k``, took 10 IPOPT iterations at the median there instead of 8,
  40 % more CPU per solve: a handicap for a benchmark peer.) Also the torque bound above,
  and the gains of the first ``hold_s`` equal (the prediction holds them as the controller
  does).
- **Weights** (:class:`NmpcParams`): chosen on the S-shape in walker-sim so that the NMPC
  walks at ``v_ref`` (0.27 m/s, walkerd's speed) and reaches the goal; ``q_v = 100`` keeps
  the distance terms from pushing the speed above ``v_bar``, ``r_dK`` damps the gains'
  chatter between the wheels.
- **Solver**: IPOPT (through CasADi's ``nlpsol``, exact Hessian, MUMPS), built once;
  every solve is warm-started from the previous solution (primal and dual) shifted by the
  time since it (each node from the old node nearest in time), its tail repeated.

:class:`Nmpc` is the solver; :class:`NmpcControl` the closed-loop controller the simulator
runs (``simulate(sc, cfg, controller=NmpcControl.from_config(cfg, sc))``: the waypoints and
the stop criterion of :mod:`walkerd.control.guidance`, ``Kc`` without a push, the gains held
between replans, the prediction's hold the period it is stepped at).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from walkerd.config import WalkerConfig
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Command, GuidanceState, Mode, RouteLimits, advance
from walkerd.control.model import State, WalkerParams
from walkerd.daemon.env import walker_params
from walkerd.sim.controllers import ControllerReport

if TYPE_CHECKING:
    from walkerd.sim.scenario import Scenario

Pose = tuple[float, float, float]
NX, NU = 5, 2
PER_INTERVAL = NX + 1 + 2
"""Constraints per interval: the shooting gap, ``w - e`` within ``+-w_bar``, two torques."""

RK4_STABILITY_LIMIT = 2.785
"""Classical RK4 is stable for ``h lambda`` in ``[0, 2.785]`` on the negative real axis."""

RK4_H_LAMBDA = 1.5
"""The largest ``h lambda`` the prediction's substeps take (:func:`rk4_substeps`): inside
:data:`RK4_STABILITY_LIMIT` with margin, and accurate (RK4's factor per step on the stiffest
mode, ``0.273``, against ``exp(-1.5) = 0.223``; always positive, so no overshoot)."""

MAX_SUBSTEPS = 200
"""More substeps per interval than this: the walker is too stiff for this explicit
prediction (a :class:`ValueError`, rather than a huge expression graph)."""


def held_for(period_s: float, replan_period_s: float) -> float:
    """How long (s) the gains of one solve are applied when the controller is stepped every
    ``period_s`` and replans every ``replan_period_s``: the first step at least the replan
    period on (the simulator's test, ``t - last >= replan_period - 1e-9``), at least one
    step."""
    n = max(1, math.ceil((replan_period_s - 1e-9) / period_s))
    return round(n * period_s, 9)


@dataclass(frozen=True)
class NmpcParams:
    """The NMPC's horizon (``horizon`` intervals, of ``dt`` s after the hold), the time the
    first gains are applied (``hold_s``, s: :func:`held_for` of the controller's period),
    the least RK4 substeps per interval (``min_substeps``; more where :func:`rk4_substeps`
    needs them), its cost weights (module docstring; ``q_w`` per (rad/s)^2 of ``w`` beyond
    ``+-w_bar``, per node), bounds (``K_max`` N m s/rad, ``w_bar`` rad/s, ``torque_max`` N m),
    the speed it tracks (``v_ref`` m/s) and IPOPT's iteration limit."""

    walker: WalkerParams
    K_max: float
    w_bar: float
    torque_max: float
    v_ref: float
    horizon: int = 40
    dt: float = 0.1
    hold_s: float = 0.25
    min_substeps: int = 1
    q_v: float = 100.0
    q_d: float = 0.5
    q_dN: float = 5.0
    q_th: float = 10.0
    r_dK: float = 2.0
    q_w: float = 1e5
    eps_m: float = 0.05
    max_iter: int = 200

    @classmethod
    def from_config(cls, cfg: WalkerConfig, period_s: float | None = None, **kw: Any) -> NmpcParams:
        """The walker, bounds and speed of ``cfg``: ``v_ref = beta v_bar`` (Algorithm 1's
        speed-up limit, the speed walkerd walks at), ``torque_max`` the brakes'; ``hold_s``
        for a controller stepped every ``period_s`` (s; ``None``: the replan period, the
        simulator's default)."""
        c = cfg.controller
        period = c.replan_period_s if period_s is None else period_s
        base: dict[str, Any] = {
            "walker": walker_params(cfg.robot),
            "K_max": cfg.brake.K_max,
            "w_bar": c.w_bar,
            "torque_max": cfg.brake.torque_max_Nm,
            "v_ref": c.beta * c.v_bar,
            "hold_s": held_for(period, c.replan_period_s),
        }
        base.update(kw)
        return cls(**base)


def intervals(prm: NmpcParams) -> tuple[np.ndarray, int]:
    """The prediction's interval lengths (s) and how many of the first span the hold: the
    hold ``hold_s`` in ``n = ceil(hold_s / dt)`` equal intervals, then ``dt`` up to
    ``horizon`` intervals (at least one after the hold)."""
    n = max(1, math.ceil(prm.hold_s / prm.dt - 1e-9))
    N = max(prm.horizon, n + 1)
    return np.array([prm.hold_s / n] * n + [prm.dt] * (N - n)), n


def stiffest_rate(p: WalkerParams, K_max: float) -> float:
    """The fastest decay rate (1/s) of eq. (9)'s speeds at gains up to ``K_max``.

    With ``q = (v, w)``, eq. (9) and the brake law (7) are linear in the speeds: ``M q' =
    (F, 0) - S q`` with ``M = diag(m, I)``, ``S = B^T diag(K_r, K_l) B / r^2`` and ``B =
    [[1, b], [1, -b]]`` (the wheel rates ``r th_i' = v +- b w``). ``S`` is symmetric positive
    semi-definite, so the rates ``lambda`` (the eigenvalues of ``M^-1 S``, those of the
    symmetric ``M^-1/2 S M^-1/2``) are real and non-negative, and the largest is convex in
    ``(K_r, K_l)`` (a largest eigenvalue of a matrix linear in them): its maximum over the
    box ``[0, K_max]^2`` is at a corner. Both gains ``K_max``: ``S`` is diagonal, rates ``2
    K_max / (m r^2)`` (the speed) and ``2 K_max b^2 / (I r^2)`` (the yaw); one gain ``K_max``:
    ``S`` has rank one, rate ``K_max (1/m + b^2/I) / r^2``, their mean. Hence ``lambda_max =
    2 K_max / r^2 max(1/m, b^2/I)`` (Section V's walker at ``K_max = 5``: 52.7 /s, the speed's
    19 ms). The pose ``(x, y, theta)`` adds no decay (it integrates the speeds)."""
    return 2.0 * K_max / p.r**2 * max(1.0 / p.m, p.b**2 / p.I)


def rk4_substeps(p: WalkerParams, K_max: float, dt: float, least: int = 1) -> int:
    """The RK4 substeps for an interval of ``dt`` s: the fewest (at least ``least``) that
    keep ``h lambda_max <= RK4_H_LAMBDA`` (:func:`stiffest_rate`), inside RK4's stability
    limit on the real axis (2.785) at any gains up to ``K_max``; a :class:`ValueError` above
    :data:`MAX_SUBSTEPS`."""
    n = max(least, 1, math.ceil(dt * stiffest_rate(p, K_max) / RK4_H_LAMBDA - 1e-9))
    if n > MAX_SUBSTEPS:
        raise ValueError(
            f"the walker is too stiff for the NMPC's RK4: {n} substeps of a {dt} s interval "
            f"(lambda_max {stiffest_rate(p, K_max):.4g} /s; at most {MAX_SUBSTEPS})"
        )
    return n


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
    5), gains ``U`` (horizon, 2) and ``w`` beyond ``+-w_bar`` at nodes 1..N ``S`` (rad/s,
    signed: the soft bound's excess), IPOPT's verdict, iterations and CPU time (s, this thread)."""

    K_r: float
    K_l: float
    X: np.ndarray
    U: np.ndarray
    S: np.ndarray
    success: bool
    status: str
    iterations: int
    cpu_s: float


@dataclass
class _WarmStart:
    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray


def _nearest(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """For each time of ``at``, the index of the nearest of the increasing ``times``."""
    i = np.clip(np.searchsorted(times, at), 1, times.size - 1)
    return np.where(at - times[i - 1] <= times[i] - at, i - 1, i)


class Nmpc:
    """The NLP built once from :class:`NmpcParams`; :meth:`solve` warm-starts from the last
    solution. ``steps``: the interval lengths (s), ``n_hold`` of them the hold's,
    ``substeps`` each one's RK4 steps."""

    def __init__(self, prm: NmpcParams) -> None:
        self.prm = prm
        p = prm.walker
        self.steps, self.n_hold = intervals(prm)
        N = self.N = self.steps.size
        self.times = np.concatenate([[0.0], np.cumsum(self.steps)])  # the nodes', s
        self.substeps = [rk4_substeps(p, prm.K_max, h, prm.min_substeps) for h in self.steps]
        phis = {
            (h, n): rk4_interval(p, h, n)
            for h, n in zip(self.steps.tolist(), self.substeps, strict=True)
        }
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        S = ca.SX.sym("S", N)  # w beyond +-w_bar at nodes 1..N (signed), rad/s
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
            h = float(self.steps[k])
            g.append(X[:, k + 1] - phis[(h, self.substeps[k])](X[:, k], U[:, k], F))
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            v, w = X[3, k + 1], X[4, k + 1]
            g.append(w - S[k])  # |w - e| <= w_bar after the first node (e: its excess)
            lbg += [-prm.w_bar]
            ubg += [prm.w_bar]
            # The torque each gain makes at the start of its interval stays below torque_max.
            vk, wk = X[3, k], X[4, k]
            g.append(ca.vertcat(U[0, k] * (vk + p.b * wk), U[1, k] * (vk - p.b * wk)) / p.r)
            lbg += [-prm.torque_max] * 2
            ubg += [prm.torque_max] * 2
            du = U[:, k] - u_prev
            run = prm.q_v * (v - prm.v_ref) ** 2 + prm.q_d * dist(k + 1)
            J += h / prm.dt * run + prm.r_dK * ca.dot(du, du) + prm.q_w * S[k] ** 2
            u_prev = U[:, k]
        dth = X[2, N] - wp[2]
        J += prm.q_dN * dist(N) + prm.q_th * (1 - ca.cos(dth))
        for k in range(1, self.n_hold):  # the gains applied now are held for hold_s
            g.append(U[:, k] - U[:, 0])
            lbg += [0.0] * NU
            ubg += [0.0] * NU
        w_all = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1), S)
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
        nX, nU = NX * (N + 1), NU * N
        lbx = np.full(nX + nU + N, -np.inf)
        ubx = np.full(nX + nU + N, np.inf)
        lbx[nX : nX + nU], ubx[nX : nX + nU] = 0.0, prm.K_max
        self._lbx, self._ubx, self._nX, self._nU = lbx, ubx, nX, nU
        self._warm: _WarmStart | None = None
        self._warm_t = 0.0

    def reset(self) -> None:
        """Forget the warm start (the next solve starts cold)."""
        self._warm = None

    def _initial(self, state: State, u_now: tuple[float, float]) -> _WarmStart:
        """A cold start: the state held, the gains now, the excess that makes it feasible."""
        N = self.N
        X = np.tile(np.asarray(state, dtype=float), (N + 1, 1))
        U = np.tile(np.clip(np.asarray(u_now, dtype=float), 0.0, self.prm.K_max), (N, 1))
        w0 = float(state.w)
        S = np.full(N, math.copysign(max(abs(w0) - self.prm.w_bar, 0.0), w0))
        w = np.concatenate([X.ravel(), U.ravel(), S])
        return _WarmStart(w, np.zeros_like(w), np.zeros(self._lbg.size))

    def _shifted(self, ws: _WarmStart, elapsed: float, state: State) -> _WarmStart:
        """``ws`` moved ``elapsed`` s on: each node (interval) from the old one nearest in time
        (the tail repeated), its first node the state now."""
        N, nX, nU = self.N, self._nX, self._nU
        at = max(elapsed, 0.0)
        node = _nearest(self.times, at + self.times)  # new node k <- old node
        ivl = _nearest(self.times[:-1], at + self.times[:-1])  # new interval k <- old one

        def moved(flat: np.ndarray) -> np.ndarray:
            X = flat[:nX].reshape(N + 1, NX)[node]
            U = flat[nX : nX + nU].reshape(N, NU)[ivl]
            return np.concatenate([X.ravel(), U.ravel(), flat[nX + nU :][ivl]])

        w = moved(ws.w)
        w[:NX] = state
        lg = ws.lam_g
        G0, GK = lg[:NX], lg[NX : NX + N * PER_INTERVAL].reshape(N, PER_INTERVAL)
        GH = lg[NX + N * PER_INTERVAL :]
        return _WarmStart(w, moved(ws.lam_x), np.concatenate([G0, GK[ivl].ravel(), GH]))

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
        if self._warm is None or not math.isfinite(elapsed):  # (none yet, or a bad time)
            ws = self._initial(state, u_now)
        else:
            ws = self._shifted(self._warm, elapsed, state)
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
        N, nX, nU = self.N, self._nX, self._nU
        X, U = w[:nX].reshape(N + 1, NX), w[nX : nX + nU].reshape(N, NU)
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
            w[nX + nU :],
            ok,
            str(st["return_status"]),
            int(st.get("iter_count", -1)),
            cpu,
        )


@dataclass(frozen=True)
class NmpcState:
    """The controller's state over a walk: the route guidance (waypoint, stop criterion), the
    gains applied (N m s/rad; ``None`` before the first), the CPU time of every solve (s), the
    solves IPOPT failed, the time of the last step (s; ``None`` before the first) and the
    hold the steps' spacing implies (s; ``None``: the expected one)."""

    guide: GuidanceState
    K: tuple[float, float] | None = None
    solves: tuple[float, ...] = ()
    failures: int = 0
    t: float | None = None
    hold_s: float | None = None


class NmpcControl:
    """The NMPC in closed loop, a :class:`walkerd.sim.controllers.Controller`.

    Waypoint switching and the stop criterion are walkerd's own
    (:func:`walkerd.control.guidance.advance`, on a finite estimate only); a solve on every
    replan (the simulator's ``replan``: the config's replan period, 0.25 s), the gains held
    in between; ``Kc`` without a push (``F < F_min``, reason ``low_force``) or a finite
    estimate (``non_finite_input``, the waypoint kept), after the goal, and when IPOPT fails
    (reason ``numeric``, counted). The prediction holds the first gains as long as they are
    applied, :func:`held_for` of the step period: expected from the start
    (:meth:`expect_period`; ``from_config``'s scenario), then the time between successive
    steps; one solver per hold, built when first needed. The warm start lives in the solver
    (:class:`Nmpc`): :meth:`start` clears it, so that every walk starts cold."""

    def __init__(
        self,
        nmpc: Nmpc,
        path: RouteLimits,
        Kc: tuple[float, float],
        F_min: float,
        replan_period_s: float = 0.25,
    ) -> None:
        self.path, self.Kc, self.F_min = path, Kc, F_min
        self.replan_period_s = replan_period_s
        self._solvers: dict[float, Nmpc] = {nmpc.prm.hold_s: nmpc}
        self._expected = self.nmpc = nmpc

    @classmethod
    def from_config(
        cls, cfg: WalkerConfig, scenario: Scenario | None = None, **kw: Any
    ) -> NmpcControl:
        """The controller of ``cfg`` for walks stepped as ``scenario`` is (its
        ``controller.period_s``; ``None``: the replan period) (``kw``: :class:`NmpcParams`
        fields)."""
        period = scenario.controller.period_s if scenario is not None else None
        nmpc = Nmpc(NmpcParams.from_config(cfg, period, **kw))
        c = cfg.controller
        return cls(nmpc, cfg.path, c.Kc, c.F_min, c.replan_period_s)

    def solver(self, hold_s: float) -> Nmpc:
        """The solver whose prediction holds the first gains ``hold_s`` s (built once)."""
        key = round(hold_s, 6)
        if key not in self._solvers:
            self._solvers[key] = Nmpc(replace(self._expected.prm, hold_s=key))
        return self._solvers[key]

    def expect_period(self, period_s: float | None) -> None:
        """The step period (s; ``None``: the replan period) the next walks start with."""
        period = self.replan_period_s if period_s is None else period_s
        self._expected = self.solver(held_for(period, self.replan_period_s))

    def start(self, route: tuple[Pose, ...], start: Pose) -> NmpcState:
        for s in self._solvers.values():
            s.reset()
        self.nmpc = self._expected
        return NmpcState(GuidanceState.with_route(route, start, self.path.turning_radius))

    def step(
        self, state: NmpcState, t: float, meas: State, force: float, replan: bool, sigma: float
    ) -> tuple[NmpcState, Command]:
        hold = state.hold_s
        if state.t is not None and math.isfinite(t) and t > state.t:
            hold = held_for(t - state.t, self.replan_period_s)
        state = replace(state, t=t if math.isfinite(t) else state.t, hold_s=hold)
        if not meas.is_finite():  # before advance: a bad sample moves no waypoint on
            self.nmpc.reset()
            return self._out(state, self.Kc, Mode.DAMP, Reason.NON_FINITE_INPUT)
        gs = advance(state.guide, meas, self.path, sigma)
        state = replace(state, guide=gs)
        if gs.reached:
            return self._out(state, self.Kc, Mode.REACHED, Reason.GOAL_REACHED)
        if not (math.isfinite(force) and force >= self.F_min):
            self.nmpc.reset()
            return self._out(state, self.Kc, Mode.DAMP, Reason.LOW_FORCE)
        if state.K is not None and not replan:
            return self._out(state, state.K, Mode.GUIDE, Reason.HOLDING)
        target = gs.target
        assert target is not None
        nmpc = self._expected if hold is None else self.solver(hold)
        if nmpc is not self.nmpc:  # another hold: its solver starts cold
            nmpc.reset()
            self.nmpc = nmpc
        sol = nmpc.solve(meas, force, target, state.K or self.Kc, t)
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
