"""The pose estimate: wheel odometry fused with a yaw-rate gyro and absolute pose fixes.

Pure: each step takes the estimate and a measurement and returns a new estimate (frozen
dataclasses, SI units, radians). An extended Kalman filter on six states

    (x, y, theta, bias, scale, yaw)

the rear-axle centre (m), the heading (rad, unwrapped: continuous across +-pi), the gyro's
bias (rad/s), the odometry's relative distance error (1) and its heading error per metre
(rad/m). The last two are the odometry's systematic errors (wheel radius, differential wheel
radius): with them in the state, their effect grows with the distance travelled, ``(sigma L)^2``
(per-step independent errors alone would grow as ``sigma^2 L ds`` only, and the covariance
would be far too small to gate fixes after a long walk); a pose fix learns them. The gyro
bias is in the state for the same reason: an unknown bias turns the heading by ``bias * T``.

Discrete model:

- :meth:`PoseEstimate.gyro`: a sample ``rate`` is the mean turn rate over its ``dt`` plus the
  bias, with white noise ``gyro_noise`` (1 sigma per sample). Moving: ``theta += (rate -
  bias) dt``, the heading's variance grows by ``(gyro_noise dt)^2`` plus the bias's share
  through the Jacobian ``d theta / d bias = -dt``. Standing still (both wheels for
  ``still_s``): the sample is a measurement ``rate = bias + noise`` (variance
  ``gyro_noise^2``), a scalar Kalman update; the heading is not integrated (a standing walker
  does not turn) and moves only by the correction that the learnt bias implies for the
  heading error it had caused (the filter's correlation). Always: the bias's variance grows
  by ``bias_walk^2 dt`` (a random walk; its effect on the heading within one sample is left
  out, second order).
- :meth:`PoseEstimate.odometry`: ``ds`` (m) and ``dtheta`` (rad) of one wheel-odometry
  step, corrected by the estimated systematic errors (``ds (1 + scale)``, ``dtheta + yaw
  ds``). The position advances along the mid-step heading (with the gyro: its heading).
  Random errors per step: the distance ``(odo_scale_sigma ds)^2``, and without the gyro the
  heading ``odo_yaw_sigma^2 |ds|`` (a random walk, per metre); the systematic ones start at
  the same sigmas. The covariance propagates with the Jacobian of the step.
- :meth:`PoseEstimate.fix`: an absolute pose ``(x, y, theta)`` with diagonal noise; the
  heading innovation is wrapped to ``(-pi, pi]``; gated on the Mahalanobis distance^2 (3
  degrees of freedom); Joseph-form update.

Robustness: no step raises on numeric input. A non-finite input (and a dt < 0) leaves the
estimate unchanged (the same object is returned), and so does a finite input whose step
would overflow: the estimate stays finite. The covariance is kept symmetric, its diagonal
non-negative (round-off clipped); each step is positive semi-definite up to round-off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from math import cos, isfinite, sin, sqrt

Pose = tuple[float, float, float]
Cov = tuple[tuple[float, ...], ...]
"""A 6x6 covariance, rows of the state (x, y, theta, bias, scale, yaw)."""

N = 6
IX, IY, ITH, IB, IS, IK = range(N)
STILL_EPS = 1e-9
"""A step with ``|ds|`` (m) and ``|dtheta|`` (rad) below this: both wheels stand."""
SIGMA_FLOOR = 1e-4
"""The least 1 sigma of a pose fix, m and rad (a fix with sigma 0: S stays invertible)."""
ZERO_RATE_GATE = 25.0
RATE_WINDOW = 1000
"""Still gyro samples over which its noise is measured (10 s at 100 Hz)."""
TURN_RATE_MIN = 0.1
"""A still walker's sample counts as a turn only beyond this too (rad/s, 6 degrees per
second): a gyro noisier than the configured ``gyro_noise`` must not make a standing walker
turn, sample by sample (its heading would random-walk while it stands)."""
"""A still walker's gyro sample beyond 5 sigma (squared: 25) of its bias estimate is no
zero-rate measurement (the walker is turned after all: lifted, or sliding): it is
integrated as when moving."""


@dataclass(frozen=True)
class FusionParams:
    """The fusion's noise model (from the config's ``estimator`` section)."""

    gyro_noise: float  # rad/s, 1 sigma per gyro sample
    bias_sigma: float  # rad/s, prior 1 sigma of the gyro bias
    bias_walk: float  # rad/s per sqrt(s), random walk of the bias
    still_s: float  # s: both wheels standing this long -> learn the bias
    odo_scale_sigma: float  # 1, relative 1-sigma error of odometry distance
    odo_yaw_sigma: float  # rad/m, heading error of odometry alone (no gyro)
    fix_gate: float  # Mahalanobis distance^2 (3 dof) beyond which a pose fix is rejected


@dataclass(frozen=True)
class FixOutcome:
    """Whether a pose fix was taken, its Mahalanobis distance^2 (nan: a non-finite fix, not
    evaluated) and the correction it made to ``x``, ``y`` (m) and ``theta`` (rad)."""

    accepted: bool
    d2: float
    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0


@dataclass(frozen=True)
class PoseEstimate:
    """Pose ``x``, ``y`` (m), ``theta`` (rad, unwrapped), gyro ``bias`` (rad/s), odometry
    ``scale`` error (1) and ``yaw`` error (rad/m), their covariance ``cov`` (6x6, that
    order), and ``still_since``: the time (s) of the first of the current run of standing
    odometry steps (``None``: moving, or no step yet)."""

    x: float
    y: float
    theta: float
    bias: float
    scale: float
    yaw: float
    cov: Cov
    still_since: float | None = None
    # The gyro's noise measured while standing: the mean square of (rate - bias) over the
    # last RATE_WINDOW still samples (rad^2/s^2), and how many; the filter takes the larger
    # of it and the configured gyro_noise^2 (a noisier gyro than configured is not trusted
    # more than it deserves).
    rate_var: float = 0.0
    rate_n: int = 0

    @classmethod
    def start(
        cls, pose: Pose, fp: FusionParams, sigma_xy: float = 0.0, sigma_theta: float = 0.0
    ) -> PoseEstimate:
        """At ``pose`` (m, m, rad) known to ``sigma_xy`` (m) and ``sigma_theta`` (rad), the
        bias and the odometry's errors at zero with their prior sigmas."""
        vxy, vth = sigma_xy * sigma_xy, sigma_theta * sigma_theta
        d = (vxy, vxy, vth, fp.bias_sigma**2, fp.odo_scale_sigma**2, fp.odo_yaw_sigma**2)
        cov = tuple(tuple(d[i] if i == j else 0.0 for j in range(N)) for i in range(N))
        return cls(float(pose[0]), float(pose[1]), float(pose[2]), 0.0, 0.0, 0.0, cov)

    # -- views ---------------------------------------------------------------------------------

    @property
    def P(self) -> tuple[float, ...]:
        """The 3x3 covariance of ``(x, y, theta)``, row-major (m^2, m rad, rad^2)."""
        c = self.cov
        return (*c[0][:3], *c[1][:3], *c[2][:3])

    @property
    def bias_var(self) -> float:
        """The variance of the bias estimate, (rad/s)^2."""
        return self.cov[IB][IB]

    @property
    def sigma_xy(self) -> float:
        """The position's 1 sigma along its worst direction (larger eigenvalue), m."""
        a, b, d = self.cov[0][0], self.cov[0][1], self.cov[1][1]
        return math.sqrt(max(0.5 * (a + d) + math.hypot(0.5 * (a - d), b), 0.0))

    @property
    def sigma_theta(self) -> float:
        """The heading's 1 sigma, rad."""
        return math.sqrt(max(self.cov[ITH][ITH], 0.0))

    def widened(self, sigma_xy: float, sigma_theta: float) -> PoseEstimate:
        """The same estimate, its position and heading variances grown by ``sigma_xy^2``
        (m^2, each axis) and ``sigma_theta^2`` (rad^2): the pose is uncertain (a rebase, a
        wheel found stuck, a forged frame undone). A non-finite input: unchanged."""
        if not (math.isfinite(sigma_xy) and math.isfinite(sigma_theta)):
            return self
        m = _rows(self.cov)
        m[IX][IX] += sigma_xy * sigma_xy
        m[IY][IY] += sigma_xy * sigma_xy
        m[ITH][ITH] += sigma_theta * sigma_theta
        cov = tuple(map(tuple, m))
        return PoseEstimate(
            self.x, self.y, self.theta, self.bias, self.scale, self.yaw, cov, self.still_since
        )

    def with_bias(self, bias: float, sigma: float) -> PoseEstimate:
        """The same estimate with the gyro's bias ``bias`` (rad/s) known to ``sigma`` (1 sigma,
        rad/s), uncorrelated with the rest (a non-finite input: unchanged)."""
        if not (math.isfinite(bias) and math.isfinite(sigma)):
            return self
        m = _rows(self.cov)
        for i in range(N):
            m[i][IB] = m[IB][i] = 0.0
        m[IB][IB] = sigma * sigma
        cov = tuple(map(tuple, m))
        return PoseEstimate(
            self.x, self.y, self.theta, bias, self.scale, self.yaw, cov, self.still_since
        )

    def pose(self) -> Pose:
        """``(x, y, theta)``, m, m, rad."""
        return (self.x, self.y, self.theta)

    # -- steps ---------------------------------------------------------------------------------
    #
    # The covariance steps are written out per entry (issue 13: the tick's CPU time) from the
    # covariance ``C``, symmetric as every estimate's is; each entry is the sum, in the same
    # order, that the generic sparse ``F C F'`` (row operations, then column ones), the
    # ``q g g'`` terms and the symmetrisation ``(m_ij + m_ji) / 2`` would compute
    # (tests/control/test_fusion_algebra.py holds that generic form as the reference).

    def odometry(
        self,
        ds: float,
        dtheta: float,
        t: float,
        gyro_heading: bool,
        fp: FusionParams,
        turned: float = 0.0,
    ) -> PoseEstimate:
        """One wheel-odometry step ending at ``t`` (s): ``ds`` (m, signed, axle centre) and
        ``dtheta`` (rad, odometry's heading change).

        ``gyro_heading``: the heading is the gyro's, integrated by :meth:`gyro`: ``dtheta``
        is not added, and the position advances along ``theta - turned / 2`` (``turned``: the
        gyro's turn since the last step, rad; the mid-step heading, which matters for a long
        step: an encoder frame that catches up seconds of motion). Else ``theta += dtheta``
        (corrected by ``yaw``) along the
        mid-step heading ``theta + dtheta / 2``. Both wheels standing (``|ds|``,
        ``|dtheta|`` below :data:`STILL_EPS`) starts or keeps ``still_since``; a moving step
        ends it. Non-finite input: unchanged."""
        if not (isfinite(ds) and isfinite(dtheta) and isfinite(t)) or not isfinite(turned):
            return self
        if abs(ds) < STILL_EPS and abs(dtheta) < STILL_EPS:
            still = t if self.still_since is None else self.still_since
        else:
            still = None
        theta, scale, yaw = self.theta, self.scale, self.yaw
        dsc = ds * (1.0 + scale)
        if gyro_heading:
            dth = 0.0
            mid = theta - 0.5 * turned
        else:
            dth = dtheta + yaw * ds
            mid = theta + 0.5 * dth
        c, s = cos(mid), sin(mid)
        mx, my = dsc * c, dsc * s
        (
            (c00, c01, c02, c03, c04, c05),
            (_, c11, c12, c13, c14, c15),
            (_, _, c22, c23, c24, c25),
            (_, _, _, c33, c34, c35),
            (_, _, _, _, c44, c45),
            (_, _, _, _, _, c55),
        ) = self.cov
        # The Jacobian F = I + these entries: d x'/d (theta, scale[, yaw]) = (a, b[, k1]),
        # d y'/.. = (e, g[, k2])[, d theta'/d yaw = ds]. The distance's random error: q (m),
        # along (c, s).
        a, b, e, g = -my, ds * c, mx, ds * s
        q = fp.odo_scale_sigma * ds
        q2 = q * q
        qc, qs = q2 * c, q2 * s
        if gyro_heading:
            # F C F' + Q: the rows and columns x, y (the rest: C's).
            x2, y2 = c02 + a * c22 + b * c24, c12 + e * c22 + g * c24
            x3, y3 = c03 + a * c23 + b * c34, c13 + e * c23 + g * c34
            x4, y4 = c04 + a * c24 + b * c44, c14 + e * c24 + g * c44
            x5, y5 = c05 + a * c25 + b * c45, c15 + e * c25 + g * c45
            xx = c00 + a * c02 + b * c04 + a * x2 + b * x4 + qc * c
            yy = c11 + e * c12 + g * c14 + e * y2 + g * y4 + qs * s
            xy = 0.5 * (
                (c01 + a * c12 + b * c14 + e * x2 + g * x4 + qc * s)
                + (c01 + e * c02 + g * c04 + a * y2 + b * y4 + qs * c)
            )
            if xx < 0.0:
                xx = 0.0
            if yy < 0.0:
                yy = 0.0
            cov = (
                (xx, xy, x2, x3, x4, x5),
                (xy, yy, y2, y3, y4, y5),
                (x2, y2, c22, c23, c24, c25),
                (x3, y3, c23, c33, c34, c35),
                (x4, y4, c24, c34, c44, c45),
                (x5, y5, c25, c35, c45, c55),
            )
        else:
            h = 0.5 * ds
            k1, k2 = -h * my, h * mx
            # F C F' + Q: the rows and columns x, y, theta; first the row operations (F C).
            x3 = c03 + a * c23 + b * c34 + k1 * c35
            x4 = c04 + a * c24 + b * c44 + k1 * c45
            x5 = c05 + a * c25 + b * c45 + k1 * c55
            y3 = c13 + e * c23 + g * c34 + k2 * c35
            y4 = c14 + e * c24 + g * c44 + k2 * c45
            y5 = c15 + e * c25 + g * c45 + k2 * c55
            t3, t4, t5 = c23 + ds * c35, c24 + ds * c45, c25 + ds * c55
            fxt = c02 + a * c22 + b * c24 + k1 * c25
            fyt = c12 + e * c22 + g * c24 + k2 * c25
            ftt = c22 + ds * c25
            # The heading's random walk: variance w (rad^2) along (gx, gy, 1) (x, y: its share).
            gx, gy = -0.5 * my, 0.5 * mx
            w = fp.odo_yaw_sigma * fp.odo_yaw_sigma * abs(ds)
            wx, wy = w * gx, w * gy
            xx = c00 + a * c02 + b * c04 + k1 * c05 + a * fxt + b * x4 + k1 * x5 + qc * c + wx * gx
            yy = c11 + e * c12 + g * c14 + k2 * c15 + e * fyt + g * y4 + k2 * y5 + qs * s + wy * gy
            tt = ftt + ds * t5 + w
            bxy = c01 + a * c12 + b * c14 + k1 * c15 + e * fxt + g * x4 + k2 * x5 + qc * s + wx * gy
            byx = c01 + e * c02 + g * c04 + k2 * c05 + a * fyt + b * y4 + k1 * y5 + qs * c + wy * gx
            xy = 0.5 * (bxy + byx)
            xt = 0.5 * ((fxt + ds * x5 + wx) + (c02 + ds * c05 + a * ftt + b * t4 + k1 * t5 + wx))
            yt = 0.5 * ((fyt + ds * y5 + wy) + (c12 + ds * c15 + e * ftt + g * t4 + k2 * t5 + wy))
            if xx < 0.0:
                xx = 0.0
            if yy < 0.0:
                yy = 0.0
            if tt < 0.0:
                tt = 0.0
            cov = (
                (xx, xy, xt, x3, x4, x5),
                (xy, yy, yt, y3, y4, y5),
                (xt, yt, tt, t3, t4, t5),
                (x3, y3, t3, c33, c34, c35),
                (x4, y4, t4, c34, c44, c45),
                (x5, y5, t5, c35, c45, c55),
            )
        st = (self.x + mx, self.y + my, theta + dth, self.bias, scale, yaw)
        return self._next(st, cov, still, self.rate_var, self.rate_n)

    def gyro(
        self, rate: float, dt: float, t: float, fp: FusionParams, standing: bool | None = None
    ) -> PoseEstimate:
        """One gyro sample ``rate`` (rad/s) covering ``dt`` (s), ending at ``t`` (s).

        Moving: the heading integrates ``(rate - bias) dt``. Standing: a zero-rate
        measurement of the bias, the heading not integrated (module docstring).
        ``standing``: ``None``, both wheels have stood for ``still_s`` at ``t`` (from
        ``still_since``); ``True`` / ``False``: the caller's own knowledge. A standing sample
        beyond :data:`ZERO_RATE_GATE` and :data:`TURN_RATE_MIN` is integrated as moving. The
        noise is the larger of ``gyro_noise`` and the one measured standing (``rate_var``).
        Non-finite input, ``dt < 0``:
        unchanged."""
        if not (isfinite(rate) and isfinite(dt) and isfinite(t)) or dt < 0.0:
            return self
        still_since = self.still_since
        if standing is None:
            standing = still_since is not None and t - still_since >= fp.still_s
        r0, r1, r2, r3, r4, r5 = self.cov
        c03, c13, c23, c33, c34, c35 = r3
        bb = c33 + fp.bias_walk * fp.bias_walk * dt  # the bias's random walk
        noise2 = max(fp.gyro_noise * fp.gyro_noise, self.rate_var)
        bias = self.bias
        nu = rate - bias
        if standing:
            s = bb + noise2
            if s > 0.0 and (nu * nu <= ZERO_RATE_GATE * s or abs(nu) <= TURN_RATE_MIN):
                # Joseph form for H = e_bias, K = c_b / s: C - k cb' - cb k' + (cb_bias + r) k k'.
                cb = cb0, cb1, cb2, cb3, cb4, cb5 = c03, c13, c23, bb, c34, c35
                k = k0, k1, k2, k3, k4, k5 = cb0 / s, cb1 / s, cb2 / s, cb3 / s, cb4 / s, cb5 / s
                m = []
                for (u0, u1, u2, u3, u4, u5), cbi, ki in zip(
                    (r0, r1, r2, (c03, c13, c23, bb, c34, c35), r4, r5), cb, k, strict=True
                ):
                    ski = s * ki
                    m.append(
                        (
                            u0 - ki * cb0 - cbi * k0 + ski * k0,
                            u1 - ki * cb1 - cbi * k1 + ski * k1,
                            u2 - ki * cb2 - cbi * k2 + ski * k2,
                            u3 - ki * cb3 - cbi * k3 + ski * k3,
                            u4 - ki * cb4 - cbi * k4 + ski * k4,
                            u5 - ki * cb5 - cbi * k5 + ski * k5,
                        )
                    )
                st = (
                    self.x + k0 * nu,
                    self.y + k1 * nu,
                    self.theta + k2 * nu,
                    bias + k3 * nu,
                    self.scale + k4 * nu,
                    self.yaw + k5 * nu,
                )
                n = min(self.rate_n + 1, RATE_WINDOW)
                var = self.rate_var + (nu * nu - self.rate_var) / n
                return self._next(st, _symmetrised(m), still_since, var, n)
        # F = I + (d theta'/d bias = -dt): F C F' changes the row and column theta.
        nd = -dt
        c02, c12, c22, _, c24, c25 = r2
        t0, t1, t3, t4, t5 = (
            c02 + nd * c03,
            c12 + nd * c13,
            c23 + nd * bb,
            c24 + nd * c34,
            c25 + nd * c35,
        )
        q = sqrt(noise2) * dt
        tt = c22 + nd * c23 + nd * t3 + q * q
        if tt < 0.0:
            tt = 0.0
        if bb < 0.0:
            bb = 0.0
        c00, c01, _, _, c04, c05 = r0
        _, c11, _, _, c14, c15 = r1
        c44, c45, c55 = r4[4], r4[5], r5[5]
        cov = (
            (c00, c01, t0, c03, c04, c05),
            (c01, c11, t1, c13, c14, c15),
            (t0, t1, tt, t3, t4, t5),
            (c03, c13, t3, bb, c34, c35),
            (c04, c14, t4, c34, c44, c45),
            (c05, c15, t5, c35, c45, c55),
        )
        st = (self.x, self.y, self.theta + nu * dt, bias, self.scale, self.yaw)
        return self._next(st, cov, still_since, self.rate_var, self.rate_n)

    def fix(
        self,
        x: float,
        y: float,
        theta: float,
        sigma_xy: float,
        sigma_theta: float,
        fp: FusionParams,
    ) -> tuple[PoseEstimate, FixOutcome]:
        """An absolute pose fix ``(x, y, theta)`` (m, m, rad) with its 1 sigmas ``sigma_xy``
        (m, each axis) and ``sigma_theta`` (rad), floored at :data:`SIGMA_FLOOR`.

        Innovation ``nu`` with the heading's wrapped to ``(-pi, pi]``, ``S = P + R``,
        ``d2 = nu' S^-1 nu``: taken if ``d2 <= fix_gate`` (Kalman update, Joseph form: the
        bias and the odometry's errors learn through their correlation with the pose), else
        the estimate unchanged (``d2`` inf if it overflows). Non-finite input: unchanged, not
        evaluated (``d2`` nan)."""
        if not (
            isfinite(x)
            and isfinite(y)
            and isfinite(theta)
            and isfinite(sigma_xy)
            and isfinite(sigma_theta)
        ):
            return self, FixOutcome(False, math.nan)
        sxy, sth = max(abs(sigma_xy), SIGMA_FLOOR), max(abs(sigma_theta), SIGMA_FLOOR)
        rx, rt = sxy * sxy, sth * sth  # R = diag(rx, rx, rt)
        c = self.cov
        t0, t1, t2 = c[0], c[1], c[2]  # H C, H = (I3 0)
        t00, t01, t02, t03, t04, t05 = t0
        t10, t11, t12, t13, t14, t15 = t1
        t20, t21, t22, t23, t24, t25 = t2
        n0, n1, n2 = x - self.x, y - self.y, wrap(theta - self.theta)
        # S = P + R, symmetric (a b c / b d e / c e f): its inverse by cofactors.
        a, b, cc = t00 + rx, t01, t02
        d, e, f = t11 + rx, t12, t22 + rt
        k00, k01, k02 = d * f - e * e, cc * e - b * f, b * e - cc * d
        det = a * k00 + b * k01 + cc * k02
        if not (isfinite(det) and det > 0.0):
            return self, FixOutcome(False, math.inf)
        k00, k01, k02 = k00 / det, k01 / det, k02 / det
        k11, k12, k22 = (a * f - cc * cc) / det, (b * cc - a * e) / det, (a * d - b * b) / det
        w0 = k00 * n0 + k01 * n1 + k02 * n2  # w = S^-1 nu
        w1 = k01 * n0 + k11 * n1 + k12 * n2
        w2 = k02 * n0 + k12 * n1 + k22 * n2
        d2 = n0 * w0 + n1 * w1 + n2 * w2
        if not isfinite(d2):
            return self, FixOutcome(False, math.inf)
        if d2 > fp.fix_gate:
            return self, FixOutcome(False, d2)
        # G = C H' S^-1 (6x3), the correction G nu = C H' w.
        gain = []
        corr = []
        for h0, h1, h2, _, _, _ in c:
            gain.append(
                (
                    h0 * k00 + h1 * k01 + h2 * k02,
                    h0 * k01 + h1 * k11 + h2 * k12,
                    h0 * k02 + h1 * k12 + h2 * k22,
                )
            )
            corr.append(h0 * w0 + h1 * w1 + h2 * w2)
        (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = gain[0], gain[1], gain[2]
        (g30, g31, g32), (g40, g41, g42), (g50, g51, g52) = gain[3], gain[4], gain[5]
        # Joseph form, H = (I3 0): (A C) A' + G R G' = AC - (AC H' - G R) G', AC = C - G H C.
        m = []
        for (u0, u1, u2, u3, u4, u5), (h0, h1, h2) in zip(c, gain, strict=True):
            a0 = u0 - h0 * t00 - h1 * t10 - h2 * t20
            a1 = u1 - h0 * t01 - h1 * t11 - h2 * t21
            a2 = u2 - h0 * t02 - h1 * t12 - h2 * t22
            a3 = u3 - h0 * t03 - h1 * t13 - h2 * t23
            a4 = u4 - h0 * t04 - h1 * t14 - h2 * t24
            a5 = u5 - h0 * t05 - h1 * t15 - h2 * t25
            b0, b1, b2 = a0 - rx * h0, a1 - rx * h1, a2 - rt * h2
            m.append(
                (
                    a0 - b0 * g00 - b1 * g01 - b2 * g02,
                    a1 - b0 * g10 - b1 * g11 - b2 * g12,
                    a2 - b0 * g20 - b1 * g21 - b2 * g22,
                    a3 - b0 * g30 - b1 * g31 - b2 * g32,
                    a4 - b0 * g40 - b1 * g41 - b2 * g42,
                    a5 - b0 * g50 - b1 * g51 - b2 * g52,
                )
            )
        e0, e1, e2, e3, e4, e5 = corr
        st = (
            self.x + e0,
            self.y + e1,
            self.theta + e2,
            self.bias + e3,
            self.scale + e4,
            self.yaw + e5,
        )
        new = self._next(st, _symmetrised(m), self.still_since, self.rate_var, self.rate_n)
        if new is self:
            return self, FixOutcome(False, d2)
        return new, FixOutcome(True, d2, e0, e1, e2)

    # -- helpers -------------------------------------------------------------------------------

    def _next(
        self,
        st: tuple[float, float, float, float, float, float],
        cov: Cov,
        still_since: float | None,
        rate_var: float,
        rate_n: int,
    ) -> PoseEstimate:
        """The estimate with the state ``st`` (x, y, theta, bias, scale, yaw), covariance
        ``cov``, ``still_since``, ``rate_var`` and ``rate_n``; ``self`` if any of it is
        non-finite (an inf, a nan, or the sum of all of it overflows)."""
        # The rows' sums added in row order: ``sum(r0) + sum(r1) + ...`` (the same sum, but
        # for the sign of a zero).
        if not isfinite(sum(st) + sum(map(sum, cov))):
            return self
        new = _new(PoseEstimate)  # (as records.evolve: every field set, without __init__)
        d = new.__dict__
        d["x"], d["y"], d["theta"], d["bias"], d["scale"], d["yaw"] = st
        d["cov"], d["still_since"], d["rate_var"], d["rate_n"] = cov, still_since, rate_var, rate_n
        return new


_new = object.__new__


def _rows(cov: Cov) -> list[list[float]]:
    return [list(r) for r in cov]


def _symmetrised(m: Sequence[Sequence[float]]) -> Cov:
    """The 6x6 ``m`` symmetrised, ``(m_ij + m_ji) / 2``, its diagonal clipped at 0 (round-off)."""
    (
        (m00, m01, m02, m03, m04, m05),
        (m10, m11, m12, m13, m14, m15),
        (m20, m21, m22, m23, m24, m25),
        (m30, m31, m32, m33, m34, m35),
        (m40, m41, m42, m43, m44, m45),
        (m50, m51, m52, m53, m54, m55),
    ) = m
    m00, m11, m22 = 0.0 if m00 < 0.0 else m00, 0.0 if m11 < 0.0 else m11, 0.0 if m22 < 0.0 else m22
    m33, m44, m55 = 0.0 if m33 < 0.0 else m33, 0.0 if m44 < 0.0 else m44, 0.0 if m55 < 0.0 else m55
    s01, s02, s03 = 0.5 * (m01 + m10), 0.5 * (m02 + m20), 0.5 * (m03 + m30)
    s04, s05, s12 = 0.5 * (m04 + m40), 0.5 * (m05 + m50), 0.5 * (m12 + m21)
    s13, s14, s15 = 0.5 * (m13 + m31), 0.5 * (m14 + m41), 0.5 * (m15 + m51)
    s23, s24, s25 = 0.5 * (m23 + m32), 0.5 * (m24 + m42), 0.5 * (m25 + m52)
    s34, s35, s45 = 0.5 * (m34 + m43), 0.5 * (m35 + m53), 0.5 * (m45 + m54)
    return (
        (m00, s01, s02, s03, s04, s05),
        (s01, m11, s12, s13, s14, s15),
        (s02, s12, m22, s23, s24, s25),
        (s03, s13, s23, m33, s34, s35),
        (s04, s14, s24, s34, m44, s45),
        (s05, s15, s25, s35, s45, m55),
    )


def wrap(a: float) -> float:
    """``a`` wrapped to ``(-pi, pi]``, rad."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w <= -math.pi else w
