"""The pose across restarts (issue 11, item 8; :mod:`walkerd.daemon.persistence`): the
snapshot written every few ticks, atomically; a restart mid-walk resumes from it (marked
uncertain) and reaches the real goal; a snapshot that is too old, corrupt or of another
config stands the walker by (STANDBY, POSE_UNKNOWN) until a new goal. All on the simulated
clock, over the virtual bus against the emulator; the wall clock is injected."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs
from testkit import CFG, PROTO, STAND_S, assert_safe_tick, scenario

from firmware_protocol import FallbackReason
from walkerd.cli.walkerd import main
from walkerd.config import WalkerConfig
from walkerd.control.estimator import Estimate
from walkerd.daemon import persistence, tick
from walkerd.daemon.env import Env
from walkerd.daemon.loop import Loop
from walkerd.daemon.tick import Command, CommandKind, DaemonState, Mode, TickOutput, Working
from walkerd.io import atomic
from walkerd.io.atomic import DurableFile
from walkerd.io.bus import open_port
from walkerd.io.clock import SimClock
from walkerd.io.recorder import Recorder
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.pair import build_pair
from walkerd.sim.simulator import REST_SPEED

R = FallbackReason
EPOCH = 1.8e9  # the injected wall clock: the simulated time plus this, s
PAPER_GOAL_ERROR_M = 0.0495  # the uninterrupted S-shape through the daemon (walkerd demo)
IDS = [m.frame_id for m in PROTO.messages]


def wall_of(clock: SimClock, offset: float = 0.0) -> Callable[[], float]:
    return lambda: EPOCH + offset + clock.now()


@pytest.fixture(autouse=True)
def _structlog(default_structlog: None) -> None:
    """Every test here leaves structlog as it found it (tests/conftest.py)."""


# -- the rig: a daemon that stops mid-walk and a new one against the same emulator -----------


@dataclass
class Rig:
    """One emulator, the daemons that ran against it in turn, and the state directory."""

    state_dir: Path
    clock: SimClock
    emu: PlantEmulator
    channel: str
    cfg: WalkerConfig
    loops: list[Loop] = field(default_factory=list)
    outs: list[list[TickOutput]] = field(default_factory=list)

    def daemon(self, wall_offset: float = 0.0, record: Recorder | None = None) -> Loop:
        """A new daemon on the emulator's channel with the state directory (not run yet)."""
        outs: list[TickOutput] = []
        loop = Loop(
            self.cfg,
            open_port("virtual", self.channel, receive_ids=IDS),
            self.clock,
            PROTO,
            on_tick=outs.append,
            state_file=DurableFile(self.state_dir / persistence.FILE_NAME),
            wall=wall_of(self.clock, wall_offset),
            recorder=record,
        )
        self.loops.append(loop)
        self.outs.append(outs)
        return loop

    def run(self, loop: Loop, until: float, *, crash: bool = False, to_rest: bool = False) -> None:
        """Run ``loop`` until ``until`` (s); ``crash``: as SIGKILL would stop it (no last
        snapshot, the port closed); ``to_rest``: or until the walker rests at the goal."""
        outs = self.outs[self.loops.index(loop)]

        def stop() -> bool:
            if crash and self.clock.now() >= until - 1e-9:
                loop.state_file = None  # killed: nothing more is written
                return True
            return (
                to_rest
                and self.emu.reached_at is not None
                and abs(self.emu.state.v) < REST_SPEED
                and bool(outs)
                and outs[-1].mode is Mode.REACHED
            )

        try:
            loop.run(stop=stop, until=None if crash else until, origin=0.0)
        finally:
            loop.port.close()

    def down(self, seconds: float) -> None:
        """Nobody commands the brakes for ``seconds``: the brake node falls back, the user
        goes on pushing."""
        self.clock.sleep_until(self.clock.now() + seconds)

    def close(self) -> None:
        self.emu.port.close()


