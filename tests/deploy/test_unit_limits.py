"""The unit's real-time limits on the real daemon, on this machine (python-can's virtual
bus): ``walkerd run`` starts and ticks at SCHED_FIFO under the unit's own ``LimitRTTIME=``
(its start-up, the longest stretch without a blocking call, fits), without capabilities or
new privileges; a runaway SCHED_FIFO loop is killed by RLIMIT_RTTIME; memory locking is a
warning when it fails, or exit 2 with ``lock_memory: required``. The same, with the unit's
``LimitMEMLOCK=`` and over vcan, in the guest: tests/socketcan/test_hardening.py."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from unit_limits import (
    fifo_allowed,
    hardened,
    missing_tools,
    proc_limit,
    proc_status,
    unit_limits,
)

REPO = Path(__file__).resolve().parents[2]
WALKERD = str(Path(sys.executable).parent / "walkerd")

pytestmark = [
    pytest.mark.skipif(bool(missing_tools()), reason=f"needs util-linux: {missing_tools()}"),
    pytest.mark.skipif(not Path(WALKERD).is_file(), reason="walkerd is not installed in the venv"),
]
needs_fifo = pytest.mark.skipif(
    not fifo_allowed(), reason="this process may not start SCHED_FIFO children"
)


def config(tmp_path: Path, **daemon: object) -> Path:
    cfg = yaml.safe_load((REPO / "config" / "walkerd.yaml").read_text())
    cfg["daemon"].update({"health_period_s": 1.0, **daemon})
    path = tmp_path / "walkerd.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


class Daemon:
    """``argv`` with its JSON lines collected from stdout."""

    def __init__(self, argv: list[str]) -> None:
        self.proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.events: list[dict[str, Any]] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with contextlib.suppress(ValueError):
                self.events.append(json.loads(line))

    def wait(self, event: str, count: int = 1, timeout: float = 120.0) -> list[dict[str, Any]]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = [e for e in self.events if e.get("event") == event]
            if len(got) >= count:
                return got
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        err = self.proc.stderr.read() if self.proc.poll() is not None else ""
        pytest.fail(f"no {count} x {event} (rc {self.proc.returncode}): {err} {self.events[-5:]}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self._thread.join(timeout=5)


def run_argv(cfg: Path, tmp_path: Path, channel: str) -> list[str]:
    return [
        WALKERD,
        "run",
        "--config",
        str(cfg),
        "--bus-interface",
        "virtual",
        "--bus-channel",
        channel,
        "--control-socket",
        str(tmp_path / "c.sock"),
    ]


def test_the_units_limits_are_sane() -> None:
    lim = unit_limits()
    soft, hard = lim.rttime_us
    assert 10_000 * 10 <= soft < hard <= 10_000_000  # far above a tick (10 ms), below 10 s
    assert lim.memlock_bytes[0] >= 256 << 20  # the daemon maps about 170 MB (VmSize)
    assert 1 <= lim.fifo_priority < 50  # below the threaded IRQs
    # journald takes each line's <N> prefix as its priority (walkerd writes it: logsetup).
    assert "\nSyslogLevelPrefix=yes\n" in (REPO / "systemd" / "walkerd.service").read_text()


@pytest.mark.slow  # a fresh interpreter at SCHED_FIFO for a few seconds
@needs_fifo
def test_walkerd_runs_at_fifo_under_the_units_rttime(tmp_path: Path) -> None:
    lim = unit_limits()
    memlock: tuple[int, int] | None = lim.memlock_bytes
    try:  # the unit's memlock limit, where this process may raise it (CAP_SYS_RESOURCE)
        subprocess.run(
            ["prlimit", f"--memlock={memlock[0]}:{memlock[1]}", "true"],
            check=True,
            capture_output=True,
        )
    except (OSError, subprocess.CalledProcessError):
        memlock = None
    argv = run_argv(config(tmp_path), tmp_path, "walkerd-limits-test")
    d = Daemon(
        hardened(
            argv, rttime_us=lim.rttime_us, memlock_bytes=memlock, fifo_priority=lim.fifo_priority
        )
    )
    try:
        start = d.wait("start")[0]
        d.wait("health", 2)  # two seconds of ticks past start-up: not killed
        pid = d.proc.pid
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        assert os.sched_getparam(pid).sched_priority == lim.fifo_priority
        assert proc_limit(pid, "Max realtime timeout") == tuple(str(v) for v in lim.rttime_us)
        st = proc_status(pid)
        assert st["NoNewPrivs"] == "1" and int(st["CapEff"], 16) == 0
        assert int(st["CapBnd"], 16) == 0
        if memlock is not None:
            assert start["memory_locked_kib"] > 10_000 and int(st["VmLck"].split()[0]) > 10_000
            assert int(st["VmSize"].split()[0]) * 1024 < memlock[0] / 2  # room to spare
        else:  # an unraisable limit and no CAP_IPC_LOCK: a warning, and it runs on
            (warning,) = d.wait("memory_not_locked")
            assert warning["level"] == "warning" and "RLIMIT_MEMLOCK" in warning["error"]
    finally:
        rc = d.stop()
    assert rc == 0


@pytest.mark.slow  # a fresh interpreter
def test_lock_memory_required_exits_2_when_it_cannot_lock(tmp_path: Path) -> None:
    argv = run_argv(config(tmp_path, lock_memory="required"), tmp_path, "walkerd-memlock-test")
    r = subprocess.run(
        hardened(argv, memlock_bytes=(65536, 65536)),  # lowering needs no privilege
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1
    assert "cannot lock memory (daemon.lock_memory: required)" in r.stderr
    assert "RLIMIT_MEMLOCK 64 kiB" in r.stderr
    assert not (tmp_path / "c.sock").exists()  # closed again on the way out


@needs_fifo
def test_a_runaway_fifo_loop_is_killed_by_rttime() -> None:
    """A busy SCHED_FIFO loop that never blocks, with a 50 ms soft and 100 ms hard limit:
    the kernel sends SIGXCPU at the soft limit (its default action ends the process)."""
    r = subprocess.run(
        hardened(
            [sys.executable, "-c", "while True: pass"],
            rttime_us=(50_000, 100_000),
            fifo_priority=1,
        ),
        capture_output=True,
        timeout=120,
    )
    assert r.returncode in (-signal.SIGXCPU, -signal.SIGKILL), r
