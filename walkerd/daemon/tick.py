"""The daemon's tick as a pure step: ``(DaemonState, TickInput) -> (DaemonState, TickOutput)``.

Everything the loop decides about the walker happens here, from decoded frames (typed
results of :class:`firmware_protocol.Receiver`) and the tick's time; the loop only moves
bytes and time. Given the same inputs (and the same measured replan costs) the outputs are
the same, bit for bit, which is what makes a recorded run replay exactly.

The tick is a pipeline of named stages of one shape, ``(Working, TickInput, Env) ->
Working``: a :class:`Working` record (the state being built, the events and faults so far,
the reset flag, the decision) goes through each in turn, and the first stage that decides
the tick ends it; :func:`finish` turns the decision into the output.

1. :func:`take_commands`: the operator's goal, clear-goal and reset commands.
2. :func:`read_frames`: each frame in order: an input is classified (:func:`classify`: E2E
   status, range, the nodes' own validity bits), then feeds the odometry
   (:func:`estimate`) or its track; a GoalCommand or NodeCommand frame is a command.
3. :func:`check_staleness`: each input's freshness against the timeout in the DBC;
   :func:`check_brake`: the brake node's fault bits.
4. :func:`choose_route`: the Dubins route to a new goal.
5. :func:`mode_machine`: STARTING and FAULT decide ``Kc``; a latched fault clears.
6. :func:`guide`: the guidance step (Algorithm 1); :func:`keep_within_budget`: a replan
   over its CPU-time budget keeps the last plan; :func:`check_gains`: the gains' limits.

Modes (the DBC's ``ControllerStatus.mode``):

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
from functools import partial
from types import MappingProxyType
from typing import Any, TypeGuard

from firmware_protocol import (
    BrakeMode,
    ControllerMode,
    FallbackReason,
    Frame,
    FrameStatus,
    Node,
    NodeCommandCode,
)
from walkerd.config import WalkerConfig
from walkerd.control import dubins
from walkerd.control.algorithm1 import Reason
from walkerd.control.estimator import Estimate
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import GuidanceState
from walkerd.control.guidance import Mode as GuidanceMode
from walkerd.daemon.env import INPUTS, Env

Pose = tuple[float, float, float]
Event = tuple[str, dict[str, Any]]
"""A tick's event: its name and fields (plain JSON values), logged by the loop."""

Mode = ControllerMode
"""walkerd's modes: the DBC's ``ControllerStatus.mode`` table."""

R = FallbackReason  # (short: the reasons name most of this module's decisions)

# A fault's reason ranks by this order when several are active at once.
FAULT_ORDER = (
    R.BRAKE_FAULT,
    R.E2E_ERROR,
    R.OUT_OF_RANGE,
    R.SENSOR_INVALID,
    R.NON_FINITE_INPUT,
    R.ENCODER_TIMEOUT,
    R.FORCE_TIMEOUT,
    R.BRAKE_STATUS_TIMEOUT,
    R.BRAKE_FALLBACK,
)
BRAKE_FAULT_BITS = (
    "fault_servo_r",
    "fault_servo_l",
    "fault_overcurrent",
    "fault_overtemperature",
    "fault_undervoltage",
    "fault_position_sensor",
)
UNHEALTHY = frozenset({R.CONTROLLER_EXCEPTION, R.REPLAN_OVER_BUDGET, R.NUMERIC})
"""Reasons that say the controller itself failed (:attr:`TickOutput.healthy`)."""
RESET_TARGETS = frozenset({Node.ALL.raw, Node.PC.raw})
"""NodeCommand target nodes a CLEAR_FAULTS reaches walkerd at (all nodes, or the PC)."""
GUIDANCE_MODES = {
    GuidanceMode.GUIDE: Mode.GUIDING,
    GuidanceMode.REACHED: Mode.REACHED,
    GuidanceMode.DAMP: Mode.STANDBY,
}

# Time comparisons (staleness, fault clearing) allow for the rounding of float tick times: an
# input exactly one timeout old is not stale yet.
TIME_EPS = 1e-6

Meter = Callable[[Callable[[], Any]], tuple[Any, float]]
"""Runs a callable and returns its result and the CPU time it took (s)."""


def _core_reasons() -> Mapping[Reason, FallbackReason]:
    """The DBC's fallback reason of each reason of the pure core (checked at import)."""
    missing = [r.name for r in Reason if r is not Reason.GUIDING and r.name not in R.__members__]
    if missing:
        raise ImportError(f"reasons {missing} are not in walker.dbc's fallback_reason table")
    return MappingProxyType(
        {r: R.NONE if r is Reason.GUIDING else FallbackReason[r.name] for r in Reason}
    )


