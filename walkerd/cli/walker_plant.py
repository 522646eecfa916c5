"""``walker-plant``: the walker and its encoder, force and brake nodes on a CAN bus.

Runs :class:`~walkerd.rig.emulator.PlantEmulator` for a scenario: in real time against the
monotonic clock (``advance_to(now)`` about every millisecond), or with ``--no-realtime`` as
fast as the CPU allows (emulated time only, for smoke runs). Stops after ``--duration``
seconds (default: the scenario's ``duration_s``) or on SIGTERM / SIGINT, then prints one
JSON line: ``final_pose`` [x m, y m, theta rad], ``reached``, ``reached_at_s`` (s after the
start), ``time_s`` (emulated), ``brake_fallback_s`` (time in the brake node's own fallback),
``brake_fallback_now``, ``commands_received``, ``send_errors``, ``frames_sent``.

Exit codes: 0 the run ended (time or signal), 2 a bad scenario, config, bus or command line
(one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path
from types import FrameType

from firmware_protocol import load
from walkerd.config import ConfigError, load_config
from walkerd.io.bus import BusError, CanPort, open_bus
from walkerd.rig.emulator import PlantEmulator
from walkerd.sim.scenario import load_scenario

TICK_S = 1e-3
FAST_STEP_S = 0.01  # --no-realtime: emulated time per advance_to call


class _Usage(argparse.ArgumentParser):
    """argparse with a one-line error (status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    ap = _Usage(
        prog="walker-plant",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--bus-interface",
        required=True,
        help="python-can interface: virtual or socketcan (udp_multicast refused)",
    )
    ap.add_argument("--bus-channel", required=True, help="bus channel, e.g. vcan0")
    ap.add_argument(
        "--scenario",
        required=True,
        type=Path,
        help="scenario YAML (schema: walkerd/sim/scenario.py, faults: walkerd/rig/faults.py)",
    )
    ap.add_argument(
        "--config",
        type=Path,
        default=None,
        help="walkerd config YAML (default: built-in Section V values)",
    )
    ap.add_argument(
        "--duration",
        type=float,
        default=None,
        help="seconds to run (default: the scenario's duration_s)",
    )
    ap.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="follow the monotonic clock (default); --no-realtime: as fast as possible",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        print(f"walker-plant: --duration must be > 0, got {args.duration}", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
        sc = load_scenario(args.scenario)
        sc.force_profile()  # a bad force CSV is a bad scenario: report it before the bus
    except ConfigError as exc:
        print(f"walker-plant: {exc}", file=sys.stderr)
        return 2
    try:
        # The brake node listens to BrakeCommand only (kernel filters where supported).
        bus = open_bus(
            args.bus_interface,
            args.bus_channel,
            receive_ids=[load().message("BrakeCommand").frame_id],
        )
    except BusError as exc:
        print(f"walker-plant: {exc}", file=sys.stderr)
        return 2
    port = CanPort(bus)
    duration = sc.duration_s if args.duration is None else args.duration
    stop: list[int] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        start = time.monotonic() if args.realtime else 0.0
        emu = PlantEmulator(port, sc, cfg, start_time=start)
        end = start + duration
        if args.realtime:
            while not stop:
                now = time.monotonic()
                emu.advance_to(min(now, end))
                if now >= end:
                    break
                time.sleep(TICK_S)
        else:
            t = start
            while not stop and t < end:
                t = min(t + FAST_STEP_S, end)
                emu.advance_to(t)
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        port.close()
    summary = {**emu.summary(), "frames_sent": emu.frames_sent()}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
