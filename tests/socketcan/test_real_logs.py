"""The logs of a walk over real SocketCAN go through walker-replay and walker-identify.

walkerd and walker-plant on the link, as separate processes, recorded at once by can-utils'
``candump -L`` and by python-can's ``python -m can.logger`` (ASC): loggers that timestamp
each frame on receive, so the two processes' frames come a few ms out of order (issue 12:
refused before). Both logs must be read (sorted within ``--reorder-window-s``, the count
reported), replayed, and taken by walker-identify. What the replay of a real bus agrees to
is not asserted (the tick reconstruction is approximate there, walkerd/tuning/log_replay.py),
nor that the walk is guided (under TCG the daemon may tick at 1 Hz and stay in STANDBY: the
walk is test_walkerd_e2e.py's): that the tools take real logs is.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
from pathlib import Path

from socketcan_harness import (
    SLOW_GUEST,
    CanLogger,
    Proc,
    need_binaries,
    plant,
    write_config,
)

START = [0.0, 0.0, math.pi / 2]  # the scenario's start and goal (scenarios/s-shape.yaml)
GOAL = [6.0, 6.0, math.pi / 2]
UP_S = 180.0  # bound for a process to start (imports over 9p under TCG are slow)
# Under TCG on a loaded machine the loggers' steps back reach 40 ms (one guest run: 11 frames,
# up to 38 ms); real hardware some 20 ms (issue 12): the default window there.
WINDOW = ["--reorder-window-s", "0.2"] if SLOW_GUEST else []
READ_ERRORS = ("timestamps go", "unreadable", "unknown log format", "no frame of the walker")


def run_json(argv: list[str], timeout: float = 900.0) -> tuple[int, dict, str]:
    r = subprocess.run(
        [*argv, "--json"], capture_output=True, text=True, timeout=timeout, check=False
    )
    return r.returncode, (json.loads(r.stdout) if r.stdout.strip() else {}), r.stderr


def test_candump_and_can_logger_logs_go_through_replay_and_identify(
    vcan, candump, tmp_path: Path, artifacts: Path
) -> None:
    bins = need_binaries("walkerd", "walker-plant", "walker-replay", "walker-identify")
    cfg = write_config(
        tmp_path / "walkerd.yaml",
        start_pose=START,
        goal=GOAL,
        control_socket=str(tmp_path / "control.sock"),
    )
    dump = candump("real.log")
    asc = CanLogger(vcan, tmp_path / "real.asc", keep=artifacts / "real.asc")
    d = Proc(
        [
            bins["walkerd"],
            "run",
            "--config",
            str(cfg),
            "--bus-interface",
            "socketcan",
            "--bus-channel",
            vcan,
        ],
        artifacts / "walkerd.log",
    )
    d.wait_event(lambda e: e.get("event") == "start", UP_S, "walkerd's start line")
    p = plant(bins, cfg, vcan, artifacts / "plant.log", duration=200)
    if SLOW_GUEST:  # both processes on the bus for 30 s, guided or not
        # (walker-plant takes up to 2 minutes to start there: until the daemon leaves
        # STARTING, all its inputs were heard once)
        d.wait_event(
            lambda e: e.get("event") == "mode" and e.get("from") == "STARTING",
            300.0,
            "walkerd hearing walker-plant",
        )
        time.sleep(30.0)
    else:  # a guided walk long enough to identify from (30 spans of 1 s)
        d.mode_event("GUIDING", UP_S)
        time.sleep(45.0)
    assert p.stop(signal.SIGTERM) == 0
    assert d.stop(signal.SIGTERM) == 0
    dump.stop()
    assert asc.stop() == 0
    (artifacts / "walkerd.yaml").write_text(cfg.read_text())  # (to rerun the tools on them)

    ticks = {}
    for log in (dump.path, asc.path):
        code, r, err = run_json(
            [
                bins["walker-replay"],
                str(log),
                "--config",
                str(cfg),
                "--no-plots",
                "--quiet",
                *WINDOW,
            ]
        )
        assert code in (0, 1), (log.name, err)  # read and replayed (1: diverged or gaps)
        ro = r["log"]["reordered"]
        assert 0 <= ro["max_step_back_s"] <= ro["window_s"], ro
        assert r["compared"] > 10 and r["log"]["from_s"] == 0.0, r["log"]
        ticks[log.suffix] = r["ticks"]
        (artifacts / f"replay-{log.suffix[1:]}.json").write_text(json.dumps(r, indent=2))

        code, r, err = run_json(
            [bins["walker-identify"], str(log), "--config", str(cfg), "--no-plots", *WINDOW]
        )
        # Under TCG the daemon ticks slower than the brake node's command timeout, so the
        # brakes are in their own fallback and walker-identify has no span to estimate from
        # (exit 2, said why): there the log itself must have been taken. On a host with
        # vcan, the walk is identified.
        if SLOW_GUEST:
            assert code == 0 or (code == 2 and not any(e in err for e in READ_ERRORS)), err
        else:
            assert code == 0, err
        if code == 0:
            assert r["log"]["reordered"]["frames"] >= 0 and r["spans"] > 0
    # The two loggers saw the same bus: the same ticks, up to when each started and stopped.
    assert abs(ticks[".log"] - ticks[".asc"]) <= 0.05 * ticks[".log"], ticks
