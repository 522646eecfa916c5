"""YAML configuration into frozen, validated objects.

Every section is a frozen dataclass whose fields carry their bounds in ``field(metadata=...)``;
:func:`build` walks a mapping into such a dataclass and rejects unknown keys, wrong types and
out-of-range values with a :class:`ConfigError` naming the file, the dotted key and the
problem. Nothing is read from the environment and nothing falls back to a silent default:
a key that is absent takes the documented default of its field, a key that is present must be
valid. The same machinery loads ``walker-sim`` scenarios (:mod:`walkerd.sim.scenario`).
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar, cast

import yaml

from walkerd.errors import WalkerdError
from walkerd.io.files import MAX_YAML_BYTES, FileError, read_bounded

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


class ConfigError(WalkerdError, ValueError):
    """A configuration or scenario file is unreadable or invalid.

    ``str()`` is one line: ``FILE: KEY: PROBLEM``.
    """

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + problem)


def bounded(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    doc: str = "",
) -> Any:
    """A dataclass field with a default and an inclusive (or open) numeric range."""
    return field(
        default=default,
        metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "doc": doc},
    )


_SHOW = reprlib.Repr()
_SHOW.maxstring = _SHOW.maxother = _SHOW.maxlong = 40
_SHOW.maxlist = _SHOW.maxtuple = _SHOW.maxdict = 6
_SHOW.maxlevel = 3


def _show(value: Any) -> str:
    """``repr(value)``, cut short: an error line stays one short line whatever the file held."""
    return _SHOW.repr(value)


def _check_range(value: float, meta: Mapping[str, Any]) -> str | None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not math.isfinite(value):
        return f"must be finite, got {value!r}"
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        return f"must be {'>' if meta.get('lo_open') else '>='} {lo}, got {_show(value)}"
    if hi is not None and (value > hi or (meta.get("hi_open") and value == hi)):
        return f"must be {'<' if meta.get('hi_open') else '<='} {hi}, got {_show(value)}"
    return None


_MAX_EXACT = 2**63
"""Integers beyond this are out of every range (and would overflow a float at 2^1024)."""


def _convert(value: Any, tp: Any, key: str, source: str, meta: Mapping[str, Any]) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (lists to tuples)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        errors = []
        for a in inner:
            try:
                return _convert(value, a, key, source, meta)
            except ConfigError as exc:
                errors.append(exc.problem)
        raise ConfigError(source, key, " or ".join(errors))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(source, key, f"must be a mapping, got {type(value).__name__}")
        # ``tp`` is an annotation, so a dataclass here is the class, not an instance of it.
        return build(cast("type[DataclassInstance]", tp), value, source, prefix=key)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(source, key, f"must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _convert(v, args[0], f"{key}[{i}]", source, meta) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise ConfigError(source, key, f"must have {len(args)} items, got {len(value)}")
        return tuple(
            _convert(v, a, f"{key}[{i}]", source, meta)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(source, key, f"must be one of {list(choices)}, got {_show(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"must be true or false, got {_show(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"must be an integer, got {_show(value)}")
        if abs(value) > _MAX_EXACT:
            raise ConfigError(source, key, f"out of range, got {_show(value)}")
        problem = _check_range(float(value), meta)
        if problem:
            raise ConfigError(source, key, problem)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f"must be a number, got {_show(value)}")
        if isinstance(value, int) and abs(value) > _MAX_EXACT:
            raise ConfigError(source, key, f"out of range, got {_show(value)}")
        problem = _check_range(float(value), meta)
        if problem:
            raise ConfigError(source, key, problem)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"must be a string, got {_show(value)}")
        return value
    raise TypeError(f"unsupported config annotation {tp!r} at {key}")  # a programming error


def build(cls: type[T], data: Mapping[str, Any], source: str, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``; raise :class:`ConfigError`."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            shown = k if isinstance(k, str) and len(k) <= 40 else _show(k)
            where = f"{prefix}.{shown}" if prefix else str(shown)
            raise ConfigError(source, where, f"unknown key (known: {', '.join(sorted(names))})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            key = f"{prefix}.{f.name}" if prefix else f.name
            kwargs[f.name] = _convert(data[f.name], hints[f.name], key, source, f.metadata)
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(source, prefix, str(exc)) from exc
    return obj


MAX_YAML_NODES = 100_000
"""Nodes of a YAML document counted with every alias expanded (an alias bomb of 8 levels of 9
references is 9^8 = 43 million): the shipped config has about 100."""
MAX_YAML_DEPTH = 32
"""Nesting of YAML collections (the composer recurses: 100 000 ``[`` are a RecursionError)."""
MAX_INT_CHARS = 32
"""Characters of a YAML integer (2^64 has 20 digits; 5000 digits exceed Python's limit of
integer string conversion, 400 overflow a float)."""


class BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader, bounded while composing: at most :data:`MAX_YAML_NODES` nodes with
    aliases expanded, at most :data:`MAX_YAML_DEPTH` levels, integers of at most
    :data:`MAX_INT_CHARS` characters. A violation is a :class:`ConfigError` naming the line,
    raised before anything large is built."""

    def __init__(self, stream: str, source: str) -> None:
        super().__init__(stream)
        self.source = source
        self._depth = 0
        self._nodes = 0  # composed so far, aliases expanded
        self._weight: dict[int, int] = {}  # id(node) -> its nodes, aliases expanded

    def _refuse(self, problem: str, mark: yaml.Mark | None = None) -> typing.NoReturn:
        if mark is None:
            mark = self.peek_event().start_mark
        raise ConfigError(self.source, "", f"line {mark.line + 1}: {problem}")

    def _count(self, n: int) -> None:
        self._nodes += n
        if self._nodes > MAX_YAML_NODES:
            self._refuse(f"more than {MAX_YAML_NODES} YAML nodes with aliases expanded")

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        """PyYAML's, counting nodes (an alias counts what it stands for) and depth."""
        if self.check_event(yaml.AliasEvent):
            target = self.anchors.get(self.peek_event().anchor)
            self._count(self._weight.get(id(target), 1))
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            self._refuse(f"YAML nested deeper than {MAX_YAML_DEPTH}")
        before = self._nodes
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        self._count(1)
        self._weight[id(node)] = self._nodes - before
        return node

    def construct_bounded_int(self, node: yaml.ScalarNode) -> int:
        """An integer of at most :data:`MAX_INT_CHARS` characters."""
        if len(node.value) > MAX_INT_CHARS:
            self._refuse(
                f"integer of {len(node.value)} characters (at most {MAX_INT_CHARS})",
                node.start_mark,
            )
        return int(self.construct_yaml_int(node))

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """PyYAML's, but a key given twice in one mapping is refused (PyYAML keeps the last:
        a second ``K_max`` further down a file would silently win). Keys a merge (``<<``)
        brings in may be overridden, as YAML defines."""
        seen: dict[Any, tuple[int, yaml.Mark]] = {}
        for i, (key_node, _) in enumerate(node.value):
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                j, first = seen.setdefault(key, (i, key_node.start_mark))
            except TypeError:  # (unhashable: PyYAML refuses it below)
                continue
            if j != i:
                self._refuse(
                    f"key {key!r} given twice in one mapping (first at line {first.line + 1})",
                    key_node.start_mark,
                )
        return super().construct_mapping(node, deep=deep)


BoundedLoader.add_constructor("tag:yaml.org,2002:int", BoundedLoader.construct_bounded_int)


def load_yaml_text(text: str, source: str) -> Any:
    """One YAML document from ``text`` with :class:`BoundedLoader`; :class:`ConfigError`
    (one line, with the line number) on any failure."""
    loader = BoundedLoader(text, source)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).replace("\n", " ")
        raise ConfigError(source, "", f"{where}invalid YAML: {problem}") from exc
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> Mapping[str, Any]:
    """Read a YAML mapping from ``path``; raise :class:`ConfigError` on any failure.

    Only a regular file of at most :data:`walkerd.io.files.MAX_YAML_BYTES`, UTF-8, is read
    (:func:`walkerd.io.files.read_bounded`); parsing is bounded (:class:`BoundedLoader`)."""
    source = str(path)
    try:
        text = read_bounded(path, MAX_YAML_BYTES, "YAML file")
    except FileError as exc:
        raise ConfigError(source, "", exc.problem) from exc
    data = load_yaml_text(text, source)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, "", f"top level must be a mapping, got {type(data).__name__}")
    return data


