"""``walker-sim``: run a scenario in closed loop, write the trace and plots, print a summary.

Exit codes: 0 the run completed (whether or not it reached the goal; see ``reached``),
2 a bad scenario, config or command line (one line on stderr naming file, key and problem).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from walkerd.config import ConfigError, load_config
from walkerd.sim.report import SUMMARY_HELP, report, write_outputs
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import simulate


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="walker-sim",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=SUMMARY_HELP,
    )
    ap.add_argument("scenario", type=Path, help="scenario YAML (schema: walkerd/sim/scenario.py)")
    ap.add_argument(
        "--config",
        type=Path,
        default=None,
        help="controller config YAML (default: built-in Section V values)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="directory for trace.csv, summary.json and the PNG plots",
    )
    ap.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = load_config(args.config)
        sc = load_scenario(args.scenario)
        res = simulate(sc, cfg)
    except ConfigError as exc:
        print(f"walker-sim: {exc}", file=sys.stderr)
        return 2
    if args.out is not None:
        try:
            write_outputs(res, args.out, sc.name, not args.no_plots)
        except OSError as exc:
            print(
                f"walker-sim: {args.out}: cannot write output: {exc.strerror or exc}",
                file=sys.stderr,
            )
            return 2
    report(res.summary, f"{sc.name}:", args.out, not args.no_plots, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
