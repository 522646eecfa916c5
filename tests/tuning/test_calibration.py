"""Calibration (walkerd/tuning/calibration.py, ``walker-identify --calibrate``) on synthetic
logs of known truth: wheel radii 7 % below the model and the left one 2 % more, the half
track 5 % wide, brake gains 0.5 and 1.5, a 0.2 s servo lag, with encoder quantisation, gyro
bias and noise, torque noise and pose-fix noise.

The logs are made here, independently of the estimators: the walker's motion is written
down (speed and turn rate over time), the wheel angles, heading and position are its
integrals on a 0.2 ms grid, each brake's actual gain follows the commanded one through the
exact first-order lag, and the frames are encoded with the DBC's codec at the nodes' periods.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from testkit import BRAKE_FAULTS, CFG, call_json

from firmware_protocol import E2ESender, load
from walkerd.cli.walker_identify import main
from walkerd.config import load_config
from walkerd.tuning.calibration import KEYS, Calibration, StraightPush, calibrate
from walkerd.tuning.logs import BusLog, LoggedFrame, LogWriter

PROTO = load()
R, B = CFG.robot.r, CFG.robot.b
TRUTH = {
    "r_r": 0.93 * R,
    "r_l": 0.93 * 0.98 * R,
    "b": 1.05 * B,
    "brake_gain_r": 0.5,
    "brake_gain_l": 1.5,
    "brake_lag_s": 0.2,
}
H = 2e-4  # the synthetic world's grid, s
LATENCY = 1e-3  # a command acts this long after its timestamp (the brake node's next tick)


@dataclass(frozen=True)
class Phase:
    """``stand`` for ``dur`` s, or a push of ``dur`` s turning by ``turn`` rad."""

    kind: str
    dur: float
    turn: float = 0.0


SESSION = (
    Phase("stand", 2.0),
    Phase("push", 12.0),
    Phase("stand", 2.0),
    Phase("push", 14.0, -math.pi),
    Phase("stand", 2.0),
)
STRAIGHT = (Phase("stand", 2.0), Phase("push", 12.0), Phase("stand", 2.0))
TURN = (Phase("stand", 2.0), Phase("push", 14.0, -math.pi), Phase("stand", 2.0))


@dataclass
class Synthetic:
    log: BusLog
    lengths: list[float]  # each push's length (the rear-axle centre's path), m


def _smooth_window(tau: np.ndarray, dur: float, ramp: float) -> np.ndarray:
    """0 at both ends, 1 in between, sin^2 ramps of ``ramp`` s."""
    up = np.clip(tau / ramp, 0, 1)
    down = np.clip((dur - tau) / ramp, 0, 1)
    return np.sin(0.5 * np.pi * up) ** 2 * np.sin(0.5 * np.pi * down) ** 2


def synth(
    phases: tuple[Phase, ...] = SESSION,
    seed: int = 0,
    *,
    truth: dict[str, float] = TRUTH,
    gyro: bool = True,
    status: bool = True,
    steps: bool = True,
    fixes: float | None = None,
    encoder_delay: float = 0.0,
    name: str = "synthetic",
) -> Synthetic:
    """A log of ``phases`` (module docstring); ``steps``: the gains step every 1.3 s (right)
    and 1.7 s (left), else constant; ``fixes``: pose fixes every second with this noise (m;
    a tenth of it in rad, at least 0.01 rad); ``encoder_delay``: the encoder frames carry
    the angles of this long before (s)."""
    rng = np.random.default_rng(seed)
    total = sum(p.dur for p in phases)
    n = round(total / H) + 1
    t = H * np.arange(n)
    v, w = np.zeros(n), np.zeros(n)
    lengths, t0 = [], 0.0
    for p in phases:
        sel = (t >= t0) & (t < t0 + p.dur)
        tau = t[sel] - t0
        if p.kind == "push":
            v[sel] = 0.35 * _smooth_window(tau, p.dur, 1.0) * (1 + 0.25 * np.sin(tau / 0.37))
            lengths.append(float(np.trapezoid(v[sel], dx=H)))
            if p.turn:
                c = _smooth_window(tau, p.dur, 0.3 * p.dur) * v[sel]
                w[sel] = p.turn * c / float(np.trapezoid(c, dx=H))
        t0 += p.dur
    rr, rl, b = truth["r_r"], truth["r_l"], truth["b"]
    om_r, om_l = (v + b * w) / rr, (v - b * w) / rl

    def cumtrapz(y: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * H)])

    phi_r, phi_l, th = cumtrapz(om_r), cumtrapz(om_l), cumtrapz(w)
    x, y = cumtrapz(v * np.cos(th)), cumtrapz(v * np.sin(th))

    # Commands every 10 ms (phase 5 ms), GUIDE.
    tc = np.arange(0.005, total, 0.01)
    if steps:
        lv_r = rng.uniform(0.04, 0.3, size=int(total / 1.3) + 2)
        lv_l = rng.uniform(0.04, 0.3, size=int(total / 1.7) + 2)
        Kr, Kl = lv_r[(tc // 1.3).astype(int)], lv_l[(tc // 1.7).astype(int)]
    else:
        Kr, Kl = np.full(tc.size, 0.12), np.full(tc.size, 0.12)
    Kr, Kl = np.round(Kr / 5e-5) * 5e-5, np.round(Kl / 5e-5) * 5e-5  # the DBC's resolution
    # The actual gains: the lag of the applied command (exact between command times).
    T = truth["brake_lag_s"]
    ta = tc + LATENCY
    Ka = np.zeros((tc.size, 2))  # actual gains at each command's application
    cur = np.array([Kr[0], Kl[0]])
    for j in range(tc.size):
        if j:
            decay = math.exp(-(ta[j] - ta[j - 1]) / T) if T > 0 else 0.0
            cur = np.array([Kr[j - 1], Kl[j - 1]]) + (cur - [Kr[j - 1], Kl[j - 1]]) * decay
        Ka[j] = cur

    def actual(ts: float) -> np.ndarray:
        j = int(np.searchsorted(ta, ts, side="right")) - 1
        if j < 0:
            return np.array([Kr[0], Kl[0]])
        decay = math.exp(-(ts - ta[j]) / T) if T > 0 else 0.0
        K = np.array([Kr[j], Kl[j]])
        return K + (Ka[j] - K) * decay

    q = 2 * math.pi / 4096
    tx = E2ESender(PROTO)
    frames: list[tuple[float, int, bytes]] = []

    def at(ts: float) -> int:
        return min(round(ts / H), n - 1)

    def send(ts: float, msg: str, sig: dict) -> None:
        fid, data = tx.encode(msg, sig)
        frames.append((round(ts, 6), fid, data))

    bias = 0.004
    for k in range(int(total / 0.001)):
        ts = k * 1e-3
        ms = k % 1000
        i = at(ts)
        if ms % 10 == 0:
            ie = at(max(ts - encoder_delay, 0.0))
            send(
                ts,
                "EncoderData",
                {
                    "fault_r": 0,
                    "fault_l": 0,
                    "counts_r": math.floor(phi_r[ie] / q),
                    "counts_l": math.floor(phi_l[ie] / q),
                },
            )
        if ms % 10 == 5:
            j = int(np.searchsorted(tc, ts - 1e-9))
            if j < tc.size:
                send(
                    ts,
                    "BrakeCommand",
                    {"mode": "GUIDE", "K_r": Kr[j], "K_l": Kl[j], "torque_limit": 12.0},
                )
        if status and ms % 20 == 2:
            g = actual(ts)
            tr = truth["brake_gain_r"] * g[0] * om_r[i] + rng.normal(0, 0.005)
            tl = truth["brake_gain_l"] * g[1] * om_l[i] + rng.normal(0, 0.005)
            send(
                ts,
                "BrakeStatus",
                {
                    "mode": "GUIDE",
                    "torque_r": tr,
                    "torque_l": tl,
                    "fallback_active": 0,
                    "fallback_reason": "NONE",
                    **dict.fromkeys(BRAKE_FAULTS, 0),
                },
            )
        if gyro and ms % 10 == 6:
            rate = w[i] + bias + rng.normal(0, 0.005)
            send(ts, "ImuData", {"valid": 1, "saturated": 0, "yaw_rate": rate})
        if fixes is not None and ms == 500:
            s_th = max(fixes / 10, 0.01)
            th_f = (th[i] + rng.normal(0, s_th) + math.pi) % (2 * math.pi) - math.pi
            send(
                ts,
                "PoseFix",
                {
                    "x": x[i] + rng.normal(0, fixes),
                    "y": y[i] + rng.normal(0, fixes),
                    "theta": th_f,
                    "sigma_xy": fixes,
                    "sigma_theta": s_th,
                },
            )
    frames.sort(key=lambda f: f[0])  # stable: each millisecond's frames in the order sent
    log = BusLog(name, "can", [LoggedFrame(*f) for f in frames])
    return Synthetic(log, lengths)


def write_log(syn: Synthetic, path: Path) -> Path:
    with LogWriter(path, channel="vcan0") as w:
        for f in syn.log.frames:
            w.write(f.t, f.frame_id, f.data)
    return path


def covered(cal: Calibration, key: str, truth: float = math.nan) -> bool:
    """The truth within the estimate's 95 % interval."""
    lo, hi = cal.estimates[key].ci95
    return lo <= (TRUTH[key] if math.isnan(truth) else truth) <= hi


