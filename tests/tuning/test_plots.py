"""walker-tune's front plot and walker-identify's plot: what each panel shows, read back from
the figure before it is saved (the PNG itself is checked to be one)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from walkerd.tuning import metrics as mt
from walkerd.tuning import plots

pytest.importorskip("matplotlib")


@pytest.fixture
def saved(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The figures the plots save, kept for inspection (saved as usual)."""
    figs: list[Any] = []
    real = plots._save

    def keep(fig: Any, path: Path) -> Path:
        figs.append(fig)
        return real(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def candidates(n: int, seed: int = 1) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    rows = [
        {"candidate": i, "ok": True, **{k: float(rng.uniform(0.01, 1.0)) for k in mt.RANKED}}
        for i in range(n)
    ]
    for r in rows:
        r["score"] = float(sum(r[k] for k in mt.RANKED if k != "min_passive_index"))
    return rows


def visible(fig: Any) -> list[Any]:
    return [a for a in fig.axes if a.get_visible()]


def test_front_plot_scatters_each_pair_with_units_front_and_best(
    saved: list[Any], tmp_path: Path
) -> None:
    rows = candidates(12)
    front = mt.pareto_front(rows)
    best = min(rows, key=lambda r: r["score"])["candidate"]
    path = plots.front_plot(rows, tmp_path, front, best)
    assert path == tmp_path / "front.png" and path.read_bytes()[:4] == b"\x89PNG"
    axes = visible(saved[0])
    assert len(axes) == len(mt.FRONT_PAIRS)
    for a, (x, y) in zip(axes, mt.FRONT_PAIRS, strict=True):
        assert (a.get_xlabel(), a.get_ylabel()) == (mt.LABELS[x], mt.LABELS[y])
        # Scatter, not a zig-zag: no line through more than one point.
        assert all(len(line.get_xdata()) <= 1 for line in a.lines)
        rest, on_front, star = (c.get_offsets() for c in a.collections)
        want = np.array([(r[x], r[y]) for r in rows if r["candidate"] in front])
        assert np.array_equal(np.asarray(on_front), want)
        assert len(rest) == len(rows) - len(front)
        b = next(r for r in rows if r["candidate"] == best)
        assert np.array_equal(np.asarray(star), [[b[x], b[y]]])
        texts = {t.get_text() for t in a.texts}
        assert f"best #{best}" in texts
        assert {f"#{i}" for i in front} <= texts  # few enough to number
    for label in mt.LABELS.values():  # every label names its unit (or its sense)
        assert "(" in label or "better" in label


def test_front_plot_leaves_out_missing_passive_index(saved: list[Any], tmp_path: Path) -> None:
    rows = candidates(4)
    rows[0]["min_passive_index"] = None  # never guided
    plots.front_plot(
        rows, tmp_path, mt.pareto_front(rows), 1, [("speed_error_mps", "min_passive_index")]
    )
    (a,) = visible(saved[0])
    pts = np.concatenate([np.asarray(c.get_offsets()) for c in a.collections[:2]])
    assert np.isnan(pts[:, 1]).sum() == 1  # drawn nowhere, not at zero


def test_identify_plot_shows_the_estimates_and_their_intervals(
    saved: list[Any], tmp_path: Path
) -> None:
    rng = np.random.default_rng(2)
    y = rng.normal(0.0, 0.05, 50)
    fits = {
        "translation": {"y": y.tolist(), "yhat": (y + rng.normal(0, 0.01, 50)).tolist()},
        "yaw": {"y": y.tolist(), "yhat": (0.9 * y).tolist()},
    }
    result = {
        "m": {"value": 60.2, "se": 0.5, "ci95": [59.22, 61.18]},
        "I": {"value": 9.1, "se": 0.1, "ci95": [8.904, 9.296]},
        "force_offset_N": {"value": 1.49, "se": 0.02, "ci95": [1.451, 1.529]},
        "r": None,
        "config": {"r": 0.075, "b": 0.3},
    }
    path = plots.identify_plot(fits, tmp_path, result)
    assert path.read_bytes()[:4] == b"\x89PNG"
    axes = visible(saved[0])
    titles = [a.get_title() for a in axes]
    assert titles[:3] == ["mass m (kg)", "yaw inertia I (kg m$^2$)", "force-sensor offset (N)"]
    assert titles[3:] == ["translation: 50 spans", "yaw: 50 spans"]
    for a, key in zip(axes, ("m", "I", "force_offset_N"), strict=False):
        e = result[key]
        assert isinstance(e, dict)
        (bars,) = a.containers  # one errorbar: the estimate and its 95 % interval
        line, caps, _ = bars.lines
        assert list(line.get_ydata()) == [e["value"]]
        assert sorted(float(c.get_ydata()[0]) for c in caps) == e["ci95"]
        text = " ".join(t.get_text() for t in a.texts)
        assert f"[{e['ci95'][0]:.4g}, {e['ci95'][1]:.4g}]" in text and "95 % CI" in text


def test_identify_plot_without_estimates_keeps_the_fits(saved: list[Any], tmp_path: Path) -> None:
    fits = {"translation": {"y": [0.0, 0.1], "yhat": [0.0, 0.09]}, "yaw": {}}
    plots.identify_plot(fits, tmp_path)
    axes = visible(saved[0])
    assert [a.get_title() for a in axes] == ["translation: 2 spans"]
