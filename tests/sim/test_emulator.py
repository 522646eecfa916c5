"""The plant emulator over python-can's in-process virtual bus: the brake law from received
commands, the brake node's own timeout, frame periods, encoder counts, the user's stop,
determinism, and the walker-plant command line.

References are independent of the emulator: the offline :class:`Plant`, the DBC (through
firmware_protocol), numpy's generator for the noise, :func:`goal_reached`.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from testkit import PROTO, ROOT, port_pair

from firmware_protocol import E2ESender, FrameStatus, Receiver
from walkerd.cli.walker_plant import CATCH_UP_S, main
from walkerd.config import BrakeConfig, WalkerConfig, build
from walkerd.control.guidance import goal_reached
from walkerd.daemon.env import walker_params
from walkerd.io.bus import CanPort, RxFrame, open_bus
from walkerd.rig.emulator import PHASE_MS, PlantEmulator, hold_gain
from walkerd.sim.plant import Plant, PlantState
from walkerd.sim.scenario import Scenario

H = 1e-3
CMD = PROTO.message("BrakeCommand")
NODE_MESSAGES = (
    "EncoderData",
    "HandleForce",
    "BrakeStatus",
    "ImuData",
    "Heartbeat_ENCODER",
    "Heartbeat_FORCE",
    "Heartbeat_BRAKE",
    "Heartbeat_IMU",
)
"""The nodes' messages with the default sensors: the gyro fitted, no localiser."""
HALF_PI = math.pi / 2


def make_scenario(**kw: object) -> Scenario:
    data = {"start": [0.0, 0.0, HALF_PI], "goal": [0.0, 20.0, HALF_PI], **kw}
    return build(Scenario, data, "<test>")


def run(
    emu: PlantEmulator,
    port: CanPort,
    k_end: int,
    k_start: int = 0,
    before: Callable[[int], None] | None = None,
) -> list[tuple[int, RxFrame]]:
    """Advance tick by tick (1 ms) to ``k_end`` inclusive; ``before(k)`` may send frames
    (they are taken at tick ``k``); returns every frame received, with its tick."""
    out = []
    for k in range(k_start, k_end + 1):
        if before is not None:
            before(k)
        emu.advance_to(emu.start_time + k * H)
        out.extend((k, fr) for fr in port.drain())
    return out


class Commander:
    """The test's PC: BrakeCommand frames every 10 ms while ``active(k)``."""

    def __init__(
        self, port: CanPort, signals: Callable[[int], dict], active: Callable[[int], bool]
    ) -> None:
        self.port, self.signals, self.active = port, signals, active
        self.tx = E2ESender(PROTO)
        self.sent: list[int] = []

    def __call__(self, k: int) -> None:
        if k % 10 == 0 and self.active(k):
            self.port.send(*self.tx.encode("BrakeCommand", self.signals(k)))
            self.sent.append(k)


def on_wire(signals: dict) -> dict:
    """The values the brake node can receive for ``signals`` (DBC quantisation)."""
    fid, data = E2ESender(PROTO).encode("BrakeCommand", signals)
    return dict(Receiver(PROTO, node="BRAKE").decode(fid, data).signals)


def guide(K_r: float, K_l: float, lim: float = 6.0) -> dict:
    return {"mode": "GUIDE", "K_r": K_r, "K_l": K_l, "torque_limit": lim}


def decoded(frames: list[tuple[int, RxFrame]], name: str) -> list[tuple[int, object]]:
    rx = Receiver(PROTO, node="PC")
    fid = PROTO.message(name).frame_id
    return [
        (k, rx.decode(fr.frame_id, fr.data, timestamp=k * H))
        for k, fr in frames
        if fr.frame_id == fid
    ]


# -- the brake law ---------------------------------------------------------------------------


