"""bench/bench_peers.py: the peers' metrics against closed forms, and the timed controller
that records walkerd's replans (replayed, they are the same replans)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("casadi")  # bench_peers imports the NMPC peer

from bench_peers import BRAKING_FACTOR, Timed, braking_fraction, metrics, roughness

from walkerd.config import WalkerConfig, override
from walkerd.control.guidance import step as guidance_step
from walkerd.control.model import State
from walkerd.daemon.env import planner_for
from walkerd.sim.controllers import controller_for
from walkerd.sim.simulator import SimResult


@given(st.floats(0.01, 5.0), st.floats(0.1, 3.0), st.integers(1, 5))
def test_roughness_of_a_sine_is_its_mean_slope(A: float, f: float, periods: int) -> None:
    # tau_r = A sin(2 pi f t) over whole periods: mean |tau'| = 4 A f; tau_l constant: 0.
    t = np.linspace(0.0, periods / f, 20001)
    tau_r = A * np.sin(2 * math.pi * f * t)
    got = roughness(t, tau_r, np.full_like(t, -0.3))
    assert got == pytest.approx(4 * A * f / 2, rel=1e-6)


def test_roughness_of_steps_is_their_height_over_the_time() -> None:
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    tau_r = np.where(t < 4.0, -0.2, -0.5)  # one step of 0.3 N m
    tau_l = np.where(t < 6.0, -0.2, -0.1)  # one of 0.1 N m
    assert roughness(t, tau_r, tau_l) == pytest.approx((0.3 + 0.1) / (2 * 10.0))
    assert roughness(t, np.full_like(t, -0.4), np.full_like(t, -0.4)) == 0.0
    assert roughness(t[:1], tau_r[:1], tau_l[:1]) == 0.0


def test_braking_is_a_gain_above_kc_on_either_wheel() -> None:
    Kc = (0.08, 0.08)
    K_r = np.array([0.08, 0.08 * BRAKING_FACTOR, 0.2, 0.08, 0.08, 0.08, 0.08, 0.08])
    K_l = np.array([0.08, 0.08, 0.08, 0.5, 0.08, 0.08, 0.08, 0.0])
    assert braking_fraction(K_r, K_l, Kc) == 2 / 8  # at 1.05 Kc exactly: not braking
    assert braking_fraction(np.array([]), np.array([]), Kc) == 0.0


def test_timed_walkerd_records_replans_that_replay_as_the_same(cfg: WalkerConfig) -> None:
    timed = Timed(controller_for(cfg, "flatness"), record=True)
    route = ((0.0, 4.0, math.pi / 2),)
    s = timed.start(route, (0.0, 0.0, math.pi / 2))
    cmds = []
    for k in range(6):
        meas = State(0.0, 0.1 * k, math.pi / 2, 0.2, 0.0)
        s, cmd = timed.step(s, 0.1 * k, meas, 10.0, k % 2 == 0, 0.0)
        cmds.append(cmd)
    assert len(timed.steps_us) == 6
    assert len(timed.replans) == len(timed.replans_us) == sum(c.replanned for c in cmds) > 0
    pl = planner_for(cfg)
    for r in timed.replans:
        assert r.target == route[0]
        _, again = guidance_step(r.before, r.t, r.state, r.F, True, pl, cfg.path, r.sigma)
        want = next(c for c, k in zip(cmds, range(6), strict=True) if abs(0.1 * k - r.t) < 1e-12)
        assert again.replanned and (again.K_r, again.K_l) == (want.K_r, want.K_l)


def test_metrics_count_the_walk_and_the_gains_wanted(cfg: WalkerConfig) -> None:
    """Rows after the stop are not the walk; a calibrated brake (torque per gain 2) is sent
    half the gain wanted: a gain sent below Kc may be braking."""
    t = np.arange(0.0, 12.0 + 1e-9, 0.01)
    walk = t <= 10.0
    K_sent = np.where(t < 5.0, 0.045, 0.5)  # below Kc (0.08), then above
    trace = {
        "t": t,
        "v": np.where(walk, 0.25, 0.0),
        "tau_r": np.where(t < 5.0, -0.2, -0.4),
        "tau_l": np.full_like(t, -0.2),
        "K_r": K_sent,
        "K_l": np.full_like(t, 0.04),
    }
    summary = {
        "reached": True,
        "goal_error_m": 0.01,
        "heading_error_rad": 0.02,
        "path_deviation_max_m": 0.1,
        "time_s": 10.0,
        "max_abs_w_radps": 0.1,
        "min_gain": 0.04,
        "max_brake_power_W": -1.0,
        "replans": 3,
    }
    res = SimResult(trace, summary, ((0.0, 0.0, 0.0),), None)
    cal = override(cfg, {"calibration.brake_gain_r": 2.0, "calibration.brake_gain_l": 2.0})
    m = metrics(res, cal)
    assert m["time_s"] == 10.0 and m["mean_speed_mps"] == pytest.approx(0.25)
    assert m["braking_fraction"] == 1.0  # 0.045 sent is 0.09 wanted, above 1.05 Kc
    assert m["roughness_Nm_per_s"] == pytest.approx(0.2 / (2 * 10.0))
    # Uncalibrated, 0.045 is what it says: braking only from t = 5 s, rows 501 of 1001.
    assert metrics(res, cfg)["braking_fraction"] == pytest.approx(501 / 1001)
