"""The plant emulator in a process of its own, linked to the daemon by a Unix socket pair
(bench only: this kernel has no CAN, and python-can's ``virtual`` bus is in-process).

In production the daemon is alone in its process and the plant is the walker's hardware.
With the emulator as a thread of the daemon's process (:func:`walkerd.rig.pair.start_world`)
its integration competes for the interpreter: the tick is interrupted at the GIL's switch
interval and resumes with its caches cold, which its CPU time counts. Here the emulator runs
in a forked child, advanced to the monotonic clock (the system's, shared by both processes)
every millisecond, and each CAN frame is one datagram of an ``AF_UNIX`` ``SOCK_SEQPACKET``
pair (the 11-bit id in two bytes, then the data): a receive or a send is one system call,
as on SocketCAN, and no traffic leaves the machine.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket
import time
from collections.abc import Callable
from typing import Any

from walkerd.io.bus import RxFrame

_ID_BYTES = 2


class DatagramPort:
    """One end of the link: a :class:`walkerd.io.bus.Port`. ``drain`` never blocks; a send
    the socket refuses (full, or the other end gone) is ``False``, counted."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.send_errors = 0
        self.last_error: str | None = None

    def drain(self, limit: int = 10_000) -> list[RxFrame]:
        out: list[RxFrame] = []
        recv = self.sock.recv
        for _ in range(limit):
            try:
                d = recv(_ID_BYTES + 8)
            except BlockingIOError:
                break
            except OSError as exc:
                self.last_error = str(exc)
                break
            if not d:  # the other end closed
                break
            out.append(RxFrame(int.from_bytes(d[:_ID_BYTES], "little"), d[_ID_BYTES:]))
        return out

    def send(self, frame_id: int, data: bytes, timeout: float = 0.0) -> bool:
        try:
            self.sock.send(frame_id.to_bytes(_ID_BYTES, "little") + data)
        except OSError as exc:  # (BlockingIOError: full)
            self.send_errors += 1
            self.last_error = str(exc)
            return False
        return True

    def close(self) -> None:
        self.sock.close()


def link() -> tuple[DatagramPort, socket.socket]:
    """The daemon's end of a new link, and the socket of the other end (for the child)."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for s in (a, b):  # room for a second of traffic either way
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return DatagramPort(a), b


def _world(
    make_emulator: Callable[[DatagramPort], Any],
    sock: socket.socket,
    theirs: socket.socket | None,
    stop: Any,
) -> None:
    if theirs is not None:
        theirs.close()  # (the daemon's end, inherited: its close must reach us as EOF)
    parent = os.getppid()
    emu = make_emulator(DatagramPort(sock))
    ready = time.monotonic()
    while not stop.is_set() and os.getppid() == parent:  # (an orphan stops)
        emu.advance_to(max(time.monotonic(), ready))
        time.sleep(0.001)
    sock.close()


def start_process_world(
    make_emulator: Callable[[DatagramPort], Any],
    sock: socket.socket,
    theirs: DatagramPort | None = None,
) -> Callable[[], None]:
    """Run ``make_emulator(port)``'s emulator in a forked child on the link's other end
    ``sock``, advanced to the monotonic clock every millisecond, until the returned function
    stops it or this process ends; ``sock`` is closed here, and ``theirs`` (the daemon's
    end) in the child."""
    ctx = mp.get_context("fork")
    stop = ctx.Event()
    args = (make_emulator, sock, None if theirs is None else theirs.sock, stop)
    child = ctx.Process(target=_world, args=args, daemon=True)
    child.start()
    sock.close()  # (the child has its copy)

    def halt() -> None:
        stop.set()
        child.join(timeout=5.0)
        if child.is_alive():
            child.kill()
            child.join()

    return halt
