"""Fig. 5-style plots of a run: (a) path, (b) brake torques, (c) theta, v, w.

matplotlib is an optional dependency (the ``plots`` extra); it is imported on call, with the
non-interactive Agg backend, so the daemon never needs it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from walkerd.sim.simulator import SimResult

TORQUE_CONVENTION = (
    "tau = -K * omega: a brake torque opposes its wheel's motion, so it is negative while "
    "the wheel rolls forward"
)
"""The sign of every brake torque plotted (walker-sim's ``tau_r``, ``tau_l``, walker-replay's
BrakeStatus torques): the paper's braking law. BrakeStatus carries the opposite
sign on the wire (positive when opposing forward rolling); walker-replay negates it."""
TORQUE_LABEL = "brake torque tau (N m)\n(< 0: opposes forward rolling)"
"""The y label of a brake torque axis (:data:`TORQUE_CONVENTION`)."""

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def write_plots(res: SimResult, out: Path, title: str) -> list[Path]:
    """Write ``path.png``, ``torques.png`` and ``states.png`` into ``out``; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = res.trace
    files = []

    fig, ax = plt.subplots(figsize=(6, 6))
    if res.dubins_path is not None:
        ax.plot(
            res.dubins_path[:, 0],
            res.dubins_path[:, 1],
            "--",
            color="0.5",
            label="planned (Dubins)",
        )
    ax.plot(tr["x"], tr["y"], "-", color="C0", label="actual")
    draw_route(ax, res.route, title)
    files.append(_save(fig, out / "path.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(tr["t"], tr["tau_r"], label="tau_r")
    ax.plot(tr["t"], tr["tau_l"], label="tau_l")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="t (s)", ylabel=TORQUE_LABEL, title=f"{title}: brake torques")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    files.append(_save(fig, out / "torques.png"))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for a, key, label in zip(
        axes, ("theta", "v", "w"), ("theta (rad)", "v (m/s)", "w (rad/s)"), strict=True
    ):
        a.plot(tr["t"], tr[key])
        a.set_ylabel(label)
        a.grid(True, alpha=0.3)
    axes[0].set_title(f"{title}: states")
    axes[-1].set_xlabel("t (s)")
    files.append(_save(fig, out / "states.png"))
    return files


def draw_route(ax: Axes, route: Sequence[Sequence[float]], title: str) -> None:
    """Waypoints and goal on a path plot, with its axes, title, grid and legend."""
    if len(route):
        wp = np.asarray(route, dtype=float)
        ax.plot(wp[:-1, 0], wp[:-1, 1], "o", color="C3", label="waypoints")
        ax.plot(wp[-1:, 0], wp[-1:, 1], "*", color="C2", markersize=12, label="goal")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=f"{title}: path", aspect="equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")


def _save(fig: Figure, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
