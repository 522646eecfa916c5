"""Running the controller offline on a log's inputs and comparing with what was sent.

**Tick recordings** hold each tick's exact inputs: they go through
:func:`walkerd.daemon.replay.replay` and must come out bit-identical (gains compared as
floats, mode and reason as names).

**CAN logs** do not say which frame landed in which tick, so the ticks are reconstructed:
the PC sends one ``BrakeCommand`` per tick, right after the tick's step, so tick ``k`` is
taken to be at the timestamp of the ``k``-th ``BrakeCommand`` and to have received every
frame *not sent by the PC* that the log holds after the previous ``BrakeCommand`` (the PC's
own ``ControllerStatus`` after ``BrakeCommand`` ``k`` is tick ``k``'s status). The replayed
gains are quantised as ``BrakeCommand`` carries them (5e-5 N m s/rad) and compared with the
sent ones. Limits, stated plainly:

- a frame that reached the PC's socket just before a tick but was logged after its
  ``BrakeCommand`` (or the other way round) moves to the neighbouring tick; on a real bus
  this happens (logger and daemon timestamp separately), on an emulator-made log in simulated
  time it does not, and the reconstruction is exact;
- the tick time is the ``BrakeCommand``'s timestamp, which is the tick's start plus its
  execution time on a real bus: a replan due at a period boundary can move by a tick;
- replan CPU costs are not on the bus: a replan over budget on the walker is not reproduced;
- the route is not on the bus unless a ``GoalCommand`` is: give the start and goal
  (``--scenario`` or ``--start``/``--goal``), as the daemon had them;
- the ``BrakeCommand`` the daemon sends at shutdown (``DAMP``, ``Kc``) looks like a tick; a
  last command of that form that differs from the replay is reported as ``shutdown``, not as
  a divergence;
- frames the logger lost (gaps) were probably seen by the daemon: the replay sees timeouts it
  did not; gaps are listed and make the result incomplete.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from firmware_protocol import MessageCodec, Protocol, Receiver
from walkerd.config import WalkerConfig, build, validate
from walkerd.control.guidance import GuidanceState
from walkerd.daemon.env import Env
from walkerd.daemon.recording import same_output
from walkerd.daemon.replay import replay as replay_recording
from walkerd.daemon.tick import DaemonState, TickInput, TickOutput, step
from walkerd.io.bus import RxFrame
from walkerd.io.frames import decode_raw
from walkerd.tuning.logs import BusLog, LogError

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class LogTick:
    """A tick as seen on the bus: its time, the frames it received, what it sent."""

    t: float
    frames: tuple[RxFrame, ...]
    sent_mode: str | None  # BrakeCommand.mode name; None: the frame was invalid
    sent_K: tuple[float, float] | None
    status: dict[str, Any] | None  # the ControllerStatus sent in this tick, if any


@dataclass(frozen=True)
class Compared:
    """One tick: time, sent and replayed gains and modes, whether they agree."""

    t: float
    sent_mode: str | None
    sent_K: tuple[float, float] | None
    replayed: TickOutput
    replayed_K_sent: tuple[float, float]  # replayed gains as BrakeCommand would carry them
    status_mode: str | None  # walkerd mode sent in ControllerStatus (CAN)
    agree: bool


def pc_sent_ids(proto: Protocol) -> frozenset[int]:
    return frozenset(m.frame_id for m in proto.messages if "PC" in m.senders)


def reconstruct_ticks(log: BusLog, proto: Protocol) -> list[LogTick]:
    """The ticks of a CAN log (module docstring). Raises :class:`LogError` with no
    ``BrakeCommand`` in the log."""
    cmd = proto.message("BrakeCommand")
    status = proto.message("ControllerStatus")
    pc = pc_sent_ids(proto)
    cmd_rx = Receiver(proto, node="BRAKE")
    st_codec = MessageCodec(status)
    modes = proto.enum("BrakeCommand", "mode")
    st_modes = proto.enum("ControllerStatus", "mode")
    st_reasons = proto.enum("ControllerStatus", "fallback_reason")
    ticks: list[LogTick] = []
    pending: list[RxFrame] = []
    for f in log.frames:
        if f.frame_id == cmd.frame_id:
            fr = cmd_rx.decode(f.frame_id, f.data, timestamp=f.t)
            if fr.fresh:
                ticks.append(
                    LogTick(
                        f.t,
                        tuple(pending),
                        modes(fr.signals["mode"]).name,
                        (float(fr.signals["K_r"]), float(fr.signals["K_l"])),
                        None,
                    )
                )
            else:
                ticks.append(LogTick(f.t, tuple(pending), None, None, None))
            pending = []
        elif f.frame_id == status.frame_id:
            sig, bad = st_codec.decode(f.data) if len(f.data) == status.length else ({}, "len")
            if ticks and bad is None and ticks[-1].status is None:
                ticks[-1] = replace(
                    ticks[-1],
                    status={
                        "mode": st_modes(sig["mode"]).name,
                        "reason": st_reasons(sig["fallback_reason"]).name,
                    },
                )
        elif f.frame_id not in pc:
            pending.append(RxFrame(f.frame_id, f.data, f.is_extended_id))
    if not ticks:
        raise LogError(
            f"{log.path}: no BrakeCommand in the log: walkerd was not running "
            "(or not logged), so there are no ticks to replay"
        )
    return ticks


def initial_state(
    cfg: WalkerConfig, route: tuple[Pose, ...] | None, goal: Pose | None
) -> DaemonState:
    """The daemon's state at start: a given route (as ``walkerd demo`` sets it), else a goal
    (routed from the start pose at the first encoder frame), else the config's goal."""
    s = DaemonState.initial(cfg)
    if route:
        return replace(
            s, guidance=GuidanceState.with_route(route), goal=route[-1], route_pending=False
        )
    if goal is not None:
        return replace(s, goal=goal, route_pending=True)
    return s


