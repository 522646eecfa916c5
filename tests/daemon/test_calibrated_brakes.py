"""Calibrated brakes (issue 10): brakes that give ``brake_gain`` times the nominal torque per
commanded gain, and the config's ``calibration.brake_gain_r/l`` that says so. The daemon
sends the wanted gains divided by the calibration (:func:`walkerd.control.shaping.sent_gains`)
and its BRAKE_MISMATCH check expects ``gain * K * wheel speed`` of the brake node.

Through the daemon's loop against the emulator on the simulated clock. References: the
guidance step's own output (recorded through ``env_guide``), the emulator's applied gains
(``gain_log``) and its true torques and wheel speeds (``trace``), the DBC's gain scale."""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from testkit import PROTO, Run, assert_always_safe, scenario, walk

from firmware_protocol import FallbackReason
from walkerd.config import WalkerConfig
from walkerd.control.guidance import step as guidance_step
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.sim.scenario import Scenario

GAIN = 1.5  # each brake's torque per commanded gain over the nominal
K_QUANTUM = float(PROTO.message("BrakeCommand").signal("K_r").scale)  # N m s/rad
LATENCY = 0.005  # a command sent at a tick is applied within this (the emulator's next ms)
TIGHT_TOL_NM = 0.05  # a tolerance below what brakes off by 1.5 disagree in this walk


def strong_brakes() -> Scenario:
    """The S-shape on a walker whose brakes give 1.5 times the nominal torque."""
    sc = scenario()
    return dataclasses.replace(
        sc, plant=dataclasses.replace(sc.plant, brake_gain_r=GAIN, brake_gain_l=GAIN)
    )


def calibrated(cfg: WalkerConfig) -> WalkerConfig:
    cal = dataclasses.replace(cfg.calibration, brake_gain_r=GAIN, brake_gain_l=GAIN)
    return dataclasses.replace(cfg, calibration=cal)


def tolerance(cfg: WalkerConfig, tol: float) -> WalkerConfig:
    return dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, brake_torque_tol_Nm=tol))


@dataclass
class Guided:
    """A walk and the gains its guidance step wanted at each tick time (s)."""

    run: Run
    wanted: dict[float, tuple[float, float]] = field(default_factory=dict)

    def applied(self, t: float) -> tuple[float, float]:
        """The gains the emulator's brake node applied at time ``t`` (s)."""
        log = self.run.emu.gain_log
        i = bisect.bisect_right(log_times(self.run), t) - 1
        return log[i][1], log[i][2]


def log_times(run: Run) -> list[float]:
    """The times of the emulator's gain changes (s), cached on the run."""
    times = run.__dict__.get("_log_times")
    if times is None:
        times = run.__dict__["_log_times"] = [e[0] for e in run.emu.gain_log]
    return times


def tick_times(run: Run) -> list[float]:
    """The tick times of the run (s), cached on the run."""
    times = run.__dict__.get("_tick_times")
    if times is None:
        times = run.__dict__["_tick_times"] = [o.t for o in run.outs]
    return times


def guided_walk(sc: Scenario, cfg: WalkerConfig, until: float, **kw: object) -> Guided:
    g = Guided(None)  # type: ignore[arg-type]  # set below

    def guide(gs, t, *args, **kwargs):  # the guidance step, its gains recorded
        out = guidance_step(gs, t, *args, **kwargs)
        g.wanted[t] = (out[1].K_r, out[1].K_l)
        return out

    g.run = walk(sc, cfg, until=until, env_guide=guide, **kw)  # type: ignore[arg-type]
    return g


@pytest.fixture(scope="module")
def calibrated_walk(cfg: WalkerConfig) -> Guided:
    return guided_walk(strong_brakes(), calibrated(cfg), until=70.0, stop_at_rest=True)


@pytest.fixture(scope="module")
def uncalibrated_walk(cfg: WalkerConfig) -> Guided:
    return guided_walk(strong_brakes(), cfg, until=70.0, stop_at_rest=True)


def guiding(g: Guided) -> list[TickOutput]:
    """The ticks whose gains are the guidance's (GUIDING, no speed monitor acting)."""
    outs = [o for o in g.run.outs if o.mode is Mode.GUIDING and not o.speed_limiting]
    assert len(outs) > 1000 and all(o.t in g.wanted for o in outs)
    return outs


