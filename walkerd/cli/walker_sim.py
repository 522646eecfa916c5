"""``walker-sim``: run a scenario in closed loop, write the trace and plots, print a summary.

Exit codes: 0 the run completed (whether or not it reached the goal; see ``reached``),
2 a bad scenario, config or command line (one line on stderr naming file, key and problem).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from walkerd.cli import EXIT_OK, Subparsers, run_script, writing
from walkerd.config import load_config
from walkerd.sim.report import SUMMARY_HELP, report, write_outputs
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import simulate


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-sim SCENARIO [--config FILE] [--out DIR] [--no-plots] [--json]``."""
    p = subparsers.add_parser(
        "walker-sim",
        help="run a scenario in closed loop",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=SUMMARY_HELP,
    )
    p.add_argument("scenario", type=Path, help="scenario YAML (schema: walkerd/sim/scenario.py)")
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
        help="directory for trace.csv, summary.json and the PNG plots",
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Simulate the scenario, write the outputs (``--out``), print the summary."""
    cfg = load_config(args.config)
    sc = load_scenario(args.scenario, cfg)
    res = simulate(sc, cfg)
    if args.out is not None:
        with writing(args.out):
            write_outputs(res, args.out, sc.name, not args.no_plots)
    report(res.summary, f"{sc.name}:", args.out, not args.no_plots, args.json)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-sim`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
