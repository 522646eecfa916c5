"""Algorithm 1 of the paper: brake gains for guidance, by time-scaling a flat trajectory.

:class:`Planner` holds everything that is fixed by the configuration (built once); the hot
path is :func:`algorithm1`, which fits the constant-speed trajectory to the target (14)-(16),
evaluates the scaling candidates ``s = rho^n`` of (17)-(20) in one array pass, and picks
the same ``n`` as the paper's loops would (with ``|w|``, docs/paper-notes.md item 5). Algorithm 1's
tests on ``p``, ``v`` and ``|w|`` are taken over a look-ahead window of ``window_s`` seconds
(docs/paper-notes.md: "window of Algorithm 1's tests"): ``p`` its minimum, ``v`` and ``|w|`` their
maxima over the samples of the window that lie within the plan.

Deviation from the paper, on purpose: the slow-down loop also stops at ``n_max`` when
``v > v_bar`` or ``|w| > w_bar`` persists (the paper's loop would not terminate when the
current speed itself is above ``v_bar``, since ``u'(0) = 1`` for every ``s``). And a replan
given the last plan to the same target is warm-started from it (docs/paper-notes.md item
15): the ``t_f`` search around its ``t_f`` (:func:`fit_to_target`), the scaling loop at its
``n`` (:func:`warm_accept`; on the replan's path its float transcription, :func:`_warm_exit`),
each falling back to the full procedure when the warm one does
not settle.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from walkerd.control import _replan
from walkerd.control.flatness import (
    FlatEval,
    evaluate,
)
from walkerd.control.model import State, WalkerParams
from walkerd.control.observer import ObserverParams
from walkerd.control.trajectory import (
    Boundary,
    FlatTrajectory,
    TfRule,
    TimeTransform,
    scale_derivatives,
    solve_tf,
    time_transform,
    warm_fit,
)

Pose = tuple[float, float, float]


class Reason(enum.Enum):
    """Why the gains are what they are."""

    GUIDING = "guiding"  # Algorithm 1's gains
    HOLDING = "holding"  # sampling the last plan (between replans, near goal)
    LOW_FORCE = "low_force"  # F < F_min: Kc
    LOW_SPEED = "low_speed"  # v < v_min: Kc
    WHEEL_SPEED = "wheel_speed"  # a wheel speed <= 0: A of (10) singular, Kc
    NON_FINITE_INPUT = "non_finite_input"  # NaN or inf in the state or force: Kc
    DEGENERATE_PATH = "degenerate_path"  # target on top of or behind the walker: Kc
    INFEASIBLE = "infeasible"  # no candidate with K >= 0 now: Kc
    NUMERIC = "numeric"  # non-finite gains from the plan: Kc
    NO_GOAL = "no_goal"  # nothing to guide to: Kc
    GOAL_REACHED = "goal_reached"  # stop: Kc


class Direction(enum.Enum):
    """Which branch of Algorithm 1 ran."""

    KEEP = "keep"
    DECREASE = "decrease"
    INCREASE = "increase"


@dataclass(frozen=True)
class Planner:
    """The configuration compiled for the hot path (built once, then read only; from a config
    by :func:`walkerd.daemon.env.planner_for`)."""

    params: WalkerParams
    v_bar: float
    w_bar: float
    F_min: float
    v_min: float
    Kc: tuple[float, float]
    K_max: float
    p_min: float
    p_max: float
    beta: float
    n_max: int
    alpha: float
    tf_grid: int
    window: np.ndarray  # look-ahead sample times, s
    window_e: np.ndarray  # exp(-window / alpha), for (18)-(19)
    rule: TfRule  # quadrature of (16)
    s_decrease: np.ndarray  # rho_d ** n, n = 1..n_max
    s_increase: np.ndarray  # rho_i ** n, n = 1..n_max
    v_min_kc_ratio: float = 0.0  # :func:`start_speed`; 0: v_min alone (the paper)
    force_tau: float = 0.0  # low-pass of the measured force, s (0: off; walkerd.control.shaping)
    K_rate: float | None = None  # largest change of a guiding gain, N m s/rad per s (None: off)
    observer: ObserverParams | None = None  # the disturbance observer (None: off)
    yaw_hold: bool = False  # brake for the heading when there is no plan (walkerd.control.yaw_hold)

    def start_speed(self, F: float, M: float = 0.0) -> float:
        """The speed (m/s) below which the gains are Kc at push ``F`` (N): ``v_min``, or
        ``v_min_kc_ratio`` times the speed at which Kc alone balances ``F`` on a straight
        line (``F r^2 / (Kc_r + Kc_l)``, from eq. (9)) if that is lower, so that a push too
        weak to reach ``v_min`` against Kc is still guided (issue 10 item 7). A yaw moment
        ``M`` (N m) takes ``|M| / b`` of the push to hold the heading (the yaw hold's braking,
        :mod:`walkerd.control.yaw_hold`): the balance is of what is left."""
        if self.v_min_kc_ratio <= 0.0:
            return self.v_min
        left = max(F - abs(M) / self.params.b, 0.0)
        balance = left * self.params.r**2 / (self.Kc[0] + self.Kc[1])
        return min(self.v_min, self.v_min_kc_ratio * balance)

    # The candidates' time transforms over the window depend on the configuration only: they
    # are computed once, on first use (``cached_property`` writes the instance's ``__dict__``,
    # which a frozen dataclass allows), and read only after.

    @cached_property
    def unscaled_grid(self) -> CandidateGrid:
        """The unscaled trajectory's (``s = 1``: ``u(t) = t``, ``u' = 1``, ``u'' = -0``) time
        transform over the window."""
        return CandidateGrid.build(np.ones(1), self)

    @cached_property
    def loop_index(self) -> np.ndarray:
        """Algorithm 1's loop counter ``n = 1..n_max`` of the candidates."""
        n = np.arange(1, self.n_max + 1)
        n.setflags(write=False)
        return n

    @cached_property
    def window_end(self) -> float:
        """The window's last sample time, s."""
        return float(self.window[-1])

    @cached_property
    def decrease_grid(self) -> CandidateGrid:
        """The slow-down candidates' time transforms over the window."""
        return CandidateGrid.build(self.s_decrease, self)

    @cached_property
    def increase_grid(self) -> CandidateGrid:
        """The speed-up candidates' time transforms over the window."""
        return CandidateGrid.build(self.s_increase, self)

    @cached_property
    def decrease_chunks(self) -> tuple[CandidateGrid, ...]:
        """:attr:`decrease_grid` in the chunks of :data:`CHUNKS` (Algorithm 1's loop exits
        early as a rule: the later candidates are evaluated only when it has not)."""
        return tuple(CandidateGrid.build(c, self) for c in _chunks(self.s_decrease))

    @cached_property
    def increase_chunks(self) -> tuple[CandidateGrid, ...]:
        """:attr:`increase_grid` in the chunks of :data:`CHUNKS`."""
        return tuple(CandidateGrid.build(c, self) for c in _chunks(self.s_increase))

    @cached_property
    def _pairs(self) -> dict[tuple[Direction, int], CandidateGrid]:
        return {}

    def warm_grid(self, direction: Direction, n: int) -> CandidateGrid:
        """The unscaled trajectory (``s = 1``: ``u(t) = t``, ``u' = 1``, ``u'' = -0``
        exactly, as :func:`unscaled_stats` has them) and the candidates of
        :func:`warm_window` around ``n`` of a branch (1 <= n <= n_max), for the warm start
        (:func:`warm_grid_stats`); built on first use (a few per walk: its cache is filled
        in order of use, the same grids whatever the order)."""
        grid = self._pairs.get((direction, n))
        if grid is None:
            s = self.s_decrease if direction is Direction.DECREASE else self.s_increase
            first, last = warm_window(n, self.n_max)
            grid = CandidateGrid.build(np.concatenate(([1.0], s[first - 1 : last])), self)
            self._pairs[(direction, n)] = grid
        return grid


