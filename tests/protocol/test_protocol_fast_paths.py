"""The codec's, receiver's and CAN port's fast paths against straightforward references.

The references are the plain algorithms the fast paths replace (a loop over the signals'
:class:`SignalDef`, :func:`firmware_protocol.codec._raw` for every value,
:func:`p11_protect` on a bytearray, ``Frame(...)`` / ``RxFrame(...)``): results, statuses
and errors (type and message) must be identical for any input.
"""

from __future__ import annotations

import enum
import math
import random
import uuid
from collections.abc import Mapping

import pytest
from testkit import PROTO

from firmware_protocol import EncodeError, Frame, MessageCodec, Receiver
from firmware_protocol.codec import Value, _raw
from firmware_protocol.database import MessageDef
from firmware_protocol.e2e import MAX_COUNTER, p11_protect
from walkerd.io.bus import CanPort, RxFrame, open_bus

MESSAGES = [m.name for m in PROTO.messages]


def reference_decode(m: MessageDef, data: bytes) -> tuple[dict[str, Value], str | None]:
    """The payload decode as a loop over the DBC signals (the original algorithm)."""
    v = int.from_bytes(data, "little")
    out: dict[str, Value] = {}
    for s in m.payload_signals:
        r = (v >> s.start) & ((1 << s.length) - 1)
        if s.signed and r & (1 << (s.length - 1)):
            r -= 1 << s.length
        if s.choices:
            if r not in s.choices:
                return {}, s.name
        elif r < s.raw_min or r > s.raw_max:
            return {}, s.name
        out[s.name] = r if s.is_integer else s.physical(r)
    return out, None


def reference_pack(m: MessageDef, raw: Mapping[str, int], counter: int | None) -> bytes:
    """Frame bytes as packed before the fast path: bytearray, then :func:`p11_protect`."""
    v = 0
    for s in m.payload_signals:
        v |= (raw[s.name] & ((1 << s.length) - 1)) << s.start
    data = bytearray(v.to_bytes(m.length, "little"))
    if m.e2e_data_id is not None:
        assert counter is not None
        p11_protect(data, m.e2e_data_id, counter)
    return bytes(data)


def outcome(fn: object, *args: object) -> tuple[str, object]:
    """``("ok", result)`` or ``(exception type name, message)`` of ``fn(*args)``."""
    try:
        return "ok", fn(*args)  # type: ignore[operator]
    except Exception as exc:  # compared: type and message
        return type(exc).__name__, str(exc)


class _Small(enum.IntEnum):
    ONE = 1


def candidate_values(m: MessageDef, rng: random.Random) -> list[object]:
    """Values of every kind for one signal: in range, edges, out of range, non-finite,
    ints, bools, enums, labels, strings, numbers of other types, non-numbers."""
    out: list[object] = []
    for s in m.payload_signals:
        lo, hi = s.minimum, s.maximum
        out += [lo, hi, (lo + hi) / 2, rng.uniform(lo, hi), rng.uniform(lo - 1, hi + 1)]
        out += [math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)]
        out += [int(lo), int(hi), int(hi) + 1, int(lo) - 1, rng.randint(int(lo), int(hi))]
        out += [*s.choices.values(), *s.choices]
    out += [math.nan, math.inf, -math.inf, True, False, _Small.ONE, 10**400, -(10**400)]
    out += ["1", "bogus", None, b"1", 1 + 0j, [1]]
    return out


@pytest.mark.parametrize("name", MESSAGES)
def test_compiled_decoder_matches_the_loop(name: str) -> None:
    """Random, all-zero and all-one payloads: same values, same first offending signal."""
    m = PROTO.message(name)
    codec = MessageCodec(m)
    rng = random.Random(name)
    samples = [bytes(m.length), b"\xff" * m.length]
    samples += [rng.randbytes(m.length) for _ in range(3000)]
    for data in samples:
        got = codec.decode(data)
        assert got == reference_decode(m, data)
        assert [type(x) for x in got[0].values()] == [
            type(x) for x in reference_decode(m, data)[0].values()
        ]
        assert list(got[0]) == list(reference_decode(m, data)[0])  # same order
        assert codec.decode(bytearray(data)) == got == codec.decode(memoryview(data))


@pytest.mark.parametrize("name", MESSAGES)
def test_raw_fast_path_matches_raw_of_each_signal(name: str) -> None:
    """Each signal in turn takes every candidate value (the others a valid one): the
    result, or the error's type and message, is that of :func:`_raw` signal by signal."""
    m = PROTO.message(name)
    codec = MessageCodec(m)
    rng = random.Random(name)
    valid = {s.name: s.physical(s.raw_min) for s in m.payload_signals}
    for s in m.payload_signals:
        for value in candidate_values(m, rng):
            signals = {**valid, s.name: value}
            expected = outcome(
                lambda sig=signals: {
                    t.name: _raw(t, sig[t.name], m.name) for t in m.payload_signals
                }
            )
            assert outcome(codec.raw, signals) == expected, (s.name, value)


