"""walker-tune: a tiny sweep in parallel, checked against direct simulations."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from testkit import call_json

from walkerd.cli.walker_tune import main
from walkerd.config import WalkerConfig, load_config, override
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import simulate
from walkerd.tuning import metrics as mt
from walkerd.tuning import sweep

SHORT = """name: {name}
start: [0.0, 0.0, 1.5707963267948966]
goal: [1.0, 3.0, 1.5707963267948966]
force: {{profile: paper, f_p: {f}}}
duration_s: 40
"""


@pytest.fixture
def scenarios(tmp_path: Path) -> list[Path]:
    out = []
    for name, f in (("short-10N", 10.0), ("short-5N", 5.0)):
        p = tmp_path / f"{name}.yaml"
        p.write_text(SHORT.format(name=name, f=f))
        out.append(p)
    return out


@pytest.mark.slow  # two sweeps of 2 candidates x 2 walks, in processes, and 4 walks here
def test_tiny_sweep_ranks_as_direct_simulation(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], cfg: WalkerConfig
) -> None:
    out = tmp_path / "tune"
    args = [
        "--param",
        "v_bar=0.25,0.3",
        "--param",
        "alpha=1.0",
        *[x for s in scenarios for x in ("--scenario", s)],
        "--jobs",
        "2",
        "--out",
        out,
    ]
    code, r, _ = call_json(main, capsys, *args)
    assert code == 0 and r["candidates"] == 2 and r["failed"] == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [row["candidate"] for row in rows] == ["0", "1"]
    # Independent reference: the same candidates simulated here, one by one.
    expect = {}
    for i, v in enumerate((0.25, 0.3)):
        cand = override(cfg, {"controller.v_bar": v, "controller.alpha": 1.0})
        per = []
        for s in scenarios:
            res = simulate(load_scenario(s), cand)
            per.append(mt.scenario_metrics(res.summary, res.trace, 0.27))
        expect[i] = mt.aggregate(per, 0.05)
    for row in rows:
        e = expect[int(row["candidate"])]
        assert float(row["score"]) == e["score"]
        assert float(row["goal_error_m"]) == e["goal_error_m"]
        assert int(row["reached"]) == e["reached"] == 2
    best = min(expect, key=lambda i: expect[i]["score"])
    assert r["best"]["candidate"] == best
    written = load_config(out / "best.yaml")
    assert written.controller.v_bar == (0.25, 0.3)[best] and written.controller.alpha == 1.0
    assert (out / "summary.md").read_text().count("| yes |") == len(r["front"])
    assert set(r["front"]) <= {0, 1} and r["front"]
    for f in r["files"]:
        assert Path(f).stat().st_size > 0
    # Deterministic: the same sweep in one process gives the same table.
    out2 = tmp_path / "tune2"
    code2, _, _ = call_json(main, capsys, *args[:-4], "--jobs", "1", "--out", out2, "--no-plots")
    assert code2 == 0
    assert (out2 / "results.csv").read_text() == (out / "results.csv").read_text()


def test_invalid_candidates_are_listed_not_hidden(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    # turning radius 1.0 m is below v_bar / w_bar = 1.5 m: walkerd would refuse that config.
    code, r, _ = call_json(
        main,
        capsys,
        "--param",
        "turning_radius=1.0,2.0",
        "--scenario",
        scenarios[0],
        "--out",
        out,
        "--no-plots",
        "--jobs",
        "1",
    )
    assert code == 1 and r["failed"] == 1 and r["best"]["candidate"] == 1
    rows = {row["candidate"]: row for row in csv.DictReader((out / "results.csv").open())}
    assert rows["0"]["ok"] == "False" and "v_bar / w_bar" in rows["0"]["error"]
    assert "1 of 2 candidates invalid or failed" in (out / "summary.md").read_text()


def test_nothing_rankable_exits_2_without_output(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    code, r, err = call_json(
        main, capsys, "--param", "turning_radius=0.5,1.0", "--scenario", scenarios[0], "--out", out
    )
    assert code == 2 and r == {} and "no candidate could be ranked" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--param", "speed=1"], "NAME one of"),
        (["--param", "v_bar=0.3:0.2"], "SPEC must be"),
        (["--param", "v_bar=0.2:0.3"], "a grid needs value lists"),
        ([], "nothing to sweep"),
    ],
)
def test_bad_arguments(
    argv: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = call_json(main, capsys, *argv, "--out", tmp_path / "t")
    assert code == 2 and match in err


def test_random_sampling_is_seeded() -> None:
    from walkerd.tuning.sweep import candidates

    a = candidates({"v_bar": (0.2, 0.3), "Kc": [0.05, 0.08]}, 5, seed=4)
    assert a == candidates({"v_bar": (0.2, 0.3), "Kc": [0.05, 0.08]}, 5, seed=4)
    assert all(0.2 <= c["v_bar"] <= 0.3 and c["Kc"] in (0.05, 0.08) for c in a)


def test_score_and_front_by_hand() -> None:
    per = [
        {
            "reached": True,
            "goal_error_m": 0.05,
            "heading_error_rad": 0.01,
            "speed_error_mps": 0.03,
            "min_passive_index": 0.2,
            "torque_roughness_Nmps": 0.5,
            "time_s": 30.0,
        },
        {
            "reached": False,
            "goal_error_m": 0.2,
            "heading_error_rad": 0.02,
            "speed_error_mps": 0.01,
            "min_passive_index": 0.01,
            "torque_roughness_Nmps": 0.1,
            "time_s": 60.0,
        },
    ]
    a = mt.aggregate(per, p_floor=0.05)
    want = 0.2 / 0.1 + 0.02 / 0.05 + 0.02 / 0.03 + 0.5 / 1.0 + 60 / 60 + 0.04 / 0.05 + 10
    assert a["score"] == pytest.approx(want)
    rows = [
        {"candidate": 0, **{k: 1.0 for k in mt.RANKED}},
        {
            "candidate": 1,
            **{k: 2.0 for k in mt.RANKED},  # dominated by 0
            "min_passive_index": 0.5,
        },  # (maximised)
        {"candidate": 2, **{k: 1.0 for k in mt.RANKED}, "time_s": 0.5, "goal_error_m": 3.0},
    ]
    assert mt.pareto_front(rows) == [0, 2]


def test_a_candidates_failures_are_listed_in_the_scenarios_order() -> None:
    """Runs finish in any order (local processes, a cluster): the error a failed candidate
    gets lists its failed scenarios in the order they were given, the same every time."""
    names = ["a", "b", "c"]
    for finished in (["c", "a", "b"], ["b", "c", "a"]):
        per = {0: {n: {"ok": n == "b", "error": f"{n} broke"} for n in finished}}
        with pytest.raises(sweep.SweepError) as err:
            sweep.rank([{"candidate": 0, "ok": True}], per, names, 0.05)
        assert "a: a broke; c: c broke" in str(err.value)


def _metrics() -> dict[str, object]:
    return {
        "ok": True,
        "reached": True,
        "goal_error_m": 0.05,
        "heading_error_rad": 0.01,
        "speed_error_mps": 0.02,
        "min_passive_index": 0.2,
        "torque_roughness_Nmps": 0.5,
        "time_s": 10.0,
    }


@dataclass(frozen=True)
class _Finishing:
    """An executor whose runs finish in the order ``order`` (indices into the tasks), each
    with the walk (s) its scenario's name maps to in ``walks``; nothing is simulated."""

    order: list[int]
    walks: dict[str, float]

    def map(self, fn: Any, tasks: Any, done: Any) -> None:
        for k in self.order:
            i, _, sc, _ = tasks[k]
            done(sweep.Run(i, sc.name, _metrics(), 0.1, self.walks[sc.name]))

    def describe(self) -> str:
        return "in a chosen order"


