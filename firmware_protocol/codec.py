"""Per-message bit-field codecs, precomputed from the DBC at load time.

A codec packs / unpacks the whole frame as one little-endian integer with shifts and
masks taken from the cantools signal definitions; it never restates a layout. It is
several times faster than ``cantools`` ``Message.decode`` (see ``bench/``), and the
tests check it against cantools bit for bit. A ``Log2Coded`` signal (DBC value = log2 of
the physical value) is decoded to, and encoded from, its physical value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from .database import MessageDef, SignalDef
from .e2e import MAX_COUNTER, p11_protect

Value = float | int
"""A physical signal value: ``int`` for integer signals (scale 1, offset 0), else ``float``."""


_LINEAR, _INTEGER, _LOG2 = 0, 1, 2
"""How a field's raw value becomes its physical value: ``raw * scale + offset``, ``raw``
itself (an integer signal), ``2 ** (raw * scale + offset)`` (a ``Log2Coded`` signal)."""


class EncodeError(ValueError):
    """A value cannot be encoded: missing, unknown, non-finite or out of its DBC range."""


def round_half_away(x: float) -> int:
    """Round to nearest, ties away from zero (as C99 ``round``, used by the C codec)."""
    return math.floor(x + 0.5) if x >= 0 else -math.floor(0.5 - x)


class MessageCodec:
    """Encoder / decoder of one message's payload signals (the E2E header excluded)."""

    __slots__ = ("_fields", "_names", "_signals", "data_id", "definition", "length", "name")

    def __init__(self, definition: MessageDef) -> None:
        self.definition = definition
        self.name = definition.name
        self.length = definition.length
        self.data_id = definition.e2e_data_id
        fields = []
        for s in definition.payload_signals:
            mask = (1 << s.length) - 1
            sign = 1 << (s.length - 1) if s.signed else 0
            allowed = frozenset(s.choices) if s.choices else None
            fields.append(
                (
                    s.name,
                    s.start,
                    mask,
                    sign,
                    mask + 1,
                    s.scale,
                    s.offset,
                    _INTEGER if s.is_integer else _LOG2 if s.log2 else _LINEAR,
                    s.raw_min,
                    s.raw_max,
                    allowed,
                )
            )
        self._fields = tuple(fields)
        self._signals = definition.payload_signals
        self._names = frozenset(s.name for s in self._signals)

    def decode(self, data: bytes | bytearray | memoryview) -> tuple[dict[str, Value], str | None]:
        """Physical values of the payload signals of a frame of the right length.

        Returns ``(signals, None)``, or ``({}, name)`` when signal ``name`` holds a raw
        value outside its DBC range or VAL_ table. Never raises for any byte content.
        """
        v = int.from_bytes(data, "little")
        out: dict[str, Value] = {}
        for name, shift, mask, sign, wrap, scale, offset, kind, lo, hi, allowed in self._fields:
            r = (v >> shift) & mask
            if r & sign:
                r -= wrap
            if allowed is None:
                if r < lo or r > hi:
                    return {}, name
            elif r not in allowed:
                return {}, name
            if kind == _LINEAR:
                out[name] = r * scale + offset
            elif kind == _INTEGER:
                out[name] = r
            else:
                out[name] = 2.0 ** (r * scale + offset)
        return out, None

    def raw(self, signals: Mapping[str, Value | str]) -> dict[str, int]:
        """Raw (integer) values of physical ``signals``, checked against the DBC.

        Enumerated signals also take their VAL_ names (``"GUIDE"``). Raises
        :class:`EncodeError` for a missing, unknown, non-finite or out-of-range value.
        """
        if len(signals) != len(self._names) or not self._names.issuperset(signals):
            missing = sorted(self._names - signals.keys())
            unknown = sorted(set(signals) - self._names)
            raise EncodeError(f"{self.name}: missing signals {missing}, unknown {unknown}")
        out = {}
        for s in self._signals:
            out[s.name] = _raw(s, signals[s.name], self.name)
        return out

    def pack(self, raw: Mapping[str, int], counter: int | None = None) -> bytes:
        """Frame bytes from raw values; a protected message gets counter and CRC."""
        v = 0
        for name, shift, mask, *_ in self._fields:
            v |= (raw[name] & mask) << shift
        data = bytearray(v.to_bytes(self.length, "little"))
        if self.data_id is not None:
            if counter is None or not 0 <= counter <= MAX_COUNTER:
                raise EncodeError(f"{self.name}: E2E counter must be in 0..{MAX_COUNTER}")
            p11_protect(data, self.data_id, counter)
        elif counter is not None:
            raise EncodeError(f"{self.name} carries no E2E counter")
        return bytes(data)

    def encode(self, signals: Mapping[str, Value | str], counter: int | None = None) -> bytes:
        """Frame bytes of physical ``signals`` (SI units of the DBC), E2E header filled."""
        return self.pack(self.raw(signals), counter)


def _raw(s: SignalDef, value: Value | str, message: str) -> int:
    if isinstance(value, str):
        for raw, label in s.choices.items():
            if label == value:
                return raw
        raise EncodeError(
            f"{message}.{s.name}: {value!r} is not one of {sorted(s.choices.values())}"
        )
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise EncodeError(f"{message}.{s.name}: {value!r} is not a number") from None
    if not math.isfinite(x):
        raise EncodeError(f"{message}.{s.name}: non-finite value {value!r}")
    if not s.minimum <= x <= s.maximum:
        raise EncodeError(
            f"{message}.{s.name}: {value!r} outside [{s.minimum}, {s.maximum}] {s.unit}"
        )
    if s.log2:  # rounded to the nearest step of the logarithm (as the C codec's encode)
        x = math.log2(x)
    raw = min(max(round_half_away((x - s.offset) / s.scale), s.raw_min), s.raw_max)
    if s.choices and raw not in s.choices:
        raise EncodeError(f"{message}.{s.name}: {value!r} is not one of {dict(s.choices)}")
    return raw
