"""Parameter sweeps: candidates from ``--param`` specs, each run on every scenario in the
closed-loop simulator (:mod:`walkerd.sim.simulator`, deterministic), in parallel, scored and
ranked with :mod:`walkerd.tuning.metrics`, and the outputs (``results.csv``,
``per_scenario.csv``, ``summary.md``, ``best.yaml``, the front plots) written. The command is
:mod:`walkerd.cli.walker_tune`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from walkerd.config import ConfigError, WalkerConfig, override, to_yaml
from walkerd.errors import WalkerdError
from walkerd.io.atomic import write_text
from walkerd.sim.parallel import (
    CLUSTER_EXTRA,
    WORKERS_TIMEOUT_S,
    Executor,
    InProcess,
)
from walkerd.sim.scenario import ForceSpec, PlantSpec, Scenario, SensorSpec
from walkerd.sim.simulator import simulate
from walkerd.tuning import metrics as mt
from walkerd.tuning.progress import Progress

PARAMS = {
    "v_bar": "controller.v_bar",
    "w_bar": "controller.w_bar",
    "p_min": "controller.p_min",
    "p_max": "controller.p_max",
    "rho_d": "controller.rho_d",
    "rho_i": "controller.rho_i",
    "alpha": "controller.alpha",
    "turning_radius": "path.turning_radius",
    "Kc": "controller.Kc",
    "replan_period": "controller.replan_period_s",
}
"""Sweepable parameters and their config keys (``Kc`` sets both wheels)."""

MAX_CANDIDATES = 100_000
"""The most candidates one sweep may have (a grid's product, ``--random N``, a ``LO:HI:N``):
beyond, the candidates alone would fill the memory long before the runs end."""


Task = tuple[int, WalkerConfig, Scenario, float]
"""One run: candidate index, its config, a scenario, the target speed."""

Metrics = dict[str, Any]
"""One run's metrics (:func:`walkerd.tuning.metrics.scenario_metrics`), with ``ok``."""


class SweepError(WalkerdError, ValueError):
    """A ``--param`` spec, a candidate set or a sweep that cannot be used (one line)."""


EPILOG = f"""parameters (--param NAME=SPEC, repeatable): {", ".join(PARAMS)}
  SPEC is a list V1,V2,... (grid and random: chosen from), LO:HI (random: uniform), or
  LO:HI:N (N evenly spaced values). The numbers must be finite, a parameter given once and
  its values differ (LO:HI:N with LO = HI is refused for N > 1; N = 1 is the value LO).
  Parameters not given keep the --config value. A sweep has at most {MAX_CANDIDATES:,}
  candidates (the grid's product, --random N).

scenarios: --scenario FILE (repeatable, walker-sim scenarios), default the built-in suite on
  the Section V S-shape: force 2, 10 and 20 N, push-pull-push, plant m and I
  +30 % and -30 %, 3 % wheel slip (right), 0.5 N force noise.

metrics (worst case over the scenarios): goal_error_m, heading_error_rad, speed_error_mps
  (mean over scenarios of |mean guided speed - target|), min_passive_index,
  torque_roughness_Nmps (total variation of the brake torques per second), time_s; reached
  (scenarios that met the stop criterion). score = sum of metric / scale (scales:
  {", ".join(f"{k} {v:g}" for k, v in mt.SCALES.items())}), the passive index counting only
  below --p-floor (finite, 0 or more), + {mt.MISS_PENALTY:g} per scenario not reached
  (--target-speed: finite, above 0 m/s). Ranked by score; the Pareto
  front is the set no candidate beats on every metric.

executors (--executor): local (default) runs --jobs spawned processes on this machine (1:
  in this process); dask runs every run as a task on the Dask scheduler at --scheduler
  ADDRESS (tcp://HOST:PORT; its workers need the same walkerd and numpy, and the files
  the scenarios name, at the same paths; --jobs is refused: the cluster's workers do the
  runs), or without --scheduler on a local cluster started for the sweep on 127.0.0.1 with
  --jobs worker processes (no more than the runs). Either gives the same tables. A cluster
  left without workers for {WORKERS_TIMEOUT_S:g} s mid-sweep stops the sweep (exit 2).
  dask needs the extra: {CLUSTER_EXTRA}.

--json prints {{candidates, failed, best: {{candidate, params, score, ...}}, front, files,
  runs, cpu_s (the runs' CPU time summed over the workers), walk_s (simulated time walked,
  summed exactly: the same for any executor)}}.
"""


def standard_suite(base: Scenario, cfg: WalkerConfig) -> list[Scenario]:
    """The built-in scenarios (see --help)."""
    rb = cfg.robot

    def v(name: str, **kw: Any) -> Scenario:
        return dataclasses.replace(base, name=name, **kw)

    return [
        v("force-2N", force=ForceSpec(profile="paper", f_p=2.0)),
        v("force-10N", force=ForceSpec(profile="paper", f_p=10.0)),
        v("force-20N", force=ForceSpec(profile="paper", f_p=20.0)),
        v("push-pull-push", force=ForceSpec(profile="push-pull-push", f_p=10.0)),
        v("plant+30%", plant=PlantSpec(m=1.3 * rb.m, I=1.3 * rb.I)),
        v("plant-30%", plant=PlantSpec(m=0.7 * rb.m, I=0.7 * rb.I)),
        v("slip-3%", plant=PlantSpec(slip_r=0.03)),
        v("noise-0.5N", sensors=SensorSpec(force_noise_N=0.5, seed=1)),
    ]


S_SHAPE = Scenario(
    start=(0.0, 0.0, math.pi / 2), goal=(6.0, 6.0, math.pi / 2), name="s-shape", duration_s=150.0
)


def parse_spec(text: str) -> tuple[str, list[float] | tuple[float, float]]:
    """``NAME=V1,V2`` -> list; ``NAME=LO:HI`` -> range; ``NAME=LO:HI:N`` -> list. The
    numbers must be finite and a list's values differ (so ``LO:HI:N`` with ``LO == HI``
    is refused for ``N > 1``, and is ``[LO]`` for ``N == 1``); raises :class:`SweepError`."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or name not in PARAMS:
        raise SweepError(
            f"--param {text!r}: expected NAME=SPEC with NAME one of {', '.join(PARAMS)}"
        )
    bad = SweepError(f"--param {text!r}: SPEC must be V1,V2,... or LO:HI (LO < HI) or LO:HI:N")
    ranged = ":" in spec
    try:
        numbers = [float(p) for p in (spec.split(":") if ranged else spec.split(",")) if p.strip()]
    except ValueError:
        raise bad from None
    if not numbers:
        raise bad
    if not all(math.isfinite(x) for x in numbers):
        raise SweepError(f"--param {text!r}: every number must be finite")
    if not ranged:
        values = numbers
    elif len(numbers) == 2 and numbers[0] < numbers[1]:
        return name, (numbers[0], numbers[1])
    elif len(numbers) == 3 and numbers[0] <= numbers[1] and numbers[2].is_integer():
        lo, hi, n = numbers[0], numbers[1], int(numbers[2])
        if not 1 <= n <= MAX_CANDIDATES:
            raise SweepError(f"--param {text!r}: N must be 1 to {MAX_CANDIDATES:,}")
        values = [float(x) for x in np.linspace(lo, hi, n)]
    else:
        raise bad
    if len(set(values)) != len(values):
        raise SweepError(
            f"--param {text!r}: the values must differ"
            + (" (LO:HI:N with N > 1 needs LO < HI)" if ranged else "")
        )
    return name, values


def candidates(specs: dict[str, Any], random_n: int | None, seed: int) -> list[dict[str, float]]:
    """Every combination of the value lists (``random_n`` None), or ``random_n`` samples
    (seeded, ``seed >= 0``): uniform in a range, a random choice from a list; at most
    :data:`MAX_CANDIDATES`, else :class:`SweepError`."""
    if seed < 0:
        raise SweepError(f"--seed must be at least 0, got {seed}")
    if random_n is None:
        ranges = [k for k, s in specs.items() if isinstance(s, tuple)]
        if ranges:
            raise SweepError(
                f"a grid needs value lists, not ranges ({', '.join(ranges)}): "
                "use LO:HI:N, or --random N"
            )
        names = list(specs)
        count = math.prod(len(specs[n]) for n in names)
        if count > MAX_CANDIDATES:
            raise SweepError(
                f"the grid has {count:,} candidates, more than the {MAX_CANDIDATES:,} a sweep "
                "may have: fewer values, or --random N"
            )
        return [
            dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(specs[n] for n in names))
        ]
    if not 1 <= random_n <= MAX_CANDIDATES:
        raise SweepError(f"--random must be 1 to {MAX_CANDIDATES:,}, got {random_n}")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(random_n):
        c = {}
        for n, s in specs.items():
            c[n] = float(rng.uniform(*s)) if isinstance(s, tuple) else float(rng.choice(s))
        out.append(c)
    return out


def check_scoring(target_speed: float, p_floor: float) -> None:
    """Refuse a target speed (m/s) that is not finite and positive, or a passive-index floor
    that is not finite and at least 0 (:class:`SweepError`): every score would be NaN, or
    the penalty silently nothing."""
    if not (math.isfinite(target_speed) and target_speed > 0):
        raise SweepError(f"--target-speed must be a finite speed above 0 m/s, got {target_speed}")
    if not (math.isfinite(p_floor) and p_floor >= 0):
        raise SweepError(f"--p-floor must be a finite passive index of 0 or more, got {p_floor}")


def candidate_config(base: WalkerConfig, params: dict[str, float]) -> WalkerConfig:
    """``base`` with a candidate's parameters; raises :class:`ConfigError` if invalid."""
    changes = {PARAMS[k]: ([v, v] if k == "Kc" else v) for k, v in params.items()}
    return override(base, changes, "<candidate>")


@dataclass(frozen=True)
class Run:
    """One finished run: its candidate and scenario, its metrics, the CPU time the run took
    in the thread that ran it (``time.thread_time``, s) and the simulated time walked
    (``rest_time_s``: from the first push to rest, s; 0 for a failed run)."""

    candidate: int
    scenario: str
    metrics: Metrics
    cpu_s: float
    walk_s: float


def evaluate(task: Task) -> Run:
    """One candidate on one scenario (in a worker); never raises."""
    i, cfg, sc, target = task
    c0 = time.thread_time()
    try:
        res = simulate(sc, cfg)
        m = {"ok": True, **mt.scenario_metrics(res.summary, res.trace, target)}
        walk = float(cast(float, res.summary["rest_time_s"]))
    except Exception as exc:  # a candidate that breaks the simulator is a result, not a crash
        m, walk = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}, 0.0
    return Run(i, sc.name, m, time.thread_time() - c0, walk)


