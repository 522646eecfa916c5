"""Calibrating the walker from logged walks: the effective wheel radii ``r_r``, ``r_l`` and
half track ``b`` (odometry), each brake's torque per commanded gain ``brake_gain_r``,
``brake_gain_l`` and the brake servos' lag ``brake_lag_s``, each with a 95 % interval, as the
``calibration`` section of the config (:class:`walkerd.config.CalibrationConfig`).

``walker-identify LOG --calibration-out FILE`` and :func:`calibrate_in_rig` (the simulator
suite's calibration of a scenario's walker) run the same estimators (:func:`calibrate`) on
the frames of a CAN log. Each estimate is made from what the logs hold, or refused with the
reason (:attr:`Calibration.refused`); the others are still made.

**Data.** Wheel angles from ``EncoderData`` (counts accumulated and wrapped by the node, so a
lost frame loses no angle; a frame flagging an encoder fault is dropped), the commanded gains
from ``BrakeCommand`` (applied ``latency`` after their timestamp; ``RELEASE`` is zero gain,
``HOLD`` unknown), the brake node's reported torques, mode and fallback from ``BrakeStatus``,
the yaw rate from ``ImuData`` (valid and not saturated), pose fixes from ``PoseFix`` (their
stated sigmas plus the DBC quantisation). The walker is *standing* while neither wheel's
count changes for ``estimator.still_s`` (config); *segments* are the motions between two
standing periods, cut at the middle of each standing period (or at the log's ends).

**Radii from a straight push of measured length** ``L`` (``--distance-m``). Both wheels roll
the same ground distance on a straight line; over a path whose heading changed by ``dth``
(gyro, bias removed; 0 without a gyro) the right wheel rolls ``L + b dth`` and the left
``L - b dth``, so ``r_r = (L + b dth) / phi_r``, ``r_l = (L - b dth) / phi_l`` with ``phi``
the net wheel angles over the log. Assumptions: the push is straight (``|dth| <= 0.2`` rad,
else refused: a chord is not the arc), ``L`` is the distance between the rear-axle centre's
start and end points, with standard uncertainty ``--length-sd``; one count of quantisation
at each end (``q^2 / 6``) and the gyro's ``dth`` uncertainty are added.

**Half track from a turn measured by the gyro.** Over each segment ``k``, ``2 b dth_k = r_r
dphi_r,k - r_l dphi_l,k``; ``b`` is the least-squares fit over the segments, ``dth_k`` the
gyro's integral (trapezoid) minus the bias times the segment's length. The bias is the mean
yaw rate over the standing periods of the same log (constant over the log: an assumption),
its uncertainty the standing samples' scatter over their number. The radii are the
calibrated ones (the straight push, or the pose fixes), else the config's
(``calibration.r_r``/``r_l`` if set, else ``robot.r``; the method says which). Needs at least
:data:`MIN_TURN_RAD` of heading change in some segment and a standing period to learn the
bias. The interval propagates the radii's, the bias's, the gyro's white noise (``sigma^2 P
T`` over a segment of length ``T``, period ``P``) and the counts' quantisation (delta method).

**Geometry from pose fixes.** Dead reckoning from the wheel angles with ``(r_r, r_l, b)``
from each log's first fix, fitted to every fix by Gauss-Newton on the residuals weighted by
the fixes' sigmas (``x``, ``y``, ``theta``; the pose between encoder frames interpolated);
the covariance ``(J'J)^-1`` scaled up by the reduced chi-square when it is above 1. The radii
need :data:`MIN_FIX_TRAVEL_M` of travel between fixes, ``b`` :data:`MIN_TURN_RAD` of heading
change; a parameter not determined to :data:`MAX_FIX_REL_SE` is refused. Used for the radii
without ``--distance-m`` (or when the straight push is refused), for ``b`` without a gyro
turn (with the straight push's radii, when there are, held: their uncertainty is not
propagated). Assumption: the fixes are taken at
their frames' timestamps (no localiser latency) and their errors are independent.

**Brake gain and lag.** The reported torque of each wheel (``BrakeStatus``, positive against
forward rolling) against the commanded gain ``K`` (on a 1 ms grid) with a first-order lag of
time constant ``T`` on it (the servo positions the brake: ``y = g * lag_T[K] * om``, as
:mod:`walkerd.sim.plant` models it; the exact discretisation for a gain held over each
millisecond) times the wheel speed ``om`` at the sample. ``om`` is the wheel angle's
(linear between encoder frames) centred difference over ``+-w`` and ``+-2 w`` combined by
Richardson's extrapolation, ``(4 D(w) - D(2 w)) / 3`` with ``2 w`` :data:`SPEED_HALF_S`: the
counts' quantisation differentiated over one encoder period would be noise in the regressor
(biasing the gains low), a plain average over the window would bias them by the speed's
curvature. The encoder data may lag the torques (a transport delay ``d``: the encoder frame
of ``t + d`` carries the angle at ``t``); ``d`` is fitted too, a nuisance, over
:data:`DELAY_MIN_S` to :data:`DELAY_MAX_S`. For every ``T`` of a grid (0 and 48 values from
5 ms to 3 s, geometric) and every ``d`` (5 ms steps) the gains ``g_r``, ``g_l`` are least
squares through the origin; the ``(T, d)`` with the least residual sum of squares (both
wheels) wins, and the grids are refined around it (1 ms steps of ``d``; 21 values of ``T``
between its neighbours, then over the interval found, until the interval spans several grid
steps), the values by parabolas through the best points of the profiles and their
neighbours. (A lag on the torque demand, ``g * lag_T[K om]``, is not fitted: it would also
smooth the speed's noise and so favour a spurious small lag.) Interval of ``T``: where its
profile (the least residual sum of squares over ``d`` at each ``T``) stays within ``3.84 s^2
(1 + rho) / (1 - rho)`` of its minimum (``s^2`` the residual variance, ``rho`` its lag-1
autocorrelation when positive), refused when it reaches the grid's end (the lag is not
determined: command gain steps), widened in quadrature by ``1.96`` :data:`DELAY_RESOLUTION_S`
(the timing's resolution). The gains' intervals combine their least-squares standard
errors (the same inflation), their change along ``T`` and ``d`` over those's uncertainties
(``d``'s at least :data:`DELAY_RESOLUTION_S`), and, as a systematic uncertainty of the
speed's reconstruction, their change when the speeds are taken over half the window. A sample
is used only when the node reports ``GUIDE`` or ``DAMP`` with no fallback and no servo fault,
a command is in force, neither torque is within 3 % of the torque limit, the commands were
known for :data:`HISTORY_S` before it, and the encoder data over the speeds' windows, with
no ``HOLD`` (an abrupt stop) and no fallback within them (in the node's own fallback the
lag's input is the config's ``Kc``; where the gains are unknown, at the log's start or in
``HOLD``, its state restarts at the next known gain). Assumptions: one lag for both brakes,
torques proportional to the gain (no stiction, no offset), the BrakeStatus torque is the one
applied at the frame's timestamp.

A value outside the config's bounds for its key is refused (the fragment must load).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_protocol import E2ESender, Protocol, Receiver, load
from walkerd.config import CalibrationConfig, WalkerConfig, override
from walkerd.io.atomic import write_text
from walkerd.io.bus import RxFrame
from walkerd.rig.emulator import PlantEmulator
from walkerd.sim.plant import PlantState
from walkerd.sim.scenario import ForceSpec, Scenario
from walkerd.tuning.identify import Z95, Estimate, IdentificationError
from walkerd.tuning.logs import TIME_DIGITS, BusLog, LoggedFrame, read_log

KEYS = ("r_r", "r_l", "b", "brake_gain_r", "brake_gain_l", "brake_lag_s")
"""The calibration section's keys, in the fragment's order."""
UNITS = {
    "r_r": "m",
    "r_l": "m",
    "b": "m",
    "brake_gain_r": "x nominal",
    "brake_gain_l": "x nominal",
    "brake_lag_s": "s",
}
MIN_TURN_RAD = 0.5
"""A segment must turn this much (rad, about 30 degrees) for ``b``."""
MAX_STRAIGHT_TURN_RAD = 0.2
"""A straight push whose heading changed more than this (rad) is not straight."""
MIN_FIX_TRAVEL_M = 1.0
"""Pose fixes must span this much travel (m) for the radii."""
MAX_FIX_REL_SE = 0.05
"""A geometry parameter from pose fixes with a relative standard error above this is refused."""
MIN_BRAKE_SAMPLES = 50
"""BrakeStatus samples needed for the brake gains."""
GRID_H = 1e-3
"""The brake fit's time grid, s."""
LAG_GRID = (0.0, *np.geomspace(0.005, 3.0, 48).tolist())
"""The first pass over the lag's time constant, s."""
HISTORY_S = 2.0
"""A brake sample needs the encoder data and the commands known for this long before it, s
(ten lags of 0.2 s: a HOLD's stiff gain has decayed)."""
DELAY_MIN_S, DELAY_MAX_S = -0.05, 0.2
"""The encoder data's delay behind the BrakeStatus torques tried, s (module docstring)."""
DELAY_RESOLUTION_S = 1e-3
"""The delay's and the lag's standard uncertainty is at least this, s: the speeds'
reconstruction does not resolve timing better (the wheel's acceleration changes at every gain
change)."""
SPEED_HALF_S = 0.06
"""The wheel speed at a brake sample is taken from the wheel angle this long before and after
it, s (module docstring)."""
CHI2_1_95 = 3.841458820694124