WARM_BELOW = 3
"""How many candidates below the last plan's ``n`` the warm start evaluates (and one above):
between replans a centimetre apart Algorithm 1's ``n`` moves by one or two, by a few where the
walk starts (:func:`warm_accept`)."""


def warm_window(n: int, n_max: int) -> tuple[int, int]:
    """The warm start's candidates around the last plan's ``n``: ``first..last`` (loop
    counters, inclusive), ``n - WARM_BELOW`` to ``n + 1`` within ``1..n_max``."""
    return max(n - WARM_BELOW, 1), min(n + 1, n_max)


CHUNKS = (4, 12)
"""The sizes of the first chunks of candidates ``n = 1..`` evaluated at a time (the rest is
the last chunk): in a walk Algorithm 1's loop exits within the first four candidates most
of the time, within sixteen nearly always."""


def _chunks(s: np.ndarray) -> list[np.ndarray]:
    """``s`` cut into chunks of :data:`CHUNKS` sizes, the rest last (none empty)."""
    cuts = np.cumsum(CHUNKS)
    return [c for c in np.split(s, cuts[cuts < s.size]) if c.size]


@dataclass(frozen=True)
class CandidateGrid:
    """Eqs. (18)-(19) for candidates ``s`` (N,) over the window (N, samples): ``u``, ``u'``,
    ``u''`` and ``u``'s largest value (s): fixed by the configuration, so computed once per
    planner (:class:`Planner`). C-contiguous and read only (the compiled statistics,
    :func:`_stats`, read them in place)."""

    shape: tuple[int, int]
    u: np.ndarray
    u1: np.ndarray
    u2: np.ndarray
    u_max: float

    @classmethod
    def build(cls, s: np.ndarray, pl: Planner) -> CandidateGrid:
        with np.errstate(all="ignore"):  # (a non-finite number is caught by Algorithm 1)
            u, u1, u2, _ = time_transform(s[:, None], pl.alpha, pl.window, pl.window_e)
        u, u1, u2 = (np.ascontiguousarray(a, dtype=float) for a in (u, u1, u2))
        for a in (u, u1, u2):
            a.setflags(write=False)
        return cls(u.shape, u, u1, u2, float(u[:, -1].max()))


