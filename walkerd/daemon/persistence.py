"""The pose across restarts: the snapshot of the daemon's state, and the state a restart
resumes with. Pure (JSON text in and out): the loop reads and writes the file
(:class:`walkerd.io.atomic.DurableFile`) and passes the clocks in.

**The snapshot** (``<daemon.state_dir>/pose.json``, at most :data:`MAX_BYTES`): the format,
the config's fingerprint (:func:`fingerprint`), the wall-clock time (s since the epoch) and
the loop's monotonic time (s) it was taken at, the pose estimate (x m, y m, theta rad) with
the encoder counts it was integrated up to, whether it is uncertain, the goal, the route
(at most :data:`MAX_ROUTE` waypoints, else ``null``: replanned on resume) and the waypoint
index. The speeds and the wheel angles are not kept: only count differences matter, and a
resumed walker starts from rest. Taken every ``daemon.state_period_s`` once the odometry
runs (never before: a restart that has not seen the encoder yet leaves the last snapshot
as it is).

**Resuming** (:func:`resume`, at the loop's start):

- no snapshot: a first start, from ``daemon.start_pose`` and ``daemon.goal`` as before;
- a valid one, of this config, at most ``daemon.resume_max_age_s`` old: the saved pose,
  goal and route, marked uncertain (``pose_uncertain``), logged ``resumed``;
- otherwise (unreadable, corrupt, another config, too old, from the future), if it had a
  goal or cannot tell: no goal, mode STANDBY with reason POSE_UNKNOWN until a new goal is
  given, logged ``resume_refused`` with why; a stale snapshot without a goal: a first start.

**The age** is the larger of the wall-clock age and the monotonic age: the monotonic clock
is exact within a boot and meaningless across one (a negative monotonic age means a reboot:
then the wall clock alone); the wall clock can be set or stepped. Taking the larger errs
only towards standing by. A wall-clock age below ``-WALL_SLACK_S`` (the clock went back)
refuses.

**The encoder counts across the restart.** The encoder node keeps counting while walkerd
is down (its counts are absolute, modulo 2^24), and the user may push the walker on the
brake node's fallback damping meanwhile: the first encoder frame after a resume is
integrated as one step from the saved counts (exact in heading; the chord of a constant
curvature arc in position) if that step is plausible: its larger wheel's rim distance at
most ``daemon.resume_max_speed_mps`` times the time since the snapshot (a walker pushed,
not carried; 2^23 counts, 790 m, are far beyond, so the count's wrap is never ambiguous).
Otherwise (the node restarted and its counts reset, the walker was carried) the step is not
motion: the saved pose is kept with the new counts as the reference, logged. Either way the
pose stays uncertain: an encoder node reset to counts near the saved ones, or wheels that
turned off the ground, cannot be told from motion.

**The whole state** (:func:`checkpoint`, :func:`from_checkpoint`): a tick recording file
that a rotation starts holds it in its header, so that it replays on its own.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import enum
import hashlib
import json
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from walkerd.config import WalkerConfig, as_dict
from walkerd.control.guidance import GuidanceState
from walkerd.daemon.env import Env
from walkerd.daemon.tick import DaemonState, ResumePoint, in_workspace

FORMAT = 1
FILE_NAME = "pose.json"
"""The snapshot's file in ``daemon.state_dir``."""
MAX_ROUTE = 64
"""Waypoints a snapshot keeps (more: only the goal, and the route is replanned on resume)."""
MAX_BYTES = 16 * 1024
"""A snapshot file larger than this is not read (it cannot be one: at most ~6 KiB)."""
WALL_SLACK_S = 1.0
"""A wall-clock age down to this far below zero is taken as zero (s): clock granularity."""
COUNTS_LIMIT = 1 << 23
"""The encoder counts' range, +-2^23 (walker.dbc: 24-bit signed)."""

Pose = tuple[float, float, float]


SnapshotError = ValueError
"""A snapshot's text is not a valid snapshot (``str()``: one line, why). Internal (a plain
ValueError): the loop turns it into a refused resume, never into an error of the daemon;
replay into a RecordingError."""


