"""The tick's fast paths (issue 13) give what the plain code gives: the same values."""

from __future__ import annotations

import math

import pytest

from walkerd.control.estimator import Estimate
from walkerd.control.model import State
from walkerd.control.odometry import Odometry
from walkerd.daemon import tick
from walkerd.daemon.env import Env
from walkerd.daemon.tick import R


def plain_content_fault(name: str, sig: dict[str, object]) -> object:
    """:func:`tick.content_fault`'s value check as it was, value by value."""
    for v in sig.values():
        if not (isinstance(v, int) or math.isfinite(v)):  # type: ignore[arg-type]
            return R.NON_FINITE_INPUT
    return tick.content_fault(name, {})


@pytest.mark.parametrize(
    "sig",
    [
        {"a": 1, "b": 2.5},
        {"a": 10**400},  # an int too large for a float: still finite
        {"a": math.nan},
        {"a": True, "b": math.inf},
        {"a": 10**400, "b": -math.inf},
        {},
    ],
)
def test_content_fault_values(sig: dict[str, object]) -> None:
    assert tick.content_fault("X", sig) == plain_content_fault("X", sig)


def test_content_fault_not_a_number_raises() -> None:
    with pytest.raises(TypeError):
        tick.content_fault("X", {"a": "label"})


def test_estimate_speeds_are_the_state_s(env: Env) -> None:
    odo = Odometry(1.0, 2.0, 0.3, 0.7, -0.2, 0.0, 0.0)
    est = Estimate(odo, (0, 0), 0, ((0, 0.0, 0.0),))
    assert est.speeds() == (est.state().v, est.state().w) == (0.7, -0.2)
    fused = Estimate(
        odo, (0, 0), 0, ((0, 0.0, 0.0),), tick.new_localiser((1.0, 2.0, 0.3), env, False)
    )
    assert fused.fused is not None
    x: State = fused.state()
    assert fused.speeds() == (x.v, x.w)
    assert fused.speeds()[0] == fused.state(True).v