def make_rig(tmp_path: Path, cfg: WalkerConfig = CFG, first_record: Recorder | None = None) -> Rig:
    """The S-shape's emulator and a first daemon on it (with the scenario's route), the
    state directory ``tmp_path``."""
    sc = scenario()
    clock = SimClock(-STAND_S)  # the walker stands first (the daemon learns the gyro's bias)
    channel = f"persistence-{uuid.uuid4().hex}"
    outs: list[TickOutput] = []
    loop, emu = build_pair(
        sc, cfg, clock, PROTO, channel=channel, on_tick=outs.append, stand_s=STAND_S
    )
    loop.state_file = DurableFile(tmp_path / persistence.FILE_NAME)
    loop.wall = wall_of(clock)
    loop.recorder = first_record
    clock.hooks.append(emu.advance_to)
    rig = Rig(tmp_path, clock, emu, channel, loop.cfg)
    rig.loops.append(loop)
    rig.outs.append(outs)
    return rig


def true_pose_at(emu: PlantEmulator, t: float) -> tuple[float, float, float]:
    tr = emu.trace()
    i = min(int(np.searchsorted(tr["t"], t)), len(tr["t"]) - 1)
    return float(tr["x"][i]), float(tr["y"][i]), float(tr["theta"][i])


def events(outs: list[TickOutput], name: str) -> list[dict]:
    return [f for o in outs for n, f in o.events if n == name]


# -- a restart mid-walk -----------------------------------------------------------------------


@pytest.mark.slow
def test_restart_mid_walk_resumes_and_reaches_the_real_goal(tmp_path: Path) -> None:
    """Killed at 15 s (the last snapshot up to 0.5 s old), down 2 s while the user pushes on
    the brake node's fallback: the new daemon resumes at the saved pose plus the motion the
    encoder counted meanwhile, uncertain, and the walker crosses the goal line as close to
    the goal as the uninterrupted run does (Section V: 0.05 m)."""
    rig = make_rig(tmp_path)
    try:
        rig.run(rig.loops[0], 15.0, crash=True)
        assert rig.outs[0][-1].mode is Mode.GUIDING
        rig.down(2.0)
        moved = true_pose_at(rig.emu, rig.clock.now())
        with capture_logs() as logs:
            second = rig.daemon()
            rig.run(second, 90.0, to_rest=True)
    finally:
        rig.close()
    outs = rig.outs[1]
    (resumed,) = [e for e in logs if e["event"] == "resumed"]
    assert resumed["goal"] == [6.0, 6.0, pytest.approx(math.pi / 2)]
    assert 2.0 <= resumed["age_s"] <= 2.5 + 1e-9
    # The first encoder frame: the downtime's motion (half a metre) is integrated.
    (first,) = events(outs, "resume_odometry")
    assert first["integrated"] and first["moved_m"] > 0.3
    assert math.dist(first["pose"][:2], moved[:2]) < 0.02
    assert abs(first["pose"][2] - moved[2]) < 0.01
    # Marked uncertain from the first tick on; guided on along the saved route to the goal.
    assert all(o.pose_uncertain for o in outs)
    assert rig.loops[1].state.guidance.route == rig.loops[0].state.guidance.route
    modes = {o.mode for o in outs}
    assert {Mode.GUIDING, Mode.REACHED} <= modes and Mode.FAULT not in modes
    for o in outs:
        assert_safe_tick(o, CFG)
    assert rig.emu.reached_at is not None
    x, y, _ = true_pose_at(rig.emu, rig.emu.reached_at)
    error = math.dist((x, y), (6.0, 6.0))
    print(f"goal error after the restart {error:.4f} m (uninterrupted {PAPER_GOAL_ERROR_M} m)")
    assert error <= PAPER_GOAL_ERROR_M + 0.01