class CandidateStats(NamedTuple):
    """Algorithm 1's test quantities per candidate ``s`` (arrays of shape (N,)).

    ``p``: minimum passive index over the window; ``v``, ``w``: maximum speed (m/s) and
    ``|w|`` (rad/s) over the window; ``K_r``, ``K_l``, ``p_now``: gains (N m s/rad) and
    passive index at ``t = 0``.
    """

    p: np.ndarray
    v: np.ndarray
    w: np.ndarray
    K_r: np.ndarray
    K_l: np.ndarray
    p_now: np.ndarray


def candidate_stats(
    traj: FlatTrajectory, s: np.ndarray, F: float, pl: Planner, M: float = 0.0
) -> CandidateStats:
    """Evaluate all candidates ``s`` (shape (N,)) over the window in one pass.

    Eqs. (17)-(20) on the grid ``s[:, None] x window[None, :]``, with (11), (9) and (21);
    samples past the plan's end (``u(t) > t_f``) are left out of the tests. ``F`` (N) and
    ``M`` (N m) are the push and the yaw moment besides the brakes' held over the plan.
    """
    u, u1, u2, _ = time_transform(s[:, None], pl.alpha, pl.window, pl.window_e)
    return _stats(u, u1, u2, float(u[:, -1].max()), traj, F, pl, M)


