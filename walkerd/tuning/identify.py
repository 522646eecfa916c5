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
with one count of quantisation. Each wheel's radius, the half track ``b`` (from a turn
measured by the gyro, or pose fixes) and the brakes' gains and lag are the calibration's
(:mod:`walkerd.tuning.calibration`, ``walker-identify --calibrate``).

**Optional.** With ``model_required=False`` (``walker-identify`` calibrating: a calibration
log is usually too short for ``m`` and ``I``), a log that does not allow the fit gives
``m``, ``I``, ``force_offset_N`` as None and the reason in ``model_refused``.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from firmware_protocol import MessageDef, Protocol, Receiver
from walkerd.config import WalkerConfig
from walkerd.errors import WalkerdError
from walkerd.io.atomic import write_text
from walkerd.io.files import null_nonfinite
from walkerd.tuning.logs import (
    REORDER_WINDOW_S,
    BusLog,
    find_gaps,
    format_gaps,
    format_reordering,
    gap_summary,
    read_log,
)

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


@dataclass
class _Frames:
    """A log's usable frames, decoded: encoder counts (``te``, ``cr``, ``cl``, ``lost``),
    forces (``tf``, ``ff``), brake commands (``tc`` with the latency, gains ``kr``, ``kl``,
    torque limit ``lim``, ``usable`` mode) and the brake node's fallback (``fb_t``,
    ``fb_on``)."""

    te: list[float] = field(default_factory=list)
    cr: list[int] = field(default_factory=list)
    cl: list[int] = field(default_factory=list)
    lost: list[int] = field(default_factory=list)
    tf: list[float] = field(default_factory=list)
    ff: list[float] = field(default_factory=list)
    tc: list[float] = field(default_factory=list)
    kr: list[float] = field(default_factory=list)
    kl: list[float] = field(default_factory=list)
    lim: list[float] = field(default_factory=list)
    usable: list[bool] = field(default_factory=list)
    fb_t: list[float] = field(default_factory=list)
    fb_on: list[bool] = field(default_factory=list)


def _decode(log: BusLog, cfg: WalkerConfig, proto: Protocol, latency: float) -> _Frames:
    """The usable frames of ``log`` (module docstring, *Which data*), in log order."""
    enc, hf = proto.message("EncoderData"), proto.message("HandleForce")
    cmd, bs = proto.message("BrakeCommand"), proto.message("BrakeStatus")
    rx = Receiver(proto, node="PC")
    brx = Receiver(proto, node="BRAKE")
    modes = proto.enum("BrakeCommand", "mode")
    d = _Frames()
    for f in log.frames:
        fid = f.frame_id
        if fid == enc.frame_id:
            fr = rx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh and not (fr.signals["fault_r"] or fr.signals["fault_l"]):
                d.te.append(f.t)
                d.cr.append(int(fr.signals["counts_r"]))
                d.cl.append(int(fr.signals["counts_l"]))
                d.lost.append(fr.lost)
        elif fid == hf.frame_id:
            fr = rx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh and fr.signals["valid"] and not fr.signals["saturated"]:
                d.tf.append(f.t)
                d.ff.append(float(fr.signals["force"]))
        elif fid == cmd.frame_id:
            fr = brx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh:
                mode = modes(int(fr.signals["mode"])).name
                d.tc.append(f.t + latency)
                g = (
                    (0.0, 0.0)
                    if mode == "RELEASE"
                    else (float(fr.signals["K_r"]), float(fr.signals["K_l"]))
                )
                d.kr.append(g[0])
                d.kl.append(g[1])
                d.lim.append(min(float(fr.signals["torque_limit"]), cfg.brake.torque_max_Nm))
                d.usable.append(mode in ("GUIDE", "DAMP", "RELEASE"))
        elif fid == bs.frame_id:
            fr = rx.decode(fid, f.data, timestamp=f.t)
            if fr.fresh:
                d.fb_t.append(f.t)
                d.fb_on.append(bool(fr.signals["fallback_active"]))
    return d


