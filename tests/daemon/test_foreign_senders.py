"""Frames walkerd alone sends, heard on the bus (issue 11, items 3 and 4), and the brake
node's report against the command, through the pure tick step: a frame of a PC-only message
(the DBC's senders) is a second controller, FOREIGN_CONTROLLER, never input (a CLEAR_FAULTS
frame never resets; the operator's reset does); a BrakeStatus that disagrees with the last
commands for ``daemon.brake_mismatch_s`` is BRAKE_MISMATCH, its own fallback is not."""

from __future__ import annotations

import math
import uuid
from collections.abc import Callable, Container, Sequence
from dataclasses import replace
from typing import TypeVar

import pytest
from testkit import BRAKE_FAULTS, CFG, PROTO, assert_safe_tick, environment, meter

from firmware_protocol import BrakeMode, E2ESender, FallbackReason, Frame, FrameStatus, Receiver
from walkerd.config import WalkerConfig
from walkerd.control.model import wheel_speeds
from walkerd.daemon import tick
from walkerd.daemon.env import Env, pc_sent
from walkerd.daemon.tick import (
    Command,
    CommandKind,
    DaemonState,
    Mode,
    TickInput,
    TickOutput,
    Track,
    Working,
    step,
)
from walkerd.io.bus import CanPort, open_bus, open_port

R = FallbackReason
T = TypeVar("T")
TICK = CFG.daemon.tick_period_s
TOL = CFG.daemon.brake_mismatch_s
CLEAR = CFG.daemon.fault_clear_s
PC_ONLY = ("BrakeCommand", "ControllerStatus", "Heartbeat_PC", "NodeCommand")
FOREIGN = {  # a second controller's frames, valid
    "BrakeCommand": {"mode": "RELEASE", "K_r": 0.0, "K_l": 0.0, "torque_limit": 12.0},
    "NodeCommand": {"target_node": "PC", "command": "CLEAR_FAULTS"},
    "Heartbeat_PC": {"node_id": "PC", "state": "OPERATIONAL"},
    "ControllerStatus": {
        "mode": "GUIDING",
        "fallback_reason": "NONE",
        "passive_valid": 0,
        "pose_uncertain": 0,
        "speed_limiting": 0,
        "waypoint_index": 0,
        "passive_index": 0.0,
    },
}
BRAKE_BITS = dict.fromkeys(BRAKE_FAULTS, 0)


class Bus:
    """The three nodes' frames and a second controller's, decoded by walkerd's receiver.

    The walker rolls straight at ``speed`` m/s (the encoder counts advance, the brake node
    reports the torque ``K * wheel speed`` of the gains ``applied``)."""

    def __init__(self, speed: float = 0.0) -> None:
        self.tx, self.other = E2ESender(PROTO), E2ESender(PROTO)
        self.rx = Receiver(PROTO, node="PC")
        self.counts = 0.0
        self.speed = speed
        self.applied: tuple[str, float, float] = ("DAMP", *CFG.controller.Kc)

    def decode(self, fid: int, data: bytes, t: float) -> Frame:
        return self.rx.decode(fid, data, timestamp=t)

    def omega(self) -> float:
        return wheel_speeds(self.speed, 0.0, environment().planner.params)[0]

    def inputs(self, t: float, brake: bool = True, **status: object) -> tuple[Frame, ...]:
        """EncoderData and HandleForce at ``t`` (s); BrakeStatus too with ``brake``."""
        self.counts += self.omega() * 0.01 * 4096 / (2 * math.pi)
        c = round(self.counts)
        out = [
            self.tx.encode(
                "EncoderData", {"counts_r": c, "counts_l": c, "fault_r": 0, "fault_l": 0}
            ),
            self.tx.encode("HandleForce", {"force": 10.0, "valid": 1, "saturated": 0}),
        ]
        if brake:
            mode, K_r, K_l = self.applied
            sig = {
                "mode": mode,
                "torque_r": K_r * self.omega(),
                "torque_l": K_l * self.omega(),
                "fallback_active": 0,
                "fallback_reason": "NONE",
                **BRAKE_BITS,
                **status,
            }
            out.append(self.tx.encode("BrakeStatus", sig))
        return tuple(self.decode(f.arbitration_id, f.data, t) for f in out)

    def foreign(self, name: str, t: float, **sig: object) -> Frame:
        """A frame of ``name`` from the second controller (its own E2E counters)."""
        f = self.other.encode(name, {**FOREIGN[name], **sig})
        return self.decode(f.arbitration_id, f.data, t)


