"""The configuration: the shipped file is the paper's Section V, and every check bites."""

from __future__ import annotations

from pathlib import Path

import pytest
from testkit import ROOT

from walkerd.config import ConfigError, load_config


def test_shipped_config_is_section_v() -> None:
    cfg = load_config(ROOT / "config/walkerd.yaml")
    assert cfg == load_config(None)
    r, c = cfg.robot, cfg.controller
    assert (r.m, r.I, r.r, r.b) == (50.0, 11.56, 0.0616, 0.34)
    assert (c.v_bar, c.w_bar, c.F_min, c.v_min, c.Kc) == (0.3, 0.2, 0.1, 0.03, (0.08, 0.08))
    assert (c.p_min, c.p_max, c.beta, c.rho_d, c.rho_i, c.n_max) == (0.1, 0.3, 0.9, 0.9, 1.1, 100)
    assert c.replan_period_s == 0.25
    assert 1.5 <= cfg.path.turning_radius <= 3.0


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("controller: {rho_d: 0}\n", "controller.rho_d"),
        ("controller: {rho_i: 1.0}\n", "controller.rho_i"),
        ("controller: {beta: 0.5}\n", "controller.beta"),
        ("controller: {beta: 1.0}\n", "controller.beta"),
        ("controller: {n_max: 2.5}\n", "controller.n_max"),
        ("controller: {Kc: [0.08]}\n", "controller.Kc"),
        ("controller: {Kc: [0.08, -1]}\n", "controller.Kc[1]"),
        ("controller: {v_bar: .nan}\n", "controller.v_bar"),
        ("controller: {v_bar: true}\n", "controller.v_bar"),
        ("path: {turning_radius: 0.5}\n", "path.turning_radius"),
        ("brake: {K_max: 0.05}\n", "controller.Kc"),
        # Beyond what BrakeCommand can carry (walker.dbc): K up to 10, torque_limit up to 40.
        ("brake: {K_max: 20}\n", "brake.K_max"),
        ("brake: {torque_max_Nm: 50}\n", "brake.torque_max_Nm"),
        ("daemon: {max_plan_age_s: 0.1}\n", "daemon.max_plan_age_s"),
        ("daemon: {max_lost_frames: 13}\n", "daemon.max_lost_frames"),
        ("daemon: {fault_clear_s: 0}\n", "daemon.fault_clear_s"),
        ("robot: 3\n", "robot"),
        ("- 1\n", ""),
    ],
)
def test_invalid_values_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    f = tmp_path / "c.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert info.value.key == key and info.value.source == str(f)
    assert str(info.value).startswith(f"{f}: ")
