"""A closed-loop run's outputs: the trace as CSV, the summary as JSON, the plots, and the
printed summary (shared by ``walker-sim`` and ``walkerd demo``)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from walkerd.io.files import null_nonfinite
from walkerd.sim.simulator import TRACE_COLUMNS, SimResult

SUMMARY_HELP = """summary keys (printed, and with --json one JSON object on stdout; null in
JSON where a value does not apply or is not finite):
  controller             the controller that ran: flatness (Algorithm 1, the default) or
                         path_follower (the hybrid bang-bang peer, walker-sim only): the
                         scenario's controller.kind, else the config's
  reached                bool: the stop criterion (goal line crossed within path.goal_gate_m
                         of the goal, or within path.goal_tolerance_m) with the pose known to
                         path.arrival_sigma_m, by the controller's estimate
  final_pose             [x m, y m, theta rad], true, when the stop criterion was met (else at
                         the time limit)
  goal_error_m           distance from final_pose to the goal, m
  heading_error_rad      |final heading - goal heading|, rad
  believed_final_pose    the controller's estimate of final_pose then
  believed_goal_error_m  distance from believed_final_pose to the goal, m
  lateral_error_m        final_pose's signed offset along the goal line (+ left of the goal
                         heading), m
  path_deviation_max_m   largest distance of the true path from the route planned at the
                         start, up to the stop, m
  reroutes               routes replanned from the pose (the walker far off its route)
  arrived_uncertain      stopped at the goal line with the pose not known to
                         path.arrival_sigma_m (reached is then false)
  time_s                 time the stop criterion was met (or the time limit), s
  rest_pose, rest_time_s  where the walker came to rest after the user stopped pushing
  mean_speed_mps         mean speed while guiding (the controller's GUIDE samples), m/s
  max_abs_w_radps        largest |w| up to the stop, rad/s
  max_speed_mps          largest speed, m/s
  min_gain               smallest commanded gain, N m s/rad (never below 0)
  max_forward_torque_Nm  largest brake torque while that wheel turns forward (<= 0; -inf,
                         null in JSON, if no wheel ever turned forward)
  max_brake_power_W      largest tau * wheel speed (<= 0: the brakes only dissipate)
  min_passive_index      smallest passive index (21) while guiding (null: never guided, or a
                         controller without one: the path follower)
  waypoints              number of waypoints before the goal
  replans                plans made (0 for the path follower: it plans nothing)
  controller_ticks       controller samples
  fallback_ticks         controller samples on Kc (damping) before the goal
  max_speed_after_release_mps  largest true |v| after the user's push ended for good (after
                         the last time |F| >= controller.F_min: the stop criterion, or
                         letting go; all of the run if never pushed), m/s
  pose_sigma_m           the pose estimate's 1-sigma position uncertainty at the end, m
  pose_fixes_accepted, pose_fixes_rejected  external pose fixes fused, and refused
  disturbance_force_N, disturbance_moment_Nm  the disturbance observer's estimate at the end
                         (N, N m; null for the path follower, which has none)
  faults                 demo only: [{reason, first_s, count}], in order of first occurrence:
                         each fault reason the daemon raised, its first tick (s after the
                         start) and the ticks it was active in (ControllerStatus reasons)
"""


def write_trace(res: SimResult, path: Path) -> None:
    """Write the trace as CSV with the columns of :data:`TRACE_COLUMNS`."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRACE_COLUMNS)
        cols = [res.trace[c] for c in TRACE_COLUMNS]
        for row in zip(*cols, strict=True):
            w.writerow(
                [
                    f"{v:.9g}" if isinstance(v, float) else v
                    for v in (x.item() if hasattr(x, "item") else x for x in row)
                ]
            )


def write_outputs(res: SimResult, out: Path, title: str, plots: bool) -> None:
    """``trace.csv``, ``summary.json`` and (with ``plots``) the PNGs into ``out``; raises
    ``OSError``."""
    out.mkdir(parents=True, exist_ok=True)
    write_trace(res, out / "trace.csv")
    (out / "summary.json").write_text(
        json.dumps(null_nonfinite(res.summary), indent=2, allow_nan=False) + "\n"
    )
    if plots:
        from walkerd.sim.plots import write_plots

        write_plots(res, out, title)


def report(
    summary: dict[str, object], heading: str, out: Path | None, plots: bool, as_json: bool
) -> None:
    """Print the summary: one JSON object, or aligned lines and the files written."""
    if as_json:
        print(json.dumps(null_nonfinite(summary), allow_nan=False))
        return
    print(heading)
    print(format_summary(summary))
    if out is not None:
        print(
            f"wrote {out}/trace.csv, summary.json"
            + (", path.png, torques.png, states.png" if plots else "")
        )


def format_summary(summary: dict[str, object]) -> str:
    """The summary as aligned ``key: value`` lines."""

    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            items = (f"{x:.4f}" if isinstance(x, int | float) else fmt(x) for x in v)
            return "[" + ", ".join(items) + "]"
        if isinstance(v, dict):  # (an entry of the demo's faults)
            return "{" + ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) + "}"
        return str(v)

    width = max(map(len, summary))
    return "\n".join(f"{k:<{width}}  {fmt(v)}" for k, v in summary.items())
