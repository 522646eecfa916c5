"""``walkerd demo``: the daemon and the plant emulator on a built-in virtual bus.

The S-shape walk (or ``--scenario FILE``, any walker-sim scenario) in simulated time, or in
real time with ``--realtime`` and a live status line; the summary (the same object as
``walker-sim --json``) and the plots at the end.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from walkerd import resources
from walkerd.cli import EXIT_NOT_CLEAN, EXIT_OK, Subparsers, plots_wanted, writing
from walkerd.config import load_config
from walkerd.io.logsetup import configure, silence
from walkerd.sim.report import SUMMARY_HELP, report, write_outputs
from walkerd.sim.scenario import load_scenario

DEFAULT_SCENARIO = resources.scenario()  # scenarios/s-shape.yaml, shipped as package data


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``demo [--scenario FILE] [--config FILE] [--realtime] [--out DIR] ...``."""
    p = subparsers.add_parser(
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
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="write the bus as a logger on it would (every frame, real timestamps from the "
        "start) to FILE, format by suffix: .log candump, .asc, .blf, .csv, .trc (for "
        "walker-replay and walker-identify)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the demo, write its outputs, print the summary; 1 when the goal was not reached."""
    from walkerd.daemon.env import require_flatness
    from walkerd.rig.demo import run_demo

    cfg = load_config(args.config)
    sc = load_scenario(args.scenario, cfg)
    require_flatness(cfg.controller.kind, str(args.config or "<defaults>"))
    require_flatness(sc.controller.kind, str(args.scenario), "controller.kind")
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
        can_log=args.can_log,
        log_epoch=time.time(),
    )
    if args.realtime:
        sys.stderr.write("\n")
    plots = args.out is not None and plots_wanted("walkerd", args.no_plots)
    with writing(args.out):
        write_outputs(
            res,
            args.out,
            f"{sc.name} (daemon over CAN)",
            plots,
        )
    report(
        res.summary,
        f"{sc.name} through walkerd over the virtual bus:",
        args.out,
        plots,
        args.json,
    )
    return EXIT_OK if res.summary["reached"] else EXIT_NOT_CLEAN


def print_status(line: str) -> None:
    """The live status line of ``walkerd demo --realtime``."""
    sys.stderr.write("\r" + line)
    sys.stderr.flush()
