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
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar, cast

import yaml

from walkerd.errors import WalkerdError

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


def _check_range(value: float, meta: Mapping[str, Any]) -> str | None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not math.isfinite(value):
        return f"must be finite, got {value!r}"
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        return f"must be {'>' if meta.get('lo_open') else '>='} {lo}, got {value!r}"
    if hi is not None and (value > hi or (meta.get("hi_open") and value == hi)):
        return f"must be {'<' if meta.get('hi_open') else '<='} {hi}, got {value!r}"
    return None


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
            raise ConfigError(source, key, f"must be one of {list(choices)}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"must be an integer, got {value!r}")
        problem = _check_range(float(value), meta)
        if problem:
            raise ConfigError(source, key, problem)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f"must be a number, got {value!r}")
        problem = _check_range(float(value), meta)
        if problem:
            raise ConfigError(source, key, problem)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config annotation {tp!r} at {key}")  # a programming error


def build(cls: type[T], data: Mapping[str, Any], source: str, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``; raise :class:`ConfigError`."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            where = f"{prefix}.{k}" if prefix else str(k)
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


def read_yaml(path: str | Path) -> Mapping[str, Any]:
    """Read a YAML mapping from ``path``; raise :class:`ConfigError` on any failure."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read file: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        raise ConfigError(
            source, "", f"{where}invalid YAML: {getattr(exc, 'problem', None) or exc}"
        ) from exc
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
    """Algorithm 1 and the trajectory planner (Section IV), Section V values."""

    v_bar: float = bounded(0.3, 0.0, 2.0, lo_open=True, doc="walking speed limit, m/s")
    w_bar: float = bounded(0.2, 0.0, 2.0, lo_open=True, doc="turning speed limit, rad/s")
    F_min: float = bounded(0.1, 0.0, 100.0, doc="minimum push force for guidance, N")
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
    max_wheel_speed_rad_s: float = bounded(
        100.0, 1.0, 10_000.0, doc="an encoder step implying more is invalid"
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
    control_socket: str | None = "/run/walkerd/control.sock"
    record: str | None = None  # tick recording (JSON lines), opt-in
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # odometry origin (x m, y m, rad)
    goal: tuple[float, float, float] | None = None  # goal pose at start-up (x m, y m, theta rad)
    log_format: Literal["json", "console"] = "json"


@dataclass(frozen=True)
class WalkerConfig:
    """The whole configuration (``config/walkerd.yaml``)."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    path: PathConfig = field(default_factory=PathConfig)
    brake: BrakeConfig = field(default_factory=BrakeConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)


def validate(cfg: WalkerConfig, source: str) -> WalkerConfig:
    """Cross-field checks (docs/paper-notes.md: the turning-radius bounds)."""
    c, rb, p, br = cfg.controller, cfg.robot, cfg.path, cfg.brake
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
        "controller.Kc",
        max(c.Kc) <= br.K_max,
        f"Kc {list(c.Kc)} must not exceed brake.K_max ({br.K_max})",
    )
    _cross(
        source,
        "controller.v_min",
        c.v_min < c.v_bar,
        f"v_min ({c.v_min}) must be below v_bar ({c.v_bar})",
    )
    # What the brake command can carry (walker.dbc): a gain or limit beyond it cannot be sent.
    from firmware_protocol import load as load_protocol

    cmd = load_protocol().message("BrakeCommand")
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
    d = cfg.daemon
    _cross(
        source,
        "daemon.max_plan_age_s",
        d.max_plan_age_s >= c.replan_period_s,
        f"must be at least controller.replan_period_s ({c.replan_period_s}), "
        f"got {d.max_plan_age_s}",
    )
    _cross(
        source,
        "daemon.replan_budget_s",
        d.replan_budget_s < d.tick_period_s,
        f"must be below daemon.tick_period_s ({d.tick_period_s}), got {d.replan_budget_s}",
    )
    _cross(
        source,
        "bus.interface",
        cfg.bus.interface != "udp_multicast",
        "udp_multicast is not allowed: its traffic leaves the machine",
    )
    return cfg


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
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text
