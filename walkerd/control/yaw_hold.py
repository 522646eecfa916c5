"""Yaw hold: what the brakes do for the heading when Algorithm 1 has no plan.

Algorithm 1 falls back to the symmetric ``Kc`` when it has no feasible plan (a gain would
have to be negative, an inner wheel stands or rolls back, the walker is too slow). ``Kc``
cannot steer: a yaw disturbance (a push off the centre line, a brake stronger than the
other, a cross slope) then turns the walker round and round while the user pushes (issue
10: a walker spinning on Kc, 15 m off). While the user pushes, the guidance instead brakes
one wheel more than ``Kc`` so that the brakes' moment cancels the observer's yaw moment
``M`` (:mod:`walkerd.control.observer`) and damps the turn rate ``w`` with time constant
``tau``: the moment wanted from the brakes is ``M_b = -M - I w / tau`` (N m), eq. (9)'s
``I w' = b (T_l - T_r) + M``; Kc's own braking makes ``b (Kc_l th_l' - Kc_r th_r') / r`` of
it, so the extra braking force at one wheel is ``|M_b - that| / b`` (N):
the left wheel's for a left moment, the right wheel's for a right one, as a gain
``K = Kc + T r / th'`` (eq. (7)) on that wheel while it rolls forward, at most ``K_max``.
Passive by construction: both gains stay at least ``Kc >= 0``.
"""

from __future__ import annotations

import math

from walkerd.control.model import State, WalkerParams

MIN_WHEEL_SPEED = 0.05
"""A wheel turning slower than this (rad/s, 3 mm/s at the ground) gets no extra gain: its
braking force would need a gain beyond any bound."""


def yaw_hold(
    Kc: tuple[float, float],
    state: State,
    M: float,
    p: WalkerParams,
    K_max: float,
    tau: float = 1.0,
) -> tuple[float, float]:
    """The gains ``(K_r, K_l)`` (N m s/rad) of the yaw hold (module docstring) at ``state``
    with the yaw moment ``M`` (N m) besides the brakes'."""
    wr = (state.v + p.b * state.w) / p.r
    wl = (state.v - p.b * state.w) / p.r
    # Kc's own braking already makes b (T_l - T_r) = b (Kc_l wl - Kc_r wr) / r: the rest is
    # the extra wanted.
    own = p.b * (Kc[1] * wl - Kc[0] * wr) / p.r
    want = -M - p.I * state.w / tau - own
    T = abs(want) / p.b  # extra braking force at one wheel's contact, N
    K_r, K_l = Kc
    if want > 0.0 and wl > MIN_WHEEL_SPEED:
        K_l = min(Kc[1] + T * p.r / wl, K_max)
    elif want < 0.0 and wr > MIN_WHEEL_SPEED:
        K_r = min(Kc[0] + T * p.r / wr, K_max)
    if not (math.isfinite(K_r) and math.isfinite(K_l)):  # (a state near the float limit)
        return Kc
    return max(K_r, Kc[0]), max(K_l, Kc[1])
