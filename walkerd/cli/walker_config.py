"""``walker-config``: dump, validate, diff and write walkerd configs; print a running daemon's
effective config.

Subcommands:

  dump [FILE]                 the effective config (FILE's values over the defaults), every key
  validate FILE...            check each file; one line per file
  diff A [B]                  keys whose values differ (B default: the built-in defaults);
                              A or B may be ``running`` (the daemon's, over --socket)
  write OUT [--from FILE] [--set KEY=VALUE ...]   a complete, validated config file
  running                     the running daemon's effective config (control socket)

Exit codes: 0 done (diff: the configs are equal or the differences were printed, see
--exit-code); 1 diff --exit-code found differences, or validate found an invalid file; 2 bad
input (unreadable or invalid file for dump/diff/write, unreachable daemon), one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from walkerd import config as wconfig
from walkerd.cli import EXIT_NOT_CLEAN, EXIT_OK, Subparsers, run_script, writing
from walkerd.config import ConfigError, DaemonConfig, WalkerConfig, load_config
from walkerd.io.atomic import write_text
from walkerd.io.control_socket import ControlError, request

PROG = "walker-config"
DEFAULT_SOCKET = DaemonConfig().control_socket


def running(socket: str) -> WalkerConfig:
    """The running daemon's effective config, over its control socket."""
    reply = request(socket, "config")
    if not reply.get("ok") or "config" not in reply:
        raise ControlError(f"walkerd at {socket} gave no config: {reply.get('error')}")
    return wconfig.from_dict(reply["config"], f"running daemon at {socket}")


def _load(spec: str, socket: str) -> WalkerConfig:
    return running(socket) if spec == "running" else load_config(spec)


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-config dump | validate | diff | write | running``."""
    ap = subparsers.add_parser(
        PROG,
        help="dump, validate, diff and write configs",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sock = argparse.ArgumentParser(add_help=False)
    sock.add_argument(
        "--socket",
        default=DEFAULT_SOCKET,
        help=f"walkerd's control socket (default {DEFAULT_SOCKET})",
    )
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    p = sub.add_parser("dump", help="print the effective config")
    p.add_argument("file", nargs="?", help="config file (default: the built-in defaults)")
    p.add_argument("--json", action="store_true", help="JSON instead of YAML")
    p.set_defaults(func=dump)
    p = sub.add_parser("validate", help="validate config files")
    p.add_argument("files", nargs="+")
    p.add_argument("--json", action="store_true", help="one JSON object: {file: error|null}")
    p.set_defaults(func=validate)
    p = sub.add_parser("diff", help="keys that differ between two configs", parents=[sock])
    p.add_argument("a", help="config file, or 'running'")
    p.add_argument("b", nargs="?", help="config file, or 'running' (default: built-in)")
    p.add_argument("--json", action="store_true", help="[[key, a, b], ...]")
    p.add_argument("--exit-code", action="store_true", help="exit 1 when they differ")
    p.set_defaults(func=diff)
    p = sub.add_parser("write", help="write a complete, validated config file")
    p.add_argument("out", type=Path)
    p.add_argument("--from", dest="src", help="start from this file (default: built-in)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="dotted key and YAML value, e.g. controller.v_bar=0.25; repeatable",
    )
    p.set_defaults(func=write)
    p = sub.add_parser("running", help="the running daemon's effective config", parents=[sock])
    p.add_argument("--json", action="store_true", help="JSON instead of YAML")
    p.set_defaults(func=show_running)
    return ap


def _print_cfg(cfg: WalkerConfig, as_json: bool, header: str) -> None:
    if as_json:
        print(json.dumps(wconfig.as_dict(cfg), allow_nan=False))
    else:
        sys.stdout.write(wconfig.to_yaml(cfg, header))


def dump(args: argparse.Namespace) -> int:
    """``dump [FILE]``: the effective config."""
    _print_cfg(
        load_config(args.file), args.json, f"effective config of {args.file or '<defaults>'}"
    )
    return EXIT_OK


def show_running(args: argparse.Namespace) -> int:
    """``running``: the running daemon's effective config."""
    _print_cfg(running(args.socket), args.json, f"running daemon at {args.socket}")
    return EXIT_OK


def validate(args: argparse.Namespace) -> int:
    """``validate FILE...``: one line (or JSON entry) per file; 1 when one is invalid."""
    results: dict[str, Any] = {}
    for f in args.files:
        try:
            load_config(f)
            results[f] = None
        except ConfigError as exc:
            results[f] = str(exc)
    if args.json:
        print(json.dumps(results, allow_nan=False))
    else:
        for f, err in results.items():
            print(f"{f}: ok" if err is None else f"{err}")
    return EXIT_NOT_CLEAN if any(results.values()) else EXIT_OK


def diff(args: argparse.Namespace) -> int:
    """``diff A [B]``: the keys that differ; 1 with ``--exit-code`` when some do."""
    a = _load(args.a, args.socket)
    b = _load(args.b, args.socket) if args.b else load_config(None)
    d = wconfig.diff(a, b)
    if args.json:
        print(json.dumps([list(x) for x in d], allow_nan=False))
    else:
        for k, va, vb in d:
            print(f"{k}: {va!r} -> {vb!r}")
        if not d:
            print("no differences")
    return EXIT_NOT_CLEAN if d and args.exit_code else EXIT_OK


def write(args: argparse.Namespace) -> int:
    """``write OUT [--from FILE] [--set KEY=VALUE ...]``: a complete, validated config file."""
    cfg = load_config(args.src)
    changes = {}
    for s in args.set:
        key, sep, value = s.partition("=")
        if not sep:
            raise ConfigError("--set", s, "expected KEY=VALUE")
        changes[key.strip()] = wconfig.parse_value(value)
    cfg = wconfig.override(cfg, changes, "--set")
    with writing(args.out, "cannot write"):
        write_text(
            args.out,
            wconfig.to_yaml(cfg, f"written by walker-config from {args.src or '<defaults>'}"),
        )
    print(f"wrote {args.out}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-config`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
