"""What ``walker-monitor`` shows: per-message counts, rates and E2E status, node heartbeats,
walkerd's ControllerStatus, from frames fed one at a time (:class:`BusMonitor` and
:func:`render` are pure: time comes with each frame); and :func:`watch`, the monitor's loop
over a live bus.

Rates are frames per second over the last ``window`` seconds (or since the message's first
frame, if shorter). A node is ``alive`` while its heartbeat is younger than the heartbeat's
DBC timeout.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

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


def render(snap: dict[str, Any]) -> str:
    """The snapshot as a text screen."""
    lines = [
        f"{'message':<20} {'id':>5} {'count':>7} {'rate':>7} {'nominal':>7} "
        f"{'e2e err':>7} {'lost':>5}  last values"
    ]
    for name, m in snap["messages"].items():
        sig = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in m["signals"].items()
            if not k.startswith(("fault_", "e2e_"))
        )
        nominal = f"{m['nominal_hz']:.0f}" if m["nominal_hz"] else "event"
        lines.append(
            f"{name:<20} {m['id']:>5} {m['count']:>7} {m['rate_hz']:>7.1f} "
            f"{nominal:>7} {m['e2e_errors']:>7} {m['lost']:>5}  {sig[:70]}"
        )
    lines.append(
        "nodes: "
        + "  ".join(
            f"{n} {'alive' if v['alive'] else 'SILENT'}"
            + (f" ({v['state']})" if v["state"] else "")
            for n, v in snap["nodes"].items()
        )
    )
    w = snap["walkerd"]
    lines.append(
        "walkerd: "
        + (
            "no ControllerStatus seen"
            if not w
            else f"mode {w.get('mode')}, reason {w.get('fallback_reason')}, "
            f"passive index {w.get('passive_index')}, waypoint "
            f"{w.get('waypoint_index')}"
        )
    )
    if snap.get("daemon_status"):
        lines.append(f"walkerd status (socket): {json_short(snap['daemon_status'])}")
    lines.append(
        f"frames {snap['frames']}, E2E errors {snap['e2e_errors']}, error frames "
        f"{snap['error_frames']}, unknown ids {snap['unknown_ids'] or 'none'}"
    )
    return "\n".join(lines)


def json_short(d: Any) -> str:
    """The interesting keys of the daemon's status, as ``k=v`` pairs."""
    if isinstance(d, dict):
        keep = {
            k: d[k]
            for k in ("mode", "reason", "K", "pose", "goal", "ticks", "overruns", "error")
            if k in d
        }
        return ", ".join(f"{k}={v}" for k, v in keep.items())
    return str(d)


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
