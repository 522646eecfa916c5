"""Scenario suites: every scenario of a directory run with a config and held to its target,
beside the paper's walker on the same scenario (``walker-sim --suite DIR``).

A suite is a directory of ``walker-sim`` scenario files (``*.yaml``, in file-name order) and
an optional ``targets.yaml`` mapping file names to their targets (:class:`Target`)::

    table1-radii-6pct-calibrated.yaml: {goal_error_m: 0.15}
    brake-gain-both-x0.5.yaml: {strict: true}
    push-1N.yaml: {reach_within_s: 300}

Each scenario is run twice, in parallel over local processes (deterministic; the results in
file order):

- **walkerd**: the scenario with the given config; when the scenario says
  ``controller: {calibrate: true}``, the config first gets the walker's calibration
  (``walkerd.tuning.calibration.calibrate_in_rig(sc, cfg).apply(cfg)``, calibration walks in
  the rig: a real walker is calibrated once);
- **baseline**, the paper's walker (:func:`baseline`): no gyro, no pose fixes, no
  calibration, and the config's newer machinery off (no reroute, no disturbance observer, no
  gain-rate limit, no force filter, the plain ``v_min``); the goal gate stays on, so that
  ``reached`` means the same in both.

Every run is also held to the universal targets (:data:`UNIVERSAL`): never ``reached`` with
the goal more than 0.25 m off, and passive (no negative gain, no positive brake power).
Only walkerd's run is judged; the baseline's verdict against the same target is reported
beside it for comparison. Outputs: a Markdown table (:func:`markdown`) and a JSON object
(:func:`as_json`) of every summary.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walkerd.config import (
    CalibrationConfig,
    ConfigError,
    WalkerConfig,
    bounded,
    build,
    override,
    read_yaml,
)
from walkerd.io.files import null_nonfinite
from walkerd.sim.parallel import local_executor
from walkerd.sim.scenario import (
    ControllerSpec,
    ForceSpec,
    PlantSpec,
    Scenario,
    SensorSpec,
    load_scenario,
)
from walkerd.sim.simulator import simulate

TARGETS_FILE = "targets.yaml"
"""The suite directory's targets (not a scenario)."""

STRICT_GOAL_M = 0.25
"""``strict``: the goal within this, m ..."""
STRICT_HEADING_RAD = 0.15
"""... and the heading within this, rad (and reached)."""

REACHED_GOAL_MAX_M = 0.25
"""Universal: a run that says ``reached`` is at most this far from the goal, m."""
BRAKE_POWER_MAX_W = 1e-9
"""Universal: the brakes never deliver power, W (rounding allowed)."""

BASELINE_CONFIG: dict[str, Any] = {
    "path.reroute": False,
    "controller.observer_s": None,
    "controller.K_rate_max": None,
    "controller.force_filter_s": 0.0,
    "controller.v_min_kc_ratio": 0.0,
    "controller.yaw_hold": False,
    "path.arrival_sigma_m": 100.0,
}
"""The config keys :func:`baseline` sets (besides a default ``calibration`` section): the
machinery the paper's walker does not have; it claims the goal whatever its pose's
uncertainty (``arrival_sigma_m`` off). ``path.goal_gate_m`` is kept."""

S_SHAPE_ROUTE = ((0.0, 0.0, math.pi / 2), (6.0, 6.0, math.pi / 2))
"""Section V's start and goal: a scenario on another route says so in its ``varies``."""


class SuiteError(ConfigError):
    """A suite directory or its targets file that cannot be used (``FILE: KEY: PROBLEM``)."""


