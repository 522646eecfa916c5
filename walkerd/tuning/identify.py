"""Identifying the model parameters the controller depends on from a logged walk.

**Model** (eq. (9) with the brake law (7)): with the measured handle force ``F`` (the true
push plus the sensor's offset ``F_off``), the commanded gains ``K`` and the wheel speeds
``th'`` from the encoders,

    m v' = F - F_off - (K_r th_r' + K_l th_l') / r,        I w' = b (K_l th_l' - K_r th_r') / r,

linear in ``(1/m, F_off/m)`` and in ``1/I`` with ``r``, ``b`` known (from the config).

**No differentiation.** Encoder counts are quantised (4096 per turn), so speeds are never
differentiated. The log is cut into *spans* of ``2 W`` encoder periods ``T``; the mean speed
over the second half minus the mean over the first half, ``dv``, is exactly the acceleration
weighted by a triangular kernel ``k`` (0 at the span's ends, 1 in its middle, integral
``W T``). Integrating the model against the same kernel gives, per span ``j``::

    dv_j = (1/m) P_j - (F_off/m) W T,
    P_j  = sum_i k_i (F_i T - (K_r,i dth_r,i + K_l,i dth_l,i) / r)
    dw_j = (1/I) Q_j,
    Q_j  = sum_i k_i b (K_l,i dth_l,i - K_r,i dth_r,i) / r

over the encoder steps ``i`` of the span (``dth``: count differences; ``F_i``: the force
interpolated at the step's midpoint; ``K_i``: the commanded gains time-averaged over the step,
each command applied ``latency`` after its timestamp). The spans do not overlap.

**Which data.** A step is used only when: the encoder frame arrived with no frame lost, a
force frame is fresh (valid, not saturated), a ``BrakeCommand`` is in force (``GUIDE`` or
``DAMP``; within its timeout), the brake node is not in its own fallback (``BrakeStatus``),
and neither wheel's torque reaches the command's torque limit. A span needs all its steps.

**Confidence intervals.** Ordinary least squares; covariance ``s^2 (X'X)^-1`` from the
residuals, inflated by ``(1 + rho) / (1 - rho)`` when the lag-1 autocorrelation ``rho`` of
the residuals (in time order) is positive; 95 % intervals ``+-1.96`` standard errors
(normal: at least :data:`MIN_SPANS` spans are required), with the delta method for ``m``,
``F_off`` and ``I``. Assumptions: the model holds (level floor, no slip, no friction
beyond the brakes), ``r`` and ``b`` are right, residuals are zero-mean with constant variance
and at most AR(1)-correlated, and the force noise is small against the force changes
(errors in ``P`` bias ``1/m`` toward zero).

**r from a straight line.** Pushed along a straight line of measured length ``L``, the wheel
radius is ``r = L / mean(wheel angles)``; its interval combines the length's uncertainty
with one count of quantisation. ``b`` would need a measured rotation, not a straight line.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_protocol import Protocol, Receiver
from walkerd.config import WalkerConfig
from walkerd.errors import WalkerdError
from walkerd.tuning.logs import BusLog

MIN_SPANS = 30
Z95 = 1.959963984540054


class IdentificationError(WalkerdError, ValueError):
    """Not enough usable data to identify (one line, for the command line)."""


@dataclass(frozen=True)
class Estimate:
    value: float
    se: float

    @property
    def ci95(self) -> tuple[float, float]:
        return self.value - Z95 * self.se, self.value + Z95 * self.se

    def as_dict(self) -> dict[str, Any]:
        lo, hi = self.ci95
        return {"value": self.value, "se": self.se, "ci95": [lo, hi]}


@dataclass
class Steps:
    """Per encoder step: time, duration, wheel-angle increments, gains, force, usability."""

    t: np.ndarray
    dt: np.ndarray
    dth_r: np.ndarray
    dth_l: np.ndarray
    K_r: np.ndarray
    K_l: np.ndarray
    F: np.ndarray
    ok: np.ndarray
    period: float
    reasons: dict[str, int]


def _intervals_true(t: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    out = np.zeros(t.shape, dtype=bool)
    for a, b in zip(starts, ends, strict=True):
        out |= (t >= a) & (t <= b)
    return out


def extract_steps(log: BusLog, cfg: WalkerConfig, proto: Protocol, latency: float = 1e-3) -> Steps:
    """Decode the log into encoder steps with the gains and force that acted on them."""
    enc, hf = proto.message("EncoderData"), proto.message("HandleForce")
    cmd, bs = proto.message("BrakeCommand"), proto.message("BrakeStatus")
    sig = enc.signal("counts_r")
    rad = 2 * math.pi / int(sig.attributes["CountsPerRev"])
    period = float(enc.cycle_time)  # type: ignore[arg-type]
    rx = Receiver(proto, node="PC")
    brx = Receiver(proto, node="BRAKE")
    modes = proto.enum("BrakeCommand", "mode")
    te, cr, cl, lost = [], [], [], []
    tf, ff = [], []
    tc, kr, kl, lim, usable = [], [], [], [], []
    fb_t, fb_on = [], []
    for f in log.frames:
        fid = f.frame_id
        if fid == enc.frame_id:
            fr = rx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh and not (fr.signals["fault_r"] or fr.signals["fault_l"]):
                te.append(f.t)
                cr.append(int(fr.signals["counts_r"]))
                cl.append(int(fr.signals["counts_l"]))
                lost.append(fr.lost)
        elif fid == hf.frame_id:
            fr = rx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh and fr.signals["valid"] and not fr.signals["saturated"]:
                tf.append(f.t)
                ff.append(float(fr.signals["force"]))
        elif fid == cmd.frame_id:
            fr = brx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh:
                mode = modes(fr.signals["mode"]).name
                tc.append(f.t + latency)
                g = (
                    (0.0, 0.0)
                    if mode == "RELEASE"
                    else (float(fr.signals["K_r"]), float(fr.signals["K_l"]))
                )
                kr.append(g[0])
                kl.append(g[1])
                lim.append(min(float(fr.signals["torque_limit"]), cfg.brake.torque_max_Nm))
                usable.append(mode in ("GUIDE", "DAMP", "RELEASE"))
        elif fid == bs.frame_id:
            fr = rx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh:
                fb_t.append(f.t)
                fb_on.append(bool(fr.signals["fallback_active"]))
    if len(te) < 3 or len(tf) < 2 or not tc:
        raise IdentificationError(
            "the log needs EncoderData, HandleForce and BrakeCommand frames "
            f"(has {len(te)}, {len(tf)}, {len(tc)} usable)"
        )
    te_a = np.array(te)
    d_r = np.array([sig.delta(b, a) for a, b in itertools.pairwise(cr)]) * rad
    d_l = np.array([sig.delta(b, a) for a, b in itertools.pairwise(cl)]) * rad
    t0, t1 = te_a[:-1], te_a[1:]
    n = t0.size
    ok = np.ones(n, dtype=bool)
    reasons: dict[str, int] = {}

    def drop(mask: np.ndarray, why: str) -> None:
        new = mask & ok
        if new.any():
            reasons[why] = reasons.get(why, 0) + int(new.sum())
        ok[mask] = False

    drop(np.array(lost[1:]) > 0, "encoder_frames_lost")
    drop(np.abs((t1 - t0) - period) > 0.5 * period, "encoder_timing")
    # Gains: time average of the piecewise-constant command over each step.
    tc_a, kr_a, kl_a = np.array(tc), np.array(kr), np.array(kl)
    Kr, Kl = np.zeros(n), np.zeros(n)
    known = np.zeros(n, dtype=bool)
    sub = 10
    for s in range(sub):
        ts = t0 + (t1 - t0) * (s + 0.5) / sub
        j = np.searchsorted(tc_a, ts, side="right") - 1
        have = j >= 0
        jj = np.maximum(j, 0)
        fresh = have & (ts - tc_a[jj] <= float(cmd.timeout))  # type: ignore[arg-type]
        fresh &= np.array(usable)[jj]
        Kr += np.where(fresh, kr_a[jj], 0.0) / sub
        Kl += np.where(fresh, kl_a[jj], 0.0) / sub
        known = fresh if s == 0 else (known & fresh)
    drop(~known, "no_brake_command")
    if fb_t:
        fb_t_a, fb_a = np.array(fb_t), np.array(fb_on)
        j = np.searchsorted(fb_t_a, t1, side="right") - 1
        jj = np.maximum(j, 0)
        drop((j < 0) | fb_a[jj], "brake_fallback")
        # A status older than its timeout says nothing; treat as unknown.
        drop(t1 - fb_t_a[jj] > float(bs.timeout), "brake_status_stale")  # type: ignore[arg-type]
    else:
        drop(np.ones(n, dtype=bool), "no_brake_status")
    mid = 0.5 * (t0 + t1)
    tf_a, ff_a = np.array(tf), np.array(ff)
    F = np.interp(mid, tf_a, ff_a)
    j = np.searchsorted(tf_a, mid)
    prev = tf_a[np.clip(j - 1, 0, tf_a.size - 1)]
    nxt = tf_a[np.clip(j, 0, tf_a.size - 1)]
    drop((j == 0) | (j >= tf_a.size) | (nxt - prev > float(hf.timeout)), "force_stale")  # type: ignore[arg-type]
    lim_a = np.array(lim)
    jc = np.maximum(np.searchsorted(tc_a, mid, side="right") - 1, 0)
    dt = t1 - t0
    torque = np.maximum(np.abs(Kr * d_r / dt), np.abs(Kl * d_l / dt))
    drop(torque >= 0.98 * lim_a[jc], "torque_saturated")
    return Steps(t0, dt, d_r, d_l, Kr, Kl, F, ok, period, reasons)


def spans(steps: Steps, W: int) -> list[int]:
    """Start indices of non-overlapping spans of ``2 W`` usable steps."""
    out, i, n = [], 0, steps.ok.size
    ok = steps.ok
    while i + 2 * W <= n:
        bad = np.flatnonzero(~ok[i : i + 2 * W])
        if bad.size:
            i += int(bad[-1]) + 1
            continue
        out.append(i)
        i += 2 * W
    return out


def _ols(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ beta
    n, p = X.shape
    s2 = float(res @ res) / (n - p)
    rho = float(np.corrcoef(res[:-1], res[1:])[0, 1]) if n > 3 and res.std() > 0 else 0.0
    infl = (1 + rho) / (1 - rho) if 0 < rho < 1 else 1.0
    cov = s2 * infl * np.linalg.inv(X.T @ X)
    return (
        beta,
        cov,
        {"residual_rms": math.sqrt(s2), "residual_lag1_autocorr": rho, "variance_inflation": infl},
    )


def identify(steps: Steps, cfg: WalkerConfig, W: int) -> dict[str, Any]:
    """Least-squares estimates of ``m``, ``F_off`` and ``I`` (module docstring)."""
    r, b = cfg.robot.r, cfg.robot.b
    starts = spans(steps, W)
    if len(starts) < MIN_SPANS:
        raise IdentificationError(
            f"only {len(starts)} usable spans of {2 * W * steps.period:.2f} s (need "
            f"{MIN_SPANS}): log more pushing and coasting, or use a shorter --window"
        )
    s = np.arange(2 * W)
    k = np.where(s < W, (s + 0.5) / W, (2 * W - s - 0.5) / W)
    sign = np.where(s < W, -1.0, 1.0)
    WT = W * steps.period
    rows_v, rows_w, yv, yw, tt = [], [], [], [], []
    for a in starts:
        sl = slice(a, a + 2 * W)
        dr, dl = steps.dth_r[sl], steps.dth_l[sl]
        Kr, Kl, F, dt = steps.K_r[sl], steps.K_l[sl], steps.F[sl], steps.dt[sl]
        yv.append(r * float(sign @ (dr + dl)) / (2 * WT))
        yw.append(r * float(sign @ (dr - dl)) / (2 * b * WT))
        rows_v.append([float(k @ (F * dt - (Kr * dr + Kl * dl) / r)), -WT])
        rows_w.append([float(k @ (b * (Kl * dl - Kr * dr) / r))])
        tt.append(float(steps.t[a]))
    Xv, Yv = np.array(rows_v), np.array(yv)
    Xw, Yw = np.array(rows_w), np.array(yw)
    for X, what in ((Xv, "translation"), (Xw, "yaw")):
        if np.linalg.matrix_rank(X) < X.shape[1] or np.abs(X).max() == 0:
            raise IdentificationError(f"the {what} data carry no information (no excitation)")
    bv, cv, qv = _ols(Xv, Yv)
    bw, cw, qw = _ols(Xw, Yw)
    a_, c_ = bv
    if a_ <= 0 or bw[0] <= 0:
        raise IdentificationError(
            "the fit gives a non-positive mass or inertia: the model does not fit this log"
        )
    m = 1.0 / a_
    g_m = np.array([-1.0 / a_**2, 0.0])
    off = c_ / a_
    g_off = np.array([-c_ / a_**2, 1.0 / a_])
    I = 1.0 / bw[0]
    return {
        "m": Estimate(m, math.sqrt(g_m @ cv @ g_m)),
        "force_offset_N": Estimate(off, math.sqrt(g_off @ cv @ g_off)),
        "I": Estimate(I, math.sqrt(cw[0, 0]) / bw[0] ** 2),
        "spans": len(starts),
        "span_s": 2 * WT,
        "translation": {**qv, "y": Yv.tolist(), "yhat": (Xv @ bv).tolist(), "t": tt},
        "yaw": {**qw, "y": Yw.tolist(), "yhat": (Xw @ bw).tolist(), "t": tt},
        "steps_used": int(sum(2 * W for _ in starts)),
        "steps_total": int(steps.ok.size),
        "steps_excluded": steps.reasons,
    }


def wheel_radius(
    steps: Steps, length_m: float, length_sd_m: float, counts_per_rev: int
) -> Estimate:
    """``r`` from a straight push of measured length (module docstring)."""
    theta = 0.5 * (steps.dth_r.sum() + steps.dth_l.sum())
    if theta <= 0:
        raise IdentificationError("the wheels did not turn forward in the straight-line log")
    r = length_m / theta
    q = 2 * math.pi / counts_per_rev
    se = r * math.hypot(length_sd_m / length_m, q / theta)
    return Estimate(r, se)
