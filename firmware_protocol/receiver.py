"""Receiver side: classify every (arbitration id, data) into a typed :class:`Frame`.

Checks, in this order, each giving its own status: unknown id, wrong length, E2E CRC
(Profile 11), values out of their DBC range / VAL_ table (the E2E counter included:
15 is invalid), then the alive counter against the previous accepted frame. Nothing
in :meth:`Receiver.decode` raises for any input; no value is delivered silently from
a bad frame: ``signals`` is empty unless the frame is fresh (``OK`` or ``SKIPPED``).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

from .codec import MessageCodec, Value
from .crc import TABLE as _TABLE
from .database import MessageDef, Protocol, load
from .e2e import COUNTER_MODULUS, MAX_COUNTER, data_id_seed


class FrameStatus(enum.Enum):
    """How a received frame was classified."""

    OK = "ok"
    """Fresh data, alive counter advanced by one (or first frame, or unprotected)."""
    SKIPPED = "skipped"
    """Fresh data, but ``lost`` frames before it were never received."""
    REPEATED = "repeated"
    """Same alive counter as the previous frame: stale, signals withheld."""
    CRC_ERROR = "crc_error"
    """E2E CRC mismatch (corruption, or a frame of another DataID): discarded."""
    WRONG_LENGTH = "wrong_length"
    """Data length differs from the DBC: discarded."""
    OUT_OF_RANGE = "out_of_range"
    """A value (named in ``detail``) is outside its DBC range or VAL_ table: discarded."""
    UNKNOWN_ID = "unknown_id"
    """The arbitration id is not in the protocol (or is an extended id)."""

    # Members are singletons compared by identity: hashed by identity too, in C (``Enum``'s
    # own ``__hash__`` is Python code, and every frame counts its status in a dict).
    __hash__ = object.__hash__


FRESH = frozenset({FrameStatus.OK, FrameStatus.SKIPPED})

# The members as module constants: ``FrameStatus.OK`` is a class attribute lookup through the
# enum machinery (about 0.2 us in Python 3.11), ``_OK`` a global one.
_OK, _SKIPPED, _REPEATED = FrameStatus.OK, FrameStatus.SKIPPED, FrameStatus.REPEATED
_CRC_ERROR, _WRONG_LENGTH = FrameStatus.CRC_ERROR, FrameStatus.WRONG_LENGTH
_OUT_OF_RANGE, _UNKNOWN_ID = FrameStatus.OUT_OF_RANGE, FrameStatus.UNKNOWN_ID
_EMPTY: Mapping[str, Value] = {}


class Frame(NamedTuple):
    """A classified frame. ``signals`` hold SI values and are non-empty only if fresh."""

    status: FrameStatus
    frame_id: int
    name: str | None
    """Message name, None for an unknown id."""
    signals: Mapping[str, Value]
    counter: int | None
    """E2E alive counter (0..14) of a CRC-checked frame, None otherwise."""
    lost: int
    """Frames lost just before this one (``SKIPPED`` only), from the alive counter."""
    detail: str
    """The offending signal of an ``OUT_OF_RANGE`` frame, else empty."""
    data: bytes = b""
    """The frame's bytes as received (any status): a ``REPEATED`` frame whose bytes differ
    from the last fresh frame of its message is not a repetition but a second sender."""

    @property
    def fresh(self) -> bool:
        """The frame brings new, valid values (``OK`` or ``SKIPPED``: :data:`FRESH`)."""
        st = self.status
        return st is _OK or st is _SKIPPED


_tuple_new = tuple.__new__
"""``_tuple_new(Frame, fields)`` is ``Frame(*fields)`` (all eight fields, in order) without
the Python-level ``NamedTuple.__new__``: the same tuple, a function call less per frame."""


@dataclass(frozen=True)
class MessageStats:
    """Counts of one message's frames per status, and frames lost (counter gaps)."""

    name: str
    counts: Mapping[FrameStatus, int]
    lost: int


class _State:
    __slots__ = (
        "codec",
        "counts",
        "decode",
        "last_counter",
        "last_fresh",
        "length",
        "lost",
        "message",
        "name",
        "seed",
    )

    def __init__(self, message: MessageDef) -> None:
        self.message = message
        self.name = message.name
        self.codec = MessageCodec(message)
        self.decode = self.codec.decode_fn
        self.length = message.length
        data_id = message.e2e_data_id  # not None exactly when the message is protected
        self.seed = data_id_seed(data_id) if data_id is not None else None
        self.counts = dict.fromkeys(FrameStatus, 0)
        self.last_counter: int | None = None
        self.last_fresh: float | None = None
        self.lost = 0