@dataclass(frozen=True)
class Target:
    """What one scenario is held to (``targets.yaml``); every target also needs ``reached``.

    ``goal_error_m``: the goal within this, m; ``heading_error_rad``: the heading within this,
    rad; ``strict``: both, at :data:`STRICT_GOAL_M` and :data:`STRICT_HEADING_RAD` (the tighter
    of these and an explicit bound); ``reach_within_s``: reached within this time, s. An empty
    target holds the run to the universal targets only."""

    goal_error_m: float | None = bounded(None, 0.0, 1e5, lo_open=True)
    heading_error_rad: float | None = bounded(None, 0.0, math.pi, lo_open=True)
    strict: bool = bounded(False)
    reach_within_s: float | None = bounded(None, 0.0, 1e5, lo_open=True)

    @property
    def goal_max(self) -> float | None:
        """The goal bound, m (``strict`` and ``goal_error_m`` combined)."""
        bounds = [b for b in (self.goal_error_m, STRICT_GOAL_M if self.strict else None) if b]
        return min(bounds) if bounds else None

    @property
    def heading_max(self) -> float | None:
        """The heading bound, rad."""
        bounds = [
            b for b in (self.heading_error_rad, STRICT_HEADING_RAD if self.strict else None) if b
        ]
        return min(bounds) if bounds else None

    @property
    def needs_reach(self) -> bool:
        """Whether the target asks for ``reached`` (any target but the empty one)."""
        return self != Target()

    def as_dict(self) -> dict[str, Any]:
        """The keys set, as ``targets.yaml`` gives them."""
        return {
            k: v for k, v in dataclasses.asdict(self).items() if v is not None and v is not False
        }

    def describe(self) -> str:
        """One short line: ``goal <= 0.15 m, heading <= 0.15 rad, within 300 s``."""
        parts = []
        if self.goal_max is not None:
            parts.append(f"goal <= {self.goal_max:g} m")
        if self.heading_max is not None:
            parts.append(f"heading <= {self.heading_max:g} rad")
        if self.reach_within_s is not None:
            parts.append(f"reach within {self.reach_within_s:g} s")
        if self.needs_reach and not parts:
            parts.append("reached")
        return ", ".join(parts) if parts else "universal only"

    def failures(self, summary: Mapping[str, Any]) -> list[str]:
        """What of this target (and of :data:`UNIVERSAL`) ``summary`` misses; empty: it holds."""
        out = universal_failures(summary)
        reached = bool(summary.get("reached"))
        # A bound looser than the universal one (a 30 m route: 0.5 m) is met by an honest
        # stop at the goal line with the pose uncertain (``arrived_uncertain``): walkerd may
        # not say ``reached`` beyond REACHED_GOAL_MAX_M, and its estimate says it may be.
        loose = self.goal_max is not None and self.goal_max > REACHED_GOAL_MAX_M
        stopped = reached or (loose and bool(summary.get("arrived_uncertain")))
        if self.needs_reach and not stopped:
            out.append("not reached")
        g, h, t = (summary.get(k) for k in ("goal_error_m", "heading_error_rad", "time_s"))
        if self.goal_max is not None and not _within(g, self.goal_max):
            out.append(f"goal error {_num(g)} > {self.goal_max:g} m")
        if self.heading_max is not None and not _within(h, self.heading_max):
            out.append(f"heading error {_num(h)} > {self.heading_max:g} rad")
        if self.reach_within_s is not None and reached and not _within(t, self.reach_within_s):
            out.append(f"time {_num(t, 1)} > {self.reach_within_s:g} s")
        return out


UNIVERSAL = (
    f"never reached with the goal over {REACHED_GOAL_MAX_M:g} m off; min_gain >= 0; "
    f"max_brake_power_W <= {BRAKE_POWER_MAX_W:g}"
)
"""The targets every run is held to (:func:`universal_failures`)."""


def _within(value: Any, bound: float) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value <= bound


def _num(value: Any, digits: int = 3) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return "-" if value is None else str(value)
    return f"{value:.{digits}f}" if math.isfinite(value) else str(value)


def universal_failures(summary: Mapping[str, Any]) -> list[str]:
    """What of :data:`UNIVERSAL` ``summary`` misses."""
    out = []
    g = summary.get("goal_error_m")
    if summary.get("reached") and not _within(g, REACHED_GOAL_MAX_M):
        out.append(f"reached {_num(g)} m off (> {REACHED_GOAL_MAX_M:g})")
    k = summary.get("min_gain")
    if not (isinstance(k, int | float) and k >= 0.0):
        out.append(f"min_gain {_num(k, 4)} < 0")
    p = summary.get("max_brake_power_W")
    if not _within(p, BRAKE_POWER_MAX_W):
        out.append(f"brake power {_num(p, 4)} W > 0")
    return out


@dataclass(frozen=True)
class Case:
    """One scenario of a suite: its file (name relative to the suite), the scenario, its
    target."""

    file: str
    scenario: Scenario
    target: Target = field(default_factory=Target)


def scenario_files(directory: Path) -> list[Path]:
    """The suite's scenario files: ``*.yaml`` directly in ``directory`` but
    :data:`TARGETS_FILE`, in file-name order."""
    return sorted(
        (p for p in directory.glob("*.yaml") if p.name != TARGETS_FILE), key=lambda p: p.name
    )