def grid_stats(
    traj: FlatTrajectory, grid: CandidateGrid, F: float, pl: Planner, M: float = 0.0
) -> CandidateStats:
    """:func:`candidate_stats` of the candidates of ``grid`` (``pl.decrease_grid`` or
    ``pl.increase_grid``): the same numbers, their time transforms computed once."""
    return _stats(grid.u, grid.u1, grid.u2, grid.u_max, traj, F, pl, M)


def unscaled_stats(traj: FlatTrajectory, F: float, pl: Planner, M: float = 0.0) -> CandidateStats:
    """:func:`candidate_stats` of the unscaled trajectory alone (``s = 1``: ``u(t) = t``,
    ``u' = 1``, ``u'' = -0``), on its grid computed once (:attr:`Planner.unscaled_grid`)."""
    return grid_stats(traj, pl.unscaled_grid, F, pl, M)


def scaled_choice(
    traj: FlatTrajectory,
    chunks: tuple[CandidateGrid, ...],
    exits: Callable[[CandidateStats, np.ndarray, Planner], np.ndarray],
    F: float,
    pl: Planner,
    M: float = 0.0,
) -> tuple[CandidateStats, int, int]:
    """Algorithm 1's scaling loop over the candidates ``n = 1..n_max`` of a branch, evaluated
    chunk by chunk (``pl.decrease_chunks`` or ``pl.increase_chunks``, :func:`grid_stats`) up
    to the first chunk in which the loop exits (``exits``: :func:`decrease_exits` or
    :func:`increase_exits`): that chunk's statistics, the index of the exit in it and its
    ``n``; without an exit, ``n_max`` (the last candidate). Each candidate's numbers are its
    own, the same as the whole grid's: the loop takes the first exit, so the later ones are
    never looked at."""
    first = 1
    for grid in chunks:
        st = grid_stats(traj, grid, F, pl, M)
        size = st.p.size
        idx = np.flatnonzero(exits(st, pl.loop_index[first - 1 : first - 1 + size], pl))
        if idx.size:
            return st, int(idx[0]), first + int(idx[0])
        first += size
    return st, size - 1, first - 1


def decrease_continues(p: Any, v: Any, w: Any, n: Any, pl: Planner) -> Any:
    """Algorithm 1's slow-down loop continues past candidate ``n`` (with its ``p``, ``v``,
    ``|w|``): floats or arrays alike (``&``/``|`` of bools, elementwise on arrays)."""
    return ((p < pl.p_min) & (n < pl.n_max)) | (v > pl.v_bar) | (w > pl.w_bar)


def increase_continues(p: Any, v: Any, w: Any, n: Any, pl: Planner) -> Any:
    """Algorithm 1's speed-up loop continues past candidate ``n``: as
    :func:`decrease_continues`."""
    return (p > pl.p_max) & (v < pl.beta * pl.v_bar) & (w < pl.beta * pl.w_bar) & (n < pl.n_max)


def decrease_exits(s: CandidateStats, n: np.ndarray, pl: Planner) -> np.ndarray:
    """Where the slow-down loop stops, per candidate ``n`` (its continue test false)."""
    out: np.ndarray = ~decrease_continues(s.p, s.v, s.w, n, pl)
    return out


def increase_exits(s: CandidateStats, n: np.ndarray, pl: Planner) -> np.ndarray:
    """Where the speed-up loop stops, per candidate ``n`` (its continue test false)."""
    out: np.ndarray = ~increase_continues(s.p, s.v, s.w, n, pl)
    return out


def warm_grid_stats(
    traj: FlatTrajectory,
    previous: Plan | None,
    target: Pose,
    F: float,
    pl: Planner,
    M: float = 0.0,
) -> CandidateStats | None:
    """The statistics of :meth:`Planner.warm_grid` for the ``previous`` plan's branch and
    ``n`` (row 0 the unscaled trajectory, then the candidates of :func:`warm_window`) in one
    array pass, when that plan went to the same ``target`` with a scaling; else ``None``."""
    grid = _warm_grid(previous, target, pl)
    return None if grid is None else grid_stats(traj, grid, F, pl, M)


