"""``walkerd demo``: the daemon and the plant emulator on a built-in virtual bus.

The S-shape walk (or ``--scenario FILE``, any walker-sim scenario) in simulated time, or in
real time with ``--realtime`` and a live status line; the summary (the same object as
``walker-sim --json``) and the plots at the end.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from walkerd.config import ConfigError, load_config
from walkerd.io.logsetup import configure, silence
from walkerd.sim.report import SUMMARY_HELP, report, write_outputs
from walkerd.sim.scenario import load_scenario

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "s-shape.yaml"


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="daemon + plant emulator on a virtual bus",
        description=__doc__.split("\n")[0],
        epilog=SUMMARY_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=DEFAULT_SCENARIO,
        help="walker-sim scenario (default: scenarios/s-shape.yaml)",
    )
    p.add_argument("--config", type=Path, default=None, help="config YAML")
    p.add_argument("--realtime", action="store_true", help="run in real time, status line")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        help="directory for trace.csv, summary.json and plots (default out/demo)",
    )
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--record", help="write the daemon's tick recording to this file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from walkerd.rig.demo import run_demo

    try:
        cfg = load_config(args.config)
        sc = load_scenario(args.scenario)
    except ConfigError as exc:
        print(f"walkerd: {exc}", file=sys.stderr)
        return 2
    if args.realtime:
        configure("console", stream=sys.stderr)
    else:
        silence()
    res = run_demo(
        sc,
        cfg,
        realtime=args.realtime,
        record=args.record,
        status=print_status if args.realtime else None,
    )
    if args.realtime:
        sys.stderr.write("\n")
    try:
        write_outputs(
            res,
            args.out,
            f"{sc.name} (daemon over CAN)",  # type: ignore[arg-type]
            not args.no_plots,
        )
    except OSError as exc:
        print(f"walkerd: {args.out}: cannot write output: {exc.strerror or exc}", file=sys.stderr)
        return 2
    report(
        res.summary,
        f"{sc.name} through walkerd over the virtual bus:",
        args.out,
        not args.no_plots,
        args.json,
    )
    return 0 if res.summary["reached"] else 1


def print_status(line: str) -> None:
    """The live status line of ``walkerd demo --realtime``."""
    sys.stderr.write("\r" + line)
    sys.stderr.flush()
