"""The emulator's localiser node (``PoseFix`` every ``sensors.pose_fix.period_s``: the true
pose plus seeded Gaussian noise, the noises stated as the sigmas), nothing without
``sensors.pose_fix`` or off the map.

References are independent of the emulator: the plant state read tick by tick, the DBC
(through firmware_protocol), numpy's generators for the noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from testkit import CFG, PROTO, port_pair

from firmware_protocol import Frame, FrameStatus, Receiver
from walkerd.config import build
from walkerd.rig.emulator import PHASE_MS, POSE_FIX_STREAM, PlantEmulator, sensor_rng
from walkerd.sim.scenario import Scenario

H = 1e-3
FIX = PROTO.message("PoseFix")


def make_scenario(start: tuple[float, float, float] = (0.0, 0.0, 0.3), **kw: object) -> Scenario:
    data = {
        "start": list(start),
        "goal": [start[0] + 20.0, start[1] + 5.0, 0.0],
        "force": {"profile": "paper", "f_p": 10.0},
        "plant": {"yaw_moment_Nm": 2.0},
        **kw,
    }
    return build(Scenario, data, "<test>")


def run(
    sc: Scenario, k_end: int
) -> tuple[list[tuple[int, Frame]], list[tuple[float, float, float]], set[str]]:
    """The PoseFix frames (tick, decoded), the true pose at each tick, the messages seen."""
    rx = Receiver(PROTO, node="PC")
    fixes, poses, names = [], [], set()
    with port_pair("fix") as (a, b):
        emu = PlantEmulator(a, sc, CFG)
        for k in range(k_end + 1):
            emu.advance_to(k * H)
            s = emu.state
            poses.append((s.x, s.y, s.theta))
            for fr in b.drain():
                f = rx.decode(fr.frame_id, fr.data, timestamp=k * H)
                names.add(f.name or "?")
                if f.name == "PoseFix":
                    fixes.append((k, f))
    return fixes, poses, names


def wrap(a: float) -> float:
    return math.remainder(a, math.tau)


def test_pose_fixes_are_the_true_pose_within_the_noise() -> None:
    noise_m, noise_rad = 0.05, 0.02
    sc = make_scenario(
        sensors={
            "pose_fix": {"period_s": 0.02, "noise_m": noise_m, "noise_rad": noise_rad},
            "seed": 4,
        }
    )
    fixes, poses, names = run(sc, 6000)
    assert [k for k, _ in fixes] == [PHASE_MS["PoseFix"] + 20 * i for i in range(300)]
    assert all(f.status is FrameStatus.OK for _, f in fixes)
    assert "Heartbeat_LOCALISER" in names
    ex = np.array([f.signals["x"] - poses[k][0] for k, f in fixes])
    ey = np.array([f.signals["y"] - poses[k][1] for k, f in fixes])
    eth = np.array([wrap(f.signals["theta"] - poses[k][2]) for k, f in fixes])
    moved = poses[-1][0] - poses[0][0]
    assert moved > 0.5 and abs(wrap(poses[-1][2] - poses[0][2])) > 0.1  # it moved and turned
    quant = {k: FIX.signal(k).scale / math.sqrt(12) for k in ("x", "y", "theta")}
    for e, sigma, q in (
        (ex, noise_m, quant["x"]),
        (ey, noise_m, quant["y"]),
        (eth, noise_rad, quant["theta"]),
    ):
        total = math.hypot(sigma, q)
        assert abs(e.mean()) < 4 * total / math.sqrt(len(e))
        assert e.std() == pytest.approx(total, rel=0.2)
    # Exactly: three draws per fix (x, y, theta) from the localiser's own generator.
    draws = sensor_rng(4, POSE_FIX_STREAM).standard_normal((len(fixes), 3))
    for (k, f), (nx, ny, nth) in zip(fixes, draws, strict=True):
        x, y, th = poses[k]
        assert f.signals["x"] == pytest.approx(
            x + noise_m * nx, abs=FIX.signal("x").scale / 2 + 1e-9
        )
        assert f.signals["y"] == pytest.approx(
            y + noise_m * ny, abs=FIX.signal("y").scale / 2 + 1e-9
        )
        dth = wrap(f.signals["theta"] - (th + noise_rad * nth))
        assert abs(dth) <= FIX.signal("theta").scale / 2 + 1e-9
    # The sigmas state the noises, on the DBC's logarithmic scales (nearest step).
    for name, noise in (("sigma_xy", noise_m), ("sigma_theta", noise_rad)):
        s = FIX.signal(name)
        stated = {f.signals[name] for _, f in fixes}
        assert len(stated) == 1
        assert abs(math.log2(stated.pop()) - math.log2(noise)) <= s.scale / 2 + 1e-9


def test_noiseless_fixes_state_the_smallest_sigmas_and_wrap_theta() -> None:
    """No noise: the true pose (quantised), theta in [-pi, pi] though the plant's heading
    winds past pi, the sigmas at the bottom of their scales."""
    sc = make_scenario(
        start=(3.0, -2.0, 3.1),
        sensors={"pose_fix": {"period_s": 0.05, "noise_m": 0.0, "noise_rad": 0.0}},
    )
    fixes, poses, _ = run(sc, 3000)
    assert max(poses[k][2] for k, _ in fixes) > math.pi  # the heading did wind past pi
    for k, f in fixes:
        x, y, th = poses[k]
        assert f.signals["x"] == pytest.approx(x, abs=FIX.signal("x").scale / 2 + 1e-9)
        assert f.signals["y"] == pytest.approx(y, abs=FIX.signal("y").scale / 2 + 1e-9)
        assert -math.pi <= f.signals["theta"] <= math.pi
        assert abs(wrap(f.signals["theta"] - th)) <= FIX.signal("theta").scale / 2 + 1e-9
        assert f.signals["sigma_xy"] == FIX.signal("sigma_xy").minimum
        assert f.signals["sigma_theta"] == FIX.signal("sigma_theta").minimum
    big = make_scenario(sensors={"pose_fix": {"period_s": 0.1, "noise_m": 5.0, "noise_rad": 2.0}})
    fixes, _, _ = run(big, 500)
    assert {f.signals["sigma_xy"] for _, f in fixes} == {FIX.signal("sigma_xy").maximum}
    assert {f.signals["sigma_theta"] for _, f in fixes} == {FIX.signal("sigma_theta").maximum}


def test_no_localiser_no_frames_and_off_the_map_no_fix() -> None:
    _, _, names = run(make_scenario(), 1000)  # pose_fix: null (the default)
    assert "PoseFix" not in names and "Heartbeat_LOCALISER" not in names
    assert "ImuData" in names  # the gyro is standard
    far = make_scenario(start=(1200.0, 0.0, 0.0), sensors={"pose_fix": {"period_s": 0.05}})
    fixes, _, names = run(far, 1000)
    assert fixes == [] and "Heartbeat_LOCALISER" in names  # fitted, but beyond its map
