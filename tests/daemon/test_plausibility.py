"""Plausibility of the encoder steps (issue 11, items 5 and 6): a frozen wheel is
WHEEL_STUCK, a step no walker makes is IMPLAUSIBLE_MOTION and is not integrated; a genuine
node restart (counts reset) still becomes the new baseline after ``rebase_frames``.

The walks are attack rows of the fault matrix (``tests/attacks.py``: the S-shape, the attack
from a scenario's ``faults:`` from 10 s on); then the pure functions of
:mod:`walkerd.control.estimator`, and a property: any counts sequence leaves the estimate
finite and every tick's gains safe.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from attacks import ATTACK_AT, REACHED_NEAR_M, SAMPLE_AT, attack
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import (
    BRAKE_FAULTS,
    CFG,
    PROTO,
    assert_always_safe,
    assert_safe_gains,
    environment,
    meter,
)

from firmware_protocol import E2ESender, FallbackReason, Receiver
from walkerd.config import WalkerConfig
from walkerd.control.estimator import (
    STILL_COUNTS,
    Estimate,
    MotionLimits,
    StuckWatch,
    implausible,
    periods_between,
)
from walkerd.control.model import WalkerParams
from walkerd.daemon import tick
from walkerd.daemon.env import Env
from walkerd.daemon.tick import DaemonState, Mode, TickInput, Working

R = FallbackReason
T = ATTACK_AT
TICK = CFG.daemon.tick_period_s
ENC = {"node": "encoder", "message": "EncoderData"}


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("plausibility")


# -- the walks ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_600_count_glitch_leaves_no_heading_error(tmp: Path, cfg: WalkerConfig) -> None:
    """+600 counts on the right wheel in one frame (92 rad/s, 5.7 m/s at the ground; the
    issue: a permanent 0.083 rad heading error, the goal missed by 0.39 m). Beyond 2 m/s:
    IMPLAUSIBLE_MOTION in the tick it arrives (0 ms), not integrated; the next frame is,
    from the last accepted counts: the heading error stays at the clean run's 0.5 mrad. Kc
    for fault_clear_s, then on to the goal."""
    glitch = {"kind": "glitch", **ENC, "wheel": "right", "counts": 600}
    a = attack(tmp, {**glitch, "start_s": T, "duration_s": 0.01})
    first = a.first_fault()
    assert first is not None and first.reason == "IMPLAUSIBLE_MOTION" and first.t == T
    held = a.run.between(first.t, first.t + cfg.daemon.fault_clear_s)
    assert all(o.mode is Mode.FAULT and (o.K_r, o.K_l) == cfg.controller.Kc for o in held)
    assert [f["why"] for _, f in a.events("implausible_motion")] == ["speed"]
    for s in SAMPLE_AT:
        e = a.errors[s]
        assert e.position < 0.01 and abs(e.heading) < 0.005, (s, e)
    assert not a.run.loop.state.pose_uncertain
    d = a.reached_distance()
    assert d is not None and d <= REACHED_NEAR_M, d
    assert_always_safe(a.run, cfg)


def frozen_left(tmp: Path, duration: float | None):
    spec = {"kind": "stuck_wheel", **ENC, "wheel": "left", "start_s": T}
    return attack(tmp, spec if duration is None else {**spec, "duration_s": duration})


@pytest.mark.slow
def test_a_frozen_left_encoder(tmp: Path, cfg: WalkerConfig) -> None:
    """The left encoder's counts frozen from T on (the issue: never detected; steering with
    |K_r - K_l| up to 4.76 while the heading drifted to 9.9 rad against a true 3.0). The
    left wheel's stop from 4.4 rad/s within a frame is beyond the acceleration bound
    (IMPLAUSIBLE_MOTION at 10 ms); once the right wheel has turned through what a pivot of
    ``max_pivot_rad`` about the left explains (2 b 0.5 / r = 5.5 rad, 1.42 s at this speed)
    WHEEL_STUCK, the odometry back at the frame the wheel last moved, the pose uncertain;
    Kc (FAULT) from then on, nothing integrated (the heading error stays at the 0.06 rad the
    walker has turned since); never REACHED."""
    a = frozen_left(tmp, None)
    first = a.first_fault()
    assert first is not None and first.reason == "IMPLAUSIBLE_MOTION" and first.t <= T + 0.01
    stuck = a.first_reason("WHEEL_STUCK")
    assert stuck is not None and T + 1.0 <= stuck.t <= T + 1.5, stuck
    ((t, fields),) = a.events("wheel_stuck")
    assert t == stuck.t
    pivot = 2 * cfg.robot.b * cfg.daemon.max_pivot_rad / cfg.robot.r
    assert fields["wheel"] == "left" and pivot < fields["other_rad"] < pivot + 0.1
    assert fields["since"] == pytest.approx(T, abs=0.011)  # rolled back to the stop
    assert [f["cause"] for _, f in a.events("pose_uncertain")] == ["wheel_stuck"]
    after = a.run.between(stuck.t, a.run.outs[-1].t + 1)
    assert all(o.mode is Mode.FAULT and (o.K_r, o.K_l) == cfg.controller.Kc for o in after)
    assert all(o.reason == "WHEEL_STUCK" and o.pose_uncertain for o in after)
    for s in (T + 2.0, T + 5.0, T + 10.0):
        assert abs(a.errors[s].heading) < 0.15, (s, a.errors[s])
    assert a.reached_distance() is None
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_a_left_encoder_frozen_for_4_s(tmp: Path, cfg: WalkerConfig) -> None:
    """Frozen for 4 s, then counting again (its counts jump by the 4 s of travel): the jump
    is a plausible step over the 2.6 s since the frame it last moved (accumulated counts),
    so the belief catches up with the plant (1 cm, 0.1 mrad), the fault clears and the walk
    ends at the goal."""
    a = frozen_left(tmp, 4.0)
    assert a.first_reason("WHEEL_STUCK") is not None
    back = a.run.first(lambda o: o.mode is Mode.GUIDING, after=T + 4.0)
    assert back is not None and back.t <= T + 4.0 + cfg.daemon.fault_clear_s + 0.05, back
    for s in (T + 5.0, T + 10.0):
        e = a.errors[s]
        assert e.position < 0.02 and abs(e.heading) < 0.005, (s, e)
    d = a.reached_distance()
    assert d is not None and d <= REACHED_NEAR_M, d
    assert_always_safe(a.run, cfg)


# -- the pure functions --------------------------------------------------------------------------

ENCODERS = environment().encoders
PARAMS = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.34)
LIMITS = MotionLimits.at_ground(2.0, 10.0, 0.5, PARAMS.r, PARAMS.b)
Q = ENCODERS.quantum


def rolling(rate_counts: int, frames: int = 3) -> Estimate:
    """An estimate after ``frames`` steps of ``rate_counts`` counts on both wheels."""
    est = Estimate.start((0.0, 0.0, 0.0), (0, 0))
    for k in range(1, frames + 1):
        est = est.update((rate_counts * k,) * 2, 1, ENCODERS, PARAMS)
    return est


def counts_for(rate_rad_s: float, periods: int = 1) -> int:
    return math.floor(rate_rad_s * periods * ENCODERS.period / Q)


def test_limits_at_the_ground() -> None:
    """2 m/s and 10 m/s^2 at the ground with r = 0.0616 m; a 0.5 rad pivot about one wheel
    turns the other 2 b 0.5 / r rad."""
    assert LIMITS.max_rate == pytest.approx(2.0 / 0.0616)
    assert LIMITS.max_accel == pytest.approx(10.0 / 0.0616)
    assert LIMITS.stuck_travel == pytest.approx(2 * 0.34 * 0.5 / 0.0616)
    assert environment().motion == MotionLimits.at_ground(
        CFG.daemon.max_wheel_speed_mps,
        CFG.daemon.max_wheel_accel_mps2,
        CFG.daemon.max_pivot_rad,
        CFG.robot.r,
        CFG.robot.b,
    )


@pytest.mark.parametrize(
    ("counter", "last", "elapsed", "want"),
    [
        (5, 4, 0.01, 1),  # the next frame
        (5, 4, 0.0, 1),  # two frames in one tick
        (8, 4, 0.04, 4),  # three lost
        (4, 4, 0.15, 15),  # a whole counter cycle (REPEATED to the receiver, but fresh)
        (4, 4, 3.0, 300),  # twenty cycles: counted from the tick times
        (5, 4, 3.02, 301),
        (5, 4, 3.05, 301),  # tick jitter under half a cycle (7.5 periods) is absorbed
        (5, 4, 3.1, 316),  # ... more is not (the tick times are 10 ms apart, not 90)
        (0, 14, 0.01, 1),  # the counter's wrap
    ],
)
def test_periods_between(counter: int, last: int, elapsed: float, want: int) -> None:
    assert periods_between(counter, last, elapsed, 0.01, 15) == want


def test_speed_bound_with_one_count_of_quantisation() -> None:
    est = Estimate.start((0.0, 0.0, 0.0), (0, 0))  # no last step: speed only
    fast = counts_for(LIMITS.max_rate) + 1
    assert implausible(est, (fast, 0), 1, ENCODERS, LIMITS) is None
    assert implausible(est, (fast + 1, 0), 1, ENCODERS, LIMITS) == "speed"
    assert implausible(est, (0, -(fast + 1)), 1, ENCODERS, LIMITS) == "speed"
    assert implausible(est, (2 * fast, 0), 2, ENCODERS, LIMITS) is None  # over two periods
    assert implausible(est, (600, 0), 1, ENCODERS, LIMITS) == "speed"  # the glitch


def test_acceleration_bound_over_the_steps_midpoints() -> None:
    """From 20 counts a period: the change allowed is ``max_accel`` over the time between the
    two steps' midpoints plus a count of quantisation on each step."""
    est = rolling(20)
    allow = LIMITS.max_accel * ENCODERS.period + 2 * Q / ENCODERS.period  # rad/s, one period
    ok = 20 + math.floor(allow * ENCODERS.period / Q)
    assert implausible(est, (60 + ok, 60 + ok), 1, ENCODERS, LIMITS) is None
    assert implausible(est, (60 + ok + 1, 60), 1, ENCODERS, LIMITS) == "acceleration"
    assert implausible(est, (60, 60), 1, ENCODERS, LIMITS) == "acceleration"  # a sudden stop
    # A wheel stopping from 4.3 rad/s (0.26 m/s): not within two periods, but within five
    # (0.26 m/s in 50 ms is 5.3 m/s^2: under the 10 m/s^2 bound; the brakes give 7.8).
    moving = rolling(counts_for(4.4))
    c = moving.counts
    assert implausible(moving, c, 2, ENCODERS, LIMITS) == "acceleration"
    assert implausible(moving, c, 5, ENCODERS, LIMITS) is None


