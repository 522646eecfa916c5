"""TableForce and StepForce look up without scanning, and give numpy's values to the bit.

The reference is the straightforward definition the profiles had: ``np.interp`` and
``np.searchsorted`` on the whole table at every call."""

from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from walkerd.sim.force import StepForce, TableForce

FINITE = st.floats(allow_nan=False, allow_infinity=False)


def same(a: float, b: float) -> bool:
    """Equal as IEEE doubles (the sign of zero counts; any NaN equals any NaN)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return struct.pack("<d", a) == struct.pack("<d", b)


@st.composite
def tables(draw: st.DrawFn) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Strictly increasing times (from tiny to huge steps) and any finite forces."""
    ts = sorted(set(draw(st.lists(FINITE, min_size=1, max_size=40))))
    fs = draw(st.lists(FINITE, min_size=len(ts), max_size=len(ts)))
    return tuple(ts), tuple(fs)


@st.composite
def queries(draw: st.DrawFn, ts: tuple[float, ...]) -> float:
    """A time on the table, between two of its times, beyond it, or anything at all."""
    kind = draw(st.sampled_from(("on", "between", "any")))
    if kind == "on":
        return draw(st.sampled_from(ts))
    if kind == "between" and len(ts) > 1:
        j = draw(st.integers(0, len(ts) - 2))
        return draw(st.floats(ts[j], ts[j + 1]))
    return draw(st.floats(allow_nan=True, allow_infinity=True))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_table_force_is_np_interp_to_the_bit(data: st.DataObject) -> None:
    ts, fs = data.draw(tables())
    table = TableForce(ts, fs)
    for _ in range(8):
        t = data.draw(queries(ts))
        want = float(np.interp(t, ts, fs))
        got = table(t)
        assert type(got) is float
        assert same(got, want), (t, got, want)


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_step_force_is_searchsorted(data: st.DataObject) -> None:
    ts, levels = data.draw(tables())
    steps = StepForce(ts, levels)
    for _ in range(8):
        t = data.draw(queries(ts))
        i = int(np.searchsorted(ts, t, side="right")) - 1
        want = levels[i] if i >= 0 else 0.0
        assert same(steps(t), want)


class _Counted(tuple):  # type: ignore[type-arg]
    """A tuple that counts the elements read from it."""

    reads = 0

    def __getitem__(self, i):  # type: ignore[no-untyped-def]
        _Counted.reads += 1
        return tuple.__getitem__(self, i)


def test_lookup_reads_log_n_rows_not_the_table() -> None:
    """A call on 20,000 rows reads O(log n) of its times (a binary search: about 15 plus the
    interval's ends), not the table (the old lookup copied all 20,000 into an array)."""
    n = 20_000
    times = _Counted(0.01 * i for i in range(n))
    table = TableForce(times, tuple(float(i % 7) for i in range(n)))
    want = float(np.interp(95.005, np.array(times), np.array(table.F)))
    _Counted.reads = 0
    got = table(95.005)
    assert got == want
    assert 0 < _Counted.reads <= 2 * math.ceil(math.log2(n)) + 4, _Counted.reads


def test_numpys_fallbacks_for_overflowing_spans() -> None:
    """Spans wider than the largest double: numpy's NaN fallbacks, reproduced."""
    big = 1.7e308
    cases = [
        ((-big, big), (0.0, 5.0), 1.6e308),  # slope 0 times an infinite offset
        ((-big, big), (3.0, 3.0), 1.6e308),
        ((-big, big), (-big, big), 1.0),  # an infinite slope
        ((-big, 0.0, big), (big, -big, big), -1e308),
    ]
    for ts, fs, t in cases:
        assert same(TableForce(ts, fs)(t), float(np.interp(t, ts, fs))), (ts, fs, t)
