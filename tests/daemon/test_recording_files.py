"""The tick recorder's files (issue 11, item 10; :class:`walkerd.io.recorder.Recorder`): a
write error (a full disk) stops the recording, logged once, never the daemon; an unusable
path at start-up is one line and exit 2; ``walkerd run``'s recordings never truncate: a
restart starts a new file beside the last, a file at ``record_max_bytes`` rotates to the
next, at most ``record_files`` are kept, and each file starts with its header and replays
(``walkerd replay``)."""

from __future__ import annotations

import errno
import itertools
import json
import signal
import uuid
from pathlib import Path

import pytest
from structlog.testing import capture_logs
from testkit import CFG, PROTO, Run, scenario, walk

from walkerd.cli.walkerd import main
from walkerd.daemon import persistence
from walkerd.daemon.loop import Loop
from walkerd.daemon.replay import first_divergence
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.io.atomic import DurableFile
from walkerd.io.bus import open_port
from walkerd.io.clock import SimClock
from walkerd.io.recorder import Recorder, RecordingError
from walkerd.rig.pair import build_pair


def walk_now(*args, **kw) -> Run:
    """testkit.walk without the standing first (the ticks of the recordings are counted
    from start-up)."""
    return walk(*args, stand_s=0.0, **kw)


CAP = 64 * 1024  # the smallest record_max_bytes
IDS = [m.frame_id for m in PROTO.messages]


def header_of(path: Path) -> dict:
    with path.open() as fh:
        return json.loads(fh.readline())


def replayed(path: Path) -> tuple[int, bool]:
    n, div = first_divergence(path)
    return n, div is None


@pytest.fixture(autouse=True)
def _structlog(default_structlog: None) -> None:
    """Every test here leaves structlog as it found it (tests/conftest.py)."""


# -- write errors -----------------------------------------------------------------------------


def test_a_full_disk_stops_the_recording_not_the_daemon() -> None:
    """``/dev/full``: every write fails (at the first buffer flush, a few ticks in). One
    error line, the recording stopped, and the ticks are those of an unrecorded walk."""
    with capture_logs() as logs:
        run = walk_now(scenario(), CFG, until=11.0, record="/dev/full")
    ref = walk_now(scenario(), CFG, until=11.0)
    stopped = [e for e in logs if e["event"] == "recording_stopped"]
    assert len(stopped) == 1 and stopped[0]["log_level"] == "error"
    assert "No space left on device" in stopped[0]["error"]
    rec = run.loop.recorder
    assert rec is not None and not rec.recording and rec.error is not None
    assert run.loop.stats.tick_errors == 0 and run.loop.stats.ticks == 1100
    assert [(o.mode, o.K_r, o.K_l) for o in run.outs] == [(o.mode, o.K_r, o.K_l) for o in ref.outs]
    assert run.outs[-1].mode is Mode.GUIDING


class FailingFile:
    """A file whose writes fail with ``errno`` from the ``after``-th on."""

    def __init__(self, fh, after: int, code: int = errno.ENOSPC) -> None:
        self.fh, self.after, self.code, self.n = fh, after, code, 0

    def write(self, text: str) -> int:
        self.n += 1
        if self.n >= self.after:
            raise OSError(self.code, "No space left on device")
        return self.fh.write(text)

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


def test_a_series_that_fills_the_disk_keeps_what_it_wrote(tmp_path: Path) -> None:
    rec = Recorder.series(tmp_path / "t.rec", CAP, 3)
    rec.fh = FailingFile(rec.fh, after=5)
    with capture_logs() as logs:
        rec.header({"a": 1}, [], None)
        for i in range(20):
            rec.write(float(i), [], [], [], {"K_r": 0.0, "K_l": 0.0, "mode": "x", "reason": "y"})
        rec.flush()
        rec.close()
    assert [e["event"] for e in logs] == ["recording_stopped"]
    lines = (tmp_path / "t.rec").read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[0])["walkerd_recording"] == 1


# -- at start-up ------------------------------------------------------------------------------


def run_cli(*argv: str) -> int:
    try:
        return main(
            [
                "run",
                "--bus-interface",
                "virtual",
                "--bus-channel",
                f"rec-{uuid.uuid4().hex}",
                "--control-socket",
                "",
                *argv,
            ]
        )
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.mark.parametrize("where", ["/dev/full", "missing/dir/t.rec", "a-dir"])
def test_an_unusable_record_path_is_one_line_and_exit_2(tmp_path: Path, capsys, where) -> None:
    """Not a regular file, a folder that is not there, a folder: refused at start-up (a
    misconfiguration: systemd does not restart for exit 2), nothing created."""
    (tmp_path / "a-dir").mkdir()
    path = where if where.startswith("/") else str(tmp_path / where)
    before = sorted(tmp_path.rglob("*"))
    rc = run_cli("--record", path)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "recording" in err, err
    assert sorted(tmp_path.rglob("*")) == before
    assert not Path("/dev/full.1").exists()


# -- files: restarts and rotation -------------------------------------------------------------


def test_series_names_never_reuse_a_file(tmp_path: Path) -> None:
    base = tmp_path / "ticks.rec"
    names = []
    for _ in range(4):
        rec = Recorder.series(base, CAP, 10)
        rec.header({}, [], None)
        rec.close()
        names.append(Path(rec.path).name)
    assert names == ["ticks.rec", "ticks.1.rec", "ticks.2.rec", "ticks.3.rec"]
    base.unlink()  # the oldest removed: the next is still after the newest
    (tmp_path / "ticks.01.rec").write_text("")  # not of the series
    rec = Recorder.series(base, CAP, 2)
    assert Path(rec.path).name == "ticks.4.rec"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ticks.01.rec",
        "ticks.3.rec",
        "ticks.4.rec",
    ]
    rec.close()


