"""``walkerd check-config FILE``: validate a configuration file and print its summary."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from walkerd.config import ConfigError, load_config


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check-config", help="validate a config file", description=__doc__.split("\n")[0]
    )
    p.add_argument("file", type=Path)
    p.add_argument("--json", action="store_true", help="print the effective config as JSON")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.file)
    except ConfigError as exc:
        print(f"walkerd: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(dataclasses.asdict(cfg)))
    else:
        print(
            f"{args.file}: ok (bus {cfg.bus.interface}:{cfg.bus.channel}, tick "
            f"{cfg.daemon.tick_period_s * 1e3:g} ms, replan {cfg.controller.replan_period_s:g} s,"
            f" turning radius {cfg.path.turning_radius:g} m)"
        )
    return 0
