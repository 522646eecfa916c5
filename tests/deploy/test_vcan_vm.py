"""tools/vcan_vm without booting: the initramfs, module order, checks and error lines."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import types
from pathlib import Path

import pytest

VCAN_VM = Path(__file__).resolve().parents[2] / "tools" / "vcan_vm"


def parse_newc(blob: bytes) -> dict[str, tuple[int, bytes, int]]:
    """name -> (mode, data, rdev) of a newc cpio archive (an independent reader)."""
    out: dict[str, tuple[int, bytes, int]] = {}
    pos = 0
    while True:
        head = blob[pos : pos + 110]
        assert head[:6] == b"070701", f"bad magic at {pos}"
        f = [int(head[6 + 8 * i : 14 + 8 * i], 16) for i in range(13)]
        mode, size, rmaj, rmin, namesize = f[1], f[6], f[9], f[10], f[11]
        pos += 110
        name = blob[pos : pos + namesize - 1].decode()
        pos = (pos + namesize + 3) & ~3
        data = blob[pos : pos + size]
        pos = (pos + size + 3) & ~3
        if name == "TRAILER!!!":
            assert pos == len(blob)
            return out
        out[name] = (mode, data, os.makedev(rmaj, rmin))


def test_cpio_newc_roundtrip(vcan_vm: types.ModuleType) -> None:
    entries = [
        ("bin", 0o040755, b"", 0),
        ("bin/x", 0o100755, b"abcde", 0),
        ("dev/console", 0o020600, b"", os.makedev(5, 1)),
        ("bin/sh", 0o120777, b"busybox", 0),
    ]
    blob = vcan_vm.initramfs.cpio_newc(entries)
    assert len(blob) % 4 == 0
    got = parse_newc(blob)
    assert got == {n: (m, d, r) for n, m, d, r in entries}
    if shutil.which("cpio"):  # and the reference tool agrees
        listing = (
            subprocess.run(["cpio", "-t", "--quiet"], input=blob, capture_output=True, check=True)
            .stdout.decode()
            .split()
        )
        assert listing == [e[0] for e in entries]


def fake_module(directory: Path, name: str, depends: str) -> Path:
    path = directory / f"{name}.ko"
    path.write_bytes(
        b"\x7fELF junk\x00license=GPL\x00depends="
        + depends.encode()
        + b"\x00name="
        + name.replace("-", "_").encode()
        + b"\x00"
    )
    return path


def test_load_order_puts_dependencies_first(vcan_vm: types.ModuleType, tmp_path: Path) -> None:
    kernel = vcan_vm.kernel
    mods = {
        "vcan": "can-dev",
        "can-dev": "",
        "can-raw": "can",
        "can": "",
        "9p": "9pnet,netfs",
        "9pnet": "",
        "netfs": "",
        "ext": "builtin_one",
    }
    index = {kernel.modname(n): fake_module(tmp_path, n, d) for n, d in mods.items()}
    order = kernel.load_order(["vcan", "can_raw", "9p", "ext"], index, {"builtin_one"})
    assert sorted(order) == sorted(kernel.modname(n) for n in mods)
    for name, deps in mods.items():
        for dep in filter(None, deps.split(",")):
            if dep != "builtin_one":
                assert order.index(kernel.modname(dep)) < order.index(kernel.modname(name))
    with pytest.raises(vcan_vm.failure.MissingError, match="kernel module nosuch not found"):
        kernel.load_order(["nosuch"], index, set())


def test_static_elf_detection(vcan_vm: types.ModuleType) -> None:
    assert not vcan_vm.initramfs.is_static_elf(Path(sys.executable).resolve())  # dynamic
    assert not vcan_vm.initramfs.is_static_elf(VCAN_VM / "__main__.py")  # not ELF
    busybox = Path("/bin/busybox")
    if busybox.is_file() and shutil.which("file"):
        described = subprocess.run(
            ["file", "-L", str(busybox)], capture_output=True, text=True
        ).stdout
        assert vcan_vm.initramfs.is_static_elf(busybox) == ("statically linked" in described)


def test_command_script_quotes_every_argument(vcan_vm: types.ModuleType, tmp_path: Path) -> None:
    argv = ["printf", "%s|", "a b", "it's", "$HOME", "*", ""]
    script = vcan_vm.guest.command_script(argv, str(tmp_path), {"X": "1 2", "HOME": "/nowhere"})
    (tmp_path / "cmd.sh").write_text(script)
    out = subprocess.run(
        ["/bin/sh", str(tmp_path / "cmd.sh")], capture_output=True, text=True, check=True, cwd="/"
    ).stdout
    assert out == "a b|it's|$HOME|*||"
    script = vcan_vm.guest.command_script(
        ["/bin/sh", "-c", 'pwd; echo "$X"'], str(tmp_path), {"X": "1 2"}
    )
    out = subprocess.run(["/bin/sh", "-c", script], capture_output=True, text=True, cwd="/").stdout
    assert out.splitlines() == [str(tmp_path), "1 2"]


def run_tool(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(VCAN_VM), *args], capture_output=True, text=True, env=env, timeout=60
    )


def test_missing_qemu_is_one_clear_line(tmp_path: Path) -> None:
    env = {
        "PATH": str(tmp_path),
        "HOME": str(tmp_path),
        "WALKERD_VCAN_VM_CACHE": str(tmp_path / "cache"),
    }
    r = run_tool("run", "--", "true", env=env)
    assert r.returncode == 125
    assert r.stdout == ""
    assert r.stderr.splitlines() == [
        "vcan-vm: qemu-system-x86_64 not found (apt-get install qemu-system-x86)"
    ]


def test_missing_kernel_is_one_clear_line(tmp_path: Path) -> None:
    bindir = tmp_path / "bin"
    bindir.mkdir()
    qemu = bindir / "qemu-system-x86_64"
    qemu.write_text("#!/bin/sh\nexit 99\n")
    qemu.chmod(qemu.stat().st_mode | stat.S_IXUSR)
    env = {
        "PATH": str(bindir),
        "HOME": str(tmp_path),
        "WALKERD_VCAN_VM_CACHE": str(tmp_path / "cache"),
    }
    r = run_tool("run", "--no-fetch", "--", "true", env=env)
    assert r.returncode == 125
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("vcan-vm: ")
    assert ("busybox-static" in lines[0]) or ("python3 tools/vcan_vm fetch" in lines[0])
    r = run_tool("check", env=env)
    assert r.returncode == 1
    assert "kernel: MISSING: no kernel cached" in r.stdout


def test_no_command_is_an_error(tmp_path: Path) -> None:
    r = run_tool("run", env={"PATH": os.environ.get("PATH", ""), "HOME": str(tmp_path)})
    assert r.returncode == 125
    assert r.stderr.startswith("vcan-vm: no command given")