CORE_REASONS = _core_reasons()
"""The DBC's fallback reason of each reason of the pure core (``GUIDING`` is ``NONE``)."""


def reason_name(r: Reason) -> FallbackReason:
    """The DBC's reason for a guidance reason (``GUIDING`` is ``NONE``: nothing to explain)."""
    return CORE_REASONS[r]


class CommandKind(enum.StrEnum):
    """The operator's commands (control socket, GoalCommand and NodeCommand frames)."""

    GOAL = "goal"
    CLEAR_GOAL = "clear_goal"
    RESET = "reset"


@dataclass(frozen=True)
class Command:
    """An operator command: ``goal`` (with ``pose``), ``clear_goal`` or ``reset``
    (a :class:`CommandKind`; any other kind is ignored)."""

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
    reason: FallbackReason = R.STARTING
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
    reason: FallbackReason
    K_r: float
    K_l: float
    brake_mode: BrakeMode  # GUIDE or DAMP
    p: float  # passive index now (nan when none)
    waypoint: int
    replanned: bool
    replan_cost_s: float
    faults: tuple[FallbackReason, ...]
    events: tuple[Event, ...]
    pose_uncertain: bool = False  # the pose may be off by more than odometry drift
    speed_limiting: bool = False  # a physical safety monitor raised the damping

    @property
    def healthy(self) -> bool:
        """The controller itself worked: no exception, no bad number, within its budget.

        A FAULT caused by the inputs is the controller working as intended (it holds Kc
        and says why): healthy, so that systemd's watchdog does not restart a daemon that
        is handling a sensor fault (and lose its odometry)."""
        return self.reason not in UNHEALTHY


# -- the working record -----------------------------------------------------------------------


@dataclass(frozen=True)
class Decision:
    """What a stage decided for the tick: mode, reason, gains (N m s/rad) and status."""

    mode: Mode
    reason: FallbackReason
    K: tuple[float, float]
    p: float = math.nan
    replanned: bool = False
    cost: float = 0.0  # the replan's CPU time reported (s)
    active: tuple[FallbackReason, ...] = ()


@dataclass(frozen=True)
class Attempt:
    """One run of the guidance step: its new state and command, CPU time (s), and reason."""

    guidance: GuidanceState
    cmd: GuidanceCommand
    replanned: bool
    cost: float
    why: FallbackReason


@dataclass(frozen=True)
class Working:
    """A tick in the making, from stage to stage. ``state`` is the state being built (its
    mode and reason still the previous tick's until :func:`finish`)."""

    state: DaemonState
    events: tuple[Event, ...] = ()
    faults: tuple[FallbackReason, ...] = ()
    reset: bool = False
    attempt: Attempt | None = None
    decision: Decision | None = None

    def event(self, name: str, fields: dict[str, Any]) -> Working:
        """With one more event."""
        return replace(self, events=(*self.events, (name, fields)))

    def fault(self, *reasons: FallbackReason) -> Working:
        """With more faults seen (ranked later, by :data:`FAULT_ORDER`)."""
        return replace(self, faults=(*self.faults, *reasons)) if reasons else self

    def with_state(self, **changes: Any) -> Working:
        """With ``changes`` to the state being built."""
        return replace(self, state=replace(self.state, **changes))

    def decide(
        self, mode: Mode, reason: FallbackReason, K: tuple[float, float], **kw: Any
    ) -> Working:
        """Decided: the tick ends here (gains ``K`` in N m s/rad; ``kw``: :class:`Decision`)."""
        return replace(self, decision=Decision(mode, reason, K, **kw))


Stage = Callable[[Working, TickInput, Env], Working]


# -- commands and frames ----------------------------------------------------------------------


def in_workspace(pose: Pose | None, cfg: WalkerConfig) -> TypeGuard[Pose]:
    """A goal walkerd accepts: finite, with ``|x|`` and ``|y|`` within ``path.workspace_m``."""
    return (
        pose is not None
        and all(map(math.isfinite, pose))
        and max(map(abs, pose[:2])) <= cfg.path.workspace_m
    )


def take_goal(w: Working, pose: Pose | None, source: str, cfg: WalkerConfig) -> Working:
    """A new goal (its route is made by :func:`choose_route`), or its rejection."""
    if in_workspace(pose, cfg):
        w = w.with_state(goal=pose, route_pending=True)
        return w.event("goal", {"pose": list(pose), "source": source})
    return w.event(
        "goal_rejected",
        {
            "pose": None if pose is None else list(pose),
            "source": source,
            "workspace_m": cfg.path.workspace_m,
        },
    )


