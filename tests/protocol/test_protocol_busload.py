"""Bus load of the default configuration."""

from __future__ import annotations

from firmware_protocol import Protocol
from firmware_protocol.busload import LOAD_LIMIT, bus_load, frame_bits, message_loads


def test_frame_bits_match_literature() -> None:
    # Davis et al. 2007: an 8-byte 11-bit-id frame is 111 bits, 135 with worst-case stuffing.
    assert frame_bits(8, worst_case_stuffing=False) == 111
    assert frame_bits(8) == 135
    assert frame_bits(0) == 55


def test_default_load_under_limit(proto: Protocol) -> None:
    assert proto.bitrate == 500_000
    load_500 = bus_load(proto, 500_000)
    assert load_500 < LOAD_LIMIT
    assert bus_load(proto, 1_000_000) == load_500 / 2
    assert bus_load(proto, 500_000, worst_case_stuffing=False) < load_500


def test_load_counts_every_cyclic_message(proto: Protocol) -> None:
    loads = {x.name: x for x in message_loads(proto)}
    assert set(loads) == {m.name for m in proto.messages if m.cycle_time is not None}
    enc = loads["EncoderData"]
    assert enc.frames_per_s == 100 and enc.payload_bytes_per_s == 800
    assert enc.bits_per_s_worst == 100 * 135
