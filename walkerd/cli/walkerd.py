"""``walkerd``: the command line. One module per subcommand, each with ``add_subparser``.

Exit codes: 0 success; 1 the job ran but failed (a demo that did not reach its goal, a
replay that diverged); 2 bad input (config, scenario, arguments, an unavailable bus or
control socket), reported as one line on stderr before anything is sent.
"""

from __future__ import annotations

import argparse
import sys

from walkerd.cli import (
    walkerd_check_config,
    walkerd_control,
    walkerd_demo,
    walkerd_replay,
    walkerd_run,
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="walkerd",
        description=(
            "Controller daemon of a passive walk-assist robot: braking gains by differential "
            "flatness, over CAN."
        ),
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in (walkerd_run, walkerd_demo, walkerd_check_config, walkerd_control, walkerd_replay):
        mod.add_subparser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