def near(cal: Calibration, key: str, n_se: float = 3.0) -> bool:
    """The truth within ``n_se`` standard errors (for the tests of one walk beside the main
    one: a 95 % interval misses one time in twenty; the coverage is the slow test's)."""
    e = cal.estimates[key]
    return abs(e.value - TRUTH[key]) <= n_se * e.se


@pytest.fixture(scope="module")
def session() -> Synthetic:
    return synth()


@pytest.fixture(scope="module")
def session_cal(session: Synthetic) -> Calibration:
    push = StraightPush(session.log, session.lengths[0], 0.002)
    return calibrate([session.log], CFG, PROTO, straight=push)


# Widths an interval must stay within (relative to the truth; the lag's in seconds): what
# these logs can tell, not a formality.
MAX_WIDTH = {
    "r_r": 0.005,
    "r_l": 0.005,
    "b": 0.03,
    "brake_gain_r": 0.03,
    "brake_gain_l": 0.03,
    "brake_lag_s": 0.05,
}


def test_every_estimate_covers_the_truth_with_a_sensible_interval(
    session_cal: Calibration,
) -> None:
    cal = session_cal
    assert not cal.refused, cal.refused
    for k in KEYS:
        e = cal.estimates[k]
        lo, hi = e.ci95
        assert lo <= TRUTH[k] <= hi, (k, e, TRUTH[k])
        width = hi - lo if k == "brake_lag_s" else (hi - lo) / TRUTH[k]
        assert 0 < width < MAX_WIDTH[k], (k, e)
    # And close: the radii within 0.2 %, b within 1 %, the gains within 2 %, the lag 10 ms.
    rel = {k: abs(cal.estimates[k].value / TRUTH[k] - 1) for k in KEYS}
    assert rel["r_r"] < 0.002 and rel["r_l"] < 0.002, rel
    assert rel["b"] < 0.01 and rel["brake_gain_r"] < 0.02 and rel["brake_gain_l"] < 0.02, rel
    assert abs(cal.estimates["brake_lag_s"].value - TRUTH["brake_lag_s"]) < 0.01