def load_targets(path: Path, files: list[str]) -> dict[str, Target]:
    """``targets.yaml``: file name -> :class:`Target`; a name that is not one of ``files``
    is a :class:`SuiteError`."""
    source = str(path)
    data = read_yaml(path)
    out = {}
    for name, spec in data.items():
        if not isinstance(name, str) or name not in files:
            raise SuiteError(source, str(name), "no such scenario file in the suite")
        if spec is None:
            spec = {}
        if not isinstance(spec, Mapping):
            raise SuiteError(source, name, f"must be a mapping, got {type(spec).__name__}")
        out[name] = build(Target, spec, source, prefix=name)
    return out


def load_suite(directory: str | Path, cfg: WalkerConfig) -> list[Case]:
    """Every scenario of ``directory`` (loaded and checked against ``cfg``) with its target
    (none in ``targets.yaml``: the universal targets only). Raises :class:`ConfigError`."""
    d = Path(directory)
    if not d.is_dir():
        raise SuiteError(str(d), "", "not a directory")
    files = scenario_files(d)
    if not files:
        raise SuiteError(str(d), "", "no scenario files (*.yaml) in the suite")
    names = [p.name for p in files]
    targets = load_targets(d / TARGETS_FILE, names) if (d / TARGETS_FILE).is_file() else {}
    return [Case(p.name, load_scenario(p, cfg), targets.get(p.name, Target())) for p in files]


def baseline(sc: Scenario, cfg: WalkerConfig) -> tuple[Scenario, WalkerConfig]:
    """The paper's walker on ``sc``: Algorithm 1 (whatever ``controller.kind`` walkerd's run
    has), no gyro, no pose fixes, no calibration (neither the scenario's ``calibrate`` nor a
    ``calibration`` section), and :data:`BASELINE_CONFIG`."""
    bsc = dataclasses.replace(
        sc,
        sensors=dataclasses.replace(sc.sensors, gyro=None, pose_fix=None),
        controller=dataclasses.replace(sc.controller, calibrate=False, kind="flatness"),
    )
    bcfg = dataclasses.replace(cfg, calibration=CalibrationConfig())
    return bsc, override(bcfg, BASELINE_CONFIG, "<baseline>")


def _flat(obj: Any, default: Any, prefix: str) -> dict[str, Any]:
    """``prefix.key: value`` for each field of the dataclass ``obj`` that differs from
    ``default``'s (nested dataclasses by their own fields; ``None`` for one switched off)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v, d = getattr(obj, f.name), getattr(default, f.name)
        if v == d:
            continue
        key = f"{prefix}.{f.name}"
        if dataclasses.is_dataclass(v) and dataclasses.is_dataclass(d):
            out.update(_flat(v, d, key))
        elif dataclasses.is_dataclass(v) and not isinstance(v, type):
            out[key] = dataclasses.asdict(v)
        else:
            out[key] = v
    return out


def variations(sc: Scenario) -> dict[str, Any]:
    """What ``sc`` varies from Section V's S-shape with the default models: dotted keys of
    ``force``, ``plant``, ``sensors`` and ``controller`` that differ from their defaults
    (``sensors.gyro: None``: no gyro), and ``route`` when it is not the S-shape."""
    out: dict[str, Any] = {}
    if sc.waypoints is not None or (sc.start, sc.goal) != S_SHAPE_ROUTE:
        goal = sc.final_goal
        out["route"] = (
            f"[{sc.start[0]:g}, {sc.start[1]:g}, {sc.start[2]:.3g}] -> "
            f"[{goal[0]:g}, {goal[1]:g}, {goal[2]:.3g}]"
            + (f" ({len(sc.waypoints)} waypoints)" if sc.waypoints else "")
        )
    for name, default in (
        ("force", ForceSpec()),
        ("plant", PlantSpec()),
        ("sensors", SensorSpec()),
        ("controller", ControllerSpec()),
    ):
        out.update(_flat(getattr(sc, name), default, name))
    if sc.duration_s != Scenario.__dataclass_fields__["duration_s"].default:
        out["duration_s"] = sc.duration_s
    return out


def describe_variations(varies: Mapping[str, Any]) -> str:
    """``varies`` as one short line (the last part of each key)."""

    def show(v: Any) -> str:
        if v is None:
            return "null"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, tuple | list):
            return "[" + ", ".join(show(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{" + ", ".join(f"{a} {show(x)}" for a, x in v.items()) + "}"
        return str(v)

    parts = []
    for k, v in varies.items():
        short = k.split(".", 1)[1] if "." in k else k
        parts.append(f"{short} {show(v)}")
    return "; ".join(parts) if parts else "nominal"


# -- running ----------------------------------------------------------------------------------

Task = tuple[int, str, Scenario, WalkerConfig]
"""One run: the case's index, ``walkerd`` or ``baseline``, the scenario, the config."""

