"""The ground slope in the plant (``plant.slope_rad``, ``plant.slope_heading_rad``): gravity
along the heading against the closed-form terminal speed of a damped mass and against
energy, the scenario keys, and walker-sim's ``max_speed_after_release_mps``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from testkit import CFG, PAPER_WALKER, SCENARIOS, port_pair

from walkerd.config import ConfigError
from walkerd.rig.emulator import PlantEmulator
from walkerd.sim.plant import G, Plant, PlantState
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import max_speed_after_release, plant_for, simulate

P = PAPER_WALKER
FIVE_DEG = math.radians(5.0)
SLOPE = SCENARIOS / "slope"


def terminal_speed(K: float, slope: float, F: float = 0.0) -> float:
    """A damped mass on a slope, both wheels braked: ``F + m g sin(a) = 2 K v / r^2``."""
    return (F + P.m * G * math.sin(slope)) * P.r**2 / (2.0 * K)


@pytest.mark.parametrize(("K", "expected"), [(CFG.controller.Kc[0], 1.0135), (5.0, 0.01622)])
def test_let_go_downhill_reaches_the_closed_form_terminal_speed(K: float, expected: float) -> None:
    """5 degrees, facing downhill (ascent towards -x), no push: ``v -> m g r^2 sin(a) /
    (2 K)``: the issue's 1.01 m/s on Kc, 0.016 m/s on K_max."""
    plant = Plant(P, torque_max=math.inf, slope_rad=FIVE_DEG, slope_heading_rad=math.pi)
    s = PlantState(0.0, 0.0, 0.0, 0.0, 0.0)
    plant.advance(s, K, K, lambda _t: 0.0, 0.0, 30_000)  # 30 s: 25 time constants on Kc
    assert s.v == pytest.approx(terminal_speed(K, FIVE_DEG), rel=1e-9)
    assert s.v == pytest.approx(expected, rel=1e-3)
    assert s.w == 0.0 and s.y == 0.0 and s.theta == 0.0  # a symmetric walker: no yaw moment


@pytest.mark.parametrize(
    ("theta", "factor"),
    [(math.pi, 1.0), (0.0, -1.0), (math.pi / 2, 0.0), (2 * math.pi / 3, 0.5), (-math.pi, 1.0)],
)
def test_gravity_along_the_heading(theta: float, factor: float) -> None:
    """``-m g sin(a) cos(theta - heading)``, the ascent towards +x: facing downhill (pi) it
    pulls forward, uphill backward, across the slope not at all."""
    plant = Plant(P, torque_max=math.inf, slope_rad=FIVE_DEG)
    assert plant.slope_force(theta) == pytest.approx(
        factor * P.m * G * math.sin(FIVE_DEG), abs=1e-12
    )
    s = PlantState(0.0, 0.0, theta, 0.0, 0.0)
    K = 0.08
    plant.advance(s, K, K, lambda _t: 0.0, 0.0, 30_000)
    assert s.v == pytest.approx(factor * terminal_speed(K, FIVE_DEG), abs=1e-9)


def test_a_push_adds_to_the_slope() -> None:
    """10 N down a 5 degree ramp on Kc: ``(F + m g sin a) r^2 / (2 Kc)`` = 1.25 m/s."""
    plant = Plant(P, torque_max=math.inf, slope_rad=FIVE_DEG, slope_heading_rad=math.pi)
    s = PlantState(0.0, 0.0, 0.0, 0.0, 0.0)
    plant.advance(s, 0.08, 0.08, lambda _t: 10.0, 0.0, 30_000)
    assert s.v == pytest.approx(terminal_speed(0.08, FIVE_DEG, 10.0), rel=1e-9)


