"""Which controller the simulator runs: ``controller.kind`` (the scenario's over the config's),
an explicit controller object over both, a clear error for a bad kind, the daemon's refusal
of anything but Algorithm 1, and the path follower's closed loop on Section V's S-shape."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from testkit import SHORT_WALK

from walkerd.cli.walker_sim import main as walker_sim_main
from walkerd.cli.walkerd import main as walkerd_main
from walkerd.config import ConfigError, WalkerConfig, build, load_config
from walkerd.control.guidance import Mode
from walkerd.daemon.env import Env
from walkerd.sim.controllers import FlatnessGuidance, controller_for
from walkerd.sim.scenario import ControllerSpec, Scenario, load_scenario
from walkerd.sim.simulator import simulate

ROOT = Path(__file__).resolve().parents[2]
SHORT = Scenario(
    start=(0.0, 0.0, math.pi / 2),
    goal=(1.0, 5.0, math.pi / 2),
    name="short",
    stand_s=0.0,
    duration_s=4.0,  # the first 4 s of the walk: enough to tell the controllers apart
)


def _kind(sc: Scenario, kind: Any) -> Scenario:
    return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, kind=kind))


def _with_kind(cfg: WalkerConfig, kind: Any) -> WalkerConfig:
    return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, kind=kind))


def _ran_path_follower(res: object) -> bool:
    """The follower makes no plan: no replans and no passive index; Algorithm 1 both."""
    s = res.summary  # type: ignore[attr-defined]
    return bool(s["replans"] == 0 and s["min_passive_index"] is None)


@pytest.fixture(scope="module")
def short_runs(cfg: WalkerConfig) -> dict[str, object]:
    pf_cfg = _with_kind(cfg, "path_follower")
    return {
        "default": simulate(SHORT, cfg),
        "scenario_pf": simulate(_kind(SHORT, "path_follower"), cfg),
        "config_pf": simulate(SHORT, pf_cfg),
        "scenario_flat_over_config_pf": simulate(_kind(SHORT, "flatness"), pf_cfg),
    }


def test_default_kind_is_algorithm_1(cfg: WalkerConfig, short_runs: dict) -> None:
    assert cfg.controller.kind == "flatness"
    res = short_runs["default"]
    assert not _ran_path_follower(res) and res.summary["replans"] > 0


def test_scenario_kind_overrides_the_config(short_runs: dict) -> None:
    pf_sc, pf_cfg = short_runs["scenario_pf"], short_runs["config_pf"]
    assert _ran_path_follower(pf_sc)
    assert (pf_sc.trace["mode"] == Mode.GUIDE.value).any()
    # The scenario's path_follower over the config's flatness runs what the config's
    # path_follower runs: the same walk, row for row.
    assert pf_sc.summary == pf_cfg.summary
    for col in ("x", "y", "K_r", "K_l"):
        np.testing.assert_array_equal(pf_sc.trace[col], pf_cfg.trace[col])
    # And the scenario's flatness over the config's path_follower is Algorithm 1, the same walk
    # as the default's.
    flat = short_runs["scenario_flat_over_config_pf"]
    assert flat.summary == short_runs["default"].summary


def test_path_follower_gains_are_on_off(cfg: WalkerConfig, short_runs: dict) -> None:
    """The follower's gains are Kc or K_brake (or x the speed factor): a handful of levels,
    all passive; Algorithm 1's are a continuum."""
    ctl = controller_for(cfg, "path_follower")
    p = ctl.params  # type: ignore[attr-defined]
    f = p.speed_gain_factor
    levels = {p.Kc[0], p.K_brake[0], p.Kc[0] * f, p.K_brake[0] * f}
    tr = short_runs["scenario_pf"].trace
    assert set(np.unique(tr["K_r"])) <= {min(k, p.K_max) for k in levels}
    assert tr["K_r"].min() >= 0.0 and tr["K_l"].min() >= 0.0
    assert len(np.unique(tr["K_r"])) >= 2  # it did steer
    assert len(np.unique(short_runs["default"].trace["K_r"])) > 5


def test_an_explicit_controller_overrides_kind(cfg: WalkerConfig, short_runs: dict) -> None:
    from walkerd.daemon.env import planner_for

    res = simulate(
        _kind(SHORT, "path_follower"), cfg, controller=FlatnessGuidance(planner_for(cfg), cfg.path)
    )
    assert res.summary == short_runs["default"].summary