def recorded_walk(
    recorder: Recorder, until: float, *, state_dir: Path | None = None
) -> tuple[list[TickOutput], Loop]:
    """The S-shape through the daemon until ``until`` (s), recorded by ``recorder``."""
    clock = SimClock()
    outs: list[TickOutput] = []
    loop, emu = build_pair(scenario(), CFG, clock, PROTO, on_tick=outs.append)
    loop.recorder = recorder
    clock.hooks.append(emu.advance_to)
    try:
        loop.run(until=until)
    finally:
        loop.port.close()
        emu.port.close()
    return outs, loop


def test_rotation_at_the_cap_keeps_the_newest_files(tmp_path: Path) -> None:
    """At 64 KiB a file is closed and the next begins with a header that names it and holds
    the whole state; the oldest beyond 3 files are removed. Each file kept replays on its
    own, bit for bit, and together they hold every tick since the oldest kept began."""
    rec = Recorder.series(tmp_path / "ticks.rec", CAP, 3)
    outs, _ = recorded_walk(rec, 10.0)
    names = [Path(p).name for p in rec.files]
    assert len(names) >= 4, names
    kept = sorted(tmp_path.iterdir(), key=lambda p: names.index(p.name))
    assert [p.name for p in kept] == names[-3:]
    for prev, p in itertools.pairwise(kept):
        h = header_of(p)
        assert h["continues"] == prev.name and h["part"] == names.index(p.name)
        assert h["state"]["mode"] == "GUIDING" and h["receiver"]
    lines = [line for p in kept for line in p.read_text().splitlines()[1:]]
    first_t = json.loads(lines[0])["t"]
    assert len(lines) == sum(1 for o in outs if o.t >= first_t - 1e-9)
    for p in kept:
        assert p.stat().st_size <= CAP
        n, exact = replayed(p)
        assert exact and n > 100, p


def test_the_state_checkpoint_round_trips_exactly() -> None:
    """The whole DaemonState of a walk with a plan held, through JSON and back, writes the
    same again (a new kind of state field the checkpoint cannot write fails here)."""
    run = walk_now(scenario(), CFG, until=5.0)
    state = run.loop.state
    assert state.guidance.plan is not None and state.estimate is not None
    data = persistence.checkpoint(state)
    back = persistence.from_checkpoint(json.loads(json.dumps(data, allow_nan=False)))
    assert persistence.checkpoint(back) == data and back.tracks == state.tracks
    assert back.estimate == state.estimate and back.guidance.route == state.guidance.route
    with pytest.raises(TypeError):
        persistence.checkpoint(object())
    for bad in ({**data, "mode": "FLYING"}, {**data, "extra": 1}, {"__map__": []}):
        with pytest.raises(ValueError):
            persistence.from_checkpoint(bad)


def test_a_restart_starts_a_new_file_and_each_replays(tmp_path: Path) -> None:
    """A daemon killed mid-walk, restarted on the same emulator with the same state dir and
    the same recording path: the first file is untouched, the second is new (with the
    resume in its header), and ``walkerd replay`` finds each identical on its own."""
    base = tmp_path / "ticks.rec"
    clock = SimClock()
    channel = f"rec-restart-{uuid.uuid4().hex}"
    loop, emu = build_pair(scenario(), CFG, clock, PROTO, channel=channel)
    clock.hooks.append(emu.advance_to)
    wall = lambda: 1.8e9 + clock.now()  # noqa: E731
    loop.recorder = Recorder.series(base, CAP * 16, 8)
    loop.state_file, loop.wall = DurableFile(tmp_path / persistence.FILE_NAME), wall
    try:
        loop.run(stop=lambda: clock.now() >= 4.0)
        loop.port.close()
        first = base.read_bytes()
        clock.sleep_until(clock.now() + 1.0)
        outs: list[TickOutput] = []
        again = Loop(
            loop.cfg,
            open_port("virtual", channel, receive_ids=IDS),
            clock,
            PROTO,
            on_tick=outs.append,
            recorder=Recorder.series(base, CAP * 16, 8),
            state_file=DurableFile(tmp_path / persistence.FILE_NAME),
            wall=wall,
        )
        again.run(until=8.0)
        again.port.close()
    finally:
        emu.port.close()
    second = tmp_path / "ticks.1.rec"
    assert base.read_bytes() == first and second.exists()
    assert "resume" in header_of(second) and any(o.mode is Mode.GUIDING for o in outs)
    assert replayed(base) == (400, True)
    assert replayed(second) == (300, True)
    for p in (base, second):  # and through the command
        assert main(["replay", str(p)]) == 0


def test_the_demo_recorder_still_replaces_its_one_file(tmp_path: Path) -> None:
    """``Recorder(path)`` (the demo's, the capture tools'): exactly ``path``, rewritten."""
    p = tmp_path / "demo.rec"
    p.write_text("old\n")
    rec = Recorder(p)
    rec.header({}, [], None)
    rec.close()
    assert header_of(p)["walkerd_recording"] == 1 and list(tmp_path.iterdir()) == [p]
    with pytest.raises(RecordingError):
        Recorder(tmp_path / "missing" / "x.rec")
