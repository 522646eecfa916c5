"""walker-tune refuses what it cannot use before any run, with one line and exit 2: numbers
that are not finite, a seed numpy refuses, more candidates than a sweep may have, a target
speed or passive floor that makes the score meaningless, a parameter given twice, a list of
equal values, an --out that cannot be made."""

from __future__ import annotations

from pathlib import Path

import pytest
from testkit import call_json

from walkerd.cli import walker_tune
from walkerd.cli.walker_tune import main
from walkerd.tuning import sweep

SHORT = """name: short
start: [0.0, 0.0, 1.5707963267948966]
goal: [0.0, 1.2, 1.5707963267948966]
force: {profile: paper, f_p: 5}
duration_s: 30
stand_s: 0
"""


@pytest.fixture
def no_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A sweep that gets as far as running anything fails the test."""

    def run_sweep(*_a: object, **_kw: object) -> None:
        raise AssertionError("walker-tune ran the sweep")

    monkeypatch.setattr(walker_tune, "run_sweep", run_sweep)


@pytest.fixture
def short(tmp_path: Path) -> Path:
    p = tmp_path / "short.yaml"
    p.write_text(SHORT)
    return p


CAP = f"{sweep.MAX_CANDIDATES:,}"


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--param", "v_bar=0.2:0.3:inf"], "every number must be finite"),
        (["--param", "v_bar=0.2:0.3:1e400"], "every number must be finite"),
        (["--param", "v_bar=0.2:1e400"], "every number must be finite"),
        (["--param", "v_bar=nan,0.3"], "every number must be finite"),
        (
            ["--param", "v_bar=0.2:0.3", "--random", "2", "--seed", "-1"],
            "--seed must be at least 0",
        ),
        (["--param", "v_bar=0.2:0.3:400000000"], f"N must be 1 to {CAP}"),
        (["--param", "v_bar=0.2:0.3", "--random", "100000000"], f"--random must be 1 to {CAP}"),
        (
            ["--param", "v_bar=0.2:0.3:1000", "--param", "w_bar=0.1:0.2:1000"],
            f"the grid has 1,000,000 candidates, more than the {CAP}",
        ),
        (["--param", "v_bar=0.25", "--target-speed", "nan"], "--target-speed must be a finite"),
        (["--param", "v_bar=0.25", "--target-speed", "-0.27"], "--target-speed must be a finite"),
        (["--param", "v_bar=0.25", "--target-speed", "inf"], "--target-speed must be a finite"),
        (["--param", "v_bar=0.25", "--p-floor", "nan"], "--p-floor must be a finite"),
        (["--param", "v_bar=0.25", "--p-floor", "-0.05"], "--p-floor must be a finite"),
        (
            ["--param", "v_bar=0.22", "--param", "v_bar=0.3"],
            "--param v_bar is given twice: give each parameter once",
        ),
        (
            ["--param", "v_bar=0.25:0.25:3"],
            "the values must differ (LO:HI:N with N > 1 needs LO < HI)",
        ),
        (["--param", "v_bar=0.25,0.25"], "the values must differ"),
    ],
)
def test_refused_in_one_line_before_any_run(
    argv: list[str],
    needle: str,
    short: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_runs: None,
) -> None:
    code, r, err = call_json(
        main, capsys, *argv, "--scenario", short, "--jobs", "1", "--out", tmp_path / "t"
    )
    assert code == 2 and r == {}, err
    assert err.startswith("walker-tune: ") and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("under", ["afile/out", "afile/deeper/out", "afile"])
def test_an_out_that_cannot_be_made_is_refused_before_any_run(
    under: str,
    short: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_runs: None,
) -> None:
    """A path under a regular file would lose every result after the whole sweep."""
    (tmp_path / "afile").write_text("a regular file\n")
    out = tmp_path / under
    code, _, err = call_json(
        main, capsys, "--param", "v_bar=0.25", "--scenario", short, "--out", out
    )
    assert code == 2
    blocker = "" if under == "afile" else f"{tmp_path / 'afile'}: "
    assert err == f"walker-tune: {out}: cannot write output: {blocker}not a directory\n"


def test_an_out_to_be_made_in_a_writable_folder_is_accepted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """(Nothing is made before the sweep: a refused sweep leaves no folder.)"""
    walker_tune.out_creatable(tmp_path / "new" / "deeper")
    walker_tune.out_creatable(tmp_path)
    monkeypatch.chdir(tmp_path)
    walker_tune.out_creatable(Path("relative"))
    assert not (tmp_path / "new").exists()


def test_lo_equal_hi_with_one_value_is_that_value() -> None:
    assert sweep.parse_spec("v_bar=0.25:0.25:1") == ("v_bar", [0.25])
    n = sweep.MAX_CANDIDATES
    assert len(sweep.parse_spec(f"v_bar=0.2:0.3:{n}")[1]) == n
    with pytest.raises(sweep.SweepError, match="N must be"):
        sweep.parse_spec(f"v_bar=0.2:0.3:{n + 1}")


def test_the_candidate_cap_is_checked_before_the_grid_is_made() -> None:
    lists = {k: [float(i) for i in range(100)] for k in ("v_bar", "w_bar", "alpha")}
    with pytest.raises(sweep.SweepError, match="1,000,000 candidates"):
        sweep.candidates(lists, None, 0)
    with pytest.raises(sweep.SweepError, match="--random must be 1 to"):
        sweep.candidates({"v_bar": (0.2, 0.3)}, sweep.MAX_CANDIDATES + 1, 0)
    with pytest.raises(sweep.SweepError, match="--seed must be at least 0"):
        sweep.candidates({"v_bar": (0.2, 0.3)}, 2, -1)


def test_help_documents_the_limits(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"at most {CAP} candidates" in out
    assert "LO:HI:N with LO = HI is refused for N > 1; N = 1 is the value LO" in out
