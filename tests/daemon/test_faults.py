"""The fault matrix: one test per row, each asserting the reaction (Kc within one tick of the
fault becoming detectable, and why) and the recovery, on the simulated clock (exact).

In every row every tick is safe (``testkit.assert_always_safe``: finite gains in
[0, K_max], Kc and DAMP outside GUIDING) and the commands are never absent for longer than
the brake node's command timeout (the emulator's brake node never falls back on its own)."""

from __future__ import annotations

import math
import signal
import threading
import time
from pathlib import Path

import pytest
from testkit import PROTO, STAND_S, Run, assert_always_safe, scenario, walk

from firmware_protocol import FrameStatus, Receiver
from walkerd.config import WalkerConfig
from walkerd.control.guidance import step as guidance_step
from walkerd.daemon.tick import Mode
from walkerd.io.bus import CanPort, open_bus
from walkerd.rig.faults import FaultSpec

# The fault window [T0, T0 + DUR). The walker is guiding from 0.19 s on (at about 0.18 m/s
# by T0), so by T0 it has been guiding for the 2 s every row looks back on; each row walks
# on after T0 as long as it did when the window was at 8 s (5.5 s more of the S-shape before
# every fault, for the same reactions: detection, reason, Kc and recovery do not depend on
# where on the path the fault comes).
T0, DUR = 2.5, 1.0
TICK = 0.01
# The daemon killed at full speed (0.27 m/s, above the speed Kc holds against the push), so
# that Kc visibly damps the walker.
T_KILL = 8.0


def timeout(name: str) -> float:
    return float(PROTO.message(name).timeout)


def faulted(
    kind: str, until: float = T0 + 4.0, cfg: WalkerConfig | None = None, **spec: object
) -> Run:
    assert cfg is not None
    f = FaultSpec(
        kind=kind,
        start_s=T0,
        duration_s=spec.pop("duration_s", DUR),  # type: ignore
        **spec,
    )  # type: ignore[arg-type]
    return walk(scenario(faults=(f,)), cfg, until=until)


def assert_fault_then_recovery(
    run: Run, cfg: WalkerConfig, reason: str, detect_by: float, healthy_from: tuple[float, float]
) -> None:
    """Fault ``reason`` first seen by ``detect_by``; back once healthy for fault_clear_s,
    healthy from within the interval ``healthy_from`` (the first good frame after the
    window arrives within a period or so)."""
    before = run.between(T0 - 2.0, T0)
    assert before and all(o.mode is Mode.GUIDING for o in before)
    first = run.first(lambda o: o.mode is Mode.FAULT)
    assert first is not None and first.reason == reason
    assert T0 <= first.t <= detect_by + 1e-9, (first.t, detect_by)
    assert (first.K_r, first.K_l) == cfg.controller.Kc
    # Latched until healthy for fault_clear_s, then guiding again within a tick or two.
    back = run.first(lambda o: o.mode is not Mode.FAULT, after=first.t)
    assert back is not None
    lo, hi = (h + cfg.daemon.fault_clear_s for h in healthy_from)
    assert lo - 1e-9 <= back.t <= hi + TICK + 1e-9, (back.t, lo, hi)
    assert run.first(lambda o: o.mode is Mode.GUIDING, after=back.t) is not None
    assert_always_safe(run, cfg)


def assert_bad_frames_fault(
    run: Run, cfg: WalkerConfig, reason: str, period: float, duration: float
) -> None:
    """Every frame of a message of ``period`` bad for ``duration`` from T0: the fault by the
    tick after the first bad frame, healthy from the first good frame after the window."""
    assert_fault_then_recovery(
        run,
        cfg,
        reason,
        detect_by=T0 + period + TICK,
        healthy_from=(T0 + duration, T0 + duration + period + TICK),
    )


