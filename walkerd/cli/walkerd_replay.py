"""``walkerd replay FILE``: replay a tick recording and report the first divergence."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from walkerd.daemon.replay import first_divergence
from walkerd.io.recorder import RecordingError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", help="replay a tick recording, bit for bit", description=__doc__.split("\n")[0]
    )
    p.add_argument("file", type=Path)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    try:
        n, div = first_divergence(args.file)
    except RecordingError as exc:
        print(f"walkerd: {exc}", file=sys.stderr)
        return 2
    print(
        json.dumps(
            {
                "ticks": n,
                "identical": div is None,
                "first_divergence": None if div is None else div.__dict__,
            }
        )
    )
    return 0 if div is None else 1
