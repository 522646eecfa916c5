"""Walker model, eqs. (1)-(10) of the paper.

State ``(x, y, theta, v, w)``: rear-axle centre position (m), heading (rad), heading speed
(m/s) and turning speed (rad/s). Inputs are the brake gains ``K = (K_r, K_l)`` (N m s/rad,
wheel side) and the user's push force ``F`` (N, along the heading).

With the braking force at each wheel's contact ``T_r = K_r th_r' / r``, ``T_l = K_l th_l' / r``
(N, positive when it opposes forward motion), eq. (9) reads ``m v' = F - T_r - T_l`` and
``I w' = b (T_l - T_r)`` (docs/paper-notes.md item 3; eq. (10) with item 1's erratum ``I r^2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, overload

import numpy as np


@dataclass(frozen=True)
class WalkerParams:
    """m (kg), I (kg m^2, yaw about the rear-axle centre), r (m, wheel), b (m, half track)."""

    m: float
    I: float
    r: float
    b: float


class State(NamedTuple):
    """Walker state: x, y (m), theta (rad), v (m/s), w (rad/s)."""

    x: float
    y: float
    theta: float
    v: float
    w: float

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self)))


@overload
def wheel_speeds(v: float, w: float, p: WalkerParams) -> tuple[float, float]: ...
@overload
def wheel_speeds(
    v: np.ndarray | float, w: np.ndarray | float, p: WalkerParams
) -> tuple[np.ndarray | float, np.ndarray | float]: ...
def wheel_speeds(
    v: np.ndarray | float, w: np.ndarray | float, p: WalkerParams
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Eq. (8): wheel angular speeds ``(th_r', th_l')`` in rad/s from ``v``, ``w``."""
    return (v + p.b * w) / p.r, (v - p.b * w) / p.r


def body_speeds(
    wr: np.ndarray | float, wl: np.ndarray | float, p: WalkerParams
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Inverse of eq. (8): ``(v, w)`` from the wheel speeds (rad/s)."""
    return p.r * (wr + wl) / 2.0, p.r * (wr - wl) / (2.0 * p.b)


def a_matrix(v: float, w: float, p: WalkerParams) -> np.ndarray:
    """Eq. (10): the input matrix ``A`` of ``V' = A K + B F`` (with erratum ``I r^2``)."""
    mr2, ir2 = p.m * p.r**2, p.I * p.r**2
    return np.array(
        [
            [-(v + p.b * w) / mr2, -(v - p.b * w) / mr2],
            [-p.b * (v + p.b * w) / ir2, p.b * (v - p.b * w) / ir2],
        ]
    )


def b_vector(p: WalkerParams) -> np.ndarray:
    """Eq. (10): ``B = (1/m, 0)``."""
    return np.array([1.0 / p.m, 0.0])


def brake_torques(
    K_r: float, K_l: float, v: float, w: float, p: WalkerParams
) -> tuple[float, float]:
    """Eq. (7): ``tau = -K th'`` per wheel, N m."""
    wr, wl = wheel_speeds(v, w, p)
    return -K_r * wr, -K_l * wl


def derivative(
    th: float,
    v: float,
    w: float,
    K_r: float,
    K_l: float,
    F: float,
    p: WalkerParams,
    torque_max: float = math.inf,
) -> tuple[float, float, float, float, float]:
    """Right-hand side of eq. (9): ``(x', y', theta', v', w')`` at heading ``th``, speeds ``v, w``.

    The brake law (7) is applied with each wheel torque saturated at ``torque_max`` (N m).
    Scalar ``math`` on floats: the plant calls this four times per RK4 step.
    """
    wr, wl = (v + p.b * w) / p.r, (v - p.b * w) / p.r
    tr = min(max(-K_r * wr, -torque_max), torque_max)
    tl = min(max(-K_l * wl, -torque_max), torque_max)
    v_dot = (F + (tr + tl) / p.r) / p.m
    w_dot = p.b * (tr - tl) / (p.r * p.I)
    return v * math.cos(th), v * math.sin(th), w, v_dot, w_dot
