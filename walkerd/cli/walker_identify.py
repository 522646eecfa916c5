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
from pathlib import Path
from typing import Any

from firmware_protocol import load
from walkerd.config import ConfigError, load_config
from walkerd.io.atomic import write_text
from walkerd.tuning.identify import (
    IdentificationError,
    extract_steps,
    identify,
    wheel_radius,
)
from walkerd.tuning.logs import LogError, find_gaps, read_log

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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "log",
        type=Path,
        help="CAN log (.log, .asc, .blf) or tick recording of "
        "a walk: pushes and coasts with walkerd commanding the brakes",
    )
    ap.add_argument(
        "--config", type=Path, help="config whose r, b are used (default: built-in values)"
    )
    ap.add_argument(
        "--span-s",
        type=float,
        default=1.0,
        help="length of one least-squares span, s (default 1.0; shorter gives "
        "more spans but a larger bias from count quantisation)",
    )
    ap.add_argument(
        "--latency-s",
        type=float,
        default=0.001,
        help="delay from a BrakeCommand's timestamp to the brake applying it, s (default 0.001)",
    )
    ap.add_argument(
        "--straight",
        type=Path,
        metavar="LOG2",
        help="log of a straight push of measured length (--length): estimates r",
    )
    ap.add_argument("--length", type=float, help="measured length of the straight push, m")
    ap.add_argument(
        "--length-sd",
        type=float,
        default=0.01,
        help="standard uncertainty of --length, m (default 0.01)",
    )
    ap.add_argument(
        "--out", type=Path, help="directory for identified.yaml, identify.json and identify.png"
    )
    ap.add_argument(
        "--fragment", type=Path, help="config fragment to write (default OUT/identified.yaml)"
    )
    ap.add_argument("--no-plots", action="store_true", help="write no PNG plot")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON object")
    return ap


def fragment(result: dict[str, Any], source: str) -> str:
    """The estimates as a walkerd config fragment (robot section), intervals as comments."""

    def line(key: str, unit: str) -> str:
        e = result[key]
        lo, hi = e["ci95"]
        return f"  {key}: {e['value']:.6g}    # {unit}, 95 % CI [{lo:.6g}, {hi:.6g}]\n"

    text = (
        f"# walker-identify {source}: least-squares estimates from {result['spans']} "
        f"spans of {result['span_s']:g} s\n# (docs/tuning.md); merge into walkerd.yaml.\n"
        "robot:\n" + line("m", "kg") + line("I", "kg m^2")
    )
    if result.get("r"):
        text += line("r", "m")
    off = result["force_offset_N"]
    lo, hi = off["ci95"]
    text += (
        f"# force-sensor offset: {off['value']:.4g} N (95 % CI [{lo:.4g}, {hi:.4g}]): the "
        "sensor reads this at zero force.\n# walkerd has no key for it: tare the force "
        "node (or subtract it there).\n"
    )
    return text


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    proto = load()
    if (args.straight is None) != (args.length is None):
        print(f"{PROG}: --straight and --length go together", file=sys.stderr)
        return 2
    if args.span_s <= 0 or (args.length is not None and args.length <= 0):
        print(f"{PROG}: --span-s and --length must be positive", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
        log = read_log(args.log, proto)
        steps = extract_steps(log, cfg, proto, latency=args.latency_s)
        W = max(1, round(args.span_s / 2 / steps.period))
        res = identify(steps, cfg, W)
        r_est = None
        if args.straight is not None:
            sl = read_log(args.straight, proto)
            st2 = extract_steps(sl, cfg, proto, latency=args.latency_s)
            cpr = int(proto.message("EncoderData").signal("counts_r").attributes["CountsPerRev"])
            r_est = wheel_radius(st2, args.length, args.length_sd, cpr)
    except (LogError, ConfigError, IdentificationError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    fits = {k: res.pop(k) for k in ("translation", "yaw")}
    out: dict[str, Any] = {
        "log": log.describe(),
        **{k: res[k].as_dict() for k in ("m", "I", "force_offset_N")},
        "r": r_est.as_dict() if r_est else None,
        **{k: res[k] for k in ("spans", "span_s", "steps_used", "steps_total", "steps_excluded")},
        **{
            k: {q: v[q] for q in ("residual_rms", "residual_lag1_autocorr", "variance_inflation")}
            for k, v in fits.items()
        },
        "gaps": [g.as_dict() for g in find_gaps(log, proto)],
        "config": {"r": cfg.robot.r, "b": cfg.robot.b},
    }
    frag_path = args.fragment or (args.out / "identified.yaml" if args.out else None)
    try:
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            write_text(args.out / "identify.json", json.dumps(out, indent=2) + "\n")
            if not args.no_plots:
                from walkerd.tuning.plots import identify_plot

                identify_plot(fits, args.out)
        if frag_path is not None:
            write_text(frag_path, fragment(out, str(args.log)))
    except OSError as exc:
        print(f"{PROG}: cannot write output: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.log}: {out['spans']} spans of {out['span_s']:g} s "
            f"({out['steps_used']} of {out['steps_total']} encoder steps)"
        )
        for k, unit in (("m", "kg"), ("I", "kg m^2"), ("force_offset_N", "N"), ("r", "m")):
            e = out[k]
            if e:
                print(
                    f"  {k:<15} {e['value']:10.5g} {unit:<7} 95 % CI "
                    f"[{e['ci95'][0]:.5g}, {e['ci95'][1]:.5g}]"
                )
        for g in out["gaps"]:
            print(
                f"  gap: {g['message']} silent {g['length_s']:.3f} s from t = "
                f"{g['from_s']:.3f} s (excluded)"
            )
        if frag_path is not None:
            print(f"wrote {frag_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
