"""``walkerd run``: the daemon, as systemd runs it.

Takes the control socket (one daemon per socket: its lock), opens the bus from the config
(overridable on the command line), locks its memory (``daemon.lock_memory``), and runs the
loop on the monotonic clock until SIGTERM or SIGINT, then commands ``Kc``. Log lines carry
their syslog priority when stdout is the journal (``daemon.log_priority_prefix``).
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import os
import resource
import signal
from pathlib import Path
from typing import Any

import structlog

from firmware_protocol import load
from walkerd.cli import EXIT_OK, CommandError, Subparsers
from walkerd.config import WalkerConfig, load_config, validate
from walkerd.daemon.env import require_flatness
from walkerd.daemon.loop import Loop
from walkerd.daemon.persistence import FILE_NAME as STATE_FILE
from walkerd.errors import WalkerdError
from walkerd.io.atomic import DurableFile, check_writable_dir
from walkerd.io.bus import open_port
from walkerd.io.clock import MonotonicClock
from walkerd.io.control_socket import Access, ControlServer
from walkerd.io.logsetup import configure_for
from walkerd.io.recorder import Recorder
from walkerd.io.sdnotify import Notifier


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``run [--config FILE] [--bus-interface I] [--bus-channel C] ...``."""
    p = subparsers.add_parser("run", help="run the daemon", description=__doc__.split("\n")[0])
    p.add_argument(
        "--config", type=Path, default=None, help="config YAML (default: built-in Section V values)"
    )
    p.add_argument("--bus-interface", help="python-can interface (overrides bus.interface)")
    p.add_argument("--bus-channel", help="python-can channel (overrides bus.channel)")
    p.add_argument("--control-socket", help="control socket path ('' for none)")
    p.add_argument(
        "--record", help="write a tick recording to this file (a new file beside it if it exists)"
    )
    p.add_argument(
        "--state-dir", help="directory of the pose snapshot (overrides daemon.state_dir; '' none)"
    )
    p.add_argument("--log-format", choices=("json", "console"), help="log rendering")
    p.set_defaults(func=run)
    return p


def effective_config(args: argparse.Namespace) -> WalkerConfig:
    """The config file (or the defaults) with the command line's overrides, validated."""
    cfg = load_config(args.config)
    bus = dataclasses.replace(
        cfg.bus,
        interface=args.bus_interface or cfg.bus.interface,
        channel=args.bus_channel or cfg.bus.channel,
    )
    daemon = cfg.daemon
    if args.control_socket is not None:
        daemon = dataclasses.replace(daemon, control_socket=args.control_socket or None)
    if args.record:
        daemon = dataclasses.replace(daemon, record=args.record)
    if args.state_dir is not None:
        daemon = dataclasses.replace(daemon, state_dir=args.state_dir or None)
    if args.log_format:
        daemon = dataclasses.replace(daemon, log_format=args.log_format)
    source = str(args.config or "<command line>")
    require_flatness(cfg.controller.kind, source)  # (the daemon runs Algorithm 1 only)
    return validate(dataclasses.replace(cfg, bus=bus, daemon=daemon), source)


def open_files(cfg: WalkerConfig) -> tuple[Recorder | None, DurableFile | None]:
    """The tick recording (a never-truncating series: ``daemon.record_max_bytes``,
    ``record_files``) and the pose snapshot's file in ``daemon.state_dir``. One that cannot
    be written is a WalkerdError (one line, exit 2: a misconfiguration, which systemd does
    not restart for), found at the start rather than mid-walk."""
    d = cfg.daemon
    state_file = None
    if d.state_dir:
        try:
            folder = check_writable_dir(d.state_dir)
        except OSError as exc:
            raise CommandError(f"daemon.state_dir {d.state_dir}: {exc.strerror or exc}") from None
        state_file = DurableFile(folder / STATE_FILE, background=True, event="snapshot_write")
    try:
        recorder = (
            Recorder.series(d.record, d.record_max_bytes, d.record_files) if d.record else None
        )
    except WalkerdError:
        if state_file is not None:
            state_file.close()
        raise
    return recorder, state_file


MCL_CURRENT, MCL_FUTURE = 1, 2
"""mlockall(2)'s flags (linux/mman.h)."""


