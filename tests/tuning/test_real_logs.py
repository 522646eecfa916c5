"""Real logs (issue 12): frames of two processes logged out of order and sorted within a
window, every python-can format, stdin, epoch timestamps, gaps summarised per message."""

from __future__ import annotations

import io
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st
from testkit import PROTO, SCENARIOS, call_json, scenario

from walkerd.cli import walker_identify, walker_replay
from walkerd.tuning.log_replay import pc_sent_ids
from walkerd.tuning.logs import (
    CAN_LOG_SUFFIXES,
    GZIP_SUFFIXES,
    LogError,
    LogWriter,
    StepBackError,
    drain_sqlite,
    find_gaps,
    format_gaps,
    gap_summary,
    read_log,
    reorder,
)

from .conftest import Walk, drop_window

EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z
ENC = PROTO.message("EncoderData")
FORCE = PROTO.message("HandleForce")


# --- the sort within a window (pure) ------------------------------------------------------


@st.composite
def jittered(draw: st.DrawFn) -> tuple[list[float], float]:
    """Times of a monotone sequence, each delayed in the file by up to ``window``."""
    window = draw(st.sampled_from([0.0, 0.001, 0.02, 0.05]))
    n = draw(st.integers(0, 60))
    steps = draw(st.lists(st.sampled_from([0.0, 0.001, 0.003, 0.01]), min_size=n, max_size=n))
    delays = draw(st.lists(st.floats(0.0, window), min_size=n, max_size=n))
    ts = [sum(steps[: i + 1]) for i in range(n)]
    order = sorted(range(n), key=lambda i: (ts[i] + delays[i], i))  # the file's order
    return [ts[i] for i in order], window


@given(jittered())
def test_reorder_is_a_stable_sort_within_the_window(case: tuple[list[float], float]) -> None:
    ts, window = case
    stats: list = []
    # (the window plus rounding: t_j + d_j <= t_i + d_i in floats)
    got = list(reorder(((t, i) for i, t in enumerate(ts)), window + 1e-12, stats))
    assert got == sorted(((t, i) for i, t in enumerate(ts)), key=lambda p: (p[0], p[1]))
    # The report: the frames older than one before them, and the largest such step.
    late = [max(ts[:i]) - t for i, t in enumerate(ts) if i and t < max(ts[:i])]
    assert stats[0].frames == len(late)
    assert stats[0].max_step_back_s == (max(late) if late else 0.0)
    assert stats[0].max_step_back_s <= window + 1e-12


@given(st.floats(0.0, 0.1), st.floats(1e-6, 0.1))
def test_a_step_back_beyond_the_window_is_refused(window: float, beyond: float) -> None:
    ts = [0.0, 0.01, 0.2, 0.2 - window - beyond, 0.3]
    with pytest.raises(StepBackError) as ei:
        list(reorder(((t, None) for t in ts), window))
    assert ei.value.index == 3 and ei.value.step == pytest.approx(window + beyond)


# --- constructed logs ----------------------------------------------------------------------


def write_log(path: Path, frames: list[tuple[float, int, bytes]], epoch: float = EPOCH) -> Path:
    with LogWriter(path, channel="vcan0", epoch=epoch) as w:
        for t, fid, data in frames:
            w.write(t, fid, data)
    return path


def sensors(n: int, drop: set[int] = frozenset()) -> list[tuple[float, int, bytes]]:
    """EncoderData and HandleForce every 10 ms for ``n`` periods; EncoderData's periods in
    ``drop`` lost."""
    out = []
    for k in range(n):
        if k not in drop:
            out.append((k * 0.01, ENC.frame_id, bytes(ENC.length)))
        out.append((k * 0.01 + 0.002, FORCE.frame_id, bytes(FORCE.length)))
    return out


def test_gaps_are_summarised_per_message(tmp_path: Path) -> None:
    # EncoderData (timeout 30 ms) lost for periods 100-109 (a 0.11 s silence from 0.99 s) and
    # 500-502 (0.04 s from 4.99 s); 700-701 is a 0.03 s silence: at the timeout, not beyond.
    drop = set(range(100, 110)) | set(range(500, 503)) | {700, 701}
    log = read_log(write_log(tmp_path / "gaps.log", sensors(1000, drop)), PROTO)
    gaps = find_gaps(log, PROTO)
    (s,) = gap_summary(gaps)
    assert s["message"] == "EncoderData" and s["count"] == 2
    assert s["longest_s"] == pytest.approx(0.11) and s["longest_from_s"] == pytest.approx(0.99)
    assert s["first_from_s"] == pytest.approx(0.99) and s["total_s"] == pytest.approx(0.15)
    lines = format_gaps(gap_summary(gaps), None)
    assert len(lines) == 1 and "2 silences" in lines[0] and "longest 0.110 s" in lines[0]
    assert len(format_gaps(gap_summary(gaps), [g.as_dict() for g in gaps])) == 3


