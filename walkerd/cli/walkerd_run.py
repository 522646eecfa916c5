"""``walkerd run``: the daemon, as systemd runs it.

Opens the bus from the config (overridable on the command line), the control socket, and
runs the loop on the monotonic clock until SIGTERM or SIGINT, then commands ``Kc``.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
from pathlib import Path

import structlog

from firmware_protocol import load
from walkerd.cli import EXIT_OK, Subparsers
from walkerd.config import WalkerConfig, load_config, validate
from walkerd.daemon.loop import Loop
from walkerd.io.bus import open_port
from walkerd.io.clock import MonotonicClock
from walkerd.io.control_socket import ControlError, ControlServer
from walkerd.io.logsetup import configure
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
    p.add_argument("--record", help="write a tick recording to this file")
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
    if args.log_format:
        daemon = dataclasses.replace(daemon, log_format=args.log_format)
    return validate(
        dataclasses.replace(cfg, bus=bus, daemon=daemon), str(args.config or "<command line>")
    )


def run(args: argparse.Namespace) -> int:
    """Open the bus and the control socket, run the loop until SIGTERM or SIGINT."""
    cfg = effective_config(args)
    configure(cfg.daemon.log_format)
    log = structlog.get_logger("walkerd")
    proto = load()
    port = open_port(
        cfg.bus.interface,
        cfg.bus.channel,
        receive_ids=[m.frame_id for m in proto.messages],
        bitrate=cfg.bus.bitrate,
    )
    try:
        control = ControlServer(cfg.daemon.control_socket) if cfg.daemon.control_socket else None
    except ControlError:
        port.close()
        raise
    stop: dict[str, str | None] = {"signal": None}

    def on_signal(signum: int, _frame: object) -> None:
        stop["signal"] = signal.Signals(signum).name

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    recorder = Recorder(cfg.daemon.record) if cfg.daemon.record else None
    loop = Loop(
        cfg, port, MonotonicClock(), proto, notifier=Notifier(), control=control, recorder=recorder
    )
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
        record=cfg.daemon.record,
        notify=loop.notifier.enabled,
        watchdog_s=loop.notifier.watchdog_s,
    )
    try:
        loop.run(stop=lambda: stop["signal"] is not None)
    finally:
        if control is not None:
            control.close()
        port.close()
    log.info("exit", signal=stop["signal"])
    return EXIT_OK