def vm_kib(field: str) -> int | None:
    """A ``Vm*`` field of /proc/self/status (``VmLck``, ``VmSize``), kiB; None if unreadable."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def mlockall() -> str | None:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes: None, or why it failed. The
    kernel checks the whole mapped size (VmSize) against RLIMIT_MEMLOCK (``LimitMEMLOCK=``)
    unless the process has CAP_IPC_LOCK."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            return None
        err = ctypes.get_errno()
    except (OSError, AttributeError) as exc:
        return f"no mlockall here: {exc}"
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft // 1024} kiB"
    return f"{os.strerror(err)} (RLIMIT_MEMLOCK {limit}, VmSize {vm_kib('VmSize')} kiB)"


def lock_memory(mode: str, log: Any) -> int | None:
    """Lock the daemon's memory as ``daemon.lock_memory`` says; VmLck after it (kiB). A
    failure is a warning, or with ``required`` a :class:`CommandError` (exit 2)."""
    if mode == "off":
        return None
    error = mlockall()
    if error is not None:
        if mode == "required":
            raise CommandError(f"cannot lock memory (daemon.lock_memory: required): {error}")
        log.warning("memory_not_locked", error=error)
    return vm_kib("VmLck")


def open_control(cfg: WalkerConfig) -> ControlServer | None:
    """The control socket (and its lock: a second daemon stops here, before the bus)."""
    d = cfg.daemon
    return (
        ControlServer(d.control_socket, Access.for_group(d.control_group))
        if d.control_socket
        else None
    )


def run(args: argparse.Namespace) -> int:
    """Take the control socket, open the bus, lock memory, run the loop until SIGTERM or
    SIGINT (a stop, from the start: one during start-up stops the loop at its start, Kc
    commanded, exit 0, as systemd expects of a unit it stops)."""
    stop: dict[str, str | None] = {"signal": None}

    def on_signal(signum: int, _frame: object) -> None:
        stop["signal"] = signal.Signals(signum).name

    before = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _run(args, stop)
    finally:  # (the handlers before, whatever ended the run: a test runs it in-process)
        for s, handler in before.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


def _run(args: argparse.Namespace, stop: dict[str, str | None]) -> int:
    """:func:`run`'s work, its stop signals taken (``stop["signal"]``: the one that came)."""
    cfg = effective_config(args)
    prefixed = configure_for(cfg.daemon.log_format, cfg.daemon.log_priority_prefix, os.environ)
    log = structlog.get_logger("walkerd")
    proto = load()
    control = open_control(cfg)
    try:
        port = open_port(
            cfg.bus.interface,
            cfg.bus.channel,
            receive_ids=[m.frame_id for m in proto.messages],
            bitrate=cfg.bus.bitrate,
        )
    except BaseException:
        if control is not None:
            control.close()
        raise
    try:
        recorder, state_file = open_files(cfg)
    except WalkerdError:
        if control is not None:
            control.close()
        port.close()
        raise
    loop = Loop(
        cfg,
        port,
        MonotonicClock(),
        proto,
        notifier=Notifier(),
        control=control,
        recorder=recorder,
        state_file=state_file,
    )
    try:
        locked_kib = lock_memory(cfg.daemon.lock_memory, log)  # after start-up: all mapped
    except CommandError:
        if control is not None:
            control.close()
        port.close()
        raise
    log.info(
        "start",
        config=str(args.config) if args.config else "<defaults>",
        bus=f"{cfg.bus.interface}:{cfg.bus.channel}",
        tick_s=cfg.daemon.tick_period_s,
        replan_s=cfg.controller.replan_period_s,
        turning_radius_m=cfg.path.turning_radius,
        Kc=list(cfg.controller.Kc),
        goal=list(cfg.daemon.goal) if cfg.daemon.goal else None,
        control_socket=cfg.daemon.control_socket,
        record=recorder.path if recorder is not None else None,
        state_dir=cfg.daemon.state_dir,
        notify=loop.notifier.enabled,
        watchdog_s=loop.notifier.watchdog_s,
        memory_locked_kib=locked_kib,
        priority_prefix=prefixed,
        gc_young_every_ticks=cfg.daemon.gc_young_every_ticks,
    )
    try:
        loop.run(stop=lambda: stop["signal"] is not None)
    finally:
        if control is not None:
            control.close()
        port.close()
    log.info("exit", signal=stop["signal"])
    return EXIT_OK
