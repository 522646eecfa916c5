"""The local control socket: ``walkerd goal X Y THETA``, ``walkerd status``, ``walkerd reset``.

A ``SOCK_STREAM`` UNIX socket; one request line per connection, one JSON line back:

    goal X Y THETA      set the goal pose (m, m, rad): {"ok": true}
    pose-fix X Y THETA SIGMA_XY SIGMA_THETA
                        an external localiser's pose (m, m, rad) and its 1-sigma
                        uncertainty (m, rad): {"ok": true} (fused, or rejected, logged)
    clear               drop the goal (Kc): {"ok": true}
    reset               clear a latched fault (if the inputs are healthy): {"ok": true}
    status              the daemon's status object
    config              the effective configuration

The server never blocks the loop: it accepts and reads without waiting, keeping partial
requests for the next tick, and drops a connection that sends more than a line or stays
silent too long. What one tick does is bounded: a small listen backlog (:data:`BACKLOG`),
at most :data:`MAX_ACCEPT_PER_POLL` new connections and :data:`MAX_ANSWER_PER_POLL`
answers per poll, at most :data:`MAX_OPEN` connections open, :data:`MAX_REQUEST` bytes per
request. A flood of clients waits in the kernel's backlog (and is then refused by the
kernel), never in the tick.

Who may talk to it (:class:`Access`): the peer's credentials (``SO_PEERCRED``: pid, uid,
gid) are checked on accept. Allowed: uid 0, the daemon's own uid and, when
``daemon.control_group`` names a group, a peer whose gid is that group or whose user is a
listed member of it. Anyone else gets one error line and the connection is closed.

One daemon per socket: a lock file beside it (``PATH.lock``, ``flock`` exclusive, held for
the server's lifetime, the holder's pid written in it; never removed, so that two starts
cannot each lock a different file). A second server on the same path fails with
:class:`ControlError` naming the lock and its holder. Only a socket is ever removed:
anything else at the path is an error and stays, and on close the socket is removed only if
it is still the one this server bound (same device and inode).
"""

from __future__ import annotations

import contextlib
import enum
import errno
import fcntl
import grp
import json
import math
import os
import pwd
import socket
import stat
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from walkerd.errors import WalkerdError

MAX_REQUEST = 256
"""Bytes of a request line (a longer one is cut there and answered as it is)."""
MAX_PENDING_TICKS = 100
"""Polls (ticks) a connection may stay silent before it is dropped."""
BACKLOG = 4
"""The listen backlog: connections the kernel holds before it refuses more."""
MAX_ACCEPT_PER_POLL = 4
"""New connections taken per poll (per tick)."""
MAX_ANSWER_PER_POLL = 4
"""Requests answered per poll; further complete ones wait for the next tick."""
MAX_OPEN = 16
"""Connections open at once; beyond it none is accepted until some are answered."""
_UCRED = struct.Struct("3i")  # struct ucred {pid_t pid; uid_t uid; gid_t gid;}


class ControlError(WalkerdError, RuntimeError):
    """The control socket cannot be opened or reached (one line, for the command line)."""


class Verb(enum.StrEnum):
    """The requests the socket takes (the first word of a request line)."""

    GOAL = "goal"
    POSE_FIX = "pose-fix"
    CLEAR = "clear"
    RESET = "reset"
    STATUS = "status"
    CONFIG = "config"


@dataclass(frozen=True)
class Request:
    """A parsed request: ``verb`` and, for ``goal`` and ``pose-fix``, the pose (m, m, rad);
    for ``pose-fix`` its 1-sigma uncertainty (m, rad)."""

    verb: Verb
    pose: tuple[float, float, float] | None = None
    sigma: tuple[float, float] | None = None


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
    if verb == Verb.POSE_FIX:
        if len(args) != 5:
            return "pose-fix takes X Y THETA SIGMA_XY SIGMA_THETA (m, m, rad, m, rad)"
        try:
            vals = tuple(float(a) for a in args)
        except ValueError:
            return f"pose-fix: not numbers: {' '.join(args)}"
        if not all(math.isfinite(v) for v in vals):
            return "pose-fix: values must be finite"
        if vals[3] < 0.0 or vals[4] < 0.0:
            return "pose-fix: the sigmas must not be negative"
        return Request(Verb.POSE_FIX, vals[:3], vals[3:])  # type: ignore[arg-type]  # checked
    if verb in (Verb.STATUS, Verb.RESET, Verb.CLEAR, Verb.CONFIG) and not args:
        return Request(Verb(verb))
    return (
        f"unknown request {line.strip()!r} "
        "(goal X Y THETA | pose-fix X Y THETA SIGMA_XY SIGMA_THETA | clear | reset | status "
        "| config)"
    )


