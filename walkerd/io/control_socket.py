"""The local control socket: ``walkerd goal X Y THETA``, ``walkerd status``, ``walkerd reset``.

A ``SOCK_STREAM`` UNIX socket; one request line per connection, one JSON line back:

    goal X Y THETA      set the goal pose (m, m, rad): {"ok": true}
    clear               drop the goal (Kc): {"ok": true}
    reset               clear a latched fault (if the inputs are healthy): {"ok": true}
    status              the daemon's status object
    config              the effective configuration

The server never blocks the loop: it accepts and reads without waiting, keeping partial
requests for the next tick, and drops a connection that sends more than a line or stays
silent too long.
"""

from __future__ import annotations

import contextlib
import enum
import json
import math
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from walkerd.errors import WalkerdError

MAX_REQUEST = 256
MAX_PENDING_TICKS = 100


class ControlError(WalkerdError, RuntimeError):
    """The control socket cannot be opened or reached (one line, for the command line)."""


class Verb(enum.StrEnum):
    """The requests the socket takes (the first word of a request line)."""

    GOAL = "goal"
    CLEAR = "clear"
    RESET = "reset"
    STATUS = "status"
    CONFIG = "config"


@dataclass(frozen=True)
class Request:
    """A parsed request: ``verb`` and, for ``goal``, the pose (m, m, rad)."""

    verb: Verb
    pose: tuple[float, float, float] | None = None


def parse(line: str) -> Request | str:
    """A :class:`Request`, or the error message for a bad line."""
    words = line.split()
    if not words:
        return "empty request"
    verb, args = words[0].lower(), words[1:]
    if verb == Verb.GOAL:
        if len(args) != 3:
            return "goal takes X Y THETA (m, m, rad)"
        try:
            pose = tuple(float(a) for a in args)
        except ValueError:
            return f"goal: not numbers: {' '.join(args)}"
        if not all(math.isfinite(v) for v in pose):
            return "goal: values must be finite"
        return Request(Verb.GOAL, pose)  # type: ignore[arg-type]  # three floats, checked above
    if verb in (Verb.STATUS, Verb.RESET, Verb.CLEAR, Verb.CONFIG) and not args:
        return Request(Verb(verb))
    return f"unknown request {line.strip()!r} (goal X Y THETA | clear | reset | status | config)"


class ControlServer:
    """Non-blocking server; ``poll(handle)`` answers every complete request."""

    def __init__(self, path: str) -> None:
        self.path = path
        try:
            if os.path.exists(path):
                os.unlink(path)  # a stale socket from a previous run
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
            self.sock.bind(path)
            os.chmod(path, 0o660)
            self.sock.listen(8)
            self.sock.setblocking(False)
        except OSError as exc:
            raise ControlError(f"cannot open control socket {path}: {exc.strerror or exc}") from exc
        self.pending: list[list[Any]] = []  # [conn, buffer, ticks waited]

    def poll(self, handle: Callable[[Request], dict[str, Any]]) -> None:
        """Accept, read and answer without blocking; ``handle`` maps a request to a reply."""
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            conn.setblocking(False)
            self.pending.append([conn, b"", 0])
        keep = []
        for item in self.pending:
            conn, buf, waited = item
            try:
                chunk = conn.recv(MAX_REQUEST)
                buf += chunk
                closed = chunk == b""
            except (BlockingIOError, InterruptedError):
                closed = False
            except OSError:
                conn.close()
                continue
            if b"\n" in buf or closed or len(buf) >= MAX_REQUEST:
                line = buf.split(b"\n", 1)[0].decode("utf-8", "replace")
                req = parse(line)
                reply = {"ok": False, "error": req} if isinstance(req, str) else handle(req)
                with contextlib.suppress(OSError):
                    conn.sendall((json.dumps(reply) + "\n").encode())
                conn.close()
            elif waited + 1 >= MAX_PENDING_TICKS:
                conn.close()
            else:
                keep.append([conn, buf, waited + 1])
        self.pending = keep

    def close(self) -> None:
        for conn, _, _ in self.pending:
            conn.close()
        self.sock.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)


def request(path: str, line: str, timeout: float = 2.0) -> dict[str, Any]:
    """Client side: send one request line, return the JSON reply."""
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout)
            s.connect(path)
            s.sendall(line.encode() + b"\n")
            data = b""
            while not data.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
    except OSError as exc:
        raise ControlError(f"cannot reach walkerd at {path}: {exc.strerror or exc}") from exc
    try:
        return json.loads(data)
    except ValueError as exc:
        raise ControlError(f"bad reply from walkerd at {path}: {data[:80]!r}") from exc
