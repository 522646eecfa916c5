"""deploy/install.sh and deploy/uninstall.sh, run in a throwaway chroot, never on the host.

The chroot is an overlay of the host's root (the host's files below, a tmpfs above) in a
private mount namespace (unshare), so the scripts run against the real Debian system and
every change vanishes with the namespace. (The same run in the tools/vcan_vm guest with
--overlay works but takes over ten minutes under TCG: pip unpacks and byte-compiles numpy.)
The install is offline, from a wheelhouse made here (walkerd's wheel, deploy/build-wheel.sh,
plus its dependencies' wheels at constraints.txt's versions, downloaded once and cached):
install, a reinstall over an edited configuration (the old venv kept for rollback), a third
install (the oldest venv removed), --rollback, uninstall and --purge.
Opt-in: WALKERD_SLOW_DEPLOY_TESTS=1 (.ci/socketcan).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from .artifacts import REPO, built_wheel, chroot_possible, overlay_chroot, wheelhouse

SCRIPT = r"""
set -eu
step() { echo "step: $*"; }
cd "$REPO"
deploy/install.sh --wheelhouse "$WH" >"$LOGS/install1.log" 2>&1 || {
    cat "$LOGS/install1.log"; exit 1; }
step installed
test -x /opt/walkerd/venv/bin/walkerd && test -L /opt/walkerd/venv && step venv-linked
first=$(readlink /opt/walkerd/venv)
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
second=$(readlink /opt/walkerd/venv)
[ "$second" != "$first" ] && [ "$(readlink /opt/walkerd/venv.previous)" = "$first" ] \
    && step previous-kept
deploy/install.sh --wheelhouse "$WH" >"$LOGS/install3.log" 2>&1 || {
    cat "$LOGS/install3.log"; exit 1; }
[ ! -e "/opt/walkerd/$first" ] && [ "$(ls /opt/walkerd/venvs | wc -l)" = 2 ] && step older-removed
third=$(readlink /opt/walkerd/venv)
deploy/install.sh --rollback >"$LOGS/rollback.log" 2>&1 || { cat "$LOGS/rollback.log"; exit 1; }
[ "$(readlink /opt/walkerd/venv)" = "$second" ] \
    && [ "$(readlink /opt/walkerd/venv.previous)" = "$third" ] \
    && /opt/walkerd/venv/bin/walkerd check-config /etc/walkerd/walkerd.yaml >/dev/null \
    && step rolled-back

deploy/uninstall.sh >/dev/null
test ! -e /opt/walkerd && test ! -e /etc/systemd/system/walkerd.service && step removed
test ! -e /etc/systemd/system/multi-user.target.wants/walkerd.service && step disabled
test -f /etc/walkerd/walkerd.yaml && getent passwd walkerd >/dev/null && step kept
deploy/uninstall.sh --purge >/dev/null
test ! -e /etc/walkerd && ! getent passwd walkerd >/dev/null && step purged
"""

EXPECTED = [
    "step: installed",
    "step: venv-linked",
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
    "step: previous-kept",
    "step: older-removed",
    "step: rolled-back",
    "step: removed",
    "step: disabled",
    "step: kept",
    "step: purged",
]


def test_install_and_uninstall_in_a_chroot(slow_deploy: None, tmp_path: Path) -> None:
    if (why := chroot_possible()) is not None:
        pytest.fail(why)
    wh = tmp_path / "wheelhouse"
    shutil.copytree(wheelhouse(), wh, ignore=shutil.ignore_patterns("complete"))
    shutil.copy(built_wheel(tmp_path / "dist"), wh)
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