@dataclass(frozen=True)
class Snapshot:
    """What a restart resumes from (see the module's docstring)."""

    config: str
    wall_s: float
    mono_s: float
    pose: Pose
    counts: tuple[int, int]
    pose_uncertain: bool
    pose_unknown: bool
    goal: Pose | None
    route: tuple[Pose, ...] | None
    index: int
    reached: bool
    gyro_bias: tuple[float, float] | None = None  # the gyro's bias and its 1 sigma, rad/s


@dataclass(frozen=True)
class Resumption:
    """The state a start begins with, what to log about it, and what a recording's header
    needs to begin the same way (``header``: merged into it; empty for a first start)."""

    state: DaemonState | None  # None: the loop keeps the state it has (a first start)
    event: str
    fields: dict[str, Any]
    header: dict[str, Any] = field(default_factory=dict)


def fingerprint(cfg: WalkerConfig, env: Env) -> str:
    """What gives a pose and a route their meaning: the robot (odometry), the path section
    (the route), the odometry's origin and the encoder's counts per revolution."""
    d = as_dict(cfg)
    basis = {
        "robot": d["robot"],
        "path": d["path"],
        "start_pose": d["daemon"]["start_pose"],
        "counts_per_rev": env.encoders.counts_per_rev,
    }
    text = json.dumps(basis, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# -- taking and writing -----------------------------------------------------------------------


def take(s: DaemonState, config: str, mono_s: float, wall_s: float) -> Snapshot | None:
    """The snapshot of ``s`` at monotonic time ``mono_s`` and wall time ``wall_s`` (s);
    ``None`` while there is no pose to keep (no encoder frame since the start)."""
    est = s.estimate
    if est is None or s.resume is not None:
        return None
    x = est.state()  # (the fused pose when there is one)
    route = s.guidance.route
    f = est.fused
    bias = None if f is None else (f.pose.bias, math.sqrt(max(f.pose.bias_var, 0.0)))
    return Snapshot(
        config=config,
        wall_s=wall_s,
        mono_s=mono_s,
        pose=(x.x, x.y, x.theta),
        gyro_bias=bias,
        counts=est.counts,
        pose_uncertain=s.pose_uncertain,
        pose_unknown=s.pose_unknown,
        goal=s.goal,
        route=route if route and len(route) <= MAX_ROUTE else None,
        index=s.guidance.index,
        reached=s.guidance.reached,
    )


def as_record(snap: Snapshot) -> dict[str, Any]:
    """The snapshot as plain JSON data."""
    return {
        "walkerd_state": FORMAT,
        "config": snap.config,
        "wall_s": snap.wall_s,
        "mono_s": snap.mono_s,
        "pose": list(snap.pose),
        "counts": list(snap.counts),
        "pose_uncertain": snap.pose_uncertain,
        "pose_unknown": snap.pose_unknown,
        "goal": list(snap.goal) if snap.goal is not None else None,
        "route": [list(p) for p in snap.route] if snap.route is not None else None,
        "index": snap.index,
        "reached": snap.reached,
        "gyro_bias": list(snap.gyro_bias) if snap.gyro_bias is not None else None,
    }


def encode(snap: Snapshot) -> bytes:
    """The snapshot file's bytes (strict JSON: a non-finite number raises ValueError)."""
    return (json.dumps(as_record(snap), allow_nan=False) + "\n").encode()


# -- reading ----------------------------------------------------------------------------------


def _number(d: Mapping[str, Any], key: str) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise SnapshotError(f"{key}: not a finite number")
    try:
        x = float(v)  # an int too large for a float (10**400) overflows here
    except OverflowError:
        raise SnapshotError(f"{key}: not a finite number") from None
    if not math.isfinite(x):
        raise SnapshotError(f"{key}: not a finite number")
    return x


def _flag(d: Mapping[str, Any], key: str) -> bool:
    v = d.get(key)
    if not isinstance(v, bool):
        raise SnapshotError(f"{key}: not true or false")
    return v


def _pose(v: Any, key: str) -> Pose:
    if not isinstance(v, list) or len(v) != 3:
        raise SnapshotError(f"{key}: not a pose of three numbers")
    x, y, th = (_number({key: c}, key) for c in v)
    return (x, y, th)


def _counts(v: Any) -> tuple[int, int]:
    ok = isinstance(v, list) and len(v) == 2
    if not ok or not all(
        isinstance(c, int) and not isinstance(c, bool) and -COUNTS_LIMIT <= c < COUNTS_LIMIT
        for c in v
    ):
        raise SnapshotError("counts: not two encoder counts")
    return (v[0], v[1])


def _route(v: Any) -> tuple[Pose, ...] | None:
    if v is None:
        return None
    if not isinstance(v, list) or not 0 < len(v) <= MAX_ROUTE:
        raise SnapshotError(f"route: not a list of 1 to {MAX_ROUTE} poses")
    return tuple(_pose(p, "route") for p in v)


def from_record(d: Any) -> Snapshot:
    """A snapshot from plain JSON data; :class:`SnapshotError` if it is not one."""
    if not isinstance(d, dict) or d.get("walkerd_state") != FORMAT:
        raise SnapshotError(f"not a walkerd state snapshot (format {FORMAT})")
    if not isinstance(d.get("config"), str):
        raise SnapshotError("config: not a fingerprint")
    goal = None if d.get("goal") is None else _pose(d["goal"], "goal")
    route = _route(d.get("route"))
    index = d.get("index")
    n = len(route) if route is not None else 1
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
        raise SnapshotError("index: not a waypoint index of the route")
    if route is not None and goal != route[-1]:
        raise SnapshotError("goal: not the route's last waypoint")
    return Snapshot(
        config=d["config"],
        wall_s=_number(d, "wall_s"),
        mono_s=_number(d, "mono_s"),
        pose=_pose(d.get("pose"), "pose"),
        counts=_counts(d.get("counts")),
        pose_uncertain=_flag(d, "pose_uncertain"),
        pose_unknown=_flag(d, "pose_unknown"),
        goal=goal,
        route=route,
        index=index,
        reached=_flag(d, "reached"),
        gyro_bias=_bias(d.get("gyro_bias")),
    )


def _bias(v: Any) -> tuple[float, float] | None:
    """A saved gyro bias ``[bias, sigma]`` (rad/s): finite, the sigma not negative; absent
    (an older snapshot, or no gyro): ``None``."""
    if v is None:
        return None
    ok = (
        isinstance(v, list)
        and len(v) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) for c in v)
        and all(math.isfinite(c) for c in v)
        and v[1] >= 0.0
    )
    if not ok:
        raise SnapshotError("gyro_bias: not [bias, sigma] of finite numbers, sigma >= 0")
    return float(v[0]), float(v[1])


