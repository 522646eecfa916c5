"""Fault injection: every kind, classified by the PC's firmware_protocol.Receiver as the fault
intends, only in its window; fault specs validated like the rest of the scenario.

Each faulted run is compared with the same run without faults (the reference): the plant is
the same (no commands are sent, the brake node stays on Kc), so the frames differ only by
what the fault does. The walker has every node: the gyro (default) and a localiser (a fix
every 0.1 s).
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from testkit import PROTO, ROOT, port_pair

from firmware_protocol import Frame, FrameStatus, MessageCodec, Receiver
from walkerd.config import ConfigError, WalkerConfig, build
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.faults import FaultSpec, node_messages
from walkerd.sim.scenario import Scenario, load_scenario

H = 1e-3
K0, K1 = 300, 600  # the fault window [0.3 s, 0.6 s) in ticks
K_END = 999
WINDOW = {"start_s": K0 * H, "duration_s": (K1 - K0) * H}
NODES = ("encoder", "force", "brake", "imu", "localiser")
NODE_OF = {m: n for n in NODES for m in node_messages(n)}
FIX_PERIOD_S = 0.1


class Rec:
    """One received frame: tick, id, bytes, and the PC receiver's classification."""

    def __init__(self, k: int, frame_id: int, data: bytes, frame: Frame) -> None:
        self.k, self.frame_id, self.data, self.f = k, frame_id, data, frame

    @property
    def name(self) -> str | None:
        return self.f.name

    @property
    def status(self) -> FrameStatus:
        return self.f.status


def emulate(
    cfg: WalkerConfig, faults: list[dict] | tuple = (), seed: int = 0
) -> tuple[PlantEmulator, list[Rec]]:
    """Run 1 s (ticks 0..999) of a 10 N push with ``faults``; frames as received by a PC."""
    sc = build(
        Scenario,
        {
            "start": [0.0, 0.0, math.pi / 2],
            "goal": [0.0, 20.0, math.pi / 2],
            "force": {"profile": "paper", "f_p": 10.0},
            "sensors": {"seed": seed, "pose_fix": {"period_s": FIX_PERIOD_S}},
            "faults": list(faults),
        },
        "<test>",
    )
    rx = Receiver(PROTO, node="PC")
    out: list[Rec] = []
    with port_pair("faults") as (a, b):
        emu = PlantEmulator(a, sc, cfg)
        for k in range(K_END + 1):
            emu.advance_to(k * H)
            for fr in b.drain():
                out.append(
                    Rec(k, fr.frame_id, fr.data, rx.decode(fr.frame_id, fr.data, timestamp=k * H))
                )
    return emu, out


@pytest.fixture(scope="module")
def reference(cfg: WalkerConfig) -> tuple[PlantEmulator, list[Rec]]:
    return emulate(cfg)


def by_name(recs: list[Rec]) -> dict[str | None, list[Rec]]:
    out: dict[str | None, list[Rec]] = defaultdict(list)
    for r in recs:
        out[r.name].append(r)
    return out


def inside(k: int) -> bool:
    return K0 <= k < K1


def assert_clean_outside(recs: list[Rec], names: set[str], after: int = K1) -> None:
    """Frames of ``names`` before the window are OK, and from ``after`` on fresh."""
    for r in recs:
        if r.name in names and r.k < K0:
            assert r.status is FrameStatus.OK, (r.name, r.k, r.status)
        if r.name in names and r.k >= after:
            assert r.f.fresh, (r.name, r.k, r.status)


def test_reference_run_is_all_ok(reference) -> None:
    _, recs = reference
    assert recs and all(r.status is FrameStatus.OK for r in recs)


@pytest.mark.parametrize("node", [*NODES, "all"])
def test_silent(cfg, reference, node: str) -> None:
    emu, recs = emulate(cfg, [{"kind": "silent", "node": node, **WINDOW}])
    muted = set(node_messages(node))
    assert not [r for r in recs if r.name in muted and inside(r.k)]
    ref = by_name(reference[1])
    got = by_name(recs)
    for name, rs in ref.items():
        expected = [r.k for r in rs if not (name in muted and inside(r.k))]
        assert [r.k for r in got[name]] == expected, name
    # The counters stood still: every frame, also the first after the window, is OK.
    assert all(r.status is FrameStatus.OK for r in recs)
    assert np.array_equal(emu.trace()["y"], reference[0].trace()["y"])  # the plant is not


