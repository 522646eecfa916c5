"""What ``walker-monitor`` shows: per-message counts, rates and E2E status, node heartbeats,
walkerd's ControllerStatus, from frames fed one at a time (:class:`BusMonitor` and
:func:`render` are pure: time comes with each frame; :func:`render` fits a screen of a
given width and height, 80 x 24 included, with fixed decimals and units); and :func:`watch`,
the monitor's loop over a live bus.

Rates are frames per second over the last ``window`` seconds (or since the message's first
frame, if shorter). A node is ``alive`` while its heartbeat is younger than the heartbeat's
DBC timeout.
"""

from __future__ import annotations

import math
import textwrap
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import can

from firmware_protocol import FrameStatus, Protocol, Receiver
from walkerd.io.control_socket import ControlError, request
from walkerd.tuning.logs import LogWriter

E2E_ERRORS = (
    FrameStatus.CRC_ERROR,
    FrameStatus.WRONG_LENGTH,
    FrameStatus.OUT_OF_RANGE,
    FrameStatus.REPEATED,
)


@dataclass
class _Msg:
    times: deque[float] = field(default_factory=deque)
    first: float | None = None
    last: float | None = None
    count: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    signals: dict[str, Any] = field(default_factory=dict)


class BusMonitor:
    """Feed every frame (:meth:`feed`); :meth:`snapshot` at any time."""

    def __init__(self, proto: Protocol, window: float = 1.0) -> None:
        self.proto = proto
        self.rx = Receiver(proto, node="PC")
        self.window = window
        self.msgs: dict[str, _Msg] = {m.name: _Msg() for m in proto.messages}
        self.unknown: Counter[int] = Counter()
        self.error_frames = 0
        self.frames = 0
        self._enums = {
            (m.name, s.name): s.choices for m in proto.messages for s in m.signals if s.choices
        }

    def feed(
        self,
        t: float,
        frame_id: int,
        data: bytes,
        is_extended_id: bool = False,
        is_error_frame: bool = False,
    ) -> None:
        self.frames += 1
        if is_error_frame:
            self.error_frames += 1
            return
        fr = self.rx.decode(frame_id, data, timestamp=t, is_extended_id=is_extended_id)
        if fr.name is None:
            self.unknown[frame_id] += 1
            return
        m = self.msgs[fr.name]
        m.count += 1
        m.statuses[fr.status.value] += 1
        m.first = t if m.first is None else m.first
        m.last = t
        m.times.append(t)
        while m.times and m.times[0] < t - self.window:
            m.times.popleft()
        if fr.fresh:
            m.signals = {
                k: self._enums.get((fr.name, k), {}).get(v, v) if isinstance(v, int) else v
                for k, v in fr.signals.items()
            }

    def rate(self, name: str, now: float) -> float:
        m = self.msgs[name]
        if m.first is None:
            return 0.0
        recent = [x for x in m.times if x >= now - self.window]
        span = min(self.window, max(now - m.first, 1e-9))
        return len(recent) / span

    def snapshot(self, now: float) -> dict[str, Any]:
        stats = self.rx.stats()
        messages = {}
        for mdef in self.proto.messages:
            m = self.msgs[mdef.name]
            if not m.count:
                continue
            period = mdef.cycle_time
            messages[mdef.name] = {
                "id": f"0x{mdef.frame_id:03X}",
                "count": m.count,
                "rate_hz": self.rate(mdef.name, now),
                "nominal_hz": 1.0 / period if period else None,
                "age_s": now - m.last if m.last is not None else None,
                "e2e_errors": sum(m.statuses[s.value] for s in E2E_ERRORS),
                "lost": stats[mdef.name].lost,
                "statuses": dict(m.statuses),
                "signals": m.signals,
            }
        nodes = {}
        for mdef in self.proto.messages:
            if not mdef.name.startswith("Heartbeat_"):
                continue
            m = self.msgs[mdef.name]
            age = now - m.last if m.last is not None else None
            nodes[mdef.name.removeprefix("Heartbeat_")] = {
                "alive": age is not None and age <= (mdef.timeout or 0.3),
                "state": m.signals.get("state"),
                "age_s": age,
            }
        cs = self.msgs["ControllerStatus"].signals
        return {
            "t": now,
            "frames": self.frames,
            "messages": messages,
            "nodes": nodes,
            "walkerd": dict(cs) if cs else None,
            "e2e_errors": sum(v["e2e_errors"] for v in messages.values()),
            "unknown_ids": {f"0x{i:03X}": n for i, n in sorted(self.unknown.items())},
            "error_frames": self.error_frames,
        }