Extra = Callable[[int, float], Sequence[Frame]]


def at(ticks: Container[int], make: Callable[[float], T]) -> Callable[[int, float], list[T]]:
    """``[make(t)]`` at the ticks ``k`` in ``ticks`` (counted from a run's start), else none."""
    return lambda k, t: [make(t)] if k in ticks else []


def run(
    env: Env,
    s: DaemonState,
    bus: Bus,
    t0: float,
    n: int,
    extra: Extra = lambda k, t: (),
    commands: Callable[[int, float], Sequence[Command]] = lambda k, t: (),
    **status: object,
) -> tuple[DaemonState, list[TickOutput]]:
    """``n`` ticks from ``t0`` (s): the nodes' frames (BrakeStatus every other tick, with
    ``status``), then ``extra(k, t)``; the brake node applies the last command."""
    outs = []
    for k in range(n):
        t = t0 + k * TICK
        frames = (*bus.inputs(t, brake=k % 2 == 0, **status), *extra(k, t))
        s, out = step(s, TickInput(t, frames, tuple(commands(k, t))), env, meter)
        assert_safe_tick(out, env.cfg)
        if "mode" not in status:
            bus.applied = (out.brake_mode.value, out.K_r, out.K_l)
        outs.append(out)
    return s, outs


def started(env: Env, bus: Bus | None = None) -> tuple[DaemonState, Bus]:
    """A daemon out of STARTING (STANDBY: no goal), its brake node obeying."""
    bus = bus or Bus()
    s, outs = run(env, DaemonState.initial(env.cfg), bus, 0.0, 3)
    assert outs[-1].mode is Mode.STANDBY
    return s, bus


# -- the PC-only messages ---------------------------------------------------------------------


def test_the_pc_only_messages_are_the_dbc_s(env: Env) -> None:
    assert pc_sent(PROTO) == env.pc_sent == frozenset(PC_ONLY)
    for m in PROTO.messages:
        assert (m.name in env.pc_sent) == (m.senders == ("PC",)), m.name
    assert "GoalCommand" not in env.pc_sent  # the HMI sends it: an input


def variants(name: str) -> list[str]:
    """The ways a PC-only frame may arrive: valid, corrupt, short, repeated (E2E only)."""
    base = ["ok", "short"]
    return base + (["crc", "repeated"] if PROTO.message(name).protected else [])


@pytest.mark.parametrize(("name", "how"), [(n, v) for n in PC_ONLY for v in variants(n)])
def test_a_pc_only_frame_in_any_state_is_a_foreign_controller(
    env: Env, cfg: WalkerConfig, name: str, how: str
) -> None:
    """walkerd never hears its own frames: one of these ids on the bus, valid or not, is a
    second controller. FAULT (Kc) in the tick it arrives, the id in the event; the frame is
    not input (no track, no reset, no goal)."""
    s, bus = started(env)
    t = 3 * TICK
    f = bus.other.encode(name, FOREIGN[name])
    data = f.data
    frames: list[Frame] = []
    if how == "repeated":  # (its first copy went to the receiver before this tick)
        bus.decode(f.arbitration_id, data, t - TICK)
    elif how == "crc":
        data = bytes([data[0] ^ 0xFF]) + data[1:]
    elif how == "short":
        data = data[:-1]
    frames.append(bus.decode(f.arbitration_id, data, t))
    status = frames[-1].status
    assert (
        status
        is {
            "ok": FrameStatus.OK,
            "crc": FrameStatus.CRC_ERROR,
            "short": FrameStatus.WRONG_LENGTH,
            "repeated": FrameStatus.REPEATED,
        }[how]
    )
    inputs = bus.inputs(t)
    read = tick.read_frames(Working(s), TickInput(t, tuple(frames)), env)
    assert read.state == s and not read.reset and not read.faults and not read.events
    s2, out = step(s, TickInput(t, (*inputs, *frames)), env, meter)
    assert out.mode is Mode.FAULT and out.reason == R.FOREIGN_CONTROLLER
    assert out.faults == (R.FOREIGN_CONTROLLER,) and (out.K_r, out.K_l) == cfg.controller.Kc
    (ev,) = [fields for n, fields in out.events if n == "foreign_frame"]
    assert ev["id"] == PROTO.message(name).frame_id and ev["message"] == name
    assert ev["status"] == status.value
    clean, _ = step(s, TickInput(t, inputs), env, meter)
    assert (s2.tracks, s2.estimate, s2.goal) == (clean.tracks, clean.estimate, clean.goal)


