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

from walkerd.control.records import evolve

Pose = tuple[float, float, float]
Cov = tuple[tuple[float, ...], ...]
"""A 6x6 covariance, rows of the state (x, y, theta, bias, scale, yaw)."""
_Sparse = Sequence[tuple[int, Sequence[tuple[int, float]]]]
"""The entries of ``F - I``: per row ``i``, its ``(column j, value)``."""

N = 6
IX, IY, ITH, IB, IS, IK = range(N)
_UPPER = tuple((i, j) for i in range(N) for j in range(i + 1, N))
"""The entries ``(i, j)`` above the diagonal, row by row."""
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
        if not (
            math.isfinite(ds) and math.isfinite(dtheta) and math.isfinite(t)
        ) or not math.isfinite(turned):
            return self
        if abs(ds) < STILL_EPS and abs(dtheta) < STILL_EPS:
            still = t if self.still_since is None else self.still_since
        else:
            still = None
        dsc = ds * (1.0 + self.scale)
        if gyro_heading:
            dth = 0.0
            mid = self.theta - 0.5 * turned
        else:
            dth = dtheta + self.yaw * ds
            mid = self.theta + 0.5 * dth
        c, s = math.cos(mid), math.sin(mid)
        mx, my = dsc * c, dsc * s
        # F = I + these entries: d x'/d (theta, scale[, yaw]), d y'/..., d theta'/d yaw.
        if gyro_heading:
            f: _Sparse = ((IX, ((ITH, -my), (IS, ds * c))), (IY, ((ITH, mx), (IS, ds * s))))
        else:
            h = 0.5 * ds
            f = (
                (IX, ((ITH, -my), (IS, ds * c), (IK, -h * my))),
                (IY, ((ITH, mx), (IS, ds * s), (IK, h * mx))),
                (ITH, ((IK, ds),)),
            )
        m = _transform(self.cov, f)
        q = fp.odo_scale_sigma * ds  # the distance's random error, along (c, s)
        _add_outer(m, (IX, IY), (c, s), q * q)
        if not gyro_heading:  # the heading's random walk, with its share of the position
            _add_outer(
                m,
                (IX, IY, ITH),
                (-0.5 * my, 0.5 * mx, 1.0),
                fp.odo_yaw_sigma * fp.odo_yaw_sigma * abs(ds),
            )
        st = (self.x + mx, self.y + my, self.theta + dth, self.bias, self.scale, self.yaw)
        return self._next(st, m, still)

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
        if not (math.isfinite(rate) and math.isfinite(dt) and math.isfinite(t)) or dt < 0.0:
            return self
        if standing is None:
            standing = self.still_since is not None and t - self.still_since >= fp.still_s
        m = _rows(self.cov)
        m[IB][IB] += fp.bias_walk * fp.bias_walk * dt
        noise2 = max(fp.gyro_noise * fp.gyro_noise, self.rate_var)
        if standing:
            r = noise2
            s = m[IB][IB] + r
            nu = rate - self.bias
            if s > 0.0 and (nu * nu <= ZERO_RATE_GATE * s or abs(nu) <= TURN_RATE_MIN):
                # Joseph form for H = e_bias: C - k cb' - cb k' + (cb_bias + r) k k'.
                cb = [row[IB] for row in m]
                k = [v / s for v in cb]
                m = [
                    [
                        cij - ki * cbj - cbi * kj + s * ki * kj
                        for cij, cbj, kj in zip(ci, cb, k, strict=True)
                    ]
                    for ci, cbi, ki in zip(m, cb, k, strict=True)
                ]
                st = [v + ki * nu for v, ki in zip(self._state(), k, strict=True)]
                n = min(self.rate_n + 1, RATE_WINDOW)
                var = self.rate_var + (nu * nu - self.rate_var) / n
                out = self._next(st, m, self.still_since)
                if out is self:
                    return self
                return evolve(out, rate_var=var, rate_n=n)
        m = _transform(m, ((ITH, ((IB, -dt),)),))
        q = math.sqrt(noise2) * dt
        m[ITH][ITH] += q * q
        st = list(self._state())
        st[ITH] += (rate - self.bias) * dt
        return self._next(st, m, self.still_since)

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
        if not all(map(math.isfinite, (x, y, theta, sigma_xy, sigma_theta))):
            return self, FixOutcome(False, math.nan)
        sxy, sth = max(abs(sigma_xy), SIGMA_FLOOR), max(abs(sigma_theta), SIGMA_FLOOR)
        r = (sxy * sxy, sxy * sxy, sth * sth)
        c = self.cov
        nu = (x - self.x, y - self.y, wrap(theta - self.theta))
        # S = P + R, symmetric (a b c / b d e / c e f): its inverse by cofactors.
        a, b, cc = c[0][0] + r[0], c[0][1], c[0][2]
        d, e, f = c[1][1] + r[1], c[1][2], c[2][2] + r[2]
        k00, k01, k02 = d * f - e * e, cc * e - b * f, b * e - cc * d
        det = a * k00 + b * k01 + cc * k02
        if not (math.isfinite(det) and det > 0.0):
            return self, FixOutcome(False, math.inf)
        k00, k01, k02 = k00 / det, k01 / det, k02 / det
        k11, k12, k22 = (a * f - cc * cc) / det, (b * cc - a * e) / det, (a * d - b * b) / det
        n0, n1, n2 = nu
        w0 = k00 * n0 + k01 * n1 + k02 * n2  # w = S^-1 nu
        w1 = k01 * n0 + k11 * n1 + k12 * n2
        w2 = k02 * n0 + k12 * n1 + k22 * n2
        d2 = n0 * w0 + n1 * w1 + n2 * w2
        if not math.isfinite(d2):
            return self, FixOutcome(False, math.inf)
        if d2 > fp.fix_gate:
            return self, FixOutcome(False, d2)
        # G = C H' S^-1 (6x3), the correction G nu = C H' w.
        gain = [
            (
                h0 * k00 + h1 * k01 + h2 * k02,
                h0 * k01 + h1 * k11 + h2 * k12,
                h0 * k02 + h1 * k12 + h2 * k22,
            )
            for h0, h1, h2, *_ in c
        ]
        corr = [row[0] * w0 + row[1] * w1 + row[2] * w2 for row in c]
        # Joseph form, H = (I3 0): (A C) A' + G R G' = AC - (AC H' - G R) G', AC = C - G H C.
        t0, t1, t2 = c[0], c[1], c[2]
        m = []
        for ci, (g0, g1, g2) in zip(c, gain, strict=True):
            ac = [
                u - g0 * u0 - g1 * u1 - g2 * u2
                for u, u0, u1, u2 in zip(ci, t0, t1, t2, strict=True)
            ]
            b0, b1, b2 = ac[0] - r[0] * g0, ac[1] - r[1] * g1, ac[2] - r[2] * g2
            m.append(
                [u - b0 * h0 - b1 * h1 - b2 * h2 for u, (h0, h1, h2) in zip(ac, gain, strict=True)]
            )
        st = [v + dv for v, dv in zip(self._state(), corr, strict=True)]
        new = self._next(st, m, self.still_since)
        if new is self:
            return self, FixOutcome(False, d2)
        return new, FixOutcome(True, d2, corr[0], corr[1], corr[2])

    # -- helpers -------------------------------------------------------------------------------

    def _next(
        self, st: Sequence[float], m: list[list[float]], still_since: float | None
    ) -> PoseEstimate:
        """The estimate with the state ``st`` (x, y, theta, bias, scale, yaw), covariance
        ``m`` (symmetrised in place, its diagonal clipped at 0) and ``still_since``; ``self``
        if any of it is non-finite."""
        for i, row in enumerate(m):
            if row[i] < 0.0:
                row[i] = 0.0
        for i, j in _UPPER:
            ri, rj = m[i], m[j]
            ri[j] = rj[i] = 0.5 * (ri[j] + rj[i])
        if not math.isfinite(sum(st) + sum(map(sum, m))):  # an inf, a nan, or an overflow
            return self
        x, y, theta, bias, scale, yaw = st
        cov = tuple(map(tuple, m))
        return PoseEstimate(
            x, y, theta, bias, scale, yaw, cov, still_since, self.rate_var, self.rate_n
        )

    def _state(self) -> tuple[float, float, float, float, float, float]:
        return (self.x, self.y, self.theta, self.bias, self.scale, self.yaw)


