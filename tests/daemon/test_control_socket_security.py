"""The control socket as an attack surface (issue 11, item 11): one daemon per socket (a lock
file), nothing but a socket is ever removed, and only our own socket on exit; the peer's
credentials (SO_PEERCRED) are checked; what a flood of clients can make one poll do is
bounded."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from structlog.testing import capture_logs
from testkit import PROTO, port_pair

from walkerd.config import WalkerConfig
from walkerd.daemon.loop import Loop
from walkerd.io import control_socket as cs
from walkerd.io.clock import SimClock
from walkerd.io.control_socket import (
    Access,
    ControlError,
    ControlServer,
    Request,
    peer_credentials,
    request,
)

OK = {"ok": True, "answered": True}


def ok(_req: Request) -> dict[str, Any]:
    return OK


def ask(server: ControlServer, line: str, handle: Callable[[Request], dict] = ok) -> dict:
    """``request`` from a thread while this thread polls the server (as the loop does)."""
    box: dict[str, Any] = {}
    th = threading.Thread(target=lambda: box.__setitem__("r", request(server.path, line)))
    th.start()
    while th.is_alive():
        server.poll(handle)
        th.join(timeout=0.005)
    return box["r"]


@pytest.fixture
def server(tmp_path: Path) -> Iterator[ControlServer]:
    s = ControlServer(str(tmp_path / "ctl.sock"))
    yield s
    s.close()


# -- one instance ---------------------------------------------------------------------------


def test_a_second_server_is_refused_and_the_first_keeps_its_socket(
    server: ControlServer,
) -> None:
    ino = os.stat(server.path).st_ino
    with pytest.raises(ControlError) as err:
        ControlServer(server.path)
    msg = str(err.value)
    assert "\n" not in msg
    assert server.lock_path in msg and f"pid {os.getpid()}" in msg
    # The survivor's socket is untouched and still answers.
    assert os.stat(server.path).st_ino == ino
    assert ask(server, "status") == OK
    server.close()
    assert not os.path.exists(server.path)  # removed on close: it was ours
    ControlServer(server.path).close()  # the lock is free again


def test_the_lock_file_names_its_holder(server: ControlServer) -> None:
    assert Path(server.lock_path).read_text().strip() == str(os.getpid())
    assert Path(server.lock_path).stat().st_mode & 0o777 == 0o600


def test_a_lock_path_that_is_not_a_regular_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "ctl.sock"
    os.mkfifo(str(path) + ".lock")  # a FIFO must neither hang nor be used
    with pytest.raises(ControlError, match="not a regular file"):
        ControlServer(str(path))
    os.unlink(str(path) + ".lock")
    os.symlink(tmp_path / "elsewhere", str(path) + ".lock")  # never followed
    with pytest.raises(ControlError, match="cannot open lock file"):
        ControlServer(str(path))
    assert not (tmp_path / "elsewhere").exists()


# -- only a socket is removed, and only ours ----------------------------------------------------


def test_a_regular_file_at_the_path_is_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "ctl.sock"
    path.write_text("precious")
    with pytest.raises(ControlError, match="is not a socket: not removing it"):
        ControlServer(str(path))
    assert path.read_text() == "precious"
    ControlServer(str(tmp_path / "other.sock")).close()  # the failed start left no lock held
    with pytest.raises(ControlError):  # and it still refuses, the file still there
        ControlServer(str(path))
    assert path.read_text() == "precious"


def test_a_directory_at_the_path_is_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "ctl.sock"
    path.mkdir()
    with pytest.raises(ControlError, match="not a socket"):
        ControlServer(str(path))
    assert path.is_dir()


def test_a_stale_socket_is_replaced(tmp_path: Path) -> None:
    path = str(tmp_path / "ctl.sock")
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(path)  # a daemon killed with SIGKILL leaves this behind (and no lock held)
    stale.close()
    s = ControlServer(path)
    try:
        assert ask(s, "status") == OK
    finally:
        s.close()


def test_close_does_not_remove_a_socket_that_is_not_ours(server: ControlServer) -> None:
    os.unlink(server.path)
    other = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    other.bind(server.path)  # someone else's socket now lives at the path
    theirs = os.stat(server.path).st_ino
    try:
        server.close()
        assert os.stat(server.path).st_ino == theirs
    finally:
        other.close()


# -- the peer's credentials -------------------------------------------------------------------


def test_peer_credentials_are_those_of_the_client(server: ControlServer) -> None:
    seen: list[cs.Peer] = []
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    c.connect(server.path)
    conn, _ = server.sock.accept()
    seen.append(peer_credentials(conn))
    conn.close()
    c.close()
    assert seen == [cs.Peer(os.getpid(), os.geteuid(), os.getegid())]


def test_the_same_uid_is_accepted(server: ControlServer) -> None:
    assert os.geteuid() in server.access.uids and 0 in server.access.uids
    assert ask(server, "status") == OK
    assert server.stats.accepted == 1 and server.stats.refused == 0


def test_a_peer_outside_the_policy_gets_one_error_line(tmp_path: Path) -> None:
    me = os.geteuid()
    others = Access(uids=frozenset({me + 4242}), gids=frozenset({os.getegid() + 4242}))
    s = ControlServer(str(tmp_path / "ctl.sock"), others)
    handled: list[Request] = []
    try:
        reply = ask(s, "goal 1 2 0", handled.append)  # type: ignore[arg-type]
    finally:
        s.close()
    assert handled == []  # never reached the daemon
    assert reply["ok"] is False
    assert reply["error"].startswith(f"permission denied: uid {me} gid {os.getegid()} ")
    assert s.stats.refused == 1 and s.stats.last_refused["pid"] == os.getpid()


def test_a_peer_in_the_group_is_accepted(tmp_path: Path) -> None:
    group = Access(uids=frozenset({os.geteuid() + 4242}), gids=frozenset({os.getegid()}))
    s = ControlServer(str(tmp_path / "ctl.sock"), group)
    try:
        assert ask(s, "status") == OK
    finally:
        s.close()
    assert os.stat(tmp_path / "ctl.sock.lock")  # the lock stays (never removed)


def test_the_configured_group_is_resolved_and_an_unknown_one_refused() -> None:
    gid = os.getegid()
    a = Access.for_group(str(gid), own_uid=12345)
    assert a.uids == {0, 12345} and a.gids == {gid} and a.group
    assert a.allows(cs.Peer(1, 999, gid)) and a.allows(cs.Peer(1, 0, 999))
    assert not a.allows(cs.Peer(1, 999, gid + 1))
    assert Access.for_group(None, own_uid=12345) == Access(frozenset({0, 12345}))
    with pytest.raises(ControlError, match=r"daemon\.control_group: no group 'no-such-group-h5'"):
        Access.for_group("no-such-group-h5")


def client_as(uid: int, path: str) -> tuple[int, int]:
    """Fork a client that becomes ``uid`` (and gid ``uid``) and sends ``status``; its pid and
    the read end of a pipe carrying the reply (no exec: the venv's interpreter may be
    unreadable to that user)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: only socket calls, then _exit
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as c:
                c.settimeout(30)
                c.connect(path)
                c.sendall(b"status\n")
                os.write(w, c.recv(4096))
        except BaseException as exc:
            os.write(w, f"client failed: {exc}".encode())
        finally:
            os._exit(0)
    os.close(w)
    return pid, r


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run a client as another user")
def test_another_user_is_refused_by_the_default_policy() -> None:
    """A real client as uid 65534 (nobody), even with the socket file open to all (0666):
    SO_PEERCRED, not the file mode, is what refuses it."""
    d = tempfile.mkdtemp(prefix="walkerd-ctl-")
    os.chmod(d, 0o755)
    path = os.path.join(d, "ctl.sock")
    s = ControlServer(path)
    os.chmod(path, 0o666)
    try:
        pid, r = client_as(65534, path)
        end = time.monotonic() + 30
        while os.waitpid(pid, os.WNOHANG) == (0, 0) and time.monotonic() < end:
            s.poll(ok)
            time.sleep(0.005)
        out = os.read(r, 4096).decode()
        os.close(r)
    finally:
        s.close()
    assert '"ok": false' in out and "permission denied: uid 65534 gid 65534" in out, out
    assert s.stats.refused == 1 and s.stats.accepted == 0


