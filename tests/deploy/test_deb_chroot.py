"""The Debian package (deploy/build-deb.sh, ``make deb``), installed with dpkg in a throwaway
chroot (an overlay of the host's root in a private mount namespace; artifacts.CHROOT), never
on the host: install, run walkerd there, reinstall the same version over an edited
configuration, upgrade to a higher version, remove (the conffile and the user stay) and
purge (all gone). One package built per session (gzip, offline from the constraints'
wheelhouse). Opt-in: WALKERD_SLOW_DEPLOY_TESTS=1 (.ci/socketcan)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from .artifacts import REPO, built_wheel, chroot_possible, overlay_chroot, wheelhouse

VERSION = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]

SCRIPT = r"""
set -eu
step() { echo "step: $*"; }
dpkg -i "$DEB" >"$LOGS/install.log" 2>&1 || { cat "$LOGS/install.log"; exit 1; }
step installed $(dpkg-query -W -f='${Status} ${Version}' walkerd)
walkerd --version | cut -d' ' -f1-2
/opt/walkerd/venv/bin/walkerd check-config /etc/walkerd/walkerd.yaml >/dev/null && step config
(cd / && /opt/walkerd/venv/bin/python -c 'import walkerd
print("step: package", walkerd.__file__.startswith("/opt/walkerd/venv/"))')
getent passwd walkerd | cut -d: -f1,6,7
systemctl is-enabled walkerd.service systemd-networkd.service | tr '\n' ' '; echo
test -L /etc/systemd/system/multi-user.target.wants/walkerd.service && step wanted
out=$(systemd-analyze verify /lib/systemd/system/walkerd.service 2>&1)
[ -z "$out" ] && step verify-clean || echo "verify: $out"
test -f /lib/systemd/network/80-can0.network && test -f /usr/lib/sysusers.d/walkerd.conf \
    && step units
grep -qx /etc/walkerd/walkerd.yaml /var/lib/dpkg/info/walkerd.conffiles && step conffile
dpkg --verify walkerd && step verified

echo "# edited on this walker" >>/etc/walkerd/walkerd.yaml
dpkg -i "$DEB" >"$LOGS/reinstall.log" 2>&1 || { cat "$LOGS/reinstall.log"; exit 1; }
grep -q "edited on this walker" /etc/walkerd/walkerd.yaml && step reinstall-kept-edit
dpkg -i "$DEB2" >"$LOGS/upgrade.log" 2>&1 || { cat "$LOGS/upgrade.log"; exit 1; }
step upgraded $(dpkg-query -W -f='${Version}' walkerd)
grep -q "edited on this walker" /etc/walkerd/walkerd.yaml && step upgrade-kept-edit
walkerd check-config /etc/walkerd/walkerd.yaml >/dev/null && step config-after-upgrade
systemctl is-enabled walkerd.service

dpkg -r walkerd >"$LOGS/remove.log" 2>&1 || { cat "$LOGS/remove.log"; exit 1; }
test ! -e /opt/walkerd && test ! -e /usr/bin/walkerd \
    && test ! -e /lib/systemd/system/walkerd.service && step removed
grep -q "edited on this walker" /etc/walkerd/walkerd.yaml && getent passwd walkerd >/dev/null \
    && step kept-config-and-user
step $(dpkg-query -W -f='${Status}' walkerd)
dpkg -P walkerd >"$LOGS/purge.log" 2>&1 || { cat "$LOGS/purge.log"; exit 1; }
test ! -e /etc/walkerd && ! getent passwd walkerd >/dev/null && ! getent group walkerd >/dev/null \
    && step purged
left=$(find /etc/systemd/system -name 'walkerd*' | tr '\n' ' ')
[ -z "$left" ] && step no-links || echo "left: $left"
dpkg-query -W walkerd >/dev/null 2>&1 || step forgotten
"""


def expected(version: str) -> list[str]:
    return [
        f"step: installed install ok installed {version}-1",
        f"walkerd {version}",
        "step: config",
        "step: package True",
        "walkerd:/nonexistent:/usr/sbin/nologin",
        "enabled enabled ",
        "step: wanted",
        "step: verify-clean",
        "step: units",
        "step: conffile",
        "step: verified",
        "step: reinstall-kept-edit",
        f"step: upgraded {version}-2",
        "step: upgrade-kept-edit",
        "step: config-after-upgrade",
        "enabled",
        "step: removed",
        "step: kept-config-and-user",
        "step: deinstall ok config-files",
        "step: purged",
        "step: no-links",
        "step: forgotten",
    ]


def build_deb(out: Path, wheel: Path, revision: int) -> Path:
    r = subprocess.run(
        [
            *(str(REPO / "deploy" / "build-deb.sh"), "--out", str(out), "--wheel", str(wheel)),
            *("--wheelhouse", str(wheelhouse()), "--revision", str(revision)),
            *("--compress", "gzip"),
        ],
        capture_output=True,
        text=True,
        check=False,
        env={"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "PYTHON": sys.executable},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return Path(r.stdout.strip().splitlines()[-1])


def bumped(deb: Path, revision: int, out: Path) -> Path:
    """The same package with Debian revision ``revision`` (an upgrade, without a rebuild)."""
    tree = out / "tree"
    subprocess.run(["dpkg-deb", "-R", str(deb), str(tree)], check=True)
    control = tree / "DEBIAN" / "control"
    old, new_version = f"Version: {VERSION}-1\n", f"Version: {VERSION}-{revision}\n"
    control.write_text(control.read_text().replace(old, new_version))
    new = out / f"walkerd_{VERSION}-{revision}.deb"
    subprocess.run(
        ["dpkg-deb", "--root-owner-group", "-Zgzip", "-z1", "-b", str(tree), str(new)],
        check=True,
        capture_output=True,
    )
    shutil.rmtree(tree)
    return new


@pytest.fixture(scope="session")
def debs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    if (why := chroot_possible()) is not None or shutil.which("dpkg-deb") is None:
        pytest.fail(why or "needs dpkg-deb (apt-get install dpkg)")
    out = tmp_path_factory.mktemp("deb")
    t0 = time.monotonic()
    deb = build_deb(out, built_wheel(tmp_path_factory.mktemp("dist")), 1)
    print(f"built {deb.name} ({deb.stat().st_size / 1e6:.0f} MB) in {time.monotonic() - t0:.0f} s")
    return deb, bumped(deb, 2, out)


def test_the_package_installs_upgrades_and_purges_in_a_chroot(
    slow_deploy: None, debs: tuple[Path, Path], tmp_path: Path
) -> None:
    deb, deb2 = debs
    logs = tmp_path / "logs"
    logs.mkdir()
    t0 = time.monotonic()
    r = overlay_chroot(
        SCRIPT,
        [deb.parent, tmp_path],
        {"DEB": str(deb), "DEB2": str(deb2), "LOGS": str(logs)},
        tmp_path,
    )
    print(f"install, reinstall, upgrade, remove, purge: {time.monotonic() - t0:.0f} s")
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines() == expected(VERSION), r.stdout + r.stderr
    # Nothing of it reached the host.
    assert not Path("/opt/walkerd").exists()
    assert "walkerd:" not in Path("/etc/passwd").read_text()
    assert not Path("/var/lib/dpkg/info/walkerd.list").exists()


def test_the_package_names_only_its_final_paths(slow_deploy: None, debs: tuple[Path, Path]) -> None:
    """No file of the package names the staging root it was built under; the commands'
    interpreters are the venv's at its final path; the conffile is the shipped config."""
    deb, _ = debs
    listing = subprocess.run(
        ["dpkg-deb", "-c", str(deb)], capture_output=True, text=True, check=True
    ).stdout
    assert "./opt/walkerd/venv/bin/walkerd" in listing
    assert "./usr/bin/walkerd -> /opt/walkerd/venv/bin/walkerd" in listing
    assert "/pip" not in listing.replace("/pip_", "")  # no pip in the shipped venv
    for cmd in ("walkerd", "walker-sim", "walker-plant"):  # walkerd.cli.manuals' outputs
        assert f"./usr/share/man/man1/{cmd}.1.gz" in listing
        assert f"./usr/share/bash-completion/completions/{cmd}" in listing
    script = subprocess.run(
        ["dpkg-deb", "--fsys-tarfile", str(deb)], capture_output=True, check=True
    ).stdout
    assert b"walkerd-deb." not in script  # the staging folder's name (mktemp)
    info = subprocess.run(["dpkg-deb", "-I", str(deb)], capture_output=True, text=True).stdout
    assert f"Version: {VERSION}-1" in info and "Depends: python3.11" in info
