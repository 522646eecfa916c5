"""Emulator-made logs for the tuning tools: the daemon's loop and the plant emulator on a
virtual bus in simulated time, the bus captured to candump, ASC and BLF logs and the daemon's
own tick recording. The plant differs from the config (m, I) and the force sensor has an
offset and noise, so that walker-identify has something to find."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import pytest

from walkerd.config import WalkerConfig, load_config
from walkerd.io.logsetup import silence
from walkerd.rig.capture import CapturedWalk, capture_walk
from walkerd.sim.scenario import PlantSpec, Scenario, SensorSpec, load_scenario

ROOT = Path(__file__).resolve().parents[2]
TRUE_M, TRUE_I, TRUE_OFFSET = 60.0, 9.0, 1.5  # the config says 50 kg, 11.56 kg m^2, 0 N


@dataclass
class Walk:
    dir: Path
    cfg: WalkerConfig
    scenario_file: Path
    run: CapturedWalk

    @property
    def log(self) -> Path:
        return self.dir / "walk.log"

    @property
    def asc(self) -> Path:
        return self.dir / "walk.asc"

    @property
    def blf(self) -> Path:
        return self.dir / "walk.blf"

    @property
    def rec(self) -> Path:
        return self.dir / "walk.jsonl"


@pytest.fixture(scope="session")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Walk:
    silence()
    d = tmp_path_factory.mktemp("walk")
    cfg = load_config()
    base = load_scenario(ROOT / "scenarios" / "s-shape.yaml")
    sc = dataclasses.replace(
        base,
        plant=PlantSpec(m=TRUE_M, I=TRUE_I),
        sensors=SensorSpec(force_bias_N=TRUE_OFFSET, force_noise_N=0.2, seed=3),
    )
    run = capture_walk(
        sc, cfg, [d / "walk.log", d / "walk.asc", d / "walk.blf"], record=d / "walk.jsonl"
    )
    assert run.emu.reached_at is not None
    return Walk(d, cfg, ROOT / "scenarios" / "s-shape.yaml", run)


@pytest.fixture(scope="session")
def straight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """A straight push east (3 m) and its true length (from the emulator)."""
    silence()
    d = tmp_path_factory.mktemp("straight")
    cfg = load_config()
    sc = Scenario(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0, 0.0), name="straight", duration_s=60.0)
    run = capture_walk(sc, cfg, [d / "straight.log"])
    st = run.emu.state
    assert abs(st.y) < 1e-6 and abs(st.theta) < 1e-6
    return d / "straight.log", math.hypot(st.x, st.y)


def drop_window(src: Path, dst: Path, t0: float, t1: float) -> int:
    """Copy a candump log without the frames in [t0, t1): a logger that lost them."""
    n = 0
    with src.open() as fi, dst.open("w") as fo:
        for line in fi:
            t = float(line.split(")")[0].lstrip("("))
            if t0 <= t < t1:
                n += 1
                continue
            fo.write(line)
    return n
