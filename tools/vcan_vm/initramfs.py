"""The guest's initramfs: a static busybox, the kernel modules, ``init.sh`` as /init and the
run's settings, packed as a newc cpio archive without needing privileges."""

from __future__ import annotations

import os
import struct
from pathlib import Path

from .failure import MissingError

INIT_SCRIPT = Path(__file__).resolve().parent / "init.sh"

CpioEntry = tuple[str, int, bytes, int]
"""(path, mode with file type bits, content, rdev) of one cpio entry."""


def is_static_elf(path: Path) -> bool:
    """An ELF executable without a program interpreter (PT_INTERP)."""
    with path.open("rb") as f:
        head = f.read(64)
        if len(head) < 64 or head[:4] != b"\x7fELF" or head[4] != 2:  # 64-bit only
            return False
        (phoff,) = struct.unpack_from("<Q", head, 0x20)
        phentsize, phnum = struct.unpack_from("<HH", head, 0x36)
        f.seek(phoff)
        table = f.read(phentsize * phnum)
    return all(struct.unpack_from("<I", table, i * phentsize)[0] != 3 for i in range(phnum))


def find_busybox() -> Path:
    for cand in ("/bin/busybox", "/usr/bin/busybox"):
        p = Path(cand)
        if p.is_file() and is_static_elf(p):
            return p
    raise MissingError("no static busybox (apt-get install busybox-static)")


def cpio_newc(entries: list[CpioEntry]) -> bytes:
    """A cpio archive in the kernel's "newc" format.

    ``entries``: (path, mode with file type bits, content, rdev); a symlink's content is its
    target. Device nodes need no privileges here, unlike ``mknod`` + ``cpio``.
    """
    out = bytearray()

    def pad4() -> None:
        out.extend(b"\0" * (-len(out) % 4))

    for ino, (name, mode, data, rdev) in enumerate([*entries, ("TRAILER!!!", 0, b"", 0)], 1):
        fname = name.encode() + b"\0"
        # ino, mode, uid, gid, nlink, mtime, filesize, devmajor, devminor, rdevmajor,
        # rdevminor, namesize, check
        size, rmaj, rmin = len(data), os.major(rdev), os.minor(rdev)
        fields = (ino, mode, 0, 0, 1, 0, size, 0, 0, rmaj, rmin, len(fname), 0)
        out.extend(b"070701" + b"".join(b"%08X" % v for v in fields))
        out.extend(fname)
        pad4()
        out.extend(data)
        pad4()
    return bytes(out)


def build_initramfs(kdir: Path, busybox: Path, conf: str) -> bytes:
    d, f, x = 0o040755, 0o100644, 0o100755
    folders = ("bin", "dev", "proc", "sys", "host", "lower", "rw", "modules", "sbin", "usr")
    entries: list[CpioEntry] = [(name, d, b"", 0) for name in (*folders, "usr/bin", "usr/sbin")]
    entries += [
        ("dev/console", 0o020600, b"", os.makedev(5, 1)),
        ("dev/null", 0o020666, b"", os.makedev(1, 3)),
        ("bin/busybox", x, busybox.read_bytes(), 0),
        ("init", x, INIT_SCRIPT.read_bytes(), 0),
        ("vcan-vm.conf", f, conf.encode(), 0),
    ]
    for name in (kdir / "modules.order").read_text().split():
        ko = (kdir / "modules" / f"{name}.ko").read_bytes()
        entries.append((f"modules/{name}.ko", f, ko, 0))
    return cpio_newc(entries)