def test_applied_gains_and_motion_match_the_offline_plant(ports, cfg: WalkerConfig) -> None:
    """Gains K1 from t = 0, K2 from t = 1 s (sent every 10 ms): applied exactly as received,
    and the motion is the offline Plant's with the same gains and the scenario's force."""
    emu_port, pc = ports
    sc = make_scenario(force={"profile": "paper", "f_p": 10.0})
    emu = PlantEmulator(emu_port, sc, cfg)
    c1, c2 = guide(0.5123, 0.3071, 6.0), guide(0.2, 0.61, 3.5)
    w1, w2 = on_wire(c1), on_wire(c2)
    cmd = Commander(pc, lambda k: c1 if k < 1000 else c2, lambda k: True)
    run(emu, pc, 1000, before=cmd)
    assert emu.applied == (w2["K_r"], w2["K_l"]) and not emu.brake_fallback
    assert [(t, kr, kl, s) for t, kr, kl, s in emu.gain_log[1:]] == [
        (0.0, w1["K_r"], w1["K_l"], "command"),
        (1.0, w2["K_r"], w2["K_l"], "command"),
    ]
    row = emu.trace()
    i1 = int(np.flatnonzero(np.isclose(row["t"], 1.0))[0])
    run(emu, pc, 2000, k_start=1001, before=cmd)

    params = walker_params(cfg.robot)
    F = sc.force_profile()
    ref = PlantState(*sc.start, 0.0, 0.0)
    Plant(params, min(cfg.brake.torque_max_Nm, w1["torque_limit"])).advance(
        ref, w1["K_r"], w1["K_l"], F, 0.0, 1000
    )
    for col, val in zip(
        ("x", "y", "theta", "v", "w"), (ref.x, ref.y, ref.theta, ref.v, ref.w), strict=True
    ):
        assert row[col][i1] == pytest.approx(val, abs=1e-12)
    Plant(params, min(cfg.brake.torque_max_Nm, w2["torque_limit"])).advance(
        ref, w2["K_r"], w2["K_l"], F, 1.0, 1000
    )
    s = emu.state
    for a, b in (
        (s.x, ref.x),
        (s.y, ref.y),
        (s.theta, ref.theta),
        (s.v, ref.v),
        (s.w, ref.w),
        (s.wheel_r, ref.wheel_r),
        (s.wheel_l, ref.wheel_l),
    ):
        assert a == pytest.approx(b, abs=1e-12)
    assert s.y > 0.05 and abs(s.theta - HALF_PI) > 1e-3  # it moved, and turned


def test_command_timeout_applies_Kc_and_reports_it(ports, cfg: WalkerConfig) -> None:
    emu_port, pc = ports
    emu = PlantEmulator(emu_port, make_scenario(), cfg, start_time=100.0)
    assert emu.brake_fallback and emu.applied == cfg.controller.Kc  # boots in its fallback
    c = guide(1.0, 0.9)
    w = on_wire(c)
    cmd = Commander(pc, lambda k: c, lambda k: k <= 500 or k >= 1000)
    frames = run(emu, pc, 1500, before=cmd)
    timeout = CMD.timeout
    log = [(round((t - 100.0) / H), kr, kl, s) for t, kr, kl, s in emu.gain_log]
    assert log[0][3] == "timeout" and log[1] == (0, w["K_r"], w["K_l"], "command")
    k_fb, kr, kl, src = log[2]
    assert src == "timeout" and (kr, kl) == cfg.controller.Kc
    assert timeout < (k_fb - 500) * H <= timeout + H + 1e-9
    assert log[3] == (1000, w["K_r"], w["K_l"], "command") and len(log) == 4
    assert not emu.brake_fallback

    status = decoded(frames, "BrakeStatus")
    assert all(f.status is FrameStatus.OK for _, f in status)
    fb_reason = PROTO.enum("BrakeStatus", "fallback_reason")
    mode = PROTO.enum("BrakeStatus", "mode")
    for k, f in status:
        in_fallback = k_fb <= k < 1000
        assert f.signals["fallback_active"] == int(in_fallback), k
        assert f.signals["fallback_reason"] == (
            fb_reason.COMMAND_TIMEOUT if in_fallback else fb_reason.NONE
        )
        assert f.signals["mode"] == (mode.DAMP if in_fallback else mode.GUIDE)
    assert emu.fallback_time == pytest.approx((1000 - k_fb) * H)


