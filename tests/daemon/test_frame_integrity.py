"""Frame integrity (issue 11, items 1 and 2): a frame that failed its check is never
integrated; a second sender of an input is a fault (DUPLICATE_SENDER).

The walks are the attack rows of the fault matrix (docs/safety.md), on the virtual bus with
the attack from a scenario's ``faults:`` (``tests/attacks.py``), from ``ATTACK_AT`` = 10 s
(guiding at 0.26 m/s). Each asserts: detection within a stated time on the simulated clock,
Kc from the detection on (FAULT, or held for as long as the attack goes on), the bad frames
not integrated (the believed pose against the true one), every tick safe, and no REACHED
far from the goal. The tick-level tests below them pin the rules one frame at a time.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from attacks import ATTACK_AT, REACHED_NEAR_M, SAMPLE_AT, Attack, attack, brake_fault_from
from testkit import CFG, PROTO, assert_always_safe, meter

from firmware_protocol import E2ESender, FallbackReason, MessageCodec, Receiver
from walkerd.config import WalkerConfig
from walkerd.daemon import tick
from walkerd.daemon.env import Env
from walkerd.daemon.tick import DaemonState, Mode, TickInput, Working

R = FallbackReason
T = ATTACK_AT
TICK = CFG.daemon.tick_period_s
ENC = {"node": "encoder", "message": "EncoderData"}
# The clean S-shape's odometry is off the plant by 3 mm and 0.5 mrad at T: "not integrated"
# is within a few times that.
CLEAN_POS_M, CLEAN_HEADING_RAD = 0.01, 0.005


def assert_kc_from(a: Attack, t0: float, t1: float, cfg: WalkerConfig) -> None:
    """FAULT (so Kc) on every tick of ``[t0, t1)``."""
    held = a.run.between(t0, t1)
    assert held and all(o.mode is Mode.FAULT for o in held), {o.mode for o in held}
    assert all((o.K_r, o.K_l) == cfg.controller.Kc for o in held)


def assert_never_reached_far(a: Attack) -> None:
    d = a.reached_distance()
    assert d is None or d <= REACHED_NEAR_M, d


def assert_detected(a: Attack, reason: str, within: float) -> float:
    """The first FAULT after the attack starts: at ``T + within`` (s) at the latest, for
    ``reason``; its time."""
    first = a.first_fault()
    assert first is not None and first.reason == reason, first
    assert T <= first.t <= T + within + 1e-9, first.t
    return first.t


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("integrity")


# -- item 1: replayed frames --------------------------------------------------------------------


@pytest.mark.slow
def test_one_encoder_frame_replayed_1_s_later(tmp: Path, cfg: WalkerConfig) -> None:
    """One genuine EncoderData frame re-sent 1 s later (the issue: 1.0 m off the goal). Its
    old counter is a skip of 4 (E2E_ERROR) in the tick it arrives (detection: 0 ms after
    the replay), and so is the next genuine frame's (lost 10, once integrated: 1 s of motion
    counted twice); neither is integrated, the next one is, from the last accepted counts.
    Kc for fault_clear_s, then guided on to the goal."""
    a = attack(tmp, {"kind": "replay", **ENC, "after_s": 1.0, "start_s": T, "duration_s": 0.01})
    t = assert_detected(a, "E2E_ERROR", within=0.0)
    assert_kc_from(a, t, t + cfg.daemon.fault_clear_s, cfg)
    for s in SAMPLE_AT:
        e = a.errors[s]
        assert e.position < CLEAN_POS_M and abs(e.heading) < CLEAN_HEADING_RAD, (s, e)
    assert not a.run.loop.state.pose_uncertain  # nothing was missed
    d = a.reached_distance()
    assert d is not None and d <= REACHED_NEAR_M, d
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_three_seconds_of_replays(tmp: Path, cfg: WalkerConfig) -> None:
    """3 s of frames each replayed 1 s later (the issue: 18 m and 10.6 rad off, then REACHED
    14 m away): every frame of the window fails E2E (0 ms), none is integrated (the belief
    stands still while the walker walks on under Kc); the first good frame after the window
    is integrated from the last accepted counts over the 300 periods the counter and the
    tick times say passed: the belief catches up with the plant (to 6 mm)."""
    a = attack(tmp, {"kind": "replay", **ENC, "after_s": 1.0, "start_s": T, "duration_s": 3.0})
    t = assert_detected(a, "E2E_ERROR", within=0.0)
    assert_kc_from(a, t, T + 3.0, cfg)
    for s in (T + 5.0, T + 10.0):
        e = a.errors[s]
        assert e.position < 0.02 and abs(e.heading) < CLEAN_HEADING_RAD, (s, e)
    assert_never_reached_far(a)
    assert a.reached_distance() is not None
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_replays_a_whole_number_of_counter_cycles_old(tmp: Path, cfg: WalkerConfig) -> None:
    """Replays 0.3 s old (two cycles of the 15-value counter): the copy carries the current
    counter, so it arrives REPEATED with other bytes: DUPLICATE_SENDER at once (0 ms),
    nothing integrated while it lasts, caught up after."""
    a = attack(tmp, {"kind": "replay", **ENC, "after_s": 0.3, "start_s": T, "duration_s": 3.0})
    t = assert_detected(a, "DUPLICATE_SENDER", within=0.0)
    assert_kc_from(a, t, T + 3.0, cfg)
    e = a.errors[T + 5.0]
    assert e.position < 0.02 and abs(e.heading) < CLEAN_HEADING_RAD, e
    assert a.run.loop.state.pose_uncertain
    assert_never_reached_far(a)
    assert_always_safe(a.run, cfg)


# -- item 2: a second sender one counter ahead ---------------------------------------------------


@pytest.mark.slow
def test_spoofed_encoder_drift(tmp: Path, cfg: WalkerConfig) -> None:
    """A second encoder sender one counter ahead for 5 s, its right counts drifting by 300
    counts/s (3 a frame: each step plausible; the issue: the walker led to (-6.4, 3.4)
    instead of (6, 6)). Its first frame (the genuine counts, one period early) is an
    impossible stop (IMPLAUSIBLE_MOTION, 0 ms), the genuine frame after it REPEATED with
    other bytes (DUPLICATE_SENDER, 10 ms); no frame of either sender is integrated while it
    lasts, the pose is uncertain; after it the belief catches up (2 cm) and the walk ends
    at the goal."""
    spoof = {"kind": "spoof", **ENC, "signal": "counts_r", "offset_per_s": 300.0}
    a = attack(tmp, {**spoof, "start_s": T, "duration_s": 5.0})
    t = assert_detected(a, "IMPLAUSIBLE_MOTION", within=0.0)
    dup = a.first_reason("DUPLICATE_SENDER")
    assert dup is not None and dup.t <= T + 0.01 + 1e-9, dup
    assert_kc_from(a, t, T + 5.0, cfg)
    assert [f["cause"] for _, f in a.events("pose_uncertain")] == ["duplicate_sender"]
    assert a.run.loop.state.pose_uncertain and a.run.outs[-1].pose_uncertain
    e = a.errors[T + 10.0]
    assert e.position < 0.03 and abs(e.heading) < CLEAN_HEADING_RAD, e
    d = a.reached_distance()
    assert d is not None and d <= REACHED_NEAR_M, d
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_spoofer_hiding_a_brake_servo_fault(tmp: Path, cfg: WalkerConfig) -> None:
    """The brake node reports a servo fault from T; a second sender one counter ahead sends
    its BrakeStatus with the bit cleared (the issue: hidden). DUPLICATE_SENDER within three
    BrakeStatus periods (60 ms), Kc held as long as the spoofer sends (to the end of the
    run: never REACHED)."""
    spoof = {"kind": "spoof", "node": "brake", "message": "BrakeStatus"}
    a = attack(
        tmp,
        {**spoof, "signal": "fault_servo_r", "value": 0, "start_s": T},
        until=T + 10.0,
        actions=brake_fault_from(T),
    )
    t = assert_detected(a, "DUPLICATE_SENDER", within=0.06)
    assert_kc_from(a, t, T + 10.0, cfg)
    assert a.first_reason("BRAKE_FAULT") is None  # the bit itself never got through
    assert a.reached_distance() is None
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_spoofed_10_N_push(tmp: Path, cfg: WalkerConfig) -> None:
    """A second force sender one counter ahead saying 10 N (the issue: guiding on 2.2 s
    after the user let go): DUPLICATE_SENDER within two HandleForce periods (20 ms), Kc
    held while it sends; the encoder path untouched (the belief stays on the plant)."""
    spoof = {"kind": "spoof", "node": "force", "message": "HandleForce"}
    a = attack(tmp, {**spoof, "signal": "force", "value": 10.0, "start_s": T}, until=T + 10.0)
    t = assert_detected(a, "DUPLICATE_SENDER", within=0.02)
    assert_kc_from(a, t, T + 10.0, cfg)
    assert a.errors[T + 5.0].position < CLEAN_POS_M
    assert a.reached_distance() is None
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_a_spoofed_yaw_rate_is_a_second_sender(tmp: Path, cfg: WalkerConfig) -> None:
    """A second gyro sender one counter ahead saying 0.3 rad/s (it had gone unseen: the
    walker guided in circles, 7 m off at the end): DUPLICATE_SENDER within three ImuData
    periods (30 ms), Kc held while it sends, never reached."""
    spoof = {"kind": "spoof", "node": "imu", "message": "ImuData"}
    a = attack(tmp, {**spoof, "signal": "yaw_rate", "value": 0.3, "start_s": T}, until=T + 10.0)
    t = assert_detected(a, "DUPLICATE_SENDER", within=0.03)
    assert_kc_from(a, t, T + 10.0, cfg)
    assert a.reached_distance() is None
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
def test_a_stuck_gyro_is_not_followed(tmp: Path, cfg: WalkerConfig) -> None:
    """The gyro frozen on one reading from T, fresh frames to the end (it had been followed:
    the walker guided in circles, 1.5 turns, 6.9 m from the goal at the end): ``gyro_stuck``
    once the wheels have turned otherwise for half a second, the heading the odometry's from
    then, the pose uncertain; the walk ends at the goal line near the goal, not claimed
    (``arrived_uncertain``: the pose is not known well enough to say it is there)."""
    a = attack(tmp, {"kind": "freeze", "node": "imu", "start_s": T})
    stuck = a.events("gyro_stuck")
    assert len(stuck) == 1, stuck
    t_stuck, fields = stuck[0]
    assert T < t_stuck <= T + 3.0 and fields["frames"] >= tick.STUCK_GYRO_FRAMES
    state = a.run.loop.state
    assert state.aiding.gyro_stuck and state.pose_uncertain
    d = a.reached_distance()
    assert d is not None and d < 0.5, d  # (at the goal line, by the odometry's heading)
    assert d <= REACHED_NEAR_M or state.guidance.arrived_uncertain
    assert_always_safe(a.run, cfg)


@pytest.mark.slow
@pytest.mark.parametrize("extra", [1, 3])
def test_a_counter_ahead_of_the_clock_is_an_e2e_error(
    tmp: Path, cfg: WalkerConfig, extra: int
) -> None:
    """The encoder node skipping ``extra`` counter values a frame while it sends at its rate
    (each skip within max_lost_frames) for 2 s: every step would be stretched over periods
    that never passed (the speed a fraction of itself: the walker had been sped up to 0.4
    m/s, the speed monitors blind). E2E_ERROR once the counted periods exceed the time by
    more than max_lost_frames + 2 periods (within 0.1 s for one value skipped a frame), Kc
    while it lasts."""
    a = attack(
        tmp, {"kind": "skip_counter", **ENC, "extra": extra, "start_s": T, "duration_s": 2.0}
    )
    t = assert_detected(a, "E2E_ERROR", within=0.1)
    assert [f["message"] for _, f in a.events("counter_ahead")][:1] == ["EncoderData"]
    assert_kc_from(a, t, T + 2.0, cfg)
    tr = a.run.emu.trace()
    assert float(np.max(tr["v"])) < 1.1 * cfg.controller.v_bar
    assert_never_reached_far(a)
    assert_always_safe(a.run, cfg)


# -- the rules, one frame at a time -------------------------------------------------------------


class Encoder:
    """EncoderData frames through the real codec and a PC receiver."""

    def __init__(self) -> None:
        self.tx, self.rx = E2ESender(PROTO), Receiver(PROTO, node="PC")
        self.codec = MessageCodec(PROTO.message("EncoderData"))

    @staticmethod
    def signals(r: int, l: int) -> dict[str, int]:
        return {"counts_r": r, "counts_l": l, "fault_r": 0, "fault_l": 0}

    def frame(self, t: float, r: int, l: int):
        out = self.tx.encode("EncoderData", self.signals(r, l))
        return self.rx.decode(out.arbitration_id, out.data, timestamp=t)

    def forged(self, t: float, counter: int, r: int, l: int):
        """A frame with ``counter`` (another sender's), CRC valid."""
        data = self.codec.encode(self.signals(r, l), counter)
        return self.rx.decode(PROTO.message("EncoderData").frame_id, data, timestamp=t)


STEP = 20
"""Counts a frame of both wheels in these tests (1.9 m/s^2 ... 0.19 m/s at the ground)."""


def reading(env: Env, n: int = 5) -> tuple[Working, Encoder, int]:
    """Encoder frames :data:`STEP` counts apart (frame ``k``: ``STEP * k`` on both wheels)
    for ``n`` ticks: an estimate; the last counts."""
    enc, w = Encoder(), Working(DaemonState())
    for k in range(n):
        t = k * TICK
        w = tick.read_frames(w, TickInput(t, (enc.frame(t, STEP * k, STEP * k),)), env)
    assert w.state.estimate is not None and w.faults == ()
    return w, enc, STEP * (n - 1)


def test_a_frame_after_too_many_lost_is_not_integrated(env: Env) -> None:
    """SKIPPED with more than ``max_lost_frames`` lost: E2E_ERROR and its counts unused; the
    next good frame is integrated from the last accepted counts, over the periods since."""
    w, enc, c = reading(env)
    est = w.state.estimate
    for _ in range(env.cfg.daemon.max_lost_frames + 1):
        enc.tx.encode("EncoderData", enc.signals(0, 0))  # lost on the bus
    t = 9 * TICK
    skipped = enc.frame(t, c + 5 * STEP, c + 5 * STEP)
    w2 = tick.read_frames(w, TickInput(t, (skipped,)), env)
    assert R.E2E_ERROR in w2.faults and w2.state.estimate == est
    nxt = enc.frame(t + TICK, c + 6 * STEP, c + 6 * STEP)
    w3 = tick.read_frames(replace(w2, faults=()), TickInput(t + TICK, (nxt,)), env)
    assert w3.faults == () and w3.state.estimate.counts == (c + 6 * STEP, c + 6 * STEP)
    assert w3.state.estimate.seq == est.seq + 6  # the periods the counter says passed


def test_a_repeated_frame_with_other_bytes_is_a_second_sender(env: Env) -> None:
    """A frame one counter ahead (forged), then the genuine frame of that counter, REPEATED
    with other bytes: DUPLICATE_SENDER, the forged step undone, the pose uncertain; the
    message suspect (its frames unused, the fault every tick) until the window is clean."""
    w, enc, c = reading(env)
    est = w.state.estimate
    t = 5 * TICK
    genuine = enc.frame(t, c + STEP, c + STEP)
    forged = enc.forged(t, (genuine.counter + 1) % 15, c + 2 * STEP, c + 2 * STEP + 5)
    w = tick.read_frames(w, TickInput(t, (genuine, forged)), env)
    forged_counts = (c + 2 * STEP, c + 2 * STEP + 5)  # plausible: not known to be forged yet
    assert w.faults == () and w.state.estimate.counts == forged_counts
    repeated = enc.frame(t + TICK, c + 2 * STEP, c + 2 * STEP)  # the genuine counter
    assert repeated.status.value == "repeated" and repeated.data != forged.data
    w = tick.read_frames(replace(w, events=()), TickInput(t + TICK, (repeated,)), env)
    assert w.faults == (R.DUPLICATE_SENDER,)
    undone = (c + STEP, c + STEP)
    assert w.state.estimate.counts == undone != est.counts  # the forged step undone
    assert [n for n, _ in w.events] == ["encoder_undo", "duplicate_sender", "pose_uncertain"]
    assert w.state.pose_uncertain
    window = env.cfg.daemon.repeat_window_frames
    for k in range(2, window + 2):  # genuine frames walking on
        tk, counts = t + k * TICK, c + (k + 1) * STEP
        fr = enc.frame(tk, counts, counts)
        w = tick.read_frames(replace(w, faults=()), TickInput(tk, (fr,)), env)
        suspect = k < window + 1  # the REPEATED frame is in the last `window` frames
        assert (w.faults == (R.DUPLICATE_SENDER,)) is suspect, k
        assert w.state.estimate.counts == (undone if suspect else (counts, counts)), k
    assert w.state.pose_uncertain  # nothing makes it certain again (issue 10)


def test_a_sustained_repeat_rate_is_a_second_sender(env: Env) -> None:
    """Exact copies (the same bytes): one is counted only; more than
    ``max_repeated_frames`` among the last ``repeat_window_frames`` is DUPLICATE_SENDER."""
    d = env.cfg.daemon
    w, enc, _ = reading(env)
    faults = []
    for k in range(5, 5 + d.max_repeated_frames + 1):
        t = k * TICK
        fr = enc.frame(t, STEP * k, STEP * k)
        copy = enc.rx.decode(fr.frame_id, fr.data, timestamp=t)
        w = tick.read_frames(replace(w, faults=()), TickInput(t, (fr, copy)), env)
        faults.append(w.faults)
    assert faults[:-1] == [()] * d.max_repeated_frames and faults[-1] == (R.DUPLICATE_SENDER,)
    fields = {"message": "EncoderData", "why": "rate", "counter": copy.counter}
    assert ("duplicate_sender", fields) in w.events


def test_pose_uncertain_is_published_and_survives_goal_and_reset(env: Env) -> None:
    """An uncertain pose is in every TickOutput (the loop sends it in ControllerStatus);
    neither a new goal nor a reset makes it certain (no pose fix exists yet)."""
    s = replace(DaemonState.initial(env.cfg), pose_uncertain=True)
    cmds = (tick.Command("goal", (3.0, 4.0, 0.0)), tick.Command("reset"))
    s, out = tick.step(s, TickInput(0.0, (), cmds), env, meter)
    assert out.pose_uncertain and s.pose_uncertain