def test_a_standing_wheel_under_a_push_is_stuck_past_the_pivot_bound() -> None:
    w = StuckWatch.start((0, 0))
    step = 30  # counts of the right wheel a frame
    k = 0
    while not any(w.stuck(LIMITS)):
        k += 1
        w = w.update((step * k, 0), (step * Q, 0.0), True, ENCODERS)
        assert k < 1000
    assert w.stuck(LIMITS) == (False, True)
    assert (k - 1) * step * Q <= LIMITS.stuck_travel < k * step * Q
    # A twitch of the standing wheel is standing still.
    assert w.moved((step * (k + 1), STILL_COUNTS), ENCODERS) == (True, False)
    moved = w.update((step * (k + 1), STILL_COUNTS + 1), (step * Q, 3 * Q), True, ENCODERS)
    assert moved.stuck(LIMITS) == (False, False) and moved.travel == (0.0, 0.0)


def test_no_push_no_stuck_wheel() -> None:
    """Without force on the handle (the walker pushed by no one, or turned by hand while
    the user lets go) the other wheel's turning is not counted."""
    w = StuckWatch.start((0, 0))
    for k in range(1, 1000):
        w = w.update((30 * k, 0), (30 * Q, 0.0), False, ENCODERS)
    assert w.stuck(LIMITS) == (False, False) and w.travel == (0.0, 0.0)