@pytest.mark.parametrize(
    ("node", "message", "reason"),
    [
        ("encoder", "EncoderData", "ENCODER_TIMEOUT"),
        ("force", "HandleForce", "FORCE_TIMEOUT"),
        ("brake", "BrakeStatus", "BRAKE_STATUS_TIMEOUT"),
    ],
)
def test_node_silent(cfg: WalkerConfig, node: str, message: str, reason: str) -> None:
    run = faulted("silent", node=node, cfg=cfg)
    period = float(PROTO.message(message).cycle_time)
    # The last frame came at most one period before T0; stale once older than the timeout.
    assert_fault_then_recovery(
        run,
        cfg,
        reason,
        detect_by=T0 + timeout(message) + TICK,
        healthy_from=(T0 + DUR, T0 + DUR + period + TICK),
    )
    stale = run.first(lambda o: o.mode is Mode.FAULT)
    assert stale.t >= T0 - period + timeout(message)


def test_crc_errors(cfg: WalkerConfig) -> None:
    run = faulted("corrupt_crc", node="force", message="HandleForce", duration_s=0.2, cfg=cfg)
    assert_bad_frames_fault(run, cfg, "E2E_ERROR", period=0.01, duration=0.2)
    assert run.loop.rx.stats()["HandleForce"].counts[FrameStatus.CRC_ERROR] == 20


def test_stuck_counter_with_new_values_is_a_second_sender(cfg: WalkerConfig) -> None:
    """Every frame with the previous counter but new values: a REPEATED frame whose bytes
    differ is a second sender (DUPLICATE_SENDER) at the first one; suspect until the last
    has left the message's repeat window (``repeat_window_frames`` frames)."""
    run = faulted("repeat_counter", node="encoder", message="EncoderData", cfg=cfg)
    clean = T0 + DUR + cfg.daemon.repeat_window_frames * 0.01
    assert_fault_then_recovery(
        run,
        cfg,
        "DUPLICATE_SENDER",
        detect_by=T0 + 0.01 + TICK,
        healthy_from=(clean - 0.01, clean + 0.01 + TICK),
    )


def test_duplicated_frames_at_a_sustained_rate_are_a_second_sender(cfg: WalkerConfig) -> None:
    """Every frame twice (the copy REPEATED, the same bytes): counted; more than
    ``max_repeated_frames`` in the repeat window is DUPLICATE_SENDER, until the copies have
    left the window (16 clean frames of 20)."""
    run = faulted("repeat_counter", node="force", message="HandleForce", duplicate=True, cfg=cfg)
    assert run.loop.rx.stats()["HandleForce"].counts[FrameStatus.REPEATED] == 100
    d = cfg.daemon
    assert (d.repeat_window_frames, d.max_repeated_frames) == (20, 2)
    assert_fault_then_recovery(
        run,
        cfg,
        "DUPLICATE_SENDER",
        detect_by=T0 + 3 * 0.01 + TICK,
        healthy_from=(T0 + DUR + 0.15, T0 + DUR + 0.17 + TICK),
    )


def test_few_skipped_frames_are_counted_many_are_a_fault(cfg: WalkerConfig) -> None:
    """The receiver counts skipped counter values as lost frames either way; a counter that
    skips one value a frame while the node sends at its rate is no loss (a loss leaves a gap
    in time: :func:`test_dropped_frames_lose_no_distance`): it runs ahead of the clock, every
    step stretched over periods that never passed, and is an E2E_ERROR too (it had guided on,
    the walker's speed taken for half of itself)."""
    few = faulted(
        "skip_counter", node="encoder", message="EncoderData", extra=1, duration_s=0.5, cfg=cfg
    )
    assert few.loop.rx.stats()["EncoderData"].lost == 50
    assert any(
        o.mode is Mode.FAULT and "E2E_ERROR" in (o.reason, *o.faults)
        for o in few.between(T0, T0 + 0.5)
    )
    assert_always_safe(few, cfg)
    many = faulted(
        "skip_counter",
        node="encoder",
        message="EncoderData",
        extra=cfg.daemon.max_lost_frames + 1,
        duration_s=0.5,
        cfg=cfg,
    )
    assert_bad_frames_fault(many, cfg, "E2E_ERROR", period=0.01, duration=0.5)


