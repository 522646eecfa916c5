"""``walkerd goal X Y THETA`` / ``status`` / ``reset`` / ``clear`` / ``config``: talk to a
running daemon over its local control socket."""

from __future__ import annotations

import argparse
import json
import sys

from walkerd.config import DaemonConfig
from walkerd.io.control_socket import ControlError, request

DEFAULT_SOCKET = DaemonConfig().control_socket


def add_subparser(sub: argparse._SubParsersAction) -> None:
    for verb, helptext in (
        ("goal", "set the goal pose X Y THETA (m, m, rad)"),
        ("status", "print the running daemon's status (JSON)"),
        ("reset", "clear a latched fault (when the inputs are healthy)"),
        ("clear", "drop the goal (brakes on Kc)"),
        ("config", "print the running daemon's effective config (JSON)"),
    ):
        p = sub.add_parser(verb, help=helptext, description=helptext)
        if verb == "goal":
            for a in ("x", "y", "theta"):
                p.add_argument(a, type=float)
        p.add_argument(
            "--socket",
            default=DEFAULT_SOCKET,
            help=f"control socket path (default {DEFAULT_SOCKET})",
        )
        p.set_defaults(func=main, verb=verb)


def main(args: argparse.Namespace) -> int:
    line = args.verb if args.verb != "goal" else f"goal {args.x!r} {args.y!r} {args.theta!r}"
    try:
        reply = request(args.socket, line)
    except ControlError as exc:
        print(f"walkerd: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(reply))
    if not reply.get("ok"):
        print(f"walkerd: {reply.get('error')}", file=sys.stderr)
        return 2
    return 0
