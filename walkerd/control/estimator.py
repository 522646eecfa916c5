"""State estimate from the wheel encoders: odometry with speeds over the node's own period.

Pure. The encoder node sends accumulated counts (a dropped frame loses no distance) every
``period`` seconds of its own clock; the E2E alive counter says how many periods passed
between two received frames. Speeds are the wheel-angle change over the last
``window`` frames divided by the elapsed periods: the PC's tick jitter does not enter.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from walkerd.control.model import State, WalkerParams, body_speeds
from walkerd.control.odometry import Odometry


@dataclass(frozen=True)
class Encoders:
    """What the estimator needs to know of the encoder frames (from the DBC)."""

    counts_per_rev: int
    period: float  # the node's cycle time, s
    window: int  # frames for the speed estimate
    delta: Callable[[int, int], int]  # signed count difference across the counter's wrap


@dataclass(frozen=True)
class Estimate:
    """Odometry, the last raw counts, and recent ``(sequence, wheel_r, wheel_l)`` samples."""

    odometry: Odometry
    counts: tuple[int, int]
    seq: int
    history: tuple[tuple[int, float, float], ...]

    @classmethod
    def start(cls, pose: tuple[float, float, float], counts: tuple[int, int]) -> Estimate:
        return cls(Odometry.start(pose, 0.0, 0.0), counts, 0, ((0, 0.0, 0.0),))

    def wheel_speed(self, counts: tuple[int, int], periods: int, enc: Encoders) -> float:
        """The larger wheel speed (rad/s) the step to ``counts`` implies."""
        k = 2.0 * math.pi / enc.counts_per_rev / (periods * enc.period)
        return k * max(
            abs(enc.delta(counts[0], self.counts[0])), abs(enc.delta(counts[1], self.counts[1]))
        )

    def rebase(self, counts: tuple[int, int]) -> Estimate:
        """The same pose, with ``counts`` as the new reference and no speed history."""
        odo = self.odometry
        return Estimate(
            Odometry(odo.x, odo.y, odo.theta, 0.0, 0.0, odo.wheel_r, odo.wheel_l),
            counts,
            self.seq,
            ((self.seq, odo.wheel_r, odo.wheel_l),),
        )

    def update(
        self, counts: tuple[int, int], periods: int, enc: Encoders, p: WalkerParams
    ) -> Estimate:
        """Add one fresh frame, ``periods`` node periods after the previous one (>= 1)."""
        k = 2.0 * math.pi / enc.counts_per_rev
        wr = self.odometry.wheel_r + enc.delta(counts[0], self.counts[0]) * k
        wl = self.odometry.wheel_l + enc.delta(counts[1], self.counts[1]) * k
        seq = self.seq + periods
        history = (*self.history, (seq, wr, wl))[-(enc.window + 1) :]
        s0, r0, l0 = history[0]
        dt = (seq - s0) * enc.period
        v, w = body_speeds((wr - r0) / dt, (wl - l0) / dt, p) if dt > 0 else (0.0, 0.0)
        odo = self.odometry.update(wr, wl, periods * enc.period, p, (float(v), float(w)))
        return Estimate(odo, counts, seq, history)

    def state(self) -> State:
        return self.odometry.state()
