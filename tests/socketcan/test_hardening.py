"""The unit's hardening exercised on the real daemon (issue 11, item 14), over vcan, without
systemd as PID 1 (the tools/vcan_vm guest): ``walkerd run`` as systemd would start it, as
far as util-linux can do what the unit says, and it starts within the unit's
``LimitRTTIME=``, runs against the plant (READY), locks its memory under the unit's
``LimitMEMLOCK=`` and stops cleanly; a runaway SCHED_FIFO loop is killed by RTTIME.

What stands in for which unit setting (tests/unit_limits.py, and :data:`SANDBOX` here):

- ``LimitRTTIME=``, ``LimitMEMLOCK=``: ``prlimit`` with the unit's values (read from
  systemd/walkerd.service; :data:`RTTIME_FACTOR` can scale the RTTIME one). The daemon,
  without CAP_IPC_LOCK, must lock all its memory within the MEMLOCK one, and its start-up
  (the longest stretch without a blocking call) must fit in the RTTIME one.
- ``CPUSchedulingPolicy=fifo``, ``CPUSchedulingPriority=``, ``CPUSchedulingResetOnFork=``:
  ``chrt --fifo --reset-on-fork``, while still root (as systemd does it).
- ``User=``, ``CapabilityBoundingSet=``, ``NoNewPrivileges=``: ``setpriv`` to uid and gid
  65534 (nobody: the walkerd user does not exist here), no capabilities, no new privileges.
- ``ProtectSystem=strict``, ``StateDirectory=``, ``LogsDirectory=``, ``RuntimeDirectory=``:
  the guest's root is the host's, read-only over 9p; in a mount namespace of its own the
  sandbox folder is bind-mounted read-only but its ``run``, ``logs`` and ``state``, and the
  working directory is read-only. ``PrivateTmp=``: fresh tmpfs on /tmp and /var/tmp.
  ``ProtectHome=``: empty /root and /home (the interpreter's own folder bound back in, as
  the venv's python lives under /root here).

A probe in the same sandbox shows which of those places the daemon's user can write.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from socketcan_harness import SLOW_GUEST, Proc, need_binaries, write_config
from socketcan_harness import plant as harness_plant
from unit_limits import hardened, missing_tools, proc_limit, proc_status, unit_limits

REPO = Path(__file__).resolve().parents[2]
START = [0.0, 0.0, 1.5707963267948966]
GOAL = [6.0, 6.0, 1.5707963267948966]
UP_S = 180.0  # bound for a process to start (imports over 9p under TCG are slow)
NOBODY = 65534
RTTIME_FACTOR = int(os.environ.get("WALKERD_RTTIME_FACTOR", "1"))
"""Factor on the unit's RTTIME limit; 1: the unit's own. The TCG guest runs some 30 times
slower, but walkerd's start-up there blocks on every file it reads over 9p, which restarts
the count: it fits in the unit's 2 s (measured). Set it for a guest where it does not."""
WRITABLE = ("run", "logs", "state")
GUEST_TICK = {"tick_period_s": 0.025, "replan_budget_s": 0.02} if SLOW_GUEST else {}
"""The slowest tick a config may have (half BrakeCommand's 50 ms timeout), in the guest."""

SANDBOX = r"""
set -eu
sb=$1; keep=$2; shift 2
if [ -n "$keep" ]; then mount --bind "$keep" "$sb/.keep"; fi
for h in /root /home; do
    if [ -d "$h" ]; then mount -t tmpfs -o mode=0755,size=1m protecthome "$h"; fi
done
if [ -n "$keep" ]; then mkdir -p "$keep" && mount --move "$sb/.keep" "$keep"; fi
for t in /tmp /var/tmp; do mount -t tmpfs -o mode=1777,size=16m privatetmp "$t"; done
mount --bind "$sb" "$sb"
for d in run logs state; do mount --bind "$sb/$d" "$sb/$d"; done
mount -o remount,bind,ro "$sb"
cd "$sb/cwd"
exec "$@"
"""
"""Run as root in a new mount namespace: ``sh -c SANDBOX sh SANDBOX_DIR KEEP ARGV...``."""

