""":func:`walkerd.control.records.evolve` is ``dataclasses.replace`` for the pure cores'
frozen records: the same record, the original untouched, an unknown field refused."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.control.guidance import GuidanceState
from walkerd.control.records import evolve
from walkerd.control.shaping import Filtered


@given(
    st.integers(0, 50),
    st.floats(allow_nan=False),
    st.booleans(),
    st.one_of(st.none(), st.tuples(st.floats(0, 5), st.floats(0, 5))),
)
def test_evolve_is_replace(index: int, t: float, reached: bool, K) -> None:
    gs = GuidanceState(route=((1.0, 2.0, 0.0), (3.0, 4.0, 1.0)), force=Filtered())
    changes = {"index": index, "plan_time": t, "reached": reached, "last_K": K}
    new = evolve(gs, **changes)
    assert new == dataclasses.replace(gs, **changes)
    assert type(new) is GuidanceState and new is not gs
    assert new.__dict__ == dataclasses.replace(gs, **changes).__dict__  # (line too)
    assert gs.index == 0 and gs.plan_time == 0.0 and gs.last_K is None  # untouched
    with pytest.raises(dataclasses.FrozenInstanceError):
        new.index = 3  # type: ignore[misc]


def test_evolve_refuses_an_unknown_field() -> None:
    with pytest.raises(TypeError, match="no field"):
        evolve(GuidanceState(), indx=1)


def test_evolve_without_changes_is_an_equal_copy() -> None:
    gs = GuidanceState(last_reroute=-math.inf)
    assert evolve(gs) == gs and evolve(gs) is not gs
