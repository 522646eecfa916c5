"""CAN bus load of the protocol at its DBC periods.

Frame length of a classical CAN data frame with an 11-bit id and ``n`` data bytes:
``47 + 8 n`` bits (SOF, id, RTR, IDE, r0, DLC, data, 15-bit CRC, delimiters, ACK, 7-bit
EOF and the 3-bit intermission). Bit stuffing adds at most one bit per 4 bits after the
first of the 34 + 8 n stuffed bits (SOF through CRC), so the worst case is
``47 + 8 n + floor((34 + 8 n - 1) / 4)`` bits (Davis, Burns, Bril, Lukkien: "Controller
Area Network (CAN) schedulability analysis: refuted, revisited and revised", 2007).
Event messages (no period) are not counted.
"""

from __future__ import annotations

from dataclasses import dataclass

from .database import MessageDef, Protocol

BITRATES = (500_000, 1_000_000)
"""Bit rates (bit/s) tabulated in the reference page."""
LOAD_LIMIT = 0.30
"""Largest bus load the default configuration may reach at 500 kbit/s."""


def frame_bits(length: int, worst_case_stuffing: bool = True) -> int:
    """Bits on the wire of an 11-bit-id data frame of ``length`` bytes, IFS included."""
    bits = 47 + 8 * length
    if worst_case_stuffing:
        bits += (34 + 8 * length - 1) // 4
    return bits


@dataclass(frozen=True)
class MessageLoad:
    """Traffic of one cyclic message at its DBC period."""

    name: str
    length: int
    frames_per_s: float
    payload_bytes_per_s: float
    bits_per_s_nominal: float
    """Without stuff bits."""
    bits_per_s_worst: float
    """With worst-case bit stuffing."""


def _load(m: MessageDef) -> MessageLoad | None:
    if m.cycle_time is None:
        return None
    rate = 1.0 / m.cycle_time
    return MessageLoad(
        name=m.name,
        length=m.length,
        frames_per_s=rate,
        payload_bytes_per_s=rate * m.length,
        bits_per_s_nominal=rate * frame_bits(m.length, worst_case_stuffing=False),
        bits_per_s_worst=rate * frame_bits(m.length),
    )


def message_loads(protocol: Protocol) -> list[MessageLoad]:
    """Traffic of every cyclic message, in CAN id order."""
    return [x for m in protocol.messages if (x := _load(m)) is not None]


def bus_load(protocol: Protocol, bitrate: int, worst_case_stuffing: bool = True) -> float:
    """Fraction (0..1) of the bus time the cyclic traffic takes at ``bitrate`` bit/s."""
    loads = message_loads(protocol)
    bits = sum(x.bits_per_s_worst if worst_case_stuffing else x.bits_per_s_nominal for x in loads)
    return bits / bitrate
