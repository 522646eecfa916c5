"""Ctrl-C during a sweep: one line ``walker-tune: interrupted`` (with the runs kept in the
journal and ``--resume``, once some have finished), exit 130, no traceback, no output written
but the journal, and every worker process gone. Ctrl-C is SIGINT to the whole foreground
process group, so the test runs walker-tune in a process group of its own and signals it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from walkerd.tuning.sweep import JOURNAL

SHORT = """name: straight
start: [0.0, 0.0, 1.5707963267948966]
goal: [0.0, 1.5, 1.5707963267948966]
force: {profile: paper, f_p: 10}
duration_s: 30
stand_s: 0
"""


def group(pgid: int) -> list[int]:
    """The live processes of process group ``pgid`` (from /proc; zombies excluded)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after the command name
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d))
    return out


def wait_for(cond: object, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.05)
    return False


def interrupt_sweep(
    tmp_path: Path, *extra: str, sig: signal.Signals = signal.SIGINT, to_group: bool = True
) -> tuple[int, str, str, list[int]]:
    """Start a 40-run sweep, wait until its two workers run, send it ``sig`` (to its process
    group, as a terminal's Ctrl-C; or to the command alone, as ``kill`` and ``timeout`` do);
    its exit code, stdout, stderr and the processes of its group still alive 10 s after it
    exited."""
    sc = tmp_path / "straight.yaml"
    sc.write_text(SHORT)
    out = tmp_path / "out"
    argv = ["--param", "v_bar=0.2:0.3:40", "--scenario", str(sc), "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "walkerd.cli.walker_tune", *argv, "--jobs", "2", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell job has
    )
    try:
        # The command, its two workers and multiprocessing's resource tracker.
        assert wait_for(lambda: len(group(proc.pid)) >= 4, 60), group(proc.pid)
        time.sleep(1.0)  # the workers importing walkerd, or in their first walks
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    wait_for(lambda: not group(proc.pid), 10)
    return proc.returncode, stdout, stderr, group(proc.pid)


def interrupted_line(tmp_path: Path, word: str = "interrupted") -> str:
    """The line a sweep stopped (``word``) in ``tmp_path / "out"`` says: how many runs its
    journal keeps, the one file written (none: nothing written)."""
    out = tmp_path / "out"
    journal = out / JOURNAL
    if not out.exists():
        return f"walker-tune: {word}\n"
    assert sorted(p.name for p in out.iterdir()) == [JOURNAL]
    kept = len(journal.read_text().splitlines()) - 1  # (the sweep's identity first)
    assert kept >= 1
    return (
        f"walker-tune: {word}: {kept} of 40 runs kept in {journal}: run the same command "
        "with --resume to go on\n"
    )


@pytest.mark.slow  # worker processes start, walk, and are stopped
def test_ctrl_c_in_a_local_sweep(tmp_path: Path) -> None:
    code, stdout, stderr, left = interrupt_sweep(tmp_path)
    assert (code, stdout, stderr) == (130, "", interrupted_line(tmp_path))
    assert left == []


@pytest.mark.slow  # a local Dask cluster starts, walks, and is stopped
def test_ctrl_c_in_a_dask_sweep(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    code, stdout, stderr, left = interrupt_sweep(tmp_path, "--executor", "dask")
    lines = stderr.splitlines()
    assert code == 130 and stdout == "", stderr
    assert lines[-1] + "\n" == interrupted_line(tmp_path), stderr
    # Before it, at most the note that a local cluster was started: no traceback.
    assert len(lines) <= 2 and all(line.startswith("walker-tune: ") for line in lines), stderr
    assert left == []


@pytest.mark.slow  # worker processes start, walk, and are stopped
def test_sigterm_stops_a_sweep_as_ctrl_c_does(tmp_path: Path) -> None:
    """SIGTERM to walker-tune alone (``kill``, ``timeout``): its workers stopped, the runs
    kept, one line, exit 143 (it had died at once, its workers left behind for good)."""
    code, stdout, stderr, left = interrupt_sweep(tmp_path, sig=signal.SIGTERM, to_group=False)
    assert (code, stdout, stderr) == (143, "", interrupted_line(tmp_path, "terminated"))
    assert left == []


@pytest.mark.slow  # worker processes start, walk, and are killed
def test_a_killed_sweep_takes_its_workers_with_it(tmp_path: Path) -> None:
    """SIGKILL to walker-tune alone: nothing of it can run, but its workers end with it
    (``PR_SET_PDEATHSIG``)."""
    code, _, _, left = interrupt_sweep(tmp_path, sig=signal.SIGKILL, to_group=False)
    assert code == -signal.SIGKILL
    assert left == []
