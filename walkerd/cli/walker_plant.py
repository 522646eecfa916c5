"""``walker-plant``: the walker and its firmware nodes on a CAN bus.

The nodes: encoder, force sensor, brake, the yaw-rate gyro (``ImuData``, unless the
scenario's ``sensors.gyro`` is null) and the localiser (``PoseFix``, when
``sensors.pose_fix`` is given), every sensor frame ``sensors.delay_s`` late, faults from
its ``faults:`` (:mod:`walkerd.rig.emulator`, :mod:`walkerd.rig.faults`).

Runs :class:`~walkerd.rig.emulator.PlantEmulator` for a scenario: in real time against the
monotonic clock (``advance_to(now)`` about every millisecond), or with ``--no-realtime`` as
fast as the CPU allows (emulated time only, for smoke runs). Stops after ``--duration``
seconds (default: the scenario's ``duration_s``) or on SIGTERM / SIGINT, then prints one
JSON line: ``final_pose`` [x m, y m, theta rad], ``reached``, ``reached_at_s`` (s after the
start), ``time_s`` (emulated), ``brake_fallback_s`` (time in the brake node's own fallback),
``brake_fallback_now``, ``commands_received``, ``send_errors``, ``frames_sent``, ``lag_max_s``
(in real time, the most the emulation fell behind the clock: on a CPU too slow for real time
it advances at most ``CATCH_UP_S`` per step, and a stop still lands at once).

Exit codes: 0 the run ended (time or signal), 2 a bad scenario, config, bus or command line
(one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from firmware_protocol import load
from walkerd.cli import EXIT_OK, CommandError, Subparsers, run_script
from walkerd.config import WalkerConfig, load_config
from walkerd.io.bus import CanPort, open_bus
from walkerd.io.files import null_nonfinite
from walkerd.rig.emulator import PlantEmulator
from walkerd.sim.scenario import Scenario, load_scenario

TICK_S = 1e-3
CATCH_UP_S = 0.05  # real time: emulated time per advance_to call at most, s
FAST_STEP_S = 0.01  # --no-realtime: emulated time per advance_to call


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-plant --bus-interface I --bus-channel C --scenario FILE [...]``."""
    p = subparsers.add_parser(
        "walker-plant",
        help="the walker and its firmware nodes on a CAN bus",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--bus-interface",
        required=True,
        help="python-can interface: virtual or socketcan (udp_multicast refused)",
    )
    p.add_argument("--bus-channel", required=True, help="bus channel, e.g. vcan0")
    p.add_argument(
        "--scenario",
        required=True,
        type=Path,
        help="scenario YAML (schema, sensors: walkerd/sim/scenario.py; faults: "
        "walkerd/rig/faults.py)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="walkerd config YAML (default: built-in Section V values)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="seconds to run (default: the scenario's duration_s)",
    )
    p.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="follow the monotonic clock (default); --no-realtime: as fast as possible",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Check the inputs before the bus, run the emulator, print its summary line."""
    if args.duration is not None and not args.duration > 0:
        raise CommandError(f"--duration must be > 0, got {args.duration}")
    cfg = load_config(args.config)
    sc = load_scenario(args.scenario, cfg)
    sc.force_profile()  # a bad force CSV is a bad scenario: report it before the bus
    # The brake node listens to BrakeCommand only (kernel filters where supported).
    bus = open_bus(
        args.bus_interface,
        args.bus_channel,
        receive_ids=[load().message("BrakeCommand").frame_id],
    )
    duration = sc.duration_s if args.duration is None else args.duration
    emu, lag = emulate(CanPort(bus), sc, cfg, duration, args.realtime)
    summary = {**emu.summary(), "frames_sent": emu.frames_sent(), "lag_max_s": lag}
    print(json.dumps(null_nonfinite(summary), allow_nan=False))
    return EXIT_OK


def emulate(
    port: CanPort, sc: Scenario, cfg: WalkerConfig, duration: float, realtime: bool
) -> tuple[PlantEmulator, float]:
    """Run the emulator for ``duration`` s (real or emulated time) or until SIGTERM /
    SIGINT, whatever the CPU: a stop is seen within :data:`CATCH_UP_S` of emulation. The
    emulator, and in real time the most its emulated time fell behind the clock (s; 0 with
    ``--no-realtime``). The signal handlers are restored and the port closed after."""
    stop: list[int] = []
    lag = [0.0]

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        start = time.monotonic() if realtime else 0.0
        emu = PlantEmulator(port, sc, cfg, start_time=start)
        end = start + duration
        if realtime:
            while not stop:
                now = time.monotonic()
                # At most CATCH_UP_S at a time: on a CPU too slow for real time (a loaded
                # emulated guest) the backlog would grow with every call, and a stop wait
                # behind it; the emulator then runs behind the clock (``lag_max_s``).
                target = min(now, end, emu.time + CATCH_UP_S)
                emu.advance_to(target)
                lag[0] = max(lag[0], now - target)
                if target >= end:
                    break
                if target >= now:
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
    return emu, lag[0]


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-plant`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