SignalFormats: TypeAlias = "dict[tuple[str, str], tuple[int, str]]"
"""(message, signal) -> (decimals, unit) of every scaled signal (:func:`signal_formats`)."""

MAX_DECIMALS = 5
TRUNCATED = "..."
NBSP = "\xa0"  # not a break for textwrap: a node's name and state stay on one line
HIDDEN_SIGNALS = ("fault_", "e2e_", "node_id")


def decimals_for(scale: float) -> int:
    """The decimals that show a signal of DBC resolution ``scale`` exactly enough: 0.001 ->
    3, 0.016 -> 2, 5e-05 -> 5 (at most :data:`MAX_DECIMALS`), 1 -> 0."""
    if not scale > 0 or scale >= 1:
        return 0
    return min(MAX_DECIMALS, math.ceil(-math.log10(scale) - 1e-9))


def signal_formats(proto: Protocol) -> SignalFormats:
    """Decimals (from the DBC resolution) and unit of every signal of ``proto``."""
    return {
        (m.name, sg.name): (decimals_for(float(sg.scale)), sg.unit or "")
        for m in proto.messages
        for sg in m.signals
    }


def fmt_value(value: Any, decimals: int = 3, unit: str = "") -> str:
    """A signal's value: a float with fixed ``decimals``, then its unit; others as they are."""
    if isinstance(value, bool) or not isinstance(value, float | int):
        return str(value)
    text = str(value) if isinstance(value, int) and decimals == 0 else f"{value:.{decimals}f}"
    return f"{text} {unit}" if unit else text


def _fixed(values: Any, decimals: int, unit: str) -> str:
    """A list of numbers as ``a b UNIT`` (fixed decimals), or ``-`` for None."""
    if values is None:
        return "-"
    if isinstance(values, list | tuple):
        return " ".join(fmt_value(float(v), decimals) for v in values) + (
            f" {unit}" if unit else ""
        )
    return fmt_value(float(values), decimals, unit)


def clip(line: str, width: int) -> str:
    """``line`` cut to ``width`` characters (ending in ``...`` when cut)."""
    return line if len(line) <= width else line[: max(0, width - len(TRUNCATED))] + TRUNCATED


def _wrapped(text: str, width: int) -> list[str]:
    return textwrap.wrap(text, width, subsequent_indent="  ", break_on_hyphens=False) or [""]


def render(
    snap: dict[str, Any],
    formats: SignalFormats | None = None,
    width: int = 80,
    height: int | None = None,
) -> str:
    """The snapshot as a text screen of lines at most ``width`` long and (``height``) at
    most ``height`` lines: the header line first, the status lines last, as many message
    rows between as fit (the rest counted in one line). Floats have fixed decimals (from the
    DBC resolution in ``formats``, else 3) and units."""
    formats = formats or {}
    header = (
        f"{'message':<19} {'id':>5} {'count':>8} {'rate/s':>6} {'nom/s':>5} "
        f"{'e2e':>4} {'lost':>4}  last values"
    )
    rows = []
    for name, m in snap["messages"].items():
        sig = ", ".join(
            f"{k} {fmt_value(v, *formats.get((name, k), (3, '')))}"
            for k, v in m["signals"].items()
            if not k.startswith(HIDDEN_SIGNALS)
        )
        nominal = f"{m['nominal_hz']:.0f}" if m["nominal_hz"] else "event"
        rows.append(
            f"{name:<19} {m['id']:>5} {m['count']:>8} {m['rate_hz']:>6.1f} {nominal:>5} "
            f"{m['e2e_errors']:>4} {m['lost']:>4}  {sig}".rstrip()
        )
    nodes = "  ".join(
        f"{n}{NBSP}{'ok' if v['alive'] else 'SILENT'}"
        + (f"{NBSP}({v['state']})" if v["state"] not in (None, "OPERATIONAL") else "")
        for n, v in snap["nodes"].items()
    )
    footer = [line.replace(NBSP, " ") for line in _wrapped(f"nodes: {nodes or 'none seen'}", width)]
    footer += _wrapped(f"walkerd: {controller_status(snap['walkerd'], formats)}", width)
    if snap.get("daemon_status"):
        footer += _wrapped(f"daemon (socket): {json_short(snap['daemon_status'])}", width)
    unknown = ", ".join(f"{i} x{n}" for i, n in snap["unknown_ids"].items()) or "none"
    footer += _wrapped(
        f"frames {snap['frames']}, E2E errors {snap['e2e_errors']}, error frames "
        f"{snap['error_frames']}, unknown ids {unknown}",
        width,
    )
    if height is not None:
        room = max(0, height - 1 - len(footer))
        if len(rows) > room:
            keep = max(0, room - 1)
            rows = [*rows[:keep], f"({len(rows) - keep} more messages)"][:room]
    lines = [clip(line, width) for line in [header, *rows, *footer]]
    return "\n".join(lines[:height] if height is not None else lines)