def test_times_are_from_the_first_frame_and_the_log_carries_the_epoch(tmp_path: Path) -> None:
    p = write_log(tmp_path / "e.log", sensors(5))
    first = p.read_text().split(")")[0].lstrip("(")
    assert float(first) == pytest.approx(EPOCH, abs=1e-6)
    log = read_log(p, PROTO)
    assert log.origin == pytest.approx(EPOCH, abs=1e-6)
    assert [f.t for f in log.frames][:4] == [0.0, 0.002, 0.01, 0.012]


def shuffled(
    frames: list[tuple[float, int, bytes]], delay: float
) -> list[tuple[float, int, bytes]]:
    """The HandleForce frames delayed in the file by ``delay`` (s), their timestamps kept:
    a second process's frames, timestamped on receive, logged late."""
    return sorted(frames, key=lambda f: f[0] + (delay if f[1] == FORCE.frame_id else 0.0))


def test_out_of_order_frames_within_the_window_are_sorted(tmp_path: Path) -> None:
    frames = sensors(200)
    p = write_log(tmp_path / "late.log", shuffled(frames, 0.02))
    log = read_log(p, PROTO)
    assert [(f.t, f.frame_id) for f in log.frames] == [(round(t, 6), fid) for t, fid, _ in frames]
    ro = log.reordered
    # HandleForce k (at 10k + 2 ms) is written after the EncoderData frames up to
    # 10k + 22 ms: after k + 1's (all but the last one's) and k + 2's (the largest step
    # back, 20 - 2 = 18 ms).
    assert ro.frames == 199 and ro.max_step_back_s == pytest.approx(0.018, abs=1e-6)
    assert log.describe()["reordered"]["frames"] == 199


def test_a_step_back_beyond_the_window_names_the_option(tmp_path: Path) -> None:
    p = write_log(tmp_path / "late.log", shuffled(sensors(200), 0.08))
    with pytest.raises(LogError, match=r"late\.log.*78\.000 ms.*--reorder-window-s") as ei:
        read_log(p, PROTO)
    assert "\n" not in str(ei.value)
    assert read_log(p, PROTO, reorder_window_s=0.1).reordered.frames > 0


def test_stdin_is_a_candump_log(tmp_path: Path) -> None:
    p = write_log(tmp_path / "s.log", shuffled(sensors(50), 0.02))
    a = read_log(p, PROTO)
    b = read_log("-", PROTO, stdin=io.StringIO(p.read_text()))
    assert b.frames == a.frames and b.reordered == a.reordered and b.path == "-"
    with pytest.raises(LogError, match="stdin"):
        read_log("-", PROTO)  # no stream given: not the process's stdin behind a library's back


@pytest.mark.parametrize(
    "suffix", [s for s in CAN_LOG_SUFFIXES + GZIP_SUFFIXES if ".mf4" not in s and s != ".blf.gz"]
)
def test_every_format_round_trips(tmp_path: Path, suffix: str) -> None:
    """Written with python-can's writer for the suffix, read back: the same frames."""
    frames = sensors(30)
    ref = read_log(write_log(tmp_path / "ref.log", frames), PROTO)
    with can.Logger(tmp_path / f"x{suffix}") as w:
        for t, fid, data in frames:
            w.on_message_received(
                can.Message(
                    timestamp=EPOCH + t,
                    arbitration_id=fid,
                    is_extended_id=False,
                    data=data,
                    channel="vcan0",
                )
            )
    got = read_log(tmp_path / f"x{suffix}", PROTO)
    assert got.frames == ref.frames


def test_unknown_suffix_lists_the_supported_ones(tmp_path: Path) -> None:
    p = tmp_path / "walk.pcap"
    p.write_bytes(b"\x00" * 10)
    with pytest.raises(LogError, match=r"walk\.pcap.*\*\.trc.*\*\.log\.gz.* - ") as ei:
        read_log(p, PROTO)
    assert "\n" not in str(ei.value)


def test_mf4_needs_asammdf(tmp_path: Path) -> None:
    pytest.importorskip("can")  # (python-can is a dependency; asammdf is not)
    try:
        import asammdf  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("asammdf is installed: .mf4 is read")
    p = tmp_path / "walk.mf4"
    p.write_bytes(b"\x00" * 64)
    with pytest.raises(LogError, match=r"walk\.mf4.*asammdf"):
        read_log(p, PROTO)


