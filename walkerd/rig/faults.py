"""Fault injection for the plant emulator (``walker-plant``): fault specs and the faulty
transmit side of the emulated firmware nodes.

A scenario lists its faults under ``faults:`` (schema in :mod:`walkerd.sim.scenario`). Each
is a :class:`FaultSpec` acting on the frames one node sends (``encoder``: ``EncoderData``,
``Heartbeat_ENCODER``; ``force``: ``HandleForce``, ``Heartbeat_FORCE``; ``brake``:
``BrakeStatus``, ``Heartbeat_BRAKE``; ``imu``: ``ImuData``, ``Heartbeat_IMU``;
``localiser``: ``PoseFix``, ``Heartbeat_LOCALISER``; ``all``: every one), optionally on one
``message`` only, during the window ``start_s <= t < start_s + duration_s`` of scenario
time (seconds since the emulator's start, on the 1 ms grid). Faults change what goes on the
wire, never the plant: a brake node whose transmitter is silent still brakes. A fault on a
node the scenario does not fit (no ``sensors.gyro``, no ``sensors.pose_fix``) does nothing.
The sensor losses: ``silent`` (the gyro or the localiser lost), ``drop``, ``corrupt_crc``;
a stuck sensor: ``freeze`` (the gyro's rate or the localiser's pose held, fresh counters).

Kinds and their parameters (a parameter given to a kind that does not use it is an error):

==================  ========================================================================
``silent``          The node sends nothing (nor releases delayed frames); its alive
                    counters stand still, so its first frame after the window is ``OK``.
``drop``            Frames lost on the bus: not sent, but the sender's counter advances,
                    so the next frame that arrives is ``SKIPPED`` (``lost`` = frames dropped).
``freeze``          Values frozen at the last frame before the window, sent with fresh
                    counters and CRCs (``OK`` frames, stale values: frozen encoder counts
                    look like a stopped walker; no distance is lost after the window, the
                    counts are accumulated; a stuck gyro repeats one rate, a stuck
                    localiser one pose).
``repeat_counter``  The counter does not advance: the frame carries the previous frame's
                    counter (new values, valid CRC), ``REPEATED``. ``duplicate: true``
                    instead sends every frame twice, the copy ``REPEATED``.
``skip_counter``    The counter jumps ``extra`` (1..13, default 1) steps more: ``SKIPPED``
                    with ``lost = extra`` although nothing was lost.
``corrupt_crc``     Byte 0 (the E2E CRC, docs/protocol.md) xored with ``xor`` (default
                    0xFF) after encoding: ``CRC_ERROR``. The counter advances.
``wrong_dlc``       The frame sent with ``dlc`` data bytes (0..8, zero padded; default one
                    byte short): ``WRONG_LENGTH``. A message already ``dlc`` long is
                    unaffected.
``out_of_range``    A raw value outside the signal's DBC range (or VAL_ table), with a valid
                    CRC: ``OUT_OF_RANGE``. ``signal`` names it; by default the message's
                    first payload signal that has such a raw pattern (``HandleForce``
                    ``force`` raw 20001, ``ImuData`` ``yaw_rate`` raw 32001, ``PoseFix``
                    ``x`` raw 62501, ``BrakeStatus`` ``mode`` 4, heartbeats ``node_id``
                    0), else the E2E counter 15 (``EncoderData``: its counts use the whole
                    int24 range). The raw pattern is ``raw_max + 1`` when the signal's width
                    allows it, else ``raw_min - 1``; for a VAL_ table the smallest raw
                    value not in it.
``nan``             The node's measurement is NaN. ``nan_as: pattern`` (default): the
                    measured signals carry the most negative raw pattern of their width,
                    outside the DBC range (``HandleForce``: ``force`` raw -32768 and
                    ``valid`` 0; ``ImuData``: ``yaw_rate`` raw -32768 and ``valid`` 0;
                    ``BrakeStatus``: ``torque_r``, ``torque_l`` raw -32768), classified
                    ``OUT_OF_RANGE``. ``nan_as: flag``: ``HandleForce`` sends ``valid`` 0
                    and ``force`` 0, ``ImuData`` ``valid`` 0 and ``yaw_rate`` 0 (``OK``
                    frames the reader must not use). ``EncoderData`` (either way):
                    ``fault_r`` = ``fault_l`` = 1 and the counts held at the last good
                    frame. ``PoseFix`` (either way: it has no flag): ``x``, ``y``,
                    ``theta`` the pattern, ``OUT_OF_RANGE``. Heartbeats are unaffected.
``delay``           Frames produced in the window are sent ``delay_s`` later (required),
                    in order; later frames queue behind them (a transmit FIFO), so the
                    backlog goes out at once ``delay_s`` after the window; counters are
                    those of production, so the reader sees ``OK`` frames, late.
``flood``           Frames with the unknown id ``flood_id`` (default 0x7FF, must not be in
                    the DBC; 8 zero bytes) at ``rate_hz`` (required, up to 20000 /s; by
                    the end of each 1 ms tick ``ceil(ticks * h * rate_hz)`` in all, from the
                    window's first tick): ``UNKNOWN_ID``. ``node`` and ``message`` do not
                    matter. (The virtual bus has no arbitration: a low flood id does not
                    starve the other frames as it would on a real bus.)
``foreign_command`` A second controller: frames of ``message`` (required: ``BrakeCommand``
                    or ``NodeCommand``, whose only DBC sender is the PC) from a foreign
                    node, ``lag_s`` (default 0.005) after each fresh ``BrakeCommand`` heard
                    on the bus, or at ``rate_hz`` (counted as ``flood``'s), in the window.
                    ``BrakeCommand``: ``mode`` (RELEASE, GUIDE, DAMP, HOLD; default
                    RELEASE), ``K_r``, ``K_l`` (default 0), torque limit
                    ``brake.torque_max_Nm``. ``NodeCommand``: ``command`` (default
                    CLEAR_FAULTS), ``target_node`` (default PC). E2E-valid, with the foreign
                    node's own alive counter per message (a BrakeCommand's starts 7 past
                    the controller's last, so in lock step the brake node takes both
                    senders' frames, ``SKIPPED``). The emulated brake node obeys a foreign
                    BrakeCommand as any valid one. ``node`` does not matter.
``replay``          Right after each frame of an affected message in the window, a byte copy
                    of the frame of that message sent ``after_s`` (required) earlier (the
                    last one sent at or before then), on top of the genuine traffic: an old
                    counter, usually ``SKIPPED`` with many ``lost``, ``OK`` or ``REPEATED``
                    when ``after_s`` is a whole number of counter cycles away.
``spoof``           A second sender: right after each frame of ``message`` (required, E2E
                    protected) in the window, a frame whose alive counter is
                    ``counter_lead`` (1..14, default 1) steps ahead of it (CRC valid), with
                    ``signal`` (required) set to ``value``, or with ``offset`` plus
                    ``offset_per_s`` times the time since the window's start (s) added to
                    its genuine value (clamped to the DBC range). With a lead of one every
                    genuine frame arrives ``REPEATED``, after the spoofed frame of its
                    counter.
``stuck_wheel``     ``EncoderData``: the ``wheel``'s (required: ``left`` or ``right``) counts
                    frozen at their value of the window's first frame; the other wheel's
                    count on. After the window the true counts again (a jump).
``glitch``          ``EncoderData``: ``counts`` (required) added to the ``wheel``'s counts
                    (default both) of every frame in the window (wrapped to int24): a window
                    one period long (``duration_s: 0.01``) glitches one frame.
==================  ========================================================================

Per-frame kinds (``drop``, ``repeat_counter``, ``skip_counter``, ``corrupt_crc``,
``wrong_dlc``, ``out_of_range``, ``nan``) hit every frame of an affected message in the
window, or with ``every: k`` only its k-th, 2k-th, ... frame in the window, and with
``probability: p`` each such frame with probability ``p`` (a generator seeded from the
scenario's ``sensors.seed`` and the fault's index: runs are reproducible).

Everything counts in 1 ms ticks (integers), so a run is deterministic.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from firmware_protocol import MessageCodec, MessageDef, Node, Protocol, SignalDef, Value, load
from firmware_protocol.e2e import COUNTER_BYTE, CRC_BYTE, MAX_COUNTER, next_counter, p11_crc
from walkerd.config import bounded

FaultKind = Literal[
    "silent",
    "drop",
    "freeze",
    "repeat_counter",
    "skip_counter",
    "corrupt_crc",
    "wrong_dlc",
    "out_of_range",
    "nan",
    "delay",
    "flood",
    "foreign_command",
    "replay",
    "spoof",
    "stuck_wheel",
    "glitch",
]
NodeName = Literal["encoder", "force", "brake", "imu", "localiser", "all"]

PER_FRAME_KINDS = frozenset(
    {"drop", "repeat_counter", "skip_counter", "corrupt_crc", "wrong_dlc", "out_of_range", "nan"}
)
EMULATED_NODES = (Node.ENCODER, Node.FORCE, Node.BRAKE, Node.IMU, Node.LOCALISER)
"""The firmware nodes the emulator plays (the DBC's node names)."""
NODES = tuple(n.lower() for n in EMULATED_NODES)
"""Their names in a scenario's ``faults:`` (:data:`NodeName`)."""
COUNTER_SIGNAL = "e2e_counter"
DEFAULT_FLOOD_ID = 0x7FF
FOREIGN_MESSAGES = ("BrakeCommand", "NodeCommand")
"""The messages a ``foreign_command`` fault sends (the DBC's only sender of each: the PC)."""
DEFAULT_FOREIGN_LAG_S = 0.005
FOREVER_S = 1e5

# Which kind uses which optional parameter (the others must stay unset).
_PARAMS: dict[str, frozenset[str]] = {
    "every": PER_FRAME_KINDS,
    "probability": PER_FRAME_KINDS,
    "extra": frozenset({"skip_counter"}),
    "duplicate": frozenset({"repeat_counter"}),
    "xor": frozenset({"corrupt_crc"}),
    "dlc": frozenset({"wrong_dlc"}),
    "signal": frozenset({"out_of_range", "spoof"}),
    "nan_as": frozenset({"nan"}),
    "delay_s": frozenset({"delay"}),
    "rate_hz": frozenset({"flood", "foreign_command"}),
    "flood_id": frozenset({"flood"}),
    "mode": frozenset({"foreign_command"}),
    "K_r": frozenset({"foreign_command"}),
    "K_l": frozenset({"foreign_command"}),
    "command": frozenset({"foreign_command"}),
    "target_node": frozenset({"foreign_command"}),
    "lag_s": frozenset({"foreign_command"}),
    "after_s": frozenset({"replay"}),
    "counter_lead": frozenset({"spoof"}),
    "offset": frozenset({"spoof"}),
    "offset_per_s": frozenset({"spoof"}),
    "value": frozenset({"spoof"}),
    "wheel": frozenset({"stuck_wheel", "glitch"}),
    "counts": frozenset({"glitch"}),
}
ATTACK_WHEELS = {"right": "counts_r", "left": "counts_l"}
"""The ``wheel`` of a ``stuck_wheel`` or ``glitch`` fault, and its EncoderData signal."""


def node_messages(node: str, proto: Protocol | None = None) -> tuple[str, ...]:
    """Cyclic messages sent by emulated ``node`` (``encoder``, ``force``, ``brake``, ``imu``,
    ``localiser``, ``all``)."""
    proto = proto or load()
    nodes = NODES if node == "all" else (node,)
    wanted = {n.upper() for n in nodes}
    return tuple(
        m.name
        for m in proto.messages
        if m.cycle_time is not None and len(m.senders) == 1 and m.senders[0] in wanted
    )


def out_of_range_raw(sig: SignalDef) -> int | None:
    """A raw value of ``sig``'s width outside its DBC range or VAL_ table, or None if none."""
    lo_bits = -(1 << (sig.length - 1)) if sig.signed else 0
    hi_bits = (1 << (sig.length - 1)) - 1 if sig.signed else (1 << sig.length) - 1
    if sig.choices:
        return next((r for r in range(lo_bits, hi_bits + 1) if r not in sig.choices), None)
    if sig.raw_max < hi_bits:
        return sig.raw_max + 1
    if sig.raw_min > lo_bits:
        return sig.raw_min - 1
    return None


def default_out_of_range_signal(msg: MessageDef) -> str:
    """The signal ``out_of_range`` corrupts by default (module docstring)."""
    for s in msg.payload_signals:
        if out_of_range_raw(s) is not None:
            return s.name
    return COUNTER_SIGNAL


@dataclass(frozen=True)
class FaultSpec:
    """One injected fault (kinds and parameters: the module docstring)."""

    kind: FaultKind
    node: NodeName = "all"
    start_s: float = bounded(0.0, 0.0, FOREVER_S, doc="window start, s of scenario time")
    duration_s: float = bounded(
        FOREVER_S,
        0.0,
        FOREVER_S,
        lo_open=True,
        doc="window length, s (default: the rest of the run)",
    )
    message: str | None = None
    every: int | None = bounded(None, 1, 1_000_000, doc="only every k-th frame in the window")
    probability: float | None = bounded(
        None, 0.0, 1.0, lo_open=True, doc="each such frame with this probability"
    )
    extra: int | None = bounded(None, 1, MAX_COUNTER - 1, doc="skip_counter: extra steps")
    duplicate: bool | None = None
    xor: int | None = bounded(None, 1, 255, doc="corrupt_crc: xor mask of byte 0")
    dlc: int | None = bounded(None, 0, 8, doc="wrong_dlc: data bytes sent")
    signal: str | None = None
    nan_as: Literal["pattern", "flag"] | None = None
    delay_s: float | None = bounded(None, 0.0, 60.0, lo_open=True, doc="delay: hold-back, s")
    rate_hz: float | None = bounded(
        None, 0.0, 20_000.0, lo_open=True, doc="flood, foreign_command: frames per second"
    )
    flood_id: int | None = bounded(None, 0, 0x7FF, doc="flood: the unknown 11-bit id")
    mode: str | None = None  # foreign_command BrakeCommand: its mode (default RELEASE)
    K_r: float | None = bounded(None, 0.0, 10.0, doc="foreign_command: right gain, N m s/rad")
    K_l: float | None = bounded(None, 0.0, 10.0, doc="foreign_command: left gain, N m s/rad")
    command: str | None = None  # foreign_command NodeCommand: its command (default CLEAR_FAULTS)
    target_node: str | None = None  # foreign_command NodeCommand: its target (default PC)
    lag_s: float | None = bounded(
        None, 0.0, 1.0, doc="foreign_command: after each heard BrakeCommand, s (default 0.005)"
    )
    after_s: float | None = bounded(
        None, 0.0, 60.0, lo_open=True, doc="replay: age of the frame re-sent, s"
    )
    counter_lead: int | None = bounded(
        None, 1, MAX_COUNTER, doc="spoof: alive-counter steps ahead of the genuine sender"
    )
    offset: float | None = bounded(None, -1e7, 1e7, doc="spoof: added to the signal (its unit)")
    offset_per_s: float | None = bounded(
        None, -1e7, 1e7, doc="spoof: added per second since the window's start (unit/s)"
    )
    value: float | None = bounded(None, -1e7, 1e7, doc="spoof: the signal's value (its unit)")
    wheel: Literal["left", "right"] | None = None  # stuck_wheel, glitch: the wheel
    counts: int | None = bounded(
        None, -(1 << 23), (1 << 23) - 1, doc="glitch: counts added to the wheel's counts"
    )

    def __post_init__(self) -> None:
        for param, kinds in _PARAMS.items():
            if getattr(self, param) is not None and self.kind not in kinds:
                raise ValueError(f"'{param}' does not apply to a {self.kind} fault")
        proto = load()
        if self.kind == "foreign_command":
            return self._check_foreign(proto)
        names = node_messages(self.node, proto)
        if self.message is not None and self.message not in names:
            raise ValueError(
                f"message {self.message!r} is not sent by node {self.node!r} "
                f"(its messages: {', '.join(names)})"
            )
        if self.kind == "delay" and self.delay_s is None:
            raise ValueError("a delay fault needs 'delay_s'")
        if self.kind == "flood":
            if self.rate_hz is None:
                raise ValueError("a flood fault needs 'rate_hz'")
            if proto.get(self.flood_frame_id) is not None:
                raise ValueError(
                    f"flood_id 0x{self.flood_frame_id:03X} is a protocol id "
                    f"({proto.message(self.flood_frame_id).name})"
                )
        self._check_attack(proto)
        if self.signal is not None and self.kind == "out_of_range":
            usable = [
                m
                for m in self.messages(proto)
                if (self.signal == COUNTER_SIGNAL and proto.message(m).protected)
                or any(
                    s.name == self.signal and out_of_range_raw(s) is not None
                    for s in proto.message(m).payload_signals
                )
            ]
            if not usable:
                raise ValueError(
                    f"signal {self.signal!r} of {', '.join(self.messages(proto))} "
                    "has no raw value outside its range"
                )

    def _check_foreign(self, proto: Protocol) -> None:
        """A ``foreign_command``: a PC-only message, the parameters of that message, values
        its DBC signals can carry."""
        if self.message not in FOREIGN_MESSAGES or proto.message(self.message).senders != ("PC",):
            raise ValueError(
                f"a foreign_command fault needs 'message': one of {', '.join(FOREIGN_MESSAGES)}"
            )
        brake = self.message == "BrakeCommand"
        for param, used in (
            ("mode", brake),
            ("K_r", brake),
            ("K_l", brake),
            ("command", not brake),
            ("target_node", not brake),
        ):
            if getattr(self, param) is not None and not used:
                raise ValueError(f"'{param}' does not apply to a foreign {self.message}")
        if self.lag_s is not None and self.rate_hz is not None:
            raise ValueError("a foreign_command takes 'lag_s' or 'rate_hz', not both")
        MessageCodec(proto.message(self.message)).raw(self.foreign_signals(0.0))  # EncodeError

    def foreign_signals(self, torque_limit: float) -> dict[str, Value | str]:
        """The payload of a ``foreign_command``'s frames (``torque_limit``, N m: a
        BrakeCommand's)."""
        if self.message == "BrakeCommand":
            return {
                "mode": self.mode or "RELEASE",
                "K_r": self.K_r or 0.0,
                "K_l": self.K_l or 0.0,
                "torque_limit": torque_limit,
            }
        return {"command": self.command or "CLEAR_FAULTS", "target_node": self.target_node or "PC"}

    def _check_attack(self, proto: Protocol) -> None:
        """``replay``, ``spoof``, ``stuck_wheel``, ``glitch``: their required parameters,
        and messages they can act on (module docstring)."""
        needs = {"replay": "after_s", "stuck_wheel": "wheel", "glitch": "counts"}
        if self.kind in needs and getattr(self, needs[self.kind]) is None:
            raise ValueError(f"a {self.kind} fault needs '{needs[self.kind]}'")
        if self.kind in ("stuck_wheel", "glitch") and "EncoderData" not in self.messages(proto):
            raise ValueError(f"a {self.kind} fault acts on EncoderData (node encoder)")
        if self.kind != "spoof":
            return
        if self.message is None or not proto.message(self.message).protected:
            raise ValueError("a spoof fault needs 'message', an E2E-protected one")
        msg = proto.message(self.message)
        sig = next((x for x in msg.payload_signals if x.name == self.signal), None)
        if sig is None:
            names = ", ".join(x.name for x in msg.payload_signals)
            raise ValueError(f"a spoof fault needs 'signal', one of {names}")
        adds = self.offset is not None or self.offset_per_s is not None
        if (self.value is None) == (not adds):
            raise ValueError("a spoof fault takes 'value', or 'offset' and/or 'offset_per_s'")
        if adds and sig.choices:
            raise ValueError(f"signal {sig.name!r} is a value table: give 'value'")

    @property
    def flood_frame_id(self) -> int:
        return DEFAULT_FLOOD_ID if self.flood_id is None else self.flood_id

    def messages(self, proto: Protocol | None = None) -> tuple[str, ...]:
        """The messages this fault acts on."""
        if self.message is not None:
            return (self.message,)
        return node_messages(self.node, proto)


@dataclass
class _Active:
    """Run-time state of one fault: its window in ticks, frame counts, generator."""

    spec: FaultSpec
    start_k: int
    end_k: int
    messages: frozenset[str]
    rng: np.random.Generator
    seen: dict[str, int] = field(default_factory=dict)
    flood_sent: int = 0
    held: int | None = None  # stuck_wheel: the frozen counts

    def on(self, k: int) -> bool:
        return self.start_k <= k < self.end_k

    def hits(self, name: str) -> bool:
        """Whether this per-frame fault hits the next frame of ``name`` (in the window)."""
        n = self.seen.get(name, 0) + 1
        self.seen[name] = n
        s = self.spec
        if s.every is not None and n % s.every:
            return False
        return s.probability is None or bool(self.rng.random() < s.probability)


class Transmitter:
    """The transmit side of the emulated nodes: E2E counters, fault injection, delay queues.

    :meth:`produce` takes the true physical ``signals`` of a frame due at tick ``k`` (1 ms
    ticks of scenario time); :meth:`release` returns every ``(frame_id, data)`` to put on the
    bus at tick ``k``, in order. Frames are encoded with :class:`MessageCodec` (raw control
    of counter and values) and edited as bytes after encoding. ``periods``: the period (s)
    of a message produced at another period than its DBC cycle time (the emulator's gyro
    and localiser, at the scenario's), for the ``replay`` history.
    """

    def __init__(
        self,
        faults: Sequence[FaultSpec],
        seed: int,
        proto: Protocol | None = None,
        h: float = 1e-3,
        periods: Mapping[str, float] | None = None,
    ) -> None:
        self.proto = proto or load()
        self.h = h
        self._periods = dict(periods or {})
        names = node_messages("all", self.proto)
        self._codecs = {n: MessageCodec(self.proto.message(n)) for n in names}
        self._counter = dict.fromkeys(names, 0)
        self._last_counter: dict[str, int | None] = dict.fromkeys(names, None)
        self._good: dict[str, Mapping[str, Value | str]] = {}
        self._queue: dict[str, deque[tuple[int, int, bytes]]] = {n: deque() for n in names}
        self._out: list[tuple[int, bytes]] = []
        self._faults = [
            _Active(
                f,
                round(f.start_s / h),
                round(f.start_s / h) + round(f.duration_s / h),
                frozenset(f.messages(self.proto)),
                np.random.default_rng([seed, i + 1]),
            )
            for i, f in enumerate(faults)
        ]
        self.produced = dict.fromkeys(names, 0)
        self.dropped = dict.fromkeys(names, 0)
        self.flooded = 0
        self._history = self._replay_history(faults)

    def _active(self, k: int, name: str) -> list[_Active]:
        return [f for f in self._faults if name in f.messages and f.on(k)]

    def produce(self, k: int, name: str, signals: Mapping[str, Value | str]) -> None:
        """Encode the frame of message ``name`` due at tick ``k`` and apply the faults."""
        faults = self._active(k, name)
        kinds = {f.spec.kind for f in faults}
        if "silent" in kinds:
            return
        self.produced[name] += 1
        codec = self._codecs[name]
        msg = codec.definition
        frozen = "freeze" in kinds and name in self._good
        if frozen:
            signals = self._good[name]
        counter = self._counter[name]
        advance, drop, duplicate, counter15, nan = True, False, False, False, None
        xor, dlc = 0, None
        oor: list[str] = []
        for f in faults:
            s = f.spec
            if s.kind not in PER_FRAME_KINDS or not f.hits(name):
                continue
            if s.kind == "drop":
                drop = True
            elif s.kind == "repeat_counter":
                if s.duplicate:
                    duplicate = True
                elif (last := self._last_counter[name]) is not None:
                    counter, advance = last, False
            elif s.kind == "skip_counter":
                counter = (counter + (s.extra or 1)) % (MAX_COUNTER + 1)
            elif s.kind == "corrupt_crc":
                xor ^= 0xFF if s.xor is None else s.xor
            elif s.kind == "wrong_dlc":
                dlc = msg.length - 1 if s.dlc is None else s.dlc
            elif s.kind == "out_of_range":
                oor.append(s.signal or default_out_of_range_signal(msg))
            elif s.kind == "nan":
                nan = s.nan_as or "pattern"
        if not frozen and nan is None:
            self._good[name] = signals
        raw = codec.raw(signals)
        self._wheels(name, faults, raw)
        if nan is not None:
            self._nan(name, raw, nan)
        for sig in oor:
            if sig == COUNTER_SIGNAL:
                counter15 = msg.protected
            elif sig in raw:
                pattern = out_of_range_raw(msg.signal(sig))
                if pattern is not None:
                    raw[sig] = pattern
        data = bytearray(codec.pack(raw, counter if msg.protected else None))
        if msg.protected:
            self._last_counter[name] = counter
            if advance:
                self._counter[name] = next_counter(counter)
            if counter15:
                data[COUNTER_BYTE] |= 0x0F
                data[CRC_BYTE] = p11_crc(data, msg.e2e_data_id)  # type: ignore[arg-type]  # protected
        data[CRC_BYTE] ^= xor
        if dlc is not None:
            data = data[:dlc] + bytes(max(0, dlc - len(data)))
        extras = self._extras(k, name, faults, signals, counter, None if drop else bytes(data))
        if drop:
            self.dropped[name] += 1
        frames = ([] if drop else [bytes(data)] * (2 if duplicate else 1)) + extras
        self._send(k, name, faults, frames)

    def _send(self, k: int, name: str, faults: list[_Active], frames: list[bytes]) -> None:
        """Frames of ``name`` produced at tick ``k``: out now, or behind a delay or queue."""
        if not frames:
            return
        frame_id = self._codecs[name].definition.frame_id
        delay = max(
            (
                round(f.spec.delay_s / self.h)
                for f in faults
                if f.spec.kind == "delay" and f.spec.delay_s is not None
            ),
            default=0,
        )
        q = self._queue[name]
        if delay or q:
            q.extend((k + delay, frame_id, d) for d in frames)
        else:
            self._out.extend((frame_id, d) for d in frames)

    def _replay_history(self, faults: Sequence[FaultSpec]) -> dict[str, deque[tuple[int, bytes]]]:
        """The frames sent of each message a ``replay`` fault acts on, ``(tick, bytes)``, as
        many as its oldest replay reaches back."""
        reach: dict[str, int] = {}
        for f in faults:
            if f.kind == "replay" and f.after_s is not None:
                for n in f.messages(self.proto):
                    period_s = self._periods.get(n) or self.proto.message(n).period_s
                    period = max(1, round(period_s / self.h))
                    frames = round(f.after_s / self.h) // period + 2
                    reach[n] = max(reach.get(n, 0), frames)
        return {n: deque(maxlen=m) for n, m in reach.items()}

    def _extras(
        self,
        k: int,
        name: str,
        faults: list[_Active],
        signals: Mapping[str, Value | str],
        counter: int,
        sent: bytes | None,
    ) -> list[bytes]:
        """The second senders' frames that follow a genuine one of ``name`` at tick ``k`` (its
        alive ``counter``; ``sent``: its bytes, None if dropped): ``replay`` copies of older
        frames, ``spoof`` frames (module docstring). ``sent`` joins the replay history."""
        out, hist = [], self._history.get(name)
        for f in faults:
            s = f.spec
            if s.kind == "replay" and hist and s.after_s is not None:
                then = k - round(s.after_s / self.h)
                old = next((d for kk, d in reversed(hist) if kk <= then), None)
                if old is not None:
                    out.append(old)
            elif s.kind == "spoof":
                out.append(self._spoof(name, s, signals, counter, (k - f.start_k) * self.h))
        if hist is not None and sent is not None:
            hist.append((k, sent))
        return out

    def _spoof(
        self,
        name: str,
        s: FaultSpec,
        signals: Mapping[str, Value | str],
        counter: int,
        elapsed: float,
    ) -> bytes:
        """A ``spoof`` frame: ``signals`` with ``s.signal`` changed, ``counter_lead`` steps
        ahead of the genuine ``counter``; ``elapsed``: s since the window's start."""
        codec = self._codecs[name]
        sig = codec.definition.signal(s.signal)  # type: ignore[arg-type]  # checked: a spoof has one
        if s.value is not None:
            x = s.value
        else:
            x = float(signals[sig.name]) + (s.offset or 0.0) + (s.offset_per_s or 0.0) * elapsed
        x = min(max(x, sig.minimum), sig.maximum)
        vals = {**signals, sig.name: round(x) if sig.is_integer else x}
        lead = 1 if s.counter_lead is None else s.counter_lead
        return codec.encode(vals, (counter + lead) % (MAX_COUNTER + 1))

    def _wheels(self, name: str, faults: list[_Active], raw: dict[str, int]) -> None:
        """``stuck_wheel`` and ``glitch`` on an EncoderData frame's raw counts (in place)."""
        if name != "EncoderData":
            return
        for f in faults:
            s = f.spec
            if s.kind == "stuck_wheel" and s.wheel is not None:
                key = ATTACK_WHEELS[s.wheel]
                f.held = raw[key] if f.held is None else f.held
                raw[key] = f.held
            elif s.kind == "glitch" and s.counts is not None:
                sig = self._codecs[name].definition.signal("counts_r")
                mod, half = 1 << sig.length, 1 << (sig.length - 1)
                keys = ATTACK_WHEELS.values() if s.wheel is None else (ATTACK_WHEELS[s.wheel],)
                for key in keys:
                    raw[key] = (raw[key] + s.counts + half) % mod - half

    def _nan(self, name: str, raw: dict[str, int], mode: str) -> None:
        """A NaN measurement on the wire (module docstring)."""
        if name == "EncoderData":
            good = self._good.get(name)
            if good is not None:
                held = self._codecs[name].raw(good)
                raw["counts_r"], raw["counts_l"] = held["counts_r"], held["counts_l"]
            raw["fault_r"] = raw["fault_l"] = 1
        elif name in ("HandleForce", "ImuData"):
            key = "force" if name == "HandleForce" else "yaw_rate"
            raw["valid"] = 0
            sig = self._codecs[name].definition.signal(key)
            raw[key] = 0 if mode == "flag" else -(1 << (sig.length - 1))
        elif name == "PoseFix":  # no validity flag: the pattern either way
            for s in ("x", "y", "theta"):
                raw[s] = -(1 << (self._codecs[name].definition.signal(s).length - 1))
        elif name == "BrakeStatus":
            for s in ("torque_r", "torque_l"):
                raw[s] = -(1 << (self._codecs[name].definition.signal(s).length - 1))

    def release(self, k: int) -> list[tuple[int, bytes]]:
        """Frames to send at tick ``k``: this tick's, due delayed ones, flood frames."""
        out, self._out = self._out, []
        for name, q in self._queue.items():
            if not q or any(f.spec.kind == "silent" for f in self._active(k, name)):
                continue
            while q and q[0][0] <= k:
                _, fid, data = q.popleft()
                out.append((fid, data))
        for f in self._faults:
            if f.spec.kind == "flood" and f.on(k):
                rate = f.spec.rate_hz or 0.0
                due = math.ceil((k - f.start_k + 1) * self.h * rate - 1e-9)  # by tick end
                while f.flood_sent < due:
                    out.append((f.spec.flood_frame_id, bytes(8)))
                    f.flood_sent += 1
                    self.flooded += 1
        return out


FOREIGN_COUNTER_OFFSET = 7
"""Where a foreign BrakeCommand's counter starts: this many steps past the last counter heard
from the controller (half the cycle of 15), so that in lock step neither sender's frames look
REPEATED to the brake node: it takes both (``SKIPPED``)."""


class ForeignSender:
    """A second controller on the bus: the ``foreign_command`` faults (module docstring).

    :meth:`heard` is told of each fresh ``BrakeCommand`` heard on the bus (tick ``k``, its
    alive counter); :meth:`release` returns the ``(frame_id, data)`` it sends at tick ``k``,
    E2E-valid with its own alive counter per message."""

    def __init__(
        self,
        faults: Sequence[FaultSpec],
        torque_limit: float,
        proto: Protocol | None = None,
        h: float = 1e-3,
    ) -> None:
        proto = proto or load()
        self.h, self.torque_limit = h, torque_limit
        self._faults = [
            (f, round(f.start_s / h), round(f.start_s / h) + round(f.duration_s / h))
            for f in faults
            if f.kind == "foreign_command"
        ]
        self._codecs = {n: MessageCodec(proto.message(n)) for n in FOREIGN_MESSAGES}
        self._counter: dict[str, int | None] = dict.fromkeys(FOREIGN_MESSAGES, None)
        self._heard: int | None = None
        self._due: list[tuple[int, int]] = []  # (tick, fault index), in order
        self._rate_sent = [0] * len(self._faults)
        self.sent = dict.fromkeys(FOREIGN_MESSAGES, 0)

    def heard(self, k: int, counter: int | None) -> None:
        """A fresh ``BrakeCommand`` of the controller heard at tick ``k``: the lag-driven
        faults answer it ``lag_s`` later (within their window)."""
        self._heard = counter
        for i, (f, start, end) in enumerate(self._faults):
            if f.rate_hz is None:
                lag = DEFAULT_FOREIGN_LAG_S if f.lag_s is None else f.lag_s
                due = k + round(lag / self.h)
                if start <= due < end:
                    self._due.append((due, i))

    def release(self, k: int) -> list[tuple[int, bytes]]:
        """The frames to send at tick ``k``: lag-driven ones due, then rate-driven ones (by
        the end of tick ``k``, ``ceil(ticks * h * rate_hz)`` from the window's first tick)."""
        out = []
        while self._due and self._due[0][0] <= k:
            out.append(self._frame(self._faults[self._due.pop(0)[1]][0]))
        for i, (f, start, end) in enumerate(self._faults):
            if f.rate_hz is not None and start <= k < end:
                due = math.ceil((k - start + 1) * self.h * f.rate_hz - 1e-9)
                while self._rate_sent[i] < due:
                    out.append(self._frame(f))
                    self._rate_sent[i] += 1
        return out

    def _frame(self, f: FaultSpec) -> tuple[int, bytes]:
        name = f.message
        assert name is not None  # a foreign_command has one (FaultSpec)
        counter = self._counter[name]
        if counter is None:
            heard = self._heard if name == "BrakeCommand" else None
            counter = 0 if heard is None else (heard + FOREIGN_COUNTER_OFFSET) % (MAX_COUNTER + 1)
        codec = self._codecs[name]
        data = codec.encode(f.foreign_signals(self.torque_limit), counter)
        self._counter[name] = next_counter(counter)
        self.sent[name] += 1
        return codec.definition.frame_id, data