# -- bounded work per poll --------------------------------------------------------------------


def test_a_flood_of_clients_is_bounded_per_poll(server: ControlServer) -> None:
    clients, refused_by_kernel = [], 0
    for _ in range(40):
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.setblocking(False)
        try:
            c.connect(server.path)
        except BlockingIOError:  # the backlog is full: the kernel says no, not the tick
            refused_by_kernel += 1
            c.close()
            continue
        c.send(b"status\n")
        clients.append(c)
    assert len(clients) <= cs.BACKLOG + 1 and refused_by_kernel >= 40 - (cs.BACKLOG + 1)
    calls: list[int] = []
    polls = 0
    while server.stats.answered < len(clients):
        before = len(calls)
        server.poll(lambda r: calls.append(1) or OK)  # type: ignore[func-returns-value]
        polls += 1
        assert len(calls) - before <= cs.MAX_ANSWER_PER_POLL
        assert len(server.pending) <= cs.MAX_OPEN
        assert polls < 100
    assert polls >= len(clients) / cs.MAX_ANSWER_PER_POLL
    for c in clients:
        c.setblocking(True)
        c.settimeout(5)
        assert c.recv(4096).startswith(b'{"ok": true')
        c.close()


def test_accepts_per_poll_are_bounded(server: ControlServer, monkeypatch) -> None:
    monkeypatch.setattr(cs, "BACKLOG", 64)
    server.sock.listen(64)  # a large backlog, to see the per-poll cap itself
    clients = []
    for _ in range(20):
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.connect(server.path)
        clients.append(c)  # connected, silent
    server.poll(ok)
    assert server.stats.accepted == cs.MAX_ACCEPT_PER_POLL
    for _ in range(10):
        server.poll(ok)
    assert len(server.pending) == cs.MAX_OPEN  # silent ones held, no more than this
    for c in clients:
        c.close()