def test_the_model_would_be_wrong(session_cal: Calibration) -> None:
    """The estimates mean something: the model's values are far outside the intervals."""
    cal = session_cal
    model = {"r_r": R, "r_l": R, "b": B, "brake_gain_r": 1, "brake_gain_l": 1, "brake_lag_s": 0}
    for k, m in model.items():
        assert not covered(cal, k, m), k


@pytest.mark.slow
def test_intervals_cover_the_truth_about_95_percent_of_the_time() -> None:
    """Ten walks with other noise and gain steps (and the geometry from pose fixes on ten
    more): the 95 % intervals cover the truth in at least 85 % of the 90 cases, and no
    estimate is off by more than 4 standard errors."""
    hits, total = 0, 0
    for seed in range(1, 11):
        s = synth(seed=seed)
        cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
        assert not cal.refused, (seed, cal.refused)
        for k in KEYS:
            e = cal.estimates[k]
            hits += covered(cal, k)
            total += 1
            assert abs(e.value - TRUTH[k]) < 4 * e.se + 1e-4, (seed, k, e)
        # The geometry from pose fixes alone (no distance, no gyro) on the same walk.
        f = synth(seed=seed, gyro=False, fixes=0.05)
        calf = calibrate([f.log], CFG, PROTO)
        for k in ("r_r", "r_l", "b"):
            e = calf.estimates[k]
            hits += covered(calf, k)
            total += 1
            assert abs(e.value - TRUTH[k]) < 4 * e.se, (seed, k, e)
    assert hits >= 0.85 * total, (hits, total)