def test_log2asc_sees_one_measurement(tmp_path: Path) -> None:
    """can-utils' log2asc takes a log whose times start at 0 as "not started" (a header
    per frame); the logs written here carry epoch times and give one header."""
    exe = shutil.which("log2asc")
    if exe is None:
        pytest.skip("log2asc not installed (apt-get install can-utils)")
    n = 20

    def headers(epoch: float) -> tuple[int, int]:
        p = write_log(tmp_path / f"e{epoch:.0f}.log", sensors(n // 2), epoch=epoch)
        out = subprocess.run(
            [exe, "-I", str(p), "vcan0"], capture_output=True, text=True, check=True
        ).stdout
        lines = out.splitlines()
        return sum(ln.startswith("date ") for ln in lines), sum(" Rx " in ln for ln in lines)

    assert headers(EPOCH) == (1, n)
    assert headers(0.0)[0] > 1  # the problem this fixes (the check can fail)


# --- emulator-made logs (the walk: slow) ----------------------------------------------------


def two_process(src: Path, dst: Path) -> int:
    """A copy of a candump log as a logger taking two processes' frames on receive would
    write it: the PC's frames (walkerd) reach it later than the plant's by a delay varying
    smoothly between 2 and 20 ms, their timestamps kept. Returns the largest step back
    (us)."""
    pc = pc_sent_ids(PROTO)
    rows = []
    for i, line in enumerate(src.read_text().splitlines(keepends=True)):
        t = float(line.split(")")[0].lstrip("("))
        fid = int(line.split()[2].split("#")[0], 16)
        d = 0.011 + 0.009 * math.sin(2 * math.pi * t / 0.37) if fid in pc else 0.0
        rows.append((t + d, i, t, line))
    rows.sort()
    dst.write_text("".join(r[3] for r in rows))
    ts = [r[2] for r in rows]
    return round(1e6 * max(max(ts[:i]) - t for i, t in enumerate(ts) if i))


def test_a_two_process_log_is_sorted_and_replays_as_the_original(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    late = tmp_path / "two.log"
    worst_us = two_process(walk.log, late)
    assert 15_000 < worst_us <= 20_000
    # Without the window (the tolerance of before): refused, the option named.
    code, _, err = call_json(
        walker_replay.main, capsys, late, "--scenario", walk.scenario_file,
        "--reorder-window-s", "0.001",
    )  # fmt: skip
    assert code == 2 and "--reorder-window-s" in err
    code, r, _ = call_json(walker_replay.main, capsys, late, "--scenario", walk.scenario_file)
    code0, r0, _ = call_json(walker_replay.main, capsys, walk.log, "--scenario", walk.scenario_file)
    assert code == code0 == 0 and r["identical"]
    ro = r["log"]["reordered"]
    assert ro["frames"] > 1000 and round(1e6 * ro["max_step_back_s"]) == worst_us
    for k in ("ticks", "agree", "gain_error_max_abs", "gain_error_rms"):
        assert r[k] == r0[k]
    # The sorted log is the original frame for frame, up to the order at equal times (the
    # plant's first: the delayed PC frames come after in the file).
    pc = pc_sent_ids(PROTO)
    a, b = read_log(walk.log), read_log(late)
    key = [(f.t, f.frame_id in pc, i) for i, f in enumerate(a.frames)]
    assert b.frames == [a.frames[i] for *_, i in sorted(key)]
    # walker-identify takes it too, with the same estimates.
    ci, ri, _ = call_json(walker_identify.main, capsys, late)
    ci0, ri0, _ = call_json(walker_identify.main, capsys, walk.log)
    assert ci == ci0 == 0
    for k in ("m", "I", "force_offset_N"):
        assert ri[k]["value"] == pytest.approx(ri0[k]["value"], rel=1e-9)
    assert ri["log"]["reordered"]["frames"] == ro["frames"]


def head(src: Path, t_end: float) -> list[can.Message]:
    msgs = list(can.LogReader(src))
    return [m for m in msgs if m.timestamp - msgs[0].timestamp < t_end]


@pytest.fixture(scope="module")
def short(walk: Walk, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    """The walk's first 14 s as candump (python-can's writer), and its messages."""
    d = tmp_path_factory.mktemp("short")
    msgs = head(walk.log, 14.0)
    with can.Logger(d / "short.log") as w:
        for m in msgs:
            w.on_message_received(m)
    return d / "short.log", msgs


def replay_json(capsys: pytest.CaptureFixture[str], log: Path, walk: Walk) -> tuple[int, dict, str]:
    return call_json(walker_replay.main, capsys, log, "--scenario", walk.scenario_file)


_REF: dict[Path, tuple[int, dict]] = {}


def replay_ref(capsys: pytest.CaptureFixture[str], log: Path, walk: Walk) -> tuple[int, dict]:
    """:func:`replay_json` of the reference log, once."""
    if log not in _REF:
        code, r, _ = replay_json(capsys, log, walk)
        _REF[log] = code, r
    code, r = _REF[log]
    return code, {**r, "log": dict(r["log"])}


@pytest.mark.parametrize(
    "suffix", [s for s in CAN_LOG_SUFFIXES + GZIP_SUFFIXES if ".mf4" not in s and s != ".blf.gz"]
)
def test_every_format_replays_the_same(
    walk: Walk, short: tuple[Path, list], suffix: str, tmp_path: Path, capsys
) -> None:
    ref_path, msgs = short
    p = tmp_path / f"short{suffix}"
    with can.Logger(p) as w:
        for m in msgs:
            w.on_message_received(m)
        drain_sqlite(w, len(msgs))  # (.db: python-can's writer drops what it has queued)
    code, r, _ = replay_json(capsys, p, walk)
    code0, r0 = replay_ref(capsys, ref_path, walk)
    assert code == code0 and r0["ticks"] > 1000
    r["log"].pop("path"), r0["log"].pop("path")
    if suffix.startswith(".asc"):  # (ASC's times are from its start: no epoch)
        r["log"].pop("origin_s"), r0["log"].pop("origin_s")
    assert r == r0


def test_stdin_replays_as_the_file(walk: Walk, short: tuple[Path, list]) -> None:
    ref_path, _ = short

    def run(*argv: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "walkerd.cli.walker_replay", *argv, "--json"],
            input=stdin,
            capture_output=True,
            timeout=300,
            check=False,
        )

    piped = run("-", "--scenario", str(walk.scenario_file), stdin=ref_path.read_bytes())
    direct = run(str(ref_path), "--scenario", str(walk.scenario_file))
    assert piped.returncode == direct.returncode, piped.stderr
    a, b = (json.loads(x.stdout) for x in (piped, direct))
    assert a["log"].pop("path") == "-"
    b["log"].pop("path")
    assert a == b and a["ticks"] > 1000


def test_gaps_print_per_message_and_each_with_verbose(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    once, gapped = tmp_path / "gap1.log", tmp_path / "gap2.log"
    drop_window(walk.log, once, 10.0, 11.5)
    drop_window(once, gapped, 20.0, 20.5)  # every cyclic message silent twice
    argv = [str(gapped), "--scenario", str(walk.scenario_file), "--quiet"]
    code, r, _ = call_json(walker_replay.main, capsys, *argv)
    names = {g["message"] for g in r["gap_details"]}
    assert code == 1 and len(names) >= 5 and len(r["gap_details"]) == 2 * len(names)
    assert [g["count"] for g in r["gaps"]] == [2] * len(names)
    walker_replay.main(argv)
    out = capsys.readouterr().out
    assert sum("GAPS: " in ln for ln in out.splitlines()) == len(names)  # one per message
    assert "GAP: " not in out and "--verbose" in out
    walker_replay.main([*argv, "--verbose"])
    each = [ln for ln in capsys.readouterr().out.splitlines() if "GAP: " in ln]
    assert len(each) == 2 * len(names)
    for ln in each:  # times from the first frame: each gap began just before 10 s or 20 s
        t = float(ln.split("from t = ")[1].split(" s")[0])
        assert 9.8 <= t < 10.0 or 19.8 <= t < 20.0, ln


@pytest.mark.slow
def test_walkerd_demo_writes_a_can_log_that_replays(
    tmp_path: Path, cfg, capsys: pytest.CaptureFixture[str]
) -> None:
    """``walkerd demo --can-log``: the bus of the run, with epoch times from the start
    (``log_epoch``), replaying tick for tick."""
    from walkerd.io.logsetup import silence
    from walkerd.rig.demo import run_demo

    silence()
    sc = scenario(stand_s=2.0, duration_s=6.0)
    log = tmp_path / "demo.log"
    res = run_demo(sc, cfg, can_log=log, log_epoch=EPOCH)
    first = float(log.read_text().split(")")[0].lstrip("("))
    assert EPOCH <= first < EPOCH + 0.05  # the run's start (standing) at the epoch
    code, r, _ = call_json(
        walker_replay.main, capsys, log, "--scenario", SCENARIOS / "s-shape.yaml"
    )
    # Every tick the daemon ran (and its shutdown command), agreeing.
    assert r["ticks"] == res.loop.stats.ticks + 1 and r["first_divergence"] is None, r
    assert code == 0 and r["identical"]
