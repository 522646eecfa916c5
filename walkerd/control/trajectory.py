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

import functools
import math
from dataclasses import dataclass
from typing import TypeGuard, TypeVar

import numpy as np

from walkerd.control import _replan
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
    """Boundary conditions (14) of one trajectory: ``rows`` (6, 2) the positions (m),
    velocities (m/s) and accelerations (m/s^2) of the flat outputs at the start, then the
    same at the end (:attr:`p0` .. :attr:`af`, each of shape (2,))."""

    rows: np.ndarray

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
        # (one flat sequence is cheaper for numpy to read than nested rows: the same array)
        flat = (x0, y0, d1, d2, dd1, dd2, xf, yf, e1, e2, ee1, ee2)
        return cls(np.array(flat).reshape(6, 2))

    @property
    def p0(self) -> np.ndarray:
        """Position at the start, m."""
        return self._row(0)

    @property
    def d0(self) -> np.ndarray:
        """Velocity at the start, m/s."""
        return self._row(1)

    @property
    def a0(self) -> np.ndarray:
        """Acceleration at the start, m/s^2."""
        return self._row(2)

    @property
    def pf(self) -> np.ndarray:
        """Position at the end, m."""
        return self._row(3)

    @property
    def df(self) -> np.ndarray:
        """Velocity at the end, m/s."""
        return self._row(4)

    @property
    def af(self) -> np.ndarray:
        """Acceleration at the end, m/s^2."""
        return self._row(5)

    def _row(self, i: int) -> np.ndarray:
        row: np.ndarray = self.rows[i]
        return row

    @property
    def chord(self) -> float:
        """Straight-line distance from the start to the end, m."""
        (x0, y0), (xf, yf) = self.rows[0].tolist(), self.rows[3].tolist()
        return math.hypot(xf - x0, yf - y0)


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
        """Eq. (15) through the boundary conditions ``bc`` in time ``tf`` (s), closed form:
        the quintic Hermite basis :data:`HERMITE` on ``tau = t / tf``, weighted by the
        conditions in ``tau`` units (velocities times ``tf``, accelerations times ``tf^2``),
        then in powers of ``t``; ``deriv`` by the power rule (compiled:
        :mod:`walkerd.control._replan`)."""
        coeffs, deriv = np.empty((2, 6)), np.empty((6, 5))
        _replan.fit(bc.rows, HERMITE, float(tf), coeffs, deriv)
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

    @functools.cached_property
    def gram(self) -> np.ndarray:
        """(5 q, 25): row ``m q + i`` maps the Gram matrix of the boundary vectors
        ``(p_f - p_0, d_0, d_f, a_0, a_f)`` (flattened) to the coefficient of ``t_f^m`` in
        ``|dP/dtau|^2`` at node ``i`` (:func:`speed_quartic`)."""
        basis = self.hd[[3, 1, 4, 2, 5]]  # (5, q), the Hermite derivative of each vector
        power = np.array([0, 1, 1, 2, 2])  # the power of t_f each vector's weight carries
        q = self.nodes.size
        blocks = np.zeros((5, q, 5, 5))
        for a in range(5):
            for c in range(5):
                blocks[power[a] + power[c], :, a, c] = basis[a] * basis[c]
        gram: np.ndarray = blocks.reshape(5 * q, 25)
        gram.setflags(write=False)
        return gram


def speed_quartic(bc: Boundary, rule: TfRule) -> np.ndarray:
    """Coefficients (5, q) of ``|dP/dtau|^2`` at each quadrature node as a quartic in t_f.

    ``dP/dtau = g0 + t_f g1 + t_f^2 g2`` at each node (the Hermite form of (15)), with
    ``g0 = H3'(tau) (p_f - p_0)`` (``H0' = -H3'``), ``g1 = H1' d_0 + H4' d_f`` and
    ``g2 = H2' a_0 + H5' a_f``: the squared norm is a quadratic form in the boundary vectors,
    so the coefficients are one product of :attr:`TfRule.gram` with their Gram matrix
    (compiled: :mod:`walkerd.control._replan`).
    """
    q = rule.nodes.size
    quartic = np.empty((5, q))
    _replan.speed_quartic(bc.rows, rule.gram, quartic, q)
    return quartic


def cost_tf(quartic: np.ndarray, tfs: np.ndarray, rule: TfRule, v0: float) -> np.ndarray:
    """Eq. (16) for each candidate duration in ``tfs`` (s), by Gauss-Legendre quadrature.

    ``J(t_f) = 1/t_f int_0^t_f (v - v(0))^2 dt = int_0^1 (|dP/dtau| / t_f - v(0))^2 dtau``,
    with ``quartic`` from :func:`speed_quartic` (compiled: :mod:`walkerd.control._replan`).
    """
    return _costs(quartic, tfs, rule, v0)[0]


