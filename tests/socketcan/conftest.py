"""Tests over real SocketCAN (a vcan link): skipped unless the kernel has it.

They run where ``WALKERD_SOCKETCAN=1`` is set (inside the ``tools/vcan-vm`` guest, which
sets it; ``.ci/socketcan`` boots that guest) or where the host itself has AF_CAN and the
link (``ip link add dev vcan0 type vcan && ip link set up vcan0``). With
``WALKERD_SOCKETCAN=1`` a missing link fails the tests instead of skipping them, so a broken
guest cannot pass silently. The link is ``$WALKERD_VCAN`` (default ``vcan0``).

Fixtures: ``vcan`` (the link's name), ``candump`` (records the bus with can-utils'
``candump -L`` into a log file, parsed back by ``parse_candump_log``), and
``artifacts`` (a folder for logs kept after the run: ``$WALKERD_SOCKETCAN_ARTIFACTS``, else
the test's tmp_path).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

CHANNEL = os.environ.get("WALKERD_VCAN", "vcan0")
FORCED = os.environ.get("WALKERD_SOCKETCAN") == "1"


def socketcan_unavailable(channel: str = CHANNEL) -> str | None:
    """Why SocketCAN on ``channel`` cannot be used here, or None when it can."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return "this Python has no socket.AF_CAN"
    try:
        socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return (f"the kernel has no SocketCAN (socket(AF_CAN): {exc.strerror}); "
                ".ci/socketcan runs these tests in a QEMU guest (tools/vcan-vm)")
    if not Path(f"/sys/class/net/{channel}").exists():
        return (f"no {channel} link (ip link add dev {channel} type vcan && "
                f"ip link set up {channel})")
    return None


_WHY = socketcan_unavailable()


@pytest.fixture(autouse=True)
def _need_socketcan() -> None:
    if _WHY is None:
        return
    if FORCED:
        pytest.fail(f"WALKERD_SOCKETCAN=1 but {_WHY}")
    pytest.skip(f"SocketCAN not available: {_WHY}")


@pytest.fixture
def vcan() -> str:
    return CHANNEL


@pytest.fixture
def artifacts(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    root = os.environ.get("WALKERD_SOCKETCAN_ARTIFACTS")
    if not root:
        return tmp_path
    out = Path(root) / request.node.name.replace("/", "_")
    out.mkdir(parents=True, exist_ok=True)
    return out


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
        out.append(LogFrame(float(ts), channel, raw & CAN_EFF_MASK,
                            b"" if remote else bytes.fromhex(payload),
                            len(ident) == 8 and not raw & CAN_ERR_FLAG,
                            bool(raw & CAN_ERR_FLAG), remote))
    return out


SYNC_ID = 0x7FF
"""Id of the frames that show candump is recording (not in the protocol; dropped by stop())."""


class Candump:
    """``candump -L`` of one link, as its own process, writing a log file.

    Started, it sends frames with :data:`SYNC_ID` until one shows in the log, so no frame
    sent afterwards can be missed; :meth:`stop` drops those frames.
    """

    def __init__(self, channel: str, path: Path, errors: bool = False) -> None:
        exe = shutil.which("candump")
        if exe is None:
            pytest.fail("candump not found (apt-get install can-utils)")
        self.path = path
        self._out = path.open("wb")
        # -L: log format "(time) link id#data"; ",#FFFFFFFF": error frames too (error mask).
        spec = f"{channel},#FFFFFFFF" if errors else channel
        self.proc = subprocess.Popen([exe, "-L", spec], stdout=self._out,
                                     stderr=subprocess.PIPE)
        with can.Bus(interface="socketcan", channel=channel, ignore_config=True) as bus:
            end = time.monotonic() + 30.0
            while f"{SYNC_ID:03X}#".encode() not in path.read_bytes():
                if self.proc.poll() is not None:
                    pytest.fail(f"candump exited: {self.proc.stderr.read().decode().strip()}")
                if time.monotonic() > end:
                    pytest.fail("candump did not record within 30 s")
                bus.send(can.Message(arbitration_id=SYNC_ID, is_extended_id=False,
                                     data=b"sync"))
                time.sleep(0.05)

    def stop(self) -> list[LogFrame]:
        """Stop recording; the frames of the log, sync frames dropped."""
        if self.proc.poll() is None:
            time.sleep(0.3)   # let the last frames reach it
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._out.close()
        return [f for f in parse_candump_log(self.path.read_text())
                if f.is_error_frame or f.can_id != SYNC_ID]


@pytest.fixture
def candump(vcan: str, artifacts: Path) -> Iterator[Callable[..., Candump]]:
    """Start a recorder: ``candump(name="candump.log", errors=False)``."""
    started: list[Candump] = []

    def start(name: str = "candump.log", errors: bool = False) -> Candump:
        c = Candump(vcan, artifacts / name, errors)
        started.append(c)
        return c

    yield start
    for c in started:
        c.stop()
