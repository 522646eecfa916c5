"""CRC-8/SAE-J1850, the CRC of AUTOSAR E2E Profiles 1 and 11.

Parameters (Rocksoft model): width 8, poly 0x1D, init 0xFF, refin/refout false,
xorout 0xFF; check value 0x4B for the ASCII bytes ``b"123456789"``.
"""

from __future__ import annotations

from collections.abc import Iterable

POLY = 0x1D
INIT = 0xFF
XOROUT = 0xFF
CHECK = 0x4B


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


TABLE: tuple[int, ...] = _make_table()


def crc8_update(crc: int, data: Iterable[int]) -> int:
    """Feed ``data`` into a running (not yet xored-out) CRC register ``crc``."""
    table = TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


def crc8_sae_j1850(data: Iterable[int], start: int = INIT) -> int:
    """CRC-8/SAE-J1850 of ``data`` (register starts at ``start``, final xor 0xFF)."""
    return crc8_update(start, data) ^ XOROUT
