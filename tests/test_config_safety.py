"""Issue 11 item 9: dangerous configurations are refused on every load, by the relations
between keys and with walker.dbc, not only by each key's range; the shipped config and the
defaults still load. Each refusal is one line ``FILE: KEY: PROBLEM``."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
from testkit import PROTO, ROOT

from walkerd.cli.walkerd import main as walkerd_main
from walkerd.config import (
    KC_MAX_COAST_M,
    KC_MAX_RATIO,
    TICK_MARGIN,
    ConfigError,
    DaemonConfig,
    load_config,
    override,
)

BRAKE_TIMEOUT = PROTO.message("BrakeCommand").timeout_s
INPUTS = [
    m
    for m in PROTO.messages
    if "PC" in m.receivers and m.timeout is not None and not m.name.startswith("Heartbeat_")
]


def _load(tmp_path: Path, text: str) -> ConfigError:
    f = tmp_path / "c.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(f)
    err = info.value
    assert err.source == str(f) and str(err).startswith(f"{f}: {err.key}: ")
    assert "\n" not in str(err)
    return err


def test_the_shipped_config_and_the_defaults_pass() -> None:
    assert load_config(ROOT / "config/walkerd.yaml") == load_config(None)


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        # The issue's: an asymmetric safe state steers.
        ("controller: {Kc: [0.0001, 5.0]}\n", "controller.Kc", "asymmetric"),
        ("controller: {Kc: [0.08, 0.1]}\n", "controller.Kc", "asymmetric"),
        # Symmetric but hardly damping: a released walker coasts on and on.
        ("controller: {Kc: [0.001, 0.001]}\n", "controller.Kc", "coast"),
        ("robot: {m: 500.0, I: 115.6}\n", "controller.Kc", "coast"),
        # The safe state's torque at walking speed is beyond the brake's limit.
        ("brake: {torque_max_Nm: 0.5}\n", "brake.torque_max_Nm", "saturate"),
        # The issue's: a tick above the brake node's 50 ms command timeout.
        (
            "daemon: {tick_period_s: 1.0, replan_budget_s: 0.5}\n",
            "daemon.tick_period_s",
            "BrakeCommand",
        ),
        ("daemon: {tick_period_s: 0.045}\n", "daemon.tick_period_s", "BrakeCommand"),
        ("daemon: {status_period_s: 0.2}\n", "daemon.status_period_s", "ControllerStatus"),
        ("daemon: {heartbeat_period_s: 0.2}\n", "daemon.heartbeat_period_s", "Heartbeat_PC"),
        (
            "daemon: {tick_period_s: 0.02, status_period_s: 0.01}\n",
            "daemon.status_period_s",
            "tick_period_s",
        ),
        ("daemon: {replan_budget_s: 0.01}\n", "daemon.replan_budget_s", "tick_period_s"),
        (
            "daemon: {tick_period_s: 0.02}\ncontroller: {replan_period_s: 0.01}\n",
            "controller.replan_period_s",
            "tick_period_s",
        ),
        ("daemon: {max_plan_age_s: 3.0}\n", "daemon.max_plan_age_s", "window_s"),
        # Guidance when nobody pushes: every reading a push, the no-push monitor never acting.
        ("controller: {F_min: 0.0}\n", "controller.F_min", ">= 0.1"),
        # Walking at the speeds the monitors brake taken for an impossible encoder step.
        ("daemon: {max_wheel_speed_mps: 0.1}\n", "daemon.max_wheel_speed_mps", "overspeed"),
        # A second sender that could never be seen.
        ("daemon: {max_repeated_frames: 999}\n", "daemon.max_repeated_frames", "window"),
        # The issue's: goals and starts beyond the workspace, and of 1e308.
        ("daemon: {goal: [5000.0, 0.0, 0.0]}\n", "daemon.goal", "workspace"),
        ("daemon: {goal: [1.0e+308, 0.0, 0.0]}\n", "daemon.goal", "workspace"),
        ("daemon: {goal: [0.0, -1.0e+308, 0.0]}\n", "daemon.goal", "workspace"),
        ("daemon: {start_pose: [1.0e+308, 0.0, 0.0]}\n", "daemon.start_pose", "workspace"),
        ("daemon: {start_pose: [0.0, 0.0, 1.0e+308]}\n", "daemon.start_pose", "heading"),
        ("daemon: {goal: [1.0, 1.0, 7.0]}\n", "daemon.goal", "heading"),
        ("daemon: {goal: [.inf, 0.0, 0.0]}\n", "daemon.goal", "finite"),
        (
            "path: {workspace_m: 100.0}\ndaemon: {start_pose: [150.0, 0.0, 0.0]}\n",
            "daemon.start_pose",
            "workspace",
        ),
    ],
)
def test_dangerous_configs_are_refused_naming_the_key(
    tmp_path: Path, text: str, key: str, words: str
) -> None:
    err = _load(tmp_path, text)
    assert err.key == key, str(err)
    assert words in err.problem, str(err)


@pytest.mark.parametrize(
    "text",
    [
        "controller: {Kc: [0.08, 0.085]}\n",  # within KC_MAX_RATIO
        "controller: {Kc: [0.3, 0.3]}\n",  # more damping
        "daemon: {goal: [999.0, -999.0, 3.0]}\n",
        "path: {workspace_m: 10000.0}\ndaemon: {goal: [5000.0, 0.0, 0.0]}\n",
        "daemon: {tick_period_s: 0.02, replan_budget_s: 0.01}\n",
        "daemon: {tick_period_s: 0.04, replan_budget_s: 0.035, fault_clear_s: 0.1}\n",  # guest
        "daemon: {status_period_s: 0.15, heartbeat_period_s: 0.15}\n",
    ],
)
def test_safe_variants_still_load(tmp_path: Path, text: str) -> None:
    f = tmp_path / "c.yaml"
    f.write_text(text)
    load_config(f)


def test_the_bounds_come_from_the_dbc_and_the_model() -> None:
    cfg = load_config(None)
    # The tick's bound is BrakeCommand's timeout read from walker.dbc, over the margin.
    limit = BRAKE_TIMEOUT / TICK_MARGIN
    override(cfg, {"daemon.tick_period_s": limit, "daemon.replan_budget_s": 0.005})
    with pytest.raises(ConfigError, match="BrakeCommand") as info:
        override(cfg, {"daemon.tick_period_s": limit * 1.01, "daemon.replan_budget_s": 0.005})
    assert info.value.key == "daemon.tick_period_s"
    # The fault latch must outlast the slowest watched input's timeout (from the DBC) plus a
    # tick: with this DBC the key's own lower bound already does, even at the longest tick.
    clear = max(m.timeout_s for m in INPUTS) + limit
    lowest = next(f for f in dataclasses.fields(DaemonConfig) if f.name == "fault_clear_s")
    assert lowest.metadata["lo"] >= clear - 1e-9
    override(
        cfg,
        {
            "daemon.tick_period_s": limit,
            "daemon.replan_budget_s": 0.005,
            "daemon.fault_clear_s": lowest.metadata["lo"],
        },
    )
    # The coast-down bound: released at v_bar on Kc, v_bar m r^2 / (Kc_r + Kc_l).
    rb, c = cfg.robot, cfg.controller
    kc_min = c.v_bar * rb.m * rb.r**2 / (2 * KC_MAX_COAST_M)
    slow = {"monitor.release_time_s": 10.0}  # the runaway monitor's own bound on Kc
    override(cfg, {"controller.Kc": [kc_min * 1.001] * 2, **slow})
    with pytest.raises(ConfigError, match="coast") as info:
        override(cfg, {"controller.Kc": [kc_min * 0.999] * 2, **slow})
    assert info.value.key == "controller.Kc"
    with pytest.raises(ConfigError, match="asymmetric"):
        override(cfg, {"controller.Kc": [0.08, 0.08 * KC_MAX_RATIO * 1.001]})


def test_every_load_path_validates(tmp_path: Path) -> None:
    """Overrides (walker-config, walker-tune) and recordings' configs go through validate."""
    cfg = load_config(None)
    with pytest.raises(ConfigError) as info:
        override(cfg, {"controller.Kc": [0.0001, 5.0]})
    assert info.value.key == "controller.Kc"
    with pytest.raises(ConfigError) as info:
        override(cfg, {"daemon.goal": [1e308, 0.0, 0.0]})
    assert info.value.key == "daemon.goal"


def test_check_config_refuses_in_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "kc.yaml"
    f.write_text("controller:\n  Kc: [0.0001, 5.0]\n")
    assert walkerd_main(["check-config", str(f)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith(f"walkerd: {f}: controller.Kc: ")


def test_check_config_process_tick_of_one_second(tmp_path: Path) -> None:
    """The real command, as deployed: ``walkerd check-config`` of the issue's 1 s tick."""
    f = tmp_path / "tick.yaml"
    f.write_text("daemon:\n  tick_period_s: 1.0\n  replan_budget_s: 0.5\n")
    r = subprocess.run(
        [sys.executable, "-m", "walkerd", "check-config", str(f)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and f"{f}: daemon.tick_period_s: " in r.stderr