def _cross(source: str, key: str, ok: bool, problem: str) -> None:
    if not ok:
        raise ConfigError(source, key, problem)


# ---------------------------------------------------------------------------------------------
# The sections.


@dataclass(frozen=True)
class RobotConfig:
    """Walker parameters of eqs. (4)-(10), Section V values."""

    m: float = bounded(50.0, 0.0, 1000.0, lo_open=True, doc="mass, kg")
    I: float = bounded(
        11.56, 0.0, 1000.0, lo_open=True, doc="yaw inertia about the rear-axle centre, kg m^2"
    )
    r: float = bounded(0.0616, 0.0, 1.0, lo_open=True, doc="wheel radius, m")
    b: float = bounded(0.34, 0.0, 2.0, lo_open=True, doc="half the wheel track, m")


@dataclass(frozen=True)
class ControllerConfig:
    """Algorithm 1 and the trajectory planner (Section IV), Section V values; ``kind`` is the
    controller walker-sim runs (the daemon runs ``flatness`` only)."""

    kind: Literal["flatness", "path_follower"] = bounded(
        "flatness",
        doc="flatness: Algorithm 1 (the daemon's); path_follower: the hybrid bang-bang path "
        "follower (walker-sim only, section path_follower)",
    )
    v_bar: float = bounded(0.3, 0.0, 2.0, lo_open=True, doc="walking speed limit, m/s")
    w_bar: float = bounded(0.2, 0.0, 2.0, lo_open=True, doc="turning speed limit, rad/s")
    F_min: float = bounded(
        0.1,
        0.1,
        100.0,
        doc="minimum push force for guidance, N (at least 0.1: at 0 every reading is a push, "
        "a walker nobody pushes is guided and the no-push runaway monitor never acts)",
    )
    v_min: float = bounded(0.03, 0.0, 1.0, lo_open=True, doc="minimum speed for guidance, m/s")
    Kc: tuple[float, float] = bounded(
        (0.08, 0.08), 0.0, 100.0, lo_open=True, doc="constant damping gains (K_r, K_l), N m s/rad"
    )
    p_min: float = bounded(0.1, 0.0, 0.5, hi_open=True, doc="minimum passive index")
    p_max: float = bounded(0.3, 0.0, 0.5, lo_open=True, doc="maximum passive index")
    beta: float = bounded(0.9, 0.5, 1.0, lo_open=True, hi_open=True, doc="speed-up margin")
    rho_d: float = bounded(0.9, 0.0, 1.0, lo_open=True, hi_open=True, doc="slow-down ratio")
    rho_i: float = bounded(1.1, 1.0, 10.0, lo_open=True, doc="speed-up ratio")
    n_max: int = bounded(100, 1, 1000, doc="maximum scaling iterations")
    alpha: float = bounded(1.0, 0.01, 60.0, doc="time constant of the speed scaling (18), s")
    replan_period_s: float = bounded(0.25, 0.001, 5.0, doc="replan period dt, s")
    window_s: float = bounded(2.0, 0.01, 60.0, doc="look-ahead window of Algorithm 1's tests, s")
    window_samples: int = bounded(41, 2, 1000, doc="samples in the look-ahead window")
    tf_grid: int = bounded(24, 4, 1000, doc="candidates per pass of the t_f search (16)")
    quadrature_nodes: int = bounded(16, 4, 64, doc="Gauss-Legendre nodes for the integral (16)")
    force_filter_s: float = bounded(
        0.35, 0.0, 10.0, doc="time constant of the low-pass on the measured force, s (0: off)"
    )
    K_rate_max: float | None = bounded(
        2.0, 0.0, 1000.0, lo_open=True, doc="largest change of a guiding gain, N m s/rad per s"
    )
    observer_s: float | None = bounded(
        1.5, 0.05, 60.0, doc="time constant of the disturbance observer, s (null: off)"
    )
    observer_max_N: float = bounded(
        60.0, 0.0, 500.0, doc="largest force offset the observer may estimate, N"
    )
    observer_max_Nm: float = bounded(
        15.0, 0.0, 200.0, doc="largest yaw moment the observer may estimate, N m"
    )
    yaw_hold: bool = bounded(True, doc="brake for the heading under a push when there is no plan")
    v_min_kc_ratio: float = bounded(
        0.5,
        0.0,
        1.0,
        hi_open=True,
        doc="guidance starts above min(v_min, this x the Kc equilibrium speed at the force)",
    )


