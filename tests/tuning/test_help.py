"""Every tool's --help names its arguments, outputs and exit codes."""

from __future__ import annotations

import pytest

from walkerd.cli import walker_config, walker_identify, walker_monitor, walker_replay, walker_tune


@pytest.mark.parametrize(
    "mod, words",
    [
        (
            walker_tune,
            [
                "--param",
                "v_bar",
                "turning_radius",
                "replan_period",
                "score",
                "Pareto",
                "--random",
                "--jobs",
                "best.yaml",
                "Exit codes",
            ],
        ),
        (walker_replay, ["LOG", "--scenario", "--goal", "first_divergence", "gaps", "Exit codes"]),
        (
            walker_monitor,
            ["--interface", "--channel", "--record", "--walkerd-socket", "Exit codes"],
        ),
        (walker_identify, ["--straight", "--length", "force_offset_N", "ci95", "Exit codes"]),
        (walker_config, ["dump", "validate", "diff", "write", "running", "Exit codes"]),
    ],
)
def test_help_is_complete(mod, words: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ei:
        mod.main(["--help"])
    out = capsys.readouterr().out
    assert ei.value.code == 0
    for w in words:
        assert w in out, w
