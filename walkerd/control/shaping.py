"""Shaping the guidance's input and output: a low-pass on the measured push, a rate limit on
the gains.

A user's push is not the paper's smooth ``F(t)``: each step of a gait makes it swing by
tens of percent, and the sensor adds noise. Fed raw to Algorithm 1, a swing changes the
gains of every replan (eq. (13) is linear in ``F``) and a noisy push near ``F_min`` flips
between guidance and Kc. Both are smoothed here, in the pure core, by time: the same in the
daemon (100 Hz) and the simulator (4 Hz).

- :func:`low_pass`: first order, time constant ``tau`` (s); the first sample passes as is,
  a non-finite sample passes through without entering the filter (Algorithm 1 then gives
  Kc for it: NON_FINITE_INPUT).
- :func:`sent_gains`: the gains for brakes off their nominal torque per gain (calibrated).
- :func:`rate_limited`: each guiding gain moves at most ``rate`` (N m s/rad per s) from the
  last one applied. Only between guiding gains: a fall back to Kc is never delayed (Kc is
  the safe state), and guidance starts from the Kc in force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TIME_STEP_S = 1e-4
"""Time differences are taken to this resolution, s (:func:`elapsed`)."""


def elapsed(t1: float, t0: float) -> float:
    """``t1 - t0`` (s) rounded to :data:`TIME_STEP_S`: a replay from a CAN log, whose
    timestamps are rounded to 1 us, makes the same decisions as the tick that was logged."""
    d = (t1 - t0) / TIME_STEP_S
    return round(d) * TIME_STEP_S if -1e15 < d < 1e15 else t1 - t0  # (beyond: none left)


@dataclass(frozen=True)
class Filtered:
    """A low-passed signal: its value and when it was last updated (s); ``None``: no sample."""

    value: float = math.nan
    t: float | None = None


def low_pass(f: Filtered, x: float, t: float, tau: float) -> tuple[Filtered, float]:
    """Update ``f`` with sample ``x`` at time ``t`` (s), time constant ``tau`` (s; 0: off).

    Returns the new filter and the value to use: the filtered one, or ``x`` itself when it is
    not finite (the filter keeps its state) or ``tau`` is 0."""
    if not math.isfinite(x) or not math.isfinite(t):
        return f, x
    last, prev = f.t, f.value
    if tau <= 0.0 or last is None or not math.isfinite(prev) or t < last:
        return Filtered(x, t), x
    a = 1.0 - math.exp(-elapsed(t, last) / tau)
    value = prev + a * (x - prev)
    return Filtered(value, t), value


def rate_limited(
    K: tuple[float, float], last: tuple[float, float], dt: float, rate: float | None
) -> tuple[float, float]:
    """``K`` (N m s/rad) moved at most ``rate * dt`` from ``last`` (``dt = 0``: the same tick
    again, ``last``); as is when ``rate`` is ``None`` or ``dt`` negative or not finite."""
    if rate is None or not (math.isfinite(dt) and dt >= 0.0):
        return K
    step = rate * dt
    last_r, last_l = last
    return clamp(K[0], last_r - step, last_r + step), clamp(K[1], last_l - step, last_l + step)


def clamp(x: float, lo: float, hi: float) -> float:
    """``min(max(x, lo), hi)``, the very same value (a NaN ``x`` stays NaN), without the calls
    of the builtins (the controller's hot path)."""
    x = lo if lo > x else x
    return hi if hi < x else x


def sent_gains(
    K: tuple[float, float], gain: tuple[float, float], K_max: float
) -> tuple[float, float]:
    """The gains to send for the wanted ``K`` (N m s/rad) to brakes whose torque per
    commanded gain is ``gain`` times the nominal (the calibration): ``K / gain``, at most
    ``K_max``."""
    return min(K[0] / gain[0], K_max), min(K[1] / gain[1], K_max)