@dataclass(frozen=True)
class PathFollowerConfig:
    """The hybrid bang-bang path follower (:mod:`walkerd.control.path_follower`; docs/
    path-follower.md): on/off brakes steering by the error from the Dubins path."""

    turn_radius_m: float = bounded(
        0.6, 0.0, 100.0, lo_open=True, doc="turning radius with one brake on (sets K_brake), m"
    )
    approach_distance_m: float = bounded(
        0.5, 0.0, 100.0, lo_open=True, doc="beyond this from the path: the approach phase, m"
    )
    follow_distance_m: float = bounded(
        0.3, 0.0, 100.0, lo_open=True, doc="within this from the path: the follow phase, m"
    )
    approach_angle_rad: float = bounded(
        0.6, 0.0, 1.5, lo_open=True, doc="heading towards the path in the approach phase, rad"
    )
    follow_gain_per_m: float = bounded(
        2.0, 0.0, 100.0, lo_open=True, doc="follow phase: wanted heading error atan(-k l), 1/m"
    )
    approach_band_rad: float = bounded(
        0.15, 0.0, 1.5, lo_open=True, doc="hysteresis of the heading error, approach phase, rad"
    )
    follow_band_rad: float = bounded(
        0.08, 0.0, 1.5, lo_open=True, doc="hysteresis of the heading error, follow phase, rad"
    )
    lead_s: float = bounded(
        1.5, 0.0, 10.0, doc="the heading error is predicted this far ahead (yaw inertia), s"
    )
    speed_band_mps: float = bounded(
        0.1, 0.0, 1.0, lo_open=True, doc="speed brake: on above v_bar, off below v_bar - this"
    )
    speed_gain_factor: float = bounded(
        2.0, 1.0, 100.0, doc="both gains times this while the speed brake is on"
    )


@dataclass(frozen=True)
class PathConfig:
    """Dubins waypoints and waypoint switching."""

    turning_radius: float = bounded(2.0, 0.0, 100.0, lo_open=True, doc="Dubins radius, m")
    max_leg_m: float = bounded(
        5.0, 0.5, 1000.0, doc="Dubins segments longer than this are split, m"
    )
    workspace_m: float = bounded(
        1000.0, 1.0, 100_000.0, doc="goals with |x| or |y| beyond this are rejected, m"
    )
    switch_distance_m: float = bounded(
        0.25, 0.0, 10.0, doc="advance to the next waypoint within this, m"
    )
    hold_distance_m: float = bounded(
        0.25, 0.0, 10.0, doc="stop replanning this close to the goal, m"
    )
    goal_tolerance_m: float = bounded(
        0.05, 0.0, 10.0, doc="goal reached when this close to the goal, m"
    )
    goal_gate_m: float = bounded(
        0.25, 0.0, 10.0, doc="past the goal line counts only this close to the goal, m"
    )
    arrival_sigma_m: float = bounded(
        0.12, 0.0, 100.0, doc="reached only with the pose known to this (1 sigma) or better, m"
    )
    reroute: bool = bounded(True, doc="replan the route from the pose when off it")
    max_cross_track_m: float = bounded(
        0.6, 0.01, 100.0, doc="off the route beyond this distance from it, m"
    )
    max_heading_error_rad: float = bounded(
        1.2, 0.05, math.pi, doc="off the route beyond this angle to the target's bearing, rad"
    )
    reroute_interval_s: float = bounded(2.0, 0.0, 600.0, doc="at most one reroute this often, s")