class Refused(IdentificationError):  # noqa: N818 (an estimate the data do not allow)
    """An estimate the logs do not allow; ``str()`` says why."""


@dataclass(frozen=True)
class Interval(Estimate):
    """An estimate with its own (possibly asymmetric) 95 % interval ``[lo, hi]``."""

    lo: float = math.nan
    hi: float = math.nan

    @property
    def ci95(self) -> tuple[float, float]:
        return self.lo, self.hi


@dataclass(frozen=True)
class StraightPush:
    """A log of a straight push and its measured length (m) with its standard uncertainty."""

    log: BusLog
    length_m: float
    length_sd_m: float = 0.01


@dataclass(frozen=True)
class Calibration:
    """The calibration estimates (keys of :data:`KEYS`), how each was made (``methods``),
    the refused ones and why (``refused``), and the fits' details."""

    estimates: Mapping[str, Estimate]
    methods: Mapping[str, str]
    refused: Mapping[str, str]
    details: Mapping[str, Any] = field(default_factory=dict)

    def values(self) -> dict[str, float]:
        """The estimated values by key."""
        return {k: self.estimates[k].value for k in KEYS if k in self.estimates}

    def apply(self, cfg: WalkerConfig) -> WalkerConfig:
        """``cfg`` with the estimated keys of its ``calibration`` section set (the others as
        they were); validated (:func:`walkerd.config.override`)."""
        return override(
            cfg, {f"calibration.{k}": v for k, v in self.values().items()}, "<calibration>"
        )

    def as_dict(self) -> dict[str, Any]:
        """For JSON: each key ``{value, se, ci95, method}`` or null, ``refused``, ``details``."""
        out: dict[str, Any] = {}
        for k in KEYS:
            e = self.estimates.get(k)
            out[k] = None if e is None else {**e.as_dict(), "method": self.methods[k]}
        out["refused"] = dict(self.refused)
        out["details"] = dict(self.details)
        return out

    def refusal_line(self) -> str:
        """The refused estimates and why, on one line (empty if none)."""
        return "; ".join(f"{k} not estimated: {why}" for k, why in self.refused.items())

    def fragment(self, source: str) -> str:
        """A config fragment (a ``calibration:`` section) with the intervals as comments."""
        head = (
            f"# walker-identify calibration from {source} (walkerd/tuning/calibration.py):\n"
            "# effective geometry and brakes, 95 % intervals as comments; merge into "
            "walkerd.yaml.\n"
        )
        body = ""
        for k in KEYS:
            e = self.estimates.get(k)
            if e is None:
                continue
            lo, hi = e.ci95
            body += (
                f"  {k}: {e.value:.6g}    # {UNITS[k]}, 95 % CI [{lo:.6g}, {hi:.6g}], "
                f"{self.methods[k]}\n"
            )
        text = head + ("calibration:\n" + body if body else "calibration: {}\n")
        for k, why in self.refused.items():
            text += f"# {k} not estimated: {why}\n"
        return text

    def format(self) -> str:
        """The printed calibration: each estimate with its interval and method, then the
        refusals."""
        lines = ["calibration:"]
        for k in KEYS:
            e = self.estimates.get(k)
            if e is None:
                continue
            lo, hi = e.ci95
            lines.append(
                f"  {k:<13} {e.value:10.5g} {UNITS[k]:<9} 95 % CI [{lo:.5g}, {hi:.5g}]  "
                f"({self.methods[k]})"
            )
        lines += [f"  {k:<13} not estimated: {why}" for k, why in self.refused.items()]
        return "\n".join(lines)

    def write(self, path: str | Path, source: str) -> Path:
        """Write :meth:`fragment` to ``path`` atomically. Raises ``OSError``."""
        return write_text(path, self.fragment(source))


# ---------------------------------------------------------------------------------------------
# Decoding.


@dataclass
class Series:
    """One log's frames for calibration, decoded (module docstring, *Data*): encoder times
    ``te`` and net wheel angles ``phi_r``, ``phi_l`` (rad, from 0); commands ``tc`` (with the
    latency), ``kr``, ``kl``, ``cmode`` (0 known gains, 1 unknown: ``HOLD``), ``lim``;
    statuses ``ts``, torques ``yr``, ``yl`` (N m), ``sok`` (GUIDE/DAMP, no fallback, no
    fault), ``sfb`` (fallback); gyro ``tg``, ``gz`` (rad/s); fixes ``tp``, ``px``, ``py``,
    ``pth``, ``psxy``, ``psth`` (m, rad, their 1-sigma with the quantisation)."""

    name: str
    counts_per_rev: int
    te: np.ndarray
    phi_r: np.ndarray
    phi_l: np.ndarray
    tc: np.ndarray
    kr: np.ndarray
    kl: np.ndarray
    cmode: np.ndarray
    lim: np.ndarray
    ts: np.ndarray
    yr: np.ndarray
    yl: np.ndarray
    sok: np.ndarray
    sfb: np.ndarray
    tg: np.ndarray
    gz: np.ndarray
    tp: np.ndarray
    px: np.ndarray
    py: np.ndarray
    pth: np.ndarray
    psxy: np.ndarray
    psth: np.ndarray
    has_imu_message: bool
    has_fix_message: bool

    @property
    def q(self) -> float:
        """One encoder count, rad."""
        return 2 * math.pi / self.counts_per_rev


def _names(proto: Protocol) -> set[str]:
    return {m.name for m in proto.messages}


Row = dict[str, float]
"""One decoded frame's values for :class:`Series`, by column."""


class _Readers:
    """What calibration reads from each message's fresh frames (module docstring, *Data*):
    ``read(name, signals, t)`` gives the frame's row of its message's columns, or ``None``
    for a frame that is not used (an encoder or gyro fault)."""

    def __init__(self, proto: Protocol, cfg: WalkerConfig, latency: float) -> None:
        self.latency = latency
        self.torque_max = cfg.brake.torque_max_Nm
        self.cmd_modes = proto.enum("BrakeCommand", "mode")
        self.st_modes = proto.enum("BrakeStatus", "mode")
        self.brake_faults = proto.message("BrakeStatus").fault_flags
        self.qxy = self.qth = 0.0  # the pose fix's quantisation, 1 sigma (m, rad)
        if "PoseFix" in _names(proto):
            pf = proto.message("PoseFix")
            self.qxy = pf.signal("x").scale / math.sqrt(12.0)
            self.qth = pf.signal("theta").scale / math.sqrt(12.0)
        self.read: dict[str, Callable[[Mapping[str, Any], float], Row | None]] = {
            "BrakeCommand": self.command,
            "EncoderData": self.encoder,
            "BrakeStatus": self.status,
            "ImuData": self.gyro,
            "PoseFix": self.fix,
        }

    def command(self, v: Mapping[str, Any], t: float) -> Row:
        """Applied ``latency`` after it is sent; ``RELEASE`` is zero gain, ``HOLD`` unknown."""
        mode = self.cmd_modes(int(v["mode"])).name
        zero = mode == "RELEASE"
        return {
            "t": t + self.latency,
            "kr": 0.0 if zero else float(v["K_r"]),
            "kl": 0.0 if zero else float(v["K_l"]),
            "mode": 1.0 if mode == "HOLD" else 0.0,
            "lim": min(float(v["torque_limit"]), self.torque_max),
        }

    def encoder(self, v: Mapping[str, Any], t: float) -> Row | None:
        if v["fault_r"] or v["fault_l"]:
            return None
        return {"t": t, "cr": int(v["counts_r"]), "cl": int(v["counts_l"])}

    def status(self, v: Mapping[str, Any], t: float) -> Row:
        """``ok``: GUIDE or DAMP, no fallback, no fault flag."""
        mode = self.st_modes(int(v["mode"])).name
        fb = bool(v["fallback_active"])
        ok = mode in ("GUIDE", "DAMP") and not fb and not any(v[k] for k in self.brake_faults)
        yr, yl = float(v["torque_r"]), float(v["torque_l"])
        return {"t": t, "yr": yr, "yl": yl, "ok": float(ok), "fb": float(fb)}

    def gyro(self, v: Mapping[str, Any], t: float) -> Row | None:
        if not v["valid"] or v["saturated"]:
            return None
        return {"t": t, "z": float(v["yaw_rate"])}

    def fix(self, v: Mapping[str, Any], t: float) -> Row:
        """The stated sigmas with the DBC's quantisation."""
        return {
            "t": t,
            "x": float(v["x"]),
            "y": float(v["y"]),
            "th": float(v["theta"]),
            "sxy": math.hypot(float(v["sigma_xy"]), self.qxy),
            "sth": math.hypot(float(v["sigma_theta"]), self.qth),
        }


def _columns(rows: list[Row], keys: str) -> list[np.ndarray]:
    """The columns ``keys`` (space-separated) of ``rows``, as float arrays."""
    return [np.array([r[k] for r in rows], dtype=float) for k in keys.split()]