def test_one_event_per_message_and_episode(env: Env) -> None:
    """A foreign BrakeCommand every tick for 2 s: FOREIGN_CONTROLLER in each of those ticks,
    one event; heard again after a quiet ``fault_clear_s``: a second event."""
    s, bus = started(env)
    on = at(range(200), lambda t: bus.foreign("BrakeCommand", t))
    s, outs = run(env, s, bus, 1.0, 200 + round(CLEAR / TICK) + 10, on)
    assert all(o.faults == (R.FOREIGN_CONTROLLER,) for o in outs[:200])
    assert not any(o.faults for o in outs[200:])
    events = [(o.t, e) for o in outs for e in o.events if e[0] == "foreign_frame"]
    assert [t for t, _ in events] == [1.0]
    assert events[0][1][1]["signals"]["mode"] == BrakeMode.RELEASE.raw
    s, outs = run(env, s, bus, outs[-1].t + TICK, 1, on)
    assert [e[0] for e in outs[0].events].count("foreign_frame") == 1


def test_goal_command_from_the_hmi_stays_an_input(env: Env) -> None:
    s, bus = started(env)
    f = E2ESender(PROTO).encode("GoalCommand", {"x": 2.0, "y": 3.0, "theta": 0.5})
    fr = bus.decode(f.arbitration_id, f.data, 1.0)
    s, out = step(s, TickInput(1.0, (*bus.inputs(1.0), fr)), env, meter)
    assert s.goal == pytest.approx((2.0, 3.0, 0.5)) and R.FOREIGN_CONTROLLER not in out.faults


# -- CLEAR_FAULTS is never a reset ----------------------------------------------------------


def latched(env: Env) -> tuple[DaemonState, Bus, float]:
    """A FAULT latched by one encoder frame with its fault bit at t = 1 s; healthy after."""
    s, bus = started(env)
    enc = bus.tx.encode("EncoderData", {"counts_r": 0, "counts_l": 0, "fault_r": 1, "fault_l": 0})
    frames = (bus.decode(enc.arbitration_id, enc.data, 1.0), *bus.inputs(1.0)[1:])
    s, out = step(s, TickInput(1.0, frames), env, meter)
    assert out.mode is Mode.FAULT and out.reason == R.SENSOR_INVALID
    return s, bus, 1.0


@pytest.mark.parametrize("target", ["PC", "ALL"])
def test_a_clear_faults_frame_never_resets_the_latch(env: Env, target: str) -> None:
    """CLEAR_FAULTS frames (to walkerd, or to all nodes) during a latched fault: the latch
    holds ``fault_clear_s`` past the last of them, which are FOREIGN_CONTROLLER; the event
    says the reset was ignored."""
    s, bus, t0 = latched(env)
    send = {10, 20, 30}  # ticks after the fault: 0.1, 0.2, 0.3 s
    extra = at(send, lambda t: bus.foreign("NodeCommand", t, target_node=target))
    s, outs = run(env, s, bus, t0 + TICK, 200, extra)
    for k in send:
        o = outs[k]
        assert o.mode is Mode.FAULT and o.faults == (R.FOREIGN_CONTROLLER,), o
        (ev,) = [f for n, f in o.events if n == "foreign_frame"] or [None]
        assert ev is None or ev["ignored"] == "reset"
    last = outs[30].t
    back = next(o for o in outs if o.mode is not Mode.FAULT)
    # The latch: healthy (no foreign frame) for fault_clear_s from the tick after the last.
    assert back.t == pytest.approx(last + TICK + CLEAR)
    assert all(o.mode is Mode.FAULT for o in outs if o.t < back.t - 1e-9)


