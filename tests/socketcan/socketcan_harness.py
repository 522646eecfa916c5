"""Helpers of the SocketCAN tests: candump recording and parsing, child processes with
JSON-line logs, a live bus watcher, a stand-in for systemd's notification socket, and the
test configuration. Imported by conftest.py and the tests (this folder is on sys.path)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import can
import pytest
import yaml

from firmware_protocol import FrameStatus, Receiver, load

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "s-shape.yaml"
"""The walk of the SocketCAN tests: the paper's S-shape."""

CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
_LINE = re.compile(r"\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(R\d*|[0-9A-Fa-f]*)$")


@dataclass(frozen=True)
class LogFrame:
    """One frame of a ``candump -L`` log."""

    timestamp: float
    channel: str
    can_id: int
    """Arbitration id; for an error frame, the error class bits (linux/can/error.h)."""
    data: bytes
    is_extended_id: bool
    is_error_frame: bool
    is_remote_frame: bool


def parse_candump_log(text: str) -> list[LogFrame]:
    """Frames of a ``candump -L`` log (classical CAN; an unknown line raises ValueError).

    python-can's reader marks only bus-error-class frames as error frames, so the log is
    read here: an 8-digit id with CAN_ERR_FLAG is an error frame of any class.
    """
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        m = _LINE.match(line.strip())
        if m is None:
            raise ValueError(f"candump log line {n}: {line!r}")
        ts, channel, ident, payload = m.groups()
        raw = int(ident, 16)
        remote = payload.upper().startswith("R")
        out.append(
            LogFrame(
                float(ts),
                channel,
                raw & CAN_EFF_MASK,
                b"" if remote else bytes.fromhex(payload),
                len(ident) == 8 and not raw & CAN_ERR_FLAG,
                bool(raw & CAN_ERR_FLAG),
                remote,
            )
        )
    return out


SYNC_ID = 0x7FF
"""Id of the frames that show candump is recording (not in the protocol; dropped by stop())."""


class Candump:
    """``candump -L`` of one link, as its own process, writing a log file.

    Started, it sends frames with :data:`SYNC_ID` until one shows in the log, so no frame
    sent afterwards can be missed; :meth:`stop` drops those frames.
    """

    def __init__(
        self, channel: str, path: Path, errors: bool = False, keep: Path | None = None
    ) -> None:
        exe = shutil.which("candump")
        if exe is None:
            pytest.fail("candump not found (apt-get install can-utils)")
        self.path = path
        self.keep = keep  # copied there when stopped (the log itself stays on a local disk)
        self._out = path.open("wb")
        # -L: log format "(time) link id#data"; ",#FFFFFFFF": error frames too (error mask).
        spec = f"{channel},#FFFFFFFF" if errors else channel
        self.proc = subprocess.Popen([exe, "-L", spec], stdout=self._out, stderr=subprocess.PIPE)
        with can.Bus(interface="socketcan", channel=channel, ignore_config=True) as bus:
            end = time.monotonic() + 30.0
            while f"{SYNC_ID:03X}#".encode() not in path.read_bytes():
                if self.proc.poll() is not None:
                    pytest.fail(f"candump exited: {self.proc.stderr.read().decode().strip()}")
                if time.monotonic() > end:
                    pytest.fail("candump did not record within 30 s")
                bus.send(can.Message(arbitration_id=SYNC_ID, is_extended_id=False, data=b"sync"))
                time.sleep(0.05)

    def stop(self) -> list[LogFrame]:
        """Stop recording; the frames of the log, sync frames dropped."""
        if self.proc.poll() is None:
            time.sleep(0.3)  # let the last frames reach it
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self._out.closed:
            self._out.close()
            if self.keep is not None and self.keep != self.path:
                shutil.copyfile(self.path, self.keep)
        return [
            f
            for f in parse_candump_log(self.path.read_text())
            if f.is_error_frame or f.can_id != SYNC_ID
        ]


