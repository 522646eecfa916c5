"""The pure tick step, frame by frame: exact timeout boundaries, brake faults and resets,
encoder resets, and arbitrary input starting from a walker that is being guided."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import BRAKE_FAULTS, CFG, PROTO, assert_safe_tick, meter, scenario, walk

from firmware_protocol import E2ESender, Receiver
from walkerd.config import WalkerConfig
from walkerd.daemon.env import Env
from walkerd.daemon.tick import Command, DaemonState, Mode, TickInput, step

TICK = CFG.daemon.tick_period_s


class Nodes:
    """The three nodes' frames, encoded and decoded as on the bus (no plant: at rest)."""

    def __init__(self) -> None:
        self.tx, self.rx = E2ESender(PROTO), Receiver(PROTO, node="PC")
        self.counts = [0, 0]

    def frame(self, name: str, t: float, **sig: object):
        base = {
            "EncoderData": {
                "counts_r": self.counts[0],
                "counts_l": self.counts[1],
                "fault_r": 0,
                "fault_l": 0,
            },
            "HandleForce": {"force": 10.0, "valid": 1, "saturated": 0},
            "BrakeStatus": {
                "mode": "DAMP",
                "torque_r": 0.0,
                "torque_l": 0.0,
                "fallback_active": 0,
                "fallback_reason": "NONE",
            },
        }[name]
        if name == "BrakeStatus":
            base.update(dict.fromkeys(BRAKE_FAULTS, 0))
        base.update(sig)
        fr = self.tx.encode(name, base)
        return self.rx.decode(fr.arbitration_id, fr.data, timestamp=t)

    def all(self, t: float, skip: tuple[str, ...] = (), **brake: object) -> tuple:
        out = [self.frame(n, t) for n in ("EncoderData", "HandleForce") if n not in skip]
        if "BrakeStatus" not in skip:
            out.append(self.frame("BrakeStatus", t, **brake))
        return tuple(out)


def started(env: Env) -> tuple[DaemonState, Nodes]:
    nodes, s = Nodes(), DaemonState.initial(env.cfg)
    s, out = step(s, TickInput(0.0, nodes.all(0.0)), env, meter)
    assert out.mode is Mode.STANDBY
    return s, nodes


def test_input_is_stale_only_past_its_timeout(env: Env) -> None:
    """Encoder frames stop after t = 0; its timeout is 30 ms: at 30 ms (three ticks) the
    input is not stale yet, at 40 ms it is, exactly, for any time offset."""
    timeout = float(PROTO.message("EncoderData").timeout)
    for t0 in (0.0, 12345.678901, 1e6 + 0.1):
        s, nodes = started(env)
        s = step(s, TickInput(t0, nodes.all(t0)), env, meter)[0]
        modes = []
        for k in range(1, 6):
            t = t0 + k * TICK
            s, out = step(s, TickInput(t, nodes.all(t, skip=("EncoderData",))), env, meter)
            modes.append((round(k * TICK, 3), out.mode, out.reason))
        stale_at = next(dt for dt, m, _ in modes if m is Mode.FAULT)
        assert stale_at == pytest.approx(timeout + TICK), (t0, modes)
        assert modes[round(timeout / TICK)][2] == "ENCODER_TIMEOUT"


def test_reset_does_not_clear_a_brake_fault_that_persists(env: Env, cfg: WalkerConfig) -> None:
    s, nodes = started(env)
    t = 0.0
    for k in range(2, 40):  # brake status every 20 ms, with a servo fault bit set
        t = k * TICK
        frames = nodes.all(t, skip=() if k % 2 == 0 else ("BrakeStatus",), fault_servo_r=1)
        cmds = (Command("reset"),) if k in (21, 31) else ()
        s, out = step(s, TickInput(t, frames, cmds), env, meter)
        assert out.mode is Mode.FAULT and out.reason == "BRAKE_FAULT", k
        assert (out.K_r, out.K_l) == cfg.controller.Kc
    # The fault bit clears; a reset while healthy ends the fault at once.
    s, out = step(s, TickInput(t + TICK, nodes.all(t + TICK)), env, meter)
    assert out.mode is Mode.FAULT
    s, out = step(
        s,
        TickInput(
            t + 2 * TICK, nodes.all(t + 2 * TICK, skip=("BrakeStatus",)), (Command("reset"),)
        ),
        env,
        meter,
    )
    assert out.mode is not Mode.FAULT