@dataclass(frozen=True)
class CalibrationConfig:
    """The walker as measured (``walker-identify --calibrate`` writes this section): effective
    wheel radii and half track for the odometry, each brake's torque per commanded gain."""

    r_r: float | None = bounded(
        None, 0.0, 1.0, lo_open=True, doc="effective right wheel radius, m (null: robot.r)"
    )
    r_l: float | None = bounded(
        None, 0.0, 1.0, lo_open=True, doc="effective left wheel radius, m (null: robot.r)"
    )
    b: float | None = bounded(
        None, 0.0, 2.0, lo_open=True, doc="effective half track, m (null: robot.b)"
    )
    brake_gain_r: float = bounded(
        1.0, 0.05, 20.0, doc="right brake torque per commanded gain / nominal"
    )
    brake_gain_l: float = bounded(
        1.0, 0.05, 20.0, doc="left brake torque per commanded gain / nominal"
    )
    brake_lag_s: float = bounded(0.0, 0.0, 5.0, doc="brake servo time constant, s")


@dataclass(frozen=True)
class EstimatorConfig:
    """The pose estimate: wheel odometry fused with the gyro and pose fixes
    (:mod:`walkerd.control.fusion`)."""

    gyro_noise_radps: float = bounded(
        0.005, 0.0, 1.0, lo_open=True, doc="gyro white noise per sample, rad/s (1 sigma)"
    )
    gyro_bias_sigma_radps: float = bounded(
        0.01, 0.0, 1.0, lo_open=True, doc="gyro bias before it is learnt, rad/s (1 sigma)"
    )
    gyro_bias_walk_radps2: float = bounded(
        1e-5, 0.0, 1.0, doc="gyro bias random walk, rad/s per sqrt(s)"
    )
    still_s: float = bounded(
        0.5, 0.05, 60.0, doc="both wheels standing this long: the gyro bias is learnt, s"
    )
    odometry_scale_sigma: float = bounded(
        0.01, 0.0, 1.0, lo_open=True, doc="relative error of the odometry's distance (1 sigma)"
    )
    odometry_yaw_sigma_radpm: float = bounded(
        0.02, 0.0, 10.0, lo_open=True, doc="heading error per metre of odometry alone, rad/m"
    )
    fix_gate: float = bounded(
        16.27, 0.1, 1000.0, doc="a pose fix beyond this Mahalanobis distance^2 is rejected"
    )


@dataclass(frozen=True)
class BrakeConfig:
    """The brake actuators' limits, wheel side."""

    K_max: float = bounded(5.0, 0.0, 100.0, lo_open=True, doc="largest gain, N m s/rad")
    torque_max_Nm: float = bounded(
        12.0, 0.0, 1000.0, lo_open=True, doc="largest brake torque at the wheel, N m"
    )
    gear_ratio: float = bounded(
        2.5, 0.0, 100.0, lo_open=True, doc="wheel turns per servo turn reciprocal (servo:wheel)"
    )


