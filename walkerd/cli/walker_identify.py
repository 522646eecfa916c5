"""``walker-identify LOG``: estimate m, I and the force-sensor offset from a logged walk, and
calibrate the walker (wheel radii, half track, brake gains and lag).

Least squares on the logged pushes and coasts, with the gains the PC commanded
(``BrakeCommand``), the wheel angles (``EncoderData``) and the handle force (``HandleForce``);
no speed is differentiated (walkerd/tuning/identify.py, docs/tuning.md: model, data
selection, confidence intervals and their assumptions). ``r`` and ``b`` are taken from the
config; with ``--straight LOG2 --length L`` the wheel radius is estimated from a straight
push of measured length. Writes the estimates as a config fragment (``--fragment``, default
``OUT/identified.yaml`` with ``--out``) that ``walkerd check-config`` accepts.

**Calibration** (``--calibrate``, implied by ``--calibration-out`` and ``--distance-m``;
walkerd/tuning/calibration.py: estimators and assumptions): the effective wheel radii
``r_r``, ``r_l`` from a straight push of known length (``--distance-m L``: the first push of
LOG2 with ``--straight``, else of LOG, from standing still to standing still, was straight
and L metres long) or from pose fixes; the half track ``b`` from a turn measured by the gyro
(its bias learnt while the walker stands) or from pose fixes; each brake's torque per
commanded gain and the brakes' lag from the BrakeStatus torques. Each with a 95 % interval,
written as a ``calibration:`` config fragment (``--calibration-out``, default
``OUT/calibration.yaml`` with ``--out``; atomically) and in the JSON output. Calibrating,
m and I are estimated when the log allows it (a calibration log is usually too short):
otherwise they are reported as not estimated, unless ``--fragment`` asks for them.

Exit codes: 0 estimates made; 2 nothing could be estimated (unreadable log, too little
usable data, a model that does not fit), with one line on stderr and no fragment written;
calibrating, 2 also when an estimate could not be made: one line on stderr naming each and
why, the others still written and printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from firmware_protocol import load
from walkerd.cli import (
    EXIT_OK,
    CommandError,
    Subparsers,
    add_log_options,
    plots_wanted,
    run_script,
    writing,
)
from walkerd.config import load_config
from walkerd.io.files import null_nonfinite
from walkerd.tuning.calibration import calibrate_files
from walkerd.tuning.identify import format_result, identify_log, write_outputs
from walkerd.tuning.logs import STDIN

PROG = "walker-identify"

JSON_HELP = """output (printed; --json: one JSON object on stdout):
  m, I, force_offset_N   {value, se, ci95: [lo, hi]}: mass (kg), yaw inertia (kg m^2), what
                         the force sensor reads at zero force (N); 95 % intervals (null when
                         calibrating and the log does not allow them: model_refused says why)
  r                      {value, se, ci95} with --straight, else null
  spans, span_s          spans used and their length (s)
  steps_used, steps_total, steps_excluded   encoder steps and why some were not used
  translation, yaw       residual_rms, residual_lag1_autocorr, variance_inflation
  log                    path, kind, frames, from_s/to_s (from the first frame), origin_s,
                         reordered {frames, max_step_back_s, window_s} (sorted back)
  gaps                   per message: count, total_s, longest_s, longest_from_s,
                         first_from_s of its silences beyond the DBC timeout (their steps
                         are excluded); gap_details: each {message, from_s, to_s, length_s}
  config                 the robot section as model: r, b from the config
  calibration            with --calibrate: r_r, r_l, b (m), brake_gain_r, brake_gain_l
                         (x nominal), brake_lag_s (s), each {value, se, ci95, method} or
                         null; refused {key: why}; details (the fits)