def decode(data: bytes) -> Snapshot:
    """A snapshot from the file's bytes; :class:`SnapshotError` if they are not one."""
    if len(data) > MAX_BYTES:
        raise SnapshotError(f"larger than {MAX_BYTES} bytes")
    try:
        d = json.loads(data.decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise SnapshotError(f"not JSON: {exc}") from None
    return from_record(d)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number")


# -- resuming ---------------------------------------------------------------------------------


def age(snap: Snapshot, mono_s: float, wall_s: float) -> float:
    """The snapshot's age (s) now: the larger of the wall-clock and the monotonic ages (the
    wall clock's alone if the monotonic one went back: a reboot); ``inf`` if the wall clock
    is more than ``WALL_SLACK_S`` behind the snapshot's."""
    wall_age = wall_s - snap.wall_s
    if wall_age < -WALL_SLACK_S:
        return math.inf
    mono_age = mono_s - snap.mono_s
    return max(wall_age, mono_age, 0.0) if mono_age >= 0.0 else max(wall_age, 0.0)


def restore(snap: Snapshot, cfg: WalkerConfig, resume_t: float) -> DaemonState:
    """The state a restart resumes with: the saved goal and route (or the goal, replanned),
    the saved pose and counts to resume the odometry from at the first encoder frame
    (:func:`walkerd.daemon.tick.resume_estimate`), saved ``resume_t`` (s, on this loop's
    clock), the pose uncertain."""
    if snap.route is not None:
        gs = replace(GuidanceState.with_route(snap.route), index=snap.index, reached=snap.reached)
    else:
        gs = GuidanceState()
    return replace(
        DaemonState.initial(cfg),
        goal=snap.goal,
        route_pending=snap.route is None and snap.goal is not None,
        guidance=gs,
        resume=ResumePoint(snap.pose, snap.counts, resume_t, snap.gyro_bias),
        pose_uncertain=True,
        pose_unknown=snap.pose_unknown,
    )


def refused(cfg: WalkerConfig) -> DaemonState:
    """The state of a start whose pose is unknown: no goal, STANDBY/POSE_UNKNOWN until one."""
    return replace(
        DaemonState.initial(cfg),
        goal=None,
        route_pending=False,
        pose_unknown=True,
        pose_uncertain=True,
    )


def _why_not(snap: Snapshot, cfg: WalkerConfig, config: str, snap_age: float) -> str | None:
    if snap.config != config:
        return "another configuration (robot, path, start pose or encoder)"
    if not snap_age <= cfg.daemon.resume_max_age_s:
        return f"older than daemon.resume_max_age_s ({cfg.daemon.resume_max_age_s} s)"
    if snap.goal is not None and not in_workspace(snap.goal, cfg):
        return "goal outside the workspace"
    return None


def resume(
    data: bytes | None,
    read_error: str | None,
    cfg: WalkerConfig,
    config: str,
    mono_s: float,
    wall_s: float,
) -> Resumption:
    """How a start begins, from the snapshot file's bytes (``None``: no file, or
    ``read_error``: unreadable), at monotonic ``mono_s`` and wall ``wall_s`` (s)."""
    if data is None and read_error is None:
        return Resumption(None, "resume_none", {"reason": "no snapshot: a first start"})
    try:
        if read_error is not None:
            raise SnapshotError(read_error)
        assert data is not None
        snap = decode(data)
    except SnapshotError as exc:
        return Resumption(
            refused(cfg), "resume_refused", {"reason": f"unreadable snapshot: {exc}"}, POSE_UNKNOWN
        )
    snap_age = age(snap, mono_s, wall_s)
    why = _why_not(snap, cfg, config, snap_age)
    fields: dict[str, Any] = {
        "age_s": snap_age if math.isfinite(snap_age) else None,
        "pose": list(snap.pose),
        "goal": list(snap.goal) if snap.goal is not None else None,
    }
    if why is not None and snap.goal is None and not snap.pose_unknown:
        return Resumption(None, "resume_none", {**fields, "reason": f"stale, no goal: {why}"})
    if why is not None:
        return Resumption(refused(cfg), "resume_refused", {**fields, "reason": why}, POSE_UNKNOWN)
    resume_t = mono_s - snap_age
    header = {"resume": {"snapshot": as_record(snap), "t": resume_t}}
    return Resumption(restore(snap, cfg, resume_t), "resumed", fields, header)


POSE_UNKNOWN: dict[str, Any] = {"pose_unknown": True}
"""A recording header's mark of a start that stood by (:func:`refused`)."""


def recorded_start(header: Mapping[str, Any], cfg: WalkerConfig) -> DaemonState | None:
    """The state a recording began with when its daemon resumed or stood by (its header's
    ``resume`` or ``pose_unknown``); ``None`` for a first start (the header's route and goal
    say the rest); for a file a rotation started, the whole state of its ``state``
    (:func:`checkpoint`). Raises ValueError (or TypeError) for a bad one."""
    if header.get("state") is not None:
        state = from_checkpoint(header["state"])
        if not isinstance(state, DaemonState):  # (from_checkpoint makes one or raises)
            raise ValueError("state: not a daemon state")
        return state
    r = header.get("resume")
    if r is not None:
        if not isinstance(r, dict):
            raise SnapshotError("resume: not a mapping")
        t = _number(r, "t")
        return restore(from_record(r.get("snapshot")), cfg, t)
    if header.get("pose_unknown") is True:
        return refused(cfg)
    return None


# -- the whole state, for a rotated recording's header ---------------------------------------
#
# A recording file that a rotation starts begins mid-run: to replay on its own, bit for bit,
# its header holds the whole DaemonState (and the alive counters the receiver last saw:
# ``walkerd.daemon.loop``). The state is plain frozen dataclasses, tuples, mappings, enums,
# numbers, bytes and numpy arrays; it is written by value and read back by the type hints
# of its classes, so nothing but those classes can come out of a header (no pickle). A
# type the codec does not know is a TypeError on writing: the header then holds only the
# pose snapshot (replayed as a resume: not bit for bit).


def checkpoint(value: Any) -> Any:
    """``value`` (a DaemonState, or any part of one) as plain JSON data."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, enum.Enum):
        return checkpoint(value.value)
    if isinstance(value, int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else {"__float__": repr(value)}
    if isinstance(value, bytes):
        return {"__bytes__": value.hex()}
    if isinstance(value, np.ndarray):
        flat = [checkpoint(float(x)) for x in value.ravel()] if value.dtype.kind == "f" else None
        data = flat if flat is not None else value.ravel().tolist()
        return {"__nd__": [value.dtype.str, list(value.shape), data]}
    if isinstance(value, np.generic):
        return checkpoint(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: checkpoint(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [checkpoint(v) for v in value]
    if isinstance(value, Mapping):
        return {"__map__": [[checkpoint(k), checkpoint(v)] for k, v in value.items()]}
    raise TypeError(f"cannot checkpoint a {type(value).__name__}")


def _tagged(data: Any, tag: str) -> Any:
    if not (isinstance(data, dict) and len(data) == 1 and tag in data):
        raise ValueError(f"expected {tag}, got {type(data).__name__}")
    return data[tag]


def _scalar(data: Any, hint: Any) -> Any:
    if hint is float:
        if isinstance(data, dict):
            text = _tagged(data, "__float__")
            if text not in ("inf", "-inf", "nan"):
                raise ValueError(f"not a float: {text!r}")
            return float(text)
        if isinstance(data, bool) or not isinstance(data, int | float):
            raise ValueError(f"not a number: {type(data).__name__}")
        return float(data)
    if hint is int and not isinstance(data, bool) and isinstance(data, int):
        return data
    if (hint is bool and isinstance(data, bool)) or (hint is str and isinstance(data, str)):
        return data
    if hint is bytes:
        return bytes.fromhex(_tagged(data, "__bytes__"))
    raise ValueError(f"not a {getattr(hint, '__name__', hint)}: {type(data).__name__}")


def _array(data: Any) -> np.ndarray:
    dtype, shape, flat = _tagged(data, "__nd__")
    kind = np.dtype(dtype).kind
    if kind not in "fiub" or not isinstance(shape, list) or not isinstance(flat, list):
        raise ValueError("not a numeric array")
    values = [_scalar(v, float) for v in flat] if kind == "f" else flat
    return np.array(values, dtype=np.dtype(dtype)).reshape(shape)


def _plain(data: Any) -> Any:
    """A value of an ``Any`` field (a frame's signals): a JSON scalar, or a tagged one."""
    if isinstance(data, dict) and "__float__" in data:
        return _scalar(data, float)
    if isinstance(data, dict) and "__bytes__" in data:
        return _scalar(data, bytes)
    if data is None or isinstance(data, bool | int | float | str):
        return data
    raise ValueError(f"not a plain value: {type(data).__name__}")


def _union(data: Any, args: tuple[Any, ...]) -> Any:
    if data is None and type(None) in args:
        return None
    errors = []
    for a in args:
        if a is type(None):
            continue
        try:
            return from_checkpoint(data, a)
        except (ValueError, TypeError, KeyError) as exc:
            errors.append(str(exc))
    raise ValueError(" or ".join(errors))


def _dataclass(data: Any, cls: type) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: not a mapping")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    if set(data) != set(names):
        raise ValueError(f"{cls.__name__}: fields {sorted(data)} are not {sorted(names)}")
    return cls(**{n: from_checkpoint(data[n], hints[n]) for n in names})


def from_checkpoint(data: Any, hint: Any = DaemonState) -> Any:
    """The value of type ``hint`` (default: a DaemonState) that :func:`checkpoint` wrote;
    ValueError (or TypeError) if ``data`` is not one."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return _plain(data)
    if origin in (typing.Union, types.UnionType):
        return _union(data, args)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return hint(data)
    if hint is np.ndarray:
        return _array(data)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _dataclass(data, hint)
    if origin is tuple:
        if not isinstance(data, list):
            raise ValueError("not a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_checkpoint(v, args[0]) for v in data)
        if len(data) != len(args):
            raise ValueError(f"not {len(args)} items")
        return tuple(from_checkpoint(v, a) for v, a in zip(data, args, strict=True))
    if origin in (Mapping, dict, collections.abc.Mapping):
        pairs = _tagged(data, "__map__")
        k, v = args
        return {from_checkpoint(p[0], k): from_checkpoint(p[1], v) for p in pairs}
    return _scalar(data, hint)