def _warm_grid(previous: Plan | None, target: Pose, pl: Planner) -> CandidateGrid | None:
    """:func:`warm_grid_stats`'s grid (:meth:`Planner.warm_grid`), or ``None``."""
    if previous is None or previous.direction is Direction.KEEP or previous.target != target:
        return None
    if not 1 <= previous.n <= pl.n_max:
        return None
    return pl.warm_grid(previous.direction, previous.n)


def warm_accept(
    stw: CandidateStats, previous: Plan, pl: Planner
) -> tuple[CandidateStats, int, int] | None:
    """Algorithm 1's scaling loop warm-started from the ``previous`` plan's ``n`` (a
    departure from the paper's loop, which starts at ``n = 1``: docs/paper-notes.md item 15),
    on :func:`warm_grid_stats`'s ``stw`` of the same branch (row 0 the unscaled trajectory,
    then the candidates of :func:`warm_window`).

    The loop's first exit within the window (the same tests, :func:`decrease_continues`,
    :func:`increase_continues`, on each candidate's floats: a window is five candidates) is
    taken when the loop continues at the candidate before it in the window, or when it is
    candidate 1: ``stw``, the exit's row in it and its ``n``. That is the paper's ``n`` when
    the continue test holds for the candidates below the window too, as it does where the
    test quantities are monotone in ``s`` (a slower plan brakes less hard and turns slower, a
    faster one the reverse). ``None``: the full loop decides (the exit may lie below the
    window, or beyond it)."""
    exit_ = _warm_exit(stw.p.tolist(), stw.v.tolist(), stw.w.tolist(), previous, pl)
    return None if exit_ is None else (stw, *exit_)


def _warm_exit(
    p: list[float], v: list[float], w: list[float], previous: Plan, pl: Planner
) -> tuple[int, int] | None:
    """:func:`warm_accept` on the window's ``p``, ``v``, ``|w|`` (floats, row 0 the
    unscaled trajectory): the exit's row and its ``n``, or ``None``."""
    first, last = warm_window(previous.n, pl.n_max)
    go = decrease_continues if previous.direction is Direction.DECREASE else increase_continues
    for row in range(1, last - first + 2):
        n = first + row - 1
        if not go(p[row], v[row], w[row], n, pl):
            return None if row == 1 and first > 1 else (row, n)
    return None


def warm_scaled(
    traj: FlatTrajectory,
    previous: Plan | None,
    target: Pose,
    direction: Direction,
    F: float,
    pl: Planner,
    M: float = 0.0,
) -> tuple[CandidateStats, int, int] | None:
    """:func:`warm_accept` of the ``previous`` plan when it took the branch ``direction``
    to the same ``target``: the window's statistics, the exit's index and ``n``; ``None``:
    the full loop decides."""
    if previous is None or previous.direction is not direction:
        return None
    stw = warm_grid_stats(traj, previous, target, F, pl, M)
    return None if stw is None else warm_accept(stw, previous, pl)


def _stats(
    u: np.ndarray,
    u1: np.ndarray,
    u2: np.ndarray,
    u_max: float,
    traj: FlatTrajectory,
    F: float,
    pl: Planner,
    M: float,
) -> CandidateStats:
    """The test quantities of candidates at the transformed times ``u`` (N, samples; ``u_max``
    its largest value, s: a sample with ``u > t_f`` is outside the plan, left out) with the
    transform's ``u'``, ``u''``: per sample the unscaled trajectory's derivatives at ``u``
    (:meth:`FlatTrajectory.derivatives`), eqs. (11) (:func:`~walkerd.control.flatness.
    speeds`), (20) (:func:`~walkerd.control.trajectory.scale_speeds`), (9) (:func:`~walkerd.
    control.flatness.contact_forces`) and (21); the gains (12)-(13) at ``t = 0``. Compiled
    (:mod:`walkerd.control._replan`: on these small arrays each numpy call costs more than
    its arithmetic); tests/control/test_replan_kernel.py holds it to the composition of
    those functions. ``fmin``/``fmax`` over the window skip a
    NaN sample (a sample exactly at ``v = 0``), as the paper's scalar loop does."""
    return CandidateStats(*_kernel(u, u1, u2, u_max, traj, F, pl, M))