def test_invalid_commands_are_not_applied(ports, cfg: WalkerConfig) -> None:
    """Corrupt-CRC, truncated and repeated-counter commands change nothing; their timeout
    says COMMAND_E2E_ERROR; the next valid command applies again."""
    emu_port, pc = ports
    emu = PlantEmulator(emu_port, make_scenario(), cfg)
    tx = E2ESender(PROTO)
    good, bad = guide(0.7, 0.7), guide(2.0, 0.1)
    last_valid: list[bytes] = []

    def send(k: int) -> None:
        if k % 10:
            return
        fid, data = tx.encode("BrakeCommand", good if k <= 200 or k >= 600 else bad)
        if k <= 200:
            last_valid[:] = [data]
        elif k < 300:
            data = bytes([data[0] ^ 0x5A]) + data[1:]  # corrupt CRC
        elif k < 400:
            data = data[:7]  # wrong length
        elif k < 600:
            data = last_valid[0]  # an old frame again
        pc.send(fid, data)

    frames = run(emu, pc, 800, before=send)
    w = on_wire(good)
    assert [(round(t / H), s) for t, _, _, s in emu.gain_log] == [
        (0, "timeout"),
        (0, "command"),
        (251, "timeout"),
        (600, "command"),
    ]
    assert emu.applied == (w["K_r"], w["K_l"])
    reasons = {
        f.signals["fallback_reason"] for k, f in decoded(frames, "BrakeStatus") if 251 <= k < 600
    }
    assert reasons == {PROTO.enum("BrakeStatus", "fallback_reason").COMMAND_E2E_ERROR}


def test_release_and_torque_limit(ports) -> None:
    """RELEASE: no torque (a free push, v = F t / m); the torque limit is
    min(brake.torque_max_Nm, torque_limit) and BrakeStatus reports the torque applied."""
    emu_port, pc = ports
    F = 10.0
    sc = make_scenario(force={"profile": "steps", "times": [0.0], "levels": [F]})
    cfg = WalkerConfig(brake=BrakeConfig(torque_max_Nm=0.08))
    emu = PlantEmulator(emu_port, sc, cfg)
    release = {"mode": "RELEASE", "K_r": 3.0, "K_l": 3.0, "torque_limit": 5.0}
    cmd = Commander(
        pc,
        lambda k: release if k < 1000 else guide(10.0, 10.0, 5.0 if k < 2000 else 0.05),
        lambda k: True,
    )
    frames = run(emu, pc, 1000, before=cmd)
    assert emu.state.v == pytest.approx(F * 1.0 / cfg.robot.m, rel=1e-12)
    assert {f.signals["torque_r"] for k, f in decoded(frames, "BrakeStatus")} == {0.0}
    # GUIDE with a large gain: saturated at the config's 0.08 N m (below the command's 5).
    v0 = emu.state.v
    frames = run(emu, pc, 2000, k_start=1001, before=cmd)
    a = (F - 2 * 0.08 / cfg.robot.r) / cfg.robot.m
    assert emu.state.v == pytest.approx(v0 + a * 1.0, rel=1e-9)
    torques = {
        (f.signals["torque_r"], f.signals["torque_l"]) for _, f in decoded(frames, "BrakeStatus")
    }
    assert torques == {(0.08, 0.08)}
    # The command's limit when it is the smaller one.
    frames = run(emu, pc, 2100, k_start=2001, before=cmd)
    assert decoded(frames, "BrakeStatus")[-1][1].signals["torque_r"] == pytest.approx(0.05)
    assert emu.torque_limit == pytest.approx(0.05)


def test_hold_holds_the_walker(ports, cfg: WalkerConfig) -> None:
    emu_port, pc = ports
    F = 10.0
    sc = make_scenario(force={"profile": "steps", "times": [0.0], "levels": [F]})
    emu = PlantEmulator(emu_port, sc, cfg)
    hold = {"mode": "HOLD", "K_r": 0.0, "K_l": 0.0, "torque_limit": 40.0}
    frames = run(emu, pc, 2000, before=Commander(pc, lambda k: hold, lambda k: True))
    g = hold_gain(emu.plant)
    assert emu.applied == (g, g) and emu.torque_limit == cfg.brake.torque_max_Nm
    # Held: creeping at the viscous equilibrium F r^2 / (2 K_hold), well below 1 mm/s.
    r = cfg.robot.r
    assert emu.state.v == pytest.approx(F * r**2 / (2 * g), rel=1e-6)
    assert emu.state.v < 1e-3 and emu.state.y < 1e-3
    mode = PROTO.enum("BrakeStatus", "mode")
    assert {f.signals["mode"] for _, f in decoded(frames, "BrakeStatus")} == {mode.HOLD}