def take_commands(w: Working, inp: TickInput, env: Env) -> Working:
    """The operator's commands, in order: a goal, clear the goal (Kc), reset a fault."""
    for c in inp.commands:
        if c.kind == CommandKind.GOAL:
            w = take_goal(w, c.pose, "command", env.cfg)
        elif c.kind == CommandKind.CLEAR_GOAL:
            w = w.with_state(goal=None, route_pending=False, guidance=GuidanceState())
            w = w.event("goal_cleared", {})
        elif c.kind == CommandKind.RESET:
            w = replace(w, reset=True)
    return w


def frame_status(fr: Frame, max_lost: int) -> tuple[bool, tuple[FallbackReason, ...]]:
    """Whether an input frame's E2E status lets its values be used, and its faults."""
    st = fr.status
    if st is FrameStatus.OK:
        return True, ()
    if st is FrameStatus.SKIPPED:  # the values are fresh; accumulated counts lose no distance
        return True, (R.E2E_ERROR,) if fr.lost > max_lost else ()
    if st in (FrameStatus.CRC_ERROR, FrameStatus.WRONG_LENGTH):
        return False, (R.E2E_ERROR,)
    if st is FrameStatus.OUT_OF_RANGE:
        return False, (R.OUT_OF_RANGE,)
    return False, ()  # REPEATED: stale values, counted by the receiver


def content_fault(name: str, sig: Mapping[str, Any]) -> FallbackReason | None:
    """The node's own word on its values: ``None`` when they are usable."""
    if not all(isinstance(v, int) or math.isfinite(v) for v in sig.values()):
        return R.NON_FINITE_INPUT
    if name == "EncoderData" and (sig.get("fault_r") or sig.get("fault_l")):
        return R.SENSOR_INVALID
    if name == "HandleForce" and (not sig.get("valid", 1) or sig.get("saturated")):
        return R.SENSOR_INVALID
    return None


def classify(fr: Frame, max_lost: int) -> tuple[bool, tuple[FallbackReason, ...]]:
    """Whether an input frame's values may be used, and the faults it shows."""
    usable, faults = frame_status(fr, max_lost)
    if not usable:
        return False, faults
    bad = content_fault(fr.name or "", fr.signals)
    return bad is None, faults if bad is None else (*faults, bad)


def track(w: Working, name: str, t: float, signals: Mapping[str, Any]) -> Working:
    """Input ``name`` fresh at ``t`` (s) with ``signals``."""
    return w.with_state(tracks={**w.state.tracks, name: Track(t, signals)})


def estimate(w: Working, fr: Frame, t: float, env: Env) -> Working:
    """The odometry from one usable EncoderData frame, and its track."""
    d = env.cfg.daemon
    counts = (int(fr.signals["counts_r"]), int(fr.signals["counts_l"]))
    est = w.state.estimate
    if est is None:
        est = Estimate.start(d.start_pose, counts)
    elif est.wheel_speed(counts, 1 + fr.lost, env.encoders) > d.max_wheel_speed_rad_s:
        # A jump no wheel can make (the node restarted, its counts reset): not motion. Take
        # the new counts as the baseline, keep the pose, and fault.
        w = w.fault(R.SENSOR_INVALID)
        w = w.event("encoder_jump", {"counts": list(counts), "last": list(est.counts)})
        return w.with_state(estimate=est.rebase(counts))
    else:
        est = est.update(counts, 1 + fr.lost, env.encoders, env.planner.params)
    return track(w.with_state(estimate=est), "EncoderData", t, fr.signals)


def is_clear_faults(sig: Mapping[str, Any]) -> bool:
    """A NodeCommand CLEAR_FAULTS to walkerd (the PC) or to all nodes."""
    return (
        sig.get("command") == NodeCommandCode.CLEAR_FAULTS.raw
        and sig.get("target_node") in RESET_TARGETS
    )


def read_frame(w: Working, fr: Frame, t: float, env: Env) -> Working:
    """One frame at tick time ``t`` (s): an input is classified, then feeds the odometry or
    its track; a fresh GoalCommand is a goal, a fresh CLEAR_FAULTS a reset."""
    name = fr.name
    if name is not None and name in INPUTS:
        usable, faults = classify(fr, env.cfg.daemon.max_lost_frames)
        w = w.fault(*faults)
        if not usable:
            return w
        return estimate(w, fr, t, env) if name == "EncoderData" else track(w, name, t, fr.signals)
    if not fr.fresh:
        return w
    sig = fr.signals
    if name == "GoalCommand":
        return take_goal(w, (float(sig["x"]), float(sig["y"]), float(sig["theta"])), "can", env.cfg)
    if name == "NodeCommand" and is_clear_faults(sig):
        return replace(w, reset=True)
    return w