Run = dict[str, Any]
"""One run's outcome: ``ok``, the summary (``ok``) or ``error``, ``calibrated``."""

CALIBRATION_MODULE = "walkerd.tuning.calibration"


def calibrated(sc: Scenario, cfg: WalkerConfig) -> WalkerConfig:
    """``cfg`` with the walker's calibration
    (``walkerd.tuning.calibration.calibrate_in_rig(sc, cfg).apply(cfg)``, imported here: the
    tuning layer is below the simulator's)."""
    import importlib

    mod = importlib.import_module(CALIBRATION_MODULE)
    out: WalkerConfig = mod.calibrate_in_rig(sc, cfg).apply(cfg)
    return out


def run_task(task: Task) -> tuple[int, str, Run]:
    """One run (a worker process); never raises: an error is the run's outcome."""
    i, role, sc, cfg = task
    return i, role, run_one(sc, cfg)


def _error(text: str, cal: bool = False) -> Run:
    return {"ok": False, "error": text, "calibrated": cal}


def run_one(sc: Scenario, cfg: WalkerConfig) -> Run:
    """``sc`` with ``cfg`` (calibrated first if ``sc`` says so); never raises."""
    cal = False
    if sc.controller.calibrate:
        try:
            cfg = calibrated(sc, cfg)
        except ModuleNotFoundError as exc:
            if exc.name and CALIBRATION_MODULE.startswith(exc.name):
                return _error(f"calibration unavailable: no module {CALIBRATION_MODULE}")
            return _error(f"calibration failed: {type(exc).__name__}: {exc}")
        except Exception as exc:  # the calibration's failure is this run's outcome
            return _error(f"calibration failed: {type(exc).__name__}: {exc}")
        cal = True
    try:
        res = simulate(sc, cfg)
    except Exception as exc:  # a scenario that breaks the simulator is a result, not a crash
        return _error(f"{type(exc).__name__}: {exc}", cal)
    return {"ok": True, "summary": dict(res.summary), "calibrated": cal}


def tasks(cases: list[Case], cfg: WalkerConfig) -> list[Task]:
    """Each case's two runs, walkerd's first."""
    out: list[Task] = []
    for i, c in enumerate(cases):
        out.append((i, "walkerd", c.scenario, cfg))
        out.append((i, "baseline", *baseline(c.scenario, cfg)))
    return out


def run_all(
    todo: list[Task], jobs: int, advance: Callable[[], object] | None = None
) -> dict[tuple[int, str], Run]:
    """:func:`run_task` of every task in ``jobs`` worker processes (1: in this one), by
    ``(index, role)``; ``advance()`` after each."""
    out: dict[tuple[int, str], Run] = {}

    def done(result: tuple[int, str, Run]) -> None:
        i, role, r = result
        out[i, role] = r
        if advance:
            advance()

    # The longest runs first (calibrations, long routes), so the workers end together.
    order = sorted(todo, key=lambda t: -_cost(t[2]))
    local_executor(1 if len(todo) <= 1 else jobs).map(run_task, order, done)
    return out


def _cost(sc: Scenario) -> float:
    return sc.duration_s * (4.0 if sc.controller.calibrate else 1.0)


@dataclass(frozen=True)
class Row:
    """One scenario's result: the case, both runs, the verdict."""

    case: Case
    walkerd: Run
    baseline: Run

    @property
    def failures(self) -> list[str]:
        """Why walkerd's run misses its target (empty: it passes)."""
        if not self.walkerd["ok"]:
            return [self.walkerd["error"]]
        return self.case.target.failures(self.walkerd["summary"])

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def baseline_failures(self) -> list[str]:
        """The baseline's misses against the same target (for comparison only)."""
        if not self.baseline["ok"]:
            return [self.baseline["error"]]
        return self.case.target.failures(self.baseline["summary"])


def run_suite(
    cases: list[Case],
    cfg: WalkerConfig,
    jobs: int = 1,
    advance: Callable[[], object] | None = None,
) -> list[Row]:
    """Every case, walkerd's run and the baseline's, in ``jobs`` processes; rows in file
    order."""
    done = run_all(tasks(cases, cfg), jobs, advance)
    return [Row(c, done[i, "walkerd"], done[i, "baseline"]) for i, c in enumerate(cases)]


# -- outputs ----------------------------------------------------------------------------------

COLUMNS = (
    "scenario",
    "varies",
    "target",
    "goal error m",
    "heading error rad",
    "believed goal error m",
    "reached",
    "time s",
    "reroutes",
    "baseline goal error m",
    "baseline reached",
    "result",
)