# -- the rules in the tick ----------------------------------------------------------------------


class Nodes:
    """Encoder and force frames through the real codec and a PC receiver."""

    def __init__(self) -> None:
        self.tx, self.rx = E2ESender(PROTO), Receiver(PROTO, node="PC")

    def encoder(self, t: float, r: int, l: int):
        out = self.tx.encode(
            "EncoderData", {"counts_r": r, "counts_l": l, "fault_r": 0, "fault_l": 0}
        )
        return self.rx.decode(out.arbitration_id, out.data, timestamp=t)


def test_a_node_restart_becomes_the_baseline_after_rebase_frames(env: Env) -> None:
    """Counts reset to near zero from 50 000 (a node restart): IMPLAUSIBLE_MOTION, not
    integrated, ``rebase_frames`` frames in a row that agree with each other (walking on)
    become the new baseline: the pose kept plus the motion they show, the pose uncertain
    (one event); a single jump that does not persist (a glitch) is not a rebase."""
    n, d = Nodes(), env.cfg.daemon
    w = Working(DaemonState())
    for k in range(5):
        w = tick.read_frames(
            w, TickInput(k * TICK, (n.encoder(k * TICK, 50_000 + 10 * k, 0),)), env
        )
    pose = w.state.estimate.state()[:3]
    events = []
    for j in range(d.rebase_frames):
        t = (5 + j) * TICK
        w = tick.read_frames(Working(w.state), TickInput(t, (n.encoder(t, 10 * j, 0),)), env)
        events += [name for name, _ in w.events]
        last = j == d.rebase_frames - 1
        assert w.faults == (() if last else (R.IMPLAUSIBLE_MOTION,)), j
        assert w.state.pose_uncertain is last
    assert events == ["implausible_motion", "encoder_rebase", "pose_uncertain"]
    est = w.state.estimate
    assert est.counts == (10 * (d.rebase_frames - 1), 0)
    # the pose: where it was, plus the rebased frames' own motion (nine steps of 10 counts)
    moved = 0.5 * env.planner.params.r * 9 * 10 * ENCODERS.quantum
    assert math.hypot(est.state().x - pose[0], est.state().y - pose[1]) == pytest.approx(
        moved, rel=1e-4
    )


