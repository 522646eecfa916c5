"""The daemon's vocabularies are the DBC's value tables: every reason the tick can give, every
mode and node id it sends, encodes through the real codec, and the enums of
:mod:`firmware_protocol.values` encode the same bytes as the labels they replace."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace

import pytest

from firmware_protocol import (
    BrakeMode,
    ControllerMode,
    E2ESender,
    FallbackReason,
    Frame,
    FrameStatus,
    MessageCodec,
    MessageDef,
    Node,
    NodeCommandCode,
    Protocol,
    Receiver,
    ValueTable,
)
from firmware_protocol.values import SIGNALS
from walkerd.config import WalkerConfig
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import Mode as GuidanceMode
from walkerd.daemon import tick
from walkerd.daemon.env import INPUTS, Env
from walkerd.daemon.tick import DaemonState, Mode, TickInput, TickOutput
from walkerd.rig.faults import out_of_range_raw

TICK = 0.01


def tick_reasons() -> set[FallbackReason]:
    """Every reason the tick can give, from its vocabularies."""
    return {
        DaemonState().reason,
        FallbackReason.STARTING,
        *tick.FAULT_ORDER,
        *INPUTS.values(),
        *map(tick.reason_name, Reason),
        *tick.UNHEALTHY,
    }


def some_signals(msg: MessageDef, **values: object) -> dict[str, object]:
    """Valid values of every payload signal of ``msg`` (its lowest), with ``values``."""
    out: dict[str, object] = {}
    for s in msg.payload_signals:
        out[s.name] = next(iter(s.choices.values())) if s.choices else s.minimum
    return {**out, **values}


def status_roundtrip(proto: Protocol, mode: str, reason: str) -> dict[str, object]:
    tx, rx = E2ESender(proto), Receiver(proto, node="HMI")
    msg = proto.message("ControllerStatus")
    out = tx.encode("ControllerStatus", some_signals(msg, mode=mode, fallback_reason=reason))
    fr = rx.decode(out.arbitration_id, out.data, timestamp=0.0)
    assert fr.status is FrameStatus.OK
    return dict(fr.signals)


def test_every_reason_of_the_tick_is_in_the_fallback_reason_table(proto: Protocol) -> None:
    table = proto.message("ControllerStatus").signal("fallback_reason").choices
    for r in sorted(tick_reasons()):
        assert r in table.values(), r
        assert status_roundtrip(proto, "FAULT", r)["fallback_reason"] == r.raw
        assert table[r.raw] == r


def test_every_core_reason_maps_into_the_table(proto: Protocol) -> None:
    """The pure core's :class:`Reason` (no protocol there) meets the DBC in the daemon."""
    table = set(proto.message("ControllerStatus").signal("fallback_reason").choices.values())
    assert tick.reason_name(Reason.GUIDING) is FallbackReason.NONE
    for r in Reason:
        assert tick.reason_name(r) in table
        if r is not Reason.GUIDING:
            assert tick.reason_name(r).value == r.name


def test_every_mode_encodes(proto: Protocol) -> None:
    table = proto.message("ControllerStatus").signal("mode").choices
    assert Mode is ControllerMode and {m.value for m in Mode} == set(table.values())
    for m in Mode:
        assert (
            status_roundtrip(proto, m, "NONE")["mode"]
            == m.raw
            == proto.enum("ControllerStatus", "mode")[m.value]
        )


def test_node_ids_and_commands_are_the_dbc_s(proto: Protocol) -> None:
    for name, node_id in proto.nodes.items():
        assert Node[name].raw == node_id and proto.heartbeat(name).signal("node_id").choices == {
            node_id: name
        }
    assert Node.ALL.raw == 0  # NodeCommand to every node
    assert proto.enum("NodeCommand", "command")["CLEAR_FAULTS"] == NodeCommandCode.CLEAR_FAULTS.raw
    assert {0, Node.PC.raw} == tick.RESET_TARGETS  # CLEAR_FAULTS to all, or to walkerd


def test_the_generated_enums_are_the_dbc_tables(proto: Protocol) -> None:
    for (message, signal), enum in SIGNALS.items():
        choices = proto.message(message).signal(signal).choices
        assert {enum(label).raw: label for label in choices.values()} == dict(choices)
        assert all(enum.from_raw(raw) == label for raw, label in choices.items())
    with pytest.raises(ValueError, match="not a raw value"):
        BrakeMode.from_raw(99)