def decode(log: BusLog, cfg: WalkerConfig, proto: Protocol, latency: float = 1e-3) -> Series:
    """The frames of ``log`` that calibration uses (module docstring, *Data*): each fresh
    frame of a message :class:`_Readers` reads (BrakeCommand as the brake node receives it,
    the others as walkerd does)."""
    names = _names(proto)
    sig = proto.message("EncoderData").signal("counts_r")
    cpr = int(sig.attributes["CountsPerRev"])
    readers = _Readers(proto, cfg, latency)
    ids = {proto.message(n).frame_id: n for n in names if n in readers.read}
    rx, brx = Receiver(proto, node="PC"), Receiver(proto, node="BRAKE")
    rows: dict[str, list[Row]] = {n: [] for n in readers.read}
    for f in log.frames:
        name = ids.get(f.frame_id)
        if name is None:
            continue
        fr = (brx if name == "BrakeCommand" else rx).decode(f.frame_id, f.data, timestamp=f.t)
        if fr.fresh and (row := readers.read[name](fr.signals, f.t)) is not None:
            rows[name].append(row)
    q = 2 * math.pi / cpr
    enc = rows["EncoderData"]

    def unwrap(key: str) -> np.ndarray:
        counts = [int(r[key]) for r in enc]
        d = [sig.delta(b, a) for a, b in itertools.pairwise(counts)]
        return np.concatenate([[0.0], np.cumsum(d, dtype=float)]) * q if counts else np.zeros(0)

    (te,) = _columns(enc, "t")
    tc, kr, kl, cmode, lim = _columns(rows["BrakeCommand"], "t kr kl mode lim")
    ts, yr, yl, ok, fb = _columns(rows["BrakeStatus"], "t yr yl ok fb")
    tg, gz = _columns(rows["ImuData"], "t z")
    tp, px, py, pth, psxy, psth = _columns(rows["PoseFix"], "t x y th sxy sth")
    return Series(
        log.path,
        cpr,
        te,
        unwrap("cr"),
        unwrap("cl"),
        tc,
        kr,
        kl,
        cmode,
        lim,
        ts,
        yr,
        yl,
        ok.astype(bool),
        fb.astype(bool),
        tg,
        gz,
        tp,
        px,
        py,
        pth,
        psxy,
        psth,
        "ImuData" in names,
        "PoseFix" in names,
    )


# ---------------------------------------------------------------------------------------------
# Standing and segments.


def standing(s: Series, still_s: float) -> list[tuple[float, float]]:
    """The standing periods ``(t0, t1)``: neither wheel's count changes for ``still_s``."""
    if s.te.size < 2:
        return []
    moved = (np.diff(s.phi_r) != 0) | (np.diff(s.phi_l) != 0)
    out, i, n = [], 0, moved.size
    while i < n:
        if moved[i]:
            i += 1
            continue
        j = i
        while j < n and not moved[j]:
            j += 1
        t0, t1 = float(s.te[i]), float(s.te[j])
        if t1 - t0 >= still_s:
            out.append((t0, t1))
        i = j
    return out


def segments(s: Series, still: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The motions between standing periods, cut at the middle of each (or at the log's
    ends), as ``(t0, t1)``; only those in which a wheel turned by more than two counts."""
    if s.te.size < 2:
        return []
    cuts = [float(s.te[0])] + [0.5 * (a + b) for a, b in still] + [float(s.te[-1])]
    out = []
    for a, b in itertools.pairwise(cuts):
        if b <= a:
            continue
        dr = float(np.interp(b, s.te, s.phi_r) - np.interp(a, s.te, s.phi_r))
        dl = float(np.interp(b, s.te, s.phi_l) - np.interp(a, s.te, s.phi_l))
        if max(abs(dr), abs(dl)) > 2 * s.q:
            out.append((a, b))
    return out


@dataclass(frozen=True)
class GyroHeading:
    """A log's gyro: bias (rad/s) and its standard error, the white noise per sample
    (rad/s), the period (s), the samples used for the bias."""

    bias: float
    bias_se: float
    noise: float
    period: float
    n_still: int

    def heading_change(self, s: Series, t0: float, t1: float) -> tuple[float, float]:
        """The heading change over ``[t0, t1]`` (rad) and its variance without the bias's
        part (white noise only: ``noise^2 P T``). Raises :class:`Refused` on a gap."""
        sel = (s.tg >= t0 - self.period) & (s.tg <= t1 + self.period)
        t, z = s.tg[sel], s.gz[sel]
        if t.size < 2 or t[0] > t0 + 2.5 * self.period or t[-1] < t1 - 2.5 * self.period:
            raise Refused(f"no gyro samples over {t0:.2f}-{t1:.2f} s")
        if np.diff(t).max() > 2.5 * self.period:
            raise Refused(f"a gap in the gyro samples within {t0:.2f}-{t1:.2f} s")
        # Clip the trapezoid to [t0, t1] by interpolating the rate at the ends.
        tt = np.concatenate([[t0], t[(t > t0) & (t < t1)], [t1]])
        zz = np.interp(tt, t, z) - self.bias
        d = float(np.sum(0.5 * (zz[1:] + zz[:-1]) * np.diff(tt)))
        return d, self.noise**2 * self.period * (t1 - t0)


def gyro_heading(s: Series, still: list[tuple[float, float]]) -> GyroHeading:
    """The gyro's bias from the standing periods of ``s`` (0.05 s trimmed off each end).
    Raises :class:`Refused`."""
    if s.tg.size < 2:
        why = "no ImuData frames in the log" if s.has_imu_message else "no gyro in the DBC"
        raise Refused(why)
    period = float(np.median(np.diff(s.tg)))
    sel = np.zeros(s.tg.size, dtype=bool)
    for a, b in still:
        sel |= (s.tg >= a + 0.05) & (s.tg <= b - 0.05)
    n = int(sel.sum())
    if n < 20:
        raise Refused(
            "the walker never stood still (both wheels for estimator.still_s) while the gyro "
            "ran: its bias cannot be learnt"
        )
    z = s.gz[sel]
    noise = float(z.std(ddof=1))
    infl = _inflation(_lag1(z - z.mean()))
    return GyroHeading(float(z.mean()), noise * math.sqrt(infl / n), noise, period, n)


def _lag1(res: np.ndarray) -> float:
    """The lag-1 autocorrelation of ``res`` (0 for fewer than 4 values or none varying)."""
    if res.size < 4 or res.std() == 0:
        return 0.0
    return float(np.corrcoef(res[:-1], res[1:])[0, 1])


def _inflation(rho: float) -> float:
    """A mean's variance inflation for residuals of lag-1 autocorrelation ``rho`` (AR(1):
    ``(1 + rho) / (1 - rho)`` when ``0 < rho < 1``, else 1)."""
    return (1 + rho) / (1 - rho) if 0 < rho < 1 else 1.0


# ---------------------------------------------------------------------------------------------
# Geometry.


@dataclass(frozen=True)
class Radii:
    """Wheel radii (m) with their covariance, and where they came from."""

    r_r: float
    r_l: float
    cov: np.ndarray
    method: str
    used_b: bool = False  # the heading correction used a half track

    def estimates(self) -> tuple[Estimate, Estimate]:
        return (
            Estimate(self.r_r, math.sqrt(self.cov[0, 0])),
            Estimate(self.r_l, math.sqrt(self.cov[1, 1])),
        )


def first_push(s: Series, still_s: float) -> tuple[float, float, int]:
    """The first segment of ``s`` (module docstring): its start and end (s), and how many
    segments the log has. Raises :class:`Refused` when the wheels never turned."""
    segs = segments(s, standing(s, still_s))
    if not segs:
        raise Refused("the wheels never turned in the straight-push log")
    return segs[0][0], segs[0][1], len(segs)


def radii_from_distance(
    s: Series,
    length: float,
    length_sd: float,
    b: float,
    gyro: GyroHeading | None,
    still_s: float,
    no_gyro: str = "",
) -> Radii:
    """``r_r``, ``r_l`` from the first push of ``s``, straight and of measured ``length``
    (module docstring); ``no_gyro``: why there is no ``gyro``, if known."""
    if s.te.size < 2:
        raise Refused("the straight-push log has no EncoderData")
    t0, t1, n = first_push(s, still_s)
    phi_r = float(np.interp(t1, s.te, s.phi_r) - np.interp(t0, s.te, s.phi_r))
    phi_l = float(np.interp(t1, s.te, s.phi_l) - np.interp(t0, s.te, s.phi_l))
    if min(phi_r, phi_l) < 1.0:
        raise Refused(
            f"the wheels turned forward by only {phi_r:.3g} and {phi_l:.3g} rad in the "
            "straight push"
        )
    dth, var_dth, how = 0.0, 0.0, f"no gyro{f' ({no_gyro})' if no_gyro else ''}: assumed straight"
    if gyro is not None:
        try:
            dth, var_w = gyro.heading_change(s, t0, t1)
        except Refused as exc:
            return radii_from_distance(s, length, length_sd, b, None, still_s, str(exc))
        var_dth = var_w + (gyro.bias_se * (t1 - t0)) ** 2
        how = f"heading change {dth:.4f} rad (gyro)"
        if abs(dth) > MAX_STRAIGHT_TURN_RAD:
            raise Refused(
                f"the straight push turned by {dth:.3f} rad (gyro): not straight "
                f"(at most {MAX_STRAIGHT_TURN_RAD} rad)"
            )
    r_r, r_l = (length + b * dth) / phi_r, (length - b * dth) / phi_l
    # Inputs: length, dth, the quantisation of phi_r, phi_l (independent).
    J = np.array(
        [
            [1 / phi_r, b / phi_r, -r_r / phi_r, 0.0],
            [1 / phi_l, -b / phi_l, 0.0, -r_l / phi_l],
        ]
    )
    C = np.diag([length_sd**2, var_dth, s.q**2 / 6, s.q**2 / 6])
    which = f" (the first of {n}, {t0:.2f}-{t1:.2f} s)" if n > 1 else ""
    return Radii(
        r_r, r_l, J @ C @ J.T, f"straight push of {length:g} m{which}; {how}", gyro is not None
    )


def half_track_from_gyro(
    series: Sequence[Series], radii: Radii, still_s: float
) -> tuple[Estimate, dict[str, Any]]:
    """``b`` from the turns measured by the gyro (module docstring). Raises Refused."""
    rows: list[tuple[float, float, float, float, float, float]] = []
    why: list[str] = []
    # Per segment: dphi_r, dphi_l, dth, var of dth (white), the segment's length, bias-se.
    for s in series:
        still = standing(s, still_s)
        try:
            gyro = gyro_heading(s, still)
        except Refused as exc:
            why.append(f"{Path(s.name).name}: {exc}" if len(series) > 1 else str(exc))
            continue
        for a, b_ in segments(s, still):
            try:
                d, var_w = gyro.heading_change(s, a, b_)
            except Refused as exc:
                why.append(str(exc))
                continue
            dr = float(np.interp(b_, s.te, s.phi_r) - np.interp(a, s.te, s.phi_r))
            dl = float(np.interp(b_, s.te, s.phi_l) - np.interp(a, s.te, s.phi_l))
            rows.append((dr, dl, d, var_w, b_ - a, gyro.bias_se))
    if not rows:
        raise Refused("; ".join(dict.fromkeys(why)) or "no motion in the logs")
    big = max(abs(r[2]) for r in rows)
    if big < MIN_TURN_RAD:
        raise Refused(
            f"the largest turn between two stops is {big:.2f} rad (gyro): turn the walker at "
            f"least {MIN_TURN_RAD} rad (about 30 degrees)"
        )
    A = np.array(rows)
    n = A.shape[0]
    q = series[0].q

    def b_of(z: np.ndarray) -> float:
        # z: r_r, r_l, then per segment: d(dth) (white + bias), d(dphi_r), d(dphi_l).
        rr, rl = z[0], z[1]
        e = z[2 : 2 + n]
        er, el = z[2 + n : 2 + 2 * n], z[2 + 2 * n : 2 + 3 * n]
        dth = A[:, 2] + e
        N = rr * (A[:, 0] + er) - rl * (A[:, 1] + el)
        return float(N @ dth / (2 * dth @ dth))

    z0 = np.concatenate([[radii.r_r, radii.r_l], np.zeros(3 * n)])
    C = np.zeros((z0.size, z0.size))
    C[:2, :2] = radii.cov
    # dth errors: white per segment, and the bias's error (per log: here shared pessimistically
    # by the segments of all logs with the same sign) times each segment's length.
    C[2 : 2 + n, 2 : 2 + n] = np.diag(A[:, 3]) + np.outer(A[:, 4] * A[:, 5], A[:, 4] * A[:, 5])
    C[2 + n :, 2 + n :] = np.eye(2 * n) * q**2 / 6
    b = b_of(z0)
    J = np.zeros(z0.size)
    for i in range(z0.size):
        h = 1e-7 * max(abs(z0[i]), 1e-3)
        zp, zm = z0.copy(), z0.copy()
        zp[i] += h
        zm[i] -= h
        J[i] = (b_of(zp) - b_of(zm)) / (2 * h)
    se = math.sqrt(float(J @ C @ J))
    details = {
        "segments": [
            {"dphi_r": r[0], "dphi_l": r[1], "dtheta": r[2], "length_s": r[4]} for r in rows
        ],
        "radii": radii.method,
    }
    return Estimate(b, se), details


def _dead_reckon(
    s: Series, rr: float, rl: float, b: float, pose0: tuple[float, float, float], t0: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses at the encoder times from ``pose0`` at time ``t0`` (the wheel angles there
    interpolated), midpoint heading per step."""
    dr, dl = np.diff(s.phi_r), np.diff(s.phi_l)
    ds = 0.5 * (rr * dr + rl * dl)
    dth = (rr * dr - rl * dl) / (2 * b)
    th = np.concatenate([[0.0], np.cumsum(dth)])
    mid = th[:-1] + 0.5 * dth
    x = np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    # Re-anchor so that the pose at t0 is pose0 (rotate the whole track about it).
    x_a, y_a, th_a = (float(np.interp(t0, s.te, v)) for v in (x, y, th))
    c0, s0 = math.cos(pose0[2] - th_a), math.sin(pose0[2] - th_a)
    X = pose0[0] + c0 * (x - x_a) - s0 * (y - y_a)
    Y = pose0[1] + s0 * (x - x_a) + c0 * (y - y_a)
    return X, Y, th + (pose0[2] - th_a)