def _kernel(
    u: np.ndarray,
    u1: np.ndarray,
    u2: np.ndarray,
    u_max: float,
    traj: FlatTrajectory,
    F: float,
    pl: Planner,
    M: float,
) -> np.ndarray:
    """:func:`_stats` as one array (6, N): its fields' rows, in their order."""
    n, samples = u.shape
    out = np.empty((6, n))
    prm = pl.params
    _replan.candidate_stats(
        traj.deriv,
        u,
        u1,
        u2,
        out,
        n,
        samples,
        u_max > traj.tf,  # u is increasing in t: only then is a sample outside
        traj.tf,
        F,
        M,
        prm.m,
        prm.I,
        prm.b,
        prm.r,
    )
    return out


def decrease_needed(p: float, v: float, w: float, pl: Planner) -> bool:
    """Algorithm 1's slow-down test (with ``|w|``): its loop's continue test before the
    first candidate."""
    return bool(decrease_continues(p, v, w, 0, pl))


def increase_wanted(p: float, v: float, w: float, pl: Planner) -> bool:
    """Algorithm 1's speed-up test (with ``|w|``): its loop's continue test before the
    first candidate."""
    return bool(increase_continues(p, v, w, 0, pl))


@dataclass(frozen=True)
class Plan:
    """A scaled flat-output plan: what the gains came from, and how to sample it later.

    ``trajectory`` is the constant-speed fit (15)-(16), ``transform`` the chosen scaling
    (18)-(19), ``F`` the force (N) held over the plan, ``n`` and ``direction`` Algorithm 1's
    loop result, ``p``/``v``/``w`` its test values over the window, ``M`` the yaw moment
    besides the brakes' (N m) held over the plan; ``target`` the pose it was fitted to and
    ``tf_unit`` its ``t_f`` in units of ``chord / v(0)`` (what the next replan to the same
    target warm-starts from, :func:`fit_to_target`; ``nan``: none).
    """

    trajectory: FlatTrajectory
    transform: TimeTransform
    F: float
    n: int
    direction: Direction
    p: float
    v: float
    w: float
    M: float = 0.0
    target: Pose | None = None
    tf_unit: float = math.nan

    def sample(self, t: float, params: WalkerParams) -> FlatEval:
        """States, gains and passive index of the plan ``t`` seconds after it was made."""
        u, u1, u2, u3 = self.transform.evaluate(np.asarray(t, dtype=float))
        u = np.minimum(u, self.trajectory.tf)
        d = scale_derivatives(self.trajectory.derivatives(u), u1, u2, u3)
        return evaluate(*d, self.F, params, self.M)

    def gains_at(self, t: float, pl: Planner) -> tuple[float, float, float]:
        """The gains ``K_r``, ``K_l`` (N m s/rad) and passive index of the plan ``t`` seconds
        after it was made: :meth:`sample`'s, by the candidates' statistics (:func:`_stats`)
        on one sample, the hot path of holding a plan between replans."""
        tt = self.transform
        x = -t / tt.alpha  # (math.exp raises past ~709 where np.exp gives inf: as sample's)
        e = math.exp(x) if x < 709.0 else math.inf
        u, u1, u2, _ = time_transform(tt.s, tt.alpha, t, e)  # (floats)
        traj = self.trajectory
        u = min(u, traj.tf)
        st = _stats(
            np.array(((u,),)), np.array(((u1,),)), np.array(((u2,),)), u, traj, self.F, pl, self.M
        )
        return float(st.K_r[0]), float(st.K_l[0]), float(st.p_now[0])


