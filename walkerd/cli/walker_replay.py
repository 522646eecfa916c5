"""``walker-replay LOG``: run the controller offline on a log's inputs and compare with the
commands that were sent.

LOG is a walkerd tick recording (``walkerd run --record``, ``walkerd demo --record``): replayed
bit for bit, or a CAN log in any format python-can reads (candump ``.log``, ``.asc``, ``.blf``,
``.csv``, ``.trc``, ``.db``, ``.mf4`` with asammdf; gzipped ``.log.gz``, ...; ``-``: a
candump ``-L`` log on stdin, ``candump -L can0 | walker-replay - ...``): ticks reconstructed
from the frames between consecutive ``BrakeCommand`` frames (docs/tuning.md,
walkerd/tuning/log_replay.py for the limits). Frames logged out of order by up to
``--reorder-window-s`` (a logger timestamping two processes' frames on receive) are sorted
and counted. Reports the first divergence, gain-error statistics and the gaps per message
(each with ``--verbose``), times from the log's first frame; with ``--out`` writes
``comparison.csv``, ``summary.json``, ``path.png`` and ``timeline.png`` (brake torques
``tau = -K omega``: negative while a wheel rolls forward, as walker-sim plots them).

Exit codes: 0 every tick agrees and the log has no gaps; 1 a divergence, or gaps (the
comparison does not cover the whole run); 2 nothing could be replayed (unreadable log, no
BrakeCommand, no goal, bad config or arguments), with one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from firmware_protocol import load
from walkerd.cli import (
    EXIT_NOT_CLEAN,
    EXIT_OK,
    CommandError,
    Subparsers,
    add_log_options,
    plots_wanted,
    run_script,
    writing,
)
from walkerd.io.files import null_nonfinite
from walkerd.tuning.log_replay import format_result, prepare, replay_log, result, write_outputs
from walkerd.tuning.logs import read_log

PROG = "walker-replay"

JSON_HELP = """output (printed; --json: one JSON object on stdout):
  log                 path, kind (can | recording), frames, from_s/to_s (from the first frame),
                      origin_s (the first frame's time in the log: epoch s for a candump log),
                      reordered {frames, max_step_back_s, window_s}, unknown ids, error frames
  ticks, compared     ticks replayed; ticks with a valid sent BrakeCommand
  agree, mode_agree   ticks whose replayed command equals the sent one; whose brake mode does
  comparison          bit-identical (recording) or quantised as sent (CAN log)
  gain_error_*        replayed minus sent gain, N m s/rad: mean, rms, max_abs, p99_abs
  first_divergence    null, or {index, t, sent: {mode, K, status_mode}, replayed: {...}}
  shutdown_tick       the last command looked like the daemon's shutdown DAMP (not counted)
  gaps                per message: [{message, count, total_s, longest_s, longest_from_s,
                      first_from_s}] of its silences beyond the DBC timeout
  gap_details         every gap: [{message, from_s, to_s, length_s}]
  complete            no gaps: the comparison covers the whole log
  identical           complete, and every compared tick agrees
"""


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-replay LOG [--config FILE] [--scenario FILE | --start X Y T --goal X Y T]``."""
    p = subparsers.add_parser(
        PROG,
        help="replay a log through the controller, compare with what was sent",
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log",
        help="tick recording (JSON lines), CAN log (.log candump, .asc, .blf, .csv, .trc, "
        ".db, .mf4; also gzipped), or - for a candump -L log on stdin",
    )
    p.add_argument(
        "--config",
        type=Path,
        help="config of the run (CAN logs; default: the "
        "built-in Section V values; a recording carries its own)",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        help="CAN logs: walker-sim scenario whose start "
        "and route the daemon had (as walkerd demo sets them)",
    )
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA"),
        help="CAN logs: start pose of the odometry (default: daemon.start_pose)",
    )
    p.add_argument(
        "--goal",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA"),
        help="CAN logs: goal the daemon had at start (else a GoalCommand in the "
        "log, or daemon.goal)",
    )
    p.add_argument(
        "--out",
        type=Path,
        help="directory for comparison.csv, summary.json, path.png, timeline.png",
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_log_options(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Replay the log, write the outputs (``--out``), print the result; 1 unless identical."""
    proto = load()
    if not args.reorder_window_s >= 0:
        raise CommandError("--reorder-window-s must be >= 0")
    log = read_log(args.log, proto, reorder_window_s=args.reorder_window_s, stdin=sys.stdin)
    cfg, route, it = prepare(
        log, proto, config=args.config, scenario=args.scenario, start=args.start, goal=args.goal
    )
    rows = replay_log(log, proto, it, progress=False if args.quiet or args.json else None)
    res = result(log, proto, rows, cfg)
    if args.out is not None:
        with writing(args.out):
            plots = plots_wanted(PROG, args.no_plots)
            write_outputs(args.out, log, proto, cfg, route, rows, res, plots)
    if args.json:
        print(json.dumps(null_nonfinite(res), allow_nan=False))
    else:
        print(format_result(res, verbose=args.verbose))
    return EXIT_OK if res["identical"] else EXIT_NOT_CLEAN


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-replay`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