def test_separate_straight_and_turn_logs() -> None:
    a, b = synth(STRAIGHT, 3, name="straight"), synth(TURN, 4, name="turn")
    cal = calibrate([a.log, b.log], CFG, PROTO, straight=StraightPush(a.log, a.lengths[0], 0.002))
    assert not cal.refused
    for k in ("r_r", "r_l", "b", "brake_gain_r", "brake_gain_l"):
        assert near(cal, k), (k, cal.estimates[k])


def test_without_the_gyro_b_is_refused_and_says_why_the_others_are_made() -> None:
    s = synth(gyro=False)
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    assert set(cal.refused) == {"b"}
    assert "ImuData" in cal.refused["b"] and "PoseFix" in cal.refused["b"]
    for k in ("r_r", "r_l", "brake_gain_r", "brake_gain_l", "brake_lag_s"):
        assert near(cal, k), (k, cal.estimates[k])
    assert "assumed straight" in cal.methods["r_r"]


def test_without_the_distance_the_radii_are_refused() -> None:
    s = synth()
    cal = calibrate([s.log], CFG, PROTO)
    assert set(cal.refused) == {"r_r", "r_l"}
    assert "--distance-m" in cal.refused["r_r"]
    # b is then relative to the config's radii (7 % and 9 % off): said in its method.
    assert "config's" in cal.methods["b"]


def test_constant_gains_leave_the_lag_undetermined() -> None:
    s = synth(STRAIGHT, steps=False)
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    assert "brake_lag_s" in cal.refused and "steps" in cal.refused["brake_lag_s"]
    assert "b" in cal.refused and "turn" in cal.refused["b"]  # a straight push only
    for k in ("brake_gain_r", "brake_gain_l"):
        assert near(cal, k), (k, cal.estimates[k])


def test_without_brake_status_the_brakes_are_refused() -> None:
    s = synth(status=False)
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    assert set(cal.refused) == {"brake_gain_r", "brake_gain_l", "brake_lag_s"}
    assert all("BrakeStatus" in why for why in cal.refused.values())
    for k in ("r_r", "r_l", "b"):
        assert near(cal, k)


def test_late_encoder_data_are_fitted_as_a_delay() -> None:
    """Encoder frames 50 ms late against the torques (a transport delay): the gains and the
    lag are still right, and the delay is found."""
    s = synth(STRAIGHT, 7, encoder_delay=0.05)
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    for k in ("brake_gain_r", "brake_gain_l", "brake_lag_s"):
        assert near(cal, k), (k, cal.estimates[k])
    assert cal.details["brakes"]["encoder_delay_s"]["value"] == pytest.approx(0.05, abs=2e-3)


def test_a_lag_free_brake_gives_an_interval_from_zero() -> None:
    s = synth(STRAIGHT, truth={**TRUTH, "brake_lag_s": 0.0})
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    lo, hi = cal.estimates["brake_lag_s"].ci95
    assert lo == 0.0 and 0 < hi < 0.02


def test_geometry_from_pose_fixes_alone() -> None:
    """No distance, no gyro: the radii and b from fixes every second (5 cm, 0.01 rad):
    within 3 standard errors (the coverage is the slow test's), intervals under 5 %."""
    s = synth(gyro=False, fixes=0.05)
    cal = calibrate([s.log], CFG, PROTO)
    for k in ("r_r", "r_l", "b"):
        assert cal.methods[k] == "pose fixes"
        e = cal.estimates[k]
        lo, hi = e.ci95
        assert abs(e.value - TRUTH[k]) < 3 * e.se and (hi - lo) / TRUTH[k] < 0.05, (k, e)


def test_fragment_loads_and_apply_sets_the_section(
    session_cal: Calibration, tmp_path: Path
) -> None:
    path = session_cal.write(tmp_path / "cal.yaml", "synthetic")
    text = path.read_text()
    assert text.count("95 % CI") == len(KEYS)
    cfg = load_config(path)
    applied = session_cal.apply(CFG)
    for k in KEYS:
        v = session_cal.estimates[k].value
        assert getattr(cfg.calibration, k) == pytest.approx(v, rel=1e-5)
        assert getattr(applied.calibration, k) == v
    assert applied.robot == CFG.robot and applied.brake == CFG.brake
    assert not list(tmp_path.glob(".cal.yaml*"))  # written atomically: no temporary left


