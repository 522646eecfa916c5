"""walkerd as in production, over real SocketCAN, against the plant emulator.

Separate processes on vcan0: ``walkerd run --bus-interface socketcan`` (the daemon, with a
stand-in for systemd's notification socket), ``walker-plant`` (the walker and its encoder,
force and brake nodes), ``candump`` (can-utils, recording the bus) and this test, which
watches the bus with its own socket and decodes everything with the project's protocol
(firmware_protocol). Timing bounds are loose on purpose: in the tools/vcan_vm guest
everything runs some 30x slower than on the host. What is tested is behaviour.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import signal
import socket
import struct
import subprocess
import time
from pathlib import Path

import can
import pytest
from socketcan_harness import (
    SLOW_GUEST,
    BusWatch,
    NotifySocket,
    Proc,
    need_binaries,
    plant,
    write_config,
)

from firmware_protocol import FrameStatus, Receiver, load

REPO = Path(__file__).resolve().parents[2]
START = [0.0, 0.0, math.pi / 2]  # the scenario's start and goal
GOAL = [6.0, 6.0, math.pi / 2]
UP_S = 180.0  # bound for a process to start (imports over 9p under TCG are slow)
PC_SENT = ("BrakeCommand", "ControllerStatus", "Heartbeat_PC")
PLANT_SENT = (
    "EncoderData",
    "HandleForce",
    "BrakeStatus",
    "Heartbeat_ENCODER",
    "Heartbeat_FORCE",
    "Heartbeat_BRAKE",
)


@pytest.fixture
def bins() -> dict[str, str]:
    return need_binaries("walkerd", "walker-plant")


def walkerd(
    bins: dict[str, str], cfg: Path, vcan: str, log: Path, notify: NotifySocket | None = None
) -> Proc:
    env = {"NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": "2000000"} if notify else {}
    p = Proc(
        [
            bins["walkerd"],
            "run",
            "--config",
            str(cfg),
            "--bus-interface",
            "socketcan",
            "--bus-channel",
            vcan,
        ],
        log,
        env,
    )
    p.wait_event(lambda e: e.get("event") == "start", UP_S, "walkerd's start line")
    return p


def plant_summary(p: Proc) -> dict:
    for line in reversed(p.lines):
        if line.startswith("{") and "final_pose" in line:
            return json.loads(line)
    pytest.fail(f"walker-plant printed no summary; log: {p.log}")


def config(tmp_path: Path, **daemon: object) -> Path:
    return write_config(
        tmp_path / "walkerd.yaml",
        start_pose=START,
        goal=GOAL,
        control_socket=str(tmp_path / "control.sock"),
        **daemon,
    )


def status(bins: dict[str, str], tmp_path: Path) -> dict:
    r = subprocess.run(
        [bins["walkerd"], "status", "--socket", str(tmp_path / "control.sock")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_walk_reaches_the_goal(
    bins, vcan, candump, bus_watch: BusWatch, tmp_path: Path, artifacts: Path
) -> None:
    cfg = config(tmp_path)
    notify = NotifySocket(tmp_path / "notify.sock")
    dump = candump("walk.log")
    d = walkerd(bins, cfg, vcan, artifacts / "walkerd.log", notify)
    t_plant = time.monotonic()
    p = plant(bins, cfg, vcan, artifacts / "plant.log", duration=200)
    guiding = d.mode_event("GUIDING", UP_S)
    # Under TCG (SLOW_GUEST) a tick now takes some 50 ms of CPU (the pose estimator of issue
    # 10 in pure Python, some 100x slower there than on the host): beyond the brake node's
    # 50 ms command timeout, the brake node falls back to Kc tick after tick and the walk
    # cannot be guided to its goal in the time (issue 13's tick budget must bring it back).
    # There: 30 s of guidance over real SocketCAN, then a clean stop. The walk to the goal
    # and its accuracy are asserted on the host (tests/daemon/test_walk.py) and below on a
    # host whose kernel has vcan.
    reached = None
    if SLOW_GUEST:
        time.sleep(30.0)
    else:
        reached = d.mode_event("REACHED", 150, start=d.events.index(guiding))
        time.sleep(2.0)  # the walker comes to rest on Kc
    assert p.stop(signal.SIGTERM) == 0
    assert d.stop(signal.SIGTERM) == 0
    notify.close()
    summary = plant_summary(p)
    logged = dump.stop()

    x, y, theta = summary["final_pose"]
    if reached is None:  # guided over the bus: it moved on from the start towards the goal
        assert math.dist((x, y), START[:2]) > 0.5, summary
        assert math.dist((x, y), GOAL[:2]) < math.dist(START[:2], GOAL[:2]), summary
    else:
        # The plant: across the goal line (y = 6), towards the goal.
        assert summary["reached"] and summary["reached_at_s"] is not None, summary
        assert abs(x - GOAL[0]) < 2.0 and GOAL[1] <= y < GOAL[1] + 1.0, summary
        assert abs(theta - GOAL[2]) < 1.5, summary
        # The daemon: GUIDING, then REACHED; a clean exit on SIGTERM.
        assert reached["reason"] == "GOAL_REACHED"
    assert any(e.get("event") == "exit" and e.get("signal") == "SIGTERM" for e in d.events)
    # sd_notify as systemd would see it: READY after the first frames, watchdog pings,
    # STOPPING at the end.
    ready = notify.first("READY=1")
    assert ready is not None and ready > t_plant
    assert sum(m == "WATCHDOG=1" for _, m in notify.messages) >= 3
    assert notify.messages[-1][1].startswith(("STOPPING=1", "STATUS=stopping"))
    assert notify.first("STOPPING=1") is not None

    # The candump recording decodes with the protocol: only its ids, no corrupt frame, no
    # lost or repeated one, and the walk is in it.
    rx = Receiver(load(), node="PC")
    decoded = [
        rx.decode(f.can_id, f.data, f.timestamp, f.is_extended_id)
        for f in logged
        if not f.is_error_frame
    ]
    bad = [(f.name, f.status.name) for f in decoded if f.status is not FrameStatus.OK]
    assert not bad, bad[:10]
    names = {f.name for f in decoded}
    assert set(PC_SENT) | set(PLANT_SENT) <= names
    modes = [f.signals["mode"] for f in decoded if f.name == "ControllerStatus"]
    enum = load().enum("ControllerStatus", "mode")
    assert enum.GUIDING in modes
    if reached is not None:
        assert enum.REACHED in modes
        assert modes.index(enum.GUIDING) < len(modes) - 1 - modes[::-1].index(enum.REACHED)
    brake = [f.signals for f in decoded if f.name == "BrakeCommand"]
    bmode = load().enum("BrakeCommand", "mode")
    assert any(b["mode"] == bmode.GUIDE for b in brake)
    assert all(0.0 <= b["K_r"] <= 5.0 and 0.0 <= b["K_l"] <= 5.0 for b in brake)
    assert brake[-1]["mode"] == bmode.DAMP  # shutdown: Kc
    assert (round(brake[-1]["K_r"], 4), round(brake[-1]["K_l"], 4)) == (0.08, 0.08)


def test_sigkill_leaves_the_brake_on_kc_and_a_restart_resumes(
    bins, vcan, candump, bus_watch: BusWatch, tmp_path: Path, artifacts: Path
) -> None:
    cfg = config(tmp_path)
    candump("kill-restart.log")
    d = walkerd(bins, cfg, vcan, artifacts / "walkerd-1.log")
    p = plant(bins, cfg, vcan, artifacts / "plant.log", duration=400)
    d.mode_event("GUIDING", UP_S)
    bus_watch.wait(
        lambda s: s.name == "BrakeStatus" and s.signals["fallback_active"] == 0,
        60,
        "BrakeStatus following the daemon",
    )

    t_kill = time.monotonic()
    assert d.stop(signal.SIGKILL) == -signal.SIGKILL
    fb = bus_watch.wait(
        lambda s: s.name == "BrakeStatus" and s.signals["fallback_active"] == 1,
        30,
        "the brake node's fallback",
        since=t_kill,
    )
    last_cmd = max(s.t for s in bus_watch.frames("BrakeCommand"))
    reason = load().enum("BrakeStatus", "fallback_reason")
    mode = load().enum("BrakeStatus", "mode")
    assert fb.signals["fallback_reason"] == reason.COMMAND_TIMEOUT
    assert fb.signals["mode"] == mode.DAMP
    # Nominally 50 ms (timeout) + 20 ms (status period) after the last command; loose here.
    assert fb.t - last_cmd < 2.0, f"fallback {fb.t - last_cmd:.2f} s after the last command"
    time.sleep(1.0)
    outage = bus_watch.frames("BrakeStatus", since=fb.t)
    assert outage and all(s.signals["fallback_active"] == 1 for s in outage)
    assert not bus_watch.frames("BrakeCommand", since=last_cmd + 1e-6)

    t_restart = time.monotonic()
    d2 = walkerd(bins, cfg, vcan, artifacts / "walkerd-2.log")
    back = bus_watch.wait(
        lambda s: s.name == "BrakeStatus" and s.signals["fallback_active"] == 0,
        UP_S,
        "the brake node following the restarted daemon",
        since=t_restart,
    )
    assert bus_watch.frames("BrakeCommand", since=t_restart)
    d2.wait_event(
        lambda e: e.get("event") == "mode" and e.get("to") in ("GUIDING", "STANDBY"),
        60,
        "the restarted daemon out of STARTING",
    )
    st = status(bins, tmp_path)
    # (In the guest a slow tick now and then still trips the brake node's 50 ms timeout,
    # so the mode may be FAULT for a moment: only STARTING would mean it did not resume.)
    assert st["mode"] != "STARTING" and st["goal"] == GOAL and st["ticks"] > 0, st
    assert d2.stop(signal.SIGTERM) == 0
    p.stop(signal.SIGTERM)
    summary = plant_summary(p)
    assert summary["brake_fallback_s"] >= 0.05  # the outage, at least
    print(
        f"fallback {fb.t - last_cmd:.3f} s after the last command; brake node back "
        f"{back.t - t_restart:.1f} s after the restart"
    )


# --- the daemon's kernel receive filters -------------------------------------------------

SYS_PIDFD_GETFD = 438
SOL_CAN_RAW, CAN_RAW_FILTER, CAN_EFF_FLAG = 101, 1, 0x80000000


def can_filters_of(pid: int) -> list[list[tuple[int, int]]]:
    """CAN_RAW_FILTER of every CAN socket of process ``pid`` (pidfd_getfd, root)."""
    libc = ctypes.CDLL(None, use_errno=True)
    pidfd = os.pidfd_open(pid)
    out = []
    try:
        for name in os.listdir(f"/proc/{pid}/fd"):
            if not os.readlink(f"/proc/{pid}/fd/{name}").startswith("socket:"):
                continue
            fd = libc.syscall(SYS_PIDFD_GETFD, pidfd, int(name), 0)
            if fd < 0:
                pytest.fail(f"pidfd_getfd: {os.strerror(ctypes.get_errno())}")
            sock = socket.socket(fileno=fd)
            try:
                if sock.family != socket.AF_CAN:
                    continue
                raw = sock.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, 1024)  # Python's limit
                out.append([struct.unpack_from("=II", raw, i) for i in range(0, len(raw), 8)])
            finally:
                sock.close()
    finally:
        os.close(pidfd)
    return out


def test_the_daemon_s_kernel_filters_admit_only_the_protocol(
    bins, vcan, tmp_path: Path, artifacts: Path
) -> None:
    d = walkerd(bins, config(tmp_path), vcan, artifacts / "walkerd.log")
    try:
        filters = can_filters_of(d.proc.pid)
        assert len(filters) == 1, filters  # one CAN socket
        ids = {m.frame_id for m in load().messages}
        assert {cid for cid, _ in filters[0]} == ids
        assert all(mask == CAN_EFF_FLAG | 0x7FF for _, mask in filters[0])
        # Every other standard id, and the protocol's ids as extended frames: none reaches
        # the daemon (its receiver counts unknown ids).
        with can.Bus(interface="socketcan", channel=vcan, ignore_config=True) as tx:
            for cid in range(0x800):
                if cid not in ids:
                    tx.send(
                        can.Message(arbitration_id=cid, data=b"\0", is_extended_id=False),
                        timeout=1.0,
                    )
            for cid in ids:
                tx.send(
                    can.Message(arbitration_id=cid, data=b"\0", is_extended_id=True), timeout=1.0
                )
        time.sleep(2.0)
        st = status(bins, tmp_path)
        assert st["frames"]["unknown_id"]["received"] == 0, st["frames"]
    finally:
        assert d.stop(signal.SIGTERM) == 0


# --- error frames and bus-off -------------------------------------------------------------

CAN_ERR_FRAMES = (
    "20000004#0010000000000000",  # controller problem: TX error passive
    "20000040#0000000000000000",  # bus-off
    "20000100#0000000000000000",
)  # controller restarted


def health_lines(d: Proc, start: int = 0) -> list[dict]:
    return [e for e in d.events[start:] if e.get("event") == "health"]


def test_error_frames_and_bus_off(
    bins, vcan, candump, bus_watch: BusWatch, tmp_path: Path, artifacts: Path
) -> None:
    """Error frames are real SocketCAN error frames here: vcan loops back those sent from
    user space (test_vcan_basics shows it), so they are injected with can-utils' cansend.
    vcan has no controller and cannot go bus-off: the link going down and up stands in for
    it (sends fail with ENETDOWN, nothing is received, then the bus comes back)."""
    dump = candump("errors.log", errors=True)
    d = walkerd(bins, config(tmp_path), vcan, artifacts / "walkerd.log")
    p = plant(bins, config(tmp_path), vcan, artifacts / "plant.log", duration=400)
    d.wait_event(
        lambda e: e.get("event") == "mode" and e.get("to") in ("GUIDING", "STANDBY"),
        UP_S,
        "the daemon out of STARTING",
    )
    mark = len(d.events)
    for frame in CAN_ERR_FRAMES:
        subprocess.run(["cansend", vcan, frame], check=True)
    h = d.wait_event(
        lambda e: e.get("event") == "health" and e.get("error_frames", 0) >= 3,
        30,
        "a health line counting the 3 error frames",
        start=mark,
    )
    assert h["error_frames"] == 3
    assert d.proc.poll() is None
    assert bus_watch.frames("BrakeCommand", since=time.monotonic() - 1.0)  # still commanding

    # "Bus-off": the link down for a second, then up again.
    subprocess.run(["ip", "link", "set", vcan, "down"], check=True)
    t_down = time.monotonic()
    time.sleep(1.0)
    subprocess.run(["ip", "link", "set", vcan, "up"], check=True)
    t_up = time.monotonic()
    d.wait_event(lambda e: e.get("event") == "bus_send_failed", 30, "bus_send_failed", start=mark)
    bus_watch.wait(
        lambda s: s.name == "BrakeStatus" and s.signals["fallback_active"] == 0,
        60,
        "the brake node following the daemon after the bus came back",
        since=t_up,
    )
    d.wait_event(
        lambda e: e.get("event") == "health" and e.get("send_failures", 0) > 0,
        30,
        "a health line counting the failed sends",
        start=mark,
    )
    assert d.proc.poll() is None, "walkerd died on a bus error"
    later = [e for e in d.events[mark:] if e.get("event") == "mode"]
    assert (
        not later
        or later[-1]["to"] != "FAULT"
        or d.wait_event(
            lambda e: e.get("event") == "mode" and e.get("from") == "FAULT",
            60,
            "the daemon out of FAULT after the bus came back",
            start=mark,
        )
    )
    assert d.stop(signal.SIGTERM) == 0
    p.stop(signal.SIGTERM)
    errors = [f for f in dump.stop() if f.is_error_frame]
    assert [f.can_id for f in errors] == [0x004, 0x040, 0x100]
    print(f"bus down {t_up - t_down:.1f} s")