def read_frames(w: Working, inp: TickInput, env: Env) -> Working:
    """Every frame of the tick, in order (:func:`read_frame`)."""
    for fr in inp.frames:
        w = read_frame(w, fr, inp.t, env)
    return w


# -- checks, route, modes ---------------------------------------------------------------------


def check_staleness(w: Working, inp: TickInput, env: Env) -> Working:
    """Each input last fresh more than its DBC timeout ago gives its timeout reason."""
    tracks = w.state.tracks
    return w.fault(
        *(
            why
            for name, why in INPUTS.items()
            if (last := tracks[name].last) is not None
            and inp.t - last > env.timeouts[name] + TIME_EPS
        )
    )


def check_brake(w: Working, inp: TickInput, env: Env) -> Working:
    """A fault bit in the brake node's last status: from it, every tick, until it clears."""
    brake = w.state.tracks["BrakeStatus"].signals
    if brake and any(brake.get(b) for b in BRAKE_FAULT_BITS):
        return w.fault(R.BRAKE_FAULT)
    return w


def choose_route(w: Working, inp: TickInput, env: Env) -> Working:
    """The Dubins route from the estimated pose to a new goal (rejected if there is none)."""
    s = w.state
    if not (s.route_pending and s.estimate is not None and s.goal is not None):
        return w
    path = env.cfg.path
    pose = s.estimate.odometry.state()[:3]
    try:
        route = dubins.waypoints(pose, s.goal, path.turning_radius, path.max_leg_m)
    except dubins.DubinsError as exc:
        w = w.with_state(route_pending=False, goal=None, guidance=GuidanceState())
        return w.event("goal_rejected", {"error": str(exc)})
    gs = GuidanceState.with_route(route)
    w = w.with_state(route_pending=False, guidance=gs)
    return w.event("route", {"waypoints": [list(p) for p in gs.route]})


def mode_machine(w: Working, inp: TickInput, env: Env) -> Working:
    """STARTING and FAULT decide Kc; a latched fault clears after ``fault_clear_s`` healthy,
    or at a reset while healthy (then the tick goes on to the guidance)."""
    s, t, kc = w.state, inp.t, env.planner.Kc
    started = all(tr.last is not None for tr in s.tracks.values())
    brake = s.tracks["BrakeStatus"].signals
    brake_fallback = bool(brake and brake.get("fallback_active"))
    active = tuple(sorted(set(w.faults), key=FAULT_ORDER.index))
    if s.mode is Mode.STARTING and not (started and not active and not brake_fallback):
        return w.decide(Mode.STARTING, active[0] if active else R.STARTING, kc, active=active)
    if brake_fallback and s.mode is not Mode.STARTING:
        active = (*active, R.BRAKE_FALLBACK)
    if active:
        if s.mode is not Mode.FAULT or s.reason != active[0]:
            w = w.event("fault", {"reason": str(active[0]), "all": [str(r) for r in active]})
        return w.with_state(healthy_since=None).decide(Mode.FAULT, active[0], kc, active=active)
    if s.mode is not Mode.FAULT:
        return w
    since = t if s.healthy_since is None else s.healthy_since
    if not (w.reset or t - since >= env.cfg.daemon.fault_clear_s - TIME_EPS):
        return w.with_state(healthy_since=since).decide(Mode.FAULT, s.reason, kc)
    by = "reset" if w.reset else "healthy"
    return w.with_state(healthy_since=None).event(
        "fault_cleared", {"reason": str(s.reason), "by": by}
    )


# -- guidance ---------------------------------------------------------------------------------


def _attempt(
    w: Working, inp: TickInput, env: Env, meter: Meter, replan: bool, explain: bool
) -> Working:
    """Run the guidance step under ``meter``: ``attempt`` set, or, if it raised, Kc decided
    (CONTROLLER_EXCEPTION). ``explain``: the reason is the command's, else over budget."""
    s = w.state
    assert s.estimate is not None  # fresh: the encoder input is not stale
    x = s.estimate.state()
    F = float(s.tracks["HandleForce"].signals["force"])  # type: ignore[index]  # fresh: has signals
    run = partial(env.guide, s.guidance, inp.t, x, F, replan, env.planner, env.cfg.path)
    try:
        (gs, cmd), cost = meter(run)
        why = reason_name(cmd.reason) if explain else R.REPLAN_OVER_BUDGET
        return replace(w, attempt=Attempt(gs, cmd, cmd.replanned, cost, why))
    except Exception as exc:  # any failure of the controller gives Kc for this tick
        w = w.event("controller_exception", {"error": f"{type(exc).__name__}: {exc}"})
        w = w.with_state(exceptions=s.exceptions + 1)
        return w.decide(Mode.STANDBY, R.CONTROLLER_EXCEPTION, env.planner.Kc)


