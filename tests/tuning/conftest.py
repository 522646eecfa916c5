"""Emulator-made logs for the tuning tools: the daemon's loop and the plant emulator on a
virtual bus in simulated time, the bus captured to candump, ASC and BLF logs and the daemon's
own tick recording. The plant differs from the config (m, I) and the force sensor has an
offset and noise, so that walker-identify has something to find."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from testkit import SCENARIOS, SHORT_WALK, scenario

from walkerd.config import WalkerConfig
from walkerd.io.logsetup import silence
from walkerd.rig.capture import CapturedWalk, capture_walk
from walkerd.sim.scenario import PlantSpec, Scenario, SensorSpec

TRUE_M, TRUE_I, TRUE_OFFSET = 60.0, 9.0, 1.5  # the config says 50 kg, 11.56 kg m^2, 0 N
HERE = Path(__file__).resolve().parent
SLOW_FIXTURES = ("walk", "straight")  # whole walks, captured: seconds


@pytest.hookimpl(tryfirst=True)  # before `-m "not slow"` deselects
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """This folder's tests that use a captured walk are ``slow``, as the walk is."""
    for item in items:
        if HERE in item.path.parents and any(
            f in getattr(item, "fixturenames", ()) for f in SLOW_FIXTURES
        ):
            item.add_marker(pytest.mark.slow)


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
def walk(tmp_path_factory: pytest.TempPathFactory, cfg: WalkerConfig) -> Walk:
    """The S-shape walked to its goal and captured (seconds: its users are ``slow``)."""
    silence()
    d = tmp_path_factory.mktemp("walk")
    sc = scenario(
        plant=PlantSpec(m=TRUE_M, I=TRUE_I),
        sensors=SensorSpec(force_bias_N=TRUE_OFFSET, force_noise_N=0.2, seed=3),
    )
    run = capture_walk(
        sc, cfg, [d / "walk.log", d / "walk.asc", d / "walk.blf"], record=d / "walk.jsonl"
    )
    assert run.emu.reached_at is not None
    return Walk(d, cfg, SCENARIOS / "s-shape.yaml", run)


@pytest.fixture(scope="session")
def straight(tmp_path_factory: pytest.TempPathFactory, cfg: WalkerConfig) -> tuple[Path, float]:
    """A straight push east (3 m) and its true length (from the emulator)."""
    silence()
    d = tmp_path_factory.mktemp("straight")
    sc = Scenario(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0, 0.0), name="straight", duration_s=60.0)
    run = capture_walk(sc, cfg, [d / "straight.log"])
    st = run.emu.state
    # Straight to the gyro's noise (its heading: 1e-3 rad); the chord is the path's length to
    # 1e-6 of it then.
    assert abs(st.y) < 0.01 and abs(st.theta) < 0.01
    return d / "straight.log", math.hypot(st.x, st.y)


def drop_window(src: Path, dst: Path, t0: float, t1: float) -> int:
    """Copy a candump log without the frames in [t0, t1) (s from its first frame; its
    timestamps are epoch times): a logger that lost them."""
    n = 0
    origin = None
    with src.open() as fi, dst.open("w") as fo:
        for line in fi:
            t = float(line.split(")")[0].lstrip("("))
            origin = t if origin is None else origin
            if t0 <= t - origin < t1:
                n += 1
                continue
            fo.write(line)
    return n


def drop_commands(src: Path, dst: Path) -> None:
    """Copy a candump log without its BrakeCommand frames (id 0x100): the sensors only."""
    dst.write_text(
        "".join(l for l in src.read_text().splitlines(keepends=True) if " 100#" not in l)
    )


@pytest.fixture
def walks(tmp_path: Path) -> list[Path]:
    """Two short straight walks (about 0.3 s of CPU each)."""
    out = []
    for name, f, length in (("straight-10N", 10.0, 1.5), ("straight-5N", 5.0, 1.2)):
        p = tmp_path / f"{name}.yaml"
        p.write_text(SHORT_WALK.format(name=name, f=f, length=length))
        out.append(p)
    return out


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A Dask LocalCluster bound to loopback over TCP: two single-threaded workers in
    threads, no dashboard; its scheduler's address."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        host="127.0.0.1",
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",  # (threads default to the in-process transport)
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address
