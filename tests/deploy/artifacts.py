"""What the packaging tests share: the wheel built once (deploy/build-wheel.sh), a wheelhouse
of the pinned dependencies (constraints.txt; downloaded once and cached), and the
throwaway overlay chroot the install tests run in."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CONSTRAINTS = REPO / "constraints.txt"
CACHE_ROOT = Path(
    os.environ.get("WALKERD_VCAN_VM_CACHE") or Path.home() / ".cache" / "walkerd-vcan-vm"
)
"""Shared with tools/vcan_vm: downloads that outlive a test session."""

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
    REPO="$REPO" WH="$WH" LOGS="$LOGS" DEB="$DEB" DEB2="$DEB2" /bin/bash -c "$SCRIPT"
"""
"""An overlay of the host's root (the host's files below, a tmpfs above) in a private mount
namespace: the script runs against the real Debian system and every change vanishes."""


def runtime_requirements() -> list[str]:
    """walkerd's runtime dependencies, as pyproject.toml declares them."""
    return list(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"])


def wheelhouse() -> Path:
    """Wheels of the runtime dependencies at the versions of constraints.txt (``pip
    download`` once per constraints file and requirement list, then from the cache)."""
    reqs = runtime_requirements()
    key = hashlib.sha256(("\n".join(reqs) + CONSTRAINTS.read_text()).encode()).hexdigest()[:16]
    cache_dir = CACHE_ROOT / f"wheels-{key}"
    if not (cache_dir / "complete").is_file():
        shutil.rmtree(cache_dir, ignore_errors=True)
        cache_dir.mkdir(parents=True)
        subprocess.run(
            [
                *(sys.executable, "-m", "pip", "download", "-q", "--only-binary=:all:"),
                *("-c", str(CONSTRAINTS), "-d", str(cache_dir), *reqs),
            ],
            check=True,
        )
        (cache_dir / "complete").write_text(key + "\n")
    return cache_dir


def _build_wheel(out: Path) -> Path:
    r = subprocess.run(
        [str(REPO / "deploy" / "build-wheel.sh"), "--out", str(out), "--python", sys.executable],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return Path(r.stdout.strip().splitlines()[-1])


_built: list[Path] = []


def built_wheel(out: Path) -> Path:
    """walkerd's wheel, built by deploy/build-wheel.sh into ``out`` on the first call of the
    session; later calls return that one."""
    if not _built:
        _built.append(_build_wheel(out))
    return _built[0]


def overlay_chroot(
    script: str, binds: list[Path], env: dict[str, str], tmp: Path
) -> subprocess.CompletedProcess[str]:
    """Run ``script`` (bash) as root in a throwaway overlay chroot of the host's root, with
    ``binds`` mounted at their own paths and ``env`` (REPO, WH, LOGS, DEB, DEB2) set."""
    mnt = tmp / "chroot"
    mnt.mkdir()
    full = {"REPO": "", "WH": "", "LOGS": "", "DEB": "", "DEB2": "", **env}
    return subprocess.run(
        [
            *("unshare", "--mount", "--propagation", "private", "sh", "-c", CHROOT, "chroot"),
            *(str(mnt), *map(str, binds)),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        env={**full, "SCRIPT": script, "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"},
    )


def chroot_possible() -> str | None:
    """Why the overlay chroot cannot run here, or None."""
    if os.geteuid() != 0:
        return "needs root (mount namespaces, chroot)"
    if shutil.which("unshare") is None or not Path("/usr/bin/python3").exists():
        return "needs unshare (util-linux) and Debian's /usr/bin/python3"
    return None