def test_dropped_frames_lose_no_distance(cfg: WalkerConfig) -> None:
    """Every other encoder frame lost: SKIPPED by one, counts accumulated, the odometry
    still agrees with the plant."""
    run = faulted("drop", node="encoder", message="EncoderData", every=2, duration_s=3.0, cfg=cfg)
    assert all(o.mode is Mode.GUIDING for o in run.between(T0, T0 + 3.0))
    # (The wheel odometry's: the fused pose also has the gyro's heading, its bias unlearnt.)
    st, est = run.emu.state, run.loop.state.estimate.odometry.state()
    assert math.hypot(st.x - est.x, st.y - est.y) < 0.01
    assert_always_safe(run, cfg)


def test_wrong_dlc(cfg: WalkerConfig) -> None:
    run = faulted("wrong_dlc", node="brake", message="BrakeStatus", duration_s=0.1, cfg=cfg)
    assert_bad_frames_fault(run, cfg, "E2E_ERROR", period=0.02, duration=0.1)


@pytest.mark.parametrize(
    ("nan_as", "reason"), [("pattern", "OUT_OF_RANGE"), ("flag", "SENSOR_INVALID")]
)
def test_nan_force(cfg: WalkerConfig, nan_as: str, reason: str) -> None:
    run = faulted(
        "nan", node="force", message="HandleForce", nan_as=nan_as, duration_s=0.3, cfg=cfg
    )
    assert_bad_frames_fault(run, cfg, reason, period=0.01, duration=0.3)


def test_out_of_range(cfg: WalkerConfig) -> None:
    run = faulted("out_of_range", node="force", message="HandleForce", duration_s=0.3, cfg=cfg)
    assert_bad_frames_fault(run, cfg, "OUT_OF_RANGE", period=0.01, duration=0.3)


def test_unknown_id_flood(cfg: WalkerConfig) -> None:
    """5000 unknown frames a second: filtered at the port (as the kernel filters do on
    SocketCAN), every real frame still read in its tick, guidance unaffected."""
    run = faulted("flood", rate_hz=5000.0, cfg=cfg)
    assert all(o.mode is Mode.GUIDING for o in run.between(T0 - 1, T0 + DUR + 1))
    sent = run.emu.frames_sent()["flood"]
    assert 4900 <= sent <= 5100 and run.loop.port.filtered == sent
    assert_always_safe(run, cfg)


def test_controller_exception_gives_kc_for_that_tick(cfg: WalkerConfig) -> None:
    def guide(gs, t, *a, **k):
        if T0 <= t < T0 + 0.05:
            raise RuntimeError("injected")
        return guidance_step(gs, t, *a, **k)

    run = walk(scenario(), cfg, until=T0 + 2.0, env_guide=guide)
    bad = [o for o in run.outs if o.reason == "CONTROLLER_EXCEPTION"]
    assert len(bad) == 5 and all((o.K_r, o.K_l) == cfg.controller.Kc for o in bad)
    assert [o.t for o in bad] == pytest.approx([T0 + i * TICK for i in range(5)])
    after = run.first(lambda o: o.t >= T0 + 0.05)
    assert after.mode is Mode.GUIDING
    assert run.loop.state.exceptions == 5
    assert_always_safe(run, cfg)


def slow_replans(cfg: WalkerConfig, t0: float, t1: float, cost: float, until: float) -> Run:
    """A walk whose every Algorithm 1 run between t0 and t1 costs ``cost`` s of CPU."""
    ref: list[Run] = []

    def guide(gs, t, state, F, replan, pl, path, sigma=0.0):
        out = guidance_step(gs, t, state, F, replan, pl, path, sigma)
        if t0 <= t < t1 and out[1].replanned:
            ref[0].clock.charge(cost)
        return out

    return walk(scenario(), cfg, until=until, env_guide=guide, actions={0.0: ref.append})


