"""``walker-monitor``: a live view of the walker's bus.

Decoded frames per message with their rates (against the DBC period), E2E errors and lost
frames, the nodes' heartbeats, walkerd's ControllerStatus and, with ``--walkerd-socket``, the
daemon's own status over its control socket. ``--record FILE`` writes every frame to a CAN log
at the same time (``.log`` candump, ``.asc``, ``.blf``; a ``.blf`` is complete only when the
monitor stops). On a terminal the view is redrawn every ``--interval`` seconds; otherwise
(and with ``--json``) one snapshot is printed at the end. Stops after ``--duration`` seconds,
or on Ctrl-C.

Exit codes: 0 done; 2 the bus (or the record file) could not be opened, one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from firmware_protocol import load
from walkerd.cli import EXIT_OK, Subparsers, fail, run_script
from walkerd.io.bus import open_bus
from walkerd.io.files import null_nonfinite
from walkerd.tuning.logs import LogError, LogWriter
from walkerd.tuning.monitor import BusMonitor, daemon_status, render, watch

PROG = "walker-monitor"

JSON_HELP = """--json snapshot: {t, frames, messages: {NAME: {id, count, rate_hz, nominal_hz, age_s,
  e2e_errors, lost, statuses, signals}}, nodes: {NODE: {alive, state, age_s}}, walkerd
  (last ControllerStatus signals), daemon_status (--walkerd-socket), e2e_errors, unknown_ids,
  error_frames, recorded (frames written with --record)}
"""


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-monitor [--interface I] [--channel C] [--duration S] [--record FILE] ...``."""
    p = subparsers.add_parser(
        PROG,
        help="a live view of the walker's bus",
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--interface",
        default="socketcan",
        help="python-can interface (default socketcan; udp_multicast is refused)",
    )
    p.add_argument("--channel", default="can0", help="python-can channel (default can0)")
    p.add_argument("--bitrate", type=int, help="bit rate, for interfaces that set it")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--interval", type=float, default=1.0, help="redraw period, s (default 1)")
    p.add_argument(
        "--record", type=Path, metavar="FILE", help="also write every frame to this CAN log"
    )
    p.add_argument(
        "--walkerd-socket",
        metavar="PATH",
        help="also show the daemon's status from its control socket",
    )
    p.add_argument("--json", action="store_true", help="print one JSON snapshot at the end")
    p.set_defaults(func=run)
    return p


def draw(snap: dict[str, Any]) -> None:
    """Redraw the terminal with the snapshot."""
    sys.stdout.write("\x1b[H\x1b[2J" + render(snap) + "\n")
    sys.stdout.flush()


def run(args: argparse.Namespace) -> int:
    """Watch the bus (and record it), then print the last snapshot."""
    proto = load()
    bus = open_bus(args.interface, args.channel, bitrate=args.bitrate)
    try:
        writer = LogWriter(args.record, channel=args.channel) if args.record else None
    except LogError:
        bus.shutdown()
        raise
    mon = BusMonitor(proto)
    live = sys.stdout.isatty() and not args.json
    try:
        daemon = watch(
            bus,
            mon,
            writer,
            duration=args.duration,
            interval=args.interval,
            socket=args.walkerd_socket,
            draw=draw if live else None,
            warn=lambda message: fail(PROG, message),
        )
    finally:
        bus.shutdown()
        if writer is not None:
            writer.close()
    if args.walkerd_socket:
        daemon = daemon_status(args.walkerd_socket)
    snap = mon.snapshot(time.time())
    snap["daemon_status"] = daemon
    snap["recorded"] = writer.count if writer is not None else None
    if args.json:
        print(json.dumps(null_nonfinite(snap), default=str, allow_nan=False))
    else:
        print(render(snap))
        if writer is not None:
            print(f"recorded {writer.count} frames to {args.record}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-monitor`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
