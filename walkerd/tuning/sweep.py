"""Parameter sweeps: candidates from ``--param`` specs, each run on every scenario in the
closed-loop simulator (:mod:`walkerd.sim.simulator`, deterministic), scored with
:mod:`walkerd.tuning.metrics`. The command is :mod:`walkerd.cli.walker_tune`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from walkerd.config import WalkerConfig, override
from walkerd.sim.scenario import ForceSpec, PlantSpec, Scenario, SensorSpec
from walkerd.sim.simulator import simulate
from walkerd.tuning import metrics as mt

PARAMS = {
    "v_bar": "controller.v_bar",
    "w_bar": "controller.w_bar",
    "p_min": "controller.p_min",
    "p_max": "controller.p_max",
    "rho_d": "controller.rho_d",
    "rho_i": "controller.rho_i",
    "alpha": "controller.alpha",
    "turning_radius": "path.turning_radius",
    "Kc": "controller.Kc",
    "replan_period": "controller.replan_period_s",
}
"""Sweepable parameters and their config keys (``Kc`` sets both wheels)."""

EPILOG = f"""parameters (--param NAME=SPEC, repeatable): {", ".join(PARAMS)}
  SPEC is a list V1,V2,... (grid and random: chosen from), LO:HI (random: uniform), or
  LO:HI:N (N evenly spaced values). Parameters not given keep the --config value.

scenarios: --scenario FILE (repeatable, walker-sim scenarios), default the built-in suite on
  the Section V S-shape: force 2, 10 and 20 N, push-pull-push, plant m and I
  +30 % and -30 %, 3 % wheel slip (right), 0.5 N force noise.

metrics (worst case over the scenarios): goal_error_m, heading_error_rad, speed_error_mps
  (mean over scenarios of |mean guided speed - target|), min_passive_index,
  torque_roughness_Nmps (total variation of the brake torques per second), time_s; reached
  (scenarios that met the stop criterion). score = sum of metric / scale (scales:
  {", ".join(f"{k} {v:g}" for k, v in mt.SCALES.items())}), the passive index counting only
  below --p-floor, + {mt.MISS_PENALTY:g} per scenario not reached. Ranked by score; the Pareto
  front is the set no candidate beats on every metric.

--json prints {{candidates, failed, best: {{candidate, params, score, ...}}, front, files}}.
"""


def standard_suite(base: Scenario, cfg: WalkerConfig) -> list[Scenario]:
    """The built-in scenarios (see --help)."""
    rb = cfg.robot

    def v(name: str, **kw: Any) -> Scenario:
        return dataclasses.replace(base, name=name, **kw)

    return [
        v("force-2N", force=ForceSpec(profile="paper", f_p=2.0)),
        v("force-10N", force=ForceSpec(profile="paper", f_p=10.0)),
        v("force-20N", force=ForceSpec(profile="paper", f_p=20.0)),
        v("push-pull-push", force=ForceSpec(profile="push-pull-push", f_p=10.0)),
        v("plant+30%", plant=PlantSpec(m=1.3 * rb.m, I=1.3 * rb.I)),
        v("plant-30%", plant=PlantSpec(m=0.7 * rb.m, I=0.7 * rb.I)),
        v("slip-3%", plant=PlantSpec(slip_r=0.03)),
        v("noise-0.5N", sensors=SensorSpec(force_noise_N=0.5, seed=1)),
    ]


S_SHAPE = Scenario(
    start=(0.0, 0.0, math.pi / 2), goal=(6.0, 6.0, math.pi / 2), name="s-shape", duration_s=150.0
)


def parse_spec(text: str) -> tuple[str, list[float] | tuple[float, float]]:
    """``NAME=V1,V2`` -> list; ``NAME=LO:HI`` -> range; ``NAME=LO:HI:N`` -> list."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or name not in PARAMS:
        raise ValueError(
            f"--param {text!r}: expected NAME=SPEC with NAME one of {', '.join(PARAMS)}"
        )
    try:
        if ":" in spec:
            parts = [float(p) for p in spec.split(":")]
            if len(parts) == 2 and parts[0] < parts[1]:
                return name, (parts[0], parts[1])
            if (
                len(parts) == 3
                and parts[0] <= parts[1]
                and parts[2] >= 1
                and parts[2] == int(parts[2])
            ):
                return name, [float(x) for x in np.linspace(parts[0], parts[1], int(parts[2]))]
            raise ValueError
        values = [float(p) for p in spec.split(",") if p.strip()]
        if not values:
            raise ValueError
        return name, values
    except ValueError:
        raise ValueError(
            f"--param {text!r}: SPEC must be V1,V2,... or LO:HI (LO < HI) or LO:HI:N"
        ) from None


def candidates(specs: dict[str, Any], random_n: int | None, seed: int) -> list[dict[str, float]]:
    if random_n is None:
        ranges = [k for k, s in specs.items() if isinstance(s, tuple)]
        if ranges:
            raise ValueError(
                f"a grid needs value lists, not ranges ({', '.join(ranges)}): "
                "use LO:HI:N, or --random N"
            )
        names = list(specs)
        return [
            dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(specs[n] for n in names))
        ]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(random_n):
        c = {}
        for n, s in specs.items():
            c[n] = float(rng.uniform(*s)) if isinstance(s, tuple) else float(rng.choice(s))
        out.append(c)
    return out


def candidate_config(base: WalkerConfig, params: dict[str, float]) -> WalkerConfig:
    changes = {PARAMS[k]: ([v, v] if k == "Kc" else v) for k, v in params.items()}
    return override(base, changes, "<candidate>")


def evaluate(task: tuple[int, WalkerConfig, Scenario, float]) -> tuple[int, str, dict[str, Any]]:
    """One candidate on one scenario (a worker process); never raises."""
    i, cfg, sc, target = task
    try:
        res = simulate(sc, cfg)
        return i, sc.name, {"ok": True, **mt.scenario_metrics(res.summary, res.trace, target)}
    except Exception as exc:  # a candidate that breaks the simulator is a result, not a crash
        return i, sc.name, {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
