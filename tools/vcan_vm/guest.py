"""Running the command in the guest: its script and settings in the scratch folder, QEMU
booted on the initramfs, the console relayed (boot messages to a log, the command's output
to stdout), and the command's exit status as the tool's."""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from .failure import PROG, USAGE, MissingError, die
from .initramfs import build_initramfs, find_busybox
from .kernel import cache_dir, kernel_dir

QEMU = "qemu-system-x86_64"

BEGIN = b"@@vcan-vm:begin@@"
RC_RE = re.compile(rb"@@vcan-vm:rc=(\d+)@@")

DEFAULT_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"


def is_below_tmpfs(path: str) -> bool:
    """The guest hides this host path under one of its tmpfs mounts."""
    return any(path == d or path.startswith(d + "/") for d in ("/tmp", "/var/tmp", "/run"))


def command_script(argv: list[str], cwd: str, env: dict[str, str]) -> str:
    lines = ["# written by tools/vcan_vm: the command, run in the guest"]
    lines += [f"export {k}={shlex.quote(v)}" for k, v in env.items()]
    lines += [f"cd {shlex.quote(cwd)} || exit 125", "exec " + shlex.join(argv), ""]
    return "\n".join(lines)


def guest_env(extra: list[str], scratch: Path) -> dict[str, str]:
    env = {
        "PATH": DEFAULT_PATH,
        "HOME": "/tmp",
        "LANG": "C.UTF-8",
        "TERM": "dumb",
        "PYTHONDONTWRITEBYTECODE": "1",
        "WALKERD_SOCKETCAN": "1",
        "VCAN_VM_SCRATCH": str(scratch),
    }
    for item in extra:
        key, eq, value = item.partition("=")
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            die(f"bad --env {item!r}: NAME=VALUE or NAME")
        if eq:
            env[key] = value
        elif key in os.environ:
            env[key] = os.environ[key]
    return env


def guest_conf(kdir: Path, scratch: Path, cwd: str, args: argparse.Namespace) -> str:
    """/vcan-vm.conf of the initramfs: the settings init.sh reads."""
    modules = " ".join((kdir / "modules.order").read_text().split())
    return "\n".join(
        [
            f"MODULES={shlex.quote(modules)}",
            f"SCRATCH={shlex.quote(str(scratch))}",
            f"VCANS={shlex.quote(' '.join(args.vcan))}",
            f"ROOT_MODE={'overlay' if args.overlay else 'ro'}",
            # The guest puts a tmpfs on /tmp, /var/tmp and /run: a working folder below one
            # of them (a checkout in /tmp, say) is bound back in from the host's root.
            f"KEEP={shlex.quote(cwd if is_below_tmpfs(cwd) else '')}",
            "",
        ]
    )


def qemu_argv(kdir: Path, initrd: Path, scratch: Path, args: argparse.Namespace) -> list[str]:
    append = "console=ttyS0 panic=-1 quiet loglevel=3 random.trust_cpu=on"
    # fmt: off
    return [
        QEMU, "-nodefaults", "-no-user-config", "-no-reboot", "-display", "none",
        "-accel", args.accel, "-cpu", args.cpu, "-smp", str(args.smp), "-m", str(args.memory),
        "-kernel", str(kdir / "vmlinuz"), "-initrd", str(initrd), "-append", append,
        "-chardev", "stdio,id=con,signal=off", "-serial", "chardev:con",
        "-fsdev", "local,id=hostroot,path=/,security_model=passthrough,readonly=on,"
                  "multidevs=remap",
        "-device", "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot",
        "-fsdev", f"local,id=scratch,path={scratch},security_model=passthrough,"
                  "multidevs=remap",
        "-device", "virtio-9p-pci,fsdev=scratch,mount_tag=scratch",
        "-device", "virtio-rng-pci", "-nic", "none",
    ]
    # fmt: on


@dataclass
class Outcome:
    """What the console showed of one boot."""

    rc: int | None = None
    """The command's exit status, from the console's last marker line."""
    begun: bool = False
    """The guest got as far as starting the command."""
    timed_out: bool = False
    """--timeout ran out and the guest was killed."""


def find_pieces(args: argparse.Namespace) -> tuple[Path, Path]:
    """The static busybox and the cached kernel's folder (fetched unless --no-fetch)."""
    if not shutil.which(QEMU):
        raise MissingError(f"{QEMU} not found (apt-get install qemu-system-x86)")
    busybox = find_busybox()
    kdir = kernel_dir(cache_dir(), args.kernel_version, fetch=not args.no_fetch)
    return busybox, kdir