class CanLogger:
    """python-can's ``python -m can.logger`` of one link, as its own process, writing
    ``path`` (format by suffix: ``.asc``, ``.log``, ...); recording once it has said so (its
    socket is bound before). :meth:`stop` ends it with SIGINT (it closes the file then)."""

    def __init__(self, channel: str, path: Path, keep: Path | None = None) -> None:
        self.path, self.keep = path, keep
        argv = [sys.executable, "-u", "-m", "can.logger", "-i", "socketcan", "-c", channel]
        self.proc = Proc([*argv, "-f", str(path)], path.with_name(path.name + ".out"))
        end = time.monotonic() + 180.0  # (imports over 9p under TCG are slow)
        while not any("Can Logger (Started" in line for line in self.proc.lines):
            if self.proc.proc.poll() is not None:
                pytest.fail("can.logger exited: " + "\n".join(self.proc.lines[-5:]))
            if time.monotonic() > end:
                pytest.fail("can.logger did not start within 180 s")
            time.sleep(0.1)

    def stop(self) -> int:
        time.sleep(0.3)  # let the last frames reach it
        rc = self.proc.stop(signal.SIGINT)
        if self.keep is not None and self.keep != self.path and self.path.exists():
            shutil.copyfile(self.path, self.keep)
        return rc


# --- walkerd, walker-plant and the bus, as separate processes ---------------------------

BIN = Path(sys.executable).parent
SLOW_GUEST = "VCAN_VM_SCRATCH" in os.environ
"""Inside the tools/vcan_vm guest (TCG, some 30x slower than the host) a replan takes 10-60 ms
of CPU and a plain tick about 10 ms, so the daemon ticks every 40 ms with a 35 ms replan
budget instead of 10 ms and 5 ms (still within BrakeCommand's 50 ms timeout), and a fault
clears once the inputs are healthy for 0.1 s (``fault_clear_s``, instead of 1 s): a slow
tick there now and then trips the brake node's timeout, and a latched second of Kc each
time would stop the walk from being guided. Everything else is production."""


def need_binaries(*names: str) -> dict[str, str]:
    """Full paths of the venv's console scripts; skip with the reason when one is missing."""
    found = {}
    for name in names:
        path = BIN / name
        if not path.is_file():
            pytest.skip(f"{name} is not installed in {BIN} (pip install -e .)")
        found[name] = str(path)
    return found


def write_config(path: Path, **daemon: object) -> Path:
    """config/walkerd.yaml with its ``daemon`` section updated for the test."""
    cfg = yaml.safe_load((REPO / "config" / "walkerd.yaml").read_text())
    settings: dict[str, object] = {"health_period_s": 1.0}
    if SLOW_GUEST:
        settings |= {"tick_period_s": 0.04, "replan_budget_s": 0.035, "fault_clear_s": 0.1}
    cfg.setdefault("daemon", {}).update(settings | daemon)
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


