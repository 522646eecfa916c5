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
  did not; gaps are summarised per message (listed with ``--verbose``) and make the result
  incomplete;
- a logger timestamping each frame on receive (candump, ``can.logger``) logs the frames of
  two processes a few ms out of order: they are sorted within ``--reorder-window-s``
  (:func:`walkerd.tuning.logs.reorder`) and the count reported; a tick's frames are those
  of the sorted log.

Times are relative to the log's first frame everywhere (the tick times given to the
controller too: it depends on time differences only).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from firmware_protocol import MessageCodec, Protocol, Receiver
from walkerd.config import ConfigError, WalkerConfig, build, load_config, validate
from walkerd.control.guidance import GuidanceState
from walkerd.control.odometry import Odometry
from walkerd.daemon.env import Env, walker_params
from walkerd.daemon.recording import same_output
from walkerd.daemon.replay import replay as replay_recording
from walkerd.daemon.tick import DaemonState, TickInput, TickOutput, step
from walkerd.io.atomic import write_text
from walkerd.io.bus import RxFrame
from walkerd.io.files import null_nonfinite
from walkerd.io.frames import decode_raw
from walkerd.sim.scenario import load_scenario
from walkerd.sim.simulator import make_route
from walkerd.tuning.logs import (
    BusLog,
    LogError,
    find_gaps,
    format_gaps,
    format_reordering,
    gap_summary,
)
from walkerd.tuning.progress import Progress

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
                        modes(int(fr.signals["mode"])).name,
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
                        "mode": st_modes(int(sig["mode"])).name,
                        "reason": st_reasons(int(sig["fallback_reason"])).name,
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
        gs = GuidanceState.with_route(route, cfg.daemon.start_pose, cfg.path.turning_radius)
        return replace(s, guidance=gs, goal=route[-1], route_pending=False)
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
                rec.t - log.origin,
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
            [c.replayed.K_r - c.sent_K[0], c.replayed.K_l - c.sent_K[1]]  # type: ignore[index]  # valid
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


def prepare(
    log: BusLog,
    proto: Protocol,
    *,
    config: Path | None = None,
    scenario: Path | None = None,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
) -> tuple[WalkerConfig, tuple[Any, ...], Iterator[Compared]]:
    """The config, the route and the comparison rows (an iterator) of a log: a recording's
    own, or for a CAN log the config file's with the start and route of ``scenario`` or
    ``start`` / ``goal`` (the command's ``--config``, ``--scenario``, ``--start``,
    ``--goal``)."""
    route: tuple[Any, ...] = ()
    if log.kind == "recording":
        if config or scenario or goal or start:
            raise ConfigError(
                str(log.path),
                "",
                "a tick recording carries its config, start "
                "and route: --config, --scenario, --start, --goal do not apply",
            )
        cfg = config_of_recording(log)
        route = tuple(tuple(w) for w in (log.header or {}).get("route") or ())
        return cfg, route, replay_rec(log)
    cfg = load_config(config)
    goal_pose = cast(Pose, tuple(goal)) if goal else None
    start_pose = cast(Pose, tuple(start)) if start else cfg.daemon.start_pose
    if scenario:
        if goal or start:
            raise ConfigError(str(scenario), "", "give --scenario or --start/--goal")
        sc = load_scenario(scenario, cfg)
        start_pose, (route, _) = sc.start, make_route(sc, cfg)
    cfg = dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, start_pose=start_pose))
    ticks = reconstruct_ticks(log, proto)
    goal_frames = any(f.frame_id == proto.message("GoalCommand").frame_id for f in log.frames)
    if not route and goal_pose is None and cfg.daemon.goal is None and not goal_frames:
        raise LogError(
            f"{log.path}: no goal: the log has no GoalCommand; give --scenario or "
            "--goal X Y THETA (and --start) as the daemon had them"
        )
    state = initial_state(cfg, route or None, goal_pose)
    return cfg, route, replay_can(ticks, cfg, proto, state)


def replay_log(
    log: BusLog, proto: Protocol, rows: Iterator[Compared], progress: bool | None = None
) -> list[Compared]:
    """Run the comparison to the end, with a progress bar (``progress``: its ``enabled``)."""
    n_total = (
        len(log.ticks)
        if log.ticks is not None
        else sum(1 for f in log.frames if f.frame_id == proto.message("BrakeCommand").frame_id)
    )
    done: list[Compared] = []
    with Progress(n_total, "ticks replayed", enabled=progress) as bar:
        for c in rows:
            done.append(c)
            if len(done) % 200 == 0:
                bar.advance(200)
        bar.advance(len(done) % 200)
    return done


def result(log: BusLog, proto: Protocol, rows: list[Compared], cfg: WalkerConfig) -> dict[str, Any]:
    """The replay's result (``walker-replay --help``). A last CAN-log tick that looks like
    the daemon's shutdown command is marked agreeing in ``rows`` and reported as
    ``shutdown_tick``."""
    exact = log.kind == "recording"
    shutdown = False
    if not exact and rows and not rows[-1].agree and is_shutdown(rows[-1], cfg):
        shutdown = True
        rows[-1] = Compared(**{**rows[-1].__dict__, "agree": True})
    stats = statistics(rows, exact)
    first = next((i for i, c in enumerate(rows) if not c.agree), None)
    gaps = find_gaps(log, proto)
    return {
        "log": log.describe(),
        **stats,
        "first_divergence": None if first is None else divergence(rows[first], first),
        "shutdown_tick": shutdown,
        "gaps": gap_summary(gaps),
        "gap_details": [g.as_dict() for g in gaps],
        "complete": not gaps,
        "identical": first is None and not gaps,
    }