@dataclass(frozen=True)
class BusConfig:
    """The CAN bus, as python-can names it (nothing is read from python-can's own config)."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = bounded(500_000, 10_000, 1_000_000, doc="bit/s (set up outside walkerd)")


@dataclass(frozen=True)
class DaemonConfig:
    """The real-time loop, its watchdogs and its interfaces."""

    tick_period_s: float = bounded(0.01, 0.001, 1.0, doc="loop period, s")
    replan_budget_s: float = bounded(
        0.005, 0.0001, 1.0, doc="CPU time a replan may take, s; over it: last plan"
    )
    fault_clear_s: float = bounded(
        1.0, 0.1, 600.0, doc="a fault latches until inputs are healthy this long, s"
    )
    max_plan_age_s: float = bounded(
        1.0, 0.001, 60.0, doc="a held plan older than this is not used (Kc), s"
    )
    max_wheel_speed_mps: float = bounded(
        2.0, 0.1, 20.0, doc="an encoder step implying a faster wheel (ground) is not motion, m/s"
    )
    max_wheel_accel_mps2: float = bounded(
        10.0, 0.5, 200.0, doc="nor one implying a wheel accelerating faster (at the ground), m/s^2"
    )
    max_wheel_speed_rad_s: float | None = bounded(
        None, 0.0, 1e6, doc="deprecated, ignored (max_wheel_speed_mps): older configs load"
    )
    rebase_frames: int = bounded(
        10, 2, 1000, doc="implausible encoder frames agreeing with each other: the new baseline"
    )
    max_pivot_rad: float = bounded(
        0.5, 0.01, 6.3, doc="a wheel standing while the other turns more than this pivot: stuck"
    )
    repeat_window_frames: int = bounded(
        20, 2, 1000, doc="frames of a message over which repeated counters are counted"
    )
    max_repeated_frames: int = bounded(
        2, 0, 999, doc="more repeated counters in that window: a second sender"
    )
    max_lost_frames: int = bounded(
        3, 0, 12, doc="frames a counter may skip before it is an E2E error"
    )
    status_period_s: float = bounded(0.1, 0.01, 10.0, doc="ControllerStatus period, s")
    heartbeat_period_s: float = bounded(0.1, 0.01, 10.0, doc="Heartbeat_PC period, s")
    health_period_s: float = bounded(10.0, 0.1, 3600.0, doc="health log line period, s")
    speed_window_frames: int = bounded(
        4, 1, 50, doc="encoder frames over which v and w are estimated"
    )
    brake_mismatch_s: float = bounded(
        0.1, 0.02, 10.0, doc="the brake node's report may disagree with the command this long, s"
    )
    brake_torque_tol_Nm: float = bounded(
        1.0, 0.01, 40.0, doc="reported torque off K * wheel speed by more: a disagreement, N m"
    )
    control_socket: str | None = "/run/walkerd/control.sock"
    record: str | None = None  # tick recording (JSON lines), opt-in
    record_max_bytes: int = bounded(
        64 * 1024 * 1024, 64 * 1024, 1 << 40, doc="a recording file is rotated at this size, B"
    )
    record_files: int = bounded(
        8, 1, 1000, doc="recording files kept (with restarts and rotations); older are removed"
    )
    state_dir: str | None = bounded(
        None, doc="directory of the pose snapshot (resume after a restart); null: none"
    )
    state_period_s: float = bounded(0.5, 0.01, 60.0, doc="period of the pose snapshot, s")
    resume_max_age_s: float = bounded(
        30.0, 0.0, 3600.0, doc="an older snapshot is not resumed from (standby), s"
    )
    resume_max_speed_mps: float = bounded(
        1.5, 0.0, 10.0, doc="the mean speed the first encoder frame after a resume may imply, m/s"
    )
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # odometry origin (x m, y m, rad)
    goal: tuple[float, float, float] | None = None  # goal pose at start-up (x m, y m, theta rad)
    log_format: Literal["json", "console"] = "json"
    log_priority_prefix: Literal["auto", "always", "never"] = bounded(
        "auto", doc="<N> syslog priority before each line; auto: when stdout is the journal"
    )
    control_group: str | None = bounded(
        None, doc="group (name or gid) allowed on the control socket besides root and our uid"
    )
    lock_memory: Literal["off", "try", "required"] = bounded(
        "try", doc="mlockall at start-up; try: a failure is a warning; required: exit 2"
    )
    gc_young_every_ticks: int = bounded(
        100, 0, 100_000, doc="gc.collect(0) between ticks every this many; 0: automatic gc"
    )
    gc_full_period_s: float = bounded(
        10.0, 0.1, 3600.0, doc="a full gc.collect() between ticks this often, s"
    )


@dataclass(frozen=True)
class MonitorConfig:
    """The physical safety monitors (ISO 13482 speed control; ``limit_speed`` in
    :mod:`walkerd.daemon.tick`): overspeed, and moving without a push. Both raise the
    damping, equally on both wheels, towards ``brake.K_max``."""

    enabled: bool = True
    overspeed_factor: float = bounded(
        1.5, 1.0, 10.0, lo_open=True, doc="speed limit as a multiple of controller.v_bar"
    )
    overspeed_band_mps: float = bounded(
        1.0, 0.01, 10.0, doc="excess over the speed limit at which the gains reach K_max, m/s"
    )
    release_rise_mps: float = bounded(
        0.02, 0.001, 1.0, doc="speed gained since the push ended that is a runaway, m/s"
    )
    release_speed_mps: float = bounded(
        0.05, 0.001, 1.0, doc="moving without push: above this speed, m/s ..."
    )
    release_time_s: float = bounded(5.0, 0.1, 60.0, doc="... for longer than this is a runaway, s")
    ramp_s: float = bounded(
        0.5, 0.0, 10.0, doc="the monitor's gain moves by at most K_max in this time, s"
    )
    quiet_s: float = bounded(
        1.0, 0.0, 60.0, doc="an episode (one warning) ends after this long without acting, s"
    )


@dataclass(frozen=True)
class WalkerConfig:
    """The whole configuration (``config/walkerd.yaml``)."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    path_follower: PathFollowerConfig = field(default_factory=PathFollowerConfig)
    path: PathConfig = field(default_factory=PathConfig)
    brake: BrakeConfig = field(default_factory=BrakeConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)


