"""The progress bar's ETA, rate and formatting, against their definitions."""

from __future__ import annotations

import io
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.tuning.progress import Progress, duration, eta_s


def test_eta_by_hand() -> None:
    assert eta_s(0, 10, 5.0) is None  # nothing done yet: no rate
    assert eta_s(2, 10, 5.0) == pytest.approx(20.0)  # 2.5 s each, 8 left
    assert eta_s(10, 10, 30.0) == 0.0
    assert eta_s(3, 10, 0.0) is None


@given(
    st.integers(1, 10_000),
    st.integers(0, 10_000),
    st.floats(1e-3, 1e3),
)
def test_eta_at_a_constant_rate_is_the_time_left(done: int, more: int, per_item_s: float) -> None:
    total = done + more
    left = eta_s(done, total, done * per_item_s)
    assert left == pytest.approx(more * per_item_s, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    "s, text",
    [
        (0.0, "0 s"),
        (6.2, "7 s"),
        (59.0, "59 s"),
        (60.0, "1:00"),
        (125.0, "2:05"),
        (3600.0, "1:00:00"),
        (3725.5, "1:02:06"),
    ],
)
def test_duration(s: float, text: str) -> None:
    assert duration(s) == text


def test_line_shows_rate_and_eta() -> None:
    bar = Progress(20, "runs", stream=io.StringIO(), enabled=True)
    assert "ETA" not in bar.line(bar.t0 + 1.0)  # nothing done: no estimate
    bar.done = 5
    line = bar.line(bar.t0 + 10.0)
    assert line.startswith("[" + "#" * 8 + "." * 22 + "] 5/20 runs  10.0 s")
    assert ", 0.5/s" in line and line.endswith("ETA 30 s")
    bar.done = 20
    assert "ETA" not in bar.line(bar.t0 + 40.0)


def test_a_shorter_line_blanks_the_longer_one_it_overwrites() -> None:
    s = io.StringIO()
    bar = Progress(100, "x" * 40, stream=s, enabled=True, min_interval=0)
    bar.draw(force=True)
    bar.label = "runs"
    bar.draw(force=True)
    _, first, second = s.getvalue().split("\r")
    assert "x" not in second and re.search(r"runs  \d+\.\d s$", second.rstrip(" "))
    assert len(second) == len(first)  # the rest of the longer line blanked
