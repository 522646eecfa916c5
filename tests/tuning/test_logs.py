"""Reading the emulator-made logs back, and bad logs."""

from __future__ import annotations

import io
import os
import stat
from pathlib import Path

import pytest
from testkit import PROTO

from walkerd.io.atomic import write_text, write_with, written_together
from walkerd.tuning.logs import LogError, find_gaps, read_log
from walkerd.tuning.progress import Progress

from .conftest import Walk, drop_window


def test_three_formats_hold_the_same_frames(walk: Walk) -> None:
    logs = [read_log(p) for p in (walk.log, walk.asc, walk.blf)]
    ref = [(f.t, f.frame_id, f.data) for f in logs[0].frames]
    for lg in logs[1:]:
        assert [(f.t, f.frame_id, f.data) for f in lg.frames] == ref
    cmd = PROTO.message("BrakeCommand").frame_id
    # One BrakeCommand per daemon tick, plus the one sent at shutdown.
    assert sum(f.frame_id == cmd for f in logs[0].frames) == walk.run.loop.stats.ticks + 1
    enc = PROTO.message("EncoderData").frame_id
    assert (
        sum(f.frame_id == enc for f in logs[0].frames) == walk.run.emu.frames_sent()["EncoderData"]
    )
    assert find_gaps(logs[0], PROTO) == []


def test_recording_is_read_as_one(walk: Walk) -> None:
    lg = read_log(walk.rec)
    assert lg.kind == "recording" and len(lg.ticks) == walk.run.loop.stats.ticks


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("garbage.blf", b"\x00\x01not a blf" * 20, "unreadable .blf"),
        ("garbage.log", b"this is not\na candump log\n", "unreadable .log"),
        ("empty.asc", b"", "no frame of the walker protocol"),
        (
            "foreign.log",
            b"(0.000000) vcan0 555#0102 R\n(0.010000) vcan0 556#01 R\n",
            r"no frame of the walker protocol.*2 frames of unknown ids",
        ),
        ("walk.txt", b"(0.000000) vcan0 110#0102 R\n", "unknown log format"),
    ],
)
def test_bad_logs_are_one_clear_error(
    tmp_path: Path, name: str, content: bytes, match: str
) -> None:
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(LogError, match=match) as ei:
        read_log(p)
    assert "\n" not in str(ei.value) and str(p) in str(ei.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "nope.log")


def test_gaps_are_found(walk: Walk, tmp_path: Path) -> None:
    gapped = tmp_path / "gap.log"
    assert drop_window(walk.log, gapped, 10.0, 11.5) > 300
    gaps = find_gaps(read_log(gapped), PROTO)
    names = {g.message for g in gaps}
    assert {"EncoderData", "HandleForce", "BrakeStatus", "BrakeCommand"} <= names
    for g in gaps:
        assert 9.9 <= g.t0 < 10.0 and 11.5 <= g.t1 < 11.65


def test_progress_bar_draws_only_when_enabled() -> None:
    s = io.StringIO()
    with Progress(4, "runs", stream=s) as bar:  # StringIO is not a terminal
        bar.advance(4)
    assert s.getvalue() == ""
    s = io.StringIO()
    with Progress(4, "runs", stream=s, enabled=True, min_interval=0) as bar:
        bar.advance(2)
        assert bar.line().startswith("[" + "#" * 15 + "." * 15 + "] 2/4 runs")
        bar.advance(2)
    assert "4/4 runs" in s.getvalue() and s.getvalue().endswith("\n")


def test_output_is_complete_or_absent(tmp_path: Path) -> None:
    def half(tmp: str) -> None:
        Path(tmp).write_text("partial")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        write_with(tmp_path / "x.csv", half)
    assert list(tmp_path.iterdir()) == []
    write_text(tmp_path / "x.csv", "a,b\n")
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_outputs_are_made_as_open_makes_files(tmp_path: Path, umask: int) -> None:
    """Mode 0666 less the umask, whichever way an output is written (mkstemp's 0600 had
    left walker-tune's tables unreadable to everyone else)."""
    old = os.umask(umask)
    try:
        write_text(tmp_path / "a.csv", "a\n")
        with written_together() as stage:
            stage(tmp_path / "b.csv", "b\n")
        (tmp_path / "c.csv").write_text("c\n")  # (what open makes)
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == dict.fromkeys(("a.csv", "b.csv", "c.csv"), 0o666 & ~umask)


def _frames(path: Path) -> list[tuple[float, int, bytes]]:
    return [(f.t, f.frame_id, f.data) for f in read_log(path).frames]


@pytest.mark.parametrize("kind", ["log", "asc"])
def test_a_last_line_cut_short_is_said_and_not_read(walk: Walk, tmp_path: Path, kind: str) -> None:
    """A logger stopped mid-line leaves a last line without its newline: the log is read to
    the line before, and the cut one is named (it was refused whole as a .log, and dropped
    without a word as an .asc)."""
    src = walk.log if kind == "log" else walk.asc
    lines = src.read_bytes().splitlines(keepends=True)[:400]
    whole, cut = tmp_path / f"whole.{kind}", tmp_path / f"cut.{kind}"
    whole.write_bytes(b"".join(lines[:-1]))
    cut.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    lg = read_log(cut)
    assert lg.cut_line == len(lines) and read_log(whole).cut_line is None
    assert _frames(cut) == _frames(whole)
    assert lg.describe()["cut_last_line"] == len(lines)


def test_a_bad_line_is_named_and_a_bom_is_dropped(walk: Walk, tmp_path: Path) -> None:
    lines = walk.log.read_bytes().splitlines(keepends=True)[:300]
    ref = tmp_path / "ref.log"
    ref.write_bytes(b"".join(lines))
    bom = tmp_path / "bom.log"
    bom.write_bytes(b"\xef\xbb\xbf" + b"".join(lines))
    assert _frames(bom) == _frames(ref)
    for name, bad in (("garbage", b"this is no frame at all\n"), ("binary", b"(1.0) \xff\xfe\n")):
        p = tmp_path / f"{name}.log"
        p.write_bytes(b"".join(lines[:150]) + bad + b"".join(lines[150:]))
        with pytest.raises(LogError, match=r"unreadable \.log log: line 151: ") as ei:
            read_log(p)
        assert "\n" not in str(ei.value)


@pytest.mark.parametrize("change", ["twice", "back"])
def test_a_tick_written_twice_or_out_of_order_is_refused(
    walk: Walk, tmp_path: Path, change: str
) -> None:
    """The daemon's ticks are at increasing times: a recording with one tick twice (it had
    replayed as identical) or a tick moved back is refused, naming the line."""
    lines = walk.rec.read_text().splitlines(keepends=True)
    i = len(lines) // 2
    if change == "twice":
        lines.insert(i + 1, lines[i])
    else:
        lines[i], lines[i + 1] = lines[i + 1], lines[i]
    bad = tmp_path / "bad.jsonl"
    bad.write_text("".join(lines))
    with pytest.raises(LogError, match=rf"line {i + 2}: a tick at t = .* not after the one before"):
        read_log(bad)
