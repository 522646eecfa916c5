"""The real-time loop: the only place time advances.

Each tick, on absolute deadlines of a monotonic clock: drain every received frame, decode
and classify it (E2E), read operator commands, run the pure :func:`walkerd.daemon.tick.step`,
write the brake command, publish status and heartbeat when due, notify systemd, record.
A tick that misses its deadline is counted, logged (rate-limited) and skipped ahead, never
queued up. The clock and the bus are injected: a monotonic clock and SocketCAN in
production, a simulated clock and python-can's virtual bus in tests and the demo.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import time
from collections.abc import Callable
from typing import Any

import structlog

from firmware_protocol import (
    BrakeMode,
    E2ESender,
    FallbackReason,
    FrameStatus,
    Node,
    NodeState,
    Protocol,
    Receiver,
)
from walkerd.config import WalkerConfig
from walkerd.daemon import persistence
from walkerd.daemon.env import Env
from walkerd.daemon.recording import command_record, output_record
from walkerd.daemon.stats import LoopStats, RateLimit, Window
from walkerd.daemon.tick import (
    TIME_EPS,
    Command,
    CommandKind,
    DaemonState,
    Mode,
    TickInput,
    TickOutput,
    in_workspace,
    step,
)
from walkerd.io.atomic import DurableFile
from walkerd.io.bus import Port
from walkerd.io.clock import Clock
from walkerd.io.control_socket import ControlServer, Request, Verb
from walkerd.io.frames import decode_raw, frame_counts
from walkerd.io.recorder import Recorder
from walkerd.io.sdnotify import Notifier

log = structlog.get_logger("walkerd")

WARN_EVERY_S = 5.0  # rate limit of repeated warnings (overruns, bus errors)
COMMANDS = {Verb.RESET: CommandKind.RESET, Verb.CLEAR: CommandKind.CLEAR_GOAL}
"""The control socket's requests that are tick commands (besides ``goal``)."""
COUNTED = frozenset({FrameStatus.OK, FrameStatus.SKIPPED, FrameStatus.REPEATED})
"""Frame statuses after which the receiver holds the frame's alive counter."""
EVENT_LEVELS = {
    "fault": "warning",  # a latched fault (Kc): the safety function working, not a bug
    "encoder_jump": "warning",
    "goal_rejected": "warning",
    "foreign_frame": "warning",
    "brake_mismatch": "warning",
    "duplicate_sender": "warning",
    "encoder_rebase": "warning",
    "pose_uncertain": "warning",
    "wheel_stuck": "warning",
    "implausible_motion": "warning",
    "speed_limit": "warning",  # a speed monitor raised the damping (once per episode)
    "gyro_lost": "warning",  # the heading is the wheel odometry's until the gyro is back
    "gyro_stuck": "warning",  # one reading frame after frame, the wheels turning otherwise
    "counter_ahead": "warning",  # an alive counter counting periods that never passed
    "pose_fix_rejected": "warning",  # an implausible fix: a jump beyond its uncertainty
    "controller_exception": "error",  # a bug or a numeric failure: that tick gave Kc
    "numeric": "error",
}
"""Log level of a tick event (syslog priority 4 or 3 in the journal); any other: info."""


def pose_sigma(s: DaemonState) -> list[float] | None:
    """The fused pose's 1 sigma (m, rad), if there is one."""
    est = s.estimate
    if est is None or est.fused is None:
        return None
    return [est.fused.pose.sigma_xy, est.fused.pose.sigma_theta]