def test_walk_s_is_the_same_bits_in_any_finishing_order(cfg: WalkerConfig) -> None:
    """0.1 + 0.2 + 0.3 is not 0.3 + 0.2 + 0.1 in floats: the total must not depend on the
    order runs finish in (an executor's, a cluster's)."""
    walks = {"a": 0.1, "b": 0.2, "c": 0.3}
    scs = [dataclasses.replace(sweep.S_SHAPE, name=n) for n in walks]
    cands = [{"v_bar": 0.25}]
    totals = set()
    for order in itertools.permutations(range(3)):
        s = sweep.run_sweep(
            cfg,
            {"v_bar": [0.25]},
            cands,
            scs,
            target_speed=0.27,
            p_floor=0.05,
            executor=_Finishing(list(order), walks),
        )
        totals.add(s.walk_s)
    assert totals == {math.fsum(walks.values())}


def test_a_nan_passive_floor_is_refused_not_silently_no_penalty() -> None:
    per = [{**_metrics(), "min_passive_index": 0.01}]
    assert mt.aggregate(per, 0.05)["score"] > mt.aggregate(per, 0.0)["score"]
    for bad in (math.nan, -0.1, math.inf):
        with pytest.raises(ValueError, match="p_floor"):
            mt.aggregate(per, bad)


@pytest.mark.parametrize("target, floor", [(math.nan, 0.05), (-0.27, 0.05), (0.27, math.nan)])
def test_the_library_refuses_a_meaningless_score_before_any_run(
    target: float, floor: float, cfg: WalkerConfig
) -> None:
    with pytest.raises(sweep.SweepError, match="must be a finite"):
        sweep.run_sweep(
            cfg,
            {"v_bar": [0.25]},
            [{"v_bar": 0.25}],
            [sweep.S_SHAPE],
            target_speed=target,
            p_floor=floor,
            executor=_Finishing([], {}),
        )