@pytest.mark.parametrize("key", sorted(SIGNALS))
def test_a_member_encodes_as_its_label_and_its_raw_value(proto: Protocol, key) -> None:
    """The codec takes a member, its plain label or its raw value: the same bytes."""
    message, signal = key
    msg = proto.message(message)
    codec = MessageCodec(msg)
    counter = 0 if msg.protected else None
    for member in SIGNALS[key]:
        if member.raw not in msg.signal(signal).choices:
            continue  # a union table: another message's value
        frames = {
            codec.encode(some_signals(msg, **{signal: v}), counter)
            for v in (member, str(member.value), member.raw)
        }
        assert len(frames) == 1, member


# -- the tick, run over fault cases -------------------------------------------------------------


class Bus:
    """The nodes' frames through the real codec and receiver (no plant: the walker at rest)."""

    def __init__(self, proto: Protocol) -> None:
        self.proto, self.tx, self.rx = proto, E2ESender(proto), Receiver(proto, node="PC")

    def frame(self, name: str, t: float, **values: object) -> Frame:
        base = {"force": 10.0, "valid": 1} if name == "HandleForce" else {}
        msg = self.proto.message(name)
        out = self.tx.encode(name, some_signals(msg, **{**base, **values}))
        return self.rx.decode(out.arbitration_id, out.data, timestamp=t)

    def raw(self, name: str, t: float, data: bytes) -> Frame:
        return self.rx.decode(self.proto.message(name).frame_id, data, timestamp=t)

    def inputs(self, t: float, skip: Iterable[str] = (), **brake: object) -> tuple[Frame, ...]:
        frames = [self.frame(n, t) for n in ("EncoderData", "HandleForce") if n not in skip]
        if "BrakeStatus" not in skip:
            frames.append(self.frame("BrakeStatus", t, mode="DAMP", **brake))
        return tuple(frames)


def fake_guide(K: tuple[float, float], reason: Reason, replanned: bool = False):
    def guide(gs, t, state, F, replan, pl, path, sigma=0.0):
        mode = GuidanceMode.GUIDE if reason is Reason.GUIDING else GuidanceMode.DAMP
        return gs, GuidanceCommand(K[0], K[1], mode, reason, 0, 0.5, None, replanned)

    return guide


def zero_cost(fn):
    return fn(), 0.0


def run(env: Env, s: DaemonState, inputs: Iterable[TickInput], meter=zero_cost) -> list[TickOutput]:
    outs = []
    for inp in inputs:
        s, out = tick.step(s, inp, env, meter)
        outs.append(out)
    return outs


