"""``walkerd replay FILE``: replay a tick recording and report the first divergence."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from walkerd.cli import EXIT_NOT_CLEAN, EXIT_OK, Subparsers
from walkerd.daemon.replay import first_divergence
from walkerd.io.files import null_nonfinite


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``replay FILE``."""
    p = subparsers.add_parser(
        "replay", help="replay a tick recording, bit for bit", description=__doc__.split("\n")[0]
    )
    p.add_argument("file", type=Path)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Replay ``args.file``; print ticks, whether identical, and the first divergence."""
    n, div = first_divergence(args.file)
    print(
        json.dumps(
            {
                "ticks": n,
                "identical": div is None,
                # a recorded output read from the file may hold NaN
                "first_divergence": None if div is None else null_nonfinite(div.__dict__),
            },
            allow_nan=False,
        )
    )
    return EXIT_OK if div is None else EXIT_NOT_CLEAN