@dataclass(frozen=True)
class Decision:
    """Gains to apply now (N m s/rad), why, and the plan they came from (``None`` for Kc)."""

    K_r: float
    K_l: float
    reason: Reason
    plan: Plan | None = None
    p: float = math.nan  # passive index now (21), nan when no plan


def constant(pl: Planner, reason: Reason) -> Decision:
    """The constant damping gains ``Kc`` with ``reason``."""
    return Decision(pl.Kc[0], pl.Kc[1], reason)


def fit_to_target(
    state: State, target: Pose, pl: Planner, previous: Plan | None = None
) -> FlatTrajectory | None:
    """The constant-speed trajectory (14)-(16) from ``state`` to ``target``, or ``None``.

    With a ``previous`` plan to the same ``target``, the ``t_f`` search (16) is warm-started
    from its ``t_f`` rescaled to the new chord and speed (``tf_unit x chord / v(0)``: the
    full search's grid is in these units, so between replans a few centimetres apart the
    optimum moves by a grid step or less): :func:`~walkerd.control.trajectory.optimal_tf`,
    docs/paper-notes.md item 15. When that warm start settles, the boundary, the search and
    the fit are one compiled call (:func:`~walkerd.control.trajectory.warm_fit`, the same
    numbers).
    """
    x, y, th, v, w = state
    dx, dy = target[0] - x, target[1] - y
    # The target must lie ahead: the quintic would otherwise loop back.
    chord = math.hypot(dx, dy)
    if chord < 1e-3 or dx * math.cos(th) + dy * math.sin(th) <= 0.0:
        return None
    hint = None
    if previous is not None and previous.target == target and v > 0.0:
        hint = previous.tf_unit * chord / v
    warm = warm_fit(x, y, th, v, w, target, chord, hint, pl.tf_grid, pl.rule)  # (compiled)
    if warm is not None:  # (its t_f is finite and positive)
        return warm
    bc = Boundary.from_states(x, y, th, v, w, *target)
    tf = solve_tf(bc, chord, v, pl.tf_grid, pl.rule, hint=hint)  # (bc.chord is chord)
    if not (math.isfinite(tf) and tf > 0):
        return None
    return FlatTrajectory.fit(bc, tf)


