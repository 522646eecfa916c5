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
from pathlib import Path
from typing import Any

import can

from firmware_protocol import load
from walkerd.io.bus import BusError, open_bus
from walkerd.io.control_socket import ControlError, request
from walkerd.tuning.logs import LogError, LogWriter
from walkerd.tuning.monitor import BusMonitor, render

PROG = "walker-monitor"

JSON_HELP = """--json snapshot: {t, frames, messages: {NAME: {id, count, rate_hz, nominal_hz, age_s,
  e2e_errors, lost, statuses, signals}}, nodes: {NODE: {alive, state, age_s}}, walkerd
  (last ControllerStatus signals), daemon_status (--walkerd-socket), e2e_errors, unknown_ids,
  error_frames, recorded (frames written with --record)}
"""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--interface",
        default="socketcan",
        help="python-can interface (default socketcan; udp_multicast is refused)",
    )
    ap.add_argument("--channel", default="can0", help="python-can channel (default can0)")
    ap.add_argument("--bitrate", type=int, help="bit rate, for interfaces that set it")
    ap.add_argument("--duration", type=float, help="stop after this many seconds")
    ap.add_argument("--interval", type=float, default=1.0, help="redraw period, s (default 1)")
    ap.add_argument(
        "--record", type=Path, metavar="FILE", help="also write every frame to this CAN log"
    )
    ap.add_argument(
        "--walkerd-socket",
        metavar="PATH",
        help="also show the daemon's status from its control socket",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON snapshot at the end")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    proto = load()
    try:
        bus = open_bus(args.interface, args.channel, bitrate=args.bitrate)
    except BusError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    try:
        writer = LogWriter(args.record, channel=args.channel) if args.record else None
    except LogError as exc:
        bus.shutdown()
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    mon = BusMonitor(proto)
    live = sys.stdout.isatty() and not args.json
    t_end = time.monotonic() + args.duration if args.duration is not None else None
    next_draw = time.monotonic() + args.interval
    daemon: Any = None
    try:
        while t_end is None or time.monotonic() < t_end:
            try:
                msg = bus.recv(timeout=0.05)
            except (can.CanError, OSError) as exc:
                print(f"{PROG}: bus error: {exc}", file=sys.stderr)
                msg = None
                time.sleep(0.05)
            if msg is not None:
                mon.feed(
                    msg.timestamp,
                    msg.arbitration_id,
                    bytes(msg.data),
                    msg.is_extended_id,
                    msg.is_error_frame,
                )
                if writer is not None:
                    writer.write(
                        msg.timestamp,
                        msg.arbitration_id,
                        bytes(msg.data),
                        msg.is_extended_id,
                        msg.is_error_frame,
                    )
            if time.monotonic() >= next_draw:
                next_draw += args.interval
                daemon = _daemon(args.walkerd_socket)
                if live:
                    snap = mon.snapshot(time.time())
                    snap["daemon_status"] = daemon
                    sys.stdout.write("\x1b[H\x1b[2J" + render(snap) + "\n")
                    sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    finally:
        bus.shutdown()
        if writer is not None:
            writer.close()
    if args.walkerd_socket:
        daemon = _daemon(args.walkerd_socket)
    snap = mon.snapshot(time.time())
    snap["daemon_status"] = daemon
    snap["recorded"] = writer.count if writer is not None else None
    if args.json:
        print(json.dumps(snap, default=str))
    else:
        print(render(snap))
        if writer is not None:
            print(f"recorded {writer.count} frames to {args.record}")
    return 0


def _daemon(path: str | None) -> Any:
    if not path:
        return None
    try:
        return request(path, "status", timeout=0.2)
    except ControlError as exc:
        return {"error": str(exc)}


if __name__ == "__main__":
    sys.exit(main())