def replay_can(
    ticks: list[LogTick], cfg: WalkerConfig, proto: Protocol, state: DaemonState
) -> Iterator[Compared]:
    """Run :func:`walkerd.daemon.tick.step` on each reconstructed tick (replan cost 0)."""
    env = Env.build(cfg, proto)
    rx = Receiver(proto, node="PC")
    codec = MessageCodec(proto.message("BrakeCommand"))
    torque = cfg.brake.torque_max_Nm

    def meter(fn: Any) -> tuple[Any, float]:
        return fn(), 0.0

    for tk in ticks:
        state, out = step(state, TickInput(tk.t, decode_raw(rx, list(tk.frames), tk.t)), env, meter)
        sig, _ = codec.decode(
            codec.encode(
                {"mode": out.brake_mode, "K_r": out.K_r, "K_l": out.K_l, "torque_limit": torque}, 0
            )
        )
        q = (float(sig["K_r"]), float(sig["K_l"]))
        agree = tk.sent_K is not None and tk.sent_mode == out.brake_mode and q == tk.sent_K
        if tk.status is not None:
            agree = agree and tk.status["mode"] == out.mode.value
        yield Compared(
            tk.t, tk.sent_mode, tk.sent_K, out, q, tk.status["mode"] if tk.status else None, agree
        )


def replay_rec(log: BusLog) -> Iterator[Compared]:
    """A tick recording through :func:`walkerd.daemon.replay.replay`: agreement is bit for bit."""
    try:
        for rec, out in replay_recording(log.path):
            want = rec.out
            same = same_output(want, out)
            yield Compared(
                rec.t,
                "GUIDE" if want["mode"] == "GUIDING" else "DAMP",
                (float(want["K_r"]), float(want["K_l"])),
                out,
                (out.K_r, out.K_l),
                want["mode"],
                same,
            )
    except (ValueError, KeyError, TypeError) as exc:
        raise LogError(f"{log.path}: cannot replay: {exc}") from exc


def config_of_recording(log: BusLog) -> WalkerConfig:
    assert log.header is not None
    try:
        return validate(build(WalkerConfig, log.header["config"], log.path), log.path)
    except KeyError as exc:
        raise LogError(f"{log.path}: header has no {exc}") from exc


def is_shutdown(c: Compared, cfg: WalkerConfig) -> bool:
    """A sent ``DAMP`` at ``Kc``: what the daemon sends when it stops."""
    kc = tuple(round(k / 5e-5) * 5e-5 for k in cfg.controller.Kc)
    return (
        c.sent_mode == "DAMP"
        and c.sent_K is not None
        and all(abs(a - b) < 1e-9 for a, b in zip(c.sent_K, kc, strict=True))
    )


def statistics(rows: list[Compared], exact: bool) -> dict[str, Any]:
    """Agreement and gain-error statistics over the ticks with a valid sent command.

    Gain error: replayed (unquantised) minus sent, N m s/rad, over both wheels."""
    valid = [c for c in rows if c.sent_K is not None]
    if not valid:
        return {"ticks": len(rows), "compared": 0}
    err = np.array(
        [
            [c.replayed.K_r - c.sent_K[0], c.replayed.K_l - c.sent_K[1]]  # type: ignore[index]
            for c in valid
        ]
    )
    mode_ok = sum(1 for c in valid if c.sent_mode == c.replayed.brake_mode)
    return {
        "ticks": len(rows),
        "compared": len(valid),
        "agree": sum(1 for c in valid if c.agree),
        "mode_agree": mode_ok,
        "comparison": "bit-identical" if exact else "quantised as sent (5e-5 N m s/rad)",
        "gain_error_mean": float(err.mean()),
        "gain_error_rms": float(np.sqrt((err**2).mean())),
        "gain_error_max_abs": float(np.abs(err).max()),
        "gain_error_p99_abs": float(np.percentile(np.abs(err), 99)),
    }


def divergence(c: Compared, index: int) -> dict[str, Any]:
    o = c.replayed
    return {
        "index": index,
        "t": c.t,
        "sent": {
            "mode": c.sent_mode,
            "K": list(c.sent_K) if c.sent_K else None,
            "status_mode": c.status_mode,
        },
        "replayed": {
            "mode": o.mode.value,
            "brake_mode": o.brake_mode,
            "reason": o.reason,
            "K": [o.K_r, o.K_l],
            "K_as_sent": list(c.replayed_K_sent),
        },
    }