def algorithm1(
    state: State,
    F: float,
    target: Pose,
    pl: Planner,
    offset: float = 0.0,
    M: float = 0.0,
    previous: Plan | None = None,
) -> Decision:
    """Algorithm 1: gains for the next period from the state, the measured force and target.

    ``offset`` (N) and ``M`` (N m) are the force along the heading and the yaw moment besides
    the push and the brakes (a slope, an off-centre push, a brake off its calibration: the
    disturbance observer's estimate, :mod:`walkerd.control.observer`), taken into eq. (13)
    as ``F + offset`` and ``M``; 0 in the paper. The push ``F`` itself must reach ``F_min``,
    and so must ``F + offset`` (the force the brakes plan against). ``previous``, the last
    replan's plan, warm-starts the search (:func:`fit_to_target`); ``None``: the full search.

    Never raises on numeric input and never returns a negative or non-finite gain: every
    singular case gives ``Kc`` with its :class:`Reason`.
    """
    if not (
        all(map(math.isfinite, state))
        and math.isfinite(F)
        and math.isfinite(offset)
        and math.isfinite(M)
        and all(map(math.isfinite, target))
    ):
        return constant(pl, Reason.NON_FINITE_INPUT)
    if pl.F_min > F:
        return constant(pl, Reason.LOW_FORCE)
    F = F + offset
    if pl.F_min > F:
        return constant(pl, Reason.LOW_FORCE)
    if state.v < pl.start_speed(F, M):
        return constant(pl, Reason.LOW_SPEED)
    b = pl.params.b
    if state.v - b * abs(state.w) <= 0.0:
        return constant(pl, Reason.WHEEL_SPEED)
    # Non-finite intermediate values are caught below (Decision's gate, ``checked``). The
    # warm path's numbers are compiled or floats; numpy's arithmetic, in the full t_f search
    # (:func:`~walkerd.control.trajectory.solve_tf`), the grids' first build and the
    # scaling loop's chunks, runs under ``np.errstate(all="ignore")``.
    traj = fit_to_target(state, target, pl, previous)
    if traj is None:
        return constant(pl, Reason.DEGENERATE_PATH)
    # Warm start: the unscaled trajectory and the last plan's candidates in one pass
    # (warm_grid_stats, unscaled_stats), read as floats: rows p, v, w, K_r, K_l, p_now.
    warm_grid = _warm_grid(previous, target, pl)
    g = pl.unscaled_grid if warm_grid is None else warm_grid  # (its row 0: s = 1)
    rows = _kernel(g.u, g.u1, g.u2, g.u_max, traj, F, pl, M).tolist()
    fitted = (state, target)
    p0, v0, w0 = rows[0][0], rows[1][0], rows[2][0]
    if decrease_needed(p0, v0, w0, pl):
        direction, exits = Direction.DECREASE, decrease_exits
    elif increase_wanted(p0, v0, w0, pl):
        direction, exits = Direction.INCREASE, increase_exits
    else:
        return _decide(_row(rows, 0), traj, 1.0, Direction.KEEP, 0, F, M, pl, fitted)
    warm = None
    if warm_grid is not None and previous is not None and previous.direction is direction:
        warm = _warm_exit(rows[0], rows[1], rows[2], previous, pl)  # (warm_accept)
    if warm is not None:
        i, n = warm
        values = _row(rows, i)
    else:
        chunks = pl.decrease_chunks if direction is Direction.DECREASE else pl.increase_chunks
        with np.errstate(all="ignore"):
            st, i, n = scaled_choice(traj, chunks, exits, F, pl, M)
        values = _row([a.tolist() for a in st], i)
    s_n = pl.s_decrease if direction is Direction.DECREASE else pl.s_increase
    return _decide(values, traj, float(s_n[n - 1]), direction, n, F, M, pl, fitted)


_Row = tuple[float, float, float, float, float, float]
"""One candidate's :class:`CandidateStats`, as floats: ``p, v, w, K_r, K_l, p_now``."""


def _row(rows: list[list[float]], i: int) -> _Row:
    """Candidate ``i``'s statistics from their rows (floats)."""
    p, v, w, K_r, K_l, p_now = rows
    return p[i], v[i], w[i], K_r[i], K_l[i], p_now[i]


def _decide(
    values: _Row,
    traj: FlatTrajectory,
    s: float,
    direction: Direction,
    n: int,
    F: float,
    M: float,
    pl: Planner,
    fitted: tuple[State, Pose],
) -> Decision:
    state, target = fitted
    chord = math.hypot(target[0] - state.x, target[1] - state.y)
    p, v, w, K_r, K_l, p_now = values
    tf_unit = traj.tf * state.v / chord
    plan = Plan(traj, TimeTransform(s, pl.alpha), F, n, direction, p, v, w, M, target, tf_unit)
    return checked(K_r, K_l, p_now, plan, pl, Reason.GUIDING)


def checked(
    K_r: float, K_l: float, p_now: float, plan: Plan, pl: Planner, reason: Reason
) -> Decision:
    """The safety gate on planned gains: ``Kc`` when non-finite or negative (infeasible),
    clipped to ``K_max`` above; ``p_now`` is the passive index (21) they give now."""
    if not (math.isfinite(K_r) and math.isfinite(K_l)):
        return Decision(pl.Kc[0], pl.Kc[1], Reason.NUMERIC, plan)
    if K_r < 0.0 or K_l < 0.0:
        return Decision(pl.Kc[0], pl.Kc[1], Reason.INFEASIBLE, plan)
    return Decision(min(K_r, pl.K_max), min(K_l, pl.K_max), reason, plan, p_now)
