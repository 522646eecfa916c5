"""Where the walker is and how fast it goes: the wheel encoders, the gyro and pose fixes as one
state for the guidance.

Pure. The caller (the daemon's tick, the simulator) hands in each sensor sample as it arrives
and asks for the :class:`~walkerd.control.model.State` when the guidance runs:

- :meth:`Localiser.wheels`: the accumulated wheel angles (rad) at a time (s) on the encoder
  node's clock. The step since the last sample becomes the odometry step ``(ds, dtheta)``
  with the walker's *measured* geometry (:class:`Wheels`: the calibrated effective radii
  and half track, the model's when not calibrated) and goes into the pose estimate
  (:mod:`walkerd.control.fusion`), heading from the gyro while the gyro is fresh.
- :meth:`Localiser.gyro`: a yaw-rate sample (rad/s) covering ``dt`` seconds.
- :meth:`Localiser.fix`: an absolute pose fix with its stated uncertainty, accepted or not.
- :meth:`Localiser.state`: the fused pose; ``v`` from the wheel angles over the last
  ``window`` samples; ``w`` the gyro's mean bias-corrected rate over the same span when it is
  fresh, else the wheels'.
"""

from __future__ import annotations

from dataclasses import dataclass

from walkerd.control.fusion import FixOutcome, FusionParams, PoseEstimate
from walkerd.control.model import State
from walkerd.control.records import evolve

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class Wheels:
    """The odometry's geometry: effective wheel radii ``r_r``, ``r_l`` (m, ground distance per
    radian of wheel turn) and half track ``b`` (m)."""

    r_r: float
    r_l: float
    b: float

    def step(self, d_r: float, d_l: float) -> tuple[float, float]:
        """Distance (m) and heading change (rad) of wheel turns ``d_r``, ``d_l`` (rad): eq. (8)
        inverted per wheel."""
        gr, gl = self.r_r * d_r, self.r_l * d_l
        return 0.5 * (gr + gl), 0.5 * (gr - gl) / self.b


@dataclass(frozen=True)
class Localiser:
    """The pose estimate, the recent wheel samples ``(t, angle_r, angle_l)`` and gyro samples
    ``(t, rate)`` (the speed window), the geometry and noise models, the window length."""

    pose: PoseEstimate
    wheels_seen: tuple[tuple[float, float, float], ...]
    gyro_seen: tuple[tuple[float, float], ...]
    geometry: Wheels
    params: FusionParams
    window: int = 4
    theta_wheels: float = 0.0  # the heading at the last wheel sample, rad

    @classmethod
    def start(
        cls,
        pose: Pose,
        geometry: Wheels,
        params: FusionParams,
        window: int = 4,
        sigma_xy: float = 0.0,
        sigma_theta: float = 0.0,
    ) -> Localiser:
        """At ``pose`` (m, m, rad), known to ``sigma_xy`` (m) and ``sigma_theta`` (rad)."""
        est = PoseEstimate.start(pose, params, sigma_xy, sigma_theta)
        return cls(est, (), (), geometry, params, max(1, window), est.theta)

    def widened(self, sigma_xy: float, sigma_theta: float) -> Localiser:
        """With the pose's uncertainty grown (:meth:`PoseEstimate.widened`)."""
        return evolve(self, pose=self.pose.widened(sigma_xy, sigma_theta))

    def with_bias(self, bias: float, sigma: float) -> Localiser:
        """With the gyro's bias known to be ``bias`` (rad/s) to ``sigma`` (1 sigma, rad/s): a
        resume after a restart keeps what was learnt standing."""
        return evolve(self, pose=self.pose.with_bias(bias, sigma))

    def wheels(self, t: float, angle_r: float, angle_l: float, gyro_fresh: bool) -> Localiser:
        """A wheel sample at ``t`` (s): accumulated angles (rad); the heading from the gyro
        (``gyro_fresh``) or from this step."""
        last = self.wheels_seen
        seen = (*last, (t, angle_r, angle_l))[-(self.window + 1) :]
        pose = self.pose
        if not last:
            return evolve(self, wheels_seen=seen, theta_wheels=pose.theta)
        _, r0, l0 = last[-1]
        ds, dth = self.geometry.step(angle_r - r0, angle_l - l0)
        turned = pose.theta - self.theta_wheels  # the gyro's, since the last sample
        est = pose.odometry(ds, dth, t, gyro_fresh, self.params, turned)
        return evolve(self, pose=est, wheels_seen=seen, theta_wheels=est.theta)

    def rewound(self, to: Localiser) -> Localiser:
        """Back to ``to`` (an earlier copy of this estimate: the wheel steps since are doubted)
        for everything the wheels gave, keeping the heading and bias the gyro has measured
        since: the next wheel step is integrated from ``to``'s wheel samples along the
        heading between then and now."""
        pose = evolve(to.pose, theta=self.pose.theta, bias=self.pose.bias)
        return evolve(to, pose=pose, gyro_seen=self.gyro_seen)

    def restart_wheels(self) -> Localiser:
        """Forget the wheel samples (a new encoder baseline): the next sample is a start."""
        return evolve(self, wheels_seen=())

    def gyro(self, t: float, rate: float, dt: float) -> Localiser:
        """A gyro sample at ``t`` (s): the mean yaw rate (rad/s) over the ``dt`` (s) before."""
        est = self.pose.gyro(rate, dt, t, self.params)
        seen = (*self.gyro_seen, (t, rate))[-self.window :]
        return evolve(self, pose=est, gyro_seen=seen)

    def fix(
        self, x: float, y: float, theta: float, sigma_xy: float, sigma_theta: float
    ) -> tuple[Localiser, FixOutcome]:
        """A pose fix (m, m, rad) with its 1-sigma uncertainty (m, rad)."""
        est, out = self.pose.fix(x, y, theta, sigma_xy, sigma_theta, self.params)
        return evolve(self, pose=est), out

    def speeds(self, gyro_fresh: bool) -> tuple[float, float]:
        """``v`` (m/s) over the wheel window; ``w`` (rad/s) from the gyro when fresh."""
        seen = self.wheels_seen
        v = w = 0.0
        if len(seen) >= 2:
            (t0, r0, l0), (t1, r1, l1) = seen[0], seen[-1]
            if t1 > t0:
                ds, dth = self.geometry.step(r1 - r0, l1 - l0)
                v, w = ds / (t1 - t0), dth / (t1 - t0)
        if gyro_fresh and self.gyro_seen:
            w = self.gyro_rate()
        return v, w

    def gyro_rate(self) -> float:
        """The gyro's mean bias-corrected rate over its window (rad/s; at least one sample)."""
        seen = self.gyro_seen
        return sum([r for _, r in seen]) / len(seen) - self.pose.bias

    def state(self, gyro_fresh: bool) -> State:
        """The state for the guidance (module docstring)."""
        v, w = self.speeds(gyro_fresh)
        p = self.pose
        return State(p.x, p.y, p.theta, v, w)
