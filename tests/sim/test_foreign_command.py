"""The ``foreign_command`` fault (a second controller on the bus) and the brake node that does
not do what it is told, through the daemon and the emulator on the virtual bus (issue 11,
items 3 and 4), on the simulated clock; and the ``faults`` list of ``walkerd demo``'s
summary."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
from testkit import CFG, PROTO, Run, assert_always_safe, call_json, scenario, walk

from firmware_protocol import BrakeMode, FallbackReason, FrameStatus, Receiver
from walkerd.config import ConfigError, WalkerConfig
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.io.control_socket import ControlServer, request
from walkerd.rig.demo import fault_summary, run_demo
from walkerd.rig.faults import FOREIGN_COUNTER_OFFSET, FaultSpec, ForeignSender
from walkerd.sim.report import format_summary
from walkerd.sim.scenario import load_scenario

R = FallbackReason
TICK = CFG.daemon.tick_period_s
CLEAR = CFG.daemon.fault_clear_s
TOL = CFG.daemon.brake_mismatch_s
BRAKE_STATUS_PERIOD = PROTO.message("BrakeStatus").period_s
CMD_ID = PROTO.message("BrakeCommand").frame_id
GOAL = (6.0, 6.0)


def foreign(**kw: object) -> FaultSpec:
    return FaultSpec(kind="foreign_command", **kw)


def at_reached(run: Run) -> float:
    """The true distance (m) from the goal when the daemon declared REACHED."""
    reached = run.first(lambda o: o.mode is Mode.REACHED)
    assert reached is not None
    tr = run.emu.trace()
    i = int(np.searchsorted(tr["t"], reached.t))
    return math.hypot(tr["x"][i] - GOAL[0], tr["y"][i] - GOAL[1])


# -- the fault spec and the foreign node alone ---------------------------------------------------


@pytest.mark.parametrize(
    ("fault", "problem"),
    [
        ("{kind: foreign_command}", "needs 'message'"),
        ("{kind: foreign_command, message: EncoderData}", "needs 'message'"),
        ("{kind: foreign_command, message: BrakeCommand, mode: FLY}", "not one of"),
        ("{kind: foreign_command, message: BrakeCommand, command: STOP}", "does not apply"),
        ("{kind: foreign_command, message: NodeCommand, K_r: 1.0}", "does not apply"),
        ("{kind: foreign_command, message: NodeCommand, target_node: MOON}", "not one of"),
        ("{kind: foreign_command, message: BrakeCommand, lag_s: 0.001, rate_hz: 10}", "not both"),
        ("{kind: foreign_command, message: BrakeCommand, K_l: 11}", "<= 10"),
        ("{kind: drop, mode: RELEASE}", "'mode' does not apply to a drop fault"),
        ("{kind: flood, rate_hz: 10, lag_s: 0.1}", "'lag_s' does not apply"),
    ],
)
def test_a_bad_foreign_command_is_a_config_error(tmp_path: Path, fault: str, problem: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(f"start: [0, 0, 0]\ngoal: [1, 1, 0]\nfaults:\n  - {fault}\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(f)
    assert problem in str(exc.value) and str(exc.value).count("\n") == 0


def test_a_foreign_command_loads_from_a_scenario(tmp_path: Path) -> None:
    f = tmp_path / "attack.yaml"
    f.write_text(
        "start: [0, 0, 0]\ngoal: [1, 1, 0]\nfaults:\n"
        "  - {kind: foreign_command, message: BrakeCommand, mode: HOLD, K_r: 0.5,"
        " start_s: 2.0, duration_s: 1.0, lag_s: 0.002}\n"
        "  - {kind: foreign_command, message: NodeCommand, command: RESET_NODE,"
        " target_node: BRAKE, rate_hz: 2}\n"
    )
    a, b = load_scenario(f).faults
    assert (a.mode, a.K_r, a.K_l, a.lag_s) == ("HOLD", 0.5, None, 0.002)
    assert a.foreign_signals(12.0) == {"mode": "HOLD", "K_r": 0.5, "K_l": 0.0, "torque_limit": 12.0}
    assert b.foreign_signals(12.0) == {"command": "RESET_NODE", "target_node": "BRAKE"}


def test_the_foreign_node_answers_each_command_lag_s_later_with_its_own_counter() -> None:
    """Heard at tick k: sent at k + lag (5 ms by default), only in the window; E2E-valid,
    its counter starting 7 past the controller's and advancing by one."""
    f = foreign(message="BrakeCommand", start_s=0.1, duration_s=0.05)
    node = ForeignSender([f], 12.0)
    rx = Receiver(PROTO, node="BRAKE")
    sent = []
    for k in range(300):
        if k % 10 == 1:
            node.heard(k, (k // 10) % 15)
        sent += [(k, *fr) for fr in node.release(k)]
    assert [k for k, *_ in sent] == [106, 116, 126, 136, 146]  # heard 101..141, + 5
    frames = [rx.decode(fid, data) for _, fid, data in sent]
    assert all(fr.status is FrameStatus.OK for fr in frames[1:]) and frames[0].fresh
    assert frames[0].counter == (10 + FOREIGN_COUNTER_OFFSET) % 15
    assert all(fr.signals["mode"] == BrakeMode.RELEASE.raw for fr in frames)
    assert all(fr.signals["K_r"] == fr.signals["K_l"] == 0.0 for fr in frames)
    assert node.sent == {"BrakeCommand": 5, "NodeCommand": 0}


def test_the_foreign_node_at_a_rate() -> None:
    f = foreign(message="NodeCommand", start_s=0.0, duration_s=1.0, rate_hz=20.0)
    node = ForeignSender([f], 12.0)
    rx = Receiver(PROTO, node="PC")
    got = [(k, rx.decode(*fr)) for k in range(2000) for fr in node.release(k)]
    assert [k for k, _ in got] == list(range(0, 1000, 50))
    assert all(fr.status is FrameStatus.OK for _, fr in got[1:])
    assert got[0][1].signals == {"target_node": 1, "command": 240}  # PC, CLEAR_FAULTS


# -- a second controller: BrakeCommand RELEASE 5 ms after each of walkerd's -------------------


@pytest.fixture(scope="module")
def release_attack() -> Run:
    f = foreign(message="BrakeCommand", mode="RELEASE", start_s=10.0, duration_s=3.0)
    return walk(scenario(faults=(f,)), CFG, until=80.0, stop_at_rest=True)


@pytest.mark.slow  # the S-shape to its goal
def test_a_foreign_release_is_obeyed_by_the_brake_and_detected_at_once(
    release_attack: Run, cfg: WalkerConfig
) -> None:
    """300 foreign RELEASE frames in 3 s, each 5 ms after walkerd's command: the brake node
    applies K = 0 300 times (the attack, as the issue saw it). walkerd raises
    FOREIGN_CONTROLLER at its first tick after the first one (within a tick), logs the id
    once, commands Kc from then until fault_clear_s after the last, then guides again to the
    goal."""
    run = release_attack
    assert run.emu.foreign.sent["BrakeCommand"] == 300
    zero = [t for t, kr, kl, src in run.emu.gain_log if (kr, kl) == (0.0, 0.0)]
    assert len(zero) == 300 and 10.0 < zero[0] < 10.01 and zero[-1] < 13.0
    first = run.first(lambda o: R.FOREIGN_CONTROLLER in o.faults)
    assert first is not None and 0.0 < first.t - (zero[0] - 0.001) <= TICK  # sent 1 ms before
    assert first.mode is Mode.FAULT and first.reason == R.FOREIGN_CONTROLLER
    events = [f for o in run.outs for n, f in o.events if n == "foreign_frame"]
    assert len(events) == 1 and events[0]["id"] == CMD_ID and events[0]["message"] == "BrakeCommand"
    last = max(o.t for o in run.outs if R.FOREIGN_CONTROLLER in o.faults)
    assert last >= zero[-1] - 0.001
    during = run.between(first.t, last + TICK + CLEAR - 1e-9)
    assert during and all(
        o.mode is Mode.FAULT and (o.K_r, o.K_l) == cfg.controller.Kc for o in during
    )
    back = run.first(lambda o: o.mode is not Mode.FAULT, after=first.t)
    assert back is not None and back.t == pytest.approx(last + TICK + CLEAR)
    assert run.first(lambda o: o.mode is Mode.GUIDING, after=back.t) is not None
    assert at_reached(run) <= 0.10
    assert_always_safe(run, cfg)


@pytest.mark.slow  # the S-shape to its goal
def test_a_clean_walk_hears_no_foreign_frame(s_shape_clean: Run) -> None:
    """walkerd never hears its own frames: no FOREIGN_CONTROLLER nor BRAKE_MISMATCH in a
    clean walk, and its receiver counts no frame of a PC-only message."""
    run = s_shape_clean
    assert not any(o.faults for o in run.outs if o.mode is not Mode.STARTING)
    counts = run.loop.rx.stats()
    for name in ("BrakeCommand", "NodeCommand", "ControllerStatus", "Heartbeat_PC"):
        assert sum(counts[name].counts.values()) == 0, name


@pytest.fixture(scope="module")
def s_shape_clean() -> Run:
    return walk(scenario(), CFG, until=60.0, stop_at_rest=True)


# -- the brake node reports (and applies) another mode than commanded --------------------------


def stuck_in_release(t0: float, t1: float):
    """An action: from ``t0`` to ``t1`` (s) the emulated brake node takes every command as
    RELEASE: it applies K = 0 and reports mode RELEASE (its firmware disobeys; no frame of
    anyone else on the bus)."""

    def patch(run: Run) -> None:
        emu = run.emu
        command = emu._command

        def disobey(k: int, t: float, fid: int, data: bytes):
            f = command(k, t, fid, data)
            if t0 <= t < t1 and f.fresh:
                emu._cmd_mode = BrakeMode.RELEASE
            return f

        emu._command = disobey  # type: ignore[method-assign]

    return patch


@pytest.mark.slow  # 20 s of the S-shape
def test_a_brake_node_in_another_mode_for_5_s_is_a_mismatch_within_the_tolerance(
    cfg: WalkerConfig,
) -> None:
    """BrakeStatus says RELEASE for 5 s while walkerd commands GUIDE, then DAMP: BRAKE_MISMATCH
    within ``brake_mismatch_s`` of the first such status walkerd reads (its period and a tick
    after it is sent), FAULT all along (the status says so), one ``brake_mismatch`` event."""
    run = walk(scenario(), cfg, until=20.0, actions={0.0: stuck_in_release(10.0, 15.0)})
    applied = [t for t, kr, kl, _ in run.emu.gain_log if (kr, kl) == (0.0, 0.0)]
    assert applied and 10.0 <= applied[0] < 10.0 + 2 * TICK
    mm = run.first(lambda o: R.BRAKE_MISMATCH in o.faults)
    assert mm is not None and mm.mode is Mode.FAULT and mm.reason == R.BRAKE_MISMATCH
    assert TOL - 1e-9 <= mm.t - applied[0] <= TOL + BRAKE_STATUS_PERIOD + TICK
    assert not any(R.FOREIGN_CONTROLLER in o.faults for o in run.outs)
    assert all(o.mode is Mode.FAULT for o in run.between(mm.t, 15.0))
    events = [f for o in run.outs for n, f in o.events if n == "brake_mismatch"]
    assert events[0]["why"] == "mode" and events[0]["reported"] == "RELEASE"
    assert events[0]["commanded"] == "GUIDE"
    last = max(o.t for o in run.outs if R.BRAKE_MISMATCH in o.faults)
    assert 15.0 <= last <= 15.0 + BRAKE_STATUS_PERIOD + 2 * TICK
    assert run.first(lambda o: o.mode is Mode.GUIDING, after=last) is not None


@pytest.mark.slow  # 16 s of the S-shape
def test_a_foreign_command_the_brake_status_shows_is_also_a_mismatch(cfg: WalkerConfig) -> None:
    """A foreign HOLD sent as soon as walkerd's command is heard (``lag_s: 0``): the brake
    node applies it when it reports, so BrakeStatus shows HOLD: FOREIGN_CONTROLLER at once,
    BRAKE_MISMATCH after the tolerance."""
    f = foreign(message="BrakeCommand", mode="HOLD", lag_s=0.0, start_s=10.0, duration_s=5.0)
    run = walk(scenario(faults=(f,)), cfg, until=16.0)
    fc = run.first(lambda o: R.FOREIGN_CONTROLLER in o.faults)
    mm = run.first(lambda o: R.BRAKE_MISMATCH in o.faults)
    assert fc is not None and fc.t <= 10.0 + 2 * TICK
    assert mm is not None and TOL - 1e-9 <= mm.t - fc.t <= TOL + BRAKE_STATUS_PERIOD + TICK
    assert mm.faults[:2] == (R.FOREIGN_CONTROLLER, R.BRAKE_MISMATCH)  # ranked


# -- CLEAR_FAULTS from a foreign sender, and the operator's reset -----------------------------

E2E_FAULT = FaultSpec(
    kind="corrupt_crc", node="force", message="HandleForce", start_s=6.0, duration_s=0.05
)


def fault_episode(run: Run) -> tuple[TickOutput, TickOutput]:
    """The first FAULT tick and the first tick after it that is not FAULT."""
    fault = run.first(lambda o: o.mode is Mode.FAULT)
    assert fault is not None
    back = run.first(lambda o: o.mode is not Mode.FAULT, after=fault.t)
    assert back is not None
    return fault, back


@pytest.mark.slow  # 9 s of the S-shape
def test_a_foreign_clear_faults_does_not_end_the_latch(cfg: WalkerConfig) -> None:
    """A latched E2E fault (6.0 s); a foreign CLEAR_FAULTS to the PC at 6.5 s: no reset (it
    was one before issue 11), FOREIGN_CONTROLLER at once, and the latch holds
    ``fault_clear_s`` past it."""
    clear = foreign(message="NodeCommand", start_s=6.5, duration_s=0.5, rate_hz=1.0)
    run = walk(scenario(faults=(E2E_FAULT, clear)), cfg, until=9.0)
    assert run.emu.foreign.sent == {"BrakeCommand": 0, "NodeCommand": 1}
    fault, back = fault_episode(run)
    assert 6.0 <= fault.t <= 6.02 and fault.reason == R.E2E_ERROR
    fc = run.first(lambda o: R.FOREIGN_CONTROLLER in o.faults)
    assert fc is not None and 6.5 <= fc.t <= 6.5 + TICK and fc.mode is Mode.FAULT
    (ev,) = [f for n, f in fc.events if n == "foreign_frame"]
    assert ev["ignored"] == "reset" and ev["message"] == "NodeCommand"
    assert back.t == pytest.approx(fc.t + TICK + CLEAR)
    assert back.t - fault.t >= CLEAR  # the 1 s latch was not cut short


@pytest.mark.slow  # 9 s of the S-shape
def test_the_operator_reset_over_the_control_socket_still_works(
    tmp_path: Path, cfg: WalkerConfig
) -> None:
    """The same latched fault, and ``walkerd reset`` over the control socket at 6.5 s: the
    latch ends at that tick (inputs healthy)."""
    path = str(tmp_path / "ctl.sock")
    replies: list[dict] = []

    def attach(run: Run) -> None:
        run.loop.control = ControlServer(path)

    def reset(run: Run) -> None:
        th = threading.Thread(target=lambda: replies.append(request(path, "reset")))
        th.start()
        while th.is_alive():
            run.loop.control.poll(run.loop._handle)
            th.join(timeout=0.01)

    run = walk(scenario(faults=(E2E_FAULT,)), cfg, until=9.0, actions={0.0: attach, 6.5: reset})
    run.loop.control.close()
    assert replies == [{"ok": True}]
    fault, back = fault_episode(run)
    assert 6.0 <= fault.t <= 6.02
    assert 6.5 <= back.t <= 6.5 + TICK and back.mode is not Mode.FAULT
    assert ("fault_cleared", {"reason": "E2E_ERROR", "by": "reset"}) in back.events


# -- the demo summary's faults ------------------------------------------------------------------


def expected_faults(outs: list[TickOutput]) -> list[dict]:
    """The faults list, computed here from the tick outputs: first time, count of ticks."""
    t0 = 0.0  # the scenario's start (the walker stood before it: the ticks from -stand_s)
    rows: dict[str, dict] = {}
    for o in outs:
        for r in sorted(set(o.faults), key=o.faults.index):
            row = rows.setdefault(str(r), {"reason": str(r), "first_s": o.t - t0, "count": 0})
            row["count"] += 1
    return sorted(rows.values(), key=lambda row: row["first_s"])


@pytest.mark.slow  # the S-shape to its goal through walkerd demo
@pytest.mark.usefixtures("restore_structlog")
def test_the_demo_summary_lists_the_faults(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``walkerd demo --json`` on a scenario with an E2E fault (3 s, 50 ms) and a foreign
    BrakeCommand (8 s, 0.5 s): ``faults`` lists them in order of first occurrence, with the
    first time and the count of ticks each was active, as the tick outputs say; the printed
    summary (without ``--json``) shows them too."""
    from walkerd.cli.walkerd import main

    f = tmp_path / "attack.yaml"
    sc = (Path(__file__).resolve().parents[2] / "scenarios/s-shape.yaml").read_text()
    f.write_text(
        sc + "\nfaults:\n"
        "  - {kind: corrupt_crc, node: force, message: HandleForce, start_s: 3.0,"
        " duration_s: 0.05}\n"
        "  - {kind: foreign_command, message: BrakeCommand, start_s: 8.0, duration_s: 0.5}\n"
    )
    code, summary, _ = call_json(
        main, capsys, "demo", "--scenario", f, "--no-plots", "--out", tmp_path / "out"
    )
    assert code == 0 and summary["reached"]
    faults = summary["faults"]
    # 50 ms of corrupt force frames: E2E_ERROR, and FORCE_TIMEOUT (its timeout is 30 ms).
    assert [row["reason"] for row in faults] == ["E2E_ERROR", "FORCE_TIMEOUT", "FOREIGN_CONTROLLER"]
    # 5 corrupt frames, and the next good one is SKIPPED 5 (> max_lost_frames): 6 ticks.
    assert 3.0 <= faults[0]["first_s"] <= 3.02 and faults[0]["count"] == 6
    assert faults[0]["first_s"] < faults[1]["first_s"] < 3.06
    assert 8.0 <= faults[2]["first_s"] <= 8.02 and faults[2]["count"] == 50
    res = run_demo(load_scenario(f), CFG)
    assert res.summary["faults"] == expected_faults(res.outputs)
    assert json.loads(json.dumps(res.summary["faults"])) == faults
    printed = format_summary(summary)
    assert "faults" in printed and "FOREIGN_CONTROLLER" in printed


def test_fault_summary_of_given_outputs() -> None:
    """Order of first occurrence (within a tick, the tick's ranking), counts per tick."""

    def out(t: float, *faults: FallbackReason) -> TickOutput:
        kc = CFG.controller.Kc
        return TickOutput(
            t, Mode.FAULT, R.NONE, *kc, BrakeMode.DAMP, math.nan, 0, False, 0.0, faults, ()
        )

    outs = [
        out(10.0),
        out(10.01, R.BRAKE_MISMATCH, R.E2E_ERROR),
        out(10.02, R.E2E_ERROR),
        out(10.03),
        out(10.04, R.FOREIGN_CONTROLLER, R.E2E_ERROR),
    ]
    assert fault_summary(outs, 10.0) == [
        {"reason": "BRAKE_MISMATCH", "first_s": pytest.approx(0.01), "count": 1},
        {"reason": "E2E_ERROR", "first_s": pytest.approx(0.01), "count": 3},
        {"reason": "FOREIGN_CONTROLLER", "first_s": pytest.approx(0.04), "count": 1},
    ]
    assert fault_summary(outs[:1], 10.0) == []
