"""walker-monitor: an emulator-made log played onto a virtual bus, counted, recorded."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import can
import can.interfaces.virtual as virtual
import pytest
from testkit import PROTO

from walkerd.cli.walker_monitor import main
from walkerd.rig.capture import STAND_S
from walkerd.tuning.logs import read_log
from walkerd.tuning.monitor import BusMonitor

from .conftest import Walk

T_END = STAND_S + 5.0  # 5 s into the walk (the walker stood STAND_S before: STANDBY then)


def test_rates_heartbeats_and_status_from_log_times(walk: Walk) -> None:
    mon = BusMonitor(PROTO)
    frames = [f for f in read_log(walk.log).frames if f.t < T_END]
    for f in frames:
        mon.feed(f.t, f.frame_id, f.data)
    snap = mon.snapshot(frames[-1].t)
    m = snap["messages"]
    for name in ("EncoderData", "HandleForce", "BrakeCommand"):
        assert m[name]["rate_hz"] == pytest.approx(100.0, rel=0.02)
        assert m[name]["nominal_hz"] == pytest.approx(100.0)
    assert m["BrakeStatus"]["rate_hz"] == pytest.approx(50.0, rel=0.03)
    assert snap["e2e_errors"] == 0 and m["EncoderData"]["lost"] == 0
    assert all(snap["nodes"][n]["alive"] for n in ("PC", "ENCODER", "FORCE", "BRAKE"))
    assert not snap["nodes"]["HMI"]["alive"]
    assert snap["walkerd"]["mode"] == "GUIDING"
    # A corrupted frame, a skipped counter, an unknown id.
    last_enc = next(f for f in reversed(frames) if f.frame_id == 0x110)
    mon.feed(T_END, 0x110, bytes([last_enc.data[0] ^ 0xFF]) + last_enc.data[1:])
    mon.feed(T_END + 0.001, 0x7FF, b"\x01")
    snap = mon.snapshot(T_END + 0.01)
    assert snap["e2e_errors"] == 1 and snap["messages"]["EncoderData"]["statuses"]["crc_error"] == 1
    assert snap["unknown_ids"] == {"0x7FF": 1}
    assert snap["nodes"]["ENCODER"]["alive"]
    assert not mon.snapshot(T_END + 1.0)["nodes"]["ENCODER"]["alive"]  # 1 s without a heartbeat


def test_live_on_a_virtual_bus_with_record(
    walk: Walk, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = [f for f in read_log(walk.log).frames if f.t < 3.0]
    channel = "walker-monitor-test"

    def play() -> None:
        deadline = time.monotonic() + 5.0  # wait until the monitor has opened its bus
        while not virtual.channels.get(channel) and time.monotonic() < deadline:
            time.sleep(0.01)
        bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        for f in frames:
            bus.send(can.Message(arbitration_id=f.frame_id, data=f.data, is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x1ABCDE, data=b"\x00", is_extended_id=True))
        bus.shutdown()

    th = threading.Thread(target=play)
    th.start()
    rec = tmp_path / "mon.log"
    code = main(
        [
            "--interface",
            "virtual",
            "--channel",
            channel,
            "--duration",
            "2.0",
            "--record",
            str(rec),
            "--json",
        ]
    )
    th.join()
    snap = json.loads(capsys.readouterr().out)
    assert code == 0
    assert snap["frames"] == snap["recorded"] == len(frames) + 1
    counts = {
        n: sum(1 for f in frames if f.frame_id == PROTO.message(n).frame_id)
        for n in snap["messages"]
    }
    assert {n: m["count"] for n, m in snap["messages"].items()} == counts
    assert snap["e2e_errors"] == 0 and snap["unknown_ids"] == {"0x1ABCDE": 1}
    back = read_log(rec)
    assert [(f.frame_id, f.data) for f in back.frames] == [(f.frame_id, f.data) for f in frames]
    assert back.unknown_ids == {0x1ABCDE: 1}


def test_unavailable_bus_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["--interface", "udp_multicast", "--channel", "x", "--duration", "0.1"])
    err = capsys.readouterr().err
    assert code == 2 and "not allowed" in err and err.count("\n") == 1


def test_bad_record_suffix_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        [
            "--interface",
            "virtual",
            "--channel",
            "m2",
            "--duration",
            "0.1",
            "--record",
            str(tmp_path / "x.pcap"),
        ]
    )
    assert code == 2 and "unknown CAN log suffix" in capsys.readouterr().err
