"""The walker CAN protocol (``walker.dbc``): typed Python codec with AUTOSAR E2E P11.

Bytes in, typed messages out, and back; knows nothing of python-can::

    from firmware_protocol import E2ESender, FrameStatus, Receiver, load

    proto = load()                       # DBC parsed once
    tx = E2ESender(proto)
    frame_id, data = tx.encode("BrakeCommand", {"mode": "GUIDE", "K_r": 1.2,
                                                "K_l": 0.8, "torque_limit": 6.0})
    rx = Receiver(proto, node="PC")
    frame = rx.decode(frame_id, data, timestamp=t)
    if frame.fresh: ...                  # OK or SKIPPED: frame.signals in SI units

The DBC's value tables are enums of :mod:`firmware_protocol.values` (generated from it):
``BrakeMode.GUIDE == "GUIDE"`` is what the codec encodes, ``BrakeMode.GUIDE.raw`` (1) what
the receiver decodes.
"""

from __future__ import annotations

from collections.abc import Mapping

from .codec import EncodeError, MessageCodec, Value
from .database import DBC_PATH, MessageDef, Protocol, ProtocolError, SignalDef, load
from .receiver import Frame, FrameStatus, MessageStats, Receiver
from .sender import E2ESender, OutFrame
from .values import (
    BrakeFallbackReason,
    BrakeMode,
    ControllerMode,
    FallbackReason,
    Node,
    NodeCommandCode,
    NodeState,
    ValueTable,
)


def encode(name: str, signals: Mapping[str, Value | str], counter: int | None = None) -> bytes:
    """Frame bytes of message ``name`` of the default protocol (E2E counter and CRC filled).

    Convenience for tools and tests; a daemon keeps an :class:`E2ESender` instead.
    """
    return MessageCodec(load().message(name)).encode(signals, counter)


__all__ = [
    "DBC_PATH",
    "BrakeFallbackReason",
    "BrakeMode",
    "ControllerMode",
    "E2ESender",
    "EncodeError",
    "FallbackReason",
    "Frame",
    "FrameStatus",
    "MessageCodec",
    "MessageDef",
    "MessageStats",
    "Node",
    "NodeCommandCode",
    "NodeState",
    "OutFrame",
    "Protocol",
    "ProtocolError",
    "Receiver",
    "SignalDef",
    "Value",
    "ValueTable",
    "encode",
    "load",
]
