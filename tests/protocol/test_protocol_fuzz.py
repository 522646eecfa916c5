"""Random frames (ids, lengths, bytes, mutations of good frames) into the receiver."""

from __future__ import annotations

import random
import time

import pytest
from protocol_strategies import random_values

from firmware_protocol import E2ESender, Frame, FrameStatus, Protocol, Receiver

DURATION_S = 2.0


def _good_frames(proto: Protocol, rng: random.Random) -> list[tuple[int, bytes]]:
    tx = E2ESender(proto)
    out = []
    for m in proto.messages:
        for _ in range(20):
            out.append(tuple(tx.encode(m.name, random_values(m, rng))))
    rng.shuffle(out)
    return out


def _random_frame(rng: random.Random, known: list[int], good: list) -> tuple[int, bytes, bool]:
    kind = rng.random()
    if kind < 0.3:  # mutated good frame: bit flips, truncation, extension
        fid, data = rng.choice(good)
        data = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        if rng.random() < 0.2:
            data = data[: rng.randrange(len(data) + 1)] + bytes(rng.randrange(3))
        return fid, bytes(data), False
    if kind < 0.4:  # replayed good frame
        fid, data = rng.choice(good)
        return fid, data, False
    fid = rng.choice(known) if kind < 0.7 else rng.randrange(1 << 11)
    extended = rng.random() < 0.05
    if extended:
        fid = rng.randrange(1 << 29)
    n = rng.randrange(9) if rng.random() < 0.95 else rng.randrange(65)
    return fid, rng.randbytes(n), extended


@pytest.mark.slow  # runs for DURATION_S of wall time
def test_fuzz_receiver_never_raises(proto: Protocol) -> None:
    rng = random.Random(0x5EED)
    rx = Receiver(proto)
    known = [m.frame_id for m in proto.messages]
    good = _good_frames(proto, rng)
    seen: dict[FrameStatus, int] = dict.fromkeys(FrameStatus, 0)
    n = 0
    deadline = time.monotonic() + DURATION_S
    while time.monotonic() < deadline or n < 20_000:
        fid, data, extended = _random_frame(rng, known, good)
        frame = rx.decode(fid, data, timestamp=n * 1e-3, is_extended_id=extended)
        n += 1
        assert isinstance(frame, Frame) and isinstance(frame.status, FrameStatus)
        seen[frame.status] += 1
        m = None if extended else proto.get(fid)
        if m is None:
            assert frame.status is FrameStatus.UNKNOWN_ID and frame.name is None
            continue
        assert frame.name == m.name
        if len(data) != m.length:
            assert frame.status is FrameStatus.WRONG_LENGTH
        if frame.fresh:
            assert frame.signals.keys() == {s.name for s in m.payload_signals}
            for s in m.payload_signals:
                v = frame.signals[s.name]
                assert s.minimum - 1e-9 <= v <= s.maximum + 1e-9
                assert not s.choices or v in s.choices
        else:
            assert frame.signals == {}
    counted = sum(sum(s.counts.values()) for s in rx.stats().values()) + rx.unknown
    assert counted == n
    assert all(seen.values()), seen  # every status was reached
