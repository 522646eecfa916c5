"""Receiver and sender behaviour: timeouts, statistics, resets, unknown ids, counters."""

from __future__ import annotations

import pytest

from firmware_protocol import E2ESender, EncodeError, FrameStatus, Protocol, Receiver

FORCE = {"valid": 1, "saturated": 0, "force": 12.34}


def test_expired_follows_dbc_timeouts(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto, node="PC")
    watched = set(rx.expired(0.0))
    assert "HandleForce" in watched and "BrakeCommand" not in watched  # PC sends it
    assert "GoalCommand" not in watched  # event message: no timeout
    timeout = proto.message("HandleForce").timeout
    assert timeout is not None
    frame = tx.encode("HandleForce", FORCE)
    assert rx.decode(*frame, timestamp=10.0).fresh
    assert "HandleForce" not in rx.expired(10.0 + timeout)
    assert "HandleForce" in rx.expired(10.0 + timeout + 1e-3)
    brake_rx = Receiver(proto, node="BRAKE")
    assert "BrakeCommand" in brake_rx.expired(0.0)


def test_bad_frames_do_not_refresh(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto)
    fid, data = tx.encode("HandleForce", FORCE)
    rx.decode(fid, data, timestamp=1.0)
    bad = bytes([data[0] ^ 1]) + data[1:]
    assert rx.decode(fid, bad, timestamp=2.0).status is FrameStatus.CRC_ERROR
    assert rx.decode(fid, data, timestamp=2.0).status is FrameStatus.REPEATED
    assert "HandleForce" in rx.expired(1.0 + 0.031)


def test_discarded_frames_count_as_lost(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto)
    assert rx.decode(*tx.encode("HandleForce", FORCE)).status is FrameStatus.OK
    fid, data = tx.encode("HandleForce", FORCE)
    assert rx.decode(fid, data[:3]).status is FrameStatus.WRONG_LENGTH
    frame = rx.decode(*tx.encode("HandleForce", FORCE))
    assert frame.status is FrameStatus.SKIPPED and frame.lost == 1
    stats = rx.stats()["HandleForce"]
    assert stats.counts[FrameStatus.OK] == 1 and stats.counts[FrameStatus.SKIPPED] == 1
    assert stats.counts[FrameStatus.WRONG_LENGTH] == 1 and stats.lost == 1


def test_reset_resynchronises(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto)
    frame = tx.encode("HandleForce", FORCE)
    rx.decode(*frame)
    rx.reset("HandleForce")
    assert rx.decode(*frame).status is FrameStatus.OK
    rx.reset()
    assert rx.decode(*frame).status is FrameStatus.OK


def test_unknown_and_extended_ids(proto: Protocol) -> None:
    rx = Receiver(proto)
    got = rx.decode(0x7FF, b"\x00" * 8)
    assert got.status is FrameStatus.UNKNOWN_ID and got.name is None and got.signals == {}
    fid, data = E2ESender(proto).encode("HandleForce", FORCE)
    assert rx.decode(fid, data, is_extended_id=True).status is FrameStatus.UNKNOWN_ID
    assert rx.unknown == 2 and rx.last_unknown_id == fid


def test_unprotected_message_has_no_counter(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto)
    values = {
        "mode": "GUIDING",
        "fallback_reason": "NONE",
        "passive_valid": 1,
        "pose_uncertain": 1,
        "speed_limiting": 0,
        "waypoint_index": 7,
        "passive_index": 0.25,
    }
    for _ in range(2):
        frame = rx.decode(*tx.encode("ControllerStatus", values))
        assert frame.status is FrameStatus.OK and frame.counter is None
    assert frame.signals == {
        "mode": 2,
        "fallback_reason": 0,
        "passive_valid": 1,
        "pose_uncertain": 1,
        "speed_limiting": 0,
        "waypoint_index": 7,
        "passive_index": 0.25,
    }


def test_sender_counter_wraps_and_failed_encode_keeps_it(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto)
    seen = []
    for _ in range(31):
        frame = rx.decode(*tx.encode("HandleForce", FORCE))
        assert frame.status is FrameStatus.OK
        seen.append(frame.counter)
    assert seen[:16] == [*range(15), 0]
    before = tx.counter("HandleForce")
    with pytest.raises(EncodeError):
        tx.encode("HandleForce", {**FORCE, "force": 1e3})
    assert tx.counter("HandleForce") == before


def test_signal_types(proto: Protocol) -> None:
    tx, rx = E2ESender(proto), Receiver(proto)
    enc = rx.decode(
        *tx.encode("EncoderData", {"fault_r": 0, "fault_l": 1, "counts_r": -5, "counts_l": 8388607})
    )
    assert enc.signals == {"fault_r": 0, "fault_l": 1, "counts_r": -5, "counts_l": 8388607}
    assert all(isinstance(v, int) for v in enc.signals.values())
    force = rx.decode(*tx.encode("HandleForce", FORCE))
    assert isinstance(force.signals["force"], float)
    assert force.signals["force"] == pytest.approx(12.34, abs=0.005)