class Loop:
    """walkerd's loop over one CAN port. ``run()`` until stopped; ``shutdown()`` commands Kc.

    ``guide`` replaces the guidance step (for fault-injection tests); ``on_tick`` is called
    with each :class:`TickOutput` (the demo and tests collect them).
    """

    def __init__(
        self,
        cfg: WalkerConfig,
        port: Port,
        clock: Clock,
        proto: Protocol,
        *,
        notifier: Notifier | None = None,
        control: ControlServer | None = None,
        recorder: Recorder | None = None,
        env: Env | None = None,
        on_tick: Callable[[TickOutput], Any] | None = None,
        state_file: DurableFile | None = None,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.cfg, self.port, self.clock, self.proto = cfg, port, clock, proto
        self.env = env or Env.build(cfg, proto)
        self.rx = Receiver(proto, node=Node.PC)
        self.tx = E2ESender(proto)
        self.notifier = notifier or Notifier({})
        self.control = control
        self.recorder = recorder
        self.on_tick = on_tick
        self._before: tuple[DaemonState, dict[int, bytes]] | None = None
        self.state = DaemonState.initial(cfg)
        self.period = cfg.daemon.tick_period_s
        self.stats = LoopStats()
        self.limit = RateLimit(WARN_EVERY_S)
        self.last: TickOutput | None = None
        self.ready = False
        self.stopping = False
        self._commands: list[Command] = []
        self._costs: list[float] = []
        self._next_status = self._next_heartbeat = self._next_ping = -math.inf
        self._ticks_at_health = 0
        self.published = {"ControllerStatus": 0, "Heartbeat_PC": 0}
        self._next_health = math.inf
        self._health_t0 = 0.0
        self._frames_at_health: dict[str, tuple[int, int]] = {}
        d = cfg.daemon
        self.gc = GcPoints(d.gc_young_every_ticks, d.gc_full_period_s, clock.cpu)
        self._refused_logged = 0
        # The pose snapshot (persistence): its file, the wall clock (s since the epoch), the
        # config's fingerprint, and how the state began (for the recording's header).
        self.state_file, self.wall = state_file, wall
        self.config_id = persistence.fingerprint(cfg, self.env)
        self._next_snapshot = -math.inf
        self._start: dict[str, Any] = {}
        self._counted: dict[int, bytes] = {}  # last frame per id that set its alive counter
        self._resumed = False

    # -- the tick ---------------------------------------------------------------------------

    def _meter(self, fn: Callable[[], Any]) -> tuple[Any, float]:
        c0 = self.clock.cpu()
        result = fn()
        cost = self.clock.cpu() - c0
        self._costs.append(cost)
        return result, cost

    def tick(self, deadline: float) -> TickOutput:
        """One tick scheduled at ``deadline`` (s). Never raises: whatever fails in a tick
        (an encode, a bug) gives ``Kc`` for that tick; the recorder and the snapshot never
        raise (their disk errors stop them, logged, and the ticks go on)."""
        clock = self.clock
        now = clock.now()
        c0 = clock.cpu()
        try:
            out = self._tick(now)
        except Exception as exc:  # the loop must not die: brakes on Kc, count, go on
            out = self._failed_tick(now, exc)
        self._persist(now)
        st = self.stats
        st.ticks += 1
        st.lateness.add(now - deadline)
        st.exec_wall.add(clock.now() - now)
        st.exec_cpu.add(clock.cpu() - c0)
        if now >= self._next_health:
            self._health(now)
        return out

    def _tick(self, now: float) -> TickOutput:
        raw = self.port.drain()
        errors = sum(f.is_error_frame for f in raw)
        if errors:
            self.stats.error_frames += errors
            n = self.limit("error_frames", now)
            if n is not None:
                log.warning(
                    "bus_error_frames",
                    t=now,
                    error_frames=self.stats.error_frames,
                    ids=sorted({f.frame_id for f in raw if f.is_error_frame}),
                    suppressed=n,
                )
        if self.recorder is not None:  # a rotated file's header: the state before this tick
            self._before = (self.state, dict(self._counted))
        frames = decode_raw(self.rx, raw, now)
        if self.recorder is not None:  # the alive counters, for a rotated file's header
            for fr in frames:
                if fr.counter is not None and fr.status in COUNTED:
                    self._counted[fr.frame_id] = fr.data
        if self.control is not None:
            self.control.poll(self._handle)
            self._log_refused(now)
        commands, self._commands = tuple(self._commands), []
        self._costs = []
        self.state, out = step(self.state, TickInput(now, frames, commands), self.env, self._meter)
        self._send_brake(out)
        self._publish(now, out)
        if self.recorder is not None:
            self.recorder.write(
                now,
                [f for f in raw if not f.is_error_frame],
                [command_record(c) for c in commands],
                self._costs,
                output_record(out),
            )
        self._notify(now, out)
        self._log_events(out)
        self.last = out
        if self.on_tick is not None:
            self.on_tick(out)
        return out

    def _failed_tick(self, now: float, exc: Exception) -> TickOutput:
        self.stats.tick_errors += 1
        kc = self.env.planner.Kc
        out = TickOutput(
            now,
            self.state.mode,
            FallbackReason.CONTROLLER_EXCEPTION,
            kc[0],
            kc[1],
            BrakeMode.DAMP,
            math.nan,
            self.state.guidance.index,
            False,
            0.0,
            (),
            (),
        )
        try:
            self._send_brake(out)
        except Exception as send_exc:  # nothing more can be done here: the brake node's
            exc = send_exc  # own timeout takes over
        n = self.limit("tick_error", now)
        if n is not None:
            log.error(
                "tick_error",
                t=now,
                error=f"{type(exc).__name__}: {exc}",
                tick_errors=self.stats.tick_errors,
                suppressed=n,
            )
        self.last = out
        return out

    def _send_brake(self, out: TickOutput) -> None:
        frame = self.tx.encode(
            "BrakeCommand",
            {
                "mode": out.brake_mode,
                "K_r": out.K_r,
                "K_l": out.K_l,
                "torque_limit": self.cfg.brake.torque_max_Nm,
            },
        )
        if not self.port.send(frame.arbitration_id, frame.data):
            self.stats.send_failures += 1
            n = self.limit("send", out.t)
            if n is not None:
                log.warning("bus_send_failed", error=self.port.last_error, suppressed=n)

    @staticmethod
    def _next(due: float, now: float, period: float) -> float:
        """The next due time after ``due``, on its own grid (no drift); after a stall, one
        period from now."""
        nxt = due + period
        return nxt if nxt > now else now + period

    def _publish(self, now: float, out: TickOutput) -> None:
        d = self.cfg.daemon
        if now >= self._next_status - TIME_EPS:
            self._next_status = self._next(self._next_status, now, d.status_period_s)
            p = out.p if math.isfinite(out.p) else 0.0
            frame = self.tx.encode(
                "ControllerStatus",
                {
                    "mode": out.mode.value,
                    "fallback_reason": out.reason,
                    "passive_valid": int(math.isfinite(out.p)),
                    "pose_uncertain": int(out.pose_uncertain),
                    "speed_limiting": int(out.speed_limiting),
                    "waypoint_index": out.waypoint,
                    "passive_index": min(max(p, -32.0), 32.0),
                },
            )
            self.port.send(frame.arbitration_id, frame.data)
            self.published["ControllerStatus"] += 1
        if now >= self._next_heartbeat - TIME_EPS:
            self._next_heartbeat = self._next(self._next_heartbeat, now, d.heartbeat_period_s)
            state = (
                NodeState.PRE_OPERATIONAL if out.mode is Mode.STARTING else NodeState.OPERATIONAL
            )
            frame = self.tx.encode("Heartbeat_PC", {"node_id": Node.PC, "state": state})
            self.port.send(frame.arbitration_id, frame.data)
            self.published["Heartbeat_PC"] += 1

    def _notify(self, now: float, out: TickOutput) -> None:
        n = self.notifier
        if not n.enabled:
            self.ready = self.ready or out.mode is not Mode.STARTING
            return
        if not self.ready and out.mode is not Mode.STARTING:
            self.ready = True
            n.notify(ready=1, status=f"mode {out.mode.value}")
        elif self.last is not None and out.mode is not self.last.mode:
            n.notify(status=f"mode {out.mode.value} ({out.reason})")
        if self.ready and out.healthy and now >= self._next_ping:
            self._next_ping = now + n.ping_every
            n.notify(watchdog=1)

    def _log_events(self, out: TickOutput) -> None:
        for name, fields in out.events:
            level = EVENT_LEVELS.get(name, "info")
            if name == "replan_over_budget":
                n = self.limit(name, out.t)
                if n is not None:
                    log.warning(name, t=out.t, suppressed=n, **fields)
            elif level == "info":
                log.info(name, t=out.t, **fields)
            else:  # warning or error: journalctl -p warning shows it
                getattr(log, level)(name, **{"t": out.t, "mode": out.mode.value, **fields})

    def _log_refused(self, now: float) -> None:
        """A warning (rate-limited) when the control socket refused a client (SO_PEERCRED)."""
        st = self.control.stats if self.control is not None else None
        if st is None or st.refused == self._refused_logged:
            return
        n = self.limit("control_refused", now)
        if n is not None:
            log.warning("control_refused", t=now, refused=st.refused, last=st.last_refused)
            self._refused_logged = st.refused

    def _handle(self, req: Request) -> dict[str, Any]:
        if req.verb == Verb.GOAL:
            if not in_workspace(req.pose, self.cfg):
                return {
                    "ok": False,
                    "error": "goal outside the workspace (|x|, |y| <= "
                    f"{self.cfg.path.workspace_m} m)",
                }
            self._commands.append(Command(CommandKind.GOAL, req.pose))
        elif req.verb == Verb.POSE_FIX:
            self._commands.append(Command(CommandKind.POSE_FIX, req.pose, req.sigma))
        elif req.verb in COMMANDS:
            self._commands.append(Command(COMMANDS[req.verb]))
        elif req.verb == Verb.STATUS:
            return {"ok": True, **self.status()}
        elif req.verb == Verb.CONFIG:
            return {"ok": True, "config": dataclasses.asdict(self.cfg)}
        return {"ok": True}

    def status(self) -> dict[str, Any]:
        """The daemon's status object (``walkerd status``)."""
        out, s = self.last, self.state
        est = s.estimate.state() if s.estimate is not None else None
        return {
            "mode": out.mode.value if out else s.mode.value,
            "reason": out.reason if out else s.reason,
            "K": [out.K_r, out.K_l] if out else None,
            "pose": list(est[:3]) if est else None,
            "speed": [est.v, est.w] if est else None,
            "pose_uncertain": s.pose_uncertain,
            "pose_unknown": s.pose_unknown,
            "pose_sigma": pose_sigma(s),
            "gyro": "lost"
            if s.aiding.gyro_lost
            else ("ok" if s.aiding.gyro_t is not None else "none"),
            "pose_fixes": {
                "accepted": s.aiding.fixes_accepted,
                "rejected": s.aiding.fixes_rejected,
            },
            "reroutes": s.guidance.reroutes,
            "disturbance": [s.guidance.disturbance.force, s.guidance.disturbance.moment],
            "goal": list(s.goal) if s.goal else None,
            "waypoint": s.guidance.index,
            "route": [list(w) for w in s.guidance.route],
            "replans": s.replans,
            "replans_over_budget": s.over_budget,
            "controller_exceptions": s.exceptions,
            "ticks": self.stats.ticks,
            "overruns": self.stats.overruns,
            "tick_errors": self.stats.tick_errors,
            "error_frames": self.stats.error_frames,
            "send_failures": self.stats.send_failures,
            "frames": frame_counts(self.rx),
            "control": dataclasses.asdict(self.control.stats) if self.control else None,
        }

    # -- health -----------------------------------------------------------------------------

    def _health(self, now: float) -> None:
        st = self.stats
        span = now - self._health_t0
        frames = {}
        for name, m in self.rx.stats().items():
            total = sum(m.counts.values())
            good = m.counts[FrameStatus.OK] + m.counts[FrameStatus.SKIPPED]
            t0, g0 = self._frames_at_health.get(name, (0, 0))
            if total - t0:
                frames[name] = {"received": total - t0, "rejected": (total - t0) - (good - g0)}
            self._frames_at_health[name] = (total, good)
        frames["unknown_id"] = {"received": self.rx.unknown}
        ticks = st.ticks - self._ticks_at_health
        self._ticks_at_health = st.ticks
        if self.recorder is not None:
            self.recorder.flush()
        log.info(
            "health",
            t=now,
            tick_rate_hz=ticks / span if span > 0 else None,
            lateness_s=st.lateness.stats(),
            exec_s=st.exec_wall.stats(),
            cpu_s=st.exec_cpu.stats(),
            overruns=st.overruns,
            ticks=st.ticks,
            error_frames=st.error_frames,
            send_failures=st.send_failures,
            tick_errors=st.tick_errors,
            frames=frames,
            mode=self.last.mode.value if self.last else None,
            gc=self.gc.report(),
        )
        st.lateness.clear()
        st.exec_wall.clear()
        st.exec_cpu.clear()
        self._health_t0 = now
        self._next_health = now + self.cfg.daemon.health_period_s

    # -- running ----------------------------------------------------------------------------

    def next_index(self, k: int, t0: float) -> int:
        """The index of the next deadline ``t0 + k * period`` after tick ``k``, skipping (and
        counting) every deadline already missed. Deadlines are computed from the index, so
        they do not drift."""
        nk = k + 1
        now = self.clock.now()
        if now > t0 + nk * self.period:
            missed = math.floor((now - (t0 + nk * self.period)) / self.period) + 1
            nk += missed
            self.stats.overruns += missed
            self.stats.late_ticks += 1
            n = self.limit("overrun", now)
            if n is not None:
                log.warning(
                    "tick_overrun", t=now, missed=missed, overruns=self.stats.overruns, suppressed=n
                )
        return nk

    def run(
        self,
        stop: Callable[[], bool] = lambda: False,
        until: float | None = None,
        origin: float | None = None,
    ) -> None:
        """Tick until ``stop()`` is true or the clock reaches ``until``; then shut down.

        The deadlines are ``origin + k * period`` (default: the clock's time now), from the
        first at or after now: a simulated run whose clock starts before its scenario (a
        walker standing first) keeps the scenario's tick times exact."""
        now = self.clock.now()
        t0 = now if origin is None else origin
        self.resume()
        if isinstance(self.recorder, Recorder):
            self.recorder.continuation = self._continuation
        if self.recorder is not None and not self.recorder.started:
            self.recorder.header(
                dataclasses.asdict(self.cfg),
                self.state.guidance.route,
                self.state.goal,
                self._start,
            )
        self._health_t0 = now
        self._next_health = now + self.cfg.daemon.health_period_s
        k = 0 if origin is None else math.ceil((now - t0) / self.period - 1e-9)
        self.gc.start(now)
        try:
            while not stop() and (until is None or t0 + k * self.period < until - 1e-9):
                self.tick(t0 + k * self.period)
                self.gc.after_tick(self.clock.now())  # between ticks, never inside one
                k = self.next_index(k, t0)
                self.clock.sleep_until(t0 + k * self.period)
        finally:
            self.gc.stop()
            self.shutdown()

    def shutdown(self) -> None:
        """Command ``Kc`` (DAMP), tell systemd, close the recording. Idempotent."""
        if self.stopping:
            return
        self.stopping = True
        self.notifier.notify(stopping=1, status="stopping: brakes on Kc")
        kc = self.env.planner.Kc
        try:
            frame = self.tx.encode(
                "BrakeCommand",
                {
                    "mode": BrakeMode.DAMP,
                    "K_r": kc[0],
                    "K_l": kc[1],
                    "torque_limit": self.cfg.brake.torque_max_Nm,
                },
            )
            self.port.send(frame.arbitration_id, frame.data, timeout=0.05)
        except Exception as exc:  # the brake node's own timeout applies Kc anyway
            log.error("shutdown_send_failed", error=f"{type(exc).__name__}: {exc}")
        log.info(
            "stopped",
            ticks=self.stats.ticks,
            overruns=self.stats.overruns,
            replans=self.state.replans,
        )
        if self.recorder is not None:
            self.recorder.close()
        if self.state_file is not None:
            self._persist(self.clock.now(), force=True)
            self.state_file.close()

    # -- the pose across restarts (walkerd.daemon.persistence) ------------------------------

    def resume(self) -> None:
        """Begin from the state directory's snapshot: resumed, stood by (POSE_UNKNOWN) or a
        first start, logged. Once, before the first tick; nothing without a state file."""
        if self.state_file is None or self._resumed:
            return
        self._resumed = True
        data, error = self.state_file.read(persistence.MAX_BYTES)
        now, wall = self.clock.now(), self.wall()
        r = persistence.resume(data, error, self.cfg, self.config_id, now, wall)
        if r.state is not None:
            self.state = r.state
        self._start = r.header
        emit = log.warning if r.event == "resume_refused" else log.info
        emit(r.event, t=now, path=str(self.state_file.path), **r.fields)

    def _continuation(self) -> dict[str, Any]:
        """A rotated recording file's header: the whole state before the tick whose record
        begins the file, and the last frame of each message that had set the receiver's
        alive counter then (a replay decodes them first): the file replays on its own, bit
        for bit. A state the checkpoint cannot write: the pose snapshot (it replays as a
        resume would, not bit for bit), logged."""
        state, seen = self._before if self._before is not None else (self.state, self._counted)
        try:
            counted = [[i, d.hex()] for i, d in seen.items()]
            return {"state": persistence.checkpoint(state), "receiver": counted}
        except TypeError as exc:
            log.warning("recording_checkpoint_failed", error=str(exc))
        t = self.clock.now()
        snap = persistence.take(self.state, self.config_id, t, self.wall())
        return {} if snap is None else {"resume": {"snapshot": persistence.as_record(snap), "t": t}}

    def _persist(self, now: float, force: bool = False) -> None:
        """The snapshot, every ``daemon.state_period_s`` from the first tick with a pose (or
        now if ``force``). Never raises: a failure is logged (rate-limited), the loop goes on."""
        if self.state_file is None or not (force or now >= self._next_snapshot - TIME_EPS):
            return
        try:
            snap = persistence.take(self.state, self.config_id, now, self.wall())
            if snap is None:
                return
            period = self.cfg.daemon.state_period_s
            self._next_snapshot = self._next(self._next_snapshot, now, period)
            self.state_file.save(persistence.encode(snap))
        except Exception as exc:  # a bug in the snapshot must not stop the loop
            n = self.limit("snapshot", now)
            if n is not None:
                log.error("snapshot_failed", error=f"{type(exc).__name__}: {exc}", suppressed=n)


class GcPoints:
    """Python's garbage collector kept out of the tick. ``start`` collects once, freezes
    what start-up made (``gc.freeze``: never scanned again) and turns the automatic
    collector off; ``after_tick``, between ticks, collects the young generation every
    ``every_ticks`` ticks and everything every ``full_period_s`` (s); ``stop`` restores the
    collector. ``every_ticks`` 0: the automatic collector is left alone. ``cpu`` is the
    clock's CPU time (s): the cost of each collection, reported by ``report``."""

    _active = 0  # loops running with the collector off (it is process-wide)
    _was_enabled = True

    def __init__(self, every_ticks: int, full_period_s: float, cpu: Callable[[], float]) -> None:
        self.every, self.full_period, self.cpu = every_ticks, full_period_s, cpu
        self.active = False
        self.ticks = 0
        self.next_full = math.inf
        self.cost = Window(4096)
        """CPU time of each collection since the last report, s."""
        self.counts = {"young": 0, "full": 0, "collected": 0}
        self.cpu_total_s = 0.0

    def start(self, now: float) -> None:
        if self.every <= 0 or self.active:
            return
        if GcPoints._active == 0:
            GcPoints._was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        GcPoints._active += 1
        self.active = True
        self.next_full = now + self.full_period

    def after_tick(self, now: float) -> None:
        """The collection point after a tick at ``now`` (s), if one is due."""
        if not self.active:
            return
        self.ticks += 1
        if now >= self.next_full - TIME_EPS:
            self.next_full = now + self.full_period
            self._collect(2, "full")
        elif self.ticks % self.every == 0:
            self._collect(0, "young")

    def _collect(self, generation: int, kind: str) -> None:
        c0 = self.cpu()
        self.counts["collected"] += gc.collect(generation)
        cost = self.cpu() - c0
        self.counts[kind] += 1
        self.cost.add(cost)
        self.cpu_total_s += cost

    def stop(self) -> None:
        if not self.active:
            return
        self.active = False
        GcPoints._active -= 1
        if GcPoints._active == 0:
            gc.unfreeze()
            if GcPoints._was_enabled:
                gc.enable()

    def report(self) -> dict[str, Any]:
        """Collections and their CPU time since the last report (the health line)."""
        out = {
            "mode": "points" if self.active else "automatic",
            **self.counts,
            "cpu_s": self.cost.stats(),
            "garbage": len(gc.garbage),
        }
        self.counts = {"young": 0, "full": 0, "collected": 0}
        self.cost.clear()
        return out
