"""tools/vcan_vm booting the guest for real (opt-in: WALKERD_SLOW_DEPLOY_TESTS=1, .ci/socketcan).

One boot runs a probe that checks the guest from inside; the host checks the exit status,
the output and the scratch folder. A second boot shows the --overlay root: writable inside,
the host's files untouched.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
VCAN_VM = REPO / "tools" / "vcan_vm"

PROBE = r"""
set -u
echo "probe: cwd=$(pwd) socketcan=$WALKERD_SOCKETCAN home=$HOME"
grep -q ' / 9p ro' /proc/mounts && echo "probe: root 9p ro"
touch /usr/vcan-vm-probe 2>/dev/null && echo "probe: root WRITABLE" || echo "probe: root ro"
echo from-guest > "$VCAN_VM_SCRATCH/out.txt"
touch /tmp/x && echo "probe: tmp rw"
ip -details link show vcan0 | grep -q 'vcan' &&
    echo "probe: vcan0 $(cat /sys/class/net/vcan0/operstate)"
"$PY" -c 'import socket as s
s.socket(s.AF_CAN, s.SOCK_RAW, s.CAN_RAW).bind(("vcan0",))
print("probe: AF_CAN bound")'
echo "probe: stderr" >&2
exit 7
"""


def vcan_vm(*args: str, timeout: float = 300) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    r = subprocess.run(
        [sys.executable, str(VCAN_VM), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )
    return r, time.monotonic() - t0


def test_guest_runs_a_command(boot_allowed: None, tmp_path: Path) -> None:
    r, took = vcan_vm(
        "run",
        "--scratch",
        str(tmp_path),
        "--times",
        "--env",
        f"PY={sys.executable}",
        "--",
        "sh",
        "-c",
        PROBE,
    )
    print(r.stderr)
    assert r.returncode == 7, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    assert lines == [
        f"probe: cwd={REPO} socketcan=1 home=/tmp",
        "probe: root 9p ro",
        "probe: root ro",
        "probe: tmp rw",
        "probe: vcan0 unknown",  # vcan has no carrier state: "unknown" when up
        "probe: AF_CAN bound",
        "probe: stderr",  # stderr shares the console
    ]
    assert (tmp_path / "out.txt").read_text() == "from-guest\n"
    assert (tmp_path / ".vcan-vm" / "rc").read_text().strip() == "7"
    assert "guest up after" in r.stderr
    assert took < 240, f"{took:.0f} s for a boot and a shell command"


def test_overlay_root_is_writable_and_thrown_away(boot_allowed: None, tmp_path: Path) -> None:
    marker = Path("/etc/vcan-vm-overlay-probe")
    assert not marker.exists()
    r, _ = vcan_vm(
        "run",
        "--overlay",
        "--scratch",
        str(tmp_path),
        "--",
        "sh",
        "-c",
        f"echo x > {marker} && cat {marker} && useradd --system probeuser "
        "&& getent passwd probeuser | cut -d: -f1",
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.split() == ["x", "probeuser"]
    assert not marker.exists()
    assert "probeuser" not in Path("/etc/passwd").read_text()


def test_timeout_kills_the_guest(boot_allowed: None, tmp_path: Path) -> None:
    r, took = vcan_vm("run", "--timeout", "25", "--scratch", str(tmp_path), "--", "sleep", "600")
    assert r.returncode == 124
    assert r.stderr.strip().splitlines()[-1].startswith("vcan-vm: timed out after 25 s")
    assert took < 60
