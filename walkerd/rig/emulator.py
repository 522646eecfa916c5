"""The plant emulator: the walker and its firmware nodes on a CAN bus.

:class:`PlantEmulator` plays the encoder, force-sensor, brake, gyro (``sensors.gyro``, on by
default) and localiser (``sensors.pose_fix``, off by default) nodes over a
:class:`~walkerd.io.bus.CanPort`, against the walker dynamics of eq. (9) integrated with
:class:`~walkerd.sim.plant.Plant` (RK4, 1 ms, brake saturation, wheel slip). Time comes only
from :meth:`PlantEmulator.advance_to`; there is no wall clock inside, and every random effect
is seeded (``sensors.seed``), so a run with the same calls is identical. The force noise, the
gyro noise and the pose-fix noise each have their own generator (:func:`sensor_rng`), so one
sensor's configuration never changes another's draws.

**Time.** The world moves on a 1 ms grid of *ticks*; tick ``k`` is absolute time
``start_time + k h`` and scenario time ``k h`` (force profile, fault windows). At each tick,
in this order:

1. *Brake node, receive.* The port is drained; ``BrakeCommand`` frames are classified by a
   :class:`firmware_protocol.Receiver` (node ``BRAKE``), other ids are ignored. A frame is
   taken at the first tick processed after it was sent. The foreign ``BrakeCommand`` frames of
   a ``foreign_command`` fault sent in the previous tick come first (the port does not hear
   its own frames: they are handed to the brake node), and are obeyed as any valid command
   (the E2E counter is checked across both senders, as a real node's receiver does); each
   fresh command from the bus is heard by the foreign node
   (:class:`~walkerd.rig.faults.ForeignSender`). A fresh command is applied:
   ``GUIDE`` and ``DAMP`` the sent ``K_r``, ``K_l``; ``RELEASE`` zero gains; ``HOLD`` the
   holding gain of :func:`hold_gain` on both wheels (the stiffest viscous gain the 1 kHz
   integration resolves; with the torque limit it stands for the DBC's "static holding
   torque torque_limit": the walker creeps at a fraction of a mm/s below it). The torque
   limit is ``min(brake.torque_max_Nm, torque_limit)``.
2. *Brake node, timeout.* With no fresh command for longer than ``BrakeCommand``'s DBC
   timeout (and from boot until the first one) the node runs its own fallback: ``Kc`` of the
   config on both wheels, its own torque limit ``brake.torque_max_Nm``, ``BrakeStatus``
   reporting mode ``DAMP``, ``fallback_active`` 1 and ``fallback_reason``
   ``COMMAND_TIMEOUT``, or ``COMMAND_E2E_ERROR`` when ``BrakeCommand`` frames did arrive
   within the timeout but none was valid (CRC, length, range or repeated counter). So a
   killed daemon leaves the walker damped.
3. *User.* The user stops pushing for good (:attr:`reached_at`) when the true walker crosses
   the goal line (through the scenario's goal or last waypoint, normal to its heading; Table
   I's "pose when y = 6"), anywhere along it, from behind (:meth:`_crossed_goal_line`: a walk
   that starts past the line goes on until it comes back through it), or comes within
   ``path.goal_tolerance_m`` of the goal. This is the person's stop, not walkerd's: a walker
   that believes it is elsewhere is stopped where the line is.
4. *Nodes, transmit.* Each node's cyclic messages go out at their DBC cycle times (the gyro's
   ``ImuData`` every ``sensors.gyro.period_s``, the localiser's ``PoseFix`` every
   ``sensors.pose_fix.period_s``) with a fixed phase (:data:`PHASE_MS`, ms after each period
   start), through the fault injector (:mod:`walkerd.rig.faults`). A node whose sensor is
   ``null`` in the scenario (gyro, pose fix) is not fitted: none of its frames, heartbeat
   included. The sensor frames (encoder, force, gyro, pose fix) carry the walker's state
   and the user's force of ``sensors.delay_s`` earlier (a history of the last ``delay_s``
   of samples; before the run had lasted that long, the state at its start): a transport
   delay; with 0 they carry the state now. ``EncoderData``:
   ``floor(angle / 2 pi * CountsPerRev)`` of the accumulated wheel angles (slip included),
   wrapped to int24 (the DBC's ``CountsPerRev``, not the scenario's ``encoder_cpr``, which
   is walker-sim's). ``HandleForce``: the user's force plus ``force_bias_N`` plus Gaussian
   noise ``force_noise_N`` (one draw per sample, drawn even when a fault withholds the
   frame), clipped to the DBC range with ``saturated`` set at or beyond it, ``valid`` 1.
   ``ImuData``: the true yaw rate ``w`` plus ``bias_radps`` plus Gaussian noise
   ``noise_radps`` (one draw per sample, drawn as the force's), clipped likewise,
   ``valid`` 1. ``PoseFix``: the true pose plus Gaussian noise (``noise_m`` on x and on y,
   ``noise_rad`` on theta; three draws per fix, x, y, theta), theta wrapped to
   ``[-pi, pi]``, ``sigma_xy`` and ``sigma_theta`` the noises (within the DBC scales: at
   least their smallest value, at most their largest); no fix (no frame, the draws still
   made) while the noisy position is outside the DBC's range of x or y (off the map).
   ``BrakeStatus``: applied mode, torques (positive opposing forward rolling), fallback
   (not delayed). Heartbeats: node id, ``OPERATIONAL``. Then the foreign node's frames due
   (a ``foreign_command`` fault), on the same port.
5. A :meth:`trace` row every 10 ms, then one RK4 step with the gains applied.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from firmware_protocol import (
    BrakeFallbackReason,
    BrakeMode,
    Frame,
    FrameStatus,
    Node,
    NodeState,
    Protocol,
    Receiver,
    load,
)
from walkerd.config import WalkerConfig
from walkerd.control.route import past_line
from walkerd.io.bus import Port
from walkerd.rig.faults import EMULATED_NODES, ForeignSender, Transmitter, node_messages
from walkerd.sim.plant import Plant, PlantState
from walkerd.sim.scenario import Scenario, SensorSpec
from walkerd.sim.simulator import PLANT_COLUMNS, plant_for

Pose = tuple[float, float, float]
GainChange = tuple[float, float, float, str]
"""A change of the applied gains: time (s), K_r, K_l (N m s/rad), and its source."""

TRACE_COLUMNS = (*PLANT_COLUMNS, "brake_fallback")
TRACE_TICKS = 10  # a trace row every 10 ms

PHASE_MS = {
    "EncoderData": 0,
    "HandleForce": 1,
    "BrakeStatus": 2,
    "Heartbeat_ENCODER": 3,
    "Heartbeat_FORCE": 4,
    "Heartbeat_BRAKE": 5,
    "ImuData": 6,
    "PoseFix": 7,
    "Heartbeat_IMU": 8,
    "Heartbeat_LOCALISER": 9,
}
"""Send phase of each node message within its period, ms: deterministic staggering (modulo
the period when it is shorter)."""

GYRO_STREAM, POSE_FIX_STREAM = 1, 2
"""The spawn keys of the gyro's and the localiser's noise generators (:func:`sensor_rng`)."""


def sensor_rng(seed: int, stream: int) -> np.random.Generator:
    """The noise generator of one sensor: ``sensors.seed`` with spawn key ``stream``,
    independent of the force noise's ``default_rng(seed)`` and of the faults'
    ``default_rng([seed, i + 1])``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


