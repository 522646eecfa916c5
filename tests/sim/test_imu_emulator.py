"""The emulator's gyro node (``ImuData`` every ``sensors.gyro.period_s``: the true yaw rate,
the bias, seeded Gaussian noise), its absence with ``gyro: null``, the independence of the
sensors' noise generators, and ``sensors.delay_s`` (every sensor frame carries the values of
``delay_s`` earlier) on the simulated clock.

References are independent of the emulator: the plant state read tick by tick, the DBC
(through firmware_protocol), numpy's generators for the noise.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest
from testkit import CFG, PROTO, port_pair

from firmware_protocol import Frame, FrameStatus, Receiver
from walkerd.config import build
from walkerd.rig.emulator import GYRO_STREAM, PHASE_MS, PlantEmulator, sensor_rng
from walkerd.sim.scenario import Scenario

H = 1e-3
YAW = PROTO.message("ImuData").signal("yaw_rate")
SENSOR_MESSAGES = ("EncoderData", "HandleForce", "ImuData", "PoseFix")


def make_scenario(**kw: object) -> Scenario:
    """A push with a yaw moment (the walker turns: a yaw rate to measure)."""
    data = {
        "start": [0.0, 0.0, math.pi / 2],
        "goal": [0.0, 20.0, math.pi / 2],
        "force": {"profile": "paper", "f_p": 10.0},
        "plant": {"yaw_moment_Nm": 2.0},
        **kw,
    }
    return build(Scenario, data, "<test>")


class Run:
    """A run of ``k_end + 1`` ticks: each frame the PC receives (tick, decoded) and the true
    state at each tick (the state the nodes sample)."""

    def __init__(self, sc: Scenario, k_end: int) -> None:
        rx = Receiver(PROTO, node="PC")
        self.frames: dict[str, list[tuple[int, Frame]]] = defaultdict(list)
        self.raw: list[tuple[int, int, bytes]] = []
        self.w, self.pose, self.wheels = [], [], []
        with port_pair("imu") as (a, b):
            emu = PlantEmulator(a, sc, CFG)
            for k in range(k_end + 1):
                emu.advance_to(k * H)
                s = emu.state
                self.w.append(s.w)
                self.pose.append((s.x, s.y, s.theta))
                self.wheels.append((s.wheel_r, s.wheel_l))
                for fr in b.drain():
                    self.raw.append((k, fr.frame_id, fr.data))
                    f = rx.decode(fr.frame_id, fr.data, timestamp=k * H)
                    self.frames[f.name or "?"].append((k, f))
        self.emu = emu


def test_gyro_frames_are_the_true_yaw_rate_plus_bias_within_the_noise() -> None:
    noise, bias = 0.01, 0.02
    sc = make_scenario(sensors={"gyro": {"noise_radps": noise, "bias_radps": bias}, "seed": 5})
    run = Run(sc, 5000)
    imu = run.frames["ImuData"]
    assert [k for k, _ in imu] == [PHASE_MS["ImuData"] + 10 * i for i in range(500)]
    assert all(f.status is FrameStatus.OK and f.signals["valid"] == 1 for _, f in imu)
    assert all(f.signals["saturated"] == 0 for _, f in imu)
    err = np.array([f.signals["yaw_rate"] - run.w[k] for k, f in imu])
    assert max(abs(run.w[k]) for k, _ in imu) > 0.05  # it does turn
    assert abs(err.mean() - bias) < 4 * noise / math.sqrt(len(err))
    assert err.std() == pytest.approx(noise, rel=0.15)
    # Exactly: one draw per sample from the gyro's own generator, quantised by the DBC.
    draws = sensor_rng(5, GYRO_STREAM).normal(0.0, noise, len(imu))
    for (k, f), n in zip(imu, draws, strict=True):
        assert f.signals["yaw_rate"] == pytest.approx(
            run.w[k] + bias + n, abs=YAW.scale / 2 + 1e-12
        )
    hb = run.frames["Heartbeat_IMU"]
    assert len(hb) == 50 and hb[0][1].signals == {"node_id": PROTO.nodes["IMU"], "state": 5}


def test_gyro_period_is_the_scenario_s_and_saturation_is_flagged() -> None:
    sc = make_scenario(sensors={"gyro": {"period_s": 0.004, "bias_radps": 0.5, "noise_radps": 0.0}})
    run = Run(sc, 999)
    ticks = [k for k, _ in run.frames["ImuData"]]
    assert ticks == list(range(PHASE_MS["ImuData"] % 4, 1000, 4))
    # A spin beyond the gyro's range: clipped to it, saturated set.
    sc = make_scenario(
        plant={"yaw_moment_Nm": 50.0, "I": 0.5}, sensors={"gyro": {"bias_radps": 0.5}}
    )
    run = Run(sc, 3000)
    sat = [f for k, f in run.frames["ImuData"] if run.w[k] + 0.5 >= YAW.maximum]
    assert sat and all(f.signals["saturated"] == 1 for f in sat)
    assert {f.signals["yaw_rate"] for f in sat} == {YAW.maximum}


def test_no_gyro_no_imu_frames_and_the_other_frames_unchanged() -> None:
    """``gyro: null``: neither ImuData nor Heartbeat_IMU; and the gyro's noise has its own
    generator: the other nodes' frames (a noisy force) are bit for bit those of a walker
    with a gyro."""
    sensors = {"force_noise_N": 0.3, "seed": 9}
    with_gyro = Run(make_scenario(sensors=sensors), 1000)
    without = Run(make_scenario(sensors={**sensors, "gyro": None}), 1000)
    assert "ImuData" not in without.frames and "Heartbeat_IMU" not in without.frames
    gyro_ids = {PROTO.message(n).frame_id for n in ("ImuData", "Heartbeat_IMU")}
    assert [r for r in with_gyro.raw if r[1] not in gyro_ids] == without.raw
    assert with_gyro.frames["ImuData"]


def _values(f: Frame) -> dict[str, float | int]:
    return dict(f.signals)


def test_delay_shifts_every_sensor_frame_by_exactly_the_delay() -> None:
    """``delay_s: 0.06``: each sensor frame at tick k carries what the undelayed run's frame
    of tick k - 60 carries (no noise: the values are the state's), and before 60 ticks the
    state at the start; BrakeStatus and the heartbeats are not sensor frames: unchanged."""
    sensors = {
        "gyro": {"noise_radps": 0.0, "bias_radps": 0.0},
        "pose_fix": {"period_s": 0.02, "noise_m": 0.0, "noise_rad": 0.0},
    }
    d = 60
    now = Run(make_scenario(sensors=sensors), 2000)
    late = Run(make_scenario(sensors={**sensors, "delay_s": d * H}), 2000)
    assert late.emu.state == now.emu.state  # the plant is the same
    for name in SENSOR_MESSAGES:
        ref = {k: f for k, f in now.frames[name]}
        got = late.frames[name]
        assert [k for k, _ in got] == sorted(ref), name  # sent on time, values late
        first = None
        for k, f in got:
            assert f.status is FrameStatus.OK
            if k >= d:
                # the undelayed run sampled tick k - d only if a frame of it was due then
                if k - d in ref:
                    assert _values(f) == _values(ref[k - d]), (name, k)
            else:
                first = first or _values(f)
                assert _values(f) == first, (name, k)  # the state at the start
        assert any(k >= d and k - d in ref for k, _ in got), name
    start = late.frames["EncoderData"][0][1].signals
    assert (start["counts_r"], start["counts_l"]) == (0, 0)
    fix = late.frames["PoseFix"][0][1].signals
    assert (fix["x"], fix["y"]) == (0.0, 0.0) and fix["theta"] == pytest.approx(
        math.pi / 2, abs=0.004
    )
    for name in ("BrakeStatus", "Heartbeat_ENCODER", "Heartbeat_IMU", "Heartbeat_LOCALISER"):
        assert [(k, f.data) for k, f in late.frames[name]] == [
            (k, f.data) for k, f in now.frames[name]
        ]


def test_delay_against_the_true_state() -> None:
    """The delayed gyro and encoder frames match the state of ``delay_s`` earlier exactly."""
    d = 120
    sc = make_scenario(sensors={"gyro": {"noise_radps": 0.0, "bias_radps": 0.0}, "delay_s": d * H})
    run = Run(sc, 1500)
    cpr = PROTO.message("EncoderData").signal("counts_r").attributes["CountsPerRev"]
    for k, f in run.frames["ImuData"]:
        assert f.signals["yaw_rate"] == pytest.approx(
            run.w[max(k - d, 0)], abs=YAW.scale / 2 + 1e-12
        )
    for k, f in run.frames["EncoderData"]:
        angle = run.wheels[max(k - d, 0)][0]
        assert f.signals["counts_r"] == math.floor(angle / (2 * math.pi) * cpr)
    assert run.frames["EncoderData"][-1][1].signals["counts_r"] > 100


def test_replay_of_gyro_frames_at_the_scenario_s_period() -> None:
    """A ``replay`` fault on a gyro sampled every 4 ms (not ImuData's DBC 10 ms): each frame
    in the window is followed by the bytes of the frame 0.1 s earlier."""
    gyro = {"period_s": 0.004}
    ref = Run(make_scenario(sensors={"gyro": gyro}), 800)
    window = {"start_s": 0.5, "duration_s": 0.1}
    fault = {"kind": "replay", "node": "imu", "message": "ImuData", "after_s": 0.1, **window}
    got = Run(make_scenario(sensors={"gyro": gyro}, faults=[fault]), 800)
    fid = PROTO.message("ImuData").frame_id
    genuine = {k: data for k, i, data in ref.raw if i == fid}
    frames = [(k, data) for k, i, data in got.raw if i == fid]
    copies = [(k, data) for k, data in frames if data != genuine[k]]
    assert [k for k, _ in copies] == [k for k in sorted(genuine) if 500 <= k < 600]
    assert all(data == genuine[k - 100] for k, data in copies)
