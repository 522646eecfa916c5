"""``walker-replay LOG``: run the controller offline on a log's inputs and compare with the
commands that were sent.

LOG is a walkerd tick recording (``walkerd run --record``, ``walkerd demo --record``): replayed
bit for bit, or a CAN log (candump ``.log``, ``.asc``, ``.blf``): ticks reconstructed from the
frames between consecutive ``BrakeCommand`` frames (docs/tuning.md, walkerd/tuning/log_replay.py
for the limits). Reports the first divergence and gain-error statistics; with ``--out`` writes
``comparison.csv``, ``summary.json``, ``path.png`` and ``timeline.png``.

Exit codes: 0 every tick agrees and the log has no gaps; 1 a divergence, or gaps (the
comparison does not cover the whole run); 2 nothing could be replayed (unreadable log, no
BrakeCommand, no goal, bad config or arguments), with one line on stderr.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from firmware_protocol import Receiver, load
from walkerd.config import ConfigError, WalkerConfig, load_config
from walkerd.control.odometry import Odometry
from walkerd.daemon.env import walker_params
from walkerd.io.atomic import write_text
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import make_route
from walkerd.tuning import log_replay as rc
from walkerd.tuning.logs import BusLog, LogError, find_gaps, read_log
from walkerd.tuning.progress import Progress

PROG = "walker-replay"

JSON_HELP = """output (printed; --json: one JSON object on stdout):
  log                 path, kind (can | recording), frames, time span, unknown ids, error frames
  ticks, compared     ticks replayed; ticks with a valid sent BrakeCommand
  agree, mode_agree   ticks whose replayed command equals the sent one; whose brake mode does
  comparison          bit-identical (recording) or quantised as sent (CAN log)
  gain_error_*        replayed minus sent gain, N m s/rad: mean, rms, max_abs, p99_abs
  first_divergence    null, or {index, t, sent: {mode, K, status_mode}, replayed: {...}}
  shutdown_tick       the last command looked like the daemon's shutdown DAMP (not counted)
  gaps                [{message, from_s, to_s, length_s}]: silences beyond the DBC timeout
  complete            no gaps: the comparison covers the whole log
  identical           complete, and every compared tick agrees
"""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__,
        epilog=JSON_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "log", type=Path, help="tick recording (JSON lines) or CAN log (.log candump, .asc, .blf)"
    )
    ap.add_argument(
        "--config",
        type=Path,
        help="config of the run (CAN logs; default: the "
        "built-in Section V values; a recording carries its own)",
    )
    ap.add_argument(
        "--scenario",
        type=Path,
        help="CAN logs: walker-sim scenario whose start "
        "and route the daemon had (as walkerd demo sets them)",
    )
    ap.add_argument(
        "--start",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA"),
        help="CAN logs: start pose of the odometry (default: daemon.start_pose)",
    )
    ap.add_argument(
        "--goal",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA"),
        help="CAN logs: goal the daemon had at start (else a GoalCommand in the "
        "log, or daemon.goal)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        help="directory for comparison.csv, summary.json, path.png, timeline.png",
    )
    ap.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _fail(msg: str) -> int:
    print(f"{PROG}: {msg}", file=sys.stderr)
    return 2


def _setup(args: argparse.Namespace, log: BusLog, proto: Any) -> tuple[WalkerConfig, tuple, Any]:
    """Config, route and the comparison rows iterator."""
    import dataclasses

    if log.kind == "recording":
        if args.config or args.scenario or args.goal or args.start:
            raise ConfigError(
                str(log.path),
                "",
                "a tick recording carries its config, start "
                "and route: --config, --scenario, --start, --goal do not apply",
            )
        cfg = rc.config_of_recording(log)
        route = tuple(tuple(w) for w in (log.header or {}).get("route") or ())
        return cfg, route, rc.replay_rec(log)
    cfg = load_config(args.config)
    route: tuple = ()
    goal = tuple(args.goal) if args.goal else None
    start = tuple(args.start) if args.start else cfg.daemon.start_pose
    if args.scenario:
        if args.goal or args.start:
            raise ConfigError(str(args.scenario), "", "give --scenario or --start/--goal")
        sc = load_scenario(args.scenario)
        start, (route, _) = sc.start, make_route(sc, cfg)
    cfg = dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, start_pose=start))
    ticks = rc.reconstruct_ticks(log, proto)
    goal_frames = any(f.frame_id == proto.message("GoalCommand").frame_id for f in log.frames)
    if not route and goal is None and cfg.daemon.goal is None and not goal_frames:
        raise LogError(
            f"{log.path}: no goal: the log has no GoalCommand; give --scenario or "
            "--goal X Y THETA (and --start) as the daemon had them"
        )
    state = rc.initial_state(cfg, route or None, goal)
    return cfg, route, rc.replay_can(ticks, cfg, proto, state)


def path_and_torques(
    log: BusLog, cfg: WalkerConfig, proto: Any, start: tuple
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Odometry of the logged encoder frames, and the logged BrakeStatus torques."""
    rx = Receiver(proto, node="PC")
    enc, bs = proto.message("EncoderData"), proto.message("BrakeStatus")
    sig = enc.signal("counts_r")
    k = 2 * math.pi / int(sig.attributes["CountsPerRev"])
    p = walker_params(cfg.robot)
    odo, last, xy = None, None, []
    tt, tr, tl = [], [], []
    for f in log.frames:
        if f.frame_id == enc.frame_id:
            fr = rx.decode(f.frame_id, f.data, timestamp=f.t)
            if not fr.fresh:
                continue
            c = (int(fr.signals["counts_r"]), int(fr.signals["counts_l"]))
            if odo is None:
                odo, acc = Odometry.start(start, 0.0, 0.0), [0.0, 0.0]
            else:
                acc = [
                    acc[0] + sig.delta(c[0], last[0]) * k,  # type: ignore[index]
                    acc[1] + sig.delta(c[1], last[1]) * k,
                ]  # type: ignore[index]
                odo = odo.update(acc[0], acc[1], enc.cycle_time, p)  # type: ignore[arg-type]
            last = c
            xy.append((odo.x, odo.y))
        elif f.frame_id == bs.frame_id:
            fr = rx.decode(f.frame_id, f.data, timestamp=f.t)
            if fr.fresh:
                tt.append(f.t)
                tr.append(float(fr.signals["torque_r"]))
                tl.append(float(fr.signals["torque_l"]))
    return np.array(xy), {"t": np.array(tt), "torque_r": np.array(tr), "torque_l": np.array(tl)}