def _validate_monitor(cfg: WalkerConfig, source: str) -> None:
    """The monitors must not call ordinary coasting a runaway: on level ground, ``Kc`` brings
    the walker from the speed limit down to ``release_speed_mps`` in ``tau ln(limit /
    release_speed)`` with ``tau = m r^2 / (Kc_r + Kc_l)``; ``release_time_s`` must be longer."""
    mon, c, rb = cfg.monitor, cfg.controller, cfg.robot
    limit = mon.overspeed_factor * c.v_bar
    tau = rb.m * rb.r**2 / (c.Kc[0] + c.Kc[1])
    coast = tau * math.log(max(limit / mon.release_speed_mps, 1.0))
    _cross(
        source,
        "monitor.release_time_s",
        mon.release_time_s > coast,
        f"must exceed the coast-down time on Kc from the speed limit ({limit:.3g} m/s) to "
        f"release_speed_mps, {coast:.3g} s, got {mon.release_time_s}",
    )
    d = cfg.daemon
    full = limit + mon.overspeed_band_mps  # (the monitors' damping at K_max from this speed)
    _cross(
        source,
        "daemon.max_wheel_speed_mps",
        d.max_wheel_speed_mps > full,
        f"must exceed the speed at which the overspeed monitor reaches K_max ({full:.3g} m/s: "
        f"its limit {limit:.3g} m/s plus monitor.overspeed_band_mps): a speed it is to brake "
        f"would be taken for an impossible encoder step, a fault, got {d.max_wheel_speed_mps}",
    )
    _cross(
        source,
        "daemon.max_repeated_frames",
        d.max_repeated_frames < d.repeat_window_frames,
        f"must be below daemon.repeat_window_frames ({d.repeat_window_frames}): more repeated "
        f"frames than the window holds never happen, and a second sender would never be seen, "
        f"got {d.max_repeated_frames}",
    )


KC_MAX_RATIO = 1.1
"""The safe state must not steer: ``max(Kc) / min(Kc)`` at most this (10 %, for wheels whose
brakes differ a little). Unequal gains turn the walker (``I w' = b (T_l - T_r)``)."""
KC_MAX_COAST_M = 1.0
"""The safe state must stop the walker: released at ``v_bar``, on ``Kc`` alone (no friction,
level floor) it coasts ``v_bar m r^2 / (Kc_r + Kc_l)``, at most this (Section V: 0.36 m)."""
TIMEOUT_MARGIN = 2.0
"""The status and heartbeat periods are at most their receivers' timeout (walker.dbc)
divided by this: one late period must not trip the receiver's timeout."""
TICK_MARGIN = 1.25
"""The tick is at most ``BrakeCommand``'s timeout divided by this: a tick may be a quarter
period late before the brake node falls back (to Kc, by itself: safe, but not guiding). A
slow machine (the SocketCAN guest, 40 ms) still fits under the 50 ms timeout."""
MAX_HEADING_RAD = 2.0 * math.pi
"""A configured heading is within one turn either way."""


def validate(cfg: WalkerConfig, source: str) -> WalkerConfig:
    """Cross-field checks: the safety-relevant relations between keys and with walker.dbc's
    periods, timeouts and signal ranges (docs/paper-notes.md: the turning-radius bounds).
    Each failure is a :class:`ConfigError` naming the file, the key and the problem."""
    _validate_model(cfg, source)
    _validate_safe_state(cfg, source)
    _validate_timing(cfg, source)
    _validate_poses(cfg, source)
    _cross(
        source,
        "bus.interface",
        cfg.bus.interface != "udp_multicast",
        "udp_multicast is not allowed: its traffic leaves the machine",
    )
    _validate_monitor(cfg, source)
    if cfg.controller.kind == "path_follower":  # (else checked where one is built)
        validate_path_follower(cfg, source)
    return cfg


def validate_path_follower(cfg: WalkerConfig, source: str) -> None:
    """The path follower's phases nest (``follow_distance_m < approach_distance_m``: the phase
    switch has hysteresis), and one brake on turns the walker at ``turn_radius_m`` with a gain
    within ``brake.K_max``: ``K_brake = Kc (R + b) / (R - b)`` needs ``R > b``, and ``R`` at
    most the route's ``path.turning_radius`` (else it cannot follow its arcs). The speed
    brake releases below ``v_bar - speed_band_mps``, a speed the walker must reach while guided
    (above ``controller.v_min``): a wider band would latch it on. Checked on loading a config
    whose ``controller.kind`` is the path follower, and wherever one is built (a scenario's
    ``controller.kind``): a flatness config is not refused for a follower it does not run
    (a sweep of ``controller.v_bar`` or ``Kc``)."""
    pf, b, c = cfg.path_follower, cfg.robot.b, cfg.controller
    _cross(
        source,
        "path_follower.speed_band_mps",
        c.v_min < c.v_bar - pf.speed_band_mps,
        f"must be below controller.v_bar - controller.v_min ({c.v_bar - c.v_min:.6g} m/s: "
        f"the speed brake releases below v_bar - this, and guides above v_min), "
        f"got {pf.speed_band_mps}",
    )
    _cross(
        source,
        "path_follower.follow_distance_m",
        pf.follow_distance_m < pf.approach_distance_m,
        f"must be below approach_distance_m ({pf.approach_distance_m}), got {pf.follow_distance_m}",
    )
    _cross(
        source,
        "path_follower.turn_radius_m",
        pf.turn_radius_m > b,
        f"must exceed the half track robot.b ({b} m), got {pf.turn_radius_m}",
    )
    _cross(
        source,
        "path_follower.turn_radius_m",
        pf.turn_radius_m <= cfg.path.turning_radius,
        f"must be at most path.turning_radius ({cfg.path.turning_radius} m: the follower turns "
        f"no tighter than this with one brake on, and could not follow the route's arcs), "
        f"got {pf.turn_radius_m}",
    )
    if pf.turn_radius_m > b:
        k = max(cfg.controller.Kc) * (pf.turn_radius_m + b) / (pf.turn_radius_m - b)
        _cross(
            source,
            "path_follower.turn_radius_m",
            k <= cfg.brake.K_max,
            f"needs K_brake = Kc (R + b) / (R - b) = {k:.3g}, above brake.K_max "
            f"({cfg.brake.K_max}), got {pf.turn_radius_m}",
        )


