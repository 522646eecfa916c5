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
    and replayed, brake torques ``tau_r``, ``tau_l`` with the sign of
    :data:`~walkerd.sim.plots.TORQUE_CONVENTION`, walkerd mode), against the time from the
    log's first frame (s) as the rows and torques carry it."""
    from walkerd.sim.plots import TORQUE_LABEL

    plt = _plt()
    files = []
    fig, ax = plt.subplots(figsize=(6, 6))
    if xy.size:
        ax.plot(xy[:, 0], xy[:, 1], "-", color="C0", label="odometry (logged encoders)")
    draw_route(ax, route or (), title)
    files.append(_save(fig, out / "path.png"))

    t = np.array([c.t for c in rows])
    t0 = 0.0  # (the rows' times are from the log's first frame already)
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
        a.plot(torques["t"] - t0, torques["tau_r"], label="tau_r (BrakeStatus)")
        a.plot(torques["t"] - t0, torques["tau_l"], label="tau_l (BrakeStatus)")
        a.legend(loc="best", fontsize=8)
    a.axhline(0.0, color="k", lw=0.5)
    a.set_ylabel(TORQUE_LABEL)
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
    a.set_xlabel("t (s, from the first frame)")
    a.legend(loc="best", fontsize=8)
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].set_title(f"{title}: gains, torques, mode")
    files.append(_save(fig, out / "timeline.png"))
    return files


def front_plot(
    rows: Sequence[dict[str, Any]],
    out: Path,
    front: Sequence[int],
    best: int | None,
    pairs: Sequence[tuple[str, str]] | None = None,
) -> Path:
    """``front.png``: one panel per trade-off in ``pairs`` (default
    :data:`walkerd.tuning.metrics.FRONT_PAIRS`), each a scatter of the candidates, the Pareto
    front over all six metrics marked and numbered (so a front point may be beaten on one
    pair), the best by score starred and named; axes labelled with units."""
    from walkerd.tuning import metrics as mt

    pairs = list(pairs if pairs is not None else mt.FRONT_PAIRS)
    plt = _plt()
    ncol = 2 if len(pairs) > 1 else 1
    nrow = -(-len(pairs) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(6.0 * ncol, 4.6 * nrow), squeeze=False)
    ok = [r for r in rows if r.get("ok")]
    on_front = set(front)

    def xy(rs: Sequence[dict[str, Any]], x: str, y: str) -> tuple[np.ndarray, np.ndarray]:
        def v(r: dict[str, Any], k: str) -> float:
            return np.nan if r.get(k) is None else float(r[k])

        return np.array([v(r, x) for r in rs]), np.array([v(r, y) for r in rs])

    fr = [r for r in ok if r["candidate"] in on_front]
    rest = [r for r in ok if r["candidate"] not in on_front]
    label_front = len(fr) <= 15
    for a, (x, y) in zip(axes.flat, pairs, strict=False):
        a.scatter(*xy(rest, x, y), s=14, color="0.65", label="other candidates", zorder=2)
        a.scatter(
            *xy(fr, x, y),
            s=34,
            facecolor="none",
            edgecolor="C0",
            lw=1.4,
            label="Pareto front (all six metrics)",
            zorder=3,
        )
        if label_front:
            for r, px, py in zip(fr, *xy(fr, x, y), strict=True):
                a.annotate(
                    f"#{r['candidate']}",
                    (px, py),
                    xytext=(4, 3),
                    textcoords="offset points",
                    fontsize=7,
                    color="C0",
                )
        for r in ok:
            if r["candidate"] == best:
                bx, by = xy([r], x, y)
                a.scatter(bx, by, marker="*", s=220, color="C3", zorder=4, label="best (score)")
                a.annotate(
                    f"best #{best}",
                    (bx[0], by[0]),
                    xytext=(6, -12),
                    textcoords="offset points",
                    fontsize=8,
                    color="C3",
                    weight="bold",
                )
        a.set_xlabel(mt.LABELS.get(x, x))
        a.set_ylabel(mt.LABELS.get(y, y))
        a.grid(True, alpha=0.3)
    for a in list(axes.flat)[len(pairs) :]:
        a.set_visible(False)
    axes.flat[0].legend(loc="best", fontsize=8)
    fig.suptitle(
        f"walker-tune: {len(ok)} candidates, {len(fr)} on the front; lower is better "
        "except the passive index",
        fontsize=10,
    )
    return _save(fig, out / "front.png")


def identify_plot(fits: dict[str, Any], out: Path, result: dict[str, Any] | None = None) -> Path:
    """``identify.png``: the estimates with their 95 % intervals (``result``: walker-identify's
    result, its ``m``, ``I``, ``force_offset_N`` and ``r`` with ``value`` and ``ci95``; the
    config's ``r`` beside its estimate), and measured against predicted speed changes of each
    span, translation and yaw (``fits``)."""
    plt = _plt()
    wanted = (
        ("m", "mass m (kg)"),
        ("I", "yaw inertia I (kg m$^2$)"),
        ("force_offset_N", "force-sensor offset (N)"),
        ("r", "wheel radius r (m)"),
    )
    est = [(k, label, result[k]) for k, label in wanted if result and result.get(k)]
    fig = plt.figure(figsize=(max(10.0, 3.0 * len(est)), 8.0 if est else 4.5))
    rows = fig.add_gridspec(2 if est else 1, 1, height_ratios=[1.0, 1.2] if est else None)
    top = rows[0].subgridspec(1, len(est)) if est else None
    bottom = rows[1 if est else 0].subgridspec(1, 2)
    for j, (k, label, e) in enumerate(est):
        assert top is not None
        a = fig.add_subplot(top[0, j])
        v, (lo, hi) = float(e["value"]), (float(e["ci95"][0]), float(e["ci95"][1]))
        a.errorbar([0], [v], yerr=[[v - lo], [hi - v]], fmt="o", color="C0", capsize=8, lw=2)
        a.annotate(
            f"{v:.4g}\n95 % CI\n[{lo:.4g}, {hi:.4g}]",
            (0, v),
            xytext=(12, 0),
            textcoords="offset points",
            va="center",
            fontsize=8,
        )
        if k == "r" and result and result.get("config", {}).get("r") is not None:
            a.axhline(result["config"]["r"], color="0.5", ls="--", lw=0.8, label="config")
            a.legend(loc="lower right", fontsize=7)
        a.set_xlim(-0.5, 1.5)
        a.set_xticks([])
        a.set_title(label, fontsize=9)
        a.grid(True, axis="y", alpha=0.3)
    for j, key, unit in ((0, "translation", "m/s"), (1, "yaw", "rad/s")):
        a = fig.add_subplot(bottom[0, j])
        f = fits.get(key)
        if not f:
            a.set_visible(False)
            continue
        y, yhat = np.asarray(f["y"]), np.asarray(f["yhat"])
        a.plot(yhat, y, ".", ms=4, label="spans")
        lim = [min(y.min(), yhat.min()), max(y.max(), yhat.max())]
        a.plot(lim, lim, "-", color="0.5", lw=0.8, label="measured = predicted")
        a.set(
            xlabel=f"predicted change of mean speed ({unit})",
            ylabel=f"measured change ({unit})",
            title=f"{key}: {len(y)} spans",
        )
        a.legend(loc="best", fontsize=8)
        a.grid(True, alpha=0.3)
    return _save(fig, out / "identify.png")