def test_a_refused_estimate_is_left_out_of_the_fragment(tmp_path: Path) -> None:
    s = synth(gyro=False)
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    cfg = load_config(cal.write(tmp_path / "cal.yaml", "synthetic"))
    assert cfg.calibration.b is None  # the default: robot.b
    assert cfg.calibration.r_r == pytest.approx(cal.estimates["r_r"].value, rel=1e-5)
    assert "# b not estimated: " in (tmp_path / "cal.yaml").read_text()


def test_an_estimate_outside_the_config_bounds_is_refused() -> None:
    s = synth(STRAIGHT, truth={**TRUTH, "brake_gain_r": 0.02})  # below the bound 0.05
    cal = calibrate([s.log], CFG, PROTO, straight=StraightPush(s.log, s.lengths[0], 0.002))
    assert "range" in cal.refused.get("brake_gain_r", ""), cal.refused


# ---------------------------------------------------------------------------------------------
# The command line.


@pytest.fixture(scope="module")
def session_log(session: Synthetic, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(session, tmp_path_factory.mktemp("cal") / "session.log")


def test_cli_writes_a_fragment_that_loads(
    session: Synthetic, session_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frag = tmp_path / "calibration.yaml"
    L = session.lengths[0]
    args = (session_log, "--distance-m", f"{L:.4f}", "--length-sd", "0.002")
    code, r, err = call_json(main, capsys, *args, "--calibration-out", frag)
    assert code == 0, err
    cal = r["calibration"]
    assert cal["refused"] == {}
    cfg = load_config(frag)
    for k in KEYS:
        lo, hi = cal[k]["ci95"]
        assert lo <= TRUTH[k] <= hi, (k, cal[k])
        assert getattr(cfg.calibration, k) == pytest.approx(cal[k]["value"], rel=1e-5)
    # m and I: this log has no HandleForce: not estimated, and said so (not an error here).
    assert r["m"] is None and "HandleForce" in r["model_refused"]
    # The printed form names every estimate.
    code = main([str(a) for a in args] + ["--calibrate"])
    out = capsys.readouterr().out
    assert code == 0 and all(k in out for k in KEYS) and "not estimated" in out


def test_cli_missing_data_exits_2_with_the_reason_and_still_writes_the_others(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    s = synth(gyro=False)
    log = write_log(s, tmp_path / "nogyro.log")
    frag = tmp_path / "calibration.yaml"
    code, r, err = call_json(
        main, capsys, log, "--distance-m", f"{s.lengths[0]:.4f}", "--calibration-out", frag
    )
    assert code == 2
    line = err.strip()
    assert "\n" not in line and line.startswith("walker-identify: calibration: b not estimated")
    assert "ImuData" in line
    assert r["calibration"]["b"] is None and r["calibration"]["r_r"] is not None
    cfg = load_config(frag)
    assert cfg.calibration.b is None and cfg.calibration.r_r is not None


def test_cli_straight_log_apart(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = synth(STRAIGHT, 5, name="straight"), synth(TURN, 6, name="turn")
    la, lb = write_log(a, tmp_path / "straight.log"), write_log(b, tmp_path / "turn.log")
    code, r, err = call_json(
        main,
        capsys,
        lb,
        "--straight",
        la,
        "--distance-m",
        f"{a.lengths[0]:.4f}",
        "--out",
        tmp_path / "out",
    )
    assert code == 0, err
    assert r["r"] is None  # the mean radius needs m/I-grade logs (HandleForce): not these
    cfg = load_config(tmp_path / "out" / "calibration.yaml")
    assert cfg.calibration.b == pytest.approx(r["calibration"]["b"]["value"], rel=1e-5)
    assert not (tmp_path / "out" / "identified.yaml").exists()  # m, I not estimated
    assert (tmp_path / "out" / "identify.json").exists()


def test_cli_argument_errors(session_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(session_log), "--distance-m", "3", "--length", "3"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main([str(session_log), "--distance-m", "-1"]) == 2
    assert "positive" in capsys.readouterr().err


def test_cli_fragment_asks_for_m_and_i(
    session: Synthetic, session_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Calibrating with --fragment: m and I were asked for, so their absence is an error."""
    code, _, err = call_json(
        main, capsys, session_log, "--calibrate", "--fragment", tmp_path / "f.yaml"
    )
    assert code == 2 and "HandleForce" in err