def _fix_spans(used: Sequence[Series], r0: tuple[float, float], b0: float) -> tuple[float, float]:
    """The most travel (m, either wheel, radii ``r0``) and heading change (rad, half track
    ``b0``) between a log's first and last pose fix within its encoder data."""
    travel, turn = 0.0, 0.0
    for s in used:
        inside = (s.tp >= s.te[0]) & (s.tp <= s.te[-1])
        if inside.sum() < 2:
            continue
        tt = s.tp[inside]
        a, b_ = tt[0], tt[-1]
        for phi, r in ((s.phi_r, r0[0]), (s.phi_l, r0[1])):
            travel = max(travel, r * abs(np.interp(b_, s.te, phi) - np.interp(a, s.te, phi)))
        th = (r0[0] * s.phi_r - r0[1] * s.phi_l) / (2 * b0)
        seg = (s.te >= a) & (s.te <= b_)
        if seg.any():
            turn = max(turn, float(th[seg].max() - th[seg].min()))
    return travel, turn


def _gauss_newton(
    residuals: Callable[[np.ndarray], np.ndarray], z: np.ndarray, iterations: int = 30
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of ``residuals`` from ``z`` by Gauss-Newton, the Jacobian by forward
    differences (steps ``1e-6 (|z| + 0.01)``), until a step is within ``1e-10`` of that
    scale: the solution, its last Jacobian and its residuals."""
    scale = np.abs(z) + 1e-2
    for _ in range(iterations):
        res = residuals(z)
        J = np.empty((res.size, z.size))
        for i in range(z.size):
            h = 1e-6 * scale[i]
            zp = z.copy()
            zp[i] += h
            J[:, i] = (residuals(zp) - res) / h
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        z = z + step
        if np.all(np.abs(step) <= 1e-10 * scale):
            break
    return z, J, residuals(z)


def _determined(
    names: Sequence[str], z: np.ndarray, cov: np.ndarray, refused: dict[str, str]
) -> dict[str, Estimate]:
    """The fitted parameters ``names`` (the first of ``z``, covariance ``cov``) determined to
    :data:`MAX_FIX_REL_SE`; the others refused into ``refused`` (the radii as one: both or
    neither)."""
    est: dict[str, Estimate] = {}
    for i, nm in enumerate(names):
        v, se = float(z[i]), math.sqrt(max(float(cov[i, i]), 0.0))
        if not (v > 0 and se <= MAX_FIX_REL_SE * v):
            refused["radii" if nm != "b" else "b"] = (
                f"the pose fixes determine {nm} only to {100 * se / abs(v):.1f} % "
                f"(need {100 * MAX_FIX_REL_SE:g} %)"
            )
            continue
        est[nm] = Estimate(v, se)
    if "radii" in refused:
        est.pop("r_r", None)
        est.pop("r_l", None)
    return est


def geometry_from_fixes(
    series: Sequence[Series],
    r0: tuple[float, float],
    b0: float,
    *,
    fit_radii: bool = True,
) -> tuple[dict[str, Estimate], dict[str, str], dict[str, Any]]:
    """``r_r``, ``r_l``, ``b`` from the pose fixes (module docstring), starting from (or,
    without ``fit_radii``, with) the radii ``r0``: the estimates made and the refusals.
    Raises Refused when the fixes determine none."""
    used = [s for s in series if s.tp.size >= 2 and s.te.size >= 2]
    if not used:
        if not any(s.has_fix_message for s in series):
            raise Refused("no PoseFix message in the DBC")
        if not any(s.tp.size for s in series):
            raise Refused("no PoseFix frames in the log")
        raise Refused("fewer than two PoseFix frames in a log")
    refused: dict[str, str] = {}
    travel, turn = _fix_spans(used, r0, b0)
    fit_r = fit_radii and travel >= MIN_FIX_TRAVEL_M
    fit_b = turn >= MIN_TURN_RAD
    if fit_radii and not fit_r:
        refused["radii"] = (
            f"the pose fixes span only {travel:.2f} m of travel (need {MIN_FIX_TRAVEL_M} m)"
        )
    if not fit_b:
        refused["b"] = (
            f"the walker turned by only {turn:.2f} rad between pose fixes (need {MIN_TURN_RAD})"
        )
    if not (fit_r or fit_b):
        raise Refused(" and ".join(refused.values()))
    names = (["r_r", "r_l"] if fit_r else []) + (["b"] if fit_b else [])
    k = len(names)

    def unpack(z: np.ndarray) -> tuple[float, float, float]:
        d = dict(zip(names, z[:k], strict=True))
        return d.get("r_r", r0[0]), d.get("r_l", r0[1]), d.get("b", b0)

    anchors = []
    for s in used:
        anchors.append((float(s.tp[0]), float(s.px[0]), float(s.py[0]), float(s.pth[0])))

    def residuals(z: np.ndarray) -> np.ndarray:
        rr, rl, b = unpack(z)
        out = []
        for i, s in enumerate(used):
            p = z[k + 3 * i : k + 3 * i + 3]
            t0 = anchors[i][0]
            X, Y, TH = _dead_reckon(s, rr, rl, b, (p[0], p[1], p[2]), t0)
            inside = (s.tp >= s.te[0]) & (s.tp <= s.te[-1])
            t = s.tp[inside]
            ex = (s.px[inside] - np.interp(t, s.te, X)) / s.psxy[inside]
            ey = (s.py[inside] - np.interp(t, s.te, Y)) / s.psxy[inside]
            d = s.pth[inside] - np.interp(t, s.te, TH)
            eth = (d + math.pi) % (2 * math.pi) - math.pi
            out += [ex, ey, eth / s.psth[inside]]
        return np.concatenate(out)

    z = np.array(([*r0] if fit_r else []) + ([b0] if fit_b else []), dtype=float)
    z = np.concatenate([z, np.array([v for a in anchors for v in a[1:]], dtype=float)])
    z, J, res = _gauss_newton(residuals, z)
    dof = max(res.size - z.size, 1)
    chi2 = float(res @ res) / dof
    cov = np.linalg.pinv(J.T @ J) * max(1.0, chi2)
    est = _determined(names, z, cov, refused)
    details = {
        "fixes": int(sum(s.tp.size for s in used)),
        "reduced_chi2": chi2,
        "cov_r": cov[:2, :2].tolist() if fit_r else None,
    }
    return est, dict(refused), details


# ---------------------------------------------------------------------------------------------
# Brakes.


@dataclass
class _BrakeData:
    """One log's brake samples on the fine grid: the commanded gains ``K`` (n, 2), the
    samples (grid index, fraction of a step, torques, time), where the gains are not known
    (``reset``: the lag's state restarts after), and the wheel angles (for the speeds)."""

    K: np.ndarray
    idx: np.ndarray
    frac: np.ndarray
    y: np.ndarray
    t_s: np.ndarray
    reset: np.ndarray
    te: np.ndarray
    phi_r: np.ndarray
    phi_l: np.ndarray

    def speeds(self, delays: np.ndarray, window: float = 1.0) -> np.ndarray:
        """The wheel speeds at the samples with the encoder data ``delays`` (s) behind the
        torques (the encoder frame of ``t + delay`` carries the angle at ``t``; module
        docstring), over ``window`` times the window: (len(delays), samples, 2)."""
        t = self.t_s[None, :] + delays[:, None]
        hw = 0.5 * SPEED_HALF_S * window

        def d(phi: np.ndarray, h: float) -> np.ndarray:
            return (np.interp(t + h, self.te, phi) - np.interp(t - h, self.te, phi)) / (2 * h)

        return np.stack(
            [(4 * d(phi, hw) - d(phi, 2 * hw)) / 3 for phi in (self.phi_r, self.phi_l)], axis=-1
        )


def _brake_data(s: Series, cfg: WalkerConfig, proto: Protocol) -> _BrakeData | None:
    """The grid inputs and the usable samples of one log; None when it has none."""
    if s.te.size < 3 or s.ts.size < 2 or s.tc.size < 1:
        return None
    period = proto.message("EncoderData").period_s
    cmd_timeout = proto.message("BrakeCommand").timeout_s
    t0, t1 = float(s.te[0]), float(s.te[-1])
    n = math.floor((t1 - t0) / GRID_H) + 1
    tg = t0 + GRID_H * np.arange(n)
    mid = tg + 0.5 * GRID_H
    dt = np.diff(s.te)
    gap = np.zeros(n, dtype=bool)
    for g in np.flatnonzero(np.abs(dt - period) > 0.5 * period):
        gap |= (tg >= s.te[g] - period) & (tg <= s.te[g + 1] + period)
    # Commanded gains; the node's fallback (Kc) where the status says so or no command is
    # in force; HOLD's gain is the node's own: unknown.
    j = np.searchsorted(s.tc, mid, side="right") - 1
    jj = np.maximum(j, 0)
    fresh = (j >= 0) & (mid - s.tc[jj] <= cmd_timeout)
    K = np.stack([s.kr[jj], s.kl[jj]], axis=1)
    js = np.searchsorted(s.ts, mid, side="right") - 1
    fb = (js >= 0) & s.sfb[np.maximum(js, 0)]
    Kc = np.array(cfg.controller.Kc, dtype=float)
    fall = fb | ~fresh
    K[fall] = Kc
    hold = fresh & ~fb & (s.cmode[jj] > 0)
    # No command in force and no status saying the node runs its own Kc: the gains are not
    # known (the log's start); the lag's state restarts at the next known input.
    unknown = ~fresh & ~fb
    if unknown.any() and not unknown.all():  # there, the next known gains (the restart's)
        nxt = np.where(unknown, n, np.arange(n))
        nxt = np.minimum.accumulate(nxt[::-1])[::-1]
        K[unknown] = K[np.minimum(nxt[unknown], n - 1)]
    lim = np.where(fresh, s.lim[jj], cfg.brake.torque_max_Nm)
    # Samples: the status frames inside the grid, with the gains known for HISTORY_S before
    # them and the encoder data over the speeds' windows at every delay tried.
    reach = SPEED_HALF_S + 0.01
    before, after = max(-DELAY_MIN_S, 0.0) + reach, DELAY_MAX_S + reach
    inside = (s.ts >= tg[0] + max(HISTORY_S, before)) & (s.ts < tg[-1] - after)
    idx = np.clip(np.floor((s.ts - t0) / GRID_H).astype(int), 0, n - 1)
    frac = np.clip((s.ts - tg[idx]) / GRID_H, 0.0, 1.0)

    def clean(mask: np.ndarray, back: float, ahead: float) -> np.ndarray:
        c = np.concatenate([[0], np.cumsum(mask)])
        hi = np.minimum(idx + 1 + round(ahead / GRID_H), n)
        return c[hi] - c[np.maximum(idx + 1 - round(back / GRID_H), 0)] == 0

    # (Ahead too: a HOLD stops the walker abruptly, which the speeds' window would blur.)
    known = clean(hold | fall, HISTORY_S, after) & clean(gap, before, after)
    y = np.stack([s.yr, s.yl], axis=1)
    unsat = np.abs(y).max(axis=1) < 0.97 * lim[idx]
    use = inside & s.sok & known & unsat
    if use.sum() == 0:
        return None
    return _BrakeData(
        K, idx[use], frac[use], y[use], s.ts[use], unknown | hold | gap, s.te, s.phi_r, s.phi_l
    )


def _lagged(data: _BrakeData, Ts: np.ndarray) -> np.ndarray:
    """The lagged commanded gains ``lag_T[K]`` at the samples for each time constant in
    ``Ts``: (len(Ts), samples, 2)."""
    nT = Ts.size
    pos = Ts > 0
    a = np.zeros(nT)
    a[pos] = np.exp(-GRID_H / Ts[pos])
    a2 = np.repeat(a[:, None], 2, axis=1)
    b2 = 1.0 - a2
    u = data.K
    x = np.repeat(u[0][None, :], nT, axis=0)
    want = data.idx
    out_x = np.empty((want.size, nT, 2))
    k, m = 0, want.size
    reset = data.reset
    for i in range(u.shape[0]):
        if reset[i]:
            x = np.repeat(u[i][None, :], nT, axis=0)
        while k < m and want[k] == i:
            out_x[k] = x
            k += 1
        if k >= m:
            break
        x = a2 * x + b2 * u[i]
    # Within the step: x(t_s) = u + (x_i - u) a^frac.
    af = np.zeros((want.size, nT))
    af[:, pos] = np.exp(-data.frac[:, None] * GRID_H / Ts[None, pos])
    out_u = u[want][:, None, :]
    return np.transpose(out_u + (out_x - out_u) * af[:, :, None], (1, 0, 2))


BRAKE_KEYS = ("brake_gain_r", "brake_gain_l", "brake_lag_s")


@dataclass
class _BrakeFit:
    """The brake fit over a grid of lags ``Ts`` and delays ``Ds``: the lagged gains ``xs``
    (per lag), the speeds ``om`` (per delay), the gains ``g`` and residual sums of squares
    ``rss`` (lag, delay, wheel) through the origin."""

    y: np.ndarray
    Ts: np.ndarray
    Ds: np.ndarray
    xs: np.ndarray
    om: np.ndarray
    g: np.ndarray = field(init=False)
    rss: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        y = self.y
        sxy = np.einsum("sw,tsw,dsw->tdw", y, self.xs, self.om, optimize=True)
        sxx = np.einsum("tsw,dsw->tdw", self.xs**2, self.om**2, optimize=True)
        ok = sxx > 0
        self.g = np.where(ok, sxy / np.where(ok, sxx, 1.0), 0.0)
        self.rss = np.maximum((y**2).sum(axis=0)[None, None, :] - self.g * sxy, 0.0)

    def best(self) -> tuple[int, int]:
        RT = self.rss.sum(axis=2)
        i, j = np.unravel_index(int(np.argmin(RT)), RT.shape)
        return int(i), int(j)

    def residuals(self, i: int, j: int) -> np.ndarray:
        return self.y - self.g[i, j][None, :] * self.xs[i] * self.om[j]

    def threshold(self, i: int, j: int) -> tuple[float, float, float]:
        """At grid point ``(i, j)``: the profiles' threshold, ``3.84 s^2 (1 + rho) / (1 -
        rho)`` above its residual sum of squares (module docstring), ``s^2`` and ``rho``."""
        res = self.residuals(i, j)
        total = float(self.rss[i, j].sum())
        s2 = total / (2 * res.shape[0] - 4)
        rho = max(_lag1(res[:, 0]), _lag1(res[:, 1]))
        return total + CHI2_1_95 * s2 * _inflation(rho), s2, rho


def _interval(
    x: np.ndarray, prof: np.ndarray, ib: int, thr: float
) -> tuple[float | None, float | None]:
    """Where the profile ``prof`` over the sorted grid ``x`` crosses ``thr`` on each side of
    its minimum ``ib`` (linear between grid points); None where it does not within the grid."""
    above = thr < prof
    hi_i = np.flatnonzero(above[ib:]) + ib
    lo_i = np.flatnonzero(above[:ib])

    def cross(j_in: int, j_out: int) -> float:
        a, b = prof[j_in], prof[j_out]
        return float(x[j_in] + (thr - a) / (b - a) * (x[j_out] - x[j_in]))

    hi = cross(int(hi_i[0]) - 1, int(hi_i[0])) if hi_i.size else None
    lo = cross(int(lo_i[-1]) + 1, int(lo_i[-1])) if lo_i.size else None
    return lo, hi


def _parabola_min(x: np.ndarray, prof: np.ndarray, ib: int) -> float:
    """The minimum of a parabola through the best grid point and its neighbours."""
    if 0 < ib < x.size - 1:
        x3, y3 = x[ib - 1 : ib + 2], prof[ib - 1 : ib + 2]
        c2, c1, _ = np.linalg.solve(np.vander(x3, 3), y3)
        if c2 > 0:
            return float(np.clip(-c1 / (2 * c2), x3[0], x3[2]))
    return float(x[ib])


def _fit_brakes(datas: Sequence[_BrakeData]) -> _BrakeFit:
    """The brake fit over the lag's and the delay's grids, refined around the best point
    until the lag's interval spans several grid steps (module docstring)."""
    y = np.concatenate([d.y for d in datas])

    def lagged(Ts: np.ndarray) -> np.ndarray:
        return np.concatenate([_lagged(d, Ts) for d in datas], axis=1)

    def speeds(Ds: np.ndarray) -> np.ndarray:
        return np.concatenate([d.speeds(Ds) for d in datas], axis=1)

    def fit(Ts: np.ndarray, xs: np.ndarray, Ds: np.ndarray, om: np.ndarray) -> _BrakeFit:
        o = np.argsort(Ts, kind="stable")
        Ts, keep = np.unique(Ts[o], return_index=True)
        xs = xs[o][keep]
        o = np.argsort(Ds, kind="stable")
        Ds, keep = np.unique(Ds[o], return_index=True)
        return _BrakeFit(y, Ts, Ds, xs, om[o][keep])

    Ts = np.array(LAG_GRID)
    Ds = np.arange(DELAY_MIN_S, DELAY_MAX_S + 1e-9, 0.005)
    F = fit(Ts, lagged(Ts), Ds, speeds(Ds))
    i, j = F.best()
    D2 = np.linspace(F.Ds[max(j - 1, 0)], F.Ds[min(j + 1, F.Ds.size - 1)], 11)
    T2 = np.linspace(F.Ts[max(i - 1, 0)], F.Ts[min(i + 1, F.Ts.size - 1)], 21)
    F = fit(
        np.concatenate([F.Ts, T2]),
        np.concatenate([F.xs, lagged(T2)]),
        np.concatenate([F.Ds, D2]),
        np.concatenate([F.om, speeds(D2)]),
    )
    for _ in range(4):  # refine the lag until its interval spans several grid steps
        i, j = F.best()
        thr = F.threshold(i, j)[0]
        P_T = F.rss.sum(axis=2).min(axis=1)
        inside = np.flatnonzero(thr >= P_T)
        lo_T, hi_T = F.Ts[max(inside[0] - 1, 0)], F.Ts[min(inside[-1] + 1, F.Ts.size - 1)]
        if inside.size >= 8 or hi_T - lo_T < 1e-5:
            break
        T3 = np.linspace(lo_T, hi_T, 21)
        F = fit(np.concatenate([F.Ts, T3]), np.concatenate([F.xs, lagged(T3)]), F.Ds, F.om)
    return F


def _lag_interval(
    F: _BrakeFit, P_T: np.ndarray, i: int, thr: float, T_hat: float
) -> Interval | str:
    """The lag's estimate at ``T_hat`` with its profile's interval (``P_T`` over ``F.Ts``,
    best at ``i``, threshold ``thr``) widened in quadrature by the timing's resolution; or
    why it is refused (the profile stays under the threshold to the grid's end)."""
    lo, hi = _interval(F.Ts, P_T, i, thr)
    if hi is None:
        return (
            f"not determined (the fit is as good up to {F.Ts[-1]:g} s): the commanded gains "
            "need steps while the wheels turn"
        )
    res_t = Z95 * DELAY_RESOLUTION_S
    lo = max(T_hat - math.hypot(T_hat - (lo or 0.0), res_t), 0.0)
    hi = T_hat + math.hypot(hi - T_hat, res_t)
    se_T = (hi - lo) / (2 * Z95)  # (the profile's curvature says nothing near T = 0)
    return Interval(T_hat, se_T, lo, hi)


def _brake_gains(
    F: _BrakeFit,
    datas: Sequence[_BrakeData],
    ij: tuple[int, int],
    at: tuple[float, float],
    se: tuple[float, float],
) -> dict[str, Estimate | str]:
    """Each wheel's gain (or why it is refused) at the lag and delay ``at`` = ``(T_hat,
    D_hat)`` near grid point ``ij``, its interval combining the least-squares error (the
    residuals' inflation), the change along the lag and the delay over their uncertainties
    ``se``, and the change with the speeds over half the window (module docstring)."""
    i, j = ij
    (T_hat, D_hat), (se_T, se_D) = at, se
    res = F.residuals(i, j)
    ns = res.shape[0]
    half = np.concatenate([d.speeds(np.array([F.Ds[j]]), 0.5) for d in datas], axis=1)[0]
    Xh = F.xs[i] * half
    g_half = (F.y * Xh).sum(axis=0) / np.maximum((Xh**2).sum(axis=0), 1e-300)

    def slope(x: np.ndarray, k: int, G: np.ndarray) -> np.ndarray:  # dG/dx at grid point k
        k0, k1 = max(k - 1, 0), min(k + 1, x.size - 1)
        return (G[k1] - G[k0]) / (x[k1] - x[k0]) if k1 > k0 else np.zeros(2)

    dg_T, dg_D = slope(F.Ts, i, F.g[:, j]), slope(F.Ds, j, F.g[i])
    X = F.xs[i] * F.om[j]
    sxx = (X**2).sum(axis=0)
    out: dict[str, Estimate | str] = {}
    for w, key in enumerate(BRAKE_KEYS[:2]):
        if np.abs(X[:, w]).max() < 0.05:
            out[key] = "the wheel hardly turned under braking (commanded torque < 0.05 N m)"
            continue
        rw = res[:, w]
        s2w = float(rw @ rw) / max(ns - 2, 1)
        g = float(F.g[i, j, w] + dg_T[w] * (T_hat - F.Ts[i]) + dg_D[w] * (D_hat - F.Ds[j]))
        sys_w = float(g_half[w] - F.g[i, j, w])
        var = s2w * _inflation(_lag1(rw)) / sxx[w] + (dg_T[w] * se_T) ** 2 + (dg_D[w] * se_D) ** 2
        out[key] = Estimate(g, math.sqrt(var + sys_w**2))
    return out


def brakes(
    series: Sequence[Series], cfg: WalkerConfig, proto: Protocol
) -> tuple[dict[str, Estimate], dict[str, str], dict[str, Any]]:
    """``brake_gain_r``, ``brake_gain_l``, ``brake_lag_s`` (module docstring): the estimates
    and the refusals."""
    if not any(s.ts.size for s in series):
        return {}, dict.fromkeys(BRAKE_KEYS, "no BrakeStatus frames in the log"), {}
    datas = [d for s in series if (d := _brake_data(s, cfg, proto)) is not None]
    n = sum(d.idx.size for d in datas)
    if n < MIN_BRAKE_SAMPLES:
        why = (
            f"only {n} usable BrakeStatus samples (need {MIN_BRAKE_SAMPLES}: the node in "
            f"GUIDE or DAMP, no fallback, commands and encoders known for {HISTORY_S:g} s "
            "before)"
        )
        return {}, dict.fromkeys(BRAKE_KEYS, why), {}
    F = _fit_brakes(datas)
    i, j = F.best()
    thr, s2, rho = F.threshold(i, j)
    RT = F.rss.sum(axis=2)
    P_T, P_D = RT.min(axis=1), RT.min(axis=0)
    T_hat, D_hat = _parabola_min(F.Ts, P_T, i), _parabola_min(F.Ds, P_D, j)
    lag = _lag_interval(F, P_T, i, thr, T_hat)
    d_lo, d_hi = _interval(F.Ds, P_D, j, thr)
    se_D = (d_hi - d_lo) / (2 * Z95) if d_lo is not None and d_hi is not None else 0.0
    se_T = lag.se if isinstance(lag, Estimate) else 0.0
    found: dict[str, Estimate | str] = {"brake_lag_s": lag}
    found |= _brake_gains(F, datas, (i, j), (T_hat, D_hat), (se_T, max(se_D, DELAY_RESOLUTION_S)))
    est = {k: v for k in BRAKE_KEYS if isinstance(v := found[k], Estimate)}
    refused = {k: v for k in BRAKE_KEYS if isinstance(v := found[k], str)}
    details: dict[str, Any] = {
        "samples": int(F.y.shape[0]),
        "residual_rms_Nm": math.sqrt(s2),
        "residual_lag1_autocorr": rho,
        "encoder_delay_s": {"value": D_hat, "ci95": [d_lo, d_hi]},
        "lag_profile": {"T_s": F.Ts.tolist(), "rss": P_T.tolist(), "threshold": thr},
    }
    return est, refused, details


# ---------------------------------------------------------------------------------------------
# All together.


def _bounds_problem(key: str, value: float) -> str | None:
    """Why ``value`` cannot go into ``calibration.key`` (its bounds), or None."""
    f = {f.name: f for f in dataclasses.fields(CalibrationConfig)}[key]
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    lo_open, hi_open = f.metadata.get("lo_open"), f.metadata.get("hi_open")
    ok = math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if ok:
        return None
    return f"the estimate {value:.6g} is outside the config's range for it [{lo}, {hi}]"


def calibrate_files(
    log: str | Path,
    cfg: WalkerConfig,
    proto: Protocol | None = None,
    *,
    straight: str | Path | None = None,
    distance_m: float | None = None,
    distance_sd_m: float = 0.01,
    latency: float = 1e-3,
) -> Calibration:
    """:func:`calibrate` on the log files ``log`` (and ``straight``): with ``distance_m``,
    the first push of ``straight`` (or of ``log`` without it) is the straight push of that
    length. Raises :class:`~walkerd.tuning.logs.LogError` for an unreadable log."""
    proto = proto or load()
    logs = [read_log(log, proto)]
    if straight is not None:
        logs.append(read_log(straight, proto))
    push = None if distance_m is None else StraightPush(logs[-1], distance_m, distance_sd_m)
    return calibrate(logs, cfg, proto, straight=push, latency=latency)


@dataclass
class _Findings:
    """A calibration in the making: the estimates and how each was made, the refusals and
    the fits' details, by key."""

    est: dict[str, Estimate] = field(default_factory=dict)
    methods: dict[str, str] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)
    details: dict[str, Any] = field(default_factory=dict)

    def found(self, key: str, e: Estimate, method: str) -> None:
        self.est[key], self.methods[key] = e, method

    def calibration(self) -> Calibration:
        """The estimates within the config's bounds (the others refused), the refusals in
        the fragment's order."""
        est, refused = dict(self.est), dict(self.refused)
        for k in list(est):
            why = _bounds_problem(k, est[k].value)
            if why:
                refused[k] = why
                del est[k]
        order = {k: i for i, k in enumerate(KEYS)}
        refused = dict(sorted(refused.items(), key=lambda kv: order[kv[0]]))
        return Calibration(est, self.methods, refused, self.details)


@dataclass(frozen=True)
class _Push:
    """The straight push of measured length, decoded: its radii for a half track ``b``."""

    series: Series
    push: StraightPush
    still_s: float

    def radii(self, b: float) -> Radii:
        """:func:`radii_from_distance` with the gyro's heading change, if the log allows.
        Raises Refused."""
        s = self.series
        try:
            gyro: GyroHeading | None = gyro_heading(s, standing(s, self.still_s))
            why = ""
        except Refused as exc:
            gyro, why = None, str(exc)
        return radii_from_distance(
            s, self.push.length_m, self.push.length_sd_m, b, gyro, self.still_s, why
        )


def _radii(
    series: Sequence[Series], push: _Push | None, cfg: WalkerConfig, f: _Findings
) -> tuple[Radii | None, tuple[dict[str, Estimate], dict[str, str]]]:
    """The radii: the straight push; else the pose fixes (which also give ``b``, with the
    straight push's radii held if there are). Also the pose fixes' estimates and refusals
    (for ``b``, :func:`_half_track`)."""
    r0, b_cfg = cfg.robot.r, cfg.calibration.b or cfg.robot.b
    radii: Radii | None = None
    if push is not None:
        try:
            radii = push.radii(b_cfg)
        except Refused as exc:
            f.refused["r_r"] = f.refused["r_l"] = str(exc)
    fix_est: dict[str, Estimate] = {}
    fix_ref: dict[str, str] = {}
    try:
        r_start = (radii.r_r, radii.r_l) if radii is not None else (r0, r0)
        fix_est, fix_ref, f.details["pose_fixes"] = geometry_from_fixes(
            series, r_start, b_cfg, fit_radii=radii is None
        )
    except Refused as exc:
        fix_ref = {"radii": str(exc), "b": str(exc)}
    if radii is None and "r_r" in fix_est and "r_l" in fix_est:
        cov = np.array(f.details["pose_fixes"]["cov_r"])
        how = "pose fixes"
        if "r_r" in f.refused:
            how += f" (the straight push: {f.refused.pop('r_r')})"
            f.refused.pop("r_l")
        radii = Radii(fix_est["r_r"].value, fix_est["r_l"].value, cov, how)
    elif radii is None and push is None:
        why = fix_ref.get("radii", "")
        f.refused["r_r"] = f.refused["r_l"] = (
            "needs a straight push of known length (--distance-m) or pose fixes"
            + (f" ({why})" if why else "")
        )
    return radii, (fix_est, fix_ref)


def _half_track(
    series: Sequence[Series],
    radii: Radii | None,
    fixes: tuple[dict[str, Estimate], dict[str, str]],
    push: _Push | None,
    cfg: WalkerConfig,
    f: _Findings,
) -> None:
    """``b``: the gyro (with the calibrated radii, else the config's); else the pose fixes'
    (``fixes``: their estimates and refusals). Then the radii, their heading correction
    (which took the config's ``b``) made once more with the estimate."""
    fix_est, fix_ref = fixes
    if radii is not None:
        rad_b = radii
    else:
        rr, rl = cfg.calibration.r_r or cfg.robot.r, cfg.calibration.r_l or cfg.robot.r
        rad_b = Radii(rr, rl, np.zeros((2, 2)), f"config's ({rr:g}, {rl:g} m)")
    try:
        b_est, f.details["gyro"] = half_track_from_gyro(series, rad_b, cfg.estimator.still_s)
        radii_from = "calibrated" if radii is not None else rad_b.method
        f.found("b", b_est, f"turns measured by the gyro, with the {radii_from} radii")
    except Refused as exc:
        if "b" in fix_est:
            f.found("b", fix_est["b"], "pose fixes")
        else:
            f.refused["b"] = f"gyro: {exc}; pose fixes: {fix_ref.get('b', 'none')}"
    if radii is not None and radii.used_b and "b" in f.est:
        assert push is not None  # (only the straight push's radii use b)
        radii = push.radii(f.est["b"].value)
    if radii is not None:
        e_r, e_l = radii.estimates()
        f.found("r_r", e_r, radii.method)
        f.found("r_l", e_l, radii.method)


def calibrate(
    logs: Sequence[BusLog],
    cfg: WalkerConfig,
    proto: Protocol | None = None,
    *,
    straight: StraightPush | None = None,
    latency: float = 1e-3,
) -> Calibration:
    """Every calibration estimate the logs allow (module docstring); ``straight`` is the
    straight push of measured length (its log is also used for the brakes, once)."""
    proto = proto or load()
    all_logs = list(logs)
    if straight is not None and not any(lg is straight.log for lg in all_logs):
        all_logs.append(straight.log)
    series = [decode(lg, cfg, proto, latency) for lg in all_logs]
    push = None
    if straight is not None:
        s = next(s for lg, s in zip(all_logs, series, strict=True) if lg is straight.log)
        push = _Push(s, straight, cfg.estimator.still_s)
    f = _Findings()
    radii, fixes = _radii(series, push, cfg, f)
    _half_track(series, radii, fixes, push, cfg, f)
    b_est, b_ref, f.details["brakes"] = brakes(series, cfg, proto)
    for k, e in b_est.items():
        f.found(k, e, "BrakeStatus torques against the commanded gains")
    f.refused.update(b_ref)
    return f.calibration()


# ---------------------------------------------------------------------------------------------
# The calibration walks in the rig.


class _BenchPort:
    """The emulator's port on a bench: what it sends is logged at the emulator's time; the
    calibration controller's frames are logged and handed to it (:meth:`deliver`)."""

    def __init__(self) -> None:
        self.frames: list[LoggedFrame] = []
        self.inbox: list[RxFrame] = []
        self.now: Callable[[], float] = lambda: 0.0
        self.send_errors = 0
        self.last_error: str | None = None

    def send(self, frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        self.frames.append(LoggedFrame(round(self.now(), TIME_DIGITS), frame_id, bytes(data)))
        return True

    def deliver(self, t: float, frame_id: int, data: bytes) -> None:
        self.frames.append(LoggedFrame(round(t, TIME_DIGITS), frame_id, bytes(data)))
        self.inbox.append(RxFrame(frame_id, bytes(data)))

    def drain(self, limit: int = 10_000) -> list[RxFrame]:
        out, self.inbox = self.inbox[:limit], self.inbox[limit:]
        return out

    def close(self) -> None:
        pass


RIG_STAND_S = 2.0
"""Standing before each calibration walk and after it (brakes holding), s."""
RIG_PUSH_N = 20.0
"""The technician's push, N."""
RIG_DISTANCE_M = 4.0
"""The straight push's length: the push stops there (the emulated user stops at the goal), m."""
RIG_TURN_RADIUS_M = 1.0
"""The turn walk's radius (a right U-turn), m."""
RIG_LEVELS = (1.0, 2.0, 0.7, 1.5, 0.5, 1.2)
"""The gain steps, times the mean of ``Kc``, every :data:`RIG_DWELL_S`."""
RIG_DWELL_S = 1.5
RIG_MAX_S = 90.0
"""A calibration walk ends by this time whatever happens, s."""


def _rig_scenario(sc: Scenario, goal: tuple[float, float, float], name: str) -> Scenario:
    """The calibration walk of ``sc``'s walker: its plant and sensors on level ground, a
    straight push (no push offset, no yaw moment), no faults, from the origin."""
    plant = dataclasses.replace(sc.plant, slope_rad=0.0, push_offset_m=0.0, yaw_moment_Nm=0.0)
    return dataclasses.replace(
        sc,
        name=f"{sc.name}-calibration-{name}",
        start=(0.0, 0.0, 0.0),
        goal=goal,
        waypoints=None,
        force=ForceSpec(profile="steps", times=(0.0, RIG_STAND_S), levels=(0.0, RIG_PUSH_N)),
        plant=plant,
        faults=(),
        duration_s=RIG_MAX_S,
    )


Steer = Callable[[float, PlantState, float], float]
"""The technician's steering, called every 10 ms: (time since the push began, true state,
distance rolled) -> the differential ``u`` of the gains (the right one ``K (1 + u)``, the
left ``K (1 - u)``)."""
RIG_DT = 0.01
"""The calibration controller's period, s."""


class _Steer:
    """Heading hold by differential braking, PID on ``theta - theta_d(s)`` (the wanted
    heading along the distance rolled), with the turn rate's error as the derivative and an
    optional feed-forward. Subclasses give the wanted heading, rate and feed-forward."""

    KP, KD, KI, U_MAX = 8.0, 4.0, 4.0, 0.8

    def __init__(self) -> None:
        self.integral = 0.0

    def wanted(self, st: PlantState, s_rolled: float) -> tuple[float, float, float]:
        raise NotImplementedError

    def __call__(self, tp: float, st: PlantState, s_rolled: float) -> float:
        th_d, w_d, ff = self.wanted(st, s_rolled)
        e = st.theta - th_d
        if abs(st.v) > 0.02:
            self.integral += self.KI * e * RIG_DT
            self.integral = min(max(self.integral, -self.U_MAX), self.U_MAX)
        return ff + self.integral + self.KP * e + self.KD * (st.w - w_d)


class _StraightSteer(_Steer):
    """Along the x axis: the heading wanted points back to the line."""

    def wanted(self, st: PlantState, s_rolled: float) -> tuple[float, float, float]:
        return -math.atan(st.y / 0.5), 0.0, 0.0


class _TurnSteer(_Steer):
    """Half a metre straight, a right U-turn of :data:`RIG_TURN_RADIUS_M`, straight back."""

    def __init__(self, b: float) -> None:
        super().__init__()
        self.b = b

    def wanted(self, st: PlantState, s_rolled: float) -> tuple[float, float, float]:
        R, s0 = RIG_TURN_RADIUS_M, 0.5
        if s_rolled < s0:
            return 0.0, 0.0, 0.0
        if s_rolled < s0 + math.pi * R:
            return -(s_rolled - s0) / R, -st.v / R, self.b / R
        return -math.pi, 0.0, 0.0


def _run_walk(
    sc: Scenario, cfg: WalkerConfig, proto: Protocol, steer: Steer
) -> tuple[BusLog, PlantEmulator]:
    """One calibration walk: the emulator's nodes and a calibration controller that commands
    gain steps of :data:`RIG_LEVELS` with the technician's steering (``steer``, from the
    true state: the hands that keep the walker on the line), then ``HOLD`` once the push is
    over (the emulator's user stops at the goal line), for :data:`RIG_STAND_S`."""
    port = _BenchPort()
    emu = PlantEmulator(port, sc, cfg, start_time=0.0)
    port.now = lambda: emu.time
    tx = E2ESender(proto)
    K0 = 0.5 * (cfg.controller.Kc[0] + cfg.controller.Kc[1])
    K_max = cfg.brake.K_max
    lim = cfg.brake.torque_max_Nm
    dt = RIG_DT
    s_rolled, t_hold = 0.0, None
    k = 0
    while True:
        t = 0.005 + k * dt
        k += 1
        emu.advance_to(t)
        st = emu.state
        s_rolled += abs(st.v) * dt
        if emu.reached_at is not None and t_hold is None:
            t_hold = t
        if t_hold is not None or t >= RIG_MAX_S - 0.5:
            t_hold = t_hold if t_hold is not None else t
            mode, Kr, Kl = "HOLD", K0, K0
            if t >= t_hold + RIG_STAND_S or t >= RIG_MAX_S:
                break
        else:
            tp = t - RIG_STAND_S
            level = RIG_LEVELS[int(max(tp, 0.0) // RIG_DWELL_S) % len(RIG_LEVELS)]
            u = steer(tp, st, s_rolled) if tp >= 0 else 0.0
            u = min(max(u, -_Steer.U_MAX), _Steer.U_MAX)
            Kr = min(K0 * level * (1 + u), K_max)
            Kl = min(K0 * level * (1 - u), K_max)
            mode = "GUIDE"
        fid, data = tx.encode(
            "BrakeCommand", {"mode": mode, "K_r": Kr, "K_l": Kl, "torque_limit": lim}
        )
        port.deliver(t, fid, data)
    log = BusLog(f"<rig:{sc.name}>", "can", port.frames)
    return log, emu


def calibrate_in_rig(sc: Scenario, cfg: WalkerConfig) -> Calibration:
    """Calibrate ``sc``'s walker as a technician would, on a level floor: a straight push of
    :data:`RIG_DISTANCE_M` along x (its length measured: the true distance from the start to
    the end, 2 mm standard uncertainty) and a right U-turn, each standing before and after,
    with the brakes stepping through :data:`RIG_LEVELS`; the frames of the emulated nodes
    (``sc``'s plant and sensors) and of the calibration controller are logged and given to
    :func:`calibrate`, as ``walker-identify`` would be. Deterministic; ``cfg`` is the model
    (``robot``, ``brake``, ``Kc``, ``estimator.still_s``)."""
    proto = load()
    straight_sc = _rig_scenario(sc, (RIG_DISTANCE_M, 0.0, 0.0), "straight")
    turn_sc = _rig_scenario(sc, (-0.3, -2 * RIG_TURN_RADIUS_M, math.pi), "turn")
    log_s, emu_s = _run_walk(straight_sc, cfg, proto, _StraightSteer())
    log_t, _ = _run_walk(turn_sc, cfg, proto, _TurnSteer(cfg.robot.b))
    st = emu_s.state
    length = math.hypot(st.x, st.y)
    return calibrate([log_s, log_t], cfg, proto, straight=StraightPush(log_s, length, 0.002))
