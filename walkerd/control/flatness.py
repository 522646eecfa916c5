"""Differential flatness of the braked walker, eqs. (11)-(13) and the passive index (21).

The flat outputs are ``(y1, y2) = (x, y)``. From their first three time derivatives the maps
below give the states, the accelerations and the gains. All functions are elementwise over
numpy arrays of any (matching) shape, so a whole set of candidate trajectories is evaluated
in one pass.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np

from walkerd.control.model import WalkerParams


class FlatEval(NamedTuple):
    """States, accelerations, contact forces, gains and passive index along a trajectory.

    Units: v m/s, w rad/s, v_dot m/s^2, w_dot rad/s^2, T_r/T_l N (braking force at each
    wheel's contact, positive against forward motion), K_r/K_l N m s/rad, p dimensionless.
    """

    theta: np.ndarray
    v: np.ndarray
    w: np.ndarray
    v_dot: np.ndarray
    w_dot: np.ndarray
    T_r: np.ndarray
    T_l: np.ndarray
    K_r: np.ndarray
    K_l: np.ndarray
    p: np.ndarray


def speeds(
    d1: np.ndarray,
    dd1: np.ndarray,
    ddd1: np.ndarray,
    d2: np.ndarray,
    dd2: np.ndarray,
    ddd2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (11) with docs/paper-notes.md item 2, without the heading: ``(v, w, v_dot, w_dot)``.

    ``d1, dd1, ddd1`` are the first, second and third derivatives of y1 = x (m/s, m/s^2,
    m/s^3), likewise ``d2..`` for y2 = y. ``sin(theta) = y2' / v`` and ``cos(theta) = y1' / v``
    replace the trigonometry of (11). Singular where ``v = 0`` (no heading).
    """
    v2 = d1 * d1 + d2 * d2
    v = np.sqrt(v2)
    w = (d1 * dd2 - d2 * dd1) / v2
    v_dot = (d1 * dd1 + d2 * dd2) / v
    w_dot = (d1 * ddd2 - d2 * ddd1) / v2 - 2.0 * v_dot * w / v
    return v, w, v_dot, w_dot


def flat_to_state(
    d1: np.ndarray,
    dd1: np.ndarray,
    ddd1: np.ndarray,
    d2: np.ndarray,
    dd2: np.ndarray,
    ddd2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (11): ``(theta, v, w, v_dot, w_dot)`` from the flat outputs' derivatives."""
    return (np.arctan2(d2, d1), *speeds(d1, dd1, ddd1, d2, dd2, ddd2))


def contact_forces(
    v_dot: np.ndarray,
    w_dot: np.ndarray,
    F: float | np.ndarray,
    p: WalkerParams,
    M: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (9) solved for the braking forces: ``T_r, T_l`` (N) that give ``v_dot, w_dot``.

    ``m v' = F - T_r - T_l`` and ``I w' = b (T_l - T_r) + M`` (docs/paper-notes.md item 3),
    with ``M`` (N m) a yaw moment besides the brakes' (the disturbance observer's estimate,
    :mod:`walkerd.control.observer`; 0 in the paper).
    """
    common = F - p.m * v_dot
    diff = (p.I * w_dot - M) / p.b if M else p.I * w_dot / p.b
    return 0.5 * (common - diff), 0.5 * (common + diff)


def gains(
    v: np.ndarray, w: np.ndarray, T_r: np.ndarray, T_l: np.ndarray, p: WalkerParams
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (12)-(13): ``K = A^-1 (V' - B F)``, written per wheel as ``K = T r / th'``.

    Singular where a wheel speed (8) is zero.
    """
    wr = (v + p.b * w) / p.r
    wl = (v - p.b * w) / p.r
    return T_r * p.r / wr, T_l * p.r / wl


def passive_index(T_r: np.ndarray, T_l: np.ndarray, F: float | np.ndarray) -> np.ndarray:
    """Eq. (21): ``p = min(K_r th_r', K_l th_l') / (F r) = min(T_r, T_l) / F``."""
    return cast(np.ndarray, np.minimum(T_r, T_l) / F)


def evaluate(
    d1: np.ndarray,
    dd1: np.ndarray,
    ddd1: np.ndarray,
    d2: np.ndarray,
    dd2: np.ndarray,
    ddd2: np.ndarray,
    F: float | np.ndarray,
    p: WalkerParams,
    M: float = 0.0,
) -> FlatEval:
    """Eqs. (11)-(13) and (21) in one pass over arrays of flat-output derivatives (``M``: a
    yaw moment besides the brakes', N m: :func:`contact_forces`)."""
    theta, v, w, v_dot, w_dot = flat_to_state(d1, dd1, ddd1, d2, dd2, ddd2)
    T_r, T_l = contact_forces(v_dot, w_dot, F, p, M)
    K_r, K_l = gains(v, w, T_r, T_l, p)
    return FlatEval(theta, v, w, v_dot, w_dot, T_r, T_l, K_r, K_l, passive_index(T_r, T_l, F))


def state_to_flat(
    theta: float, v: float, w: float, v_dot: float = 0.0
) -> tuple[float, float, float, float]:
    """Eq. (14): ``(y1', y1'', y2', y2'')`` from heading, speeds and forward acceleration.
    The cosine and sine are the C library's (``math``), as the compiled replan's
    (:mod:`walkerd.control._replan`) are: the same bits on either path; a non-finite heading
    gives nan."""
    if math.isfinite(theta):
        c, s = math.cos(theta), math.sin(theta)
    else:
        c = s = math.nan
    return (v * c, v_dot * c - v * s * w, v * s, v_dot * s + v * c * w)
