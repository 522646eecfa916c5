"""``walkerd``: the command line. One module per subcommand, each with ``add_subparser``.

Exit codes: 0 success; 1 the job ran but failed (a demo that did not reach its goal, a
replay that diverged); 2 bad input (config, scenario, arguments, an unavailable bus or
control socket), reported as one line on stderr before anything is sent.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from walkerd.cli import (
    Subparsers,
    run_script,
    walkerd_check_config,
    walkerd_control,
    walkerd_demo,
    walkerd_replay,
    walkerd_run,
)

SUBCOMMANDS = (walkerd_run, walkerd_demo, walkerd_check_config, walkerd_control, walkerd_replay)
"""The modules of ``walkerd``'s subcommands, in the order ``walkerd --help`` lists them."""


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walkerd`` and its subcommands."""
    p = subparsers.add_parser(
        "walkerd",
        help="the controller daemon and its subcommands",
        description=(
            "Controller daemon of a passive walk-assist robot: braking gains by differential "
            "flatness, over CAN."
        ),
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in SUBCOMMANDS:
        mod.add_subparser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walkerd`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
