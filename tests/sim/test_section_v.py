"""Section V reproduced in closed loop (the acceptance of issue 2), plus other poses and a
plant that differs from the model by 30 %."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from testkit import assert_summary_passive, scenario

from walkerd.config import WalkerConfig
from walkerd.control.algorithm1 import Reason
from walkerd.sim.scenario import ForceSpec, GyroSpec, PlantSpec
from walkerd.sim.simulator import SimResult, simulate

pytestmark = pytest.mark.slow  # every test a whole closed-loop walk (walker-sim)
_cache: dict[str, SimResult] = {}


def run(name: str, cfg: WalkerConfig) -> SimResult:
    if name not in _cache:
        _cache[name] = simulate(scenario(name), cfg)
    return _cache[name]


def assert_reached(res: SimResult) -> None:
    """At the goal: within 0.10 m and 0.05 rad."""
    s = res.summary
    assert s["reached"] and s["goal_error_m"] <= 0.10 and s["heading_error_rad"] <= 0.05


def path_distance(a: SimResult, b: SimResult) -> float:
    """Largest distance from a point of a's path (until the goal) to b's path."""

    def pts(r: SimResult) -> np.ndarray:
        upto = r.trace["t"] <= r.summary["time_s"]
        return np.c_[r.trace["x"][upto], r.trace["y"][upto]]

    A, B = pts(a), pts(b)
    d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    return float(np.sqrt(d2.min(axis=1)).max())


def test_s_shape_10N_meets_section_v(cfg: WalkerConfig) -> None:
    res = run("s-shape", cfg)
    s = res.summary
    assert s["reached"]
    assert s["goal_error_m"] <= 0.10
    assert s["heading_error_rad"] <= 0.05
    assert_summary_passive(res.summary)
    assert s["max_abs_w_radps"] <= 0.2
    assert 0.24 <= s["mean_speed_mps"] <= 0.30
    assert s["waypoints"] == 2
    # The path follows the Dubins path closely (Fig. 5(a): "almost overlapped").
    assert res.dubins_path is not None
    d = np.sqrt(
        (
            (np.c_[res.trace["x"], res.trace["y"]][:, None, :] - res.dubins_path[None, :, :2]) ** 2
        ).sum(-1)
    ).min(axis=1)
    upto = res.trace["t"] <= s["time_s"]
    assert float(d[upto].max()) < 0.15


@pytest.mark.parametrize("fp", [2, 5, 20])
def test_force_variants_overlap_the_10N_path(cfg: WalkerConfig, fp: int) -> None:
    res = run(f"s-shape-{fp}N", cfg)
    assert res.summary["reached"]
    assert_summary_passive(res.summary)
    assert path_distance(res, run("s-shape", cfg)) <= 0.15


def test_push_pull_push_is_stable_and_passive(cfg: WalkerConfig) -> None:
    res = run("push-pull-push", cfg)
    tr, s = res.trace, res.summary
    assert s["reached"]
    assert_summary_passive(res.summary)
    c = cfg.controller
    # While the user pulls (12-15 s) and rests (15-17 s), the gains are Kc from the first
    # controller sample after the low-passed force (controller.force_filter_s) has fallen
    # below F_min: from 10 N to the -5 N pull, after tau ln(15 / (5 + F_min)).
    lag = c.force_filter_s * math.log(15.0 / (5.0 + c.F_min))
    pulled = (tr["t"] >= 12.0 + lag + c.replan_period_s + 1e-6) & (tr["t"] < 17.0)
    assert np.all(tr["F"][pulled] < c.F_min) and pulled.sum() >= 300
    assert np.all(tr["K_r"][pulled] == c.Kc[0]) and np.all(tr["K_l"][pulled] == c.Kc[1])
    assert set(tr["reason"][pulled]) <= {Reason.LOW_FORCE.value, Reason.LOW_SPEED.value}
    # The walker slowed under the pull and picked up again.
    during = (tr["t"] > 13.0) & (tr["t"] < 17.0)
    assert tr["v"][during].min() < 0.1
    assert s["max_abs_w_radps"] <= 0.2


@pytest.mark.parametrize(
    ("start", "goal"),
    [
        ((0.0, 0.0, 0.0), (8.0, 3.0, 0.0)),
        ((0.0, 0.0, math.pi / 2), (-5.0, 6.0, math.pi / 2)),
        ((1.0, 1.0, 0.3), (6.0, -4.0, -1.2)),
        ((0.0, 0.0, math.pi / 2), (6.0, 6.0, 0.0)),
        # A 26 m straight after a short arc: split into legs of at most path.max_leg_m (without
        # the split the plan over the long leg keeps the arc's turn rate and drifts away).
        ((0.0, 0.0, math.pi / 2), (10.0, 25.0, math.pi / 2)),
    ],
)
def test_other_poses_reach_their_goals(cfg: WalkerConfig, start: tuple, goal: tuple) -> None:
    res = simulate(scenario(start=start, goal=goal), cfg)
    s = res.summary
    if math.dist(start[:2], goal[:2]) < 15.0:
        assert_reached(res)
    else:
        # 100 s of walking on the gyro's heading (the default sensors: 0.005 rad/s noise,
        # 0.002 rad/s bias): the bias learnt in the 2 minutes the walker stood before the run
        # is known to 5e-5 rad/s (1 sigma), a heading drift of 0.005 rad and some 0.1 m at
        # the end of the 28 m route (and walkerd's estimate knows it: it stops at the goal line
        # with the pose uncertain, not claiming it); the ideal gyro reaches it exactly.
        stopped = s["reached"] or s["arrived_uncertain"]
        assert stopped and s["goal_error_m"] <= 0.5 and s["heading_error_rad"] <= 0.05
        ideal = dataclasses.replace(
            scenario(start=start, goal=goal).sensors, gyro=GyroSpec(noise_radps=0.0, bias_radps=0.0)
        )
        # (Still uncertain at the goal line, honestly: the odometry's 1 % scale over 28 m.)
        i = simulate(scenario(start=start, goal=goal, sensors=ideal), cfg).summary
        assert i["reached"] or i["arrived_uncertain"]
        assert i["goal_error_m"] <= 0.10 and i["heading_error_rad"] <= 0.05
    assert_summary_passive(s)


@pytest.mark.parametrize("kind", ["flatness", "path_follower"])
@pytest.mark.parametrize(
    "waypoints",
    [
        ((0.0, -3.0, math.pi / 2),),  # the goal 3 m behind the start, facing the same way
        ((0.0, 4.0, math.pi / 2), (0.0, 2.0, math.pi / 2)),  # out, then back behind the goal line
    ],
)
def test_a_goal_behind_the_walker_is_reached_by_going_round(
    cfg: WalkerConfig, kind: str, waypoints: tuple
) -> None:
    """Past the goal line, but far from the goal, is no arrival (the stop criterion's gate
    is a half disc, not a strip): both controllers turn round, come back and reach the goal
    itself, each claim of ``reached`` true (before, both stopped at once, 3 m and 1.8 m off)."""
    sc = scenario(goal=None, waypoints=waypoints, stand_s=5.0, duration_s=200.0)
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, kind=kind))
    s = simulate(sc, cfg).summary
    assert s["reached"] and s["goal_error_m"] <= 0.10 and s["heading_error_rad"] <= 0.05
    assert s["reroutes"] >= 1 and s["time_s"] > 20.0
    assert_summary_passive(s)


@pytest.mark.parametrize("k", [0.7, 1.3])
def test_plant_mismatch_30_percent_reaches_goal(cfg: WalkerConfig, k: float) -> None:
    res = simulate(scenario(plant=PlantSpec(m=50.0 * k, I=11.56 * k)), cfg)
    assert_reached(res)
    assert_summary_passive(res.summary)


def test_encoder_odometry_and_force_noise_still_reach(cfg: WalkerConfig) -> None:
    base = scenario()
    sc = dataclasses.replace(
        base, sensors=dataclasses.replace(base.sensors, encoder_cpr=4096, force_noise_N=0.5, seed=7)
    )
    res = simulate(sc, cfg)
    assert res.summary["reached"] and res.summary["goal_error_m"] <= 0.15
    assert_summary_passive(res.summary)


def test_controller_at_10ms_with_replan_every_0_25s(cfg: WalkerConfig) -> None:
    base = scenario()
    sc = dataclasses.replace(base, controller=dataclasses.replace(base.controller, period_s=0.01))
    res = simulate(sc, cfg)
    s = res.summary
    assert_reached(res)
    assert_summary_passive(res.summary)
    assert s["controller_ticks"] > 20 * s["replans"]


def test_simulation_is_deterministic(cfg: WalkerConfig) -> None:
    sc = scenario("s-shape-5N", force=ForceSpec(f_p=5.0), duration_s=8.0)
    a, b = simulate(sc, cfg), simulate(sc, cfg)
    for k in ("x", "y", "K_r", "K_l"):
        np.testing.assert_array_equal(a.trace[k], b.trace[k])
