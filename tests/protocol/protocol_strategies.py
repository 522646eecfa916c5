"""Hypothesis strategies for the walker messages, derived from the DBC definitions."""

from __future__ import annotations

import math
import random

from hypothesis import strategies as st

from firmware_protocol import MessageDef, SignalDef


def _clamped(s: SignalDef, x: float) -> float:
    return min(max(x, s.minimum), s.maximum)


def signal_values(s: SignalDef) -> st.SearchStrategy[float | int]:
    """Any valid physical value of ``s`` (ends of the range included; a logarithmic signal's
    drawn uniformly in its logarithm)."""
    if s.choices:
        return st.sampled_from(sorted(s.choices))
    if s.is_integer:
        return st.integers(s.raw_min, s.raw_max)
    if s.log2:
        lo, hi = math.log2(s.minimum), math.log2(s.maximum)
        return st.one_of(
            st.sampled_from([s.minimum, s.maximum]),
            st.floats(lo, hi, allow_nan=False).map(lambda e: _clamped(s, 2.0**e)),
        )
    return st.floats(s.minimum, s.maximum, allow_nan=False, allow_infinity=False)


def within_one_step(s: SignalDef, got: float, want: float) -> bool:
    """``got`` is within one quantisation step of ``want`` (for a logarithmic signal, one
    step of the logarithm)."""
    if s.log2:
        return abs(math.log2(got) - math.log2(want)) <= s.scale * (1 + 1e-9)
    return abs(got - want) <= s.scale * (1 + 1e-9)


def message_values(m: MessageDef) -> st.SearchStrategy[dict[str, float | int]]:
    """A full, valid payload of ``m``."""
    return st.fixed_dictionaries({s.name: signal_values(s) for s in m.payload_signals})


def narrow_signals(m: MessageDef) -> list[SignalDef]:
    """Signals whose bit width can hold raw values outside their DBC range / VAL_ table."""
    out = []
    for s in m.payload_signals:
        lo = -(1 << (s.length - 1)) if s.signed else 0
        hi = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
        n_valid = len(s.choices) if s.choices else s.raw_max - s.raw_min + 1
        if n_valid < hi - lo + 1:
            out.append(s)
    return out


def invalid_raw(s: SignalDef) -> st.SearchStrategy[int]:
    """Raw values of ``s`` that fit its bits but are outside its range or VAL_ table."""
    lo = -(1 << (s.length - 1)) if s.signed else 0
    hi = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
    if s.choices:
        return st.integers(lo, hi).filter(lambda r: r not in s.choices)
    parts = []
    if s.raw_min > lo:
        parts.append(st.integers(lo, s.raw_min - 1))
    if s.raw_max < hi:
        parts.append(st.integers(s.raw_max + 1, hi))
    return st.one_of(parts)


def random_values(m: MessageDef, rng: random.Random) -> dict[str, float | int]:
    """A valid payload of ``m`` from a seeded generator (range ends drawn often)."""
    out: dict[str, float | int] = {}
    for s in m.payload_signals:
        if s.choices:
            out[s.name] = rng.choice(sorted(s.choices))
        elif s.is_integer:
            out[s.name] = rng.choice([s.raw_min, s.raw_max, rng.randint(s.raw_min, s.raw_max)])
        elif s.log2:
            e = rng.uniform(math.log2(s.minimum), math.log2(s.maximum))
            out[s.name] = rng.choice([s.minimum, s.maximum, _clamped(s, 2.0**e)])
        else:
            out[s.name] = rng.choice([s.minimum, s.maximum, rng.uniform(s.minimum, s.maximum)])
    return out
