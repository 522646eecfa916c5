"""The daemon's interfaces: sd_notify datagrams, the control socket, run-time goals, resets,
and the command line's one-line errors."""

from __future__ import annotations

import itertools
import json
import math
import os
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
from testkit import PROTO, ROOT, Run, scenario, walk

from firmware_protocol import E2ESender
from walkerd.config import WalkerConfig
from walkerd.control.guidance import step as guidance_step
from walkerd.daemon.tick import Mode
from walkerd.io.control_socket import ControlServer, parse, request
from walkerd.io.sdnotify import Notifier
from walkerd.rig.faults import FaultSpec


def walk_now(*args, **kw) -> Run:
    """testkit.walk without the standing first (start-up (READY) and timing are the subject)."""
    return walk(*args, stand_s=0.0, **kw)


@pytest.fixture
def notify_socket(tmp_path: Path):
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.setblocking(False)
    yield path, s
    s.close()


def received(s: socket.socket) -> list[str]:
    out = []
    while True:
        try:
            out.append(s.recv(4096).decode())
        except BlockingIOError:
            return out


def test_notifier_is_silent_without_notify_socket() -> None:
    n = Notifier({})
    assert not n.enabled and n.notify(ready=1) is False


def test_sd_notify_ready_watchdog_status_stopping(cfg: WalkerConfig, notify_socket) -> None:
    """READY=1 only once the first valid frames arrived (the tick leaving STARTING);
    WATCHDOG=1 only after healthy ticks: on while the daemon handles an input fault (FAULT,
    Kc), off while the controller itself fails; STOPPING=1 at shutdown."""
    path, s = notify_socket
    log: list[tuple[float, list[str]]] = []

    def attach(run: Run) -> None:
        run.loop.notifier = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})

    def sample(run: Run) -> None:
        log.append((run.clock.now(), received(s)))

    def guide(gs, t, *a, **k):
        if 9.0 <= t < 10.0:
            raise RuntimeError("injected")
        return guidance_step(gs, t, *a, **k)

    actions = {0.0: attach, **{round(0.05 * i, 2): sample for i in range(1, 240)}}
    f = FaultSpec(kind="silent", node="force", start_s=5.0, duration_s=2.0)
    run = walk_now(scenario(faults=(f,)), cfg, until=12.0, actions=actions, env_guide=guide)
    tail = received(s)
    msgs = [(t, m) for t, ms in log for m in ms]
    ready = [t for t, m in msgs if "READY=1" in m]
    assert len(ready) == 1
    first_ready_tick = run.first(lambda o: o.mode is not Mode.STARTING)
    assert ready[0] >= first_ready_tick.t
    pings = [t for t, m in msgs if m == "WATCHDOG=1"]
    assert pings and min(pings) >= ready[0]
    fault = [o.t for o in run.outs if o.mode is Mode.FAULT]
    assert fault and min(fault) < 5.1 and max(fault) > 7.5
    assert len([t for t in pings if min(fault) + 0.1 <= t <= max(fault)]) >= 30
    failing = [o.t for o in run.outs if o.reason == "CONTROLLER_EXCEPTION"]
    assert len(failing) == 100
    assert not [t for t in pings if 9.0 + 0.06 <= t <= 10.0]  # one sample period of slack
    assert any(t > 10.1 for t in pings)
    gaps = [b - a for a, b in itertools.pairwise(pings)]
    assert min(gaps) >= 0.05 - 1e-9  # at most every WATCHDOG_USEC / 4
    assert any("STATUS=mode FAULT" in m for _, m in msgs)
    assert any("STOPPING=1" in m for m in tail)


@pytest.mark.slow  # a whole walk, to a goal set at run time
def test_control_socket_goal_status_reset(tmp_path: Path, cfg: WalkerConfig) -> None:
    """A goal set at run time over the control socket is planned from the current pose and
    reached; status reports it. Each request is answered at a set simulated time: the
    client runs in a thread while the loop's own thread serves the socket, paused."""
    path = str(tmp_path / "ctl.sock")
    replies: dict[str, dict] = {}

    def attach(run: Run) -> None:
        run.loop.control = ControlServer(path)
        run.loop.state = run.loop.state.__class__(goal=None)  # no goal yet: standby

    def ask(line: str, key: str) -> Callable[[Run], None]:
        def action(run: Run) -> None:
            th = threading.Thread(target=lambda: replies.__setitem__(key, request(path, line)))
            th.start()
            while th.is_alive():
                run.loop.control.poll(run.loop._handle)
                th.join(timeout=0.01)

        return action

    actions = {
        0.0: attach,
        2.0: ask("status", "before"),
        3.0: ask("goal 2.0 8.0 1.5707963", "goal"),
        3.5: ask("status", "after"),
        3.6: ask("fly away", "bad"),
        3.7: ask("goal 5000 0 0", "far"),
    }
    sc = scenario(goal=(2.0, 8.0, math.pi / 2))
    run = walk_now(sc, cfg, until=60.0, actions=actions, stop_at_rest=True)
    run.loop.control.close()
    assert replies["before"]["mode"] == "STANDBY" and replies["before"]["reason"] == "NO_GOAL"
    assert replies["goal"] == {"ok": True}
    assert replies["after"]["goal"] == [2.0, 8.0, 1.5707963]
    assert replies["after"]["mode"] == "GUIDING"
    assert not replies["bad"]["ok"] and "unknown request" in replies["bad"]["error"]
    assert not replies["far"]["ok"] and "workspace" in replies["far"]["error"]
    assert run.outs[-1].mode is Mode.REACHED
    st = run.emu.state
    assert math.hypot(st.x - 2.0, st.y - 8.0) < 0.4