def test_replan_over_budget_keeps_the_last_plan(cfg: WalkerConfig) -> None:
    slow = 1.5 * cfg.daemon.tick_period_s  # over the budget, and over the whole tick
    period = cfg.controller.replan_period_s
    run = slow_replans(cfg, T0, T0 + 0.6, slow, until=T0 + 3.0)
    over = [o for o in run.outs if o.reason == "REPLAN_OVER_BUDGET"]
    # Backed off: one attempt per replan period, not one per tick.
    assert len(over) == pytest.approx(0.6 / period, abs=1) and run.loop.state.over_budget == len(
        over
    )
    plan_t = [o.t for o in run.outs if o.replanned and o.reason == "NONE" and o.t < T0]
    for o in over:  # the held plan's gains, not Kc, from a plan made before the slow spell
        assert o.mode is Mode.GUIDING and (o.K_r, o.K_l) != cfg.controller.Kc
    assert run.loop.state.guidance.plan_time > T0 + 0.6  # replanning resumed afterwards
    assert plan_t
    # Each slow replan overran the 10 ms tick by half a tick: one deadline missed each,
    # counted and skipped ahead, not queued.
    assert run.loop.stats.overruns == len(over)
    ts = [o.t for o in run.outs]
    assert all(abs(round(t / TICK) * TICK - t) < 1e-6 for t in ts)
    assert run.first(lambda o: o.reason == "NONE", after=T0 + 0.6) is not None
    assert_always_safe(run, cfg)


def test_a_plan_too_old_to_hold_gives_kc(cfg: WalkerConfig) -> None:
    """Replans over budget for longer than max_plan_age_s: the held plan ages out, Kc."""
    run = slow_replans(cfg, T0, T0 + 3.0, 2 * cfg.daemon.replan_budget_s, until=T0 + 5.0)
    over = [o for o in run.outs if o.reason == "REPLAN_OVER_BUDGET"]
    kc = [o for o in over if o.mode is Mode.STANDBY]
    held = [o for o in over if o.mode is Mode.GUIDING]
    assert held and kc
    age = cfg.daemon.max_plan_age_s
    # No plan is accepted in the slow spell, so the plan held was made before T0: never
    # used past T0 + max_plan_age_s; after that every over-budget tick is Kc.
    assert max(o.t for o in held) <= T0 + age + 1e-9
    late = [o for o in over if o.t > T0 + age + 1e-9]
    assert late and all(o.mode is Mode.STANDBY for o in late)
    assert all((o.K_r, o.K_l) == cfg.controller.Kc for o in kc)
    assert run.first(lambda o: o.reason == "NONE", after=T0 + 3.0) is not None
    assert_always_safe(run, cfg)


def test_a_failing_tick_gives_kc_and_the_loop_goes_on(cfg: WalkerConfig) -> None:
    """A failure outside the controller (here the recorder's disk) costs that tick only."""

    class FullDisk:
        started = True

        def write(self, t: float, *_: object) -> None:
            if T0 <= t < T0 + 0.05:
                raise OSError(28, "No space left on device")

        def flush(self) -> None: ...
        def close(self) -> None: ...

    run = walk(
        scenario(),
        cfg,
        until=T0 + 2.0,
        actions={0.0: lambda r: setattr(r.loop, "recorder", FullDisk())},
    )
    assert run.loop.stats.tick_errors == 5
    after = [o for o in run.outs if o.t >= T0 + 0.05]
    assert after and after[0].mode is Mode.GUIDING
    assert_always_safe(run, cfg)


def test_status_and_heartbeat_keep_their_period(cfg: WalkerConfig) -> None:
    """ControllerStatus and Heartbeat_PC on their own 100 ms grid: 100 each in 10 s (and
    in the standing before)."""
    run = walk(scenario(), cfg, until=10.0)
    n = round((10.0 + STAND_S) / 0.1)
    assert run.loop.stats.ticks == 10 * n
    assert run.loop.published == {"ControllerStatus": n, "Heartbeat_PC": n}


