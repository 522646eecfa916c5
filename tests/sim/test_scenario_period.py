"""A scenario's ``controller.period_s`` is a positive whole multiple of the sensor period
(walker.dbc's EncoderData, 10 ms), so that the simulator samples the sensors every 10 ms as
the README says; anything else is one line naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.config import ConfigError
from walkerd.sim import simulator
from walkerd.sim.scenario import PERIOD_TOLERANCE_S, SENSOR_PERIOD_S, load_scenario

S_SHAPE = "start: [0.0, 0.0, 1.5707963]\ngoal: [6.0, 6.0, 1.5707963]\n"


def load_period(tmp_path: Path, period: str) -> float | None:
    f = tmp_path / "sc.yaml"
    f.write_text(S_SHAPE + f"controller: {{period_s: {period}}}\n")
    return load_scenario(f).controller.period_s


def test_the_sensor_period_is_the_simulator_s() -> None:
    assert SENSOR_PERIOD_S == simulator.SENSOR_PERIOD_S == 0.01


@pytest.mark.parametrize("period", ["0.01", "0.02", "0.03", "0.07", "0.1", "0.25", "1.1", "5.0"])
def test_multiples_of_the_sensor_period_are_taken(tmp_path: Path, period: str) -> None:
    assert load_period(tmp_path, period) == float(period)


@pytest.mark.parametrize(
    ("period", "needle"),
    [
        ("0.001", "controller.period_s: must be >= 0.01"),
        ("0.0015", "controller.period_s: must be >= 0.01"),
        ("0.005", "controller.period_s: must be >= 0.01"),
        ("0", "controller.period_s: must be >= 0.01"),
        ("0.015", "controller: period_s must be a whole multiple of the sensor period (0.01 s"),
        ("0.2501", "controller: period_s must be a whole multiple"),
        ("0.01000001", "controller: period_s must be a whole multiple"),
    ],
)
def test_other_periods_are_one_line(tmp_path: Path, period: str, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_period(tmp_path, period)
    assert needle in str(err.value) and "\n" not in str(err.value), str(err.value)


@given(st.integers(1, 500), st.floats(-0.5, 0.5) | st.floats(-4e-7, 4e-7))
def test_a_period_is_taken_iff_within_1e_9_s_of_a_multiple(
    tmp_path_factory: pytest.TempPathFactory, k: int, frac: float
) -> None:
    """The decimal of a multiple (as a person writes it) is taken; ``frac`` of a sensor
    period off it, the period is refused beyond the tolerance and taken within it."""
    d = tmp_path_factory.mktemp("p")
    assert load_period(d, f"{k / 100}") == k / 100
    period = (k + frac) * SENSOR_PERIOD_S
    off = abs(frac) * SENSOR_PERIOD_S
    if not SENSOR_PERIOD_S <= period <= 5.0 or abs(off - PERIOD_TOLERANCE_S) < 1e-10:
        return  # out of the range (another message), or too close to the tolerance to tell
    if off > PERIOD_TOLERANCE_S:
        with pytest.raises(ConfigError, match="whole multiple of the sensor period"):
            load_period(d, repr(period))
    else:
        assert load_period(d, repr(period)) == period
