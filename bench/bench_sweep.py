"""Benchmark of walker-tune's executors and of a long CSV force profile (issue 13).

1. One sweep of ``--runs`` runs (default 1,000: that many random ``v_bar`` candidates on one
   short walk, 1.5 m straight at 10 N with no standing first), on 2 local processes and on a
   Dask ``LocalCluster`` (2 single-threaded worker processes on 127.0.0.1, no dashboard),
   one after the other in the same run: runs per second (wall clock, the workers' start
   included), the simulated walking time per CPU second (the runs' CPU summed over the
   workers, each run timed in its worker with ``time.thread_time``; the coordinating
   process's own CPU beside it) and the ratio of the two executors. The two sweeps' tables
   must be identical (else the benchmark fails).
2. The S-shape (``scenarios/s-shape.yaml``) with the paper's force and with the same force as
   a 20,000-row CSV table (``TableForce``): CPU per simulation, and the cost of one force
   lookup now and with the straightforward ``np.interp`` on the table's tuples it replaced.

Prints a table and writes JSON (default ``bench/results/sweep.json``).
Run: ``.venv/bin/python bench/bench_sweep.py [--runs N] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import statistics
import tempfile
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np
from provenance import provenance  # bench/provenance.py, beside this script

from walkerd.config import load_config
from walkerd.sim import parallel
from walkerd.sim.force import PaperForce, TableForce
from walkerd.sim.scenario import ForceSpec, Scenario, load_scenario
from walkerd.sim.simulator import simulate
from walkerd.tuning import sweep

ROOT = Path(__file__).resolve().parents[1]
SHORT = Scenario(
    start=(0.0, 0.0, math.pi / 2),
    goal=(0.0, 1.5, math.pi / 2),
    name="straight-1.5m",
    duration_s=30.0,
    stand_s=0.0,
)


def timed_sweep(executor: parallel.Executor, runs: int, cfg: Any) -> tuple[sweep.Sweep, dict]:
    """The ``runs``-candidate sweep on ``executor``, and what it cost."""
    specs = {"v_bar": (0.22, 0.32)}
    cands = sweep.candidates(specs, runs, seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    sw = sweep.run_sweep(
        cfg, specs, cands, [SHORT], target_speed=0.27, p_floor=0.05, executor=executor
    )
    wall, own_cpu = time.perf_counter() - t0, time.process_time() - c0
    return sw, {
        "executor": executor.describe(),
        "runs": sw.runs,
        "wall_s": wall,
        "runs_per_s": sw.runs / wall,
        "runs_cpu_s": sw.cpu_s,
        "coordinator_cpu_s": own_cpu,
        "walk_s": sw.walk_s,
        "walk_s_per_cpu_s": sw.walk_s / sw.cpu_s,
        "walk_s_per_cpu_s_with_coordinator": sw.walk_s / (sw.cpu_s + own_cpu),
    }


def force_profiles(cfg: Any, repeat: int) -> dict:
    """The S-shape with the paper's force and with a 20,000-row table of it."""
    base = load_scenario(ROOT / "scenarios/s-shape.yaml", cfg)
    paper = PaperForce(base.force.f_p, base.force.ripple)
    n = 20_000
    with tempfile.TemporaryDirectory() as d:
        t = np.arange(n) * 0.01  # 0 to 200 s: longer than the walk
        rows = "\n".join(f"{float(ti)!r},{paper(float(ti))!r}" for ti in t)
        (Path(d) / "force.csv").write_text("t,F\n" + rows + "\n")
        csv = dataclasses.replace(
            base, force=ForceSpec(profile="csv", file="force.csv"), base_dir=d
        )
        table = csv.force_profile()
        assert isinstance(table, TableForce) and len(table.t) == n
        out: dict[str, Any] = {"rows": n}
        for label, sc in (("paper", base), ("csv", csv)):
            cpu, walk = [], 0.0
            for _ in range(repeat):
                c0 = time.process_time()
                res = simulate(sc, cfg)
                cpu.append(time.process_time() - c0)
                walk = float(res.summary["rest_time_s"])
            out[label] = {"cpu_s": statistics.median(cpu), "walk_s": walk}
    ts, fs = table.t, table.F
    k = 200
    new = min(timeit.repeat(lambda: table(63.456), number=k * 50, repeat=5)) / (k * 50)
    old = min(timeit.repeat(lambda: float(np.interp(63.456, ts, fs)), number=k, repeat=5)) / k
    out["lookup_us"] = {"bisect": new * 1e6, "np_interp_on_tuples": old * 1e6}
    out["csv_over_paper"] = out["csv"]["cpu_s"] / out["paper"]["cpu_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs per executor (default 1000)")
    ap.add_argument("--sims", type=int, default=3, help="S-shape simulations per force profile")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/sweep.json")
    args = ap.parse_args()
    prov = provenance()
    cfg = load_config(ROOT / "config/walkerd.yaml")

    local_sw, local = timed_sweep(parallel.LocalProcesses(2), args.runs, cfg)
    dask_sw, dask = timed_sweep(parallel.DaskCluster(None, 2), args.runs, cfg)
    same = sweep.results_csv(dask_sw) == sweep.results_csv(local_sw) and sweep.per_scenario_csv(
        dask_sw
    ) == sweep.per_scenario_csv(local_sw)
    assert same, "the Dask sweep's tables differ from the local sweep's"
    forces = force_profiles(cfg, args.sims)
    result = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "provenance": prov,
        "scenario": {"name": SHORT.name, "goal": SHORT.goal, "stand_s": SHORT.stand_s},
        "sweep": {
            "local": local,
            "dask": dask,
            "identical_tables": same,
            "dask_over_local_runs_per_s": dask["runs_per_s"] / local["runs_per_s"],
            "dask_over_local_walk_per_cpu": dask["walk_s_per_cpu_s"] / local["walk_s_per_cpu_s"],
        },
        "force_profile": forces,
    }

    print(f"sweep of {args.runs} runs ({SHORT.name}, random v_bar) on each executor:")
    print(
        f"{'executor':<38} {'wall s':>7} {'runs/s':>7} {'runs CPU s':>10} "
        f"{'coord. CPU s':>12} {'walk s/CPU s':>12}"
    )
    for r in (local, dask):
        print(
            f"{r['executor']:<38} {r['wall_s']:>7.1f} {r['runs_per_s']:>7.2f} "
            f"{r['runs_cpu_s']:>10.1f} {r['coordinator_cpu_s']:>12.1f} "
            f"{r['walk_s_per_cpu_s']:>12.1f}"
        )
    s = result["sweep"]
    print(
        f"{'ratio dask / local':<38} {'':>7} {s['dask_over_local_runs_per_s']:>7.2f} "
        f"{'':>10} {'':>12} {s['dask_over_local_walk_per_cpu']:>12.2f}"
    )
    print(f"tables identical: {same}")
    f = forces
    print(
        f"S-shape, CPU per simulation: paper's force {f['paper']['cpu_s']:.2f} s, "
        f"{f['rows']}-row CSV {f['csv']['cpu_s']:.2f} s ({f['csv_over_paper']:.2f}x); one "
        f"lookup {f['lookup_us']['bisect']:.2f} us (np.interp on the tuples: "
        f"{f['lookup_us']['np_interp_on_tuples']:.0f} us)"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