def _costs(quartic: np.ndarray, tfs: np.ndarray, rule: TfRule, v0: float) -> tuple[np.ndarray, int]:
    """:func:`cost_tf` and the index of its least value (the first of equals), or -1 if a
    cost is not finite."""
    tfs = np.ascontiguousarray(tfs, dtype=float)
    j = np.empty(tfs.size)
    best = _replan.tf_costs(quartic, rule.weights, tfs, v0, j, rule.nodes.size, tfs.size)
    return j, best


def optimal_tf(
    bc: Boundary,
    v0: float,
    grid: int,
    rule: TfRule,
    passes: int = 3,
    hint: float | None = None,
) -> float:
    """Solve (16) for ``t_f`` (s): a log grid over ``[0.5, 4] x chord / v(0)``, refined
    ``passes`` times around the best candidate. Deterministic; ``nan`` when degenerate.

    ``hint`` (s), when given, warm-starts the search (a departure from the paper, which
    does not say how (16) is solved: docs/paper-notes.md item 15): one pass of ``grid``
    candidates over the last pass's bracket (:func:`warm_width`) centred on ``hint``, at the
    full search's resolution; if its best candidate is at the bracket's edge, or the bracket
    leaves the full search's range, the full search runs instead. For a hint within a few
    final grid steps of the optimum (the last replan's, rescaled, :func:`walkerd.control.
    algorithm1.fit_to_target`), both give ``t_f`` within two final grid steps
    (:func:`warm_tolerance`) where ``J`` has one minimum near the hint.
    """
    return solve_tf(bc, bc.chord, v0, grid, rule, passes, hint)


def solve_tf(
    bc: Boundary,
    chord: float,
    v0: float,
    grid: int,
    rule: TfRule,
    passes: int = 3,
    hint: float | None = None,
) -> float:
    """:func:`optimal_tf` given ``bc``'s :attr:`~Boundary.chord` (m), as a replan has it
    already (:func:`walkerd.control.algorithm1.fit_to_target`)."""
    if not (v0 > 0 and chord > 0 and math.isfinite(chord)):
        return float("nan")
    lo, hi = math.log(0.5 * chord / v0), math.log(4.0 * chord / v0)
    quartic = None
    if _warm_applies(hint, lo, hi, grid, passes):
        # The candidates are ``hint * warm_ratios`` (the products as floats: the same as
        # numpy's); their costs and the quartic in one compiled call.
        ratios = warm_ratios(grid, passes)
        q = rule.nodes.size
        quartic = np.empty((5, q))
        i = _replan.warm_tf(
            bc.rows, rule.gram, rule.weights, ratios, hint, v0, quartic, q, grid
        )  # (-1: a cost not finite)
        if 0 < i < grid - 1:
            return hint * float(ratios[i])
    with np.errstate(all="ignore"):  # (the full search: non-finite values give nan)
        return _full_search(
            speed_quartic(bc, rule) if quartic is None else quartic, lo, hi, v0, grid, rule, passes
        )


def _warm_applies(
    hint: float | None, lo: float, hi: float, grid: int, passes: int
) -> TypeGuard[float]:
    """Whether :func:`solve_tf`'s warm start from ``hint`` (s) applies: a finite positive
    hint, two passes or more, and its bracket (:func:`warm_ratios`) within the full search's
    range ``[exp(lo), exp(hi)]`` (s)."""
    if hint is None or not (passes >= 2 and hint > 0.0 and math.isfinite(hint)):
        return False
    first, last = _warm_ends(grid, passes)
    return math.exp(lo) <= hint * first and hint * last <= math.exp(hi)


