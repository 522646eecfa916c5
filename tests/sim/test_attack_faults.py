"""The attack fault kinds of the emulator (issue 11): ``replay``, ``spoof``, ``stuck_wheel``,
``glitch``, frame by frame as the PC's receiver classifies them, only in their window, and
their specs validated like the rest of a scenario.

Each run is 1 s (ticks 0..999) of a 10 N push with no commands (the brake node stays on Kc),
so the plant is the same with and without the fault: the frames differ only by what the
fault does.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from testkit import CFG, PROTO, port_pair

from firmware_protocol import Frame, FrameStatus, Receiver
from walkerd.config import ConfigError, build
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.faults import FaultSpec
from walkerd.sim.scenario import Scenario, load_scenario

H = 1e-3
K0, K1 = 500, 600  # the window [0.5 s, 0.6 s) in ticks
WINDOW = {"start_s": K0 * H, "duration_s": (K1 - K0) * H}
ENC = {"node": "encoder", "message": "EncoderData"}

Rx = tuple[int, Frame]  # the tick a frame was received at, and the frame


def emulate(*faults: dict) -> list[Rx]:
    """The EncoderData, HandleForce and BrakeStatus frames of 1 s with ``faults``."""
    sc = build(
        Scenario,
        {
            "start": [0.0, 0.0, math.pi / 2],
            "goal": [0.0, 20.0, math.pi / 2],
            "force": {"profile": "paper", "f_p": 10.0},
            "faults": list(faults),
        },
        "<test>",
    )
    rx = Receiver(PROTO, node="PC")
    out = []
    with port_pair("attacks") as (a, b):
        emu = PlantEmulator(a, sc, CFG)
        for k in range(1000):
            emu.advance_to(k * H)
            for fr in b.drain():
                out.append((k, rx.decode(fr.frame_id, fr.data, timestamp=k * H)))
    return out


def of(recs: list[Rx], name: str) -> list[Rx]:
    return [(k, f) for k, f in recs if f.name == name]


@pytest.fixture(scope="module")
def reference() -> list[Rx]:
    return emulate()


def test_replay_resends_old_bytes_on_top(reference: list[Rx]) -> None:
    """Each frame in the window is followed by the bytes of the frame 0.2 s earlier."""
    recs = of(emulate({"kind": "replay", **ENC, "after_s": 0.2, **WINDOW}), "EncoderData")
    ref = dict(of(reference, "EncoderData"))
    genuine = [(k, f) for k, f in recs if f.data == ref[k].data]
    assert [k for k, _ in genuine] == sorted(ref)  # all genuine frames, on time
    copies = [(k, f) for k, f in recs if f.data != ref[k].data]
    assert [k for k, _ in copies] == [k for k in sorted(ref) if K0 <= k < K1]
    assert all(f.data == ref[k - 200].data for k, f in copies)
    # 20 frames back is 10 counter steps ahead of the genuine frame (mod 15): lost 9; and the
    # genuine frame after it is 6 steps on from the copy: lost 5.
    assert all((f.status, f.lost) == (FrameStatus.SKIPPED, 9) for _, f in copies)
    late = [f for k, f in genuine if K0 < k <= K1]
    assert late and all((f.status, f.lost) == (FrameStatus.SKIPPED, 5) for f in late)


def test_replay_a_whole_number_of_cycles_back_is_repeated() -> None:
    recs = of(emulate({"kind": "replay", **ENC, "after_s": 0.3, **WINDOW}), "EncoderData")
    window = [f for k, f in recs if K0 <= k < K1]
    assert [f.status for f in window] == [FrameStatus.OK, FrameStatus.REPEATED] * 10


def test_spoof_one_counter_ahead(reference: list[Rx]) -> None:
    """The spoofed frame comes right after the genuine one, its counter one ahead: the next
    genuine frame arrives REPEATED; the spoofed value is the genuine one plus the offset."""
    spoof = {"kind": "spoof", **ENC, "signal": "counts_r", "offset": 7.0, **WINDOW}
    recs = of(emulate(spoof), "EncoderData")
    ref = dict(of(reference, "EncoderData"))
    window = [(k, f) for k, f in recs if K0 <= k < K1]
    statuses = [f.status for _, f in window]
    assert (
        statuses
        == [FrameStatus.OK, FrameStatus.OK]
        + [
            FrameStatus.REPEATED,
            FrameStatus.OK,
        ]
        * 9
    )
    fresh = [(k, f) for k, f in window[1::2]]  # the spoofed frames
    for k, f in fresh:
        assert f.signals["counts_r"] == ref[k].signals["counts_r"] + 7
        assert f.signals["counts_l"] == ref[k].signals["counts_l"]
    assert all(f.data == ref[k].data for k, f in window[2::2])  # the genuine, REPEATED
    after = [f for k, f in recs if k >= K1]
    assert after[0].status is FrameStatus.REPEATED and all(f.fresh for f in after[1:])


def test_spoof_value_ramp_and_lead() -> None:
    """``value`` sets the signal; ``offset_per_s`` ramps; ``counter_lead`` 2 is a skip."""
    recs = emulate(
        {
            "kind": "spoof",
            "node": "force",
            "message": "HandleForce",
            "signal": "force",
            "value": 10.0,
            **WINDOW,
        },
    )
    spoofed = [f for k, f in of(recs, "HandleForce") if K0 <= k < K1 and f.fresh][1::2]
    assert spoofed and all(f.signals["force"] == 10.0 for f in spoofed)
    recs = emulate(
        {
            "kind": "spoof",
            **ENC,
            "signal": "counts_l",
            "offset_per_s": 1000.0,
            "counter_lead": 2,
            **WINDOW,
        },
    )
    window = [f for k, f in of(recs, "EncoderData") if K0 <= k < K1]
    genuine, spoofed = window[0::2], window[1::2]
    assert all((f.status, f.lost) == (FrameStatus.SKIPPED, 1) for f in spoofed)
    assert all((f.status, f.lost) == (FrameStatus.SKIPPED, 13) for f in genuine[1:])
    ramp = [
        s.signals["counts_l"] - g.signals["counts_l"] for s, g in zip(spoofed, genuine, strict=True)
    ]
    assert ramp == [10 * i for i in range(10)]  # 1000 counts/s, a frame every 10 ms


def test_stuck_wheel_freezes_one_wheel(reference: list[Rx]) -> None:
    recs = of(emulate({"kind": "stuck_wheel", **ENC, "wheel": "left", **WINDOW}), "EncoderData")
    ref = dict(of(reference, "EncoderData"))
    held = ref[K0].signals["counts_l"]
    for k, f in recs:
        assert f.status is FrameStatus.OK
        assert f.signals["counts_r"] == ref[k].signals["counts_r"]
        want = held if K0 <= k < K1 else ref[k].signals["counts_l"]
        assert f.signals["counts_l"] == want, k
    assert ref[K1].signals["counts_l"] > held  # it did turn meanwhile


def test_glitch_adds_counts_to_one_frame(reference: list[Rx]) -> None:
    glitch = {"kind": "glitch", **ENC, "wheel": "right", "counts": 600}
    recs = of(emulate({**glitch, "start_s": K0 * H, "duration_s": 0.01}), "EncoderData")
    ref = dict(of(reference, "EncoderData"))
    for k, f in recs:
        extra = 600 if k == K0 else 0
        assert f.signals["counts_r"] == ref[k].signals["counts_r"] + extra, k
        assert f.signals["counts_l"] == ref[k].signals["counts_l"]
    both = of(emulate({"kind": "glitch", **ENC, "counts": -5, **WINDOW}), "EncoderData")
    for k, f in both:
        extra = -5 if K0 <= k < K1 else 0
        assert f.signals["counts_l"] == ref[k].signals["counts_l"] + extra, k


@pytest.mark.parametrize(
    ("fault", "problem"),
    [
        ("{kind: replay, node: encoder}", "needs 'after_s'"),
        ("{kind: replay, after_s: 0}", "> 0"),
        ("{kind: stuck_wheel, node: encoder}", "needs 'wheel'"),
        ("{kind: stuck_wheel, node: force, wheel: left}", "acts on EncoderData"),
        ("{kind: stuck_wheel, node: encoder, wheel: middle}", "must be one of"),
        ("{kind: glitch, node: encoder}", "needs 'counts'"),
        ("{kind: glitch, node: encoder, counts: 5, every: 2}", "'every' does not apply"),
        ("{kind: spoof, node: encoder, signal: counts_r, offset: 1}", "needs 'message'"),
        ("{kind: spoof, node: encoder, message: EncoderData, offset: 1}", "needs 'signal'"),
        ("{kind: spoof, node: encoder, message: EncoderData, signal: counts_r}", "'value'"),
        (
            "{kind: spoof, node: encoder, message: EncoderData, signal: counts_r, value: 1, "
            "offset: 1}",
            "'value', or 'offset'",
        ),
        (
            "{kind: spoof, node: brake, message: BrakeStatus, signal: mode, offset: 1}",
            "value table",
        ),
        (
            "{kind: spoof, node: encoder, message: EncoderData, signal: counts_r, value: 1, "
            "counter_lead: 15}",
            "<= 14",
        ),
        ("{kind: drop, counter_lead: 1}", "'counter_lead' does not apply"),
        ("{kind: drop, wheel: left}", "'wheel' does not apply"),
    ],
)
def test_bad_attack_spec_is_a_config_error(tmp_path: Path, fault: str, problem: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(f"start: [0, 0, 0]\ngoal: [1, 1, 0]\nfaults:\n  - {fault}\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(f)
    assert exc.value.key.startswith("faults[0]") and problem in exc.value.problem, str(exc.value)


def test_attack_specs_from_a_scenario_file(tmp_path: Path) -> None:
    f = tmp_path / "attacks.yaml"
    f.write_text(
        "start: [0, 0, 0]\ngoal: [1, 1, 0]\nfaults:\n"
        "  - {kind: replay, node: encoder, message: EncoderData, after_s: 1.0, start_s: 10}\n"
        "  - {kind: spoof, node: force, message: HandleForce, signal: force, value: 10.0}\n"
        "  - {kind: stuck_wheel, node: encoder, wheel: left, start_s: 5, duration_s: 4}\n"
        "  - {kind: glitch, node: encoder, wheel: right, counts: 600, duration_s: 0.01}\n"
    )
    faults = load_scenario(f).faults
    assert [x.kind for x in faults] == ["replay", "spoof", "stuck_wheel", "glitch"]
    assert faults[0].after_s == 1.0 and faults[1].value == 10.0 and faults[3].counts == 600
    assert all(isinstance(x, FaultSpec) for x in faults)