pytestmark = [
    pytest.mark.skipif(os.geteuid() != 0, reason="needs root (the tools/vcan_vm guest is)"),
    pytest.mark.skipif(
        bool(missing_tools()) or shutil.which("unshare") is None,
        reason=f"needs util-linux's prlimit, chrt, setpriv, unshare: {missing_tools()}",
    ),
    # The sandbox mounts a private /tmp and /var/tmp (the unit's PrivateTmp=), which would
    # hide a checkout that lives there (a CI clone may): its venv and sources with it.
    pytest.mark.skipif(
        any(REPO.is_relative_to(d) for d in ("/tmp", "/var/tmp")),
        reason=f"the sandbox's private /tmp would hide the checkout at {REPO}",
    ),
]


def interpreter_home() -> str:
    """The interpreter's installation if it lives under /root or /home (hidden by the
    sandbox's ProtectHome= and bound back in), else ''."""
    base = os.path.realpath(sys.base_prefix)
    return base if base.startswith(("/root/", "/home/")) else ""


@pytest.fixture
def sandbox() -> Iterator[Path]:
    """A folder readable by all (not under pytest's 0700 tmp), with the daemon's writable
    run/, logs/, state/ (owned by nobody, 0700), a read-only cwd/ and an empty .keep/."""
    sb = Path(tempfile.mkdtemp(prefix="walkerd-hardening-", dir="/run"))
    sb.chmod(0o755)
    for d in WRITABLE:
        (sb / d).mkdir(mode=0o700)
        os.chown(sb / d, NOBODY, NOBODY)
    (sb / "cwd").mkdir(mode=0o555)
    (sb / ".keep").mkdir()
    yield sb
    shutil.rmtree(sb, ignore_errors=True)


def in_sandbox(sb: Path, argv: list[str]) -> list[str]:
    return [
        "unshare",
        "--mount",
        "--propagation",
        "private",
        "--",
        "sh",
        "-c",
        SANDBOX,
        "sh",
        str(sb),
        interpreter_home(),
        *argv,
    ]


def guest_rttime() -> tuple[int, int]:
    soft, hard = unit_limits().rttime_us
    return soft * RTTIME_FACTOR, hard * RTTIME_FACTOR


