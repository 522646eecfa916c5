"""Each stage of the tick alone (:mod:`walkerd.daemon.tick`): a working record in, a working
record out, with expectations taken from the DBC and the configuration, not from the code."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from testkit import BRAKE_FAULTS

from firmware_protocol import (
    BrakeMode,
    E2ESender,
    FallbackReason,
    Frame,
    FrameStatus,
    Protocol,
    Receiver,
    load,
)
from walkerd.config import WalkerConfig
from walkerd.control import dubins
from walkerd.control.algorithm1 import Reason
from walkerd.control.estimator import Estimate
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import GuidanceState
from walkerd.control.guidance import Mode as GuidanceMode
from walkerd.daemon import tick
from walkerd.daemon.env import INPUTS, Env
from walkerd.daemon.tick import (
    TIME_EPS,
    Command,
    CommandKind,
    DaemonState,
    Mode,
    TickInput,
    Track,
    Working,
)

R = FallbackReason
T = 100.0  # the tick's time in most tests, s
BRAKE_OK = {
    "mode": BrakeMode.DAMP.raw,
    "fallback_active": 0,
    **dict.fromkeys(BRAKE_FAULTS, 0),
}


@pytest.fixture(scope="module")
def proto() -> Protocol:
    return load()


@pytest.fixture(scope="module")
def env(cfg: WalkerConfig, proto: Protocol) -> Env:
    return Env.build(cfg, proto)


def frame(name: str, signals: dict, status: FrameStatus = FrameStatus.OK, lost: int = 0) -> Frame:
    fresh = status in (FrameStatus.OK, FrameStatus.SKIPPED)
    return Frame(status, 0, name, signals if fresh else {}, 0, lost, "")


def healthy(mode: Mode = Mode.STANDBY, t: float = T, **changes: object) -> DaemonState:
    """A state whose inputs were all fresh at ``t``, with an estimate at the origin."""
    tracks = {
        "EncoderData": Track(t, {"counts_r": 0, "counts_l": 0, "fault_r": 0, "fault_l": 0}),
        "HandleForce": Track(t, {"force": 10.0, "valid": 1, "saturated": 0}),
        "BrakeStatus": Track(t, BRAKE_OK),
    }
    est = Estimate.start((0.0, 0.0, 0.0), (0, 0))
    return replace(DaemonState(mode=mode, tracks=tracks, estimate=est), **changes)


def gcmd(K=(1.0, 2.0), mode=GuidanceMode.GUIDE, reason=Reason.GUIDING, replanned=False):
    return GuidanceCommand(K[0], K[1], mode, reason, 0, 0.5, None, replanned)


# -- commands -----------------------------------------------------------------------------------


def test_command_kinds_are_the_operator_words() -> None:
    assert CommandKind.GOAL == "goal" and Command("goal", (1.0, 2.0, 0.0)).kind == CommandKind.GOAL
    assert {k.value for k in CommandKind} == {"goal", "clear_goal", "reset", "pose_fix"}


def test_take_commands_goal_clear_reset(env: Env, cfg: WalkerConfig) -> None:
    w = Working(DaemonState())
    w = tick.take_commands(w, TickInput(T, (), (Command(CommandKind.GOAL, (3.0, 4.0, 0.5)),)), env)
    assert w.state.goal == (3.0, 4.0, 0.5) and w.state.route_pending
    assert w.events == (("goal", {"pose": [3.0, 4.0, 0.5], "source": "command"}),)
    cmds = (Command("x"), Command(CommandKind.CLEAR_GOAL), Command(CommandKind.RESET))
    w = tick.take_commands(w, TickInput(T, (), cmds), env)
    assert w.state.goal is None and not w.state.route_pending and w.reset
    assert w.events[-1] == ("goal_cleared", {})


def test_a_goal_outside_the_workspace_is_rejected(env: Env, cfg: WalkerConfig) -> None:
    ws = cfg.path.workspace_m
    for pose in ((ws + 0.01, 0.0, 0.0), (0.0, -ws - 0.01, 0.0), (math.nan, 0.0, 0.0), None):
        w = Working(DaemonState(goal=(1.0, 1.0, 0.0)))
        w = tick.take_commands(w, TickInput(T, (), (Command(CommandKind.GOAL, pose),)), env)
        assert w.state.goal == (1.0, 1.0, 0.0) and not w.state.route_pending, pose
        ((name, fields),) = w.events
        assert name == "goal_rejected" and fields["workspace_m"] == ws
    edge = (-ws, ws, 3.0)  # on the boundary: accepted
    w = tick.take_commands(Working(DaemonState()), TickInput(T, (), (Command("goal", edge),)), env)
    assert w.state.goal == edge


def test_goal_frame_is_a_command_and_clear_faults_frame_never_is(env: Env) -> None:
    """GoalCommand (the HMI's) is a goal; NodeCommand is the PC's own message: a frame of it
    is a second controller (tests/daemon/test_foreign_senders.py), never a reset."""
    goal = frame("GoalCommand", {"x": 2.0, "y": -1.0, "theta": 0.25})
    w = tick.read_frame(Working(DaemonState()), goal, T, env)
    assert w.state.goal == (2.0, -1.0, 0.25) and w.events[0][1]["source"] == "can"
    for target in (0, 1, 2, 4):
        clear = frame("NodeCommand", {"command": 240, "target_node": target})  # CLEAR_FAULTS
        w = tick.read_frame(Working(DaemonState()), clear, T, env)
        assert not w.reset and w.state == DaemonState() and not w.events
    stop = frame("NodeCommand", {"command": 2, "target_node": 1})  # STOP to the PC
    assert not tick.read_frame(Working(DaemonState()), stop, T, env).reset


# -- frames -------------------------------------------------------------------------------------


def test_classify_by_e2e_status(cfg: WalkerConfig) -> None:
    n = cfg.daemon.max_lost_frames
    force = {"force": 5.0, "valid": 1, "saturated": 0}
    cases = {
        (FrameStatus.OK, 0): (True, ()),
        (FrameStatus.SKIPPED, n): (True, ()),
        (FrameStatus.SKIPPED, n + 1): (False, (R.E2E_ERROR,)),  # failed: never used
        (FrameStatus.REPEATED, 0): (False, ()),
        (FrameStatus.CRC_ERROR, 0): (False, (R.E2E_ERROR,)),
        (FrameStatus.WRONG_LENGTH, 0): (False, (R.E2E_ERROR,)),
        (FrameStatus.OUT_OF_RANGE, 0): (False, (R.OUT_OF_RANGE,)),
    }
    for (status, lost), want in cases.items():
        assert tick.classify(frame("HandleForce", force, status, lost), n) == want, status


def test_classify_by_content(cfg: WalkerConfig) -> None:
    n = cfg.daemon.max_lost_frames
    assert tick.classify(frame("HandleForce", {"force": 0.0, "valid": 0, "saturated": 0}), n) == (
        False,
        (R.SENSOR_INVALID,),
    )
    assert tick.classify(frame("HandleForce", {"force": 200.0, "valid": 1, "saturated": 1}), n)[
        1
    ] == (R.SENSOR_INVALID,)
    enc = {"counts_r": 0, "counts_l": 0, "fault_r": 1, "fault_l": 0}
    assert tick.classify(frame("EncoderData", enc), n) == (False, (R.SENSOR_INVALID,))
    nan = frame(
        "HandleForce", {"force": math.nan, "valid": 1, "saturated": 0}, FrameStatus.SKIPPED, n + 1
    )
    assert tick.classify(nan, n) == (False, (R.E2E_ERROR,))  # failed E2E: not looked at
    assert tick.classify(nan._replace(lost=n), n) == (False, (R.NON_FINITE_INPUT,))


def test_a_replayed_frame_is_not_used(env: Env, proto: Protocol) -> None:
    """The same bytes twice (a replay on the bus): the copy is REPEATED, its values unused."""
    tx, rx = E2ESender(proto), Receiver(proto, node="PC")
    out = tx.encode("HandleForce", {"force": 42.0, "valid": 1, "saturated": 0})
    first = rx.decode(out.arbitration_id, out.data, timestamp=T)
    copy = rx.decode(out.arbitration_id, out.data, timestamp=T + 0.01)
    assert copy.status is FrameStatus.REPEATED
    s = healthy(t=T - 1.0)
    w = tick.read_frames(Working(s), TickInput(T, (first,)), env)
    assert w.state.tracks["HandleForce"] == Track(T, {"force": 42.0, "valid": 1, "saturated": 0})
    w2 = tick.read_frames(w, TickInput(T + 0.01, (copy,)), env)
    # (one copy is counted, not a second sender: tests/daemon/test_frame_integrity.py)
    assert replace(w2.state, senders=w.state.senders) == w.state
    assert w2.faults == () and w2.events == ()


def test_estimate_starts_then_integrates(env: Env, cfg: WalkerConfig) -> None:
    cpr = env.encoders.counts_per_rev
    enc = {"counts_r": 7, "counts_l": -3, "fault_r": 0, "fault_l": 0}
    w = tick.estimate(Working(DaemonState()), frame("EncoderData", enc), T, env)
    est = w.state.estimate
    assert est is not None and est.counts == (7, -3)
    assert tuple(est.state()[:3]) == cfg.daemon.start_pose
    assert w.state.tracks["EncoderData"].last == T
    step = {**enc, "counts_r": 7 + cpr // 100, "counts_l": -3 + cpr // 100}
    w = tick.estimate(w, frame("EncoderData", step), T + 0.01, env)
    assert w.state.estimate.odometry.wheel_r == pytest.approx(2 * math.pi * (cpr // 100) / cpr)
    assert w.faults == ()


def test_an_encoder_jump_is_a_fault_not_motion(env: Env, cfg: WalkerConfig) -> None:
    """A step of a wheel faster than ``max_wheel_speed_mps`` at the ground (a glitch, a node
    reset): IMPLAUSIBLE_MOTION, not integrated: the pose and the baseline counts kept, the
    input not fresh (rebasing: tests/daemon/test_plausibility.py)."""
    s = healthy(t=T - 0.01)
    period = env.encoders.period
    rate = cfg.daemon.max_wheel_speed_mps / cfg.robot.r  # rad/s
    jump = math.ceil(rate * period / (2 * math.pi) * env.encoders.counts_per_rev) + 2
    enc = {"counts_r": jump, "counts_l": 0, "fault_r": 0, "fault_l": 0}
    w = tick.estimate(Working(s), frame("EncoderData", enc), T, env)
    assert w.faults == (R.IMPLAUSIBLE_MOTION,) and w.events[0][0] == "implausible_motion"
    assert w.state.estimate == s.estimate
    assert w.state.tracks["EncoderData"].last == T - 0.01


# -- checks -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(INPUTS))
def test_a_stale_input_gives_its_timeout_reason_just_past_timeout(
    env: Env, proto: Protocol, name: str
) -> None:
    """Only ``name`` is old: not stale at its DBC timeout (within TIME_EPS), stale past it."""
    timeout = float(proto.message(name).timeout)
    for t0 in (0.0, 12345.678901):
        s = healthy(t=t0 + timeout)
        s = replace(s, tracks={**s.tracks, name: replace(s.tracks[name], last=t0)})
        at = tick.check_staleness(Working(s), TickInput(t0 + timeout + 0.5 * TIME_EPS), env)
        past = tick.check_staleness(Working(s), TickInput(t0 + timeout + 2 * TIME_EPS), env)
        assert at.faults == () and past.faults == (INPUTS[name],), t0
    assert INPUTS == {
        "EncoderData": R.ENCODER_TIMEOUT,
        "HandleForce": R.FORCE_TIMEOUT,
        "BrakeStatus": R.BRAKE_STATUS_TIMEOUT,
    }


def test_an_input_never_seen_is_not_stale(env: Env) -> None:
    assert tick.check_staleness(Working(DaemonState()), TickInput(1e6), env).faults == ()


@pytest.mark.parametrize("bit", BRAKE_FAULTS)
def test_a_brake_fault_bit_is_a_brake_fault(env: Env, bit: str) -> None:
    s = healthy()
    assert tick.check_brake(Working(s), TickInput(T), env).faults == ()
    tracks = {**s.tracks, "BrakeStatus": Track(T - 1.0, {**BRAKE_OK, bit: 1})}
    w = tick.check_brake(Working(replace(s, tracks=tracks)), TickInput(T), env)
    assert w.faults == (R.BRAKE_FAULT,)


# -- route --------------------------------------------------------------------------------------


def test_choose_route_to_a_pending_goal(env: Env, cfg: WalkerConfig) -> None:
    goal = (4.0, 3.0, 1.0)
    w = Working(healthy(goal=goal, route_pending=True))
    out = tick.choose_route(w, TickInput(T), env)
    assert not out.state.route_pending and out.state.guidance.route[-1] == goal
    assert out.events == (("route", {"waypoints": [list(p) for p in out.state.guidance.route]}),)
    waiting = Working(replace(w.state, estimate=None))  # no pose yet: the route waits
    assert tick.choose_route(waiting, TickInput(T), env) == waiting


def test_choose_route_rejects_a_goal_without_a_path(env: Env, monkeypatch) -> None:
    def no_path(*a, **k):
        raise dubins.DubinsError("no Dubins word connects these poses")

    monkeypatch.setattr(dubins, "waypoints", no_path)
    gs = GuidanceState.with_route(((1.0, 1.0, 0.0),))
    w = Working(healthy(goal=(4.0, 3.0, 1.0), route_pending=True, guidance=gs))
    out = tick.choose_route(w, TickInput(T), env)
    assert out.state.goal is None and out.state.guidance == GuidanceState()
    assert not out.state.route_pending and out.events[0][0] == "goal_rejected"


# -- the mode machine ---------------------------------------------------------------------------


def test_starting_until_every_input_was_fresh_and_the_brake_left_its_fallback(
    env: Env, cfg: WalkerConfig
) -> None:
    s = healthy(Mode.STARTING)
    assert tick.mode_machine(Working(s), TickInput(T), env).decision is None
    unseen = replace(s, tracks={**s.tracks, "HandleForce": Track()})
    d = tick.mode_machine(Working(unseen), TickInput(T), env).decision
    assert (d.mode, d.reason, d.K) == (Mode.STARTING, R.STARTING, cfg.controller.Kc)
    fb = replace(
        s, tracks={**s.tracks, "BrakeStatus": Track(T, {**BRAKE_OK, "fallback_active": 1})}
    )
    d = tick.mode_machine(Working(fb), TickInput(T), env).decision
    assert (d.mode, d.reason, d.active) == (Mode.STARTING, R.STARTING, ())
    d = tick.mode_machine(Working(unseen, faults=(R.E2E_ERROR,)), TickInput(T), env).decision
    assert (d.mode, d.reason) == (Mode.STARTING, R.E2E_ERROR)


def test_faults_rank_by_fault_order_and_latch(env: Env, cfg: WalkerConfig) -> None:
    faults = (R.FORCE_TIMEOUT, R.E2E_ERROR, R.BRAKE_FAULT, R.E2E_ERROR)
    w = tick.mode_machine(Working(healthy(), faults=faults), TickInput(T), env)
    d = w.decision
    assert (d.mode, d.reason, d.K) == (Mode.FAULT, R.BRAKE_FAULT, cfg.controller.Kc)
    assert d.active == (R.BRAKE_FAULT, R.E2E_ERROR, R.FORCE_TIMEOUT)
    assert w.events == (("fault", {"reason": "BRAKE_FAULT", "all": list(d.active)}),)
    # The same fault on the next tick: no new event.
    again = healthy(Mode.FAULT, reason=R.BRAKE_FAULT)
    w = tick.mode_machine(Working(again, faults=(R.BRAKE_FAULT,)), TickInput(T), env)
    assert w.events == () and w.state.healthy_since is None


def test_a_brake_fallback_after_start_is_a_fault(env: Env) -> None:
    s = healthy()
    s = replace(s, tracks={**s.tracks, "BrakeStatus": Track(T, {**BRAKE_OK, "fallback_active": 1})})
    d = tick.mode_machine(Working(s), TickInput(T), env).decision
    assert (d.mode, d.reason, d.active) == (Mode.FAULT, R.BRAKE_FALLBACK, (R.BRAKE_FALLBACK,))


def test_a_latched_fault_clears_after_fault_clear_s_healthy(env: Env, cfg: WalkerConfig) -> None:
    clear = cfg.daemon.fault_clear_s
    s = healthy(Mode.FAULT, reason=R.OUT_OF_RANGE)
    w = tick.mode_machine(Working(s), TickInput(T), env)  # first healthy tick
    assert w.decision.mode is Mode.FAULT and w.decision.reason is R.OUT_OF_RANGE
    assert w.decision.active == () and w.state.healthy_since == T
    held = replace(s, healthy_since=T)
    w = tick.mode_machine(Working(held), TickInput(T + clear - 2 * TIME_EPS), env)
    assert w.decision.mode is Mode.FAULT
    w = tick.mode_machine(Working(held), TickInput(T + clear), env)
    assert w.decision is None and w.state.healthy_since is None
    assert w.events == (("fault_cleared", {"reason": "OUT_OF_RANGE", "by": "healthy"}),)


def test_a_reset_clears_the_latch_only_when_healthy(env: Env) -> None:
    s = healthy(Mode.FAULT, reason=R.BRAKE_FAULT, healthy_since=None)
    w = tick.mode_machine(Working(s, faults=(R.BRAKE_FAULT,), reset=True), TickInput(T), env)
    assert w.decision.mode is Mode.FAULT and w.decision.reason is R.BRAKE_FAULT
    w = tick.mode_machine(Working(s, reset=True), TickInput(T), env)
    assert w.decision is None
    assert w.events == (("fault_cleared", {"reason": "BRAKE_FAULT", "by": "reset"}),)
    assert tick.mode_machine(Working(s), TickInput(T), env).decision.mode is Mode.FAULT


# -- guidance -----------------------------------------------------------------------------------


def metered(cost: float):
    return lambda fn: (fn(), cost)


def test_guide_replans_once_a_replan_period_has_passed(env: Env, cfg: WalkerConfig) -> None:
    seen = []

    def fake(gs, t, state, F, replan, pl, path, sigma=0.0):
        seen.append((t, F, replan))
        return gs, gcmd()

    e = replace(env, guide=fake)
    period = cfg.controller.replan_period_s
    s = healthy(last_replan=T - period)
    w = tick.guide(Working(s), TickInput(T), e, metered(0.0))
    tick.guide(Working(replace(s, last_replan=T - period / 2)), TickInput(T), e, metered(0.0))
    assert seen == [(T, 10.0, True), (T, 10.0, False)]
    assert w.attempt.why is R.NONE and w.decision is None


@pytest.mark.parametrize("early", [0.0, 0.1, 0.49, 0.51, 0.9])
def test_a_replan_falls_on_the_tick_nearest_its_due_time(cfg: WalkerConfig, early: float) -> None:
    """A tick that runs ``early`` ticks before a replan is due (its clock reading jitters
    about its deadline) replans if that is under half a tick: the next tick would be later
    than due by more; with a replan every tick, every tick replans while the ticks' jitter
    stays within a quarter of a tick (two ticks then at least half a tick apart)."""
    tick_s, period = cfg.daemon.tick_period_s, cfg.controller.replan_period_s
    assert tick.replan_due(T - period + early * tick_s, T, cfg) is (early < 0.5)
    every = replace(cfg, controller=replace(cfg.controller, replan_period_s=tick_s))
    last = T
    for k, jitter in enumerate([0.0, -0.25, 0.25, -0.2, 0.1, -0.25]):  # (fractions of a tick)
        t = T + (k + 1 + jitter) * tick_s
        assert tick.replan_due(last, t, every)
        last = t


def test_guide_gives_kc_on_an_exception(env: Env, cfg: WalkerConfig) -> None:
    def broken(*a):
        raise ZeroDivisionError("boom")

    w = tick.guide(Working(healthy()), TickInput(T), replace(env, guide=broken), metered(0.0))
    d = w.decision
    assert (d.mode, d.reason, d.K) == (Mode.STANDBY, R.CONTROLLER_EXCEPTION, cfg.controller.Kc)
    assert w.state.exceptions == 1
    assert w.events == (("controller_exception", {"error": "ZeroDivisionError: boom"}),)


def attempted(s: DaemonState, cost: float, replanned: bool = True) -> Working:
    """A working record whose guidance step ran (a fresh plan) at CPU cost ``cost`` (s)."""
    fresh = replace(s.guidance, plan_time=T)
    a = tick.Attempt(fresh, gcmd(replanned=replanned), replanned, cost, R.NONE)
    return Working(s, attempt=a)


def test_a_replan_within_budget_counts(env: Env, cfg: WalkerConfig) -> None:
    budget = cfg.daemon.replan_budget_s
    w = tick.keep_within_budget(attempted(healthy(), budget), TickInput(T), env, metered(0.0))
    assert w.state.replans == 1 and w.state.last_replan == T and w.decision is None
    held = attempted(healthy(), 1.0, replanned=False)  # no replan: no budget
    assert tick.keep_within_budget(held, TickInput(T), env, metered(0.0)) == held


def test_the_budget_stage_keeps_the_last_plan_when_over_budget(env: Env, cfg: WalkerConfig) -> None:
    budget, age = cfg.daemon.replan_budget_s, cfg.daemon.max_plan_age_s
    calls = []

    def hold(gs, t, state, F, replan, pl, path, sigma=0.0):
        calls.append(replan)
        return gs, gcmd(K=(0.5, 0.25), reason=Reason.HOLDING)

    e = replace(env, guide=hold)
    plan = GuidanceState(route=((5.0, 0.0, 0.0),), plan=object(), plan_time=T - age)
    w = attempted(healthy(guidance=plan), 2 * budget)
    w = tick.keep_within_budget(w, TickInput(T), e, metered(budget / 2))
    assert calls == [False] and w.decision is None
    assert w.attempt.why is R.REPLAN_OVER_BUDGET and w.attempt.cost == 2 * budget
    assert (w.attempt.cmd.K_r, w.attempt.cmd.K_l) == (0.5, 0.25)
    assert w.state.over_budget == 1 and w.state.last_replan == T and w.state.replans == 0
    assert w.events == (("replan_over_budget", {"cost_s": 2 * budget}),)
    d = tick.check_gains(w, TickInput(T), e).decision
    assert (d.mode, d.reason, d.K, d.cost) == (
        Mode.GUIDING,
        R.REPLAN_OVER_BUDGET,
        (0.5, 0.25),
        2 * budget,
    )


def test_over_budget_without_a_plan_young_enough_gives_kc(env: Env, cfg: WalkerConfig) -> None:
    budget, age = cfg.daemon.replan_budget_s, cfg.daemon.max_plan_age_s
    for gs in (GuidanceState(), GuidanceState(plan=object(), plan_time=T - age - 0.01)):
        w = tick.keep_within_budget(
            attempted(healthy(guidance=gs), 2 * budget), TickInput(T), env, metered(0.0)
        )
        d = w.decision
        assert (d.mode, d.reason, d.K) == (Mode.STANDBY, R.REPLAN_OVER_BUDGET, cfg.controller.Kc)
        assert d.cost == 2 * budget and w.state.guidance is gs


def test_check_gains(env: Env, cfg: WalkerConfig) -> None:
    K_max = cfg.brake.K_max
    for K in ((math.nan, 1.0), (-0.01, 1.0), (1.0, K_max * 1.01), (math.inf, 0.0)):
        w = attempted(healthy(), 0.0)
        w = replace(w, attempt=replace(w.attempt, cmd=gcmd(K=K)))
        out = tick.check_gains(w, TickInput(T), env)
        assert (out.decision.mode, out.decision.reason) == (Mode.STANDBY, R.NUMERIC), K
        assert out.events[0][0] == "numeric"
        assert (out.decision.mode, out.decision.K) == (Mode.STANDBY, cfg.controller.Kc)
    for gmode, mode in tick.GUIDANCE_MODES.items():
        w = attempted(healthy(), 0.0)
        w = replace(w, attempt=replace(w.attempt, cmd=gcmd(K=(0.0, K_max), mode=gmode)))
        d = tick.check_gains(w, TickInput(T), env).decision
        assert (d.mode, d.K, d.p) == (mode, (0.0, K_max), 0.5)
        assert tick.check_gains(w, TickInput(T), env).state.guidance is w.attempt.guidance


# -- the whole -----------------------------------------------------------------------------------


def test_finish_reports_a_change_of_mode(env: Env) -> None:
    w = Working(healthy(Mode.GUIDING)).decide(
        Mode.FAULT, R.E2E_ERROR, (0.1, 0.2), active=(R.E2E_ERROR,)
    )
    s, out = tick.finish(w, TickInput(T))
    assert (s.mode, s.reason) == (Mode.FAULT, R.E2E_ERROR)
    assert (out.mode, out.reason, out.K_r, out.K_l, out.brake_mode) == (
        Mode.FAULT,
        "E2E_ERROR",
        0.1,
        0.2,
        "DAMP",
    )
    assert math.isnan(out.p) and out.faults == (R.E2E_ERROR,)
    assert out.events == (("mode", {"from": "GUIDING", "to": "FAULT", "reason": "E2E_ERROR"}),)
    g = Working(healthy(Mode.GUIDING)).decide(Mode.GUIDING, R.NONE, (0.1, 0.2), p=0.7)
    _, out = tick.finish(g, TickInput(T))
    assert out.brake_mode == "GUIDE" and out.p == 0.7 and out.events == ()


def test_step_is_its_stages_in_order(env: Env) -> None:
    def fake(gs, t, state, F, replan, pl, path, sigma=0.0):
        return gs, gcmd(replanned=True)

    e = replace(env, guide=fake)
    inp = TickInput(T + 0.01, (), (Command(CommandKind.RESET),))
    s = healthy(t=T)
    w = Working(s)
    for stage in tick.STAGES:
        w = stage(w, inp, e)
    w = tick.guide(w, inp, e, metered(0.001))
    w = tick.keep_within_budget(w, inp, e, metered(0.001))
    w = tick.check_gains(w, inp, e)
    assert tick.step(s, inp, e, metered(0.001)) == tick.finish(w, inp)
