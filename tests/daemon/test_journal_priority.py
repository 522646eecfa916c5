"""journald priorities (issue 11, item 13): each line starts with its syslog priority
(``<N>``, which journald strips and files with ``SyslogLevelPrefix=yes``) when stdout is the
journal, so that ``journalctl -p warning`` shows the faults; the fault events are warnings."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import structlog
from structlog.testing import capture_logs
from testkit import ROOT, scenario, walk

from walkerd.config import WalkerConfig
from walkerd.daemon.loop import EVENT_LEVELS
from walkerd.io.logsetup import PRIORITY, configure, configure_for, stream_id, wants_prefix
from walkerd.rig.faults import FaultSpec


@pytest.fixture(autouse=True)
def _structlog(restore_structlog: None) -> None:
    """Every test here leaves structlog as it found it (tests/conftest.py)."""


def lines_of(fn, prefix: bool = True, fmt: str = "json") -> list[str]:
    buf = io.StringIO()
    configure(fmt, buf, level=10, priority_prefix=prefix)  # type: ignore[arg-type]
    fn(structlog.get_logger("walkerd"))
    return buf.getvalue().splitlines()


def split(line: str) -> tuple[int, dict]:
    assert line.startswith("<") and line[2] == ">", line
    return int(line[1]), json.loads(line[3:])


def test_each_level_gets_its_priority_and_the_json_after_it_parses() -> None:
    def emit(log) -> None:
        log.debug("d")
        log.info("mode", to="GUIDING")
        log.warning("fault", reason="ENCODER_TIMEOUT")
        log.warn("w")
        log.error("tick_error")
        log.critical("c")

    got = [split(line) for line in lines_of(emit)]
    assert [(n, e["event"]) for n, e in got] == [
        (7, "d"),
        (6, "mode"),
        (4, "fault"),
        (4, "w"),
        (3, "tick_error"),
        (2, "c"),
    ]
    assert got[2][1]["reason"] == "ENCODER_TIMEOUT" and got[2][1]["level"] == "warning"
    assert PRIORITY == {"debug": 7, "info": 6, "warning": 4, "error": 3, "critical": 2}


def test_no_prefix_unless_asked_and_console_lines_get_it_too() -> None:
    (plain,) = lines_of(lambda log: log.warning("fault"), prefix=False)
    assert json.loads(plain)["event"] == "fault"
    (console,) = lines_of(lambda log: log.warning("fault"), fmt="console")
    assert console.startswith("<4>") and "fault" in console


def test_auto_is_on_only_when_journal_stream_names_the_stream(tmp_path: Path) -> None:
    with (tmp_path / "out").open("w") as f:
        dev, ino = stream_id(f)  # type: ignore[misc]
        assert wants_prefix("auto", f"{dev}:{ino}", (dev, ino))
        assert not wants_prefix("auto", f"{dev}:{ino + 1}", (dev, ino))  # stdout redirected
        assert not wants_prefix("auto", None, (dev, ino))
        assert not wants_prefix("auto", "garbage", (dev, ino))
        assert not wants_prefix("auto", f"{dev}:{ino}", None)
        assert wants_prefix("always", None, None) and not wants_prefix(
            "never", f"{dev}:{ino}", (dev, ino)
        )
        # The environment is passed in, never read behind the caller's back.
        assert configure_for("json", "auto", {"JOURNAL_STREAM": f"{dev}:{ino}"}, f)
        structlog.get_logger("walkerd").warning("fault", reason="X")
        assert not configure_for("json", "auto", {}, f)
        structlog.get_logger("walkerd").info("mode")
    first, second = (tmp_path / "out").read_text().splitlines()
    assert split(first)[0] == 4 and json.loads(second)["event"] == "mode"
    assert stream_id(io.StringIO()) is None


def test_fault_events_are_warnings_and_bugs_errors() -> None:
    assert EVENT_LEVELS["fault"] == "warning"
    assert EVENT_LEVELS["controller_exception"] == "error" and EVENT_LEVELS["numeric"] == "error"


@pytest.mark.slow  # a walk of 8 s
def test_a_fault_of_the_loop_is_logged_at_warning_with_its_prefix(cfg: WalkerConfig) -> None:
    f = FaultSpec(
        kind="corrupt_crc", node="force", message="HandleForce", start_s=3.0, duration_s=0.05
    )
    buf = io.StringIO()
    configure("json", buf, priority_prefix=True)
    walk(scenario(faults=(f,)), cfg, until=5.0)
    events = [split(line) for line in buf.getvalue().splitlines()]
    faults = [(n, e) for n, e in events if e["event"] == "fault"]
    assert faults and all(n == 4 for n, _ in faults)
    assert faults[0][1]["reason"] == "E2E_ERROR" and faults[0][1]["mode"]
    modes = [n for n, e in events if e["event"] == "mode"]
    assert modes and set(modes) == {6}
    with capture_logs() as logs:  # the same through structlog's own view
        walk(scenario(faults=(f,)), cfg, until=5.0)
    assert {e["log_level"] for e in logs if e["event"] == "fault"} == {"warning"}


@pytest.mark.slow  # a fresh interpreter
def test_walkerd_run_prefixes_its_lines_when_stdout_is_the_journal(tmp_path: Path) -> None:
    """As systemd starts it: stdout a stream whose device and inode are in $JOURNAL_STREAM
    (a file stands in for journald's socket)."""
    out_path = tmp_path / "stdout"
    with out_path.open("w") as out:
        st = os.fstat(out.fileno())
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "walkerd",
                "run",
                "--bus-interface",
                "virtual",
                "--bus-channel",
                "walkerd-journal-test",
                "--control-socket",
                "",
            ],
            stdout=out,
            stderr=subprocess.PIPE,
            cwd=ROOT,
            env={**os.environ, "JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"},
        )
        end = time.monotonic() + 60
        while '"start"' not in out_path.read_text() and time.monotonic() < end:
            assert proc.poll() is None
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    events = [split(line) for line in out_path.read_text().splitlines()]
    by_name = {e["event"]: n for n, e in events}
    assert by_name["start"] == 6 and by_name["exit"] == 6
    assert all(n == PRIORITY[e["level"]] for n, e in events)
    start = next(e for _, e in events if e["event"] == "start")
    assert start["priority_prefix"] is True