@dataclass
class Sweep:
    """A finished sweep: one row per candidate (``ok``, the parameters, the aggregates or
    ``error``; ranked rows also ``rank``), every run's metrics, the candidates' configs, the
    ranking (best first), the Pareto front, and what the runs cost."""

    rows: list[dict[str, Any]]
    per: dict[int, dict[str, Metrics]]
    configs: dict[int, WalkerConfig]
    names: list[str]
    params: list[str]
    ranked: list[dict[str, Any]]
    front: list[int]
    target_speed: float
    p_floor: float
    runs: int = 0
    cpu_s: float = 0.0
    walk_s: float = 0.0
    """The runs done, their CPU time summed over the workers (s) and the simulated time
    walked (s), both summed exactly (``math.fsum``: the same whatever order runs finish in)."""

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of invalid or failed candidates."""
        return [r for r in self.rows if not r["ok"]]

    @property
    def best(self) -> dict[str, Any]:
        """The best-ranked row."""
        return self.ranked[0]


def plan(
    base: WalkerConfig, cands: list[dict[str, float]], scenarios: list[Scenario], target: float
) -> tuple[list[dict[str, Any]], dict[int, WalkerConfig], list[Task]]:
    """One row per candidate, the valid candidates' configs and their runs (an invalid config
    is a row with ``ok`` false, not an error)."""
    rows: list[dict[str, Any]] = []
    configs: dict[int, WalkerConfig] = {}
    tasks: list[Task] = []
    for i, params in enumerate(cands):
        row: dict[str, Any] = {"candidate": i, **params}
        try:
            configs[i] = candidate_config(base, params)
            tasks += [(i, configs[i], sc, target) for sc in scenarios]
            row["ok"] = True
        except ConfigError as exc:
            row.update(ok=False, error=f"invalid: {exc.key}: {exc.problem}")
        rows.append(row)
    return rows, configs, tasks


def say(message: str) -> None:
    """A note on stderr, as ``walker-tune: message``."""
    print(f"walker-tune: {message}", file=sys.stderr, flush=True)


def rank(
    rows: list[dict[str, Any]],
    per: dict[int, dict[str, Metrics]],
    names: list[str],
    p_floor: float,
) -> list[dict[str, Any]]:
    """Aggregate each valid candidate's runs into its row (a failed run fails the candidate)
    and rank by score; raises :class:`SweepError` when no candidate can be ranked."""
    for row in rows:
        i = row["candidate"]
        if not row["ok"]:
            continue
        # (in the scenarios' order: runs finish in any order)
        bad = [f"{n}: {per[i][n]['error']}" for n in names if n in per[i] and not per[i][n]["ok"]]
        if bad:
            row.update(ok=False, error="failed: " + "; ".join(bad))
        else:
            row.update(mt.aggregate([per[i][n] for n in names], p_floor))
    ok = sorted((r for r in rows if r["ok"]), key=lambda r: (r["score"], r["candidate"]))
    for position, r in enumerate(ok, start=1):
        r["rank"] = position
    if not ok:
        failed = [r for r in rows if not r["ok"]]
        raise SweepError(
            "no candidate could be ranked: "
            + "; ".join(f"#{r['candidate']} {r['error']}" for r in failed[:3])
        )
    return ok


def run_sweep(
    base: WalkerConfig,
    specs: dict[str, Any],
    cands: list[dict[str, float]],
    scenarios: list[Scenario],
    *,
    target_speed: float,
    p_floor: float,
    executor: Executor | None = None,
    progress: bool | None = None,
) -> Sweep:
    """Every candidate on every scenario with ``executor`` (default this process), ranked
    (``progress``: the bar's ``enabled``)."""
    check_scoring(target_speed, p_floor)
    executor = executor if executor is not None else InProcess()
    names = [s.name for s in scenarios]
    rows, configs, tasks = plan(base, cands, scenarios, target_speed)
    per: dict[int, dict[str, Metrics]] = {i: {} for i in configs}
    costs: dict[tuple[int, str], tuple[float, float]] = {}
    with Progress(
        len(tasks),
        f"runs ({len(configs)} candidates x {len(scenarios)} scenarios)",
        enabled=progress,
    ) as bar:

        def done(r: Run) -> None:
            per[r.candidate][r.scenario] = r.metrics
            costs[r.candidate, r.scenario] = (r.cpu_s, r.walk_s)
            bar.advance()

        executor.map(evaluate, tasks, done)
    # Summed in the tasks' order, exactly rounded: the same bits whatever order runs finish in.
    in_order = [costs[i, sc.name] for i, _, sc, _ in tasks]
    ok = rank(rows, per, names, p_floor)
    return Sweep(
        rows,
        per,
        configs,
        names,
        list(specs),
        ok,
        mt.pareto_front(ok),
        target_speed,
        p_floor,
        runs=len(tasks),
        cpu_s=math.fsum(c for c, _ in in_order),
        walk_s=math.fsum(w for _, w in in_order),
    )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def results_csv(sweep: Sweep) -> str:
    """``results.csv``: one row per candidate, floats as ``repr``."""
    cols = [
        "candidate",
        "rank",
        "ok",
        *sweep.params,
        "score",
        "reached",
        "scenarios",
        *mt.RANKED,
        "error",
    ]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in sorted(sweep.rows, key=lambda r: r["candidate"]):
        w.writerow([r.get(c, "") if not isinstance(r.get(c), float) else repr(r[c]) for c in cols])
    return buf.getvalue()


PER_SCENARIO_COLUMNS = ("ok", "reached", *mt.RANKED, "error")
"""The metric columns of ``per_scenario.csv``."""


def per_scenario_csv(sweep: Sweep) -> str:
    """``per_scenario.csv``: one row per run."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["candidate", "scenario", *PER_SCENARIO_COLUMNS])
    for i in sorted(sweep.per):
        for n in sweep.names:
            m = sweep.per[i].get(n, {})
            w.writerow([i, n, *(m.get(c, "") for c in PER_SCENARIO_COLUMNS)])
    return buf.getvalue()


def summary_md(sweep: Sweep) -> str:
    """``summary.md``: the settings, the 20 best candidates and the failures."""
    rows, ok, params, front, failed = (
        sweep.rows,
        sweep.ranked,
        sweep.params,
        sweep.front,
        sweep.failed,
    )
    md = [
        f"# walker-tune: {len(rows)} candidates x {len(sweep.names)} scenarios",
        "",
        f"Scenarios: {', '.join(sweep.names)}. Target speed {sweep.target_speed:g} m/s, passive "
        f"floor {sweep.p_floor:g}. Metrics are worst cases over the scenarios (speed error: "
        "mean); score and metrics as in docs/tuning.md.",
        "",
        f"**{len(failed)} of {len(rows)} candidates invalid or failed**"
        if failed
        else "All candidates ran.",
        "",
        "| rank | candidate | "
        + " | ".join(params)
        + " | score | reached | "
        + " | ".join(mt.RANKED)
        + " | front |",
        "|" + "---|" * (len(params) + len(mt.RANKED) + 5),
    ]
    for r in ok[:20]:
        md.append(
            f"| {r['rank']} | {r['candidate']} | "
            + " | ".join(_fmt(r[p]) for p in params)
            + f" | {r['score']:.3f} | {r['reached']}/{r['scenarios']} | "
            + " | ".join(_fmt(r[k]) for k in mt.RANKED)
            + f" | {'yes' if r['candidate'] in front else ''} |"
        )
    if len(ok) > 20:
        md.append(f"\n({len(ok) - 20} more in results.csv)")
    for r in failed:
        md.append(f"\n- candidate {r['candidate']}: {r['error']}")
    md += ["", f"Best: candidate {sweep.best['candidate']} (best.yaml)."]
    return "\n".join(md) + "\n"


def write_outputs(sweep: Sweep, out: Path, plots: bool) -> list[str]:
    """Write the tables, ``summary.md``, ``best.yaml`` and (``plots``) ``front.png`` into
    ``out``; the files written. Raises ``OSError``."""
    out.mkdir(parents=True, exist_ok=True)
    best = sweep.best
    files = [str(write_text(out / "results.csv", results_csv(sweep)))]
    files.append(str(write_text(out / "per_scenario.csv", per_scenario_csv(sweep))))
    files.append(str(write_text(out / "summary.md", summary_md(sweep))))
    header = (
        f"walker-tune best candidate #{best['candidate']}, score {best['score']:.4f}\n"
        + ", ".join(f"{p} = {best[p]:g}" for p in sweep.params)
    )
    best_cfg = sweep.configs[best["candidate"]]
    files.append(str(write_text(out / "best.yaml", to_yaml(best_cfg, header))))
    if plots:
        from walkerd.tuning.plots import front_plot

        files.append(str(front_plot(sweep.ranked, out, sweep.front, best["candidate"])))
    return files


def result(sweep: Sweep, files: list[str]) -> dict[str, Any]:
    """The ``--json`` object: counts, the best candidate, the front, the files written."""
    best = sweep.best
    return {
        "candidates": len(sweep.rows),
        "failed": len(sweep.failed),
        "best": {
            k: best[k]
            for k in ("candidate", "score", *sweep.params, *mt.RANKED, "reached", "scenarios")
        },
        "front": sweep.front,
        "files": files,
        "runs": sweep.runs,
        "cpu_s": sweep.cpu_s,
        "walk_s": sweep.walk_s,
    }


def format_result(sweep: Sweep, files: list[str]) -> str:
    """The printed result: counts and front, the best candidate, the files written."""
    best = sweep.best
    return "\n".join(
        [
            f"{len(sweep.rows)} candidates x {len(sweep.names)} scenarios; "
            f"{len(sweep.failed)} invalid or failed; Pareto front {sweep.front}",
            f"best: #{best['candidate']} score {best['score']:.3f}: "
            + ", ".join(f"{k}={best[k]:g}" for k in sweep.params),
            f"{sweep.runs} runs: {sweep.walk_s:.0f} s walked in {sweep.cpu_s:.1f} s of CPU "
            f"({sweep.walk_s / sweep.cpu_s if sweep.cpu_s > 0 else math.inf:.0f} s per CPU s)",
            "wrote " + ", ".join(files),
        ]
    )