def test_a_long_request_is_read_up_to_the_limit_only(server: ControlServer) -> None:
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    c.connect(server.path)
    c.sendall(b"x" * 4000)  # no newline
    handled: list[Request] = []
    for _ in range(5):
        server.poll(handled.append)  # type: ignore[arg-type]
    c.settimeout(5)
    reply = c.recv(65536)
    c.close()
    assert handled == []
    assert b'"ok": false' in reply and b"unknown request" in reply
    # The request echoed in the error is cut at the limit (its longest run of x: the reply's
    # help text has an x of its own, in pose-fix).
    assert max(map(len, re.findall(rb"x+", reply))) <= cs.MAX_REQUEST


# -- walkerd run ----------------------------------------------------------------------------


@pytest.mark.slow  # two fresh interpreters
def test_a_second_walkerd_run_exits_2_with_one_line(tmp_path: Path) -> None:
    sock = str(tmp_path / "c.sock")
    argv = [sys.executable, "-m", "walkerd", "run", "--bus-interface", "virtual"]
    first = subprocess.Popen(
        [*argv, "--bus-channel", "walkerd-lock-test", "--control-socket", sock],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        end = time.monotonic() + 60
        while True:
            try:
                assert request(sock, "status")["mode"] == "STARTING"
                break
            except ControlError:
                assert first.poll() is None and time.monotonic() < end
                time.sleep(0.05)
        second = subprocess.run(
            [*argv, "--bus-channel", "walkerd-lock-test-2", "--control-socket", sock],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 2 and second.stdout == ""
        assert second.stderr.count("\n") == 1
        assert f"{sock}.lock (pid {first.pid})" in second.stderr
        assert request(sock, "status")["ok"]  # the first one still answers
    finally:
        first.terminate()
        first.wait(timeout=30)
    assert first.returncode == 0
    assert not os.path.exists(sock)


def test_the_loop_logs_a_refusal_as_a_warning_and_counts_it(
    tmp_path: Path, cfg: WalkerConfig
) -> None:
    others = Access(uids=frozenset({os.geteuid() + 4242}))
    server = ControlServer(str(tmp_path / "ctl.sock"), others)
    clock = SimClock()
    with port_pair("ctl") as (a, _b):
        loop = Loop(cfg, a, clock, PROTO, control=server)
        box: dict[str, Any] = {}
        th = threading.Thread(target=lambda: box.__setitem__("r", request(server.path, "status")))
        with capture_logs() as logs:
            th.start()
            while th.is_alive():
                loop.tick(clock.now())
                clock.sleep_until(clock.now() + 0.01)
                th.join(timeout=0.005)
            loop.tick(clock.now())
        server.close()
    assert box["r"]["ok"] is False and "permission denied" in box["r"]["error"]
    (warning,) = [e for e in logs if e["event"] == "control_refused"]
    assert warning["log_level"] == "warning" and warning["last"]["pid"] == os.getpid()
    assert loop.status()["control"]["refused"] == 1
