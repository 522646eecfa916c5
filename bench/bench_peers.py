"""Benchmark peers of walkerd (issue 13): NMPC, and the hybrid bang-bang path follower.

Three parts, in one run (one process, except the realistic suite's workers):

1. **NMPC's CPU against walkerd's, on the same states.** walkerd walks the S-shape in the
   closed-loop simulator, and every replan is recorded: the guidance state before it, time,
   the state the localiser estimated, the measured force, the target waypoint and the gains
   applied. Then each recorded replan is timed, as CPU time of this thread
   (``time.thread_time_ns``), in ``--repeat`` passes over the walk, each pass walkerd's
   replans and then the NMPC's (each controller's code and data warm in the caches, as when
   it runs alone; the passes alternate, so both see the same machine load). Timing them
   one after the other on each state instead costs walkerd's step about 60 % more (IPOPT's
   working set evicts walkerd's from the caches) and the NMPC nothing measurable:
   - walkerd: the whole replan step, :func:`walkerd.control.guidance.step` with ``replan``
     from the recorded guidance state (observer, waypoints, recovery, Algorithm 1, shaping),
     and Algorithm 1 alone (:func:`walkerd.control.algorithm1.algorithm1`, for scale);
   - NMPC (``bench/nmpc.py``): one solve from the same state, force and waypoint, the
     recorded replans in order, each warm-started from the last (cold at the start of a pass,
     as at the start of a walk).
   Reported: median, p99 and max over the states of each state's least CPU time over the
   passes, and the ratios NMPC / walkerd of each (``nmpc.*_ratio``, against the whole replan
   step); beside them the same over every pass's time (``*_all_passes``,
   ``all_passes_*_ratio``). The least is the state's own cost: on this shared VM a thread's
   CPU time also counts the host's interruptions of it, a tenth of a millisecond or more
   each, which weigh far more on a 0.2 ms replan than on a 50 ms solve (at p99 the raw time
   was 1.5-2.1x the least for walkerd's step, 1.07-1.3x for the NMPC's, in two runs) and pull the
   raw p99 ratio down; the least of the passes takes them out of both alike. The NMPC's process CPU
   time is recorded too: it equals its thread time when IPOPT runs no threads of its own.
2. **Closed loop, Section V.** walkerd (Algorithm 1), the path follower (``controller.kind:
   path_follower``) and the NMPC (replanning at 4 Hz, the gains held between) walk the
   Section V scenarios in the simulator (same sensors, localiser and stop criterion); per run:
   reached, true goal and heading error, largest lateral deviation from the route, time, mean
   speed, largest ``|w|``, torque roughness, time braking, and the CPU per replan step
   (walkerd: the steps that made a plan; NMPC: every solve; path follower: every step, it has
   no plan).
3. **The realistic suite** (``--suite DIR``, default ``scenarios/realistic``, as
   ``walker-sim --suite`` runs it: a scenario with ``controller: {calibrate: true}`` is
   calibrated first): walkerd and the path follower on each, in ``--jobs`` processes, the
   same metrics, and whether each meets the scenario's target (``targets.yaml``,
   :class:`walkerd.sim.suite.Target`). About 5 CPU-minutes (63 scenarios, two controllers,
   the calibration walks); parts 1 and 2 take about 1.5 (``--no-suite`` skips part 3).

Definitions (from the trace, rows every 10 ms, over the walk: ``t <= time_s``, the stop):

- **roughness** (N m/s): the mean ``|d tau / dt|`` over the walk, of both wheels: the total
  variation of ``tau_r`` plus that of ``tau_l``, divided by twice the walk's duration;
- **time braking**: the fraction of the walk's rows with a gain above ``1.05 Kc`` on either
  wheel (a wheel braked beyond the constant damping; the gain the controller wanted, i.e.
  the trace's gain sent times the brake's calibrated torque per gain);
- **mean speed**: the mean true ``v`` over the walk (from the first push, rest included).

``path_follower`` in the JSON: the worst goal error and the worst roughness over the Section V
scenarios of walkerd and of the path follower. Plots (walkerd, path follower and NMPC on the
S-shape, side by side) go to ``docs/figures/peers-*.png``.

Prints tables and writes JSON (default ``bench/results/peers.json``).
Run: ``.venv/bin/python bench/bench_peers.py [--repeat N] [--quick] [--no-suite] [--jobs N]``
(5-6 minutes on this 2-core machine when it is otherwise idle).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from nmpc import Nmpc, NmpcControl, NmpcParams  # bench/nmpc.py, beside this script
from provenance import provenance  # bench/provenance.py, beside this script

from walkerd.config import WalkerConfig, load_config, override
from walkerd.control.algorithm1 import algorithm1
from walkerd.control.guidance import Command, GuidanceState
from walkerd.control.guidance import step as guidance_step
from walkerd.control.model import State
from walkerd.daemon.env import brake_gains, planner_for
from walkerd.sim.controllers import Controller, ControllerReport, controller_for
from walkerd.sim.scenario import Scenario, load_scenario
from walkerd.sim.simulator import SimResult, simulate
from walkerd.sim.suite import calibrated, load_suite

ROOT = Path(__file__).resolve().parents[1]
SECTION_V = ("s-shape", "s-shape-2N", "s-shape-5N", "s-shape-20N", "push-pull-push")
PEERS = ("walkerd", "path_follower", "nmpc")
BRAKING_FACTOR = 1.05
"""A wheel brakes when its gain is above this times ``Kc`` (time braking)."""

MEDIAN_RATIO_TARGET, P99_RATIO_TARGET = 100.0, 300.0
"""Issue 13's claim, checked and reported (never asserted): walkerd at least this many times
faster than the NMPC at the median and at p99."""

Pose = tuple[float, float, float]


# -- metrics ------------------------------------------------------------------------------------


def walk_rows(trace: dict[str, np.ndarray], t_stop: float) -> np.ndarray:
    """The rows of the walk: ``t <= t_stop`` (s), the stop (``time_s``)."""
    return trace["t"] <= t_stop + 1e-9


def roughness(t: np.ndarray, tau_r: np.ndarray, tau_l: np.ndarray) -> float:
    """Mean ``|d tau / dt|`` of both wheels (N m/s): their total variations over twice the
    duration (``t`` in s, torques in N m)."""
    T = float(t[-1] - t[0])
    if T <= 0.0:
        return 0.0
    tv = float(np.abs(np.diff(tau_r)).sum() + np.abs(np.diff(tau_l)).sum())
    return tv / (2.0 * T)


def braking_fraction(K_r: np.ndarray, K_l: np.ndarray, Kc: tuple[float, float]) -> float:
    """The fraction of samples with a gain above :data:`BRAKING_FACTOR` ``Kc`` on either wheel."""
    if K_r.size == 0:
        return 0.0
    on = (K_r > BRAKING_FACTOR * Kc[0]) | (K_l > BRAKING_FACTOR * Kc[1])
    return float(on.mean())


def metrics(res: SimResult, cfg: WalkerConfig) -> dict[str, Any]:
    """The peers' table row of one run with ``cfg`` (module docstring)."""
    s, tr = res.summary, res.trace
    g_r, g_l = brake_gains(cfg)  # the trace has the gains sent: the wanted ones / calibration
    t_stop = float(s["time_s"])  # type: ignore[arg-type]
    m = walk_rows(tr, t_stop)
    return {
        "reached": bool(s["reached"]),
        "arrived_uncertain": bool(s.get("arrived_uncertain", False)),
        "goal_error_m": float(s["goal_error_m"]),  # type: ignore[arg-type]
        "heading_error_rad": float(s["heading_error_rad"]),  # type: ignore[arg-type]
        "path_deviation_max_m": s["path_deviation_max_m"],
        "time_s": t_stop,
        "mean_speed_mps": float(np.mean(tr["v"][m])),
        "max_abs_w_radps": float(s["max_abs_w_radps"]),  # type: ignore[arg-type]
        "roughness_Nm_per_s": roughness(tr["t"][m], tr["tau_r"][m], tr["tau_l"][m]),
        "braking_fraction": braking_fraction(
            tr["K_r"][m] * g_r, tr["K_l"][m] * g_l, cfg.controller.Kc
        ),
        "min_gain": float(s["min_gain"]),  # type: ignore[arg-type]
        "max_brake_power_W": float(s["max_brake_power_W"]),  # type: ignore[arg-type]
        "replans": s["replans"],
    }