"""


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-identify LOG [--straight LOG2 --length L] [--out DIR] [--fragment FILE]
    [--calibrate] [--distance-m L] [--calibration-out FILE]``."""
    p = subparsers.add_parser(
        PROG,
        help="estimate m, I and the force offset from a logged walk; calibrate the walker",
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log",
        help="CAN log (.log candump, .asc, .blf, .csv, .trc, .db, .mf4; also gzipped; - for "
        "a candump -L log on stdin) or tick recording of a walk: pushes and coasts with "
        "walkerd commanding the brakes",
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
        help="log of a straight push of measured length (--length or --distance-m): "
        "estimates r (and, calibrating, r_r and r_l)",
    )
    p.add_argument("--length", type=float, help="measured length of the straight push, m")
    p.add_argument(
        "--length-sd",
        type=float,
        default=0.01,
        help="standard uncertainty of --length or --distance-m, m (default 0.01)",
    )
    p.add_argument(
        "--calibrate",
        action="store_true",
        help="also calibrate: r_r, r_l, b, brake_gain_r, brake_gain_l, brake_lag_s",
    )
    p.add_argument(
        "--distance-m",
        type=float,
        metavar="L",
        help="calibrate; the first push of the straight log (LOG2, else LOG) was straight "
        "and L m long: r_r, r_l",
    )
    p.add_argument(
        "--calibration-out",
        type=Path,
        metavar="FILE",
        help="calibrate; write the calibration: section there (default "
        "OUT/calibration.yaml with --out)",
    )
    p.add_argument(
        "--out", type=Path, help="directory for identified.yaml, identify.json and identify.png"
    )
    p.add_argument(
        "--fragment", type=Path, help="config fragment to write (default OUT/identified.yaml)"
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plot")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_log_options(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Identify (and calibrate), write the outputs, print the estimates."""
    proto = load()
    if args.length is not None and args.distance_m is not None:
        raise CommandError("give --length or --distance-m, not both")
    if (args.straight is None) != (args.length is None) and args.distance_m is None:
        raise CommandError("--straight and --length go together")
    length = args.distance_m if args.distance_m is not None else args.length
    if args.span_s <= 0 or (length is not None and length <= 0) or args.length_sd < 0:
        raise CommandError("--span-s and --length (--distance-m) must be positive")
    if not args.reorder_window_s >= 0:
        raise CommandError("--reorder-window-s must be >= 0")
    calibrating = bool(
        args.calibrate or args.calibration_out is not None or args.distance_m is not None
    )
    if calibrating and args.log == STDIN:
        raise CommandError("calibrating reads LOG twice: give a file, not - (stdin)")
    cfg = load_config(args.config)
    result, fits = identify_log(
        args.log,
        cfg,
        proto,
        span_s=args.span_s,
        latency=args.latency_s,
        straight=args.straight,
        length=length if args.straight is not None else None,
        length_sd=args.length_sd,
        model_required=not calibrating or args.fragment is not None,
        reorder_window_s=args.reorder_window_s,
        stdin=sys.stdin,
    )
    cal = None
    if calibrating:
        cal = calibrate_files(
            args.log,
            cfg,
            proto,
            straight=args.straight,
            distance_m=length,
            distance_sd_m=args.length_sd,
            latency=args.latency_s,
        )
        result["calibration"] = cal.as_dict()
    frag_path = args.fragment or (args.out / "identified.yaml" if args.out else None)
    cal_path = args.calibration_out or (
        args.out / "calibration.yaml" if args.out and calibrating else None
    )
    with writing():
        plots = plots_wanted(PROG, args.no_plots)
        write_outputs(result, fits, str(args.log), args.out, frag_path, plots)
        if cal is not None and cal_path is not None:
            cal.write(cal_path, str(args.log))
    if args.json:
        print(json.dumps(null_nonfinite(result), allow_nan=False))
    else:
        print(format_result(result, str(args.log), verbose=args.verbose))
        if cal is not None:
            print(cal.format())
        for path in (frag_path if result.get("m") else None, cal_path):
            if path is not None:
                print(f"wrote {path}")
    if cal is not None and cal.refused:
        raise CommandError(f"calibration: {cal.refusal_line()}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-identify`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