def warm_fit(
    x: float,
    y: float,
    theta: float,
    v: float,
    w: float,
    target: tuple[float, float, float],
    chord: float,
    hint: float | None,
    grid: int,
    rule: TfRule,
    passes: int = 3,
) -> FlatTrajectory | None:
    """A replan's trajectory from the pose ``(x, y, theta)`` (m, rad) at speeds ``v`` (m/s),
    ``w`` (rad/s) to ``target`` (``chord`` m away) when :func:`solve_tf`'s warm start from
    ``hint`` (s) settles: ``FlatTrajectory.fit(bc, solve_tf(bc, chord, v, grid, rule,
    passes, hint))`` for ``bc = Boundary.from_states(x, y, theta, v, w, *target)``, the same
    numbers, the boundary, the quartic, the costs and the fit compiled in one call
    (:func:`walkerd.control._replan.warm_fit`). ``None`` when the warm start does not settle
    or does not apply (no hint, a non-finite heading): the full procedure decides."""
    xf, yf, thf = target
    if not (v > 0 and chord > 0 and math.isfinite(chord)):
        return None  # (solve_tf: nan)
    if not (math.isfinite(theta) and math.isfinite(thf)):
        return None  # (Boundary.from_states: nan)
    lo, hi = math.log(0.5 * chord / v), math.log(4.0 * chord / v)
    if not _warm_applies(hint, lo, hi, grid, passes):
        return None
    q = rule.nodes.size
    ratios = warm_ratios(grid, passes)
    coeffs, deriv = np.empty((2, 6)), np.empty((6, 5))
    c0, s0, cf, sf = math.cos(theta), math.sin(theta), math.cos(thf), math.sin(thf)
    scratch = np.empty(5 * q + 12)  # (the boundary and the quartic)
    k = _replan.warm_fit(
        x,
        y,
        v,
        w,
        xf,
        yf,
        c0,
        s0,
        cf,
        sf,
        hint,
        HERMITE,
        rule.gram,
        rule.weights,
        ratios,
        scratch,
        coeffs,
        deriv,
        q,
        grid,
    )  # (-1: a cost not finite)
    tf = hint * float(ratios[k])
    if not (0 < k < grid - 1 and math.isfinite(tf) and tf > 0):
        return None  # (a t_f that is not finite and positive: the full procedure says so)
    return FlatTrajectory(coeffs=coeffs, tf=tf, deriv=deriv)


def _full_search(
    quartic: np.ndarray, lo: float, hi: float, v0: float, grid: int, rule: TfRule, passes: int
) -> float:
    """:func:`optimal_tf`'s search without a hint: ``passes`` log grids from ``[lo, hi]``
    (``log t_f``), each around the last's best; ``nan`` when degenerate."""
    best_log = None
    for _ in range(passes):
        logs = _linspace(lo, hi, grid)
        i = _costs(quartic, np.exp(logs), rule, v0)[1]
        if i < 0:
            return float("nan")
        best_log = logs[i]
        at, step = float(best_log), float(logs[1]) - float(logs[0])
        lo, hi = at - step, at + step
    return float("nan") if best_log is None else float(np.exp(best_log))


@functools.cache
def warm_width(grid: int, passes: int) -> float:
    """Width (in ``log t_f``) of the full search's last bracket: ``log 8`` narrowed
    ``passes - 1`` times to two grid steps (cached: a function of the configuration)."""
    width = math.log(8.0)
    for _ in range(passes - 1):
        width = 2.0 * width / (grid - 1)
    return width


@functools.cache
def warm_ratios(grid: int, passes: int) -> np.ndarray:
    """The warm start's candidates over its hint: ``exp`` of ``grid`` log steps evenly over
    :func:`warm_width` centred on 0 (cached, read only: a function of the configuration)."""
    half = 0.5 * warm_width(grid, passes)
    ratios: np.ndarray = np.exp(_linspace(-half, half, grid))
    ratios.setflags(write=False)
    return ratios


@functools.cache
def _warm_ends(grid: int, passes: int) -> tuple[float, float]:
    """The first and last of :func:`warm_ratios`, as floats (cached)."""
    ratios = warm_ratios(grid, passes)
    return float(ratios[0]), float(ratios[-1])


def warm_tolerance(grid: int, passes: int) -> float:
    """How far (in ``log t_f``) a warm-started ``t_f`` may lie from the full search's: two
    steps of the last pass (each lies within one of the minimum of ``J`` on its grid)."""
    return 2.0 * warm_width(grid, passes) / (grid - 1)


def _linspace(lo: float, hi: float, n: int) -> np.ndarray:
    """``np.linspace(lo, hi, n)`` (n >= 2) by its own arithmetic (``k * step + lo``, the
    last ``hi``): the same numbers without its generic overhead."""
    step = (hi - lo) / (n - 1)
    if step == 0.0:  # (numpy's own special case)
        return np.linspace(lo, hi, n)
    y = np.arange(n, dtype=float)
    y *= step
    y += lo
    y[-1] = hi
    return y


@dataclass(frozen=True)
class TimeTransform:
    """Eqs. (18)-(19): ``u' = (1 - s) e^{-t/alpha} + s``, ``u(0) = 0``; alpha in s."""

    s: float
    alpha: float

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(u, u', u'', u''')`` at times ``t`` (s)."""
        return time_transform(np.asarray(self.s), self.alpha, t)


_Times = TypeVar("_Times", float, np.ndarray)


def time_transform(
    s: _Times, alpha: float, t: _Times, e: _Times | None = None
) -> tuple[_Times, _Times, _Times, _Times]:
    """Eqs. (18)-(19) and their derivatives, broadcast over ``s`` and ``t`` (arrays), or of
    one ``s`` at one ``t`` (floats, with ``e``).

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
