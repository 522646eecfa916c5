"""The daemon tests: whole walks through the daemon's loop and the emulator, on the virtual
bus and the simulated clock (exact time: deadlines and timeouts are asserted to the tick).

The harness is the shared one (``testkit``: :func:`walk`, :class:`Run`, :func:`scenario`),
also importable here as ``from .conftest import Run, scenario, walk``."""

from __future__ import annotations

import pytest
from testkit import Run, scenario, walk

from walkerd.config import WalkerConfig

__all__ = ["Run", "s_shape_run", "scenario", "walk"]


@pytest.fixture(scope="session")
def s_shape_run(cfg: WalkerConfig) -> Run:
    """The whole S-shape through the daemon (shared by several tests: it takes seconds)."""
    sc = scenario()  # standing as long as walker-sim's pre-roll (the gyro's bias as well known)
    return walk(sc, cfg, until=80.0, stop_at_rest=True, stand_s=sc.stand_s)
