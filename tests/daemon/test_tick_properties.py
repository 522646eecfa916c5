"""The pure tick step under arbitrary input: any frames (valid or garbage, any order, any
timing) and commands never raise and never give a gain that is negative, non-finite or
above the brake limit; outside GUIDING the gains are Kc."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import PROTO, assert_safe_tick, meter

from firmware_protocol import E2ESender, Receiver
from walkerd.config import WalkerConfig
from walkerd.daemon.env import Env
from walkerd.daemon.tick import Command, DaemonState, TickInput, step

IDS = [m.frame_id for m in PROTO.messages]


valid_frame = st.builds(
    lambda name, vals: (name, vals),
    st.sampled_from(["EncoderData", "HandleForce", "BrakeStatus", "GoalCommand"]),
    st.fixed_dictionaries(
        {
            "counts_r": st.integers(-(2**23), 2**23 - 1),
            "counts_l": st.integers(-(2**23), 2**23 - 1),
            "force": st.floats(-200, 200),
            "valid": st.integers(0, 1),
            "x": st.floats(-100, 100),
            "y": st.floats(-100, 100),
            "theta": st.floats(-3.14, 3.14),
            "fallback_active": st.integers(0, 1),
        }
    ),
)
garbage = st.tuples(st.sampled_from([*IDS, 0x7FF, 0x123]), st.binary(min_size=0, max_size=8))
commands = st.lists(
    st.builds(
        Command,
        st.sampled_from(["goal", "reset", "clear_goal", "x"]),
        st.one_of(
            st.none(),
            st.tuples(
                st.floats(allow_nan=True, allow_infinity=True), st.floats(-50, 50), st.floats(-4, 4)
            ),
        ),
    ),
    max_size=2,
)


def encode(tx: E2ESender, name: str, vals: dict) -> tuple[int, bytes]:
    msg = PROTO.message(name)
    sig = {s.name: vals.get(s.name, 0) for s in msg.payload_signals}
    if name == "HandleForce":
        sig["saturated"] = 0
    if name == "BrakeStatus":
        sig.update(mode="GUIDE", fallback_reason="NONE", torque_r=-0.3, torque_l=-0.3)
    fr = tx.encode(name, sig)
    return fr.arbitration_id, fr.data


@pytest.mark.slow  # 150 sequences of up to 40 ticks (a second or more)
@given(
    st.lists(
        st.tuples(
            st.floats(0.001, 0.2),
            st.lists(
                st.one_of(
                    valid_frame.map(lambda v: ("valid", v)), garbage.map(lambda g: ("raw", g))
                ),
                max_size=6,
            ),
            commands,
        ),
        min_size=1,
        max_size=40,
    )
)
@settings(max_examples=150)
def test_any_input_sequence_is_safe(env: Env, cfg: WalkerConfig, ticks: list) -> None:
    rx, tx = Receiver(PROTO, node="PC"), E2ESender(PROTO)
    s = DaemonState.initial(cfg)
    t = 0.0
    for dt, frames, cmds in ticks:
        t += dt
        decoded = []
        for kind, item in frames:
            fid, data = encode(tx, *item) if kind == "valid" else item
            decoded.append(rx.decode(fid, data, timestamp=t))
        s, out = step(s, TickInput(t, tuple(decoded), tuple(cmds)), env, meter)
        # Safe gains; Kc and DAMP outside GUIDING, GUIDE while guiding.
        assert_safe_tick(out, cfg)


def test_goals_outside_the_workspace_are_rejected(env: Env, cfg: WalkerConfig) -> None:
    lim = cfg.path.workspace_m
    s = DaemonState.initial(cfg)
    for pose in ((lim * 1.01, 0.0, 0.0), (0.0, -1e300, 0.0), (1.0, float("nan"), 0.0)):
        s2, out = step(s, TickInput(0.0, (), (Command("goal", pose),)), env, meter)
        assert s2.goal is None and out.events[0][0] == "goal_rejected"
    s2, out = step(s, TickInput(0.0, (), (Command("goal", (lim, -lim, 1.0)),)), env, meter)
    assert s2.goal == (lim, -lim, 1.0) and s2.route_pending
