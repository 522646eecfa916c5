"""PNG plots of the tuning tools (matplotlib, Agg, imported on call as in walkerd.sim.plots)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from walkerd.io.atomic import write_with
from walkerd.sim.plots import draw_route


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    plt = _plt()
    fig.tight_layout()
    try:
        write_with(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)
    return path


MODES = ("STARTING", "STANDBY", "GUIDING", "REACHED", "FAULT")


def replay_plots(
    rows: Sequence[Any],
    xy: np.ndarray,
    route: Sequence[Sequence[float]],
    torques: dict[str, np.ndarray],
    out: Path,
    title: str,
) -> list[Path]:
    """``path.png`` (odometry from the logged encoders) and ``timeline.png`` (gains sent
    and replayed, brake torques, walkerd mode)."""
    plt = _plt()
    files = []
    fig, ax = plt.subplots(figsize=(6, 6))
    if xy.size:
        ax.plot(xy[:, 0], xy[:, 1], "-", color="C0", label="odometry (logged encoders)")
    draw_route(ax, route or (), title)
    files.append(_save(fig, out / "path.png"))

    t = np.array([c.t for c in rows])
    t0 = t[0] if t.size else 0.0
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    sent = np.array([c.sent_K if c.sent_K else (np.nan, np.nan) for c in rows])
    rep = np.array([(c.replayed.K_r, c.replayed.K_l) for c in rows])
    a = axes[0]
    a.plot(t - t0, sent[:, 0], color="C0", lw=2.5, alpha=0.5, label="K_r sent")
    a.plot(t - t0, sent[:, 1], color="C1", lw=2.5, alpha=0.5, label="K_l sent")
    a.plot(t - t0, rep[:, 0], color="C0", lw=0.8, ls="--", label="K_r replayed")
    a.plot(t - t0, rep[:, 1], color="C1", lw=0.8, ls="--", label="K_l replayed")
    bad = [c.t - t0 for c in rows if not c.agree]
    if bad:
        a.plot(bad, np.zeros(len(bad)), "|", color="C3", markersize=10, label="disagree")
    a.set_ylabel("gain (N m s/rad)")
    a.legend(loc="best", fontsize=8, ncol=3)
    a = axes[1]
    if torques.get("t") is not None and torques["t"].size:
        a.plot(torques["t"] - t0, torques["torque_r"], label="torque_r (BrakeStatus)")
        a.plot(torques["t"] - t0, torques["torque_l"], label="torque_l (BrakeStatus)")
        a.legend(loc="best", fontsize=8)
    a.set_ylabel("brake torque (N m)\n(+ opposes rolling)")
    a = axes[2]
    idx = {m: i for i, m in enumerate(MODES)}
    a.step(
        t - t0,
        [idx.get(c.status_mode, np.nan) if c.status_mode else np.nan for c in rows],
        where="post",
        lw=2.5,
        alpha=0.5,
        label="sent",
    )
    a.step(
        t - t0,
        [idx[c.replayed.mode.value] for c in rows],
        where="post",
        lw=0.8,
        ls="--",
        label="replayed",
    )
    a.set_yticks(range(len(MODES)), MODES)
    a.set_ylabel("walkerd mode")
    a.set_xlabel("t (s, from the first tick)")
    a.legend(loc="best", fontsize=8)
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].set_title(f"{title}: gains, torques, mode")
    files.append(_save(fig, out / "timeline.png"))
    return files


def front_plot(
    rows: Sequence[dict[str, Any]],
    out: Path,
    x: str,
    y: str,
    front: Sequence[int],
    best: int | None,
) -> Path:
    """Candidates on two metrics; the Pareto front joined; the best starred."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    ok = [r for r in rows if r.get("ok")]
    ax.scatter([r[x] for r in ok], [r[y] for r in ok], s=18, color="0.6", label="candidates")
    fr = sorted((r for r in ok if r["candidate"] in front), key=lambda r: r[x])
    ax.plot([r[x] for r in fr], [r[y] for r in fr], "o-", color="C0", label="Pareto front")
    for r in ok:
        if r["candidate"] == best:
            ax.plot(r[x], r[y], "*", color="C3", markersize=16, label="best (score)")
    ax.set(xlabel=x, ylabel=y, title=f"sweep: {y} against {x}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _save(fig, out / f"front_{x}_{y}.png")


def identify_plot(fits: dict[str, Any], out: Path) -> Path:
    """Measured against predicted speed changes of each span, translation and yaw."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for a, key, unit in zip(axes, ("translation", "yaw"), ("m/s", "rad/s"), strict=True):
        f = fits.get(key)
        if not f:
            continue
        y, yhat = np.asarray(f["y"]), np.asarray(f["yhat"])
        a.plot(yhat, y, ".", ms=4)
        lim = [min(y.min(), yhat.min()), max(y.max(), yhat.max())]
        a.plot(lim, lim, "-", color="0.5", lw=0.8)
        a.set(
            xlabel=f"predicted change of mean speed ({unit})",
            ylabel=f"measured ({unit})",
            title=f"{key}: {len(y)} spans",
        )
        a.grid(True, alpha=0.3)
    return _save(fig, out / "identify.png")