def test_the_operator_reset_still_clears_a_healthy_latch(env: Env) -> None:
    """The control socket's reset (a tick command) ends a latched fault at once while the
    inputs are healthy; during a tick with a foreign frame it does not."""
    s, bus, t0 = latched(env)
    reset = at((5, 20), lambda t: Command(CommandKind.RESET))
    extra = at((5,), lambda t: bus.foreign("NodeCommand", t))
    s, outs = run(env, s, bus, t0 + TICK, 30, extra, reset)
    assert outs[5].mode is Mode.FAULT and outs[5].reason == R.FOREIGN_CONTROLLER
    assert all(o.mode is Mode.FAULT for o in outs[:20])
    assert outs[20].mode is not Mode.FAULT
    assert ("fault_cleared", {"reason": "FOREIGN_CONTROLLER", "by": "reset"}) in outs[20].events


# -- the brake node's report against the command ---------------------------------------------


def test_another_mode_reported_is_a_mismatch_after_the_tolerance(env: Env) -> None:
    """From t1 the brake node reports RELEASE (every 20 ms) while walkerd commands DAMP:
    BRAKE_MISMATCH from the tick ``brake_mismatch_s`` after the first such report, with one
    event; agreement again ends it (then the latch)."""
    s, bus = started(env)
    s, outs = run(env, s, bus, 1.0, 100)
    assert not any(o.faults for o in outs)
    t1 = outs[-1].t + TICK
    s, outs = run(env, s, bus, t1, 50, mode="RELEASE")
    bad = [o for o in outs if R.BRAKE_MISMATCH in o.faults]
    assert bad and bad[0].t == pytest.approx(t1 + TOL)
    assert all(R.BRAKE_MISMATCH in o.faults for o in outs if o.t >= t1 + TOL - 1e-9)
    assert all(o.mode is not Mode.FAULT for o in outs if o.t < t1 + TOL - 1e-9)
    events = [f for o in outs for n, f in o.events if n == "brake_mismatch"]
    assert events == [
        {
            "why": "mode",
            "commanded": "DAMP",
            "K": list(CFG.controller.Kc),
            "reported": "RELEASE",
            "torque": [0.0, 0.0],
            "since": pytest.approx(t1),
        }
    ]
    s, outs = run(env, s, bus, outs[-1].t + TICK, 150)
    assert not any(R.BRAKE_MISMATCH in o.faults for o in outs)
    assert outs[-1].mode is Mode.STANDBY


def test_a_disagreement_shorter_than_the_tolerance_is_not_a_fault(env: Env) -> None:
    s, bus = started(env)
    k_short = round(TOL / TICK) - 2  # ticks: the last report of it seen before the tolerance
    s, outs = run(env, s, bus, 1.0, k_short, mode="RELEASE")
    s, outs2 = run(env, s, bus, outs[-1].t + TICK, 50)
    assert not any(o.faults for o in outs + outs2)


def test_the_brake_node_s_own_fallback_is_not_a_mismatch(env: Env) -> None:
    """fallback_active: BRAKE_FALLBACK (a FAULT of its own), never BRAKE_MISMATCH."""
    s, bus = started(env)
    s, outs = run(
        env, s, bus, 1.0, 50, mode="DAMP", fallback_active=1, fallback_reason="COMMAND_TIMEOUT"
    )
    assert any(R.BRAKE_FALLBACK in o.faults for o in outs)
    assert not any(R.BRAKE_MISMATCH in o.faults for o in outs)