# -- the nodes' frames -----------------------------------------------------------------------


def test_frame_periods_phases_and_counts(ports, cfg: WalkerConfig) -> None:
    emu_port, pc = ports
    emu = PlantEmulator(emu_port, make_scenario(force={"profile": "paper", "f_p": 15.0}), cfg)
    cmd = Commander(pc, lambda k: guide(0.3, 0.1), lambda k: True)
    angles: dict[int, tuple[float, float]] = {}
    frames = []
    for k in range(0, 1000):
        cmd(k)
        emu.advance_to(k * H)
        angles[k] = (emu.state.wheel_r, emu.state.wheel_l)
        frames.extend((k, fr) for fr in pc.drain())
    per = Counter(fr.frame_id for _, fr in frames)
    for name in NODE_MESSAGES:
        m = PROTO.message(name)
        assert per[m.frame_id] == round(1.0 / m.cycle_time), name
        ticks = [k for k, fr in frames if fr.frame_id == m.frame_id]
        assert set(np.diff(ticks)) == {round(m.cycle_time / H)}
        assert ticks[0] == PHASE_MS[name]
        assert all(f.status is FrameStatus.OK for _, f in decoded(frames, name))
    assert set(per) == {PROTO.message(n).frame_id for n in NODE_MESSAGES}

    cpr = PROTO.message("EncoderData").signal("counts_r").attributes["CountsPerRev"]
    enc = decoded(frames, "EncoderData")
    for k, f in enc:
        for side, angle in zip(("counts_r", "counts_l"), angles[k], strict=True):
            exact = angle / (2 * math.pi) * cpr
            assert 0.0 <= exact - f.signals[side] < 1.0
    assert enc[-1][1].signals["counts_r"] > 100  # the wheels did turn
    hb = decoded(frames, "Heartbeat_BRAKE")
    assert hb[0][1].signals == {
        "node_id": PROTO.nodes["BRAKE"],
        "state": PROTO.enum("Heartbeat_BRAKE", "state").OPERATIONAL,
    }


def test_encoder_counts_wrap_as_int24(ports, cfg: WalkerConfig) -> None:
    emu_port, pc = ports
    emu = PlantEmulator(emu_port, make_scenario(), cfg)
    cpr = PROTO.message("EncoderData").signal("counts_r").attributes["CountsPerRev"]
    emu.state.wheel_r = (2**23 + 10.5) * 2 * math.pi / cpr  # just past the int24 maximum
    emu.state.wheel_l = -(2**23 + 3.5) * 2 * math.pi / cpr
    [(_, f)] = decoded(run(emu, pc, 0), "EncoderData")
    assert f.signals["counts_r"] == 10 - 2**23 and f.signals["counts_l"] == 2**23 - 4


def test_force_sensor_noise_and_bias_are_seeded(ports, cfg: WalkerConfig) -> None:
    emu_port, pc = ports
    sc = make_scenario(
        force={"profile": "paper", "f_p": 10.0},
        sensors={"force_noise_N": 0.5, "force_bias_N": 1.5, "seed": 42},
    )
    emu = PlantEmulator(emu_port, sc, cfg)
    forces = decoded(run(emu, pc, 999), "HandleForce")
    draws = np.random.default_rng(42).normal(0.0, 0.5, len(forces))
    F = sc.force_profile()
    for (k, f), n in zip(forces, draws, strict=True):
        assert f.signals["valid"] == 1 and f.signals["saturated"] == 0
        assert f.signals["force"] == pytest.approx(F(k * H) + 1.5 + n, abs=0.005 + 1e-9)


def test_a_walk_that_starts_past_the_goal_line_goes_on(ports, cfg: WalkerConfig) -> None:
    """The goal 1 m behind the start, facing the same way: the walker starts past its line,
    so the user pushes on (walking away from the goal on Kc) and does not stop at once (a
    walk started behind the line stops where it crosses it: the next test)."""
    emu_port, pc = ports
    behind = {"goal": None, "waypoints": [[0.0, -1.0, HALF_PI]]}
    push = {"profile": "steps", "times": [0.0], "levels": [12.0]}
    emu = PlantEmulator(emu_port, make_scenario(force=push, **behind), cfg)
    run(emu, pc, 2000)
    assert emu.reached_at is None and emu.state.y > 0.2  # 2 s of walking away
    assert np.all(emu.trace()["F"] == 12.0)


