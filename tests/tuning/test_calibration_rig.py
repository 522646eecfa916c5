"""``calibrate_in_rig``: calibration walks of a scenario's walker in the rig (the emulated
firmware nodes, a calibration controller, simulated time), then walker-identify's
estimators on the frames. The truth is the scenario's plant."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from testkit import CFG, scenario

from walkerd.config import load_config
from walkerd.sim.scenario import PlantSpec, SensorSpec
from walkerd.tuning.calibration import KEYS, Calibration, calibrate_in_rig

pytestmark = pytest.mark.slow  # calibration walks: seconds

R, B = CFG.robot.r, CFG.robot.b


def check(cal: Calibration, truth: dict[str, float], tol: dict[str, float]) -> None:
    for k, v in truth.items():
        e = cal.estimates[k]
        assert abs(e.value / v - 1) <= tol[k], (k, e, v)
        lo, hi = e.ci95
        assert lo <= v <= hi, (k, e, v)


@pytest.fixture(scope="module")
def worn() -> Calibration:
    """Wheels 7 % small, brakes 1.5 times as strong (the brief's walker)."""
    sc = scenario(
        plant=PlantSpec(r_scale_r=0.93, r_scale_l=0.93, brake_gain_r=1.5, brake_gain_l=1.5)
    )
    return calibrate_in_rig(sc, CFG)


def test_radii_and_brake_gains_recovered(worn: Calibration) -> None:
    cal = worn
    assert not cal.refused, cal.refused
    truth = {"r_r": 0.93 * R, "r_l": 0.93 * R, "brake_gain_r": 1.5, "brake_gain_l": 1.5}
    check(cal, truth, {"r_r": 0.01, "r_l": 0.01, "brake_gain_r": 0.05, "brake_gain_l": 0.05})
    check(cal, {"b": B}, {"b": 0.01})  # the model's track, measured by the gyro's turn
    lo, hi = cal.estimates["brake_lag_s"].ci95  # no lag: an interval from 0, of a few ms
    assert lo == 0.0 and hi < 0.01, cal.estimates["brake_lag_s"]


def test_the_fragment_loads_and_apply_sets_the_section(worn: Calibration, tmp_path: Path) -> None:
    cal = worn
    cfg = load_config(cal.write(tmp_path / "calibration.yaml", "rig"))
    applied = cal.apply(CFG)
    for k in KEYS:
        assert getattr(cfg.calibration, k) == pytest.approx(cal.estimates[k].value, rel=1e-5)
        assert getattr(applied.calibration, k) == cal.estimates[k].value


def test_on_level_ground_whatever_the_scenario(worn: Calibration) -> None:
    """The scenario's slope, push offset and yaw moment are not the technician's floor: the
    same walker on a slope gives the same calibration, bit for bit (and it is deterministic)."""
    cal = worn
    sc = scenario(
        plant=PlantSpec(
            r_scale_r=0.93,
            r_scale_l=0.93,
            brake_gain_r=1.5,
            brake_gain_l=1.5,
            slope_rad=0.05,
            push_offset_m=0.1,
            yaw_moment_Nm=2.0,
        )
    )
    again = calibrate_in_rig(sc, CFG)
    assert again.values() == cal.values()


ASYMMETRIC = PlantSpec(
    r_scale_r=0.93,
    r_scale_l=0.93 * 0.98,
    b_scale=1.05,
    brake_gain_r=0.5,
    brake_gain_l=1.5,
    brake_lag_s=0.2,
)


@pytest.fixture(scope="module")
def asymmetric() -> Calibration:
    """Radii 7 % and 9 % small, the track 5 % wide, brakes at 0.5 and 1.5, a 0.2 s lag: the
    technician's steering keeps the straight push straight all the same."""
    return calibrate_in_rig(scenario(plant=ASYMMETRIC), CFG)


def test_an_asymmetric_walker(asymmetric: Calibration) -> None:
    truth = {
        "r_r": 0.93 * R,
        "r_l": 0.93 * 0.98 * R,
        "b": 1.05 * B,
        "brake_gain_r": 0.5,
        "brake_gain_l": 1.5,
    }
    tol = {"r_r": 0.01, "r_l": 0.01, "b": 0.01, "brake_gain_r": 0.05, "brake_gain_l": 0.05}
    check(asymmetric, truth, tol)


def test_the_brake_lag_in_the_rig(asymmetric: Calibration) -> None:
    check(asymmetric, {"brake_lag_s": 0.2}, {"brake_lag_s": 0.1})


def test_without_gyro_or_fixes_b_is_refused_the_rest_made() -> None:
    sc = scenario(plant=PlantSpec(r_scale_r=0.95, r_scale_l=0.95))
    sc = dataclasses.replace(sc, sensors=SensorSpec(gyro=None))
    cal = calibrate_in_rig(sc, CFG)
    assert set(cal.refused) == {"b"}
    assert "ImuData" in cal.refused["b"]
    check(cal, {"r_r": 0.95 * R, "r_l": 0.95 * R}, {"r_r": 0.01, "r_l": 0.01})
    assert cal.apply(CFG).calibration.b is None
