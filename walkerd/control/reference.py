"""A plain transcription of the planner, for tests and benchmarks only.

Scalar Python, one sample at a time, with the paper's loops over ``n`` exactly as
Algorithm 1 states them (plus the ``n_max`` bound of :mod:`walkerd.control.algorithm1`). It
shares no numeric code with the vectorised planner beyond the boundary conditions, so the
two check each other: the same configuration must give the same ``t_f``, ``n`` and gains.
"""

from __future__ import annotations

import math

from walkerd.control.algorithm1 import Planner
from walkerd.control.model import State

Pose = tuple[float, float, float]


def _quintic(
    p0: float, d0: float, a0: float, pf: float, df: float, af: float, tf: float
) -> list[float]:
    """Coefficients of (15) in the power basis from the six boundary values (scalar)."""
    c0, c1, c2 = p0, d0, a0 / 2.0
    # Remaining three: solve y(tf), y'(tf), y''(tf) for c3, c4, c5 of the plain quintic.
    T = tf
    r0 = pf - (c0 + c1 * T + c2 * T * T)
    r1 = df - (c1 + 2 * c2 * T)
    r2 = af - 2 * c2
    c3 = (10 * r0 - 4 * r1 * T + 0.5 * r2 * T * T) / T**3
    c4 = (-15 * r0 + 7 * r1 * T - r2 * T * T) / T**4
    c5 = (6 * r0 - 3 * r1 * T + 0.5 * r2 * T * T) / T**5
    return [c0, c1, c2, c3, c4, c5]


def _derivs(c: list[float], t: float) -> tuple[float, float, float]:
    d1 = c[1] + 2 * c[2] * t + 3 * c[3] * t**2 + 4 * c[4] * t**3 + 5 * c[5] * t**4
    d2 = 2 * c[2] + 6 * c[3] * t + 12 * c[4] * t**2 + 20 * c[5] * t**3
    d3 = 6 * c[3] + 24 * c[4] * t + 60 * c[5] * t**2
    return d1, d2, d3


def _fit(state: State, target: Pose, tf: float) -> tuple[list[float], list[float]]:
    x, y, th, v, w = state
    cx = _quintic(
        x, v * math.cos(th), -v * math.sin(th) * w, target[0], v * math.cos(target[2]), 0.0, tf
    )
    cy = _quintic(
        y, v * math.sin(th), v * math.cos(th) * w, target[1], v * math.sin(target[2]), 0.0, tf
    )
    return cx, cy


def _cost(state: State, target: Pose, tf: float, pl: Planner) -> float:
    cx, cy = _fit(state, target, tf)
    j = 0.0
    for tau, wq in zip(pl.rule.nodes, pl.rule.weights, strict=True):
        a, _, _ = _derivs(cx, float(tau) * tf)
        b, _, _ = _derivs(cy, float(tau) * tf)
        j += float(wq) * (math.sqrt(a * a + b * b) - state.v) ** 2
    return j


def optimal_tf(state: State, target: Pose, pl: Planner, passes: int = 3) -> float:
    """(16) by the same log grid and refinement as the planner, one candidate at a time."""
    chord = math.hypot(target[0] - state.x, target[1] - state.y)
    lo, hi = math.log(0.5 * chord / state.v), math.log(4.0 * chord / state.v)
    best = math.nan
    for _ in range(passes):
        n = pl.tf_grid
        logs = [lo + (hi - lo) * i / (n - 1) for i in range(n)]
        costs = [_cost(state, target, math.exp(g), pl) for g in logs]
        i = min(range(n), key=lambda k: costs[k])
        best = math.exp(logs[i])
        step = logs[1] - logs[0]
        lo, hi = logs[i] - step, logs[i] + step
    return best


def _evaluate(
    cx: list[float], cy: list[float], tf: float, s: float, F: float, pl: Planner
) -> tuple[float, float, float, float, float]:
    """Window minimum of p, maxima of v and |w|, and K at t = 0 for scaling ``s``."""
    P = pl.params
    a = pl.alpha
    p_min, v_max, w_max = math.inf, -math.inf, -math.inf
    K0 = (math.nan, math.nan)
    for k, t in enumerate(pl.window):
        t = float(t)
        e = math.exp(-t / a)
        u = a * (1 - s) * (1 - e) + s * t
        u1 = (1 - s) * e + s
        u2 = -(1 - s) * e / a
        u3 = (1 - s) * e / (a * a)
        if u > tf:
            continue
        x1, x2, x3 = _derivs(cx, u)
        y1, y2, y3 = _derivs(cy, u)
        X1, X2 = x1 * u1, x2 * u1**2 + x1 * u2
        X3 = x3 * u1**3 + 3 * x2 * u1 * u2 + x1 * u3
        Y1, Y2 = y1 * u1, y2 * u1**2 + y1 * u2
        Y3 = y3 * u1**3 + 3 * y2 * u1 * u2 + y1 * u3
        v = math.sqrt(X1 * X1 + Y1 * Y1)
        th = math.atan2(Y1, X1)
        w = (X1 * Y2 - Y1 * X2) / (v * v)
        vd = (X1 * X2 + Y1 * Y2) / v
        wd = (-math.sin(th) * X3 + math.cos(th) * Y3 - 2 * vd * w) / v
        Tr = 0.5 * (F - P.m * vd - P.I * wd / P.b)
        Tl = 0.5 * (F - P.m * vd + P.I * wd / P.b)
        p_min = min(p_min, min(Tr, Tl) / F)
        v_max = max(v_max, v)
        w_max = max(w_max, abs(w))
        if k == 0:
            K0 = (Tr * P.r * P.r / (v + P.b * w), Tl * P.r * P.r / (v - P.b * w))
    return p_min, v_max, w_max, K0[0], K0[1]


def algorithm1_plain(
    state: State, F: float, target: Pose, pl: Planner
) -> tuple[float, int, float, float]:
    """Algorithm 1 by its loops: returns ``(t_f, n, K_r, K_l)`` before the safety gate
    (``n`` negative on the speed-up branch, so the branch is visible)."""
    tf = optimal_tf(state, target, pl)
    cx, cy = _fit(state, target, tf)
    rho_d = float(pl.s_decrease[0])
    rho_i = float(pl.s_increase[0])
    p, v, w, Kr, Kl = _evaluate(cx, cy, tf, 1.0, F, pl)
    n = 0
    if p < pl.p_min or v > pl.v_bar or w > pl.w_bar:
        while ((p < pl.p_min and n < pl.n_max) or v > pl.v_bar or w > pl.w_bar) and n < pl.n_max:
            n += 1
            p, v, w, Kr, Kl = _evaluate(cx, cy, tf, rho_d**n, F, pl)
        return tf, n, Kr, Kl
    if p > pl.p_max and v < pl.beta * pl.v_bar and w < pl.beta * pl.w_bar:
        while p > pl.p_max and v < pl.beta * pl.v_bar and w < pl.beta * pl.w_bar and n < pl.n_max:
            n += 1
            p, v, w, Kr, Kl = _evaluate(cx, cy, tf, rho_i**n, F, pl)
        return tf, -n, Kr, Kl
    return tf, 0, Kr, Kl
