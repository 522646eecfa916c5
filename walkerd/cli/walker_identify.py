"""``walker-identify LOG``: estimate m, I and the force-sensor offset from a logged walk.

Least squares on the logged pushes and coasts, with the gains the PC commanded
(``BrakeCommand``), the wheel angles (``EncoderData``) and the handle force (``HandleForce``);
no speed is differentiated (walkerd/tuning/identify.py, docs/tuning.md: model, data
selection, confidence intervals and their assumptions). ``r`` and ``b`` are taken from the
config; with ``--straight LOG2 --length L`` the wheel radius is estimated from a straight
push of measured length. Writes the estimates as a config fragment (``--fragment``, default
``OUT/identified.yaml`` with ``--out``) that ``walkerd check-config`` accepts.

Exit codes: 0 estimates made; 2 nothing could be estimated (unreadable log, too little
usable data, a model that does not fit), with one line on stderr and no fragment written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from firmware_protocol import load
from walkerd.cli import EXIT_OK, CommandError, Subparsers, run_script, writing
from walkerd.config import load_config
from walkerd.io.files import null_nonfinite
from walkerd.tuning.identify import format_result, identify_log, write_outputs

PROG = "walker-identify"

JSON_HELP = """output (printed; --json: one JSON object on stdout):
  m, I, force_offset_N   {value, se, ci95: [lo, hi]}: mass (kg), yaw inertia (kg m^2), what
                         the force sensor reads at zero force (N); 95 % intervals
  r                      {value, se, ci95} with --straight, else null
  spans, span_s          spans used and their length (s)
  steps_used, steps_total, steps_excluded   encoder steps and why some were not used
  translation, yaw       residual_rms, residual_lag1_autocorr, variance_inflation
  gaps                   silences beyond the DBC timeout (their steps are excluded)
  config                 the robot section as model: r, b from the config
"""


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-identify LOG [--straight LOG2 --length L] [--out DIR] [--fragment FILE]``."""
    p = subparsers.add_parser(
        PROG,
        help="estimate m, I and the force offset from a logged walk",
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log",
        type=Path,
        help="CAN log (.log, .asc, .blf) or tick recording of "
        "a walk: pushes and coasts with walkerd commanding the brakes",
    )
    p.add_argument(
        "--config", type=Path, help="config whose r, b are used (default: built-in values)"
    )
    p.add_argument(
        "--span-s",
        type=float,
        default=1.0,
        help="length of one least-squares span, s (default 1.0; shorter gives "
        "more spans but a larger bias from count quantisation)",
    )
    p.add_argument(
        "--latency-s",
        type=float,
        default=0.001,
        help="delay from a BrakeCommand's timestamp to the brake applying it, s (default 0.001)",
    )
    p.add_argument(
        "--straight",
        type=Path,
        metavar="LOG2",
        help="log of a straight push of measured length (--length): estimates r",
    )
    p.add_argument("--length", type=float, help="measured length of the straight push, m")
    p.add_argument(
        "--length-sd",
        type=float,
        default=0.01,
        help="standard uncertainty of --length, m (default 0.01)",
    )
    p.add_argument(
        "--out", type=Path, help="directory for identified.yaml, identify.json and identify.png"
    )
    p.add_argument(
        "--fragment", type=Path, help="config fragment to write (default OUT/identified.yaml)"
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plot")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Identify, write the outputs (``--out``, ``--fragment``), print the estimates."""
    proto = load()
    if (args.straight is None) != (args.length is None):
        raise CommandError("--straight and --length go together")
    if args.span_s <= 0 or (args.length is not None and args.length <= 0):
        raise CommandError("--span-s and --length must be positive")
    cfg = load_config(args.config)
    result, fits = identify_log(
        args.log,
        cfg,
        proto,
        span_s=args.span_s,
        latency=args.latency_s,
        straight=args.straight,
        length=args.length,
        length_sd=args.length_sd,
    )
    frag_path = args.fragment or (args.out / "identified.yaml" if args.out else None)
    with writing():
        write_outputs(result, fits, str(args.log), args.out, frag_path, not args.no_plots)
    if args.json:
        print(json.dumps(null_nonfinite(result), allow_nan=False))
    else:
        print(format_result(result, str(args.log)))
        if frag_path is not None:
            print(f"wrote {frag_path}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-identify`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
