"""Dead reckoning from the wheel encoders: pose and speeds from accumulated wheel angles.

Pure: each update takes the new accumulated wheel angles (rad) and the time since the last
update (s). Using accumulated angles, not per-frame increments, means a dropped encoder
frame loses no distance: the next frame carries it.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import cos, sin

from walkerd.control.model import State, WalkerParams
from walkerd.control.records import make


@dataclass(frozen=True)
class Odometry:
    """Pose (m, m, rad), speeds (m/s, rad/s) and the wheel angles (rad) last seen."""

    x: float
    y: float
    theta: float
    v: float
    w: float
    wheel_r: float
    wheel_l: float

    @classmethod
    def start(cls, pose: tuple[float, float, float], wheel_r: float, wheel_l: float) -> Odometry:
        """At rest at ``pose`` with the encoders reading ``wheel_r``, ``wheel_l`` (rad)."""
        return cls(pose[0], pose[1], pose[2], 0.0, 0.0, wheel_r, wheel_l)

    def update(
        self,
        wheel_r: float,
        wheel_l: float,
        dt: float,
        p: WalkerParams,
        speeds: tuple[float, float] | None = None,
    ) -> Odometry:
        """Integrate the wheel motion since the last update (midpoint heading).

        ``v`` and ``w`` are ``speeds`` if given (an estimate over a longer window), else the
        mean speeds over ``dt`` (inverse of eq. (8)).
        """
        dr, dl = wheel_r - self.wheel_r, wheel_l - self.wheel_l
        hr = 0.5 * p.r
        ds = hr * (dr + dl)
        dth = hr * (dr - dl) / p.b
        theta = self.theta
        mid = theta + 0.5 * dth
        if speeds is not None:
            v, w = speeds
        else:
            v, w = (ds / dt, dth / dt) if dt > 0 else (self.v, self.w)
        return make(
            Odometry,
            x=self.x + ds * cos(mid),
            y=self.y + ds * sin(mid),
            theta=theta + dth,
            v=v,
            w=w,
            wheel_r=wheel_r,
            wheel_l=wheel_l,
        )

    def state(self) -> State:
        return State(self.x, self.y, self.theta, self.v, self.w)
