"""Polynomial flat-output trajectories, eqs. (14)-(20).

A trajectory runs from the current state to the next waypoint. Its boundary conditions
come from eq. (14) with ``v'(0) = v'(t_f) = 0``, ``v(t_f) = v(0)`` and ``w(t_f) = 0``
(Section IV). The polynomial (15) is a quintic in ``t`` fixed by those six conditions per
flat output; it is built in closed form from the quintic Hermite basis on ``tau = t / t_f``
(the same polynomial as (15): six conditions fix a quintic uniquely) and stored in the power
basis. ``t_f`` minimises eq. (16), searched on a vectorised grid. The time transform (17)-(20)
scales the trajectory's speed by ``s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from walkerd.control.flatness import state_to_flat

# Quintic Hermite basis on [0, 1], rows H0..H5 for (P(0), P'(0), P''(0), P(1), P'(1), P''(1)),
# columns the coefficients of tau^0..tau^5.
HERMITE = np.array(
    [
        [1.0, 0.0, 0.0, -10.0, 15.0, -6.0],
        [0.0, 1.0, 0.0, -6.0, 8.0, -3.0],
        [0.0, 0.0, 0.5, -1.5, 1.5, -0.5],
        [0.0, 0.0, 0.0, 10.0, -15.0, 6.0],
        [0.0, 0.0, 0.0, -4.0, 7.0, -3.0],
        [0.0, 0.0, 0.0, 0.5, -1.0, 0.5],
    ]
)
# d/dtau of each basis polynomial, as coefficients of tau^0..tau^4.
HERMITE_D1 = HERMITE[:, 1:] * np.arange(1, 6)
HERMITE.setflags(write=False)
HERMITE_D1.setflags(write=False)


@dataclass(frozen=True)
class Boundary:
    """Boundary conditions (14) of one trajectory: positions (m), velocities (m/s) and
    accelerations (m/s^2) of the flat outputs at both ends, each an array of shape (2,)."""

    p0: np.ndarray
    d0: np.ndarray
    a0: np.ndarray
    pf: np.ndarray
    df: np.ndarray
    af: np.ndarray

    @classmethod
    def from_states(
        cls,
        x0: float,
        y0: float,
        theta0: float,
        v0: float,
        w0: float,
        xf: float,
        yf: float,
        thetaf: float,
    ) -> Boundary:
        """Eq. (14) with ``v'(0) = v'(t_f) = 0``, ``v(t_f) = v(0)``, ``w(t_f) = 0``."""
        d1, dd1, d2, dd2 = state_to_flat(theta0, v0, w0)
        e1, ee1, e2, ee2 = state_to_flat(thetaf, v0, 0.0)
        return cls(
            np.array([x0, y0]),
            np.array([d1, d2]),
            np.array([dd1, dd2]),
            np.array([xf, yf]),
            np.array([e1, e2]),
            np.array([ee1, ee2]),
        )

    def hermite_weights(self, tf: float) -> np.ndarray:
        """The six Hermite weights ``(6, 2)`` in ``tau`` units for duration ``tf`` (s)."""
        return np.stack(
            [self.p0, self.d0 * tf, self.a0 * tf * tf, self.pf, self.df * tf, self.af * tf * tf]
        )


# (3, 5, 5): row k of matrix i maps c_1..c_5 of sum_k c_k t^k to the coefficient of t^k
# in its (i+1)-th derivative.
_DERIV = np.zeros((3, 5, 5))
_DERIV[0] = np.diag(np.arange(1.0, 6.0)).T
_DERIV[1, 1:, :4] = np.diag([2.0, 6.0, 12.0, 20.0])
_DERIV[2, 2:, :3] = np.diag([6.0, 24.0, 60.0])
_DERIV.setflags(write=False)


@dataclass(frozen=True)
class FlatTrajectory:
    """Flat outputs (15) on ``[0, tf]``: ``coeffs[j, k]`` multiplies ``t**k`` in ``y_j``.

    ``deriv`` (6, 5) maps the powers ``1, t, .., t^4`` to ``(y1', y1'', y1^(3), y2', y2'',
    y2^(3))``, so evaluating all six anywhere is one matrix product.
    """

    coeffs: np.ndarray
    tf: float
    deriv: np.ndarray

    @classmethod
    def fit(cls, bc: Boundary, tf: float) -> FlatTrajectory:
        """Eq. (15) through the boundary conditions ``bc`` in time ``tf`` (s), closed form."""
        tau_coeffs = HERMITE.T @ bc.hermite_weights(tf)  # (6 powers, 2 outputs)
        scale = tf ** -np.arange(6.0)
        coeffs = np.ascontiguousarray((tau_coeffs * scale[:, None]).T)
        deriv = np.einsum("jc,ick->jik", coeffs[:, 1:], _DERIV).reshape(6, 5)
        return cls(coeffs=coeffs, tf=tf, deriv=deriv)

    def derivatives(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(y1', y1'', y1^(3), y2', y2'', y2^(3))`` at times ``t`` (s), any array shape."""
        t = np.asarray(t, dtype=float)
        t2 = t * t
        powers = np.stack([np.ones_like(t), t, t2, t2 * t, t2 * t2]).reshape(5, -1)
        return tuple((self.deriv @ powers).reshape((6, *t.shape)))

    def position(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y1, y2)`` at times ``t`` (s)."""
        return tuple(np.polynomial.polynomial.polyval(t, c) for c in self.coeffs)


@dataclass(frozen=True)
class TfRule:
    """Quadrature for (16), fixed by the configuration: Gauss-Legendre ``nodes`` and
    ``weights`` on [0, 1] and the Hermite basis derivatives ``hd`` (6, q) at the nodes."""

    nodes: np.ndarray
    weights: np.ndarray
    hd: np.ndarray

    @classmethod
    def gauss_legendre(cls, n: int) -> TfRule:
        x, w = np.polynomial.legendre.leggauss(n)
        nodes = 0.5 * (x + 1.0)
        hd = np.stack([np.polynomial.polynomial.polyval(nodes, h) for h in HERMITE_D1])
        return cls(nodes, 0.5 * w, hd)


def speed_quartic(bc: Boundary, rule: TfRule) -> np.ndarray:
    """Coefficients (5, q) of ``|dP/dtau|^2`` at each quadrature node as a quartic in t_f.

    ``dP/dtau = g0 + t_f g1 + t_f^2 g2`` at each node (the Hermite form of (15)).
    """
    hd = rule.hd
    g0 = hd[0][:, None] * bc.p0 + hd[3][:, None] * bc.pf  # (q, 2)
    g1 = hd[1][:, None] * bc.d0 + hd[4][:, None] * bc.df
    g2 = hd[2][:, None] * bc.a0 + hd[5][:, None] * bc.af
    return np.stack(
        [
            (g0 * g0).sum(1),
            2 * (g0 * g1).sum(1),
            (g1 * g1).sum(1) + 2 * (g0 * g2).sum(1),
            2 * (g1 * g2).sum(1),
            (g2 * g2).sum(1),
        ]
    )


def cost_tf(quartic: np.ndarray, tfs: np.ndarray, rule: TfRule, v0: float) -> np.ndarray:
    """Eq. (16) for each candidate duration in ``tfs`` (s), by Gauss-Legendre quadrature.

    ``J(t_f) = 1/t_f int_0^t_f (v - v(0))^2 dt = int_0^1 (|dP/dtau| / t_f - v(0))^2 dtau``,
    with ``quartic`` from :func:`speed_quartic`.
    """
    tf = tfs[:, None]
    q = quartic
    sq = q[0] + tf * (q[1] + tf * (q[2] + tf * (q[3] + tf * q[4])))
    speed = np.sqrt(np.maximum(sq, 0.0)) / tf
    return cast(np.ndarray, ((speed - v0) ** 2) @ rule.weights)


def optimal_tf(bc: Boundary, v0: float, grid: int, rule: TfRule, passes: int = 3) -> float:
    """Solve (16) for ``t_f`` (s): a log grid over ``[0.5, 4] x chord / v(0)``, refined
    ``passes`` times around the best candidate. Deterministic; ``nan`` when degenerate."""
    chord = float(np.hypot(*(bc.pf - bc.p0)))
    if not (v0 > 0 and chord > 0 and np.isfinite(chord)):
        return float("nan")
    lo, hi = np.log(0.5 * chord / v0), np.log(4.0 * chord / v0)
    quartic = speed_quartic(bc, rule)
    best = float("nan")
    for _ in range(passes):
        logs = np.linspace(lo, hi, grid)
        j = cost_tf(quartic, np.exp(logs), rule, v0)
        if not np.all(np.isfinite(j)):
            return float("nan")
        i = int(np.argmin(j))
        best = float(np.exp(logs[i]))
        step = logs[1] - logs[0]
        lo, hi = logs[i] - step, logs[i] + step
    return best


@dataclass(frozen=True)
class TimeTransform:
    """Eqs. (18)-(19): ``u' = (1 - s) e^{-t/alpha} + s``, ``u(0) = 0``; alpha in s."""

    s: float
    alpha: float

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(u, u', u'', u''')`` at times ``t`` (s)."""
        return time_transform(np.asarray(self.s), self.alpha, t)


def time_transform(
    s: np.ndarray, alpha: float, t: np.ndarray, e: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (18)-(19) and their derivatives, broadcast over ``s`` and ``t``.

    ``e``, if given, is ``exp(-t / alpha)`` precomputed (the look-ahead window is fixed).
    """
    if e is None:
        e = np.exp(-t / alpha)
    one_s = 1.0 - s
    u = alpha * one_s * (1.0 - e) + s * t
    u1 = one_s * e + s
    u2 = -one_s * e / alpha
    u3 = one_s * e / (alpha * alpha)
    return u, u1, u2, u3


