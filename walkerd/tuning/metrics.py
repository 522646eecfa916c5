"""The sweep's metrics: per scenario from a simulated walk, per candidate over scenarios,
a documented score, and the Pareto front.

Per scenario (from :func:`walkerd.sim.simulator.simulate`'s summary and trace):

=====================  =====================================================================
goal_error_m           distance from the goal when the stop criterion was met, m
heading_error_rad      heading error then, rad
speed_error_mps        ``|mean guided speed - target speed|``, m/s (target: ``--target-speed``)
min_passive_index      smallest passive index (21) while guiding (``None``: never guided)
torque_roughness_Nmps  total variation of both brake torques per second of walk, N m/s
                       (``sum |d tau_r| + |d tau_l|`` over the 10 ms trace, / time)
time_s                 time to the stop criterion, s
reached                the stop criterion was met
=====================  =====================================================================

Per candidate: the worst case over the scenarios (largest errors, roughness and time,
smallest passive index), the mean speed error, and how many scenarios reached the goal.

**Score** (smaller is better): each aggregate divided by its scale in :data:`SCALES` and
summed, the passive index counting only below the floor ``p_floor`` (default 0.05), plus
:data:`MISS_PENALTY` per scenario that did not reach the goal. Candidates are ranked by score;
the Pareto front is the set no other candidate beats on every ranked metric at once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

SCALES = {
    "goal_error_m": 0.10,
    "heading_error_rad": 0.05,
    "speed_error_mps": 0.03,
    "passive_shortfall": 0.05,
    "torque_roughness_Nmps": 1.0,
    "time_s": 60.0,
}
"""Divisors of the score terms: roughly what counts as bad for each (a 0.10 m goal error,
0.05 rad, 0.03 m/s, 0.05 of passive index below the floor, 1 N m/s, a minute)."""
MISS_PENALTY = 10.0
RANKED = (
    "goal_error_m",
    "heading_error_rad",
    "speed_error_mps",
    "min_passive_index",
    "torque_roughness_Nmps",
    "time_s",
)
"""Metrics of the Pareto front; all minimised except ``min_passive_index`` (maximised)."""
LABELS = {
    "goal_error_m": "goal error (m)",
    "heading_error_rad": "heading error (rad)",
    "speed_error_mps": "speed error |mean - target| (m/s)",
    "min_passive_index": "smallest passive index (21), higher is better",
    "torque_roughness_Nmps": "brake torque roughness (N m/s)",
    "time_s": "time to the goal (s)",
    "score": "score (lower is better)",
}
"""Axis labels of the metrics, with their units."""
FRONT_PAIRS = (
    ("goal_error_m", "torque_roughness_Nmps"),
    ("goal_error_m", "time_s"),
    ("speed_error_mps", "min_passive_index"),
    ("goal_error_m", "heading_error_rad"),
)
"""The trade-offs the front plot shows, one panel each: accuracy against smooth braking and
against pace, pace against the passivity margin, position against heading."""


def scenario_metrics(
    summary: Mapping[str, Any], trace: Mapping[str, np.ndarray], target_speed: float
) -> dict[str, Any]:
    t = np.asarray(trace["t"], dtype=float)
    t_stop = float(summary["time_s"])
    upto = t <= t_stop + 1e-9
    tv = float(
        np.abs(np.diff(trace["tau_r"][upto])).sum() + np.abs(np.diff(trace["tau_l"][upto])).sum()
    )
    return {
        "reached": bool(summary["reached"]),
        "goal_error_m": float(summary["goal_error_m"]),
        "heading_error_rad": float(summary["heading_error_rad"]),
        "speed_error_mps": abs(float(summary["mean_speed_mps"]) - target_speed),
        "min_passive_index": summary["min_passive_index"],
        "torque_roughness_Nmps": tv / t_stop if t_stop > 0 else 0.0,
        "time_s": t_stop,
    }


def aggregate(per_scenario: Sequence[Mapping[str, Any]], p_floor: float = 0.05) -> dict[str, Any]:
    """Worst case over scenarios, and the score (module docstring); ``p_floor`` must be
    finite and at least 0 (``max(0, floor - p)`` would make a NaN floor no penalty at all),
    else ``ValueError``."""
    if not (math.isfinite(p_floor) and p_floor >= 0):
        raise ValueError(f"p_floor must be finite and at least 0, got {p_floor}")
    ps = [m["min_passive_index"] for m in per_scenario]
    min_p = min((p for p in ps if p is not None), default=None)
    agg = {
        "reached": sum(1 for m in per_scenario if m["reached"]),
        "scenarios": len(per_scenario),
        "goal_error_m": max(m["goal_error_m"] for m in per_scenario),
        "heading_error_rad": max(m["heading_error_rad"] for m in per_scenario),
        "speed_error_mps": float(np.mean([m["speed_error_mps"] for m in per_scenario])),
        "min_passive_index": min_p,
        "torque_roughness_Nmps": max(m["torque_roughness_Nmps"] for m in per_scenario),
        "time_s": max(m["time_s"] for m in per_scenario),
    }
    shortfall = (
        max(0.0, p_floor - (min_p if min_p is not None else -math.inf))
        if min_p is not None
        else 1.0
    )
    agg["score"] = (
        sum(agg[k] / SCALES[k] for k in SCALES if k in agg)
        + shortfall / SCALES["passive_shortfall"]
        + MISS_PENALTY * (agg["scenarios"] - agg["reached"])
    )
    return agg


def _costs(row: Mapping[str, Any]) -> tuple[float, ...]:
    p = row["min_passive_index"]
    return tuple(
        -(p if p is not None else -math.inf) if k == "min_passive_index" else row[k] for k in RANKED
    )


def pareto_front(rows: Sequence[Mapping[str, Any]]) -> list[int]:
    """Indices (``row["candidate"]``) of the rows no other row dominates."""
    cs = [(r["candidate"], _costs(r)) for r in rows]
    front = []
    for i, a in cs:
        dominated = any(
            all(x <= y for x, y in zip(b, a, strict=True)) and b != a for j, b in cs if j != i
        )
        if not dominated:
            front.append(i)
    return front
