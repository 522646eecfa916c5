"""``walkerd check-config FILE``: validate a configuration file and print its summary.

The file is checked as ``walkerd run`` would load it (the installer checks a config so before
the service starts on it): a config whose ``controller.kind`` is the path follower, which
walker-sim runs and the daemon refuses, is refused here too."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from walkerd.cli import EXIT_OK, Subparsers
from walkerd.config import load_config
from walkerd.daemon.env import require_flatness


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``check-config FILE [--json]``."""
    p = subparsers.add_parser(
        "check-config", help="validate a config file", description=__doc__.split("\n")[0]
    )
    p.add_argument("file", type=Path)
    p.add_argument("--json", action="store_true", help="print the effective config as JSON")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Load and validate ``args.file``; print the config (``--json``) or a one-line summary."""
    cfg = load_config(args.file)
    require_flatness(cfg.controller.kind, str(args.file))  # (as walkerd run)
    if args.json:
        print(json.dumps(dataclasses.asdict(cfg), allow_nan=False))
    else:
        print(
            f"{args.file}: ok (bus {cfg.bus.interface}:{cfg.bus.channel}, tick "
            f"{cfg.daemon.tick_period_s * 1e3:g} ms, replan {cfg.controller.replan_period_s:g} s,"
            f" turning radius {cfg.path.turning_radius:g} m)"
        )
    return EXIT_OK
