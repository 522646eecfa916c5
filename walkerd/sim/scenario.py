"""``walker-sim`` scenario files: YAML into frozen, validated objects.

Schema (every key optional unless said; units SI, angles in radians)::

    name: s-shape                       # label for reports
    start: [0.0, 0.0, 1.5707963]        # required: x m, y m, theta rad
    goal: [6.0, 6.0, 1.5707963]         # a goal pose (Dubins waypoints are made from it) ...
    waypoints: [[x, y, theta], ...]     # ... or an explicit route, goal last (exactly one)
    force:                              # the user's push F(t), N
      profile: paper                    # paper | push-pull-push | steps | csv
      f_p: 10.0                         # paper, push-pull-push: mean push, N
      ripple: 0.1                       # paper: relative amplitude of the sin(pi t / 2) ripple
      pull_at: 12.0                     # push-pull-push: pull starts, s
      pull_N: -5.0                      # push-pull-push: the pull, N (negative)
      pull_s: 3.0                       # push-pull-push: pull length, s
      pause_s: 2.0                      # push-pull-push: no force after the pull, s
      times: [0.0, 10.0]                # steps: times, s ...
      levels: [10.0, 5.0]               # ... and the force from each time on, N
      file: force.csv                   # csv: a header naming t, F (s, N); relative to this file;
                                        # read when the scenario is loaded; comma-, semicolon-
                                        # or tab-separated (the latter two: decimal commas
                                        # allowed); times and forces within those of steps
    plant:                              # the simulated walker, if it differs from the model
      m: 50.0                           # kg
      I: 11.56                          # kg m^2
      slip_r: 0.0                       # wheel slip ratio seen by the right encoder
      slip_l: 0.0
      slope_rad: 0.0                    # ground slope, rad (negative: descends towards the
                                        # heading below); 0.0873 is 5 degrees
      slope_heading_rad: 0.0            # world direction of steepest ascent, rad (0: uphill
                                        # towards +x); gravity's pull along the walker's
                                        # heading theta is -m g sin(slope) cos(theta - this)
      r_scale_r: 1.0                    # effective wheel radius / model radius, right
      r_scale_l: 1.0                    # (ground distance per wheel turn); left
      b_scale: 1.0                      # effective half track / model
      brake_gain_r: 1.0                 # actual brake torque per commanded gain / nominal
      brake_gain_l: 1.0
      brake_lag_s: 0.0                  # first-order brake servo time constant, s
      push_offset_m: 0.0                # lateral offset of the push, m (+ left)
      yaw_moment_Nm: 0.0                # a constant yaw disturbance, N m
    sensors:
      encoder_cpr: 0                    # counts per wheel turn; 0: unquantised odometry
                                        # (never the true state)
      force_noise_N: 0.0                # Gaussian force-sensor noise, N (1 sigma)
      force_bias_N: 0.0                 # force-sensor offset, N
      seed: 0                           # noise seed (runs are reproducible)
      gyro: {noise_radps: 0.005, bias_radps: 0.002, period_s: 0.01}  # null: no gyro
      pose_fix: null                    # or {period_s: 1.0, noise_m: 0.05, noise_rad: 0.02}
      delay_s: 0.0                      # transport delay of every sensor frame, s
    controller:
      period_s: null                    # controller sample period, s (default: replan
                                        # period): a whole multiple of the sensors' 10 ms
      calibrate: false                  # calibrate the config on this walker first (walker-
                                        # identify on calibration walks in the rig)
      kind: null                        # flatness | path_follower (walker-sim only); null:
                                        # the config's controller.kind
    duration_s: 150                     # simulated time limit, s (from the first push)
    stand_s: 120                        # the walker stands this long first, the controller up
                                        # (it learns the gyro's bias, to 4.6e-5 rad/s in 2 min
                                        # at the default gyro's noise): walker-sim's pre-roll,
                                        # walkerd demo's first minutes, s
    faults:                             # walker-plant only (walker-sim says so): faults
      - kind: corrupt_crc               # injected into the emulated nodes' frames; kinds
        node: force                     # and parameters in walkerd/rig/faults.py
        start_s: 5.0                    # window start, s of scenario time
        duration_s: 1.0                 # window length, s (default: the rest of the run)
        every: 2                        # per-frame kinds: every k-th frame only
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from firmware_protocol import load
from walkerd.config import (
    ConfigError,
    WalkerConfig,
    bounded,
    build,
    read_yaml,
    validate_path_follower,
)
from walkerd.control import dubins
from walkerd.io.files import FileError
from walkerd.rig.faults import FaultSpec
from walkerd.sim.force import PaperForce, PushPullPush, StepForce, TableForce

Pose = tuple[float, float, float]

SENSOR_PERIOD_S: float = load().message("EncoderData").period_s
"""The encoder and force nodes' period (walker.dbc's EncoderData; HandleForce has the same,
tests/sim hold them equal), s: a scenario's controller period is a multiple of it, and the
simulator samples the sensors at it."""
PERIOD_TOLERANCE_S = 1e-9
"""How far ``controller.period_s`` may be from a whole multiple of the sensor period, s."""


@dataclass(frozen=True)
class ForceSpec:
    """The user's force profile (see the module docstring)."""

    profile: Literal["paper", "push-pull-push", "steps", "csv"] = "paper"
    f_p: float = bounded(10.0, -200.0, 200.0)
    ripple: float = bounded(0.1, 0.0, 1.0)
    pull_at: float = bounded(12.0, 0.0, 1e4)
    pull_N: float = bounded(-5.0, -200.0, 0.0)
    pull_s: float = bounded(3.0, 0.0, 1e4)
    pause_s: float = bounded(2.0, 0.0, 1e4)
    times: tuple[float, ...] = bounded((), 0.0, 1e5)
    levels: tuple[float, ...] = bounded((), -200.0, 200.0)
    file: str | None = None

    def __post_init__(self) -> None:
        if self.profile == "steps":
            if not self.times or len(self.times) != len(self.levels):
                raise ValueError("steps needs 'times' and 'levels' of the same, non-zero length")
            if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
                raise ValueError("steps 'times' must increase strictly")
        if self.profile == "csv" and not self.file:
            raise ValueError("csv needs 'file'")
        # (a key of another profile is a mistake, not a setting: it would be ignored)
        if self.profile != "csv" and self.file is not None:
            raise ValueError(f"'file' is for profile csv, not {self.profile}")
        if self.profile != "steps" and (self.times or self.levels):
            raise ValueError(f"'times' and 'levels' are for profile steps, not {self.profile}")