def test_a_clean_stop_writes_the_last_snapshot(tmp_path: Path) -> None:
    """SIGTERM (``shutdown``) writes the snapshot of the very last tick."""
    rig = make_rig(tmp_path)
    try:
        rig.run(rig.loops[0], 3.0)
    finally:
        rig.close()
    loop = rig.loops[0]
    snap = persistence.decode((tmp_path / persistence.FILE_NAME).read_bytes())
    assert snap.mono_s == pytest.approx(rig.clock.now())
    assert loop.state.estimate is not None
    assert snap.counts == loop.state.estimate.counts
    assert snap.pose == tuple(loop.state.estimate.state()[:3])
    assert snap.goal == (6.0, 6.0, pytest.approx(math.pi / 2)) and snap.route is not None
    assert snap.config == loop.config_id and not snap.pose_uncertain


def test_snapshots_are_taken_every_state_period(tmp_path: Path) -> None:
    """Every ``state_period_s`` (0.5 s) once the odometry runs: 2 s of ticks, 4 writes."""
    rig = make_rig(tmp_path)
    loop = rig.loops[0]
    writes = []
    assert loop.state_file is not None
    save = loop.state_file.save
    loop.state_file.save = lambda data: (writes.append(rig.clock.now()), save(data))  # type: ignore[method-assign]
    try:
        rig.run(loop, 2.0, crash=True)
    finally:
        rig.close()
    assert np.allclose(np.diff(writes), CFG.daemon.state_period_s)
    # The first with the first encoder frame (the rig's clock starts at -STAND_S, the walker
    # standing), then every 0.5 s to t = 2 s.
    n = round((2.0 + STAND_S) / CFG.daemon.state_period_s)
    assert len(writes) == n and writes[0] <= -STAND_S + 0.02


# -- standing by ------------------------------------------------------------------------------


def saved_walk(tmp_path: Path, cfg: WalkerConfig = CFG) -> Rig:
    """3 s of the S-shape, killed: a snapshot with the goal active."""
    rig = make_rig(tmp_path, cfg)
    rig.run(rig.loops[0], 3.0, crash=True)
    return rig


def assert_stands_by(outs: list[TickOutput], cfg: WalkerConfig) -> None:
    started = [o for o in outs if o.mode is not Mode.STARTING]
    assert started, "never left STARTING"
    assert all(o.mode is Mode.STANDBY and o.reason == R.POSE_UNKNOWN for o in started)
    assert all((o.K_r, o.K_l) == cfg.controller.Kc and o.pose_uncertain for o in outs)


SHORT_AGE = dataclasses.replace(CFG, daemon=dataclasses.replace(CFG.daemon, resume_max_age_s=1.0))


def _other_config(p: Path, rig: Rig) -> None:
    p.write_text(p.read_text().replace(rig.loops[0].config_id, "0" * 16))


def _fifo(p: Path, rig: Rig) -> None:
    p.unlink()
    os.mkfifo(p)


