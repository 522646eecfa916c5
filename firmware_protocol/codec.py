"""Per-message bit-field codecs, precomputed from the DBC at load time.

A codec packs / unpacks the whole frame as one little-endian integer with shifts and
masks taken from the cantools signal definitions; it never restates a layout (its decoder and
its encoder are straight-line code generated from them at load time; the receiver's frame
decoders reuse the decoder's code). It is
several times faster than ``cantools`` ``Message.decode`` (see ``bench/``), and the
tests check it against cantools bit for bit. A ``Log2Coded`` signal (DBC value = log2 of
the physical value) is decoded to, and encoded from, its physical value.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping
from typing import NamedTuple, cast

from .crc import TABLE as _CRC_TABLE
from .database import MessageDef, SignalDef
from .e2e import MAX_COUNTER, data_id_seed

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


Decoder = Callable[[bytes | bytearray | memoryview], tuple[dict[str, Value], str | None]]
"""A message's payload decoder (:meth:`MessageCodec.decode`)."""

_Field = tuple[
    str, int, int, int, int, float, float, int, tuple[int, int] | None, frozenset[int] | None
]
"""``(name, shift, mask, sign, wrap, scale, offset, kind, bounds, allowed)`` of one payload
signal: its raw value is ``(v >> shift) & mask``, minus ``wrap`` if the ``sign`` bit is set;
it is valid when in ``bounds`` (``(lo, hi)``, inclusive) or in ``allowed`` (a VAL_ table);
neither is set when every raw value of the width is valid."""


def _decode_lines(
    fields: tuple[_Field, ...], env: dict[str, object], reject: str
) -> tuple[list[str], str]:
    """Straight-line code decoding ``fields`` from the payload integer ``v`` (the caller's
    ``v = from_bytes(data, 'little')``), and the expression of the valid frame's dict; the
    constants (``from_bytes`` too) go into ``env``.

    For each field in DBC start-bit order: extract the raw value into ``r0``, ``r1``, ...,
    run ``reject`` (a statement; ``{name}`` in it is the variable holding the field's name)
    if it is invalid. The dict converts each (``raw``, ``raw * scale + offset`` or ``2.0 **
    (raw * scale + offset)``), in the same order. It is the loop over ``fields`` unrolled
    (the layout still comes from the DBC only): no per-field tuple unpacking or branching
    on the kind at run time. Constants other than ints are passed as names, never as
    ``repr`` text. Shared by :func:`_compile_decoder` and the receiver's frame decoders.
    """
    env["from_bytes"] = int.from_bytes  # a global: int.from_bytes is an attribute lookup
    body = []
    items = []
    for k, (name, shift, mask, sign, wrap, scale, offset, kind, bounds, allowed) in enumerate(
        fields
    ):
        env[f"name{k}"], env[f"scale{k}"], env[f"offset{k}"] = name, scale, offset
        r = f"r{k}"
        body.append(f"    {r} = (v >> {shift:d}) & {mask:d}")
        if sign:
            body.append(f"    if {r} & {sign:d}:")
            body.append(f"        {r} -= {wrap:d}")
        if bounds is not None:
            body.append(f"    if not {bounds[0]:d} <= {r} <= {bounds[1]:d}:")
            body.append("        " + reject.format(name=f"name{k}"))
        elif allowed is not None:
            env[f"allowed{k}"] = allowed
            body.append(f"    if {r} not in allowed{k}:")
            body.append("        " + reject.format(name=f"name{k}"))
        if kind == _INTEGER:
            items.append(f"name{k}: {r}")
        elif kind == _LINEAR:
            items.append(f"name{k}: {r} * scale{k} + offset{k}")
        else:
            items.append(f"name{k}: 2.0 ** ({r} * scale{k} + offset{k})")
    return body, f"{{{', '.join(items)}}}"


def _compile_decoder(message: str, fields: tuple[_Field, ...]) -> Decoder:
    """The decoder of one message's ``fields``, as straight-line Python compiled once
    (:func:`_decode_lines`): ``({}, name)`` for the first invalid field, else the dict and
    None. The generated source is kept in ``__doc__``.
    """
    env: dict[str, object] = {}
    body, signals = _decode_lines(fields, env, "return {{}}, {name}")
    source = "\n".join(
        [
            "def decode(data):",
            "    v = from_bytes(data, 'little')",
            *body,
            f"    return {signals}, None",
        ]
    )
    exec(compile(source, f"<decoder of {message}>", "exec"), env)
    fn = cast(Decoder, env["decode"])
    fn.__doc__ = source
    fn.__qualname__ = f"decode_{message}"
    return fn


