"""The walker protocol as read from ``walker.dbc``: messages, signals, periods, timeouts.

Everything here is derived from the DBC (loaded once with cantools); nothing restates
a frame layout, a scale or an id. Custom DBC attributes used:

* ``GenMsgCycleTime`` (ms, per message): period of a cyclic message,
* ``GenMsgTimeoutTime`` (ms, per message): receiver timeout of a cyclic message,
* ``GenMsgSendType`` (``Cyclic`` / ``Event`` / ``CyclicIfActive``: sent at its period while
  the sender has data, nothing otherwise, so no receiver timeout),
* ``E2EProfile`` (``None`` / ``P11``) and ``E2EDataID`` (16-bit DataID of the CRC),
* ``NodeId`` (per node, CANopen-style; heartbeat id is 0x700 + node id),
* ``CountsPerRev`` (per signal: encoder counts per wheel revolution),
* ``Log2Coded`` (per signal, 0 / 1): the DBC value (raw * factor + offset, unit
  ``log2(u)``) is the base-2 logarithm of the physical value in unit ``u``; the codec
  decodes and encodes the physical value (a wide range in few bits: the uncertainties of
  ``PoseFix``).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, cast

import cantools
from cantools.database.can import Database
from cantools.database.can import Message as CantoolsMessage
from cantools.database.can import Signal as CantoolsSignal

from .e2e import MAX_COUNTER, p11_crc

if TYPE_CHECKING:  # not exported by cantools: for the type checker only
    from cantools.database.can.formats.dbc.dbc_specifics import DbcSpecifics

DBC_PATH = Path(__file__).with_name("walker.dbc")
"""The single source of truth of the walker CAN protocol."""

CRC_SIGNAL = "e2e_crc"
COUNTER_SIGNAL = "e2e_counter"
E2E_SIGNALS = frozenset({CRC_SIGNAL, COUNTER_SIGNAL})
HEARTBEAT_BASE_ID = 0x700
SEND_TYPES = ("Cyclic", "Event", "CyclicIfActive")
"""``GenMsgSendType`` values: periodic with a receiver timeout; on event; periodic while the
sender has data (a localiser's fix), no timeout."""

_RANGE_EPS = 1e-9


class ProtocolError(ValueError):
    """The DBC breaks a rule this package relies on (checked once, at load time)."""


@dataclass(frozen=True)
class SignalDef:
    """One signal of a message, in the DBC's units (physical = raw * scale + offset; for a
    :attr:`log2` signal, physical = 2 ** (raw * scale + offset))."""

    name: str
    start: int
    """Start bit (Intel / little-endian bit numbering, LSB of the signal)."""
    length: int
    """Width in bits."""
    signed: bool
    scale: float
    """DBC factor (of the base-2 logarithm for a :attr:`log2` signal)."""
    offset: float
    """DBC offset (of the base-2 logarithm for a :attr:`log2` signal)."""
    minimum: float
    """Lowest valid physical value (DBC range; ``2 ** min`` for a :attr:`log2` signal)."""
    maximum: float
    """Highest valid physical value (DBC range; ``2 ** max`` for a :attr:`log2` signal)."""
    unit: str
    """Unit of the physical value (``m`` for a :attr:`log2` signal of DBC unit ``log2(m)``)."""
    comment: str
    choices: Mapping[int, str]
    """Named values (DBC VAL_ table); when present, only these raw values are valid."""
    attributes: Mapping[str, Any]
    raw_min: int
    """Lowest valid raw value."""
    raw_max: int
    """Highest valid raw value."""
    log2: bool = False
    """DBC attribute ``Log2Coded``: the DBC value is the base-2 logarithm of the physical
    value (a logarithmic scale: each raw step multiplies the value by ``2 ** scale``)."""

    @property
    def is_integer(self) -> bool:
        """Raw and physical values coincide (scale 1, offset 0): decoded as ``int``."""
        return self.scale == 1 and self.offset == 0 and not self.log2

    def physical(self, raw: int) -> float:
        """The physical value of raw value ``raw`` (no range check)."""
        x = raw * self.scale + self.offset
        return 2.0**x if self.log2 else x

    def delta(self, new: int, old: int) -> int:
        """Signed difference ``new - old`` of a wrapping raw counter of this width.

        For the encoder counts: the distance travelled between two frames, correct as
        long as it is below half the counter range (2^23 counts).
        """
        modulus = 1 << self.length
        d = (new - old) % modulus
        return d - modulus if d >= modulus // 2 else d


@dataclass(frozen=True)
class MessageDef:
    """One CAN message of the walker bus."""

    name: str
    frame_id: int
    """11-bit CAN arbitration id."""
    length: int
    """Data length (bytes); a frame of any other length is rejected."""
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    comment: str
    send_type: str
    """``Cyclic``, ``Event`` or ``CyclicIfActive`` (:data:`SEND_TYPES`)."""
    cycle_time: float | None
    """Period in s of a cyclic message (``GenMsgCycleTime``; of a ``CyclicIfActive`` one,
    its nominal period while active), None for an event message."""
    timeout: float | None
    """Receiver timeout in s of a ``Cyclic`` message (``GenMsgTimeoutTime``), None for an
    event or ``CyclicIfActive`` message (its absence is not a fault)."""
    e2e_data_id: int | None
    """AUTOSAR E2E Profile 11 DataID, None for an unprotected message."""
    signals: tuple[SignalDef, ...]
    """All signals, E2E header included, in start-bit order."""
    _by_name: Mapping[str, SignalDef] = field(repr=False, compare=False)

    @property
    def period_s(self) -> float:
        """The period (s) of a cyclic message; :class:`ProtocolError` for an event message."""
        if self.cycle_time is None:
            raise ProtocolError(f"{self.name} is an event message: it has no period")
        return self.cycle_time

    @property
    def timeout_s(self) -> float:
        """The receiver timeout (s) of a cyclic message; :class:`ProtocolError` for an event
        message."""
        if self.timeout is None:
            kind = "an event" if self.cycle_time is None else "a cyclic-if-active"
            raise ProtocolError(f"{self.name} is {kind} message: it has no timeout")
        return self.timeout

    @property
    def protected(self) -> bool:
        """The message carries an E2E Profile 11 header (CRC in byte 0, counter)."""
        return self.e2e_data_id is not None

    @property
    def payload_signals(self) -> tuple[SignalDef, ...]:
        """Signals the application sets and reads (the E2E header excluded)."""
        return tuple(s for s in self.signals if s.name not in E2E_SIGNALS)

    @property
    def fault_flags(self) -> tuple[str, ...]:
        """The node's own fault flags: the payload signals named ``fault_*``, in start-bit
        order (any of them set: the node reports a fault)."""
        return tuple(s.name for s in self.payload_signals if s.name.startswith("fault_"))

    def signal(self, name: str) -> SignalDef:
        """The signal called ``name`` (KeyError if none)."""
        return self._by_name[name]


def _attr(obj: Any, name: str, db: Database) -> Any:
    """Value of a DBC attribute (ENUM values as their names), or its default."""
    attrs = obj.dbc.attributes if obj.dbc is not None else {}
    # A database read from a DBC file always has its DBC specifics (cantools types them optional).
    definition = cast("DbcSpecifics", db.dbc).attribute_definitions.get(name)
    if name in attrs:
        value = attrs[name].value
    elif definition is not None and definition.default_value is not None:
        value = definition.default_value
    else:
        return None
    if definition is not None and definition.type_name == "ENUM" and isinstance(value, int):
        value = definition.choices[value]
    return value


def _signal_def(sig: CantoolsSignal, msg: CantoolsMessage) -> SignalDef:
    where = f"{msg.name}.{sig.name}"
    if sig.byte_order != "little_endian":
        raise ProtocolError(f"{where}: only Intel (little-endian) signals are supported")
    if sig.is_float or sig.is_multiplexer or sig.multiplexer_ids:
        raise ProtocolError(f"{where}: float and multiplexed signals are not supported")
    if sig.minimum is None or sig.maximum is None:
        raise ProtocolError(f"{where}: a [min|max] range is required")
    attributes = {k: a.value for k, a in (sig.dbc.attributes.items() if sig.dbc else ())}
    log2 = bool(attributes.get("Log2Coded", 0))
    unit = sig.unit or ""
    if log2:
        if sig.choices or not (unit.startswith("log2(") and unit.endswith(")")):
            raise ProtocolError(f"{where}: a Log2Coded signal has a unit log2(u) and no VAL_")
        unit = unit[len("log2(") : -1]
    scale, offset = float(sig.scale), float(sig.offset)
    lo_bits = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi_bits = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    raw_min = max(lo_bits, math.ceil((sig.minimum - offset) / scale - _RANGE_EPS))
    raw_max = min(hi_bits, math.floor((sig.maximum - offset) / scale + _RANGE_EPS))
    if raw_min > raw_max:
        raise ProtocolError(f"{where}: empty range")
    choices = {int(k): str(v) for k, v in (sig.choices or {}).items()}
    lo, hi = float(sig.minimum), float(sig.maximum)
    return SignalDef(
        name=sig.name,
        start=sig.start,
        length=sig.length,
        signed=sig.is_signed,
        scale=scale,
        offset=offset,
        minimum=2.0**lo if log2 else lo,
        maximum=2.0**hi if log2 else hi,
        unit=unit,
        comment=sig.comment or "",
        choices=MappingProxyType(choices),
        attributes=MappingProxyType(attributes),
        raw_min=raw_min,
        raw_max=raw_max,
        log2=log2,
    )


def _message_def(msg: CantoolsMessage, db: Database) -> MessageDef:
    if msg.is_extended_frame or msg.frame_id > 0x7FF:
        raise ProtocolError(f"{msg.name}: only 11-bit standard ids are used")
    if msg.length > 8 or msg.is_fd:
        raise ProtocolError(f"{msg.name}: classical CAN only (at most 8 data bytes)")
    signals = tuple(sorted((_signal_def(s, msg) for s in msg.signals), key=lambda s: s.start))
    by_name = {s.name: s for s in signals}
    send_type = _attr(msg, "GenMsgSendType", db) or "Cyclic"
    cycle_ms = _attr(msg, "GenMsgCycleTime", db) or 0
    timeout_ms = _attr(msg, "GenMsgTimeoutTime", db) or 0
    if send_type not in SEND_TYPES:
        raise ProtocolError(f"{msg.name}: unsupported send type {send_type!r}")
    if send_type == "Cyclic" and not (cycle_ms > 0 and timeout_ms > cycle_ms):
        raise ProtocolError(f"{msg.name}: a cyclic message needs a period and a longer timeout")
    if send_type == "CyclicIfActive" and not (cycle_ms > 0 and timeout_ms == 0):
        raise ProtocolError(f"{msg.name}: a cyclic-if-active message needs a period, no timeout")
    profile = _attr(msg, "E2EProfile", db) or "None"
    data_id: int | None = None
    if profile == "P11":
        data_id = int(_attr(msg, "E2EDataID", db))
        crc, ctr = by_name.get(CRC_SIGNAL), by_name.get(COUNTER_SIGNAL)
        if (
            crc is None
            or ctr is None
            or (crc.start, crc.length, ctr.start, ctr.length) != (0, 8, 8, 4)
            or (ctr.raw_min, ctr.raw_max) != (0, MAX_COUNTER)
        ):
            raise ProtocolError(
                f"{msg.name}: P11 needs {CRC_SIGNAL} at 0|8 and {COUNTER_SIGNAL} at 8|4 [0|14]"
            )
    elif profile != "None":
        raise ProtocolError(f"{msg.name}: unsupported E2E profile {profile!r}")
    elif E2E_SIGNALS & by_name.keys():
        raise ProtocolError(f"{msg.name}: E2E signals in an unprotected message")
    return MessageDef(
        name=msg.name,
        frame_id=msg.frame_id,
        length=msg.length,
        senders=tuple(msg.senders),
        receivers=tuple(sorted({r for s in msg.signals for r in s.receivers})),
        comment=msg.comment or "",
        send_type=send_type,
        cycle_time=cycle_ms / 1000 if send_type != "Event" else None,
        timeout=timeout_ms / 1000 if send_type == "Cyclic" else None,
        e2e_data_id=data_id,
        signals=signals,
        _by_name=MappingProxyType(by_name),
    )


class Protocol:
    """The walker CAN protocol, loaded once from a DBC file.

    Gives message definitions by name and by id, node ids, and the DBC's enumerations
    as ``IntEnum`` types. Codecs, senders and receivers are built from it.
    """

    def __init__(self, path: Path | str = DBC_PATH) -> None:
        self.path = Path(path)
        # A .dbc file loads as a CAN database (load_file also reads diagnostics databases).
        self.database = cast(Database, cantools.database.load_file(str(self.path), strict=True))
        db = self.database
        self.messages: tuple[MessageDef, ...] = tuple(
            sorted((_message_def(m, db) for m in db.messages), key=lambda m: m.frame_id)
        )
        self._by_name = {m.name: m for m in self.messages}
        self._by_id = {m.frame_id: m for m in self.messages}
        self.nodes: Mapping[str, int] = MappingProxyType(
            {n.name: int(_attr(n, "NodeId", db) or 0) for n in db.nodes}
        )
        self.bitrate: int = int(_attr(db, "Baudrate", db) or 500_000)
        """Nominal bit rate of the bus (bit/s), DBC attribute ``Baudrate``."""
        self._check()

    def _check(self) -> None:
        data_ids = [m.e2e_data_id for m in self.messages if m.protected]
        if len(set(data_ids)) != len(data_ids):
            raise ProtocolError("E2E DataIDs must be unique")
        # The CRC is affine: two DataIDs give different CRCs for every payload of a length
        # iff they do for the all-zero payload. Then a frame is never accepted for another
        # message of the same length (masquerade).
        seen: dict[tuple[int, int], str] = {}
        for m in self.messages:
            if m.e2e_data_id is not None:
                key = (m.length, p11_crc(bytes(m.length), m.e2e_data_id))
                if key in seen:
                    raise ProtocolError(f"{m.name} and {seen[key]}: DataIDs collide in the CRC")
                seen[key] = m.name
        node_ids = list(self.nodes.values())
        if len(set(node_ids)) != len(node_ids) or not all(1 <= n <= 127 for n in node_ids):
            raise ProtocolError("node ids must be unique and in 1..127")

    def message(self, key: str | int) -> MessageDef:
        """Message definition by name or by CAN id (KeyError if none)."""
        return self._by_id[key] if isinstance(key, int) else self._by_name[key]

    def get(self, frame_id: int) -> MessageDef | None:
        """Message definition of a CAN id, None if the id is not in the protocol."""
        return self._by_id.get(frame_id)

    def heartbeat(self, node: str) -> MessageDef:
        """Heartbeat message of ``node`` (CAN id 0x700 + node id)."""
        return self._by_id[HEARTBEAT_BASE_ID + self.nodes[node]]

    def enum(self, message: str, signal: str) -> type[enum.IntEnum]:
        """The VAL_ table of a signal as an ``IntEnum`` (e.g. ``BrakeCommand.mode``)."""
        return _enum(self, message, signal)


@cache
def _enum(protocol: Protocol, message: str, signal: str) -> type[enum.IntEnum]:
    choices = protocol.message(message).signal(signal).choices
    if not choices:
        raise KeyError(f"{message}.{signal} has no VAL_ table")
    name = f"{message}_{signal}"
    # The functional API makes a class; mypy reads a call with a non-literal name as IntEnum(value).
    members = {v: k for k, v in choices.items()}
    return cast(type[enum.IntEnum], enum.IntEnum(name, members, module=__name__))


@cache
def load(path: Path | str = DBC_PATH) -> Protocol:
    """The protocol of ``path`` (the package's ``walker.dbc`` by default), loaded once."""
    return Protocol(path)