# -- who may connect --------------------------------------------------------------------------


@dataclass(frozen=True)
class Peer:
    """The credentials of a connected client (``SO_PEERCRED``)."""

    pid: int
    uid: int
    gid: int


def peer_credentials(conn: socket.socket) -> Peer:
    """The pid, uid and gid of the process at the other end of a connected UNIX socket."""
    pid, uid, gid = _UCRED.unpack(
        conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _UCRED.size)
    )
    return Peer(pid, uid, gid)


@dataclass(frozen=True)
class Access:
    """Who may use the socket: a peer whose uid is in ``uids``, whose gid is in ``gids``, or
    whose uid is a listed member of the group (``member_uids``). Built once, at start-up."""

    uids: frozenset[int]
    gids: frozenset[int] = frozenset()
    member_uids: frozenset[int] = frozenset()
    group: str | None = None

    @classmethod
    def for_group(cls, group: str | None, own_uid: int | None = None) -> Access:
        """Root and ``own_uid`` (default: this process's effective uid), and ``group`` (a
        name or a numeric gid) if given. Raises :class:`ControlError` for an unknown group."""
        uids = frozenset({0, os.geteuid() if own_uid is None else own_uid})
        if group is None:
            return cls(uids)
        try:
            g = grp.getgrgid(int(group)) if group.isdigit() else grp.getgrnam(group)
        except (KeyError, OverflowError) as exc:
            raise ControlError(f"daemon.control_group: no group {group!r} on this system") from exc
        members = set()
        for name in g.gr_mem:
            with contextlib.suppress(KeyError):
                members.add(pwd.getpwnam(name).pw_uid)
        return cls(uids, frozenset({g.gr_gid}), frozenset(members), g.gr_name)

    def allows(self, peer: Peer) -> bool:
        """Whether ``peer`` may send requests."""
        return peer.uid in self.uids or peer.gid in self.gids or peer.uid in self.member_uids

    def refusal(self, peer: Peer) -> str:
        """The one-line error a refused peer gets back."""
        who = "root or the daemon's user" + (f" or in group {self.group}" if self.group else "")
        return (
            f"permission denied: uid {peer.uid} gid {peer.gid} is not {who} (daemon.control_group)"
        )


# -- one instance, and only our own socket is ever removed --------------------------------------