class _Usable:
    """Which steps are usable, and how many each reason excluded first."""

    def __init__(self, n: int) -> None:
        self.ok = np.ones(n, dtype=bool)
        self.reasons: dict[str, int] = {}

    def drop(self, mask: np.ndarray, why: str) -> None:
        """Exclude the steps of ``mask``; count those not excluded before under ``why``."""
        new = mask & self.ok
        if new.any():
            self.reasons[why] = self.reasons.get(why, 0) + int(new.sum())
        self.ok[mask] = False


def _commanded_gains(
    t0: np.ndarray, t1: np.ndarray, d: _Frames, timeout: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time average of the piecewise-constant commanded gains over each step, and whether a
    usable command was in force throughout it."""
    tc_a, kr_a, kl_a = np.array(d.tc), np.array(d.kr), np.array(d.kl)
    n = t0.size
    Kr, Kl = np.zeros(n), np.zeros(n)
    known = np.zeros(n, dtype=bool)
    sub = 10
    for s in range(sub):
        ts = t0 + (t1 - t0) * (s + 0.5) / sub
        j = np.searchsorted(tc_a, ts, side="right") - 1
        have = j >= 0
        jj = np.maximum(j, 0)
        fresh = have & (ts - tc_a[jj] <= timeout)
        fresh &= np.array(d.usable)[jj]
        Kr += np.where(fresh, kr_a[jj], 0.0) / sub
        Kl += np.where(fresh, kl_a[jj], 0.0) / sub
        known = fresh if s == 0 else (known & fresh)
    return Kr, Kl, known


def _drop_brake_fallback(u: _Usable, t1: np.ndarray, d: _Frames, status: MessageDef) -> None:
    """Exclude the steps that end with the brake node in its fallback, or with no fresh
    ``BrakeStatus`` (``status``: its message)."""
    if d.fb_t:
        fb_t_a, fb_a = np.array(d.fb_t), np.array(d.fb_on)
        j = np.searchsorted(fb_t_a, t1, side="right") - 1
        jj = np.maximum(j, 0)
        u.drop((j < 0) | fb_a[jj], "brake_fallback")
        # A status older than its timeout says nothing; treat as unknown.
        stale = t1 - fb_t_a[jj] > status.timeout_s
        u.drop(stale, "brake_status_stale")
    else:
        u.drop(np.ones(t1.size, dtype=bool), "no_brake_status")


def _force(mid: np.ndarray, d: _Frames, timeout: float) -> tuple[np.ndarray, np.ndarray]:
    """The force interpolated at each step's midpoint, and where it is stale (no force frame
    on one side, or the frames around it further apart than ``timeout``)."""
    tf_a, ff_a = np.array(d.tf), np.array(d.ff)
    F = np.interp(mid, tf_a, ff_a)
    j = np.searchsorted(tf_a, mid)
    prev = tf_a[np.clip(j - 1, 0, tf_a.size - 1)]
    nxt = tf_a[np.clip(j, 0, tf_a.size - 1)]
    return F, (j == 0) | (j >= tf_a.size) | (nxt - prev > timeout)


def _saturated(
    mid: np.ndarray,
    dt: np.ndarray,
    wheels: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    d: _Frames,
) -> np.ndarray:
    """The steps where either wheel's torque ``K dth / dt`` reaches 98 % of the torque limit
    of the command in force (``wheels``: ``K_r, K_l, dth_r, dth_l``)."""
    Kr, Kl, d_r, d_l = wheels
    tc_a, lim_a = np.array(d.tc), np.array(d.lim)
    jc = np.maximum(np.searchsorted(tc_a, mid, side="right") - 1, 0)
    torque = np.maximum(np.abs(Kr * d_r / dt), np.abs(Kl * d_l / dt))
    return torque >= 0.98 * lim_a[jc]


def extract_steps(log: BusLog, cfg: WalkerConfig, proto: Protocol, latency: float = 1e-3) -> Steps:
    """Decode the log into encoder steps with the gains and force that acted on them."""
    enc = proto.message("EncoderData")
    sig = enc.signal("counts_r")
    rad = 2 * math.pi / int(sig.attributes["CountsPerRev"])
    period = enc.period_s
    d = _decode(log, cfg, proto, latency)
    if len(d.te) < 3 or len(d.tf) < 2 or not d.tc:
        raise IdentificationError(
            "the log needs EncoderData, HandleForce and BrakeCommand frames "
            f"(has {len(d.te)}, {len(d.tf)}, {len(d.tc)} usable)"
        )
    te_a = np.array(d.te)
    d_r = np.array([sig.delta(b, a) for a, b in itertools.pairwise(d.cr)]) * rad
    d_l = np.array([sig.delta(b, a) for a, b in itertools.pairwise(d.cl)]) * rad
    t0, t1 = te_a[:-1], te_a[1:]
    u = _Usable(t0.size)
    u.drop(np.array(d.lost[1:]) > 0, "encoder_frames_lost")
    u.drop(np.abs((t1 - t0) - period) > 0.5 * period, "encoder_timing")
    cmd_timeout = proto.message("BrakeCommand").timeout_s
    Kr, Kl, known = _commanded_gains(t0, t1, d, cmd_timeout)
    u.drop(~known, "no_brake_command")
    _drop_brake_fallback(u, t1, d, proto.message("BrakeStatus"))
    mid = 0.5 * (t0 + t1)
    F, stale = _force(mid, d, proto.message("HandleForce").timeout_s)
    u.drop(stale, "force_stale")
    dt = t1 - t0
    u.drop(_saturated(mid, dt, (Kr, Kl, d_r, d_l), d), "torque_saturated")
    return Steps(t0, dt, d_r, d_l, Kr, Kl, F, u.ok, period, u.reasons)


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
            f"{MIN_SPANS}): log more pushing and coasting, or use a shorter --span-s"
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


def identify_log(
    path: str | Path,
    cfg: WalkerConfig,
    proto: Protocol,
    *,
    span_s: float = 1.0,
    latency: float = 1e-3,
    straight: Path | None = None,
    length: float | None = None,
    length_sd: float = 0.01,
    model_required: bool = True,
    reorder_window_s: float = REORDER_WINDOW_S,
    stdin: TextIO | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Identify from the log at ``path`` with spans of about ``span_s`` seconds (and ``r``
    from the ``straight`` log of measured ``length``): the result (``walker-identify --help``)
    and the two fits (``translation``, ``yaw``: residuals, observations and predictions; empty
    when ``model_required`` is False and the log does not allow the fit: module docstring).
    ``path`` ``-`` reads a candump log from ``stdin``; frames logged out of order by up to
    ``reorder_window_s`` (s) are sorted (:func:`walkerd.tuning.logs.read_log`)."""
    log = read_log(path, proto, reorder_window_s=reorder_window_s, stdin=stdin)
    res: dict[str, Any] | None = None
    steps: Steps | None = None
    refused = None
    try:
        steps = extract_steps(log, cfg, proto, latency=latency)
        W = max(1, round(span_s / 2 / steps.period))
        res = identify(steps, cfg, W)
    except IdentificationError as exc:
        if model_required:
            raise
        refused = str(exc)
    r_est = None
    if straight is not None:
        assert length is not None
        sl = read_log(straight, proto, reorder_window_s=reorder_window_s)
        try:
            st2 = extract_steps(sl, cfg, proto, latency=latency)
            cpr = int(proto.message("EncoderData").signal("counts_r").attributes["CountsPerRev"])
            r_est = wheel_radius(st2, length, length_sd, cpr)
        except IdentificationError:
            if model_required:
                raise
    fits: dict[str, Any] = {}
    if res is not None:
        fits = {k: res.pop(k) for k in ("translation", "yaw")}
        model: dict[str, Any] = {
            **{k: res[k].as_dict() for k in ("m", "I", "force_offset_N")},
            **{k: res[k] for k in ("spans", "span_s", "steps_used", "steps_total")},
            "steps_excluded": res["steps_excluded"],
            **{
                k: {
                    q: v[q]
                    for q in ("residual_rms", "residual_lag1_autocorr", "variance_inflation")
                }
                for k, v in fits.items()
            },
        }
    else:
        model = {
            "m": None,
            "I": None,
            "force_offset_N": None,
            "spans": 0,
            "span_s": span_s,
            "steps_used": 0,
            "steps_total": int(steps.ok.size) if steps is not None else 0,
            "steps_excluded": steps.reasons if steps is not None else {},
            "translation": None,
            "yaw": None,
            "model_refused": refused,
        }
    gaps = find_gaps(log, proto)
    out: dict[str, Any] = {
        "log": log.describe(),
        **{k: model[k] for k in ("m", "I", "force_offset_N")},
        "r": r_est.as_dict() if r_est else None,
        **{k: v for k, v in model.items() if k not in ("m", "I", "force_offset_N")},
        "gaps": gap_summary(gaps),
        "gap_details": [g.as_dict() for g in gaps],
        "config": {"r": cfg.robot.r, "b": cfg.robot.b},
    }
    return out, fits