Derivatives = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""``(y1', y1'', y1^(3), y2', y2'', y2^(3))``, the arguments of the flatness maps."""


def scale_derivatives(
    d: tuple[np.ndarray, ...], u1: np.ndarray, u2: np.ndarray, u3: np.ndarray
) -> Derivatives:
    """Eq. (20): derivatives of ``y_j(u(t))`` from those of ``y_j`` at ``u`` and of ``u``."""
    a1, a2, a3, b1, b2, b3 = d
    u1sq = u1 * u1
    k2 = 3.0 * u1 * u2
    u1cu = u1sq * u1
    return (
        a1 * u1,
        a2 * u1sq + a1 * u2,
        a3 * u1cu + a2 * k2 + a1 * u3,
        b1 * u1,
        b2 * u1sq + b1 * u2,
        b3 * u1cu + b2 * k2 + b1 * u3,
    )


def scale_speeds(
    v: np.ndarray,
    w: np.ndarray,
    v_dot: np.ndarray,
    w_dot: np.ndarray,
    u1: np.ndarray,
    u2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (20) and (11) combined: the states of ``y(u(t))`` from those of ``y`` at ``u``.

    ``v^s = u' v``, ``w^s = u' w`` (the path's curvature is unchanged), ``v^s' = u'^2 v' +
    u'' v`` and ``w^s' = u'^2 w' + u'' w``. Identical to evaluating (11) on (20)'s scaled
    derivatives, with fewer operations (the third derivative of ``u`` cancels).
    """
    u1sq = u1 * u1
    return u1 * v, u1 * w, u1sq * v_dot + u2 * v, u1sq * w_dot + u2 * w
