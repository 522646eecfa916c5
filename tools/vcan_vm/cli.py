"""The command line: ``run``, ``fetch`` and ``check`` (see the package's docstring)."""

from __future__ import annotations

import argparse
import os
import shutil

from . import __doc__ as package_doc
from .failure import PROG, USAGE, MissingError, die
from .guest import QEMU, run
from .initramfs import find_busybox
from .kernel import cache_dir, kernel_dir


def fetch(args: argparse.Namespace) -> int:
    """``fetch``: the kernel downloaded and unpacked into the cache (once)."""
    try:
        kdir = kernel_dir(cache_dir(), args.kernel_version, fetch=True)
    except MissingError as exc:
        die(str(exc))
    print(f"{PROG}: kernel {(kdir / 'release').read_text().strip()} in {kdir}")
    return 0


def check(args: argparse.Namespace) -> int:
    """``check``: one line for each piece, 1 if one is missing."""

    def qemu() -> str:
        return shutil.which(QEMU) or _raise("not found (apt-get install qemu-system-x86)")

    def kernel() -> str:
        return str(kernel_dir(cache_dir(), args.kernel_version, fetch=False))

    ok = True
    for what, probe in (
        (QEMU, qemu),
        ("busybox", lambda: str(find_busybox())),
        ("kernel", kernel),
    ):
        try:
            print(f"{what}: {probe()}")
        except MissingError as exc:
            print(f"{what}: MISSING: {exc}")
            ok = False
    return 0 if ok else 1


def _raise(msg: str) -> str:
    raise MissingError(msg)


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cwd", help="folder to run in (default: the current one)")
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="NAME[=VALUE]",
        help="set a variable in the guest (NAME alone: the host's value)",
    )
    p.add_argument(
        "--vcan",
        action="append",
        metavar="NAME",
        help="vcan link to create (default: vcan0; repeatable)",
    )
    p.add_argument(
        "--scratch",
        help="writable folder shared with the guest (default: a fresh temporary one, "
        "removed afterwards)",
    )
    p.add_argument("--keep", action="store_true", help="keep the temporary scratch folder")
    p.add_argument(
        "--overlay",
        action="store_true",
        help="writable root: the host's files under a throwaway tmpfs overlay",
    )
    p.add_argument("--memory", type=int, default=2048, help="guest memory, MiB")
    p.add_argument("--smp", type=int, default=min(2, os.cpu_count() or 1), help="guest CPUs")
    p.add_argument(
        "--accel",
        default="tcg",
        help="QEMU accelerator (default tcg: KVM does not start on every host)",
    )
    p.add_argument(
        "--cpu",
        default="max",
        help="QEMU CPU model (default max: numpy needs more than the default qemu64)",
    )
    p.add_argument("--timeout", type=float, default=1200.0, help="seconds, boot included")
    p.add_argument("--no-fetch", action="store_true", help="fail if no kernel is cached")
    p.add_argument("--times", action="store_true", help="print boot and total times")
    p.add_argument("-v", "--verbose", action="store_true", help="show the boot log")
    p.add_argument("command", nargs=argparse.REMAINDER)


def parser() -> argparse.ArgumentParser:
    description = (package_doc or "").split("\n\n")[0]
    top = argparse.ArgumentParser(prog=USAGE, description=description)
    top.add_argument(
        "--kernel-version",
        default=os.environ.get("WALKERD_VCAN_VM_KERNEL"),
        help="Debian kernel version, e.g. 6.1.0-58 (default: the newest cached, else the one "
        "linux-image-amd64 depends on)",
    )
    sub = top.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run", help="run a command in the guest")
    add_run_options(p)
    p.set_defaults(func=run)
    sub.add_parser("fetch", help="download and cache the kernel").set_defaults(func=fetch)
    sub.add_parser("check", help="report each piece").set_defaults(func=check)
    return top


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.cmd == "run":
        if args.command and args.command[0] == "--":
            args.command = args.command[1:]
        args.vcan = args.vcan or ["vcan0"]
    status: int = args.func(args)
    return status
