"""The daemon's tick as a pure step: ``(DaemonState, TickInput) -> (DaemonState, TickOutput)``.

Everything the loop decides about the walker happens here, from decoded frames (typed
results of :class:`firmware_protocol.Receiver`) and the tick's time; the loop only moves
bytes and time. Given the same inputs (and the same measured replan costs) the outputs are
the same, bit for bit, which is what makes a recorded run replay exactly.

Per tick: take commands (goal, reset), check every frame (E2E status, range, the nodes' own
validity and fault bits), check each input's freshness against the timeout in the DBC,
update the odometry, run the mode machine, and, when nothing is wrong, the guidance step
(Algorithm 1) under a CPU-time budget. Modes (the DBC's ``ControllerStatus.mode``):

- ``STARTING``: ``Kc`` until every input has been fresh once and the brake node has left
  its own fallback (it does once our commands reach it).
- ``STANDBY``: ``Kc``: force or speed below the minimum, or no goal.
- ``GUIDING``: Algorithm 1's gains.
- ``REACHED``: ``Kc`` after the stop criterion, until a new goal.
- ``FAULT``: ``Kc``; entered within the tick that sees a stale, corrupt, out-of-range,
  invalid or non-finite input or a brake fault; latched until all inputs have been healthy
  for ``fault_clear_s``, or a reset command while healthy.

A controller exception, a non-finite or out-of-limit gain give ``Kc`` for that tick; a
replan over its budget keeps the last plan (or ``Kc``); neither latches.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from firmware_protocol import Frame, FrameStatus
from walkerd.config import WalkerConfig
from walkerd.control import dubins
from walkerd.control.algorithm1 import Reason
from walkerd.control.estimator import Estimate
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import GuidanceState
from walkerd.control.guidance import Mode as GuidanceMode
from walkerd.daemon.env import INPUTS, Env

Pose = tuple[float, float, float]


class Mode(enum.Enum):
    """walkerd's modes; the names are those of the DBC's ControllerStatus.mode."""

    STARTING = "STARTING"
    STANDBY = "STANDBY"
    GUIDING = "GUIDING"
    REACHED = "REACHED"
    FAULT = "FAULT"


# A fault's reason ranks by this order when several are active at once.
FAULT_ORDER = (
    "BRAKE_FAULT",
    "E2E_ERROR",
    "OUT_OF_RANGE",
    "SENSOR_INVALID",
    "NON_FINITE_INPUT",
    "ENCODER_TIMEOUT",
    "FORCE_TIMEOUT",
    "BRAKE_STATUS_TIMEOUT",
    "BRAKE_FALLBACK",
)
BRAKE_FAULT_BITS = (
    "fault_servo_r",
    "fault_servo_l",
    "fault_overcurrent",
    "fault_overtemperature",
    "fault_undervoltage",
    "fault_position_sensor",
)

# Time comparisons (staleness, fault clearing) allow for the rounding of float tick times: an
# input exactly one timeout old is not stale yet.
TIME_EPS = 1e-6

Meter = Callable[[Callable[[], Any]], tuple[Any, float]]
"""Runs a callable and returns its result and the CPU time it took (s)."""


def reason_name(r: Reason) -> str:
    """The DBC name of a guidance reason (``GUIDING`` is ``NONE``: nothing to explain)."""
    return "NONE" if r is Reason.GUIDING else r.name


@dataclass(frozen=True)
class Command:
    """An operator command: ``goal`` (with ``pose``), ``clear_goal`` or ``reset``."""

    kind: str
    pose: Pose | None = None


@dataclass(frozen=True)
class TickInput:
    """One tick's input: its time (s, monotonic), the frames decoded since the last tick,
    and the operator commands received."""

    t: float
    frames: tuple[Frame, ...] = ()
    commands: tuple[Command, ...] = ()


@dataclass(frozen=True)
class Track:
    """An input's last fresh time (s) and values."""

    last: float | None = None
    signals: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class DaemonState:
    """Everything a tick carries to the next."""

    mode: Mode = Mode.STARTING
    reason: str = "STARTING"
    tracks: Mapping[str, Track] = field(default_factory=lambda: {n: Track() for n in INPUTS})
    estimate: Estimate | None = None
    guidance: GuidanceState = field(default_factory=GuidanceState)
    goal: Pose | None = None
    route_pending: bool = False
    last_replan: float = -math.inf
    healthy_since: float | None = None
    replans: int = 0
    over_budget: int = 0
    exceptions: int = 0

    @classmethod
    def initial(cls, cfg: WalkerConfig) -> DaemonState:
        goal = cfg.daemon.goal
        return cls(goal=goal, route_pending=goal is not None)