class Sample(NamedTuple):
    """What the sensor nodes measure at one tick: wheel angles (rad), the user's force (N),
    the pose (m, m, rad) and the yaw rate (rad/s)."""

    wheel_r: float
    wheel_l: float
    force: float
    x: float
    y: float
    theta: float
    w: float


_INVALID_COMMAND = frozenset(
    {
        FrameStatus.CRC_ERROR,
        FrameStatus.WRONG_LENGTH,
        FrameStatus.OUT_OF_RANGE,
        FrameStatus.REPEATED,
    }
)


def hold_gain(plant: Plant) -> float:
    """The ``HOLD`` gain (N m s/rad): ``min(m r^2, I r^2 / b^2) / (2 h)``, the gain whose
    stiffest mode has ``lambda h = 1`` in the RK4 step (stable and resolved)."""
    p = plant.params
    return min(p.m * p.r**2, p.I * p.r**2 / p.b**2) / (2.0 * plant.h)


class _User:
    """The user's push: nothing for the first ``wait`` seconds (the walker stands), then the
    scenario's profile (its time from there) until the goal is reached, then nothing."""

    def __init__(self, profile: Callable[[float], float], wait: float = 0.0) -> None:
        self.profile, self.stopped, self.wait = profile, False, wait

    def __call__(self, t: float) -> float:
        if self.stopped or t < self.wait:
            return 0.0
        return self.profile(t - self.wait)


