"""walker-identify on emulator data with a plant that differs from the config: m, I and the
force offset within 5 %, each 95 % interval containing the truth."""

from __future__ import annotations

from pathlib import Path

import pytest
from testkit import call_json

from walkerd.cli.walker_identify import main
from walkerd.config import load_config

from .conftest import TRUE_I, TRUE_M, TRUE_OFFSET, Walk, drop_commands, drop_window


def check(r: dict) -> None:
    for key, truth in (("m", TRUE_M), ("I", TRUE_I), ("force_offset_N", TRUE_OFFSET)):
        est = r[key]
        assert abs(est["value"] - truth) <= 0.05 * truth, (key, est)
        lo, hi = est["ci95"]
        assert lo <= truth <= hi, (key, est)
        assert hi - lo < 0.05 * truth, (key, est)  # an interval that says something


@pytest.mark.parametrize("fmt", ["log", "blf"])
def test_estimates_land_within_5_percent_with_honest_intervals(
    walk: Walk, fmt: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, r, _ = call_json(main, capsys, getattr(walk, fmt), "--out", tmp_path)
    assert code == 0
    check(r)
    assert r["spans"] >= 30
    # The fragment is a config walkerd accepts, with the estimates in it.
    cfg = load_config(tmp_path / "identified.yaml")
    assert cfg.robot.m == pytest.approx(r["m"]["value"], rel=1e-5)
    assert pytest.approx(r["I"]["value"], rel=1e-5) == cfg.robot.I
    assert cfg.robot.r == walk.cfg.robot.r  # the default config's
    assert (tmp_path / "identify.png").read_bytes()[:4] == b"\x89PNG"


def test_the_config_model_would_be_wrong(walk: Walk) -> None:
    """The test means something: the config's m, I are far outside the 5 % band."""
    cfg = walk.cfg
    assert abs(cfg.robot.m - TRUE_M) > 0.1 * TRUE_M and abs(cfg.robot.I - TRUE_I) > 0.1 * TRUE_I


def test_gaps_are_excluded_not_guessed(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gapped = tmp_path / "gap.log"
    drop_window(walk.log, gapped, 10.0, 12.0)
    code, r, _ = call_json(main, capsys, gapped)
    assert code == 0 and r["gaps"]
    ex = r["steps_excluded"]
    assert ex.get("encoder_timing", 0) + ex.get("encoder_frames_lost", 0) >= 1
    check(r)


def test_wheel_radius_from_a_straight_push(
    walk: Walk, straight: tuple[Path, float], capsys: pytest.CaptureFixture[str]
) -> None:
    log, length = straight
    code, r, _ = call_json(
        main,
        capsys,
        walk.log,
        "--straight",
        log,
        "--length",
        f"{length:.6f}",
        "--length-sd",
        "0.001",
    )
    assert code == 0
    true_r = walk.cfg.robot.r  # the emulator's wheels are the config's
    lo, hi = r["r"]["ci95"]
    assert lo <= true_r <= hi and abs(r["r"]["value"] - true_r) < 0.005 * true_r


def test_too_little_data_exits_2_without_a_fragment(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = tmp_path / "short.log"
    lines = walk.log.read_text().splitlines(keepends=True)
    short.write_text("".join(lines[:4000]))  # about 10 s
    frag = tmp_path / "frag.yaml"
    code, r, err = call_json(main, capsys, short, "--fragment", frag)
    assert code == 2 and r == {} and "usable spans" in err
    assert not frag.exists()


def test_no_commands_exits_2(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "nocmd.log"
    drop_commands(walk.log, p)
    code, _, err = call_json(main, capsys, p, "--out", tmp_path / "o")
    assert code == 2 and "BrakeCommand" in err
    assert not (tmp_path / "o").exists()
