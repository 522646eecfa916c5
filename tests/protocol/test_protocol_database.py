"""The DBC: required messages and signals, periods, timeouts, E2E and node-id consistency."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from firmware_protocol import DBC_PATH, Protocol, ProtocolError
from firmware_protocol.e2e import p11_crc

DAEMON_SIGNALS = {
    "EncoderData": {"counts_r", "counts_l", "fault_r", "fault_l"},
    "HandleForce": {"force", "valid", "saturated"},
    "BrakeCommand": {"K_r", "K_l", "mode", "torque_limit"},
    "BrakeStatus": {"torque_r", "torque_l", "fallback_active", "fallback_reason", "mode"},
    "ControllerStatus": {
        "mode",
        "waypoint_index",
        "passive_index",
        "passive_valid",
        "pose_uncertain",
        "speed_limiting",
        "fallback_reason",
    },
    "GoalCommand": {"x", "y", "theta"},
    "NodeCommand": {"target_node", "command"},
    "ImuData": {"yaw_rate", "valid", "saturated"},
    "PoseFix": {"x", "y", "theta", "sigma_xy", "sigma_theta"},
}


def test_daemon_signals_present(proto: Protocol) -> None:
    for name, signals in DAEMON_SIGNALS.items():
        assert signals <= {s.name for s in proto.message(name).payload_signals}, name


def test_periods_and_timeouts_from_dbc(proto: Protocol) -> None:
    expected_period = {
        "EncoderData": 0.01,
        "HandleForce": 0.01,
        "BrakeCommand": 0.01,
        "BrakeStatus": 0.02,
        "ControllerStatus": 0.1,
        "ImuData": 0.01,
    }
    for name, period in expected_period.items():
        m = proto.message(name)
        assert m.cycle_time == pytest.approx(period)
        assert m.cycle_time is not None and m.timeout is not None
        assert m.timeout >= 2 * m.cycle_time
    assert proto.message("BrakeCommand").timeout == pytest.approx(0.05)
    assert proto.message("ImuData").timeout == pytest.approx(0.05)
    for node in proto.nodes:
        hb = proto.heartbeat(node)
        assert hb.cycle_time == pytest.approx(0.1) and hb.timeout == pytest.approx(0.3)
    for name in ("GoalCommand", "NodeCommand"):
        m = proto.message(name)
        assert m.send_type == "Event" and m.cycle_time is None and m.timeout is None
    # Sent while the localiser has a fix: a nominal period, no timeout (never a fault).
    fix = proto.message("PoseFix")
    assert fix.send_type == "CyclicIfActive" and fix.period_s == pytest.approx(1.0)
    assert fix.timeout is None
    with pytest.raises(ProtocolError, match="cyclic-if-active"):
        fix.timeout_s  # noqa: B018
    # cantools reads the same period attribute
    for m in proto.messages:
        ct = proto.database.get_message_by_name(m.name).cycle_time
        assert (ct or None) == (None if m.cycle_time is None else round(m.cycle_time * 1000))


def test_every_safety_relevant_message_is_protected(proto: Protocol) -> None:
    unprotected = {m.name for m in proto.messages if not m.protected}
    assert unprotected == {"ControllerStatus"}


def test_heartbeats_follow_node_ids(proto: Protocol) -> None:
    assert proto.nodes == {
        "PC": 1,
        "ENCODER": 2,
        "FORCE": 3,
        "BRAKE": 4,
        "HMI": 5,
        "IMU": 6,
        "LOCALISER": 7,
    }
    targets = proto.message("NodeCommand").signal("target_node").choices
    assert {v: k for k, v in targets.items() if k} == dict(proto.nodes)
    for node, node_id in proto.nodes.items():
        hb = proto.heartbeat(node)
        assert hb.frame_id == 0x700 + node_id and hb.senders == (node,)
        nid = hb.signal("node_id")
        assert (nid.raw_min, nid.raw_max) == (node_id, node_id)
        assert dict(nid.choices) == {node_id: node}
        state = proto.enum(hb.name, "state")
        assert (state.BOOT_UP, state.STOPPED, state.OPERATIONAL, state.PRE_OPERATIONAL) == (
            0,
            4,
            5,
            127,
        )  # CANopen NMT heartbeat states


def test_resolutions_and_ranges(proto: Protocol) -> None:
    cmd = proto.message("BrakeCommand")
    for k in ("K_r", "K_l"):
        s = cmd.signal(k)
        assert s.scale <= 1e-4 and s.minimum == 0 and s.maximum >= 10
        assert s.unit == "N.m.s/rad"
    force = proto.message("HandleForce").signal("force")
    assert force.scale == pytest.approx(0.01) and force.minimum <= -100 and force.maximum >= 100
    enc = proto.message("EncoderData")
    assert enc.signal("counts_r").attributes["CountsPerRev"] == 4096
    assert enc.signal("counts_r").length == enc.signal("counts_l").length == 24


def test_gyro_and_pose_fix_resolutions_and_ranges(proto: Protocol) -> None:
    """What the brief asks of ImuData and PoseFix, and one 8-byte PoseFix frame."""
    yaw = proto.message("ImuData").signal("yaw_rate")
    assert yaw.unit == "rad/s" and yaw.scale <= 1e-4 and yaw.minimum <= -3 and yaw.maximum >= 3
    fix = proto.message("PoseFix")
    assert fix.length == 8 and fix.senders == ("LOCALISER",) and fix.receivers == ("PC",)
    for k in ("x", "y"):
        s = fix.signal(k)
        assert s.unit == "m" and s.minimum <= -1000 and s.maximum >= 1000 and s.scale <= 0.02
    theta = fix.signal("theta")
    assert theta.unit == "rad" and theta.minimum <= -math.pi and theta.maximum >= math.pi
    assert theta.scale <= 2 * math.pi / 1000
    sxy, sth = fix.signal("sigma_xy"), fix.signal("sigma_theta")
    assert sxy.log2 and sxy.unit == "m" and sxy.minimum <= 0.001 and sxy.maximum >= 2.0
    assert sth.log2 and sth.unit == "rad" and sth.maximum >= 0.5
    for s in (sxy, sth):  # a logarithmic scale: each raw step multiplies by 2^scale
        assert s.physical(s.raw_min) == s.minimum and s.physical(s.raw_max) == s.maximum
        assert s.physical(1) / s.physical(0) == pytest.approx(2.0**s.scale)
        assert 2.0**s.scale < 1.7
    # The C codec rounds (scale) without clamping: a range end must encode to the raw end.
    for m in proto.messages:
        for s in m.payload_signals:
            if not (s.choices or s.log2 or s.is_integer):
                assert round(s.maximum / s.scale) <= s.raw_max, (m.name, s.name)
                assert round(s.minimum / s.scale) >= s.raw_min, (m.name, s.name)
    assert sum(s.length for s in fix.signals) == 64


def test_enums_from_val_tables(proto: Protocol) -> None:
    mode = proto.enum("BrakeCommand", "mode")
    assert [m.name for m in mode] == ["RELEASE", "GUIDE", "DAMP", "HOLD"]
    assert proto.enum("BrakeCommand", "mode") is mode
    assert proto.enum("ControllerStatus", "fallback_reason").NONE == 0
    with pytest.raises(KeyError):
        proto.enum("BrakeCommand", "K_r")


def test_counts_delta_wraps(proto: Protocol) -> None:
    s = proto.message("EncoderData").signal("counts_r")
    top = (1 << 23) - 1
    assert s.delta(-(1 << 23), top) == 1
    assert s.delta(top, -(1 << 23)) == -1
    assert s.delta(1000, -1000) == 2000


def test_lookup(proto: Protocol) -> None:
    assert proto.message(0x100) is proto.message("BrakeCommand")
    assert proto.get(0x7FF) is None
    assert len({m.frame_id for m in proto.messages}) == len(proto.messages)


def test_fault_flags_are_the_one_bit_fault_signals(proto: Protocol) -> None:
    """A node's fault flags (what walkerd and the calibration read as "the node reports a
    fault") are its one-bit unsigned ``fault_*`` signals, none of the E2E header or the other
    signals: a flag added to the DBC is checked without another list to edit."""
    for m in proto.messages:
        flags = m.fault_flags
        names = [s.name for s in m.signals]
        assert set(flags) == {n for n in names if n.startswith("fault_")}
        assert list(flags) == [n for n in names if n in flags]  # (start-bit order)
        for f in flags:
            sig = m.signal(f)
            assert (sig.length, sig.signed, sig.minimum, sig.maximum) == (1, False, 0, 1)
    # The brake node's contract (a flag renamed or dropped would go unchecked by walkerd):
    assert proto.message("BrakeStatus").fault_flags == (
        "fault_servo_r",
        "fault_servo_l",
        "fault_overcurrent",
        "fault_overtemperature",
        "fault_undervoltage",
        "fault_position_sensor",
    )
    assert proto.message("EncoderData").fault_flags == ("fault_r", "fault_l")


def test_data_ids_never_collide(proto: Protocol) -> None:
    # CRC is affine in the data, so distinct CRCs on zeros mean distinct CRCs for all data.
    protected = [m for m in proto.messages if m.e2e_data_id is not None]
    for a in protected:
        for b in protected:
            if a is not b and a.length == b.length:
                zero = bytes(a.length)
                assert p11_crc(zero, a.e2e_data_id) != p11_crc(zero, b.e2e_data_id)


def _broken(tmp_path: Path, old: str, new: str) -> Path:
    text = DBC_PATH.read_text()
    assert old in text
    path = tmp_path / "broken.dbc"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('BA_ "E2EDataID" BO_ 256 2561;', 'BA_ "E2EDataID" BO_ 256 2562;', "unique"),
        ('BA_ "GenMsgTimeoutTime" BO_ 256 50;', "", "timeout"),
        ("SG_ force : 16|16@1-", "SG_ force : 23|16@0-", "little-endian"),
        (
            'SG_ e2e_counter : 8|4@1+ (1,0) [0|14] "" BRAKE',
            'SG_ e2e_counter : 8|4@1+ (1,0) [0|15] "" BRAKE',
            "P11",
        ),
        ('BA_ "GenMsgCycleTime" BO_ 528 1000;', "", "cyclic-if-active"),
        (
            'BA_ "GenMsgCycleTime" BO_ 528 1000;',
            'BA_ "GenMsgCycleTime" BO_ 528 1000;\nBA_ "GenMsgTimeoutTime" BO_ 528 3000;',
            "no timeout",
        ),
        ('"log2(m)" PC', '"m" PC', "Log2Coded"),
    ],
)
def test_loader_rejects_broken_dbc(tmp_path: Path, old: str, new: str, message: str) -> None:
    with pytest.raises(ProtocolError, match=message):
        Protocol(_broken(tmp_path, old, new))