def _take_lock(path: str) -> int:
    """Open and ``flock`` the lock file, write our pid in it; the fd (the lock lives as long
    as it is open). Raises :class:`ControlError` when another process holds it."""
    flags = os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK
    try:
        fd = os.open(path, flags, 0o600)
    except OSError as exc:
        raise ControlError(f"cannot open lock file {path}: {exc.strerror or exc}") from exc
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ControlError(f"lock file {path} is not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise ControlError(f"cannot lock {path}: {exc.strerror or exc}") from exc
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            pid = f"pid {holder}" if holder.isdigit() else "pid unknown"
            raise ControlError(
                f"another walkerd holds {path} ({pid}): one daemon per control socket"
            ) from exc
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _clear_path(path: str) -> None:
    """Remove a stale socket at ``path`` (we hold the lock, so its daemon is gone); refuse
    anything that is not a socket."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ControlError(f"cannot inspect {path}: {exc.strerror or exc}") from exc
    if not stat.S_ISSOCK(st.st_mode):
        raise ControlError(f"{path} exists and is not a socket: not removing it")
    try:
        os.unlink(path)
    except OSError as exc:
        raise ControlError(f"cannot remove stale socket {path}: {exc.strerror or exc}") from exc


# -- the server -----------------------------------------------------------------------------------


@dataclass
class _Conn:
    sock: socket.socket
    buf: bytes = b""
    waited: int = 0


@dataclass
class ControlStats:
    """The server's counters (``walkerd status``: ``control``)."""

    accepted: int = 0
    refused: int = 0
    answered: int = 0
    dropped: int = 0
    last_refused: dict[str, int] = field(default_factory=dict)
    """pid, uid and gid of the last refused peer."""


class ControlServer:
    """Non-blocking server; ``poll(handle)`` answers complete requests, a bounded number
    per call. ``access`` says who may connect (default: root and this process's user)."""

    def __init__(self, path: str, access: Access | None = None) -> None:
        self.path = path
        self.lock_path = path + ".lock"
        self.access = access or Access.for_group(None)
        self.stats = ControlStats()
        self.pending: list[_Conn] = []
        self._lock_fd = _take_lock(self.lock_path)
        try:
            _clear_path(path)
            self.sock = self._bind(path)
        except OSError as exc:
            os.close(self._lock_fd)
            raise ControlError(f"cannot open control socket {path}: {exc.strerror or exc}") from exc
        except BaseException:
            os.close(self._lock_fd)
            raise

    def _bind(self, path: str) -> socket.socket:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            sock.bind(path)
            st = os.stat(path)
            self._bound = (st.st_dev, st.st_ino)
            os.chmod(path, 0o660)
            if self.access.gids:
                try:
                    os.chown(path, -1, min(self.access.gids))
                except OSError as exc:
                    raise ControlError(
                        f"cannot give {path} to group {self.access.group}: "
                        f"{exc.strerror or exc} (is the daemon's user in it?)"
                    ) from exc
            sock.listen(BACKLOG)
            sock.setblocking(False)
        except BaseException:
            sock.close()
            raise
        return sock

    def _accept(self) -> None:
        for _ in range(MAX_ACCEPT_PER_POLL):
            if len(self.pending) >= MAX_OPEN:
                return
            try:
                conn, _ = self.sock.accept()
            except OSError:  # BlockingIOError: nobody waiting; anything else: next tick
                return
            conn.setblocking(False)
            try:
                peer = peer_credentials(conn)
            except OSError:
                conn.close()
                self.stats.dropped += 1
                continue
            if not self.access.allows(peer):
                with contextlib.suppress(OSError):  # read what it sent: no reset on close
                    conn.recv(MAX_REQUEST)
                self.stats.refused += 1
                self.stats.last_refused = {"pid": peer.pid, "uid": peer.uid, "gid": peer.gid}
                _reply(conn, {"ok": False, "error": self.access.refusal(peer)})
                continue
            self.stats.accepted += 1
            self.pending.append(_Conn(conn))

    def poll(self, handle: Callable[[Request], dict[str, Any]]) -> None:
        """Accept, read and answer without blocking; ``handle`` maps a request to a reply."""
        self._accept()
        keep, answered = [], 0
        for c in self.pending:
            if answered >= MAX_ANSWER_PER_POLL:
                keep.append(c)
                continue
            try:
                chunk = c.sock.recv(MAX_REQUEST - len(c.buf))
                c.buf += chunk
                closed = chunk == b""
            except (BlockingIOError, InterruptedError):
                closed = False
            except OSError:
                c.sock.close()
                self.stats.dropped += 1
                continue
            if b"\n" in c.buf or closed or len(c.buf) >= MAX_REQUEST:
                req = parse(c.buf.split(b"\n", 1)[0].decode("utf-8", "replace"))
                _reply(c.sock, {"ok": False, "error": req} if isinstance(req, str) else handle(req))
                answered += 1
                self.stats.answered += 1
            elif c.waited + 1 >= MAX_PENDING_TICKS:
                c.sock.close()
                self.stats.dropped += 1
            else:
                c.waited += 1
                keep.append(c)
        self.pending = keep

    def close(self) -> None:
        """Close every connection, remove the socket if it is still ours, drop the lock."""
        for c in self.pending:
            c.sock.close()
        self.pending = []
        self.sock.close()
        with contextlib.suppress(OSError):
            st = os.lstat(self.path)
            if stat.S_ISSOCK(st.st_mode) and (st.st_dev, st.st_ino) == self._bound:
                os.unlink(self.path)
        if self._lock_fd >= 0:
            os.close(self._lock_fd)
            self._lock_fd = -1


def _reply(conn: socket.socket, reply: dict[str, Any]) -> None:
    """Send one JSON line without waiting (a client that does not read loses it), close."""
    with contextlib.suppress(OSError):
        conn.sendall((json.dumps(reply) + "\n").encode())
    conn.close()


def request(path: str, line: str, timeout: float = 2.0) -> dict[str, Any]:
    """Client side: send one request line, return the JSON reply."""
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout)
            s.connect(path)
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                s.sendall(line.encode() + b"\n")  # a refusal may come (and close) first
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
