"""AUTOSAR E2E Profile 11 (CAN), DataIDMode BOTH, header at byte offset 0.

Layout of a protected frame (Intel bit numbering, as in the DBC):

* byte 0 (bits 0..7): CRC-8/SAE-J1850,
* byte 1 bits 0..3 (bits 8..11): alive counter 0..14, wrapping 14 -> 0 (15 is invalid),
* byte 1 bits 4..7 and bytes 2.. : payload.

CRC = the CRC-8/SAE-J1850 polynomial 0x1D over (DataID low byte, DataID high byte,
bytes 1..n-1), with the register starting at 0x00 and no final xor: AUTOSAR computes it
with ``Crc_CalculateCRC8(..., StartValue = 0xFF, IsFirstCall = FALSE)`` and xors the
result with 0xFF, which cancels the library's init and xorout (the published Profile 11
example, DataID 0x123 and eight zero bytes, gives 0xCC). The 16-bit DataID is never sent; it
is the per-message ``E2EDataID`` attribute of the DBC and protects against
masquerade (a frame of one message accepted as another).
"""

from __future__ import annotations

from .crc import TABLE, crc8_update

COUNTER_MODULUS = 15
"""Alive counter values are 0..14; the counter after 14 is 0."""

MAX_COUNTER = COUNTER_MODULUS - 1
CRC_BYTE = 0
COUNTER_BYTE = 1
CRC_START = 0x00
"""Effective CRC register start value of Profile 11 (no final xor)."""


def data_id_seed(data_id: int) -> int:
    """CRC register after feeding the DataID (low byte, then high byte)."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E DataID {data_id} is not a 16-bit unsigned value")
    return TABLE[TABLE[CRC_START ^ (data_id & 0xFF)] ^ (data_id >> 8)]


def p11_crc(data: bytes | bytearray | memoryview, data_id: int) -> int:
    """Profile 11 CRC of a frame (byte 0, the CRC itself, is skipped)."""
    return crc8_update(data_id_seed(data_id), memoryview(data)[1:])


def p11_protect(data: bytearray, data_id: int, counter: int) -> None:
    """Write ``counter`` (0..14) and the Profile 11 CRC into ``data`` in place."""
    if not 0 <= counter <= MAX_COUNTER:
        raise ValueError(f"E2E counter {counter} is outside 0..{MAX_COUNTER}")
    data[COUNTER_BYTE] = (data[COUNTER_BYTE] & 0xF0) | counter
    data[CRC_BYTE] = p11_crc(data, data_id)


def next_counter(counter: int) -> int:
    """The alive counter that follows ``counter``."""
    return (counter + 1) % COUNTER_MODULUS


def counter_delta(received: int, previous: int) -> int:
    """Frames sent since ``previous`` (0: repeated, 1: next, k: k - 1 lost), modulo 15."""
    return (received - previous) % COUNTER_MODULUS
