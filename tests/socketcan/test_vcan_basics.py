"""python-can's socketcan interface over a real vcan link: frames, kernel filters, candump.

These prove the SocketCAN set-up itself (the guest of tools/vcan_vm or a host with vcan)
before the daemon's tests rely on it.
"""

from __future__ import annotations

import socket
import struct
import time

import can

from firmware_protocol import E2ESender, FrameStatus, Receiver, load
from walkerd.io.bus import CanPort, open_bus

SOL_CAN_RAW = getattr(socket, "SOL_CAN_RAW", 101)
CAN_RAW_FILTER = getattr(socket, "CAN_RAW_FILTER", 1)
CAN_EFF_FLAG = 0x80000000
CAN_ERR_BUSOFF = 0x040  # error class bit of linux/can/error.h


def pc_receive_ids() -> set[int]:
    """The ids the PC node receives, from the DBC."""
    return {m.frame_id for m in load().messages if "PC" in m.receivers}


def recv_all(bus: can.BusABC, quiet: float = 0.5, limit: float = 20.0) -> list[can.Message]:
    """Every frame until ``quiet`` s pass without one (at most ``limit`` s)."""
    out: list[can.Message] = []
    end = time.monotonic() + limit
    while time.monotonic() < end:
        msg = bus.recv(timeout=quiet)
        if msg is None:
            break
        out.append(msg)
    return out


def test_frames_cross_the_link(vcan: str) -> None:
    with open_bus("socketcan", vcan) as tx, open_bus("socketcan", vcan) as rx:
        sent = [
            can.Message(arbitration_id=0x100 + i, data=bytes([i] * (i % 9)), is_extended_id=False)
            for i in range(50)
        ]
        for msg in sent:
            tx.send(msg, timeout=1.0)
        got = recv_all(rx)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
    assert all(m.channel == vcan and not m.is_error_frame for m in got)


def test_kernel_filters_admit_only_the_protocol_ids(vcan: str) -> None:
    wanted = pc_receive_ids()
    assert wanted, "the DBC names messages the PC receives"
    with (
        open_bus("socketcan", vcan, receive_ids=wanted) as filtered,
        open_bus("socketcan", vcan) as tx,
    ):
        # The filters are the kernel's: python-can does no software filtering on top, and
        # the socket's own CAN_RAW_FILTER option holds exactly the protocol's ids.
        assert filtered._is_filtered
        raw = filtered.socket.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, 8 * 64)
        pairs = [struct.unpack_from("=II", raw, i) for i in range(0, len(raw), 8)]
        assert {cid for cid, _ in pairs} == wanted
        assert all(mask == CAN_EFF_FLAG | 0x7FF for _, mask in pairs)

        for cid in range(0x800):  # every standard id once
            tx.send(
                can.Message(arbitration_id=cid, data=b"\x01", is_extended_id=False), timeout=1.0
            )
        for cid in sorted(wanted):  # the same ids as extended frames
            tx.send(can.Message(arbitration_id=cid, data=b"\x02", is_extended_id=True), timeout=1.0)

        seen: list[can.Message] = []
        while (item := filtered._recv_internal(timeout=0.5))[0] is not None:
            seen.append(item[0])  # below python-can's filtering
    assert sorted(m.arbitration_id for m in seen) == sorted(wanted)
    assert not any(m.is_extended_id for m in seen)


def test_canport_over_socketcan(vcan: str) -> None:
    """walkerd's adapter: non-blocking drain and send on a real socket."""
    with open_bus("socketcan", vcan, receive_ids={0x110}) as a, open_bus("socketcan", vcan) as b:
        port, peer = CanPort(a), CanPort(b)
        assert port.drain() == []
        for i in range(10):
            assert peer.send(0x110, bytes([i]) * 8)
            assert peer.send(0x111, bytes([i]) * 8)  # filtered out by the kernel
        time.sleep(0.2)
        frames = port.drain()
    assert [f.frame_id for f in frames] == [0x110] * 10
    assert [f.data[0] for f in frames] == list(range(10))
    assert port.send_errors == 0 and peer.send_errors == 0


def test_candump_log_decodes_with_the_protocol(vcan: str, candump) -> None:
    proto = load()
    tx = E2ESender(proto)
    dump = candump()
    sent = []
    with open_bus("socketcan", vcan) as bus:
        for i in range(30):
            frames = [
                tx.encode(
                    "BrakeCommand",
                    {"mode": "GUIDE", "K_r": 0.01 * i, "K_l": 0.02 * i, "torque_limit": 6.0},
                ),
                tx.encode(
                    "EncoderData",
                    {"fault_r": 0, "fault_l": 0, "counts_r": 40 * i, "counts_l": -40 * i},
                ),
                tx.encode("HandleForce", {"valid": 1, "saturated": 0, "force": 10.0}),
            ]
            if i % 10 == 0:
                frames.append(tx.encode("Heartbeat_PC", {"node_id": 1, "state": "OPERATIONAL"}))
            for f in frames:
                bus.send(
                    can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False),
                    timeout=1.0,
                )
                sent.append(f)
    logged = dump.stop()
    assert dump.path.read_text().startswith("(")  # candump -L's own format
    assert [(m.can_id, m.data) for m in logged] == [(f.arbitration_id, f.data) for f in sent]

    rx = Receiver(proto, node="PC")
    decoded = [rx.decode(m.can_id, m.data, m.timestamp, m.is_extended_id) for m in logged]
    assert all(d.status is FrameStatus.OK for d in decoded)
    brakes = [d for d in decoded if d.name == "BrakeCommand"]
    assert len(brakes) == 30
    assert [round(d.signals["K_l"], 4) for d in brakes] == [round(0.02 * i, 4) for i in range(30)]
    assert [d.signals["counts_l"] for d in decoded if d.name == "EncoderData"] == [
        -40 * i for i in range(30)
    ]
    assert [m.timestamp for m in logged] == sorted(m.timestamp for m in logged)


def test_error_frames_loop_back_on_vcan(vcan: str, candump) -> None:
    """An error frame sent from user space (here: bus-off) reaches the other sockets.

    So the daemon's error-frame handling can be shown on vcan itself; the kernel's receive
    filters do not stop error frames (they follow the socket's error mask instead).
    """
    dump = candump("errors.log", errors=True)
    with (
        open_bus("socketcan", vcan, receive_ids=pc_receive_ids()) as rx,
        open_bus("socketcan", vcan) as tx,
    ):
        tx.send(
            can.Message(
                arbitration_id=CAN_ERR_BUSOFF,
                is_error_frame=True,
                is_extended_id=False,
                data=bytes(8),
            ),
            timeout=1.0,
        )
        got = recv_all(rx)
    logged = dump.stop()
    assert [(m.is_error_frame, m.arbitration_id) for m in got] == [(True, CAN_ERR_BUSOFF)]
    assert [(m.is_error_frame, m.can_id) for m in logged] == [(True, CAN_ERR_BUSOFF)]