@pytest.mark.parametrize(
    ("cfg", "spoil"),
    [
        pytest.param(SHORT_AGE, lambda p, rig: None, id="too-old"),
        pytest.param(CFG, lambda p, rig: p.write_bytes(p.read_bytes()[:40]), id="truncated"),
        pytest.param(CFG, lambda p, rig: p.write_bytes(b"\xff\xfe" * 10), id="binary"),
        pytest.param(
            CFG, lambda p, rig: p.write_text('{"walkerd_state": 1, "pose": [NaN, 0, 0]}'), id="nan"
        ),
        pytest.param(CFG, _other_config, id="other-config"),
        pytest.param(CFG, _fifo, id="fifo"),
    ],
)
def test_an_unusable_snapshot_stands_by_until_a_new_goal(
    tmp_path: Path, cfg: WalkerConfig, spoil: Callable[[Path, Rig], None]
) -> None:
    """Too old (down 2 s, ``resume_max_age_s`` 1 s), corrupt, of another config, not a
    file: STANDBY, POSE_UNKNOWN, Kc, said in the log (a warning); a new goal ends it (the
    odometry from the start pose, still uncertain)."""
    rig = saved_walk(tmp_path, cfg)
    spoil(tmp_path / persistence.FILE_NAME, rig)
    rig.down(2.0)
    try:
        with capture_logs() as logs:
            loop = rig.daemon()
            t0 = rig.clock.now()
            rig.run(loop, t0 + 1.0)
            assert_stands_by(rig.outs[1], cfg)
            loop.stopping = False  # run the same daemon on, with a goal now
            loop._commands.append(Command(CommandKind.GOAL, (3.0, 3.0, 0.0)))
            loop.port = open_port("virtual", rig.channel, receive_ids=IDS)
            rig.run(loop, t0 + 3.0)
    finally:
        rig.close()
    (refused,) = [e for e in logs if e["event"] == "resume_refused"]
    assert refused["log_level"] == "warning" and refused["reason"]
    print(refused["reason"])
    after = [o for o in rig.outs[1] if o.t > t0 + 1.0 + 0.02]
    assert after and all(o.reason != R.POSE_UNKNOWN for o in after)
    assert any(o.mode is Mode.GUIDING for o in after) and all(o.pose_uncertain for o in after)


def test_a_snapshot_within_the_age_after_a_reboot_resumes(tmp_path: Path) -> None:
    """After a reboot the monotonic clock starts again (here: the new daemon's clock is
    behind the snapshot's); the wall clock's age (5 s) decides."""
    snap = snapshot_of_walk(tmp_path)
    data = persistence.encode(replace(snap, mono_s=1000.0))
    r = persistence.resume(data, None, CFG_S, snap.config, 20.0, snap.wall_s + 5.0)
    assert r.event == "resumed" and r.fields["age_s"] == pytest.approx(5.0)
    assert r.state is not None and r.state.resume is not None
    assert r.state.resume.t == pytest.approx(15.0)


# -- the snapshot and the resume decision, pure -------------------------------------------------

CFG_S = dataclasses.replace(
    CFG, daemon=dataclasses.replace(CFG.daemon, start_pose=scenario().start, goal=None)
)


def snapshot_of_walk(tmp_path: Path) -> persistence.Snapshot:
    rig = saved_walk(tmp_path)
    rig.close()
    return persistence.decode((tmp_path / persistence.FILE_NAME).read_bytes())


def test_snapshot_round_trip_is_exact() -> None:
    est = Estimate.start((1.0 / 3.0, -2.5e-7, 3.0), (-8388608, 8388607))
    route = ((1.0, 2.0, 0.5), (6.0, 6.0, math.pi / 2))
    s = replace(
        DaemonState(),
        estimate=est,
        goal=route[-1],
        pose_uncertain=True,
        guidance=tick.GuidanceState.with_route(route),
    )
    snap = persistence.take(s, "abc", 12.25, EPOCH)
    assert snap is not None
    data = persistence.encode(snap)
    assert len(data) < 1024 and persistence.decode(data) == snap
    assert persistence.take(replace(s, estimate=None), "abc", 1.0, EPOCH) is None
    long = tuple((float(i), 0.0, 0.0) for i in range(persistence.MAX_ROUTE + 1))
    s = replace(s, goal=long[-1], guidance=tick.GuidanceState.with_route(long))
    snap = persistence.take(s, "abc", 1.0, EPOCH)
    assert snap is not None and snap.route is None and snap.goal == long[-1]
    assert len(persistence.encode(snap)) < 1024


def good_record() -> dict:
    return persistence.as_record(
        persistence.Snapshot(
            "f" * 16,
            EPOCH,
            10.0,
            (1.0, 2.0, 0.5),
            (100, 200),
            False,
            False,
            (6.0, 6.0, 1.5),
            ((3.0, 3.0, 0.5), (6.0, 6.0, 1.5)),
            1,
            False,
        )
    )