def _rows(cov: Cov) -> list[list[float]]:
    return [list(r) for r in cov]


def _transform(c: Sequence[Sequence[float]], f: _Sparse) -> list[list[float]]:
    """``F C F'`` for ``F = I + f`` (sparse): the row operations (``F C``), then the column
    ones (``(F C) F'``), each entry the sum in the order of ``f``'s terms; a new matrix
    (``c``, rows of lists or a :data:`Cov`, is not changed)."""
    m = [list(r) for r in c]
    for i, terms in f:  # (each row operation with ``c``'s rows as they were)
        row = m[i]
        for j, a in terms:
            row = [u + a * v for u, v in zip(row, c[j], strict=True)]
        m[i] = row
    cols = [i for i, _ in f]
    for row in m:
        new = []
        for i, terms in f:  # (from the row as it was: it is written after)
            v = row[i]
            for j, a in terms:
                v += a * row[j]
            new.append(v)
        for i, v in zip(cols, new, strict=True):
            row[i] = v
    return m


def _add_outer(m: list[list[float]], idx: Sequence[int], g: Sequence[float], q: float) -> None:
    """``m += q g g'`` on the rows and columns ``idx``, in place."""
    for a, ga in zip(idx, g, strict=True):
        row, qa = m[a], q * ga
        for b, gb in zip(idx, g, strict=True):
            row[b] += qa * gb


def wrap(a: float) -> float:
    """``a`` wrapped to ``(-pi, pi]``, rad."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w <= -math.pi else w
