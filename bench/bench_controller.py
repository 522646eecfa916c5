"""Benchmark of the planner and the simulator (issue 2).

1. Replays the states, forces and targets recorded at every replan of the S-shape run and
   times one full replan on each (t_f search (16) plus Algorithm 1) as CPU time
   (``time.thread_time_ns``): the vectorised planner and the plain transcription of the
   paper (``walkerd.control.reference``), side by side in the same run, both
   - in the worst case: ``v_bar`` lowered below every recorded speed, so that the slow-down
     loop always runs all ``n_max`` iterations (``u'(0) = 1``: no ``s`` lowers ``v(0)``), and
   - as configured (Section V), for scale.
2. Times whole S-shape simulations against the walker's own walking time.
3. Times each update of the pose EKF (:mod:`walkerd.control.fusion`, the configured
   parameters): the least over 5 runs of 300 calls each of the CPU time per call.

Prints a table and writes JSON (default ``bench/results/controller.json``).
Run: ``.venv/bin/python bench/bench_controller.py [--repeat N] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import time
from pathlib import Path

import numpy as np
from provenance import provenance  # bench/provenance.py, beside this script

from walkerd.config import load_config
from walkerd.control.algorithm1 import algorithm1
from walkerd.control.fusion import PoseEstimate
from walkerd.control.guidance import GuidanceState, step
from walkerd.control.model import State
from walkerd.control.reference import algorithm1_plain
from walkerd.daemon.env import fusion_params, planner_for
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import simulate

ROOT = Path(__file__).resolve().parents[1]


def recorded_replans(cfg) -> list[tuple[State, float, tuple]]:
    """(state, force, target) at every replan of the S-shape run, from its trace."""
    res = simulate(load_scenario(ROOT / "scenarios/s-shape.yaml"), cfg)
    tr = res.trace
    period = cfg.controller.replan_period_s
    pl = planner_for(cfg)
    gs = GuidanceState.with_route(res.route)
    out = []
    next_t = 0.0
    for i, t in enumerate(tr["t"]):
        if t + 1e-9 < next_t or tr["mode"][i] == "reached":
            continue
        next_t += period
        s = State(tr["x"][i], tr["y"][i], tr["theta"][i], tr["v"][i], tr["w"][i])
        gs, cmd = step(gs, float(t), s, float(tr["F"][i]), True, pl, cfg.path)
        if cmd.replanned and gs.target is not None:
            out.append((s, float(tr["F"][i]), gs.target))
    return out


def cpu_times_us(fn, cases, repeat: int) -> np.ndarray:
    fn(*cases[0])  # warm-up
    out = []
    for _ in range(repeat):
        for c in cases:
            t0 = time.thread_time_ns()
            fn(*c)
            out.append((time.thread_time_ns() - t0) / 1e3)
    return np.array(out)


def stats(a: np.ndarray) -> dict[str, float]:
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
        "n": int(a.size),
    }


def ekf_updates_us(cfg) -> dict[str, float]:
    """Part 3 of the module docstring: CPU time (us) per call of each pose-EKF update."""
    fp, dt = fusion_params(cfg), 0.01
    est = PoseEstimate.start((0.0, 0.0, 0.3), fp, 0.1, 0.05)
    calls = {
        "odometry (gyro fresh)": lambda e, i: e.odometry(0.005, 0.001, i * dt, True, fp),
        "odometry alone": lambda e, i: e.odometry(0.005, 0.001, i * dt, False, fp),
        "gyro": lambda e, i: e.gyro(0.1, dt, i * dt, fp, False),
        "gyro standing": lambda e, i: e.gyro(0.001, dt, i * dt, fp, True),
        "pose fix": lambda e, i: e.fix(e.x + 0.01, e.y, e.theta, 0.05, 0.05, fp)[0],
    }
    out = {}
    for name, call in calls.items():
        best = math.inf
        for _ in range(5):
            e = est
            t0 = time.thread_time_ns()
            for i in range(300):
                e = call(e, i)
            best = min(best, (time.thread_time_ns() - t0) / 300 / 1e3)
        out[name] = best
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="passes over the recorded replans")
    ap.add_argument("--plain-repeat", type=int, default=1, help="passes for the plain version")
    ap.add_argument("--sims", type=int, default=3, help="S-shape simulations to time")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/controller.json")
    args = ap.parse_args()
    prov = provenance()

    cfg = load_config(ROOT / "config/walkerd.yaml")
    cases = recorded_replans(cfg)
    pl = planner_for(cfg)
    worst = dataclasses.replace(pl, v_bar=0.5 * pl.v_min)
    # Check the worst case really runs all n_max iterations.
    d = algorithm1(*cases[len(cases) // 2], worst)
    assert d.plan is not None and d.plan.n == worst.n_max, d
    rows = {}
    for label, planner in (("worst case (n_max)", worst), ("as configured", pl)):
        vec = cpu_times_us(
            lambda s, F, tgt, p=planner: algorithm1(s, F, tgt, p), cases, args.repeat
        )
        plain = cpu_times_us(
            lambda s, F, tgt, p=planner: algorithm1_plain(s, F, tgt, p), cases, args.plain_repeat
        )
        rows[label] = {
            "vectorised": stats(vec),
            "plain": stats(plain),
            "ratio_median": float(np.median(plain) / np.median(vec)),
            "ratio_p99": float(np.percentile(plain, 99) / np.percentile(vec, 99)),
        }

    sc = load_scenario(ROOT / "scenarios/s-shape.yaml")
    sims = []
    for _ in range(args.sims):
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(sc, cfg)
        sims.append(
            (time.perf_counter() - t0, time.process_time() - c0, float(res.summary["rest_time_s"]))
        )
    wall, cpu, walk = (float(np.median([s[i] for s in sims])) for i in range(3))
    ekf = ekf_updates_us(cfg)
    result = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "provenance": prov,
        "replans_recorded": len(cases),
        "replan": rows,
        "simulation": {
            "walk_s": walk,
            "wall_s": wall,
            "cpu_s": cpu,
            "realtime_factor_wall": walk / wall,
            "realtime_factor_cpu": walk / cpu,
        },
        "ekf_update_us": ekf,
    }

    print(f"one replan (t_f search + Algorithm 1), CPU time, {len(cases)} recorded S-shape states")
    print(f"{'case':<20} {'impl':<11} {'median us':>10} {'p99 us':>10} {'max us':>10}")
    for label, r in rows.items():
        for impl in ("vectorised", "plain"):
            s = r[impl]
            print(
                f"{label:<20} {impl:<11} {s['median_us']:>10.0f} {s['p99_us']:>10.0f} "
                f"{s['max_us']:>10.0f}"
            )
        print(f"{'':<20} {'ratio':<11} {r['ratio_median']:>10.1f} {r['ratio_p99']:>10.1f}")
    sim = result["simulation"]
    print(
        f"S-shape simulation: {sim['walk_s']:.1f} s of walking in {sim['wall_s']:.3f} s wall "
        f"({sim['realtime_factor_wall']:.0f}x real time; CPU {sim['realtime_factor_cpu']:.0f}x)"
    )
    print(
        "pose EKF, CPU per update (least of 5 x 300 calls): "
        + ", ".join(f"{k} {v:.1f} us" for k, v in ekf.items())
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