def test_daemon_killed_brake_node_falls_back_to_kc(cfg: WalkerConfig) -> None:
    """The loop stops at T_KILL (as SIGKILL would stop it); the emulator's brake node applies
    Kc once its command timeout passes, and the walker is damped."""
    run = walk(scenario(), cfg, until=T_KILL)
    last_cmd = max(o.t for o in run.outs)
    assert run.outs[-1].mode is Mode.GUIDING
    run.emu.port = CanPort(open_bus("virtual", "walkerd-killed-test"))  # nobody is sending
    v0 = run.emu.state.v
    run.emu.advance_to(T_KILL + 2.0)
    t_fb, kr, kl, _ = next(e for e in run.emu.gain_log[1:] if e[3] == "timeout")
    assert (kr, kl) == cfg.controller.Kc
    assert t_fb - last_cmd <= timeout("BrakeCommand") + 0.002
    assert run.emu.brake_fallback and run.emu.state.v < v0
    run.emu.port.close()


def test_sigterm_commands_kc_before_exit(tmp_path, cfg: WalkerConfig) -> None:
    """``walkerd run`` on a virtual bus: SIGTERM, then the last frame it sent is Kc, DAMP."""
    from walkerd.cli.walkerd import main

    channel = "walkerd-sigterm-test"
    watcher = CanPort(open_bus("virtual", channel))
    counter = open_bus("virtual", channel)  # a second listener: SIGTERM after 10 commands
    brake_id = PROTO.message("BrakeCommand").frame_id

    def terminate_after_ten_commands() -> None:
        seen, deadline = 0, time.monotonic() + 60.0  # (a loaded machine starts slowly)
        while seen < 10 and time.monotonic() < deadline:
            msg = counter.recv(timeout=0.1)
            seen += msg is not None and msg.arbitration_id == brake_id
        signal.raise_signal(signal.SIGTERM)

    timer = threading.Thread(target=terminate_after_ten_commands, daemon=True)
    timer.start()
    try:
        rc = main(
            [
                "run",
                "--bus-interface",
                "virtual",
                "--bus-channel",
                channel,
                "--control-socket",
                str(tmp_path / "ctl.sock"),
                "--log-format",
                "json",
            ]
        )
    finally:
        timer.join(61.0)
        counter.shutdown()
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    assert rc == 0
    rx = Receiver(PROTO, node="BRAKE")
    cmds = [
        rx.decode(f.frame_id, f.data)
        for f in watcher.drain()
        if f.frame_id == PROTO.message("BrakeCommand").frame_id
    ]
    watcher.close()
    assert len(cmds) >= 10 and all(c.fresh for c in cmds)
    last = cmds[-1].signals
    assert last["mode"] == 2 and (last["K_r"], last["K_l"]) == pytest.approx(cfg.controller.Kc)


def test_sigterm_during_start_up_is_a_stop(
    cfg: WalkerConfig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGTERM while ``walkerd run`` starts (here as it loads the protocol): a stop, as later:
    the loop starts, commands Kc (DAMP) and ends, exit 0 (systemd stopping the unit then
    sees a clean stop, not a failure)."""
    from walkerd.cli import walkerd_run
    from walkerd.cli.walkerd import main

    channel = "walkerd-sigterm-start-test"
    watcher = CanPort(open_bus("virtual", channel))
    real_load = walkerd_run.load

    def load_under_sigterm() -> object:
        signal.raise_signal(signal.SIGTERM)
        return real_load()

    monkeypatch.setattr(walkerd_run, "load", load_under_sigterm)
    try:
        argv = ["run", "--bus-interface", "virtual", "--bus-channel", channel]
        rc = main([*argv, "--control-socket", str(tmp_path / "ctl.sock"), "--log-format", "json"])
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    assert rc == 0
    rx = Receiver(PROTO, node="BRAKE")
    brake_id = PROTO.message("BrakeCommand").frame_id
    cmds = [rx.decode(f.frame_id, f.data) for f in watcher.drain() if f.frame_id == brake_id]
    watcher.close()
    assert cmds and cmds[-1].signals["mode"] == 2
    assert (cmds[-1].signals["K_r"], cmds[-1].signals["K_l"]) == pytest.approx(cfg.controller.Kc)
