"""``walker-tune``: sweep controller parameters over scenarios, rank the candidates, write the
best as a config.

Candidates are a grid (every combination of the ``--param`` values) or ``--random N`` samples
(seeded); each runs every scenario in the closed-loop simulator (walkerd.sim.simulator,
deterministic), in parallel over ``--jobs`` processes. Metrics and the score are documented
in walkerd/tuning/metrics.py and docs/tuning.md. ``--out DIR`` receives ``results.csv`` (one
row per candidate), ``per_scenario.csv``, ``summary.md``, ``front_*.png`` and ``best.yaml`` (the
best candidate as a complete config: ``walkerd check-config`` accepts it).

Exit codes: 0 every candidate ran; 1 some candidate was invalid or failed (listed in the
outputs; the best is the best of the rest); 2 nothing could be ranked (bad arguments, config or
scenario, every candidate invalid), with one line on stderr.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from walkerd.config import ConfigError, WalkerConfig, load_config, to_yaml
from walkerd.io.atomic import write_text
from walkerd.sim.scenario import load_scenario
from walkerd.tuning import metrics as mt
from walkerd.tuning.progress import Progress
from walkerd.tuning.sweep import (
    EPILOG,
    S_SHAPE,
    candidate_config,
    candidates,
    evaluate,
    parse_spec,
    standard_suite,
)

PROG = "walker-tune"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=SPEC",
        help="a parameter to sweep (see below); repeatable",
    )
    ap.add_argument(
        "--random", type=int, metavar="N", help="N random candidates instead of the grid"
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of --random (default 0)")
    ap.add_argument(
        "--scenario",
        action="append",
        type=Path,
        default=[],
        metavar="FILE",
        help="walker-sim scenario (repeatable; default the built-in suite)",
    )
    ap.add_argument("--config", type=Path, help="base config (default: built-in values)")
    ap.add_argument(
        "--target-speed",
        type=float,
        default=0.27,
        help="walking speed aimed for, m/s (default 0.27, the paper's pace)",
    )
    ap.add_argument(
        "--p-floor",
        type=float,
        default=0.05,
        help="passive index below which the score is penalised (default 0.05)",
    )
    ap.add_argument(
        "--jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="worker processes (default: 2, or fewer cores)",
    )
    ap.add_argument(
        "--out", type=Path, default=Path("out/tune"), help="output directory (default out/tune)"
    )
    ap.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        base = load_config(args.config)
        specs = dict(parse_spec(p) for p in args.param)
        if not specs:
            raise ValueError("nothing to sweep: give at least one --param NAME=SPEC")
        if args.random is not None and args.random < 1:
            raise ValueError("--random must be at least 1")
        if args.jobs < 1:
            raise ValueError("--jobs must be at least 1")
        scenarios = [load_scenario(p) for p in args.scenario] or standard_suite(S_SHAPE, base)
        names = [s.name for s in scenarios]
        if len(set(names)) != len(names):
            raise ValueError(f"scenario names must differ: {names}")
        cands = candidates(specs, args.random, args.seed)
    except (ConfigError, ValueError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    rows: list[dict[str, Any]] = []
    configs: dict[int, WalkerConfig] = {}
    tasks = []
    for i, params in enumerate(cands):
        row: dict[str, Any] = {"candidate": i, **params}
        try:
            configs[i] = candidate_config(base, params)
            tasks += [(i, configs[i], sc, args.target_speed) for sc in scenarios]
            row["ok"] = True
        except ConfigError as exc:
            row.update(ok=False, error=f"invalid: {exc.key}: {exc.problem}")
        rows.append(row)
    per: dict[int, dict[str, dict[str, Any]]] = {i: {} for i in configs}
    with Progress(
        len(tasks),
        f"runs ({len(configs)} candidates x {len(scenarios)} scenarios)",
        enabled=False if args.quiet or args.json else None,
    ) as bar:
        if args.jobs == 1:
            for t in tasks:
                i, name, m = evaluate(t)
                per[i][name] = m
                bar.advance()
        else:
            # One BLAS thread per worker: the planner's small matrices gain nothing from
            # threads, and N workers x N BLAS threads spin the cores for nothing.
            for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ.setdefault(var, "1")
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
                for fut in as_completed([pool.submit(evaluate, t) for t in tasks]):
                    i, name, m = fut.result()
                    per[i][name] = m
                    bar.advance()
    for row in rows:
        i = row["candidate"]
        if not row["ok"]:
            continue
        bad = [f"{n}: {m['error']}" for n, m in per[i].items() if not m["ok"]]
        if bad:
            row.update(ok=False, error="failed: " + "; ".join(bad))
        else:
            row.update(mt.aggregate([per[i][n] for n in names], args.p_floor))
    ok = sorted((r for r in rows if r["ok"]), key=lambda r: (r["score"], r["candidate"]))
    for rank, r in enumerate(ok, start=1):
        r["rank"] = rank
    failed = [r for r in rows if not r["ok"]]
    if not ok:
        print(
            f"{PROG}: no candidate could be ranked: "
            + "; ".join(f"#{r['candidate']} {r['error']}" for r in failed[:3]),
            file=sys.stderr,
        )
        return 2
    front = mt.pareto_front(ok)
    best = ok[0]
    try:
        files = write_outputs(
            args,
            rows,
            ok,
            per,
            names,
            front,
            best,
            configs[best["candidate"]],
            list(specs),
            len(scenarios),
        )
    except OSError as exc:
        print(f"{PROG}: {args.out}: cannot write output: {exc.strerror or exc}", file=sys.stderr)
        return 2
    result = {
        "candidates": len(rows),
        "failed": len(failed),
        "best": {
            k: best[k] for k in ("candidate", "score", *specs, *mt.RANKED, "reached", "scenarios")
        },
        "front": front,
        "files": files,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{len(rows)} candidates x {len(scenarios)} scenarios; {len(failed)} invalid or "
            f"failed; Pareto front {front}"
        )
        print(
            f"best: #{best['candidate']} score {best['score']:.3f}: "
            + ", ".join(f"{k}={best[k]:g}" for k in specs)
        )
        print("wrote " + ", ".join(files))
    return 1 if failed else 0


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def write_outputs(
    args: argparse.Namespace,
    rows: list[dict[str, Any]],
    ok: list[dict[str, Any]],
    per: dict[int, dict[str, dict[str, Any]]],
    names: list[str],
    front: list[int],
    best: dict[str, Any],
    best_cfg: WalkerConfig,
    params: list[str],
    n_sc: int,
) -> list[str]:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    cols = [
        "candidate",
        "rank",
        "ok",
        *params,
        "score",
        "reached",
        "scenarios",
        *mt.RANKED,
        "error",
    ]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in sorted(rows, key=lambda r: r["candidate"]):
        w.writerow([r.get(c, "") if not isinstance(r.get(c), float) else repr(r[c]) for c in cols])
    files = [str(write_text(out / "results.csv", buf.getvalue()))]
    buf = io.StringIO()
    w = csv.writer(buf)
    scols = [
        "ok",
        "reached",
        "goal_error_m",
        "heading_error_rad",
        "speed_error_mps",
        "min_passive_index",
        "torque_roughness_Nmps",
        "time_s",
        "error",
    ]
    w.writerow(["candidate", "scenario", *scols])
    for i in sorted(per):
        for n in names:
            m = per[i].get(n, {})
            w.writerow([i, n, *(m.get(c, "") for c in scols)])
    files.append(str(write_text(out / "per_scenario.csv", buf.getvalue())))
    failed = [r for r in rows if not r["ok"]]
    md = [
        f"# walker-tune: {len(rows)} candidates x {n_sc} scenarios",
        "",
        f"Scenarios: {', '.join(names)}. Target speed {args.target_speed:g} m/s, passive "
        f"floor {args.p_floor:g}. Metrics are worst cases over the scenarios (speed error: "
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
    md += ["", f"Best: candidate {best['candidate']} (best.yaml)."]
    files.append(str(write_text(out / "summary.md", "\n".join(md) + "\n")))
    header = (
        f"walker-tune best candidate #{best['candidate']}, score {best['score']:.4f}\n"
        + ", ".join(f"{p} = {best[p]:g}" for p in params)
    )
    files.append(str(write_text(out / "best.yaml", to_yaml(best_cfg, header))))
    if not args.no_plots:
        from walkerd.tuning.plots import front_plot

        for x, y in (("goal_error_m", "torque_roughness_Nmps"), ("goal_error_m", "time_s")):
            files.append(str(front_plot(ok, out, x, y, front, best["candidate"])))
    return files


if __name__ == "__main__":
    sys.exit(main())
