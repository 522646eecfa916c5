"""The plant emulator: the walker and its three firmware nodes on a CAN bus.

:class:`PlantEmulator` plays the encoder, force-sensor and brake nodes over a
:class:`~walkerd.io.bus.CanPort`, against the walker dynamics of eq. (9) integrated with
:class:`~walkerd.sim.plant.Plant` (RK4, 1 ms, brake saturation, wheel slip). Time comes only
from :meth:`PlantEmulator.advance_to`; there is no wall clock inside, and every random effect
is seeded (``sensors.seed``), so a run with the same calls is identical.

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
3. *User.* The stop criterion (:func:`~walkerd.control.guidance.goal_reached` on the true
   pose, for the scenario's goal or last waypoint, ``path.goal_tolerance_m``) is tested;
   once met (:attr:`reached_at`) the user stops pushing for good.
4. *Nodes, transmit.* Each node's cyclic messages go out at their DBC cycle times with a
   fixed phase (:data:`PHASE_MS`, ms after each period start), through the fault injector
   (:mod:`walkerd.rig.faults`). ``EncoderData``: ``floor(angle / 2 pi * CountsPerRev)`` of
   the accumulated wheel angles (slip included), wrapped to int24 (the DBC's
   ``CountsPerRev``, not the scenario's ``encoder_cpr``, which is walker-sim's).
   ``HandleForce``: the user's force plus ``force_bias_N`` plus Gaussian noise
   ``force_noise_N`` (one draw per sample, drawn even when a fault withholds the frame),
   clipped to the DBC range with ``saturated`` set at or beyond it, ``valid`` 1.
   ``BrakeStatus``: applied mode, torques (positive opposing forward rolling), fallback.
   Heartbeats: node id, ``OPERATIONAL``. Then the foreign node's frames due (a
   ``foreign_command`` fault), on the same port.
5. A :meth:`trace` row every 10 ms, then one RK4 step with the gains applied.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

from firmware_protocol import (
    BrakeFallbackReason,
    BrakeMode,
    Frame,
    FrameStatus,
    Node,
    NodeState,
    Receiver,
    load,
)
from walkerd.config import WalkerConfig
from walkerd.control.guidance import goal_reached
from walkerd.io.bus import Port
from walkerd.rig.faults import EMULATED_NODES, ForeignSender, Transmitter, node_messages
from walkerd.sim.plant import Plant, PlantState
from walkerd.sim.scenario import Scenario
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
}
"""Send phase of each node message within its period, ms: deterministic staggering."""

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
    """The user's push: the scenario's profile until the goal is reached, then nothing."""

    def __init__(self, profile: Callable[[float], float]) -> None:
        self.profile, self.stopped = profile, False

    def __call__(self, t: float) -> float:
        return 0.0 if self.stopped else self.profile(t)


class PlantEmulator:
    """The walker and its encoder, force and brake nodes on ``port`` (module docstring).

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
    ) -> None:
        """``history``: keep only the last ``history`` trace rows and gain changes (a long
        real-time run, whose memory must not grow); ``None`` keeps them all."""
        self.port, self.scenario, self.cfg = port, scenario, cfg
        self.start_time = float(start_time)
        self.proto = proto = load()
        self.plant = plant_for(scenario, cfg)
        self.h = self.plant.h
        self._plants: dict[float, Plant] = {}
        self._user = _User(scenario.force_profile())
        gx, gy, gth = scenario.final_goal
        self.goal: Pose = (float(gx), float(gy), float(gth))
        self._rng = np.random.default_rng(scenario.sensors.seed)
        self._tx = Transmitter(scenario.faults, scenario.sensors.seed, proto, self.h)
        self.foreign = ForeignSender(scenario.faults, cfg.brake.torque_max_Nm, proto, self.h)
        self._loopback: list[tuple[int, bytes]] = []  # the foreign BrakeCommands, to our brake
        self._rx = Receiver(proto, node=Node.BRAKE)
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
        self._schedule = []
        for name in node_messages("all", proto):
            period = round(proto.message(name).period_s / self.h)
            self._schedule.append((name, period, PHASE_MS.get(name, 0) % period))
        self._node_ids = {f"Heartbeat_{n}": n for n in EMULATED_NODES}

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
        return self.start_time + self._k * self.h

    @property
    def fallback_time(self) -> float:
        """Time (s) the brake node has spent in its own fallback."""
        return self._fallback_ticks * self.h

    def advance_to(self, t: float) -> None:
        """Advance the world to absolute time ``t`` (s) in 1 ms steps (module docstring).

        Every tick up to and including the last one at or before ``t`` is processed; a
        ``t`` in the past does nothing.
        """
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
        if self.reached_at is None and goal_reached(
            ps.x,
            ps.y,
            self.goal,
            self.cfg.path.goal_tolerance_m,
        ):
            self.reached_at = t
            self._user.stopped = True
        for name, period, phase in self._schedule:
            if k % period == phase:
                self._tx.produce(k, name, self._signals(name, tau))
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
        """Applied wheel torques now (N m, negative opposing forward rolling)."""
        return self._limited().torques(*self.applied, self.state.v, self.state.w)

    # -- node frames ---------------------------------------------------------------------

    def _signals(self, name: str, tau: float) -> dict[str, float | int | str]:
        ps = self.state
        if name == "EncoderData":
            return {
                "fault_r": 0,
                "fault_l": 0,
                "counts_r": self._counts(ps.wheel_r),
                "counts_l": self._counts(ps.wheel_l),
            }
        if name == "HandleForce":
            sn = self.scenario.sensors
            F = self._user(tau) + sn.force_bias_N
            if sn.force_noise_N > 0:
                F += float(self._rng.normal(0.0, sn.force_noise_N))
            lo, hi = self._force_range
            return {"valid": 1, "saturated": int(not lo < F < hi), "force": min(max(F, lo), hi)}
        if name == "BrakeStatus":
            tr, tl = self._torques()
            lo, hi = self._torque_range
            return {
                "mode": BrakeMode.DAMP if self.brake_fallback else self._cmd_mode,
                "torque_r": min(max(-tr, lo), hi),
                "torque_l": min(max(-tl, lo), hi),
                "fallback_active": int(self.brake_fallback),
                "fallback_reason": self.fallback_reason,
                "fault_servo_r": 0,
                "fault_servo_l": 0,
                "fault_overcurrent": 0,
                "fault_overtemperature": 0,
                "fault_undervoltage": 0,
                "fault_position_sensor": 0,
            }
        node = self._node_ids[name]
        return {"node_id": node, "state": NodeState.OPERATIONAL}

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