def test_encoder_reset_is_not_motion(env: Env) -> None:
    """Counts jump by millions (the node restarted): a fault, and the pose does not move;
    ``rebase_frames`` frames agreeing with the new counts are the new baseline (the pose
    uncertain), and a real step from it is motion."""
    s, nodes = started(env)
    pose = s.estimate.state()[:3]
    nodes.counts = [5_000_000, -3_000_000]
    n = env.cfg.daemon.rebase_frames
    for k in range(1, n + 1):
        s, out = step(s, TickInput(k * TICK, nodes.all(k * TICK)), env, meter)
        assert out.mode is Mode.FAULT and out.reason == "IMPLAUSIBLE_MOTION"
        assert s.estimate.state()[:3] == pose
        assert s.pose_uncertain is (k == n) and out.pose_uncertain is (k == n)
    assert s.estimate.counts == (5_000_000, -3_000_000)
    # Then a real step from the new baseline (10 counts: 100 would be 0.9 m/s from rest in
    # 10 ms, no walker's acceleration).
    nodes.counts = [5_000_010, -3_000_000]
    wheel_r = s.estimate.odometry.wheel_r
    s, _ = step(s, TickInput((n + 1) * TICK, nodes.all((n + 1) * TICK)), env, meter)
    assert s.estimate.odometry.wheel_r - wheel_r == pytest.approx(10 * 2 * math.pi / 4096)


@pytest.fixture(scope="module")
def guiding(cfg: WalkerConfig) -> tuple[DaemonState, float]:
    """The daemon's state in the middle of an S-shape walk (guiding)."""
    run = walk(scenario(), cfg, until=8.0)
    assert run.outs[-1].mode is Mode.GUIDING
    return run.loop.state, run.outs[-1].t


garbage = st.tuples(
    st.sampled_from([m.frame_id for m in PROTO.messages] + [0x7FF]), st.binary(max_size=8)
)


@given(
    st.lists(
        st.tuples(
            st.floats(0.001, 0.05),  # time to the next tick
            st.lists(
                st.one_of(
                    st.tuples(st.just("enc"), st.integers(-40, 40), st.integers(-40, 40)),
                    st.tuples(st.just("force"), st.floats(-250, 250)),
                    st.tuples(st.just("brake"), st.integers(0, 1), st.integers(0, 1)),
                    st.tuples(st.just("raw"), garbage),
                ),
                max_size=4,
            ),
            st.floats(0.0, 0.02),  # the replan's CPU cost
            st.lists(st.sampled_from(["reset", "clear_goal", "goal"]), max_size=1),
        ),
        min_size=1,
        max_size=30,
    )
)
@settings(max_examples=80)
def test_any_input_while_guiding_is_safe(
    env: Env, cfg: WalkerConfig, guiding: tuple[DaemonState, float], ticks: list
) -> None:
    """From a guided walk: random encoder steps, forces (in and out of range), brake fault
    and fallback bits, garbage frames, replan costs (over budget and not) and commands."""
    s, t = guiding
    nodes = Nodes()
    nodes.counts = list(s.estimate.counts)
    # A receiver that has seen this walk's counters would call our first frames SKIPPED:
    # fine, a fresh one is used, as after a restart of the nodes.
    guided = 0
    for dt, frames, cost, cmds in ticks:
        t += dt
        decoded = []
        for f in frames:
            if f[0] == "enc":
                nodes.counts[0] += f[1]
                nodes.counts[1] += f[2]
                decoded.append(nodes.frame("EncoderData", t))
            elif f[0] == "force":
                decoded.append(
                    nodes.frame(
                        "HandleForce",
                        t,
                        force=min(max(f[1], -200), 200),
                        saturated=int(abs(f[1]) > 200),
                    )
                )
            elif f[0] == "brake":
                decoded.append(
                    nodes.frame("BrakeStatus", t, fault_servo_l=f[1], fallback_active=f[2])
                )
            else:
                decoded.append(nodes.rx.decode(*f[1], timestamp=t))
        commands = tuple(Command(c, (3.0, 5.0, 1.0) if c == "goal" else None) for c in cmds)
        s, out = step(s, TickInput(t, tuple(decoded), commands), env, lambda fn, c=cost: (fn(), c))
        guided += out.mode is Mode.GUIDING
        # Safe gains; Kc and DAMP outside GUIDING, GUIDE while guiding.
        assert_safe_tick(out, cfg)
        if out.mode is Mode.GUIDING and out.reason == "REPLAN_OVER_BUDGET":
            assert s.guidance.plan is not None
            assert t - s.guidance.plan_time <= cfg.daemon.max_plan_age_s
