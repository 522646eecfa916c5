"""deploy/install.sh and deploy/uninstall.sh, run in a throwaway chroot, never on the host.

The chroot is an overlay of the host's root (the host's files below, a tmpfs above) in a
private mount namespace (unshare), so the scripts run against the real Debian system and
every change vanishes with the namespace. (The same run in the tools/vcan_vm guest with
--overlay works but takes over ten minutes under TCG: pip unpacks and byte-compiles numpy.)
The install is offline, from a wheelhouse made here (walkerd's wheel plus its dependencies'
wheels, downloaded once and cached). Opt-in: WALKERD_SLOW_DEPLOY_TESTS=1 (.ci/socketcan).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

CHROOT = r"""
set -eu
T=$1; shift
mount -t tmpfs -o mode=0755 chroot-rw "$T"
mkdir -p "$T/upper" "$T/work" "$T/root"
mount -t overlay overlay -o "lowerdir=/,upperdir=$T/upper,workdir=$T/work" "$T/root"
R=$T/root
mount -t proc proc "$R/proc"
mount --rbind /dev "$R/dev"
mount --rbind /sys "$R/sys"
for d in /tmp /run /var/tmp; do mount -t tmpfs -o mode=1777 tmp "$R$d"; done
for b in "$@"; do mkdir -p "$R$b"; mount --bind "$b" "$R$b"; done
exec chroot "$R" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 \
    REPO="$REPO" WH="$WH" LOGS="$LOGS" /bin/bash -c "$SCRIPT"
"""

SCRIPT = r"""
set -eu
step() { echo "step: $*"; }
cd "$REPO"
deploy/install.sh --wheelhouse "$WH" >"$LOGS/install1.log" 2>&1 || {
    cat "$LOGS/install1.log"; exit 1; }
step installed
test -x /opt/walkerd/venv/bin/walkerd && step venv
getent passwd walkerd | cut -d: -f1,6,7
/opt/walkerd/venv/bin/walkerd check-config /etc/walkerd/walkerd.yaml >/dev/null && step config
cmp -s config/walkerd.yaml /etc/walkerd/walkerd.yaml && step config-shipped
out=$(systemd-analyze verify /etc/systemd/system/walkerd.service 2>&1)
[ -z "$out" ] && step verify-clean || echo "verify: $out"
systemctl is-enabled walkerd.service systemd-networkd.service | tr '\n' ' '; echo
test -f /etc/systemd/network/80-can0.network && step network
test -f /usr/lib/sysusers.d/walkerd.conf && step sysusers
test -f /opt/walkerd/share/doc/deployment.md && step docs
(cd / && /opt/walkerd/venv/bin/python -c 'import walkerd
print("step: package", walkerd.__file__.startswith("/opt/walkerd/venv/"))')

echo "# edited on this walker" >>/etc/walkerd/walkerd.yaml
deploy/install.sh --wheelhouse "$WH" >"$LOGS/install2.log" 2>&1 || {
    cat "$LOGS/install2.log"; exit 1; }
grep -q "edited on this walker" /etc/walkerd/walkerd.yaml && step reinstall-kept-config
test -f /etc/walkerd/walkerd.yaml.new && step reinstall-new-config

deploy/uninstall.sh >/dev/null
test ! -e /opt/walkerd && test ! -e /etc/systemd/system/walkerd.service && step removed
test ! -e /etc/systemd/system/multi-user.target.wants/walkerd.service && step disabled
test -f /etc/walkerd/walkerd.yaml && getent passwd walkerd >/dev/null && step kept
deploy/uninstall.sh --purge >/dev/null
test ! -e /etc/walkerd && ! getent passwd walkerd >/dev/null && step purged
"""

EXPECTED = [
    "step: installed",
    "step: venv",
    "walkerd:/nonexistent:/usr/sbin/nologin",
    "step: config",
    "step: config-shipped",
    "step: verify-clean",
    "enabled enabled ",
    "step: network",
    "step: sysusers",
    "step: docs",
    "step: package True",
    "step: reinstall-kept-config",
    "step: reinstall-new-config",
    "step: removed",
    "step: disabled",
    "step: kept",
    "step: purged",
]


def dependency_wheels(cache: Path) -> Path:
    """Wheels of walkerd's runtime dependencies (pip download once, then from the cache)."""
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    stamp = cache / "wheels.deps"
    wanted = "\n".join(sorted(deps)) + "\n"
    if not (stamp.is_file() and stamp.read_text() == wanted and any(cache.glob("*.whl"))):
        shutil.rmtree(cache, ignore_errors=True)
        cache.mkdir(parents=True)
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "download",
                "-q",
                "--only-binary=:all:",
                "-d",
                str(cache),
                *deps,
            ],
            check=True,
        )
        stamp.write_text(wanted)
    return cache


def overlay_chroot(
    script: str, binds: list[Path], env: dict[str, str], tmp: Path
) -> subprocess.CompletedProcess[str]:
    """Run ``script`` (bash) as root in a throwaway overlay chroot of the host's root."""
    mnt = tmp / "chroot"
    mnt.mkdir()
    return subprocess.run(
        [
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            CHROOT,
            "chroot",
            str(mnt),
            *map(str, binds),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env={**env, "SCRIPT": script, "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"},
    )


def test_install_and_uninstall_in_a_chroot(slow_deploy: None, tmp_path: Path) -> None:
    if shutil.which("unshare") is None or not Path("/usr/bin/python3").exists():
        pytest.fail("needs unshare (util-linux) and Debian's /usr/bin/python3")
    cache_root = Path(
        os.environ.get("WALKERD_VCAN_VM_CACHE") or Path.home() / ".cache" / "walkerd-vcan-vm"
    )
    wh = tmp_path / "wheelhouse"
    shutil.copytree(
        dependency_wheels(cache_root / "wheels"), wh, ignore=shutil.ignore_patterns("wheels.deps")
    )
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wh), str(REPO)],
        check=True,
        cwd=tmp_path,
    )
    logs = tmp_path / "logs"
    logs.mkdir()
    t0 = time.monotonic()
    r = overlay_chroot(
        SCRIPT, [REPO, tmp_path], {"REPO": str(REPO), "WH": str(wh), "LOGS": str(logs)}, tmp_path
    )
    print(f"install, reinstall, uninstall, purge: {time.monotonic() - t0:.0f} s")
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines() == EXPECTED, r.stderr
    # Nothing of it reached the host.
    assert not Path("/opt/walkerd/venv").exists()
    assert "walkerd:" not in Path("/etc/passwd").read_text()
    assert not Path("/etc/systemd/system/walkerd.service").exists()