@pytest.mark.parametrize("route", ["goal", "waypoints"])
def test_user_stops_pushing_at_the_goal(ports, cfg: WalkerConfig, route: str) -> None:
    emu_port, pc = ports
    goal = [0.0, 0.3, HALF_PI]
    where = (
        {"goal": goal}
        if route == "goal"
        else {"goal": None, "waypoints": [[0.0, 0.1, HALF_PI], goal]}
    )
    sc = make_scenario(force={"profile": "steps", "times": [0.0], "levels": [12.0]}, **where)
    emu = PlantEmulator(emu_port, sc, cfg)
    frames = run(emu, pc, 4000)
    # Reference: the offline plant on Kc (no commands) until the stop criterion holds.
    ref = PlantState(*sc.start, 0.0, 0.0)
    plant = Plant(walker_params(cfg.robot), cfg.brake.torque_max_Nm)
    k = 0
    while not goal_reached(ref.x, ref.y, tuple(goal), cfg.path.goal_tolerance_m):
        plant.advance(ref, *cfg.controller.Kc, lambda _t: 12.0, k * H, 1)
        k += 1
    assert 100 < k < 4000 and emu.reached_at == pytest.approx(k * H, abs=1e-12)
    tr = emu.trace()
    assert np.all(tr["F"][tr["t"] < k * H] == 12.0) and np.all(tr["F"][tr["t"] >= k * H] == 0.0)
    force = decoded(frames, "HandleForce")
    assert {f.signals["force"] for kk, f in force if kk < k} == {12.0}
    assert {f.signals["force"] for kk, f in force if kk >= k} == {0.0}
    assert emu.state.v < tr["v"][tr["t"] <= k * H][-1] / 2  # slowing down on Kc


def test_two_runs_are_identical(cfg: WalkerConfig) -> None:
    sc = make_scenario(
        force={"profile": "push-pull-push", "f_p": 10.0, "pull_at": 0.5, "pull_s": 0.3},
        sensors={"force_noise_N": 0.2, "seed": 3},
        faults=[
            {"kind": "drop", "node": "all", "start_s": 0.2, "duration_s": 0.5, "probability": 0.3},
            {"kind": "corrupt_crc", "node": "force", "probability": 0.1},
        ],
    )
    results = []
    for _ in range(2):
        with port_pair("emu") as (a, b):
            emu = PlantEmulator(a, sc, cfg, start_time=5.0)
            cmd = Commander(
                b, lambda k: guide(0.2 + 1e-3 * (k % 300), 0.25), lambda k: k % 700 < 400
            )
            frames = [(k, fr.frame_id, fr.data) for k, fr in run(emu, b, 1500, before=cmd)]
            results.append((emu.trace(), frames, emu.gain_log, replace(emu.state)))
    (t1, f1, g1, s1), (t2, f2, g2, s2) = results
    assert set(t1) == set(t2) and all(np.array_equal(t1[c], t2[c]) for c in t1)
    assert f1 == f2 and g1 == g2 and s1 == s2
    assert len(g1) > 3


# -- walker-plant ----------------------------------------------------------------------------


def test_cli_short_run_on_the_virtual_bus(capsys: pytest.CaptureFixture) -> None:
    channel = f"cli-{uuid.uuid4().hex}"
    pc = CanPort(open_bus("virtual", channel))
    try:
        rc = main(
            [
                "--bus-interface",
                "virtual",
                "--bus-channel",
                channel,
                "--scenario",
                str(ROOT / "scenarios/s-shape.yaml"),
                "--duration",
                "0.5",
                "--no-realtime",
            ]
        )
        frames = pc.drain()
    finally:
        pc.close()
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["time_s"] == pytest.approx(0.5) and out["reached"] is False
    assert out["brake_fallback_s"] == pytest.approx(0.5) and out["commands_received"] == 0
    counts = Counter(fr.frame_id for fr in frames)
    assert counts[PROTO.message("EncoderData").frame_id] == 51  # ticks 0, 10, ..., 500
    assert out["frames_sent"]["EncoderData"] == 51
    assert out["final_pose"][1] > 0.0


