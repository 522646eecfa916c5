"""Tests over real SocketCAN (a vcan link): skipped unless the kernel has it.

They run where ``WALKERD_SOCKETCAN=1`` is set (inside the ``tools/vcan_vm`` guest, which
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
import socket
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # the helpers (socketcan_harness.py), as in tests/protocol
    sys.path.insert(0, str(HERE))

from socketcan_harness import BusWatch, Candump, stop_leftovers  # noqa: E402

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
        return (
            f"the kernel has no SocketCAN (socket(AF_CAN): {exc.strerror}); "
            ".ci/socketcan runs these tests in a QEMU guest (tools/vcan_vm)"
        )
    if not Path(f"/sys/class/net/{channel}").exists():
        return (
            f"no {channel} link (ip link add dev {channel} type vcan && ip link set up {channel})"
        )
    return None


_WHY = socketcan_unavailable()


@pytest.fixture(autouse=True)
def _need_socketcan() -> None:
    if _WHY is None:
        return
    if FORCED:
        pytest.fail(f"WALKERD_SOCKETCAN=1 but {_WHY}")
    pytest.skip(f"SocketCAN not available: {_WHY}")


@pytest.fixture(autouse=True)
def _no_leftover_processes() -> Iterator[None]:
    """A failed test's walkerd and walker-plant are killed at its end, not left running."""
    yield
    stop_leftovers()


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


@pytest.fixture
def candump(vcan: str, artifacts: Path, tmp_path: Path) -> Iterator[Callable[..., Candump]]:
    """Start a recorder: ``candump(name="candump.log", errors=False)``."""
    started: list[Candump] = []

    def start(name: str = "candump.log", errors: bool = False) -> Candump:
        c = Candump(vcan, tmp_path / name, errors, keep=artifacts / name)
        started.append(c)
        return c

    yield start
    for c in started:
        c.stop()


@pytest.fixture
def bus_watch(vcan: str) -> Iterator[BusWatch]:
    w = BusWatch(vcan)
    yield w
    w.close()
