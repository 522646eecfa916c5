"""``walkerd goal X Y THETA`` / ``pose-fix`` / ``status`` / ``reset`` / ``clear`` /
``config``: talk to a running daemon over its local control socket."""

from __future__ import annotations

import argparse
import json

from walkerd.cli import EXIT_OK, CommandError, Subparsers
from walkerd.config import DaemonConfig
from walkerd.io.control_socket import request
from walkerd.io.files import null_nonfinite

DEFAULT_SOCKET = DaemonConfig().control_socket

VERBS = (
    ("goal", "set the goal pose X Y THETA (m, m, rad)"),
    (
        "pose-fix",
        "give an external localiser's pose X Y THETA (m, m, rad) with its 1-sigma uncertainty "
        "SIGMA_XY SIGMA_THETA (m, rad); fused if consistent, else rejected (logged)",
    ),
    ("status", "print the running daemon's status (JSON)"),
    ("reset", "clear a latched fault (when the inputs are healthy)"),
    ("clear", "drop the goal (brakes on Kc)"),
    ("config", "print the running daemon's effective config (JSON)"),
)
"""The control-socket requests, one subcommand each, and their help."""


def add_subparser(subparsers: Subparsers) -> None:
    """One subcommand per request of :data:`VERBS`."""
    for verb, helptext in VERBS:
        p = subparsers.add_parser(verb, help=helptext, description=helptext)
        if verb in ("goal", "pose-fix"):
            for a in ("x", "y", "theta"):
                p.add_argument(a, type=float)
        if verb == "pose-fix":
            p.add_argument("sigma_xy", type=float)
            p.add_argument("sigma_theta", type=float)
        p.add_argument(
            "--socket",
            default=DEFAULT_SOCKET,
            help=f"control socket path (default {DEFAULT_SOCKET})",
        )
        p.set_defaults(func=run, verb=verb)


def run(args: argparse.Namespace) -> int:
    """Send the request, print the reply (JSON); a refused request is an error."""
    line = args.verb
    if args.verb in ("goal", "pose-fix"):
        line += f" {args.x!r} {args.y!r} {args.theta!r}"
    if args.verb == "pose-fix":
        line += f" {args.sigma_xy!r} {args.sigma_theta!r}"
    reply = request(args.socket, line)
    print(json.dumps(null_nonfinite(reply), allow_nan=False))  # a daemon may send NaN
    if not reply.get("ok"):
        raise CommandError(reply.get("error"))
    return EXIT_OK