def test_cli_realtime_run_stops_on_sigterm(capsys: pytest.CaptureFixture) -> None:
    timer = threading.Timer(0.4, os.kill, (os.getpid(), signal.SIGTERM))
    before = signal.getsignal(signal.SIGTERM)
    timer.start()
    try:
        rc = main(
            [
                "--bus-interface",
                "virtual",
                "--bus-channel",
                f"cli-{uuid.uuid4().hex}",
                "--scenario",
                str(ROOT / "scenarios/s-shape.yaml"),
                "--duration",
                "20",
            ]
        )
    finally:
        timer.cancel()
    assert rc == 0 and signal.getsignal(signal.SIGTERM) == before
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert 0.2 < out["time_s"] < 5.0


def test_cli_realtime_on_a_cpu_too_slow_stops_at_once_and_reports_its_lag(
    capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An emulator 4x slower than real time (each step's work made to take 4x the emulated
    time it covers, as in a loaded emulated guest): the backlog cannot grow without bound,
    a SIGTERM after 1 s stops the run within one catch-up chunk (not after the backlog), and
    the summary says how far the emulation fell behind the clock."""
    real = PlantEmulator.advance_to

    def slow(self: PlantEmulator, t: float) -> None:
        span = max(t - self.time, 0.0)
        real(self, t)
        time.sleep(4.0 * span)

    monkeypatch.setattr(PlantEmulator, "advance_to", slow)
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM))
    timer.start()
    t0 = time.monotonic()
    try:
        rc = main(
            [
                "--bus-interface",
                "virtual",
                "--bus-channel",
                f"cli-{uuid.uuid4().hex}",
                "--scenario",
                str(ROOT / "scenarios/s-shape.yaml"),
                "--duration",
                "60",
            ]
        )
    finally:
        timer.cancel()
    waited = time.monotonic() - t0
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # About a quarter of the real time emulated; behind the clock by about the rest.
    assert 0.05 < out["time_s"] < 0.6 and out["lag_max_s"] > 0.3
    assert waited < 1.0 + 4.0 * CATCH_UP_S + 2.0  # the stop after one chunk (a hang's bound)


def test_cli_realtime_duration(capsys: pytest.CaptureFixture) -> None:
    rc = main(
        [
            "--bus-interface",
            "virtual",
            "--bus-channel",
            f"cli-{uuid.uuid4().hex}",
            "--scenario",
            str(ROOT / "scenarios/s-shape.yaml"),
            "--duration",
            "0.3",
        ]
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and out["time_s"] == pytest.approx(0.3, abs=1.5e-3)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--bus-interface", "udp_multicast"], "not allowed"),
        (["--bus-interface", "nosuchinterface"], "cannot open CAN bus"),
        (["--scenario", "nope.yaml"], "nope.yaml: cannot read file"),
        (["--scenario", "BAD"], ": duration_s: "),
        (["--scenario", "BADFAULT"], ": faults[0].kind: must be one of"),
        (["--config", "BADCFG"], ": controller.rho_d: "),
        (["--duration", "-1"], "--duration"),
    ],
)
def test_cli_bad_input_is_one_line_and_status_2(
    tmp_path: Path, capsys: pytest.CaptureFixture, args: list[str], needle: str
) -> None:
    files = {
        "BAD": "start: [0, 0, 0]\ngoal: [1, 1, 0]\nduration_s: 0\n",
        "BADFAULT": "start: [0, 0, 0]\ngoal: [1, 1, 0]\nfaults: [{kind: gremlins}]\n",
        "BADCFG": "controller: {rho_d: 1.5}\n",
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    base = {
        "--bus-interface": "virtual",
        "--bus-channel": f"cli-{uuid.uuid4().hex}",
        "--scenario": str(ROOT / "scenarios/s-shape.yaml"),
        "--duration": "0.01",
    }
    for flag, value in zip(args[::2], args[1::2], strict=True):
        base[flag] = str(tmp_path / value) if value in files else value
    argv = [x for kv in base.items() for x in kv] + ["--no-realtime"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and needle in err and err.startswith("walker-plant: ")


def test_cli_missing_argument_is_argparses_usage_error(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--bus-interface", "virtual"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("usage: walker-plant ") and "--bus-channel" in err.splitlines()[-1]
