"""PoseFix on the wire: one 8-byte frame, theta over +-pi, the logarithmic uncertainties
(DBC attribute ``Log2Coded``) decoded and encoded as physical values, a cyclic-if-active
message (a period, no timeout: never expired). The generic round trip, E2E, fuzz and C
cross-checks of tests/protocol run over PoseFix as over every message."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import PROTO

from firmware_protocol import E2ESender, EncodeError, FrameStatus, MessageCodec, Protocol, Receiver
from firmware_protocol.cgen import C_DIR

GOOD = {"x": 12.345, "y": -987.6, "theta": 1.0, "sigma_xy": 0.05, "sigma_theta": 0.02}


def _decode(proto: Protocol, signals: dict[str, float]) -> dict[str, float]:
    fid, data = E2ESender(proto).encode("PoseFix", signals)
    f = Receiver(proto).decode(fid, data)
    assert f.status is FrameStatus.OK and len(data) == 8
    return dict(f.signals)


def test_pose_fix_values(proto: Protocol) -> None:
    got = _decode(proto, GOOD)
    fix = proto.message("PoseFix")
    for k in ("x", "y", "theta"):
        assert got[k] == pytest.approx(GOOD[k], abs=fix.signal(k).scale / 2)
    # 0.05 m is between 2^-4.75 and 2^-4: nearest in the logarithm, 2^-4.
    assert got["sigma_xy"] == 2.0**-4
    assert got["sigma_theta"] == 2.0**-5.5  # log2(0.02) = -5.64


@pytest.mark.parametrize("theta", [math.pi, -math.pi, math.remainder(3 * math.pi, math.tau)])
def test_theta_at_plus_minus_pi(proto: Protocol, theta: float) -> None:
    """+-pi encode (to raw +-500, the same in C: the range ends round to the raw ends)."""
    got = _decode(proto, {**GOOD, "theta": theta})
    assert abs(got["theta"] - theta) <= proto.message("PoseFix").signal("theta").scale / 2


@pytest.mark.parametrize("name", ["sigma_xy", "sigma_theta"])
def test_logarithmic_sigmas(proto: Protocol, name: str) -> None:
    s = proto.message("PoseFix").signal(name)
    codec = MessageCodec(proto.message("PoseFix"))
    values = [s.physical(r) for r in range(s.raw_min, s.raw_max + 1)]
    assert values[0] == s.minimum and values[-1] == s.maximum
    ratios = {round(b / a, 12) for a, b in itertools.pairwise(values)}
    assert ratios == {round(2.0**s.scale, 12)}  # a constant ratio per step
    for r, v in enumerate(values):  # every step encodes to its raw value and back
        assert codec.raw({**GOOD, name: v})[name] == r
        assert _decode(proto, {**GOOD, name: v})[name] == v
    for bad in (0.0, -1.0, s.minimum * 0.99, s.maximum * 1.01, math.inf, math.nan):
        with pytest.raises(EncodeError):
            codec.encode({**GOOD, name: bad}, 0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-10.0, 1.25), st.floats(-8.5, -1.0))
def test_sigmas_round_to_the_nearest_step_of_the_logarithm(e_xy: float, e_th: float) -> None:
    fix = PROTO.message("PoseFix")
    sxy, sth = fix.signal("sigma_xy"), fix.signal("sigma_theta")
    vxy = min(max(2.0**e_xy, sxy.minimum), sxy.maximum)
    vth = min(max(2.0**e_th, sth.minimum), sth.maximum)
    got = _decode(PROTO, {**GOOD, "sigma_xy": vxy, "sigma_theta": vth})
    assert abs(math.log2(got["sigma_xy"]) - math.log2(vxy)) <= sxy.scale / 2 + 1e-9
    assert abs(math.log2(got["sigma_theta"]) - math.log2(vth)) <= sth.scale / 2 + 1e-9


def test_pose_fix_is_never_expired(proto: Protocol) -> None:
    """Cyclic while the localiser has a fix, no timeout: absent is not stale."""
    rx = Receiver(proto, node="PC")
    assert "PoseFix" not in rx.expired(0.0) and "PoseFix" not in rx.expired(1e6)
    assert "ImuData" in rx.expired(0.0)  # the gyro is watched
    fix = proto.message("PoseFix")
    assert fix.cycle_time == 1.0 and fix.timeout is None and fix.protected


def test_c_header_marks_the_logarithmic_signals_and_no_timeout() -> None:
    header = (C_DIR / "walker_protocol.h").read_text()
    assert "#define WALKER_POSE_FIX_SIGMA_XY_LOG2 (1)" in header
    assert "#define WALKER_POSE_FIX_SIGMA_THETA_LOG2 (1)" in header
    assert "#define WALKER_POSE_FIX_IS_CYCLIC (1)" in header
    assert "WALKER_POSE_FIX_TIMEOUT_MS" not in header
    assert "#define WALKER_IMU_DATA_TIMEOUT_MS (50u)" in header