def _bounds(name: str) -> tuple[float, float]:
    """The inclusive range of the :class:`ForceSpec` field ``name``."""
    meta = {f.name: f.metadata for f in dataclasses.fields(ForceSpec)}[name]
    return float(meta["lo"]), float(meta["hi"])


CSV_T_RANGE = _bounds("times")
"""A force table's times, s: those of the ``steps`` profile."""
CSV_F_RANGE = _bounds("levels")
"""A force table's forces, N: those of the ``steps`` profile."""


def read_force_table(path: str | Path) -> TableForce:
    """The force table (CSV) at ``path``, its times within :data:`CSV_T_RANGE` and its forces
    within :data:`CSV_F_RANGE`; else :class:`~walkerd.config.ConfigError` naming the file
    (and, for a bad table, the line)."""
    try:
        return TableForce.from_csv(path, CSV_T_RANGE, CSV_F_RANGE)
    except FileError as exc:
        raise ConfigError(str(path), "force.file", exc.problem) from exc
    except (OSError, ValueError) as exc:
        raise ConfigError(str(path), "force.file", str(exc)) from exc


@dataclass(frozen=True)
class PlantSpec:
    """Plant overrides: the simulated walker's ``m`` (kg), ``I`` (kg m^2), wheel slip, and the
    ground's slope (rad) and direction of steepest ascent (rad; :mod:`walkerd.sim.plant`)."""

    m: float | None = bounded(None, 0.0, 1000.0, lo_open=True)
    I: float | None = bounded(None, 0.0, 1000.0, lo_open=True)
    slip_r: float = bounded(0.0, -0.5, 0.5)
    slip_l: float = bounded(0.0, -0.5, 0.5)
    slope_rad: float = bounded(
        0.0, -0.35, 0.35, doc="ground slope, rad (20 degrees at most; negative: downhill)"
    )
    slope_heading_rad: float = bounded(
        0.0, -math.tau, math.tau, doc="world direction of steepest ascent, rad (0: +x)"
    )
    r_scale_r: float = bounded(
        1.0, 0.5, 1.5, doc="effective right wheel radius / model radius (ground per turn)"
    )
    r_scale_l: float = bounded(1.0, 0.5, 1.5, doc="effective left wheel radius / model radius")
    b_scale: float = bounded(1.0, 0.5, 1.5, doc="effective half track / model half track")
    brake_gain_r: float = bounded(
        1.0, 0.0, 10.0, doc="actual right brake torque per commanded gain / nominal"
    )
    brake_gain_l: float = bounded(
        1.0, 0.0, 10.0, doc="actual left brake torque per commanded gain / nominal"
    )
    brake_lag_s: float = bounded(0.0, 0.0, 5.0, doc="first-order brake servo time constant, s")
    push_offset_m: float = bounded(
        0.0, -0.5, 0.5, doc="lateral offset of the push from the centre line, m (+ left)"
    )
    yaw_moment_Nm: float = bounded(0.0, -50.0, 50.0, doc="constant yaw disturbance, N m")