class Receiver:
    """Per-message E2E state and statistics of one receiving node.

    ``node`` (a DBC node name) selects the messages :meth:`expired` watches: the cyclic
    messages with a timeout that node receives (not a ``CyclicIfActive`` one: its absence
    is not a fault). All messages of the protocol are decoded.
    """

    def __init__(self, protocol: Protocol | None = None, node: str = "PC") -> None:
        self.protocol = protocol or load()
        self.node = node
        self._states = {m.frame_id: _State(m) for m in self.protocol.messages}
        self._by_name = {s.message.name: s for s in self._states.values()}
        self._watched = tuple(
            (s, s.message.timeout)
            for s in self._states.values()
            if s.message.timeout is not None and node in s.message.receivers
        )
        self.unknown = 0
        """Frames with an unknown (or extended) id."""
        self.last_unknown_id: int | None = None

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray | memoryview,
        timestamp: float | None = None,
        is_extended_id: bool = False,
    ) -> Frame:
        """Classify one received frame; ``timestamp`` (s, monotonic) feeds :meth:`expired`."""
        st = None if is_extended_id else self._states.get(arbitration_id)
        if st is None:
            self.unknown += 1
            self.last_unknown_id = arbitration_id
            raw = bytes(data)
            return _tuple_new(Frame, (_UNKNOWN_ID, arbitration_id, None, _EMPTY, None, 0, "", raw))
        raw = data if type(data) is bytes else bytes(data)  # bytes(b) would be b itself
        if len(raw) != st.length:
            return self._count(st, _WRONG_LENGTH, arbitration_id, None, "", raw)
        seed = st.seed
        counter = None
        if seed is not None:
            crc = seed  # crc8_update(seed, raw[1:]), inlined
            for byte in raw[1:]:
                crc = _TABLE[crc ^ byte]
            if crc != raw[0]:
                return self._count(st, _CRC_ERROR, arbitration_id, None, "", raw)
            counter = raw[1] & 0x0F
            if counter > MAX_COUNTER:
                return self._count(st, _OUT_OF_RANGE, arbitration_id, counter, "e2e_counter", raw)
        signals, bad = st.decode(raw)
        if bad is not None:
            return self._count(st, _OUT_OF_RANGE, arbitration_id, counter, bad, raw)
        lost = 0
        status = _OK
        if counter is not None:
            last = st.last_counter
            st.last_counter = counter
            if last is not None:
                delta = (counter - last) % COUNTER_MODULUS
                if delta == 0:
                    return self._count(st, _REPEATED, arbitration_id, counter, "", raw)
                if delta > 1:
                    status = _SKIPPED
                    lost = delta - 1
                    st.lost += lost
        st.counts[status] += 1
        if timestamp is not None:
            st.last_fresh = timestamp
        return _tuple_new(Frame, (status, arbitration_id, st.name, signals, counter, lost, "", raw))

    @staticmethod
    def _count(
        st: _State,
        status: FrameStatus,
        frame_id: int,
        counter: int | None,
        detail: str,
        data: bytes,
    ) -> Frame:
        st.counts[status] += 1
        return _tuple_new(Frame, (status, frame_id, st.name, _EMPTY, counter, 0, detail, data))

    def expired(self, now: float) -> tuple[str, ...]:
        """Watched cyclic messages with no fresh frame within their DBC timeout of ``now``.

        A message never received (with a timestamp) counts as expired.
        """
        return tuple(
            s.message.name
            for s, timeout in self._watched
            if s.last_fresh is None or now - s.last_fresh > timeout
        )

    def reset(self, name: str | None = None) -> None:
        """Forget the alive counter of message ``name`` (all if None): its next frame is OK."""
        for s in [self._by_name[name]] if name is not None else self._by_name.values():
            s.last_counter = None

    def stats(self) -> dict[str, MessageStats]:
        """Snapshot of the per-message counts (unknown ids: :attr:`unknown`)."""
        return {n: MessageStats(n, dict(s.counts), s.lost) for n, s in self._by_name.items()}
