"""Ctrl-C on real processes: a job is interrupted with one line and 130 (walker-sim on a long
scenario); walker-plant and walker-monitor take SIGINT as their stop and end normally."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from walkerd.cli import EXIT_INTERRUPTED, EXIT_OK

ROOT = Path(__file__).resolve().parents[2]

LONG = """\
name: long
start: [0.0, 0.0, 1.5707963267948966]
goal: [60.0, 60.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
stand_s: 3000
duration_s: 10000
"""

SETTLE_S = 1.5  # after the imports: the command has parsed and started its job


def start(module: str, argv: list[str]) -> subprocess.Popen[str]:
    """``module``'s main(argv) in a new process; it prints ``ready`` once its imports are
    done (:func:`ready`)."""
    code = (
        "import signal, sys\n"
        # As in a terminal, whatever this test runs under (a background job ignores SIGINT).
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        f"from walkerd.cli.{module} import main\n"
        "print('ready', flush=True)\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    return proc


def ready(proc: subprocess.Popen[str]) -> None:
    """Wait for the imports: a Ctrl-C then reaches the command, not an import."""
    assert proc.stdout is not None
    assert proc.stdout.readline() == "ready\n"


def test_ctrl_c(tmp_path: Path) -> None:
    sc = tmp_path / "long.yaml"
    sc.write_text(LONG)
    procs = {
        "walker-sim": start("walker_sim", [str(sc), "--no-plots"]),
        "walker-plant": start(
            "walker_plant",
            ["--bus-interface", "virtual", "--bus-channel", "ctrl-c", "--scenario", str(sc)],
        ),
        "walker-monitor": start("walker_monitor", ["--interface", "virtual", "--channel", "m"]),
    }
    for proc in procs.values():
        ready(proc)
    time.sleep(SETTLE_S)
    for proc in procs.values():
        proc.send_signal(signal.SIGINT)
    done = {name: (*proc.communicate(timeout=60), proc.returncode) for name, proc in procs.items()}

    out, err, code = done["walker-sim"]
    assert (code, out, err) == (EXIT_INTERRUPTED, "", "walker-sim: interrupted\n")

    out, err, code = done["walker-plant"]  # SIGINT is a stop: the summary line, exit 0
    assert code == EXIT_OK and err == "", err
    summary = json.loads(out)
    assert 0 < summary["time_s"] < 60 and summary["reached"] is False

    out, err, code = done["walker-monitor"]  # Ctrl-C ends the watch: the last view, exit 0
    assert code == EXIT_OK and err == "", err
    assert out.startswith("message ") and "frames 0," in out