SENSOR_MESSAGES = ("ImuData", "PoseFix")
"""Messages sent at the scenario's sensor periods, not the DBC's."""


def node_schedule(proto: Protocol, sn: SensorSpec, h: float) -> list[tuple[str, int, int]]:
    """The emulated nodes' messages as ``(name, period, phase)`` in plant steps of ``h``
    (s): the DBC's periods, the scenario's for its sensors (:data:`SENSOR_MESSAGES`); a node
    not fitted (its sensor null in the scenario) sends nothing."""
    absent = {Node.IMU} if sn.gyro is None else set()
    absent |= {Node.LOCALISER} if sn.pose_fix is None else set()
    periods = {
        "ImuData": sn.gyro.period_s if sn.gyro is not None else None,
        "PoseFix": sn.pose_fix.period_s if sn.pose_fix is not None else None,
    }
    schedule = []
    for name in node_messages("all", proto):
        if proto.message(name).senders[0] in absent:
            continue
        period_s = periods.get(name) or proto.message(name).period_s
        period = max(1, round(period_s / h))
        schedule.append((name, period, PHASE_MS.get(name, 0) % period))
    return schedule


class PlantEmulator:
    """The walker and its encoder, force, brake, gyro and localiser nodes on ``port`` (module
    docstring).

    Public state: :attr:`state` (true :class:`PlantState`), :attr:`applied` (gains applied
    now, N m s/rad), :attr:`torque_limit` (N m), :attr:`brake_fallback`, :attr:`reached_at`
    (absolute time the stop criterion was met), :attr:`gain_log` (every change of the
    applied gains: ``(t, K_r, K_l, source)``, source ``"command"`` or ``"timeout"``; the
    first entry is the boot fallback), :attr:`time` (absolute time of the last tick
    processed), :attr:`fallback_time` (s spent in the brake node's fallback).
    """

    def __init__(
        self,
        port: Port,
        scenario: Scenario,
        cfg: WalkerConfig,
        *,
        start_time: float = 0.0,
        history: int | None = None,
        stand_s: float = 0.0,
    ) -> None:
        """``history``: keep only the last ``history`` trace rows and gain changes (a long
        real-time run, whose memory must not grow); ``None`` keeps them all. ``stand_s``: the
        walker stands that long (s) before the scenario starts (its push and its faults): the
        daemon is up and learns the gyro's bias meanwhile; :attr:`walk_start` is then."""
        self.port, self.scenario, self.cfg = port, scenario, cfg
        self.start_time = float(start_time)
        self.proto = proto = load()
        self.plant = plant_for(scenario, cfg)
        self.h = self.plant.h
        # Times are (k0 + k) h on the plant's grid when the start is on it (a run whose clock
        # starts before its scenario, at -stand_s, has the times of one started at 0).
        k0 = round(self.start_time / self.h)
        self._k0: int | None = k0 if abs(self.start_time - k0 * self.h) < 1e-9 else None
        self._plants: dict[float, Plant] = {}
        self.stand_s = float(stand_s)
        self._user = _User(scenario.force_profile(), self.stand_s)
        faults = tuple(replace(f, start_s=f.start_s + self.stand_s) for f in scenario.faults)
        gx, gy, gth = scenario.final_goal
        self.goal: Pose = (float(gx), float(gy), float(gth))
        sn = scenario.sensors
        self._rng = np.random.default_rng(sn.seed)
        self._gyro_rng = sensor_rng(sn.seed, GYRO_STREAM)
        self._fix_rng = sensor_rng(sn.seed, POSE_FIX_STREAM)
        self.foreign = ForeignSender(faults, cfg.brake.torque_max_Nm, proto, self.h)
        self._loopback: list[tuple[int, bytes]] = []  # the foreign BrakeCommands, to our brake
        self._rx = Receiver(proto, node=Node.BRAKE)
        self._read_dbc(proto)
        self._schedule = node_schedule(proto, sn, self.h)
        periods = {n: p * self.h for n, p, _ in self._schedule if n in SENSOR_MESSAGES}
        self._tx = Transmitter(faults, sn.seed, proto, self.h, periods)
        self._node_ids = {f"Heartbeat_{n}": n for n in EMULATED_NODES}
        delay = round(sn.delay_s / self.h)
        # The last ``delay`` ticks' samples and this tick's (None: no delay, sampled now).
        self._delayed: deque[Sample] | None = deque(maxlen=delay + 1) if delay > 0 else None
        self._start_state(scenario, cfg, history)

    def _read_dbc(self, proto: Protocol) -> None:
        """What the nodes take from walker.dbc: ids, timeouts, counts and ranges."""
        cmd = proto.message("BrakeCommand")
        self._cmd_id = cmd.frame_id
        self._timeout_k = round(cmd.timeout_s / self.h)
        sig = proto.message("EncoderData").signal("counts_r")
        self.counts_per_rev = int(sig.attributes["CountsPerRev"])
        self._counts_mod = 1 << sig.length
        fsig = proto.message("HandleForce").signal("force")
        self._force_range = (fsig.minimum, fsig.maximum)
        tsig = proto.message("BrakeStatus").signal("torque_r")
        self._torque_range = (tsig.minimum, tsig.maximum)
        self._no_faults = dict.fromkeys(proto.message("BrakeStatus").fault_flags, 0)
        ysig = proto.message("ImuData").signal("yaw_rate")
        self._yaw_range = (ysig.minimum, ysig.maximum)
        fix = proto.message("PoseFix")
        self._fix_signals = {n: fix.signal(n) for n in ("x", "y", "sigma_xy", "sigma_theta")}

    def _start_state(self, scenario: Scenario, cfg: WalkerConfig, history: int | None) -> None:
        """The walker at the scenario's start, standing; the brake node booted in its
        fallback (Kc, the command timeout); the logs empty (``history``: their bound)."""
        self.state = PlantState(*scenario.start, 0.0, 0.0)
        self._k = 0
        self._done = False  # tick self._k processed
        self._last_cmd_k: int | None = None
        self._last_bad_k: int | None = None
        self._cmd_mode = BrakeMode.DAMP
        self._cmd: Mapping[str, float | int] = {}
        Kc = cfg.controller.Kc
        self.applied: tuple[float, float] = (float(Kc[0]), float(Kc[1]))
        self.torque_limit = cfg.brake.torque_max_Nm
        self.brake_fallback = True
        self.fallback_reason = BrakeFallbackReason.COMMAND_TIMEOUT
        self.reached_at: float | None = None
        self._behind_goal = past_line((self.state.x, self.state.y), self.goal) < 0.0
        first: GainChange = (self.start_time, *self.applied, "timeout")
        # A list (sliceable) for a whole run; a bounded deque when ``history`` caps memory.
        self.gain_log: list[GainChange] | deque[GainChange] = (
            [first] if history is None else deque([first], maxlen=history)
        )
        self.commands = 0  # fresh BrakeCommand frames received
        self._fallback_ticks = 0
        self._rows: list[tuple[float, ...]] | deque[tuple[float, ...]] = (
            [] if history is None else deque(maxlen=history)
        )

    # -- time ----------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Absolute time (s) of the current tick."""
        if self._k0 is not None:
            return (self._k0 + self._k) * self.h
        return self.start_time + self._k * self.h

    @property
    def walk_start(self) -> float:
        """Absolute time (s) the scenario starts: after the walker has stood ``stand_s``."""
        return self.start_time + self.stand_s

    @property
    def fallback_time(self) -> float:
        """Time (s) the brake node has spent in its own fallback."""
        return self._fallback_ticks * self.h

    def advance_to(self, t: float) -> None:
        """Advance the world to absolute time ``t`` (s) in 1 ms steps (module docstring).

        Every tick up to and including the last one at or before ``t`` is processed; a
        ``t`` in the past does nothing.
        """
        if self._k0 is not None:
            target = math.floor(t / self.h + 1e-6) - self._k0
        else:
            target = math.floor((t - self.start_time) / self.h + 1e-6)
        while self._k < target:
            if not self._done:
                self._tick()
            self._step()
        if self._k == target and not self._done:
            self._tick()

    def _limited(self) -> Plant:
        """The plant with the torque limit applied now."""
        lim = self.torque_limit
        plant = self._plants.get(lim)
        if plant is None:
            plant = self._plants[lim] = replace(self.plant, torque_max=lim)
        return plant

    def _step(self) -> None:
        self._limited().advance(self.state, *self.applied, self._user, self._k * self.h, 1)
        if self.brake_fallback:
            self._fallback_ticks += 1
        self._k += 1
        self._done = False

    def _tick(self) -> None:
        k, t, tau = self._k, self.time, self._k * self.h
        self._receive(k, t)
        self._brake_law(k, t)
        ps = self.state
        if self.reached_at is None and self._crossed_goal_line(ps):
            self.reached_at = t
            self._user.stopped = True
        if self._delayed is not None:
            self._delayed.append(self._sample(tau))
        sample: Sample | None = None
        for name, period, phase in self._schedule:
            if k % period == phase:
                if sample is None:
                    sample = self._delayed[0] if self._delayed is not None else self._sample(tau)
                signals = self._signals(name, sample)
                if signals is not None:
                    self._tx.produce(k, name, signals)
        for fid, data in self._tx.release(k):
            self.port.send(fid, data)
        for fid, data in self.foreign.release(k):
            self.port.send(fid, data)
            if fid == self._cmd_id:  # the port does not hear itself: our brake node must
                self._loopback.append((fid, data))
        if k % TRACE_TICKS == 0:
            tr, tl = self._torques()
            self._rows.append(
                (
                    t,
                    ps.x,
                    ps.y,
                    ps.theta,
                    ps.v,
                    ps.w,
                    self._user(tau),
                    *self.applied,
                    tr,
                    tl,
                    float(self.brake_fallback),
                )
            )
        self._done = True

    # -- brake node ----------------------------------------------------------------------

    def _receive(self, k: int, t: float) -> None:
        # The foreign node's BrakeCommands of the last tick first (sent before the others
        # arrived): the brake node obeys them as it obeys any valid one.
        looped, self._loopback = self._loopback, []
        for fid, data in looped:
            self._command(k, t, fid, data)
        for fr in self.port.drain():
            if (
                fr.frame_id != self._cmd_id
                or fr.is_extended_id
                or fr.is_error_frame
                or fr.is_remote_frame
            ):
                continue
            f = self._command(k, t, fr.frame_id, fr.data)
            if f.fresh:
                self.foreign.heard(k, f.counter)

    def _command(self, k: int, t: float, frame_id: int, data: bytes) -> Frame:
        """One BrakeCommand frame at the brake node, tick ``k``: a fresh one is applied."""
        f = self._rx.decode(frame_id, data, timestamp=t)
        if f.fresh:
            self.commands += 1
            self._last_cmd_k = k
            self._cmd_mode = BrakeMode.from_raw(int(f.signals["mode"]))
            self._cmd = f.signals
        elif f.status in _INVALID_COMMAND:
            self._last_bad_k = k
        return f

    def _crossed_goal_line(self, ps: PlantState) -> bool:
        """The user's stop (module docstring, 3): the walker at ``ps`` has crossed the goal
        line from behind since the last step, or is within the goal tolerance."""
        pos = (ps.x, ps.y)
        behind, was_behind = past_line(pos, self.goal) < 0.0, self._behind_goal
        self._behind_goal = behind
        if math.dist(pos, self.goal[:2]) <= self.cfg.path.goal_tolerance_m:
            return True
        return was_behind and not behind

    def _brake_law(self, k: int, t: float) -> None:
        if self._last_cmd_k is None or k - self._last_cmd_k > self._timeout_k:
            bad = self._last_bad_k is not None and k - self._last_bad_k <= self._timeout_k
            self.fallback_reason = (
                BrakeFallbackReason.COMMAND_E2E_ERROR
                if bad
                else BrakeFallbackReason.COMMAND_TIMEOUT
            )
            self.brake_fallback = True
            Kc = self.cfg.controller.Kc
            gains, lim, source = (
                (float(Kc[0]), float(Kc[1])),
                self.cfg.brake.torque_max_Nm,
                "timeout",
            )
        else:
            self.brake_fallback, self.fallback_reason = False, BrakeFallbackReason.NONE
            c, mode = self._cmd, self._cmd_mode
            lim = min(self.cfg.brake.torque_max_Nm, float(c["torque_limit"]))
            if mode is BrakeMode.RELEASE:
                gains = (0.0, 0.0)
            elif mode is BrakeMode.HOLD:
                g = hold_gain(self.plant)
                gains = (g, g)
            else:
                gains = (float(c["K_r"]), float(c["K_l"]))
            source = "command"
        self.torque_limit = lim
        if gains != self.applied or source != self.gain_log[-1][3]:
            self.applied = gains
            self.gain_log.append((t, *gains, source))

    def _torques(self) -> tuple[float, float]:
        """Applied wheel torques now (N m, negative opposing forward rolling): the brakes'
        actual (lagged, calibrated-off) gains (:meth:`Plant.applied_torques`)."""
        return self._limited().applied_torques(self.state)

    # -- node frames ---------------------------------------------------------------------

    def _sample(self, tau: float) -> Sample:
        """What the sensors measure now (scenario time ``tau``, s)."""
        ps = self.state
        return Sample(ps.wheel_r, ps.wheel_l, self._user(tau), ps.x, ps.y, ps.theta, ps.w)

    def _signals(self, name: str, sample: Sample) -> dict[str, float | int | str] | None:
        """The signals of node message ``name`` from the sensors' ``sample`` (the brake
        node's from its state now); None: no frame (a pose fix off the map)."""
        if name == "EncoderData":
            return {
                "fault_r": 0,
                "fault_l": 0,
                "counts_r": self._counts(sample.wheel_r),
                "counts_l": self._counts(sample.wheel_l),
            }
        if name == "HandleForce":
            sn = self.scenario.sensors
            F = sample.force + sn.force_bias_N
            if sn.force_noise_N > 0:
                F += float(self._rng.normal(0.0, sn.force_noise_N))
            lo, hi = self._force_range
            return {"valid": 1, "saturated": int(not lo < F < hi), "force": min(max(F, lo), hi)}
        if name == "ImuData":
            return self._gyro(sample)
        if name == "PoseFix":
            return self._pose_fix(sample)
        if name == "BrakeStatus":
            tr, tl = self._torques()
            lo, hi = self._torque_range
            return {
                "mode": BrakeMode.DAMP if self.brake_fallback else self._cmd_mode,
                "torque_r": min(max(-tr, lo), hi),
                "torque_l": min(max(-tl, lo), hi),
                "fallback_active": int(self.brake_fallback),
                "fallback_reason": self.fallback_reason,
                **self._no_faults,
            }
        node = self._node_ids[name]
        return {"node_id": node, "state": NodeState.OPERATIONAL}

    def _gyro(self, sample: Sample) -> dict[str, float | int | str]:
        g = self.scenario.sensors.gyro
        assert g is not None  # scheduled only with a gyro
        rate = sample.w + g.bias_radps
        if g.noise_radps > 0:
            rate += float(self._gyro_rng.normal(0.0, g.noise_radps))
        lo, hi = self._yaw_range
        return {
            "valid": 1,
            "saturated": int(not lo < rate < hi),
            "yaw_rate": min(max(rate, lo), hi),
        }

    def _pose_fix(self, sample: Sample) -> dict[str, float | int | str] | None:
        pf = self.scenario.sensors.pose_fix
        assert pf is not None  # scheduled only with a localiser
        nx, ny, nth = (float(n) for n in self._fix_rng.standard_normal(3))
        x, y = sample.x + pf.noise_m * nx, sample.y + pf.noise_m * ny
        sig = self._fix_signals
        if not all(sig[k].minimum <= v <= sig[k].maximum for k, v in (("x", x), ("y", y))):
            return None  # off the localiser's map: no fix
        sxy, sth = sig["sigma_xy"], sig["sigma_theta"]
        return {
            "x": x,
            "y": y,
            "theta": math.remainder(sample.theta + pf.noise_rad * nth, math.tau),
            "sigma_xy": min(max(pf.noise_m, sxy.minimum), sxy.maximum),
            "sigma_theta": min(max(pf.noise_rad, sth.minimum), sth.maximum),
        }

    def _counts(self, angle: float) -> int:
        c = math.floor(angle / (2.0 * math.pi) * self.counts_per_rev)
        half = self._counts_mod // 2
        return (c + half) % self._counts_mod - half

    # -- results -------------------------------------------------------------------------

    def trace(self) -> dict[str, np.ndarray]:
        """Rows every 10 ms (columns :data:`TRACE_COLUMNS`; ``t`` absolute, s)."""
        rows = self._rows
        return {c: np.array([r[i] for r in rows], dtype=float) for i, c in enumerate(TRACE_COLUMNS)}

    def frames_sent(self) -> dict[str, int]:
        """Frames produced per node message (before drops), and the flood frames."""
        return {**self._tx.produced, "flood": self._tx.flooded}

    def summary(self) -> dict[str, object]:
        """Final pose, whether and when (s after start) the goal was reached, fallback time."""
        ps = self.state
        return {
            "final_pose": [ps.x, ps.y, ps.theta],
            "reached": self.reached_at is not None,
            "reached_at_s": None if self.reached_at is None else self.reached_at - self.start_time,
            "time_s": self._k * self.h,
            "brake_fallback_s": self.fallback_time,
            "brake_fallback_now": self.brake_fallback,
            "commands_received": self.commands,
            "send_errors": self.port.send_errors,
        }