class Proc:
    """A child process whose stdout is read line by line (JSON lines parsed) in a thread."""

    live: ClassVar[list[Proc]] = []
    """Those started and not stopped yet (what a failed test leaves: ``stop_leftovers``)."""

    def __init__(self, argv: list[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.argv = argv
        self.log = log
        self.lines: list[str] = []
        self.events: list[dict[str, Any]] = []
        self._cond = threading.Condition()
        self._file = log.open("a")
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, **(env or {})},
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        Proc.live.append(self)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._file.write(line)
            self._file.flush()
            try:
                ev = json.loads(line)
            except ValueError:
                ev = None
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                if isinstance(ev, dict):
                    self.events.append(ev)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_event(
        self, pred: Callable[[dict[str, Any]], bool], timeout: float, what: str, start: int = 0
    ) -> dict[str, Any]:
        """The first event from index ``start`` on for which ``pred`` holds (fail on timeout
        or exit)."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                for ev in self.events[start:]:
                    if pred(ev):
                        return ev
                if self.proc.poll() is not None and not self._reader.is_alive():
                    pytest.fail(
                        f"{Path(self.argv[0]).name} exited ({self.proc.returncode}) "
                        f"before {what}; log: {self.log}\n" + "\n".join(self.lines[-20:])
                    )
                left = end - time.monotonic()
                if left <= 0:
                    pytest.fail(
                        f"no {what} within {timeout:.0f} s; log: {self.log}\n"
                        + "\n".join(self.lines[-20:])
                    )
                self._cond.wait(min(left, 0.5))

    def mode_event(self, to: str, timeout: float, start: int = 0) -> dict[str, Any]:
        return self.wait_event(
            lambda e: e.get("event") == "mode" and e.get("to") == to, timeout, f"mode {to}", start
        )

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self._reader.join(timeout=5)
        self._file.close()
        if self in Proc.live:
            Proc.live.remove(self)
        return rc


def guest_scenario(directory: Path) -> Path:
    """:data:`SCENARIO`, in the slow guest without the gyro (a copy in ``directory``): under
    TCG the daemon cannot also decode and fuse a 100 Hz gyro within BrakeCommand's 50 ms
    timeout (its ticks would trip the brake node's fallback throughout). The gyro's path over
    a bus is exercised on the host's virtual bus (tests/daemon/test_aiding.py)."""
    if not SLOW_GUEST:
        return SCENARIO
    sc = yaml.safe_load(SCENARIO.read_text())
    sc["sensors"] = {**(sc.get("sensors") or {}), "gyro": None}
    path = directory / "scenario-no-gyro.yaml"
    path.write_text(yaml.safe_dump(sc, sort_keys=False))
    return path


def plant(bins: dict[str, str], cfg: Path, vcan: str, log: Path, duration: float) -> Proc:
    """walker-plant on ``vcan`` walking :data:`SCENARIO` (:func:`guest_scenario`) for
    ``duration`` s, output in ``log``."""
    return Proc(
        [
            bins["walker-plant"],
            "--bus-interface",
            "socketcan",
            "--bus-channel",
            vcan,
            "--scenario",
            str(guest_scenario(cfg.parent)),
            "--config",
            str(cfg),
            "--duration",
            str(duration),
        ],
        log,
    )


def stop_leftovers() -> list[str]:
    """SIGKILL what a test left running (it failed before stopping its walkerd or
    walker-plant), so that it does not load the guest or talk on the bus in the next test;
    the names of those still running."""
    left = []
    while Proc.live:
        p = Proc.live.pop()
        if p.proc.poll() is None:
            left.append(Path(p.argv[0]).name)
        p.stop(signal.SIGKILL, timeout=10.0)
    return left


@dataclass(frozen=True)
class Seen:
    """A frame the bus watcher decoded: monotonic receive time and the protocol's view."""

    t: float
    name: str | None
    status: FrameStatus
    signals: dict[str, Any]


WATCHED = ("BrakeCommand", "BrakeStatus")


class BusWatch:
    """The brake node's traffic on the link (kernel-filtered: the guest is slow), decoded
    live with the protocol's Receiver; error frames are counted."""

    def __init__(self, channel: str, names: tuple[str, ...] = WATCHED) -> None:
        ids = [load().message(n).frame_id for n in names]
        self.bus = can.Bus(
            interface="socketcan",
            channel=channel,
            ignore_config=True,
            can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids],
        )
        self.rx = Receiver(load(), node="PC")
        self.seen: list[Seen] = []
        self.error_frames: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.2)
            except can.CanError:
                continue  # e.g. ENETDOWN once after the link went down
            if msg is None:
                continue
            now = time.monotonic()
            if msg.is_error_frame:
                self.error_frames.append(now)
                continue
            f = self.rx.decode(msg.arbitration_id, bytes(msg.data), now, msg.is_extended_id)
            self.seen.append(Seen(now, f.name, f.status, dict(f.signals)))

    def frames(self, name: str, since: float = 0.0) -> list[Seen]:
        return [s for s in list(self.seen) if s.name == name and s.t >= since]

    def wait(
        self, pred: Callable[[Seen], bool], timeout: float, what: str, since: float = 0.0
    ) -> Seen:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for s in list(self.seen):
                if s.t >= since and pred(s):
                    return s
            time.sleep(0.05)
        pytest.fail(f"no {what} on the bus within {timeout:.0f} s")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.bus.shutdown()


class NotifySocket:
    """A stand-in for systemd's notification socket: collects sd_notify datagrams."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.messages: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            for line in data.decode().splitlines():
                self.messages.append((time.monotonic(), line))

    def first(self, line: str) -> float | None:
        return next((t for t, m in list(self.messages) if m == line), None)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()