@pytest.mark.parametrize(
    "change",
    [
        {"walkerd_state": 2},
        {"pose": [1.0, 2.0]},
        {"pose": [1.0, "2", 0.0]},
        {"counts": [1 << 23, 0]},
        {"counts": [1.5, 0]},
        {"index": 2},
        {"index": True},
        {"goal": [5.0, 5.0, 0.0]},  # not the route's end
        {"route": []},
        {"pose_uncertain": 1},
        {"wall_s": 1e400},
        {"wall_s": 10**400},  # an int no float holds: OverflowError, not a crash
    ],
)
def test_a_bad_snapshot_is_refused(change: dict) -> None:
    d = {**good_record(), **change}
    with pytest.raises(ValueError):
        persistence.decode(json.dumps(d).encode())


def test_the_decode_is_bounded() -> None:
    for data in (
        b"[" * 100_000,
        b"[" * 16_000,
        b" " * (persistence.MAX_BYTES + 1),
        b'{"a": Infinity}',
    ):
        with pytest.raises(ValueError):
            persistence.decode(data)


def test_resume_decisions() -> None:
    """No file: a first start; within the age: resumed (uncertain, the resume point
    ``age`` before now); too old, the wall clock behind: refused; stale without a goal: a
    first start."""
    cfg, fp = CFG_S, "f" * 16
    rec = good_record()
    data = json.dumps(rec).encode()
    r = persistence.resume(None, None, cfg, fp, 100.0, EPOCH)
    assert r.state is None and r.event == "resume_none"
    r = persistence.resume(data, None, cfg, fp, 12.0, EPOCH + 3.0)  # mono age 2, wall age 3
    assert r.event == "resumed" and r.fields["age_s"] == 3.0
    s = r.state
    assert s is not None and s.pose_uncertain and not s.pose_unknown
    assert s.resume == tick.ResumePoint((1.0, 2.0, 0.5), (100, 200), 9.0)
    assert s.goal == (6.0, 6.0, 1.5) and s.guidance.index == 1 and s.estimate is None
    assert r.header["resume"]["t"] == 9.0
    too_old = EPOCH + cfg.daemon.resume_max_age_s + 1.0
    for mono, wall in ((12.0, too_old), (10.0 + 31.0, EPOCH), (12.0, EPOCH - 5.0)):
        r = persistence.resume(data, None, cfg, fp, mono, wall)
        assert r.event == "resume_refused" and r.state is not None, (mono, wall)
        assert r.state.pose_unknown and r.state.goal is None and r.header == {"pose_unknown": True}
    r = persistence.resume(data, None, cfg, "0" * 16, 12.0, EPOCH)
    assert r.event == "resume_refused" and "configuration" in r.fields["reason"]
    r = persistence.resume(None, "Permission denied", cfg, fp, 12.0, EPOCH)
    assert r.event == "resume_refused" and "Permission denied" in r.fields["reason"]
    no_goal = json.dumps({**rec, "goal": None, "route": None, "index": 0}).encode()
    r = persistence.resume(no_goal, None, cfg, fp, 1000.0, EPOCH + 1000.0)
    assert r.state is None and r.event == "resume_none"


