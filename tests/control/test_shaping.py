"""Shaping of the guidance's input and output (walkerd.control.shaping): the force low-pass
against the first-order step response ``1 - exp(-t / tau)``, non-finite samples passing
through it without entering it, the gain rate limit's bounds, the calibrated gains, and
``elapsed`` giving the same time differences for timestamps rounded to 1 us."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.control.shaping import (
    TIME_STEP_S,
    Filtered,
    clamp,
    elapsed,
    low_pass,
    rate_limited,
    sent_gains,
)

K_MAX = 5.0
gain_in_range = st.floats(0.0, K_MAX)


# -- low_pass ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("tau", "dt"), [(0.5, 0.01), (0.5, 0.25), (2.0, 0.03)])
def test_low_pass_step_response_is_first_order(tau: float, dt: float) -> None:
    """From 0, a unit step sampled every ``dt``: after time ``t`` the output is
    ``1 - exp(-t / tau)`` (the discrete filter is exact for a held input)."""
    f = Filtered(0.0, 0.0)
    for k in range(1, int(3.0 * tau / dt) + 1):
        f, y = low_pass(f, 1.0, k * dt, tau)
        assert y == f.value
        assert y == pytest.approx(1.0 - math.exp(-k * dt / tau), abs=1e-12)
    # And it settles at the input: 99.99 % after 9.2 tau.
    t_end = k * dt + 9.3 * tau  # from the last sample
    f, y = low_pass(f, 1.0, t_end, tau)
    assert y == pytest.approx(1.0, abs=1e-4)


def test_low_pass_irregular_samples_follow_the_continuous_response() -> None:
    """Sample times jittered: the response depends on the elapsed time only."""
    tau, f, t = 0.5, Filtered(2.0, 0.0), 0.0
    for k in range(60):
        t += 0.01 + 0.004 * ((k * 7) % 5) / 4  # 10 to 14 ms, multiples of 1 ms
        f, y = low_pass(f, -3.0, t, tau)
        assert y == pytest.approx(-3.0 + 5.0 * math.exp(-t / tau), abs=1e-9)


def test_low_pass_first_sample_passes_and_tau_zero_is_off() -> None:
    f, y = low_pass(Filtered(), 7.5, 3.0, 0.5)
    assert y == 7.5 and f == Filtered(7.5, 3.0)
    f, y = low_pass(Filtered(1.0, 0.0), 4.0, 0.01, 0.0)
    assert y == 4.0 and f.value == 4.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_sample_passes_through_without_poisoning(bad: float) -> None:
    tau = 0.5
    f, _ = low_pass(Filtered(0.0, 0.0), 1.0, 0.01, tau)
    before = f
    f, y = low_pass(f, bad, 0.02, tau)
    assert f is before  # the filter keeps its state ...
    assert y is bad  # ... and the sample is used as is (Algorithm 1 then gives Kc)
    # The next finite sample continues from the last finite one, as if the bad one never came:
    # 0.01 s into the step, then 0.02 s more.
    f, y = low_pass(f, 1.0, 0.03, tau)
    assert math.isfinite(y)
    assert y == pytest.approx(1.0 - math.exp(-0.03 / tau), abs=1e-12)


def test_low_pass_non_finite_time_changes_nothing() -> None:
    f0 = Filtered(1.0, 0.0)
    f, y = low_pass(f0, 5.0, math.nan, 0.5)
    assert f is f0 and y == 5.0


# -- rate_limited -----------------------------------------------------------------------------


@given(
    st.tuples(gain_in_range, gain_in_range),
    st.tuples(gain_in_range, gain_in_range),
    st.floats(1e-4, 1.0),
    st.floats(0.01, 100.0),
)
def test_rate_limit_bounds_each_gain_and_moves_towards_the_wanted(
    K: tuple[float, float], last: tuple[float, float], dt: float, rate: float
) -> None:
    out = rate_limited(K, last, dt, rate)
    step = rate * dt
    for k, k0, o in zip(K, last, out, strict=True):
        assert abs(o - k0) <= step * (1 + 1e-12) + 1e-15  # at most rate * dt from the last
        assert min(k, k0) <= o <= max(k, k0)  # between the last and the wanted
        if abs(k - k0) <= step:
            assert o == k  # within reach: the wanted gain itself
    # Within [0, K_max] when both are: the limit never leaves the gains' range.
    assert all(0.0 <= o <= K_MAX for o in out)


def test_rate_limit_is_the_identity_without_a_rate_or_a_time_step() -> None:
    """No rate, or no usable time step: ``K`` as is; the same instant again (``dt = 0``, a
    tick replayed from a rotated recording's header): ``last``, the gains it gave then."""
    K, last = (3.0, 0.1), (0.1, 3.0)
    assert rate_limited(K, last, 0.01, None) == K
    assert rate_limited(K, last, 0.0, 2.0) == last
    assert rate_limited(K, last, -0.01, 2.0) == K
    assert rate_limited(K, last, math.nan, 2.0) == K
    assert rate_limited(K, last, math.inf, 2.0) == K


def test_rate_limit_ramp_reaches_the_target_in_distance_over_rate() -> None:
    """From 0.08 to 1.08 at 2 per second in 10 ms steps: 50 steps exactly, linearly."""
    K, last = (1.08, 0.08), (0.08, 1.08)
    for k in range(1, 51):
        last = rate_limited(K, last, 0.01, 2.0)
        assert last[0] == pytest.approx(0.08 + 0.02 * k, abs=1e-12)
        assert last[1] == pytest.approx(1.08 - 0.02 * k, abs=1e-12)
    assert last == pytest.approx(K, abs=1e-12)


# -- sent_gains -------------------------------------------------------------------------------


def test_sent_gains_compensate_the_calibration() -> None:
    """A brake giving 80 % of the nominal torque per gain gets 1.25 times the gain: the
    torque applied, gain x sent, is the one wanted."""
    K, gain = (0.4, 0.4), (0.8, 1.25)
    sent = sent_gains(K, gain, K_MAX)
    assert sent[0] * gain[0] == pytest.approx(K[0], rel=1e-15)
    assert sent[1] * gain[1] == pytest.approx(K[1], rel=1e-15)
    assert sent_gains((4.5, 1.0), (0.5, 1.0), K_MAX) == (K_MAX, 1.0)  # at most K_max


@given(
    st.tuples(gain_in_range, gain_in_range),
    st.tuples(st.floats(0.05, 20.0), st.floats(0.05, 20.0)),  # the config's calibration range
)
def test_sent_gains_stay_within_0_K_max(K: tuple[float, float], gain: tuple[float, float]) -> None:
    sent = sent_gains(K, gain, K_MAX)
    assert all(math.isfinite(s) and 0.0 <= s <= K_MAX for s in sent)
    for k, g, s in zip(K, gain, sent, strict=True):
        if k / g <= K_MAX:
            assert s * g == pytest.approx(k, rel=1e-12, abs=1e-300)


# -- elapsed ----------------------------------------------------------------------------------


@given(
    st.floats(0.0, 1e6),  # a monotonic clock's reading, s
    st.integers(-100_000, 100_000),  # the difference in steps of 0.1 ms (up to 10 s)
    st.floats(-0.45e-6, 0.45e-6),  # sub-microsecond parts of both timestamps
    st.floats(-0.45e-6, 0.45e-6),
)
def test_elapsed_is_the_same_for_timestamps_rounded_to_1us(
    t0: float, steps: int, e0: float, e1: float
) -> None:
    """A replay from a CAN log (timestamps rounded to 1 us) sees the same differences as
    the tick that was logged, when the difference is a whole number of 0.1 ms (here: up to
    a few us off it; a difference within a microsecond of a half step could round either
    way)."""
    t0 = round(t0, 6)
    a, b = t0 + e0, t0 + steps * TIME_STEP_S + e1
    exact = elapsed(b, a)
    assert exact == elapsed(round(b, 6), round(a, 6))
    assert exact == pytest.approx(steps * TIME_STEP_S, abs=1e-9)


def test_elapsed_rounds_to_the_time_step() -> None:
    assert elapsed(1.0102, 1.0) == pytest.approx(0.0102, abs=1e-15)
    assert elapsed(1.010204, 1.0) == pytest.approx(0.0102, abs=1e-15)
    assert elapsed(1.010196, 1.0) == pytest.approx(0.0102, abs=1e-15)
    assert elapsed(1.0, 1.0102) == pytest.approx(-0.0102, abs=1e-15)


# -- the scalar fast paths ----------------------------------------------------------------------

any_float = st.floats(allow_nan=True, allow_infinity=True)


@given(any_float, any_float, any_float)
def test_clamp_is_min_of_max_bit_for_bit(x: float, lo: float, hi: float) -> None:
    """``clamp`` returns the very object ``min(max(x, lo), hi)`` does (NaN, infinities and
    signed zeros included): the rate limit and the observer's bounds are unchanged by it."""
    assert clamp(x, lo, hi) is min(max(x, lo), hi)


@given(any_float, any_float)
def test_elapsed_is_the_rounded_difference_bit_for_bit(t1: float, t0: float) -> None:
    """``elapsed`` against its definition: the difference rounded to the time step while
    that is below 1e15 steps in magnitude, else the difference itself."""
    d = (t1 - t0) / TIME_STEP_S
    want = round(d) * TIME_STEP_S if abs(d) < 1e15 else t1 - t0
    assert same(elapsed(t1, t0), want)


@given(
    st.tuples(any_float, any_float),
    st.tuples(any_float, any_float),
    st.floats(0.0, 1.0),
    st.floats(0.0, 100.0),
)
def test_rate_limit_is_min_of_max_bit_for_bit(
    K: tuple[float, float], last: tuple[float, float], dt: float, rate: float
) -> None:
    """The rate limit is ``min(max(K, last - step), last + step)`` for each gain."""
    step = rate * dt
    want = tuple(min(max(k, l - step), l + step) for k, l in zip(K, last, strict=True))
    got = rate_limited(K, last, dt, rate)
    assert all(same(g, w) for g, w in zip(got, want, strict=True))


def same(a: float, b: float) -> bool:
    """The same float: equal with the same sign (zeros), or both NaN."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
