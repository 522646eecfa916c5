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

from firmware_protocol import EncodeError, Frame, FrameStatus, MessageCodec, Receiver
from firmware_protocol.codec import Value, _raw
from firmware_protocol.database import MessageDef
from firmware_protocol.e2e import COUNTER_MODULUS, MAX_COUNTER, p11_crc, p11_protect
from firmware_protocol.values import BrakeMode, FallbackReason, Node, NodeState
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


class _Sticky(str):
    """A string equal to every string (its own equality, str's hash): no label fast path."""

    def __eq__(self, other: object) -> bool:
        return True

    __hash__ = str.__hash__


class _Rehashed(str):
    """A string with its own hash (str's equality): no label fast path."""

    def __hash__(self) -> int:
        return 7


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
        out += [_Sticky(label) for label in s.choices.values()]  # _raw: the first raw
    out += [math.nan, math.inf, -math.inf, True, False, _Small.ONE, 10**400, -(10**400)]
    out += ["1", "bogus", None, b"1", 1 + 0j, [1]]
    out += [BrakeMode.GUIDE, BrakeMode.HOLD, FallbackReason.POSE_UNKNOWN, Node.PC]
    out += [NodeState.OPERATIONAL, _Sticky("x"), _Rehashed("GUIDE"), _Rehashed("PC")]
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
def test_compiled_encoder_matches_raw_then_pack(name: str) -> None:
    """Each signal in turn takes every candidate value (the others a valid one): the bytes
    of :meth:`MessageCodec.encode`, or its error's type and message, are those of
    :func:`_raw` signal by signal, then the reference packing. Missing and unknown signals
    too."""
    m = PROTO.message(name)
    codec = MessageCodec(m)
    rng = random.Random(name)
    counter = 7 if m.e2e_data_id is not None else None
    valid = {s.name: s.physical(s.raw_min) for s in m.payload_signals}

    def reference(sig: Mapping[str, object]) -> bytes:
        if set(sig) != set(valid):
            return codec.raw(sig)  # type: ignore[arg-type,return-value]  # raises
        raws = {t.name: _raw(t, sig[t.name], m.name) for t in m.payload_signals}  # type: ignore[arg-type]
        return reference_pack(m, raws, counter)

    for s in m.payload_signals:
        for value in candidate_values(m, rng):
            signals = {**valid, s.name: value}
            assert outcome(codec.encode, signals, counter) == outcome(reference, signals), (
                s.name,
                value,
            )
    first = m.payload_signals[0].name
    for signals in ({}, {**valid, "bogus": 1}, {k: v for k, v in valid.items() if k != first}):
        assert outcome(codec.encode, signals, counter) == outcome(codec.raw, signals)
        assert outcome(codec.encode, signals, counter)[0] == "EncodeError"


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


class ReferenceReceiver:
    """:meth:`Receiver.decode` as the plain algorithm (before its compiled frame decoders):
    length, :func:`p11_crc`, counter range, :func:`reference_decode`, alive counter."""

    def __init__(self) -> None:
        self.last: dict[int, int | None] = {}
        self.counts: dict[str, dict[FrameStatus, int]] = {}
        self.lost: dict[str, int] = {}
        self.unknown = 0

    def decode(self, fid: int, data: bytes, extended: bool) -> Frame:
        m = None if extended else PROTO.get(fid)
        raw = bytes(data)
        if m is None:
            self.unknown += 1
            return Frame(FrameStatus.UNKNOWN_ID, fid, None, {}, None, 0, "", raw)
        counts = self.counts.setdefault(m.name, dict.fromkeys(FrameStatus, 0))

        def done(status: FrameStatus, counter: int | None = None, detail: str = "") -> Frame:
            counts[status] += 1
            return Frame(status, fid, m.name, {}, counter, 0, detail, raw)

        if len(raw) != m.length:
            return done(FrameStatus.WRONG_LENGTH)
        counter = None
        if m.e2e_data_id is not None:
            if p11_crc(raw, m.e2e_data_id) != raw[0]:
                return done(FrameStatus.CRC_ERROR)
            counter = raw[1] & 0x0F
            if counter > MAX_COUNTER:
                return done(FrameStatus.OUT_OF_RANGE, counter, "e2e_counter")
        signals, bad = reference_decode(m, raw)
        if bad is not None:
            return done(FrameStatus.OUT_OF_RANGE, counter, bad)
        status, lost = FrameStatus.OK, 0
        if counter is not None:
            last = self.last.get(m.frame_id)
            self.last[m.frame_id] = counter
            if last is not None:
                delta = (counter - last) % COUNTER_MODULUS
                if delta == 0:
                    return done(FrameStatus.REPEATED, counter)
                if delta > 1:
                    status, lost = FrameStatus.SKIPPED, delta - 1
                    self.lost[m.name] = self.lost.get(m.name, 0) + lost
        counts[status] += 1
        return Frame(status, fid, m.name, signals, counter, lost, "", raw)


class _Id(enum.IntEnum):
    HANDLE_FORCE = 0x120


def test_compiled_receiver_matches_the_reference() -> None:
    """Good frames (every counter step, repeats, skips), bit flips, other lengths, foreign
    and extended ids, ids of other int types: the same frames (values of the same types),
    counts and losses as the plain algorithm."""
    rng = random.Random(0xFA57)
    rx, ref = Receiver(PROTO), ReferenceReceiver()
    codecs = [MessageCodec(m) for m in PROTO.messages]
    for n in range(20_000):
        codec = rng.choice(codecs)
        m = codec.definition
        values = {
            s.name: s.physical(rng.choice(list(s.choices) or [rng.randint(s.raw_min, s.raw_max)]))
            for s in m.payload_signals
        }
        counter = rng.choice([0, 1, 2, 7, MAX_COUNTER]) if m.e2e_data_id is not None else None
        data = bytearray(codec.encode(values, counter))
        fid: int = m.frame_id
        extended = False
        kind = rng.random()
        if kind < 0.2:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif kind < 0.25:
            data = data[: rng.randrange(len(data))] + bytes(rng.randrange(3))
        elif kind < 0.3:
            data = bytearray(rng.randbytes(len(data)))
        elif kind < 0.33:
            fid = rng.randrange(1 << 11)
        elif kind < 0.35:
            extended = True
        elif kind < 0.37 and fid == _Id.HANDLE_FORCE:
            fid = _Id.HANDLE_FORCE
        if rng.random() < 0.01:
            rx.reset()
            ref.last.clear()
        payload = bytes(data) if rng.random() < 0.5 else data
        got = rx.decode(fid, payload, n * 1e-3, extended)
        want = ref.decode(fid, bytes(data), extended)
        assert got == want, (m.name, bytes(data).hex())
        assert type(got.frame_id) is type(fid) and got.status is want.status
        assert [type(v) for v in got.signals.values()] == [type(v) for v in want.signals.values()]
        assert list(got.signals) == list(want.signals)
    stats = rx.stats()
    for name, counts in ref.counts.items():
        assert stats[name].counts == counts, name
        assert stats[name].lost == ref.lost.get(name, 0), name
    assert rx.unknown == ref.unknown