@dataclass(frozen=True)
class TickOutput:
    """The tick's decision: gains (N m s/rad) for the brake command, its mode, and status."""

    t: float
    mode: Mode
    reason: str
    K_r: float
    K_l: float
    brake_mode: str  # BrakeCommand.mode: GUIDE or DAMP
    p: float  # passive index now (nan when none)
    waypoint: int
    replanned: bool
    replan_cost_s: float
    faults: tuple[str, ...]
    events: tuple[tuple[str, dict[str, Any]], ...]

    @property
    def healthy(self) -> bool:
        """The controller itself worked: no exception, no bad number, within its budget.

        A FAULT caused by the inputs is the controller working as intended (it holds Kc
        and says why): healthy, so that systemd's watchdog does not restart a daemon that
        is handling a sensor fault (and lose its odometry)."""
        return self.reason not in ("CONTROLLER_EXCEPTION", "REPLAN_OVER_BUDGET", "NUMERIC")


def _check_frame(fr: Frame, max_lost: int, faults: list[str]) -> bool:
    """Classify one input frame; ``True`` when its values may be used."""
    st = fr.status
    if st is FrameStatus.OK:
        return True
    if st is FrameStatus.SKIPPED:
        if fr.lost > max_lost:
            faults.append("E2E_ERROR")
        return True  # the values are fresh; accumulated counts lose no distance
    if st in (FrameStatus.CRC_ERROR, FrameStatus.WRONG_LENGTH):
        faults.append("E2E_ERROR")
    elif st is FrameStatus.OUT_OF_RANGE:
        faults.append("OUT_OF_RANGE")
    return False  # REPEATED: stale values, counted by the receiver


def _content_faults(name: str, sig: Mapping[str, Any], faults: list[str]) -> bool:
    """The node's own word on its values; ``True`` when they are usable."""
    if not all(isinstance(v, int) or math.isfinite(v) for v in sig.values()):
        faults.append("NON_FINITE_INPUT")
        return False
    if name == "EncoderData" and (sig.get("fault_r") or sig.get("fault_l")):
        faults.append("SENSOR_INVALID")
        return False
    if name == "HandleForce" and (not sig.get("valid", 1) or sig.get("saturated")):
        faults.append("SENSOR_INVALID")
        return False
    return True


def in_workspace(pose: Pose | None, cfg: WalkerConfig) -> bool:
    """A goal walkerd accepts: finite, with ``|x|`` and ``|y|`` within ``path.workspace_m``."""
    return (
        pose is not None
        and all(map(math.isfinite, pose))
        and max(map(abs, pose[:2])) <= cfg.path.workspace_m
    )


def _route(pose: Pose, goal: Pose, env: Env) -> GuidanceState:
    return GuidanceState.with_route(
        dubins.waypoints(pose, goal, env.cfg.path.turning_radius, env.cfg.path.max_leg_m)
    )