def _validate_model(cfg: WalkerConfig, source: str) -> None:
    """The planner's own bounds: ``p_min < p_max``, ``v_min < v_bar``, the turning radius."""
    c, rb, p = cfg.controller, cfg.robot, cfg.path
    _cross(
        source,
        "controller.p_max",
        c.p_min < c.p_max,
        f"p_min ({c.p_min}) must be below p_max ({c.p_max})",
    )
    k_bound = rb.m * rb.b / rb.I
    _cross(
        source,
        "path.turning_radius",
        p.turning_radius > 1.0 / k_bound,
        f"must exceed I / (m b) = {1.0 / k_bound:.3f} m (m b - I |k| > 0), got {p.turning_radius}",
    )
    _cross(
        source,
        "path.turning_radius",
        p.turning_radius >= c.v_bar / c.w_bar - 1e-12,
        f"must be at least v_bar / w_bar = {c.v_bar / c.w_bar:.3f} m, got {p.turning_radius}",
    )
    _cross(
        source,
        "controller.v_min",
        c.v_min < c.v_bar,
        f"v_min ({c.v_min}) must be below v_bar ({c.v_bar})",
    )


def _validate_safe_state(cfg: WalkerConfig, source: str) -> None:
    """``Kc`` is a safe state (within ``K_max``, symmetric, damping enough, not saturated),
    and the brake limits fit what ``BrakeCommand`` carries (walker.dbc)."""
    c, rb, br = cfg.controller, cfg.robot, cfg.brake
    kc = list(c.Kc)
    _cross(
        source,
        "controller.Kc",
        max(c.Kc) <= br.K_max,
        f"Kc {kc} must not exceed brake.K_max ({br.K_max})",
    )
    ratio = max(c.Kc) / min(c.Kc)
    _cross(
        source,
        "controller.Kc",
        ratio <= KC_MAX_RATIO,
        f"Kc {kc} is asymmetric (ratio {ratio:.3g}, at most {KC_MAX_RATIO}): the safe state "
        "would steer the walker",
    )
    coast = c.v_bar * rb.m * rb.r**2 / sum(c.Kc)
    _cross(
        source,
        "controller.Kc",
        coast <= KC_MAX_COAST_M,
        f"Kc {kc} damps too little: released at v_bar the walker would coast {coast:.3g} m "
        f"on it (v_bar m r^2 / (Kc_r + Kc_l), at most {KC_MAX_COAST_M} m)",
    )
    omega = 2.0 * c.v_bar / rb.r
    _cross(
        source,
        "brake.torque_max_Nm",
        max(c.Kc) * omega <= br.torque_max_Nm,
        f"must hold Kc's torque at twice v_bar ({max(c.Kc) * omega:.3g} N m): the safe state "
        f"would saturate, got {br.torque_max_Nm}",
    )
    cmd = _protocol().message("BrakeCommand")
    k_wire, tq_wire = cmd.signal("K_r").maximum, cmd.signal("torque_limit").maximum
    _cross(
        source,
        "brake.K_max",
        br.K_max <= k_wire,
        f"must not exceed what BrakeCommand carries ({k_wire} N m s/rad), got {br.K_max}",
    )
    _cross(
        source,
        "brake.torque_max_Nm",
        br.torque_max_Nm <= tq_wire,
        f"must not exceed what BrakeCommand carries ({tq_wire} N m), got {br.torque_max_Nm}",
    )


def _protocol() -> Any:
    """walker.dbc (loaded once), for its periods, timeouts and signal ranges."""
    from firmware_protocol import load as load_protocol

    return load_protocol()


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:g} ms"


def _validate_timing(cfg: WalkerConfig, source: str) -> None:
    """The daemon's periods against walker.dbc's timeouts, and against each other."""
    c, d = cfg.controller, cfg.daemon
    proto = _protocol()
    brake_to = proto.message("BrakeCommand").timeout_s
    # The inputs the daemon watches: cyclic messages to the PC other than the heartbeats
    # (staleness is checked at each tick, so a tick above an input's timeout delays its
    # detection by at most that tick).
    inputs = [
        m
        for m in proto.messages
        if "PC" in m.receivers and m.timeout is not None and not m.name.startswith("Heartbeat_")
    ]
    slowest = max(inputs, key=lambda m: m.timeout_s)
    tick = d.tick_period_s
    _cross(
        source,
        "daemon.tick_period_s",
        tick <= brake_to / TICK_MARGIN,
        f"must be at most {_ms(brake_to / TICK_MARGIN)}, 1/{TICK_MARGIN:g} of "
        f"BrakeCommand's timeout ({_ms(brake_to)}, walker.dbc): a late tick would let the "
        f"brake node fall back, got {tick}",
    )
    for key, name, period in (
        ("daemon.status_period_s", "ControllerStatus", d.status_period_s),
        ("daemon.heartbeat_period_s", "Heartbeat_PC", d.heartbeat_period_s),
    ):
        to = proto.message(name).timeout_s
        _cross(
            source,
            key,
            tick <= period <= to / TIMEOUT_MARGIN,
            f"must be between daemon.tick_period_s ({tick}) and {_ms(to / TIMEOUT_MARGIN)}, "
            f"1/{TIMEOUT_MARGIN:g} of {name}'s timeout ({_ms(to)}, walker.dbc), got {period}",
        )
    _cross(
        source,
        "daemon.replan_budget_s",
        d.replan_budget_s < tick,
        f"must be below daemon.tick_period_s ({tick}), got {d.replan_budget_s}",
    )
    _cross(
        source,
        "controller.replan_period_s",
        c.replan_period_s >= tick,
        f"must be at least daemon.tick_period_s ({tick}), got {c.replan_period_s}",
    )
    _validate_plan_age(cfg, source)
    clear = slowest.timeout_s + tick
    _cross(
        source,
        "daemon.fault_clear_s",
        d.fault_clear_s >= clear,
        f"must be at least the longest input timeout ({slowest.name}, "
        f"{_ms(slowest.timeout_s)}, walker.dbc) plus a tick, {clear:g} s: a fault must not clear"
        f" before a silent input is seen, got {d.fault_clear_s}",
    )


