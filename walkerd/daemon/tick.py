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
   (:func:`estimate`: only a plausible step is integrated) or its track, unless its
   message has a second sender (:func:`watch_sender`); a GoalCommand frame is a goal.
   :func:`check_foreign`:
   a frame of a message only walkerd sends (a second controller: FOREIGN_CONTROLLER) is
   never input, so a CLEAR_FAULTS frame never resets (the control socket's reset does).
3. :func:`check_staleness`: each input's freshness against the timeout in the DBC;
   :func:`check_brake`: the brake node's fault bits; :func:`match_brake`: its reported
   mode and torques against the last command (BRAKE_MISMATCH).
4. :func:`choose_route`: the Dubins route to a new goal.
5. :func:`mode_machine`: STARTING and FAULT decide ``Kc``; a latched fault clears;
   :func:`stand_by_pose_unknown`: after a restart that could not resume, Kc until a goal.
6. :func:`guide`: the guidance step (Algorithm 1); :func:`keep_within_budget`: a replan
   over its CPU-time budget keeps the last plan; :func:`check_gains`: the gains' limits.
7. After the deciding stage, always: :func:`limit_speed`, the physical safety monitors
   (overspeed, moving without push): in STANDBY, REACHED and GUIDING they may raise the
   decided gains, equally on both wheels, up to ``K_max`` (``speed_limiting``).

Modes (the DBC's ``ControllerStatus.mode``):

- ``STARTING``: ``Kc`` until every input has been fresh once and the brake node has left
  its own fallback (it does once our commands reach it).
- ``STANDBY``: ``Kc``: force or speed below the minimum, or no goal, or (POSE_UNKNOWN)
  a restart that could not resume its pose, until a new goal.
- ``GUIDING``: Algorithm 1's gains.
- ``REACHED``: ``Kc`` after the stop criterion, until a new goal.
- ``FAULT``: ``Kc``; entered within the tick that sees a stale, corrupt, out-of-range,
  invalid or non-finite input, a brake fault, a brake node that does not do what it was
  told, or a second controller on the bus; latched until all inputs have been healthy
  for ``fault_clear_s``, or a reset command while healthy.

A controller exception, a non-finite or out-of-limit gain give ``Kc`` for that tick; a
replan over its budget keeps the last plan (or ``Kc``); neither latches.

Encoder frames (issue 11): a frame that failed a check (E2E, range, a second sender) is
never integrated; the next accepted frame is integrated from the last accepted counts,
over the periods the alive counters and tick times say passed (accumulated counts: no
distance is lost). A step no walker makes (IMPLAUSIBLE_MOTION) is not integrated either;
only ``rebase_frames`` frames in a row that agree with each other but not with the last
accepted counts (a node restart) become the new baseline. A wheel standing while the other
turns (WHEEL_STUCK) stops the integration until it turns again. After a rebase, a stuck
wheel or a second encoder sender the pose is *uncertain* (``pose_uncertain``, published in
``ControllerStatus``, one ``pose_uncertain`` event): the odometry may have missed or
mis-counted motion. It stays uncertain until a pose fix or the gyro bounds the error;
neither exists yet (issue 10 adds them), and neither an operator reset nor a new goal
makes the pose certain again.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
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
from firmware_protocol.e2e import COUNTER_MODULUS
from walkerd.config import WalkerConfig
from walkerd.control import dubins
from walkerd.control.algorithm1 import Reason
from walkerd.control.estimator import (
    Encoders,
    Estimate,
    Implausibility,
    StuckWatch,
    advance,
    implausible,
    periods_between,
)
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import GuidanceState
from walkerd.control.guidance import Mode as GuidanceMode
from walkerd.control.localiser import Localiser
from walkerd.control.model import WalkerParams, wheel_speeds
from walkerd.control.odometry import Odometry
from walkerd.control.records import evolve, make
from walkerd.control.shaping import sent_gains
from walkerd.daemon.env import INPUTS, Env, SpeedLimits

Pose = tuple[float, float, float]
Event = tuple[str, dict[str, Any]]
"""A tick's event: its name and fields (plain JSON values), logged by the loop."""
BrakeCommand = tuple[BrakeMode, float, float]
"""A brake command as sent: mode, ``K_r``, ``K_l`` (N m s/rad)."""

Mode = ControllerMode
"""walkerd's modes: the DBC's ``ControllerStatus.mode`` table."""

R = FallbackReason  # (short: the reasons name most of this module's decisions)

# A fault's reason ranks by this order when several are active at once.
FAULT_ORDER = (
    R.FOREIGN_CONTROLLER,
    R.BRAKE_FAULT,
    R.BRAKE_MISMATCH,
    R.DUPLICATE_SENDER,
    R.E2E_ERROR,
    R.OUT_OF_RANGE,
    R.SENSOR_INVALID,
    R.NON_FINITE_INPUT,
    R.WHEEL_STUCK,
    R.IMPLAUSIBLE_MOTION,
    R.ENCODER_TIMEOUT,
    R.FORCE_TIMEOUT,
    R.BRAKE_STATUS_TIMEOUT,
    R.BRAKE_FALLBACK,
)
UNHEALTHY = frozenset({R.CONTROLLER_EXCEPTION, R.REPLAN_OVER_BUDGET, R.NUMERIC})
"""Reasons that say the controller itself failed (:attr:`TickOutput.healthy`)."""
AIDS = frozenset({"ImuData", "PoseFix"})
"""The aiding sensors' messages (the gyro, an external localiser): not required, but
watched for a second sender as the inputs are (:func:`watch_sender`): a spoofed yaw rate
would steer the walker in circles."""
RESET_TARGETS = frozenset({Node.ALL.raw, Node.PC.raw})
"""NodeCommand target nodes a CLEAR_FAULTS addresses walkerd at (all nodes, or the PC): only
the PC sends NodeCommand, so such a frame is a foreign controller's, ignored (and logged)."""
GUIDANCE_MODES = {
    GuidanceMode.GUIDE: Mode.GUIDING,
    GuidanceMode.REACHED: Mode.REACHED,
    GuidanceMode.DAMP: Mode.STANDBY,
}

# Time comparisons (staleness, fault clearing) allow for the rounding of float tick times: an
# input exactly one timeout old is not stale yet.
TIME_EPS = 1e-6

_new = object.__new__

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
    POSE_FIX = "pose_fix"


@dataclass(frozen=True)
class Command:
    """An operator command: ``goal`` (with ``pose``), ``clear_goal``, ``reset`` or
    ``pose_fix`` (with ``pose`` and ``sigma``: its 1-sigma uncertainty, m and rad; an external
    localiser over the control socket), a :class:`CommandKind`; any other kind is ignored."""

    kind: str
    pose: Pose | None = None
    sigma: tuple[float, float] | None = None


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
class SenderWatch:
    """One input message's repeated alive counters (:func:`watch_sender`): the bytes of its
    last fresh frame, a code for each of its last ``repeat_window_frames`` frames with a
    valid CRC (:data:`FRESH_FRAME`, :data:`REPEATED_SAME`, :data:`REPEATED_OTHER`), and
    whether it has a second sender now."""

    data: bytes = b""
    recent: tuple[int, ...] = ()
    suspect: bool = False


@dataclass(frozen=True)
class Pace:
    """A counted message's alive counter against the tick clock (:func:`keep_pace`): since
    the window's start ``t0`` (s, tick time), the node periods its counter has counted; the
    counter of its newest fresh frame at the last tick that had one, that tick's time (s),
    and whether the counter was ahead then."""

    t0: float
    periods: int
    counter: int
    t: float
    ahead: bool = False


PACE_WINDOW_S = 1.0
"""The window over which a counter's periods are held against the clock, s (a node clock
1 % fast gains 10 ms in it, within the slack)."""


FRESH_FRAME, REPEATED_SAME, REPEATED_OTHER = 0, 1, 2
""":attr:`SenderWatch.recent`'s codes: fresh; repeated counter, the same bytes (a copy);
repeated counter, other bytes (a second sender)."""
NO_SENDER_WATCH = SenderWatch()
"""A message's :class:`SenderWatch` before its first frame."""


@dataclass(frozen=True)
class Chain:
    """Encoder frames implausible from the last accepted counts but plausible among
    themselves (:func:`confirm_baseline`): the estimate they make from the pose at the last
    accepted frame, the alive counter and tick time (s) of the last of them, how many."""

    est: Estimate
    counter: int | None
    t: float
    frames: int = 1


@dataclass(frozen=True)
class EncoderCheck:
    """The encoder frames' bookkeeping (:func:`estimate`): the alive counter, tick time (s)
    and bytes of the last accepted frame; the estimate and check before it (restored if its
    twin shows a second sender: :func:`undo_twin`); the frames that may become a new
    baseline; the frozen-wheel watch, and the estimate and check at the frame each wheel
    last moved (restored when it is found stuck); the tick time (s) of the last implausible
    frame (one ``implausible_motion`` event per episode). Snapshots hold no snapshots."""

    counter: int | None = None
    t: float | None = None
    before: Snapshot | None = None
    chain: Chain | None = None
    stuck: StuckWatch | None = None
    data: bytes = b""
    stood: tuple[Snapshot | None, Snapshot | None] = (None, None)
    implausible_t: float | None = None

    def snapshot(self, est: Estimate) -> Snapshot:
        """``est`` with this check, without its own snapshots."""
        return est, evolve(self, before=None, stood=(None, None))


Snapshot = tuple[Estimate, EncoderCheck]
"""An estimate and the encoder check that goes with it (:class:`EncoderCheck`)."""


@dataclass(frozen=True)
class ResumePoint:
    """Where a restart resumes the odometry (:mod:`walkerd.daemon.persistence`): the saved
    pose (m, m, rad), the encoder counts it was integrated up to, and when (s, on this
    loop's clock) they were saved."""

    pose: Pose
    counts: tuple[int, int]
    t: float
    gyro_bias: tuple[float, float] | None = None  # the saved gyro bias and its 1 sigma, rad/s


@dataclass(frozen=True)
class MonitorState:
    """The speed monitors' memory (:func:`limit_speed`); the default is "not acting"."""

    gain: float | None = None  # the common gain it commanded last tick (N m s/rad), if it did
    t: float | None = None  # ... at this tick time, s
    holding: bool = False  # a runaway without push was seen: towards K_max until a push
    low: float | None = None  # lowest |v| since the push ended, m/s (None while pushed)
    moving_since: float | None = None  # faster than ``moving_mps`` without push since, s
    episode: FallbackReason | None = None  # the reason of the episode under way
    since: float = 0.0  # the episode's start, s
    last_acted: float = -math.inf  # the last tick it acted, s
    peak: float = 0.0  # the episode's largest |v|, m/s


@dataclass(frozen=True)
class Aiding:
    """The sensors that aid the odometry (:mod:`walkerd.control.localiser`): the tick time
    (s) and alive counter of the last fresh ImuData frame, whether the gyro is lost (a
    ``gyro_lost`` event was given: the heading is the odometry's until it is back), the
    pose fixes accepted and rejected so far, and the stuck-gyro watch (:func:`take_gyro`)."""

    gyro_t: float | None = None
    gyro_counter: int | None = None
    gyro_lost: bool = False
    fixes_accepted: int = 0
    fixes_rejected: int = 0
    gyro_rate: float | None = None  # the last fresh frame's yaw rate (rad/s)
    gyro_same: int = 0  # the fresh frames since, with the very same rate
    gyro_stuck: bool = False  # (:func:`take_gyro`: not used until its rate moves again)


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
    monitor: MonitorState = field(default_factory=MonitorState)  # the speed monitors'
    # The pose may be off by more than odometry drift (a resume, a rebase), shown in the
    # status; the pose is unknown (a restart that could not resume): STANDBY/POSE_UNKNOWN
    # until a new goal; where the odometry resumes at the first encoder frame after a restart.
    pose_uncertain: bool = False
    pose_unknown: bool = False
    resume: ResumePoint | None = None
    # The brake commands of the last two ticks, newest first: what BrakeStatus may show (one
    # of them, the node's latency); since when (s) it has shown neither, if it has.
    commanded: tuple[BrakeCommand, ...] = ()
    brake_disagree_since: float | None = None
    brake_mismatch: bool = False
    # The last time (s) a frame of each PC-only message was heard (a second controller).
    foreign_seen: Mapping[str, float] = field(default_factory=dict)
    # The encoder frames' bookkeeping, and each input message's repeated counters.
    encoder: EncoderCheck = field(default_factory=EncoderCheck)
    senders: Mapping[str, SenderWatch] = field(default_factory=dict)
    paces: Mapping[str, Pace] = field(default_factory=dict)
    aiding: Aiding = field(default_factory=lambda: Aiding())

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
    speed_limiting: bool = False  # a speed monitor raised the gains (:func:`limit_speed`)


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
        return evolve(self, events=(*self.events, (name, fields)))

    def fault(self, *reasons: FallbackReason) -> Working:
        """With more faults seen (ranked later, by :data:`FAULT_ORDER`)."""
        return evolve(self, faults=(*self.faults, *reasons)) if reasons else self

    def with_state(self, **changes: Any) -> Working:
        """With ``changes`` to the state being built (``evolve(self, state=evolve(self.state,
        **changes))``, the outer copy inline: the tick's most frequent copy)."""
        new = _new(Working)
        d = new.__dict__
        d.update(self.__dict__)
        d["state"] = evolve(self.state, **changes)
        return new

    def decide(
        self, mode: Mode, reason: FallbackReason, K: tuple[float, float], **kw: Any
    ) -> Working:
        """Decided: the tick ends here (gains ``K`` in N m s/rad; ``kw``: :class:`Decision`)."""
        return evolve(self, decision=Decision(mode, reason, K, **kw))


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
            w = evolve(w, reset=True)
        elif c.kind == CommandKind.POSE_FIX and c.pose is not None and c.sigma is not None:
            w = take_fix(w, c.pose, c.sigma, "command", env)
    return w


def frame_status(fr: Frame, max_lost: int) -> tuple[bool, tuple[FallbackReason, ...]]:
    """Whether an input frame's E2E status lets its values be used, and its faults."""
    st = fr.status
    if st is FrameStatus.OK:
        return True, ()
    if st is FrameStatus.SKIPPED:  # fresh values; accumulated counts lose no distance, but
        # more than max_lost lost is an E2E error, and a frame that failed its check is not
        # used (a replayed frame's counter looks like a large skip)
        return (True, ()) if fr.lost <= max_lost else (False, (R.E2E_ERROR,))
    if st in (FrameStatus.CRC_ERROR, FrameStatus.WRONG_LENGTH):
        return False, (R.E2E_ERROR,)
    if st is FrameStatus.OUT_OF_RANGE:
        return False, (R.OUT_OF_RANGE,)
    return False, ()  # REPEATED: stale values, counted by the receiver


def content_fault(name: str, sig: Mapping[str, Any]) -> FallbackReason | None:
    """The node's own word on its values: ``None`` when they are usable."""
    try:  # (the common case first: every value a finite number, in one pass in C)
        finite = all(map(math.isfinite, sig.values()))
    except (TypeError, OverflowError):
        finite = False
    if not finite:  # (then value by value, as ever: an int is always finite)
        for v in sig.values():
            if not (isinstance(v, int) or math.isfinite(v)):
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


def track(
    w: Working,
    name: str,
    t: float,
    signals: Mapping[str, Any],
    senders: Mapping[str, SenderWatch] | None = None,
) -> Working:
    """Input ``name`` fresh at ``t`` (s) with ``signals``; and ``senders`` as the state's
    sender watches if given (the frame's own update, deferred by :func:`read_frame` to make
    both in one copy of the state)."""
    tracks = {**w.state.tracks, name: Track(t, signals)}
    if senders is None:
        return w.with_state(tracks=tracks)
    return w.with_state(tracks=tracks, senders=senders)


def with_senders(w: Working, senders: Mapping[str, SenderWatch] | None) -> Working:
    """``w`` with ``senders`` as the state's sender watches, if given (deferred by
    :func:`read_frame`)."""
    return w if senders is None else w.with_state(senders=senders)


def resume_estimate(w: Working, counts: tuple[int, int], t: float, env: Env) -> Working:
    """The odometry at the first encoder frame after a restart, from the saved pose: the
    step from the saved counts is motion (one step) if its rim distance (m) is at most
    ``resume_max_speed_mps`` times the time since they were saved, else not (the saved pose
    with ``counts`` as the reference). :mod:`walkerd.daemon.persistence` says why."""
    rp, enc, d = w.state.resume, env.encoders, env.cfg.daemon
    assert rp is not None
    k = 2.0 * math.pi / enc.counts_per_rev
    dr = enc.delta(counts[0], rp.counts[0]) * k
    dl = enc.delta(counts[1], rp.counts[1]) * k
    elapsed = t - rp.t
    params = env.planner.params
    moved = params.r * max(abs(dr), abs(dl))
    plausible = moved <= d.resume_max_speed_mps * max(elapsed, enc.period)
    odo = Odometry.start(rp.pose, 0.0, 0.0)
    if plausible:
        odo = odo.update(dr, dl, max(elapsed, enc.period), params)
    pose = (odo.x, odo.y, odo.theta)
    w = w.event(
        "resume_odometry",
        {
            "integrated": plausible,
            "moved_m": moved,
            "elapsed_s": elapsed,
            "pose": list(pose),
            "counts": list(counts),
            "saved_counts": list(rp.counts),
        },
    )
    fused = new_localiser(pose, env, uncertain=True, bias=rp.gyro_bias)
    return w.with_state(estimate=Estimate.start(pose, counts, fused), resume=None)


def odometry_params(env: Env) -> WalkerParams:
    """The model with the odometry's (calibrated) half track."""
    return env.odometry or env.planner.params


UNCERTAIN_SIGMA = (1.0, 0.5)
"""The pose's 1 sigma (m, rad) when it starts uncertain (a resume, a rebase): a pose fix
then is taken unless far beyond it."""
CERTAIN_SIGMA_M = 0.1
"""An accepted pose fix that leaves the position known to this (1 sigma, m) or better makes
an uncertain pose certain again."""


def new_localiser(
    pose: Pose, env: Env, uncertain: bool, bias: tuple[float, float] | None = None
) -> Localiser | None:
    """The fused pose estimate at ``pose`` (``None`` without the estimator's parameters),
    with the gyro's ``bias`` and its 1 sigma (rad/s) if known (a resume)."""
    if env.fusion is None or env.wheels is None:
        return None
    sx, sth = UNCERTAIN_SIGMA if uncertain else (0.0, 0.0)
    loc = Localiser.start(pose, env.wheels, env.fusion, env.cfg.daemon.speed_window_frames, sx, sth)
    if bias is not None:
        loc = loc.with_bias(*bias)
    return loc.wheels(0.0, 0.0, 0.0, False)  # (the odometry's accumulated angles start at 0)


def gyro_fresh(s: DaemonState, t: float, env: Env) -> bool:
    """Whether the gyro's last fresh frame is within its DBC timeout at ``t`` (s), and the
    gyro not stuck (:func:`take_gyro`)."""
    a = s.aiding
    g = a.gyro_t
    return g is not None and t - g <= env.gyro_timeout + TIME_EPS and not a.gyro_stuck


STUCK_GYRO_FRAMES = 50
"""Fresh ImuData frames with the very same yaw rate (0.5 s at 100 Hz; a live gyro's noise
changes its reading every sample) after which a gyro whose rate the wheels contradict is
stuck."""
STUCK_GYRO_RADPS = 0.05
"""The wheels' yaw rate (rad/s) that far from a gyro reading the same rate frame after frame
contradicts it: beyond a bias (1e-3), a differential wheel radius (a few 1e-3) or the
quantisation of either."""


def take_gyro(w: Working, fr: Frame, t: float, env: Env) -> Working:
    """A fresh ImuData frame at tick time ``t`` (s): its yaw rate into the fused pose, over
    the node periods since the last one (alive counters, :func:`frame_periods`); an invalid
    or saturated sample is not used. ``gyro_restored`` if it had been lost.

    A gyro stuck on one reading (a frozen sensor sending fresh frames: the walker had been
    guided in circles): :data:`STUCK_GYRO_FRAMES` readings of the very same rate while the
    wheels' yaw rate is :data:`STUCK_GYRO_RADPS` or more away from it is a ``gyro_stuck``
    warning; its rate is not used (the heading is the odometry's) and the pose is uncertain,
    until a reading differs (``gyro_unstuck``)."""
    s = w.state
    a = s.aiding
    sig = fr.signals
    if not sig.get("valid", True) or sig.get("saturated", False):
        return w
    rate = float(sig["yaw_rate"])
    same = a.gyro_same + 1 if rate == a.gyro_rate else 0
    if a.gyro_stuck and not same:
        w = w.event("gyro_unstuck", {"rate": rate})
    elif not a.gyro_stuck and same >= STUCK_GYRO_FRAMES and s.estimate is not None:
        wheels = s.estimate.speeds()[1]  # (asked only once a reading has stood that long)
        if abs(wheels - rate) >= STUCK_GYRO_RADPS:
            fields = {"rate": rate, "frames": same + 1, "wheels_radps": wheels}
            w = uncertain(w.event("gyro_stuck", fields), "gyro_stuck")
            a = evolve(a, gyro_stuck=True)
    if a.gyro_stuck and same:
        aiding = evolve(a, gyro_t=t, gyro_counter=fr.counter, gyro_rate=rate, gyro_same=same)
        return w.with_state(aiding=aiding)  # (not used: the heading is the odometry's)
    # Each frame is the mean rate over its own period; over lost frames (a skipped counter)
    # this one's rate stands for theirs. After the gyro was lost the heading came from the
    # odometry in the gap: one period then.
    n = 1
    if (
        not a.gyro_lost
        and a.gyro_counter is not None
        and a.gyro_t is not None
        and fr.counter is not None
    ):
        n = periods_between(
            fr.counter, a.gyro_counter, t - a.gyro_t, env.gyro_period, COUNTER_MODULUS
        )
    if a.gyro_lost:
        w = w.event("gyro_restored", {"lost_since": a.gyro_t})
    aiding = evolve(
        a,
        gyro_t=t,
        gyro_counter=fr.counter,
        gyro_lost=False,
        gyro_rate=rate,
        gyro_same=same,
        gyro_stuck=False,
    )  # (the watch and the frame's own fields: one copy)
    est = w.state.estimate  # (``uncertain`` may have widened it)
    if est is None or est.fused is None:
        return w.with_state(aiding=aiding)
    fused = est.fused.gyro(t, rate, n * env.gyro_period)
    return w.with_state(aiding=aiding, estimate=est.with_fused(fused))


def take_fix(w: Working, pose: Pose, sigma: tuple[float, float], source: str, env: Env) -> Working:
    """A pose fix (m, m, rad) with its 1-sigma uncertainty (m, rad) from an external localiser:
    fused if consistent with the estimate (``pose_fix``), else rejected (``pose_fix_rejected``,
    a warning: a jump beyond its uncertainty). An accepted fix that leaves the position known
    to :data:`CERTAIN_SIGMA_M` makes an uncertain pose certain (``pose_certain``)."""
    s = w.state
    a = s.aiding
    est = s.estimate
    fields: dict[str, Any] = {"pose": list(pose), "sigma": list(sigma), "source": source}
    rejected = w.with_state(aiding=evolve(a, fixes_rejected=a.fixes_rejected + 1))
    if not (all(map(math.isfinite, (*pose, *sigma))) and min(sigma) >= 0.0):
        return rejected.event("pose_fix_rejected", {**fields, "why": "invalid"})
    if est is None or est.fused is None:
        return rejected.event("pose_fix_rejected", {**fields, "why": "no estimate"})
    fused, out = est.fused.fix(pose[0], pose[1], pose[2], sigma[0], sigma[1])
    if not out.accepted:
        return rejected.event("pose_fix_rejected", {**fields, "why": "implausible", "d2": out.d2})
    w = w.with_state(
        estimate=est.with_fused(fused), aiding=evolve(a, fixes_accepted=a.fixes_accepted + 1)
    )
    w = w.event("pose_fix", {**fields, "d2": out.d2, "correction": [out.dx, out.dy, out.dtheta]})
    if s.pose_uncertain and fused.pose.sigma_xy <= CERTAIN_SIGMA_M:
        w = w.with_state(pose_uncertain=False).event("pose_certain", {"by": source})
    return w


def calibrate_brakes(w: Working, env: Env) -> Working:
    """The decided gains as sent to brakes whose torque per commanded gain the calibration
    measured (:func:`~walkerd.control.shaping.sent_gains`): the torque wanted is applied."""
    d = w.decision
    if d is None or env.brake_gain == (1.0, 1.0):
        return w
    return evolve(w, decision=evolve(d, K=sent_gains(d.K, env.brake_gain, env.planner.K_max)))


def uncertain(w: Working, cause: str) -> Working:
    """The pose uncertain from now on (module docstring), with a ``pose_uncertain`` event
    the first time; the fused pose's uncertainty grown by :data:`UNCERTAIN_SIGMA` (a pose
    fix is then taken unless far beyond it; not for an arrival, which changes nothing)."""
    est = w.state.estimate
    if cause != "arrival" and est is not None and est.fused is not None:
        w = w.with_state(estimate=est.with_fused(est.fused.widened(*UNCERTAIN_SIGMA)))
    if w.state.pose_uncertain:
        return w
    return w.with_state(pose_uncertain=True).event("pose_uncertain", {"cause": cause})


def frame_periods(
    counter: int | None, last_t: float | None, fr: Frame, t: float, enc: Encoders
) -> int:
    """Node periods from a frame with alive counter ``counter`` taken at tick time
    ``last_t`` (s) to ``fr`` at ``t`` (:func:`~walkerd.control.estimator.periods_between`);
    without them, the frames the receiver saw lost, plus one."""
    if fr.counter is None or counter is None or last_t is None:
        return 1 + fr.lost
    return periods_between(fr.counter, counter, t - last_t, enc.period, enc.counter_modulus)


def pushed(w: Working, env: Env) -> bool:
    """Force on the handle: the last force at least ``controller.F_min`` (either way)."""
    sig = w.state.tracks["HandleForce"].signals
    if not sig:
        return False
    return abs(float(sig.get("force", 0.0))) >= env.cfg.controller.F_min


def estimate(
    w: Working,
    fr: Frame,
    t: float,
    env: Env,
    senders: Mapping[str, SenderWatch] | None = None,
) -> Working:
    """The odometry from one usable EncoderData frame, and its track, if its step is motion.

    The step is from the last accepted counts, over the periods since that frame
    (:func:`frame_periods`). A wheel found stuck and still standing: WHEEL_STUCK, not
    integrated. A step no walker makes (:func:`~walkerd.control.estimator.implausible`,
    ``env.motion``): IMPLAUSIBLE_MOTION, not integrated (:func:`confirm_baseline`). A step
    after which a wheel has stood, under a push, while the other turned more than
    ``max_pivot_rad`` about it explains: WHEEL_STUCK, not integrated, the pose uncertain.

    ``senders``: the frame's sender watches, deferred by :func:`read_frame` (made with the
    step in one copy of the state; nothing here reads them)."""
    counts = (int(fr.signals["counts_r"]), int(fr.signals["counts_l"]))
    s, enc = w.state, env.encoders
    est = s.estimate
    if est is None and s.resume is not None:
        return track(resume_estimate(w, counts, t, env), "EncoderData", t, fr.signals, senders)
    if est is None:
        fused = new_localiser(env.cfg.daemon.start_pose, env, s.pose_uncertain)
        est = Estimate.start(env.cfg.daemon.start_pose, counts, fused)
        w = w.with_state(estimate=est, encoder=EncoderCheck(fr.counter, t))
        return track(w, "EncoderData", t, fr.signals, senders)
    chk = s.encoder
    watch = chk.stuck or StuckWatch.start(est.counts)
    periods = frame_periods(chk.counter, chk.t, fr, t, enc)
    # (the checks and the step in one call: a wheel stuck and standing, an implausible step,
    # a wheel found stuck after it; each wheel off its anchor, ``moved``, used below too)
    a = advance(
        est,
        watch,
        counts,
        periods,
        enc,
        env.motion,
        pushed(w, env),
        odometry_params(env),
        t,
        gyro_fresh(s, t, env),
    )
    if a.standing:
        return with_senders(w, senders).fault(R.WHEEL_STUCK)
    if a.why is not None:
        return confirm_baseline(with_senders(w, senders), fr, t, counts, a.why, env)
    new, after, moved = a.est, a.after, a.moved
    if new is None:
        assert after is not None  # (past the implausible check: the watch after the step)
        return found_stuck(with_senders(w, senders), after, a.stuck)
    # The check after this frame without its snapshots (what :meth:`EncoderCheck.snapshot`
    # of it holds), then with them.
    bare = evolve(
        chk,
        counter=fr.counter,
        t=t,
        before=None,
        chain=None,
        stuck=after,
        data=fr.data,
        stood=(None, None),
    )
    snap = (new, bare)
    stood = (snap if moved[0] else chk.stood[0], snap if moved[1] else chk.stood[1])
    nxt = evolve(bare, before=chk.snapshot(est), stood=stood)
    tracks = {**w.state.tracks, "EncoderData": Track(t, fr.signals)}  # (:func:`track`, one copy)
    if senders is None:
        return w.with_state(estimate=new, encoder=nxt, tracks=tracks)
    return w.with_state(estimate=new, encoder=nxt, tracks=tracks, senders=senders)


def found_stuck(w: Working, watch: StuckWatch, stuck: tuple[bool, bool]) -> Working:
    """A wheel found stuck (``watch``, ``stuck``): WHEEL_STUCK, a ``wheel_stuck`` event, the
    pose uncertain, and the odometry back at the frame that wheel last moved (the frames
    since counted a pivot there may not have been); when it turns again, the step from there
    is motion if plausible (accumulated counts: no distance is lost)."""
    i = 0 if stuck[0] else 1
    chk = w.state.encoder
    snap = chk.stood[i]
    fields = {"wheel": ("right", "left")[i], "other_rad": watch.travel[i], "since": None}
    if snap is None:
        w = w.with_state(encoder=evolve(chk, stuck=watch, chain=None))
    else:
        est, old = snap
        fields["since"] = old.t
        est = rewind(w.state, est)
        w = w.with_state(estimate=est, encoder=evolve(old, stuck=watch, stood=(snap, snap)))
    return uncertain(w.fault(R.WHEEL_STUCK).event("wheel_stuck", fields), "wheel_stuck")


def confirm_baseline(
    w: Working, fr: Frame, t: float, counts: tuple[int, int], why: Implausibility, env: Env
) -> Working:
    """An implausible step, not integrated: IMPLAUSIBLE_MOTION (an ``implausible_motion``
    event at the first of an episode: none in the ``fault_clear_s`` before); the last
    accepted counts stay the baseline. The frame extends the chain of rejected frames that
    are plausible each from the one before (or starts a new one); once ``rebase_frames``
    are (the node restarted, its counts reset), the chain is the estimate (pose kept, the
    motion since its first frame integrated; the step to that frame lost):
    ``encoder_rebase``, pose uncertain."""
    s, enc, lim = w.state, env.encoders, env.motion
    est, chk = s.estimate, s.encoder
    assert est is not None  # (estimate: started)
    c, last = chk.chain, chk.implausible_t
    if last is None or t - last > env.cfg.daemon.fault_clear_s + TIME_EPS:  # a new episode
        fields = {"why": why, "counts": list(counts), "last": list(est.counts)}
        w = w.event("implausible_motion", fields)
    chk = evolve(chk, implausible_t=t)
    if c is not None:
        n = frame_periods(c.counter, c.t, fr, t, enc)
        if implausible(c.est, counts, n, enc, lim) is None:
            odo = odometry_params(env)
            c = Chain(c.est.update(counts, n, enc, odo, t), fr.counter, t, c.frames + 1)
        else:
            c = None
    if c is None:
        c = Chain(est.rebase(counts), fr.counter, t)
    if c.frames < env.cfg.daemon.rebase_frames:
        return w.fault(R.IMPLAUSIBLE_MOTION).with_state(encoder=evolve(chk, chain=c))
    w = w.event("encoder_rebase", {"counts": list(counts), "frames": c.frames})
    fresh = EncoderCheck(fr.counter, t, data=fr.data, implausible_t=chk.implausible_t)
    w = uncertain(w.with_state(estimate=c.est, encoder=fresh), "rebase")
    return track(w, "EncoderData", t, fr.signals)


def undo_twin(w: Working, fr: Frame, twin: bytes) -> Working:
    """A REPEATED EncoderData frame with other bytes than ``twin``, the fresh frame of its
    counter: one of the two is forged, so if ``twin`` is the last accepted frame its step is
    undone (``encoder_undo``)."""
    chk = w.state.encoder
    if chk.before is None or chk.counter != fr.counter or chk.data != twin:
        return w
    est, prev = chk.before
    w = w.event("encoder_undo", {"counter": fr.counter})
    return w.with_state(estimate=rewind(w.state, est), encoder=prev)


def rewind(s: DaemonState, to: Estimate) -> Estimate:
    """The estimate back at ``to`` (a snapshot: the encoder steps since are doubted), its
    fused pose keeping the heading the gyro has measured since (:meth:`Localiser.rewound`)
    while the gyro is not lost."""
    cur = s.estimate
    if cur is None or cur.fused is None or to.fused is None or s.aiding.gyro_lost:
        return to
    if s.aiding.gyro_t is None:
        return to
    return to.with_fused(cur.fused.rewound(to.fused))


def watch_sender(
    w: Working, fr: Frame, env: Env
) -> tuple[Working, bool, Mapping[str, SenderWatch] | None]:
    """Whether input (or aid) frame ``fr`` may be used: not if its message has a second
    sender.

    A REPEATED frame whose bytes differ from the message's last fresh frame (a sender one
    counter ahead: the genuine frames arrive REPEATED), or more than
    ``max_repeated_frames`` REPEATED among the message's last ``repeat_window_frames``
    frames with a valid CRC, is a second sender: the message is suspect until neither holds
    over its window (DUPLICATE_SENDER every tick meanwhile, :func:`read_frames`; a
    ``duplicate_sender`` event at the onset). EncoderData: the twin's step is undone
    (:func:`undo_twin`) and the pose is uncertain.

    The third of the result: the state's new sender watches when they are the frame's only
    change here (the tick's common case: no event, no second sender now or before), for the
    caller to make with the frame's next change in one copy (:func:`read_frame`); else
    ``None``, ``w`` holding them already."""
    if fr.counter is None or fr.name is None or not (fr.fresh or fr.status is FrameStatus.REPEATED):
        return w, True, None
    d, name = env.cfg.daemon, fr.name
    sw = w.state.senders.get(name, NO_SENDER_WATCH)
    if fr.status is FrameStatus.REPEATED:
        code, data = (REPEATED_SAME if fr.data == sw.data else REPEATED_OTHER), sw.data
    else:
        code, data = FRESH_FRAME, fr.data
    recent = (*sw.recent, code)[-d.repeat_window_frames :]
    other = REPEATED_OTHER in recent
    suspect = other or len(recent) - recent.count(FRESH_FRAME) > d.max_repeated_frames
    senders = {**w.state.senders, name: SenderWatch(data, recent, suspect)}
    if not (suspect or sw.suspect or code == REPEATED_OTHER):
        return w, True, senders  # (deferred: nothing below applies)
    w = w.with_state(senders=senders)
    if code == REPEATED_OTHER and name == "EncoderData":
        w = undo_twin(w, fr, data)
    if suspect and not sw.suspect:
        why = "payload" if other else "rate"
        w = w.event("duplicate_sender", {"message": name, "why": why, "counter": fr.counter})
        if name == "EncoderData":
            w = uncertain(w, "duplicate_sender")
    elif sw.suspect and not suspect:
        w = w.event("duplicate_sender_cleared", {"message": name})
    return w, not suspect, None


def keep_pace(w: Working, inp: TickInput, env: Env) -> Working:
    """The encoders' alive counter against the tick clock, tick by tick: the node periods
    it has counted from one tick's newest fresh EncoderData frame to the next, since the
    window's start (:data:`PACE_WINDOW_S`), must fit in the tick time since, give or take
    ``max_lost_frames + 2`` node periods (the newest frame of a tick was sent at most that
    long before it, frames lost before it; later frames are sent before they are read: a
    backlog after a late tick counts no time it did not take). A counter running ahead (a
    node skipping counter values while sending at its rate, each skip within
    ``max_lost_frames``: no loss, which leaves a gap in time) would stretch every step over
    periods that never passed: the walker's speed taken for a fraction of itself, Algorithm 1
    speeding it up, the speed monitors blind. E2E_ERROR then (``counter_ahead`` at the first
    of an episode); the window starts again there, so one jump (a node restart) is one
    tick."""
    fr = next(
        (
            f
            for f in reversed(inp.frames)
            if f.name == "EncoderData" and f.fresh and f.counter is not None
        ),
        None,
    )
    if fr is None or fr.counter is None:
        return w
    t, period = inp.t, env.encoders.period
    p = w.state.paces.get("EncoderData")
    if p is None:
        return w.with_state(paces={"EncoderData": Pace(t, 0, fr.counter, t)})
    n = periods_between(fr.counter, p.counter, t - p.t, period, COUNTER_MODULUS)
    periods = p.periods + n
    slack = (env.cfg.daemon.max_lost_frames + 2) * period
    ahead = periods * period > t - p.t0 + slack
    if ahead or t - p.t0 >= PACE_WINDOW_S:
        new = Pace(t, 0, fr.counter, t, ahead)
    else:
        new = Pace(p.t0, periods, fr.counter, t, ahead)
    w = w.with_state(paces={"EncoderData": new})
    if not ahead:
        return w
    if not p.ahead:
        fields = {"message": "EncoderData", "periods": periods, "elapsed_s": t - p.t0}
        w = w.event("counter_ahead", fields)
    return w.fault(R.E2E_ERROR)


def is_clear_faults(sig: Mapping[str, Any]) -> bool:
    """A NodeCommand CLEAR_FAULTS to walkerd (the PC) or to all nodes."""
    return (
        sig.get("command") == NodeCommandCode.CLEAR_FAULTS.raw
        and sig.get("target_node") in RESET_TARGETS
    )


def read_frame(w: Working, fr: Frame, t: float, env: Env) -> Working:
    """One frame at tick time ``t`` (s): an input is classified, then feeds the odometry or
    its track; an aid's (:data:`AIDS`) is watched for a second sender; a fresh GoalCommand is
    a goal. A frame of a message only walkerd sends is never input (:func:`check_foreign`):
    a CLEAR_FAULTS resets only over the control socket."""
    name = fr.name
    if name is None or name in env.pc_sent:
        return w
    if name in INPUTS:
        # (the sender watches, if deferred, are made with the track or the step: one copy)
        w, single, senders = watch_sender(w, fr, env)
        if not single:
            return w
        usable, faults = classify(fr, env.cfg.daemon.max_lost_frames)
        w = w.fault(*faults)
        if not usable:
            return with_senders(w, senders)
        if name == "EncoderData":
            return estimate(w, fr, t, env, senders)
        return track(w, name, t, fr.signals, senders)
    if name in AIDS:  # (a second sender of an aid is one as of an input: DUPLICATE_SENDER)
        w, single, senders = watch_sender(w, fr, env)
        w = with_senders(w, senders)
        if not single:
            return w
    if not fr.fresh:
        return w
    sig = fr.signals
    if name == "GoalCommand":
        return take_goal(w, (float(sig["x"]), float(sig["y"]), float(sig["theta"])), "can", env.cfg)
    if name == "ImuData":
        return take_gyro(w, fr, t, env)
    if name == "PoseFix":
        pose = (float(sig["x"]), float(sig["y"]), float(sig["theta"]))
        sigma = (float(sig["sigma_xy"]), float(sig["sigma_theta"]))
        return take_fix(w, pose, sigma, "can", env)
    return w


def read_frames(w: Working, inp: TickInput, env: Env) -> Working:
    """Every frame of the tick, in order (:func:`read_frame`); then, every tick while they
    last, DUPLICATE_SENDER for a message with a second sender and WHEEL_STUCK for a wheel
    found stuck (whether or not a frame came this tick)."""
    for fr in inp.frames:
        w = read_frame(w, fr, inp.t, env)
    s = w.state
    if any(sw.suspect for sw in s.senders.values()):
        w = w.fault(R.DUPLICATE_SENDER)
    if s.encoder.stuck is not None and any(s.encoder.stuck.stuck(env.motion)):
        w = w.fault(R.WHEEL_STUCK)
    return w


def foreign_fields(fr: Frame) -> dict[str, Any]:
    """A foreign frame for its event: id, message, E2E status and (fresh) its payload; a
    CLEAR_FAULTS to walkerd is marked ``ignored: reset``."""
    fields: dict[str, Any] = {"id": fr.frame_id, "message": fr.name, "status": fr.status.value}
    if fr.fresh:
        fields["signals"] = dict(fr.signals)
        if fr.name == "NodeCommand" and is_clear_faults(fr.signals):
            fields["ignored"] = "reset"
    return fields


def check_foreign(w: Working, inp: TickInput, env: Env) -> Working:
    """A frame of a message only walkerd sends (``env.pc_sent``), in any E2E status, is a
    second controller on the bus: FOREIGN_CONTROLLER in the tick it arrives (then latched as
    any fault). One ``foreign_frame`` event per message and episode (none of it heard for
    ``fault_clear_s`` before), with its id."""
    pc_sent = env.pc_sent
    if not any(fr.name is not None and fr.name in pc_sent for fr in inp.frames):
        return w  # (the common case: nothing to copy)
    seen = w.state.foreign_seen
    heard = dict(seen)
    for fr in inp.frames:
        if fr.name is None or fr.name not in pc_sent:
            continue
        w = w.fault(R.FOREIGN_CONTROLLER)
        last = heard.get(fr.name)
        if last is None or inp.t - last > env.cfg.daemon.fault_clear_s + TIME_EPS:
            w = w.event("foreign_frame", foreign_fields(fr))
        heard[fr.name] = inp.t
    return w.with_state(foreign_seen=heard) if heard != seen else w


# -- checks, route, modes ---------------------------------------------------------------------


def check_staleness(w: Working, inp: TickInput, env: Env) -> Working:
    """Each input last fresh more than its DBC timeout ago gives its timeout reason."""
    tracks, t, timeouts = w.state.tracks, inp.t, env.timeouts
    stale = [
        why
        for name, why in INPUTS.items()
        if (last := tracks[name].last) is not None and t - last > timeouts[name] + TIME_EPS
    ]
    return w.fault(*stale) if stale else w


def watch_gyro(w: Working, inp: TickInput, env: Env) -> Working:
    """The gyro lost (its last fresh ImuData frame older than its DBC timeout, after one was
    heard): a ``gyro_lost`` warning, once; the heading is the odometry's meanwhile (the
    paper's walker), which is no fault. Its return is ``gyro_restored``
    (:func:`take_gyro`)."""
    a = w.state.aiding
    if a.gyro_t is None or a.gyro_lost or inp.t - a.gyro_t <= env.gyro_timeout + TIME_EPS:
        return w
    w = w.with_state(aiding=evolve(a, gyro_lost=True))
    return w.event("gyro_lost", {"last": a.gyro_t, "heading": "odometry"})


def check_brake(w: Working, inp: TickInput, env: Env) -> Working:
    """A fault bit in the brake node's last status: from it, every tick, until it clears."""
    brake = w.state.tracks["BrakeStatus"].signals
    if brake and any(map(brake.get, env.brake_faults)):
        return w.fault(R.BRAKE_FAULT)
    return w


_NUMBER = (int, float)
"""A torque's types in a decoded status (``isinstance``)."""


def brake_disagreement(
    sig: Mapping[str, Any], cmds: tuple[BrakeCommand, ...], est: Estimate | None, env: Env
) -> str | None:
    """How the brake node's status disagrees with each of the commands ``cmds`` (either may
    still be in force: the node's latency), or ``None`` if it shows one of them: ``mode``,
    it applies a mode none has; ``torque``, a wheel's torque is off that command's
    ``K * wheel speed`` (saturated at ``brake.torque_max_Nm``; wheel speeds of the estimate)
    by more than ``daemon.brake_torque_tol_Nm``."""
    same = [c for c in cmds if sig.get("mode") == c[0].raw]
    if not same:
        return "mode"
    tau_r, tau_l = sig.get("torque_r"), sig.get("torque_l")
    if est is None or not (isinstance(tau_r, _NUMBER) and isinstance(tau_l, _NUMBER)):
        return None
    taus = (float(tau_r), float(tau_l))
    v, w = est.speeds()  # (``est.state()``'s v and w, without the gyro)
    speeds = wheel_speeds(v, w, env.planner.params)
    lim, tol = env.cfg.brake.torque_max_Nm, env.cfg.daemon.brake_torque_tol_Nm
    g_r, g_l = env.brake_gain  # (the torque per commanded gain the calibration measured)
    om_r, om_l = speeds
    for _, K_r, K_l in same:
        e_r = min(max(K_r * g_r * om_r, -lim), lim)
        e_l = min(max(K_l * g_l * om_l, -lim), lim)
        if abs(taus[0] - e_r) <= tol and abs(taus[1] - e_l) <= tol:
            return None
    return "torque"


def match_brake(w: Working, inp: TickInput, env: Env) -> Working:
    """BRAKE_MISMATCH once the brake node's last status has disagreed with the last two
    commands (:func:`brake_disagreement`) for ``daemon.brake_mismatch_s``, one
    ``brake_mismatch`` event at the onset. Its own fallback (``fallback_active``: that is
    BRAKE_FALLBACK) and a stale status (BRAKE_STATUS_TIMEOUT) are not compared."""
    s, t = w.state, inp.t
    tr = s.tracks["BrakeStatus"]
    sig, why = tr.signals, None
    if (
        s.commanded
        and sig
        and tr.last is not None
        and t - tr.last <= env.timeouts["BrakeStatus"] + TIME_EPS
        and not sig.get("fallback_active")
    ):
        why = brake_disagreement(sig, s.commanded, s.estimate, env)
    if why is None or not sig:
        if s.brake_disagree_since is None and not s.brake_mismatch:
            return w
        return w.with_state(brake_disagree_since=None, brake_mismatch=False)
    since = t if s.brake_disagree_since is None else s.brake_disagree_since
    w = w.with_state(brake_disagree_since=since)
    if t - since < env.cfg.daemon.brake_mismatch_s - TIME_EPS:
        return w
    if not s.brake_mismatch:
        mode, K_r, K_l = s.commanded[0]
        reported = sig.get("mode")
        w = w.with_state(brake_mismatch=True).event(
            "brake_mismatch",
            {
                "why": why,
                "commanded": mode.value,
                "K": [K_r, K_l],
                "reported": next((m.value for m in BrakeMode if m.raw == reported), reported),
                "torque": [sig.get("torque_r"), sig.get("torque_l")],
                "since": since,
            },
        )
    return w.fault(R.BRAKE_MISMATCH)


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
    gs = GuidanceState.with_route(route, pose, path.turning_radius)
    w = w.with_state(route_pending=False, guidance=gs)
    return w.event("route", {"waypoints": [list(p) for p in gs.route]})


def mode_machine(w: Working, inp: TickInput, env: Env) -> Working:
    """STARTING and FAULT decide Kc; a latched fault clears after ``fault_clear_s`` healthy,
    or at a reset while healthy (then the tick goes on to the guidance)."""
    s, t, kc = w.state, inp.t, env.planner.Kc
    brake = s.tracks["BrakeStatus"].signals
    brake_fallback = bool(brake and brake.get("fallback_active"))
    active = tuple(sorted(set(w.faults), key=FAULT_ORDER.index)) if w.faults else ()
    if s.mode is Mode.STARTING and not (
        all(tr.last is not None for tr in s.tracks.values())  # every input fresh once
        and not active
        and not brake_fallback
    ):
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


def stand_by_pose_unknown(w: Working, inp: TickInput, env: Env) -> Working:
    """A restart that could not resume (:mod:`walkerd.daemon.persistence`): Kc, STANDBY with
    reason POSE_UNKNOWN, until a new goal is given (then guidance from the odometry as it
    is, still uncertain)."""
    s = w.state
    if not s.pose_unknown:
        return w
    if s.goal is not None:
        return w.with_state(pose_unknown=False).event("pose_unknown_cleared", {"by": "goal"})
    return w.decide(Mode.STANDBY, R.POSE_UNKNOWN, env.planner.Kc)


# -- guidance ---------------------------------------------------------------------------------


def _attempt(
    w: Working, inp: TickInput, env: Env, meter: Meter, replan: bool, explain: bool
) -> Working:
    """Run the guidance step under ``meter``: ``attempt`` set, or, if it raised, Kc decided
    (CONTROLLER_EXCEPTION). ``explain``: the reason is the command's, else over budget."""
    s = w.state
    assert s.estimate is not None  # fresh: the encoder input is not stale
    x = s.estimate.state(gyro_fresh(s, inp.t, env))
    F = float(s.tracks["HandleForce"].signals["force"])  # type: ignore[index]  # fresh: has signals
    fused = s.estimate.fused
    sigma = fused.pose.sigma_xy if fused is not None else 0.0
    run = partial(env.guide, s.guidance, inp.t, x, F, replan, env.planner, env.cfg.path, sigma)
    try:
        (gs, cmd), cost = meter(run)
        why = reason_name(cmd.reason) if explain else R.REPLAN_OVER_BUDGET
        return evolve(w, attempt=Attempt(gs, cmd, cmd.replanned, cost, why))
    except Exception as exc:  # any failure of the controller gives Kc for this tick
        w = w.event("controller_exception", {"error": f"{type(exc).__name__}: {exc}"})
        w = w.with_state(exceptions=s.exceptions + 1)
        return w.decide(Mode.STANDBY, R.CONTROLLER_EXCEPTION, env.planner.Kc)


def replan_due(last: float, t: float, cfg: WalkerConfig) -> bool:
    """Whether the tick at ``t`` (s) replans: a replan period (``controller.replan_period_s``)
    since the ``last`` replan, to within half a tick (``daemon.tick_period_s``). A tick's time
    is the clock's reading when it runs, which jitters about its deadline: the replan falls
    on the tick nearest its due time, not on the one after whenever a tick runs a little
    early (with a replan every tick, a third of the ticks had not replanned)."""
    return t - last >= cfg.controller.replan_period_s - 0.5 * cfg.daemon.tick_period_s


def guide(w: Working, inp: TickInput, env: Env, meter: Meter) -> Working:
    """The guidance step (Algorithm 1) on the estimate, replanning when one is due
    (:func:`replan_due`)."""
    replan = replan_due(w.state.last_replan, inp.t, env.cfg)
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
    return evolve(w, attempt=evolve(b, cost=a.cost))


def check_gains(w: Working, inp: TickInput, env: Env) -> Working:
    """The guidance's gains if finite and within ``[0, K_max]``; else Kc (NUMERIC)."""
    a = w.attempt
    assert a is not None
    cmd = a.cmd
    K = (cmd.K_r, cmd.K_l)
    if a.guidance.arrived_uncertain and not w.state.guidance.arrived_uncertain:
        w = uncertain(w, "arrival")  # at the goal by the estimate, not known well enough
    state = evolve(w.state, guidance=a.guidance)
    K_max = env.planner.K_max
    if not (
        math.isfinite(K[0])
        and 0.0 <= K[0] <= K_max
        and math.isfinite(K[1])
        and 0.0 <= K[1] <= K_max
    ):
        w = evolve(w, state=state).event("numeric", {"K_r": K[0], "K_l": K[1]})
        return w.decide(Mode.STANDBY, R.NUMERIC, env.planner.Kc, cost=a.cost)
    mode = GUIDANCE_MODES[cmd.mode]
    d = Decision(mode, a.why, K, p=cmd.p, replanned=cmd.replanned, cost=a.cost)
    return evolve(w, state=state, decision=d)  # (the new guidance and the decision: one copy)


# -- the physical safety monitors ------------------------------------------------------------

IDLE_MONITOR = MonitorState()
"""The speed monitors' memory when not acting (compared with, never stored)."""
MONITORED = frozenset({Mode.STANDBY, Mode.REACHED, Mode.GUIDING})
"""The modes the speed monitors act in. STARTING and FAULT keep ``Kc``: there the speed they
would judge may itself be what failed."""


def released(m: MonitorState, v: float, F: float, t: float, lim: SpeedLimits) -> MonitorState:
    """The moving-without-push detector at speed ``v`` (m/s), force ``F`` (N), time ``t`` (s):
    with no push (``|F| < F_min``), a speed above the speed limit, or risen ``rise_mps`` above
    its lowest since the push ended, or above ``moving_mps`` for ``moving_s``, is a runaway;
    ``holding`` then lasts until the next push. On level ground the walker only slows down
    once let go (``Kc`` is damping), so ordinary coasting is none of these."""
    if abs(F) >= lim.F_min:
        if not m.holding and m.low is None and m.moving_since is None:
            return m  # (already so: no copy, the tick's common case)
        return evolve(m, holding=False, low=None, moving_since=None)
    low = v if m.low is None else min(m.low, v)
    since = (t if m.moving_since is None else m.moving_since) if v > lim.moving_mps else None
    runaway = (
        v > lim.speed_mps
        or v - low >= lim.rise_mps
        or (since is not None and t - since >= lim.moving_s - TIME_EPS)
    )
    return evolve(m, holding=m.holding or runaway, low=low, moving_since=since)


def overspeed_gain(v: float, lim: SpeedLimits) -> float:
    """The overspeed law at speed ``v`` (m/s): none (0) up to ``speed_mps``, then from ``Kc``
    up in proportion to the excess, ``K_max`` at ``band_mps`` above the limit (N m s/rad)."""
    e = v - lim.speed_mps
    if not e > 0.0:
        return 0.0
    return lim.Kc + (lim.K_max - lim.Kc) * min(e / lim.band_mps, 1.0)


def ramp(start: float, target: float, rate: float, dt: float, K_max: float) -> float:
    """From ``start`` towards ``target`` by at most ``rate * dt`` (N m s/rad), in
    ``[0, K_max]``."""
    step = math.inf if math.isinf(rate) else rate * max(dt, 0.0)
    return min(max(start + min(max(target - start, -step), step), 0.0), K_max)


def _episode_over(w: Working, t: float, quiet_s: float) -> Working:
    """The end of a monitor episode (an event) once it has not acted for ``quiet_s``."""
    m = w.state.monitor
    if m.episode is None or t - m.last_acted < quiet_s - TIME_EPS:
        return w
    w = w.event(
        "speed_limit_end",
        {
            "reason": str(m.episode),
            "duration_s": m.last_acted - m.since,
            "peak_speed_mps": m.peak,
        },
    )
    return w.with_state(monitor=evolve(m, episode=None, peak=0.0))


def _limiting(w: Working, m: MonitorState, v: float, K: float, why: FallbackReason) -> Working:
    """The monitor acts this tick: gains ``(K, K)``, ``speed_limiting``, and its reason (but a
    failure of the controller itself keeps its own: the watchdog must see it)."""
    d, t = w.decision, m.t
    assert d is not None and t is not None
    if m.episode is None:
        m = evolve(m, since=t, peak=v)
    if m.episode is not why:  # a new episode, or it turned from one reason to the other
        w = w.event("speed_limit", {"reason": str(why), "speed_mps": v, "K": K})
    m = evolve(m, episode=why, gain=K, last_acted=t, peak=max(m.peak, v))
    reason = d.reason if d.reason in UNHEALTHY else why
    dec = evolve(d, K=(K, K), reason=reason, p=math.nan, speed_limiting=True)
    return evolve(w.with_state(monitor=m), decision=dec)


def limit_speed(w: Working, inp: TickInput, env: Env) -> Working:
    """The physical safety monitors (ISO 13482 speed control), after the decision: an
    overspeed (:func:`overspeed_gain`) or a runaway without push (:func:`released`: towards
    ``K_max``) raises the damping above the decided gains, equally on both wheels (never a
    lock, never steering), within ``[0, K_max]`` and by at most ``K_max`` per ``ramp_s``,
    up and down; ``speed_limiting`` and the reason (OVERSPEED, MOVING_WITHOUT_PUSH) say so,
    and a ``speed_limit`` event opens each episode. While GUIDING it overrides the plan."""
    d, s, lim, t = w.decision, w.state, env.limits, inp.t
    assert d is not None
    force = s.tracks["HandleForce"].signals
    if not (lim.enabled and d.mode in MONITORED and s.estimate is not None and force):
        w = _episode_over(w, t, 0.0)
        return w if w.state.monitor == IDLE_MONITOR else w.with_state(monitor=MonitorState())
    v = abs(s.estimate.speeds()[0])  # (``s.estimate.state().v``, whatever the gyro)
    m = released(s.monitor, v, float(force["force"]), t, lim)
    over, base = overspeed_gain(v, lim), max(d.K)
    target = lim.K_max if m.holding else over
    if m.gain is None or m.t is None:  # from the decided gains, one tick's ramp
        gain = ramp(base, target, lim.rate, env.cfg.daemon.tick_period_s, lim.K_max)
    else:
        gain = ramp(m.gain, target, lim.rate, t - m.t, lim.K_max)
    if gain <= base:
        if m.gain is not None or m.t is not None:
            m = evolve(m, gain=None, t=None)
        if m is not s.monitor:
            w = w.with_state(monitor=m)
        return _episode_over(w, t, lim.quiet_s)
    m = evolve(m, t=t)
    why = (
        R.MOVING_WITHOUT_PUSH
        if m.holding
        else R.OVERSPEED
        if over > base or m.episode is None
        else m.episode
    )
    return _limiting(w, m, v, gain, why)


# -- the step ---------------------------------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    take_commands,
    read_frames,
    keep_pace,
    check_foreign,
    check_staleness,
    watch_gyro,
    check_brake,
    match_brake,
    choose_route,
    mode_machine,
    stand_by_pose_unknown,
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
    brake_mode = BrakeMode.GUIDE if guiding else BrakeMode.DAMP
    K_r, K_l = d.K
    out = make(  # (every field: without the frozen __init__'s 14 object.__setattr__)
        TickOutput,
        t=inp.t,
        mode=d.mode,
        reason=d.reason,
        K_r=K_r,
        K_l=K_l,
        brake_mode=brake_mode,
        p=d.p if guiding else math.nan,
        waypoint=s.guidance.index,
        replanned=d.replanned,
        replan_cost_s=d.cost,
        faults=d.active,
        events=events,
        pose_uncertain=s.pose_uncertain,
        speed_limiting=d.speed_limiting,
    )
    commanded = ((brake_mode, K_r, K_l), *s.commanded[:1])
    return evolve(s, mode=d.mode, reason=d.reason, commanded=commanded), out


def step(s: DaemonState, inp: TickInput, env: Env, meter: Meter) -> tuple[DaemonState, TickOutput]:
    """One tick: the stages in order until one decides, then :func:`finish`. Never raises
    for any frame content or command."""
    w = Working(s)
    for stage in STAGES:
        w = stage(w, inp, env)
        if w.decision is not None:
            break
    else:  # the guidance stages, which also take the meter
        w = guide(w, inp, env, meter)
        if w.decision is None:
            w = keep_within_budget(w, inp, env, meter)
        if w.decision is None:
            w = check_gains(w, inp, env)
    w = limit_speed(w, inp, env)
    return finish(calibrate_brakes(w, env), inp)