def felt(g: Guided, cfg: WalkerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per trace row (every 10 ms) with a wheel turning at least 0.5 rad/s: the tick time
    whose command was in force, the true torque per wheel speed (N m s/rad, right and left:
    the damping the walker feels), and the true disagreement the BRAKE_MISMATCH check
    measures, ``| |tau| - K |omega| |`` of the larger wheel (N m)."""
    tr = g.run.emu.trace()
    p = cfg.robot  # the plant's geometry (nominal radii and track in this walk)
    om_r, om_l = (tr["v"] + p.b * tr["w"]) / p.r, (tr["v"] - p.b * tr["w"]) / p.r
    mismatch = np.maximum(
        np.abs(np.abs(tr["tau_r"]) - tr["K_r"] * np.abs(om_r)),
        np.abs(np.abs(tr["tau_l"]) - tr["K_l"] * np.abs(om_l)),
    )
    turning = (np.abs(om_r) > 0.5) & (np.abs(om_l) > 0.5) & (tr["brake_fallback"] == 0)
    sel = turning & (tr["t"] > 0.0)
    # The trace row at t + 10 ms is sampled before that tick's command arrives.
    tick_t = tr["t"][sel] - 0.01
    per_r, per_l = np.abs(tr["tau_r"][sel] / om_r[sel]), np.abs(tr["tau_l"][sel] / om_l[sel])
    return tick_t, per_r, per_l, mismatch[tr["t"] > 0.0]


def out_at(run: Run, t: float) -> TickOutput | None:
    i = bisect.bisect_left(tick_times(run), t - 1e-6)
    return run.outs[i] if i < len(run.outs) and abs(run.outs[i].t - t) < 1e-6 else None


def assert_no_brake_mismatch(run: Run) -> None:
    assert not [e for o in run.outs for e in o.events if e[0] == "brake_mismatch"]
    assert not [o for o in run.outs if FallbackReason.BRAKE_MISMATCH in o.faults]
    assert not [o for o in run.outs if o.mode is Mode.FAULT]


def assert_reached(run: Run) -> None:
    assert run.emu.reached_at is not None
    assert run.outs[-1].mode is Mode.REACHED


def assert_safe_calibrated(run: Run, cfg: WalkerConfig, gain: float) -> None:
    """:func:`testkit.assert_always_safe` for calibrated brakes: the gains sent are within
    ``[0, K_max]``; outside GUIDING (no monitor acting) they give ``Kc``'s torque, i.e. are
    ``Kc / gain``; DAMP outside GUIDING; the brake node never fell back on its own."""
    K_max, Kc = cfg.brake.K_max, cfg.controller.Kc
    for o in run.outs:
        assert math.isfinite(o.K_r) and math.isfinite(o.K_l)
        assert 0.0 <= o.K_r <= K_max and 0.0 <= o.K_l <= K_max, o
        guiding = o.mode is Mode.GUIDING
        assert o.brake_mode == ("GUIDE" if guiding else "DAMP"), o
        if not guiding and not o.speed_limiting:
            assert (o.K_r * gain, o.K_l * gain) == pytest.approx(Kc), o
    assert all(src == "command" for *_, src in run.emu.gain_log[1:])
    assert not run.emu.brake_fallback


# -- calibrated -----------------------------------------------------------------------------


@pytest.mark.slow  # a whole walk
def test_calibrated_brakes_get_the_wanted_gains_divided_by_their_gain(
    calibrated_walk: Guided, cfg: WalkerConfig
) -> None:
    """Brakes 1.5 times as strong and calibrated so: every BrakeCommand (the tick's output)
    carries the guidance's gains divided by 1.5 (Kc too, outside GUIDING), which the brake
    node applies; the walker feels the torque per wheel speed the guidance wanted; the
    brake node's report matches what the check expects (no BRAKE_MISMATCH); the goal is
    reached."""
    g, K_max = calibrated_walk, cfg.brake.K_max
    for o in guiding(g):
        w = g.wanted[o.t]
        assert (o.K_r, o.K_l) == pytest.approx((min(w[0] / GAIN, K_max), min(w[1] / GAIN, K_max)))
        assert o.K_r != pytest.approx(w[0])  # (divided: the guidance's gains are not sent)
    # What the brake node applied: each command within a few ms, to the DBC's scale.
    for o in g.run.outs[:-1]:
        assert g.applied(o.t + LATENCY) == pytest.approx((o.K_r, o.K_l), abs=K_QUANTUM / 2 + 1e-9)
    # The damping the walker feels is the guidance's.
    tick_t, per_r, per_l, _ = felt(g, cfg)
    checked = 0
    for t, kr, kl in zip(tick_t, per_r, per_l, strict=True):
        o = out_at(g.run, float(t))
        if o is None or o.mode is not Mode.GUIDING or o.speed_limiting:
            continue
        w = g.wanted[o.t]
        assert (kr, kl) == pytest.approx(w, abs=GAIN * K_QUANTUM), (t, kr, kl, w)
        checked += 1
    assert checked > 1000
    assert_no_brake_mismatch(g.run)
    assert_reached(g.run)
    assert_safe_calibrated(g.run, cfg, GAIN)


# -- uncalibrated ---------------------------------------------------------------------------


@pytest.mark.slow
def test_uncalibrated_strong_brakes_are_within_the_mismatch_tolerance(
    uncalibrated_walk: Guided, calibrated_walk: Guided, cfg: WalkerConfig
) -> None:
    """The same brakes with the default (uncalibrated) config: the guidance's gains are sent
    as they are and the walker feels 1.5 times the damping the guidance wanted. BRAKE_MISMATCH
    is documented for a brake node whose reported torque is off ``K * wheel speed`` by more
    than ``daemon.brake_torque_tol_Nm`` (1 N m) for ``brake_mismatch_s``; on the paper's walk
    the brakes only balance a 10 N push (at a steady speed ``F r / 2``, 0.3 N m a wheel), so
    brakes 1.5 times too strong are off by a third of a torque that stays far below 1 N m:
    the check cannot see them, and the code gives no BRAKE_MISMATCH (the truth's largest
    disagreement is asserted below the tolerance). The walk still reaches the goal."""
    g = uncalibrated_walk
    for o in guiding(g):
        assert (o.K_r, o.K_l) == g.wanted[o.t]
    tick_t, per_r, per_l, mismatch = felt(g, cfg)
    checked = 0
    for t, kr, kl in zip(tick_t, per_r, per_l, strict=True):
        o = out_at(g.run, float(t))
        if o is None or o.mode is not Mode.GUIDING or o.speed_limiting:
            continue
        w = g.wanted[o.t]
        assert (kr, kl) == pytest.approx((GAIN * w[0], GAIN * w[1]), abs=GAIN * K_QUANTUM)
        checked += 1
    assert checked > 1000
    tol = cfg.daemon.brake_torque_tol_Nm
    assert TIGHT_TOL_NM < float(np.max(mismatch)) < tol
    assert_no_brake_mismatch(g.run)
    assert_reached(g.run)
    assert_always_safe(g.run, cfg)
    # The calibrated walk's brakes disagree with the plain K * speed just as much (it is the
    # check's expectation, gain * K * speed, that differs).
    assert float(np.max(felt(calibrated_walk, cfg)[3])) > TIGHT_TOL_NM


def test_a_tolerance_below_the_disagreement_shows_the_miscalibration(cfg: WalkerConfig) -> None:
    """With ``brake_torque_tol_Nm`` below what brakes 1.5 times too strong disagree by here:
    uncalibrated, BRAKE_MISMATCH (``why: torque``, the reported torque above the commanded
    gain's) after ``brake_mismatch_s`` of disagreement, FAULT and Kc; calibrated, the check
    expects ``1.5 * K * speed`` and sees no mismatch."""
    tight = tolerance(cfg, TIGHT_TOL_NM)
    plain = walk(strong_brakes(), tight, until=5.0)
    mism = [(o, f) for o in plain.outs for n, f in o.events if n == "brake_mismatch"]
    assert mism
    o, f = mism[0]
    assert f["why"] == "torque" and f["reported"] == f["commanded"]
    assert o.t - f["since"] >= cfg.daemon.brake_mismatch_s - 1e-9
    assert any(tau > 0 for tau in f["torque"])
    assert o.mode is Mode.FAULT and o.reason == FallbackReason.BRAKE_MISMATCH
    assert (o.K_r, o.K_l) == cfg.controller.Kc
    assert_always_safe(plain, cfg)

    cal = walk(strong_brakes(), calibrated(tight), until=15.0)
    assert_no_brake_mismatch(cal)
    assert [o for o in cal.outs if o.mode is Mode.GUIDING]
    assert_safe_calibrated(cal, cfg, GAIN)