def test_goal_over_can_and_no_reset_over_can(cfg: WalkerConfig) -> None:
    """A GoalCommand frame sets the goal; a NodeCommand CLEAR_FAULTS (only the PC sends one:
    a second controller's) does not end a latched fault: FOREIGN_CONTROLLER, and the latch
    runs its full fault_clear_s from it (the reset is the control socket's)."""
    tx = E2ESender(PROTO)
    f = FaultSpec(
        kind="corrupt_crc", node="force", message="HandleForce", start_s=6.0, duration_s=0.05
    )

    def send(run: Run, name: str, sig: dict) -> None:
        fr = tx.encode(name, sig)
        run.emu.port.send(fr.arbitration_id, fr.data)

    actions = {
        0.0: lambda run: setattr(run.loop, "state", run.loop.state.__class__(goal=None)),
        1.0: lambda run: send(run, "GoalCommand", {"x": 3.0, "y": 4.0, "theta": 1.0}),
        6.5: lambda run: send(run, "NodeCommand", {"target_node": "PC", "command": "CLEAR_FAULTS"}),
    }
    run = walk_now(scenario(faults=(f,)), cfg, until=8.0, actions=actions)
    assert run.loop.state.goal == pytest.approx((3.0, 4.0, 1.0))
    assert run.first(lambda o: o.mode is Mode.GUIDING, after=1.0) is not None
    fault = run.first(lambda o: o.mode is Mode.FAULT)
    back = run.first(lambda o: o.mode is not Mode.FAULT, after=fault.t)
    foreign = run.first(lambda o: "FOREIGN_CONTROLLER" in o.faults)
    assert foreign is not None and 6.5 <= foreign.t <= 6.52
    assert back.t >= foreign.t + cfg.daemon.fault_clear_s  # not cleared by the frame


def test_parse_requests() -> None:
    assert parse("goal 1 2 0.5").pose == (1.0, 2.0, 0.5)
    assert "X Y THETA" in parse("goal 1 2")
    assert "finite" in parse("goal 1 nan 0")
    assert parse("status").verb == "status"


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "walkerd", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **(env or {})},
    )


@pytest.mark.slow  # two fresh interpreters (a second or more)
def test_check_config(tmp_path: Path) -> None:
    ok = run_cli("check-config", str(ROOT / "config/walkerd.yaml"))
    assert ok.returncode == 0 and ": ok" in ok.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("daemon: {tick_period_s: 0.01, replan_budget_s: 0.02}\n")
    r = run_cli("check-config", str(bad))
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert f"{bad}: daemon.replan_budget_s: " in r.stderr


@pytest.mark.slow  # two fresh interpreters (a second or more)
def test_unavailable_bus_is_one_line_before_anything_is_sent(tmp_path: Path) -> None:
    r = run_cli(
        "run",
        "--bus-interface",
        "socketcan",
        "--bus-channel",
        "nosuchcan0",
        "--control-socket",
        str(tmp_path / "c.sock"),
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "cannot open CAN bus socketcan:nosuchcan0" in r.stderr and r.stdout == ""
    r = run_cli("run", "--bus-interface", "udp_multicast")
    assert r.returncode == 2 and "not allowed" in r.stderr


def test_run_logs_json_and_stops_on_sigterm(tmp_path: Path, notify_socket) -> None:
    path, s = notify_socket
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "walkerd",
            "run",
            "--bus-interface",
            "virtual",
            "--bus-channel",
            "walkerd-cli-test",
            "--control-socket",
            str(tmp_path / "c.sock"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "NOTIFY_SOCKET": path},
    )
    try:
        # Wait until the control socket answers, then ask for the status.
        for _ in range(200):
            try:
                st = request(str(tmp_path / "c.sock"), "status")
                break
            except Exception:
                import time

                time.sleep(0.05)
        assert st["mode"] == "STARTING"  # no firmware nodes on this bus
        proc.terminate()
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    events = [json.loads(line)["event"] for line in out.splitlines()]
    assert events[0] == "start" and "stopped" in events and events[-1] == "exit"
    msgs = received(s)
    assert not any("READY=1" in m for m in msgs)  # never saw valid frames
    assert any("STOPPING=1" in m for m in msgs)


def test_error_frames_are_counted_logged_and_in_the_status(cfg: WalkerConfig) -> None:
    import can
    from structlog.testing import capture_logs

    from walkerd.io.bus import open_bus

    def inject(run: Run) -> None:
        bus = open_bus("virtual", run.loop.port.bus.channel_id)
        for _ in range(3):
            bus.send(
                can.Message(
                    arbitration_id=0x20000004,
                    is_error_frame=True,
                    is_extended_id=True,
                    data=bytes(8),
                )
            )
        bus.shutdown()

    with capture_logs() as logs:
        run = walk_now(scenario(), cfg, until=3.0, actions={2.0: inject})
    st = run.loop.status()
    assert st["error_frames"] == 3 and st["mode"] == "GUIDING"
    warn = [e for e in logs if e["event"] == "bus_error_frames"]
    assert len(warn) == 1 and warn[0]["error_frames"] == 3