def test_a_report_of_the_command_before_the_last_is_not_a_disagreement(env: Env) -> None:
    """The brake node's latency: its status may show the command before the last one (mode
    and torques); one that shows neither disagrees (from this tick on)."""
    s, bus = started(env, Bus(speed=0.3))
    s, outs = run(env, s, bus, 0.03, 20)
    t, omega = outs[-1].t, bus.omega()
    guide, damp = (BrakeMode.GUIDE, 0.5, 0.2), (BrakeMode.DAMP, *CFG.controller.Kc)
    s = replace(s, commanded=(guide, damp))

    def since(mode: BrakeMode, K: tuple[float, float]) -> float | None:
        sig = {
            "mode": mode.raw,
            "torque_r": K[0] * omega,
            "torque_l": K[1] * omega,
            "fallback_active": 0,
            **BRAKE_BITS,
        }
        w = Working(replace(s, tracks={**s.tracks, "BrakeStatus": Track(t, sig)}))
        return tick.match_brake(w, TickInput(t), env).state.brake_disagree_since

    assert since(BrakeMode.GUIDE, (0.5, 0.2)) is None  # the last command
    assert since(BrakeMode.DAMP, CFG.controller.Kc) is None  # the one before
    assert since(BrakeMode.RELEASE, (0.0, 0.0)) == t  # neither: mode
    assert since(BrakeMode.GUIDE, (0.5, 0.5)) == t  # GUIDE, but K_l = 0.5: 1.5 N m off
    assert since(BrakeMode.DAMP, (0.5, 0.2)) == t  # DAMP with the GUIDE gains


def test_a_torque_off_the_commanded_gain_is_a_mismatch(env: Env, cfg: WalkerConfig) -> None:
    """Rolling at 0.3 m/s, DAMP: the brake node reports the mode commanded but the torque of
    another gain. Within ``brake_torque_tol_Nm`` of ``K * wheel speed``: fine; beyond it for
    the tolerance time: BRAKE_MISMATCH (``why: torque``)."""
    s, bus = started(env, Bus(speed=0.3))
    tol = cfg.daemon.brake_torque_tol_Nm
    omega = bus.omega()
    kc = cfg.controller.Kc[0]
    ok = kc * omega + 0.8 * tol
    s, outs = run(env, s, bus, 1.0, 60, mode="DAMP", torque_r=ok, torque_l=kc * omega)
    assert not any(o.faults for o in outs)
    off = kc * omega + 1.2 * tol
    s, outs = run(
        env, s, bus, outs[-1].t + TICK, 60, mode="DAMP", torque_r=off, torque_l=kc * omega
    )
    bad = [o for o in outs if R.BRAKE_MISMATCH in o.faults]
    assert bad and bad[0].t == pytest.approx(outs[0].t + TOL)
    events = [f for o in outs for n, f in o.events if n == "brake_mismatch"]
    assert len(events) == 1 and events[0]["why"] == "torque"


def test_the_state_remembers_the_last_two_commands(env: Env) -> None:
    s, bus = started(env)
    s1, out1 = step(s, TickInput(1.0, bus.inputs(1.0)), env, meter)
    s2, out2 = step(s1, TickInput(1.01, bus.inputs(1.01)), env, meter)
    assert s2.commanded == (
        (out2.brake_mode, out2.K_r, out2.K_l),
        (out1.brake_mode, out1.K_r, out1.K_l),
    )


# -- how the frames reach the tick -------------------------------------------------------------


def test_the_daemon_s_port_admits_the_pc_only_ids_and_never_hears_itself() -> None:
    """The port walkerd opens (all the protocol's ids, as ``walkerd run`` and the rig do)
    passes a foreign BrakeCommand; its own frames do not come back to it
    (``receive_own_messages`` off)."""
    ids = [m.frame_id for m in PROTO.messages]
    channel = f"walkerd-foreign-port-{uuid.uuid4().hex}"
    daemon = open_port("virtual", channel, receive_ids=ids)
    peer = CanPort(open_bus("virtual", channel))
    try:
        cmd = E2ESender(PROTO).encode("BrakeCommand", FOREIGN["BrakeCommand"])
        assert daemon.send(cmd.arbitration_id, cmd.data)
        assert daemon.drain() == []
        assert [f.frame_id for f in peer.drain()] == [cmd.arbitration_id]
        assert peer.send(cmd.arbitration_id, cmd.data)
        assert [f.frame_id for f in daemon.drain()] == [cmd.arbitration_id]
    finally:
        daemon.close()
        peer.close()
