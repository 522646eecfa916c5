"""A scenario's CSV force table (:class:`walkerd.sim.scenario.Scenario`): read and checked once,
when the scenario is loaded, and kept in it (copies and pickles to workers too), so every run
uses the table that was checked, to the bit as if it were read at run time; its times and
forces are bounded as the ``steps`` profile's are; a bad table is one line naming the file and
the line."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest
from testkit import CFG

from walkerd.cli.walker_sim import main as walker_sim_main
from walkerd.config import ConfigError
from walkerd.sim import force
from walkerd.sim.force import TableForce
from walkerd.sim.scenario import (
    CSV_F_RANGE,
    CSV_T_RANGE,
    ForceSpec,
    Scenario,
    load_scenario,
)
from walkerd.sim.simulator import SimResult, simulate

SHORT = "start: [0.0, 0.0, 1.5707963]\ngoal: [0.0, 1.5, 1.5707963]\nduration_s: 6\nstand_s: 0\n"
PUSH = "t,F\n0,0\n0.5,12.5\n2,9\n4.5,11\n"


def scenario_file(tmp_path: Path, table: str, force_yaml: str = "") -> Path:
    (tmp_path / "f.csv").write_text(table)
    f = tmp_path / "sc.yaml"
    f.write_text(SHORT + (force_yaml or "force: {profile: csv, file: f.csv}\n"))
    return f


def same_run(a: SimResult, b: SimResult) -> bool:
    return (
        a.summary == b.summary
        and a.trace.keys() == b.trace.keys()
        and all(
            np.asarray(a.trace[k]).tobytes() == np.asarray(b.trace[k]).tobytes() for k in a.trace
        )
    )


def count_parses(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls = [0]
    parse = force.parse_table

    def counted(*args: object, **kw: object) -> tuple[tuple[float, ...], tuple[float, ...]]:
        calls[0] += 1
        return parse(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(force, "parse_table", counted)
    return calls


def test_the_table_is_parsed_once_when_loaded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = count_parses(monkeypatch)
    sc = load_scenario(scenario_file(tmp_path, PUSH), CFG)
    assert calls == [1]
    table = sc.force_table
    assert isinstance(table, TableForce) and table.source == str(tmp_path / "f.csv")
    assert sc.force_profile() is table and sc.force_profile() is table
    copy = dataclasses.replace(sc, name="copy", duration_s=3.0)
    sent = pickle.loads(pickle.dumps(sc))  # as to a worker process
    simulate(copy, CFG)
    simulate(sent, CFG)
    assert calls == [1]
    assert copy.force_table is table and sent == sc and hash(sent) == hash(sc)
    assert sent.force.file == "f.csv"  # the file's name, for reports
    assert "force_table" not in repr(sc)  # a 200,000-row table is not printed


def test_a_run_uses_the_table_checked_when_loaded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same run, to the bit, as with the table read at run time; the file changed or
    removed after loading changes nothing."""
    path = scenario_file(tmp_path, PUSH)
    sc = load_scenario(path, CFG)
    first = simulate(sc, CFG)
    (tmp_path / "f.csv").write_text("t,F\n0,1e300\n")
    assert same_run(simulate(sc, CFG), first)
    (tmp_path / "f.csv").unlink()
    assert same_run(simulate(pickle.loads(pickle.dumps(sc)), CFG), first)
    (tmp_path / "f.csv").write_text(PUSH)  # the former behaviour: read at every run
    at_run_time = lambda self: TableForce.from_csv(Path(self.base_dir) / str(self.force.file))  # noqa: E731
    monkeypatch.setattr(Scenario, "force_profile", at_run_time)
    assert same_run(simulate(sc, CFG), first)


def test_copies_read_a_table_only_for_another_file(tmp_path: Path) -> None:
    sc = load_scenario(scenario_file(tmp_path, PUSH), CFG)
    (tmp_path / "g.csv").write_text("t,F\n0,3\n")
    other = dataclasses.replace(sc, force=ForceSpec(profile="csv", file="g.csv"))
    assert other.force_table is not None and other.force_table.F == (3.0,)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "f.csv").write_text("t,F\n0,4\n")
    moved = dataclasses.replace(sc, base_dir=str(elsewhere))
    assert moved.force_table is not None and moved.force_table.F == (4.0,)
    paper = dataclasses.replace(sc, force=ForceSpec(profile="paper"))
    assert paper.force_table is None and paper != sc
    with pytest.raises(ConfigError, match=r"missing\.csv: force\.file: .*no such file"):
        dataclasses.replace(sc, force=ForceSpec(profile="csv", file="missing.csv"))


def test_force_table_is_not_a_scenario_key(tmp_path: Path) -> None:
    f = scenario_file(tmp_path, PUSH, "force_table: {t: [0.0], F: [1e300]}\n")
    with pytest.raises(ConfigError, match="force_table: unknown key"):
        load_scenario(f)


def test_the_bounds_are_the_steps_profile_s(tmp_path: Path) -> None:
    fields = {f.name: f.metadata for f in dataclasses.fields(ForceSpec)}
    assert (fields["times"]["lo"], fields["times"]["hi"]) == CSV_T_RANGE
    assert (fields["levels"]["lo"], fields["levels"]["hi"]) == CSV_F_RANGE
    lo, hi = CSV_F_RANGE
    for level in (lo, hi, hi + 0.5, lo - 0.5, 1e300):
        steps = f"force: {{profile: steps, times: [0.0], levels: [{level!r}]}}\n"
        try:
            load_scenario(scenario_file(tmp_path, PUSH, steps))
            steps_ok = True
        except ConfigError:
            steps_ok = False
        try:
            load_scenario(scenario_file(tmp_path, f"t,F\n0,{level!r}\n"))
            csv_ok = True
        except ConfigError:
            csv_ok = False
        assert csv_ok == steps_ok == (lo <= level <= hi), level
    t_lo, t_hi = CSV_T_RANGE
    edges = load_scenario(scenario_file(tmp_path, f"t,F\n{t_lo!r},{lo!r}\n{t_hi!r},{hi!r}\n"))
    assert edges.force_table is not None and edges.force_table.t == CSV_T_RANGE


@pytest.mark.parametrize(
    ("table", "needles"),
    [
        ("t,F\n0,1e300\n1,1e300\n", ["line 2", "F 1e+300 N", "[-200, 200] N"]),
        ("t,F\n0,1\n# a note\n-1,1\n", ["line 4", "t -1.0 s"]),
        ("t,F\n0,1\n100000.5,1\n", ["line 3", "t 100000.5 s", "[0, 100000] s"]),
        ("t,F\n0,1\n1," + "9" * 200_000 + "\n", ["line 3", "131,072 characters"]),
        ("t,F\n0,1\n1," + "x" * 100_000 + "\n", ["line 3", "'" + "x" * 40 + "'..."]),
        ("t,F,t\n0,1,2\n", ["line 1", "column t 2 times"]),
        ('t,F\n0,"1\n1,2\n', ["line 2", "not closed"]),
        ("a;b\n1;2\n", ["line 1 was taken as the header", "['a', 'b']"]),
    ],
)
def test_a_bad_table_is_one_line_from_walker_sim(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], table: str, needles: list[str]
) -> None:
    assert walker_sim_main([str(scenario_file(tmp_path, table)), "--no-plots"]) == 2
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("walker-sim: ") and len(err) < 300, err[:500]
    for needle in [str(tmp_path / "f.csv"), "force.file", *needles]:
        assert needle in err, err