def stats_us(a: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Median, p99 and max of CPU times given in microseconds, and how many."""
    x = np.asarray(a, dtype=float)
    if x.size == 0:
        return {"median_us": math.nan, "p99_us": math.nan, "max_us": math.nan, "n": 0}
    return {
        "median_us": float(np.median(x)),
        "p99_us": float(np.percentile(x, 99)),
        "max_us": float(x.max()),
        "n": int(x.size),
    }


# -- the controllers, timed ---------------------------------------------------------------------


@dataclass(frozen=True)
class Replan:
    """One recorded replan of walkerd's closed loop: the guidance state before it, time (s),
    the estimated state, the measured force (N), the pose's 1 sigma (m), the waypoint it
    steered to and the gains applied before it (N m s/rad)."""

    before: GuidanceState
    t: float
    state: State
    F: float
    sigma: float
    target: Pose
    K_now: tuple[float, float]


class Timed:
    """A :class:`walkerd.sim.controllers.Controller` around another, recording the CPU time
    (``time.thread_time_ns``, us) of every step and of the steps that replanned, and, with
    ``record``, each replan (:class:`Replan`)."""

    def __init__(self, inner: Controller[Any], record: bool = False) -> None:
        self.inner, self.record = inner, record
        self.steps_us: list[float] = []
        self.replans_us: list[float] = []
        self.replans: list[Replan] = []
        self._K: tuple[float, float] | None = None
        self.last_state: Any = None

    def start(self, route: tuple[Pose, ...], start: Pose) -> Any:
        self._K = None
        return self.inner.start(route, start)

    def step(
        self, state: Any, t: float, meas: State, force: float, replan: bool, sigma: float
    ) -> tuple[Any, Command]:
        t0 = time.thread_time_ns()
        new, cmd = self.inner.step(state, t, meas, force, replan, sigma)
        us = (time.thread_time_ns() - t0) / 1e3
        self.steps_us.append(us)
        if cmd.replanned:
            self.replans_us.append(us)
            if self.record and isinstance(new, GuidanceState) and new.target is not None:
                K = self._K or (math.nan, math.nan)
                self.replans.append(Replan(state, t, meas, force, sigma, new.target, K))
        self._K = (cmd.K_r, cmd.K_l)
        self.last_state = new
        return new, cmd

    def report(self, state: Any) -> ControllerReport:
        return self.inner.report(state)


def peer_config(cfg: WalkerConfig, peer: str) -> WalkerConfig:
    """``cfg`` for ``peer``: ``controller.kind: path_follower`` for the path follower."""
    if peer == "path_follower":
        return override(cfg, {"controller.kind": "path_follower"}, "<bench_peers>")
    return cfg


def run_peer(
    sc: Scenario, cfg: WalkerConfig, peer: str, nmpc: NmpcControl | None, record: bool = False
) -> tuple[SimResult, Timed]:
    """One closed-loop run of ``peer`` on ``sc``, timed (the NMPC's prediction holding the
    gains for the scenario's step period)."""
    if peer == "nmpc":
        assert nmpc is not None
        nmpc.expect_period(sc.controller.period_s)  # its prediction holds the gains as long
        inner: Controller[Any] = nmpc
    else:
        inner = controller_for(peer_config(cfg, peer), "flatness" if peer == "walkerd" else peer)
    timed = Timed(inner, record)
    return simulate(sc, cfg, controller=timed), timed


# -- part 1: the same states --------------------------------------------------------------------


def same_states(
    cfg: WalkerConfig, replans: list[Replan], repeat: int, prm: NmpcParams
) -> dict[str, Any]:
    """Part 1 of the module docstring: walkerd's replan step, Algorithm 1 alone and one
    warm-started NMPC solve on each recorded replan, in ``repeat`` alternating passes."""
    pl = planner_for(cfg)
    nmpc = Nmpc(prm)
    step_us: list[float] = []
    alg_us: list[float] = []
    nmpc_us: list[float] = []
    nmpc_proc_us: list[float] = []
    iters: list[int] = []
    fails = 0
    tt = time.thread_time_ns
    for r in replans[:2]:  # warm-up of both (imports, caches); not timed
        guidance_step(r.before, r.t, r.state, r.F, True, pl, cfg.path, r.sigma)
    for _ in range(repeat):
        for r in replans:
            t0 = tt()
            _, cmd = guidance_step(r.before, r.t, r.state, r.F, True, pl, cfg.path, r.sigma)
            step_us.append((tt() - t0) / 1e3)
            assert cmd.replanned, "a recorded replan replays as a replan"
            t0 = tt()
            algorithm1(r.state, r.F, r.target, pl)
            alg_us.append((tt() - t0) / 1e3)
        nmpc.reset()  # a pass is a walk: its first solve is cold
        for r in replans:
            K_now = r.K_now if all(map(math.isfinite, r.K_now)) else cfg.controller.Kc
            p0 = time.process_time_ns()
            sol = nmpc.solve(r.state, r.F, r.target, K_now, r.t)
            nmpc_proc_us.append((time.process_time_ns() - p0) / 1e3)
            nmpc_us.append(sol.cpu_s * 1e6)
            iters.append(sol.iterations)
            fails += not sol.success

    def least(us: list[float]) -> np.ndarray:
        """Each state's least CPU time over the passes (the passes are the same states)."""
        return np.asarray(us).reshape(repeat, len(replans)).min(axis=0)

    w, a, n = stats_us(least(step_us)), stats_us(least(alg_us)), stats_us(least(nmpc_us))
    w_all, n_all = stats_us(step_us), stats_us(nmpc_us)
    median_ratio, p99_ratio = n["median_us"] / w["median_us"], n["p99_us"] / w["p99_us"]
    return {
        "replans_recorded": len(replans),
        "passes": repeat,
        "walkerd_replan_step": w,
        "walkerd_algorithm1": a,
        "nmpc_solve": n,
        "walkerd_replan_step_all_passes": w_all,
        "nmpc_solve_all_passes": n_all,
        "nmpc_solve_process_cpu": stats_us(nmpc_proc_us),
        "nmpc_iterations_median": float(np.median(iters)),
        "nmpc_iterations_max": int(max(iters)),
        "nmpc_failures": fails,
        "median_ratio": median_ratio,
        "p99_ratio": p99_ratio,
        "max_ratio": n["max_us"] / w["max_us"],
        "all_passes_median_ratio": n_all["median_us"] / w_all["median_us"],
        "all_passes_p99_ratio": n_all["p99_us"] / w_all["p99_us"],
        "median_ratio_vs_algorithm1": n["median_us"] / a["median_us"],
        "p99_ratio_vs_algorithm1": n["p99_us"] / a["p99_us"],
        "issue_13_targets": {
            "median_ratio_at_least": MEDIAN_RATIO_TARGET,
            "p99_ratio_at_least": P99_RATIO_TARGET,
            "median_met": median_ratio >= MEDIAN_RATIO_TARGET,
            "p99_met": p99_ratio >= P99_RATIO_TARGET,
        },
    }


# -- part 3: the realistic suite ----------------------------------------------------------------


def suite_case(task: tuple[str, Scenario, WalkerConfig]) -> tuple[str, dict[str, Any]]:
    """One scenario of the suite (a worker process): calibrated first if it says so (once,
    for both), then walkerd and the path follower; metrics, or the error, of each."""
    name, sc, cfg = task
    out: dict[str, Any] = {"calibrated": False}
    try:
        if sc.controller.calibrate:
            cfg = calibrated(sc, cfg)
            out["calibrated"] = True
    except Exception as exc:  # the calibration's failure is this case's outcome
        return name, {**out, "error": f"calibration failed: {type(exc).__name__}: {exc}"}
    for peer in ("walkerd", "path_follower"):
        try:
            res = simulate(sc, peer_config(cfg, peer))
            out[peer] = metrics(res, cfg)
            out[peer]["summary"] = {
                k: v for k, v in res.summary.items() if isinstance(v, bool | int | float | None)
            }
        except Exception as exc:  # a run that breaks is a result, not a crash
            out[peer] = {"error": f"{type(exc).__name__}: {exc}"}
    return name, out


def realistic_suite(directory: Path, cfg: WalkerConfig, jobs: int) -> dict[str, Any]:
    """Part 3: every scenario of ``directory`` with walkerd and the path follower, in ``jobs``
    processes; with each run's target verdict."""
    cases = load_suite(directory, cfg)
    todo = [(c.file, c.scenario, cfg) for c in cases]
    todo.sort(key=lambda t: -t[1].duration_s * (4.0 if t[1].controller.calibrate else 1.0))
    results: dict[str, dict[str, Any]] = {}
    if jobs <= 1:
        for task in todo:
            name, r = suite_case(task)
            results[name] = r
    else:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            for fut in as_completed([pool.submit(suite_case, t) for t in todo]):
                name, r = fut.result()
                results[name] = r
    for c in cases:
        r = results[c.file]
        r["target"] = c.target.describe()
        for peer in ("walkerd", "path_follower"):
            run = r.get(peer)
            if isinstance(run, dict) and "summary" in run:
                fails = c.target.failures(run.pop("summary"))
                run["meets_target"] = not fails
                run["failures"] = fails
    return {c.file: results[c.file] for c in cases}


# -- tables and plots ---------------------------------------------------------------------------


def _f(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


CLOSED_COLUMNS = (
    ("reached", "reached", 0),
    ("goal_error_m", "goal m", 3),
    ("heading_error_rad", "head rad", 3),
    ("path_deviation_max_m", "dev m", 3),
    ("time_s", "time s", 1),
    ("mean_speed_mps", "v m/s", 3),
    ("max_abs_w_radps", "|w| rad/s", 3),
    ("roughness_Nm_per_s", "rough Nm/s", 2),
    ("braking_fraction", "braking", 2),
    ("cpu_median_us", "cpu med us", 0),
    ("cpu_p99_us", "cpu p99 us", 0),
)


def table(rows: list[tuple[str, str, dict[str, Any]]], columns: Sequence[tuple]) -> str:
    """A plain text table: scenario, controller, then ``columns`` (key, header, digits)."""
    head = f"{'scenario':<40} {'controller':<14}" + "".join(f" {h:>11}" for _, h, _ in columns)
    lines = [head]
    for sc, peer, row in rows:
        if "error" in row:
            lines.append(f"{sc:<40} {peer:<14} ERROR {row['error']}")
            continue
        cells = "".join(f" {_f(row.get(k), d):>11}" for k, _, d in columns)
        lines.append(f"{sc:<40} {peer:<14}{cells}")
    return "\n".join(lines)


def plot_peers(runs: dict[str, SimResult], figures: Path, scenario: str) -> list[Path]:
    """Paths (with the route) and brake torques of the peers on ``scenario``, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures.mkdir(parents=True, exist_ok=True)
    names = [p for p in PEERS if p in runs]
    out = []
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        res = runs[name]
        if res.dubins_path is not None:
            ax.plot(res.dubins_path[:, 0], res.dubins_path[:, 1], "k--", lw=1, label="route")
        ax.plot(res.trace["x"], res.trace["y"], lw=1.6, label="walker")
        wp = np.asarray(res.route)
        ax.plot(wp[:, 0], wp[:, 1], "o", color="tab:red", ms=4, label="waypoints")
        s = res.summary
        ax.set_title(
            f"{name}: goal {s['goal_error_m']:.3f} m, dev {s['path_deviation_max_m']:.3f} m",
            fontsize=9,
        )
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y (m)")
    axes[0][0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    p = figures / f"peers-{scenario}-path.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out.append(p)
    fig, axes = plt.subplots(
        len(names), 1, figsize=(8, 2.3 * len(names)), sharex=True, squeeze=False
    )
    for ax, name in zip(axes[:, 0], names, strict=True):
        tr = runs[name].trace
        ax.plot(tr["t"], tr["tau_r"], lw=1, label="tau_r")
        ax.plot(tr["t"], tr["tau_l"], lw=1, label="tau_l")
        ax.set_ylabel(f"{name}\n(N m)", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    p = figures / f"peers-{scenario}-torques.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out.append(p)
    return out


# -- main ---------------------------------------------------------------------------------------


def closed_loop(
    cfg: WalkerConfig, scenarios: Sequence[str], nmpc: NmpcControl
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, SimResult]], list[Replan]]:
    """Part 2: every peer on each Section V scenario; the S-shape's walkerd replans
    recorded (part 1's states)."""
    rows: dict[str, dict[str, Any]] = {}
    runs: dict[str, dict[str, SimResult]] = {}
    recorded: list[Replan] = []
    for name in scenarios:
        sc = load_scenario(ROOT / f"scenarios/{name}.yaml", cfg)
        rows[name], runs[name] = {}, {}
        for peer in PEERS:
            res, timed = run_peer(sc, cfg, peer, nmpc, record=name == "s-shape")
            row = metrics(res, cfg)
            cpu = timed.steps_us if peer == "path_follower" else timed.replans_us
            st = stats_us(cpu)
            row.update(cpu_median_us=st["median_us"], cpu_p99_us=st["p99_us"])
            row["cpu_max_us"] = st["max_us"]
            row["cpu_counted"] = "every step" if peer == "path_follower" else "replans"
            row["cpu_n"] = st["n"]
            if peer == "nmpc":
                row["solver_failures"] = timed.last_state.failures
            rows[name][peer], runs[name][peer] = row, res
            if peer == "walkerd" and name == "s-shape":
                recorded = timed.replans
    return rows, runs, recorded


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="passes over the recorded replans")
    ap.add_argument(
        "--quick",
        action="store_true",
        help="one pass, the S-shape alone in closed loop, no realistic suite (for a check)",
    )
    ap.add_argument("--suite", type=Path, default=ROOT / "scenarios/realistic")
    ap.add_argument("--no-suite", action="store_true", help="skip the realistic suite")
    ap.add_argument("--jobs", type=int, default=2, help="processes for the realistic suite")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/peers.json")
    ap.add_argument("--figures", type=Path, default=ROOT / "docs/figures")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    prov = provenance()
    wall0 = time.perf_counter()

    cfg = load_config(ROOT / "config/walkerd.yaml")
    nmpc = NmpcControl.from_config(cfg)
    scenarios = SECTION_V[:1] if args.quick else SECTION_V
    print(f"closed loop: {', '.join(PEERS)} on {', '.join(scenarios)} ...", flush=True)
    rows, runs, recorded = closed_loop(cfg, scenarios, nmpc)
    print("same states: walkerd's replans and NMPC solves ...", flush=True)
    same = same_states(cfg, recorded, 1 if args.quick else args.repeat, nmpc.nmpc.prm)
    _print_same(same)

    sv = {n: rows[n] for n in scenarios}
    pf = {
        "scenarios": list(scenarios),
        "walkerd_goal_error_m": max(r["walkerd"]["goal_error_m"] for r in sv.values()),
        "peer_goal_error_m": max(r["path_follower"]["goal_error_m"] for r in sv.values()),
        "walkerd_roughness": max(r["walkerd"]["roughness_Nm_per_s"] for r in sv.values()),
        "peer_roughness": max(r["path_follower"]["roughness_Nm_per_s"] for r in sv.values()),
        "walkerd_path_deviation_max_m": max(
            r["walkerd"]["path_deviation_max_m"] for r in sv.values()
        ),
        "peer_path_deviation_max_m": max(
            r["path_follower"]["path_deviation_max_m"] for r in sv.values()
        ),
        "all_reached": {
            p: all(r[p]["reached"] for r in sv.values()) for p in ("walkerd", "path_follower")
        },
    }
    _print_closed(rows, pf)
    suite_rows: dict[str, Any] | None = None
    if not (args.quick or args.no_suite):
        print(f"realistic suite ({args.suite}), {args.jobs} processes ...", flush=True)
        suite_rows = realistic_suite(args.suite, cfg, args.jobs)
        pf["realistic"] = _suite_summary(suite_rows)
        _print_suite(suite_rows, pf["realistic"])

    figures: list[str] = []
    if not args.no_plots:
        figures = [_rel(p) for p in plot_peers(runs["s-shape"], args.figures, "s-shape")]
    prm = dataclasses.asdict(nmpc.nmpc.prm)
    prm["walker"] = dataclasses.asdict(nmpc.nmpc.prm.walker)
    prm["intervals_s"] = nmpc.nmpc.steps.tolist()  # derived: the hold's, then dt's
    prm["substeps"] = nmpc.nmpc.substeps  # derived: RK4 steps of each interval
    result = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "provenance": prov,
        "nmpc_params": prm,
        "definitions": {
            "roughness": "mean |d tau/dt| over the walk, both wheels: total variation of "
            "tau_r plus tau_l over twice the walk's duration, N m/s",
            "braking_fraction": f"fraction of the walk's trace rows (10 ms) with a gain above "
            f"{BRAKING_FACTOR} Kc on either wheel",
            "walk": "t <= time_s (the stop criterion, or the time limit)",
        },
        "nmpc": {**same, "closed_loop": {n: rows[n] for n in scenarios}},
        "path_follower": {**pf, "section_v": sv, "realistic_suite": suite_rows},
        "figures": figures,
        "wall_s": time.perf_counter() - wall0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(_clean(result), indent=2) + "\n")
    print(f"wrote {args.out} ({result['wall_s']:.0f} s)")
    return result


def _rel(p: Path) -> str:
    """``p`` relative to the checkout when it is in it."""
    p = p.resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def _suite_summary(suite_rows: dict[str, Any]) -> dict[str, Any]:
    """Counts over the realistic suite: runs, reached, targets met, per controller."""
    out: dict[str, Any] = {}
    for peer in ("walkerd", "path_follower"):
        ok = [r[peer] for r in suite_rows.values() if "error" not in r.get(peer, {"error": 1})]
        out[peer] = {
            "runs": len(ok),
            "errors": len(suite_rows) - len(ok),
            "reached": sum(r["reached"] for r in ok),
            "meets_target": sum(r["meets_target"] for r in ok),
            "goal_error_median_m": float(np.median([r["goal_error_m"] for r in ok])),
            "roughness_median": float(np.median([r["roughness_Nm_per_s"] for r in ok])),
        }
    return out


def _clean(obj: Any) -> Any:
    """JSON without NaN or infinity (``null``)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def _print_same(n: dict[str, Any]) -> None:
    print(
        f"one replan on the {n['replans_recorded']} states recorded at walkerd's S-shape "
        f"replans, {n['passes']} pass(es), CPU time per replan (us): each state's least over "
        "the passes, then every pass's time"
    )
    print(f"{'':<40} {'median':>10} {'p99':>10} {'max':>10}")
    for label, key in (
        ("walkerd replan step (guidance)", "walkerd_replan_step"),
        ("walkerd Algorithm 1 alone", "walkerd_algorithm1"),
        ("NMPC solve (warm-started)", "nmpc_solve"),
        ("walkerd replan step, every pass", "walkerd_replan_step_all_passes"),
        ("NMPC solve, every pass", "nmpc_solve_all_passes"),
        ("NMPC solve, process CPU, every pass", "nmpc_solve_process_cpu"),
    ):
        s = n[key]
        print(f"{label:<40} {s['median_us']:>10.0f} {s['p99_us']:>10.0f} {s['max_us']:>10.0f}")
    print(
        f"{'ratio NMPC / walkerd step':<40} {n['median_ratio']:>10.0f} {n['p99_ratio']:>10.0f} "
        f"{n['max_ratio']:>10.0f}"
    )
    print(
        f"{'the same, every pass':<40} {n['all_passes_median_ratio']:>10.0f} "
        f"{n['all_passes_p99_ratio']:>10.0f}"
    )
    tg = n["issue_13_targets"]
    print(
        f"issue 13's claim: >= {tg['median_ratio_at_least']:.0f}x at the median "
        f"({'met' if tg['median_met'] else 'NOT met'}), >= {tg['p99_ratio_at_least']:.0f}x at "
        f"p99 ({'met' if tg['p99_met'] else 'NOT met'}); against Algorithm 1 alone: "
        f"{n['median_ratio_vs_algorithm1']:.0f}x, {n['p99_ratio_vs_algorithm1']:.0f}x"
    )
    print(
        f"NMPC: {n['nmpc_failures']} failed solves, IPOPT iterations median "
        f"{n['nmpc_iterations_median']:.0f}, max {n['nmpc_iterations_max']}"
    )
    print(flush=True)


def _print_closed(rows: dict[str, dict[str, Any]], pf: dict[str, Any]) -> None:
    print("closed loop, Section V scenarios (CPU per replan step; path follower: per step)")
    flat = [(sc, p, r) for sc, byp in rows.items() for p, r in byp.items()]
    print(table(flat, CLOSED_COLUMNS))
    print(
        f"worst over Section V: goal error walkerd {pf['walkerd_goal_error_m']:.3f} m, path "
        f"follower {pf['peer_goal_error_m']:.3f} m; roughness walkerd "
        f"{pf['walkerd_roughness']:.2f}, path follower {pf['peer_roughness']:.2f} N m/s"
    )
    print(flush=True)


def _print_suite(suite_rows: dict[str, Any], summary: dict[str, Any]) -> None:
    print("realistic suite: walkerd and the path follower")
    cols = [*CLOSED_COLUMNS[:9], ("meets_target", "target", 0)]
    flat = [
        (name, p, r.get(p, {"error": r.get("error", "?")}))
        for name, r in suite_rows.items()
        for p in ("walkerd", "path_follower")
    ]
    print(table(flat, cols))
    for p, s in summary.items():
        print(
            f"{p}: {s['runs']} runs ({s['errors']} errors), reached {s['reached']}, "
            f"targets met {s['meets_target']}, median goal error "
            f"{s['goal_error_median_m']:.3f} m, median roughness {s['roughness_median']:.2f}"
        )
    print(flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
