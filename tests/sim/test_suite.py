"""The realistic scenario suite (scenarios/realistic) and its runner (walkerd.sim.suite,
``walker-sim --suite``): every file loads, says what it tests and has a target; every plant
and sensor key is varied by some file; the baseline is the paper's walker; a small suite runs
through the command line and writes its table and JSON."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from testkit import CFG, ROOT

from walkerd.cli.walker_sim import main
from walkerd.config import CalibrationConfig, ConfigError, diff
from walkerd.sim import suite
from walkerd.sim.scenario import (
    GyroSpec,
    PlantSpec,
    PoseFixSpec,
    Scenario,
    SensorSpec,
    load_scenario,
)

REALISTIC = ROOT / "scenarios/realistic"
FILES = suite.scenario_files(REALISTIC)


@pytest.fixture(scope="module")
def cases() -> list[suite.Case]:
    return suite.load_suite(REALISTIC, CFG)


def test_the_suite_has_its_scenarios_and_each_loads(cases: list[suite.Case]) -> None:
    assert len(FILES) >= 44
    assert [c.file for c in cases] == [p.name for p in FILES]
    names = [c.scenario.name for c in cases]
    assert len(set(names)) == len(names)
    for c in cases:  # named for its file
        assert c.scenario.name == Path(c.file).stem


def test_each_file_says_what_it_tests_and_its_target() -> None:
    for p in FILES:
        lines = p.read_text().splitlines()
        header = []
        for line in lines:
            if not line.startswith("#"):
                break
            header.append(line)
        text = " ".join(header)
        assert len(header) >= 2, f"{p.name}: no comment header"
        assert "Target (targets.yaml):" in text, f"{p.name}: the header names no target"


def _varied(obj: Any, default: Any, name: str) -> bool:
    return getattr(obj, name) != getattr(default, name)


def test_every_plant_and_sensor_key_is_varied_by_some_file(cases: list[suite.Case]) -> None:
    """Read from the dataclasses: a key added to the schema without a scenario fails here."""
    scs = [c.scenario for c in cases]
    unvaried = [
        f"plant.{f.name}"
        for f in dataclasses.fields(PlantSpec)
        if not any(_varied(s.plant, PlantSpec(), f.name) for s in scs)
    ]
    unvaried += [
        f"sensors.{f.name}"
        for f in dataclasses.fields(SensorSpec)
        if not any(_varied(s.sensors, SensorSpec(), f.name) for s in scs)
    ]
    # The gyro's and the pose fixes' own keys, where each is on.
    gyros = [s.sensors.gyro for s in scs if s.sensors.gyro is not None]
    fixes = [s.sensors.pose_fix for s in scs if s.sensors.pose_fix is not None]
    unvaried += [
        f"sensors.gyro.{f.name}"
        for f in dataclasses.fields(GyroSpec)
        if not any(_varied(g, GyroSpec(), f.name) for g in gyros)
    ]
    unvaried += [
        f"sensors.pose_fix.{f.name}"
        for f in dataclasses.fields(PoseFixSpec)
        if not any(_varied(x, PoseFixSpec(), f.name) for x in fixes)
    ]
    assert not unvaried, f"no scenario of {REALISTIC} varies {unvaried}"
    assert any(s.sensors.gyro is None for s in scs)  # and one without a gyro
    assert any(s.controller.calibrate for s in scs)


def test_the_brief_s_conditions_are_covered(cases: list[suite.Case]) -> None:
    """Table I's radius errors, each calibrated and with 1 Hz pose fixes, to 0.15 m; a 30 m
    route to 0.5 m; other routes than the S-shape."""
    by = {c.file: c for c in cases}
    for cond in ("radii-6pct", "radii-7pct", "radii-8pct", "right-radius-2pct"):
        cal, fix = by[f"table1-{cond}-calibrated.yaml"], by[f"table1-{cond}-posefix.yaml"]
        assert cal.scenario.controller.calibrate and cal.target.goal_max == 0.15
        assert fix.scenario.sensors.pose_fix == PoseFixSpec(1.0, 0.05, 0.02)
        assert not fix.scenario.controller.calibrate and fix.target.goal_max == 0.15
    assert by["table1-radii-7pct-calibrated.yaml"].scenario.plant.r_scale_l == 0.93
    long = by["route-30m-straight-slip2pct.yaml"]
    assert long.scenario.goal == (30.0, 0.0, 0.0) and long.target.goal_max == 0.5
    routes = {(c.scenario.start, c.scenario.final_goal) for c in cases}
    assert len(routes) >= 4


def test_targets_name_only_existing_files_and_every_file_has_one() -> None:
    data = yaml.safe_load((REALISTIC / suite.TARGETS_FILE).read_text())
    names = {p.name for p in FILES}
    assert set(data) <= names, f"targets for missing files: {sorted(set(data) - names)}"
    assert names <= set(data), f"files without a target: {sorted(names - set(data))}"
    targets = suite.load_targets(REALISTIC / suite.TARGETS_FILE, sorted(names))
    # None is universal-only but the push below the floor of guidance (never reached).
    assert all(t.needs_reach for n, t in targets.items() if "below-floor" not in n)


def test_a_target_naming_a_missing_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("start: [0, 0, 0]\ngoal: [2, 0, 0]\n")
    (tmp_path / "targets.yaml").write_text("b.yaml: {strict: true}\n")
    with pytest.raises(ConfigError, match=r"b\.yaml: no such scenario file"):
        suite.load_suite(tmp_path, CFG)
    (tmp_path / "targets.yaml").write_text("a.yaml: {goal_error: 0.1}\n")
    with pytest.raises(ConfigError, match="unknown key"):
        suite.load_suite(tmp_path, CFG)


# -- the baseline -----------------------------------------------------------------------------


def test_the_baseline_is_the_paper_s_walker() -> None:
    sc = load_scenario(REALISTIC / "real-walker-posefix-calibrated-seed4.yaml")
    assert sc.sensors.gyro is not None and sc.sensors.pose_fix is not None
    assert sc.controller.calibrate
    cfg = dataclasses.replace(CFG, calibration=CalibrationConfig(r_r=0.058, brake_gain_r=0.8))
    bsc, bcfg = suite.baseline(sc, cfg)
    # The scenario: no gyro, no pose fixes, no calibration; all else as it was.
    assert bsc.sensors.gyro is None and bsc.sensors.pose_fix is None
    assert not bsc.controller.calibrate
    assert (
        dataclasses.replace(
            bsc,
            sensors=dataclasses.replace(
                bsc.sensors, gyro=sc.sensors.gyro, pose_fix=sc.sensors.pose_fix
            ),
            controller=sc.controller,
        )
        == sc
    )
    # The config: exactly the new machinery off, the calibration section at its defaults.
    changed = {k: b for k, _, b in diff(cfg, bcfg)}
    assert changed == {
        "path.reroute": False,
        "controller.observer_s": None,
        "controller.K_rate_max": None,
        "controller.force_filter_s": 0.0,
        "controller.v_min_kc_ratio": 0.0,
        "controller.yaw_hold": False,
        "path.arrival_sigma_m": 100.0,  # the paper's walker claims the goal whatever it knows
        "calibration.r_r": None,
        "calibration.brake_gain_r": 1.0,
    }
    assert bcfg.path.goal_gate_m == cfg.path.goal_gate_m  # the gate stays: reached is honest
    # With the default config, only the keys of BASELINE_CONFIG.
    _, plain = suite.baseline(sc, CFG)
    assert {k for k, _, _ in diff(CFG, plain)} == set(suite.BASELINE_CONFIG)


# -- targets ----------------------------------------------------------------------------------

GOOD = {
    "reached": True,
    "goal_error_m": 0.1,
    "heading_error_rad": 0.05,
    "time_s": 40.0,
    "min_gain": 0.0,
    "max_brake_power_W": -0.3,
}


@pytest.mark.parametrize(
    ("target", "changes", "misses"),
    [
        (suite.Target(strict=True), {}, []),
        (suite.Target(strict=True), {"heading_error_rad": 0.2}, ["heading error 0.200 > 0.15"]),
        (suite.Target(strict=True), {"reached": False}, ["not reached"]),
        (suite.Target(goal_error_m=0.05), {}, ["goal error 0.100 > 0.05 m"]),
        (
            suite.Target(goal_error_m=0.5, strict=True),
            {"goal_error_m": 0.3},
            ["reached 0.300 m off", "goal error 0.300 > 0.25 m"],
        ),
        (suite.Target(reach_within_s=30.0), {}, ["time 40.0 > 30 s"]),
        (suite.Target(), {"reached": False, "goal_error_m": 3.0}, []),
        (suite.Target(), {"goal_error_m": 0.3}, ["reached 0.300 m off"]),
        (suite.Target(), {"min_gain": -1e-3}, ["min_gain"]),
        (suite.Target(), {"max_brake_power_W": 1e-6}, ["brake power"]),
        (suite.Target(), {"max_brake_power_W": math.nan}, ["brake power"]),
    ],
)
def test_targets_and_the_universal_ones(
    target: suite.Target, changes: dict[str, Any], misses: list[str]
) -> None:
    got = target.failures({**GOOD, **changes})
    assert len(got) == len(misses), got
    for m, g in zip(misses, got, strict=True):
        assert m in g


def test_a_calibration_that_cannot_be_made_is_said_in_the_row(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(suite, "CALIBRATION_MODULE", "walkerd.tuning.no_such_calibration")
    sc = Scenario(start=(0.0, 0.0, 0.0), goal=(1.0, 0.0, 0.0), duration_s=1.0)
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, calibrate=True))
    run = suite.run_one(sc, CFG)
    assert run == {
        "ok": False,
        "error": "calibration unavailable: no module walkerd.tuning.no_such_calibration",
        "calibrated": False,
    }
    row = suite.Row(suite.Case("x.yaml", sc, suite.Target(strict=True)), run, run)
    assert not row.passed and "calibration unavailable" in suite.markdown([row])


# -- through the command line -----------------------------------------------------------------

SHORT = "start: [0.0, 0.0, 0.0]\ngoal: [1.5, 0.0, 0.0]\nduration_s: 15\n"


def _small_suite(d: Path) -> Path:
    d.mkdir()
    (d / "a-plain.yaml").write_text("# A short straight walk.\nname: a-plain\n" + SHORT)
    (d / "b-offset.yaml").write_text(
        "# The same, pushed off centre, with a target no walk meets.\nname: b-offset\n"
        + SHORT
        + "plant: {push_offset_m: 0.05}\nsensors: {gyro: null}\n"
    )
    (d / "targets.yaml").write_text("b-offset.yaml: {reach_within_s: 0.001}\n")
    return d


def test_a_small_suite_through_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    d = _small_suite(tmp_path / "suite")
    out = tmp_path / "out"
    rc = main(["--suite", str(d), "--out", str(out), "--jobs", "2"])
    printed = capsys.readouterr().out
    assert rc == 1  # b-offset's target cannot be met
    md = (out / "suite.md").read_text()
    assert md in printed
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")]
    header, rows = lines[0], lines[1:]
    assert [c.strip() for c in header.strip("|").split("|")] == list(suite.COLUMNS)
    assert [r.split("|")[1].strip() for r in rows] == [
        "a-plain",
        "b-offset",
        "**passed**",
        "**worst goal error**",
    ]
    assert rows[0].rstrip().endswith("| pass |")
    assert "universal only" in rows[0] and "push_offset_m 0.05; gyro null" in rows[1]
    assert "FAIL: time" in rows[1] and "**1 / 2**" in rows[2]
    got = json.loads((out / "suite.json").read_text())
    assert [s["file"] for s in got["scenarios"]] == ["a-plain.yaml", "b-offset.yaml"]
    assert got["totals"]["scenarios"] == 2 and got["totals"]["passed"] == 1
    for s in got["scenarios"]:
        for role in ("walkerd", "baseline"):
            assert s[role]["ok"], s[role]
            assert s[role]["summary"]["reached"] is True
    assert got["scenarios"][1]["target"] == {"reach_within_s": 0.001}
    # Deterministic, and in file order, whatever the number of processes.
    assert main(["--suite", str(d), "--out", str(tmp_path / "one"), "--jobs", "1"]) == 1
    assert json.loads((tmp_path / "one/suite.json").read_text()) == got


def test_a_suite_whose_targets_all_hold_exits_0(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    d = tmp_path / "ok"
    d.mkdir()
    (d / "a.yaml").write_text(SHORT)
    assert main(["--suite", str(d), "--jobs", "1", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["totals"]["passed"] == 1 and got["scenarios"][0]["passed"] is True