def test_energy_the_brakes_only_dissipate_on_a_slope() -> None:
    """Rolling down 5 degrees with unequal gains (it turns): kinetic plus potential energy
    only falls, by exactly what the brakes dissipate, and no brake power flows in."""
    a, heading = FIVE_DEG, 0.3
    plant = Plant(P, torque_max=8.0, slope_rad=a, slope_heading_rad=heading)
    s = PlantState(0.0, 0.0, heading + math.pi, 0.1, 0.0)

    def energy(s: PlantState) -> float:
        height = math.sin(a) * (s.x * math.cos(heading) + s.y * math.sin(heading))
        return 0.5 * P.m * s.v**2 + 0.5 * P.I * s.w**2 + P.m * G * height

    e0, dissipated, t = energy(s), 0.0, 0.0
    for k in range(4000):  # 4 s, gains changing every 0.5 s
        K_r, K_l = (0.05, 0.3) if (k // 500) % 2 else (0.4, 0.1)
        tr, tl = plant.torques(K_r, K_l, s.v, s.w)
        wr, wl = (s.v + P.b * s.w) / P.r, (s.v - P.b * s.w) / P.r
        p0 = tr * wr + tl * wl  # brake power at the step's start (<= 0)
        e_before = energy(s)
        t = plant.advance(s, K_r, K_l, lambda _t: 0.0, t, 1)
        tr, tl = plant.torques(K_r, K_l, s.v, s.w)
        wr, wl = (s.v + P.b * s.w) / P.r, (s.v - P.b * s.w) / P.r
        dissipated -= 0.5 * plant.h * (p0 + tr * wr + tl * wl)  # trapezoid
        assert energy(s) <= e_before + 1e-9
    assert s.max_brake_power <= 0.0 and s.max_forward_torque <= 0.0
    assert e0 - energy(s) == pytest.approx(dissipated, rel=1e-4)
    assert s.v > 0.3 and abs(s.w) > 0.01  # it did run away, turning


def test_level_ground_is_todays_plant_bit_for_bit() -> None:
    """``slope_rad = 0`` (any heading) integrates exactly as before the slope existed."""
    runs = []
    for plant in (Plant(P, 12.0), Plant(P, 12.0, slope_rad=0.0, slope_heading_rad=1.0)):
        s = PlantState(0.0, 0.0, 0.2, 0.1, 0.01)
        plant.advance(s, 0.1, 0.2, lambda t: 10.0 + math.sin(t), 0.0, 3000)
        runs.append(s)
    assert runs[0] == runs[1]


def test_scenario_keys_and_their_bounds(tmp_path: Path) -> None:
    sc = load_scenario(SLOPE / "let-go-5deg.yaml")
    assert sc.plant.slope_rad == pytest.approx(FIVE_DEG)
    assert sc.plant.slope_heading_rad == pytest.approx(math.pi)
    plant = plant_for(sc, CFG)
    assert (plant.slope_rad, plant.slope_heading_rad) == (
        sc.plant.slope_rad,
        sc.plant.slope_heading_rad,
    )
    for key, value in (("slope_rad", 0.5), ("slope_heading_rad", 7.0), ("slope_rad", ".nan")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(f"start: [0, 0, 0]\ngoal: [1, 0, 0]\nplant: {{{key}: {value}}}\n")
        with pytest.raises(ConfigError, match=rf"plant\.{key}"):
            load_scenario(bad)


def test_the_emulator_walker_runs_away_on_the_brake_nodes_kc() -> None:
    """The emulator takes the slope through :func:`plant_for`: with no daemon the brake node
    sits in its own fallback (Kc) and the let-go walker rolls at the closed-form speed."""
    sc = load_scenario(SLOPE / "let-go-5deg.yaml")
    with port_pair("slope") as (a, _b):
        emu = PlantEmulator(a, sc, CFG)
        assert emu.plant == plant_for(sc, CFG)
        emu.advance_to(25.0)
    assert emu.brake_fallback and emu.applied == CFG.controller.Kc
    assert emu.state.v == pytest.approx(terminal_speed(CFG.controller.Kc[0], FIVE_DEG), rel=1e-3)


def test_every_slope_scenario_loads() -> None:
    names = sorted(p.stem for p in SLOPE.glob("*.yaml"))
    assert names == ["downhill-2deg", "let-go-5deg", "push-downhill-10N", "push-uphill-2deg"]
    for name in names:
        assert load_scenario(SLOPE / f"{name}.yaml").plant.slope_rad != 0.0


def test_max_speed_after_release_definition() -> None:
    """After the last row with ``|F| >= F_min``; the whole run if never pushed; 0 if the push
    lasted to the end; a pull counts as a push (the user holds the walker)."""
    F = np.array([10.0, 10.0, -5.0, 0.0, 0.0, 0.05])
    v = np.array([0.9, 0.2, 0.3, 0.25, -0.4, 0.1])
    assert max_speed_after_release({"F": F, "v": v}, 0.1) == 0.4
    assert max_speed_after_release({"F": np.zeros(3), "v": np.array([0.1, -0.5, 0.2])}, 0.1) == 0.5
    assert max_speed_after_release({"F": np.ones(3), "v": np.ones(3)}, 0.1) == 0.0


@pytest.mark.slow
def test_walker_sim_let_go_runs_away_on_kc() -> None:
    """walker-sim (no speed monitor: the guidance core alone) on the let-go scenario: the
    issue's runaway, at the closed-form 1.01 m/s, in the summary's new key."""
    res = simulate(load_scenario(SLOPE / "let-go-5deg.yaml"), CFG)
    s = res.summary
    assert s["max_speed_after_release_mps"] == pytest.approx(
        terminal_speed(CFG.controller.Kc[0], FIVE_DEG), rel=1e-3
    )
    assert s["max_brake_power_W"] <= 0.0 and s["min_gain"] >= 0.0
