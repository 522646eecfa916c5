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
from .crc import crc8_update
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
        return st is FrameStatus.OK or st is FrameStatus.SKIPPED


@dataclass(frozen=True)
class MessageStats:
    """Counts of one message's frames per status, and frames lost (counter gaps)."""

    name: str
    counts: Mapping[FrameStatus, int]
    lost: int


class _State:
    __slots__ = ("codec", "counts", "last_counter", "last_fresh", "lost", "message", "seed")

    def __init__(self, message: MessageDef) -> None:
        self.message = message
        self.codec = MessageCodec(message)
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
            return Frame(
                FrameStatus.UNKNOWN_ID, arbitration_id, None, _EMPTY, None, 0, "", bytes(data)
            )
        name = st.message.name
        raw = bytes(data)
        if len(raw) != st.codec.length:
            return self._count(st, FrameStatus.WRONG_LENGTH, arbitration_id, None, "", raw)
        seed = st.seed
        counter = None
        if seed is not None:
            if crc8_update(seed, raw[1:]) != raw[0]:
                return self._count(st, FrameStatus.CRC_ERROR, arbitration_id, None, "", raw)
            counter = raw[1] & 0x0F
            if counter > MAX_COUNTER:
                return self._count(
                    st, FrameStatus.OUT_OF_RANGE, arbitration_id, counter, "e2e_counter", raw
                )
        signals, bad = st.codec.decode(raw)
        if bad is not None:
            return self._count(st, FrameStatus.OUT_OF_RANGE, arbitration_id, counter, bad, raw)
        lost = 0
        status = FrameStatus.OK
        if counter is not None:
            last = st.last_counter
            st.last_counter = counter
            if last is not None:
                delta = (counter - last) % COUNTER_MODULUS
                if delta == 0:
                    return self._count(st, FrameStatus.REPEATED, arbitration_id, counter, "", raw)
                if delta > 1:
                    status = FrameStatus.SKIPPED
                    lost = delta - 1
                    st.lost += lost
        st.counts[status] += 1
        if timestamp is not None:
            st.last_fresh = timestamp
        return Frame(status, arbitration_id, name, signals, counter, lost, "", raw)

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
        return Frame(status, frame_id, st.message.name, _EMPTY, counter, 0, detail, data)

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