# -- the property ------------------------------------------------------------------------------


@pytest.mark.slow  # 200 sequences of up to 60 ticks
@given(
    st.lists(
        st.tuples(
            st.integers(-(2**23), 2**23 - 1) | st.integers(-40, 40),  # a jump, or a step
            st.integers(-(2**23), 2**23 - 1) | st.integers(-40, 40),
            st.booleans(),  # absolute counts (a jump) or a step from the last
            st.integers(0, 3),  # frames lost before it
            st.floats(0.0, 0.2),  # force, N x 100
        ),
        min_size=1,
        max_size=60,
    )
)
@settings(max_examples=200)
def test_any_counts_sequence_keeps_the_estimate_finite_and_the_gains_safe(
    cfg: WalkerConfig, seq: list[tuple[int, int, bool, int, float]]
) -> None:
    env = environment()
    n = Nodes()
    s = replace(DaemonState.initial(cfg), goal=(3.0, 4.0, 0.5), route_pending=True)
    counts = [0, 0]
    brake = {
        "mode": "DAMP",
        "torque_r": 0.0,
        "torque_l": 0.0,
        "fallback_active": 0,
        "fallback_reason": "NONE",
        **dict.fromkeys(BRAKE_FAULTS, 0),
    }
    mod, half = 1 << 24, 1 << 23
    for k, (a, b, absolute, lost, force) in enumerate(seq):
        t = (k + 1) * TICK
        if absolute:
            counts = [a, b]
        else:
            counts = [(c + d + half) % mod - half for c, d in zip(counts, (a, b), strict=True)]
        for _ in range(lost):
            n.tx.encode("EncoderData", {"counts_r": 0, "counts_l": 0, "fault_r": 0, "fault_l": 0})
        frames = [n.encoder(t, *counts)]
        for name, sig in (
            ("HandleForce", {"force": 100.0 * force, "valid": 1, "saturated": 0}),
            ("BrakeStatus", brake),
        ):
            out = n.tx.encode(name, sig)
            frames.append(n.rx.decode(out.arbitration_id, out.data, timestamp=t))
        s, out = tick.step(s, TickInput(t, tuple(frames)), env, meter)
        # Safe gains: Kc outside GUIDING, unless a speed monitor raised both equally.
        guiding = out.mode is Mode.GUIDING
        kc = not guiding and not out.speed_limiting
        assert_safe_gains(out.K_r, out.K_l, cfg.brake.K_max, cfg.controller.Kc, kc=kc)
        assert guiding or out.K_r == out.K_l, out
        if s.estimate is not None:
            assert all(math.isfinite(v) for v in s.estimate.state()), s.estimate
