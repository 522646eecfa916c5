"""CRC-8/SAE-J1850 and E2E Profile 11 against published values and the autosar-e2e package."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol.crc import crc8_sae_j1850
from firmware_protocol.e2e import (
    COUNTER_MODULUS,
    counter_delta,
    next_counter,
    p11_crc,
    p11_protect,
)

try:  # reference implementation for the cross-checks (test dependency only)
    import e2e
except ImportError:  # pragma: no cover
    e2e = None
needs_e2e = pytest.mark.skipif(e2e is None, reason="autosar-e2e (test reference) not installed")


def test_crc8_sae_j1850_check_value() -> None:
    # Published check value of CRC-8/SAE-J1850 (CRC catalogue; AUTOSAR SWS CRC Library).
    assert crc8_sae_j1850(b"123456789") == 0x4B


def test_crc8_autosar_magic_examples() -> None:
    # AUTOSAR SWS CRC Library, CRC8 (SAE-J1850) examples.
    assert crc8_sae_j1850(bytes(4)) == 0x59
    assert crc8_sae_j1850(bytes([0xF2, 0x01, 0x83])) == 0x37
    assert crc8_sae_j1850(bytes([0x0F, 0xAA, 0x00, 0x55])) == 0x79
    assert crc8_sae_j1850(bytes([0xFF] * 4)) == 0x74


def test_p11_autosar_example_vectors() -> None:
    # AUTOSAR E2E Protocol Specification, Profile 11 examples (DataIDMode BOTH, DataID 0x123,
    # 8 bytes, CRC in byte 0, counter in the low nibble of byte 1).
    frame = bytearray(8)
    p11_protect(frame, 0x123, 0)
    assert bytes(frame) == bytes.fromhex("cc00000000000000")
    p11_protect(frame, 0x123, 1)
    assert bytes(frame) == bytes.fromhex("9101000000000000")


def test_p11_counter_rejects_15() -> None:
    with pytest.raises(ValueError):
        p11_protect(bytearray(8), 0x123, 15)


def test_counter_wraps_after_14() -> None:
    assert [next_counter(c) for c in (0, 13, 14)] == [1, 14, 0]
    assert counter_delta(0, 14) == 1
    assert counter_delta(3, 3) == 0
    assert counter_delta(2, 14) == 3


@needs_e2e
@given(st.binary(min_size=0, max_size=64))
def test_crc_matches_autosar_e2e(data: bytes) -> None:
    assert crc8_sae_j1850(data) == e2e.crc.calculate_crc8(data)


@needs_e2e
@given(
    payload=st.binary(min_size=2, max_size=8),
    data_id=st.integers(0, 0xFFFF),
    counter=st.integers(0, COUNTER_MODULUS - 1),
)
def test_p11_matches_autosar_e2e(payload: bytes, data_id: int, counter: int) -> None:
    ours = bytearray(payload)
    p11_protect(ours, data_id, counter)
    theirs = bytearray(payload)
    theirs[1] = (theirs[1] & 0xF0) | counter
    e2e.p11.e2e_p11_protect(theirs, data_id, increment_counter=False)
    assert ours == theirs
    assert e2e.p11.e2e_p11_check(ours, data_id)
    assert p11_crc(ours, data_id) == ours[0]


@needs_e2e
def test_autosar_e2e_counter_wraps_like_ours() -> None:
    frame = bytearray(8)
    seen = []
    for _ in range(2 * COUNTER_MODULUS):
        e2e.p11.e2e_p11_protect(frame, 0x123, increment_counter=True)
        seen.append(frame[1] & 0x0F)
    assert seen == [next_counter(c) for c in [0, *seen[:-1]]]
