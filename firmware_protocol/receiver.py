"""Receiver side: classify every (arbitration id, data) into a typed :class:`Frame`.

Checks, in this order, each giving its own status: unknown id, wrong length, E2E CRC
(Profile 11), values out of their DBC range / VAL_ table (the E2E counter included:
15 is invalid), then the alive counter against the previous accepted frame. Nothing
in :meth:`Receiver.decode` raises for any input; no value is delivered silently from
a bad frame: ``signals`` is empty unless the frame is fresh (``OK`` or ``SKIPPED``).
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple, cast

from .codec import MessageCodec, Value, _decode_lines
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


_Receive = Callable[["_State", int, bytes, "float | None"], Frame]
"""A message's frame decoder: ``(state, arbitration id, data, timestamp)`` -> the classified
frame."""


class _State:
    __slots__ = (
        "codec",
        "counts",
        "last_counter",
        "last_fresh",
        "length",
        "lost",
        "message",
        "name",
        "receive",
        "seed",
    )

    def __init__(self, message: MessageDef) -> None:
        self.message = message
        self.name = message.name
        self.codec = MessageCodec(message)
        self.length = message.length
        data_id = message.e2e_data_id  # not None exactly when the message is protected
        self.seed = data_id_seed(data_id) if data_id is not None else None
        self.counts = dict.fromkeys(FrameStatus, 0)
        self.last_counter: int | None = None
        self.last_fresh: float | None = None
        self.lost = 0
        self.receive: _Receive = _compile_receive(self)
        """:meth:`Receiver.decode` of this message's frames, from the length check on."""


def _compile_receive(st: _State) -> _Receive:
    """The classification of one message's frames (bytes of a known, standard id) as
    straight-line code compiled once: the checks of :meth:`Receiver.decode` in its order,
    with this message's length and DataID seed as constants, the CRC loop unrolled over
    the frame's bytes and the payload decoded in place (:func:`~.codec._decode_lines`, the
    codec's own decoder code). The generated source is kept in ``__doc__``.
    """
    env: dict[str, object] = {
        "T": _TABLE,
        "count": Receiver._count,
        "new": _tuple_new,
        "Frame": Frame,
        "OK": _OK,
        "SKIPPED": _SKIPPED,
        "REPEATED": _REPEATED,
        "CRC_ERROR": _CRC_ERROR,
        "WRONG_LENGTH": _WRONG_LENGTH,
        "OUT_OF_RANGE": _OUT_OF_RANGE,
        "NAME": st.name,
    }
    body = [
        f"    if len(raw) != {st.length:d}:",
        "        return count(st, WRONG_LENGTH, fid, None, '', raw)",
    ]
    if st.seed is not None:
        crc = f"{st.seed:d}"  # crc8_update(seed, raw[1:]), unrolled
        for i in range(1, st.length):
            crc = f"T[{crc} ^ raw[{i:d}]]"
        body += [
            f"    if {crc} != raw[0]:",
            "        return count(st, CRC_ERROR, fid, None, '', raw)",
            "    counter = raw[1] & 0x0F",
            f"    if counter > {MAX_COUNTER:d}:",
            "        return count(st, OUT_OF_RANGE, fid, counter, 'e2e_counter', raw)",
        ]
    else:
        body.append("    counter = None")
    fields, signals = _decode_lines(
        st.codec._fields, env, "return count(st, OUT_OF_RANGE, fid, counter, {name}, raw)"
    )
    body += ["    v = from_bytes(raw, 'little')", *fields, "    lost = 0", "    status = OK"]
    if st.seed is not None:
        body += [
            "    last = st.last_counter",
            "    st.last_counter = counter",
            "    if last is not None:",
            f"        delta = (counter - last) % {COUNTER_MODULUS:d}",
            "        if delta == 0:",
            "            return count(st, REPEATED, fid, counter, '', raw)",
            "        if delta > 1:",
            "            status = SKIPPED",
            "            lost = delta - 1",
            "            st.lost += lost",
        ]
    body += [
        "    st.counts[status] += 1",
        "    if timestamp is not None:",
        "        st.last_fresh = timestamp",
        f"    return new(Frame, (status, fid, NAME, {signals}, counter, lost, '', raw))",
    ]
    source = "\n".join(["def receive(st, fid, raw, timestamp):", *body])
    exec(compile(source, f"<receiver of {st.name}>", "exec"), env)
    fn = cast(_Receive, env["receive"])
    fn.__doc__ = source
    fn.__qualname__ = f"receive_{st.name}"
    return fn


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
        # length, E2E CRC and counter, values, then the alive counter (_compile_receive)
        return st.receive(st, arbitration_id, raw, timestamp)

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
