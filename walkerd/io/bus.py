"""The CAN adapter: python-can on one side, ``(frame_id, data)`` pairs on the other.

Only this module converts python-can messages. The bus is built from walkerd's own
configuration alone (``ignore_config=True``: no ``~/can.conf`` or environment merged in).
Receive filters admit only the protocol's ids: in the kernel on SocketCAN, and in
:class:`CanPort` itself on every other interface. (python-can's own software filtering is
not used there: ``recv(timeout=0)`` gives up at the first frame it filters out, so a flood
of foreign ids would leave the real frames queued and starve the loop.)
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import can

from walkerd.errors import WalkerdError

# Never allowed: its traffic leaves the machine.
FORBIDDEN_INTERFACES = frozenset({"udp_multicast"})


class BusError(WalkerdError, RuntimeError):
    """The bus cannot be opened or used (one line, for the command line)."""


@dataclass(frozen=True)
class RxFrame:
    """A received frame: arbitration id, payload, and python-can's flags."""

    frame_id: int
    data: bytes
    is_extended_id: bool = False
    is_error_frame: bool = False
    is_remote_frame: bool = False


class Port(Protocol):
    """What the loop and the emulator need of a CAN port (:class:`CanPort` is the real one;
    :class:`walkerd.rig.capture.TapPort` wraps one). ``drain`` never blocks; ``send`` reports a
    refused frame as ``False`` (counted in ``send_errors``, why in ``last_error``)."""

    @property
    def send_errors(self) -> int: ...
    @property
    def last_error(self) -> str | None: ...

    def drain(self, limit: int = 10_000) -> list[RxFrame]: ...
    def send(self, frame_id: int, data: bytes, timeout: float = 0.0) -> bool: ...
    def close(self) -> None: ...


def open_bus(
    interface: str,
    channel: str,
    *,
    receive_ids: Iterable[int] | None = None,
    bitrate: int | None = None,
    receive_own_messages: bool = False,
) -> can.BusABC:
    """Open a python-can bus; raise :class:`BusError` with one clear line on failure.

    ``receive_ids``: standard ids to admit (exact-match filters); ``None`` admits all.
    """
    if interface in FORBIDDEN_INTERFACES:
        raise BusError(
            f"bus interface {interface!r} is not allowed (its traffic leaves the machine)"
        )
    filters = None
    if receive_ids is not None and interface == "socketcan":
        filters = [
            {"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(set(receive_ids))
        ]
    kwargs: dict[str, Any] = {
        "ignore_config": True,
        "receive_own_messages": receive_own_messages,
    }
    if bitrate is not None and interface not in ("socketcan", "virtual"):
        kwargs["bitrate"] = bitrate
    try:
        bus = can.Bus(interface=interface, channel=channel, can_filters=filters, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise BusError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
    return bus


class CanPort:
    """Frames in and out of one python-can bus, without blocking.

    ``drain()`` returns every frame already received whose id is in ``accept_ids`` (all
    when ``None``; error frames always), counting the others in ``filtered``; ``send()``
    writes one frame and reports failure (a full transmit queue, bus-off) as ``False``
    instead of raising, so the caller's loop never dies on a bus error.
    """

    def __init__(self, bus: can.BusABC, accept_ids: Iterable[int] | None = None) -> None:
        self.bus = bus
        self.accept = None if accept_ids is None else frozenset(accept_ids)
        self.send_errors = 0
        self.error_frames = 0
        self.filtered = 0
        self.last_error: str | None = None

    def drain(self, limit: int = 10_000) -> list[RxFrame]:
        """Every frame waiting; at most ``limit`` read, so a flood cannot stall a tick."""
        out: list[RxFrame] = []
        recv, accept, new = self.bus.recv, self.accept, object.__new__
        for _ in range(limit):
            try:
                msg = recv(timeout=0.0)
            except (can.CanError, OSError) as exc:
                self.last_error = str(exc)
                break
            if msg is None:
                break
            if msg.is_error_frame:
                self.error_frames += 1
            elif accept is not None and (msg.is_extended_id or msg.arbitration_id not in accept):
                self.filtered += 1
                continue
            # RxFrame(...) without the frozen dataclass's __init__ (one object.__setattr__
            # per field): the same fields, in the same order, so the very same object.
            frame = new(RxFrame)
            frame.__dict__.update(
                frame_id=msg.arbitration_id,
                data=bytes(msg.data),
                is_extended_id=msg.is_extended_id,
                is_error_frame=msg.is_error_frame,
                is_remote_frame=msg.is_remote_frame,
            )
            out.append(frame)
        return out

    def send(self, frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        """Send one standard frame; ``False`` (counted) when the bus refuses it."""
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        try:
            self.bus.send(msg, timeout=timeout)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self.last_error = str(exc)
            return False
        return True

    def close(self) -> None:
        self.bus.shutdown()


def open_port(
    interface: str,
    channel: str,
    receive_ids: Iterable[int] | None = None,
    bitrate: int | None = None,
) -> CanPort:
    """:func:`open_bus` and a :class:`CanPort` that admits only ``receive_ids``."""
    ids = None if receive_ids is None else list(receive_ids)
    return CanPort(open_bus(interface, channel, receive_ids=ids, bitrate=bitrate), ids)
