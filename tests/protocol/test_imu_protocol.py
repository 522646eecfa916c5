"""ImuData and the two new nodes on the wire: the yaw rate's range and resolution, its
validity flags, the heartbeats and NodeCommand targets of IMU and LOCALISER, their place in
the id priority scheme, and the bus load with them. The generic round trip, E2E, fuzz and
C cross-checks of tests/protocol run over these messages as over every message."""

from __future__ import annotations

import pytest

from firmware_protocol import E2ESender, FrameStatus, MessageCodec, Node, Protocol, Receiver
from firmware_protocol.busload import bus_load, message_loads
from walkerd.daemon.env import pc_sent

SENSOR_LOAD_LIMIT = 0.15
"""The load the gyro and the localiser may bring the bus to, at 500 kbit/s, worst case."""


@pytest.mark.parametrize("rate", [-3.2, -3.0, -1e-4, 0.0, 1e-4, 0.12345, 3.0, 3.2])
def test_yaw_rate_round_trip(proto: Protocol, rate: float) -> None:
    fid, data = E2ESender(proto).encode("ImuData", {"valid": 1, "saturated": 0, "yaw_rate": rate})
    f = Receiver(proto).decode(fid, data)
    assert f.status is FrameStatus.OK and len(data) == 4
    assert f.signals["yaw_rate"] == pytest.approx(rate, abs=0.5e-4 + 1e-12)
    assert (f.signals["valid"], f.signals["saturated"]) == (1, 0)


def test_yaw_rate_patterns_outside_the_range(proto: Protocol) -> None:
    """The gyro's raw values beyond +-3.2 rad/s are OUT_OF_RANGE (a NaN's pattern too)."""
    m = proto.message("ImuData")
    codec = MessageCodec(m)
    for raw in (32001, 32767, -32001, -32768):
        r = {**codec.raw({"valid": 1, "saturated": 0, "yaw_rate": 0.0}), "yaw_rate": raw}
        f = Receiver(proto).decode(m.frame_id, codec.pack(r, 0))
        assert (f.status, f.detail) == (FrameStatus.OUT_OF_RANGE, "yaw_rate")


def test_new_nodes_heartbeats_and_targets(proto: Protocol) -> None:
    assert (Node.IMU.raw, Node.LOCALISER.raw) == (6, 7)
    for node in ("IMU", "LOCALISER"):
        hb = proto.heartbeat(node)
        assert hb.name == f"Heartbeat_{node}" and hb.frame_id == 0x700 + proto.nodes[node]
        assert hb.protected and hb.period_s == 0.1 and hb.timeout_s == 0.3
        assert node in proto.message("NodeCommand").receivers
        assert node in proto.message("Heartbeat_PC").receivers
    assert proto.message("ImuData").senders == ("IMU",)
    assert proto.message("PoseFix").senders == ("LOCALISER",)
    # Inputs to walkerd, not its own frames: never a second controller (FOREIGN_CONTROLLER).
    new = {"ImuData", "PoseFix", "Heartbeat_IMU", "Heartbeat_LOCALISER"}
    assert new.isdisjoint(pc_sent(proto))
    assert all("PC" in proto.message(n).receivers for n in new)


def test_ids_follow_the_priority_scheme(proto: Protocol) -> None:
    """The gyro among the sensor inputs (after EncoderData, before HandleForce), the pose fix
    below the brake and sensor traffic, after GoalCommand."""
    fid = {m.name: m.frame_id for m in proto.messages}
    assert fid["EncoderData"] < fid["ImuData"] < fid["HandleForce"] < fid["BrakeStatus"]
    assert fid["GoalCommand"] < fid["PoseFix"] < fid["ControllerStatus"]


def test_bus_load_with_the_gyro_and_localiser(proto: Protocol) -> None:
    loads = {x.name: x for x in message_loads(proto)}
    assert loads["ImuData"].frames_per_s == 100 and loads["PoseFix"].frames_per_s == 1
    assert bus_load(proto, 500_000) < SENSOR_LOAD_LIMIT