def test_the_first_encoder_frame_after_a_resume() -> None:
    """Integrated as one step from the saved counts when plausible (here 0.39 m in 2 s);
    a step no pushed walker makes in that time (the node restarted): the saved pose kept,
    the new counts the reference. Either way the resume point is used once."""
    env = Env.build(CFG_S, PROTO)
    rp = tick.ResumePoint((1.0, 2.0, 0.0), (1000, 1000), 8.0)
    w = Working(replace(DaemonState(), resume=rp, pose_uncertain=True))
    per_m = env.encoders.counts_per_rev / (2 * math.pi * CFG.robot.r)
    step = round(0.39 * per_m)
    out = tick.resume_estimate(w, (1000 + step, 1000 + step), 10.0, env)
    assert out.state.resume is None and out.state.estimate is not None
    x, y, th = out.state.estimate.state()[:3]
    assert (x, y, th) == (pytest.approx(1.39, abs=1e-3), 2.0, 0.0)
    assert out.state.estimate.counts == (1000 + step, 1000 + step)
    assert out.events[0][1]["integrated"]
    far = round(2 * CFG.daemon.resume_max_speed_mps * 2.0 * per_m)  # twice the bound
    out = tick.resume_estimate(w, (1000 - far, 1000), 10.0, env)
    assert out.state.estimate is not None and out.state.estimate.state()[:3] == (1.0, 2.0, 0.0)
    assert out.state.estimate.counts == (1000 - far, 1000)
    assert not out.events[0][1]["integrated"] and out.state.pose_uncertain


# -- the file: atomic, bounded, errors logged once --------------------------------------------


def test_a_crash_between_write_and_rename_leaves_the_last_snapshot(tmp_path, monkeypatch) -> None:
    f = DurableFile(tmp_path / "pose.json")
    f.save(b'{"n": 1}\n')
    real_replace = os.replace

    def crash(*_: object) -> None:
        raise OSError(5, "Input/output error (the crash, before the rename)")

    monkeypatch.setattr(atomic.os, "replace", crash)
    with capture_logs() as logs:
        f.save(b'{"n": 2}\n')
        f.save(b'{"n": 3}\n')  # again: not logged again
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    assert f.read(100) == (b'{"n": 1}\n', None)
    assert [e["event"] for e in logs] == ["file_failed"] and f.failures == 2
    # A crash that left the temporary file half written: the snapshot is still the last one.
    f.tmp.write_bytes(b'{"n": 4')
    assert f.read(100) == (b'{"n": 1}\n', None)
    with capture_logs() as logs:
        f.save(b'{"n": 5}\n')
    assert f.read(100) == (b'{"n": 5}\n', None) and not f.tmp.exists()
    assert [e["event"] for e in logs] == ["file_recovered"]


def test_the_background_writer_writes_the_newest(tmp_path: Path) -> None:
    f = DurableFile(tmp_path / "pose.json", background=True)
    for i in range(50):
        f.save(f"{i}\n".encode())
    f.close()
    assert f.read(100) == (b"49\n", None) and 1 <= f.writes <= 50


def test_a_failing_state_dir_never_stops_the_daemon(tmp_path: Path) -> None:
    """The state directory gone mid-walk: one error line, the ticks go on guiding."""
    rig = make_rig(tmp_path / "state")
    (tmp_path / "state").mkdir()
    try:
        with capture_logs() as logs:
            rig.run(rig.loops[0], 1.0, crash=True)
            (tmp_path / "state" / "pose.json").unlink()
            (tmp_path / "state").rmdir()
            loop = rig.loops[0]
            loop.stopping = False
            loop.port = open_port("virtual", rig.channel, receive_ids=IDS)
            loop.state_file = DurableFile(tmp_path / "state" / "pose.json")
            rig.run(loop, 4.0)
    finally:
        rig.close()
    failed = [e for e in logs if e["event"] == "file_failed"]
    assert len(failed) == 1 and failed[0]["log_level"] == "error"
    assert loop.stats.tick_errors == 0 and rig.outs[0][-1].mode is Mode.GUIDING


def test_walkerd_run_refuses_an_unusable_state_dir(tmp_path: Path, capsys) -> None:
    """At start-up: one line, exit 2 (systemd does not restart for a misconfiguration)."""
    (tmp_path / "file").write_text("")
    for bad in (tmp_path / "missing", tmp_path / "file"):
        rc = main(
            [
                "run",
                "--bus-interface",
                "virtual",
                "--bus-channel",
                f"sd-{uuid.uuid4().hex}",
                "--control-socket",
                "",
                "--state-dir",
                str(bad),
            ]
        )
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "daemon.state_dir" in err, err
