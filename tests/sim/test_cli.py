"""``walker-sim`` end to end: outputs, the JSON summary, and one clear line for bad input."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from testkit import CFG, ROOT, SHORT_WALK

from walkerd.cli.walker_sim import main
from walkerd.io.files import null_nonfinite
from walkerd.rig.demo import run_demo
from walkerd.sim.report import SUMMARY_HELP
from walkerd.sim.scenario import ControllerSpec, load_scenario
from walkerd.sim.simulator import simulate
from walkerd.sim.suite import run_one

SUMMARY_KEYS = {
    "reached",
    "final_pose",
    "goal_error_m",
    "heading_error_rad",
    "time_s",
    "mean_speed_mps",
    "max_abs_w_radps",
    "max_speed_mps",
    "min_gain",
    "max_forward_torque_Nm",
    "max_brake_power_W",
    "min_passive_index",
    "waypoints",
    "replans",
    "fallback_ticks",
}


@pytest.mark.slow  # the whole S-shape, and its plots
def test_json_summary_trace_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main([str(ROOT / "scenarios/s-shape.yaml"), "--out", str(tmp_path), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) >= SUMMARY_KEYS
    assert summary["reached"] is True and summary["waypoints"] == 2
    with (tmp_path / "trace.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {
        "t",
        "x",
        "y",
        "theta",
        "v",
        "w",
        "F",
        "K_r",
        "K_l",
        "tau_r",
        "tau_l",
        "p",
        "mode",
        "waypoint",
    } <= set(rows[0])
    last = rows[-1]
    assert math.hypot(float(last["x"]) - 6.0, float(last["y"]) - 6.0) < 0.5
    for name in ("path.png", "torques.png", "states.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("start: [0, 0]\ngoal: [1, 1, 0]\n", "start", "3 items"),
        ("start: [0, 0, 0]\ngoal: [1, 1, 0]\nspeed: 3\n", "speed", "unknown key"),
        ("start: [0, 0, 0]\n", "", "exactly one of 'goal' and 'waypoints'"),
        (
            "start: [0, 0, 0]\ngoal: [1, 1, 0]\nforce: {profile: wind}\n",
            "force.profile",
            "must be one of",
        ),
        ("start: [0, 0, 0]\ngoal: [1, 1, 0]\nforce: {f_p: ten}\n", "force.f_p", "number"),
        (
            "start: [0, 0, 0]\ngoal: [1, 1, 0]\nforce: {profile: paper, file: f.csv}\n",
            "force",
            "'file' is for profile csv, not paper",
        ),
        (
            "start: [0, 0, 0]\ngoal: [1, 1, 0]\nforce: {times: [1.0], levels: [5.0]}\n",
            "force",
            "'times' and 'levels' are for profile steps, not paper",
        ),
        ("start: [0, 0, 0]\ngoal: [1, 1, 0]\nduration_s: -1\n", "duration_s", "> 0"),
        ("start: [0, 0, 0]\ngoal: [1, 1, 0]\nplant: {m: 0}\n", "plant.m", "> 0"),
        ("start: [0, 0, 0\n", "", "invalid YAML"),
    ],
)
def test_bad_scenario_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, text: str, key: str, problem: str
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    assert main([str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(f) in err and problem in err
    if key:
        assert f": {key}: " in err


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("controller: {rho_d: 1.5}\n", "controller.rho_d"),
        ("controller: {p_min: 0.3, p_max: 0.2}\n", "controller.p_max"),
        ("path: {turning_radius: 1.0}\n", "path.turning_radius"),
        ("robot: {mass: 50}\n", "robot.mass"),
    ],
)
def test_bad_config_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, text: str, key: str
) -> None:
    f = tmp_path / "cfg.yaml"
    f.write_text(text)
    assert main([str(ROOT / "scenarios/s-shape.yaml"), "--config", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(f) in err and f": {key}: " in err


@pytest.mark.slow  # the whole push-pull-push walk, in a fresh interpreter
def test_console_script_runs_as_a_process(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "walkerd.cli.walker_sim",
            str(ROOT / "scenarios/push-pull-push.yaml"),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(out.stdout)["reached"] is True
    missing = subprocess.run(
        [sys.executable, "-m", "walkerd.cli.walker_sim", "nope.yaml"],
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2 and "nope.yaml: cannot read file" in missing.stderr


# -- --suite ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "problem"),
    [
        (["--suite", "{d}", "{d}/a.yaml"], "give a SCENARIO or --suite DIR, not both"),
        (["--suite", "{d}", "--jobs", "0"], "--jobs must be at least 1"),
        (["--suite", "{d}/a.yaml"], "a.yaml: not a directory"),
        (["--suite", "{d}/empty"], "no scenario files"),
        (["{d}/a.yaml", "--jobs", "2"], "--jobs is for --suite"),
        ([], "a SCENARIO (or --suite DIR) is needed"),
    ],
)
def test_bad_suite_arguments_are_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, argv: list[str], problem: str
) -> None:
    (tmp_path / "a.yaml").write_text("start: [0, 0, 0]\ngoal: [1, 0, 0]\nduration_s: 1\n")
    (tmp_path / "empty").mkdir()
    assert main([a.format(d=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("walker-sim: ") and problem in err


@pytest.mark.parametrize(
    ("targets", "key", "problem"),
    [
        ("b.yaml: {strict: true}\n", "b.yaml", "no such scenario file"),
        ("a.yaml: {goal: 0.1}\n", "a.yaml.goal", "unknown key"),
        ("a.yaml: {goal_error_m: -1}\n", "a.yaml.goal_error_m", "> 0"),
        ("a.yaml: 3\n", "a.yaml", "must be a mapping"),
    ],
)
def test_bad_suite_targets_are_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, targets: str, key: str, problem: str
) -> None:
    (tmp_path / "a.yaml").write_text("start: [0, 0, 0]\ngoal: [1, 0, 0]\nduration_s: 1\n")
    (tmp_path / "targets.yaml").write_text(targets)
    assert main(["--suite", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"targets.yaml: {key}: " in err and problem in err


def test_a_bad_scenario_in_a_suite_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    (tmp_path / "a.yaml").write_text("start: [0, 0, 0]\ngoal: [1, 0, 0]\nplant: {m: 0}\n")
    assert main(["--suite", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "a.yaml: plant.m: " in err


def documented_keys() -> set[str]:
    """The summary keys ``walker-sim --help`` documents (its epilog's first column)."""
    keys: set[str] = set()
    for line in SUMMARY_HELP.splitlines():
        if line.startswith("  ") and line[2:3].isalpha():
            keys.update(line[2:].split("  ")[0].split(", "))
    return keys


def test_help_documents_every_summary_key(tmp_path: Path) -> None:
    """``walker-sim --help`` lists every key a summary has (of either controller, and of
    walkerd demo: its ``faults`` too), and no other."""
    sc = tmp_path / "walk.yaml"
    sc.write_text(SHORT_WALK.format(name="walk", f=10.0, length=1.0))
    scenario = load_scenario(sc)
    flat = simulate(scenario, CFG).summary
    follower = simulate(
        dataclasses.replace(scenario, controller=ControllerSpec(kind="path_follower")), CFG
    ).summary
    demo = run_demo(scenario, CFG).summary
    assert set(flat) == set(follower)
    assert set(demo) == set(flat) | {"faults"}
    assert documented_keys() == set(demo)
    # The path follower estimates no disturbance and has no passive index: null, not 0.
    assert follower["disturbance_force_N"] is None and follower["min_passive_index"] is None
    assert isinstance(flat["disturbance_force_N"], float)


@pytest.mark.slow  # the walker's calibration walks in the rig, and the walk
def test_a_calibrated_scenario_is_calibrated_in_a_single_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``controller: {calibrate: true}`` calibrates the walker first in a single run too, as
    in ``--suite``: the same summary as the suite's run of it, not the uncalibrated one."""
    path = ROOT / "scenarios/realistic/real-walker-calibrated-seed1.yaml"
    assert main([str(path), "--json"]) == 0
    single = json.loads(capsys.readouterr().out)
    sc = load_scenario(path, CFG)
    suite_run = run_one(sc, CFG)
    assert suite_run["calibrated"] and single == null_nonfinite(suite_run["summary"])
    plain = simulate(dataclasses.replace(sc, controller=ControllerSpec()), CFG).summary
    assert single["goal_error_m"] < 0.1 < plain["goal_error_m"]


def test_faults_a_run_cannot_simulate_are_said(capsys: pytest.CaptureFixture[str]) -> None:
    """A scenario's ``faults`` (walker-plant's, injected on the bus) are not simulated: one
    line says so, the run goes on (its summary on stdout, exit 0)."""
    path = ROOT / "scenarios/faults/force-faults.yaml"
    n = len(load_scenario(path).faults)
    assert n and main([str(path), "--json"]) == 0
    out, err = capsys.readouterr()
    assert err == (
        f"walker-sim: {path}: faults: {n} not simulated (walker-sim has no bus; walker-plant "
        "injects them)\n"
    )
    assert json.loads(out)["controller"] == "flatness"