def guide(w: Working, inp: TickInput, env: Env, meter: Meter) -> Working:
    """The guidance step (Algorithm 1) on the estimate, replanning once a replan period
    (``controller.replan_period_s``) has passed since the last replan."""
    replan = inp.t - w.state.last_replan >= env.cfg.controller.replan_period_s - 1e-9
    return _attempt(w, inp, env, meter, replan, explain=True)


def keep_within_budget(w: Working, inp: TickInput, env: Env, meter: Meter) -> Working:
    """A replan over ``daemon.replan_budget_s`` of CPU time is not used: the last plan is
    kept if it is younger than ``max_plan_age_s`` (reason REPLAN_OVER_BUDGET), else Kc."""
    a, d, t = w.attempt, env.cfg.daemon, inp.t
    assert a is not None
    if not a.replanned:
        return w
    if not a.cost > d.replan_budget_s:
        return w.with_state(replans=w.state.replans + 1, last_replan=t)
    # Back off: the next attempt waits a replan period, as a successful one would.
    w = w.event("replan_over_budget", {"cost_s": a.cost})
    w = w.with_state(over_budget=w.state.over_budget + 1, last_replan=t)
    gs, kc = w.state.guidance, env.planner.Kc
    if gs.plan is None or t - gs.plan_time > d.max_plan_age_s:
        return w.decide(Mode.STANDBY, R.REPLAN_OVER_BUDGET, kc, cost=a.cost)
    w = _attempt(w, inp, env, meter, replan=False, explain=False)  # keep the last good plan
    b = w.attempt
    if w.decision is not None or b is None:
        return w
    if b.replanned and b.cost > d.replan_budget_s:  # (it had to plan anew: slow too)
        return w.decide(Mode.STANDBY, R.REPLAN_OVER_BUDGET, kc, cost=a.cost + b.cost)
    return replace(w, attempt=replace(b, cost=a.cost))


def check_gains(w: Working, inp: TickInput, env: Env) -> Working:
    """The guidance's gains if finite and within ``[0, K_max]``; else Kc (NUMERIC)."""
    a = w.attempt
    assert a is not None
    cmd = a.cmd
    K = (cmd.K_r, cmd.K_l)
    w = w.with_state(guidance=a.guidance)
    if not all(math.isfinite(k) and 0.0 <= k <= env.planner.K_max for k in K):
        w = w.event("numeric", {"K_r": K[0], "K_l": K[1]})
        return w.decide(Mode.STANDBY, R.NUMERIC, env.planner.Kc, cost=a.cost)
    mode = GUIDANCE_MODES[cmd.mode]
    return w.decide(mode, a.why, K, p=cmd.p, replanned=cmd.replanned, cost=a.cost)


# -- the step ---------------------------------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    take_commands,
    read_frames,
    check_staleness,
    check_brake,
    choose_route,
    mode_machine,
)
"""The stages before the guidance (which also needs the meter), in order."""


def finish(w: Working, inp: TickInput) -> tuple[DaemonState, TickOutput]:
    """The next state and the output of a decided tick; a change of mode is an event."""
    d, s = w.decision, w.state
    assert d is not None
    events = w.events
    if d.mode is not s.mode:
        events += (("mode", {"from": s.mode.value, "to": d.mode.value, "reason": str(d.reason)}),)
    guiding = d.mode is Mode.GUIDING
    out = TickOutput(
        inp.t,
        d.mode,
        d.reason,
        d.K[0],
        d.K[1],
        BrakeMode.GUIDE if guiding else BrakeMode.DAMP,
        d.p if guiding else math.nan,
        s.guidance.index,
        d.replanned,
        d.cost,
        d.active,
        events,
    )
    return replace(s, mode=d.mode, reason=d.reason), out


def step(s: DaemonState, inp: TickInput, env: Env, meter: Meter) -> tuple[DaemonState, TickOutput]:
    """One tick: the stages in order until one decides, then :func:`finish`. Never raises
    for any frame content or command."""
    stages: tuple[Stage, ...] = (
        *STAGES,
        partial(guide, meter=meter),
        partial(keep_within_budget, meter=meter),
        check_gains,
    )
    w = Working(s)
    for stage in stages:
        w = stage(w, inp, env)
        if w.decision is not None:
            break
    return finish(w, inp)