def write_outputs(
    out: Path,
    log: BusLog,
    proto: Protocol,
    cfg: WalkerConfig,
    route: tuple[Any, ...],
    rows: list[Compared],
    res: dict[str, Any],
    plots: bool,
) -> None:
    """``comparison.csv``, (``plots``) ``path.png`` and ``timeline.png``, and
    ``summary.json`` into ``out``. Raises ``OSError``."""
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "comparison.csv", comparison_csv(rows))
    if plots:
        xy, torques = path_and_torques(log, cfg, proto, tuple(cfg.daemon.start_pose))
        from walkerd.tuning.plots import replay_plots

        replay_plots(rows, xy, route, torques, out, Path(log.path).name)
    write_text(
        out / "summary.json", json.dumps(null_nonfinite(res), indent=2, allow_nan=False) + "\n"
    )


def path_and_torques(
    log: BusLog, cfg: WalkerConfig, proto: Protocol, start: tuple
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Odometry of the logged encoder frames, and the logged BrakeStatus torques as the
    model's ``tau_r``, ``tau_l`` (N m; :data:`walkerd.sim.plots.TORQUE_CONVENTION`: negative
    while the wheel rolls forward; BrakeStatus carries the opposite sign, positive when it
    opposes forward rolling)."""
    rx = Receiver(proto, node="PC")
    enc, bs = proto.message("EncoderData"), proto.message("BrakeStatus")
    sig = enc.signal("counts_r")
    k = 2 * math.pi / int(sig.attributes["CountsPerRev"])
    p = walker_params(cfg.robot)
    odo, last, xy = None, None, []
    tt, tr, tl = [], [], []
    for f in log.frames:
        if f.frame_id == enc.frame_id:
            fr = rx.decode(f.frame_id, f.data, timestamp=f.t)
            if not fr.fresh:
                continue
            c = (int(fr.signals["counts_r"]), int(fr.signals["counts_l"]))
            if odo is None:
                odo, acc = Odometry.start(start, 0.0, 0.0), [0.0, 0.0]
            else:
                acc = [
                    acc[0] + sig.delta(c[0], last[0]) * k,  # type: ignore[index]  # set with odo
                    acc[1] + sig.delta(c[1], last[1]) * k,  # type: ignore[index]  # set with odo
                ]
                odo = odo.update(acc[0], acc[1], enc.period_s, p)
            last = c
            xy.append((odo.x, odo.y))
        elif f.frame_id == bs.frame_id:
            fr = rx.decode(f.frame_id, f.data, timestamp=f.t)
            if fr.fresh:
                tt.append(f.t)
                tr.append(-float(fr.signals["torque_r"]))
                tl.append(-float(fr.signals["torque_l"]))
    return np.array(xy), {"t": np.array(tt), "tau_r": np.array(tr), "tau_l": np.array(tl)}


def comparison_csv(rows: list[Compared]) -> str:
    """``comparison.csv``: one row per tick, sent and replayed, floats as ``repr``."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(
        [
            "t",
            "sent_mode",
            "sent_K_r",
            "sent_K_l",
            "status_mode",
            "replayed_mode",
            "replayed_brake_mode",
            "replayed_reason",
            "replayed_K_r",
            "replayed_K_l",
            "agree",
        ]
    )
    for c in rows:
        o = c.replayed
        sk = c.sent_K or (math.nan, math.nan)
        w.writerow(
            [
                repr(c.t),
                c.sent_mode or "",
                repr(sk[0]),
                repr(sk[1]),
                c.status_mode or "",
                o.mode.value,
                o.brake_mode,
                o.reason,
                repr(o.K_r),
                repr(o.K_l),
                int(c.agree),
            ]
        )
    return buf.getvalue()


def format_result(r: dict[str, Any], verbose: bool = False) -> str:
    """The printed result: the log, its reordering, agreement, gain error, first divergence,
    the gaps per message (each gap with ``verbose``). Times from the log's first frame."""
    lg = r["log"]
    lines = [
        f"{lg['path']}: {lg['kind']} log, {lg['frames']} frames, {lg['to_s'] - lg['from_s']:.2f} s"
    ]
    lines.extend(format_reordering(lg))
    if lg["unknown_ids"]:
        lines.append(f"  unknown ids (ignored): {lg['unknown_ids']}")
    if lg.get("cut_last_line") is not None:
        lines.append(
            f"  line {lg['cut_last_line']} cut short (no newline: the logger stopped): not read"
        )
    lines.append(
        f"  ticks {r['ticks']}, compared {r.get('compared', 0)}, agree "
        f"{r.get('agree', 0)} ({r.get('comparison', '')})"
    )
    if r.get("compared"):
        lines.append(
            f"  gain error: mean {r['gain_error_mean']:.3g}, rms "
            f"{r['gain_error_rms']:.3g}, max |e| {r['gain_error_max_abs']:.3g} "
            "N m s/rad"
        )
    d = r["first_divergence"]
    lines.append(
        "  first divergence: none"
        if d is None
        else f"  first divergence: tick {d['index']} at t = {d['t']:.3f} s: sent "
        f"{d['sent']}, replayed {d['replayed']}"
    )
    lines.extend(format_gaps(r["gaps"], r["gap_details"] if verbose else None))
    if r["gaps"]:
        lines.append(
            "  INCOMPLETE: the log has gaps; the comparison does not cover the run"
            + ("" if verbose else " (--verbose lists each)")
        )
    return "\n".join(lines)