@dataclass(frozen=True)
class GyroSpec:
    """The yaw-rate gyro: white noise (1 sigma, rad/s), a constant bias (rad/s), period (s)."""

    noise_radps: float = bounded(0.005, 0.0, 1.0)
    bias_radps: float = bounded(0.002, -0.5, 0.5)
    period_s: float = bounded(0.01, 0.001, 1.0)


@dataclass(frozen=True)
class PoseFixSpec:
    """An external localiser: a pose fix every ``period_s`` (s) with Gaussian noise
    ``noise_m`` (m, each of x and y) and ``noise_rad`` (rad), stated as its uncertainty."""

    period_s: float = bounded(1.0, 0.01, 600.0)
    noise_m: float = bounded(0.05, 0.0, 10.0)
    noise_rad: float = bounded(0.02, 0.0, 3.0)


@dataclass(frozen=True)
class SensorSpec:
    """Sensor models: encoder quantisation, force noise and bias, the gyro (on by default),
    pose fixes (off by default) and a transport delay of every sensor frame."""

    encoder_cpr: int = bounded(0, 0, 10_000_000)
    force_noise_N: float = bounded(0.0, 0.0, 100.0)
    force_bias_N: float = bounded(0.0, -100.0, 100.0)
    seed: int = bounded(0, 0, 2**32 - 1)
    gyro: GyroSpec | None = field(default_factory=GyroSpec)
    pose_fix: PoseFixSpec | None = None
    delay_s: float = bounded(0.0, 0.0, 2.0)


@dataclass(frozen=True)
class ControllerSpec:
    """The controller's sample period (s): a whole multiple of :data:`SENSOR_PERIOD_S` (within
    :data:`PERIOD_TOLERANCE_S`), so that every tick sees the sensors sampled every 10 ms;
    ``None`` takes the config's replan period.
    ``calibrate``: the run's config first gets the ``calibration`` section that walker-identify
    measures on this walker (:mod:`walkerd.tuning.calibration`: calibration walks in the rig,
    with this scenario's plant and sensors), as a real walker would be calibrated once.
    ``kind``: the controller walker-sim runs (``flatness`` or ``path_follower``); ``None``
    takes the config's ``controller.kind``."""

    period_s: float | None = bounded(None, SENSOR_PERIOD_S, 5.0)
    calibrate: bool = bounded(False)
    kind: Literal["flatness", "path_follower"] | None = None

    def __post_init__(self) -> None:
        p = self.period_s
        if p is None:
            return
        k = round(p / SENSOR_PERIOD_S) if math.isfinite(p) else 0
        if k < 1 or abs(p - k * SENSOR_PERIOD_S) > PERIOD_TOLERANCE_S:
            raise ValueError(
                f"period_s must be a whole multiple of the sensor period "
                f"({SENSOR_PERIOD_S:g} s, walker.dbc's EncoderData), got {p!r}"
            )