class _Encoder(NamedTuple):
    """One payload signal's physical-to-raw conversion, precomputed from its
    :class:`SignalDef` (the same arithmetic as :func:`_raw`, without attribute lookups)."""

    name: str
    lo: float
    """``minimum``, an infinite bound clipped to the largest float: then ``lo <= x <= hi``
    fails for every non-finite ``x`` exactly when :func:`_raw` rejects it."""
    hi: float
    log2: bool
    offset: float
    scale: float
    raw_min: int
    raw_max: int
    choices: Mapping[int, str] | None
    signal: SignalDef
    """For the error messages, and for values that are neither ``float`` nor ``int``."""


Encoder = Callable[[Mapping[str, Value | str], int | None], bytes]
"""A message's frame encoder (:meth:`MessageCodec.encode`)."""

_STR_EQ, _STR_HASH = str.__eq__, str.__hash__


def _label_raw(labels: Mapping[str, int], value: object) -> int | None:
    """The raw value of label ``value`` in ``labels`` (VAL_ label -> its first raw value),
    for a ``str`` whose equality and hash are ``str``'s own (a plain label, a
    :class:`~firmware_protocol.values.ValueTable` member): what :func:`_raw`'s search of the
    VAL_ table finds. None otherwise (not a label, or another type): :func:`_raw` decides."""
    t = type(value)
    if isinstance(value, str) and (t is str or (t.__eq__ is _STR_EQ and t.__hash__ is _STR_HASH)):
        return labels.get(value)
    return None


def _wrong_names(message: str, names: frozenset[str], signals: Mapping[str, object]) -> EncodeError:
    """The error for ``signals`` that are not exactly the message's payload signals."""
    missing = sorted(names - signals.keys())
    unknown = sorted(set(signals) - names)
    return EncodeError(f"{message}: missing signals {missing}, unknown {unknown}")


def _not_one_of(message: str, name: str, value: object, choices: Mapping[int, str]) -> EncodeError:
    """The error for a number whose raw value is not in the signal's VAL_ table."""
    return EncodeError(f"{message}.{name}: {value!r} is not one of {dict(choices)}")


def _raw_lines(message: str, encoders: tuple[_Encoder, ...], env: dict[str, object]) -> list[str]:
    """Straight-line code giving ``r0``, ``r1``, ... (the raw value of each encoder's signal,
    from ``signals``) as :func:`_raw` would, or raising its error; the constants go into
    ``env``. It is :func:`_raw` with its arithmetic inlined for a plain ``float`` or ``int``
    in range; any other value (out of range, non-finite, a label, an enum, a bool, a numpy
    number, not a number) goes to :func:`_raw` itself, but a label first to
    :func:`_label_raw` (the same raw value, without the search of the VAL_ table)."""
    env.update(
        _raw=_raw,
        _label_raw=_label_raw,
        _wrong_names=_wrong_names,
        _not_one_of=_not_one_of,
        floor=math.floor,
        log2=math.log2,
        nan=math.nan,
        message=message,
        names=frozenset(e.name for e in encoders),
    )
    body = [
        f"    if len(signals) != {len(encoders):d} or not names.issuperset(signals):",
        "        raise _wrong_names(message, names, signals)",
    ]
    for k, e in enumerate(encoders):
        env[f"name{k}"], env[f"lo{k}"], env[f"hi{k}"] = e.name, e.lo, e.hi
        env[f"offset{k}"], env[f"scale{k}"], env[f"sig{k}"] = e.offset, e.scale, e.signal
        r = f"r{k}"
        body += [
            f"    value = signals[name{k}]",
            "    if type(value) is float:",
            "        x = value",
            "    elif type(value) is int:",
            "        x = float(value)  # as _raw (an OverflowError alike)",
            "    else:",
            "        x = nan  # not a plain number: _raw below",
            f"    if lo{k} <= x <= hi{k}:  # NaN and infinities fail: _raw raises as it should",
        ]
        if e.log2:
            body.append("        x = log2(x)")
        body += [
            f"        y = (x - offset{k}) / scale{k}",
            f"        {r} = floor(y + 0.5) if y >= 0 else -floor(0.5 - y)  # round_half_away",
            f"        if {r} < {e.raw_min:d}:",
            f"            {r} = {e.raw_min:d}",
            f"        elif {r} > {e.raw_max:d}:",
            f"            {r} = {e.raw_max:d}",
        ]
        if e.choices is not None:
            labels: dict[str, int] = {}
            for raw, label in e.choices.items():
                labels.setdefault(label, raw)
            env[f"choices{k}"], env[f"labels{k}"] = e.choices, labels
            body += [
                f"        if {r} not in choices{k}:",
                f"            raise _not_one_of(message, name{k}, value, choices{k})",
                "    else:",
                f"        {r} = _label_raw(labels{k}, value)",
                f"        if {r} is None:",
                f"            {r} = _raw(sig{k}, value, message)",
            ]
        else:
            body += ["    else:", f"        {r} = _raw(sig{k}, value, message)"]
    return body