def test_drop_every_kth_frame_loses_no_distance(cfg, reference) -> None:
    _, recs = emulate(
        cfg, [{"kind": "drop", "node": "encoder", "message": "EncoderData", "every": 3, **WINDOW}]
    )
    ref = {r.k: r for r in by_name(reference[1])["EncoderData"]}
    got = by_name(recs)["EncoderData"]
    in_window = sorted(k for k in ref if inside(k))
    dropped = {k for i, k in enumerate(in_window, start=1) if i % 3 == 0}
    assert len(dropped) == 10 and {r.k for r in got} == set(ref) - dropped
    for r in got:
        assert r.data == ref[r.k].data  # same counts and counters: nothing lost
        lost = 1 if r.k - 10 in dropped else 0
        assert (r.status, r.f.lost) == (
            (FrameStatus.SKIPPED, 1) if lost else (FrameStatus.OK, 0)
        ), r.k
    # Other messages of the node untouched.
    assert [r.data for r in by_name(recs)["Heartbeat_ENCODER"]] == [
        r.data for r in by_name(reference[1])["Heartbeat_ENCODER"]
    ]


def test_drop_with_probability_follows_the_seeded_generator(cfg, reference) -> None:
    seed = 11
    _, recs = emulate(
        cfg,
        [
            {"kind": "silent", "node": "brake", "start_s": 0.9},
            {
                "kind": "drop",
                "node": "force",
                "message": "HandleForce",
                "probability": 0.5,
                **WINDOW,
            },
        ],
        seed=seed,
    )
    ref = sorted(r.k for r in by_name(reference[1])["HandleForce"])
    in_window = [k for k in ref if inside(k)]
    # The second fault (index 1) draws from default_rng([seed, 2]), one draw per frame.
    draws = np.random.default_rng([seed, 2]).random(len(in_window))
    dropped = {k for k, u in zip(in_window, draws, strict=True) if u < 0.5}
    assert 0 < len(dropped) < len(in_window)
    assert [r.k for r in by_name(recs)["HandleForce"]] == [k for k in ref if k not in dropped]


def test_freeze_holds_values_with_fresh_counters(cfg, reference) -> None:
    _, recs = emulate(
        cfg, [{"kind": "freeze", "node": "encoder", "message": "EncoderData", **WINDOW}]
    )
    ref = {r.k: r for r in by_name(reference[1])["EncoderData"]}
    last_before = ref[max(k for k in ref if k < K0)].f.signals
    got = by_name(recs)["EncoderData"]
    assert [r.k for r in got] == sorted(ref)
    assert all(r.status is FrameStatus.OK for r in got)
    for r in got:
        if inside(r.k):
            assert r.f.signals == last_before
            assert r.f.signals != ref[r.k].f.signals  # the walker did move
        else:
            assert r.data == ref[r.k].data  # counts accumulated, counters in step