@dataclass(frozen=True)
class Scenario:
    """A closed-loop run: start, route, force, plant and sensor models, time limit.

    A ``csv`` force's table is read once, when the scenario is made (:func:`read_force_table`
    of ``force.file`` in ``base_dir``), and kept in ``force_table``: every run uses the table
    checked then, whatever the file holds later, and a copy of the scenario (``replace``, a
    pickle to a worker) keeps it. A ``force_table`` read from another file (its ``source``)
    is read again; one with a profile other than ``csv`` is dropped."""

    start: Pose
    goal: Pose | None = None
    waypoints: tuple[Pose, ...] | None = None
    name: str = "scenario"
    force: ForceSpec = field(default_factory=ForceSpec)
    plant: PlantSpec = field(default_factory=PlantSpec)
    sensors: SensorSpec = field(default_factory=SensorSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    duration_s: float = bounded(150.0, 0.0, 1e5, lo_open=True)
    stand_s: float = bounded(120.0, 0.0, 3600.0)  # the walker stands first (the gyro's bias)
    faults: tuple[FaultSpec, ...] = ()  # walker-plant's fault injection
    base_dir: str = "."  # where relative files (force CSV) are found; set by the loader
    force_table: TableForce | None = field(default=None, repr=False)  # set here, not a key

    def __post_init__(self) -> None:
        if (self.goal is None) == (self.waypoints is None):
            raise ValueError("give exactly one of 'goal' and 'waypoints'")
        if self.waypoints is not None and not self.waypoints:
            raise ValueError("'waypoints' must not be empty")
        table = None
        if self.force.profile == "csv":
            path = str(Path(self.base_dir) / str(self.force.file))
            table = self.force_table
            if table is None or table.source != path:
                table = read_force_table(path)
        object.__setattr__(self, "force_table", table)  # frozen: set once, here

    @property
    def final_goal(self) -> Pose:
        """The goal pose: ``goal``, or the last of the ``waypoints``."""
        if self.waypoints is not None:
            return self.waypoints[-1]
        assert self.goal is not None  # exactly one of the two (__post_init__)
        return self.goal

    def force_profile(self) -> Callable[[float], float]:
        """The force profile object ``F(t)`` (N); a ``csv`` one is the table read when the
        scenario was made (``force_table``), not the file again."""
        f = self.force
        if f.profile == "paper":
            return PaperForce(f.f_p, f.ripple)
        if f.profile == "push-pull-push":
            return PushPullPush(f.f_p, f.pull_at, f.pull_N, f.pull_s, f.pause_s)
        if f.profile == "steps":
            return StepForce(f.times, f.levels)
        assert self.force_table is not None  # read by __post_init__
        return self.force_table


MAX_POSE_M = 1e5
"""Scenario coordinates are within this, m (a config's ``path.workspace_m`` may bound them
further: :func:`load_scenario` with a config)."""


def _poses(sc: Scenario) -> list[tuple[str, Pose]]:
    """Every pose of ``sc`` with its key."""
    named = [("start", sc.start)]
    if sc.goal is not None:
        named.append(("goal", sc.goal))
    named += [(f"waypoints[{i}]", w) for i, w in enumerate(sc.waypoints or ())]
    return named


def check_scenario(sc: Scenario, cfg: WalkerConfig, source: str) -> None:
    """What a run of ``sc`` with ``cfg`` needs, checked before it starts: every pose within
    ``path.workspace_m`` (the daemon rejects a goal beyond it), the route from ``start`` to
    ``goal`` planned (a :class:`~walkerd.control.dubins.DubinsError` names the key), the
    force table read, and the config's path follower
    (:func:`~walkerd.config.validate_path_follower`) if the scenario runs it. Raise
    :class:`~walkerd.config.ConfigError`."""
    ws = cfg.path.workspace_m
    for key, pose in _poses(sc):
        if max(abs(pose[0]), abs(pose[1])) > ws:
            raise ConfigError(
                source,
                key,
                f"{list(pose)} is outside the workspace: |x| and |y| must be at most "
                f"path.workspace_m ({ws} m) of the config",
            )
    if sc.goal is not None:
        try:
            dubins.waypoints(sc.start, sc.goal, cfg.path.turning_radius, cfg.path.max_leg_m)
        except dubins.DubinsError as exc:
            raise ConfigError(source, "goal", f"no route from start: {exc}") from exc
    if sc.controller.kind == "path_follower" and cfg.controller.kind != "path_follower":
        try:  # (a follower config was checked as it loaded)
            validate_path_follower(cfg, source)
        except ConfigError as exc:
            raise ConfigError(
                source,
                "controller.kind",
                f"path_follower: the config's {exc.key} {exc.problem}",
            ) from exc


def load_scenario(path: str | Path, cfg: WalkerConfig | None = None) -> Scenario:
    """Load and validate a scenario file; raise :class:`~walkerd.config.ConfigError`.

    Every pose is finite and within :data:`MAX_POSE_M`; a force table is read now, once (the
    scenario keeps it: :class:`Scenario`), so a bad one is refused before a run starts. With
    ``cfg``, also :func:`check_scenario`."""
    source = str(path)
    data = dict(read_yaml(path))
    for key in ("base_dir", "force_table"):
        if key in data:
            raise ConfigError(source, key, "unknown key (set by the loader)")
    data["base_dir"] = str(Path(path).resolve().parent)
    sc = build(Scenario, data, source)
    for key, pose in _poses(sc):
        if not all(math.isfinite(c) and abs(c) < MAX_POSE_M for c in pose):
            raise ConfigError(source, key, f"pose {list(pose)} out of range (|c| < {MAX_POSE_M:g})")
    if cfg is not None:
        check_scenario(sc, cfg, source)
    return sc