def _compile(name: str, source: str, env: dict[str, object]) -> Callable[..., object]:
    """The one function ``source`` defines (``def f(...):`` on its first line), compiled
    with globals ``env``; the source in its ``__doc__``."""
    exec(compile(source, f"<{name}>", "exec"), env)
    fn = cast(Callable[..., object], env[source[len("def ") : source.index("(")]])
    fn.__doc__ = source
    fn.__qualname__ = name.replace(" ", "_")
    return fn


class MessageCodec:
    """Encoder / decoder of one message's payload signals (the E2E header excluded)."""

    __slots__ = (
        "_encoders",
        "_fields",
        "_names",
        "_packing",
        "_raws_fn",
        "_seed",
        "_signals",
        "data_id",
        "decode_fn",
        "definition",
        "encode_fn",
        "frame_id",
        "length",
        "name",
    )

    def __init__(self, definition: MessageDef) -> None:
        self.definition = definition
        self.name = definition.name
        self.length = definition.length
        self.frame_id = definition.frame_id
        self.data_id = definition.e2e_data_id
        self._seed = (
            data_id_seed(self.data_id)
            if self.data_id is not None and 0 <= self.data_id <= 0xFFFF
            else None
        )
        """CRC register after the DataID (:func:`data_id_seed`); None when unprotected (or
        for a DataID :func:`data_id_seed` rejects: when packing, as before)."""
        fields = []
        for s in definition.payload_signals:
            mask = (1 << s.length) - 1
            sign = 1 << (s.length - 1) if s.signed else 0
            allowed = frozenset(s.choices) if s.choices else None
            lo_bits = -sign if s.signed else 0
            hi_bits = sign - 1 if s.signed else mask
            full = allowed is None and s.raw_min <= lo_bits and s.raw_max >= hi_bits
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
                    # (lo, hi) = None: every raw value of the width is valid, nothing to check
                    None if full or allowed is not None else (s.raw_min, s.raw_max),
                    allowed,
                )
            )
        self._fields = tuple(fields)
        self.decode_fn: Decoder = _compile_decoder(self.name, self._fields)
        """:meth:`decode` itself: straight-line code compiled from the fields at load time."""
        self._signals = definition.payload_signals
        self._names = frozenset(s.name for s in self._signals)
        self._packing = tuple((s.name, s.start, (1 << s.length) - 1) for s in self._signals)
        """``(name, shift, mask)`` of each payload signal, for :meth:`pack`."""
        self._encoders = tuple(
            _Encoder(
                s.name,
                max(s.minimum, -sys.float_info.max),
                min(s.maximum, sys.float_info.max),
                s.log2,
                s.offset,
                s.scale,
                s.raw_min,
                s.raw_max,
                s.choices or None,
                s,
            )
            for s in self._signals
        )
        env: dict[str, object] = {}
        lines = _raw_lines(self.name, self._encoders, env)
        rs = [f"r{k}" for k in range(len(self._encoders))]
        self._raws_fn = cast(
            Callable[[Mapping[str, Value | str]], list[int]],
            _compile(
                f"raws of {self.name}",
                "\n".join(["def raws(signals):", *lines, f"    return [{', '.join(rs)}]"]),
                env,
            ),
        )
        """:meth:`_raws`, compiled: straight-line code from the encoders at load time."""
        self.encode_fn: Encoder = self._compile_encoder()
        """:meth:`encode` itself: straight-line code compiled from the DBC at load time."""

    def _compile_encoder(self) -> Encoder:
        """:meth:`encode` as straight-line code: the raw values (:func:`_raw_lines`), packed
        with the shifts and masks of :attr:`_packing`, then the E2E header as :meth:`_frame`
        fills it (its CRC loop unrolled over the frame's length)."""
        env: dict[str, object] = {"EncodeError": EncodeError, "T": _CRC_TABLE}
        body = _raw_lines(self.name, self._encoders, env)
        packed = [f"((r{k} & {m:d}) << {sh:d})" for k, (_, sh, m) in enumerate(self._packing)]
        body.append(f"    v = {' | '.join(packed) or '0'}")
        env["counter_error"] = f"{self.name}: E2E counter must be in 0..{MAX_COUNTER}"
        if self.data_id is None:
            env["no_counter"] = f"{self.name} carries no E2E counter"
            body += [
                "    if counter is not None:",
                "        raise EncodeError(no_counter)",
                f"    return v.to_bytes({self.length:d}, 'little')",
            ]
        elif self._seed is None:  # a DataID data_id_seed rejects: _frame raises as before
            env["frame"] = self._frame
            body.append("    return frame(v, counter)")
        else:
            crc = f"{self._seed:d}"
            for i in range(self.length - 1):
                crc = f"T[{crc} ^ tail[{i:d}]]"
            body += [
                f"    if counter is None or not 0 <= counter <= {MAX_COUNTER:d}:",
                "        raise EncodeError(counter_error)",
                "    t = (v >> 8) & ~0x0F | counter  # bytes 1.., the counter in byte 1",
                f"    tail = t.to_bytes({self.length - 1:d}, 'little')",
                f"    crc = {crc}  # crc8_update(seed, tail), unrolled",
                f"    return (t << 8 | crc).to_bytes({self.length:d}, 'little')",
            ]
        source = "\n".join(["def encode(signals, counter=None):", *body])
        return cast(Encoder, _compile(f"encoder of {self.name}", source, env))

    def decode(self, data: bytes | bytearray | memoryview) -> tuple[dict[str, Value], str | None]:
        """Physical values of the payload signals of a frame of the right length.

        Returns ``(signals, None)``, or ``({}, name)`` when signal ``name`` holds a raw
        value outside its DBC range or VAL_ table. Never raises for any byte content.
        (:attr:`decode_fn`, the compiled decoder, is this method without its call.)
        """
        return self.decode_fn(data)

    def raw(self, signals: Mapping[str, Value | str]) -> dict[str, int]:
        """Raw (integer) values of physical ``signals``, checked against the DBC.

        Enumerated signals also take their VAL_ names (``"GUIDE"``). Raises
        :class:`EncodeError` for a missing, unknown, non-finite or out-of-range value.
        """
        return dict(zip([e.name for e in self._encoders], self._raws(signals), strict=True))

    def _raws(self, signals: Mapping[str, Value | str]) -> list[int]:
        """:meth:`raw`'s values in payload-signal order: :func:`_raw` of each signal, with
        its arithmetic inlined for a plain ``float`` or ``int`` (the hot path; compiled at
        load time, :func:`_raw_lines`)."""
        return self._raws_fn(signals)

    def pack(self, raw: Mapping[str, int], counter: int | None = None) -> bytes:
        """Frame bytes from raw values; a protected message gets counter and CRC."""
        v = 0
        for name, shift, mask in self._packing:
            v |= (raw[name] & mask) << shift
        return self._frame(v, counter)

    def _frame(self, v: int, counter: int | None) -> bytes:
        """Frame bytes of the packed payload ``v``, E2E header filled (as :func:`p11_protect`:
        byte 1's low nibble <- ``counter``, byte 0 <- the CRC of bytes 1..n-1)."""
        if self.data_id is not None:
            if counter is None or not 0 <= counter <= MAX_COUNTER:
                raise EncodeError(f"{self.name}: E2E counter must be in 0..{MAX_COUNTER}")
            seed = self._seed
            if seed is None:
                seed = data_id_seed(self.data_id)  # raises ValueError
            tail = ((v >> 8) & ~0x0F | counter).to_bytes(self.length - 1, "little")
            crc = seed  # crc8_update(seed, tail), inlined
            for byte in tail:
                crc = _CRC_TABLE[crc ^ byte]
            return bytes((crc,)) + tail
        if counter is not None:
            raise EncodeError(f"{self.name} carries no E2E counter")
        return v.to_bytes(self.length, "little")

    def encode(self, signals: Mapping[str, Value | str], counter: int | None = None) -> bytes:
        """Frame bytes of physical ``signals`` (SI units of the DBC), E2E header filled.
        (:attr:`encode_fn`, the compiled encoder, is this method without its call.)"""
        return self.encode_fn(signals, counter)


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
