"""The S-shape through the bus: the offline acceptance, the offline trajectory, determinism
and bit-identical replay."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from testkit import Run, assert_always_safe, assert_passive, scenario, walk

from walkerd.config import WalkerConfig
from walkerd.control.guidance import step as guidance_step
from walkerd.daemon.replay import first_divergence
from walkerd.daemon.tick import Mode
from walkerd.rig.demo import run_demo
from walkerd.sim.simulator import simulate

pytestmark = pytest.mark.slow  # whole walks (the S-shape to its goal, two 6 s, 12 s, 20 s)


def test_s_shape_through_the_bus_meets_section_v(s_shape_run: Run, cfg: WalkerConfig) -> None:
    run = s_shape_run
    reached = run.first(lambda o: o.mode is Mode.REACHED)
    assert reached is not None
    tr = run.emu.trace()
    i = int(np.searchsorted(tr["t"], reached.t))
    x, y, th = tr["x"][i], tr["y"][i], tr["theta"][i]
    assert math.hypot(x - 6.0, y - 6.0) <= 0.10
    assert abs(math.remainder(th - math.pi / 2, 2 * math.pi)) <= 0.05
    upto = tr["t"] <= reached.t
    assert np.max(np.abs(tr["w"][upto])) <= 0.2
    guided = [o for o in run.outs if o.mode is Mode.GUIDING]
    assert guided
    # Passive throughout: gains never negative, brake torque never forward, power never in.
    st = run.emu.state
    assert_passive(
        min(min(o.K_r, o.K_l) for o in run.outs), st.max_forward_torque, st.max_brake_power
    )
    # Every tick safe; the brake node never fell back to its own timeout after the boot.
    assert_always_safe(run, cfg)


def test_trajectory_matches_walker_sim(s_shape_run: Run, cfg: WalkerConfig) -> None:
    """Through the bus (10 ms ticks, odometry from counts) vs offline (true state, 0.25 s):
    the two paths stay within a few centimetres."""
    off = simulate(scenario(), cfg)
    tr = s_shape_run.emu.trace()
    A = np.c_[tr["x"], tr["y"]][tr["t"] <= off.summary["time_s"]]
    B = np.c_[off.trace["x"], off.trace["y"]]
    d = np.sqrt(((A[::5, None, :] - B[None, ::2, :]) ** 2).sum(-1)).min(axis=1)
    assert float(d.max()) < 0.05


def test_demo_summary_has_walker_sim_keys(cfg: WalkerConfig) -> None:
    res = run_demo(scenario("s-shape-20N"), cfg)
    off = simulate(scenario("s-shape-20N"), cfg)
    assert set(res.summary) == set(off.summary) | {"faults"}  # faults: the daemon's (demo only)
    assert res.summary["faults"] == []
    assert res.summary["reached"] and res.summary["goal_error_m"] <= 0.10
    assert abs(res.summary["mean_speed_mps"] - off.summary["mean_speed_mps"]) < 0.02


def test_two_runs_give_identical_command_streams(cfg: WalkerConfig) -> None:
    a = walk(scenario(), cfg, until=6.0)
    b = walk(scenario(), cfg, until=6.0)
    ka = [(o.t, o.K_r, o.K_l, o.mode, o.reason) for o in a.outs]
    kb = [(o.t, o.K_r, o.K_l, o.mode, o.reason) for o in b.outs]
    assert len([o for o in a.outs if o.t >= 0.0]) == 600 and ka == kb  # (and the standing)


def test_recorded_run_replays_bit_identically(tmp_path: Path, cfg: WalkerConfig) -> None:
    rec = tmp_path / "ticks.jsonl"
    sc = scenario("push-pull-push", duration_s=20.0)
    run_demo(sc, cfg, record=str(rec))
    n, div = first_divergence(rec)
    assert n == round((20.0 + sc.stand_s) / cfg.daemon.tick_period_s) and div is None
    # And a tampered recording is caught at the tampered tick.
    lines = rec.read_text().splitlines()
    d = json.loads(lines[501])
    d["out"]["K_r"] = d["out"]["K_r"] + 1e-12
    lines[501] = json.dumps(d)
    rec.write_text("\n".join(lines) + "\n")
    n, div = first_divergence(rec)
    assert div is not None and div.index == 500


def test_replay_reproduces_replans_over_budget(tmp_path: Path, cfg: WalkerConfig) -> None:
    """The recorded CPU costs make replay take the same over-budget decisions, including
    the ticks that call the meter twice (a slow replan, then the held plan)."""
    ref: list[Run] = []

    def guide(gs, t, state, F, replan, pl, path, sigma=0.0):
        out = guidance_step(gs, t, state, F, replan, pl, path, sigma)
        if replan and out[1].replanned and int(t * 4) % 3 == 0:
            ref[0].clock.charge(0.007)  # every third replan period: over the 5 ms budget
        return out

    rec = tmp_path / "slow.jsonl"
    run = walk(
        scenario(), cfg, until=12.0, env_guide=guide, actions={0.0: ref.append}, record=str(rec)
    )
    assert run.loop.state.over_budget >= 10
    n, div = first_divergence(rec)
    assert div is None, div
    assert n == run.loop.stats.ticks


def test_a_goal_at_the_start_is_reached_standing(cfg: WalkerConfig) -> None:
    """The goal where the walker stands: REACHED before the first push, and a summary of the
    pose it stood at (the summary of a walk without rows had been a traceback)."""
    sc = scenario(goal=(0.0, 0.0, math.pi / 2), stand_s=3.0, duration_s=20.0)
    s = run_demo(sc, cfg).summary
    assert s["reached"] is True and s["goal_error_m"] == 0.0
    assert s["final_pose"] == [0.0, 0.0, math.pi / 2] and s["max_abs_w_radps"] == 0.0