def _validate_plan_age(cfg: WalkerConfig, source: str) -> None:
    """A held plan is used between replans, and only over the window Algorithm 1 tested."""
    c, d = cfg.controller, cfg.daemon
    _cross(
        source,
        "daemon.max_plan_age_s",
        d.max_plan_age_s >= c.replan_period_s,
        f"must be at least controller.replan_period_s ({c.replan_period_s}), "
        f"got {d.max_plan_age_s}",
    )
    _cross(
        source,
        "daemon.max_plan_age_s",
        d.max_plan_age_s <= c.window_s,
        f"must be at most controller.window_s ({c.window_s}), the span over which Algorithm 1 "
        f"tested the plan, got {d.max_plan_age_s}",
    )


def _validate_poses(cfg: WalkerConfig, source: str) -> None:
    """``daemon.start_pose`` and ``daemon.goal``: finite, within ``path.workspace_m``, headings
    within one turn."""
    d, ws = cfg.daemon, cfg.path.workspace_m
    for key, pose in (("daemon.start_pose", d.start_pose), ("daemon.goal", d.goal)):
        if pose is None:
            continue
        _cross(source, key, all(map(math.isfinite, pose)), f"must be finite, got {list(pose)}")
        _cross(
            source,
            key,
            max(abs(pose[0]), abs(pose[1])) <= ws,
            f"{list(pose)} is outside the workspace: |x| and |y| must be at most "
            f"path.workspace_m ({ws} m)",
        )
        _cross(
            source,
            key,
            abs(pose[2]) <= MAX_HEADING_RAD,
            f"heading {pose[2]} rad must be within one turn (|theta| <= 2 pi)",
        )


def load_config(path: str | Path | None = None) -> WalkerConfig:
    """Load and validate a :class:`WalkerConfig`; ``None`` gives the built-in defaults."""
    if path is None:
        return validate(WalkerConfig(), "<defaults>")
    source = str(path)
    return validate(build(WalkerConfig, read_yaml(path), source), source)


# ---------------------------------------------------------------------------------------------
# Configs as data: flatten to dotted keys, override by dotted key, diff, dump as YAML. Every
# changed config goes back through build() and validate(), so a written file is one walkerd accepts.


def as_dict(cfg: WalkerConfig) -> dict[str, Any]:
    """Plain nested mapping (tuples as lists), as a YAML file holds it."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return v

    return plain(dataclasses.asdict(cfg))


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def from_dict(data: Mapping[str, Any], source: str) -> WalkerConfig:
    return validate(build(WalkerConfig, data, source), source)


def override(
    cfg: WalkerConfig, changes: Mapping[str, Any], source: str = "<overrides>"
) -> WalkerConfig:
    """``cfg`` with dotted keys (``controller.v_bar``) set; validated. Raises ConfigError."""
    data = as_dict(cfg)
    for key, value in changes.items():
        parts = key.split(".")
        node: Any = data
        for p in parts[:-1]:
            if not isinstance(node, dict) or p not in node:
                raise ConfigError(source, key, "unknown key")
            node = node[p]
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ConfigError(source, key, "unknown key")
        node[parts[-1]] = value
    return from_dict(data, source)


def diff(a: WalkerConfig, b: WalkerConfig) -> list[tuple[str, Any, Any]]:
    """``(dotted key, value in a, value in b)`` for every key that differs."""
    fa, fb = flatten(as_dict(a)), flatten(as_dict(b))
    return [(k, fa[k], fb[k]) for k in fa if fa[k] != fb[k]]


def to_yaml(cfg: WalkerConfig, header: str = "") -> str:
    """The whole config as YAML, every key explicit."""
    text = yaml.safe_dump(as_dict(cfg), sort_keys=False, default_flow_style=None)
    lines = "".join(f"# {h}\n" if h else "#\n" for h in header.splitlines())
    return lines + text


def parse_value(text: str) -> Any:
    """A command-line value as YAML (``0.25``, ``[0.1, 0.1]``, ``null``, ``vcan0``)."""
    loader = BoundedLoader(text, "<command line>")
    try:
        return loader.get_single_data()
    except yaml.YAMLError:
        return text  # not YAML: the text itself (a bound exceeded is a ConfigError)
    finally:
        loader.dispose()