def step(s: DaemonState, inp: TickInput, env: Env, meter: Meter) -> tuple[DaemonState, TickOutput]:
    """One tick. Never raises for any frame content or command."""
    t, d = inp.t, env.cfg.daemon
    events: list[tuple[str, dict[str, Any]]] = []
    faults: list[str] = []
    reset = False
    goal, route_pending, gs = s.goal, s.route_pending, s.guidance

    def take_goal(pose: Pose | None, source: str) -> None:
        nonlocal goal, route_pending
        if in_workspace(pose, env.cfg):
            goal, route_pending = pose, True
            events.append(("goal", {"pose": list(pose), "source": source}))  # type: ignore
        else:
            events.append(
                (
                    "goal_rejected",
                    {
                        "pose": None if pose is None else list(pose),
                        "source": source,
                        "workspace_m": env.cfg.path.workspace_m,
                    },
                )
            )

    for c in inp.commands:
        if c.kind == "goal":
            take_goal(c.pose, "command")
        elif c.kind == "clear_goal":
            goal, route_pending, gs = None, False, GuidanceState()
            events.append(("goal_cleared", {}))
        elif c.kind == "reset":
            reset = True

    tracks = dict(s.tracks)
    est = s.estimate
    for fr in inp.frames:
        name = fr.name
        if name in INPUTS:
            if not (
                _check_frame(fr, d.max_lost_frames, faults)
                and _content_faults(name, fr.signals, faults)
            ):
                continue
            if name == "EncoderData":
                counts = (int(fr.signals["counts_r"]), int(fr.signals["counts_l"]))
                if est is None:
                    est = Estimate.start(d.start_pose, counts)
                elif est.wheel_speed(counts, 1 + fr.lost, env.encoders) > d.max_wheel_speed_rad_s:
                    # A jump no wheel can make (the node restarted, its counts reset): not
                    # motion. Take the new counts as the baseline, keep the pose, and fault.
                    faults.append("SENSOR_INVALID")
                    events.append(
                        ("encoder_jump", {"counts": list(counts), "last": list(est.counts)})
                    )
                    est = est.rebase(counts)
                    continue
                else:
                    est = est.update(counts, 1 + fr.lost, env.encoders, env.planner.params)
            tracks[name] = Track(t, fr.signals)
        elif name == "GoalCommand" and fr.fresh:
            take_goal(
                (float(fr.signals["x"]), float(fr.signals["y"]), float(fr.signals["theta"])), "can"
            )
        elif (
            name == "NodeCommand"
            and fr.fresh
            and fr.signals.get("command") == 240
            and fr.signals.get("target_node") in (0, 1)
        ):
            reset = True  # CLEAR_FAULTS to the PC (node 1) or to all nodes (0)

    started = all(tr.last is not None for tr in tracks.values())
    for name, why in INPUTS.items():
        last = tracks[name].last
        if last is not None and t - last > env.timeouts[name] + TIME_EPS:
            faults.append(why)
    brake = tracks["BrakeStatus"].signals
    brake_fallback = bool(brake and brake.get("fallback_active"))
    if brake and any(brake.get(b) for b in BRAKE_FAULT_BITS):
        faults.append("BRAKE_FAULT")  # from the last status, every tick, until it clears
    if route_pending and est is not None and goal is not None:
        route_pending = False
        try:
            gs = _route(est.odometry.state()[:3], goal, env)
            events.append(("route", {"waypoints": [list(w) for w in gs.route]}))
        except dubins.DubinsError as exc:
            goal, gs = None, GuidanceState()
            events.append(("goal_rejected", {"error": str(exc)}))

    base = replace(
        s, tracks=tracks, estimate=est, guidance=gs, goal=goal, route_pending=route_pending
    )

    def out(
        st: DaemonState,
        mode: Mode,
        reason: str,
        K: tuple[float, float],
        p: float,
        replanned: bool = False,
        cost: float = 0.0,
        active: tuple[str, ...] = (),
    ) -> tuple[DaemonState, TickOutput]:
        if mode is not s.mode:
            events.append(("mode", {"from": s.mode.value, "to": mode.value, "reason": reason}))
        guiding = mode is Mode.GUIDING
        return replace(st, mode=mode, reason=reason), TickOutput(
            t,
            mode,
            reason,
            K[0],
            K[1],
            "GUIDE" if guiding else "DAMP",
            p if guiding else math.nan,
            st.guidance.index,
            replanned,
            cost,
            active,
            tuple(events),
        )

    kc = env.planner.Kc
    # The mode machine: STARTING and FAULT give Kc.
    active = tuple(sorted(set(faults), key=FAULT_ORDER.index))
    if s.mode is Mode.STARTING and not (started and not active and not brake_fallback):
        return out(
            base, Mode.STARTING, active[0] if active else "STARTING", kc, math.nan, active=active
        )
    if brake_fallback and s.mode is not Mode.STARTING:
        active = (*active, "BRAKE_FALLBACK")
    if active:
        if s.mode is not Mode.FAULT or s.reason != active[0]:
            events.append(("fault", {"reason": active[0], "all": list(active)}))
        return out(
            replace(base, healthy_since=None), Mode.FAULT, active[0], kc, math.nan, active=active
        )
    if s.mode is Mode.FAULT:
        since = t if s.healthy_since is None else s.healthy_since
        if not (reset or t - since >= d.fault_clear_s - TIME_EPS):
            return out(replace(base, healthy_since=since), Mode.FAULT, s.reason, kc, math.nan)
        events.append(
            ("fault_cleared", {"reason": s.reason, "by": "reset" if reset else "healthy"})
        )
        base = replace(base, healthy_since=None)

    # Guidance (Algorithm 1) on the estimate (fresh: the encoder input is not stale).
    assert est is not None
    state = est.state()
    F = float(tracks["HandleForce"].signals["force"])  # type: ignore[index]
    replan = t - s.last_replan >= env.cfg.controller.replan_period_s - 1e-9

    def guide(replan: bool) -> tuple[GuidanceState, GuidanceCommand]:
        return env.guide(gs, t, state, F, replan, env.planner, env.cfg.path)

    try:
        (gs_new, cmd), cost = meter(lambda: guide(replan))
        why = reason_name(cmd.reason)
        if cmd.replanned and cost > d.replan_budget_s:
            events.append(("replan_over_budget", {"cost_s": cost}))
            # Back off: the next attempt waits a replan period, as a successful one would.
            base = replace(base, over_budget=base.over_budget + 1, last_replan=t)
            if gs.plan is None or t - gs.plan_time > d.max_plan_age_s:
                return out(base, Mode.STANDBY, "REPLAN_OVER_BUDGET", kc, math.nan, cost=cost)
            (gs_new, cmd), cost2 = meter(lambda: guide(False))  # keep the last good plan
            if cmd.replanned and cost2 > d.replan_budget_s:  # (it had to plan anew: slow too)
                return out(
                    base, Mode.STANDBY, "REPLAN_OVER_BUDGET", kc, math.nan, cost=cost + cost2
                )
            why = "REPLAN_OVER_BUDGET"
        elif cmd.replanned:
            base = replace(base, replans=base.replans + 1, last_replan=t)
    except Exception as exc:  # any failure of the controller gives Kc for this tick
        events.append(("controller_exception", {"error": f"{type(exc).__name__}: {exc}"}))
        return out(
            replace(base, exceptions=base.exceptions + 1),
            Mode.STANDBY,
            "CONTROLLER_EXCEPTION",
            kc,
            math.nan,
        )
    K = (cmd.K_r, cmd.K_l)
    if not all(math.isfinite(k) and 0.0 <= k <= env.planner.K_max for k in K):
        events.append(("numeric", {"K_r": K[0], "K_l": K[1]}))
        return out(replace(base, guidance=gs_new), Mode.STANDBY, "NUMERIC", kc, math.nan, cost=cost)
    mode = {
        GuidanceMode.GUIDE: Mode.GUIDING,
        GuidanceMode.REACHED: Mode.REACHED,
        GuidanceMode.DAMP: Mode.STANDBY,
    }[cmd.mode]
    return out(replace(base, guidance=gs_new), mode, why, K, cmd.p, cmd.replanned, cost)