def fault_cases(env: Env, proto: Protocol) -> Iterable[list[TickOutput]]:
    """The tick's outputs over each fault the daemon handles, from a started walker."""
    cfg = env.cfg
    bus = Bus(proto)
    yield run(env, DaemonState(), [TickInput(0.0)])  # STARTING
    s, out = tick.step(DaemonState(), TickInput(0.0, bus.inputs(0.0)), env, zero_cost)
    assert out.mode is Mode.STANDBY
    # Each case starts from ``s``, the bus's counters running on through them all: its
    # encoder counter's pace (:func:`tick.keep_pace`) starts afresh in each, as at a start.
    s = replace(s, paces={})
    ticks = [k * TICK for k in range(1, 10)]
    for name in INPUTS:  # each input silent: its timeout
        yield run(env, s, [TickInput(t, bus.inputs(t, skip=(name,))) for t in ticks])
    msg = proto.message("HandleForce")
    codec = MessageCodec(msg)
    corrupt = bytearray(codec.encode(some_signals(msg, force=10.0), 5))
    corrupt[0] ^= 0xFF  # the E2E CRC
    raw = {**codec.raw(some_signals(msg)), "force": out_of_range_raw(msg.signal("force"))}
    frames = [
        bus.raw("HandleForce", 1.1, bytes(corrupt)),  # CRC_ERROR
        bus.raw("HandleForce", 1.1, codec.pack(raw, 3)),  # OUT_OF_RANGE
        bus.frame("HandleForce", 1.1, valid=0),  # SENSOR_INVALID
        bus.frame("HandleForce", 1.1)._replace(signals={"force": math.nan}),  # NON_FINITE_INPUT
        bus.frame("BrakeStatus", 1.1, mode="DAMP", fault_servo_r=1),
        bus.frame("BrakeStatus", 1.1, mode="DAMP", fallback_active=1),
        bus.frame("EncoderData", 1.1)._replace(status=FrameStatus.SKIPPED, lost=99),  # E2E_ERROR
    ]
    for fr in frames:
        yield run(env, s, [TickInput(0.01, (fr,))])
    jump = bus.frame("EncoderData", 0.01, counts_r=2**22)  # IMPLAUSIBLE_MOTION
    yield run(env, s, [TickInput(0.01, (jump,))])
    enc = proto.message("EncoderData")
    genuine = bus.frame("EncoderData", 0.01)
    forged = MessageCodec(enc).encode(some_signals(enc, counts_r=5), genuine.counter)
    twin = bus.raw("EncoderData", 0.01, forged)  # REPEATED, other bytes: DUPLICATE_SENDER
    yield run(env, s, [TickInput(0.01, (genuine, twin))])
    clear = bus.frame("NodeCommand", 0.01, target_node="PC", command="CLEAR_FAULTS")
    yield run(env, s, [TickInput(0.01, (clear,))])  # only the PC sends it: FOREIGN_CONTROLLER
    release = [k * TICK for k in range(1, 20)]  # BrakeStatus RELEASE, DAMP sent: BRAKE_MISMATCH
    brake = [bus.frame("BrakeStatus", t, mode="RELEASE", torque_r=0, torque_l=0) for t in release]
    yield run(env, s, [TickInput(t, (fr,)) for t, fr in zip(release, brake, strict=True)])
    pushes = []  # the right wheel turns, the left stands, under a push: WHEEL_STUCK
    for k in range(1, 200):
        t = k * TICK
        right = int(enc.signal("counts_r").minimum) + 30 * k
        pushes.append(TickInput(t, (bus.frame("EncoderData", t, counts_r=right),)))
    yield run(env, s, pushes)
    guiding = replace(s, guidance=replace(s.guidance, route=((5.0, 0.0, 0.0),)))
    for r in Reason:  # the core's reasons, through the guidance step
        e = replace(env, guide=fake_guide((0.1, 0.1), r))
        yield run(e, guiding, [TickInput(0.01, bus.inputs(0.01))])
    yield run(replace(env, guide=fake_guide((math.nan, 0.0), Reason.GUIDING)), s, [TickInput(0.01)])
    yield run(replace(env, guide=lambda *a: 1 / 0), s, [TickInput(0.01)])
    slow = cfg.daemon.replan_budget_s * 2
    e = replace(env, guide=fake_guide((0.1, 0.1), Reason.GUIDING, replanned=True))
    yield run(e, s, [TickInput(0.01)], meter=lambda fn: (fn(), slow))


def test_the_tick_over_fault_cases_gives_only_encodable_reasons(
    cfg: WalkerConfig, proto: Protocol
) -> None:
    """Every output's mode and reason go into ControllerStatus, its brake mode into
    BrakeCommand, and come back as the same raw values; the reasons seen are those that
    :func:`tick_reasons` enumerates."""
    env = Env.build(cfg, proto)
    tx, brake = E2ESender(proto), Receiver(proto, node="BRAKE")
    emitted: set[FallbackReason] = set()
    for outs in fault_cases(env, proto):
        for out in outs:
            emitted |= {out.reason, *out.faults}
            assert isinstance(out.reason, FallbackReason) and isinstance(out.brake_mode, BrakeMode)
            fields = status_roundtrip(proto, out.mode, out.reason)
            assert (fields["mode"], fields["fallback_reason"]) == (out.mode.raw, out.reason.raw)
            cmd = {"mode": out.brake_mode, "K_r": out.K_r, "K_l": out.K_l, "torque_limit": 1.0}
            fid, data = tx.encode("BrakeCommand", cmd)
            assert brake.decode(fid, data, timestamp=out.t).signals["mode"] == out.brake_mode.raw
    assert emitted == tick_reasons()
    assert all(isinstance(r, ValueTable) for r in emitted)