def test_a_bad_kind_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("start: [0, 0, 0]\ngoal: [3, 0, 0]\ncontroller: {kind: mpc}\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(bad)
    msg = str(exc.value)
    assert "controller.kind" in msg and "flatness" in msg and "path_follower" in msg
    assert "mpc" in msg and "\n" not in msg
    with pytest.raises(ConfigError, match=r"controller\.kind: must be one of"):
        build(ControllerSpec, {"kind": "bang"}, "x.yaml", prefix="controller")
    cfg_file = tmp_path / "walkerd.yaml"
    cfg_file.write_text("controller: {kind: Flatness}\n")
    with pytest.raises(ConfigError, match=r"walkerd\.yaml: controller\.kind: must be one of"):
        load_config(cfg_file)
    with pytest.raises(ConfigError, match=r"controller\.kind"):
        controller_for(WalkerConfig(), "nmpc")


def test_path_follower_config_cross_checks(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    pf = "controller: {kind: path_follower}\npath_follower: "
    f.write_text(pf + "{follow_distance_m: 0.6, approach_distance_m: 0.5}\n")
    with pytest.raises(ConfigError, match=r"path_follower\.follow_distance_m"):
        load_config(f)
    f.write_text(pf + "{turn_radius_m: 0.3}\n")  # below the half track, 0.34 m
    with pytest.raises(ConfigError, match=r"path_follower\.turn_radius_m"):
        load_config(f)
    # No tighter turn than the route's arcs (2 m): it could not follow them.
    f.write_text(pf + "{turn_radius_m: 2.5}\n")
    with pytest.raises(ConfigError, match=r"turn_radius_m: must be at most path\.turning_r"):
        load_config(f)
    f.write_text(pf + "{turn_radius_m: 2.5}\npath: {turning_radius: 2.5}\n")
    assert load_config(f).path_follower.turn_radius_m == 2.5
    # The speed brake releases below v_bar - band; guided, the walker is above v_min: a band
    # of v_bar - v_min (0.27 m/s here) or more would hold it on for good.
    c = WalkerConfig().controller
    f.write_text(pf + f"{{speed_band_mps: {c.v_bar - c.v_min}}}\n")
    with pytest.raises(ConfigError, match=r"path_follower\.speed_band_mps: must be below"):
        load_config(f)
    f.write_text(pf + f"{{speed_band_mps: {0.99 * (c.v_bar - c.v_min)}}}\n")
    assert load_config(f).path_follower.speed_band_mps < c.v_bar - c.v_min


def test_a_flatness_config_is_not_held_to_the_follower_it_does_not_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A sweep of v_bar on a flatness config (0.12 m/s leaves no room for the follower's 0.1
    m/s speed band above v_min) loads; the follower is refused where it is built, as for a
    scenario's ``controller.kind: path_follower``."""
    f = tmp_path / "c.yaml"
    f.write_text("controller: {kind: flatness, v_bar: 0.12}\n")
    cfg = load_config(f)
    assert cfg.controller.v_bar == 0.12 and cfg.path_follower.speed_band_mps == 0.1
    controller_for(cfg, "flatness")
    with pytest.raises(ConfigError, match=r"path_follower\.speed_band_mps"):
        controller_for(cfg, "path_follower")
    sc = tmp_path / "sc.yaml"
    sc.write_text("start: [0, 0, 0]\ngoal: [2, 0, 0]\ncontroller: {kind: path_follower}\n")
    with pytest.raises(ConfigError, match=r"path_follower\.speed_band_mps"):
        simulate(load_scenario(sc), cfg)
    # Loaded with the config (walker-sim, --suite): refused then, naming the scenario.
    with pytest.raises(ConfigError) as exc:
        load_scenario(sc, cfg)
    assert str(exc.value).startswith(f"{sc}: controller.kind: path_follower: the config's ")
    assert "path_follower.speed_band_mps must be below" in str(exc.value)
    conf = tmp_path / "c.yaml"
    (tmp_path / "suite").mkdir()
    (tmp_path / "suite" / "sc.yaml").write_text(sc.read_text())
    for argv in ([str(sc)], ["--suite", str(tmp_path / "suite")]):
        assert walker_sim_main([*argv, "--config", str(conf), "--json"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "sc.yaml: controller.kind: path_follower:" in err


def test_the_daemon_refuses_the_path_follower(
    cfg: WalkerConfig, proto: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ConfigError, match=r"Algorithm 1 only"):
        Env.build(_with_kind(cfg, "path_follower"), proto)  # type: ignore[arg-type]
    conf = tmp_path / "pf.yaml"
    conf.write_text("controller: {kind: path_follower}\n")
    for argv in (
        ["demo", "--config", str(conf), "--no-plots", "--out", str(tmp_path / "o")],
        ["run", "--config", str(conf), "--bus-interface", "virtual", "--bus-channel", "pf-t"],
        ["check-config", str(conf)],  # (what the installer checks before the service starts)
    ):
        assert walkerd_main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "controller.kind" in err and "Algorithm 1 only" in err
    sc = tmp_path / "sc.yaml"
    sc.write_text("start: [0, 0, 0]\ngoal: [3, 0, 0]\ncontroller: {kind: path_follower}\n")
    argv = ["demo", "--scenario", str(sc), "--no-plots", "--out", str(tmp_path / "o")]
    assert walkerd_main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sc.yaml: controller.kind" in err


@pytest.mark.slow
def test_path_follower_reaches_the_s_shape_goal(cfg: WalkerConfig) -> None:
    """Section V's S-shape (10 N) with the path follower: the goal reached, on the path
    throughout, passive; the same stop criterion as Algorithm 1's."""
    sc = _kind(load_scenario(ROOT / "scenarios/s-shape.yaml", cfg), "path_follower")
    res = simulate(sc, cfg)
    s: dict[str, Any] = res.summary
    assert s["reached"] and not s["arrived_uncertain"]
    assert s["goal_error_m"] <= 0.10 and s["heading_error_rad"] <= 0.1
    assert s["path_deviation_max_m"] <= 0.10
    assert s["min_gain"] >= 0.0 and s["max_brake_power_W"] <= 1e-9
    assert s["max_abs_w_radps"] <= cfg.controller.w_bar
    tr = res.trace
    assert (tr["mode"] == Mode.REACHED.value).any()


@pytest.mark.slow
def test_path_follower_is_too_slow_for_the_2n_s_shape(cfg: WalkerConfig) -> None:
    """Where it does not reach: at 2 N the follower's lightest action is Kc on both wheels
    (it cannot brake less than the safe state, Algorithm 1 can), so the walker walks at
    about F r^2 / (2 Kc) (eq. (9) in steady state: 0.047 m/s), too slow for the 9.6 m
    S-shape in the scenario's 150 s. It is on the path when the time is up."""
    sc = _kind(load_scenario(ROOT / "scenarios/s-shape-2N.yaml", cfg), "path_follower")
    s: dict[str, Any] = simulate(sc, cfg).summary
    rb, kc = cfg.robot, cfg.controller.Kc
    steady = 2.0 * rb.r**2 / (kc[0] + kc[1])
    assert not s["reached"]
    assert s["mean_speed_mps"] == pytest.approx(steady, rel=0.15)
    assert s["path_deviation_max_m"] <= 0.10


@pytest.mark.slow
def test_path_follower_holds_the_path_against_a_yaw_moment(cfg: WalkerConfig) -> None:
    """Why ``turn_radius_m`` is 0.6 m: with a 1 N m yaw moment (the realistic suite's) the
    brake's authority still holds the path; at 1.2 m it loses the path (and the goal)."""
    sc = _kind(
        load_scenario(ROOT / "scenarios/realistic/yaw-moment-1Nm.yaml", cfg), "path_follower"
    )
    s: dict[str, Any] = simulate(sc, cfg).summary
    assert s["reached"] and s["goal_error_m"] <= 0.10 and s["path_deviation_max_m"] <= 0.10
    soft = dataclasses.replace(
        cfg, path_follower=dataclasses.replace(cfg.path_follower, turn_radius_m=1.2)
    )
    lost: dict[str, Any] = simulate(dataclasses.replace(sc, duration_s=60.0), soft).summary
    assert not lost["reached"] and lost["path_deviation_max_m"] > 1.0  # (lost by 60 s)


def test_a_suite_of_the_follower_compares_it_with_the_paper_s_walker(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--suite`` with a path-follower config: walkerd's runs are the follower's, the
    baseline is the paper's walker (Algorithm 1) still, and each summary says which ran."""
    d = tmp_path / "suite"
    d.mkdir()
    (d / "walk.yaml").write_text(SHORT_WALK.format(name="walk", f=10.0, length=1.0))
    conf = tmp_path / "pf.yaml"
    conf.write_text("controller: {kind: path_follower}\n")
    walker_sim_main(["--suite", str(d), "--config", str(conf), "--json", "--jobs", "1"])
    (run,) = json.loads(capsys.readouterr().out)["scenarios"]
    assert run["walkerd"]["summary"]["controller"] == "path_follower"
    assert run["walkerd"]["summary"]["replans"] == 0  # (the follower plans nothing)
    assert run["baseline"]["summary"]["controller"] == "flatness"
    assert run["baseline"]["summary"]["replans"] > 0