def fragment(result: dict[str, Any], source: str) -> str:
    """The estimates as a walkerd config fragment (robot section), intervals as comments."""

    def line(key: str, unit: str) -> str:
        e = result[key]
        lo, hi = e["ci95"]
        return f"  {key}: {e['value']:.6g}    # {unit}, 95 % CI [{lo:.6g}, {hi:.6g}]\n"

    text = (
        f"# walker-identify {source}: least-squares estimates from {result['spans']} "
        f"spans of {result['span_s']:g} s\n# (docs/tuning.md); merge into walkerd.yaml.\n"
        "robot:\n" + line("m", "kg") + line("I", "kg m^2")
    )
    if result.get("r"):
        text += line("r", "m")
    off = result["force_offset_N"]
    lo, hi = off["ci95"]
    text += (
        f"# force-sensor offset: {off['value']:.4g} N (95 % CI [{lo:.4g}, {hi:.4g}]): the "
        "sensor reads this at zero force.\n# walkerd has no key for it: tare the force "
        "node (or subtract it there).\n"
    )
    return text


def write_outputs(
    result: dict[str, Any],
    fits: dict[str, Any],
    source: str,
    out: Path | None,
    fragment_path: Path | None,
    plots: bool,
) -> None:
    """``identify.json`` and (``plots``) ``identify.png`` into ``out``, and the config
    fragment to ``fragment_path`` (each if not None; no plot and no fragment without the
    estimates of ``m`` and ``I``). Raises ``OSError``."""
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_text(
            out / "identify.json",
            json.dumps(null_nonfinite(result), indent=2, allow_nan=False) + "\n",
        )
        if plots and fits:
            from walkerd.tuning.plots import identify_plot

            identify_plot(fits, out, result)
    if fragment_path is not None and result.get("m"):
        write_text(fragment_path, fragment(result, source))


def format_result(result: dict[str, Any], source: str, verbose: bool = False) -> str:
    """The printed result: spans, the estimates with their intervals, the frames sorted back
    into time order, the gaps per message (each gap with ``verbose``; times from the log's
    first frame)."""
    if result.get("m"):
        lines = [
            f"{source}: {result['spans']} spans of {result['span_s']:g} s "
            f"({result['steps_used']} of {result['steps_total']} encoder steps)"
        ]
    else:
        lines = [f"{source}: m, I and the force offset not estimated: {result['model_refused']}"]
    for k, unit in (("m", "kg"), ("I", "kg m^2"), ("force_offset_N", "N"), ("r", "m")):
        e = result[k]
        if e:
            lines.append(
                f"  {k:<15} {e['value']:10.5g} {unit:<7} 95 % CI "
                f"[{e['ci95'][0]:.5g}, {e['ci95'][1]:.5g}]"
            )
    lines.extend(format_reordering(result["log"]))
    lines.extend(
        format_gaps(result["gaps"], result["gap_details"] if verbose else None, note=" (excluded)")
    )
    return "\n".join(lines)