def test_the_sandbox_leaves_only_the_daemons_folders_writable(sandbox: Path) -> None:
    places = [*(str(sandbox / d) for d in (*WRITABLE, "cwd")), str(sandbox), "/tmp", "/etc"]
    places += [str(REPO), os.path.dirname(sys.executable), "/root"]
    probe = 'for p in "$@"; do if touch "$p/.probe" 2>/dev/null; then echo "W $p"; fi; done'
    r = subprocess.run(
        in_sandbox(sandbox, hardened(["sh", "-c", probe, "sh", *places], user=NOBODY)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    writable = {line[2:] for line in r.stdout.splitlines()}
    assert writable == {str(sandbox / d) for d in WRITABLE} | {"/tmp"}, r.stdout
    assert not (Path("/tmp") / ".probe").exists()  # that /tmp was a private one


@pytest.mark.slow  # the daemon and the plant in the guest: a minute or more
def test_walkerd_runs_hardened_and_locks_its_memory(
    sandbox: Path, vcan: str, artifacts: Path
) -> None:
    bins = need_binaries("walkerd", "walker-plant")
    lim = unit_limits()
    cfg = write_config(
        sandbox / "walkerd.yaml",
        start_pose=START,
        goal=GOAL,
        control_socket=str(sandbox / "run" / "control.sock"),
        lock_memory="required",  # a failure to lock: exit 2, not a warning
        **GUEST_TICK,
    )
    cfg.chmod(0o644)
    rttime = guest_rttime()
    argv = [
        bins["walkerd"],
        "run",
        "--config",
        str(cfg),
        "--bus-interface",
        "socketcan",
        "--bus-channel",
        vcan,
        "--record",
        str(sandbox / "logs" / "ticks.jsonl"),
        "--state-dir",
        str(sandbox / "state"),
    ]
    cmd = hardened(
        argv,
        rttime_us=rttime,
        memlock_bytes=lim.memlock_bytes,
        fifo_priority=lim.fifo_priority,
        user=NOBODY,
    )
    d = Proc(in_sandbox(sandbox, cmd), artifacts / "walkerd.log")
    plant = harness_plant(bins, cfg, vcan, artifacts / "plant.log", duration=200)
    try:
        start = d.wait_event(lambda e: e.get("event") == "start", UP_S, "walkerd's start line")
        # READY: out of STARTING on the plant's frames (under TCG at the 25 ms tick a config
        # may have, the brake node's 50 ms timeout trips now and then, so GUIDING may come
        # and go: the walk itself is test_walkerd_e2e's).
        ready = d.wait_event(
            lambda e: e.get("event") == "mode" and e.get("from") == "STARTING",
            UP_S,
            "walkerd out of STARTING",
        )
        assert ready["to"] in ("STANDBY", "GUIDING", "FAULT")
        pid = d.proc.pid  # unshare, sh, prlimit, chrt and setpriv exec: the same process
        st = proc_status(pid)
        assert Path(f"/proc/{pid}/exe").resolve().name.startswith("python")
        assert st["Uid"].split()[:2] == [str(NOBODY)] * 2
        assert st["NoNewPrivs"] == "1" and int(st["CapEff"], 16) == 0
        assert int(st["CapBnd"], 16) == 0
        locked_kib = int(st["VmLck"].split()[0])
        size_kib = int(st["VmSize"].split()[0])
        # Locked under the unit's limit, without CAP_IPC_LOCK: all of it, with room.
        assert start["memory_locked_kib"] > 10_000 and locked_kib > 10_000
        assert size_kib * 1024 <= lim.memlock_bytes[0]
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        assert os.sched_getparam(pid).sched_priority == lim.fifo_priority
        assert proc_limit(pid, "Max realtime timeout") == tuple(map(str, rttime))
        assert proc_limit(pid, "Max locked memory") == tuple(map(str, lim.memlock_bytes))
        assert not [e for e in d.events if e.get("event") == "memory_not_locked"]
        print(
            f"hardened walkerd: VmLck {locked_kib} kiB of VmSize {size_kib} kiB under "
            f"LimitMEMLOCK {lim.memlock_bytes[0] >> 20} MiB; RTTIME {rttime} us"
        )
    finally:
        plant.stop(signal.SIGTERM)
        rc = d.stop(signal.SIGTERM)
    assert rc != -signal.SIGXCPU, f"killed by LimitRTTIME={rttime} us (WALKERD_RTTIME_FACTOR)"
    assert rc == 0
    assert any(e.get("event") == "exit" for e in d.events)
    # What it wrote went where it may write; its working directory stayed empty.
    assert list((sandbox / "logs").glob("ticks*.jsonl"))
    assert not list((sandbox / "cwd").iterdir())
    assert not (sandbox / "run" / "control.sock").exists()  # removed on exit: it was its own


def test_a_runaway_fifo_loop_is_killed_by_rttime(sandbox: Path) -> None:
    """A busy loop at the daemon's priority, same sandbox and user, with a 50 ms soft and a
    100 ms hard RTTIME: SIGXCPU at the soft limit ends it."""
    lim = unit_limits()
    cmd = hardened(
        [sys.executable, "-c", "while True: pass"],
        rttime_us=(50_000, 100_000),
        fifo_priority=lim.fifo_priority,
        user=NOBODY,
    )
    r = subprocess.run(in_sandbox(sandbox, cmd), capture_output=True, text=True, timeout=300)
    assert r.returncode in (-signal.SIGXCPU, -signal.SIGKILL), (r.returncode, r.stderr)
