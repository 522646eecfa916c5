"""The physical safety monitors (:func:`walkerd.daemon.tick.limit_speed`, issue 11 item 7):
overspeed and moving without push raise the damping, equally on both wheels, within
``[0, K_max]``, smoothly; they warn once per episode and set ``speed_limiting``. On the
slope scenarios (``scenarios/slope/``) over the virtual bus: the 5 degree let-go runaway is
held at 0.15 m/s (1.01 m/s without), a 10 N push downhill stays within 0.5 m/s (the limit
is 0.45 m/s), and the level S-shape never triggers them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import CFG, PROTO, SCENARIOS, Run, environment, scenario, walk

from firmware_protocol import FallbackReason, Receiver
from walkerd.config import ConfigError, WalkerConfig, override
from walkerd.control.estimator import Estimate
from walkerd.control.odometry import Odometry
from walkerd.daemon import loop as loop_module
from walkerd.daemon import tick
from walkerd.daemon.env import SpeedLimits, speed_limits
from walkerd.daemon.tick import (
    UNHEALTHY,
    DaemonState,
    Decision,
    Mode,
    MonitorState,
    TickInput,
    TickOutput,
    Track,
    Working,
)
from walkerd.sim.plant import G
from walkerd.sim.scenario import GyroSpec, Scenario, load_scenario


def walk_now(*args, **kw) -> Run:
    """testkit.walk without the standing first (a walker parked on a slope on Kc alone
    rolls: the slope walks start at once)."""
    return walk(*args, stand_s=0.0, **kw)


R = FallbackReason
ENV = environment()
LIM: SpeedLimits = ENV.limits
K_MAX = CFG.brake.K_max
KC = CFG.controller.Kc
DT = CFG.daemon.tick_period_s
T = 100.0
SLOPE = SCENARIOS / "slope"
# The bounds these tests state (the fault matrix of docs/safety.md quotes them).
LET_GO_BOUND_MPS = 0.15  # 5 degrees, let go: the largest speed after release, monitor on
DOWNHILL_BOUND_MPS = 0.5  # 5 degrees, 10 N downhill push (limit 1.5 v_bar = 0.45 m/s)


def decided(
    v: float = 0.0,
    F: float = 0.0,
    mode: Mode = Mode.STANDBY,
    K: tuple[float, float] = KC,
    reason: FallbackReason = R.LOW_FORCE,
    monitor: MonitorState | None = None,
) -> Working:
    """A decided tick at speed ``v`` (m/s) and force ``F`` (N)."""
    tracks = {
        "EncoderData": Track(T, {"counts_r": 0, "counts_l": 0, "fault_r": 0, "fault_l": 0}),
        "HandleForce": Track(T, {"force": F, "valid": 1, "saturated": 0}),
        "BrakeStatus": Track(T, {"mode": 0, "fallback_active": 0}),
    }
    est = Estimate(Odometry(0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0), (0, 0), 0, ((0, 0.0, 0.0),))
    s = DaemonState(mode=mode, tracks=tracks, estimate=est, monitor=monitor or MonitorState())
    return Working(s, decision=Decision(mode, reason, K))


def ticks(
    speeds: list[float], forces: list[float] | float = 0.0, mode: Mode = Mode.STANDBY, **kw
) -> list[Working]:
    """:func:`tick.limit_speed` over consecutive ticks, its memory carried from one to the
    next (the decided gains and mode as given)."""
    forces = forces if isinstance(forces, list) else [forces] * len(speeds)
    m, out = MonitorState(), []
    for i, (v, F) in enumerate(zip(speeds, forces, strict=True)):
        w = decided(v, F, mode, monitor=m, **kw)
        w = tick.limit_speed(w, TickInput(T + i * DT), ENV)
        m = w.state.monitor
        out.append(w)
    return out


def gains(w: Working) -> tuple[float, float]:
    assert w.decision is not None
    return w.decision.K


# -- the laws ---------------------------------------------------------------------------------


def test_limits_come_from_the_config() -> None:
    assert LIM.speed_mps == pytest.approx(1.5 * CFG.controller.v_bar) == pytest.approx(0.45)
    assert LIM.K_max == K_MAX and LIM.Kc == max(KC) and LIM.F_min == CFG.controller.F_min
    assert LIM.rate == pytest.approx(K_MAX / CFG.monitor.ramp_s)
    assert speed_limits(override(CFG, {"monitor.ramp_s": 0.0})).rate == math.inf


def test_overspeed_law_is_proportional_to_the_excess() -> None:
    lim = LIM.speed_mps
    assert tick.overspeed_gain(0.0, LIM) == tick.overspeed_gain(lim, LIM) == 0.0
    assert tick.overspeed_gain(lim + 1e-9, LIM) == pytest.approx(LIM.Kc)
    half = tick.overspeed_gain(lim + LIM.band_mps / 2, LIM)
    assert half == pytest.approx((LIM.Kc + K_MAX) / 2)
    assert tick.overspeed_gain(lim + LIM.band_mps, LIM) == K_MAX
    assert tick.overspeed_gain(50.0, LIM) == K_MAX
    assert tick.overspeed_gain(math.nan, LIM) == 0.0


def test_ramp_is_rate_limited_and_bounded() -> None:
    assert tick.ramp(0.08, 5.0, 10.0, 0.01, K_MAX) == pytest.approx(0.18)
    assert tick.ramp(5.0, 0.0, 10.0, 0.01, K_MAX) == pytest.approx(4.9)
    assert tick.ramp(0.08, 0.1, 10.0, 0.01, K_MAX) == 0.1
    assert tick.ramp(0.08, 9.0, math.inf, 0.0, K_MAX) == K_MAX  # no ramp: at once, clipped
    assert tick.ramp(0.08, -1.0, math.inf, 0.01, K_MAX) == 0.0
    assert tick.ramp(0.08, 5.0, 10.0, -1.0, K_MAX) == 0.08  # time never runs back


def test_coasting_on_level_ground_is_not_a_runaway() -> None:
    """Let go at 0.26 m/s (the S-shape's goal) and at the speed limit: Kc only slows the
    walker down, below release_speed_mps before release_time_s: never a runaway."""
    tau = CFG.robot.m * CFG.robot.r**2 / sum(KC)
    for v0 in (0.26, LIM.speed_mps):
        t = np.arange(0.0, 10.0, DT)
        speeds = list(v0 * np.exp(-t / tau) + 0.001 * np.sin(40 * t))  # with some jitter
        ws = ticks(speeds)
        assert not any(w.decision.speed_limiting for w in ws), v0  # type: ignore[union-attr]
        assert not ws[-1].state.monitor.holding


def test_speed_rising_without_push_is_a_runaway_and_holds_until_a_push() -> None:
    """From 0.06 m/s, no push, the speed rises: MOVING_WITHOUT_PUSH once it is
    release_rise_mps above its lowest; the gains ramp to K_max at K_max per ramp_s, equal;
    a push ends it and the gains ramp back down."""
    rise = [0.06 + 0.008 * k for k in range(10)]  # 0.8 m/s^2, the 5 degree let-go
    ws = ticks(rise + [0.1] * 60 + [0.02] * 10, [0.0] * 70 + [10.0] * 10)
    acting = [w.decision.speed_limiting for w in ws]  # type: ignore[union-attr]
    first = acting.index(True)
    assert rise[first] - rise[0] >= LIM.rise_mps > rise[first - 1] - rise[0]
    assert ws[first].decision.reason is R.MOVING_WITHOUT_PUSH  # type: ignore[union-attr]
    K = [gains(w) for w in ws]
    assert all(k[0] == k[1] for k, a in zip(K, acting, strict=True) if a)
    steps = np.diff([k[0] for k in K[first:70]])
    assert steps.max() <= LIM.rate * DT + 1e-12 and steps.min() >= 0.0
    assert K[69] == (K_MAX, K_MAX)  # 0.5 s: full
    assert K[70][0] == pytest.approx(K_MAX - LIM.rate * DT)  # pushed: ramps back down
    assert not ws[70].state.monitor.holding
    names = [e[0] for w in ws for e in w.events]
    assert names == ["speed_limit"]  # one warning for the episode


def test_over_the_limit_without_push_is_a_runaway_at_once() -> None:
    (w,) = ticks([LIM.speed_mps + 0.01])
    assert w.state.monitor.holding and w.decision.reason is R.MOVING_WITHOUT_PUSH  # type: ignore[union-attr]


def test_moving_without_push_for_long_is_a_runaway() -> None:
    """Steady 0.2 m/s without push (a gentle slope where Kc holds a constant speed): a
    runaway after release_time_s."""
    n = round(LIM.moving_s / DT)
    ws = ticks([0.2] * (n + 3))
    acting = [w.decision.speed_limiting for w in ws]  # type: ignore[union-attr]
    assert acting.index(True) == n
    assert ws[n].decision.reason is R.MOVING_WITHOUT_PUSH  # type: ignore[union-attr]


def test_overspeed_while_guiding_overrides_with_equal_gains() -> None:
    """GUIDING at 0.6 m/s with steering gains (0.05, 0.3): both wheels get the same gain,
    at least the larger planned one; the mode stays GUIDING, the reason says OVERSPEED,
    the passive index no longer applies (nan)."""
    ws = ticks([0.6] * 100, 10.0, Mode.GUIDING, K=(0.05, 0.3), reason=R.NONE)
    target = tick.overspeed_gain(0.6, LIM)
    for w in ws:
        d = w.decision
        assert d is not None and d.speed_limiting and d.mode is Mode.GUIDING
        assert d.reason is R.OVERSPEED and math.isnan(d.p)
        assert d.K[0] == d.K[1] and 0.3 < d.K[0] <= target + 1e-12
    assert gains(ws[-1])[0] == pytest.approx(target)
    assert not ws[-1].state.monitor.holding  # pushed: overspeed only


def test_below_the_limit_with_a_push_changes_nothing() -> None:
    for mode, K in ((Mode.GUIDING, (0.05, 0.3)), (Mode.STANDBY, KC), (Mode.REACHED, KC)):
        (w,) = ticks([0.44], 10.0, mode, K=K)
        assert w.decision == Decision(mode, R.LOW_FORCE, K) and not w.events


def test_faults_starting_and_disabled_keep_their_kc() -> None:
    """STARTING and FAULT keep Kc (the speed may be what failed), and reset the memory; a
    disabled monitor never acts."""
    held = replace(MonitorState(), gain=K_MAX, t=T - DT, holding=True, episode=R.OVERSPEED)
    for mode in (Mode.FAULT, Mode.STARTING):
        w = tick.limit_speed(decided(1.0, mode=mode, monitor=held), TickInput(T), ENV)
        assert w.decision == Decision(mode, R.LOW_FORCE, KC)
        assert w.state.monitor == MonitorState()
        assert [e[0] for e in w.events] == ["speed_limit_end"]
    off = replace(ENV, limits=replace(LIM, enabled=False))
    w = tick.limit_speed(decided(1.0), TickInput(T), off)
    assert w.decision == Decision(Mode.STANDBY, R.LOW_FORCE, KC)


def test_a_controller_failure_keeps_its_reason() -> None:
    """The watchdog must still see CONTROLLER_EXCEPTION etc. (TickOutput.healthy)."""
    for why in UNHEALTHY:
        (w,) = ticks([1.0], 0.0, K=KC, reason=why)
        assert w.decision.speed_limiting and w.decision.reason is why  # type: ignore[union-attr]


def test_episode_ends_after_quiet_s() -> None:
    ws = ticks([0.6] * 5 + [0.3] * (round(LIM.quiet_s / DT) + 5), 10.0)
    events = [(i, e) for i, w in enumerate(ws) for e in w.events]
    (i0, (n0, f0)), (i1, (n1, f1)) = events
    assert (i0, n0, f0["reason"]) == (0, "speed_limit", "OVERSPEED")
    assert n1 == "speed_limit_end" and f1["peak_speed_mps"] == 0.6
    assert ws[i1].state.monitor.episode is None


def test_the_warning_is_a_warning_in_the_journal() -> None:
    assert loop_module.EVENT_LEVELS["speed_limit"] == "warning"


def test_release_time_must_exceed_the_level_coast_down() -> None:
    """Kc takes a walker from the limit (0.45 m/s) to release_speed_mps in 2.6 s on level
    ground: a shorter release_time_s would call ordinary coasting a runaway."""
    with pytest.raises(ConfigError, match=r"monitor\.release_time_s"):
        override(CFG, {"monitor.release_time_s": 2.0})
    override(CFG, {"monitor.release_time_s": 2.7})


# -- property ---------------------------------------------------------------------------------

gain = st.floats(0.0, K_MAX)
maybe = st.one_of(st.none(), st.floats(0.0, 5.0))


@settings(max_examples=400, deadline=None)
@given(
    v=st.floats(-3.0, 3.0),
    F=st.floats(-50.0, 50.0),
    mode=st.sampled_from(list(Mode)),
    K=st.tuples(gain, gain),
    prev=st.one_of(st.none(), gain),
    dt=st.floats(0.0, 1.0),
    holding=st.booleans(),
    low=maybe,
    since=st.one_of(st.none(), st.floats(T - 10.0, T)),
)
def test_property_the_monitor_keeps_gains_safe_and_equal(
    v, F, mode, K, prev, dt, holding, low, since
) -> None:
    """Whatever the speed, force, mode, decided gains and memory: the gains stay in
    ``[0, K_max]``; when the monitor acts they are equal and never below the decided ones;
    when it does not, the decision is untouched."""
    m = MonitorState(
        gain=prev, t=None if prev is None else T - dt, holding=holding, low=low, moving_since=since
    )
    w = tick.limit_speed(decided(v, F, mode, K, R.NONE, m), TickInput(T), ENV)
    d = w.decision
    assert d is not None
    assert all(0.0 <= k <= K_MAX for k in d.K), d.K
    if d.speed_limiting:
        assert d.K[0] == d.K[1] and d.K[0] > max(K)
        assert mode in tick.MONITORED
        assert d.reason in (R.OVERSPEED, R.MOVING_WITHOUT_PUSH) and d.mode is mode
    else:
        assert d == Decision(mode, R.NONE, K)


# -- over the virtual bus ---------------------------------------------------------------------


def spy_status(run: Run, seen: list[TickOutput | dict]) -> None:
    """Record every ControllerStatus walkerd sends (decoded) into ``seen``."""
    rx, port = Receiver(PROTO, node="HMI"), run.loop.port
    send = port.send

    def spy(frame_id: int, data: bytes, *args: Any, **kw: Any) -> bool:
        fr = rx.decode(frame_id, data)
        if fr.name == "ControllerStatus":
            seen.append(dict(fr.signals))
        return send(frame_id, data, *args, **kw)

    port.send = spy  # type: ignore[method-assign]


def true_speed_after(run: Run, t0: float) -> float:
    tr = run.emu.trace()
    return float(np.abs(tr["v"][tr["t"] >= t0]).max())


def slope_walk(name: str, cfg: WalkerConfig, until: float, **kw) -> tuple[Scenario, Run]:
    sc = load_scenario(SLOPE / f"{name}.yaml")
    return sc, walk_now(sc, cfg, until, **kw)


@pytest.mark.slow
def test_let_go_on_five_degrees_is_held() -> None:
    """The user holds the walker back on a 5 degree ramp and lets go at 5 s: without the
    monitor it runs away at 1.01 m/s (the closed form); with it the largest speed after
    release stays below LET_GO_BOUND_MPS, detected within 0.1 s, on equal gains rising to
    K_max; one warning; ControllerStatus.speed_limiting is set."""
    release = 5.0
    off = override(CFG, {"monitor.enabled": False})
    _, free = slope_walk("let-go-5deg", off, 20.0)
    runaway = true_speed_after(free, release)
    r2 = CFG.robot.r**2
    assert runaway == pytest.approx(CFG.robot.m * G * r2 * math.sin(math.radians(5)) / 0.16, 0.01)
    seen: list = []
    _, run = slope_walk("let-go-5deg", CFG, 20.0, actions={0.0: lambda r: spy_status(r, seen)})
    assert true_speed_after(run, release) <= LET_GO_BOUND_MPS
    assert run.emu.state.v < 0.02  # 15 s later: K_max's 0.016 m/s creep
    first = run.first(lambda o: o.speed_limiting)
    assert first is not None and release < first.t <= release + 0.1
    assert first.reason is R.MOVING_WITHOUT_PUSH and first.mode is Mode.STANDBY
    limiting = [o for o in run.outs if o.speed_limiting]
    assert all(o.K_r == o.K_l and KC[0] < o.K_r <= K_MAX for o in limiting)
    assert run.outs[-1].K_r == K_MAX and all(o.speed_limiting for o in run.between(first.t, 20))
    events = [e for o in run.outs for e in o.events if e[0].startswith("speed_limit")]
    assert [e[0] for e in events] == ["speed_limit"]
    assert events[0][1]["reason"] == "MOVING_WITHOUT_PUSH"
    assert all(s["speed_limiting"] == 0 for s in seen[:40])  # before the release
    assert seen[-1]["speed_limiting"] == 1
    assert seen[-1]["fallback_reason"] in (R.MOVING_WITHOUT_PUSH, R.MOVING_WITHOUT_PUSH.raw)


@pytest.mark.slow
def test_pushing_downhill_at_10N_is_bounded() -> None:
    """5 degrees, the paper's 10 N push downhill (53 N with gravity). The disturbance
    observer (controller.observer_s) learns the slope's 43 N and the guidance itself brakes
    for it (without it, the overspeed monitor had to override the guidance with equal
    gains): the speed stays below DOWNHILL_BOUND_MPS throughout, any speed-limiting tick has
    equal gains, and the walker reaches the goal; at the goal, let go, it is held."""
    # A gyro without bias: on the slope the walker cannot stand still to learn one (the
    # monitors hold it to a creep), and 40 s of heading on the default 0.002 rad/s would
    # end 0.5 m aside; the monitors and the observer are the subject here.
    sc = load_scenario(SLOPE / "push-downhill-10N.yaml")
    sc = dataclasses.replace(
        sc, sensors=dataclasses.replace(sc.sensors, gyro=GyroSpec(bias_radps=0.0))
    )
    run = walk_now(sc, CFG, 60.0)
    tr = run.emu.trace()
    assert np.abs(tr["v"]).max() <= DOWNHILL_BOUND_MPS
    assert all(o.K_r == o.K_l for o in run.outs if o.speed_limiting)
    slope_pull = 50.0 * 9.80665 * math.sin(sc.plant.slope_rad)  # N, down the slope
    assert run.loop.state.guidance.disturbance.force == pytest.approx(slope_pull, rel=0.1)
    reached = run.emu.reached_at
    assert reached is not None
    i = int(np.searchsorted(tr["t"], reached))
    assert math.dist((tr["x"][i], tr["y"][i]), sc.final_goal[:2]) < 0.25
    # Let go at the goal on Kc (the guidance braked for the slope, so the walker was under
    # the overspeed limit): the runaway monitor catches it as it picks up speed (it gains
    # release_rise_mps without push), then holds it.
    let_go = run.first(lambda o: o.reason is R.MOVING_WITHOUT_PUSH)
    assert let_go is not None and let_go.t - reached <= 1.0, (let_go.t, reached)
    assert true_speed_after(run, let_go.t + 1.0) <= 0.1


@pytest.mark.slow
def test_uphill_push_does_not_trigger_and_the_roll_back_is_held() -> None:
    """2 degrees uphill with 30 N (more than the slope's 17 N pull): no speed monitor while
    pushing; at the goal the user lets go, the walker stops and starts rolling back (on Kc
    towards 0.41 m/s backwards): held, in REACHED, by MOVING_WITHOUT_PUSH."""
    _, run = slope_walk("push-uphill-2deg", CFG, 50.0)
    reached = run.emu.reached_at
    assert reached is not None
    assert not any(o.speed_limiting for o in run.outs if o.t < reached)
    first = run.first(lambda o: o.speed_limiting)
    assert first is not None and first.reason is R.MOVING_WITHOUT_PUSH
    assert first.mode is Mode.REACHED
    tr = run.emu.trace()
    assert -0.1 < tr["v"][tr["t"] > reached].min() < 0.0  # it did roll back, a little
    assert abs(run.emu.state.v) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("name", ["s-shape", "push-pull-push", "s-shape-20N", "s-shape-2N"])
def test_level_walks_never_trigger_the_monitors(name: str) -> None:
    """Section V's walks on level ground, to rest after the goal (coasting on Kc from
    0.26 m/s): the monitors never act."""
    run = walk_now(scenario(name), CFG, 80.0, stop_at_rest=True)
    assert run.emu.reached_at is not None
    assert not any(o.speed_limiting for o in run.outs)
    assert all(o.reason not in (R.OVERSPEED, R.MOVING_WITHOUT_PUSH) for o in run.outs)
