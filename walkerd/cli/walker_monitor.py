"""``walker-monitor``: a live view of the walker's bus.

Decoded frames per message with their rates (against the DBC period), E2E errors and lost
frames, the nodes' heartbeats, walkerd's ControllerStatus and, with ``--walkerd-socket``, the
daemon's own status over its control socket. ``--record FILE`` writes every frame to a CAN log
at the same time (``.log`` candump, ``.asc``, ``.blf``; a ``.blf`` is complete only when the
monitor stops). On a terminal the view is redrawn in place every ``--interval`` seconds,
fitted to the terminal (80 x 24 or larger: no line wraps; the message rows that do not fit
are counted); otherwise (and with ``--json``) one snapshot is printed at the end. Stops after
``--duration`` seconds, or on Ctrl-C.

Exit codes: 0 done; 2 the bus (or the record file) could not be opened, one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from firmware_protocol import load
from walkerd.cli import EXIT_OK, Subparsers, fail, run_script
from walkerd.io.bus import open_bus
from walkerd.io.files import null_nonfinite
from walkerd.tuning.logs import LogError, LogWriter
from walkerd.tuning.monitor import (
    BusMonitor,
    SignalFormats,
    daemon_status,
    render,
    signal_formats,
    watch,
)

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


def screen(formats: SignalFormats) -> Callable[[dict[str, Any]], None]:
    """A ``draw`` for :func:`watch`: redraw the terminal in place with the snapshot, fitted
    to the terminal's size now (no line wraps, no line scrolls the header away)."""

    def draw(snap: dict[str, Any]) -> None:
        size = shutil.get_terminal_size()
        lines = render(snap, formats, width=size.columns, height=size.lines).split("\n")
        # Home, each line over the last (erasing its rest), then the rest of the screen; no
        # newline after the last line, so that a full screen does not scroll.
        sys.stdout.write("\x1b[H" + "\n".join(f"{line}\x1b[K" for line in lines) + "\x1b[J")
        sys.stdout.flush()

    return draw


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
    formats = signal_formats(proto)
    live = sys.stdout.isatty() and not args.json
    try:
        daemon = watch(
            bus,
            mon,
            writer,
            duration=args.duration,
            interval=args.interval,
            socket=args.walkerd_socket,
            draw=screen(formats) if live else None,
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
        if live:
            sys.stdout.write("\n")
        print(render(snap, formats, width=shutil.get_terminal_size().columns))
        if writer is not None:
            print(f"recorded {writer.count} frames to {args.record}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-monitor`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