@pytest.mark.parametrize("name", MESSAGES)
def test_encode_and_pack_match_the_reference_bytes(name: str) -> None:
    """Every counter, random raw values (masked beyond their width too): same bytes."""
    m = PROTO.message(name)
    codec = MessageCodec(m)
    rng = random.Random(name)
    counters: list[int | None] = (
        list(range(MAX_COUNTER + 1)) if m.e2e_data_id is not None else [None]
    )
    for _ in range(300):
        raw = {s.name: rng.randint(-(1 << 70), 1 << 70) for s in m.payload_signals}
        for counter in counters:
            assert codec.pack(raw, counter) == reference_pack(m, raw, counter)
        values = {
            s.name: s.physical(rng.choice(list(s.choices) or [rng.randint(s.raw_min, s.raw_max)]))
            for s in m.payload_signals
        }
        raws = {s.name: _raw(s, values[s.name], m.name) for s in m.payload_signals}
        for counter in counters:
            expected = reference_pack(m, raws, counter)
            assert codec.encode(values, counter) == expected


@pytest.mark.parametrize("name", MESSAGES)
def test_counter_errors_unchanged(name: str) -> None:
    """A bad counter (or one given to an unprotected message) raises as before; a bad
    signal value is reported before a bad counter."""
    m = PROTO.message(name)
    codec = MessageCodec(m)
    valid = {s.name: s.physical(s.raw_min) for s in m.payload_signals}
    raw = codec.raw(valid)
    if m.e2e_data_id is not None:
        for counter in (None, -1, MAX_COUNTER + 1, 99):
            for call in (
                lambda c=counter: codec.pack(raw, c),
                lambda c=counter: codec.encode(valid, c),
            ):
                with pytest.raises(
                    EncodeError, match=rf"^{m.name}: E2E counter must be in 0\.\.{MAX_COUNTER}$"
                ):
                    call()
    else:
        with pytest.raises(EncodeError, match=rf"^{m.name} carries no E2E counter$"):
            codec.encode(valid, 0)
    first = m.payload_signals[0]
    with pytest.raises(EncodeError, match=rf"^{m.name}\.{first.name}: "):
        codec.encode({**valid, first.name: math.nan}, 99)
    with pytest.raises(KeyError):
        codec.pack({}, 0)


def test_receiver_frames_are_plain_frames() -> None:
    """Frames built without ``Frame.__new__`` are the same NamedTuples, for every status."""
    rx = Receiver(PROTO)
    m = PROTO.message("HandleForce")
    codec = MessageCodec(m)
    ok = codec.encode({"valid": 1, "saturated": 0, "force": 1.0}, 0)
    frames = [
        rx.decode(m.frame_id, ok),  # OK
        rx.decode(m.frame_id, ok),  # REPEATED
        rx.decode(m.frame_id, codec.encode({"valid": 1, "saturated": 0, "force": 1.0}, 5)),
        rx.decode(m.frame_id, bytearray(ok[:-1])),  # WRONG_LENGTH
        rx.decode(m.frame_id, bytes([ok[0] ^ 1]) + ok[1:]),  # CRC_ERROR
        rx.decode(0x7FF, memoryview(ok)),  # UNKNOWN_ID
        rx.decode(m.frame_id, ok, is_extended_id=True),  # UNKNOWN_ID
    ]
    for fr in frames:
        assert type(fr) is Frame
        assert fr == Frame(*fr)
        assert type(fr.data) is bytes
        assert fr._asdict() == Frame(*fr)._asdict()
    assert frames[0].data is ok  # received bytes are kept, not copied


def test_drain_frames_equal_constructed_ones() -> None:
    """RxFrames built by ``drain`` without ``__init__`` equal, hash and print as constructed
    ones, and stay frozen."""
    channel = f"fast-paths-{uuid.uuid4().hex}"
    a, b = CanPort(open_bus("virtual", channel)), CanPort(open_bus("virtual", channel))
    try:
        assert a.send(0x120, b"\x01\x02\x03\x04")
        assert a.send(0x7FF, b"")
        got = b.drain()
        expected = [RxFrame(0x120, b"\x01\x02\x03\x04"), RxFrame(0x7FF, b"")]
        assert got == expected
        assert [hash(f) for f in got] == [hash(f) for f in expected]
        assert [repr(f) for f in got] == [repr(f) for f in expected]
        assert [vars(f) for f in got] == [vars(f) for f in expected]
        assert all(type(f.data) is bytes for f in got)
        with pytest.raises(AttributeError):
            got[0].frame_id = 1  # type: ignore[misc]
    finally:
        a.close()
        b.close()
