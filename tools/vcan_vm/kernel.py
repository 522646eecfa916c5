"""The guest's kernel: Debian's own package, downloaded once and cached, and the order in
which its modules load."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .failure import PROG, USAGE, MissingError

# Modules the guest loads (dependencies are added from each module's modinfo).
MODULES = (
    "virtio_pci",
    "virtio_rng",
    "9pnet_virtio",
    "9p",
    "overlay",
    "can_raw",
    "can_bcm",
    "can_dev",
    "vcan",
)


def cache_dir() -> Path:
    env = os.environ.get("WALKERD_VCAN_VM_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "walkerd-vcan-vm"


def modname(path_or_name: str) -> str:
    """The kernel's module name: file name without .ko, dashes as underscores."""
    name = Path(path_or_name).name
    name = name.removesuffix(".ko")
    return name.replace("-", "_")


def module_depends(ko: Path) -> list[str]:
    """The ``depends=`` list of a module's modinfo."""
    m = re.search(rb"(?:^|\x00)depends=([^\x00]*)\x00", ko.read_bytes())
    if not m or not m.group(1):
        return []
    return [modname(d) for d in m.group(1).decode().split(",") if d]


def load_order(wanted: Iterable[str], index: dict[str, Path], builtin: set[str]) -> list[str]:
    """``wanted`` and their dependencies, each after what it depends on."""
    order: list[str] = []
    seen: set[str] = set()

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if name in seen or name in builtin:
            return
        if name in chain:
            raise MissingError(f"module dependency cycle: {' -> '.join((*chain, name))}")
        if name not in index:
            raise MissingError(f"kernel module {name} not found in the kernel package")
        for dep in module_depends(index[name]):
            visit(dep, (*chain, name))
        seen.add(name)
        order.append(name)

    for name in wanted:
        visit(modname(name), ())
    return order


def apt_kernel_version() -> str:
    """The kernel version linux-image-amd64 depends on, e.g. ``6.1.0-58``."""
    if not shutil.which("apt-cache"):
        raise MissingError("no kernel cached and no apt-cache to find one (Debian's apt)")
    out = subprocess.run(
        ["apt-cache", "depends", "linux-image-amd64"], capture_output=True, text=True
    ).stdout
    m = re.search(r"Depends: linux-image-(\S+)-amd64\b", out)
    if not m:
        raise MissingError("cannot find linux-image-amd64 in apt's lists (run apt-get update)")
    return m.group(1)


def _version_key(version: str) -> list[int | str]:
    return [int(x) if x.isdigit() else x for x in re.split(r"[.-]", version)]


def cached_kernels(cache: Path) -> list[str]:
    found = [p.parent.name for p in cache.glob("*/vmlinuz")]
    return sorted(found, key=_version_key)


def kernel_dir(cache: Path, version: str | None, fetch: bool) -> Path:
    """The cached kernel (vmlinuz, modules/, modules.order): fetched on first use."""
    if version is None:
        have = cached_kernels(cache)
        version = have[-1] if have else None
    if version is None:
        if not fetch:
            raise MissingError(f"no kernel cached in {cache} (run: {USAGE} fetch)")
        version = apt_kernel_version()
    kdir = cache / version
    if (
        not (kdir / "modules.order").is_file()
        or not (kdir / "vmlinuz").is_file()
        or _order_stale(kdir)
    ):
        if not fetch:
            raise MissingError(f"kernel {version} not cached in {cache} (run: {USAGE} fetch)")
        unpack_kernel(cache, version)
    return kdir


def _order_stale(kdir: Path) -> bool:
    """The cached module set was made for another MODULES list."""
    stamp = kdir / "modules.wanted"
    return not stamp.is_file() or stamp.read_text().split() != list(MODULES)


def download_kernel(kdir: Path, pkg: str) -> Path:
    """The package's .deb in ``kdir``: ``apt-get download`` it there unless it is there."""
    debs = sorted(kdir.glob(f"{pkg}_*.deb"))
    if not debs:
        if not shutil.which("apt-get"):
            raise MissingError(f"cannot download {pkg}: no apt-get")
        print(f"{PROG}: downloading {pkg} into {kdir}", file=sys.stderr)
        r = subprocess.run(
            ["apt-get", "download", "-q", pkg], cwd=kdir, capture_output=True, text=True
        )
        debs = sorted(kdir.glob(f"{pkg}_*.deb"))
        if r.returncode != 0 or not debs:
            last = (r.stderr.strip().splitlines() or ["no output"])[-1]
            raise MissingError(f"cannot download {pkg} (apt-get download: {last})")
    return debs[-1]


def unpack_kernel(cache: Path, version: str) -> None:
    """``apt-get download`` the kernel package (kept in the cache) and unpack what we use."""
    pkg = f"linux-image-{version}-amd64"
    kdir = cache / version
    kdir.mkdir(parents=True, exist_ok=True)
    deb = download_kernel(kdir, pkg)
    if not shutil.which("dpkg-deb"):
        raise MissingError("dpkg-deb not found (Debian's dpkg)")
    with tempfile.TemporaryDirectory(prefix="vcan-vm-kernel-") as tmp:
        r = subprocess.run(["dpkg-deb", "-x", str(deb), tmp], capture_output=True, text=True)
        if r.returncode != 0:
            raise MissingError(f"cannot unpack {deb.name}: {r.stderr.strip()}")
        root = Path(tmp)
        vmlinuz = sorted((root / "boot").glob("vmlinuz-*"))
        mods = sorted((root / "lib" / "modules").glob("*"))
        if not vmlinuz or not mods:
            raise MissingError(f"{deb.name} has no boot/vmlinuz-* or lib/modules/*")
        moddir = mods[0]
        order = copy_modules(moddir, kdir / "modules")
        shutil.copyfile(vmlinuz[-1], kdir / "vmlinuz")
        (kdir / "release").write_text(moddir.name + "\n")
        (kdir / "modules.order").write_text("\n".join(order) + "\n")
        (kdir / "modules.wanted").write_text("\n".join(MODULES) + "\n")


def copy_modules(moddir: Path, out: Path) -> list[str]:
    """MODULES and their dependencies from an unpacked ``lib/modules/<release>`` into
    ``out`` (emptied first) as ``<name>.ko``; their load order."""
    index = {modname(str(p)): p for p in moddir.rglob("*.ko")}
    builtin_file = moddir / "modules.builtin"
    builtin = (
        {modname(line.strip()) for line in builtin_file.read_text().splitlines()}
        if builtin_file.is_file()
        else set()
    )
    order = load_order(MODULES, index, builtin)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    for name in order:
        shutil.copyfile(index[name], out / f"{name}.ko")
    return order