def controller_status(w: dict[str, Any] | None, formats: SignalFormats) -> str:
    """walkerd's last ControllerStatus: mode, reason, passive index (fixed decimals),
    waypoint and its flags."""
    if not w:
        return "no ControllerStatus seen"
    decimals = formats.get(("ControllerStatus", "passive_index"), (3, ""))[0]
    p = w.get("passive_index")
    text = (
        f"mode {w.get('mode')}, reason {w.get('fallback_reason')}, passive index "
        f"{fmt_value(p, decimals) if isinstance(p, float | int) else p}, waypoint "
        f"{w.get('waypoint_index')}"
    )
    flags = [k.replace("_", " ") for k in ("pose_uncertain", "speed_limiting") if w.get(k)]
    if w.get("passive_valid") == 0:
        flags.append("passive index not valid")
    return text + "".join(f", {f}" for f in flags)


def json_short(d: Any) -> str:
    """The daemon's status (its control socket's ``status``): mode, reason, gains, pose,
    speed, goal, ticks and overruns, in fixed decimals with units."""
    if not isinstance(d, dict):
        return str(d)
    if "error" in d and "mode" not in d:
        return f"error {d['error']}"
    parts = [f"mode {d.get('mode')} ({d.get('reason')})"]
    if "K" in d:
        parts.append(f"K {_fixed(d['K'], 4, 'N.m.s/rad')}")
    if "pose" in d:
        pose = d["pose"]
        parts.append(
            "pose -"
            if pose is None
            else f"pose {_fixed(pose[:2], 3, 'm')} {_fixed(pose[2:3], 3, 'rad')}"
        )
    if "speed" in d:
        v = d["speed"]
        parts.append(
            "v -" if v is None else f"v {_fixed(v[0], 2, 'm/s')} w {_fixed(v[1], 2, 'rad/s')}"
        )
    if "goal" in d:
        g = d["goal"]
        parts.append(
            "goal -" if g is None else f"goal {_fixed(g[:2], 3, 'm')} {_fixed(g[2:3], 3, 'rad')}"
        )
    parts += [f"{k} {d[k]}" for k in ("ticks", "overruns") if k in d]
    return ", ".join(parts)


def daemon_status(path: str | None) -> Any:
    """The daemon's status over its control socket at ``path`` (None without one), or
    ``{"error": ...}`` when it does not answer."""
    if not path:
        return None
    try:
        return request(path, "status", timeout=0.2)
    except ControlError as exc:
        return {"error": str(exc)}


def watch(
    bus: can.BusABC,
    mon: BusMonitor,
    writer: LogWriter | None,
    *,
    duration: float | None,
    interval: float,
    socket: str | None,
    draw: Callable[[dict[str, Any]], object] | None,
    warn: Callable[[str], object],
) -> Any:
    """Feed every frame of ``bus`` to ``mon`` (and ``writer``) for ``duration`` seconds (None:
    until Ctrl-C); every ``interval`` s fetch the daemon's status at ``socket`` and (``draw``)
    draw a snapshot. A bus error is ``warn``-ed and the loop goes on. Returns the daemon's
    last status."""
    t_end = time.monotonic() + duration if duration is not None else None
    next_draw = time.monotonic() + interval
    daemon: Any = None
    try:
        while t_end is None or time.monotonic() < t_end:
            try:
                msg = bus.recv(timeout=0.05)
            except (can.CanError, OSError) as exc:
                warn(f"bus error: {exc}")
                msg = None
                time.sleep(0.05)
            if msg is not None:
                frame = (
                    msg.timestamp,
                    msg.arbitration_id,
                    bytes(msg.data),
                    msg.is_extended_id,
                    msg.is_error_frame,
                )
                mon.feed(*frame)
                if writer is not None:
                    writer.write(*frame)
            if time.monotonic() >= next_draw:
                next_draw += interval
                daemon = daemon_status(socket)
                if draw is not None:
                    snap = mon.snapshot(time.time())
                    snap["daemon_status"] = daemon
                    draw(snap)
    except KeyboardInterrupt:
        pass
    return daemon