def prepare_scratch(args: argparse.Namespace, kdir: Path, busybox: Path) -> tuple[Path, Path]:
    """The scratch folder and, in it, ``.vcan-vm/`` with the command's script and the
    initramfs; (scratch, .vcan-vm)."""
    scratch = Path(args.scratch or tempfile.mkdtemp(prefix="vcan-vm-")).resolve()
    scratch.mkdir(parents=True, exist_ok=True)
    meta = scratch / ".vcan-vm"
    meta.mkdir(exist_ok=True)
    (meta / "rc").unlink(missing_ok=True)
    cwd = str(Path(args.cwd or os.getcwd()).resolve())
    (meta / "cmd.sh").write_text(command_script(args.command, cwd, guest_env(args.env, scratch)))
    conf = guest_conf(kdir, scratch, cwd, args)
    (meta / "initramfs.cpio").write_bytes(build_initramfs(kdir, busybox, conf))
    return scratch, meta


def relay_console(
    console: IO[bytes], log: IO[bytes], outcome: Outcome, args: argparse.Namespace, started: float
) -> None:
    """Boot messages into ``log`` (and stderr with --verbose) up to the begin marker, then
    the command's output to stdout up to the marker with its exit status."""
    for raw in console:
        line = raw.replace(b"\r", b"")
        if not outcome.begun:
            log.write(line)
            if args.verbose:
                sys.stderr.buffer.write(line)
                sys.stderr.flush()
            if BEGIN in line:
                outcome.begun = True
                if args.verbose or args.times:
                    up = time.monotonic() - started
                    print(f"{PROG}: guest up after {up:.1f} s", file=sys.stderr)
            continue
        m = RC_RE.search(line)
        if m:
            sys.stdout.buffer.write(line[: m.start()])
            outcome.rc = int(m.group(1))
            continue
        if outcome.rc is None:
            sys.stdout.buffer.write(line)
            sys.stdout.flush()


def boot(argv: list[str], meta: Path, args: argparse.Namespace, started: float) -> Outcome:
    """QEMU run to its end (killed when --timeout runs out), its console relayed."""
    outcome = Outcome()
    with (meta / "boot.log").open("wb") as log, open(meta / "qemu.stderr", "wb") as qerr:
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=qerr,
            start_new_session=True,
        )
        deadline = started + args.timeout

        def on_alarm(signum: int, frame: object) -> None:
            outcome.timed_out = True
            os.killpg(proc.pid, signal.SIGKILL)

        signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, max(0.1, deadline - time.monotonic()))
        try:
            assert proc.stdout is not None
            relay_console(proc.stdout, log, outcome, args, started)
            proc.wait()
        except KeyboardInterrupt:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            die("interrupted", 130)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    return outcome


def exit_status(outcome: Outcome, meta: Path, args: argparse.Namespace, started: float) -> int:
    """The command's exit status (the guest's rc file wins over the console); the tool stops
    with 124 on a timeout, with 125 when the guest ended before the command did."""
    sys.stdout.flush()
    elapsed = time.monotonic() - started
    rc = outcome.rc
    if (meta / "rc").is_file():
        rc = int((meta / "rc").read_text().strip() or 125)
    if args.times:
        print(f"{PROG}: done after {elapsed:.1f} s (rc {rc})", file=sys.stderr)
    boot_log = meta / "boot.log"
    if outcome.timed_out:
        die(f"timed out after {args.timeout:.0f} s (boot log: {boot_log})", 124)
    if rc is None:
        stopped = f"the guest stopped before the command ended (boot log: {boot_log})"
        tail = (meta / "qemu.stderr").read_text(errors="replace").strip().splitlines()
        why = tail[-1] if tail else stopped
        die(why if not outcome.begun else stopped)
    return rc


def run(args: argparse.Namespace) -> int:
    """``run``: the command in a fresh guest; its exit status."""
    if not args.command:
        die(f"no command given ({USAGE} run [options] -- COMMAND [ARG...])")
    try:
        busybox, kdir = find_pieces(args)
    except MissingError as exc:
        die(str(exc))
    own_scratch = args.scratch is None
    scratch, meta = prepare_scratch(args, kdir, busybox)
    argv = qemu_argv(kdir, meta / "initramfs.cpio", scratch, args)
    if args.verbose:
        print(f"{PROG}: {shlex.join(argv)}", file=sys.stderr)
    started = time.monotonic()
    outcome = boot(argv, meta, args, started)
    rc = exit_status(outcome, meta, args, started)
    if own_scratch and not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)
    return rc
