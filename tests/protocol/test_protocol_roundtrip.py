"""Property tests for every message: round trip, cantools agreement, classification."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from protocol_strategies import invalid_raw, message_values, narrow_signals, within_one_step
from testkit import PROTO

from firmware_protocol import (
    E2ESender,
    EncodeError,
    FrameStatus,
    MessageCodec,
    Protocol,
    Receiver,
    encode,
)

MESSAGES = [m.name for m in PROTO.messages]
PROTECTED = [m.name for m in PROTO.messages if m.protected]
SETTINGS = settings(max_examples=60, deadline=None)


@pytest.mark.parametrize("name", MESSAGES)
@SETTINGS
@given(data=st.data())
def test_roundtrip_within_one_step(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    values = data.draw(message_values(m))
    counter = data.draw(st.integers(0, 14)) if m.protected else None
    frame_bytes = encode(name, values, counter)
    assert len(frame_bytes) == m.length
    frame = Receiver(PROTO).decode(m.frame_id, frame_bytes)
    assert frame.status is FrameStatus.OK and frame.name == name and frame.counter == counter
    assert frame.signals.keys() == values.keys()
    for s in m.payload_signals:
        got, want = frame.signals[s.name], values[s.name]
        if s.is_integer:
            assert got == want and isinstance(got, int)
        else:
            assert within_one_step(s, got, want), (s.name, got, want)


@pytest.mark.parametrize("name", MESSAGES)
@SETTINGS
@given(data=st.data())
def test_codec_agrees_with_cantools(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    cm = PROTO.database.get_message_by_name(name)
    values = data.draw(message_values(m))
    counter = data.draw(st.integers(0, 14)) if m.protected else None
    ours = encode(name, values, counter)
    theirs = PROTO.database.decode_message(m.frame_id, ours, decode_choices=False)
    decoded, bad = MessageCodec(m).decode(ours)
    assert bad is None
    for k, v in decoded.items():
        # cantools' value of a logarithmic signal is the DBC's: the logarithm
        want = 2.0 ** theirs[k] if m.signal(k).log2 else theirs[k]
        assert math.isclose(want, v, rel_tol=1e-12, abs_tol=1e-12), k
    # cantools packs our physical values (and the E2E bytes we computed) to the same bytes
    assert cm.encode(theirs, scaling=True, strict=True) == ours


@pytest.mark.parametrize("name", [n for n in PROTECTED if narrow_signals(PROTO.message(n))])
@SETTINGS
@given(data=st.data())
def test_out_of_range_is_classified(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    codec = MessageCodec(m)
    raw = codec.raw(data.draw(message_values(m)))
    s = data.draw(st.sampled_from(narrow_signals(m)))
    raw[s.name] = data.draw(invalid_raw(s))
    frame = Receiver(PROTO).decode(m.frame_id, codec.pack(raw, 0))
    assert frame.status is FrameStatus.OUT_OF_RANGE and frame.detail == s.name
    assert frame.signals == {} and not frame.fresh
    if not s.choices:  # cantools' own range check (min/max only) agrees
        phys = PROTO.database.decode_message(m.frame_id, codec.pack(raw, 0), decode_choices=False)
        value = 2.0 ** phys[s.name] if s.log2 else phys[s.name]
        assert not s.minimum <= value <= s.maximum


@pytest.mark.parametrize("name", MESSAGES)
@SETTINGS
@given(data=st.data())
def test_encode_rejects_out_of_range(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    values = data.draw(message_values(m))
    s = data.draw(st.sampled_from(m.payload_signals))
    bad = data.draw(
        st.one_of(
            st.floats(max_value=s.minimum, exclude_max=True, allow_nan=False),
            st.floats(min_value=s.maximum, exclude_min=True, allow_nan=False),
            st.sampled_from([math.nan, math.inf, -math.inf]),
        )
    )
    with pytest.raises(EncodeError):
        encode(name, {**values, s.name: bad}, 0 if m.protected else None)


@pytest.mark.parametrize("name", MESSAGES)
@SETTINGS
@given(data=st.data())
def test_wrong_length_is_classified(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    good = encode(name, data.draw(message_values(m)), 0 if m.protected else None)
    n = data.draw(st.integers(0, 64).filter(lambda k: k != m.length))
    wrong = (good * 9)[:n]
    frame = Receiver(PROTO).decode(m.frame_id, wrong)
    assert frame.status is FrameStatus.WRONG_LENGTH and frame.signals == {}


@pytest.mark.parametrize("name", PROTECTED)
@SETTINGS
@given(data=st.data())
def test_any_single_bit_flip_is_a_crc_error(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    good = bytearray(encode(name, data.draw(message_values(m)), data.draw(st.integers(0, 14))))
    bit = data.draw(st.integers(0, 8 * m.length - 1))
    good[bit // 8] ^= 1 << (bit % 8)
    frame = Receiver(PROTO).decode(m.frame_id, good)
    assert frame.status is FrameStatus.CRC_ERROR and frame.signals == {} and frame.counter is None


@pytest.mark.parametrize("name", PROTECTED)
@SETTINGS
@given(data=st.data())
def test_counter_sequence_is_classified(name: str, data: st.DataObject) -> None:
    m = PROTO.message(name)
    values = data.draw(message_values(m))
    steps = data.draw(st.lists(st.integers(0, 14), min_size=1, max_size=20))
    rx = Receiver(PROTO)
    counter = data.draw(st.integers(0, 14))
    first = rx.decode(m.frame_id, encode(name, values, counter))
    assert first.status is FrameStatus.OK and first.lost == 0
    lost_total = 0
    for step in steps:
        counter = (counter + step) % 15
        frame = rx.decode(m.frame_id, encode(name, values, counter))
        assert frame.counter == counter
        if step == 0:
            assert frame.status is FrameStatus.REPEATED and frame.signals == {}
        elif step == 1:
            assert frame.status is FrameStatus.OK and frame.lost == 0 and frame.signals
        else:
            assert frame.status is FrameStatus.SKIPPED and frame.lost == step - 1
            assert frame.fresh and frame.signals
            lost_total += step - 1
    stats = rx.stats()[name]
    assert stats.lost == lost_total
    assert sum(stats.counts.values()) == len(steps) + 1
    assert stats.counts[FrameStatus.REPEATED] == steps.count(0)


def test_counter_15_with_valid_crc_is_out_of_range(proto: Protocol) -> None:
    m = proto.message("BrakeCommand")
    from firmware_protocol.e2e import p11_crc

    frame = bytearray(encode("BrakeCommand", {"mode": 1, "K_r": 1, "K_l": 1, "torque_limit": 5}, 3))
    frame[1] |= 0x0F
    frame[0] = p11_crc(frame, m.e2e_data_id)
    got = Receiver(proto).decode(m.frame_id, frame)
    assert got.status is FrameStatus.OUT_OF_RANGE and got.detail == "e2e_counter"


def test_frame_of_another_message_fails_crc(proto: Protocol) -> None:
    tx = E2ESender(proto)
    hb = tx.encode("Heartbeat_BRAKE", {"node_id": 4, "state": "OPERATIONAL"})
    for other in ("Heartbeat_PC", "HandleForce", "NodeCommand"):
        frame = Receiver(proto).decode(proto.message(other).frame_id, hb.data)
        assert frame.status is FrameStatus.CRC_ERROR, other


def test_encode_input_errors(proto: Protocol) -> None:
    ok = {"mode": "GUIDE", "K_r": 1.0, "K_l": 2.0, "torque_limit": 5.0}
    assert encode("BrakeCommand", ok, 0) == encode("BrakeCommand", {**ok, "mode": 1}, 0)
    for bad in (
        {k: v for k, v in ok.items() if k != "K_l"},
        {**ok, "K_x": 1.0},
        {**ok, "mode": "FLY"},
        {**ok, "mode": 7},
        {**ok, "K_r": "fast"},
        {**ok, "e2e_counter": 1},
    ):
        with pytest.raises(EncodeError):
            encode("BrakeCommand", bad, 0)
    with pytest.raises(EncodeError):
        encode("BrakeCommand", ok)  # protected message needs a counter
    with pytest.raises(EncodeError):
        encode(
            "ControllerStatus",
            {
                "mode": 1,
                "fallback_reason": 0,
                "passive_valid": 0,
                "pose_uncertain": 0,
                "speed_limiting": 0,
                "waypoint_index": 0,
                "passive_index": 0,
            },
            3,
        )