@pytest.mark.parametrize("duplicate", [False, True])
def test_repeat_counter(cfg, reference, duplicate: bool) -> None:
    spec = {"kind": "repeat_counter", "node": "force", "message": "HandleForce", **WINDOW}
    if duplicate:
        spec["duplicate"] = True
    _, recs = emulate(cfg, [spec])
    got = by_name(recs)["HandleForce"]
    ref = by_name(reference[1])["HandleForce"]
    win = [r for r in got if inside(r.k)]
    if duplicate:
        assert len(win) == 2 * len([r for r in ref if inside(r.k)])
        assert [r.status for r in win] == [FrameStatus.OK, FrameStatus.REPEATED] * (len(win) // 2)
        assert all(a.data == b.data for a, b in zip(win[::2], win[1::2], strict=True))
    else:
        assert win and all(r.status is FrameStatus.REPEATED for r in win)
        before = [r for r in got if r.k < K0][-1]
        assert {r.f.counter for r in win} == {before.f.counter}
    assert_clean_outside(got, {"HandleForce"})
    assert next(r for r in got if r.k >= K1).status is FrameStatus.OK


def test_skip_counter(cfg) -> None:
    _, recs = emulate(cfg, [{"kind": "skip_counter", "node": "brake", "extra": 3, **WINDOW}])
    for name in node_messages("brake"):
        got = by_name(recs)[name]
        win = [r for r in got if inside(r.k)]
        assert win and all((r.status, r.f.lost) == (FrameStatus.SKIPPED, 3) for r in win)
        assert all(r.status is FrameStatus.OK for r in got if not inside(r.k))


def test_corrupt_crc_every_second_frame(cfg, reference) -> None:
    _, recs = emulate(
        cfg,
        [
            {
                "kind": "corrupt_crc",
                "node": "brake",
                "message": "BrakeStatus",
                "every": 2,
                "xor": 0x21,
                **WINDOW,
            }
        ],
    )
    ref = {r.k: r for r in by_name(reference[1])["BrakeStatus"]}
    got = by_name(recs)["BrakeStatus"]
    assert [r.k for r in got] == sorted(ref)
    n = 0
    for r in got:
        if inside(r.k):
            n += 1
            if n % 2 == 0:
                assert r.status is FrameStatus.CRC_ERROR
                assert r.data[0] ^ ref[r.k].data[0] == 0x21 and r.data[1:] == ref[r.k].data[1:]
            else:
                assert r.data == ref[r.k].data and r.f.fresh
        else:
            assert r.data == ref[r.k].data
    assert n == 15
    assert_clean_outside(got, {"BrakeStatus"})


@pytest.mark.parametrize("dlc", [None, 8, 0])
def test_wrong_dlc(cfg, dlc: int | None) -> None:
    spec = {"kind": "wrong_dlc", "node": "all", **WINDOW}
    if dlc is not None:
        spec["dlc"] = dlc
    _, recs = emulate(cfg, [spec])
    for r in recs:
        m = PROTO.message(r.frame_id)
        want = m.length - 1 if dlc is None else dlc
        if inside(r.k) and want != m.length:
            assert r.status is FrameStatus.WRONG_LENGTH and len(r.data) == want, r.name
        elif r.k < K0 or r.k >= K1 + 10 or want == m.length:
            assert r.f.fresh and len(r.data) == m.length, (r.name, r.k)
    assert any(r.status is FrameStatus.WRONG_LENGTH for r in recs)


def test_out_of_range_default_signals(cfg) -> None:
    _, recs = emulate(cfg, [{"kind": "out_of_range", "node": "all", **WINDOW}])
    expected = {
        "EncoderData": "e2e_counter",
        "HandleForce": "force",
        "BrakeStatus": "mode",
        "ImuData": "yaw_rate",
        "PoseFix": "x",
        "Heartbeat_ENCODER": "node_id",
        "Heartbeat_FORCE": "node_id",
        "Heartbeat_BRAKE": "node_id",
        "Heartbeat_IMU": "node_id",
        "Heartbeat_LOCALISER": "node_id",
    }
    for name, rs in by_name(recs).items():
        win = [r for r in rs if inside(r.k)]
        assert win and all(r.status is FrameStatus.OUT_OF_RANGE for r in win), name
        assert {r.f.detail for r in win} == {expected[name]}
        assert_clean_outside(rs, {name})
    enc = [r for r in by_name(recs)["EncoderData"] if inside(r.k)]
    assert {r.data[1] & 0x0F for r in enc} == {15}


def test_out_of_range_named_signal(cfg) -> None:
    _, recs = emulate(cfg, [{"kind": "out_of_range", "node": "force", "signal": "force", **WINDOW}])
    sig = PROTO.message("HandleForce").signal("force")
    got = by_name(recs)
    win = [r for r in got["HandleForce"] if inside(r.k)]
    raw = {int.from_bytes(r.data[2:4], "little", signed=True) for r in win}
    assert raw == {sig.raw_max + 1} and {r.f.detail for r in win} == {"force"}
    # The heartbeat has no 'force' signal: unaffected.
    assert all(r.status is FrameStatus.OK for r in got["Heartbeat_FORCE"])


def test_nan_as_raw_pattern(cfg, reference) -> None:
    _, recs = emulate(cfg, [{"kind": "nan", "node": "all", **WINDOW}])
    got, ref = by_name(recs), by_name(reference[1])
    force = [r for r in got["HandleForce"] if inside(r.k)]
    assert all((r.status, r.f.detail) == (FrameStatus.OUT_OF_RANGE, "force") for r in force)
    assert {int.from_bytes(r.data[2:4], "little", signed=True) for r in force} == {-32768}
    assert {(r.data[1] >> 4) & 1 for r in force} == {0}  # valid bit 0
    brake = [r for r in got["BrakeStatus"] if inside(r.k)]
    assert all((r.status, r.f.detail) == (FrameStatus.OUT_OF_RANGE, "torque_r") for r in brake)
    enc = [r for r in got["EncoderData"] if inside(r.k)]
    held = [r for r in ref["EncoderData"] if r.k < K0][-1].f.signals
    for r in enc:
        assert r.status is FrameStatus.OK
        assert (r.f.signals["fault_r"], r.f.signals["fault_l"]) == (1, 1)
        assert (r.f.signals["counts_r"], r.f.signals["counts_l"]) == (
            held["counts_r"],
            held["counts_l"],
        )
    imu = [r for r in got["ImuData"] if inside(r.k)]
    assert imu and all(
        (r.status, r.f.detail) == (FrameStatus.OUT_OF_RANGE, "yaw_rate") for r in imu
    )
    assert {int.from_bytes(r.data[2:4], "little", signed=True) for r in imu} == {-32768}
    assert {(r.data[1] >> 4) & 1 for r in imu} == {0}  # valid bit 0
    fix = [r for r in got["PoseFix"] if inside(r.k)]
    assert len(fix) == 3 and all(
        (r.status, r.f.detail) == (FrameStatus.OUT_OF_RANGE, "x") for r in fix
    )
    codec = MessageCodec(PROTO.message("PoseFix"))
    for r in fix:  # x, y, theta: the most negative raw pattern of their width
        raw = int.from_bytes(r.data, "little")
        for s in ("x", "y", "theta"):
            sig = PROTO.message("PoseFix").signal(s)
            assert (raw >> sig.start) & ((1 << sig.length) - 1) == 1 << (sig.length - 1), s
    assert codec.decode(fix[0].data)[1] == "x"
    for name in (m for m in NODE_OF if m.startswith("Heartbeat_")):
        assert [r.data for r in got[name]] == [r.data for r in ref[name]]
    for name in ("HandleForce", "BrakeStatus", "EncoderData", "ImuData", "PoseFix"):
        assert_clean_outside(got[name], {name})
        assert [r.data for r in got[name] if r.k >= K1 + 20] == [
            r.data for r in ref[name] if r.k >= K1 + 20
        ]


@pytest.mark.parametrize(
    ("node", "message", "signal"),
    [("force", "HandleForce", "force"), ("imu", "ImuData", "yaw_rate")],
)
def test_nan_as_flag(cfg, node: str, message: str, signal: str) -> None:
    _, recs = emulate(cfg, [{"kind": "nan", "node": node, "nan_as": "flag", **WINDOW}])
    win = [r for r in by_name(recs)[message] if inside(r.k)]
    assert win and all(r.status is FrameStatus.OK for r in win)
    assert {(r.f.signals["valid"], r.f.signals[signal]) for r in win} == {(0, 0.0)}


# -- the gyro and the localiser: lost, corrupt, stuck -----------------------------------------


@pytest.mark.parametrize("message", ["ImuData", "PoseFix"])
def test_sensor_lost_on_the_bus(cfg, reference, message: str) -> None:
    """``drop`` every second frame: the next one arrives SKIPPED (one lost), with the
    reference's bytes; ``silent``: nothing in the window, then OK (counters stood still)."""
    node = NODE_OF[message]
    _, recs = emulate(
        cfg, [{"kind": "drop", "node": node, "message": message, "every": 2, **WINDOW}]
    )
    ref = {r.k: r for r in by_name(reference[1])[message]}
    in_window = sorted(k for k in ref if inside(k))
    dropped = set(in_window[1::2])
    got = by_name(recs)[message]
    assert dropped and {r.k for r in got} == set(ref) - dropped
    period = round((FIX_PERIOD_S if message == "PoseFix" else 0.01) / H)
    for r in got:
        assert r.data == ref[r.k].data
        lost = int(r.k - period in dropped)
        assert (r.status, r.f.lost) == ((FrameStatus.SKIPPED, 1) if lost else (FrameStatus.OK, 0))
    _, recs = emulate(cfg, [{"kind": "silent", "node": node, **WINDOW}])
    got = by_name(recs)[message]
    assert [r.k for r in got] == [k for k in sorted(ref) if not inside(k)]
    assert all(r.status is FrameStatus.OK for r in got)


@pytest.mark.parametrize("message", ["ImuData", "PoseFix"])
def test_sensor_corrupt_crc(cfg, reference, message: str) -> None:
    node = NODE_OF[message]
    _, recs = emulate(cfg, [{"kind": "corrupt_crc", "node": node, "message": message, **WINDOW}])
    ref = {r.k: r for r in by_name(reference[1])[message]}
    got = by_name(recs)[message]
    assert [r.k for r in got] == sorted(ref)
    bad = [r for r in got if inside(r.k)]
    assert bad and all(r.status is FrameStatus.CRC_ERROR and not r.f.signals for r in bad)
    assert all(
        r.data[0] ^ ref[r.k].data[0] == 0xFF and r.data[1:] == ref[r.k].data[1:] for r in bad
    )
    first = next(r for r in got if r.k >= K1)  # the counter advanced under the bad CRCs
    lost = len(bad) % 15  # the ImuData's 30 are two whole counter cycles: OK again
    assert (first.status, first.f.lost) == (
        (FrameStatus.SKIPPED, lost) if lost else (FrameStatus.OK, 0)
    )
    assert_clean_outside(got, {message}, after=K1)


@pytest.mark.parametrize("message", ["ImuData", "PoseFix"])
def test_sensor_stuck(cfg, reference, message: str) -> None:
    """``freeze``: a stuck gyro (one rate) or localiser (one pose), OK frames, fresh
    counters; after the window the reference's frames again."""
    node = NODE_OF[message]
    _, recs = emulate(cfg, [{"kind": "freeze", "node": node, "message": message, **WINDOW}])
    ref = {r.k: r for r in by_name(reference[1])[message]}
    held = ref[max(k for k in ref if k < K0)].f.signals
    got = by_name(recs)[message]
    assert [r.k for r in got] == sorted(ref) and all(r.status is FrameStatus.OK for r in got)
    for r in got:
        if inside(r.k):
            assert r.f.signals == held and r.f.signals != ref[r.k].f.signals  # noise moves on
        else:
            assert r.data == ref[r.k].data


def test_faults_on_a_node_not_fitted_do_nothing(cfg) -> None:
    """Without ``sensors.gyro`` and ``sensors.pose_fix`` no gyro or localiser frame is sent,
    faulted or not; the other nodes' frames are those of a fitted walker."""
    faults = [
        {"kind": k, "node": n, **WINDOW}
        for k in ("skip_counter", "corrupt_crc")
        for n in ("imu", "localiser")
    ]
    sc = build(
        Scenario,
        {
            "start": [0.0, 0.0, math.pi / 2],
            "goal": [0.0, 20.0, math.pi / 2],
            "force": {"profile": "paper", "f_p": 10.0},
            "sensors": {"gyro": None},
            "faults": faults,
        },
        "<test>",
    )
    with port_pair("faults") as (a, b):
        emu = PlantEmulator(a, sc, cfg)
        ids = set()
        for k in range(K_END + 1):
            emu.advance_to(k * H)
            ids |= {fr.frame_id for fr in b.drain()}
    assert ids == {
        PROTO.message(m).frame_id for n in ("encoder", "force", "brake") for m in node_messages(n)
    }


def test_delay_holds_frames_back_in_order(cfg, reference) -> None:
    emu, recs = emulate(cfg, [{"kind": "delay", "node": "force", "delay_s": 0.03, **WINDOW}])
    got, ref = by_name(recs), by_name(reference[1])
    assert all(r.status is FrameStatus.OK for r in recs)
    for name in ("HandleForce", "Heartbeat_FORCE"):
        assert [r.data for r in got[name]] == [r.data for r in ref[name]]
        last_in = max(r.k for r in ref[name] if inside(r.k))
        for a, b in zip(got[name], ref[name], strict=True):
            if b.k < K0:
                assert a.k == b.k
            elif inside(b.k):
                assert a.k == b.k + 30
            else:  # queued behind the delayed ones (a transmit FIFO)
                assert a.k == max(b.k, last_in + 30)
    for name in node_messages("encoder") + node_messages("brake"):
        assert [(r.k, r.data) for r in got[name]] == [(r.k, r.data) for r in ref[name]]
    assert np.array_equal(emu.trace()["x"], reference[0].trace()["x"])


@pytest.mark.parametrize(("rate", "per_tick"), [(2000.0, {2}), (500.0, {0, 1})])
def test_flood_unknown_ids(cfg, reference, rate: float, per_tick: set[int]) -> None:
    _, recs = emulate(cfg, [{"kind": "flood", "rate_hz": rate, "flood_id": 0x6AB, **WINDOW}])
    flood = [r for r in recs if r.frame_id == 0x6AB]
    assert len(flood) == round(rate * (K1 - K0) * H)
    assert all(r.status is FrameStatus.UNKNOWN_ID and inside(r.k) for r in flood)
    assert {sum(1 for r in flood if r.k == k) for k in range(K0, K1)} == per_tick
    rest = [(r.k, r.data) for r in recs if r.frame_id != 0x6AB]
    assert rest == [(r.k, r.data) for r in reference[1]]


# -- specs -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fault", "key", "problem"),
    [
        ("{kind: gremlins}", "faults[0].kind", "must be one of"),
        ("{node: force}", "faults[0]", "kind"),
        ("{kind: drop, extra: 2}", "faults[0]", "'extra' does not apply to a drop fault"),
        ("{kind: freeze, every: 2}", "faults[0]", "'every' does not apply"),
        ("{kind: delay}", "faults[0]", "needs 'delay_s'"),
        ("{kind: flood}", "faults[0]", "needs 'rate_hz'"),
        ("{kind: flood, rate_hz: 10, flood_id: 0x110}", "faults[0]", "EncoderData"),
        ("{kind: drop, node: force, message: EncoderData}", "faults[0]", "not sent by node"),
        ("{kind: out_of_range, node: encoder, signal: counts_r}", "faults[0]", "no raw value"),
        ("{kind: drop, every: 0}", "faults[0].every", ">= 1"),
        ("{kind: skip_counter, extra: 14}", "faults[0].extra", "<= 13"),
        ("{kind: silent, node: wheel}", "faults[0].node", "must be one of"),
        ("{kind: nan, nan_as: zero}", "faults[0].nan_as", "must be one of"),
        ("{kind: drop, probability: 0}", "faults[0].probability", "> 0"),
        ("{kind: silent, duration_s: 0}", "faults[0].duration_s", "> 0"),
        ("{kind: wrong_dlc, dlc: 9}", "faults[0].dlc", "<= 8"),
    ],
)
def test_bad_fault_spec_is_a_config_error(
    tmp_path: Path, fault: str, key: str, problem: str
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(f"start: [0, 0, 0]\ngoal: [1, 1, 0]\nfaults:\n  - {fault}\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(f)
    assert exc.value.key == key and problem in exc.value.problem, str(exc.value)


def test_example_fault_scenarios_load() -> None:
    files = sorted((ROOT / "scenarios/faults").glob("*.yaml"))
    assert len(files) >= 4
    kinds = set()
    for f in files:
        sc = load_scenario(f)
        assert all(isinstance(x, FaultSpec) for x in sc.faults)
        kinds |= {x.kind for x in sc.faults}
    assert kinds == {
        "silent",
        "drop",
        "freeze",
        "out_of_range",
        "nan",
        "corrupt_crc",
        "delay",
        "repeat_counter",
        "skip_counter",
        "wrong_dlc",
        "flood",
    }
    assert load_scenario(ROOT / "scenarios/s-shape.yaml").faults == ()


def test_node_messages_come_from_the_dbc() -> None:
    assert node_messages("encoder") == ("EncoderData", "Heartbeat_ENCODER")
    assert node_messages("force") == ("HandleForce", "Heartbeat_FORCE")
    assert node_messages("brake") == ("BrakeStatus", "Heartbeat_BRAKE")
    assert node_messages("imu") == ("ImuData", "Heartbeat_IMU")
    assert node_messages("localiser") == ("PoseFix", "Heartbeat_LOCALISER")
    assert set(node_messages("all")) == set(NODE_OF)