def _s(run: Run, key: str) -> Any:
    return run["summary"].get(key) if run["ok"] else None


def _yes(v: Any) -> str:
    return "-" if v is None else ("yes" if v else "no")


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table_rows(rows: list[Row]) -> list[list[str]]:
    """The table's cells, one list per scenario (:data:`COLUMNS`)."""
    out = []
    for r in rows:
        w, b = r.walkerd, r.baseline
        target = r.case.target.describe()
        if w.get("calibrated"):
            target += " (calibrated)"
        result = "pass" if r.passed else "FAIL: " + "; ".join(r.failures)
        out.append(
            [
                Path(r.case.file).stem,
                describe_variations(variations(r.case.scenario)),
                target,
                _num(_s(w, "goal_error_m")),
                _num(_s(w, "heading_error_rad")),
                _num(_s(w, "believed_goal_error_m")),
                _yes(_s(w, "reached")),
                _num(_s(w, "time_s"), 1),
                _num(_s(w, "reroutes"), 0),
                _num(_s(b, "goal_error_m")) if b["ok"] else "error",
                _yes(_s(b, "reached")),
                result,
            ]
        )
    return out


def _worst(rows: list[Row], role: str) -> tuple[float | None, str]:
    worst: tuple[float | None, str] = (None, "")
    for r in rows:
        run = getattr(r, role)
        g = _s(run, "goal_error_m")
        if isinstance(g, int | float) and (worst[0] is None or g > worst[0]):
            worst = (float(g), Path(r.case.file).stem)
    return worst


def totals(rows: list[Row]) -> dict[str, Any]:
    """The summary: passes, the baseline's passes against the same targets, the worst goal
    errors (and where), the runs that could not be made."""
    wg, wn = _worst(rows, "walkerd")
    bg, bn = _worst(rows, "baseline")
    return {
        "scenarios": len(rows),
        "passed": sum(r.passed for r in rows),
        "baseline_passed": sum(not r.baseline_failures for r in rows),
        "worst_goal_error_m": wg,
        "worst_goal_error_scenario": wn,
        "baseline_worst_goal_error_m": bg,
        "baseline_worst_goal_error_scenario": bn,
        "errors": sum(not r.walkerd["ok"] for r in rows),
    }


def markdown(rows: list[Row], title: str = "walker-sim suite") -> str:
    """The table, one row per scenario, then the summary rows."""
    t = totals(rows)
    md = [
        f"# {title}",
        "",
        f"Universal targets (every run): {UNIVERSAL}. Baseline: the paper's walker (no gyro, "
        "no pose fixes, no calibration, no reroute, observer, gain-rate limit or force "
        "filter), judged only for comparison.",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    md += ["| " + " | ".join(_cell(c) for c in cells) + " |" for cells in table_rows(rows)]

    def summary_row(cells: dict[str, str]) -> str:
        return "| " + " | ".join(_cell(cells.get(c, "")) for c in COLUMNS) + " |"

    md.append(
        summary_row(
            {
                "scenario": "**passed**",
                "baseline goal error m": f"baseline {t['baseline_passed']} / {t['scenarios']}",
                "result": f"**{t['passed']} / {t['scenarios']}**",
            }
        )
    )
    md.append(
        summary_row(
            {
                "scenario": "**worst goal error**",
                "goal error m": f"**{_num(t['worst_goal_error_m'])}** "
                f"({t['worst_goal_error_scenario']})",
                "baseline goal error m": f"{_num(t['baseline_worst_goal_error_m'])} "
                f"({t['baseline_worst_goal_error_scenario']})",
            }
        )
    )
    return "\n".join(md) + "\n"


def as_json(rows: list[Row], suite: str | Path, config: str | Path | None = None) -> dict[str, Any]:
    """Every run's summary with its scenario, target and verdict, and the totals (non-finite
    numbers as ``null``)."""
    scenarios = []
    for r in rows:
        scenarios.append(
            {
                "file": r.case.file,
                "name": r.case.scenario.name,
                "varies": variations(r.case.scenario),
                "target": r.case.target.as_dict(),
                "target_text": r.case.target.describe(),
                "passed": r.passed,
                "failures": r.failures,
                "baseline_passed": not r.baseline_failures,
                "baseline_failures": r.baseline_failures,
                "walkerd": r.walkerd,
                "baseline": r.baseline,
            }
        )
    return null_nonfinite(
        {
            "suite": str(suite),
            "config": None if config is None else str(config),
            "universal": UNIVERSAL,
            "baseline_config": BASELINE_CONFIG,
            "totals": totals(rows),
            "scenarios": scenarios,
        }
    )
