"""State estimate from the wheel encoders: odometry with speeds over the node's own period,
and the plausibility of each encoder step.

Pure. The encoder node sends accumulated counts (a dropped frame loses no distance) every
``period`` seconds of its own clock; the E2E alive counter says how many periods passed
between two received frames (:func:`periods_between`, with the time between them to count
whole turns of the counter). Speeds are the wheel-angle change over the last ``window``
frames divided by the elapsed periods: the PC's tick jitter does not enter.

Plausibility (the daemon decides what to do: :func:`walkerd.daemon.tick.estimate`):

- :func:`implausible`: a step whose wheel speed or change of wheel speed no walker can
  make (:class:`MotionLimits`, wheel angles: the ground limits divided by the wheel radius),
  beyond the encoder's quantisation of one count per wheel and step.
- :class:`StuckWatch`: one wheel standing (within :data:`STILL_COUNTS`) while the other
  turns, with force on the handle, through more than a pivot about the standing wheel can
  explain.
- :func:`advance`: the tick's sequence of these checks and the step, in one call (each
  wheel's angle and whether it left its anchor made once).

The gyro cross-check (issue 10: odometry's yaw rate against the gyro's, beyond their
bounds) belongs here too, as a pure function of an :class:`Estimate` step and a gyro
sample returning the disagreement; the tick stage would fault on it like
:func:`implausible`. It waits for the gyro.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

from walkerd.control.localiser import Localiser
from walkerd.control.model import State, WalkerParams, body_speeds
from walkerd.control.odometry import Odometry
from walkerd.control.records import make


@dataclass(frozen=True)
class Encoders:
    """What the estimator needs to know of the encoder frames (from the DBC)."""

    counts_per_rev: int
    period: float  # the node's cycle time, s
    window: int  # frames for the speed estimate
    delta: Callable[[int, int], int]  # signed count difference across the counter's wrap
    counter_modulus: int = 15  # E2E alive counter values (0..14: 15)
    # Each wheel's effective radius over the model's (the calibration): its angles are scaled
    # by it before the odometry, which then integrates the model's radius (ground distance).
    scale: tuple[float, float] = (1.0, 1.0)

    @property
    def quantum(self) -> float:
        """One count of wheel angle, rad."""
        return 2.0 * math.pi / self.counts_per_rev


@dataclass(frozen=True)
class Estimate:
    """Odometry, the last raw counts, recent ``(sequence, wheel_r, wheel_l)`` samples, and the
    pose fused with the gyro and pose fixes (:class:`~walkerd.control.localiser.Localiser`,
    fed the same wheel angles; ``None``: the odometry alone). A snapshot of an estimate (the
    daemon restores one when a step proves false) is one of both."""

    odometry: Odometry
    counts: tuple[int, int]
    seq: int
    history: tuple[tuple[int, float, float], ...]
    fused: Localiser | None = None

    @classmethod
    def start(
        cls,
        pose: tuple[float, float, float],
        counts: tuple[int, int],
        fused: Localiser | None = None,
    ) -> Estimate:
        return cls(Odometry.start(pose, 0.0, 0.0), counts, 0, ((0, 0.0, 0.0),), fused)

    def rebase(self, counts: tuple[int, int]) -> Estimate:
        """The same pose, with ``counts`` as the new reference and no speed history."""
        odo = self.odometry
        return Estimate(
            Odometry(odo.x, odo.y, odo.theta, 0.0, 0.0, odo.wheel_r, odo.wheel_l),
            counts,
            self.seq,
            ((self.seq, odo.wheel_r, odo.wheel_l),),
            self.fused,
        )

    def update(
        self,
        counts: tuple[int, int],
        periods: int,
        enc: Encoders,
        p: WalkerParams,
        t: float = 0.0,
        gyro_fresh: bool = False,
        angles: tuple[float, float] | None = None,
    ) -> Estimate:
        """Add one fresh frame, ``periods`` node periods after the previous one (>= 1), at
        time ``t`` (s; the fused pose's clock), the heading from the gyro if ``gyro_fresh``.
        ``angles``: :meth:`step_angles` of ``counts`` if the caller has it (the same values)."""
        dr, dl = self.step_angles(counts, enc) if angles is None else angles
        odo = self.odometry
        scale = enc.scale
        wr = odo.wheel_r + dr * scale[0]
        wl = odo.wheel_l + dl * scale[1]
        seq = self.seq + periods
        period = enc.period
        history = (*self.history, (seq, wr, wl))[-(enc.window + 1) :]
        s0, r0, l0 = history[0]
        dt = (seq - s0) * period
        v, w = body_speeds((wr - r0) / dt, (wl - l0) / dt, p) if dt > 0 else (0.0, 0.0)
        odo = odo.update(wr, wl, periods * period, p, (float(v), float(w)))
        fused = self.fused
        if fused is not None:
            fused = fused.wheels(t, wr, wl, gyro_fresh)
        return make(Estimate, odometry=odo, counts=counts, seq=seq, history=history, fused=fused)

    def with_fused(self, fused: Localiser) -> Estimate:
        """The same odometry with ``fused`` as the fused pose."""
        return make(
            Estimate,
            odometry=self.odometry,
            counts=self.counts,
            seq=self.seq,
            history=self.history,
            fused=fused,
        )

    def state(self, gyro_fresh: bool = False) -> State:
        """The state for the guidance: the fused pose if there is one, with the odometry's
        ``v`` and, unless the gyro is fresh, its ``w``; else the odometry's."""
        odo = self.odometry
        if self.fused is None:
            return odo.state()
        f = self.fused
        w = f.gyro_rate() if gyro_fresh and f.gyro_seen else odo.w
        p = f.pose
        return State(p.x, p.y, p.theta, odo.v, w)

    def speeds(self) -> tuple[float, float]:
        """The odometry's ``v`` (m/s) and ``w`` (rad/s), without making a :class:`State`:
        :meth:`state`'s ``v`` whatever ``gyro_fresh``, and its ``w`` without the gyro."""
        odo = self.odometry
        return odo.v, odo.w

    def last_step(self, enc: Encoders) -> tuple[tuple[float, float], int] | None:
        """The last step taken: its wheel speeds (rad/s) and node periods; ``None`` right
        after :meth:`start` or :meth:`rebase` (no step yet)."""
        if len(self.history) < 2:
            return None
        (s0, r0, l0), (s1, r1, l1) = self.history[-2:]
        n = s1 - s0
        if n <= 0:
            return None
        dt = n * enc.period
        return ((r1 - r0) / dt, (l1 - l0) / dt), n

    def step_angles(self, counts: tuple[int, int], enc: Encoders) -> tuple[float, float]:
        """The wheel angles (rad) turned from the last counts to ``counts``."""
        q = enc.quantum
        delta, last = enc.delta, self.counts
        return delta(counts[0], last[0]) * q, delta(counts[1], last[1]) * q


# -- plausibility -----------------------------------------------------------------------------

STILL_COUNTS = 2
"""A wheel stands while its counts stay within this many of where they were when it last
moved (0.19 mm at the ground with 4096 counts per turn and r = 0.0616 m): a frozen encoder
sends exactly the same counts; a standing wheel may twitch by a count."""


@dataclass(frozen=True)
class MotionLimits:
    """What a walker's wheels can do, in wheel angles.

    ``max_rate``: wheel speed, rad/s; ``max_accel``: wheel acceleration, rad/s^2 (the
    ground speed and acceleration limits divided by the wheel radius); ``stuck_travel``: the
    other wheel's angle (rad) that a standing wheel may see turned under a push before it is
    stuck (a pivot by ``phi`` about one wheel turns the other ``2 b phi / r``)."""

    max_rate: float
    max_accel: float
    stuck_travel: float

    @classmethod
    def at_ground(
        cls, speed_mps: float, accel_mps2: float, pivot_rad: float, r: float, b: float
    ) -> MotionLimits:
        """From ground limits (m/s, m/s^2), the largest pivot about one wheel (rad) and the
        wheel radius and half track (m)."""
        return cls(speed_mps / r, accel_mps2 / r, 2.0 * b * pivot_rad / r)


Implausibility = Literal["speed", "acceleration"]


def periods_between(
    counter: int, last: int, elapsed: float, period: float, modulus: int = 15
) -> int:
    """Node periods between two frames with alive counters ``last`` then ``counter``,
    received ``elapsed`` seconds apart (tick times): the number congruent to the counter
    difference modulo ``modulus`` (a repeated counter: a whole turn) nearest to
    ``elapsed / period``, so that a gap of many turns of the counter is counted whole."""
    diff = (counter - last) % modulus or modulus
    turns = round((elapsed / period - diff) / modulus) if math.isfinite(elapsed) else 0
    return diff + modulus * max(0, turns)


def implausible(
    est: Estimate,
    counts: tuple[int, int],
    periods: int,
    enc: Encoders,
    lim: MotionLimits,
    angles: tuple[float, float] | None = None,
) -> Implausibility | None:
    """Whether the step from ``est``'s counts to ``counts`` over ``periods`` node periods is
    one no walker makes: a wheel faster than ``max_rate`` (``"speed"``), or whose speed
    changed from the last step's by more than ``max_accel`` over the time between the two
    steps' midpoints (``"acceleration"``; not checked without a last step). Each step's
    speed is allowed one count of quantisation. ``None``: plausible. ``angles``:
    :meth:`Estimate.step_angles` of ``counts`` if the caller has it (the same values)."""
    n = max(periods, 1)
    period = enc.period
    dt = n * period
    dr, dl = est.step_angles(counts, enc) if angles is None else angles
    rate_r, rate_l = dr / dt, dl / dt
    q = enc.quantum
    if max(abs(rate_r), abs(rate_l)) > lim.max_rate + q / dt:
        return "speed"
    last = est.last_step(enc)
    if last is None:
        return None
    (pr, pl), pn = last
    allow = lim.max_accel * 0.5 * (n + pn) * period + q / dt + q / (pn * period)
    if max(abs(rate_r - pr), abs(rate_l - pl)) > allow:
        return "acceleration"
    return None


@dataclass(frozen=True)
class StuckWatch:
    """Per wheel (right, left): its counts when it last moved, and the other wheel's angle
    (rad) turned since while the handle was pushed."""

    anchor: tuple[int, int]
    travel: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def start(cls, counts: tuple[int, int]) -> StuckWatch:
        return cls(counts)

    def moved(self, counts: tuple[int, int], enc: Encoders) -> tuple[bool, bool]:
        """Whether each wheel has left its anchor by more than :data:`STILL_COUNTS`."""
        delta, anchor = enc.delta, self.anchor
        return (
            abs(delta(counts[0], anchor[0])) > STILL_COUNTS,
            abs(delta(counts[1], anchor[1])) > STILL_COUNTS,
        )

    def update(
        self,
        counts: tuple[int, int],
        angles: tuple[float, float],
        pushed: bool,
        enc: Encoders,
        moved: tuple[bool, bool] | None = None,
    ) -> StuckWatch:
        """After a step to ``counts`` that turned the wheels ``angles`` (rad): a wheel that
        moved is re-anchored; a standing one adds the other's turn if ``pushed``.
        ``moved``: :meth:`moved` of ``counts`` if the caller has it (the same values)."""
        mr, ml = self.moved(counts, enc) if moved is None else moved
        anchor, travel = self.anchor, self.travel
        anchor = (counts[0] if mr else anchor[0], counts[1] if ml else anchor[1])
        add_r = abs(angles[1]) if pushed else 0.0  # a standing right wheel: the left turns
        add_l = abs(angles[0]) if pushed else 0.0
        travel = (0.0 if mr else travel[0] + add_r, 0.0 if ml else travel[1] + add_l)
        return make(StuckWatch, anchor=anchor, travel=travel)

    def stuck(self, lim: MotionLimits) -> tuple[bool, bool]:
        """Each wheel: stood while the other turned more than ``lim.stuck_travel``."""
        return (self.travel[0] > lim.stuck_travel, self.travel[1] > lim.stuck_travel)


class Advance(NamedTuple):
    """One encoder frame through the checks of :func:`walkerd.daemon.tick.estimate`, in its
    order, as far as it goes (:func:`advance`).

    ``moved``: :meth:`StuckWatch.moved` of the frame's counts; ``standing``: a wheel found
    stuck still stands (not integrated, nothing after it checked); ``why``:
    :func:`implausible` (not integrated); ``after``: the watch after the step (``None``
    before it); ``stuck``: ``after``'s :meth:`StuckWatch.stuck` (a wheel found stuck: not
    integrated); ``est``: the estimate after the step (``None``: not integrated)."""

    moved: tuple[bool, bool]
    standing: bool
    why: Implausibility | None
    after: StuckWatch | None
    stuck: tuple[bool, bool]
    est: Estimate | None


def advance(
    est: Estimate,
    watch: StuckWatch,
    counts: tuple[int, int],
    periods: int,
    enc: Encoders,
    lim: MotionLimits,
    pushed: bool,
    p: WalkerParams,
    t: float = 0.0,
    gyro_fresh: bool = False,
) -> Advance:
    """The step from ``est`` to ``counts`` over ``periods`` node periods, checked as the
    daemon's tick checks it, in one call (the wheel angles and the watch's ``moved`` made
    once): a wheel of ``watch`` found stuck that still stands, then :func:`implausible`,
    then the watch after the step (``pushed``: force on the handle) finding a wheel stuck;
    past them all, :meth:`Estimate.update` at ``t`` (s) with ``gyro_fresh``. The same
    values as those calls one by one."""
    moved = watch.moved(counts, enc)
    sr, sl = watch.stuck(lim)
    if (sr and not moved[0]) or (sl and not moved[1]):
        return Advance(moved, True, None, None, (False, False), None)
    angles = est.step_angles(counts, enc)
    why = implausible(est, counts, periods, enc, lim, angles)
    if why is not None:
        return Advance(moved, False, why, None, (False, False), None)
    after = watch.update(counts, angles, pushed, enc, moved)
    stuck = after.stuck(lim)
    if stuck[0] or stuck[1]:
        return Advance(moved, False, None, after, stuck, None)
    new = est.update(counts, periods, enc, p, t, gyro_fresh, angles)
    return Advance(moved, False, None, after, stuck, new)
