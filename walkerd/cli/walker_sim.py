"""``walker-sim``: run a scenario in closed loop, write the trace and plots, print a summary.

Plots need matplotlib (the ``plots`` extra): without it walker-sim says so in one line and
writes no plots, as with ``--no-plots``.

``walker-sim --suite DIR`` runs every scenario of a directory (and the paper's walker on each,
for comparison) in parallel, holds each to its target (``DIR/targets.yaml``), prints the table
and writes ``suite.md`` and ``suite.json`` under ``--out`` (:mod:`walkerd.sim.suite`).

Exit codes: 0 the run completed (whether or not it reached the goal; see ``reached``), with
``--suite`` every target held; 1 (``--suite``) some target missed; 2 a bad scenario, suite,
config or command line (one line on stderr naming file, key and problem).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from walkerd.cli import (
    EXIT_NOT_CLEAN,
    EXIT_OK,
    CommandError,
    Subparsers,
    fail,
    plots_wanted,
    run_script,
    writing,
)
from walkerd.config import load_config
from walkerd.errors import WalkerdError
from walkerd.io.atomic import write_text
from walkerd.io.files import null_nonfinite
from walkerd.sim.report import SUMMARY_HELP, report, write_outputs
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import simulate

PROG = "walker-sim"


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-sim SCENARIO [--config FILE] [--out DIR] [--no-plots] [--json]``, or
    ``walker-sim --suite DIR [--config FILE] [--out DIR] [--jobs N] [--json]``."""
    p = subparsers.add_parser(
        PROG,
        help="run a scenario in closed loop",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=SUMMARY_HELP,
    )
    p.add_argument(
        "scenario",
        type=Path,
        nargs="?",
        help="scenario YAML (schema: walkerd/sim/scenario.py); not with --suite",
    )
    p.add_argument(
        "--suite",
        type=Path,
        default=None,
        metavar="DIR",
        help="run every scenario of DIR (*.yaml; targets in DIR/targets.yaml) beside the "
        "paper's walker, print the table, write suite.md and suite.json under --out; "
        "exit 1 if a target is missed",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="--suite: worker processes (default: 2, or fewer cores)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="controller config YAML (default: built-in Section V values)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="directory for trace.csv, summary.json and the PNG plots (--suite: suite.md "
        "and suite.json)",
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument(
        "--json",
        action="store_true",
        help="print the summary as one JSON object (--suite: suite.json's object)",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Simulate the scenario, write the outputs (``--out``), print the summary; or the
    suite (``--suite``)."""
    if args.suite is not None:
        if args.scenario is not None:
            raise CommandError("give a SCENARIO or --suite DIR, not both")
        return run_suite(args)
    if args.scenario is None:
        raise CommandError("a SCENARIO (or --suite DIR) is needed")
    if args.jobs is not None:
        raise CommandError("--jobs is for --suite")
    cfg = load_config(args.config)
    sc = load_scenario(args.scenario, cfg)
    if sc.faults:  # (the simulator has no bus and no nodes to fail: said, not refused)
        fail(
            PROG,
            f"{args.scenario}: faults: {len(sc.faults)} not simulated (walker-sim has no bus; "
            "walker-plant injects them)",
        )
    plots = args.out is not None and plots_wanted(PROG, args.no_plots)
    if sc.controller.calibrate:  # the walker calibrated first, as in --suite
        from walkerd.sim.suite import calibrated

        try:
            cfg = calibrated(sc, cfg)
        except WalkerdError as exc:
            raise CommandError(f"{args.scenario}: calibration failed: {exc}") from exc
    res = simulate(sc, cfg)
    if args.out is not None:
        with writing(args.out):
            write_outputs(res, args.out, sc.name, plots)
    report(res.summary, f"{sc.name}:", args.out, plots, args.json)
    return EXIT_OK


def run_suite(args: argparse.Namespace) -> int:
    """``--suite DIR``: every scenario and its baseline, the table (or ``--json``), the files
    under ``--out``; 0 every target held, 1 not."""
    from walkerd.sim import suite
    from walkerd.tuning.progress import Progress

    jobs = args.jobs if args.jobs is not None else min(2, os.cpu_count() or 1)
    if jobs < 1:
        raise CommandError("--jobs must be at least 1")
    cfg = load_config(args.config)
    cases = suite.load_suite(args.suite, cfg)
    with Progress(
        2 * len(cases), f"runs ({len(cases)} scenarios x 2)", enabled=False if args.json else None
    ) as bar:
        rows = suite.run_suite(cases, cfg, jobs, bar.advance)
    md = suite.markdown(rows, f"walker-sim suite {args.suite}")
    obj = suite.as_json(rows, args.suite, args.config)
    text = json.dumps(null_nonfinite(obj), indent=1, allow_nan=False) + "\n"
    if args.out is not None:
        with writing(args.out):
            args.out.mkdir(parents=True, exist_ok=True)
            write_text(args.out / "suite.md", md)
            write_text(args.out / "suite.json", text)
    if args.json:
        print(json.dumps(null_nonfinite(obj), allow_nan=False))
    else:
        print(md, end="")
        if args.out is not None:
            print(f"wrote {args.out}/suite.md, suite.json")
    return EXIT_OK if all(r.passed for r in rows) else EXIT_NOT_CLEAN


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-sim`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