def comparison_csv(rows: list[rc.Compared]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(
        [
            "t",
            "sent_mode",
            "sent_K_r",
            "sent_K_l",
            "status_mode",
            "replayed_mode",
            "replayed_brake_mode",
            "replayed_reason",
            "replayed_K_r",
            "replayed_K_l",
            "agree",
        ]
    )
    for c in rows:
        o = c.replayed
        sk = c.sent_K or (math.nan, math.nan)
        w.writerow(
            [
                repr(c.t),
                c.sent_mode or "",
                repr(sk[0]),
                repr(sk[1]),
                c.status_mode or "",
                o.mode.value,
                o.brake_mode,
                o.reason,
                repr(o.K_r),
                repr(o.K_l),
                int(c.agree),
            ]
        )
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    proto = load()
    try:
        log = read_log(args.log, proto)
        cfg, route, it = _setup(args, log, proto)
        n_total = (
            len(log.ticks)
            if log.ticks is not None
            else sum(1 for f in log.frames if f.frame_id == proto.message("BrakeCommand").frame_id)
        )
        rows: list[rc.Compared] = []
        with Progress(
            n_total, "ticks replayed", enabled=False if args.quiet or args.json else None
        ) as bar:
            for c in it:
                rows.append(c)
                if len(rows) % 200 == 0:
                    bar.advance(200)
            bar.advance(len(rows) % 200)
    except (LogError, ConfigError) as exc:
        return _fail(str(exc))
    exact = log.kind == "recording"
    shutdown = False
    if not exact and rows and not rows[-1].agree and rc.is_shutdown(rows[-1], cfg):
        shutdown = True
        rows[-1] = rc.Compared(**{**rows[-1].__dict__, "agree": True})
    stats = rc.statistics(rows, exact)
    first = next((i for i, c in enumerate(rows) if not c.agree), None)
    gaps = find_gaps(log, proto)
    result: dict[str, Any] = {
        "log": log.describe(),
        **stats,
        "first_divergence": None if first is None else rc.divergence(rows[first], first),
        "shutdown_tick": shutdown,
        "gaps": [g.as_dict() for g in gaps],
        "complete": not gaps,
        "identical": first is None and not gaps,
    }
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
            write_text(args.out / "comparison.csv", comparison_csv(rows))
            if not args.no_plots:
                start = cfg.daemon.start_pose
                if log.kind == "recording" or not args.scenario:
                    start = tuple(cfg.daemon.start_pose)
                xy, torques = path_and_torques(log, cfg, proto, start)
                from walkerd.tuning.plots import replay_plots

                replay_plots(rows, xy, route, torques, args.out, Path(log.path).name)
            write_text(args.out / "summary.json", json.dumps(result, indent=2) + "\n")
        except OSError as exc:
            return _fail(f"{args.out}: cannot write output: {exc.strerror or exc}")
    if args.json:
        print(json.dumps(result))
    else:
        print(format_result(result))
    return 0 if result["identical"] else 1


def format_result(r: dict[str, Any]) -> str:
    lg = r["log"]
    lines = [
        f"{lg['path']}: {lg['kind']} log, {lg['frames']} frames, {lg['to_s'] - lg['from_s']:.2f} s"
    ]
    if lg["unknown_ids"]:
        lines.append(f"  unknown ids (ignored): {lg['unknown_ids']}")
    lines.append(
        f"  ticks {r['ticks']}, compared {r.get('compared', 0)}, agree "
        f"{r.get('agree', 0)} ({r.get('comparison', '')})"
    )
    if r.get("compared"):
        lines.append(
            f"  gain error: mean {r['gain_error_mean']:.3g}, rms "
            f"{r['gain_error_rms']:.3g}, max |e| {r['gain_error_max_abs']:.3g} "
            "N m s/rad"
        )
    d = r["first_divergence"]
    lines.append(
        "  first divergence: none"
        if d is None
        else f"  first divergence: tick {d['index']} at t = {d['t']:.3f} s: sent "
        f"{d['sent']}, replayed {d['replayed']}"
    )
    for g in r["gaps"]:
        lines.append(
            f"  GAP: {g['message']} silent {g['length_s']:.3f} s from t = {g['from_s']:.3f} s"
        )
    if r["gaps"]:
        lines.append("  INCOMPLETE: the log has gaps; the comparison does not cover the run")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
