"""Sender side: encode physical values into frames, with one alive counter per message."""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from .codec import MessageCodec, Value
from .database import Protocol, load
from .e2e import MAX_COUNTER


class OutFrame(NamedTuple):
    """A frame ready to send: 11-bit arbitration id and data bytes."""

    arbitration_id: int
    data: bytes


_tuple_new = tuple.__new__


class E2ESender:
    """Encodes messages of one sending node and keeps their E2E alive counters.

    The first frame of each message carries counter 0; each successful :meth:`encode`
    advances it (0..14, then 0). A failed encode (:class:`EncodeError`) sends nothing
    and does not advance the counter.
    """

    def __init__(self, protocol: Protocol | None = None) -> None:
        self.protocol = protocol or load()
        self._codecs = {m.name: MessageCodec(m) for m in self.protocol.messages}
        self._counters = dict.fromkeys(self._codecs, 0)

    def encode(self, name: str, signals: Mapping[str, Value | str]) -> OutFrame:
        """Frame of message ``name`` from physical ``signals`` (DBC SI units)."""
        codec = self._codecs[name]
        # _tuple_new(OutFrame, ...) is OutFrame(...) without the Python-level __new__;
        # codec.encode_fn is codec.encode without its call
        if codec.data_id is None:
            return _tuple_new(OutFrame, (codec.frame_id, codec.encode_fn(signals, None)))
        counter = self._counters[name]
        data = codec.encode_fn(signals, counter)
        self._counters[name] = 0 if counter >= MAX_COUNTER else counter + 1  # next_counter
        return _tuple_new(OutFrame, (codec.frame_id, data))

    def counter(self, name: str) -> int:
        """Alive counter the next frame of ``name`` will carry."""
        return self._counters[name]
